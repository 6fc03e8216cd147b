//! `waymark report`: one self-contained HTML page of a bench directory (or of one run) that a
//! person can look at: success per env with a dot per seed and the 95% bootstrap interval, the
//! aggregate over envs (IQM with a stratified-bootstrap interval, as rliable reports it),
//! success during training, the training losses over seeds, each dataset's coverage of its
//! maze, a few evaluation episodes drawn over the maze, and the table itself. The charts are
//! inline SVG ([`svg`], [`charts`]) and the page has no script and loads nothing, so it opens
//! from `file://` anywhere; [`png`] renders the same charts to PNG files for papers.
//!
//! What a bench directory holds decides what the page can show: committed result directories
//! keep only their cells (no runs, no datasets), and the page says which parts it left out and
//! why instead of drawing empty charts.

pub mod charts;
pub mod png;
pub mod svg;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use waymark_envs::maze::MazeGrid;
use waymark_registry::Registry;

use crate::evaluate::SavedReport;
use crate::matrix::{Cell, CellResult, Plan, Table, load_table, read_cells};
use crate::run::{RunFile, read_metrics};
use crate::train::TRAIN_SPLIT;
use charts::Chart;
use svg::esc;

/// A training run's losses over training: its `train` rows' `*/loss` metrics, by name, as
/// (update, value) points.
pub struct RunLosses {
    /// The run directory's name (`<agent>__<env>__seed<S>`).
    pub name: String,
    pub agent: String,
    /// The env it trained on.
    pub env: String,
    pub series: BTreeMap<String, Vec<[f64; 2]>>,
}

/// A dataset's coverage of its maze.
pub struct DatasetMap {
    /// The env whose runs trained on it.
    pub env: String,
    pub file: PathBuf,
    pub rows: usize,
    pub grid: MazeGrid,
    /// Visits per cell, `visits[i][j]` ([`waymark_datasets::summary::coverage`]).
    pub visits: Vec<Vec<u64>>,
}

/// An evaluation env's maze and success radius, for drawing episodes.
struct EnvMaze {
    grid: MazeGrid,
    success_radius: f64,
}

/// Everything the page shows, read from a bench directory or a run.
pub struct Report {
    /// What the report is of: the directory given.
    pub source: PathBuf,
    pub table: Table,
    pub cells: Vec<CellResult>,
    pub runs: Vec<RunLosses>,
    pub datasets: Vec<DatasetMap>,
    mazes: BTreeMap<String, EnvMaze>,
    /// Parts left out, and why (runs or datasets not on this machine, an env not registered).
    pub notes: Vec<String>,
}

/// The run directory of `cell` in the bench `dir`: `dir/runs/<run name>` when it is there (the
/// bench directory may have moved since), else the one the cell recorded, else `None`.
fn run_dir_of(dir: &Path, result: &CellResult) -> Option<PathBuf> {
    let inside = result.cell().run_dir(dir);
    let recorded = PathBuf::from(&result.run_dir);
    [inside, recorded].into_iter().find(|d| d.join("run.json").is_file())
}

/// Reads the bench directory `dir` (with `plan.json` and `cells/`) or the run directory `dir`
/// (with `run.json` and an `eval.json`).
pub fn load(dir: &Path, registry: &Registry) -> Result<Report> {
    let (table, cells, run_dirs) = if dir.join("plan.json").is_file() {
        let table = load_table(dir)?;
        let cells: Vec<CellResult> = read_cells(dir)?.into_iter().map(|(_, r)| r).collect();
        let runs: BTreeSet<PathBuf> = cells.iter().filter_map(|r| run_dir_of(dir, r)).collect();
        (table, cells, runs.into_iter().collect::<Vec<_>>())
    } else if dir.join("run.json").is_file() {
        let (table, cell) = single_run(dir)?;
        (table, vec![cell], vec![dir.to_path_buf()])
    } else {
        bail!("{} is neither a bench directory (plan.json) nor a run directory (run.json)", dir.display());
    };
    let mut notes = Vec::new();
    let finished_runs: BTreeSet<String> = cells.iter().map(|c| c.cell().run_name()).collect();
    if run_dirs.is_empty() && !cells.is_empty() {
        notes.push(format!(
            "No run directory of the {} finished runs is on this machine (committed results keep only their cells): no training losses, no dataset coverage.",
            finished_runs.len()
        ));
    }
    let mut runs = Vec::new();
    let mut dataset_files: BTreeMap<PathBuf, (String, MazeGrid)> = BTreeMap::new();
    for run_dir in &run_dirs {
        let run = RunFile::load(run_dir)?;
        runs.push(run_losses(run_dir, &run)?);
        match run.env_spec(registry) {
            Ok(spec) => {
                dataset_files.entry(run.dataset.clone()).or_insert((run.env.clone(), spec.config.maze.grid.clone()));
            }
            Err(e) => notes.push(format!("{}: its env is unknown here ({e:#}): no coverage of its dataset.", run_dir.display())),
        }
    }
    let mut datasets = Vec::new();
    for (file, (env, grid)) in dataset_files {
        match dataset_map(&file, &env, grid) {
            Ok(map) => datasets.push(map),
            Err(e) => notes.push(format!("The dataset of {env} ({}) could not be read: {e:#}", file.display())),
        }
    }
    let mut mazes = BTreeMap::new();
    for env in &table.envs {
        let id = crate::matrix::envs_of(env).0;
        match registry.spec(id) {
            Ok(spec) => {
                mazes.insert(env.clone(), EnvMaze { grid: spec.config.maze.grid.clone(), success_radius: spec.config.success_radius });
            }
            Err(e) => notes.push(format!("{id} is not registered here ({e:#}): its episodes are not drawn; pass its --maze-file.")),
        }
    }
    Ok(Report { source: dir.to_path_buf(), table, cells, runs, datasets, mazes, notes })
}

/// The one-cell table of a run directory, from its `run.json` and `eval.json`.
fn single_run(dir: &Path) -> Result<(Table, CellResult)> {
    let run = RunFile::load(dir)?;
    let eval_path = dir.join("eval.json");
    let eval = SavedReport::load(&eval_path, "evaluate the run first (`waymark eval`)")?;
    let agent = run.agent.name().to_string();
    let cell = CellResult {
        agent: agent.clone(),
        env: run.env.clone(),
        seed: run.seed,
        preset: run.preset.name.clone(),
        success_rate: eval.success_rate,
        per_task_success: eval.per_task_success,
        episodes: eval.episodes,
        mean_final_distance: Some(eval.mean_final_distance),
        train_steps: eval.checkpoint_step as usize,
        train_seconds: 0.0,
        eval_seconds: eval.seconds,
        run_dir: dir.display().to_string(),
        commit: None,
        curve: crate::train::learning_curve(dir)?,
        paths: eval.paths,
    };
    cell.check().with_context(|| format!("{} holds impossible numbers", eval_path.display()))?;
    let plan = Plan::new(vec![agent], vec![run.env.clone()], vec![run.seed], run.preset.name.clone())?;
    let table = Table::new(&plan, std::slice::from_ref(&cell))?;
    Ok((table, cell))
}

/// The run's losses: every `*/loss` metric of its `train` rows.
fn run_losses(dir: &Path, run: &RunFile) -> Result<RunLosses> {
    let mut series: BTreeMap<String, Vec<[f64; 2]>> = BTreeMap::new();
    for row in read_metrics(&dir.join("metrics.jsonl"))?.into_iter().filter(|r| r.split == TRAIN_SPLIT) {
        for (name, value) in row.metrics.into_iter().filter(|(k, _)| k.ends_with("/loss")) {
            series.entry(name).or_default().push([row.step as f64, value]);
        }
    }
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| dir.display().to_string());
    Ok(RunLosses { name, agent: run.agent.name().to_string(), env: run.env.clone(), series })
}

fn dataset_map(file: &Path, env: &str, grid: MazeGrid) -> Result<DatasetMap> {
    let data = waymark_datasets::read_dataset(file)?;
    if data.obs_dim() < 2 {
        bail!("its observations have {} dimensions, not the robot's xy first", data.obs_dim());
    }
    let coverage = waymark_datasets::summary::coverage(&data, &grid);
    Ok(DatasetMap { env: env.to_string(), file: file.to_path_buf(), rows: data.rows(), grid, visits: coverage.visits })
}

/// A titled section of the page and its charts.
struct Section {
    title: &'static str,
    /// What the charts show, one paragraph.
    about: String,
    charts: Vec<Chart>,
}

impl Report {
    /// The page's sections, charts in order (empty sections left out).
    fn sections(&self) -> Vec<Section> {
        let t = &self.table;
        let mut sections = vec![
            Section {
                title: "Success per environment",
                about: "Bars: mean success over seeds; whiskers: 95% bootstrap interval over seeds and episodes; dots: one per seed (hover for numbers).".into(),
                charts: t.envs.iter().map(|env| charts::success_bars(t, env)).collect(),
            },
            Section {
                title: "Aggregate over environments",
                about: "Interquartile mean of all runs' success (the middle half of the seeds of every env), with a 95% stratified bootstrap interval that redraws seeds within each env, as rliable reports it.".into(),
                charts: vec![charts::aggregate(t)],
            },
            Section {
                title: "Success during training",
                about: "Success at the preset's evaluation points and at the end: mean over seeds, band: 95% bootstrap interval.".into(),
                charts: t.envs.iter().filter_map(|env| charts::success_curves(t, env)).collect(),
            },
        ];
        let mut losses = Vec::new();
        let train_envs: BTreeSet<&str> = self.runs.iter().map(|r| r.env.as_str()).collect();
        for env in train_envs {
            for (k, agent) in t.agents.iter().enumerate() {
                let runs: Vec<&RunLosses> = self.runs.iter().filter(|r| r.env == env && &r.agent == agent).collect();
                let metrics: BTreeSet<&String> = runs.iter().flat_map(|r| r.series.keys()).collect();
                losses.extend(metrics.into_iter().filter_map(|m| charts::loss_curves(env, agent, k, m, &runs)));
            }
        }
        sections.push(Section {
            title: "Training losses",
            about: "Each loss over updates (means over the logging interval): thin lines one per run, bold their mean, band from the lowest to the highest run; the y range is the 1st to 99th percentile.".into(),
            charts: losses,
        });
        sections.push(Section {
            title: "Datasets",
            about: "Rows of each dataset per maze cell, as a share of the most visited cell (pale yellow to dark red; white: never visited), seen from above with x to the right and y up (the maze file's first row at the bottom).".into(),
            charts: self.datasets.iter().map(charts::coverage).collect(),
        });
        let mut paths = Vec::new();
        for env in &t.envs {
            let Some(maze) = self.mazes.get(env) else { continue };
            for agent in &t.agents {
                // The first seed that kept paths.
                let Some(cell) = t.seeds.iter().find_map(|&seed| self.cell(agent, env, seed).filter(|c| !c.paths.is_empty())) else { continue };
                paths.push(charts::trajectories(&maze.grid, env, agent, cell.seed, &cell.paths, maze.success_radius));
            }
        }
        sections.push(Section {
            title: "Evaluation episodes",
            about: format!(
                "Up to the first {} evaluation episodes of one seed per agent: green reached the goal, red did not; dots are starts, rings the success radius around each goal.",
                crate::evaluate::PATHS_KEPT
            ),
            charts: paths,
        });
        sections.into_iter().filter(|s| !s.charts.is_empty()).collect()
    }

    fn cell(&self, agent: &str, env: &str, seed: u64) -> Option<&CellResult> {
        let cell = Cell { agent: agent.to_string(), env: env.to_string(), seed };
        self.cells.iter().find(|c| c.cell() == cell)
    }

    /// Every chart of this report, in page order.
    pub fn charts(&self) -> Vec<Chart> {
        self.sections().into_iter().flat_map(|s| s.charts).collect()
    }

    /// This report's part of a page: its source, what it holds, its notes, its sections and
    /// its table.
    fn to_html(&self) -> String {
        let t = &self.table;
        let (done, planned) = t.progress();
        let mut html = format!("<section class=\"report\">\n<h2>{}</h2>\n", esc(&self.source.display().to_string()));
        html += &format!(
            "<p class=\"summary\">{} agent{} × {} env{} × {} seed{}, preset <code>{}</code>: {done} of {planned} cells finished.</p>\n",
            t.agents.len(),
            plural(t.agents.len()),
            t.envs.len(),
            plural(t.envs.len()),
            t.seeds.len(),
            plural(t.seeds.len()),
            esc(&t.preset)
        );
        for note in &self.notes {
            html += &format!("<p class=\"note\">{}</p>\n", esc(note));
        }
        for section in self.sections() {
            html += &format!("<h3>{}</h3>\n<p>{}</p>\n<div class=\"charts\">\n", section.title, esc(&section.about));
            for chart in &section.charts {
                html += &chart.svg;
                html.push('\n');
            }
            html += "</div>\n";
        }
        html += &self.table_html();
        html += "</section>\n";
        html
    }

    fn table_html(&self) -> String {
        let mut html = results_table_html("Table", self.table.rows(), &self.table.caption());
        if self.table.has_distances() {
            html += &results_table_html("Distance left to the goal", self.table.distance_rows(), &self.table.distance_caption());
        }
        html
    }
}

/// An HTML results table under the heading `title`: `header` and `rows` as [`Table::rows`]
/// gives them, each row's first cell its heading, then `caption`.
fn results_table_html(title: &str, (header, rows): (Vec<String>, Vec<Vec<String>>), caption: &str) -> String {
    let mut html = format!("<h3>{}</h3>\n<table class=\"results\">\n<thead><tr>", esc(title));
    for h in &header {
        html += &format!("<th>{}</th>", esc(h));
    }
    html += "</tr></thead>\n<tbody>\n";
    for row in rows {
        html += "<tr>";
        for (k, cell) in row.iter().enumerate() {
            let tag = if k == 0 { "th" } else { "td" };
            html += &format!("<{tag}>{}</{tag}>", esc(cell));
        }
        html += "</tr>\n";
    }
    html += &format!("</tbody>\n</table>\n<p>{}</p>\n", esc(caption));
    html
}

/// The page of `reports` (one per directory, in order): one HTML file with every chart inline,
/// no script, nothing loaded.
pub fn page(reports: &[Report]) -> String {
    let sources: Vec<String> = reports.iter().map(|r| r.source.display().to_string()).collect();
    let title = format!("waymark report: {}", sources.join(", "));
    let mut html = format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{}</h1>\n",
        esc(&title),
        esc(&title)
    );
    for report in reports {
        html += &report.to_html();
    }
    html += "</body>\n</html>\n";
    html
}

/// Every chart of `reports`, in page order; with several reports each chart's name starts with
/// its directory's name, so their PNG files stay apart.
pub fn charts(reports: &[Report]) -> Vec<Chart> {
    let prefix = |r: &Report| {
        if reports.len() > 1 { format!("{}-", charts::file_part(&r.source.file_name().unwrap_or_default().to_string_lossy())) } else { String::new() }
    };
    reports
        .iter()
        .flat_map(|r| {
            let prefix = prefix(r);
            r.charts().into_iter().map(move |c| Chart { name: format!("{prefix}{}", c.name), svg: c.svg })
        })
        .collect()
}

fn plural(n: usize) -> &'static str {
    if n == 1 { "" } else { "s" }
}

const STYLE: &str = "body{font-family:'DejaVu Sans',Helvetica,Arial,sans-serif;margin:24px;color:#222;max-width:1400px}\
h1{font-size:20px}h2{font-size:18px;margin-top:32px;border-bottom:2px solid #bbb}\
h3{font-size:15px;margin-top:24px;border-bottom:1px solid #ddd}\
.charts{display:flex;flex-wrap:wrap;gap:12px}.chart{border:1px solid #eee}\
.note{color:#8a5a00;background:#fff6e0;padding:6px 10px}\
table.results{border-collapse:collapse;font-size:13px}table.results th,table.results td{border:1px solid #ddd;padding:4px 8px;text-align:left}\
table.results td{font-variant-numeric:tabular-nums}";
