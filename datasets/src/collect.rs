//! Dataset collection with the scripted oracle (BFS waypoints + trot gait), in three kinds:
//!
//! - `play` and `diverse`, as D4RL made them (reference §3.6, `generate_ant_maze_datasets.py`):
//!   an episode starts the robot in a free cell drawn uniformly (D4RL's multi-start), draws one
//!   goal (`diverse`: any free cell; `play`: the maze's hand-picked goal cells, `g`) and walks to
//!   it; once there it keeps steering toward it until the episode's steps run out. Intermediate
//!   waypoints jitter within a 1 m square at every step, as D4RL's navigation policy hands them
//!   to its expert;
//! - `navigate`, as OGBench made its navigate data (reference §5.5): a new goal is drawn
//!   whenever the robot arrives, so one episode crosses many cells; waypoints are the cell
//!   centres. (OGBench draws its goals from the maze's non-corridor cells; ours come from every
//!   free cell, as the `diverse` data of collector v5, which `navigate` reproduces row for row.)
//!
//! Actions get Gaussian noise, then clipping; every episode walks with the default gait.
//! Each episode's randomness comes from its own seed, derived from the run seed and the
//! episode index, so the result does not depend on the number of threads.

use rand::RngExt;
use rayon::prelude::*;
use waymark_base::rng::{WaymarkRng, derive_seed, rng_from_seed, uniform};
use waymark_envs::maze::CellIdx;
use waymark_envs::{EnvError, GaitParams, MazeEnv, MazeEnvConfig, MazeGrid, OracleNavigator};

use crate::dataset::{Dataset, DatasetParts, FORMAT_VERSION, Matrix, Metadata, Split, ends_from_lengths};
use crate::error::DatasetError;
use crate::settings::{CollectSettings, DatasetKind};

/// Half-width (m) of the square D4RL's navigation policy jitters a waypoint within
/// ([`OracleNavigator::with_waypoint_jitter`]).
const D4RL_WAYPOINT_JITTER: f64 = 0.5;

/// A collected goal lies this far (m, per axis, uniform) from its cell centre (OGBench's
/// `add_noise_to_goal`); walls start 2 m from the centre, so goals stay inside their cell.
const GOAL_NOISE: f64 = 1.0;

/// The most rows one collection writes.
pub const MAX_COLLECTED_ROWS: usize = 20_000_000;
/// The largest action noise accepted.
pub const MAX_ACTION_NOISE: f64 = 2.0;

/// The rows of one episode, in the file's layout.
#[derive(Default)]
struct EpisodeRows {
    observations: Vec<f32>,
    actions: Vec<f32>,
    qpos: Vec<f32>,
    qvel: Vec<f32>,
    goals: Vec<f32>,
}

/// A goal xy in a cell of `cells` other than `current` (when there is another).
fn draw_goal(grid: &MazeGrid, cells: &[CellIdx], current: Option<CellIdx>, rng: &mut WaymarkRng) -> [f64; 2] {
    let cell = loop {
        let cell = cells[rng.random_range(0..cells.len())];
        if cells.len() == 1 || Some(cell) != current {
            break cell;
        }
    };
    let [x, y] = grid.cell_center(cell);
    [x + uniform(rng, -GOAL_NOISE, GOAL_NOISE), y + uniform(rng, -GOAL_NOISE, GOAL_NOISE)]
}

fn collect_episode(env: &mut MazeEnv, settings: &CollectSettings, seed: u64) -> Result<EpisodeRows, EnvError> {
    let mut rng = rng_from_seed(seed);
    let config = env.config();
    let (grid, robot, radius) = (config.maze.grid.clone(), config.robot, config.success_radius);
    let free: Vec<CellIdx> = grid.free_cells().collect();
    let goal_cells = match settings.kind {
        DatasetKind::Diverse | DatasetKind::Navigate => free.clone(),
        DatasetKind::Play => config.maze.play_goal_cells(),
    };
    let start = free[rng.random_range(0..free.len())];
    // One gait for every episode, like D4RL's single expert: GCBC cloned the per-episode random
    // gaits of collector v4 (its stride is hidden state the observation does not show) less
    // well (`docs/results/gcbc.md`).
    let gait = GaitParams::default();
    let mut obs = env.reset_to(grid.cell_center(start), rng.random());
    let mut goal = draw_goal(&grid, &goal_cells, Some(start), &mut rng);
    let mut oracle = OracleNavigator::new(&grid, robot, gait, settings.noise);
    if !settings.kind.redraws_goals() {
        oracle = oracle.with_waypoint_jitter(D4RL_WAYPOINT_JITTER);
    }
    oracle.set_goal(goal);

    let rows = settings.steps + 1;
    let mut out = EpisodeRows::default();
    let push = |out: &mut Vec<f32>, v: &[f64]| out.extend(v.iter().map(|&x| x as f32));
    for t in 0..rows {
        let action = oracle.act(&obs, &mut rng);
        push(&mut out.observations, &obs);
        push(&mut out.actions, &action);
        push(&mut out.qpos, env.qpos());
        push(&mut out.qvel, env.qvel());
        push(&mut out.goals, &goal);
        if t + 1 == rows {
            break;
        }
        obs = env.step_physics(&action)?;
        let xy = env.xy();
        if settings.kind.redraws_goals() && (xy[0] - goal[0]).hypot(xy[1] - goal[1]) <= radius {
            goal = draw_goal(&grid, &goal_cells, grid.cell_of(xy), &mut rng);
            oracle.set_goal(goal);
        }
    }
    Ok(out)
}

/// Collects the episodes `first..first + count` in parallel and joins them in order.
fn collect_split(
    config: &MazeEnvConfig,
    settings: &CollectSettings,
    episodes: std::ops::Range<usize>,
    progress: &(dyn Fn() + Sync),
) -> Result<DatasetParts, DatasetError> {
    let per_episode: Vec<EpisodeRows> = episodes
        .into_par_iter()
        .map_init(
            || MazeEnv::new(config.clone()),
            |env, episode| {
                let env = env.as_mut().map_err(|e| DatasetError::Invalid(e.to_string()))?;
                let rows = collect_episode(env, settings, derive_seed(settings.seed, episode as u64))?;
                progress();
                Ok(rows)
            },
        )
        .collect::<Result<_, DatasetError>>()?;
    let rows = per_episode.len() * (settings.steps + 1);
    let join = |field: fn(&EpisodeRows) -> &Vec<f32>| -> Result<Matrix, DatasetError> {
        let data: Vec<f32> = per_episode.iter().flat_map(|e| field(e).iter().copied()).collect();
        let cols = data.len() / rows.max(1);
        Matrix::new(rows, cols, data).map_err(DatasetError::Invalid)
    };
    let trajectory_end = ends_from_lengths(&vec![settings.steps + 1; per_episode.len()]);
    Ok(DatasetParts {
        observations: join(|e| &e.observations)?,
        actions: join(|e| &e.actions)?,
        qpos: Some(join(|e| &e.qpos)?),
        qvel: Some(join(|e| &e.qvel)?),
        goals: Some(join(|e| &e.goals)?),
        trajectory_end,
    })
}

/// Collects the training and validation datasets of `settings` in the env `config` (registered
/// as `env_id`). `progress` is called once per finished episode, from any thread.
pub fn collect(
    env_id: &str,
    config: &MazeEnvConfig,
    settings: &CollectSettings,
    progress: &(dyn Fn() + Sync),
) -> Result<(Dataset, Dataset), DatasetError> {
    if settings.episodes == 0 || settings.steps == 0 {
        return Err(DatasetError::Invalid("a dataset needs at least one episode of at least one step".into()));
    }
    let rows = (settings.episodes + settings.val_episodes()).saturating_mul(settings.steps.saturating_add(1));
    if rows > MAX_COLLECTED_ROWS {
        return Err(DatasetError::Invalid(format!(
            "{} episodes of {} steps are {rows} rows; at most {MAX_COLLECTED_ROWS} are collected at once (20 times D4RL's 1M; about 5 GiB in memory)",
            settings.episodes, settings.steps
        )));
    }
    if !(settings.noise.is_finite() && (0.0..=MAX_ACTION_NOISE).contains(&settings.noise)) {
        return Err(DatasetError::Invalid(format!(
            "action noise must be a number from 0 to {MAX_ACTION_NOISE} (D4RL: 0.2; beyond, clipping to [-1, 1] leaves little of the expert), not {}",
            settings.noise
        )));
    }
    // Fail early, on this thread, if the env cannot be built.
    MazeEnv::new(config.clone())?;
    let metadata = |split| Metadata {
        format_version: FORMAT_VERSION,
        env_id: env_id.to_owned(),
        env: config.clone(),
        collector: settings.clone(),
        split,
        waymark_version: env!("CARGO_PKG_VERSION").to_owned(),
    };
    let train_end = settings.episodes;
    let val_end = train_end + settings.val_episodes();
    let train = collect_split(config, settings, 0..train_end, progress)?;
    let train = Dataset::new(train, Some(metadata(Split::Train))).map_err(DatasetError::Invalid)?;
    let val = collect_split(config, settings, train_end..val_end, progress)?;
    let val = Dataset::new(val, Some(metadata(Split::Val))).map_err(DatasetError::Invalid)?;
    Ok((train, val))
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_envs::maze::builtin_maze;
    use waymark_envs::{Robot, TaskSet};

    fn medium(robot: Robot) -> MazeEnvConfig {
        MazeEnvConfig::new(builtin_maze("medium").unwrap(), robot, TaskSet::D4rl)
    }

    fn small(kind: DatasetKind, episodes: usize, steps: usize) -> CollectSettings {
        CollectSettings { episodes, steps, ..CollectSettings::d4rl(kind, 7) }
    }

    #[test]
    fn collection_is_deterministic_whatever_the_thread_count() {
        let config = medium(Robot::Ant);
        let settings = small(DatasetKind::Diverse, 3, 40);
        let run = |threads| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| collect("antmaze-medium-diverse-v0", &config, &settings, &|| {}).unwrap())
        };
        let (one, _) = run(1);
        let (two, val) = run(2);
        assert_eq!(one, two);
        assert_eq!(one.rows(), 3 * 41);
        assert_eq!(one.num_trajectories(), 3);
        assert_eq!(one.num_transitions(), 3 * 40);
        assert_eq!(one.obs_dim(), 29);
        assert_eq!(val.num_trajectories(), 1);
        assert_eq!(val.metadata.as_ref().unwrap().split, Split::Val);
        // The stored observation is the state before the step: qpos ++ qvel.
        let (q, v) = (one.qpos().unwrap(), one.qvel().unwrap());
        assert_eq!(&one.observations().row(50)[..15], q.row(50));
        assert_eq!(&one.observations().row(50)[15..], v.row(50));
        // Actions are clipped to the action space.
        assert!(one.actions().data().iter().all(|a| (-1.0..=1.0).contains(a)));
    }

    #[test]
    fn d4rl_kinds_keep_one_goal_per_episode_and_navigate_redraws_on_arrival() {
        let config = medium(Robot::Point);
        let grid = config.maze.grid.clone();
        let cell_of = |g: &[f32]| grid.cell_of([f64::from(g[0]), f64::from(g[1])]).unwrap();
        for kind in DatasetKind::ALL {
            let (d, _) = collect("pointmaze-medium-v0", &config, &small(kind, 4, 600), &|| {}).unwrap();
            let goals = d.goals().unwrap();
            let changes = d.transition_rows().iter().filter(|&&i| goals.row(i as usize) != goals.row(i as usize + 1)).count();
            if kind.redraws_goals() {
                // The point mass reaches several goals in 600 steps.
                assert!(changes >= 4 * 3, "{kind:?}: {changes} goal changes");
            } else {
                assert_eq!(changes, 0, "{kind:?}: the goal changed within an episode");
                // It walks to its one goal and stays there: the closest approach is an arrival.
                for rows in d.trajectories() {
                    let goal = goals.row(rows.start);
                    let closest = rows
                        .map(|i| {
                            let o = d.observations().row(i);
                            f64::from(o[0] - goal[0]).hypot(f64::from(o[1] - goal[1]))
                        })
                        .fold(f64::INFINITY, f64::min);
                    assert!(closest <= config.success_radius, "{kind:?}: closest approach {closest} m");
                }
            }
            if kind == DatasetKind::Play {
                let goal_cells = config.maze.play_goal_cells();
                assert!((0..d.rows()).all(|i| goal_cells.contains(&cell_of(goals.row(i)))));
            }
        }
    }

    #[test]
    fn bad_settings_are_errors() {
        let config = medium(Robot::Point);
        let bad = |s: CollectSettings| collect("x", &config, &s, &|| {}).unwrap_err().to_string();
        assert!(bad(small(DatasetKind::Play, 0, 10)).contains("at least one episode"));
        let mut nan = small(DatasetKind::Play, 1, 10);
        nan.noise = f64::NAN;
        assert!(bad(nan).contains("noise"));
    }
}
