//! `MazeEnvConfig`: what defines a maze env, as plain data (no physics), so datasets and runs
//! can name their env without linking MuJoCo.

use serde::{Deserialize, Serialize};

use crate::maze::MazeFile;
use crate::mjcf::WallLayout;
use crate::robot::Robot;
use crate::tasks::TaskSet;

/// Everything that defines a maze env; serialisable, so a run can rebuild its env.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MazeEnvConfig {
    pub maze: MazeFile,
    pub robot: Robot,
    pub tasks: TaskSet,
    /// Time limit in env steps.
    pub max_episode_steps: usize,
    /// Success when the torso xy is within this many metres of the goal, judged after the step.
    pub success_radius: f64,
    /// Per-cell or merged wall boxes (same walls; merged is faster).
    #[serde(default)]
    pub walls: WallLayout,
}

impl MazeEnvConfig {
    /// The maze's own episode length and success radius (or the robot's default radius).
    pub fn new(maze: MazeFile, robot: Robot, tasks: TaskSet) -> MazeEnvConfig {
        MazeEnvConfig {
            max_episode_steps: maze.episode_steps,
            success_radius: maze.success_radius.unwrap_or(robot.default_success_radius()),
            maze,
            robot,
            tasks,
            walls: WallLayout::default(),
        }
    }
}
