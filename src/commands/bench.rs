//! `waymark bench --agents a,b --envs x,y --seeds 0..8 --preset P --out DIR [--shard I/N]`: trains
//! and evaluates every (agent, env, seed) cell under one protocol and writes the paper-style
//! table; `waymark bench merge DIR...` joins the cells of shards. The runner and the
//! bookkeeping (plan, shards, cell files, table) are `waymark::matrix`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use waymark::matrix::{BenchOptions, Plan, Shard, Table, merge, parse_list, parse_seeds, run_bench, write_table};
use waymark_registry::Registry;

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub command: Option<BenchCommand>,
    #[command(flatten)]
    pub run: BenchRunArgs,
}

#[derive(Subcommand)]
pub enum BenchCommand {
    /// Join the cells of shard out dirs (or of one shared dir) and write the table.
    Merge {
        /// Out dirs of the shards; one dir when they all wrote into it.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where the merged cells and table go (default: the first dir).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

#[derive(Args)]
pub struct BenchRunArgs {
    /// Agents, comma-separated (see `waymark agents`).
    #[arg(long)]
    pub agents: Option<String>,
    /// Env ids, comma-separated (`-play`/`-diverse`/`-navigate` ids, whose datasets are collected once).
    /// `EVAL@TRAIN` evaluates the run trained on `TRAIN` on `EVAL`, e.g.
    /// `random-antmaze-ultra-v0@antmaze-ultra-diverse-v0`; it shares the run of a `TRAIN` entry.
    #[arg(long)]
    pub envs: Option<String>,
    /// Seeds: `0..8`, `0..=7`, `3` or `0,2,5`.
    #[arg(long, default_value = "0..3")]
    pub seeds: String,
    #[arg(long, default_value = "quick")]
    pub preset: String,
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Run only shard I of N (0-based); defaults from Slurm's job-array variables.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Train N runs at once, each in a child process with cores/N threads (unless
    /// RAYON_NUM_THREADS is set): for machines with more cores than one run uses well
    /// (docs/results/baselines.md). The results are bit-identical to a single process's.
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub jobs: usize,
}

/// `maze_files` are the `--maze-file`s this process registered, passed on to `--jobs` children.
pub fn run(args: BenchArgs, registry: &Registry, maze_files: &[PathBuf]) -> Result<()> {
    if let Some(BenchCommand::Merge { dirs, out }) = args.command {
        let out = out.unwrap_or_else(|| dirs[0].clone());
        return write_and_print(&out, &merge(&dirs, &out)?);
    }
    let a = args.run;
    let (Some(agents), Some(envs), Some(out)) = (a.agents, a.envs, a.out) else {
        bail!("waymark bench needs --agents, --envs and --out (or the merge subcommand)")
    };
    let plan = Plan::new(parse_list(&agents)?, parse_list(&envs)?, parse_seeds(&a.seeds)?, a.preset.clone())?;
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_env()?.unwrap_or(Shard::ALL),
    };
    let exe = std::env::current_exe().context("locating the waymark binary to run the jobs")?;
    let commit = Some(env!("WAYMARK_BUILD_COMMIT")).filter(|c| !c.is_empty()).map(String::from);
    let opts = BenchOptions { plan: &plan, shard, out: &out, jobs: a.jobs, exe: &exe, maze_files, commit };
    let table = run_bench(&opts, registry, &|line| println!("{line}"))?;
    // Shards leave the table to `merge`, so they never race on one file.
    if shard.count == 1 {
        write_and_print(&out, &table)
    } else {
        let (done, total) = table.progress();
        println!("shard {shard} done; {done} of {total} cells finished; when all are, run `waymark bench merge {}`", out.display());
        Ok(())
    }
}

fn write_and_print(out: &Path, table: &Table) -> Result<()> {
    write_table(out, table)?;
    print!("{}", table.to_markdown());
    println!("wrote {}/table.{{md,csv,json}}", out.display());
    Ok(())
}
