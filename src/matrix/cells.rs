//! Finished cells: one result file per cell, and merging the cells of shards.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail, ensure};
use serde::{Deserialize, Serialize};
use waymark_base::atomic::write_atomic;

use super::*;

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
    /// Mean distance (m) from the robot to the goal at the end of the final evaluation's
    /// episodes: what separates agents that all fail. `None` in cells written before it was
    /// kept, until `bench merge --fill-distances` reads it from the cell's run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mean_final_distance: Option<f64>,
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
    /// The run's evaluations during training (the preset's `eval_at`), by update count; the
    /// cell's own numbers are the final evaluation's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub curve: Vec<crate::train::CurvePoint>,
    /// A few of the final evaluation's episode paths, for reports
    /// ([`crate::evaluate::PATHS_KEPT`]); empty in cells written before they were kept.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub paths: Vec<crate::evaluate::EpisodePath>,
}

impl CellResult {
    /// The cell this result belongs to.
    pub fn cell(&self) -> Cell {
        Cell { agent: self.agent.clone(), env: self.env.clone(), seed: self.seed }
    }

    /// Checks names and that rates are fractions in `[0, 1]` and times finite and non-negative.
    pub fn check(&self) -> Result<()> {
        check_label(&self.agent)?;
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
        let distance = |d: f64| d.is_finite() && d >= 0.0;
        if let Some(d) = self.mean_final_distance.filter(|&d| !distance(d)) {
            bail!("cell {} has mean final distance {d} m, not a finite distance", self.cell());
        }
        if let Some(p) = self.curve.iter().find(|p| !fraction(p.success_rate)) {
            bail!("cell {} has success rate {} at step {}, not in [0, 1]", self.cell(), p.success_rate, p.steps);
        }
        if let Some(p) = self.curve.iter().find(|p| !distance(p.mean_final_distance)) {
            bail!("cell {} has mean final distance {} m at step {}, not a finite distance", self.cell(), p.mean_final_distance, p.steps);
        }
        for path in &self.paths {
            let finite = path.goal_xy.iter().all(|v| v.is_finite()) && path.xy.iter().flatten().all(|v| v.is_finite());
            ensure!(finite, "cell {} has a non-finite position in the path of episode {}", self.cell(), path.episode);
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

/// Gives every cell in `dir/cells/` without a mean final distance (cells written before cells
/// kept it) the one its final evaluation measured, read from the report that evaluation wrote
/// into the cell's run directory ([`crate::evaluate::report_file`]), and rewrites those cells;
/// returns how many it filled. Errors, before rewriting any, when a run or its report is gone or
/// the report is not the cell's evaluation (another env, checkpoint, episode count or success
/// count): a distance is only taken from the very evaluation the cell's success came from.
pub fn fill_distances(dir: &Path) -> Result<usize> {
    let mut filled = Vec::new();
    for (path, mut result) in read_cells(dir)? {
        if result.mean_final_distance.is_some() {
            continue;
        }
        let distance = final_distance_from_run(&result).with_context(|| format!("filling the distance of {}", path.display()))?;
        result.mean_final_distance = Some(distance);
        filled.push(result);
    }
    for result in &filled {
        write_cell(dir, result)?;
    }
    Ok(filled.len())
}

/// The mean final distance of the evaluation behind `result`, from its run's report file.
fn final_distance_from_run(result: &CellResult) -> Result<f64> {
    let cell = result.cell();
    let file = crate::evaluate::report_file(&crate::evaluate::ReportKey {
        run_env: cell.train_env(),
        env: cell.eval_env(),
        overridden: false,
        episodes: None,
        seed: 0,
        temperature: 0.0,
        checkpoint: None,
    });
    let path = Path::new(&result.run_dir).join(file);
    let report = crate::evaluate::SavedReport::load(&path, "the cell's run directory is gone or was moved")?;
    let successes = (result.success_rate * result.episodes as f64).round() as usize;
    ensure!(
        report.env == cell.eval_env()
            && report.checkpoint_step == result.train_steps as u64
            && report.episodes == result.episodes
            && report.successes == successes,
        "{} is not the evaluation of {cell}: it has {} of {} episodes on {} at step {}, the cell {successes} of {} at step {}",
        path.display(),
        report.successes,
        report.episodes,
        report.env,
        report.checkpoint_step,
        result.episodes,
        result.train_steps
    );
    Ok(report.mean_final_distance)
}
