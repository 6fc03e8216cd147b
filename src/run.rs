//! A run directory: everything `train` writes and `evaluate` reads.
//!
//! | path | content |
//! |---|---|
//! | `run.json` | [`RunFile`]: agent config, env id and its full [`EnvSpec`], dataset, preset, seed |
//! | `checkpoints/step-N.safetensors` | every tensor needed to continue (the last two kept) |
//! | `metrics.jsonl` | one [`MetricsRow`] per logging interval, validation and prepare stage |
//! | `train.rrd` | the curves in rerun, once training ends |
//! | `eval*.json` | evaluation reports ([`crate::evaluate::report_file`]) |
//!
//! The run's seed is the root of one seed tree ([`streams`]): weights, batches, validation
//! batches and the whole-dataset stages each draw from their own child stream, so a resumed run
//! continues exactly where the killed one stood and no stream shifts another.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use serde::{Deserialize, Serialize};

use waymark_base::atomic::write_atomic;
use waymark_base::rng::derive_seed;
use waymark_datasets::cache::{CollectStats, cached_path, collect_or_reuse, data_dir};
use waymark_datasets::check::ensure_fits;
use waymark_datasets::settings::{COLLECTOR_VERSION, CollectSettings, D4RL_ACTION_NOISE};
use waymark_datasets::{Dataset, read_with_validation};
use waymark_envs::MazeEnvConfig;
use waymark_envs::maze::{CELL_SIZE, MazeGrid};
use waymark_learn::nn::checkpoint;
use waymark_learn::{Agent, AgentConfig, AgentContext, MazeFacts, Preset};
use waymark_registry::{EnvSpec, Registry};

use crate::progress::Progress;

/// The child streams of a run's seed: `derive_seed(run seed, stream)`.
pub mod streams {
    /// The agent's initial weights.
    pub const WEIGHTS: u64 = 0;
    /// Training batches; step `t` draws from `derive_seed(stream seed, t)`.
    pub const BATCHES: u64 = 1;
    /// Validation batches, by step likewise.
    pub const VALIDATION: u64 = 2;
    /// The agent's whole-dataset stages (QPHIL's tokenizer and planner).
    pub const PREPARE: u64 = 3;
}

/// Everything that defines a run, stored as `run.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct RunFile {
    pub agent: Box<dyn AgentConfig>,
    pub env: String,
    /// The env itself (maze, robot, tasks), so a run on a user maze evaluates without its maze
    /// file. Runs written before this field existed have none and look their id up.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spec: Option<EnvSpec>,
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

    /// The env the run trained on: its stored spec, or for older runs the registry's spec of
    /// its id.
    pub fn env_spec(&self, registry: &Registry) -> Result<EnvSpec> {
        match &self.spec {
            Some(spec) => Ok(spec.clone()),
            None => Ok(registry.spec(&self.env)?),
        }
    }

    /// The run's training and validation data, each checked against the env trained on
    /// (`config`), and whether the validation part was split off the training file (it has no
    /// `-val` twin).
    pub fn datasets(&self, config: &MazeEnvConfig) -> Result<(Dataset, Dataset, bool)> {
        let (train, val, split) = read_with_validation(&self.dataset).with_context(|| format!("loading {}", self.dataset.display()))?;
        ensure_fits(&self.dataset, &train, config)?;
        ensure_fits(&self.dataset, &val, config)?;
        Ok((train, val, split))
    }

    /// Writes `dir/run.json`, or checks that the one there is this run (a run written before
    /// specs were stored matches on everything else).
    pub fn create_or_check(&self, dir: &Path) -> Result<()> {
        let path = dir.join("run.json");
        if !path.exists() {
            return Ok(write_atomic(&path, serde_json::to_string_pretty(self)?.as_bytes())?);
        }
        let existing = RunFile::load(dir)?;
        let mut this = serde_json::to_value(self)?;
        if existing.spec.is_none() {
            this.as_object_mut().expect("a run file is an object").remove("spec");
        }
        if serde_json::to_value(&existing)? != this {
            bail!("{} holds a different run (agent, env, dataset, preset or seed differ); choose another --out", dir.display());
        }
        Ok(())
    }
}

/// The cached dataset that `preset` names for the `-play`/`-diverse`/`-navigate` env `spec`,
/// collected first when the cache lacks it.
pub fn preset_dataset(spec: &EnvSpec, preset: &Preset, show_progress: bool) -> Result<PathBuf> {
    let Some(kind) = spec.dataset else { bail!("{} names no dataset; pass --dataset FILE or use a -play/-diverse/-navigate id", spec.id) };
    let settings = CollectSettings {
        kind,
        episodes: preset.dataset.episodes,
        steps: preset.dataset.steps,
        noise: D4RL_ACTION_NOISE,
        seed: 0,
        collector_version: COLLECTOR_VERSION,
    };
    let path = cached_path(&data_dir()?, &spec.id, &settings);
    collect_with_progress(&spec.id, &spec.config, &settings, &path, false, show_progress)?;
    Ok(path)
}

/// [`collect_or_reuse`] (the cache's policy) with a progress bar, or log lines, on stderr when
/// `show_progress`.
pub fn collect_with_progress(
    env_id: &str,
    config: &MazeEnvConfig,
    settings: &CollectSettings,
    path: &Path,
    force: bool,
    show_progress: bool,
) -> Result<Option<CollectStats>> {
    let total = (settings.episodes + settings.val_episodes()) as u64;
    let bar = Progress::new(format!("collecting {env_id} {}", settings.kind.name()), "episodes", total, show_progress);
    let collected = collect_or_reuse(env_id, config, settings, path, force, &|| bar.inc(1))?;
    bar.finish();
    Ok(collected)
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
    /// The checkpoint is the run's newest (not an earlier one asked for, nor the fallback from
    /// a damaged newest).
    pub newest: bool,
}

/// The agent of `run` with the state of its last checkpoint (or of the checkpoint of `at`),
/// and where that checkpoint stands. A newest checkpoint that is damaged (a failing disk, a
/// write cut short outside waymark) gives way to the older one kept for that case, with a
/// warning on stderr.
pub fn load_agent(run: &RunFile, dir: &Path, ctx: &AgentContext, at: Option<u64>) -> Result<(Box<dyn Agent>, Restored)> {
    let steps = checkpoints(dir)?;
    let candidates: Vec<u64> = match at {
        Some(step) if steps.contains(&step) => vec![step],
        Some(step) => bail!("{} has no checkpoint of step {step} (it has {steps:?}; the preset's eval_at steps are kept)", dir.display()),
        None => steps.iter().rev().copied().collect(),
    };
    let Some((&newest, older)) = candidates.split_first() else {
        return Ok((run.agent.build(ctx)?, Restored::default()));
    };
    let (agent, mut restored) = match (restore(run, dir, ctx, newest), older.first()) {
        (Ok(loaded), _) => loaded,
        (Err(e), Some(&previous)) => {
            let loaded = restore(run, dir, ctx, previous).map_err(|_| e)?;
            eprintln!("warning: {} is damaged; using step {previous} instead", checkpoint_path(dir, newest).display());
            loaded
        }
        (Err(e), None) => return Err(e),
    };
    restored.newest = steps.last() == Some(&restored.step);
    Ok((agent, restored))
}

/// The agent of `run` restored from the checkpoint of `step`.
fn restore(run: &RunFile, dir: &Path, ctx: &AgentContext, step: u64) -> Result<(Box<dyn Agent>, Restored)> {
    let mut agent = run.agent.build(ctx)?;
    let path = checkpoint_path(dir, step);
    let (tensors, meta) = checkpoint::load(&path)?;
    agent.load_state(&tensors).with_context(|| format!("restoring checkpoint step {step} of {}", dir.display()))?;
    let stored: u64 = meta.get("step").and_then(|s| s.parse().ok()).with_context(|| format!("{} has no step", path.display()))?;
    ensure!(stored == step, "checkpoint file step-{step} says it is step {stored}");
    let seconds = match meta.get("seconds") {
        Some(s) => {
            s.parse().ok().filter(|s: &f64| s.is_finite() && *s >= 0.0).with_context(|| format!("checkpoint step-{step} has training time {s:?}"))?
        }
        None => 0.0,
    };
    Ok((agent, Restored { step, seconds, newest: false }))
}

/// Writes the checkpoint of `step`; `seconds` is the run's training time up to it. The last
/// two checkpoints are kept, and those of the steps in `keep` (the learning curve's).
pub fn save_checkpoint(dir: &Path, agent: &dyn Agent, name: &str, step: u64, seconds: f64, keep: &[u64]) -> Result<()> {
    let meta = HashMap::from([
        ("step".to_string(), step.to_string()),
        ("agent".to_string(), name.to_string()),
        ("seconds".to_string(), format!("{seconds:.3}")),
    ]);
    checkpoint::save(&checkpoint_path(dir, step), &agent.state()?, &meta)?;
    // Keep the last two: the newest, and one more in case the newest is on a failing disk.
    let steps = checkpoints(dir)?;
    for old in steps.iter().rev().skip(2).filter(|s| !keep.contains(s)) {
        std::fs::remove_file(checkpoint_path(dir, *old))?;
    }
    Ok(())
}

/// What the agent of a run with seed `run_seed` is built for: observation and action widths
/// (goals are observations) and the maze. Training and evaluation both build it here, so a
/// restored agent has the shapes it was trained with.
pub fn agent_context(obs_dim: usize, action_dim: usize, grid: &MazeGrid, run_seed: u64) -> AgentContext {
    AgentContext {
        obs_dim,
        goal_dim: obs_dim,
        action_dim,
        seed: derive_seed(run_seed, streams::WEIGHTS),
        maze: Some(MazeFacts { free_cells: grid.num_free(), extent: [CELL_SIZE * grid.cols() as f64, CELL_SIZE * grid.rows() as f64] }),
    }
}

/// One row of `metrics.jsonl`.
#[derive(Debug, Serialize, Deserialize)]
pub struct MetricsRow {
    pub step: u64,
    /// `train` (means over the interval), `val` (one validation batch), or `prepare/<stage>`.
    pub split: String,
    pub metrics: BTreeMap<String, f64>,
}

/// The rows of a run's `metrics.jsonl` (none when it has none yet); a torn last line, from a
/// run killed while writing it, is dropped.
pub fn read_metrics(path: &Path) -> Result<Vec<MetricsRow>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(text.lines().filter(|l| !l.trim().is_empty()).filter_map(|l| serde_json::from_str::<MetricsRow>(l).ok()).collect())
}
