//! Issue 18's step-level check, waymark's half (`scripts/lockstep.sh` runs it with OGBench's
//! half, `scripts/lockstep.py`):
//!
//! - `lockstep update AGENT PRESET STATE BATCHES OUT [PATH=VALUE ...]`: the agent loaded from
//!   parameters another implementation wrote (STATE, a safetensors file of the agent's checkpoint
//!   names), updated on the batches it drew (BATCHES, an `.npz` of the batch fields stacked,
//!   `rows * steps` rows each, in update order); writes each update's metrics to OUT, one JSON
//!   line per update.
//! - `lockstep sample AGENT PRESET DATASET STEPS SEED OUT [PATH=VALUE ...]`: STEPS batches of
//!   waymark's sampler on DATASET, in the same `.npz` layout, for the other implementation to
//!   learn from.
//!
//! AGENT is a `waymark agents` name, PRESET a preset name or file (its network and batch sizes);
//! the settings are `train --set`'s.

use std::collections::HashMap;
use std::io::Write;

use candle_core::Tensor;
use waymark_base::rng::rng_from_seed;
use waymark_learn::agent::{AgentConfig, config_with_overrides, default_config};
use waymark_learn::{AgentContext, GoalBatch, GoalSampler, Preset};
// Linked so its agents register themselves.
use waymark_agents as _;

type Fields = HashMap<String, (Vec<f32>, usize)>;

/// Every array of the batches file, flattened, with its row width.
fn read_fields(path: &str) -> Result<Fields, String> {
    let arrays = Tensor::read_npz(path).map_err(|e| format!("reading {path}: {e}"))?;
    arrays
        .into_iter()
        .map(|(name, t)| {
            let width = t.dims().get(1).copied().unwrap_or(1);
            let values = t.flatten_all().and_then(|t| t.to_vec1::<f32>()).map_err(|e| format!("{path}: array {name}: {e}"))?;
            Ok((name, (values, width)))
        })
        .collect()
}

/// The batch fields the `.npz` files hold, by name; the last three only for hierarchical agents.
fn batch_fields(b: &mut GoalBatch) -> [(&'static str, &mut Vec<f32>); 10] {
    [
        ("observations", &mut b.observations),
        ("next_observations", &mut b.next_observations),
        ("actions", &mut b.actions),
        ("value_goals", &mut b.value_goals),
        ("actor_goals", &mut b.actor_goals),
        ("rewards", &mut b.rewards),
        ("masks", &mut b.masks),
        ("low_actor_goals", &mut b.low_actor_goals),
        ("high_actor_goals", &mut b.high_actor_goals),
        ("high_actor_targets", &mut b.high_actor_targets),
    ]
}
const REQUIRED_FIELDS: usize = 7;

/// Update `step`'s batch of `size` rows.
fn batch(fields: &Fields, step: usize, size: usize) -> Result<GoalBatch, String> {
    let mut batch = GoalBatch { size, ..GoalBatch::default() };
    for (i, (name, slot)) in batch_fields(&mut batch).into_iter().enumerate() {
        let Some((values, width)) = fields.get(name) else {
            if i < REQUIRED_FIELDS {
                return Err(format!("the batches file has no array {name}"));
            }
            continue;
        };
        let span = step * size * width..(step + 1) * size * width;
        *slot = values.get(span).ok_or_else(|| format!("array {name} ends before update {}", step + 1))?.to_vec();
    }
    Ok(batch)
}

/// The named agent's config with `settings` and the preset's sizes.
fn agent_config(agent: &str, preset: &Preset, settings: &[String]) -> Result<Box<dyn AgentConfig>, String> {
    let mut config = config_with_overrides(default_config(agent).map_err(|e| e.to_string())?.as_ref(), settings).map_err(|e| e.to_string())?;
    config.apply_preset(preset);
    Ok(config)
}

fn update(agent: &str, preset: &str, state: &str, batches: &str, out: &str, settings: &[String]) -> Result<(), String> {
    let preset = Preset::load(preset)?;
    let config = agent_config(agent, &preset, settings)?;
    let fields = read_fields(batches)?;
    let (observations, obs_dim) = &fields.get("observations").ok_or("the batches file has no observations")?;
    let action_dim = fields.get("actions").ok_or("the batches file has no actions")?.1;
    let size = preset.batch_size;
    let steps = observations.len() / obs_dim / size;
    let ctx = AgentContext { obs_dim: *obs_dim, goal_dim: *obs_dim, action_dim, seed: 0, maze: None };
    let mut learner = config.build(&ctx).map_err(|e| e.to_string())?;
    let (tensors, _) = waymark_learn::nn::checkpoint::load(state.as_ref()).map_err(|e| e.to_string())?;
    learner.load_state(&tensors).map_err(|e| e.to_string())?;
    let mut log = std::io::BufWriter::new(std::fs::File::create(out).map_err(|e| format!("{out}: {e}"))?);
    for step in 0..steps {
        let metrics = learner.update(&batch(&fields, step, size)?).map_err(|e| e.to_string())?;
        let mut line = serde_json::Map::new();
        line.insert("step".into(), (step + 1).into());
        line.extend(metrics.into_iter().map(|(k, v)| (k, v.into())));
        writeln!(log, "{}", serde_json::Value::Object(line)).map_err(|e| format!("{out}: {e}"))?;
    }
    log.flush().map_err(|e| format!("{out}: {e}"))?;
    println!("{steps} updates of {size} rows; metrics in {out}");
    Ok(())
}

fn sample(agent: &str, preset: &str, dataset: &str, steps: &str, seed: &str, out: &str, settings: &[String]) -> Result<(), String> {
    let preset = Preset::load(preset)?;
    let config = agent_config(agent, &preset, settings)?;
    let steps: usize = steps.parse().map_err(|_| format!("STEPS must be a count, not {steps}"))?;
    let seed: u64 = seed.parse().map_err(|_| format!("SEED must be an integer, not {seed}"))?;
    let data = waymark_datasets::read_dataset(dataset.as_ref()).map_err(|e| e.to_string())?;
    let sampler = GoalSampler::new(&data, config.sampler())?;
    let mut rng = rng_from_seed(seed);
    let mut stacked: Vec<(&str, Vec<f32>)> = Vec::new();
    let mut batch = GoalBatch::default();
    for _ in 0..steps {
        sampler.sample(preset.batch_size, &mut rng, &mut batch);
        let drawn = batch_fields(&mut batch).into_iter().filter(|(_, v)| !v.is_empty());
        if stacked.is_empty() {
            stacked = drawn.map(|(name, v)| (name, v.clone())).collect();
        } else {
            stacked.iter_mut().zip(drawn).for_each(|((_, all), (_, v))| all.extend_from_slice(v));
        }
    }
    let rows = steps * preset.batch_size;
    let tensors = stacked
        .into_iter()
        .map(|(name, values)| {
            let width = values.len() / rows.max(1);
            Tensor::from_vec(values, (rows, width), &candle_core::Device::Cpu).map(|t| (name, t))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    let named: Vec<(&str, &Tensor)> = tensors.iter().map(|(n, t)| (*n, t)).collect();
    Tensor::write_npz(&named, out).map_err(|e| format!("{out}: {e}"))?;
    println!("{steps} batches of {} rows from {dataset} in {out}", preset.batch_size);
    Ok(())
}

fn run(args: &[String]) -> Result<(), String> {
    match args {
        [mode, agent, preset, state, batches, out, settings @ ..] if mode == "update" => update(agent, preset, state, batches, out, settings),
        [mode, agent, preset, dataset, steps, seed, out, settings @ ..] if mode == "sample" => {
            sample(agent, preset, dataset, steps, seed, out, settings)
        }
        _ => Err("usage: lockstep update AGENT PRESET STATE BATCHES OUT [PATH=VALUE ...]\n       \
                  lockstep sample AGENT PRESET DATASET STEPS SEED OUT [PATH=VALUE ...]"
            .into()),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if let Err(e) = run(&args) {
        eprintln!("lockstep: {e}");
        std::process::exit(2);
    }
}
