//! The benchmark matrix behind `waymark bench`: which (agent, env, seed) cells to run, which
//! shard runs which cell, where finished cells live, and the paper-style table built from them.
//!
//! This module is pure bookkeeping: it knows nothing about agents or envs. The CLI trains and
//! evaluates one cell at a time and hands the outcome back as a [`CellResult`].
//!
//! # Layout of an out dir
//!
//! | path | written by | content |
//! |---|---|---|
//! | `DIR/plan.json` | every shard, before its first cell ([`Plan::save_or_check`]) | the intended matrix: agents, envs, seeds, preset |
//! | `DIR/cells/<agent>__<env>__seed<S>.json` | the shard that owns the cell ([`write_cell`]) | one [`CellResult`] |
//! | `DIR/table.md`, `table.csv`, `table.json` | [`write_table`] | the [`Table`] of the cells present |
//!
//! Every file is written atomically (`waymark_base::atomic::write_atomic`), so a killed job
//! never leaves a half-written cell: a rerun of the same command skips the finished cells
//! ([`is_finished`]) and runs the rest. In file names, `/` and `:` (env namespaces) are written
//! as `%2F` and `%3A`, and an underscore that would touch the `__` separator as `%5F`, so two
//! cells never share a file.
//!
//! # Plan, shards, merge
//!
//! A [`Plan`] lists the cells agents outer, then envs, then seeds. An env entry `EVAL@TRAIN`
//! evaluates on `EVAL` the run trained on `TRAIN` (Random-AntMaze's task cycle on the diverse
//! data); it shares the run directory `runs/<agent>__<TRAIN>__seed<S>` with a `TRAIN` entry, so
//! the run trains once. A [`Shard`] `I/N` owns the runs whose position `i` among the plan's
//! distinct runs has `i % N == I`, with all their cells: round-robin, so the slow cells (a
//! large maze, an expensive agent) spread over all shards instead of piling up in one. Without
//! `--shard`, [`Shard::from_env`] takes the shard from a Slurm job array
//! (`SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN` of `SLURM_ARRAY_TASK_COUNT`); outside an array
//! the whole plan is one shard ([`Shard::ALL`]).
//!
//! On a cluster with a shared file system every array task writes into the same out dir:
//!
//! ```text
//! #!/bin/bash
//! #SBATCH --array=0-7
//! waymark bench --agents gcbc,hiql --envs antmaze-medium-diverse-v0 --seeds 0..8 --preset quick --out runs/bench
//! # then, once: waymark bench merge runs/bench
//! ```
//!
//! The eight tasks agree on `runs/bench/plan.json` (a task started with another matrix stops
//! with an error instead of mixing two benchmarks), each runs its share of the 16 cells, and the
//! final [`merge`] reads `runs/bench/cells/` and builds the table, with `(n/8)` on entries whose
//! seeds are not all finished yet and `–` where none are. Without a shared file system, give
//! each shard its own out dir and merge them all: `merge(&[a, b, ...], out)` checks that they
//! share one plan, copies their cells into `out/cells/` and fails on two different results for
//! the same cell (identical copies are fine).
//!
//! # In code
//!
//! ```no_run
//! # fn main() -> anyhow::Result<()> {
//! use std::path::Path;
//! use waymark::matrix::{Plan, Shard, is_finished, load_table, parse_list, parse_seeds, write_table};
//! let out = Path::new("runs/bench");
//! let plan = Plan::new(parse_list("gcbc,hiql")?, parse_list("antmaze-medium-diverse-v0")?, parse_seeds("0..8")?, "quick")?;
//! plan.save_or_check(out)?;
//! let shard = Shard::from_env()?.unwrap_or(Shard::ALL); // `--shard I/N` (Shard::parse) wins over this
//! for cell in plan.shard_cells(shard) {
//!     if is_finished(out, &cell, &plan.preset)? {
//!         continue;
//!     }
//!     // train and evaluate, then `write_cell(out, &CellResult { .. })?`
//! }
//! write_table(out, &load_table(out)?)?; // `waymark bench merge` gives the final table
//! # Ok(())
//! # }
//! ```

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use anyhow::{Context, Result, bail, ensure};
use serde::{Deserialize, Serialize};
use waymark_base::atomic::write_atomic;

/// File name of the plan inside an out dir.
pub const PLAN_FILE: &str = "plan.json";
/// Folder of the cell files inside an out dir.
pub const CELLS_DIR: &str = "cells";
/// The most seeds [`parse_seeds`] accepts, so that a typo like `0..80000000` fails at once.
pub const MAX_SEEDS: usize = 100_000;
/// Separates the two envs of an `EVAL@TRAIN` entry (`random-antmaze-ultra-v0@antmaze-ultra-diverse-v0`:
/// trained on the diverse data, evaluated on the random task cycle). Env ids never contain it.
pub const TRAINED_ON: char = '@';
/// What the Markdown table shows for an entry without any finished seed.
pub const MISSING: &str = "–";

const SLURM_ID: &str = "SLURM_ARRAY_TASK_ID";
const SLURM_COUNT: &str = "SLURM_ARRAY_TASK_COUNT";
const SLURM_MIN: &str = "SLURM_ARRAY_TASK_MIN";

// ---------------------------------------------------------------------------------------------
// Parsing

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
fn check_name(what: &str, name: &str) -> Result<()> {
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

/// `name` as a part of a cell file name: `/` → `%2F`, `:` → `%3A`, and `_` → `%5F` where it
/// would start or end the part or follow another `_`. The result never contains `__`, nor starts
/// or ends with `_`, so `<agent>__<env>__seed<S>` splits one way only; names hold no `%`, so two
/// names never map to one part.
fn file_part(name: &str) -> String {
    let last = name.chars().count().saturating_sub(1);
    let mut out = String::with_capacity(name.len());
    for (k, c) in name.chars().enumerate() {
        match c {
            '/' => out.push_str("%2F"),
            ':' => out.push_str("%3A"),
            '_' if k == 0 || k == last || out.ends_with('_') => out.push_str("%5F"),
            c => out.push(c),
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Cells and the plan

/// The (evaluation, training) envs of an `--envs` entry: `ENV` is both, `EVAL@TRAIN` two.
pub fn envs_of(entry: &str) -> (&str, &str) {
    entry.split_once(TRAINED_ON).unwrap_or((entry, entry))
}

/// One cell of the matrix: an agent trained and evaluated on an env with a seed.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell {
    /// Agent name, as given to `--agents`.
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
}

impl Plan {
    /// A checked plan: agents, envs and seeds non-empty and without duplicates, names made of
    /// the characters of env ids (see [`Cell::file_name`]), preset not empty.
    pub fn new(agents: Vec<String>, envs: Vec<String>, seeds: Vec<u64>, preset: impl Into<String>) -> Result<Plan> {
        let plan = Plan { agents, envs, seeds, preset: preset.into() };
        plan.check()?;
        Ok(plan)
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
        Ok(())
    }

    /// Every cell, agents outer, then envs, then seeds.
    pub fn cells(&self) -> Vec<Cell> {
        let mut cells = Vec::with_capacity(self.agents.len() * self.envs.len() * self.seeds.len());
        for agent in &self.agents {
            for env in &self.envs {
                for &seed in &self.seeds {
                    cells.push(Cell { agent: agent.clone(), env: env.clone(), seed });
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
        self.agents.contains(&cell.agent) && self.envs.contains(&cell.env) && self.seeds.contains(&cell.seed)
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
    fn check_same(&self, other: &Plan, source: &Path) -> Result<()> {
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
        let belongs = if self.preset != other.preset { "a different preset" } else { "a different matrix" };
        bail!(
            "{} belongs to {belongs} ({}); use another --out dir, or delete it to start over \
             (finished cells in its cells/ are kept and reused)",
            source.display(),
            diffs.join("; ")
        )
    }
}

fn seed_list(seeds: &[u64]) -> String {
    seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(",")
}

// ---------------------------------------------------------------------------------------------
// Shards

/// A share of a plan's cells: shard `index` of `count` owns the cells at positions `i` with
/// `i % count == index` (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based shard index, below `count`.
    pub index: usize,
    /// Number of shards, at least 1.
    pub count: usize,
}

impl Shard {
    /// The single shard that owns every cell, `0/1`.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// A checked shard: `count >= 1` and `index < count`.
    pub fn new(index: usize, count: usize) -> Result<Shard> {
        ensure!(count >= 1, "a shard count of 0; shards are `I/N` with N >= 1, e.g. `0/4`");
        ensure!(index < count, "shard {index}/{count} does not exist: shard indices are 0-based, 0 to {}", count - 1);
        Ok(Shard { index, count })
    }

    /// Parses `"I/N"`, shard `I` (0-based) of `N`, e.g. `"0/4"` to `"3/4"`.
    pub fn parse(s: &str) -> Result<Shard> {
        let spec = s.trim();
        let Some((i, n)) = spec.split_once('/') else {
            bail!("shard `{spec}` is not of the form `I/N` (shard I of N, 0-based), e.g. `0/4`");
        };
        let number = |part: &str, what: &str| -> Result<usize> {
            part.trim()
                .parse()
                .map_err(|_| anyhow::anyhow!("the {what} `{}` of shard `{spec}` is not a non-negative integer; write e.g. `0/4`", part.trim()))
        };
        Shard::new(number(i, "index")?, number(n, "count")?)
    }

    /// The shard of a Slurm job-array task, from the process environment; see
    /// [`Shard::from_lookup`].
    pub fn from_env() -> Result<Option<Shard>> {
        Shard::from_lookup(|key| std::env::var_os(key).map(|v| v.to_string_lossy().into_owned()))
    }

    /// The shard of a Slurm job-array task, reading variables through `lookup`: index
    /// `SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN`, count `SLURM_ARRAY_TASK_COUNT`.
    ///
    /// `None` when none of the three is set (not an array task). Errors when only some are set,
    /// when one is not a number, and when they do not give a shard (`--array` with a step or a
    /// list with gaps, such as `0-7:2` or `1,4`): waymark needs a contiguous array like `0-7`.
    pub fn from_lookup(lookup: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>> {
        let vars = [SLURM_ID, SLURM_COUNT, SLURM_MIN].map(|k| (k, lookup(k)));
        if vars.iter().all(|(_, v)| v.is_none()) {
            return Ok(None);
        }
        let missing: Vec<&str> = vars.iter().filter(|(_, v)| v.is_none()).map(|(k, _)| *k).collect();
        ensure!(
            missing.is_empty(),
            "the Slurm job-array variables are incomplete: {} not set, but {} set; pass --shard I/N",
            missing.join(" and "),
            vars.iter().filter(|(_, v)| v.is_some()).map(|(k, _)| *k).collect::<Vec<_>>().join(" and ")
        );
        let [id, count, min] = vars.map(|(k, v)| {
            let v = v.unwrap_or_default();
            v.trim().parse::<usize>().map_err(|_| anyhow::anyhow!("{k}=`{v}` is not a non-negative integer; pass --shard I/N"))
        });
        let (id, count, min) = (id?, count?, min?);
        let inconsistent = |why: &str| {
            anyhow::anyhow!(
                "{SLURM_ID}={id}, {SLURM_MIN}={min} and {SLURM_COUNT}={count} do not give a shard ({why}); \
                 waymark needs a contiguous job array without a step, e.g. `#SBATCH --array=0-7`, or pass --shard I/N"
            )
        };
        ensure!(count >= 1, inconsistent("the task count is 0"));
        ensure!(id >= min, inconsistent("the task id is below the minimum"));
        let index = id - min;
        ensure!(index < count, inconsistent(&format!("index {index} is not below the task count")));
        Ok(Some(Shard { index, count }))
    }

    /// Whether the run at position `i` among the plan's distinct runs belongs to this shard
    /// (shards are dealt runs: [`Plan::shard_cells`]).
    pub fn owns(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

impl FromStr for Shard {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Shard> {
        Shard::parse(s)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

// ---------------------------------------------------------------------------------------------
// Cell results

/// The outcome of one finished cell, stored as `DIR/cells/<agent>__<env>__seed<S>.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CellResult {
    /// Agent name.
    pub agent: String,
    /// Env id.
    pub env: String,
    /// Seed.
    pub seed: u64,
    /// Training preset the cell ran with.
    pub preset: String,
    /// Overall evaluation success rate, a fraction in `[0, 1]`.
    pub success_rate: f64,
    /// Success rate per evaluation task, fractions in `[0, 1]`.
    pub per_task_success: Vec<f64>,
    /// Number of evaluation episodes.
    pub episodes: usize,
    /// Number of gradient steps trained.
    pub train_steps: usize,
    /// Wall-clock seconds of the run's training, summed over the sessions that trained it (as
    /// its checkpoints record them since 813e0d1; cells of earlier runs that a
    /// bench only resumed or re-evaluated hold the seconds that bench spent loading the run).
    pub train_seconds: f64,
    /// Wall-clock seconds of evaluation.
    pub eval_seconds: f64,
    /// The cell's training run directory (checkpoints, logs).
    pub run_dir: String,
    /// Git commit the binary that ran the cell was built from (`-dirty`: with edits), when known.
    pub commit: Option<String>,
}

impl CellResult {
    /// The cell this result belongs to.
    pub fn cell(&self) -> Cell {
        Cell { agent: self.agent.clone(), env: self.env.clone(), seed: self.seed }
    }

    /// Checks names and that rates are fractions in `[0, 1]` and times finite and non-negative.
    pub fn check(&self) -> Result<()> {
        check_name("agent", &self.agent)?;
        check_name("env", &self.env)?;
        ensure!(!self.preset.trim().is_empty(), "cell {} has an empty preset name", self.cell());
        let fraction = |x: f64| x.is_finite() && (0.0..=1.0).contains(&x);
        ensure!(fraction(self.success_rate), "cell {} has success rate {}, not in [0, 1]", self.cell(), self.success_rate);
        if let Some(x) = self.per_task_success.iter().find(|&&x| !fraction(x)) {
            bail!("cell {} has a per-task success rate {x}, not in [0, 1]", self.cell());
        }
        for (what, t) in [("training", self.train_seconds), ("evaluation", self.eval_seconds)] {
            ensure!(t.is_finite() && t >= 0.0, "cell {} has {what} time {t} s", self.cell());
        }
        Ok(())
    }
}

/// Writes `result` to `dir/cells/<agent>__<env>__seed<S>.json` atomically, after
/// [`CellResult::check`]; returns the path.
pub fn write_cell(dir: &Path, result: &CellResult) -> Result<PathBuf> {
    result.check()?;
    let path = result.cell().path(dir);
    let mut json = serde_json::to_string_pretty(result)?;
    json.push('\n');
    write_atomic(&path, json.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Reads and checks one cell file; errors when its content is not the cell its name says.
pub fn read_cell(path: &Path) -> Result<CellResult> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let result: CellResult = serde_json::from_str(&text).with_context(|| format!("parsing {} (delete it to rerun the cell)", path.display()))?;
    result.check().with_context(|| format!("checking {}", path.display()))?;
    let expected = result.cell().file_name();
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    ensure!(name == expected, "{} holds the result of {}, whose file is named {expected}; was it renamed?", path.display(), result.cell());
    Ok(result)
}

/// Every cell file in `dir/cells/` (files ending in `.json`, so not the temporary files of
/// writes in progress), sorted by file name; empty when the folder does not exist.
pub fn read_cells(dir: &Path) -> Result<Vec<(PathBuf, CellResult)>> {
    let cells_dir = dir.join(CELLS_DIR);
    if !cells_dir.exists() {
        return Ok(Vec::new());
    }
    let mut paths = Vec::new();
    for entry in std::fs::read_dir(&cells_dir).with_context(|| format!("listing {}", cells_dir.display()))? {
        let path = entry.with_context(|| format!("listing {}", cells_dir.display()))?.path();
        if path.extension().is_some_and(|e| e == "json") && path.is_file() {
            paths.push(path);
        }
    }
    paths.sort();
    paths.into_iter().map(|p| read_cell(&p).map(|r| (p, r))).collect()
}

/// Whether `cell` is finished in the out dir `dir`: its file exists and holds that cell run with
/// `preset`. Errors when the file holds a result of another preset (the out dir belongs to a
/// different preset) or cannot be read, rather than silently running the cell again.
pub fn is_finished(dir: &Path, cell: &Cell, preset: &str) -> Result<bool> {
    let path = cell.path(dir);
    if !path.exists() {
        return Ok(false);
    }
    let result = read_cell(&path)?;
    ensure!(result.cell() == *cell, "{} holds {}, not {cell}", path.display(), result.cell());
    ensure!(
        result.preset == preset,
        "{} was run with preset `{}`, not `{preset}`: the out dir {} belongs to a different preset; \
         use another --out dir",
        path.display(),
        result.preset,
        dir.display()
    );
    Ok(true)
}

// ---------------------------------------------------------------------------------------------
// Statistics and the table

/// Mean and sample standard deviation (divisor n - 1, as the papers report) of `values`; the
/// std is 0 for a single value. `None` for no values.
pub fn mean_std(values: &[f64]) -> Option<(f64, f64)> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Some((mean, 0.0));
    }
    let var = values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    Some((mean, var.sqrt()))
}

/// One seed's success in a [`TableEntry`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedSuccess {
    /// The seed.
    pub seed: u64,
    /// Its success rate in percent.
    pub success: f64,
}

/// One env × agent entry of a [`Table`]; all success numbers in percent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TableEntry {
    /// Env id (the row).
    pub env: String,
    /// Agent name (the column).
    pub agent: String,
    /// Number of finished seeds.
    pub n: usize,
    /// Number of planned seeds.
    pub planned: usize,
    /// Mean success over the finished seeds; `None` when there are none.
    pub mean: Option<f64>,
    /// Sample standard deviation over the finished seeds (0 for one); `None` when there are none.
    pub std: Option<f64>,
    /// The finished seeds' success, in plan seed order.
    pub per_seed: Vec<SeedSuccess>,
}

impl TableEntry {
    /// The Markdown text of the entry: `52.3 ± 4.1`, the mean alone for one seed (a sample std
    /// of one value says nothing), with `(n/planned)` appended when seeds are missing
    /// (`52.3 ± 4.1 (2/3)`), and [`MISSING`] when none is finished.
    pub fn render(&self) -> String {
        let (Some(mean), Some(std)) = (self.mean, self.std) else {
            return MISSING.to_string();
        };
        let spread = if self.n > 1 { format!(" ± {std:.1}") } else { String::new() };
        let missing = if self.n < self.planned { format!(" ({}/{})", self.n, self.planned) } else { String::new() };
        format!("{mean:.1}{spread}{missing}")
    }
}

/// The benchmark table: rows are envs and columns agents, both in plan order; each entry is the
/// success rate over seeds in percent, mean ± sample std.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// Training preset of every cell.
    pub preset: String,
    /// Columns, in plan order.
    pub agents: Vec<String>,
    /// Rows, in plan order.
    pub envs: Vec<String>,
    /// Planned seeds.
    pub seeds: Vec<u64>,
    /// The entries, envs outer and agents inner (row-major).
    pub entries: Vec<TableEntry>,
    /// Cells that were given but are not in the plan, left out of the table.
    pub unplanned: Vec<Cell>,
}

impl Table {
    /// Builds the table of `plan` from `results`. Cells outside the plan are left out and listed
    /// in [`Table::unplanned`]. Errors on a result of another preset and on two different results
    /// for one cell (identical duplicates count once).
    pub fn new(plan: &Plan, results: &[CellResult]) -> Result<Table> {
        let mut by_cell: HashMap<Cell, &CellResult> = HashMap::new();
        let mut unplanned = BTreeSet::new();
        for result in results {
            let cell = result.cell();
            ensure!(
                result.preset == plan.preset,
                "the result of {cell} was run with preset `{}`, but the plan's preset is `{}`",
                result.preset,
                plan.preset
            );
            if !plan.contains(&cell) {
                unplanned.insert(cell);
                continue;
            }
            if let Some(previous) = by_cell.insert(cell.clone(), result) {
                ensure!(previous == result, "two different results for {cell}");
            }
        }
        let mut entries = Vec::with_capacity(plan.envs.len() * plan.agents.len());
        for env in &plan.envs {
            for agent in &plan.agents {
                let per_seed: Vec<SeedSuccess> = plan
                    .seeds
                    .iter()
                    .filter_map(|&seed| {
                        let cell = Cell { agent: agent.clone(), env: env.clone(), seed };
                        by_cell.get(&cell).map(|r| SeedSuccess { seed, success: 100.0 * r.success_rate })
                    })
                    .collect();
                let values: Vec<f64> = per_seed.iter().map(|s| s.success).collect();
                let stats = mean_std(&values);
                entries.push(TableEntry {
                    env: env.clone(),
                    agent: agent.clone(),
                    n: per_seed.len(),
                    planned: plan.seeds.len(),
                    mean: stats.map(|s| s.0),
                    std: stats.map(|s| s.1),
                    per_seed,
                });
            }
        }
        Ok(Table {
            preset: plan.preset.clone(),
            agents: plan.agents.clone(),
            envs: plan.envs.clone(),
            seeds: plan.seeds.clone(),
            entries,
            unplanned: unplanned.into_iter().collect(),
        })
    }

    /// The entry of `env` and `agent`, if both are in the table.
    pub fn entry(&self, env: &str, agent: &str) -> Option<&TableEntry> {
        self.entries.iter().find(|e| e.env == env && e.agent == agent)
    }

    /// Whether every planned cell is finished.
    pub fn is_complete(&self) -> bool {
        self.entries.iter().all(|e| e.n == e.planned)
    }

    /// Number of finished cells and of planned cells.
    pub fn progress(&self) -> (usize, usize) {
        self.entries.iter().fold((0, 0), |(n, p), e| (n + e.n, p + e.planned))
    }

    /// The paper-style Markdown table, `| env | gcbc | hiql |`, then a caption line saying what
    /// the numbers are.
    pub fn to_markdown(&self) -> String {
        let mut md = format!("| env | {} |\n", self.agents.join(" | "));
        md.push_str(&format!("|---|{}\n", "---|".repeat(self.agents.len())));
        for (row, env) in self.envs.iter().enumerate() {
            let cells: Vec<String> = self.entries[row * self.agents.len()..(row + 1) * self.agents.len()].iter().map(TableEntry::render).collect();
            md.push_str(&format!("| {env} | {} |\n", cells.join(" | ")));
        }
        let (done, planned) = self.progress();
        md.push_str(&format!(
            "\nSuccess rate (%), mean ± sample std over {} seed{}, preset `{}`; {done}/{planned} cells finished. \
             `(n/{})`: only n seeds finished; {MISSING}: none.\n",
            self.seeds.len(),
            if self.seeds.len() == 1 { "" } else { "s" },
            self.preset,
            self.seeds.len()
        ));
        md
    }

    /// The table in long CSV format, one line per env × agent: `env,agent,n,mean,std,seeds`,
    /// with mean and std in percent (empty when no seed finished) and `seeds` the finished seeds
    /// separated by spaces.
    pub fn to_csv(&self) -> String {
        let mut csv = String::from("env,agent,n,mean,std,seeds\n");
        let num = |x: Option<f64>| x.map(|x| x.to_string()).unwrap_or_default();
        for e in &self.entries {
            let seeds: Vec<String> = e.per_seed.iter().map(|s| s.seed.to_string()).collect();
            csv.push_str(&format!("{},{},{},{},{},{}\n", e.env, e.agent, e.n, num(e.mean), num(e.std), seeds.join(" ")));
        }
        csv
    }

    /// The whole table as pretty JSON, per-seed values included (all success numbers in percent).
    pub fn to_json(&self) -> Result<String> {
        let mut json = serde_json::to_string_pretty(self)?;
        json.push('\n');
        Ok(json)
    }
}

/// Writes `dir/table.md`, `dir/table.csv` and `dir/table.json` atomically.
pub fn write_table(dir: &Path, table: &Table) -> Result<()> {
    for (name, text) in [("table.md", table.to_markdown()), ("table.csv", table.to_csv()), ("table.json", table.to_json()?)] {
        let path = dir.join(name);
        write_atomic(&path, text.as_bytes()).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The table of the out dir `dir` as it stands: its plan and the cells finished so far.
pub fn load_table(dir: &Path) -> Result<Table> {
    let plan = Plan::load(dir)?;
    let results: Vec<CellResult> = read_cells(dir)?.into_iter().map(|(_, r)| r).collect();
    Table::new(&plan, &results).with_context(|| format!("building the table of {}", dir.display()))
}

// ---------------------------------------------------------------------------------------------
// Merge

/// Gathers the cells of the bench out dirs `dirs` (the shards' own dirs, or one dir that all
/// shards wrote into) into `out/cells/` and returns the table of the merged cells; `out` may be
/// one of `dirs`, and cells already in `out/cells/` take part too. The table is not written:
/// call [`write_table`].
///
/// Every dir must hold a `plan.json`, all the same (and `out`'s, when it has one); `out` gets
/// that plan. Errors on a cell of another preset and on two different results for one cell,
/// naming both files; identical copies are fine.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<Table> {
    ensure!(!dirs.is_empty(), "nothing to merge: give at least one bench out dir");
    let mut sources: Vec<PathBuf> = Vec::new();
    let mut seen = BTreeSet::new();
    for dir in dirs.iter().map(PathBuf::as_path).chain(out.join(PLAN_FILE).exists().then_some(out)) {
        let canonical = dir.canonicalize().with_context(|| format!("opening the bench out dir {}", dir.display()))?;
        if seen.insert(canonical) {
            sources.push(dir.to_path_buf());
        }
    }
    let plan = Plan::load(&sources[0])?;
    for dir in &sources[1..] {
        plan.check_same(&Plan::load(dir)?, &dir.join(PLAN_FILE))
            .with_context(|| format!("{} and {} are not shards of one bench", sources[0].display(), dir.display()))?;
    }

    let mut merged: BTreeMap<Cell, (PathBuf, CellResult)> = BTreeMap::new();
    for dir in &sources {
        for (path, result) in read_cells(dir)? {
            ensure!(
                result.preset == plan.preset,
                "{} was run with preset `{}`, but {} belongs to preset `{}`",
                path.display(),
                result.preset,
                dir.display(),
                plan.preset
            );
            match merged.get(&result.cell()) {
                Some((first, previous)) => ensure!(
                    *previous == result,
                    "two different results for {}: {} and {}; delete the wrong one and merge again",
                    result.cell(),
                    first.display(),
                    path.display()
                ),
                None => {
                    merged.insert(result.cell(), (path, result));
                }
            }
        }
    }

    plan.save_or_check(out)?;
    for (cell, (_, result)) in &merged {
        let target = cell.path(out);
        // `out/cells` is a source itself, so a file there already holds this very result.
        if !target.exists() {
            write_cell(out, result)?;
        }
    }
    let results: Vec<CellResult> = merged.into_values().map(|(_, r)| r).collect();
    Table::new(&plan, &results)
}

// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    fn plan(agents: &[&str], envs: &[&str], seeds: &[u64]) -> Plan {
        Plan::new(names(agents), names(envs), seeds.to_vec(), "quick").unwrap()
    }

    fn result(agent: &str, env: &str, seed: u64, success_rate: f64) -> CellResult {
        CellResult {
            agent: agent.into(),
            env: env.into(),
            seed,
            preset: "quick".into(),
            success_rate,
            per_task_success: vec![success_rate],
            episodes: 10,
            train_steps: 1000,
            train_seconds: 12.5,
            eval_seconds: 3.25,
            run_dir: format!("runs/{agent}/{env}/{seed}"),
            commit: Some("abc123".into()),
        }
    }

    /// A fresh empty directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> TempDir {
            static COUNTER: AtomicUsize = AtomicUsize::new(0);
            let k = COUNTER.fetch_add(1, Ordering::Relaxed);
            let path = std::env::temp_dir().join(format!("waymark-matrix-{name}-{}-{k}", std::process::id()));
            let _ = std::fs::remove_dir_all(&path);
            std::fs::create_dir_all(&path).unwrap();
            TempDir(path)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn err<T: fmt::Debug>(r: Result<T>) -> String {
        format!("{:#}", r.unwrap_err())
    }

    #[test]
    fn parse_list_trims_and_rejects_empty_items_and_duplicates() {
        assert_eq!(parse_list("gcbc, hiql ,gciql").unwrap(), names(&["gcbc", "hiql", "gciql"]));
        assert_eq!(parse_list("hiql").unwrap(), names(&["hiql"]));
        assert!(err(parse_list("")).contains("empty"));
        assert!(err(parse_list("  ")).contains("empty"));
        assert!(err(parse_list("a,,b")).contains("item 2 of `a,,b` is empty"));
        assert!(err(parse_list("a,b,")).contains("item 3"));
        assert!(err(parse_list("a,b, a")).contains("`a` is listed twice"));
    }

    #[test]
    fn parse_seeds_accepts_ranges_single_seeds_and_lists() {
        assert_eq!(parse_seeds("0..8").unwrap(), (0..8).collect::<Vec<u64>>());
        assert_eq!(parse_seeds("0..=7").unwrap(), (0..8).collect::<Vec<u64>>());
        assert_eq!(parse_seeds("3").unwrap(), vec![3]);
        assert_eq!(parse_seeds(" 0, 2,5 ").unwrap(), vec![0, 2, 5]);
        assert_eq!(parse_seeds("5..=5").unwrap(), vec![5]);
        assert_eq!(parse_seeds("10..12,0..=1").unwrap(), vec![10, 11, 0, 1]);
    }

    #[test]
    fn parse_seeds_rejects_bad_lists_clearly() {
        assert!(err(parse_seeds("")).contains("no seeds"));
        assert!(err(parse_seeds("3..3")).contains("`3..3` is empty"));
        assert!(err(parse_seeds("8..0")).contains("`8..0` is reversed"));
        assert!(err(parse_seeds("7..=0")).contains("`7..=0` is reversed"));
        assert!(err(parse_seeds("0..x")).contains("`x` in `0..x` is not a seed"));
        assert!(err(parse_seeds("-1")).contains("not a seed"));
        assert!(err(parse_seeds("..8")).contains("lacks a bound"));
        assert!(err(parse_seeds("0,,1")).contains("item 2"));
        assert!(err(parse_seeds("0..4,3")).contains("seed 3 appears twice"));
        assert!(err(parse_seeds("0..1000000000")).contains("more than"));
    }

    #[test]
    fn shard_parsing_and_errors() {
        assert_eq!(Shard::parse("2/4").unwrap(), Shard { index: 2, count: 4 });
        assert_eq!(" 0 / 1 ".parse::<Shard>().unwrap(), Shard::ALL);
        assert_eq!(Shard::parse("3/8").unwrap().to_string(), "3/8");
        assert!(err(Shard::parse("4/4")).contains("0-based, 0 to 3"));
        assert!(err(Shard::parse("0/0")).contains("count of 0"));
        assert!(err(Shard::parse("3")).contains("form `I/N`"));
        assert!(err(Shard::parse("a/4")).contains("index `a`"));
        assert!(err(Shard::parse("1/-4")).contains("count `-4`"));
    }

    fn slurm(vars: &[(&str, &str)]) -> Result<Option<Shard>> {
        let map: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Shard::from_lookup(|k| map.get(k).cloned())
    }

    #[test]
    fn slurm_array_variables_give_the_shard() {
        assert_eq!(slurm(&[]).unwrap(), None);
        let full = [(SLURM_ID, "3"), (SLURM_COUNT, "8"), (SLURM_MIN, "0")];
        assert_eq!(slurm(&full).unwrap(), Some(Shard { index: 3, count: 8 }));
        // `--array=1-8`: ids 1..=8 map to shards 0..8.
        assert_eq!(slurm(&[(SLURM_ID, "8"), (SLURM_COUNT, "8"), (SLURM_MIN, "1")]).unwrap(), Some(Shard { index: 7, count: 8 }));
        assert_eq!(slurm(&[(SLURM_ID, "1"), (SLURM_COUNT, "8"), (SLURM_MIN, "1")]).unwrap(), Some(Shard { index: 0, count: 8 }));
        // Unrelated variables do not matter.
        assert_eq!(slurm(&[("SLURM_JOB_ID", "42")]).unwrap(), None);
    }

    #[test]
    fn inconsistent_slurm_variables_are_errors() {
        let e = err(slurm(&[(SLURM_ID, "3")]));
        assert!(e.contains("SLURM_ARRAY_TASK_COUNT and SLURM_ARRAY_TASK_MIN not set"), "{e}");
        assert!(err(slurm(&[(SLURM_ID, "x"), (SLURM_COUNT, "8"), (SLURM_MIN, "0")])).contains("SLURM_ARRAY_TASK_ID=`x`"));
        // `--array=0-7:2`: 4 tasks with ids 0, 2, 4, 6.
        let e = err(slurm(&[(SLURM_ID, "6"), (SLURM_COUNT, "4"), (SLURM_MIN, "0")]));
        assert!(e.contains("index 6 is not below the task count") && e.contains("--array=0-7"), "{e}");
        assert!(err(slurm(&[(SLURM_ID, "0"), (SLURM_COUNT, "4"), (SLURM_MIN, "2")])).contains("below the minimum"));
        assert!(err(slurm(&[(SLURM_ID, "0"), (SLURM_COUNT, "0"), (SLURM_MIN, "0")])).contains("count is 0"));
    }

    #[test]
    fn plan_cells_are_agents_then_envs_then_seeds() {
        let p = plan(&["gcbc", "hiql"], &["m", "l"], &[0, 1]);
        let order: Vec<(String, String, u64)> = p.cells().into_iter().map(|c| (c.agent, c.env, c.seed)).collect();
        let expected = [
            ("gcbc", "m", 0),
            ("gcbc", "m", 1),
            ("gcbc", "l", 0),
            ("gcbc", "l", 1),
            ("hiql", "m", 0),
            ("hiql", "m", 1),
            ("hiql", "l", 0),
            ("hiql", "l", 1),
        ];
        assert_eq!(order, expected.map(|(a, e, s)| (a.to_string(), e.to_string(), s)));
        assert!(err(Plan::new(names(&["a", "a"]), names(&["m"]), vec![0], "quick")).contains("agent `a` is listed twice"));
        assert!(err(Plan::new(names(&["a"]), vec![], vec![0], "quick")).contains("no envs"));
        assert!(err(Plan::new(names(&["a b"]), names(&["m"]), vec![0], "quick")).contains("' ' at column 2"));
        assert!(err(Plan::new(names(&["a"]), names(&["m"]), vec![], "quick")).contains("no seeds"));
    }

    #[test]
    fn shards_partition_the_plan_round_robin() {
        for p in [plan(&["a", "b"], &["x", "y", "z"], &[0, 1, 2, 3]), plan(&["a"], &["x"], &[0, 1, 2])] {
            let all = p.cells();
            for count in 1..=5 {
                let mut owner = vec![0usize; all.len()];
                let mut sizes = Vec::new();
                for index in 0..count {
                    let shard = Shard::new(index, count).unwrap();
                    let cells = p.shard_cells(shard);
                    sizes.push(cells.len());
                    for cell in cells {
                        let i = all.iter().position(|c| *c == cell).unwrap();
                        assert_eq!(i % count, index);
                        owner[i] += 1;
                    }
                }
                assert!(owner.iter().all(|&o| o == 1), "count {count}: {owner:?}");
                let (min, max) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
                assert!(max - min <= 1, "count {count}: unbalanced {sizes:?}");
            }
        }
        // Round-robin: consecutive seeds of one agent and env go to different shards.
        let p = plan(&["a"], &["x"], &[0, 1, 2, 3]);
        assert_eq!(p.shard_cells(Shard::new(1, 2).unwrap()).iter().map(|c| c.seed).collect::<Vec<_>>(), vec![1, 3]);
    }

    #[test]
    fn mean_std_matches_hand_computed_values() {
        assert_eq!(mean_std(&[]), None);
        assert_eq!(mean_std(&[42.0]), Some((42.0, 0.0)));
        // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, squared deviations sum 32, sample variance 32 / 7.
        let (m, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).unwrap();
        assert!((m - 5.0).abs() < 1e-12);
        assert!((s - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        // 50, 60: mean 55, sample std sqrt(50) = 7.0711.
        let (m, s) = mean_std(&[50.0, 60.0]).unwrap();
        assert!((m - 55.0).abs() < 1e-12 && (s - 50f64.sqrt()).abs() < 1e-12);
    }

    fn small_table() -> Table {
        let p = plan(&["gcbc", "hiql"], &["antmaze-medium-diverse-v0", "antmaze-large-diverse-v0"], &[0, 1, 2]);
        let results = [
            // gcbc on medium: all three seeds, 50 %, 60 %, 70 %: 60.0 ± 10.0.
            result("gcbc", "antmaze-medium-diverse-v0", 0, 0.5),
            result("gcbc", "antmaze-medium-diverse-v0", 1, 0.6),
            result("gcbc", "antmaze-medium-diverse-v0", 2, 0.7),
            // hiql on medium: two seeds, 80 %, 90 %: 85.0 ± 7.07 (2/3).
            result("hiql", "antmaze-medium-diverse-v0", 0, 0.8),
            result("hiql", "antmaze-medium-diverse-v0", 2, 0.9),
            // gcbc on large: one seed, 12.34 %: 12.3 (1/3), no std; hiql on large: none.
            result("gcbc", "antmaze-large-diverse-v0", 1, 0.1234),
        ];
        Table::new(&p, &results).unwrap()
    }

    #[test]
    fn table_entries_hold_the_statistics() {
        let t = small_table();
        let e = t.entry("antmaze-medium-diverse-v0", "gcbc").unwrap();
        assert_eq!((e.n, e.planned), (3, 3));
        assert!((e.mean.unwrap() - 60.0).abs() < 1e-9 && (e.std.unwrap() - 10.0).abs() < 1e-9);
        let e = t.entry("antmaze-medium-diverse-v0", "hiql").unwrap();
        assert_eq!(e.per_seed.iter().map(|s| s.seed).collect::<Vec<_>>(), vec![0, 2]);
        assert_eq!(e.render(), "85.0 ± 7.1 (2/3)");
        let e = t.entry("antmaze-large-diverse-v0", "hiql").unwrap();
        assert_eq!((e.n, e.mean, e.std), (0, None, None));
        assert_eq!(t.progress(), (6, 12));
        assert!(!t.is_complete());
    }

    #[test]
    fn markdown_shows_full_partial_and_missing_entries() {
        let md = small_table().to_markdown();
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[0], "| env | gcbc | hiql |");
        assert_eq!(lines[1], "|---|---|---|");
        assert_eq!(lines[2], "| antmaze-medium-diverse-v0 | 60.0 ± 10.0 | 85.0 ± 7.1 (2/3) |");
        assert_eq!(lines[3], "| antmaze-large-diverse-v0 | 12.3 (1/3) | – |");
        assert_eq!(lines[4], "");
        assert!(lines[5].contains("over 3 seeds") && lines[5].contains("preset `quick`") && lines[5].contains("6/12"));
    }

    #[test]
    fn csv_and_json_are_machine_readable() {
        let t = small_table();
        let csv = t.to_csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "env,agent,n,mean,std,seeds");
        assert_eq!(lines.len(), 5);
        assert!(lines[1].starts_with("antmaze-medium-diverse-v0,gcbc,3,"));
        assert!(lines[1].ends_with(",0 1 2"));
        assert_eq!(lines[4], "antmaze-large-diverse-v0,hiql,0,,,");
        let fields: Vec<&str> = lines[2].split(',').collect();
        assert_eq!(fields[..3], ["antmaze-medium-diverse-v0", "hiql", "2"]);
        assert!((fields[3].parse::<f64>().unwrap() - 85.0).abs() < 1e-9);
        assert!((fields[4].parse::<f64>().unwrap() - 50f64.sqrt()).abs() < 1e-9);

        let json: serde_json::Value = serde_json::from_str(&t.to_json().unwrap()).unwrap();
        let hiql = &json["entries"][1];
        assert_eq!(hiql["agent"], "hiql");
        assert_eq!(hiql["per_seed"][1]["seed"], 2);
        assert!((hiql["per_seed"][1]["success"].as_f64().unwrap() - 90.0).abs() < 1e-9);
        assert!(json["entries"][3]["mean"].is_null());
        let back: Table = serde_json::from_value(json).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn eval_at_train_entries_share_their_training_run_and_shard() {
        let envs = parse_list("antmaze-u-diverse-v0,random-antmaze-u-v0@antmaze-u-diverse-v0,antmaze-w-diverse-v0").unwrap();
        let plan = Plan::new(vec!["gcbc".into(), "hiql".into()], envs, vec![0, 1], "quick").unwrap();
        let cell = &plan.cells()[2];
        assert_eq!((cell.eval_env(), cell.train_env()), ("random-antmaze-u-v0", "antmaze-u-diverse-v0"));
        assert_eq!(cell.run_name(), "gcbc__antmaze-u-diverse-v0__seed0");
        assert_eq!(cell.run_name(), plan.cells()[0].run_name());
        assert_ne!(cell.file_name(), plan.cells()[0].file_name());
        let plain = &plan.cells()[4];
        assert_eq!((plain.eval_env(), plain.train_env()), ("antmaze-w-diverse-v0", "antmaze-w-diverse-v0"));
        // 12 cells, 8 distinct runs; each run's cells land in one shard, and every cell in one.
        for count in 1..=4 {
            let shards: Vec<Vec<Cell>> = (0..count).map(|index| plan.shard_cells(Shard { index, count })).collect();
            assert_eq!(shards.iter().map(Vec::len).sum::<usize>(), 12);
            for cell in plan.cells() {
                let owners: Vec<usize> = (0..count).filter(|&k| shards[k].iter().any(|c| c.run_name() == cell.run_name())).collect();
                assert_eq!(owners.len(), 1, "{cell} with {count} shards: {owners:?}");
            }
            // Run by run: once a shard moves on from a run, none of its cells come later.
            for shard in &shards {
                let mut done: Vec<String> = Vec::new();
                for cell in shard {
                    if done.last() != Some(&cell.run_name()) {
                        assert!(!done.contains(&cell.run_name()), "{cell} with {count} shards comes after its run's other cells");
                        done.push(cell.run_name());
                    }
                }
            }
        }
        for bad in ["@antmaze-u-v0", "random-antmaze-u-v0@", "a@b@c", "a@a", "a b@c"] {
            assert!(Plan::new(vec!["gcbc".into()], vec![bad.into()], vec![0], "quick").is_err(), "{bad}");
        }
    }

    #[test]
    fn file_names_are_plain_and_never_collide() {
        let cell = |a: &str, e: &str| Cell { agent: a.into(), env: e.into(), seed: 3 };
        assert_eq!(cell("gcbc", "antmaze-medium-diverse-v0").file_name(), "gcbc__antmaze-medium-diverse-v0__seed3.json");
        assert_eq!(cell("gc_iql", "lab/maze-v0").file_name(), "gc_iql__lab%2Fmaze-v0__seed3.json");
        let tricky = [cell("a_", "b"), cell("a", "_b"), cell("a__b", "c"), cell("a", "b__c"), cell("a_", "_b"), cell("a", "b")];
        let files: BTreeSet<String> = tricky.iter().map(Cell::file_name).collect();
        assert_eq!(files.len(), tricky.len(), "{files:?}");
        assert!(files.iter().all(|f| f.matches("__").count() == 2), "{files:?}");
    }

    #[test]
    fn cell_files_round_trip_and_mark_cells_finished() {
        let dir = TempDir::new("cells");
        let r = result("hiql", "ns/antmaze-medium-v0", 4, 0.75);
        let cell = r.cell();
        assert!(!is_finished(&dir.0, &cell, "quick").unwrap());
        let path = write_cell(&dir.0, &r).unwrap();
        assert_eq!(path, dir.0.join("cells").join("hiql__ns%2Fantmaze-medium-v0__seed4.json"));
        assert_eq!(read_cell(&path).unwrap(), r);
        assert!(is_finished(&dir.0, &cell, "quick").unwrap());
        let e = err(is_finished(&dir.0, &cell, "full"));
        assert!(e.contains("belongs to a different preset"), "{e}");
        assert_eq!(read_cells(&dir.0).unwrap(), vec![(path.clone(), r.clone())]);

        // A file under another cell's name is an error, not a finished cell.
        let other = Cell { seed: 5, ..cell.clone() };
        std::fs::copy(&path, other.path(&dir.0)).unwrap();
        assert!(err(is_finished(&dir.0, &other, "quick")).contains("was it renamed"));
        // So is a broken file, and a result out of range is never written.
        std::fs::write(&path, "{").unwrap();
        assert!(err(is_finished(&dir.0, &cell, "quick")).contains("delete it to rerun"));
        assert!(err(write_cell(&dir.0, &result("a", "m", 0, 1.5))).contains("not in [0, 1]"));
    }

    #[test]
    fn plan_save_load_and_agreement() {
        let dir = TempDir::new("plan");
        let p = plan(&["gcbc", "hiql"], &["antmaze-medium-diverse-v0"], &[0, 1, 2]);
        assert!(err(Plan::load(&dir.0)).contains("out dir"));
        p.save_or_check(&dir.0).unwrap();
        assert_eq!(Plan::load(&dir.0).unwrap(), p);
        p.save_or_check(&dir.0).unwrap();
        let more_seeds = plan(&["gcbc", "hiql"], &["antmaze-medium-diverse-v0"], &[0, 1, 2, 3]);
        let e = err(more_seeds.save_or_check(&dir.0));
        assert!(e.contains("a different matrix") && e.contains("seeds 0,1,2,3 vs 0,1,2"), "{e}");
        let other_preset = Plan { preset: "full".into(), ..p.clone() };
        assert!(err(other_preset.save_or_check(&dir.0)).contains("belongs to a different preset"));
        assert_eq!(Plan::load(&dir.0).unwrap(), p);
    }

    #[test]
    fn merge_gathers_shard_dirs() {
        let root = TempDir::new("merge");
        let p = plan(&["gcbc", "hiql"], &["m", "l"], &[0, 1]);
        let shards = [root.0.join("shard0"), root.0.join("shard1")];
        let all: Vec<CellResult> = p.cells().iter().enumerate().map(|(i, c)| result(&c.agent, &c.env, c.seed, i as f64 / 10.0)).collect();
        for (index, dir) in shards.iter().enumerate() {
            p.save_or_check(dir).unwrap();
            for cell in p.shard_cells(Shard::new(index, 2).unwrap()) {
                // Shard 1 is one cell short: hiql on l, seed 1 (the last cell) never finished.
                if cell != p.cells()[7] {
                    write_cell(dir, all.iter().find(|r| r.cell() == cell).unwrap()).unwrap();
                }
            }
        }
        // An identical copy of a shard-0 cell in shard 1 is fine.
        write_cell(&shards[1], &all[0]).unwrap();

        let out = root.0.join("merged");
        let table = merge(&shards, &out).unwrap();
        assert_eq!(Plan::load(&out).unwrap(), p);
        assert_eq!(read_cells(&out).unwrap().len(), 7);
        assert_eq!(table, Table::new(&p, &all[..7]).unwrap());
        assert_eq!(table.progress(), (7, 8));
        assert_eq!(table.entry("l", "hiql").unwrap().render(), "60.0 (1/2)");
        assert_eq!(table.entry("m", "gcbc").unwrap().render(), "5.0 ± 7.1");

        write_table(&out, &table).unwrap();
        assert_eq!(std::fs::read_to_string(out.join("table.md")).unwrap(), table.to_markdown());
        assert_eq!(std::fs::read_to_string(out.join("table.csv")).unwrap(), table.to_csv());
        let back: Table = serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).unwrap()).unwrap();
        assert_eq!(back, table);

        // The common cluster case: one shared dir, merged into itself; also a re-merge of out.
        assert_eq!(merge(std::slice::from_ref(&out), &out).unwrap(), table);
        assert_eq!(load_table(&out).unwrap(), table);
    }

    #[test]
    fn merge_detects_conflicts_and_plan_mismatches() {
        let root = TempDir::new("conflict");
        let p = plan(&["gcbc"], &["m"], &[0, 1]);
        let (a, b) = (root.0.join("a"), root.0.join("b"));
        p.save_or_check(&a).unwrap();
        p.save_or_check(&b).unwrap();
        write_cell(&a, &result("gcbc", "m", 0, 0.5)).unwrap();
        write_cell(&b, &result("gcbc", "m", 0, 0.6)).unwrap();
        let out = root.0.join("out");
        let e = err(merge(&[a.clone(), b.clone()], &out));
        assert!(e.contains("two different results for gcbc on m seed 0"), "{e}");
        assert!(e.contains("a/cells/gcbc__m__seed0.json") && e.contains("b/cells/gcbc__m__seed0.json"), "{e}");
        assert!(!out.exists(), "a failed merge writes nothing");

        // Shards of different benches do not merge.
        let c = root.0.join("c");
        plan(&["gcbc"], &["m"], &[0, 1, 2]).save_or_check(&c).unwrap();
        let e = err(merge(&[a.clone(), c], &out));
        assert!(e.contains("are not shards of one bench") && e.contains("a different matrix"), "{e}");
        // Nor does a dir without a plan.
        assert!(err(merge(&[root.0.join("missing")], &out)).contains("missing"));

        // A cell of another preset is an error too.
        let mut other = result("gcbc", "m", 1, 0.5);
        other.preset = "full".into();
        write_cell(&a, &other).unwrap();
        assert!(err(merge(std::slice::from_ref(&a), &out)).contains("preset `full`"));
        // Conflicting duplicates are also caught when building a table directly.
        let e = err(Table::new(&p, &[result("gcbc", "m", 0, 0.5), result("gcbc", "m", 0, 0.6)]));
        assert!(e.contains("two different results"), "{e}");
    }

    #[test]
    fn table_leaves_out_unplanned_cells() {
        let p = plan(&["gcbc"], &["m"], &[0]);
        let t = Table::new(&p, &[result("gcbc", "m", 0, 1.0), result("gcbc", "m", 9, 0.0), result("hiql", "m", 0, 0.0)]).unwrap();
        assert_eq!(t.entry("m", "gcbc").unwrap().render(), "100.0");
        assert_eq!(t.unplanned.len(), 2);
        assert!(t.is_complete());
    }
}
