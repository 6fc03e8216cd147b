//! The plan: which (agent, env, seed) cells a bench runs, parsed from the command line, and the
//! config changes (`--set`) its agents get, some of which may be sweep axes.

use std::collections::{BTreeSet, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use serde::{Deserialize, Serialize};
use waymark_base::atomic::write_atomic;

use super::*;

/// Splits a comma-separated list such as `"gcbc, hiql"` into trimmed items, in order.
///
/// Errors on an empty list, an empty item (`"a,,b"`, a trailing comma) and an item listed twice.
pub fn parse_list(s: &str) -> Result<Vec<String>> {
    ensure!(!s.trim().is_empty(), "the list is empty; give comma-separated names, e.g. `gcbc,hiql`");
    let mut items: Vec<String> = Vec::new();
    for (k, item) in s.split(',').enumerate() {
        let item = item.trim();
        ensure!(!item.is_empty(), "item {} of `{s}` is empty; give comma-separated names, e.g. `gcbc,hiql`", k + 1);
        ensure!(!items.iter().any(|i| i == item), "`{item}` is listed twice in `{s}`");
        items.push(item.to_string());
    }
    Ok(items)
}

/// Parses a seed list: comma-separated items, each a seed (`3`), a half-open range (`0..8` =
/// 0 to 7) or an inclusive range (`0..=7`), e.g. `"0..8"`, `"3"`, `"0,2,5"`, `"0..4,10..=12"`.
///
/// Seeds keep the order given. Errors on an empty list or item, an empty range (`3..3`), a
/// reversed one (`8..0`), a seed given twice and more than [`MAX_SEEDS`] seeds.
pub fn parse_seeds(s: &str) -> Result<Vec<u64>> {
    let spec = s.trim();
    ensure!(!spec.is_empty(), "no seeds given; write e.g. `0..8` (seeds 0 to 7), `0..=7`, `3` or `0,2,5`");
    let mut seeds = Vec::new();
    let mut seen = BTreeSet::new();
    for (k, item) in spec.split(',').enumerate() {
        let item = item.trim();
        ensure!(!item.is_empty(), "item {} of the seed list `{spec}` is empty", k + 1);
        let (start, end_inclusive) = if let Some((a, b)) = item.split_once("..=") {
            let (a, b) = (parse_seed(a, item)?, parse_seed(b, item)?);
            ensure!(a <= b, "the seed range `{item}` is reversed: it starts after it ends; write `{b}..={a}`");
            (a, b)
        } else if let Some((a, b)) = item.split_once("..") {
            let (a, b) = (parse_seed(a, item)?, parse_seed(b, item)?);
            ensure!(a != b, "the seed range `{item}` is empty: `a..b` runs from a to b - 1; write `{a}` for seed {a} alone");
            ensure!(a < b, "the seed range `{item}` is reversed: it starts after it ends; write `{b}..{a}`");
            (a, b - 1)
        } else {
            let seed = parse_seed(item, item)?;
            (seed, seed)
        };
        let len = u128::from(end_inclusive - start) + 1;
        ensure!(seeds.len() as u128 + len <= MAX_SEEDS as u128, "the seed list `{spec}` has more than {MAX_SEEDS} seeds");
        for seed in start..=end_inclusive {
            ensure!(seen.insert(seed), "seed {seed} appears twice in the seed list `{spec}`");
            seeds.push(seed);
        }
    }
    Ok(seeds)
}

fn parse_seed(s: &str, item: &str) -> Result<u64> {
    let s = s.trim();
    ensure!(!s.is_empty(), "the seed range `{item}` lacks a bound; write e.g. `0..8`");
    s.parse().map_err(|_| anyhow::anyhow!("`{s}` in `{item}` is not a seed: seeds are integers from 0 to {}", u64::MAX))
}

/// Checks that `name` (an agent or env id) is usable in a cell file name and in CSV: ASCII
/// letters, digits, `_`, `-`, `.`, `:` and `/` (the characters of env ids), not empty.
pub(super) fn check_name(what: &str, name: &str) -> Result<()> {
    ensure!(!name.is_empty(), "an empty {what} name");
    if what == "env"
        && let Some((eval, train)) = name.split_once(TRAINED_ON)
    {
        ensure!(
            !eval.is_empty() && !train.is_empty() && !train.contains(TRAINED_ON),
            "env `{name}`: write `EVAL{TRAINED_ON}TRAIN`, one env evaluated on and one trained on"
        );
        ensure!(eval != train, "env `{name}` evaluates where it trains; write `{train}` alone");
        check_name(what, eval)?;
        return check_name(what, train);
    }
    if let Some((column, c)) = name.chars().enumerate().find(|(_, c)| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.' | ':' | '/'))) {
        bail!("{what} `{name}` has {c:?} at column {}; names use ASCII letters, digits, '_', '-', '.', ':' and '/'", column + 1);
    }
    Ok(())
}

/// Checks a column label ([`Column::label`]): an agent name, followed, in a sweep, by
/// `[path=value,...]` made of what [`Setting`]s allow.
pub(super) fn check_label(label: &str) -> Result<()> {
    let Some((agent, swept)) = label.split_once('[') else { return check_name("agent", label) };
    check_name("agent", agent)?;
    let inner = swept.strip_suffix(']').ok_or_else(|| anyhow::anyhow!("agent column `{label}` lacks its closing `]`"))?;
    ensure!(inner.contains('='), "agent column `{label}`: write `agent[path=value,...]`");
    if let Some(c) = inner.chars().find(|c| c.is_whitespace() || c.is_control() || matches!(c, '|' | '%')) {
        bail!("agent column `{label}` has {c:?}, which a column label cannot hold");
    }
    Ok(())
}

/// `name` as a part of a cell file name: every character but ASCII letters, digits, `-`, `.`,
/// `@` and `_` percent-encoded (`/` → `%2F`, `:` → `%3A`, a sweep column's `[`, `=`, `]`), and `_`
/// → `%5F` where it would start or end the part or follow another `_`. The result never
/// contains `__`, nor starts or ends with `_`, so `<agent>__<env>__seed<S>` splits one way
/// only; names and labels hold no `%`, so two of them never map to one part.
fn file_part(name: &str) -> String {
    let last = name.chars().count().saturating_sub(1);
    let mut out = String::with_capacity(name.len());
    for (k, c) in name.chars().enumerate() {
        match c {
            '_' if k == 0 || k == last || out.ends_with('_') => out.push_str("%5F"),
            c if c.is_ascii_alphanumeric() || matches!(c, '-' | '.' | '@' | '_') => out.push(c),
            c => {
                let mut bytes = [0; 4];
                for byte in c.encode_utf8(&mut bytes).bytes() {
                    out.push_str(&format!("%{byte:02X}"));
                }
            }
        }
    }
    out
}

/// The most values one sweep axis may list.
pub const MAX_SWEEP_VALUES: usize = 64;
/// The most agent columns the sweep axes may make together.
pub const MAX_COLUMNS: usize = 256;

/// One `--set PATH=VALUE` of a bench: a change to every agent's config (after the maze and
/// budget settings, as `train --set`), or, with several comma-separated values
/// (`--set low_temperature=1,3`), a sweep axis: every agent once per value, each in its own
/// column and cells.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Setting {
    /// The config field, dotted for nested tables (`sampler.actor_p_randomgoal`).
    pub path: String,
    /// Its values, in column order; JSON where they parse as JSON, else strings.
    pub values: Vec<String>,
}

impl Setting {
    /// Parses `PATH=VALUE[,VALUE...]`. Values split at commas outside brackets and braces, so
    /// a JSON list (`hidden=[512,512]`) is one value and `hidden=[256,256],[512,512]` two.
    pub fn parse(spec: &str) -> Result<Setting> {
        let (path, values) = spec.split_once('=').ok_or_else(|| anyhow::anyhow!("--set {spec}: write PATH=VALUE or PATH=V1,V2,..."))?;
        let path = path.trim();
        ensure!(!path.is_empty(), "--set {spec}: the field path is empty");
        let mut items = Vec::new();
        let (mut depth, mut start) = (0i32, 0);
        for (k, c) in values.char_indices() {
            match c {
                '[' | '{' => depth += 1,
                ']' | '}' => depth -= 1,
                ',' if depth == 0 => {
                    items.push(values[start..k].trim().to_string());
                    start = k + 1;
                }
                _ => {}
            }
        }
        items.push(values[start..].trim().to_string());
        let setting = Setting { path: path.to_string(), values: items };
        setting.check().with_context(|| format!("--set {spec}"))?;
        Ok(setting)
    }

    fn check(&self) -> Result<()> {
        if let Some(c) = self.path.chars().find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '_' | '.'))) {
            bail!("the field path `{}` has {c:?}; paths are field names joined by `.`", self.path);
        }
        ensure!(self.values.len() <= MAX_SWEEP_VALUES, "{} values; a sweep axis takes at most {MAX_SWEEP_VALUES}", self.values.len());
        let mut seen = BTreeSet::new();
        for value in &self.values {
            ensure!(!value.is_empty(), "a value is empty (a stray comma?)");
            if let Some(c) = value.chars().find(|c| c.is_whitespace() || c.is_control() || matches!(c, '|' | '%')) {
                bail!("the value `{value}` has {c:?}, which a table column cannot show; values are JSON or plain words");
            }
            ensure!(seen.insert(value), "the value `{value}` is listed twice");
        }
        Ok(())
    }

    /// Whether the setting is a sweep axis (several values) rather than one change for all.
    pub fn is_axis(&self) -> bool {
        self.values.len() > 1
    }
}

/// One column of a bench: an agent with its config changes, one value of every sweep axis.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Column {
    /// What the table, the cells and the run directories call it: the agent's name, followed
    /// by `[path=value,...]` with the column's value of each sweep axis when the plan has any.
    pub label: String,
    /// The agent's name (`waymark agents`).
    pub agent: String,
    /// `PATH=VALUE` changes for `train --set`: the fixed settings and the column's axis values.
    pub overrides: Vec<String>,
}

/// The (evaluation, training) envs of an `--envs` entry: `ENV` is both, `EVAL@TRAIN` two.
pub fn envs_of(entry: &str) -> (&str, &str) {
    entry.split_once(TRAINED_ON).unwrap_or((entry, entry))
}

/// One cell of the matrix: an agent trained and evaluated on an env with a seed.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    /// The agent's column label ([`Column::label`]): its name as given to `--agents`, with its
    /// sweep values when the plan sweeps.
    pub agent: String,
    /// Env id, as given to `--envs`: `ENV`, or `EVAL@TRAIN` for an agent trained on `TRAIN`
    /// (and its dataset) and evaluated on `EVAL`.
    pub env: String,
    /// Training and evaluation seed.
    pub seed: u64,
}

impl Cell {
    /// The env the agent trains on (and whose dataset it reads).
    pub fn train_env(&self) -> &str {
        envs_of(&self.env).1
    }

    /// The env the agent is evaluated on.
    pub fn eval_env(&self) -> &str {
        envs_of(&self.env).0
    }

    /// Name of the cell's run directory, `<agent>__<train env>__seed<S>`: cells that differ
    /// only in where they are evaluated share one training run.
    pub fn run_name(&self) -> String {
        format!("{}__{}__seed{}", file_part(&self.agent), file_part(self.train_env()), self.seed)
    }

    /// The cell's run directory in the out dir `dir`: `dir/runs/<run_name>`.
    pub fn run_dir(&self, dir: &Path) -> PathBuf {
        dir.join("runs").join(self.run_name())
    }

    /// The cell's file name, `<agent>__<env>__seed<S>.json` (see the module doc for escaping).
    pub fn file_name(&self) -> String {
        format!("{}__{}__seed{}.json", file_part(&self.agent), file_part(&self.env), self.seed)
    }

    /// Where the cell's result lives in the out dir `dir`: `dir/cells/<file_name>`.
    pub fn path(&self, dir: &Path) -> PathBuf {
        dir.join(CELLS_DIR).join(self.file_name())
    }
}

impl fmt::Display for Cell {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} on {} seed {}", self.agent, self.env, self.seed)
    }
}

/// The intended matrix of one `waymark bench`: every agent on every env with every seed, all
/// with one training preset. Saved as `DIR/plan.json`.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Plan {
    /// Agent names, in column order.
    pub agents: Vec<String>,
    /// Env ids, in row order.
    pub envs: Vec<String>,
    /// Seeds, in the order given.
    pub seeds: Vec<u64>,
    /// Name of the training preset every cell uses.
    pub preset: String,
    /// `--set` changes to every agent's config; those with several values are sweep axes.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sets: Vec<Setting>,
}

impl Plan {
    /// A checked plan: agents, envs and seeds non-empty and without duplicates, names made of
    /// the characters of env ids (see [`Cell::file_name`]), preset not empty.
    pub fn new(agents: Vec<String>, envs: Vec<String>, seeds: Vec<u64>, preset: impl Into<String>) -> Result<Plan> {
        let plan = Plan { agents, envs, seeds, preset: preset.into(), sets: Vec::new() };
        plan.check()?;
        Ok(plan)
    }

    /// The plan with `sets` as its `--set` changes (checked: one setting per field, at most
    /// [`MAX_COLUMNS`] columns).
    pub fn with_sets(self, sets: Vec<Setting>) -> Result<Plan> {
        let plan = Plan { sets, ..self };
        plan.check()?;
        Ok(plan)
    }

    /// The columns, agents outer and the sweep axes' values inner (the first axis outermost);
    /// without axes, one column per agent, labelled with its name.
    pub fn columns(&self) -> Vec<Column> {
        let fixed: Vec<String> = self.sets.iter().filter(|s| !s.is_axis()).map(|s| format!("{}={}", s.path, s.values[0])).collect();
        let axes: Vec<&Setting> = self.sets.iter().filter(|s| s.is_axis()).collect();
        // Every combination of one value per axis, in order.
        let mut combinations: Vec<Vec<(&str, &str)>> = vec![Vec::new()];
        for axis in &axes {
            combinations = combinations
                .into_iter()
                .flat_map(|combination| {
                    axis.values.iter().map(move |value| {
                        let mut next = combination.clone();
                        next.push((axis.path.as_str(), value.as_str()));
                        next
                    })
                })
                .collect();
        }
        let mut columns = Vec::with_capacity(self.agents.len() * combinations.len());
        for agent in &self.agents {
            for combination in &combinations {
                let swept: Vec<String> = combination.iter().map(|(path, value)| format!("{path}={value}")).collect();
                let label = if axes.is_empty() { agent.clone() } else { format!("{agent}[{}]", swept.join(",")) };
                let overrides = fixed.iter().chain(&swept).cloned().collect();
                columns.push(Column { label, agent: agent.clone(), overrides });
            }
        }
        columns
    }

    fn check(&self) -> Result<()> {
        for (what, names) in [("agent", &self.agents), ("env", &self.envs)] {
            ensure!(!names.is_empty(), "the plan has no {what}s");
            let mut seen = BTreeSet::new();
            for name in names {
                check_name(what, name)?;
                ensure!(seen.insert(name), "{what} `{name}` is listed twice");
            }
        }
        ensure!(!self.seeds.is_empty(), "the plan has no seeds");
        let mut seen = BTreeSet::new();
        for seed in &self.seeds {
            ensure!(seen.insert(seed), "seed {seed} is listed twice");
        }
        ensure!(!self.preset.trim().is_empty(), "the plan has an empty preset name");
        let mut paths = BTreeSet::new();
        let mut columns = self.agents.len();
        for setting in &self.sets {
            setting.check().with_context(|| format!("--set {}", setting.path))?;
            ensure!(paths.insert(&setting.path), "`{}` is set twice; give one --set per field", setting.path);
            columns = columns.saturating_mul(setting.values.len());
        }
        ensure!(columns <= MAX_COLUMNS, "the agents and sweep axes make {columns} columns; a bench takes at most {MAX_COLUMNS}");
        Ok(())
    }

    /// Every cell, columns outer (agents, then their sweep values), then envs, then seeds.
    pub fn cells(&self) -> Vec<Cell> {
        let columns = self.columns();
        let mut cells = Vec::with_capacity(columns.len() * self.envs.len() * self.seeds.len());
        for column in &columns {
            for env in &self.envs {
                for &seed in &self.seeds {
                    cells.push(Cell { agent: column.label.clone(), env: env.clone(), seed });
                }
            }
        }
        cells
    }

    /// The cells `shard` owns (see [`Shard::owns`]). Shards are dealt training runs, not
    /// cells: the position that decides is the cell's run's among the plan's distinct runs, so
    /// every cell of one run (`ENV` and `EVAL@ENV`) is in one shard and no two shards ever
    /// train the same run. The cells come run by run (runs in plan order, a run's cells in plan
    /// order), so a run's evaluations follow its training and a bench stopped between runs
    /// leaves no trained run with cells still to evaluate.
    pub fn shard_cells(&self, shard: Shard) -> Vec<Cell> {
        let mut runs: HashMap<String, usize> = HashMap::new();
        let mut owned: Vec<(usize, Cell)> = self
            .cells()
            .into_iter()
            .map(|cell| {
                let next = runs.len();
                (*runs.entry(cell.run_name()).or_insert(next), cell)
            })
            .filter(|(run, _)| shard.owns(*run))
            .collect();
        owned.sort_by_key(|(run, _)| *run); // stable: a run's cells keep their plan order
        owned.into_iter().map(|(_, cell)| cell).collect()
    }

    /// Whether `cell` is one of this plan's cells.
    pub fn contains(&self, cell: &Cell) -> bool {
        self.columns().iter().any(|c| c.label == cell.agent) && self.envs.contains(&cell.env) && self.seeds.contains(&cell.seed)
    }

    /// Writes `dir/plan.json` atomically, replacing any plan there.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let path = dir.join(PLAN_FILE);
        let mut json = serde_json::to_string_pretty(self)?;
        json.push('\n');
        write_atomic(&path, json.as_bytes()).with_context(|| format!("writing {}", path.display()))
    }

    /// Reads and checks `dir/plan.json`.
    pub fn load(dir: &Path) -> Result<Plan> {
        let path = dir.join(PLAN_FILE);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {} (is {} a `waymark bench` out dir?)", path.display(), dir.display()))?;
        let plan: Plan = serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        plan.check().with_context(|| format!("checking {}", path.display()))?;
        Ok(plan)
    }

    /// What every shard calls before its first cell: saves the plan when `dir` has none, and
    /// otherwise errors unless the saved plan is this one, so shards of one bench (and reruns
    /// into the same out dir) agree on the matrix.
    pub fn save_or_check(&self, dir: &Path) -> Result<()> {
        let path = dir.join(PLAN_FILE);
        if !path.exists() {
            let saved = self.save(dir);
            // Several shards may race to write the same plan; losing the race is fine as long
            // as the winner wrote this plan, which the check below makes sure of.
            if saved.is_ok() || !path.exists() {
                return saved;
            }
        }
        let existing = Plan::load(dir)?;
        self.check_same(&existing, &path)
    }

    /// Errors unless `other` (read from `source`) is this plan, naming what differs.
    pub(super) fn check_same(&self, other: &Plan, source: &Path) -> Result<()> {
        if self == other {
            return Ok(());
        }
        let mut diffs = Vec::new();
        if self.preset != other.preset {
            diffs.push(format!("preset `{}` vs `{}`", self.preset, other.preset));
        }
        if self.agents != other.agents {
            diffs.push(format!("agents {} vs {}", self.agents.join(","), other.agents.join(",")));
        }
        if self.envs != other.envs {
            diffs.push(format!("envs {} vs {}", self.envs.join(","), other.envs.join(",")));
        }
        if self.seeds != other.seeds {
            diffs.push(format!("seeds {} vs {}", seed_list(&self.seeds), seed_list(&other.seeds)));
        }
        if self.sets != other.sets {
            diffs.push(format!("--set {} vs {}", set_list(&self.sets), set_list(&other.sets)));
        }
        let belongs = if self.preset != other.preset { "a different preset" } else { "a different matrix" };
        bail!(
            "{} belongs to {belongs} ({}); use another --out dir, or delete it to start over \
             (finished cells in its cells/ are kept and reused)",
            source.display(),
            diffs.join("; ")
        )
    }
}

/// The plan's settings as the `bench` command line takes them: `--set PATH=V1,V2` per setting.
pub fn set_args(plan: &Plan) -> Vec<String> {
    plan.sets.iter().flat_map(|s| ["--set".to_string(), format!("{}={}", s.path, s.values.join(","))]).collect()
}

/// The settings as `--set` arguments would give them (`none` for none).
pub fn set_list(sets: &[Setting]) -> String {
    if sets.is_empty() {
        return "none".into();
    }
    sets.iter().map(|s| format!("{}={}", s.path, s.values.join(","))).collect::<Vec<_>>().join(" ")
}

fn seed_list(seeds: &[u64]) -> String {
    seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(",")
}
