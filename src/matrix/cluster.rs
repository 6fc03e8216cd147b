//! A bench on a cluster: [`prepare`] collects each dataset of a plan once and writes the Slurm
//! job script, one array task per training run; [`status`] says which cells are done, which
//! runs have started (and how far they got) and which are missing, per shard.

use std::path::{Path, PathBuf};
use std::time::SystemTime;

use anyhow::{Context, Result, ensure};
use serde::Serialize;
use waymark_base::atomic::write_atomic;
use waymark_learn::Preset;
use waymark_registry::Registry;

use super::*;
use crate::run::{RunFile, checkpoints, preset_dataset, read_metrics};
use crate::train::TRAIN_SPLIT;

/// The most shards `status` deals a plan to.
pub const MAX_SHARDS: usize = 100_000;

/// Collects (or finds in the cache) the dataset of every env the plan trains on, each once.
pub fn prepare_datasets(plan: &Plan, registry: &Registry) -> Result<()> {
    let preset = Preset::load(&plan.preset).map_err(anyhow::Error::msg)?;
    let train_envs: std::collections::BTreeSet<&str> = plan.envs.iter().map(|entry| envs_of(entry).1).collect();
    for env in train_envs {
        preset_dataset(&registry.spec(env)?, &preset, true)?;
    }
    Ok(())
}

/// The number of distinct training runs of `plan`: the array size of its job.
pub fn run_count(plan: &Plan) -> usize {
    plan.cells().iter().map(Cell::run_name).collect::<std::collections::BTreeSet<_>>().len()
}

/// What the job script asks of Slurm.
pub struct JobOptions<'a> {
    /// The binary the tasks run, and the `--maze-file`s they register.
    pub exe: &'a Path,
    pub maze_files: &'a [PathBuf],
    pub cpus_per_task: usize,
    /// `--time`, Slurm's format (`HH:MM:SS`, `D-HH:MM:SS`), when given.
    pub time: Option<&'a str>,
}

/// A word for a shell script, in single quotes unless it needs none.
fn shell_word(s: &str) -> String {
    if !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || "-_./,=:@%+".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', r"'\''"))
    }
}

/// Saves the plan in `out` (or checks it against the one there), collects its datasets once,
/// and writes `out/bench.sbatch`: a job array of one task per training run, each running its
/// shard (from the array variables) into `out`, its log in `out/logs/`. Returns the script's
/// path. Submit it with `sbatch out/bench.sbatch`, then `waymark bench merge out`.
pub fn prepare(plan: &Plan, out: &Path, registry: &Registry, job: &JobOptions) -> Result<PathBuf> {
    ensure!(job.cpus_per_task >= 1, "--cpus-per-task must be at least 1");
    plan.save_or_check(out)?;
    prepare_datasets(plan, registry)?;
    let logs = out.join("logs");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    let out_abs = std::path::absolute(out).with_context(|| format!("resolving {}", out.display()))?;
    let word = |p: &Path| shell_word(&p.display().to_string());
    let mut command = vec![word(job.exe)];
    for file in job.maze_files {
        command.push("--maze-file".into());
        command.push(word(&std::path::absolute(file)?));
    }
    command.extend(["bench", "--agents"].map(String::from));
    command.push(shell_word(&plan.agents.join(",")));
    command.push("--envs".into());
    command.push(shell_word(&plan.envs.join(",")));
    command.push("--seeds".into());
    command.push(plan.seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(","));
    command.push("--preset".into());
    command.push(shell_word(&plan.preset));
    command.push("--out".into());
    command.push(word(&out_abs));
    command.extend(set_args(plan).iter().map(|a| shell_word(a)));
    let runs = run_count(plan);
    let mut script = format!(
        "#!/bin/bash\n\
         # Written by `waymark bench prepare`: one array task per training run of {plan_path}.\n\
         # Submit with `sbatch {this}`; when every task is done, `waymark bench merge {dir}`.\n\
         #SBATCH --job-name=waymark-bench\n\
         #SBATCH --array=0-{last}\n\
         #SBATCH --cpus-per-task={cpus}\n\
         #SBATCH --output={logs}/%A_%a.log\n\
         # Relative paths of the plan (a preset file) mean what they meant to `prepare`.\n\
         #SBATCH --chdir={cwd}\n",
        plan_path = out_abs.join("plan.json").display(),
        this = out_abs.join("bench.sbatch").display(),
        dir = out_abs.display(),
        last = runs - 1,
        cpus = job.cpus_per_task,
        logs = std::path::absolute(&logs)?.display(),
        cwd = std::env::current_dir().context("reading the working directory")?.display(),
    );
    if let Some(time) = job.time {
        ensure!(!time.is_empty() && time.chars().all(|c| c.is_ascii_digit() || c == ':' || c == '-'), "--time `{time}` is not Slurm's D-HH:MM:SS");
        script += &format!("#SBATCH --time={time}\n");
    }
    script += "# SIGUSR1 two minutes before the time limit: training checkpoints and exits 75 (rerun resumes).\n\
               #SBATCH --signal=USR1@120\n\
               export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"\n";
    script += &format!("exec {}\n", command.join(" "));
    let path = out.join("bench.sbatch");
    write_atomic(&path, script.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Where one cell stands.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "state")]
pub enum CellState {
    /// Its result file is written.
    Done,
    /// Its run has started: the last checkpoint's step (0 before the first), how long ago
    /// the run directory was last written (a running task writes every logging interval) and
    /// how far its training got (`None` before its first logged interval).
    Started { checkpoint_step: u64, last_write_seconds_ago: Option<f64>, progress: Option<TrainingProgress> },
    /// Nothing of it exists yet.
    Missing,
}

/// How far a started run's training got, from its `run.json` and `metrics.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainingProgress {
    /// The last logged update (the step of the metrics' last `train` row).
    pub step: u64,
    /// The updates its preset asks for.
    pub train_steps: u64,
    /// Updates per second over that last logging interval.
    pub steps_per_second: f64,
    /// What is left of the training at that speed (the evaluations after it not counted):
    /// `(train_steps - step) / steps_per_second`, `None` at a speed of 0.
    pub seconds_left: Option<f64>,
}

/// A started run's [`TrainingProgress`]; `None` before its first logged interval or when its
/// files cannot be read (the run itself then fails with the reason).
fn training_progress(run: &Path) -> Option<TrainingProgress> {
    let train_steps = RunFile::load(run).ok()?.preset.train_steps;
    let rows = read_metrics(&run.join("metrics.jsonl")).ok()?;
    let last = rows.iter().rev().find(|r| r.split == TRAIN_SPLIT)?;
    let steps_per_second = last.metrics.get("steps_per_second").copied().filter(|v| v.is_finite() && *v >= 0.0)?;
    let seconds_left = (steps_per_second > 0.0).then(|| train_steps.saturating_sub(last.step) as f64 / steps_per_second);
    Some(TrainingProgress { step: last.step, train_steps, steps_per_second, seconds_left })
}

/// The state of a started run: its last checkpoint, last write and training progress.
fn started_state(run: &Path) -> Result<CellState> {
    let checkpoint_step = checkpoints(run)?.last().copied().unwrap_or(0);
    let ago = last_write(run).and_then(|t| t.elapsed().ok()).map(|d| d.as_secs_f64());
    Ok(CellState::Started { checkpoint_step, last_write_seconds_ago: ago, progress: training_progress(run) })
}

/// One cell and its state.
#[derive(Clone, Debug, Serialize)]
pub struct CellStatus {
    pub cell: Cell,
    pub shard: usize,
    #[serde(flatten)]
    pub state: CellState,
}

/// A shard's counts and the training runs it owns.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ShardStatus {
    pub shard: String,
    pub done: usize,
    pub started: usize,
    pub missing: usize,
    /// The run directories' names (`runs/<name>`), in the order the shard trains them: what
    /// `--shard I/N` will run, so one run can be started on a chosen core.
    pub runs: Vec<String>,
}

/// The state of a bench directory.
#[derive(Clone, Debug, Serialize)]
pub struct BenchStatus {
    pub plan: Plan,
    pub shards: Vec<ShardStatus>,
    pub cells: Vec<CellStatus>,
}

/// The newest modification time of `dir`'s files and of the files in `dir/checkpoints`.
fn last_write(dir: &Path) -> Option<SystemTime> {
    let mut newest = None;
    for d in [dir.to_path_buf(), dir.join("checkpoints")] {
        for entry in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            if let Ok(modified) = entry.metadata().and_then(|m| m.modified()) {
                newest = newest.max(Some(modified));
            }
        }
    }
    newest
}

/// Where every cell of the bench `dir` stands, its runs dealt to `shards` shards as
/// `waymark bench --shard I/N` (or a job array of N tasks) deals them.
pub fn status(dir: &Path, shards: usize) -> Result<BenchStatus> {
    ensure!((1..=MAX_SHARDS).contains(&shards), "--shards must be between 1 and {MAX_SHARDS}, not {shards}");
    let plan = Plan::load(dir)?;
    let mut counts = Vec::with_capacity(shards);
    let mut cells = Vec::new();
    for index in 0..shards {
        let shard = Shard::new(index, shards)?;
        let mut count = ShardStatus { shard: shard.to_string(), ..ShardStatus::default() };
        // The current run's state once read: its cells (an env and its EVAL@TRAIN envs) share
        // one run directory.
        let mut run_state: Option<CellState> = None;
        for cell in plan.shard_cells(shard) {
            // `shard_cells` keeps a run's cells together, so a new name starts a new run.
            let name = cell.run_name();
            if count.runs.last() != Some(&name) {
                count.runs.push(name);
                run_state = None;
            }
            let run = cell.run_dir(dir);
            let state = if is_finished(dir, &cell, &plan.preset)? {
                count.done += 1;
                CellState::Done
            } else if run.join("run.json").is_file() {
                count.started += 1;
                if run_state.is_none() {
                    run_state = Some(started_state(&run)?);
                }
                run_state.clone().expect("read above")
            } else {
                count.missing += 1;
                CellState::Missing
            };
            cells.push(CellStatus { cell, shard: index, state });
        }
        counts.push(count);
    }
    Ok(BenchStatus { plan, shards: counts, cells })
}
