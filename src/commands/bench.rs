//! `waymark bench --agents a,b --envs x,y --seeds 0..8 --preset P --out DIR [--shard I/N]`: trains
//! and evaluates every (agent, env, seed) cell under one protocol and writes the paper-style
//! table; `waymark bench merge DIR...` joins the cells of shards. The bookkeeping (plan,
//! shards, cell files, table) is `waymark::matrix`; this module runs cells, in this process or,
//! with `--jobs N`, in N child processes that each run one shard into the same out dir.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};

use waymark::matrix::{self, CellResult, Plan, Shard, Table, load_table, merge, parse_list, parse_seeds, write_cell, write_table};
use waymark_registry::Registry;

use super::eval::{EvalArgs, evaluate};
use super::train::{TrainArgs, preset_dataset, train};
use waymark_learn::Preset;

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
    if a.jobs == 0 {
        bail!("--jobs 0: give the number of runs to train at once, at least 1");
    }
    let plan = Plan::new(parse_list(&agents)?, parse_list(&envs)?, parse_seeds(&a.seeds)?, a.preset.clone())?;
    for (eval, train) in plan.envs.iter().map(|entry| matrix::envs_of(entry)) {
        registry.spec(train)?;
        registry.spec(eval)?;
    }
    plan.save_or_check(&out)?;
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_env()?.unwrap_or(Shard::ALL),
    };
    if a.jobs > 1 {
        return run_jobs(&plan, shard, a.jobs, &out, registry, maze_files);
    }
    let cells = plan.shard_cells(shard);
    let commit = git_commit();
    println!("bench: {} of {} cells in shard {shard}, preset {}, out {}", cells.len(), plan.cells().len(), plan.preset, out.display());
    for (n, cell) in cells.iter().enumerate() {
        if matrix::is_finished(&out, cell, &plan.preset)? {
            println!("[{}/{}] {cell}: finished, skipped", n + 1, cells.len());
            continue;
        }
        let run_dir = out.join("runs").join(cell.run_name());
        let train_args = TrainArgs {
            agent: cell.agent.clone(),
            env: cell.train_env().to_string(),
            dataset: None,
            preset: plan.preset.clone(),
            seed: cell.seed,
            out: run_dir.clone(),
            overrides: Vec::new(),
            json: true,
        };
        let trained = train(&train_args, registry, true)?;
        // The run's own total: an EVAL@TRAIN cell, or a run resumed across sessions, reports
        // the training it rests on, not the seconds this bench spent loading it.
        let train_seconds = trained.total_seconds;
        let eval_env = (cell.eval_env() != cell.train_env()).then(|| cell.eval_env().to_string());
        let eval_args = EvalArgs {
            run: run_dir.clone(),
            episodes: None,
            env: eval_env,
            seed: 0,
            temperature: 0.0,
            record: None,
            overrides: Vec::new(),
            json: true,
        };
        let (report, _) = evaluate(&eval_args, registry)?;
        let result = CellResult {
            agent: cell.agent.clone(),
            env: cell.env.clone(),
            seed: cell.seed,
            preset: plan.preset.clone(),
            success_rate: report.success_rate,
            per_task_success: report.per_task_success,
            episodes: report.episodes,
            train_steps: trained.steps as usize,
            train_seconds,
            eval_seconds: report.seconds,
            run_dir: run_dir.display().to_string(),
            commit: commit.clone(),
        };
        write_cell(&out, &result)?;
        println!(
            "[{}/{}] {cell}: success {:.1}% ({} episodes), trained {} steps in {:.0} s",
            n + 1,
            cells.len(),
            100.0 * result.success_rate,
            result.episodes,
            result.train_steps,
            train_seconds
        );
    }
    finish(&out, shard)
}

/// Prints the table when `shard` is the whole plan (and writes it), or the progress otherwise:
/// shards leave the table to `merge` so they never race on one file.
fn finish(out: &Path, shard: Shard) -> Result<()> {
    let table = load_table(out)?;
    if shard.count == 1 {
        write_and_print(out, &table)?;
    } else {
        let (done, total) = table.progress();
        println!("shard {shard} done; {done} of {total} cells finished; when all are, run `waymark bench merge {}`", out.display());
    }
    Ok(())
}

fn write_and_print(out: &Path, table: &Table) -> Result<()> {
    write_table(out, table)?;
    print!("{}", table.to_markdown());
    println!("wrote {}/table.{{md,csv,json}}", out.display());
    Ok(())
}

/// Runs `shard` of `plan` as `jobs` child processes, child `j` taking the sub-shard
/// `shard.index + shard.count * j` of `shard.count * jobs` (together exactly `shard`'s runs),
/// all writing into `out`. The datasets are collected here first, so no two children collect
/// the same one.
fn run_jobs(plan: &Plan, shard: Shard, jobs: usize, out: &Path, registry: &Registry, maze_files: &[PathBuf]) -> Result<()> {
    let preset = Preset::load(&plan.preset).map_err(anyhow::Error::msg)?;
    let train_envs: std::collections::BTreeSet<&str> = plan.envs.iter().map(|entry| matrix::envs_of(entry).1).collect();
    for env in train_envs {
        preset_dataset(env, registry, &preset, false)?;
    }
    let exe = std::env::current_exe().context("locating the waymark binary to run the jobs")?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).div_ceil(jobs).max(1);
    println!("bench: shard {shard} as {jobs} jobs of {threads} thread(s) each, out {}", out.display());
    let mut children = Vec::new();
    for j in 0..jobs {
        let sub = Shard::new(shard.index + shard.count * j, shard.count * jobs)?;
        let mut cmd = Command::new(&exe);
        for file in maze_files {
            cmd.arg("--maze-file").arg(file);
        }
        cmd.args(["bench", "--agents", &plan.agents.join(","), "--envs", &plan.envs.join(","), "--seeds"])
            .arg(plan.seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(","))
            .args(["--preset", &plan.preset, "--shard", &sub.to_string(), "--out"])
            .arg(out)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if std::env::var_os("RAYON_NUM_THREADS").is_none() {
            cmd.env("RAYON_NUM_THREADS", threads.to_string());
        }
        let mut child = cmd.spawn().with_context(|| format!("starting job {j} ({})", exe.display()))?;
        // Each child's lines, prefixed with its job, as they come: results on stdout, progress
        // and errors on stderr.
        let stdout = child.stdout.take().expect("stdout is piped");
        let stderr = child.stderr.take().expect("stderr is piped");
        let echoes = [
            std::thread::spawn(move || echo_lines(stdout, j, |line| println!("{line}"))),
            std::thread::spawn(move || echo_lines(stderr, j, |line| eprintln!("{line}"))),
        ];
        children.push((j, sub, child, echoes));
    }
    let mut failed = Vec::new();
    for (j, sub, mut child, echoes) in children {
        let status = child.wait().with_context(|| format!("waiting for job {j}"))?;
        for echo in echoes {
            let _ = echo.join();
        }
        if !status.success() {
            failed.push(format!("job {j} (shard {sub}): {status}"));
        }
    }
    if !failed.is_empty() {
        bail!("{} of {jobs} jobs failed (their errors are above; rerun to resume): {}", failed.len(), failed.join("; "));
    }
    finish(out, shard)
}

/// Writes each line of a job's output stream with `write`, prefixed `[job J]`.
fn echo_lines(stream: impl std::io::Read, job: usize, write: impl Fn(&str)) {
    for line in std::io::BufReader::new(stream).lines().map_while(Result::ok) {
        write(&format!("[job {job}] {line}"));
    }
}

/// The commit this binary was built from (`build.rs`), `-dirty` when its sources had edits.
fn git_commit() -> Option<String> {
    Some(env!("WAYMARK_BUILD_COMMIT")).filter(|c| !c.is_empty()).map(String::from)
}
