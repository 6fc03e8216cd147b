//! `MazeEnv`: a robot in a maze generated from a grid, with goal-reaching tasks.

use std::collections::BTreeMap;
use std::sync::Arc;

use mujoco_rs::prelude::*;

use crate::config::MazeEnvConfig;
use crate::env::{Env, Info, ResetOptions, Step, clip_action};
use crate::error::EnvError;
use crate::maze::{CELL_SIZE, MazeGrid};
use crate::mjcf::maze_mjcf;
use crate::robot::Robot;
use crate::space::BoxSpace;
use crate::tasks::{D4RL_GOAL_NOISE, TaskSet};
use waymark_base::rng::{WaymarkRng, rng_from_seed, standard_normal, uniform};

/// Reset noise (D4RL `AntEnv.reset_model`): qpos += U(-0.1, 0.1), qvel += 0.1 N(0, 1).
const RESET_NOISE: f64 = 0.1;
/// OGBench settles the robot at the goal with this many random actions before recording the
/// goal observation.
const GOAL_SETTLE_STEPS: usize = 5;

pub struct MazeEnv {
    config: MazeEnvConfig,
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    qpos0: Vec<f64>,
    obs_space: BoxSpace,
    act_space: BoxSpace,
    rng: WaymarkRng,
    goal_xy: [f64; 2],
    goal_obs: Arc<[f64]>,
    task: usize,
    next_task: usize,
    elapsed: usize,
    finished: bool,
    action: Vec<f64>,
}

impl MazeEnv {
    pub fn new(config: MazeEnvConfig) -> Result<MazeEnv, EnvError> {
        if config.tasks.is_empty() {
            return Err(EnvError::InvalidOption("the task list is empty".into()));
        }
        if config.max_episode_steps == 0 {
            return Err(EnvError::InvalidOption("max_episode_steps must be at least 1".into()));
        }
        let xml = maze_mjcf(&config.maze.grid, config.robot, config.walls);
        let model = MjModel::from_xml_string(&xml).map_err(|e| EnvError::Mujoco(e.to_string()))?;
        let model = Arc::new(model);
        let data = MjData::new(model.clone());
        let qpos0 = data.qpos().to_vec();
        let robot = config.robot;
        let obs_space = observation_space(&config.maze.grid, robot);
        let act_space = BoxSpace::symmetric(robot.action_dim(), 1.0);
        let obs_dim = robot.obs_dim();
        Ok(MazeEnv {
            model,
            data,
            qpos0,
            obs_space,
            act_space,
            rng: rng_from_seed(0),
            goal_xy: [0.0; 2],
            goal_obs: vec![0.0; obs_dim].into(),
            task: 0,
            next_task: 0,
            elapsed: 0,
            finished: true,
            action: vec![0.0; robot.action_dim()],
            config,
        })
    }

    pub fn config(&self) -> &MazeEnvConfig {
        &self.config
    }

    pub fn grid(&self) -> &MazeGrid {
        &self.config.maze.grid
    }

    pub fn robot(&self) -> Robot {
        self.config.robot
    }

    /// Seconds of simulated time per env step.
    pub fn control_dt(&self) -> f64 {
        self.data.model().opt().timestep * self.config.robot.frame_skip() as f64
    }

    pub fn goal_xy(&self) -> [f64; 2] {
        self.goal_xy
    }

    pub fn xy(&self) -> [f64; 2] {
        let q = self.data.qpos();
        [q[0], q[1]]
    }

    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// Number of wall geoms in the model (the geoms the MJCF generator names `wall_<k>`).
    pub fn num_wall_geoms(&self) -> usize {
        let model = self.data.model();
        (0..model.ffi().ngeom as usize).filter(|&g| model.id_to_name(MjtObjBase::mjOBJ_GEOM, g).is_some_and(|n| n.starts_with("wall_"))).count()
    }

    /// Sets the physics state (for open-loop replay) and starts a fresh episode clock. The goal
    /// stays as the last reset drew it.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<Vec<f64>, EnvError> {
        let (nq, nv) = (self.qpos0.len(), self.data.qvel().len());
        if qpos.len() != nq || qvel.len() != nv {
            return Err(EnvError::InvalidState(format!("qpos has {} numbers and qvel {}; this model needs {nq} and {nv}", qpos.len(), qvel.len())));
        }
        if let Some(v) = qpos.iter().chain(qvel).find(|v| !v.is_finite()) {
            return Err(EnvError::InvalidState(format!("state contains {v}")));
        }
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.elapsed = 0;
        self.finished = false;
        Ok(self.obs())
    }

    /// Starts a free-running episode for data collection: the robot at `xy` with D4RL's reset
    /// noise, drawn from a stream seeded by `seed`. There is no goal and no time limit: the
    /// collector steps with [`MazeEnv::step_physics`] and picks its own goals.
    pub fn reset_to(&mut self, xy: [f64; 2], seed: u64) -> Vec<f64> {
        self.rng = rng_from_seed(seed);
        self.place_robot(xy);
        self.elapsed = 0;
        self.finished = false;
        self.obs()
    }

    /// The robot at `xy` with D4RL's reset noise drawn from the env stream.
    fn place_robot(&mut self, xy: [f64; 2]) {
        self.data.reset();
        let MazeEnv { model, data, qpos0, rng, .. } = self;
        for (q, q0) in data.qpos_mut().iter_mut().zip(qpos0.iter()) {
            *q = q0 + uniform(rng, -RESET_NOISE, RESET_NOISE);
        }
        for v in data.qvel_mut() {
            *v = RESET_NOISE * standard_normal(rng);
        }
        let q = data.qpos_mut();
        q[0] += xy[0];
        q[1] += xy[1];
        // The noisy free-joint quaternion is normalised here rather than at the first physics
        // step, so the first observation is a valid pose too.
        model.normalize_quat(data.qpos_mut());
        data.forward();
    }

    fn set_xy(&mut self, xy: [f64; 2]) {
        let q = self.data.qpos_mut();
        q[0] = xy[0];
        q[1] = xy[1];
        self.data.forward();
    }

    fn apply_action(&mut self) {
        match self.config.robot {
            Robot::Ant => self.data.ctrl_mut().copy_from_slice(&self.action),
            Robot::Point => {
                let q = self.data.qpos_mut();
                q[0] += Robot::POINT_STEP * self.action[0];
                q[1] += Robot::POINT_STEP * self.action[1];
                self.data.qvel_mut().fill(0.0);
            }
        }
        for _ in 0..self.config.robot.frame_skip() {
            self.data.step();
        }
    }

    /// Applies one action to the physics with no episode bookkeeping (no time limit, no goal
    /// check): open-loop replay uses it to continue past where an episode would end.
    pub fn step_physics(&mut self, action: &[f64]) -> Result<Vec<f64>, EnvError> {
        clip_action(&self.act_space, action, &mut self.action)?;
        self.apply_action();
        let obs = self.obs();
        if obs.iter().any(|v| !v.is_finite()) {
            return Err(EnvError::Mujoco("the simulation diverged (non-finite state)".into()));
        }
        Ok(obs)
    }

    pub fn obs(&self) -> Vec<f64> {
        let mut obs = Vec::with_capacity(self.config.robot.obs_dim());
        obs.extend_from_slice(self.data.qpos());
        if self.config.robot == Robot::Ant {
            obs.extend_from_slice(self.data.qvel());
        }
        obs
    }

    fn goal_distance(&self) -> f64 {
        let [x, y] = self.xy();
        ((x - self.goal_xy[0]).powi(2) + (y - self.goal_xy[1]).powi(2)).sqrt()
    }

    fn info(&self, success: bool) -> Info {
        let mut extras = BTreeMap::new();
        extras.insert("goal_distance", self.goal_distance());
        if self.config.robot == Robot::Ant {
            extras.insert("torso_z", self.data.qpos()[2]);
        }
        Info { success, goal_xy: self.goal_xy, goal_obs: self.goal_obs.clone(), task: self.task, elapsed_steps: self.elapsed, extras }
    }

    fn draw_task(&mut self) -> ([f64; 2], [f64; 2]) {
        let grid = &self.config.maze.grid;
        match &self.config.tasks {
            TaskSet::D4rl => {
                let [gx, gy] = grid.cell_center(grid.goal());
                let goal = [gx + uniform(&mut self.rng, 0.0, D4RL_GOAL_NOISE), gy + uniform(&mut self.rng, 0.0, D4RL_GOAL_NOISE)];
                (grid.cell_center(grid.start()), goal)
            }
            TaskSet::Cycle { pairs } => {
                let p = pairs[self.task];
                (p.start_xy, p.goal_xy)
            }
        }
    }
}

fn observation_space(grid: &MazeGrid, robot: Robot) -> BoxSpace {
    // The walls keep the torso inside the outer wall; the outer wall's far faces bound xy.
    let half = CELL_SIZE / 2.0;
    let [x0, y0] = grid.cell_center((0, 0));
    let [x1, y1] = grid.cell_center((grid.rows() - 1, grid.cols() - 1));
    let n = robot.obs_dim();
    let mut low = vec![f64::NEG_INFINITY; n];
    let mut high = vec![f64::INFINITY; n];
    (low[0], high[0]) = (x0 - half, x1 + half);
    (low[1], high[1]) = (y0 - half, y1 + half);
    if robot == Robot::Ant {
        for k in 3..7 {
            (low[k], high[k]) = (-1.0, 1.0); // unit quaternion
        }
    }
    BoxSpace::new(low, high)
}

impl Env for MazeEnv {
    fn observation_space(&self) -> &BoxSpace {
        &self.obs_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.act_space
    }

    fn max_episode_steps(&self) -> usize {
        self.config.max_episode_steps
    }

    fn num_tasks(&self) -> usize {
        self.config.tasks.len()
    }

    fn reset(&mut self, seed: Option<u64>, options: &ResetOptions) -> Result<(Vec<f64>, Info), EnvError> {
        let n = self.num_tasks();
        if let Some(t) = options.task
            && t >= n
        {
            return Err(EnvError::InvalidOption(format!("task {t} does not exist; this env has {n} tasks")));
        }
        if let Some(seed) = seed {
            self.rng = rng_from_seed(seed);
            self.next_task = 0;
        }
        self.task = options.task.unwrap_or(self.next_task);
        self.next_task = (self.task + 1) % n;
        let (start_xy, goal_xy) = self.draw_task();
        self.goal_xy = goal_xy;

        // The goal observation: the robot settled at the goal (OGBench's `info["goal"]`).
        self.place_robot(goal_xy);
        if self.config.robot == Robot::Ant {
            for _ in 0..GOAL_SETTLE_STEPS {
                for a in self.action.iter_mut() {
                    *a = uniform(&mut self.rng, -1.0, 1.0);
                }
                self.apply_action();
            }
        }
        self.set_xy(goal_xy);
        self.goal_obs = self.obs().into();

        self.place_robot(start_xy);
        self.elapsed = 0;
        self.finished = false;
        let success = self.goal_distance() <= self.config.success_radius;
        Ok((self.obs(), self.info(success)))
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        if self.finished {
            return Err(EnvError::NeedsReset);
        }
        let obs = self.step_physics(action).inspect_err(|e| {
            // A diverged simulation ends the episode; a rejected action does not.
            self.finished = matches!(e, EnvError::Mujoco(_));
        })?;
        self.elapsed += 1;
        let success = self.goal_distance() <= self.config.success_radius;
        let terminated = success;
        let truncated = !terminated && self.elapsed >= self.config.max_episode_steps;
        self.finished = terminated || truncated;
        Ok(Step { obs, reward: f64::from(u8::from(success)), terminated, truncated, info: self.info(success) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maze::builtin_maze;
    use crate::mjcf::WallLayout;

    #[test]
    fn wall_geoms_are_counted_from_the_model() {
        let maze = builtin_maze("medium").unwrap();
        let wall_cells = (0..maze.grid.rows()).flat_map(|i| (0..maze.grid.cols()).map(move |j| (i, j))).filter(|&c| !maze.grid.is_free(c)).count();
        for (layout, expected) in [(WallLayout::PerCell, wall_cells), (WallLayout::Merged, maze.grid.wall_boxes_merged().len())] {
            for robot in [Robot::Ant, Robot::Point] {
                let config = MazeEnvConfig { walls: layout, ..MazeEnvConfig::new(maze.clone(), robot, TaskSet::D4rl) };
                assert_eq!(MazeEnv::new(config).unwrap().num_wall_geoms(), expected, "{layout:?} {robot:?}");
            }
        }
    }
}
