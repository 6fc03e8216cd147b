//! `waymark dataset validate`: the checks D4RL's `check_antmaze_datasets.py` makes, and more.
//!
//! Shapes and finiteness are enforced when a file is read ([`Dataset::new`]); what remains is
//! checked here: positions only jump where a trajectory ends, trajectory lengths match what the
//! collector says, actions lie in the action space, and, against the env the file names, that
//! every position is inside a free cell and that replaying stored actions from stored states
//! gives the stored next observations.

use serde::Serialize;
use waymark_envs::{Env, MazeEnv, MazeEnvConfig};

use crate::dataset::{Dataset, Matrix, Split};
use crate::error::DatasetError;

/// Largest torso displacement (m) within one step that is not a reset. The ant covers at most
/// about 0.3 m per 0.1 s step and the point mass 0.2 m, so a larger jump means two episodes were
/// glued together. (D4RL's check uses 5 m.)
pub const MAX_STEP_DISPLACEMENT: f64 = 1.0;
/// Transitions replayed against the physics.
const REPLAYED_TRANSITIONS: usize = 200;
/// Largest difference between a replayed and a stored next observation. States are stored as
/// float32 (relative error 6e-8) and five physics steps amplify that only a little.
const REPLAY_TOLERANCE: f64 = 1e-3;

/// One named check and what it found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Check {
    pub name: &'static str,
    pub passed: bool,
    pub detail: String,
}

/// Every check of one dataset.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CheckReport {
    pub checks: Vec<Check>,
}

impl CheckReport {
    pub fn passed(&self) -> bool {
        self.checks.iter().all(|c| c.passed)
    }
}

fn check(name: &'static str, passed: bool, detail: String) -> Check {
    Check { name, passed, detail }
}

/// Runs every check; `env` is the env the data claims to come from (checks that need it are
/// skipped without one).
pub fn validate(d: &Dataset, env: Option<&MazeEnvConfig>) -> Result<CheckReport, DatasetError> {
    let mut checks = vec![check("arrays", true, format!("{} rows, observations {}, actions {}, all finite", d.rows(), d.obs_dim(), d.action_dim()))];
    checks.push(check_jumps(d));
    checks.push(check_trajectories(d));
    checks.push(check_actions(d));
    if let Some(config) = env {
        let mut env = MazeEnv::new(config.clone())?;
        checks.push(check_dims(d, &env));
        checks.push(check_free_cells(d, config));
        if let (Some(qpos), Some(qvel)) = (d.qpos(), d.qvel())
            && qpos.cols() == env.qpos().len()
        {
            checks.push(check_replay(d, qpos, qvel, &mut env)?);
        }
    }
    Ok(CheckReport { checks })
}

/// An error naming `path` unless the dataset fits the env `config` describes: the check every
/// consumer of a dataset makes before using it. Its observation and action sizes must be the
/// env's, its actions inside the action space [-1, 1], and a file that names its env (a
/// waymark file) must come from the same robot and maze.
pub fn ensure_fits(path: &std::path::Path, d: &Dataset, config: &MazeEnvConfig) -> Result<(), DatasetError> {
    if let Some(meta) = &d.metadata
        && (meta.env.robot != config.robot || meta.env.maze.name != config.maze.name)
    {
        return Err(DatasetError::file(
            path,
            format!(
                "was collected with the {} in the {} maze ({}), not the {} in the {} maze: use the env id of the data",
                meta.env.robot.name(),
                meta.env.maze.name,
                meta.env_id,
                config.robot.name(),
                config.maze.name
            ),
        ));
    }
    let (obs, act) = (config.robot.obs_dim(), config.robot.action_dim());
    if d.obs_dim() != obs || d.action_dim() != act {
        return Err(DatasetError::file(
            path,
            format!(
                "holds observations of {} numbers and actions of {}, but the {} {} env observes {obs} and acts with {act}",
                d.obs_dim(),
                d.action_dim(),
                config.maze.name,
                config.robot.name()
            ),
        ));
    }
    let actions = d.actions().data();
    if let Some(first) = actions.iter().position(|a| !(-1.0..=1.0).contains(a)) {
        let outside = actions.iter().filter(|a| !(-1.0..=1.0).contains(*a)).count();
        return Err(DatasetError::file(
            path,
            format!(
                "has {outside} action values outside the action space [-1, 1], the first {} in row {}: rescale or clip the actions",
                actions[first],
                first / d.action_dim()
            ),
        ));
    }
    Ok(())
}

fn xy(d: &Dataset, row: usize) -> [f64; 2] {
    let o = d.observations().row(row);
    [f64::from(o[0]), f64::from(o[1])]
}

fn check_jumps(d: &Dataset) -> Check {
    let jumps: Vec<usize> = d
        .transition_rows()
        .iter()
        .map(|&i| i as usize)
        .filter(|&i| {
            let (a, b) = (xy(d, i), xy(d, i + 1));
            (a[0] - b[0]).hypot(a[1] - b[1]) > MAX_STEP_DISPLACEMENT
        })
        .collect();
    let detail = match jumps.first() {
        None => format!("no position jump over {MAX_STEP_DISPLACEMENT} m inside a trajectory"),
        Some(first) => format!("{} transitions jump over {MAX_STEP_DISPLACEMENT} m inside a trajectory, the first at row {first}", jumps.len()),
    };
    check("jumps only at trajectory ends", jumps.is_empty(), detail)
}

fn check_trajectories(d: &Dataset) -> Check {
    let lengths: Vec<usize> = d.trajectories().map(|r| r.len()).collect();
    let (min, max) = (lengths.iter().min().copied().unwrap_or(0), lengths.iter().max().copied().unwrap_or(0));
    let summary = format!("{} trajectories of {min}..{max} rows", lengths.len());
    let Some(meta) = &d.metadata else {
        return check("trajectory ends", true, summary);
    };
    let c = &meta.collector;
    let episodes = match meta.split {
        Split::Train => c.episodes,
        Split::Val => c.val_episodes(),
    };
    let passed = lengths.len() == episodes && lengths.iter().all(|&l| l == c.steps + 1);
    let detail = format!("{summary}; the collector wrote {episodes} episodes of {} rows", c.steps + 1);
    check("trajectory ends", passed, detail)
}

fn check_actions(d: &Dataset) -> Check {
    let outside = d.actions().data().iter().filter(|a| !(-1.0..=1.0).contains(*a)).count();
    check("actions in [-1, 1]", outside == 0, format!("{outside} action values outside [-1, 1]"))
}

fn check_dims(d: &Dataset, env: &MazeEnv) -> Check {
    let (obs, act) = (env.observation_space().dim(), env.action_space().dim());
    let mut problems = Vec::new();
    if d.obs_dim() != obs {
        problems.push(format!("observations have {} numbers, the env's {obs}", d.obs_dim()));
    }
    if d.action_dim() != act {
        problems.push(format!("actions have {} numbers, the env's {act}", d.action_dim()));
    }
    for (name, m, want) in [("qpos", d.qpos(), env.qpos().len()), ("qvel", d.qvel(), env.qvel().len())] {
        if let Some(m) = m.filter(|m| m.cols() != want) {
            problems.push(format!("{name} has {} numbers, the env's {want}", m.cols()));
        }
    }
    let passed = problems.is_empty();
    let detail = if passed { format!("observation {obs} and action {act} fit the env") } else { problems.join("; ") };
    check("sizes fit the env", passed, detail)
}

fn check_free_cells(d: &Dataset, config: &MazeEnvConfig) -> Check {
    let grid = &config.maze.grid;
    let outside: Vec<usize> = (0..d.rows()).filter(|&i| !grid.cell_of(xy(d, i)).is_some_and(|c| grid.is_free(c))).collect();
    let detail = match outside.first() {
        None => format!("all {} positions lie in free cells of {}", d.rows(), config.maze.name),
        Some(first) => format!("{} positions lie outside the free cells, the first at row {first}", outside.len()),
    };
    check("positions inside the maze", outside.is_empty(), detail)
}

fn check_replay(d: &Dataset, qpos: &Matrix, qvel: &Matrix, env: &mut MazeEnv) -> Result<Check, DatasetError> {
    let rows = d.transition_rows();
    let stride = (rows.len() / REPLAYED_TRANSITIONS).max(1);
    let f64s = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<_>>();
    let (mut worst, mut worst_row) = (0.0f64, 0);
    let mut replayed = 0;
    for &i in rows.iter().step_by(stride) {
        let i = i as usize;
        env.set_state(&f64s(qpos.row(i)), &f64s(qvel.row(i)))?;
        let next = env.step_physics(&f64s(d.actions().row(i)))?;
        let error = next.iter().zip(d.observations().row(i + 1)).map(|(a, &b)| (a - f64::from(b)).abs()).fold(0.0, f64::max);
        if error > worst {
            (worst, worst_row) = (error, i);
        }
        replayed += 1;
    }
    Ok(check(
        "physics replays the data",
        worst <= REPLAY_TOLERANCE,
        format!("{replayed} transitions replayed, largest difference {worst:.2e} (row {worst_row}, tolerance {REPLAY_TOLERANCE:.0e})"),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collect::collect;
    use crate::dataset::DatasetParts;
    use crate::settings::{CollectSettings, DatasetKind};
    use waymark_envs::maze::builtin_maze;
    use waymark_envs::{Robot, TaskSet};

    #[test]
    fn collected_data_passes_and_damaged_data_fails() {
        let config = MazeEnvConfig::new(builtin_maze("medium").unwrap(), Robot::Ant, TaskSet::D4rl);
        let settings = CollectSettings { episodes: 2, steps: 60, ..CollectSettings::d4rl(DatasetKind::Play, 1) };
        let (d, val) = collect("antmaze-medium-play-v0", &config, &settings, &|| {}).unwrap();
        let report = validate(&d, Some(&config)).unwrap();
        assert!(report.passed(), "{report:#?}");
        assert_eq!(report.checks.len(), 7);
        assert!(validate(&val, Some(&config)).unwrap().passed());

        // Glue the two episodes into one trajectory: a jump inside it, wrong trajectory count.
        let mut glued = d.trajectory_end_flags();
        glued[60] = false;
        let parts = DatasetParts {
            observations: d.observations().clone(),
            actions: d.actions().clone(),
            qpos: d.qpos().cloned(),
            qvel: d.qvel().cloned(),
            goals: None,
            trajectory_end: glued.clone(),
        };
        let bad = Dataset::new(parts.clone(), d.metadata.clone()).unwrap();
        let report = validate(&bad, Some(&config)).unwrap();
        let failed: Vec<&str> = report.checks.iter().filter(|c| !c.passed).map(|c| c.name).collect();
        assert!(failed.contains(&"trajectory ends"), "{report:#?}");
        // Replaying across the glued boundary does not reproduce the next episode's start.
        assert!(failed.contains(&"physics replays the data") || failed.contains(&"jumps only at trajectory ends"));

        // Actions changed after collection do not replay.
        let mut actions = d.actions().data().to_vec();
        actions.iter_mut().for_each(|a| *a = -*a);
        let flipped = DatasetParts { actions: Matrix::new(d.rows(), 8, actions).unwrap(), trajectory_end: d.trajectory_end_flags(), ..parts };
        let report = validate(&Dataset::new(flipped, None).unwrap(), Some(&config)).unwrap();
        assert!(report.checks.iter().any(|c| c.name == "physics replays the data" && !c.passed), "{report:#?}");

        // Point-mass data does not fit the ant env.
        let point = MazeEnvConfig::new(builtin_maze("medium").unwrap(), Robot::Point, TaskSet::D4rl);
        let report = validate(&d, Some(&point)).unwrap();
        assert!(report.checks.iter().any(|c| c.name == "sizes fit the env" && !c.passed));
    }
}
