//! `waymark bench --agents a,b --envs x,y --seeds 0..8 --preset P --out DIR [--shard I/N]`: trains
//! and evaluates every (agent, env, seed) cell under one protocol and writes the paper-style
//! table; `waymark bench merge DIR...` joins the cells of shards; `bench prepare` writes a Slurm
//! job array for a plan, `bench status DIR` shows where its cells stand. The runner and the
//! bookkeeping (plan, shards, cell files, table, job script) are `waymark::matrix`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use waymark::matrix::{
    BenchOptions, CellState, JobOptions, Plan, Setting, Shard, Table, fill_distances, load_table, merge, parse_list, parse_seeds, prepare, run_bench,
    run_count, status, write_table,
};
use waymark::progress::minutes_and_seconds;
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
        /// Give merged cells written before cells kept the final evaluation's mean distance
        /// to the goal that distance, read from their run directories' evaluation reports.
        #[arg(long)]
        fill_distances: bool,
    },
    /// Save the plan, collect each of its datasets once, and write `OUT/bench.sbatch`: a Slurm
    /// job array of one task per training run.
    Prepare {
        #[command(flatten)]
        plan: PlanArgs,
        /// CPUs per array task (`#SBATCH --cpus-per-task`; the task's training threads).
        #[arg(long, default_value_t = 2)]
        cpus_per_task: usize,
        /// Time limit per task, Slurm's `D-HH:MM:SS` (`#SBATCH --time`).
        #[arg(long)]
        time: Option<String>,
    },
    /// Cells done, started (with their last checkpoint) and missing, per shard.
    Status {
        /// A bench out dir.
        dir: PathBuf,
        /// Deal the runs to this many shards, as `--shard I/N` or a job array of N tasks does
        /// (default: one per run, as `bench prepare`'s array).
        #[arg(long)]
        shards: Option<usize>,
        #[arg(long)]
        json: bool,
    },
}

/// The matrix of a bench: agents x envs x seeds, its preset and its out dir.
#[derive(Args)]
pub struct PlanArgs {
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
    /// Change a config field of every agent, after the maze and budget settings (as `train
    /// --set`): `--set low_temperature=1`. Several comma-separated values make a sweep axis,
    /// each value a column of its own (`hiql[low_temperature=1]`, `hiql[low_temperature=3]`):
    /// `--set low_temperature=1,3`. Repeat for more fields; axes multiply.
    #[arg(long = "set", value_name = "PATH=VALUE[,VALUE...]")]
    pub sets: Vec<String>,
}

impl PlanArgs {
    /// The plan and its out dir; `what` names the command in the error for missing options.
    fn plan(&self, what: &str) -> Result<(Plan, PathBuf)> {
        let (Some(agents), Some(envs), Some(out)) = (&self.agents, &self.envs, &self.out) else { bail!("{what} needs --agents, --envs and --out") };
        let sets = self.sets.iter().map(|spec| Setting::parse(spec)).collect::<Result<Vec<_>>>()?;
        let plan = Plan::new(parse_list(agents)?, parse_list(envs)?, parse_seeds(&self.seeds)?, self.preset.clone())?.with_sets(sets)?;
        Ok((plan, out.clone()))
    }
}

#[derive(Args)]
pub struct BenchRunArgs {
    #[command(flatten)]
    pub plan: PlanArgs,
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
    let exe = std::env::current_exe().context("locating the waymark binary")?;
    match args.command {
        Some(BenchCommand::Merge { dirs, out, fill_distances: fill }) => {
            let out = out.unwrap_or_else(|| dirs[0].clone());
            let mut table = merge(&dirs, &out)?;
            if fill {
                let filled = fill_distances(&out)?;
                println!("{filled} cell{} given the final distance of their runs' evaluation", if filled == 1 { "" } else { "s" });
                table = load_table(&out)?;
            }
            return write_and_print(&out, &table);
        }
        Some(BenchCommand::Prepare { plan, cpus_per_task, time }) => {
            let (plan, out) = plan.plan("waymark bench prepare")?;
            let job = JobOptions { exe: &exe, maze_files, cpus_per_task, time: time.as_deref() };
            let script = prepare(&plan, &out, registry, &job)?;
            println!("{} runs of {} cells; datasets ready; submit with: sbatch {}", run_count(&plan), plan.cells().len(), script.display());
            return Ok(());
        }
        Some(BenchCommand::Status { dir, shards, json }) => return print_status(&dir, shards, json),
        None => {}
    }
    let a = args.run;
    let (plan, out) = a.plan.plan("waymark bench")?;
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_env()?.unwrap_or(Shard::ALL),
    };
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

fn print_status(dir: &Path, shards: Option<usize>, json: bool) -> Result<()> {
    let plan = Plan::load(dir)?;
    let report = status(dir, shards.unwrap_or_else(|| run_count(&plan)))?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    let (done, started, missing) = report.shards.iter().fold((0, 0, 0), |(d, s, m), x| (d + x.done, s + x.started, m + x.missing));
    println!("{}: {done} cells done, {started} started, {missing} missing of {}", dir.display(), report.cells.len());
    for shard in &report.shards {
        println!("  shard {}: {} done, {} started, {} missing: {}", shard.shard, shard.done, shard.started, shard.missing, shard.runs.join(", "));
    }
    for c in &report.cells {
        if let CellState::Started { checkpoint_step, last_write_seconds_ago, progress } = &c.state {
            let ago = last_write_seconds_ago.map_or("unknown".to_string(), |s| format!("{s:.0} s ago"));
            let trained = match progress {
                // Before its first logging interval (a QPHIL run fits its tokenizer and planner first).
                None => "no update logged yet; ".to_string(),
                Some(p) if p.step >= p.train_steps => format!("trained all {} updates, evaluation left; ", p.train_steps),
                Some(p) => {
                    let left = p.seconds_left.map_or("time left unknown".to_string(), |s| format!("{} of training left", minutes_and_seconds(s)));
                    format!(
                        "update {} of {} ({}%) at {:.0} steps/s, {left}; ",
                        p.step,
                        p.train_steps,
                        100 * p.step / p.train_steps.max(1),
                        p.steps_per_second
                    )
                }
            };
            println!("  started: {} (shard {}): {trained}checkpoint at step {checkpoint_step}, last written {ago}", c.cell, c.shard);
        }
    }
    Ok(())
}

fn write_and_print(out: &Path, table: &Table) -> Result<()> {
    write_table(out, table)?;
    print!("{}", table.to_markdown());
    println!("wrote {}/table.{{md,csv,json}}", out.display());
    Ok(())
}
