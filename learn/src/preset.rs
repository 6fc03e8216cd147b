//! Training budgets as data: `smoke` (seconds, for tests), `quick` (30k steps at the paper's
//! sizes: minutes for the BC agents on two cores, hours for the value-based ones), `paper`
//! (the reference's 1M steps at batch 1024 with the paper's network sizes), `demo-point` and
//! `demo-ant` (the README demo's two benches).
//! `waymark presets show NAME` prints one; `--preset FILE.toml` reads a user's. A file may
//! start from another preset with `base = "NAME"` or `base = "OTHER.toml"` (a path relative to
//! the file): its own keys replace the base's, and its tables (`[dataset]`, `[agents.qphil]`)
//! replace the base's key by key, so a variant states only what it changes.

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
/// The most presets one `base` chain may hold, the file itself included: a longer chain is
/// an error rather than a runaway (a cycle is reported as one before it gets there).
pub const MAX_BASE_CHAIN: usize = 8;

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
    /// A built-in preset by name, or a preset file (`.toml`), with its `base` chain resolved.
    pub fn load(name_or_path: &str) -> Result<Preset, String> {
        let (text, origin) = preset_text(name_or_path, None)?;
        let name = origin.name.clone();
        let table: toml::Table = toml::from_str(&text).map_err(|e| format!("{name}: {e}"))?;
        let preset: Preset = if table.contains_key("base") {
            let mut chain = Vec::new();
            let resolved = resolve_base(table, origin, &mut chain)?;
            let bases: Vec<&str> = chain[1..].iter().map(|o| o.name.as_str()).collect();
            serde_json::from_value(resolved).map_err(|e| format!("{name} (over {}): {e}", bases.join(" over ")))?
        } else {
            // Parsed from the text, not the table, so a wrong field keeps its line and column.
            toml::from_str(&text).map_err(|e| format!("{name}: {e}"))?
        };
        preset.validate().map_err(|e| format!("{name}: {e}"))?;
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

/// Where a preset's text came from: `name` for messages, `key` to tell two names of one file
/// apart (a cycle), `dir` for the paths its `base` names (`None` for a built-in preset).
struct PresetOrigin {
    name: String,
    key: String,
    dir: Option<std::path::PathBuf>,
}

/// The text of a built-in preset or of a `.toml` file (a relative path taken from `dir`).
fn preset_text(name_or_path: &str, dir: Option<&std::path::Path>) -> Result<(String, PresetOrigin), String> {
    if let Some((_, text)) = BUILTIN.iter().find(|(n, _)| *n == name_or_path) {
        let name = format!("built-in preset {name_or_path}");
        return Ok((text.to_string(), PresetOrigin { key: name.clone(), name, dir: None }));
    }
    if !name_or_path.ends_with(".toml") {
        let names: Vec<&str> = BUILTIN.iter().map(|(n, _)| *n).collect();
        return Err(format!("unknown preset {name_or_path:?}; built-in: {}, or a .toml file", names.join(", ")));
    }
    let path = dir.map_or_else(|| std::path::PathBuf::from(name_or_path), |d| d.join(name_or_path));
    let name = path.display().to_string();
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{name}: {e}"))?;
    let key = std::fs::canonicalize(&path).map_or_else(|_| name.clone(), |p| p.display().to_string());
    let dir = Some(path.parent().map(std::path::Path::to_path_buf).unwrap_or_default());
    Ok((text, PresetOrigin { name, key, dir }))
}

/// `table` (the preset from `origin`) over its `base` chain, as one JSON object; `chain`
/// gathers the presets read, the file itself first.
fn resolve_base(mut table: toml::Table, origin: PresetOrigin, chain: &mut Vec<PresetOrigin>) -> Result<serde_json::Value, String> {
    if let Some(first) = chain.iter().position(|o| o.key == origin.key) {
        let names: Vec<&str> = chain[first..].iter().map(|o| o.name.as_str()).collect();
        return Err(format!("preset bases form a cycle: {} -> {}", names.join(" -> "), origin.name));
    }
    if chain.len() == MAX_BASE_CHAIN {
        return Err(format!("{}: more than {MAX_BASE_CHAIN} presets in one base chain", chain[0].name));
    }
    let base = table.remove("base");
    let json = serde_json::to_value(&table).map_err(|e| format!("{}: {e}", origin.name))?;
    let dir = origin.dir.clone();
    let name = origin.name.clone();
    chain.push(origin);
    let Some(base) = base else { return Ok(json) };
    let base = base.as_str().ok_or_else(|| format!("{name}: base must be a preset name or a .toml path, not {base}"))?;
    let (text, base_origin) = preset_text(base, dir.as_deref()).map_err(|e| format!("{name}: base: {e}"))?;
    let base_table: toml::Table = toml::from_str(&text).map_err(|e| format!("{}: {e}", base_origin.name))?;
    let mut resolved = resolve_base(base_table, base_origin, chain)?;
    merge(&mut resolved, &json);
    Ok(resolved)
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

    /// A fresh directory holding `files` (name, text).
    fn preset_dir(tag: &str, files: &[(&str, &str)]) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("waymark-preset-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for (name, text) in files {
            std::fs::create_dir_all(dir.join(name).parent().unwrap()).unwrap();
            std::fs::write(dir.join(name), text).unwrap();
        }
        dir
    }

    const BASE: &str = r#"
name = "base"
description = "the base"
train_steps = 1000
batch_size = 64
log_every = 10
validate_every = 100
checkpoint_every = 100
eval_episodes = 5
eval_at = [500]
actor_hidden = [32, 32]
value_hidden = [32, 32]
[dataset]
episodes = 10
steps = 100
[agents.qphil]
tokenizer = { epochs = 3 }
planner = { epochs = 7, epochs_stitched = 2 }
"#;

    #[test]
    fn a_variant_states_only_what_it_changes() {
        let variant = "base = \"../base.toml\"\nname = \"long\"\ntrain_steps = 5000\neval_at = [500, 1000]\n[agents.qphil.planner]\nepochs = 9\n";
        let dir = preset_dir("variant", &[("base.toml", BASE), ("sub/long.toml", variant)]);
        // The base path is relative to the variant's file, not to the working directory.
        let long = Preset::load(dir.join("sub/long.toml").to_str().unwrap()).unwrap();
        let base = Preset::load(dir.join("base.toml").to_str().unwrap()).unwrap();
        assert_eq!((long.name.as_str(), long.description.as_str(), long.train_steps), ("long", "the base", 5000));
        assert_eq!((long.eval_at.clone(), long.dataset.clone(), long.batch_size), (vec![500, 1000], base.dataset.clone(), 64));
        // Tables merge key by key: the planner's epochs change, its stitched epochs and the
        // tokenizer stay the base's.
        let qphil = &long.agents["qphil"];
        assert_eq!(qphil["planner"]["epochs"].as_integer(), Some(9));
        assert_eq!(qphil["planner"]["epochs_stitched"].as_integer(), Some(2));
        assert_eq!(qphil["tokenizer"]["epochs"].as_integer(), Some(3));
        // A built-in base.
        std::fs::write(dir.join("smoke2.toml"), "base = \"smoke\"\nname = \"smoke2\"\nbatch_size = 8\n").unwrap();
        let smoke2 = Preset::load(dir.join("smoke2.toml").to_str().unwrap()).unwrap();
        let smoke = Preset::load("smoke").unwrap();
        assert_eq!(smoke2, Preset { name: "smoke2".into(), batch_size: 8, ..smoke });
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn broken_base_chains_are_clear_errors() {
        let chain: Vec<(String, String)> = (0..MAX_BASE_CHAIN).map(|i| (format!("c{i}.toml"), format!("base = \"c{}.toml\"\n", i + 1))).collect();
        let mut files: Vec<(&str, &str)> = vec![
            ("a.toml", "base = \"b.toml\"\n"),
            ("b.toml", "base = \"./a.toml\"\n"),
            ("missing.toml", "base = \"nowhere.toml\"\n"),
            ("number.toml", "base = 3\n"),
            ("unknown.toml", "base = \"base.toml\"\nbatchsize = 3\n"),
            ("invalid.toml", "base = \"base.toml\"\ntrain_steps = 0\n"),
            ("base.toml", BASE),
        ];
        files.extend(chain.iter().map(|(n, t)| (n.as_str(), t.as_str())));
        files.push(("c8.toml", BASE));
        let dir = preset_dir("broken", &files);
        let err = |name: &str| Preset::load(dir.join(name).to_str().unwrap()).unwrap_err();
        let cycle = err("a.toml");
        assert!(cycle.contains("cycle") && cycle.contains("a.toml -> ") && cycle.contains("b.toml"), "{cycle}");
        let missing = err("missing.toml");
        assert!(missing.contains("missing.toml: base: ") && missing.contains("nowhere.toml"), "{missing}");
        assert!(err("number.toml").contains("base must be a preset name or a .toml path, not 3"));
        let unknown = err("unknown.toml");
        assert!(unknown.contains("unknown field `batchsize`") && unknown.contains("unknown.toml (over "), "{unknown}");
        assert!(err("invalid.toml").contains("train_steps must be at least 1"));
        // c0 -> c1 -> ... -> c8 is nine presets, one more than a chain may hold.
        let long = err("c0.toml");
        assert!(long.contains(&format!("more than {MAX_BASE_CHAIN} presets")), "{long}");
        assert!(Preset::load(dir.join("c1.toml").to_str().unwrap()).is_ok());
        std::fs::remove_dir_all(dir).unwrap();
    }
}
