//! The scripted oracle: BFS waypoints through the maze, walked by a trot gait (ant) or by unit
//! steps (point). It produces D4RL-style demonstration data, and its steps-to-goal set the mazes'
//! episode limits.
//!
//! The ant controller follows `shared/notes/scripted-ant-gait.md`: a trot pattern sets hip and
//! ankle targets, a PD loop turns them into torques, and the `omni` steering rule walks straight
//! at the waypoint in the body frame while a turn term holds the heading.
//!
//! Three changes from the notes, all so that a learned policy can imitate the oracle (the
//! datasets exist to be imitated; measurements in `docs/results/gcbc.md`):
//! - The notes' gait runs a free clock (the CPG phase), which the observation does not contain.
//!   Here the phase is read from the legs: the hips' angles and velocities, projected on the trot
//!   pattern of the current walking direction, give the phase the legs are at, and the targets
//!   are set a fixed lead ahead of it. The oracle is then a function of the observation and the
//!   waypoint only.
//! - The notes prefer `diag` steering (walk along the nearest leg diagonal, yaw until it points
//!   at the waypoint), which switches diagonals discontinuously; `omni` is a smooth function of
//!   the bearing. On the same 300 x 1000 medium dataset and budget (GCBC, 10k steps), the
//!   validation BC loss was 0.005 with `omni` data and 0.458 with `diag` data, and the cloned
//!   policy walked twice as fast.
//! - `omni` alone lets the body's yaw drift (it spans about 2.9 rad within an episode of
//!   collector-v3 data), so a cloned policy has to rotate every walking direction by the yaw it
//!   reads from the quaternion. A turn term (`GaitParams::yaw_gain`) holds the heading at 0, so
//!   the body and world frames stay close. GCBC's cloned ant then ends much nearer the goal.

use std::f64::consts::{FRAC_PI_4, PI, TAU};

use serde::{Deserialize, Serialize};

use crate::maze::{CellIdx, MazeGrid};
use crate::robot::Robot;
use waymark_base::rng::{WaymarkRng, standard_normal, uniform};

/// Distance (m) to a path cell's centre at which the navigator moves on to the next cell.
const WAYPOINT_RADIUS: f64 = 1.5;

/// Follows the shortest 4-connected cell path to a goal.
///
/// The waypoint is the centre of the next cell on the path, or the goal xy itself once the next
/// cell is the goal's. The path is replanned whenever the torso is found
/// off it, i.e. in neither the cell it is leaving nor the one it is heading to.
#[derive(Clone, Debug)]
pub struct BfsNavigator {
    grid: MazeGrid,
    goal_xy: [f64; 2],
    /// The planned cells, from the cell where planning happened to the goal cell. Empty until the
    /// first [`BfsNavigator::update`] after a new goal.
    path: Vec<CellIdx>,
    /// Index in `path` of the cell the torso is heading to.
    next: usize,
}

impl BfsNavigator {
    pub fn new(grid: &MazeGrid) -> BfsNavigator {
        BfsNavigator { grid: grid.clone(), goal_xy: [0.0; 2], path: Vec::new(), next: 0 }
    }

    /// Heads for a new goal; the path is planned at the next [`BfsNavigator::update`].
    pub fn set_goal(&mut self, goal_xy: [f64; 2]) {
        self.goal_xy = goal_xy;
        self.path.clear();
        self.next = 0;
    }

    pub fn goal_xy(&self) -> [f64; 2] {
        self.goal_xy
    }

    /// The point the robot should walk to now: the next path cell's centre, or the goal.
    pub fn waypoint(&self) -> [f64; 2] {
        if self.heads_for_goal() { self.goal_xy } else { self.grid.cell_center(self.path[self.next]) }
    }

    /// Whether the waypoint is the goal itself (the next cell is the goal's).
    pub fn heads_for_goal(&self) -> bool {
        self.next + 1 >= self.path.len()
    }

    /// Tracks the robot at `xy` along the path (replanning when it left it) and returns the
    /// current waypoint.
    pub fn update(&mut self, xy: [f64; 2]) -> [f64; 2] {
        // The torso centre always lies in a free cell; anything else (a point outside the grid)
        // keeps the old plan rather than planning from a wall.
        if let Some(cell) = self.grid.cell_of(xy).filter(|&c| self.grid.is_free(c)) {
            let previous = self.next.saturating_sub(1);
            let on_path = self.path.get(self.next) == Some(&cell) || self.path.get(previous) == Some(&cell);
            if !on_path {
                self.plan(cell);
            }
        }
        while self.next + 1 < self.path.len() && distance(xy, self.waypoint()) < WAYPOINT_RADIUS {
            self.next += 1;
        }
        self.waypoint()
    }

    /// A shortest path from `from` to the goal cell: descend the BFS distance map of the goal.
    /// Without one (the goal outside every free cell) the path is just `from`, so the waypoint is
    /// the goal itself.
    fn plan(&mut self, from: CellIdx) {
        self.path.clear();
        self.path.push(from);
        if let Some(goal_cell) = self.grid.cell_of(self.goal_xy) {
            let dist = self.grid.distance_map(goal_cell);
            let mut cell = from;
            while let Some(d) = dist.get(cell).filter(|&d| d > 0) {
                cell = self
                    .grid
                    .free_neighbours(cell)
                    .find(|&n| dist.get(n) == Some(d - 1))
                    .expect("a BFS distance map always has a neighbour one step closer");
                self.path.push(cell);
            }
        }
        self.next = usize::from(self.path.len() > 1);
    }
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Wraps an angle to [-pi, pi).
fn wrap_angle(a: f64) -> f64 {
    (a + PI).rem_euclid(TAU) - PI
}

/// The trot gait's parameters (angles in radians). `Default` is the configuration measured for
/// the D4RL ant (gear 30, 0.1 s control step) in the gait notes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GaitParams {
    /// How far (rad) ahead of the legs' observed trot phase the joint targets are set. The cadence
    /// emerges from it: a larger lead swings the legs sooner. 1.4 rad reproduces the notes'
    /// 1.25 Hz clock (the legs lag that clock's targets by 1.37 rad on average).
    pub phase_lead: f64,
    /// Hip swing amplitude in rad per unit of walking command; the hip joint limit
    /// (±30°) caps the swing.
    pub hip_amplitude: f64,
    /// How far (rad) a swinging leg's ankle bends less than in stance, which lifts the foot.
    pub foot_lift: f64,
    /// Stance ankle angle in rad: how far the shin points downwards (ankle range 30..70°).
    pub stance_ankle: f64,
    /// PD stiffness: normalised torque per rad of joint error (torque = 30 x action in N m).
    pub kp: f64,
    /// PD damping: normalised torque per rad/s of joint velocity.
    pub kd: f64,
    /// Turn command per rad of body yaw away from 0 (world +x), which holds the body's heading.
    pub yaw_gain: f64,
}

impl Default for GaitParams {
    fn default() -> GaitParams {
        GaitParams { phase_lead: 1.4, hip_amplitude: 0.70, foot_lift: 0.30, stance_ankle: 1.05, kp: 2.0, kd: 0.15, yaw_gain: 1.0 }
    }
}

impl GaitParams {
    /// The lower corner of the box [`GaitParams::randomized`] draws from. `kp`, `kd` and
    /// `yaw_gain` stay at their defaults. The box was chosen with the gait before the heading
    /// hold (a probe not kept in the repo, medium, action noise 0.2, 40 episodes per corner):
    /// 14 of the 16 corners reached the goal in 40/40 episodes and two in 38/40; a wider box
    /// (lead 1.7, lift 0.4, amplitude 0.5) had corners that reached 0/40. With the heading hold,
    /// drawn per episode (`waymark rollout ... --random-gait`), 100, 97, 99 and 99 of 100
    /// episodes reached the goal on medium, large, ultra and extreme (`docs/results/oracle.md`).
    pub const RANDOM_LOW: GaitParams =
        GaitParams { phase_lead: 1.2, hip_amplitude: 0.6, foot_lift: 0.2, stance_ankle: 0.95, kp: 2.0, kd: 0.15, yaw_gain: 1.0 };
    /// The upper corner of the box [`GaitParams::randomized`] draws from.
    pub const RANDOM_HIGH: GaitParams =
        GaitParams { phase_lead: 1.5, hip_amplitude: 0.9, foot_lift: 0.35, stance_ankle: 1.15, kp: 2.0, kd: 0.15, yaw_gain: 1.0 };

    /// Per-episode parameters, each field uniform between [`GaitParams::RANDOM_LOW`] and
    /// [`GaitParams::RANDOM_HIGH`]: how robust the oracle is to its gait (`waymark rollout
    /// --random-gait`). Collector versions 2-4 drew one per episode; GCBC cloned that data no
    /// better than the single default gait of version 5 (`docs/results/gcbc.md`).
    pub fn randomized(rng: &mut WaymarkRng) -> GaitParams {
        let (low, high) = (GaitParams::RANDOM_LOW, GaitParams::RANDOM_HIGH);
        let mut draw = |field: fn(&GaitParams) -> f64| uniform(rng, field(&low), field(&high));
        GaitParams {
            phase_lead: draw(|p| p.phase_lead),
            hip_amplitude: draw(|p| p.hip_amplitude),
            foot_lift: draw(|p| p.foot_lift),
            stance_ankle: draw(|p| p.stance_ankle),
            kp: draw(|p| p.kp),
            kd: draw(|p| p.kd),
            yaw_gain: draw(|p| p.yaw_gain),
        }
    }
}

/// The cadence (rad/s, 1.25 Hz) that scales hip velocities against hip angles in the phase
/// estimate: at this cadence a sinusoidal swing traces a circle.
const NOMINAL_CADENCE: f64 = TAU * 1.25;
/// Hip joint limit in rad (±30°).
const HIP_LIMIT: f64 = PI / 6.0;
/// Ankle range in rad (30..70°), as the shin's downward angle.
const ANKLE_RANGE: (f64, f64) = (PI / 6.0, 7.0 * PI / 18.0);

/// Legs 1..4 (front left, front right, back, right back) sit at these body angles.
const LEG_ANGLES: [f64; 4] = [FRAC_PI_4, 3.0 * FRAC_PI_4, 5.0 * FRAC_PI_4, 7.0 * FRAC_PI_4];
/// Trot: legs 1 and 3 swing together, half a cycle from legs 2 and 4.
const LEG_PHASES: [f64; 4] = [0.0, PI, 0.0, PI];
/// Sign of each leg's ankle angle (the ankle axes alternate).
const ANKLE_SIGNS: [f64; 4] = [1.0, -1.0, -1.0, 1.0];
/// The action index of each leg's hip; its ankle follows. Actuators run hip_4, ankle_4, hip_1, ...
const LEG_ACTUATOR: [usize; 4] = [2, 4, 6, 0];

/// Observation layout of the ant: qpos (x, y, z, quaternion w x y z, then hip and ankle of legs
/// 1..4) followed by qvel (6 root velocities, then the 8 joint velocities).
const OBS_JOINTS: usize = 7;
const OBS_JOINT_VELS: usize = 15 + 6;

/// The D4RL ant's walking controller: a trot with PD joint targets, `omni` steering and a heading
/// hold. It has no state: the phase is read from the observed legs (see the module docs).
#[derive(Clone, Debug)]
pub struct AntGait {
    params: GaitParams,
}

impl AntGait {
    pub fn new(params: GaitParams) -> AntGait {
        AntGait { params }
    }

    /// Normalised torques (actuator order) that walk the ant observed as `obs` towards `target`.
    pub fn act(&self, obs: &[f64], target: [f64; 2]) -> [f64; 8] {
        let p = &self.params;
        // Every leg's swing gets the same turn term, which yaws the body back to heading 0.
        let turn = (-p.yaw_gain * body_yaw(obs)).clamp(-1.0, 1.0);
        let swing = hip_swing(omni_steering(obs, target)).map(|s| s + turn);
        let trot_phase = observed_trot_phase(obs, &swing) + p.phase_lead;
        let mut action = [0.0; 8];
        for leg in 0..4 {
            let phase = trot_phase + LEG_PHASES[leg];
            let hip_target = (p.hip_amplitude * swing[leg] * phase.cos()).clamp(-HIP_LIMIT, HIP_LIMIT);
            // Stance while sin(phase) > 0; in swing the ankle straightens to lift the foot.
            let shin_down = (p.stance_ankle - p.foot_lift * (-phase.sin()).max(0.0)).clamp(ANKLE_RANGE.0, ANKLE_RANGE.1);
            let ankle_target = ANKLE_SIGNS[leg] * shin_down;
            for (k, target) in [hip_target, ankle_target].into_iter().enumerate() {
                let joint = 2 * leg + k;
                let error = target - obs[OBS_JOINTS + joint];
                action[LEG_ACTUATOR[leg] + k] = (p.kp * error - p.kd * obs[OBS_JOINT_VELS + joint]).clamp(-1.0, 1.0);
            }
        }
        action
    }
}

/// Each leg's signed hip swing per unit of amplitude for a walking direction: a leg moves its
/// foot along its tangent, so its share of the walk is the walk's component on that tangent.
/// The sign says which way round the leg swings.
fn hip_swing(walk: [f64; 2]) -> [f64; 4] {
    std::array::from_fn(|leg| {
        let tangent = [-LEG_ANGLES[leg].sin(), LEG_ANGLES[leg].cos()];
        walk[0] * tangent[0] + walk[1] * tangent[1]
    })
}

/// The trot phase the legs are at: the hip angles and velocities projected on the pattern the
/// targets follow (leg `i` tracks `swing_i cos(phase + LEG_PHASES_i)`), read as a point on the
/// cycle, `(cos, sin)` ~ `(angle, -velocity / cadence)`.
fn observed_trot_phase(obs: &[f64], swing: &[f64; 4]) -> f64 {
    let (mut cos, mut sin) = (0.0, 0.0);
    for leg in 0..4 {
        let weight = swing[leg] * LEG_PHASES[leg].cos();
        cos += weight * obs[OBS_JOINTS + 2 * leg];
        sin -= weight * obs[OBS_JOINT_VELS + 2 * leg] / NOMINAL_CADENCE;
    }
    sin.atan2(cos)
}

/// The `omni` rule: the unit direction to the target in the body frame.
fn omni_steering(obs: &[f64], target: [f64; 2]) -> [f64; 2] {
    let bearing = wrap_angle((target[1] - obs[1]).atan2(target[0] - obs[0]) - body_yaw(obs));
    [bearing.cos(), bearing.sin()]
}

/// The torso's yaw (rad) from its quaternion.
fn body_yaw(obs: &[f64]) -> f64 {
    let [w, x, y, z] = [obs[3], obs[4], obs[5], obs[6]];
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// How the oracle turns a waypoint into an action.
#[derive(Clone, Debug)]
enum Walker {
    Ant(AntGait),
    /// The point mass moves straight at the waypoint at full speed.
    Point,
}

/// The oracle the CLI rolls out: BFS waypoints plus the robot's walker, with D4RL-style action
/// noise (Gaussian, then clipped to the action space [-1, 1]) and, optionally, D4RL's waypoint
/// jitter.
#[derive(Clone, Debug)]
pub struct OracleNavigator {
    navigator: BfsNavigator,
    walker: Walker,
    action_noise: f64,
    /// Half-width (m) of the square an intermediate waypoint is moved within, drawn afresh at
    /// every step; 0 walks to the cell centres.
    waypoint_jitter: f64,
}

impl OracleNavigator {
    /// `gait` is used by the ant only.
    pub fn new(grid: &MazeGrid, robot: Robot, gait: GaitParams, action_noise: f64) -> OracleNavigator {
        let walker = match robot {
            Robot::Ant => Walker::Ant(AntGait::new(gait)),
            Robot::Point => Walker::Point,
        };
        OracleNavigator { navigator: BfsNavigator::new(grid), walker, action_noise, waypoint_jitter: 0.0 }
    }

    /// Moves every intermediate waypoint (not the goal) by U(-h, h) m per axis, drawn at every
    /// step, as D4RL's data collection did: its navigation policy hands the expert
    /// `_rowcol_to_xy(next_cell, add_random_noise=True)`, a fresh point of a 1 m square
    /// (`maze_size_scaling * 0.25`) each step, so h = 0.5 matches it. (D4RL's square sits at
    /// the cell centre minus 0.5 m per axis, an offset of its own `_xy_to_rowcol` grid; ours is
    /// centred.)
    pub fn with_waypoint_jitter(self, half_width: f64) -> OracleNavigator {
        OracleNavigator { waypoint_jitter: half_width, ..self }
    }

    /// Heads for `goal_xy`, at an episode's start or mid-episode. The walkers keep no state of
    /// their own, so nothing else needs resetting.
    pub fn set_goal(&mut self, goal_xy: [f64; 2]) {
        self.navigator.set_goal(goal_xy);
    }

    /// The current waypoint (after the last [`OracleNavigator::act`]).
    pub fn waypoint(&self) -> [f64; 2] {
        self.navigator.waypoint()
    }

    /// The action for observation `obs` (the robot's; xy comes first).
    pub fn act(&mut self, obs: &[f64], rng: &mut WaymarkRng) -> Vec<f64> {
        let mut waypoint = self.navigator.update([obs[0], obs[1]]);
        if self.waypoint_jitter > 0.0 && !self.navigator.heads_for_goal() {
            for w in &mut waypoint {
                *w += uniform(rng, -self.waypoint_jitter, self.waypoint_jitter);
            }
        }
        let mut action = match &self.walker {
            Walker::Ant(gait) => gait.act(obs, waypoint).to_vec(),
            Walker::Point => {
                let (dx, dy) = (waypoint[0] - obs[0], waypoint[1] - obs[1]);
                let norm = dx.hypot(dy).max(1e-9);
                vec![dx / norm, dy / norm]
            }
        };
        for a in &mut action {
            *a = (*a + self.action_noise * standard_normal(rng)).clamp(-1.0, 1.0);
        }
        action
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, ResetOptions};
    use crate::maze::{MazeFile, builtin_maze};
    use crate::tasks::TaskSet;
    use crate::{MazeEnv, MazeEnvConfig};
    use waymark_base::rng::rng_from_seed;

    /// A loop: the top corridor is the short way from S to G, the bottom one the long way.
    const LOOP_MAZE: &str = "name = \"loop\"\ngrid = \"\"\"\n#######\n#S...G#\n#.###.#\n#.....#\n#######\n\"\"\"\n";

    /// The distinct waypoints a robot sees while moving 0.3 m per step straight at them from
    /// `xy` until it is within 0.3 m of the goal.
    fn waypoints_walked(nav: &mut BfsNavigator, mut xy: [f64; 2]) -> Vec<[f64; 2]> {
        let mut seen: Vec<[f64; 2]> = Vec::new();
        while distance(xy, nav.goal_xy()) > 0.3 {
            let wp = nav.update(xy);
            if seen.last() != Some(&wp) {
                seen.push(wp);
            }
            let d = distance(xy, wp);
            let step = 0.3f64.min(d) / d;
            xy = [xy[0] + step * (wp[0] - xy[0]), xy[1] + step * (wp[1] - xy[1])];
        }
        seen
    }

    #[test]
    fn bfs_waypoints_follow_the_shortest_path_and_replan() {
        let grid = MazeFile::parse(LOOP_MAZE).unwrap().grid;
        let c = |i, j| grid.cell_center((i, j));
        let goal = [c(1, 5)[0] + 0.7, c(1, 5)[1] + 0.3];
        let mut nav = BfsNavigator::new(&grid);
        nav.set_goal(goal);
        assert_eq!(waypoints_walked(&mut nav, c(1, 1)), vec![c(1, 2), c(1, 3), c(1, 4), goal]);

        // Put off the path, in the bottom corridor, it takes the bottom way round.
        nav.set_goal(goal);
        nav.update(c(1, 1));
        assert_eq!(waypoints_walked(&mut nav, c(3, 3)), vec![c(3, 4), c(3, 5), c(2, 5), goal]);

        // A new goal mid-way turns it round.
        let start = c(1, 1);
        nav.set_goal(start);
        assert_eq!(nav.update(c(1, 3)), c(1, 2));
        assert_eq!(waypoints_walked(&mut nav, c(1, 3)), vec![c(1, 2), start]);
    }

    /// Steps to the goal of one oracle episode on `maze`'s D4RL task, `None` if it timed out.
    fn oracle_episode(maze: &str, robot: Robot, gait: GaitParams, seed: u64) -> Option<usize> {
        let config = MazeEnvConfig::new(builtin_maze(maze).unwrap(), robot, TaskSet::D4rl);
        let mut env = MazeEnv::new(config).unwrap();
        let (mut obs, info) = env.reset(Some(seed), &ResetOptions::default()).unwrap();
        let mut rng = rng_from_seed(seed);
        let mut oracle = OracleNavigator::new(env.grid(), robot, gait, 0.2);
        oracle.set_goal(info.goal_xy);
        loop {
            let step = env.step(&oracle.act(&obs, &mut rng)).unwrap();
            if step.terminated {
                return Some(step.info.elapsed_steps);
            }
            if step.truncated {
                return None;
            }
            obs = step.obs;
        }
    }

    #[test]
    fn oracle_ant_walks_medium_with_noise() {
        for seed in 0..2 {
            let steps = oracle_episode("medium", Robot::Ant, GaitParams::default(), seed);
            // 100 measured episodes took 518 steps on average, at most 636; 2 of 100 missed the goal.
            assert!(steps.is_some_and(|s| s < 800), "seed {seed}: {steps:?}");
        }
    }

    #[test]
    fn oracle_point_solves_large() {
        let steps = oracle_episode("large", Robot::Point, GaitParams::default(), 0);
        assert!(steps.is_some_and(|s| s < 400), "{steps:?}");
    }

    #[test]
    fn randomized_gaits_stay_in_their_box_and_vary() {
        let (low, high) = (GaitParams::RANDOM_LOW, GaitParams::RANDOM_HIGH);
        let fields: [fn(&GaitParams) -> f64; 7] =
            [|p| p.phase_lead, |p| p.hip_amplitude, |p| p.foot_lift, |p| p.stance_ankle, |p| p.kp, |p| p.kd, |p| p.yaw_gain];
        let mut rng = rng_from_seed(3);
        let draws: Vec<GaitParams> = (0..1000).map(|_| GaitParams::randomized(&mut rng)).collect();
        for field in fields {
            let (lo, hi) = (field(&low), field(&high));
            assert!(lo <= field(&GaitParams::default()) && field(&GaitParams::default()) <= hi);
            let values: Vec<f64> = draws.iter().map(field).collect();
            assert!(values.iter().all(|v| (lo..=hi).contains(v)), "{lo}..{hi}");
            let spread = values.iter().copied().fold(f64::NEG_INFINITY, f64::max) - values.iter().copied().fold(f64::INFINITY, f64::min);
            assert!(spread >= 0.9 * (hi - lo), "{lo}..{hi}: spread {spread}");
        }
    }
}
