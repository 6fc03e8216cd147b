//! rerun recordings of rollouts: one `.rrd` file per run, written with the rerun 0.36.3 Rust SDK.
//!
//! Open a file with the viewer of the same version: `pip install rerun-sdk==0.36.3`, then
//! `rerun out.rrd`. Newer viewers migrate older files on load (0.41 opens 0.36 files), but `.rrd`
//! is only guaranteed readable by the next version, so match the version when in doubt.
//!
//! World coordinates are the env's metres, drawn from above in 2D: x to the right and y down,
//! so the maze looks as its file reads (row 0 at the top). Entity paths:
//!
//! | entity | archetype | logged |
//! |---|---|---|
//! | `/readme` | `TextDocument` (markdown: versions, this table) | static |
//! | `/env/spec` | `TextDocument` (the env spec JSON, verbatim) | static |
//! | `/maze/grid` | `Image`, one pixel per cell (walls dark), placed on the cells by its `Transform3D` | static |
//! | `/maze/start`, `/maze/goal` | `Boxes2D`, the start and goal cells' outlines | static |
//! | `/episodes/<index>/path` | `LineStrips2D`, the torso path; green = success, red = failure | static |
//! | `/episodes/<index>/start`, `.../goal` | `Points2D`, the episode's start and goal | static |
//! | `/episodes/<index>/waypoints` | `Points2D`, the oracle's subgoals (when there are any) | static |
//! | `/episodes/<index>/torso` | `Points2D`, the torso at each step | `step` timeline |
//! | `/episodes/<index>/goal_distance` | `Scalars`, metres from the torso to the goal | `step` timeline |
//! | `/episodes/<index>/torso_z` | `Scalars`, torso height (ant only) | `step` timeline |
//! | `/episodes/<index>/action` | `Scalars`, one series per action dimension (`a0`, ...) | `step` timeline |
//! | `/episodes/<index>/subgoal` | `Points2D`, the agent's subgoal or target landmark (HIQL, QPHIL) | `step` timeline |
//! | `/episodes/<index>/value` | `Scalars`, the agent's `V(s, g)` (agents with a value) | `step` timeline |
//! | `/episodes/<index>/events` | `TextLog`, the agent's events, one line per step that has any | `step` timeline |
//! | `/episodes/<index>/<kind>` | a plan as `LineStrips2D` (`plan`), other event kinds as `Points2D` (`reached`, `left_plan`, `plan_misses_goal`) | `step` timeline |
//! | `/summary/success`, `/summary/steps` | `Scalars`, 1/0 and episode length | `episode` timeline |
//! | `/dataset/paths` | `LineStrips2D`, one torso path per dataset trajectory (the first 500) | static |
//! | `/dataset/coverage` | `Image`, a pixel per cell coloured by its visits, placed as `/maze/grid` | static |
//! | `/landmarks/map`, `/landmarks/centres` | `Points2D`, a lattice over the free cells coloured by landmark, and the decoded landmarks (QPHIL) | static |
//! | `/run/config`, `/eval/report` | `TextDocument`, the run file and the evaluation report (`eval --record`) | static |
//! | `/curves/<split>/<metric>` | `Scalars`, the training curves (`train.rrd`) | `train_step` timeline |
//!
//! Every file also carries a blueprint, the viewer layout made for its kind ([`Layout`]): the
//! maze from above with every episode and a tab per episode, failed ones first, for rollouts
//! and evaluations; coverage and trajectories for datasets; a plot per network for training.
//! Labels are hidden where they would pile up (paths, markers, landmarks); hovering shows them.
//!
//! Everything about an episode is sent in a handful of `send_columns`/`log_static` calls, never
//! one call per step, so recording costs little next to the physics (rerun-io/rerun#6031: per-row
//! scalar logging is slow). The file is written to `<name>.tmp-<pid>` next to the target (the
//! temporary name of every waymark writer, `waymark_base::atomic::temp_path`) and renamed on
//! [`Recorder::finish`], so a killed run never leaves a half-written file under the final name; a recorder dropped without `finish` removes its temporary file. Logging uses no
//! per-thread time state, so episodes may be logged from several threads at once.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail, ensure};
use rerun::blueprint::components::{PanelState, PlayState};
use rerun::blueprint::{
    Blueprint, BlueprintActivation, BlueprintPanel, ContainerLike, Grid, Horizontal, SelectionPanel, Spatial2DView, Tabs, TextDocumentView,
    TextLogView, TimePanel, TimeSeriesView, Vertical,
};
use rerun::external::re_log_encoding::DecoderApp;
use rerun::external::re_sdk_types::blueprint::archetypes::{ContainerBlueprint, ViewBlueprint, ViewContents};
use rerun::log::{Chunk, LogMsg};
use rerun::{
    ApplicationId, Boxes2D, Image, LineStrips2D, Points2D, RecordingStream, RecordingStreamBuilder, Scalars, SeriesLines, SeriesPoints, StoreKind,
    TextDocument, TextLog, TimeColumn, Transform3D, datatypes::Rgba32,
};
use waymark_base::atomic::temp_path;
use waymark_envs::maze::{CELL_SIZE, CellIdx, MazeGrid};
use waymark_envs::{Info, MazeEnv, Robot, Step};
use waymark_learn::AgentEvent;

/// The timeline of per-step data; step `k` is the state after `k` env steps (0 = after reset).
pub const STEP_TIMELINE: &str = "step";
/// The timeline of per-episode summaries, indexed by [`EpisodeTrace::index`].
pub const EPISODE_TIMELINE: &str = "episode";
/// Timeline of training curves: the gradient step.
pub const TRAIN_STEP_TIMELINE: &str = "train_step";

const START_COLOR: Rgba32 = Rgba32::from_rgb(60, 120, 230);
const GOAL_COLOR: Rgba32 = Rgba32::from_rgb(240, 180, 30);
const SUCCESS_COLOR: Rgba32 = Rgba32::from_rgb(40, 170, 80);
const FAILURE_COLOR: Rgba32 = Rgba32::from_rgb(220, 50, 50);
const WAYPOINT_COLOR: Rgba32 = Rgba32::from_rgb(170, 90, 220);
/// An agent's own subgoals (HIQL), pink: apart from the goal (gold) and the oracle's waypoints (purple).
const SUBGOAL_COLOR: Rgba32 = Rgba32::from_rgb(240, 80, 160);
const TORSO_COLOR: Rgba32 = Rgba32::from_rgb(30, 200, 220);
const PLAN_COLOR: Rgba32 = Rgba32::from_rgb(250, 120, 20);

/// A distinct colour per landmark: hues spaced by the golden angle.
fn landmark_color(token: u32) -> Rgba32 {
    let hue = (f64::from(token) * 137.508).rem_euclid(360.0) / 60.0;
    let x = 1.0 - (hue.rem_euclid(2.0) - 1.0).abs();
    let (r, g, b) = match hue as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    let c = |v: f64| (60.0 + 180.0 * v) as u8;
    Rgba32::from_rgb(c(r), c(g), c(b))
}

const FLOOR_COLOR: [u8; 3] = [235, 235, 228];
const WALL_PIXEL: [u8; 3] = [90, 90, 100];
/// Drawn above the maze image and the coverage (draw order 0 and 1).
const PATH_DRAW_ORDER: f32 = 10.0;
const MARKER_DRAW_ORDER: f32 = 20.0;
const PATH_RADIUS: f32 = 0.05;
const MARKER_RADIUS: f32 = 0.3;
const WAYPOINT_RADIUS: f32 = 0.15;
const TORSO_RADIUS: f32 = 0.25;
/// Torso height (m) below which the ant lies on the floor, on its back or side: its torso is a
/// sphere of radius 0.25 that the legs hold at 0.48 m or more while it walks, and in the ultra
/// table's recordings an ant that went below this spent nearly all the rest of its episode there.
pub const FALLEN_TORSO_Z: f64 = 0.35;

/// One rolled-out episode, as the rollout command hands it to [`Recorder::log_episode`].
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeTrace {
    /// Position of the episode in the run; names its entities (`/episodes/<index>/...`).
    pub index: usize,
    /// Index of the env task (start/goal pair) the episode used.
    pub task: usize,
    pub start_xy: [f64; 2],
    pub goal_xy: [f64; 2],
    /// Torso xy after each step; `xy[0]` is the position after reset.
    pub xy: Vec<[f64; 2]>,
    /// Torso height, aligned with `xy`; empty for the point mass, which has none.
    pub torso_z: Vec<f64>,
    /// `actions[k]` is the action applied at step `k` (from state `xy[k]`).
    pub actions: Vec<Vec<f64>>,
    /// Subgoals the oracle steered through, if the policy has any.
    pub waypoints: Vec<[f64; 2]>,
    /// The agent's subgoal xy at each step (HIQL's high policy), aligned with `actions`; empty
    /// for agents without state subgoals.
    pub subgoals: Vec<[f64; 2]>,
    /// The agent's value `V(s, g)` at each step, aligned with `actions`; empty for agents
    /// without a value function.
    pub values: Vec<f64>,
    /// What the agent did along the way (QPHIL's plans and landmarks), for the recording.
    pub events: Vec<AgentEvent>,
    pub success: bool,
    /// Env steps taken (the episode's length).
    pub steps: usize,
}

impl EpisodeTrace {
    /// The trace of episode `index` right after `env.reset` returned `obs` and `info`.
    pub fn start(index: usize, env: &MazeEnv, obs: &[f64], info: &Info) -> EpisodeTrace {
        EpisodeTrace {
            index,
            task: info.task,
            start_xy: env.xy(),
            goal_xy: info.goal_xy,
            xy: vec![env.xy()],
            torso_z: if env.robot() == Robot::Ant { vec![obs[2]] } else { Vec::new() },
            actions: Vec::new(),
            waypoints: Vec::new(),
            subgoals: Vec::new(),
            events: Vec::new(),
            values: Vec::new(),
            success: false,
            steps: 0,
        }
    }

    /// Metres from the torso to the goal at each of `xy`.
    pub fn goal_distances(&self) -> impl Iterator<Item = f64> + '_ {
        self.xy.iter().map(|&xy| distance(xy, self.goal_xy))
    }

    /// How far from the goal the episode ended (m).
    pub fn final_distance(&self) -> f64 {
        distance(*self.xy.last().expect("a trace starts with its reset position"), self.goal_xy)
    }

    /// Whether the episode ended with the ant's torso on the floor ([`FALLEN_TORSO_Z`]), where
    /// it does not walk on; never for the point mass.
    pub fn ended_fallen(&self) -> bool {
        self.torso_z.last().is_some_and(|&z| z < FALLEN_TORSO_Z)
    }

    /// Appends one step: the action applied and where it left the robot.
    pub fn push_step(&mut self, env: &MazeEnv, step: &Step, action: Vec<f64>) {
        self.xy.push(env.xy());
        if env.robot() == Robot::Ant {
            self.torso_z.push(step.obs[2]);
        }
        self.actions.push(action);
        self.steps += 1;
        self.success = step.terminated;
    }
}

/// Euclidean distance between two points of the maze's plane (m).
pub fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// `(episodes, successes)` of each task, for the tasks `0..num_tasks` that have episodes
/// (episode k runs task k mod `num_tasks`).
pub fn task_counts(traces: &[EpisodeTrace], num_tasks: usize) -> Vec<(usize, usize)> {
    (0..num_tasks.min(traces.len()))
        .map(|task| {
            let of_task = traces.iter().filter(|t| t.task == task);
            (of_task.clone().count(), of_task.filter(|t| t.success).count())
        })
        .collect()
}

/// A rerun recording being written; call [`Recorder::finish`] to keep it.
pub struct Recorder {
    stream: RecordingStream,
    temp_path: PathBuf,
    final_path: PathBuf,
    /// Set once the file is renamed to `final_path`; until then `Drop` cleans up the temp file.
    committed: bool,
    /// The text documents logged so far, in order: the layout gives each a tab.
    documents: std::sync::Mutex<Vec<String>>,
}

/// What a recording is for: the viewer layout its blueprint sets up ([`Recorder::send_layout`]).
pub enum Layout<'a> {
    /// Rollouts and evaluations: an overview (the maze from above with every episode beside
    /// the report), then a tab per episode, failed ones first, with its path,
    /// distance to the goal, value and event log, then the documents.
    Episodes(&'a [EpisodeTrace]),
    /// A dataset: its coverage of the maze and its trajectories, beside the documents.
    Dataset,
    /// Training, over the `/curves/<split>/<metric>` entities named here (`<split>/<metric>`,
    /// as `train.rrd` logs them): an overview (every network's loss, the success rate, the
    /// speed), then a tab per network or stage with a plot per quantity, then the documents.
    Training(&'a [String]),
}

/// Curves of at most this many points get markers on their points ([`Recorder::log_curve`]).
const SPARSE_CURVE_POINTS: usize = 20;

/// The most episodes that get a tab of their own (the failed first); the overview shows all.
pub const MAX_EPISODE_TABS: usize = 100;

impl Recorder {
    /// Starts a recording that will end up at `path`, with the env spec (a JSON document) and
    /// the tool versions embedded as static text documents.
    pub fn create(path: &Path, app_id: &str, spec_json: &str) -> anyhow::Result<Recorder> {
        serde_json::from_str::<serde_json::Value>(spec_json).context("the env spec to embed in the recording is not valid JSON")?;
        ensure!(path.file_name().is_some(), "recording path {} does not name a file", path.display());
        let temp_path = temp_path(path);
        let app_id = ApplicationId::try_new(app_id).with_context(|| format!("{app_id:?} cannot be a rerun application id"))?;
        // `enabled(true)`: the user asked for a file, so the `RERUN=off` switch must not
        // silently turn it into a no-op.
        let stream = RecordingStreamBuilder::new(app_id)
            .enabled(true)
            .save(&temp_path)
            .with_context(|| format!("cannot create recording file {}", temp_path.display()))?;
        let recorder = Recorder { stream, temp_path, final_path: path.to_path_buf(), committed: false, documents: Default::default() };
        recorder.stream.log_static("readme", &TextDocument::from_markdown(readme()))?;
        recorder.log_document("env/spec", spec_json)?;
        Ok(recorder)
    }

    /// Logs the maze once, statically: the grid as an image with a pixel per cell, placed on the
    /// cells, and the start and goal cells' outlines.
    pub fn log_maze(&self, grid: &MazeGrid) -> anyhow::Result<()> {
        self.log_grid_image("maze/grid", grid, 0.0, |cell| if grid.is_free(cell) { FLOOR_COLOR } else { WALL_PIXEL })?;
        self.stream.log_static("maze/start", &cell_marker(grid, grid.start(), "start", START_COLOR))?;
        self.stream.log_static("maze/goal", &cell_marker(grid, grid.goal(), "goal", GOAL_COLOR))?;
        self.flush_static()
    }

    /// An image of the grid, a pixel per cell coloured by `color`, at `entity` with the
    /// transform that lays pixel (j, i) on cell (i, j), under what `draw_order` puts above it.
    fn log_grid_image(&self, entity: &str, grid: &MazeGrid, draw_order: f32, color: impl Fn(CellIdx) -> [u8; 3]) -> anyhow::Result<()> {
        let pixels: Vec<u8> = (0..grid.rows()).flat_map(|i| (0..grid.cols()).map(move |j| (i, j))).flat_map(&color).collect();
        let [x, y] = grid.cell_center((0, 0));
        let corner = [(x - CELL_SIZE / 2.0) as f32, (y - CELL_SIZE / 2.0) as f32, 0.0];
        self.stream.log_static(entity, &Transform3D::from_translation_scale(corner, CELL_SIZE as f32))?;
        self.stream.log_static(entity, &Image::from_rgb24(pixels, [grid.cols() as u32, grid.rows() as u32]).with_draw_order(draw_order))?;
        Ok(())
    }

    /// Logs an offline dataset, statically: the torso path of each trajectory (one line strip
    /// each, all in `/dataset/paths`) and the per-cell visit counts as an image over the maze
    /// coloured from blue (rare) to red (most visited), in `/dataset/coverage`.
    pub fn log_dataset(&self, grid: &MazeGrid, paths: &[Vec<[f64; 2]>], visits: &[Vec<u64>]) -> anyhow::Result<()> {
        let strips = paths.iter().map(|p| p.iter().map(|&xy| flat(xy)).collect::<Vec<_>>());
        self.stream.log_static(
            "dataset/paths",
            &LineStrips2D::new(strips).with_radii([PATH_RADIUS / 2.0]).with_colors([TORSO_COLOR]).with_draw_order(PATH_DRAW_ORDER),
        )?;
        let max = visits.iter().flatten().copied().max().unwrap_or(0).max(1);
        let heat = |v: u64| {
            let t = ((1 + v) as f32).ln() / ((1 + max) as f32).ln();
            [(255.0 * t) as u8, 60, (255.0 * (1.0 - t)) as u8]
        };
        self.log_grid_image("dataset/coverage", grid, 1.0, |(i, j)| if grid.is_free((i, j)) { heat(visits[i][j]) } else { WALL_PIXEL })?;
        self.flush_static()
    }

    /// Logs one episode: static path and markers, per-step series in bulk, and its summary.
    pub fn log_episode(&self, episode: &EpisodeTrace) -> anyhow::Result<()> {
        let index = episode.index;
        ensure!(!episode.xy.is_empty(), "episode {index} has no torso positions to record");
        ensure!(
            episode.torso_z.is_empty() || episode.torso_z.len() == episode.xy.len(),
            "episode {index}: {} torso heights for {} positions",
            episode.torso_z.len(),
            episode.xy.len()
        );
        for (name, len) in [("subgoals", episode.subgoals.len()), ("values", episode.values.len())] {
            ensure!(len == 0 || len == episode.actions.len(), "episode {index}: {len} {name} for {} actions", episode.actions.len());
        }
        let action_dim = episode.actions.first().map_or(0, Vec::len);
        if let Some(k) = episode.actions.iter().position(|a| a.len() != action_dim) {
            bail!("episode {index}: action {k} has {} numbers but action 0 has {action_dim}", episode.actions[k].len());
        }
        let root = format!("episodes/{index}");
        let positions: Vec<[f32; 2]> = episode.xy.iter().map(|&xy| flat(xy)).collect();
        let outcome =
            if episode.success { format!("reached the goal in {} steps", episode.steps) } else { format!("failed after {} steps", episode.steps) };

        // Static: what the episode looked like as a whole.
        self.stream.log_static(
            format!("{root}/path"),
            &LineStrips2D::new([positions.iter().copied()])
                .with_radii([PATH_RADIUS])
                .with_colors([if episode.success { SUCCESS_COLOR } else { FAILURE_COLOR }])
                .with_labels([format!("episode {index} (task {}): {outcome}", episode.task)])
                // 100 overlapping labels near the start cell are unreadable; hovering shows them.
                .with_show_labels(false)
                .with_draw_order(PATH_DRAW_ORDER),
        )?;
        for (name, xy, color) in [("start", episode.start_xy, START_COLOR), ("goal", episode.goal_xy, GOAL_COLOR)] {
            self.stream.log_static(format!("{root}/{name}"), &marker([xy], MARKER_RADIUS, color).with_labels([format!("episode {index} {name}")]))?;
        }
        if !episode.waypoints.is_empty() {
            self.stream.log_static(format!("{root}/waypoints"), &marker(episode.waypoints.iter().copied(), WAYPOINT_RADIUS, WAYPOINT_COLOR))?;
        }

        // The styles of the per-step entities, static so they are stored once.
        let torso = format!("{root}/torso");
        let subgoal = format!("{root}/subgoal");
        let action = format!("{root}/action");
        self.stream.log_static(torso.as_str(), &marker_style(TORSO_RADIUS, TORSO_COLOR))?;
        if !episode.subgoals.is_empty() {
            self.stream.log_static(subgoal.as_str(), &marker_style(WAYPOINT_RADIUS, SUBGOAL_COLOR))?;
        }
        if action_dim > 0 {
            self.stream.log_static(action.as_str(), &SeriesLines::new().with_names((0..action_dim).map(|d| format!("a{d}"))))?;
        }
        let drawn_events = drawn_event_kinds(&episode.events);
        self.log_event_styles(&root, &drawn_events)?;
        self.flush_static()?;

        // Per step: one column send per entity.
        self.stream.send_columns(torso.as_str(), [step_column(positions.len())], Points2D::new(positions).columns_of_unit_batches()?)?;
        if !episode.subgoals.is_empty() {
            self.stream.send_columns(
                subgoal.as_str(),
                [step_column(episode.subgoals.len())],
                Points2D::new(episode.subgoals.iter().map(|&xy| flat(xy))).columns_of_unit_batches()?,
            )?;
        }
        self.log_events(&root, &episode.events, &drawn_events)?;
        self.send_step_series(&format!("{root}/value"), &episode.values)?;
        self.send_step_series(&format!("{root}/goal_distance"), &episode.goal_distances().collect::<Vec<_>>())?;
        self.send_step_series(&format!("{root}/torso_z"), &episode.torso_z)?;
        if action_dim > 0 {
            self.stream.send_columns(
                action.as_str(),
                [step_column(episode.actions.len())],
                Scalars::new(episode.actions.iter().flatten().copied()).columns(std::iter::repeat_n(action_dim, episode.actions.len()))?,
            )?;
        }

        // Per episode: the success curve and episode lengths over the run.
        let episode_time = || TimeColumn::new_sequence(EPISODE_TIMELINE, [index as i64]);
        self.stream.send_columns(
            "summary/success",
            [episode_time()],
            Scalars::new([f64::from(u8::from(episode.success))]).columns_of_unit_batches()?,
        )?;
        self.stream.send_columns("summary/steps", [episode_time()], Scalars::new([episode.steps as f64]).columns_of_unit_batches()?)?;
        Ok(())
    }

    /// The static style of each event kind drawn on the maze under `{root}/{kind}`. Event texts
    /// are in the event log; drawn over the maze they would cover each other.
    fn log_event_styles(&self, root: &str, drawn_events: &[DrawnEvents]) -> anyhow::Result<()> {
        for &(kind, _, as_paths) in drawn_events {
            let entity = format!("{root}/{kind}");
            if as_paths {
                self.stream.log_static(
                    entity.as_str(),
                    &LineStrips2D::update_fields()
                        .with_radii([PATH_RADIUS])
                        .with_colors([PLAN_COLOR])
                        .with_show_labels(false)
                        .with_draw_order(PATH_DRAW_ORDER),
                )?;
            } else {
                self.stream.log_static(entity.as_str(), &marker_style(MARKER_RADIUS, PLAN_COLOR))?;
            }
        }
        Ok(())
    }

    /// An agent's events on the step timeline, one send per entity: a text line each in
    /// `{root}/events`, and their points under `{root}/{kind}` (a plan as a path through its
    /// landmarks, a reached landmark as a point), styled by [`Self::log_event_styles`].
    fn log_events(&self, root: &str, events: &[AgentEvent], drawn_events: &[DrawnEvents]) -> anyhow::Result<()> {
        if events.is_empty() {
            return Ok(());
        }
        let steps = |events: &[&AgentEvent]| TimeColumn::new_sequence(STEP_TIMELINE, events.iter().map(|e| e.step as i64).collect::<Vec<_>>());
        // One text row per step: rows logged at the same index shadow each other in rerun's
        // dataframe queries, so the labels of a step's events are joined.
        let mut texts: Vec<(i64, String)> = Vec::new();
        for e in events {
            match texts.last_mut() {
                Some((step, text)) if *step == e.step as i64 => *text = format!("{text}; {}", e.label),
                _ => texts.push((e.step as i64, e.label.clone())),
            }
        }
        self.stream.send_columns(
            format!("{root}/events"),
            [TimeColumn::new_sequence(STEP_TIMELINE, texts.iter().map(|t| t.0).collect::<Vec<_>>())],
            TextLog::update_fields().with_many_text(texts.into_iter().map(|t| t.1)).columns_of_unit_batches()?,
        )?;
        for (kind, drawn, as_paths) in drawn_events {
            let entity = format!("{root}/{kind}");
            let labels = drawn.iter().map(|e| e.label.clone());
            if *as_paths {
                let strips = drawn.iter().map(|e| e.points.clone());
                self.stream.send_columns(
                    entity.as_str(),
                    [steps(drawn)],
                    LineStrips2D::new(strips).with_labels(labels).columns_of_unit_batches()?,
                )?;
            } else {
                let points = drawn.iter().map(|e| e.points[0]);
                self.stream.send_columns(entity.as_str(), [steps(drawn)], Points2D::new(points).with_labels(labels).columns_of_unit_batches()?)?;
            }
        }
        Ok(())
    }

    /// Writes out the static data rerun's batcher holds. `log_static` goes through the batcher
    /// while `send_columns` writes at once, so without this the static styles and the maze
    /// land in the file after the per-step data, and a viewer that draws before it has read
    /// the whole file (a large file loading, `--screenshot-to`) shows the steps unstyled, with
    /// their labels on and no maze under them.
    fn flush_static(&self) -> anyhow::Result<()> {
        self.stream.flush_blocking().context("writing the recording's static data")
    }

    /// The agent's landmarks, statically: sample points of the free cells coloured by their
    /// landmark (`landmarks/map`) and each landmark's decoded position (`landmarks/centres`).
    pub fn log_landmarks(&self, points: &[[f32; 2]], tokens: &[u32], centres: &[[f32; 2]]) -> anyhow::Result<()> {
        ensure!(points.len() == tokens.len(), "{} landmark map points for {} tokens", points.len(), tokens.len());
        self.stream.log_static(
            "landmarks/map",
            &Points2D::new(points.iter().copied())
                // Small enough that the lattice tints the floor without hiding the paths.
                .with_radii([0.08])
                .with_colors(tokens.iter().map(|&t| landmark_color(t)))
                .with_labels(tokens.iter().map(|t| format!("landmark {t}")))
                .with_show_labels(false)
                .with_draw_order(2.0),
        )?;
        self.stream.log_static(
            "landmarks/centres",
            &Points2D::new(centres.iter().copied())
                .with_radii([MARKER_RADIUS])
                .with_colors((0..centres.len()).map(|t| landmark_color(t as u32)))
                .with_labels((0..centres.len()).map(|t| format!("landmark {t}")))
                .with_show_labels(false)
                .with_draw_order(MARKER_DRAW_ORDER),
        )?;
        self.flush_static()
    }

    /// One scalar per step on the step timeline, in one send; nothing for an empty series.
    fn send_step_series(&self, entity: &str, values: &[f64]) -> anyhow::Result<()> {
        if !values.is_empty() {
            self.stream.send_columns(entity, [step_column(values.len())], Scalars::new(values.iter().copied()).columns_of_unit_batches()?)?;
        }
        Ok(())
    }

    /// Logs a whole training curve in one call: `values[k]` at training step `steps[k]`.
    /// A curve of few points (an evaluation's learning curve) is drawn with markers as well:
    /// a line alone shows nothing of a single point.
    pub fn log_curve(&self, entity: &str, steps: &[i64], values: &[f64]) -> anyhow::Result<()> {
        ensure!(steps.len() == values.len(), "curve {entity}: {} steps for {} values", steps.len(), values.len());
        if steps.len() <= SPARSE_CURVE_POINTS {
            self.stream.log_static(entity, &SeriesLines::new().with_widths([1.5]))?;
            self.stream.log_static(entity, &SeriesPoints::new().with_marker_sizes([4.0]))?;
            self.flush_static()?;
        }
        self.stream.send_columns(
            entity,
            [TimeColumn::new_sequence(TRAIN_STEP_TIMELINE, steps.iter().copied())],
            Scalars::new(values.iter().copied()).columns_of_unit_batches()?,
        )?;
        Ok(())
    }

    /// Logs a static text document (a config, a report).
    pub fn log_document(&self, entity: &str, text: &str) -> anyhow::Result<()> {
        self.stream.log_static(entity, &TextDocument::new(text).with_media_type(rerun::MediaType::plain_text()))?;
        self.documents.lock().unwrap_or_else(|p| p.into_inner()).push(entity.to_string());
        Ok(())
    }

    /// Sends the blueprint of `layout`: the viewer opens the file laid out for its job, the
    /// tree and selection panels folded away so the views get the window, playback paused (a
    /// playing or following time cursor narrows every plot to a window around it).
    pub fn send_layout(&self, layout: Layout) -> anyhow::Result<()> {
        let logged = self.documents.lock().unwrap_or_else(|p| p.into_inner()).clone();
        // The latest document first (an evaluation's report before the run's config).
        let mut views: Vec<ContainerLike> =
            logged.iter().rev().map(|e| TextDocumentView::new(e.as_str()).with_contents([format!("/{e}")]).into()).collect();
        views.push(TextDocumentView::new("readme").with_contents(["/readme"]).into());
        let documents: ContainerLike = Tabs::new(views).with_name("documents").into();
        let (root, timeline): (ContainerLike, &str) = match layout {
            Layout::Episodes(traces) => {
                // Beside the maze, the report (the latest document): the per-episode summaries
                // are on the episode timeline, which the step timeline's plots cannot show.
                let report = logged.last().map_or("readme", String::as_str);
                let overview = Horizontal::new([
                    maze_view("all episodes (green: reached the goal, red: failed)", "/episodes/**"),
                    TextDocumentView::new(report).with_contents([format!("/{report}")]).into(),
                ])
                .with_column_shares([3.0, 1.0])
                .with_name("overview");
                let mut order: Vec<&EpisodeTrace> = traces.iter().collect();
                order.sort_by_key(|t| (t.success, t.index));
                let mut tabs: Vec<ContainerLike> = vec![overview.into()];
                tabs.extend(order.into_iter().take(MAX_EPISODE_TABS).map(episode_tab));
                tabs.push(documents);
                (Tabs::new(tabs).into(), STEP_TIMELINE)
            }
            Layout::Dataset => (
                Horizontal::new([maze_view("coverage (blue: rare, red: most visited) and trajectories", "/dataset/**"), documents])
                    .with_column_shares([3.0, 1.0])
                    .into(),
                STEP_TIMELINE,
            ),
            Layout::Training(curves) => {
                let mut groups: BTreeMap<String, BTreeMap<String, Vec<String>>> = BTreeMap::new();
                for curve in curves {
                    let (group, plot) = curve_place(curve);
                    groups.entry(group).or_default().entry(plot).or_default().push(format!("/curves/{curve}"));
                }
                let plot =
                    |name: &str, entities: &[String]| -> ContainerLike { TimeSeriesView::new(name).with_contents(entities.iter().cloned()).into() };
                // The overview: each network's losses, the success rate and the speed.
                let headline = |name: &str| name.ends_with("loss") || name == "evaluation: success rate" || name == "speed: steps per second";
                let overview: Vec<ContainerLike> =
                    groups.values().flatten().filter(|(name, _)| headline(name)).map(|(name, entities)| plot(name, entities)).collect();
                let mut tabs: Vec<ContainerLike> = vec![Grid::new(overview).with_name("overview").into()];
                tabs.extend(
                    groups
                        .iter()
                        .map(|(group, plots)| Grid::new(plots.iter().map(|(name, entities)| plot(name, entities))).with_name(group.as_str()).into()),
                );
                tabs.push(documents);
                (Tabs::new(tabs).into(), TRAIN_STEP_TIMELINE)
            }
        };
        Blueprint::new(root)
            .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
            .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
            .with_time_panel(TimePanel::new().with_timeline(timeline).with_play_state(PlayState::Paused).with_state(PanelState::Collapsed))
            .send(&self.stream, BlueprintActivation::default())?;
        Ok(())
    }

    /// Writes everything out, reporting any write error, and moves the file to its final name.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.stream.flush_blocking().with_context(|| format!("writing recording {}", self.temp_path.display()))?;
        // The file sink writes the footer (chunk manifest) only when it shuts down; without
        // it viewers still read the file but lose random access.
        self.stream.finalize_deferred_sinks();
        std::fs::rename(&self.temp_path, &self.final_path)
            .with_context(|| format!("moving recording {} to {}", self.temp_path.display(), self.final_path.display()))?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if !self.committed {
            // Stop the writer thread first so nothing recreates or keeps writing the file.
            self.stream.finalize_deferred_sinks();
            // Nothing useful to do if removal fails: the name marks the file as incomplete.
            let _ = std::fs::remove_file(&self.temp_path);
        }
    }
}

/// What a recording file holds for one entity.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordedEntity {
    /// Short archetype names, e.g. `Boxes2D`.
    pub archetypes: BTreeSet<String>,
    /// Component identifiers, e.g. `Boxes2D:half_sizes`.
    pub components: BTreeSet<String>,
    /// Timelines the entity's data is indexed by; empty when it is all static.
    pub timelines: BTreeSet<String>,
    /// Rows over all chunks: a `send_columns` of `n` steps adds `n`, a `log_static` adds 1.
    pub rows: usize,
    /// The texts of the entity's `TextDocument`s.
    pub documents: Vec<String>,
}

/// Reads a `.rrd` file back (with rerun's own decoder) and lists the entities of its recording
/// (not of its blueprint, [`read_layout`]) by path, in rerun's canonical form with a leading
/// slash (`/maze/grid`). Used by the tests; also handy to inspect a recording without a viewer.
pub fn read_recording(path: &Path) -> anyhow::Result<BTreeMap<String, RecordedEntity>> {
    let text_component = TextDocument::descriptor_text().component;
    let mut entities: BTreeMap<String, RecordedEntity> = BTreeMap::new();
    for chunk in read_chunks(path, StoreKind::Recording)? {
        let entity = entities.entry(chunk.entity_path().to_string()).or_default();
        entity.rows += chunk.num_rows();
        entity.timelines.extend(chunk.timelines().keys().map(ToString::to_string));
        for descriptor in chunk.component_descriptors() {
            entity.archetypes.extend(descriptor.archetype.map(|a| a.short_name().to_owned()));
            entity.components.insert(descriptor.component.to_string());
        }
        for texts in chunk.iter_slices::<String>(text_component) {
            entity.documents.extend(texts.iter().map(|t| t.as_str().to_owned()));
        }
    }
    Ok(entities)
}

/// One view or container of a recording's blueprint, as [`read_layout`] finds it.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct LayoutPart {
    /// A view's class (`2D`, `TimeSeries`, `TextDocument`, `TextLog`); empty for a container.
    pub class: String,
    /// The name the viewer shows on the view's or container's tab.
    pub name: String,
    /// A view's entity queries, or a container's children (blueprint paths, in order).
    pub contents: Vec<String>,
}

/// A recording's blueprint: its views and containers by blueprint path.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordedLayout {
    pub parts: BTreeMap<String, LayoutPart>,
}

impl RecordedLayout {
    /// The views, in no particular order.
    pub fn views(&self) -> impl Iterator<Item = &LayoutPart> {
        self.parts.values().filter(|p| !p.class.is_empty())
    }

    /// The top container: the one part nobody lists as a child.
    pub fn root(&self) -> Option<&LayoutPart> {
        let children: BTreeSet<&String> = self.parts.values().flat_map(|p| p.class.is_empty().then_some(&p.contents)).flatten().collect();
        let mut roots = self.parts.iter().filter(|(path, _)| !children.contains(path));
        roots.next().filter(|_| roots.next().is_none()).map(|(_, part)| part)
    }

    /// A container's children, in order.
    pub fn children<'a>(&'a self, container: &'a LayoutPart) -> impl Iterator<Item = &'a LayoutPart> {
        container.contents.iter().filter_map(|path| self.parts.get(path))
    }

    /// The names of the top container's parts, in order: the tabs the viewer opens with.
    pub fn top_names(&self) -> Vec<&str> {
        self.root().map(|root| self.children(root).map(|p| p.name.as_str()).collect()).unwrap_or_default()
    }

    /// The views whose queries include `query`.
    pub fn views_showing<'a>(&'a self, query: &'a str) -> impl Iterator<Item = &'a LayoutPart> {
        self.views().filter(move |v| v.contents.iter().any(|q| q == query))
    }
}

/// Reads the blueprint a `.rrd` file carries (the layout [`Recorder::send_layout`] sent).
pub fn read_layout(path: &Path) -> anyhow::Result<RecordedLayout> {
    let class = ViewBlueprint::descriptor_class_identifier().component;
    let name = [ViewBlueprint::descriptor_display_name().component, ContainerBlueprint::descriptor_display_name().component];
    let contents = [ViewContents::descriptor_query().component, ContainerBlueprint::descriptor_contents().component];
    let mut layout = RecordedLayout::default();
    for chunk in read_chunks(path, StoreKind::Blueprint)? {
        let entity = chunk.entity_path().to_string();
        // A view's queries live in a child entity of the view's own.
        let owner = entity.strip_suffix("/ViewContents").unwrap_or(&entity).to_string();
        if !owner.starts_with("/view/") && !owner.starts_with("/container/") {
            continue;
        }
        let part = layout.parts.entry(owner).or_default();
        let last =
            |component| chunk.iter_slices::<String>(component).last().map(|texts| texts.iter().map(|t| t.as_str().to_owned()).collect::<Vec<_>>());
        if let Some(texts) = last(class) {
            part.class = texts.concat();
        }
        for component in name {
            if let Some(texts) = last(component) {
                part.name = texts.concat();
            }
        }
        for component in contents {
            if let Some(texts) = last(component) {
                part.contents = texts;
            }
        }
    }
    Ok(layout)
}

/// The data chunks of the `kind` store (the recording or its blueprint) in a `.rrd` file.
fn read_chunks(path: &Path, kind: StoreKind) -> anyhow::Result<Vec<Chunk>> {
    let file = File::open(path).with_context(|| format!("cannot open recording {}", path.display()))?;
    let messages = DecoderApp::decode_eager(BufReader::new(file)).with_context(|| format!("{} is not a rerun recording", path.display()))?;
    let mut chunks = Vec::new();
    for message in messages {
        let message = message.with_context(|| format!("decoding recording {}", path.display()))?;
        let LogMsg::ArrowMsg(store, arrow_msg) = message else {
            continue;
        };
        if store.kind() == kind {
            chunks.push(Chunk::from_arrow_msg(&arrow_msg).with_context(|| format!("decoding a data chunk of {}", path.display()))?);
        }
    }
    Ok(chunks)
}

/// The `/readme` document: which tools wrote the file, what opens it, where things are.
fn readme() -> String {
    let rerun_version = rerun::build_info().version;
    format!(
        "# waymark recording\n\n\
         Written by waymark {} with the rerun Rust SDK {rerun_version}. \
         Open it with the viewer of the same version: `pip install rerun-sdk=={rerun_version}`, \
         then `rerun <file>.rrd`.\n\n\
         The viewer opens it laid out for its kind: the tabs at the top hold an overview, \
         one tab per episode (failed episodes first) and the documents; hover over a path \
         or a marker for its label.\n\n\
         * `/env/spec`: the env spec (JSON) the run was made with\n\
         * `/maze/grid`, `/maze/start`, `/maze/goal`: the maze from above (metres, \
         x right, y down: row 0 of the maze file at the top)\n\
         * `/episodes/<index>/path`: the torso path (green: reached the goal, red: failed), \
         with `start`, `goal` and `waypoints` markers beside it\n\
         * `/episodes/<index>/torso`, `goal_distance`, `value`, `events`, `torso_z`, `action`: \
         per-step data, on the `{STEP_TIMELINE}` timeline\n\
         * `/summary/success`, `/summary/steps`: one value per episode, \
         on the `{EPISODE_TIMELINE}` timeline\n\
         * `/dataset/paths`, `/dataset/coverage`: a dataset's trajectories and per-cell visits \
         (from `waymark dataset inspect --record`)\n",
        env!("CARGO_PKG_VERSION"),
    )
}

/// One kind of agent event drawn on the maze: its kind, its events that have points, and
/// whether they are drawn as paths (a plan through its landmarks) rather than points.
type DrawnEvents<'a> = (&'static str, Vec<&'a AgentEvent>, bool);

/// The kinds of `events` drawn on the maze (those with points), in name order.
fn drawn_event_kinds(events: &[AgentEvent]) -> Vec<DrawnEvents<'_>> {
    let mut kinds: Vec<&'static str> = events.iter().map(|e| e.kind).collect();
    kinds.sort_unstable();
    kinds.dedup();
    kinds
        .into_iter()
        .filter_map(|kind| {
            let drawn: Vec<&AgentEvent> = events.iter().filter(|e| e.kind == kind && !e.points.is_empty()).collect();
            let as_paths = drawn.iter().any(|e| e.points.len() > 1);
            (!drawn.is_empty()).then_some((kind, drawn, as_paths))
        })
        .collect()
}

/// The maze and the landmark map from above with `contents` (an entity query) over them.
fn maze_view(name: impl Into<String>, contents: &str) -> ContainerLike {
    Spatial2DView::new(name).with_origin("/").with_contents(["/maze/**", "/landmarks/**", contents]).into()
}

/// One episode's tab: its path over the maze beside its distance to the goal, its value (for
/// agents with one) and its event log (for agents with events).
fn episode_tab(trace: &EpisodeTrace) -> ContainerLike {
    let k = trace.index;
    let name = if trace.success {
        format!("✓ {k}: task {}, {} steps", trace.task, trace.steps)
    } else {
        format!("✗ {k}: task {}, {:.1} m short", trace.task, trace.final_distance())
    };
    let root = format!("/episodes/{k}");
    let mut side: Vec<ContainerLike> = vec![TimeSeriesView::new("distance to the goal (m)").with_contents([format!("{root}/goal_distance")]).into()];
    if !trace.values.is_empty() {
        side.push(TimeSeriesView::new("V(s, g)").with_contents([format!("{root}/value")]).into());
    }
    if !trace.events.is_empty() {
        side.push(TextLogView::new("events").with_contents([format!("{root}/events")]).into());
    }
    let path = maze_view(format!("episode {k}"), &format!("{root}/**"));
    Horizontal::new([path, Vertical::new(side).into()]).with_column_shares([3.0, 2.0]).with_name(name).into()
}

/// Where a training curve `<split>/<metric>` is plotted: its group (the network, for the
/// training and validation splits the metric's first part, so `value/loss`,
/// `value.goal_rep/grad_norm` and `value/mean` go together; `speed` for a bare metric such as
/// `steps_per_second`; `evaluation`; or a preparation stage, `prepare/<stage>`) and the plot in
/// the group. A plot holds one quantity: the training and validation values of a metric, or
/// the gradient norms of all the network's parts, never quantities of different scales.
fn curve_place(curve: &str) -> (String, String) {
    // `value.goal_rep/grad_norm` -> `value`.
    let network = |metric: &'_ str| metric.split(['/', '.']).next().unwrap_or(metric).to_owned();
    let (split, metric) = curve.split_once('/').unwrap_or(("", curve));
    let (group, metric) = match (split, metric.split_once('/')) {
        ("eval", _) => ("evaluation".to_owned(), metric),
        ("train" | "val", None) => ("speed".to_owned(), metric),
        ("train" | "val", Some(_)) => (network(metric), metric),
        // `prepare/<stage>/<metric>`: grouped by the metric's network, else by the stage.
        (_, Some((stage, metric))) => (if metric.contains('/') { network(metric) } else { stage.to_owned() }, metric),
        (_, None) => (split.to_owned(), metric),
    };
    let plot = if metric.ends_with("grad_norm") { "gradient norm" } else { metric.strip_prefix(&group).unwrap_or(metric).trim_start_matches('/') };
    let plot = format!("{group}: {}", plot.replace('_', " "));
    (group, plot)
}

/// The outline of one cell.
fn cell_marker(grid: &MazeGrid, cell: CellIdx, name: &str, color: Rgba32) -> Boxes2D {
    let [x, y] = grid.cell_center(cell);
    let half_cell = (CELL_SIZE / 2.0) as f32;
    Boxes2D::from_centers_and_half_sizes([[x as f32, y as f32]], [[half_cell, half_cell]])
        .with_colors([color])
        .with_radii([0.12])
        .with_labels([format!("{name} cell {cell:?}")])
        .with_show_labels(false)
        .with_draw_order(MARKER_DRAW_ORDER)
}

/// Markers at `points`, their labels (if any) shown on hover only.
fn marker(points: impl IntoIterator<Item = [f64; 2]>, radius: f32, color: Rgba32) -> Points2D {
    Points2D::new(points.into_iter().map(flat)).with_radii([radius]).with_colors([color]).with_show_labels(false).with_draw_order(MARKER_DRAW_ORDER)
}

/// The static style of a marker whose positions come per step.
fn marker_style(radius: f32, color: Rgba32) -> Points2D {
    Points2D::update_fields().with_radii([radius]).with_colors([color]).with_show_labels(false).with_draw_order(MARKER_DRAW_ORDER)
}

/// A world xy as the 2D views draw it.
fn flat([x, y]: [f64; 2]) -> [f32; 2] {
    [x as f32, y as f32]
}

/// Steps `0..len` on the step timeline.
fn step_column(len: usize) -> TimeColumn {
    TimeColumn::new_sequence(STEP_TIMELINE, 0..len as i64)
}
