//! The report's charts, each a standalone SVG ([`Chart`]) whose shapes carry the classes the
//! browser test counts: `bar` (one per agent and env), `seed` (one dot per seed), `iqm`,
//! `success-curve`, `run-curve` (one per training run and loss), `mean-curve`, `cell` (coverage)
//! and `path` (evaluation episodes).

use waymark_envs::maze::{CELL_SIZE, MazeGrid};

use super::svg::{Axes, Canvas, colour, esc, tick_labels, ticks};
use super::{DatasetMap, RunLosses};
use crate::evaluate::EpisodePath;
use crate::matrix::{Table, TableEntry, iqm_ci95, quantile_pair};

/// One chart of the report: its file name (for `--png`) and its SVG.
pub struct Chart {
    pub name: String,
    pub svg: String,
}

/// A file-name part for `name`: letters, digits, `-` and `.` kept, anything else `_`.
pub fn file_part(name: &str) -> String {
    name.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '.' { c } else { '_' }).collect()
}

/// Agent names under a categorical axis, turned so long names do not run into each other.
fn agent_labels(canvas: &mut Canvas, axes: &Axes, agents: &[String], slot: impl Fn(usize) -> f64) {
    for (k, agent) in agents.iter().enumerate() {
        canvas.text([slot(k) + 4.0, axes.bottom + 12.0], agent, 10.0, "end", -35.0, r##"fill="#333""##);
    }
}

/// Success on one env: a bar per agent at its mean over seeds, the 95% bootstrap interval as a
/// whisker, and one dot per seed.
pub fn success_bars(table: &Table, env: &str) -> Chart {
    let agents = &table.agents;
    // At least wide enough for the env's name as the caption.
    let width = (90.0 + 56.0 * agents.len() as f64).max(60.0 + 7.5 * env.len() as f64);
    let mut canvas = Canvas::new(width, 252.0);
    let axes = Axes::new([56.0, 30.0, width - 12.0, 200.0], [0.0, agents.len() as f64], [0.0, 100.0]);
    axes.draw(&mut canvas, "", "success (%)", false);
    let slot = |k: usize| axes.x(k as f64 + 0.5);
    for (k, agent) in agents.iter().enumerate() {
        let Some(entry) = table.entry(env, agent) else { continue };
        let attrs = format!(r#"class="bar" data-env="{}" data-agent="{}""#, esc(env), esc(agent));
        let Some(mean) = entry.mean else {
            canvas.text([slot(k), axes.bottom - 4.0], "no seeds", 9.0, "middle", 0.0, r##"fill="#999" class="no-seeds""##);
            continue;
        };
        let tooltip = format!("{agent} on {env}: {} %", entry.render());
        let bar = [slot(k) - 17.0, axes.y(mean), 34.0, axes.bottom - axes.y(mean)];
        canvas.rect(bar, colour(k), &format!(r#"{attrs} fill-opacity="0.75""#), Some(&tooltip));
        if let Some([lo, hi]) = entry.ci95 {
            let x = slot(k);
            canvas.line([x, axes.y(lo)], [x, axes.y(hi)], "#222", 1.5, r#"class="ci""#);
            for y in [lo, hi] {
                canvas.line([x - 6.0, axes.y(y)], [x + 6.0, axes.y(y)], "#222", 1.5, r#"class="ci""#);
            }
        }
        seed_dots(&mut canvas, &axes, entry, slot(k));
    }
    agent_labels(&mut canvas, &axes, agents, slot);
    Chart { name: format!("success-{}", file_part(env)), svg: canvas.finish("success", &format!("success-{env}"), env) }
}

/// One dot per seed of `entry`, spread across its bar so equal scores stay apart.
fn seed_dots(canvas: &mut Canvas, axes: &Axes, entry: &TableEntry, x: f64) {
    let n = entry.per_seed.len();
    for (i, s) in entry.per_seed.iter().enumerate() {
        let offset = if n > 1 { (i as f64 / (n - 1) as f64 - 0.5) * 22.0 } else { 0.0 };
        let tooltip = format!("seed {}: {:.1} % of {} episodes", s.seed, s.success, s.episodes);
        canvas.circle([x + offset, axes.y(s.success)], 3.0, "#222", r##"class="seed" stroke="#fff" stroke-width="0.8""##, Some(&tooltip));
    }
}

/// The aggregate over envs: each agent's IQM of all its runs with the 95% stratified-bootstrap
/// interval (rliable's aggregate), one row per agent.
pub fn aggregate(table: &Table) -> Chart {
    let agents = &table.agents;
    let height = 70.0 + 24.0 * agents.len() as f64;
    let mut canvas = Canvas::new(520.0, height);
    let axes = Axes::new([130.0, 30.0, 500.0, height - 36.0], [0.0, 100.0], [0.0, agents.len() as f64]);
    let x_ticks = ticks(0.0, 100.0, 5);
    for (v, label) in x_ticks.iter().zip(tick_labels(&x_ticks)) {
        canvas.line([axes.x(*v), axes.top], [axes.x(*v), axes.bottom], "#e5e5e5", 1.0, "");
        canvas.text([axes.x(*v), axes.bottom + 14.0], &label, 10.0, "middle", 0.0, r##"fill="#555""##);
    }
    canvas.text([(axes.left + axes.right) / 2.0, axes.bottom + 29.0], "IQM of success over all runs (%)", 11.0, "middle", 0.0, r##"fill="#333""##);
    for (k, agent) in agents.iter().enumerate() {
        let y = axes.y(agents.len() as f64 - k as f64 - 0.5);
        canvas.text([axes.left - 8.0, y + 4.0], agent, 11.0, "end", 0.0, r##"fill="#333""##);
        let per_env: Vec<Vec<f64>> = table
            .envs
            .iter()
            .map(|env| table.entry(env, agent).map(|e| e.per_seed.iter().map(|s| s.success).collect()).unwrap_or_default())
            .collect();
        let Some((point, [lo, hi])) = iqm_ci95(&per_env) else { continue };
        let runs: usize = per_env.iter().map(Vec::len).sum();
        let envs = per_env.iter().filter(|s| !s.is_empty()).count();
        let tooltip = format!("{agent}: IQM {point:.1} % [{lo:.1}, {hi:.1}] over {runs} runs on {envs} envs");
        canvas.line([axes.x(lo), y], [axes.x(hi), y], colour(k), 6.0, r#"stroke-opacity="0.35" stroke-linecap="round""#);
        let attrs = format!(r#"class="iqm" data-agent="{}""#, esc(agent));
        canvas.circle([axes.x(point), y], 5.0, colour(k), &attrs, Some(&tooltip));
    }
    Chart {
        name: "aggregate-iqm".to_string(),
        svg: canvas.finish("aggregate", "aggregate-iqm", "all envs: interquartile mean, 95% stratified bootstrap"),
    }
}

/// Success during training on one env (the preset's `eval_at` and the final evaluation): per
/// agent the mean over seeds with its 95% bootstrap band. `None` without learning curves.
pub fn success_curves(table: &Table, env: &str) -> Option<Chart> {
    let final_steps = table.final_steps?;
    if table.budgets.is_empty() {
        return None;
    }
    let mut canvas = Canvas::new(480.0, 270.0);
    let axes = Axes::new([56.0, 30.0, 340.0, 220.0], [0.0, final_steps as f64], [0.0, 100.0]);
    axes.draw(&mut canvas, "updates", "success (%)", true);
    for (k, agent) in table.agents.iter().enumerate() {
        let Some(entry) = table.entry(env, agent) else { continue };
        // (steps, mean, interval) at each budget, then the final evaluation.
        let mut points: Vec<(f64, f64, [f64; 2])> =
            entry.curve.iter().filter_map(|b| Some((b.steps as f64, b.mean?, b.ci95.unwrap_or([b.mean?; 2])))).collect();
        if let Some(mean) = entry.mean {
            points.push((final_steps as f64, mean, entry.ci95.unwrap_or([mean; 2])));
        }
        if points.is_empty() {
            continue;
        }
        let band: Vec<[f64; 2]> =
            points.iter().map(|&(s, _, [_, hi])| axes.xy([s, hi])).chain(points.iter().rev().map(|&(s, _, [lo, _])| axes.xy([s, lo]))).collect();
        canvas.polygon(&band, colour(k), r#"fill-opacity="0.15""#);
        let line: Vec<[f64; 2]> = points.iter().map(|&(s, m, _)| axes.xy([s, m])).collect();
        let attrs = format!(r#"class="success-curve" data-agent="{}""#, esc(agent));
        canvas.polyline(&line, colour(k), 2.0, &attrs, Some(&format!("{agent} on {env}")));
        for &[x, y] in &line {
            canvas.circle([x, y], 2.5, colour(k), "", None);
        }
        legend(&mut canvas, 350.0, 40.0 + 16.0 * k as f64, colour(k), agent);
    }
    Some(Chart { name: format!("curve-{}", file_part(env)), svg: canvas.finish("success-curves", &format!("curve-{env}"), env) })
}

fn legend(canvas: &mut Canvas, x: f64, y: f64, colour: &str, text: &str) {
    canvas.line([x, y - 4.0], [x + 16.0, y - 4.0], colour, 3.0, "");
    canvas.text([x + 20.0, y], text, 10.0, "start", 0.0, r##"fill="#333""##);
}

/// Values between the 1st and 99th percentile: the y range of a loss chart, so one early spike
/// does not flatten every curve (points beyond are drawn at the frame).
fn robust_range(values: &mut [f64]) -> [f64; 2] {
    quantile_pair(values, [0.01, 0.99])
}

/// One loss of one agent on one env over training: a thin line per run, their mean in bold and
/// the band between the lowest and highest run.
pub fn loss_curves(env: &str, agent: &str, agent_index: usize, metric: &str, runs: &[&RunLosses]) -> Option<Chart> {
    let series: Vec<(&str, &Vec<[f64; 2]>)> =
        runs.iter().filter_map(|r| Some((r.name.as_str(), r.series.get(metric)?))).filter(|(_, s)| !s.is_empty()).collect();
    let mut values: Vec<f64> = series.iter().flat_map(|(_, s)| s.iter().map(|p| p[1])).filter(|v| v.is_finite()).collect();
    if values.is_empty() {
        return None;
    }
    let y_range = robust_range(&mut values);
    let max_step = series.iter().flat_map(|(_, s)| s.iter().map(|p| p[0])).fold(0.0, f64::max);
    let mut canvas = Canvas::new(340.0, 230.0);
    let axes = Axes::new([62.0, 30.0, 326.0, 186.0], [0.0, max_step], y_range);
    axes.draw(&mut canvas, "updates", metric, true);
    let clamp = |[x, y]: [f64; 2]| axes.xy([x, y.clamp(axes.y_range[0], axes.y_range[1])]);
    let finite = |s: &[[f64; 2]]| -> Vec<[f64; 2]> { s.iter().filter(|p| p[1].is_finite()).map(|&p| clamp(p)).collect() };
    // The mean and band at the steps every run logged.
    let first = series[0].1;
    let common: Vec<(f64, Vec<f64>)> = first
        .iter()
        .filter_map(|&[step, _]| {
            let at: Vec<f64> = series.iter().filter_map(|(_, s)| s.iter().find(|p| p[0] == step).map(|p| p[1])).filter(|v| v.is_finite()).collect();
            (at.len() == series.len()).then_some((step, at))
        })
        .collect();
    if series.len() > 1 && !common.is_empty() {
        let extreme = |f: fn(f64, f64) -> f64, init: f64| -> Vec<[f64; 2]> {
            common.iter().map(|(s, v)| clamp([*s, v.iter().copied().fold(init, f)])).collect()
        };
        let mut band = extreme(f64::max, f64::NEG_INFINITY);
        band.extend(extreme(f64::min, f64::INFINITY).into_iter().rev());
        canvas.polygon(&band, colour(agent_index), r#"fill-opacity="0.15""#);
    }
    // Several runs: thin and light under their bold mean; a single run is the curve itself.
    let (width, opacity) = if series.len() > 1 { (1.0, 0.45) } else { (2.0, 1.0) };
    for (name, s) in &series {
        let attrs = format!(r#"class="run-curve" data-run="{}" stroke-opacity="{opacity}""#, esc(name));
        canvas.polyline(&finite(s), colour(agent_index), width, &attrs, Some(name));
    }
    if series.len() > 1 && !common.is_empty() {
        let mean: Vec<[f64; 2]> = common.iter().map(|(s, v)| clamp([*s, v.iter().sum::<f64>() / v.len() as f64])).collect();
        canvas.polyline(&mean, colour(agent_index), 2.2, r#"class="mean-curve""#, Some(&format!("mean of {} runs", series.len())));
    }
    let caption = format!("{agent} · {env} · {} run{}", series.len(), if series.len() == 1 { "" } else { "s" });
    let name = format!("loss-{}-{}-{}", file_part(env), file_part(agent), file_part(metric));
    Some(Chart { svg: canvas.finish("loss-curves", &name, &caption), name })
}

/// A top-down view of `grid` (x right, y up, as the recordings show it: the maze file's first
/// row at the bottom) sized to `max_side` pixels, with the walls drawn; returns the canvas and
/// the world-to-pixel axes.
fn maze_canvas(grid: &MazeGrid, max_side: f64, top: f64) -> (Canvas, Axes) {
    let cell = (max_side / grid.rows().max(grid.cols()) as f64).min(36.0);
    let (w, h) = (cell * grid.cols() as f64, cell * grid.rows() as f64);
    // At least wide enough for the caption.
    let mut canvas = Canvas::new((w + 16.0).max(280.0), h + top + 8.0);
    let half = CELL_SIZE / 2.0;
    let x_range = [grid.cell_center((0, 0))[0] - half, grid.cell_center((0, grid.cols() - 1))[0] + half];
    let y_range = [grid.cell_center((0, 0))[1] - half, grid.cell_center((grid.rows() - 1, 0))[1] + half];
    let axes = Axes::new([8.0, top, 8.0 + w, top + h], x_range, y_range);
    for i in 0..grid.rows() {
        for j in 0..grid.cols() {
            if !grid.is_free((i, j)) {
                let [x, y] = axes.xy([grid.cell_center((i, j))[0] - half, grid.cell_center((i, j))[1] + half]);
                canvas.rect([x, y, cell, cell], "#4a4a4a", r#"class="wall""#, None);
            }
        }
    }
    (canvas, axes)
}

/// Where a dataset's rows are: each free cell coloured by its share of the most visited cell's
/// rows (white: never visited), walls dark. A linear scale: the oracle's data covers every cell
/// within a factor of a few, which a log scale would paint one colour.
pub fn coverage(map: &DatasetMap) -> Chart {
    let grid = &map.grid;
    let (mut canvas, axes) = maze_canvas(grid, 420.0, 38.0);
    let max = map.visits.iter().flatten().copied().max().unwrap_or(0);
    let half = CELL_SIZE / 2.0;
    let cell_px = axes.x(CELL_SIZE) - axes.x(0.0);
    for (i, j) in grid.free_cells() {
        let visits = map.visits[i][j];
        let level = if max == 0 { 0.0 } else { visits as f64 / max as f64 };
        let fill = if visits == 0 { "#ffffff".to_string() } else { heat(level) };
        let [cx, cy] = grid.cell_center((i, j));
        let [x, y] = axes.xy([cx - half, cy + half]);
        let share = 100.0 * visits as f64 / map.rows.max(1) as f64;
        let tooltip = format!("cell ({i}, {j}): {visits} rows ({share:.2} %)");
        canvas.rect([x, y, cell_px, cell_px], &fill, r##"class="cell" stroke="#ddd" stroke-width="0.5""##, Some(&tooltip));
    }
    let visited = map.visits.iter().flatten().filter(|&&v| v > 0).count();
    let details = format!("{} rows, {visited} of {} cells visited", map.rows, grid.num_free());
    canvas.text([8.0, 30.0], &details, 10.0, "start", 0.0, r##"fill="#555""##);
    let name = format!("coverage-{}", file_part(&map.env));
    Chart { svg: canvas.finish("coverage", &name, &map.env), name }
}

/// A colour from pale yellow (`level` near 0) to dark red (1).
fn heat(level: f64) -> String {
    let (from, to) = ([255.0, 237.0, 160.0], [189.0, 0.0, 38.0]);
    let c: Vec<u8> = (0..3).map(|k| (from[k] + (to[k] - from[k]) * level.clamp(0.0, 1.0)).round() as u8).collect();
    format!("#{:02x}{:02x}{:02x}", c[0], c[1], c[2])
}

/// Evaluation episodes over the maze: green reached the goal, red did not; a dot at each start,
/// a ring of the success radius at each goal.
pub fn trajectories(grid: &MazeGrid, env: &str, agent: &str, seed: u64, paths: &[EpisodePath], success_radius: f64) -> Chart {
    let (mut canvas, axes) = maze_canvas(grid, 360.0, 26.0);
    let metres = axes.x(1.0) - axes.x(0.0);
    for p in paths {
        let (stroke, outcome) = if p.success { ("#1a9850", "reached") } else { ("#d73027", "failed") };
        let points: Vec<[f64; 2]> = p.xy.iter().map(|q| axes.xy([f64::from(q[0]), f64::from(q[1])])).collect();
        let attrs = format!(r#"class="path" data-success="{}" stroke-opacity="0.8""#, p.success);
        let tooltip = format!("episode {} (task {}): {outcome}", p.episode, p.task);
        canvas.polyline(&points, stroke, 1.6, &attrs, Some(&tooltip));
        if let Some(&start) = points.first() {
            canvas.circle(start, 3.0, "#222", "", None);
        }
        let ring = format!(r#"fill-opacity="0" stroke="{stroke}" stroke-width="1.5""#);
        canvas.circle(axes.xy(p.goal_xy), (success_radius * metres).max(3.0), "none", &ring, Some(&format!("goal of episode {}", p.episode)));
    }
    let reached = paths.iter().filter(|p| p.success).count();
    let caption = format!("{agent} · seed {seed} · {reached}/{} reached", paths.len());
    let name = format!("paths-{}-{}", file_part(env), file_part(agent));
    Chart { svg: canvas.finish("trajectories", &name, &caption), name }
}
