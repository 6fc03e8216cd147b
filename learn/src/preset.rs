//! Training budgets as data: `smoke` (seconds, for tests), `quick` (30k steps at the paper's
//! sizes: minutes for the BC agents on two cores, hours for the value-based ones), `paper`
//! (the reference's 1M steps at batch 1024 with the paper's network sizes), `demo-point` and
//! `demo-ant` (the README demo's two benches).
//! `waymark presets show NAME` prints one; `--preset FILE.toml` reads a user's.

use serde::{Deserialize, Serialize};

use crate::agent::{AgentConfig, AgentError, config_from_json};

/// One training and evaluation budget.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Preset {
    pub name: String,
    pub description: String,
    /// Gradient steps.
    pub train_steps: u64,
    pub batch_size: usize,
    /// Steps between metric rows (averages over the interval).
    pub log_every: u64,
    /// Steps between validation losses on the `-val` dataset.
    pub validate_every: u64,
    /// Steps between checkpoints (a killed run resumes from the last one).
    pub checkpoint_every: u64,
    /// Evaluation episodes per run (cycled over the env's tasks).
    pub eval_episodes: usize,
    /// Update counts below `train_steps` at which training also evaluates the agent
    /// (`eval_episodes` episodes under the protocol): the learning curve, as `eval` rows in
    /// `metrics.jsonl`, `curves/eval/*` in `train.rrd` and a budget column in bench tables.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub eval_at: Vec<u64>,
    /// Hidden widths of actors; `None` keeps the agent's defaults.
    pub actor_hidden: Option<Vec<usize>>,
    /// Hidden widths of value/critic/representation nets; `None` keeps the defaults.
    pub value_hidden: Option<Vec<usize>>,
    /// The dataset collected when none is given.
    pub dataset: PresetDataset,
    /// Agent settings of this budget, `[agents.NAME]` tables merged into the configs of that
    /// agent type or name (QPHIL's tokenizer and planner epochs).
    #[serde(default)]
    pub agents: toml::Table,
}

/// The most updates a preset may ask for (100 times the paper's).
pub const MAX_TRAIN_STEPS: u64 = 100_000_000;
/// The largest batch a preset may ask for.
pub const MAX_BATCH_SIZE: usize = 65_536;
/// The most evaluation episodes one evaluation runs (presets, `eval --episodes`).
pub const MAX_EPISODES: usize = 100_000;

/// Size of the dataset a preset collects.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PresetDataset {
    pub episodes: usize,
    pub steps: usize,
}

/// The built-in presets, as TOML text (what `waymark presets show` prints).
pub const BUILTIN: [(&str, &str); 5] = [
    ("smoke", include_str!("../presets/smoke.toml")),
    ("quick", include_str!("../presets/quick.toml")),
    ("paper", include_str!("../presets/paper.toml")),
    ("demo-point", include_str!("../presets/demo-point.toml")),
    ("demo-ant", include_str!("../presets/demo-ant.toml")),
];

impl Preset {
    /// A built-in preset by name, or a preset file (`.toml`).
    pub fn load(name_or_path: &str) -> Result<Preset, String> {
        let (text, origin) = match BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
            Some((_, text)) => (text.to_string(), format!("built-in preset {name_or_path}")),
            None if name_or_path.ends_with(".toml") => {
                (std::fs::read_to_string(name_or_path).map_err(|e| format!("{name_or_path}: {e}"))?, name_or_path.to_string())
            }
            None => {
                let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
                return Err(format!("unknown preset {name_or_path:?}; built-in: {}, or a .toml file", names.join(", ")));
            }
        };
        let preset: Preset = toml::from_str(&text).map_err(|e| format!("{origin}: {e}"))?;
        preset.validate().map_err(|e| format!("{origin}: {e}"))?;
        Ok(preset)
    }

    /// Overwrites the hidden widths of an agent's actors and value-type networks (values,
    /// critics, representations) with the preset's, where the preset names them.
    pub fn set_sizes<'a>(&self, actors: impl IntoIterator<Item = &'a mut Vec<usize>>, values: impl IntoIterator<Item = &'a mut Vec<usize>>) {
        for (widths, preset) in [(actors.into_iter().collect::<Vec<_>>(), &self.actor_hidden), (values.into_iter().collect(), &self.value_hidden)] {
            if let Some(hidden) = preset {
                for w in widths {
                    w.clone_from(hidden);
                }
            }
        }
    }

    fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("train_steps", self.train_steps),
            ("log_every", self.log_every),
            ("validate_every", self.validate_every),
            ("checkpoint_every", self.checkpoint_every),
        ] {
            if v == 0 {
                return Err(format!("{name} must be at least 1"));
            }
        }
        if self.batch_size == 0 || self.eval_episodes == 0 || self.dataset.episodes == 0 || self.dataset.steps == 0 {
            return Err("batch_size, eval_episodes and the dataset size must be at least 1".into());
        }
        if self.train_steps > MAX_TRAIN_STEPS || self.batch_size > MAX_BATCH_SIZE || self.eval_episodes > MAX_EPISODES {
            return Err(format!(
                "train_steps, batch_size and eval_episodes are at most {MAX_TRAIN_STEPS}, {MAX_BATCH_SIZE} and {MAX_EPISODES} (the paper: 1000000, 1024, 50)"
            ));
        }
        if !self.eval_at.windows(2).all(|w| w[0] < w[1]) || self.eval_at.iter().any(|&s| s == 0 || s >= self.train_steps) {
            return Err(format!(
                "eval_at {:?} must be increasing update counts between 1 and train_steps - 1 ({})",
                self.eval_at,
                self.train_steps - 1
            ));
        }
        Ok(())
    }
}

/// Per-maze agent settings, `[MAZE.AGENT]` tables merged into agent configs
/// ([`apply_maze_settings`]).
pub const MAZE_SETTINGS: &str = include_str!("../presets/mazes.toml");

/// Merges `patch` into `base`: objects key by key, anything else replaced.
fn merge(base: &mut serde_json::Value, patch: &serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(base), serde_json::Value::Object(patch)) => {
            for (key, value) in patch {
                merge(base.entry(key.clone()).or_insert(serde_json::Value::Null), value);
            }
        }
        (base, patch) => *base = patch.clone(),
    }
}

/// `config` with the [`MAZE_SETTINGS`] for `maze` merged in, and whether there were any.
pub fn apply_maze_settings(config: Box<dyn AgentConfig>, maze: &str) -> Result<(Box<dyn AgentConfig>, bool), AgentError> {
    let table: toml::Table = toml::from_str(MAZE_SETTINGS).map_err(|e| AgentError::Invalid(format!("presets/mazes.toml: {e}")))?;
    match table.get(maze).and_then(toml::Value::as_table) {
        Some(agents) => apply_agent_tables(config, agents, &format!("presets/mazes.toml [{maze}]")),
        None => Ok((config, false)),
    }
}

/// `config` with a preset's `[agents.*]` tables merged in, and whether there were any.
pub fn apply_preset_settings(config: Box<dyn AgentConfig>, preset: &Preset) -> Result<(Box<dyn AgentConfig>, bool), AgentError> {
    apply_agent_tables(config, &preset.agents, &format!("preset {} [agents]", preset.name))
}

/// Merges `tables[name]` into `config`, or `tables[type]` when there is no table for its name:
/// `[ultra.hgcbc]` is HGCBC's own (it is a `hiql` config that must not take HIQL's k), while
/// `qphil-noaug` without a table of its own takes `[medium.qphil]`. A setting the agent does
/// not have is an error (the configs deny unknown fields).
fn apply_agent_tables(config: Box<dyn AgentConfig>, tables: &toml::Table, origin: &str) -> Result<(Box<dyn AgentConfig>, bool), AgentError> {
    let mut json = serde_json::to_value(&config).map_err(|e| AgentError::Invalid(e.to_string()))?;
    let kind = json.get("type").and_then(serde_json::Value::as_str).unwrap_or_default().to_string();
    let Some((key, patch)) = [config.name(), kind.as_str()].into_iter().find_map(|key| tables.get(key).map(|patch| (key, patch))) else {
        return Ok((config, false));
    };
    let patch = serde_json::to_value(patch).map_err(|e| AgentError::Invalid(format!("{origin}: {e}")))?;
    merge(&mut json, &patch);
    let merged = config_from_json(json).map_err(|e| AgentError::Invalid(format!("{origin} [{key}]: {e}")))?;
    Ok((merged, true))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_presets_parse_and_scale_up() {
        let [smoke, quick, paper, _, _] = ["smoke", "quick", "paper", "demo-point", "demo-ant"].map(|n| Preset::load(n).unwrap());
        assert!(smoke.train_steps < quick.train_steps && quick.train_steps < paper.train_steps);
        assert_eq!((paper.train_steps, paper.batch_size), (1_000_000, 1024));
        assert_eq!((paper.actor_hidden.clone(), paper.value_hidden.clone()), (None, None));
        assert!(Preset::load("huge").unwrap_err().contains("smoke, quick, paper"));
    }
}
