//! The paper-style table built from the finished cells: mean and spread over seeds, and a
//! bootstrap confidence interval over seeds and episodes.

use std::collections::{BTreeSet, HashMap};
use std::path::Path;

use anyhow::{Context, Result, ensure};
use rand::RngExt;
use serde::{Deserialize, Serialize};
use waymark_base::atomic::write_atomic;
use waymark_base::rng::rng_from_seed;

use super::*;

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

/// Replicates of the bootstrap behind [`TableEntry::ci95`].
pub const BOOTSTRAP_REPLICATES: usize = 10_000;
/// The seed of the bootstrap's stream: fixed, so a table is the same every time it is built.
const BOOTSTRAP_SEED: u64 = 0x0b00_7572_a90c;

/// A 95% percentile-bootstrap interval, in percent, of the mean success over `seeds` (each its
/// success in percent and its number of evaluation episodes). Each replicate draws the seeds
/// with replacement and, within each drawn seed, its episodes (a binomial draw at the seed's
/// rate), so the interval holds both the spread between seeds and the evaluation's own noise:
/// two entries whose intervals do not overlap differ by more than either. `None` without seeds.
pub fn bootstrap_ci95(seeds: &[(f64, usize)]) -> Option<[f64; 2]> {
    if seeds.is_empty() {
        return None;
    }
    let mut rng = rng_from_seed(BOOTSTRAP_SEED);
    let mut means: Vec<f64> = (0..BOOTSTRAP_REPLICATES)
        .map(|_| {
            let total: f64 = (0..seeds.len())
                .map(|_| {
                    let (success, episodes) = seeds[rng.random_range(0..seeds.len())];
                    let p = success / 100.0;
                    let hits = (0..episodes).filter(|_| rng.random::<f64>() < p).count();
                    // A seed without recorded episodes counts at its own rate.
                    if episodes == 0 { success } else { 100.0 * hits as f64 / episodes as f64 }
                })
                .sum();
            total / seeds.len() as f64
        })
        .collect();
    Some(central_95(&mut means))
}

/// The 2.5th and 97.5th percentiles of bootstrap replicates (sorted in place).
fn central_95(replicates: &mut [f64]) -> [f64; 2] {
    quantile_pair(replicates, [0.025, 0.975])
}

/// The `q[0]` and `q[1]` quantiles of `values` (sorted in place), each the nearest-rank value;
/// `values` must not be empty.
pub fn quantile_pair(values: &mut [f64], q: [f64; 2]) -> [f64; 2] {
    values.sort_by(f64::total_cmp);
    q.map(|q| values[((values.len() - 1) as f64 * q).round() as usize])
}

/// The interquartile mean of `values`: the mean of the middle half, after cutting
/// `floor(n / 4)` values at each end (scipy's `trim_mean(x, 0.25)`, which rliable's IQM calls).
/// Robust to one lucky or broken seed, yet uses half the runs, unlike the median. `None` for no
/// values.
pub fn iqm(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = sorted.len() / 4;
    let middle = &sorted[cut..sorted.len() - cut];
    Some(middle.iter().sum::<f64>() / middle.len() as f64)
}

/// An agent's aggregate over envs, as rliable reports it: the IQM of every run's score (all
/// seeds of all envs) and its 95% stratified-bootstrap interval, which redraws the seeds within
/// each env (rliable's `StratifiedBootstrap`), so envs with more seeds do not crowd the others
/// out of a replicate. `per_env` holds each env's seed scores; envs without any are skipped.
/// `None` when no env has a score.
pub fn iqm_ci95(per_env: &[Vec<f64>]) -> Option<(f64, [f64; 2])> {
    let envs: Vec<&Vec<f64>> = per_env.iter().filter(|s| !s.is_empty()).collect();
    let point = iqm(&envs.iter().flat_map(|s| s.iter().copied()).collect::<Vec<_>>())?;
    let mut rng = rng_from_seed(BOOTSTRAP_SEED);
    let mut replicate = Vec::new();
    let mut iqms: Vec<f64> = (0..BOOTSTRAP_REPLICATES)
        .map(|_| {
            replicate.clear();
            for scores in &envs {
                replicate.extend((0..scores.len()).map(|_| scores[rng.random_range(0..scores.len())]));
            }
            iqm(&replicate).expect("a replicate has the scores' count")
        })
        .collect();
    Some((point, central_95(&mut iqms)))
}

/// One seed's success in a [`TableEntry`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SeedSuccess {
    /// The seed.
    pub seed: u64,
    /// Its success rate in percent.
    pub success: f64,
    /// Its evaluation episodes.
    pub episodes: usize,
    /// Its mean final distance to the goal (m), when its cell records one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_final_distance: Option<f64>,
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
    /// 95% bootstrap interval of the mean over seeds and episodes ([`bootstrap_ci95`]).
    pub ci95: Option<[f64; 2]>,
    /// Mean over the finished seeds of their mean final distance to the goal (m); `None` when
    /// none finished or one lacks its distance ([`CellResult::mean_final_distance`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_final_distance: Option<f64>,
    /// The finished seeds' success, in plan seed order.
    pub per_seed: Vec<SeedSuccess>,
    /// The learning curve: the same statistics at each of the table's [`Table::budgets`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub curve: Vec<BudgetEntry>,
}

/// An entry's statistics at one budget of its learning curve, over the seeds evaluated there.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BudgetEntry {
    /// Updates trained.
    pub steps: u64,
    pub n: usize,
    pub mean: Option<f64>,
    pub std: Option<f64>,
    pub ci95: Option<[f64; 2]>,
    /// Mean final distance to the goal (m) over the seeds, as [`TableEntry::mean_final_distance`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_final_distance: Option<f64>,
}

/// One seed's evaluation at a budget: success in percent, episodes, mean final distance (m)
/// when recorded.
type SeedEval = (f64, usize, Option<f64>);

impl BudgetEntry {
    /// Statistics of `seeds` at `steps` updates; the distance only when every seed has one.
    fn of(steps: u64, seeds: &[SeedEval]) -> BudgetEntry {
        let values: Vec<f64> = seeds.iter().map(|s| s.0).collect();
        let stats = mean_std(&values);
        let distances: Option<Vec<f64>> = seeds.iter().map(|s| s.2).collect();
        let mean_final_distance = distances.and_then(|d| mean_std(&d)).map(|(mean, _)| mean);
        let episodes: Vec<(f64, usize)> = seeds.iter().map(|s| (s.0, s.1)).collect();
        BudgetEntry { steps, n: seeds.len(), mean: stats.map(|s| s.0), std: stats.map(|s| s.1), ci95: bootstrap_ci95(&episodes), mean_final_distance }
    }

    /// As [`TableEntry::render`], with `planned` seeds planned.
    fn render(&self, planned: usize) -> String {
        render_stats(self.n, planned, self.mean, self.std, self.ci95)
    }
}

/// The Markdown text of `n` of `planned` seeds' statistics (see [`TableEntry::render`]).
fn render_stats(n: usize, planned: usize, mean: Option<f64>, std: Option<f64>, ci95: Option<[f64; 2]>) -> String {
    let (Some(mean), Some(std)) = (mean, std) else {
        return MISSING.to_string();
    };
    let spread = if n > 1 { format!(" ± {std:.1}") } else { String::new() };
    let interval = ci95.map(|[lo, hi]| format!(" [{lo:.1}, {hi:.1}]")).unwrap_or_default();
    let missing = if n < planned { format!(" ({n}/{planned})") } else { String::new() };
    format!("{mean:.1}{spread}{interval}{missing}")
}

impl TableEntry {
    /// The Markdown text of the entry: `52.3 ± 4.1 [44.0, 60.1]`, the mean and its interval
    /// alone for one seed (a sample std of one value says nothing), with `(n/planned)` appended
    /// when seeds are missing (`52.3 ± 4.1 [44.0, 60.1] (2/3)`), and [`MISSING`] when none is
    /// finished.
    pub fn render(&self) -> String {
        render_stats(self.n, self.planned, self.mean, self.std, self.ci95)
    }
}

/// The benchmark table: rows are envs and columns agents, both in plan order; each entry is the
/// success rate over seeds in percent, mean ± sample std.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// Training preset of every cell.
    pub preset: String,
    /// Columns, in plan order: the agents' column labels (an agent with its sweep values,
    /// [`crate::matrix::Column::label`]).
    pub agents: Vec<String>,
    /// Rows, in plan order.
    pub envs: Vec<String>,
    /// Planned seeds.
    pub seeds: Vec<u64>,
    /// Update counts of the learning curves the cells hold (the preset's `eval_at`), below the
    /// final evaluation's; empty without curves.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub budgets: Vec<u64>,
    /// Updates of the final evaluation (the cells' `train_steps`), when the cells agree.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_steps: Option<u64>,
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
        let budgets: Vec<u64> = by_cell.values().flat_map(|r| r.curve.iter().map(|p| p.steps)).collect::<BTreeSet<_>>().into_iter().collect();
        let steps: BTreeSet<usize> = by_cell.values().map(|r| r.train_steps).collect();
        let final_steps = (steps.len() == 1).then(|| *steps.first().expect("one") as u64);
        let columns: Vec<String> = plan.columns().into_iter().map(|c| c.label).collect();
        let mut entries = Vec::with_capacity(plan.envs.len() * columns.len());
        for env in &plan.envs {
            for agent in &columns {
                // The finished seeds' results, in plan seed order.
                let results: Vec<&CellResult> =
                    plan.seeds.iter().filter_map(|&seed| by_cell.get(&Cell { agent: agent.clone(), env: env.clone(), seed }).copied()).collect();
                let per_seed: Vec<SeedSuccess> = results
                    .iter()
                    .map(|r| SeedSuccess {
                        seed: r.seed,
                        success: 100.0 * r.success_rate,
                        episodes: r.episodes,
                        mean_final_distance: r.mean_final_distance,
                    })
                    .collect();
                let finals: Vec<SeedEval> = per_seed.iter().map(|s| (s.success, s.episodes, s.mean_final_distance)).collect();
                let last = BudgetEntry::of(final_steps.unwrap_or(0), &finals);
                let curve = budgets
                    .iter()
                    .map(|&b| {
                        let at: Vec<SeedEval> = results
                            .iter()
                            .filter_map(|r| r.curve.iter().find(|p| p.steps == b))
                            .map(|p| (100.0 * p.success_rate, p.episodes, Some(p.mean_final_distance)))
                            .collect();
                        BudgetEntry::of(b, &at)
                    })
                    .collect();
                entries.push(TableEntry {
                    env: env.clone(),
                    agent: agent.clone(),
                    n: last.n,
                    planned: plan.seeds.len(),
                    mean: last.mean,
                    std: last.std,
                    ci95: last.ci95,
                    mean_final_distance: last.mean_final_distance,
                    per_seed,
                    curve,
                });
            }
        }
        Ok(Table {
            preset: plan.preset.clone(),
            agents: columns,
            envs: plan.envs.clone(),
            seeds: plan.seeds.clone(),
            budgets,
            final_steps,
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

    /// The table's text, row by row: the header (`env`, `updates` when there are learning
    /// curves, the agents), then per env one row per budget and the final row, each cell an
    /// entry's rendering. The Markdown and HTML tables are both made from these rows.
    pub fn rows(&self) -> (Vec<String>, Vec<Vec<String>>) {
        self.grid(TableEntry::render, |entry, point| point.render(entry.planned))
    }

    /// Whether any entry, at any budget, holds a mean final distance.
    pub fn has_distances(&self) -> bool {
        self.entries.iter().any(|e| e.mean_final_distance.is_some() || e.curve.iter().any(|p| p.mean_final_distance.is_some()))
    }

    /// The rows of the distance table, shaped as [`Table::rows`]: each cell the mean final
    /// distance to the goal in metres, [`MISSING`] where it is not recorded. At the floor of a
    /// hard maze, where every success rate is 0, this is what still ranks the agents.
    pub fn distance_rows(&self) -> (Vec<String>, Vec<Vec<String>>) {
        let metres = |d: Option<f64>| d.map_or(MISSING.to_string(), |d| format!("{d:.1}"));
        self.grid(|entry| metres(entry.mean_final_distance), |_, point| metres(point.mean_final_distance))
    }

    /// The rows of [`Table::rows`], each final cell `final_text(entry)` and each budget's cell
    /// `budget_text(entry, its point at that budget)`.
    fn grid(
        &self,
        final_text: impl Fn(&TableEntry) -> String,
        budget_text: impl Fn(&TableEntry, &BudgetEntry) -> String,
    ) -> (Vec<String>, Vec<Vec<String>>) {
        let agents = self.agents.len();
        let mut header = vec!["env".to_string()];
        if !self.budgets.is_empty() {
            header.push("updates".to_string());
        }
        header.extend(self.agents.iter().cloned());
        let mut rows = Vec::new();
        for (row, env) in self.envs.iter().enumerate() {
            let entries = &self.entries[row * agents..(row + 1) * agents];
            let finals = entries.iter().map(&final_text);
            if self.budgets.is_empty() {
                rows.push(std::iter::once(env.clone()).chain(finals).collect());
                continue;
            }
            for (k, budget) in self.budgets.iter().enumerate() {
                let cells = entries.iter().map(|e| budget_text(e, &e.curve[k]));
                rows.push([env.clone(), budget.to_string()].into_iter().chain(cells).collect());
            }
            let last = self.final_steps.map_or("final".to_string(), |s| format!("{s} (final)"));
            rows.push([env.clone(), last].into_iter().chain(finals).collect());
        }
        (header, rows)
    }

    /// What the numbers of the table are, in one sentence (Markdown).
    pub fn caption(&self) -> String {
        let (done, planned) = self.progress();
        format!(
            "Success rate (%), mean ± sample std over {} seed{} [95% bootstrap interval over seeds and episodes], \
             preset `{}`; {done}/{planned} cells finished. `(n/{})`: only n seeds finished; {MISSING}: none.",
            self.seeds.len(),
            if self.seeds.len() == 1 { "" } else { "s" },
            self.preset,
            self.seeds.len()
        )
    }

    /// What the numbers of the distance table are (Markdown).
    pub fn distance_caption(&self) -> String {
        format!(
            "Mean distance (m) from the robot to the goal at the end of the evaluation's episodes, mean over the finished seeds; \
             {MISSING}: not recorded (a cell written before cells kept it: `waymark bench merge DIR --fill-distances`)."
        )
    }

    /// The paper-style Markdown table, `| env | gcbc | hiql |`, then a caption line saying what
    /// the numbers are; then, when the cells hold distances, the distance table and its caption.
    pub fn to_markdown(&self) -> String {
        let mut md = markdown_table(self.rows(), &self.caption());
        if self.has_distances() {
            md.push('\n');
            md.push_str(&markdown_table(self.distance_rows(), &self.distance_caption()));
        }
        md
    }

    /// The table in long CSV format, one line per env × agent:
    /// `env,agent,n,mean,std,ci95_low,ci95_high,seeds,mean_final_distance`, with the success
    /// numbers in percent (empty when no seed finished), `seeds` the finished seeds separated by
    /// spaces and the distance in metres (empty when not recorded).
    pub fn to_csv(&self) -> String {
        let mut csv = String::from("env,agent,n,mean,std,ci95_low,ci95_high,seeds,mean_final_distance\n");
        let num = |x: Option<f64>| x.map(|x| x.to_string()).unwrap_or_default();
        for e in &self.entries {
            let seeds: Vec<String> = e.per_seed.iter().map(|s| s.seed.to_string()).collect();
            let (lo, hi) = (e.ci95.map(|c| c[0]), e.ci95.map(|c| c[1]));
            csv.push_str(&format!(
                "{},{},{},{},{},{},{},{},{}\n",
                e.env,
                csv_field(&e.agent),
                e.n,
                num(e.mean),
                num(e.std),
                num(lo),
                num(hi),
                seeds.join(" "),
                num(e.mean_final_distance)
            ));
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

/// A Markdown table of `header` and `rows`, then `caption` after a blank line.
fn markdown_table((header, rows): (Vec<String>, Vec<Vec<String>>), caption: &str) -> String {
    let mut md = format!("| {} |\n|{}\n", header.join(" | "), "---|".repeat(header.len()));
    for row in rows {
        md.push_str(&format!("| {} |\n", row.join(" | ")));
    }
    md.push_str(&format!("\n{caption}\n"));
    md
}

/// A CSV field, quoted when it holds a comma or a quote (a sweep column's label
/// `agent[a=1,b=2]`), as RFC 4180 has it.
fn csv_field(text: &str) -> String {
    if text.contains([',', '"']) { format!("\"{}\"", text.replace('"', "\"\"")) } else { text.to_string() }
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
