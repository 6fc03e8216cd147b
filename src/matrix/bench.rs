//! Running a plan: each cell trained ([`crate::train`]) and evaluated ([`crate::evaluate`]) in
//! this process, or the plan's runs spread over child processes that each run one shard into
//! the same out dir.

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use anyhow::{Context, Result, bail};

use waymark_learn::Preset;
use waymark_registry::Registry;

use super::*;
use crate::evaluate::{EvalRequest, evaluate};
use crate::train::{TrainRequest, learning_curve, train};

/// The most child processes `--jobs` starts.
pub const MAX_JOBS: usize = 256;

/// How to run a plan.
pub struct BenchOptions<'a> {
    pub plan: &'a Plan,
    pub shard: Shard,
    pub out: &'a Path,
    /// Train this many runs at once, each in a child process of `exe` (1: in this process).
    pub jobs: usize,
    /// The binary the children run (`waymark`), and the `--maze-file`s they register.
    pub exe: &'a Path,
    pub maze_files: &'a [PathBuf],
    /// The commit the cells are recorded with.
    pub commit: Option<String>,
}

/// Runs the cells of `opts.shard` that are not finished yet; `log` gets one line per cell
/// (and, with jobs, every line of the children's standard output; their standard error goes
/// to this process's). Returns the out dir's table as it
/// stands afterwards.
pub fn run_bench(opts: &BenchOptions, registry: &Registry, log: &(dyn Fn(&str) + Sync)) -> Result<Table> {
    let plan = opts.plan;
    for (eval, train) in plan.envs.iter().map(|entry| envs_of(entry)) {
        registry.spec(train)?;
        registry.spec(eval)?;
    }
    if !(1..=MAX_JOBS).contains(&opts.jobs) {
        bail!("--jobs {}: give the number of runs to train at once, from 1 to {MAX_JOBS}", opts.jobs);
    }
    // Everything the plan names is checked before its file is written, so a typo leaves the
    // out dir as it was.
    Preset::load(&plan.preset).map_err(anyhow::Error::msg)?;
    for column in plan.columns() {
        let config = crate::train::agent_config(&column.agent)?;
        if !column.overrides.is_empty() {
            waymark_learn::agent::config_with_overrides(config.as_ref(), &column.overrides).with_context(|| format!("column {}", column.label))?;
        }
    }
    plan.save_or_check(opts.out)?;
    waymark_base::atomic::remove_stale_temps(&opts.out.join(CELLS_DIR))?;
    if opts.jobs > 1 {
        run_jobs(opts, registry, log)?;
    } else {
        run_cells(opts, registry, log)?;
    }
    load_table(opts.out)
}

/// Trains and evaluates the shard's unfinished cells one after the other, in this process.
fn run_cells(opts: &BenchOptions, registry: &Registry, log: &dyn Fn(&str)) -> Result<()> {
    let (plan, out) = (opts.plan, opts.out);
    let cells = plan.shard_cells(opts.shard);
    let columns = plan.columns();
    log(&format!("bench: {} of {} cells in shard {}, preset {}, out {}", cells.len(), plan.cells().len(), opts.shard, plan.preset, out.display()));
    for (n, cell) in cells.iter().enumerate() {
        if let Some(signal) = crate::preempt::requested() {
            return Err(crate::preempt::Preempted { signal, step: None }.into());
        }
        if is_finished(out, cell, &plan.preset)? {
            log(&format!("[{}/{}] {cell}: finished, skipped", n + 1, cells.len()));
            continue;
        }
        let run_dir = cell.run_dir(out);
        let column = columns.iter().find(|c| c.label == cell.agent).expect("a plan's cells are in its columns");
        let request = TrainRequest {
            agent: column.agent.clone(),
            env: cell.train_env().to_string(),
            dataset: None,
            preset: plan.preset.clone(),
            seed: cell.seed,
            out: run_dir.clone(),
            overrides: column.overrides.clone(),
        };
        let trained = train(&request, registry, true)?;
        let eval_env = (cell.eval_env() != cell.train_env()).then(|| cell.eval_env().to_string());
        let (report, _) =
            evaluate(&EvalRequest { run: run_dir.clone(), env: eval_env.clone(), show_progress: true, ..EvalRequest::default() }, registry)?;
        let result = CellResult {
            agent: cell.agent.clone(),
            env: cell.env.clone(),
            seed: cell.seed,
            preset: plan.preset.clone(),
            success_rate: report.success_rate,
            per_task_success: report.per_task_success,
            episodes: report.episodes,
            mean_final_distance: Some(report.mean_final_distance),
            train_steps: trained.steps as usize,
            // The run's own total: an EVAL@TRAIN cell, or a run resumed across sessions,
            // reports the training it rests on, not the seconds this bench spent loading it.
            train_seconds: trained.total_seconds,
            eval_seconds: report.seconds,
            run_dir: run_dir.display().to_string(),
            commit: opts.commit.clone(),
            // An EVAL@TRAIN cell evaluates elsewhere than the run's curve did: its curve is the
            // training env's.
            curve: match &eval_env {
                None => learning_curve(&run_dir)?,
                Some(_) => eval_curve(&run_dir, eval_env.clone(), registry)?,
            },
            paths: report.paths,
        };
        write_cell(out, &result)?;
        log(&format!(
            "[{}/{}] {cell}: success {:.1}% ({} episodes), trained {} steps in {:.0} s",
            n + 1,
            cells.len(),
            100.0 * result.success_rate,
            result.episodes,
            result.train_steps,
            result.train_seconds
        ));
    }
    Ok(())
}

/// The learning curve of a run on another env than its own (an `EVAL@TRAIN` cell): each kept
/// checkpoint of the preset's `eval_at` steps evaluated there.
fn eval_curve(run_dir: &Path, env: Option<String>, registry: &Registry) -> Result<Vec<crate::train::CurvePoint>> {
    let run = crate::run::RunFile::load(run_dir)?;
    let mut curve = Vec::new();
    for &step in &run.preset.eval_at {
        let (report, _) =
            evaluate(&EvalRequest { run: run_dir.to_path_buf(), env: env.clone(), checkpoint: Some(step), ..EvalRequest::default() }, registry)?;
        curve.push(crate::train::CurvePoint {
            steps: step,
            success_rate: report.success_rate,
            episodes: report.episodes,
            mean_final_distance: report.mean_final_distance,
        });
    }
    Ok(curve)
}

/// Runs the shard as `jobs` child processes, child `j` taking the sub-shard
/// `shard.index + shard.count * j` of `shard.count * jobs` (together exactly the shard's runs),
/// all writing into the out dir. The datasets are collected here first, so no two children
/// collect the same one. Each child gets cores/jobs threads unless `RAYON_NUM_THREADS` is set.
fn run_jobs(opts: &BenchOptions, registry: &Registry, log: &(dyn Fn(&str) + Sync)) -> Result<()> {
    let (plan, shard, jobs) = (opts.plan, opts.shard, opts.jobs);
    prepare_datasets(plan, registry)?;
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).div_ceil(jobs).max(1);
    log(&format!("bench: shard {shard} as {jobs} jobs of {threads} thread(s) each, out {}", opts.out.display()));
    let mut children = Vec::new();
    for j in 0..jobs {
        let sub = Shard::new(shard.index + shard.count * j, shard.count * jobs)?;
        let mut cmd = Command::new(opts.exe);
        for file in opts.maze_files {
            cmd.arg("--maze-file").arg(file);
        }
        cmd.args(["bench", "--agents", &plan.agents.join(","), "--envs", &plan.envs.join(","), "--seeds"])
            .arg(plan.seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(","))
            .args(["--preset", &plan.preset, "--shard", &sub.to_string(), "--out"])
            .arg(opts.out)
            .args(set_args(plan))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if std::env::var_os("RAYON_NUM_THREADS").is_none() {
            cmd.env("RAYON_NUM_THREADS", threads.to_string());
        }
        let mut child = cmd.spawn().with_context(|| format!("starting job {j} ({})", opts.exe.display()))?;
        children.push((j, sub, child.stdout.take().expect("stdout is piped"), child.stderr.take().expect("stderr is piped"), child));
    }
    let mut failed = Vec::new();
    let pids: Vec<i32> = children.iter().map(|c| c.4.id() as i32).collect();
    // Jobs whose output is still open: the signal forwarder watches until none is.
    let open = std::sync::atomic::AtomicUsize::new(children.len());
    std::thread::scope(|scope| -> Result<()> {
        // A signal to this process (crate::preempt) goes on to the jobs, which checkpoint and stop.
        scope.spawn(|| {
            while open.load(std::sync::atomic::Ordering::SeqCst) > 0 {
                if let Some(signal) = crate::preempt::requested() {
                    for &pid in &pids {
                        // SAFETY: kill has no memory effects; a job that already ended is ESRCH.
                        unsafe { libc::kill(pid, signal) };
                    }
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(50));
            }
        });
        // Each child's lines, prefixed with its job, as they come.
        for (j, _, stdout, stderr, _) in children.iter_mut() {
            let j = *j;
            let (stdout, stderr) = (stdout as &mut (dyn std::io::Read + Send), stderr as &mut (dyn std::io::Read + Send));
            let open = &open;
            scope.spawn(move || {
                echo_lines(stdout, j, log);
                open.fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
            });
            // Progress and errors stay on stderr.
            scope.spawn(move || echo_lines(stderr, j, &|line| eprintln!("{line}")));
        }
        Ok(())
    })?;
    for (j, sub, _, _, mut child) in children {
        let status = child.wait().with_context(|| format!("waiting for job {j}"))?;
        if !status.success() {
            failed.push(format!("job {j} (shard {sub}): {status}"));
        }
    }
    if let Some(signal) = crate::preempt::requested() {
        return Err(crate::preempt::Preempted { signal, step: None }.into());
    }
    if !failed.is_empty() {
        bail!("{} of {jobs} jobs failed (their errors are above; rerun to resume): {}", failed.len(), failed.join("; "));
    }
    Ok(())
}

/// Hands each line of a job's output stream to `log`, prefixed `[job J]`.
fn echo_lines(stream: &mut (dyn std::io::Read + Send), job: usize, log: &(dyn Fn(&str) + Sync)) {
    for line in std::io::BufReader::new(stream).lines().map_while(Result::ok) {
        log(&format!("[job {job}] {line}"));
    }
}
