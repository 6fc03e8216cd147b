//! The training loop: trains an agent offline with periodic checkpoints and validation losses,
//! and resumes from the last checkpoint when the run directory holds an unfinished run
//! (the directory's layout: [`crate::run`]).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use serde::Serialize;

use waymark_base::atomic::{remove_stale_temps, write_atomic};
use waymark_base::rng::{derive_seed, rng_from_seed};
use waymark_learn::agent::{config_from_json, config_with_overrides, default_config};
use waymark_learn::preset::{apply_maze_settings, apply_preset_settings};
use waymark_learn::{AgentConfig, GoalBatch, GoalSampler, Preset};
use waymark_registry::Registry;

use crate::evaluate::{Summary, run_episodes};
use crate::progress::Progress;
use crate::record::{Layout, Recorder};
use crate::run::{MetricsRow, RunFile, agent_context, checkpoints, load_agent, preset_dataset, read_metrics, save_checkpoint, streams};

/// What to train.
#[derive(Clone, Debug)]
pub struct TrainRequest {
    /// Agent name (`waymark agents`), or a `.json` config file with a `"type"` field (taken as
    /// written: no maze settings).
    pub agent: String,
    /// Env id; a `-play`/`-diverse`/`-navigate` id also names the dataset to collect.
    pub env: String,
    /// Train on this `.npz` file (its `-val` twin gives the validation loss) instead of the
    /// preset's collected dataset.
    pub dataset: Option<PathBuf>,
    /// Budget: a built-in preset name or a preset `.toml` file.
    pub preset: String,
    pub seed: u64,
    /// Run directory; an unfinished run there is resumed.
    pub out: PathBuf,
    /// `PATH=VALUE` changes to the agent config, after the maze and budget settings.
    pub overrides: Vec<String>,
}

/// What training reports.
#[derive(Debug, Serialize)]
pub struct TrainReport {
    pub run: PathBuf,
    pub agent: String,
    pub env: String,
    pub steps: u64,
    /// The step training resumed from (0 for a fresh run).
    pub resumed_from: u64,
    /// Wall-clock seconds of this call's stages and updates.
    pub seconds: f64,
    /// Wall-clock seconds of the run's training over all the calls that trained it, as its
    /// checkpoints record them (a checkpoint written before they did counts 0 s).
    pub total_seconds: f64,
    pub steps_per_second: f64,
    pub final_metrics: BTreeMap<String, f64>,
    pub final_validation: BTreeMap<String, f64>,
}

/// An agent config by name or from a `.json` file.
pub fn agent_config(arg: &str) -> Result<Box<dyn AgentConfig>> {
    if arg.ends_with(".json") {
        let text = std::fs::read_to_string(arg).with_context(|| format!("reading agent config {arg}"))?;
        let value: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{arg}: not JSON"))?;
        return Ok(config_from_json(value)?);
    }
    Ok(default_config(arg)?)
}

/// The run file for `req`: a new one, or the existing one when it matches.
fn prepare_run(req: &TrainRequest, registry: &Registry, show_progress: bool) -> Result<RunFile> {
    let preset = Preset::load(&req.preset).map_err(anyhow::Error::msg)?;
    let mut agent = agent_config(&req.agent)?;
    agent.apply_preset(&preset);
    let spec = registry.spec(&req.env)?;
    // A config file is taken as written; named agents get the settings tuned for the maze.
    if !req.agent.ends_with(".json") {
        let (tuned, applied) = apply_maze_settings(agent, &spec.config.maze.name)?;
        if applied && show_progress {
            eprintln!("{}: {} settings for the {} maze (`waymark presets mazes`)", req.env, tuned.name(), spec.config.maze.name);
        }
        agent = tuned;
    }
    // The budget's own agent settings (QPHIL's stage epochs) apply to every config.
    let (mut agent, _) = apply_preset_settings(agent, &preset)?;
    if !req.overrides.is_empty() {
        agent = config_with_overrides(agent.as_ref(), &req.overrides)?;
    }
    let dataset = match &req.dataset {
        Some(path) => path.clone(),
        None => preset_dataset(&spec, &preset, show_progress)?,
    };
    let run =
        RunFile { agent, env: req.env.clone(), spec: Some(spec), dataset, preset, seed: req.seed, waymark_version: env!("CARGO_PKG_VERSION").into() };
    run.create_or_check(&req.out)?;
    Ok(run)
}

/// The split of the rows of the training metrics, means over each logging interval.
pub const TRAIN_SPLIT: &str = "train";
/// The split of the rows of the evaluations at [`Preset::eval_at`].
pub const EVAL_SPLIT: &str = "eval";

/// One point of a run's learning curve: an evaluation during training.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct CurvePoint {
    /// Updates trained when it was taken.
    pub steps: u64,
    pub success_rate: f64,
    pub episodes: usize,
    pub mean_final_distance: f64,
}

/// The run's learning curve so far: its `eval` rows in `metrics.jsonl`, by step.
pub fn learning_curve(dir: &Path) -> Result<Vec<CurvePoint>> {
    let mut curve: Vec<CurvePoint> = read_metrics(&dir.join("metrics.jsonl"))?
        .into_iter()
        .filter(|r| r.split == EVAL_SPLIT)
        .map(|r| {
            let get = |k: &str| r.metrics.get(k).copied().unwrap_or(f64::NAN);
            CurvePoint {
                steps: r.step,
                success_rate: get("success_rate"),
                episodes: get("episodes") as usize,
                mean_final_distance: get("mean_final_distance"),
            }
        })
        .collect();
    curve.sort_by_key(|p| p.steps);
    curve.dedup_by_key(|p| p.steps);
    Ok(curve)
}

/// The split of the rows an agent's [`waymark_learn::Agent::prepare`] stage writes
/// (`prepare/tokenizer`, ...); their `step` counts within the stage.
const PREPARE_SPLIT: &str = "prepare/";

/// Drops update rows past `step` (written after the checkpoint a resumed run restarts from),
/// or every row when the run starts afresh (`None`).
fn truncate_metrics(path: &Path, step: Option<u64>) -> Result<Vec<MetricsRow>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let rows: Vec<MetricsRow> =
        read_metrics(path)?.into_iter().filter(|r| step.is_some_and(|s| r.split.starts_with(PREPARE_SPLIT) || r.step <= s)).collect();
    let mut out = String::new();
    for r in &rows {
        out.push_str(&serde_json::to_string(r)?);
        out.push('\n');
    }
    write_atomic(path, out.as_bytes())?;
    Ok(rows)
}

/// Trains (or resumes) the run `req` describes; with `show_progress`, a progress bar and the
/// stages' lines go to stderr.
pub fn train(req: &TrainRequest, registry: &Registry, show_progress: bool) -> Result<TrainReport> {
    let run = prepare_run(req, registry, show_progress)?;
    let dir = req.out.as_path();
    // Files of a killed earlier call that never got their final names.
    for folder in [dir.to_path_buf(), dir.join("checkpoints")] {
        remove_stale_temps(&folder)?;
    }
    let spec = run.env_spec(registry)?;
    let (train_data, val_data, split) = run.datasets(&spec.config)?;
    if split && show_progress {
        eprintln!("{} has no -val twin: its last tenth of trajectories gives the validation loss", run.dataset.display());
    }
    let ctx = agent_context(train_data.obs_dim(), train_data.action_dim(), &spec.config.maze.grid, run.seed);
    let resumed = !checkpoints(dir)?.is_empty();
    let (mut agent, restored) = load_agent(&run, dir, &ctx, None)?;
    let start_step = restored.step;
    let started = Instant::now();
    // Evaluations along the way are not training time.
    let eval_seconds = std::cell::Cell::new(0.0);
    let run_seconds = || restored.seconds + started.elapsed().as_secs_f64() - eval_seconds.get();
    let sampler = GoalSampler::new(&train_data, run.agent.sampler()).map_err(anyhow::Error::msg)?;
    let val_sampler = GoalSampler::new(&val_data, run.agent.sampler()).map_err(anyhow::Error::msg)?;
    let preset = &run.preset;
    let metrics_path = dir.join("metrics.jsonl");
    let mut rows = truncate_metrics(&metrics_path, resumed.then_some(start_step))?;
    let mut metrics_file = std::fs::OpenOptions::new().create(true).append(true).open(&metrics_path)?;
    // Whole-dataset stages (QPHIL's tokenizer and planner); a restored agent skips the fitting.
    let progress = |line: &str| {
        if show_progress {
            eprintln!("{line}");
        }
    };
    let prepared = agent
        .prepare(&train_data, Some(&val_data), derive_seed(run.seed, streams::PREPARE), &progress)
        .context("preparing the agent on the training data")?;
    if !prepared.is_empty() {
        let mut stage_steps: BTreeMap<String, u64> = BTreeMap::new();
        for (stage, metrics) in prepared {
            let step = stage_steps.entry(stage.clone()).or_default();
            *step += 1;
            let row = MetricsRow { step: *step, split: format!("{PREPARE_SPLIT}{stage}"), metrics: metrics.into_iter().collect() };
            writeln!(metrics_file, "{}", serde_json::to_string(&row)?)?;
            rows.push(row);
        }
        metrics_file.flush()?;
        // The fitted stages are kept even if the run is killed before its first update
        // checkpoint.
        save_checkpoint(dir, agent.as_ref(), run.agent.name(), start_step, run_seconds(), &preset.eval_at)?;
    }
    let batch_seed = derive_seed(run.seed, streams::BATCHES);
    let val_seed = derive_seed(run.seed, streams::VALIDATION);

    let mut bar = Progress::new(format!("training {}", run.agent.name()), "steps", preset.train_steps, show_progress);
    bar.start_at(start_step);

    let mut batch = GoalBatch::default();
    let mut sums: BTreeMap<String, f64> = BTreeMap::new();
    let mut count = 0u64;
    let updates_started = Instant::now();
    let mut interval_start = Instant::now();
    let mut last_train = BTreeMap::new();
    let mut last_val = BTreeMap::new();
    for step in start_step..preset.train_steps {
        sampler.sample(preset.batch_size, &mut rng_from_seed(derive_seed(batch_seed, step)), &mut batch);
        let metrics = agent.update(&batch).with_context(|| format!("update at step {}", step + 1))?;
        for (k, v) in metrics {
            *sums.entry(k).or_default() += v;
        }
        count += 1;
        let done = step + 1;
        bar.inc(1);
        let mut new_rows = Vec::new();
        if done % preset.log_every == 0 || done == preset.train_steps {
            let mut means: BTreeMap<String, f64> = sums.iter().map(|(k, v)| (k.clone(), v / count as f64)).collect();
            means.insert("steps_per_second".into(), count as f64 / interval_start.elapsed().as_secs_f64());
            last_train = means.clone();
            new_rows.push(MetricsRow { step: done, split: TRAIN_SPLIT.into(), metrics: means });
            sums.clear();
            count = 0;
            interval_start = Instant::now();
        }
        if preset.eval_at.contains(&done) && done < preset.train_steps {
            let evaluated = Instant::now();
            let summary = Summary::of(&run_episodes(&spec, agent.as_mut(), preset.eval_episodes, 0, 0.0, false, &Progress::hidden())?);
            let seconds = evaluated.elapsed().as_secs_f64();
            eval_seconds.set(eval_seconds.get() + seconds);
            interval_start += evaluated.elapsed();
            let metrics = BTreeMap::from([
                ("success_rate".to_string(), summary.success_rate),
                ("episodes".to_string(), summary.episodes as f64),
                ("mean_final_distance".to_string(), summary.mean_final_distance),
                ("seconds".to_string(), seconds),
            ]);
            new_rows.push(MetricsRow { step: done, split: EVAL_SPLIT.into(), metrics });
            bar.println(&format!("step {done}: {}/{} goals reached", summary.successes, summary.episodes));
        }
        if done % preset.validate_every == 0 || done == preset.train_steps {
            val_sampler.sample(preset.batch_size, &mut rng_from_seed(derive_seed(val_seed, done)), &mut batch);
            let metrics: BTreeMap<String, f64> = agent.validate(&batch)?.into_iter().collect();
            last_val = metrics.clone();
            new_rows.push(MetricsRow { step: done, split: "val".into(), metrics });
        }
        for row in new_rows {
            writeln!(metrics_file, "{}", serde_json::to_string(&row)?)?;
            rows.push(row);
        }
        // The learning curve's steps get a checkpoint, kept, so other envs can be evaluated
        // there later (a bench's EVAL@TRAIN cells).
        // A scheduler's signal (crate::preempt) gets a checkpoint at this step too.
        let signal = crate::preempt::requested();
        if done % preset.checkpoint_every == 0 || done == preset.train_steps || preset.eval_at.contains(&done) || signal.is_some() {
            metrics_file.flush()?;
            save_checkpoint(dir, agent.as_ref(), run.agent.name(), done, run_seconds(), &preset.eval_at)?;
        }
        if let Some(signal) = signal.filter(|_| done < preset.train_steps) {
            bar.finish();
            return Err(crate::preempt::Preempted { signal, step: Some(done) }.into());
        }
    }
    bar.finish();
    let seconds = started.elapsed().as_secs_f64();
    let update_seconds = updates_started.elapsed().as_secs_f64() - eval_seconds.get();
    let trained = preset.train_steps.saturating_sub(start_step);
    write_curves(dir, &run, &serde_json::to_string_pretty(&spec)?, &rows)?;
    Ok(TrainReport {
        run: dir.to_path_buf(),
        agent: run.agent.name().to_string(),
        env: run.env.clone(),
        steps: preset.train_steps,
        resumed_from: start_step,
        seconds,
        total_seconds: run_seconds(),
        steps_per_second: if update_seconds > 0.0 { trained as f64 / update_seconds } else { 0.0 },
        final_metrics: last_train,
        final_validation: last_val,
    })
}

/// `train.rrd`: every metric as a curve over the training step, sent in one batch per curve.
fn write_curves(dir: &Path, run: &RunFile, spec_json: &str, rows: &[MetricsRow]) -> Result<()> {
    let recorder = Recorder::create(&dir.join("train.rrd"), "waymark-train", spec_json)?;
    recorder.log_document("run/config", &serde_json::to_string_pretty(run)?)?;
    let mut curves: BTreeMap<String, (Vec<i64>, Vec<f64>)> = BTreeMap::new();
    for row in rows {
        for (k, v) in &row.metrics {
            let curve = curves.entry(format!("{}/{k}", row.split)).or_default();
            curve.0.push(row.step as i64);
            curve.1.push(*v);
        }
    }
    for (name, (steps, values)) in &curves {
        recorder.log_curve(&format!("curves/{name}"), steps, values)?;
    }
    recorder.send_layout(Layout::Training(&curves.keys().cloned().collect::<Vec<_>>()))?;
    recorder.finish()
}
