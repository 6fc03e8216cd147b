//! Env families: what one maze becomes under each id pattern. Every maze gets every family, so
//! the id table is (maze x family), generated, never written out by hand.

use serde::{Deserialize, Serialize};
use waymark_envs::tasks::random_tasks_for;
use waymark_envs::{MazeEnvConfig, MazeFile, Robot, TaskSet};

use crate::id::{EnvId, EnvIdError};

pub use waymark_datasets::DatasetKind;

/// How a maze becomes an env.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    /// `antmaze-<maze>-v0`: the ant, D4RL evaluation task.
    Antmaze,
    /// `antmaze-<maze>-play-v0`: the same env, bound to the play dataset.
    AntmazePlay,
    /// `antmaze-<maze>-diverse-v0`: the same env, bound to the diverse dataset.
    AntmazeDiverse,
    /// `antmaze-<maze>-navigate-v0`: the same env, bound to the navigate dataset (OGBench's
    /// protocol: a new goal on each arrival).
    AntmazeNavigate,
    /// `random-antmaze-<maze>-v0`: the ant, 50 fixed long-range start/goal pairs cycled in order.
    RandomAntmaze,
    /// `pointmaze-<maze>-v0`: OGBench's point mass, D4RL evaluation task.
    Pointmaze,
    /// `pointmaze-<maze>-navigate-v0`: the point mass, bound to the navigate dataset (OGBench's
    /// pointmaze-*-navigate data).
    PointmazeNavigate,
    /// `random-pointmaze-<maze>-v0`: the point mass on the random-antmaze task cycle, for
    /// learning checks over many starts and goals in seconds.
    RandomPointmaze,
}

/// The row of the family table.
struct FamilyRow {
    name: &'static str,
    id_prefix: &'static str,
    id_suffix: &'static str,
    robot: Robot,
    random_tasks: bool,
    dataset: Option<DatasetKind>,
}

/// All env ids of this version; a change to what an id means bumps it.
const VERSION: u32 = 0;

impl Family {
    /// Every family, in listing order.
    pub const ALL: [Family; 8] = [
        Family::Antmaze,
        Family::AntmazePlay,
        Family::AntmazeDiverse,
        Family::AntmazeNavigate,
        Family::RandomAntmaze,
        Family::Pointmaze,
        Family::PointmazeNavigate,
        Family::RandomPointmaze,
    ];

    fn row(self) -> FamilyRow {
        let row = |name, id_prefix, id_suffix, robot, random_tasks, dataset| FamilyRow { name, id_prefix, id_suffix, robot, random_tasks, dataset };
        match self {
            Family::Antmaze => row("antmaze", "antmaze-", "", Robot::Ant, false, None),
            Family::AntmazePlay => row("antmaze-play", "antmaze-", "-play", Robot::Ant, false, Some(DatasetKind::Play)),
            Family::AntmazeDiverse => row("antmaze-diverse", "antmaze-", "-diverse", Robot::Ant, false, Some(DatasetKind::Diverse)),
            Family::AntmazeNavigate => row("antmaze-navigate", "antmaze-", "-navigate", Robot::Ant, false, Some(DatasetKind::Navigate)),
            Family::RandomAntmaze => row("random-antmaze", "random-antmaze-", "", Robot::Ant, true, None),
            Family::Pointmaze => row("pointmaze", "pointmaze-", "", Robot::Point, false, None),
            Family::PointmazeNavigate => row("pointmaze-navigate", "pointmaze-", "-navigate", Robot::Point, false, Some(DatasetKind::Navigate)),
            Family::RandomPointmaze => row("random-pointmaze", "random-pointmaze-", "", Robot::Point, true, None),
        }
    }

    /// The family's name, as JSON spells it.
    pub fn name(self) -> &'static str {
        self.row().name
    }

    /// The id of `maze_name` in this family; an error when the name does not fit the id grammar.
    pub fn env_id(self, maze_name: &str) -> Result<EnvId, EnvIdError> {
        let FamilyRow { id_prefix, id_suffix, .. } = self.row();
        format!("{id_prefix}{maze_name}{id_suffix}-v{VERSION}").parse()
    }

    pub fn robot(self) -> Robot {
        self.row().robot
    }

    pub fn dataset(self) -> Option<DatasetKind> {
        self.row().dataset
    }

    /// The env config of `maze` in this family: the maze's own episode length and success radius.
    pub fn config(self, maze: &MazeFile) -> MazeEnvConfig {
        let row = self.row();
        let tasks = if row.random_tasks { TaskSet::Cycle { pairs: random_tasks_for(&maze.name, &maze.grid) } } else { TaskSet::D4rl };
        MazeEnvConfig::new(maze.clone(), row.robot, tasks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn family_names_match_their_json() {
        for family in Family::ALL {
            assert_eq!(serde_json::to_value(family).unwrap(), family.name());
        }
        for kind in DatasetKind::ALL {
            assert_eq!(serde_json::to_value(kind).unwrap(), kind.name());
        }
    }

    #[test]
    fn ids_follow_the_family_patterns() {
        let ids: Vec<String> = Family::ALL.iter().map(|f| f.env_id("my_maze").unwrap().to_string()).collect();
        assert_eq!(
            ids,
            [
                "antmaze-my_maze-v0",
                "antmaze-my_maze-play-v0",
                "antmaze-my_maze-diverse-v0",
                "antmaze-my_maze-navigate-v0",
                "random-antmaze-my_maze-v0",
                "pointmaze-my_maze-v0",
                "pointmaze-my_maze-navigate-v0",
                "random-pointmaze-my_maze-v0",
            ]
        );
        assert!(Family::Antmaze.env_id("bad name").is_err());
    }
}
