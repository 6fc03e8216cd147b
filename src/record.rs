//! rerun recordings of rollouts: one `.rrd` file per run, written with the rerun 0.36.3 Rust SDK.
//!
//! Open a file with the viewer of the same version: `pip install rerun-sdk==0.36.3`, then
//! `rerun out.rrd`. Newer viewers migrate older files on load (0.41 opens 0.36 files), but `.rrd`
//! is only guaranteed readable by the next version, so match the version when in doubt.
//!
//! World coordinates are the env's: metres, maze on the xy plane, z up. Entity paths:
//!
//! | entity | archetype | logged |
//! |---|---|---|
//! | `/` | `ViewCoordinates` (right-handed, z up) | static |
//! | `/readme` | `TextDocument` (markdown: versions, this table) | static |
//! | `/env/spec` | `TextDocument` (the env spec JSON, verbatim) | static |
//! | `/maze/walls` | `Boxes3D`, one per merged wall rectangle, 2 m tall | static |
//! | `/maze/start`, `/maze/goal` | `Boxes3D`, flat cell markers on the floor | static |
//! | `/episodes/<index>/path` | `LineStrips3D`, the torso path; green = success, red = failure | static |
//! | `/episodes/<index>/start`, `.../goal` | `Points3D`, the episode's start and goal | static |
//! | `/episodes/<index>/waypoints` | `Points3D`, the oracle's subgoals (when there are any) | static |
//! | `/episodes/<index>/torso` | `Points3D`, the torso at each step | `step` timeline |
//! | `/episodes/<index>/torso_z` | `Scalars`, torso height (ant only) | `step` timeline |
//! | `/episodes/<index>/action` | `Scalars`, one series per action dimension (`a0`, ...) | `step` timeline |
//! | `/episodes/<index>/subgoal` | `Points3D`, the agent's subgoal or target landmark (HIQL, QPHIL) | `step` timeline |
//! | `/episodes/<index>/value` | `Scalars`, the agent's `V(s, g)` (agents with a value) | `step` timeline |
//! | `/episodes/<index>/events` | `TextLog`, the agent's events, one line per step that has any | `step` timeline |
//! | `/episodes/<index>/<kind>` | a plan as `LineStrips3D` (`plan`), other event kinds as `Points3D` (`reached`, `left_plan`, `plan_misses_goal`) | `step` timeline |
//! | `/summary/success`, `/summary/steps` | `Scalars`, 1/0 and episode length | `episode` timeline |
//! | `/dataset/paths` | `LineStrips3D`, one torso path per dataset trajectory | static |
//! | `/dataset/coverage` | `Boxes3D`, a floor tile per free cell coloured by visits | static |
//! | `/landmarks/map`, `/landmarks/centres` | `Points3D`, a lattice over the free cells coloured by landmark, and the decoded landmarks (QPHIL) | static |
//! | `/run/config`, `/eval/report` | `TextDocument`, the run file and the evaluation report (`eval --record`) | static |
//! | `/curves/<split>/<metric>` | `Scalars`, the training curves (`train.rrd`) | `train_step` timeline |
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
use rerun::external::re_log_encoding::DecoderApp;
use rerun::log::{Chunk, LogMsg};
use rerun::{
    ApplicationId, Boxes3D, LineStrips3D, Points3D, RecordingStream, RecordingStreamBuilder, Scalars, SeriesLines, TextDocument, TextLog, TimeColumn,
    ViewCoordinates, components::FillMode, datatypes::Rgba32,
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

const WALL_COLOR: Rgba32 = Rgba32::from_rgb(130, 130, 140);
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

/// Floor markers are thin boxes just above z = 0 so they neither hide nor z-fight the paths.
const FLOOR_MARKER_HALF_HEIGHT: f32 = 0.01;
/// Point-mass traces have no height; draw them just above the floor markers.
const FLAT_PATH_Z: f64 = 0.1;
const PATH_RADIUS: f32 = 0.05;
const MARKER_RADIUS: f32 = 0.3;
const WAYPOINT_RADIUS: f32 = 0.15;
const TORSO_RADIUS: f32 = 0.25;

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
}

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
        let recorder = Recorder { stream, temp_path, final_path: path.to_path_buf(), committed: false };
        recorder.stream.log_static("/", &ViewCoordinates::RIGHT_HAND_Z_UP())?;
        recorder.stream.log_static("readme", &TextDocument::from_markdown(readme()))?;
        recorder.log_document("env/spec", spec_json)?;
        Ok(recorder)
    }

    /// Logs the maze once, as static geometry: merged wall boxes and the start and goal cells.
    pub fn log_maze(&self, grid: &MazeGrid) -> anyhow::Result<()> {
        let walls = grid.wall_boxes_merged();
        self.stream.log_static(
            "maze/walls",
            &Boxes3D::from_centers_and_half_sizes(
                walls.iter().map(|w| w.center.map(|v| v as f32)),
                walls.iter().map(|w| w.half_size.map(|v| v as f32)),
            )
            .with_colors([WALL_COLOR])
            .with_fill_mode(FillMode::Solid),
        )?;
        self.stream.log_static("maze/start", &cell_marker(grid, grid.start(), "start", START_COLOR))?;
        self.stream.log_static("maze/goal", &cell_marker(grid, grid.goal(), "goal", GOAL_COLOR))?;
        Ok(())
    }

    /// Logs an offline dataset, statically: the torso path of each trajectory (one line strip
    /// each, all in `/dataset/paths`) and the per-cell visit counts as floor tiles coloured from
    /// blue (rare) to red (most visited), with the count as label, in `/dataset/coverage`.
    pub fn log_dataset(&self, grid: &MazeGrid, paths: &[Vec<[f64; 2]>], visits: &[Vec<u64>]) -> anyhow::Result<()> {
        let strips = paths.iter().map(|p| p.iter().map(|&xy| lifted(xy, FLAT_PATH_Z as f32)).collect::<Vec<_>>());
        self.stream.log_static("dataset/paths", &LineStrips3D::new(strips).with_radii([PATH_RADIUS / 2.0]).with_colors([TORSO_COLOR]))?;
        let max = visits.iter().flatten().copied().max().unwrap_or(0).max(1);
        let cells: Vec<(CellIdx, u64)> = grid.free_cells().map(|(i, j)| ((i, j), visits[i][j])).collect();
        let half_cell = (CELL_SIZE / 2.0) as f32;
        let heat = |v: u64| {
            let t = ((1 + v) as f32).ln() / ((1 + max) as f32).ln();
            Rgba32::from_rgb((255.0 * t) as u8, 60, (255.0 * (1.0 - t)) as u8)
        };
        self.stream.log_static(
            "dataset/coverage",
            &Boxes3D::from_centers_and_half_sizes(
                cells.iter().map(|&(c, _)| {
                    let [x, y] = grid.cell_center(c);
                    [x as f32, y as f32, FLOOR_MARKER_HALF_HEIGHT]
                }),
                cells.iter().map(|_| [half_cell, half_cell, FLOOR_MARKER_HALF_HEIGHT]),
            )
            .with_colors(cells.iter().map(|&(_, v)| heat(v)))
            .with_fill_mode(FillMode::Solid)
            .with_labels(cells.iter().map(|&(c, v)| format!("cell {c:?}: {v} visits"))),
        )?;
        Ok(())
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
        let positions: Vec<[f32; 3]> = episode
            .xy
            .iter()
            .enumerate()
            .map(|(k, &[x, y])| {
                let z = episode.torso_z.get(k).copied().unwrap_or(FLAT_PATH_Z);
                [x as f32, y as f32, z as f32]
            })
            .collect();
        let outcome =
            if episode.success { format!("reached the goal in {} steps", episode.steps) } else { format!("failed after {} steps", episode.steps) };

        // Static: what the episode looked like as a whole.
        self.stream.log_static(
            format!("{root}/path"),
            &LineStrips3D::new([positions.iter().copied()])
                .with_radii([PATH_RADIUS])
                .with_colors([if episode.success { SUCCESS_COLOR } else { FAILURE_COLOR }])
                .with_labels([format!("episode {index} (task {}): {outcome}", episode.task)])
                // 100 overlapping labels near the start cell are unreadable; hovering shows them.
                .with_show_labels(false),
        )?;
        for (name, xy, color) in [("start", episode.start_xy, START_COLOR), ("goal", episode.goal_xy, GOAL_COLOR)] {
            self.stream.log_static(
                format!("{root}/{name}"),
                &Points3D::new([lifted(xy, MARKER_RADIUS)])
                    .with_radii([MARKER_RADIUS])
                    .with_colors([color])
                    .with_labels([format!("episode {index} {name}")])
                    .with_show_labels(false),
            )?;
        }
        if !episode.waypoints.is_empty() {
            self.stream.log_static(
                format!("{root}/waypoints"),
                &Points3D::new(episode.waypoints.iter().map(|&xy| lifted(xy, WAYPOINT_RADIUS)))
                    .with_radii([WAYPOINT_RADIUS])
                    .with_colors([WAYPOINT_COLOR]),
            )?;
        }

        // Per step: one column send per entity. Styling is static so it is stored once.
        let torso = format!("{root}/torso");
        self.stream.log_static(torso.as_str(), &Points3D::update_fields().with_radii([TORSO_RADIUS]).with_colors([TORSO_COLOR]))?;
        self.stream.send_columns(torso.as_str(), [step_column(positions.len())], Points3D::new(positions).columns_of_unit_batches()?)?;
        if !episode.subgoals.is_empty() {
            let subgoal = format!("{root}/subgoal");
            self.stream.log_static(subgoal.as_str(), &Points3D::update_fields().with_radii([WAYPOINT_RADIUS]).with_colors([SUBGOAL_COLOR]))?;
            self.stream.send_columns(
                subgoal.as_str(),
                [step_column(episode.subgoals.len())],
                Points3D::new(episode.subgoals.iter().map(|&xy| lifted(xy, WAYPOINT_RADIUS))).columns_of_unit_batches()?,
            )?;
        }
        self.log_events(&root, &episode.events)?;
        self.send_step_series(&format!("{root}/value"), &episode.values)?;
        self.send_step_series(&format!("{root}/torso_z"), &episode.torso_z)?;
        if action_dim > 0 {
            let action = format!("{root}/action");
            self.stream.log_static(action.as_str(), &SeriesLines::new().with_names((0..action_dim).map(|d| format!("a{d}"))))?;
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

    /// An agent's events on the step timeline, one send per entity: a text line each in
    /// `{root}/events`, and their points under `{root}/{kind}` (a plan as a path through its
    /// landmarks, a reached landmark as a point).
    fn log_events(&self, root: &str, events: &[AgentEvent]) -> anyhow::Result<()> {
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
        let mut kinds: Vec<&str> = events.iter().map(|e| e.kind).collect();
        kinds.sort_unstable();
        kinds.dedup();
        for kind in kinds {
            let drawn: Vec<&AgentEvent> = events.iter().filter(|e| e.kind == kind && !e.points.is_empty()).collect();
            if drawn.is_empty() {
                continue;
            }
            let entity = format!("{root}/{kind}");
            let lift = |p: &[f32; 2]| [p[0], p[1], WAYPOINT_RADIUS];
            let labels = drawn.iter().map(|e| e.label.clone());
            if drawn.iter().any(|e| e.points.len() > 1) {
                self.stream.log_static(entity.as_str(), &LineStrips3D::update_fields().with_radii([PATH_RADIUS]).with_colors([PLAN_COLOR]))?;
                let strips = drawn.iter().map(|e| e.points.iter().map(lift).collect::<Vec<_>>());
                self.stream.send_columns(
                    entity.as_str(),
                    [steps(&drawn)],
                    LineStrips3D::new(strips).with_labels(labels).columns_of_unit_batches()?,
                )?;
            } else {
                self.stream.log_static(entity.as_str(), &Points3D::update_fields().with_radii([MARKER_RADIUS]).with_colors([PLAN_COLOR]))?;
                let points = drawn.iter().map(|e| lift(&e.points[0]));
                self.stream.send_columns(entity.as_str(), [steps(&drawn)], Points3D::new(points).with_labels(labels).columns_of_unit_batches()?)?;
            }
        }
        Ok(())
    }

    /// The agent's landmarks, statically: sample points of the free cells coloured by their
    /// landmark (`landmarks/map`) and each landmark's decoded position (`landmarks/centres`).
    pub fn log_landmarks(&self, points: &[[f32; 2]], tokens: &[u32], centres: &[[f32; 2]]) -> anyhow::Result<()> {
        ensure!(points.len() == tokens.len(), "{} landmark map points for {} tokens", points.len(), tokens.len());
        self.stream.log_static(
            "landmarks/map",
            &Points3D::new(points.iter().map(|p| [p[0], p[1], FLOOR_MARKER_HALF_HEIGHT]))
                .with_radii([0.2])
                .with_colors(tokens.iter().map(|&t| landmark_color(t)))
                .with_labels(tokens.iter().map(|t| format!("landmark {t}")))
                .with_show_labels(false),
        )?;
        self.stream.log_static(
            "landmarks/centres",
            &Points3D::new(centres.iter().map(|p| [p[0], p[1], MARKER_RADIUS]))
                .with_radii([MARKER_RADIUS])
                .with_colors((0..centres.len()).map(|t| landmark_color(t as u32)))
                .with_labels((0..centres.len()).map(|t| format!("{t}"))),
        )?;
        Ok(())
    }

    /// One scalar per step on the step timeline, in one send; nothing for an empty series.
    fn send_step_series(&self, entity: &str, values: &[f64]) -> anyhow::Result<()> {
        if !values.is_empty() {
            self.stream.send_columns(entity, [step_column(values.len())], Scalars::new(values.iter().copied()).columns_of_unit_batches()?)?;
        }
        Ok(())
    }

    /// Logs a whole training curve in one call: `values[k]` at training step `steps[k]`.
    pub fn log_curve(&self, entity: &str, steps: &[i64], values: &[f64]) -> anyhow::Result<()> {
        ensure!(steps.len() == values.len(), "curve {entity}: {} steps for {} values", steps.len(), values.len());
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
    /// Short archetype names, e.g. `Boxes3D`.
    pub archetypes: BTreeSet<String>,
    /// Component identifiers, e.g. `Boxes3D:half_sizes`.
    pub components: BTreeSet<String>,
    /// Timelines the entity's data is indexed by; empty when it is all static.
    pub timelines: BTreeSet<String>,
    /// Rows over all chunks: a `send_columns` of `n` steps adds `n`, a `log_static` adds 1.
    pub rows: usize,
    /// The texts of the entity's `TextDocument`s.
    pub documents: Vec<String>,
}

/// Reads a `.rrd` file back (with rerun's own decoder) and lists its entities by path, in
/// rerun's canonical form with a leading slash (`/maze/walls`). Used by the tests; also handy
/// to inspect a recording without a viewer.
pub fn read_recording(path: &Path) -> anyhow::Result<BTreeMap<String, RecordedEntity>> {
    let file = File::open(path).with_context(|| format!("cannot open recording {}", path.display()))?;
    let messages = DecoderApp::decode_eager(BufReader::new(file)).with_context(|| format!("{} is not a rerun recording", path.display()))?;
    let text_component = TextDocument::descriptor_text().component;
    let mut entities: BTreeMap<String, RecordedEntity> = BTreeMap::new();
    for message in messages {
        let message = message.with_context(|| format!("decoding recording {}", path.display()))?;
        let LogMsg::ArrowMsg(_, arrow_msg) = message else {
            continue;
        };
        let chunk = Chunk::from_arrow_msg(&arrow_msg).with_context(|| format!("decoding a data chunk of {}", path.display()))?;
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

/// The `/readme` document: which tools wrote the file, what opens it, where things are.
fn readme() -> String {
    let rerun_version = rerun::build_info().version;
    format!(
        "# waymark recording\n\n\
         Written by waymark {} with the rerun Rust SDK {rerun_version}. \
         Open it with the viewer of the same version: `pip install rerun-sdk=={rerun_version}`, \
         then `rerun <file>.rrd`.\n\n\
         * `/env/spec`: the env spec (JSON) the run was made with\n\
         * `/maze/walls`, `/maze/start`, `/maze/goal`: the maze (metres, z up)\n\
         * `/episodes/<index>/path`: the torso path (green: reached the goal, red: failed), \
         with `start`, `goal` and `waypoints` markers beside it\n\
         * `/episodes/<index>/torso`, `torso_z`, `action`: per-step data, \
         on the `{STEP_TIMELINE}` timeline\n\
         * `/summary/success`, `/summary/steps`: one value per episode, \
         on the `{EPISODE_TIMELINE}` timeline\n\
         * `/dataset/paths`, `/dataset/coverage`: a dataset's trajectories and per-cell visits \
         (from `waymark dataset inspect --record`)\n",
        env!("CARGO_PKG_VERSION"),
    )
}

/// A flat floor box covering one cell.
fn cell_marker(grid: &MazeGrid, cell: CellIdx, name: &str, color: Rgba32) -> Boxes3D {
    let [x, y] = grid.cell_center(cell);
    let half_cell = (CELL_SIZE / 2.0) as f32;
    Boxes3D::from_centers_and_half_sizes([[x as f32, y as f32, FLOOR_MARKER_HALF_HEIGHT]], [[half_cell, half_cell, FLOOR_MARKER_HALF_HEIGHT]])
        .with_colors([color])
        .with_fill_mode(FillMode::Solid)
        .with_labels([format!("{name} cell {cell:?}")])
}

/// A point at `xy`, raised so a sphere of `radius` sits on the floor.
fn lifted([x, y]: [f64; 2], radius: f32) -> [f32; 3] {
    [x as f32, y as f32, radius]
}

/// Steps `0..len` on the step timeline.
fn step_column(len: usize) -> TimeColumn {
    TimeColumn::new_sequence(STEP_TIMELINE, 0..len as i64)
}
