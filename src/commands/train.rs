//! `waymark train <agent> --env <id> [--dataset F] [--preset P] [--seed S] --out RUN`: trains an
//! agent offline with periodic checkpoints and validation losses, and resumes from the last
//! checkpoint when `RUN` holds an unfinished run.
//!
//! A run directory holds `run.json` (agent config, env, dataset, preset, seed: enough to
//! rebuild everything), `checkpoints/step-N.safetensors` (every tensor needed to continue,
//! the last two kept), `metrics.jsonl` (one row per logging interval and per validation) and,
//! once training ends, `train.rrd` (the curves in rerun). Batches are drawn from an RNG seeded
//! by (run seed, step), so a resumed run continues exactly where the killed one stood.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};

use waymark::record::Recorder;
use waymark_base::atomic::write_atomic;
use waymark_base::rng::{derive_seed, rng_from_seed};
use waymark_datasets::cache::{cached_path, data_dir};
use waymark_datasets::collect::{COLLECTOR_VERSION, CollectSettings};
use waymark_datasets::npz::val_path;
use waymark_datasets::{Dataset, read_npz_with_val};
use waymark_envs::maze::{CELL_SIZE, MazeGrid};
use waymark_learn::agent::{config_from_json, config_with_overrides, default_config};
use waymark_learn::nn::checkpoint;
use waymark_learn::preset::{apply_maze_settings, apply_preset_settings};
use waymark_learn::{Agent, AgentConfig, AgentContext, GoalBatch, GoalSampler, MazeFacts, Preset};
use waymark_registry::Registry;

use super::collect::collect_or_reuse;

#[derive(Args, Clone)]
pub struct TrainArgs {
    /// Agent name (see `waymark agents`), or a `.json` config file with a `"type"` field.
    pub agent: String,
    /// Environment id; a `-play`/`-diverse`/`-navigate` id also names the dataset to collect.
    #[arg(long)]
    pub env: String,
    /// Train on this `.npz` file (its `-val` twin gives the validation loss) instead of
    /// collecting the preset's dataset.
    #[arg(long, value_name = "FILE")]
    pub dataset: Option<PathBuf>,
    /// Budget: smoke, quick, paper, or a preset `.toml` file (`waymark presets show NAME`).
    #[arg(long, default_value = "quick")]
    pub preset: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run directory; an unfinished run there is resumed.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Change one field of the agent config, after the maze and budget settings (repeatable):
    /// `--set low_temperature=1 --set sampler.actor_p_randomgoal=0.3`. `run.json` records the
    /// result, so `eval` and a resumed run use it.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub overrides: Vec<String>,
    /// Print the final report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Everything that defines a run, stored as `run.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunFile {
    pub agent: Box<dyn AgentConfig>,
    pub env: String,
    pub dataset: PathBuf,
    pub preset: Preset,
    pub seed: u64,
    pub waymark_version: String,
}

impl RunFile {
    pub fn load(dir: &Path) -> Result<RunFile> {
        let path = dir.join("run.json");
        let text = std::fs::read_to_string(&path).with_context(|| format!("{} is not a run directory (no run.json)", dir.display()))?;
        serde_json::from_str(&text).with_context(|| format!("{}: not a valid run file", path.display()))
    }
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

pub fn run(args: TrainArgs, registry: &Registry) -> Result<()> {
    let json = args.json;
    let report = train(&args, registry, !json)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let loss = |m: &BTreeMap<String, f64>| m.iter().map(|(k, v)| format!("{k} {v:.4}")).collect::<Vec<_>>().join(", ");
        println!(
            "trained {} on {} for {} steps ({:.0} steps/s{}): {}",
            report.agent,
            report.env,
            report.steps,
            report.steps_per_second,
            if report.resumed_from > 0 { format!(", resumed from step {}", report.resumed_from) } else { String::new() },
            loss(&report.final_metrics)
        );
        println!("validation: {}", loss(&report.final_validation));
        println!("run: {} (next: waymark eval {})", report.run.display(), report.run.display());
    }
    Ok(())
}

fn agent_config(arg: &str) -> Result<Box<dyn AgentConfig>> {
    if arg.ends_with(".json") {
        let text = std::fs::read_to_string(arg).with_context(|| format!("reading agent config {arg}"))?;
        let value: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{arg}: not JSON"))?;
        return Ok(config_from_json(value)?);
    }
    Ok(default_config(arg)?)
}

/// The run file for `args`: a new one, or the existing one when it matches.
fn prepare_run(args: &TrainArgs, registry: &Registry, quiet: bool) -> Result<RunFile> {
    let preset = Preset::load(&args.preset).map_err(anyhow::Error::msg)?;
    let mut agent = agent_config(&args.agent)?;
    agent.apply_preset(&preset);
    let spec = registry.spec(&args.env)?;
    // A config file is taken as written; named agents get the settings tuned for the maze.
    if !args.agent.ends_with(".json") {
        let (tuned, applied) = apply_maze_settings(agent, &spec.config.maze.name)?;
        if applied && !quiet {
            eprintln!("{}: {} settings for the {} maze (`waymark presets mazes`)", args.env, tuned.name(), spec.config.maze.name);
        }
        agent = tuned;
    }
    // The budget's own agent settings (QPHIL's stage epochs) apply to every config.
    let (mut agent, _) = apply_preset_settings(agent, &preset)?;
    if !args.overrides.is_empty() {
        agent = config_with_overrides(agent.as_ref(), &args.overrides)?;
    }
    let dataset = match &args.dataset {
        Some(path) => path.clone(),
        None => preset_dataset(&args.env, registry, &preset, quiet)?,
    };
    let run = RunFile { agent, env: args.env.clone(), dataset, preset, seed: args.seed, waymark_version: env!("CARGO_PKG_VERSION").into() };
    let run_json = args.out.join("run.json");
    if run_json.exists() {
        let existing = RunFile::load(&args.out)?;
        let same = serde_json::to_value(&existing)? == serde_json::to_value(&run)?;
        if !same {
            bail!("{} holds a different run (agent, env, dataset, preset or seed differ); choose another --out", args.out.display());
        }
    } else {
        write_atomic(&run_json, serde_json::to_string_pretty(&run)?.as_bytes())?;
    }
    Ok(run)
}

/// The cached dataset that `preset` names for the `-play`/`-diverse`/`-navigate` env `env`, collected
/// first when the cache lacks it.
pub fn preset_dataset(env: &str, registry: &Registry, preset: &Preset, quiet: bool) -> Result<PathBuf> {
    let spec = registry.spec(env)?;
    let Some(kind) = spec.dataset else { bail!("{env} names no dataset; pass --dataset FILE or use a -play/-diverse/-navigate id") };
    let settings = CollectSettings {
        kind,
        episodes: preset.dataset.episodes,
        steps: preset.dataset.steps,
        noise: 0.2,
        seed: 0,
        collector_version: COLLECTOR_VERSION,
    };
    let path = cached_path(&data_dir()?, env, &settings);
    collect_or_reuse(&spec, env, &settings, &path, false, quiet)?;
    Ok(path)
}

fn checkpoint_dir(run: &Path) -> PathBuf {
    run.join("checkpoints")
}

fn checkpoint_path(run: &Path, step: u64) -> PathBuf {
    checkpoint_dir(run).join(format!("step-{step:09}.safetensors"))
}

/// Steps of the finished checkpoints in `run`, ascending.
pub fn checkpoints(run: &Path) -> Result<Vec<u64>> {
    let dir = checkpoint_dir(run);
    if !dir.exists() {
        return Ok(Vec::new());
    }
    let mut steps = Vec::new();
    for entry in std::fs::read_dir(&dir)? {
        let name = entry?.file_name().to_string_lossy().into_owned();
        if let Some(step) = name.strip_prefix("step-").and_then(|n| n.strip_suffix(".safetensors")).and_then(|n| n.parse().ok()) {
            steps.push(step);
        }
    }
    steps.sort_unstable();
    Ok(steps)
}

/// Where a restored agent stands: the step of its checkpoint and the training seconds up to it.
#[derive(Clone, Copy, Debug, Default)]
pub struct Restored {
    pub step: u64,
    pub seconds: f64,
}

/// The agent of `run` with the state of its last checkpoint, and where that checkpoint stands.
pub fn load_agent(run: &RunFile, dir: &Path, ctx: &AgentContext) -> Result<(Box<dyn Agent>, Restored)> {
    let mut agent = run.agent.build(ctx)?;
    let Some(&step) = checkpoints(dir)?.last() else {
        return Ok((agent, Restored::default()));
    };
    let (tensors, meta) = checkpoint::load(&checkpoint_path(dir, step))?;
    agent.load_state(&tensors).with_context(|| format!("restoring checkpoint step {step} of {}", dir.display()))?;
    let stored: u64 = meta.get("step").and_then(|s| s.parse().ok()).context("checkpoint without a step")?;
    anyhow::ensure!(stored == step, "checkpoint file step-{step} says it is step {stored}");
    let seconds = match meta.get("seconds") {
        Some(s) => {
            s.parse().ok().filter(|s: &f64| s.is_finite() && *s >= 0.0).with_context(|| format!("checkpoint step-{step} has training time {s:?}"))?
        }
        None => 0.0,
    };
    Ok((agent, Restored { step, seconds }))
}

/// Writes the checkpoint of `step`; `seconds` is the run's training time up to it.
fn save_checkpoint(dir: &Path, agent: &dyn Agent, name: &str, step: u64, seconds: f64) -> Result<()> {
    let meta = HashMap::from([
        ("step".to_string(), step.to_string()),
        ("agent".to_string(), name.to_string()),
        ("seconds".to_string(), format!("{seconds:.3}")),
    ]);
    checkpoint::save(&checkpoint_path(dir, step), &agent.state()?, &meta)?;
    // Keep the last two: the newest, and one more in case the newest is on a failing disk.
    let steps = checkpoints(dir)?;
    for old in steps.iter().rev().skip(2) {
        std::fs::remove_file(checkpoint_path(dir, *old))?;
    }
    Ok(())
}

/// One row of `metrics.jsonl`.
#[derive(Debug, Serialize, Deserialize)]
pub struct MetricsRow {
    pub step: u64,
    /// `train` (means over the interval) or `val` (one validation batch).
    pub split: String,
    pub metrics: BTreeMap<String, f64>,
}

/// The split of the rows an agent's [`Agent::prepare`] stage writes (`prepare/tokenizer`, ...);
/// their `step` counts within the stage.
const PREPARE_SPLIT: &str = "prepare/";

/// Drops update rows past `step` (written after the checkpoint a resumed run restarts from),
/// or every row when the run starts afresh (`None`).
fn truncate_metrics(path: &Path, step: Option<u64>) -> Result<Vec<MetricsRow>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path)?;
    let rows: Vec<MetricsRow> = text
        .lines()
        .filter(|l| !l.trim().is_empty())
        .filter_map(|l| serde_json::from_str::<MetricsRow>(l).ok()) // a torn last line is dropped
        .filter(|r| step.is_some_and(|s| r.split.starts_with(PREPARE_SPLIT) || r.step <= s))
        .collect();
    let mut out = String::new();
    for r in &rows {
        out.push_str(&serde_json::to_string(r)?);
        out.push('\n');
    }
    write_atomic(path, out.as_bytes())?;
    Ok(rows)
}

/// What the agent is built for: the data's dimensions and the maze.
pub fn agent_context(data: &Dataset, grid: &MazeGrid, seed: u64) -> AgentContext {
    AgentContext {
        obs_dim: data.obs_dim(),
        goal_dim: data.obs_dim(),
        action_dim: data.action_dim(),
        seed: derive_seed(seed, 0),
        maze: Some(maze_facts(grid)),
    }
}

/// The maze facts agents may size themselves by.
pub fn maze_facts(grid: &MazeGrid) -> MazeFacts {
    MazeFacts { free_cells: grid.num_free(), extent: [CELL_SIZE * grid.cols() as f64, CELL_SIZE * grid.rows() as f64] }
}

/// Trains (or resumes) the run described by `args`.
pub fn train(args: &TrainArgs, registry: &Registry, show_progress: bool) -> Result<TrainReport> {
    let run = prepare_run(args, registry, !show_progress)?;
    let dir = args.out.as_path();
    let (train_data, val_data) =
        read_npz_with_val(&run.dataset).with_context(|| format!("loading {} (and {})", run.dataset.display(), val_path(&run.dataset).display()))?;
    let val_data = val_data.with_context(|| format!("{} has no -val twin for the validation loss", run.dataset.display()))?;
    let spec = registry.spec(&run.env)?;
    let ctx = agent_context(&train_data, &spec.config.maze.grid, run.seed);
    let resumed = !checkpoints(dir)?.is_empty();
    let (mut agent, restored) = load_agent(&run, dir, &ctx)?;
    let start_step = restored.step;
    let started = Instant::now();
    let run_seconds = || restored.seconds + started.elapsed().as_secs_f64();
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
    let prepared =
        agent.prepare(&train_data, Some(&val_data), derive_seed(run.seed, 3), &progress).context("preparing the agent on the training data")?;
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
        save_checkpoint(dir, agent.as_ref(), run.agent.name(), start_step, run_seconds())?;
    }
    let batch_seed = derive_seed(run.seed, 1);
    let val_seed = derive_seed(run.seed, 2);

    let bar = if show_progress { ProgressBar::new(preset.train_steps) } else { ProgressBar::hidden() };
    bar.set_style(ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} steps, {per_sec}, eta {eta}").expect("template").progress_chars("=> "));
    bar.set_message(format!("training {}", run.agent.name()));
    bar.set_position(start_step);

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
            new_rows.push(MetricsRow { step: done, split: "train".into(), metrics: means });
            sums.clear();
            count = 0;
            interval_start = Instant::now();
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
        if done % preset.checkpoint_every == 0 || done == preset.train_steps {
            metrics_file.flush()?;
            save_checkpoint(dir, agent.as_ref(), run.agent.name(), done, run_seconds())?;
        }
    }
    bar.finish_and_clear();
    let seconds = started.elapsed().as_secs_f64();
    let update_seconds = updates_started.elapsed().as_secs_f64();
    let trained = preset.train_steps.saturating_sub(start_step);
    let spec_json = serde_json::to_string_pretty(&registry.spec(&run.env)?)?;
    write_curves(dir, &run, &spec_json, &rows)?;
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
    recorder.finish()
}
