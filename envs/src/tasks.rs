//! Evaluation tasks: where an episode starts and where its goal is.

use serde::{Deserialize, Serialize};

use crate::maze::{CellIdx, MazeGrid};
use rand::RngExt;
use waymark_base::rng::{rng_from_seed, uniform};

/// One fixed start/goal pair in world metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskPair {
    pub start_cell: CellIdx,
    pub goal_cell: CellIdx,
    pub start_xy: [f64; 2],
    pub goal_xy: [f64; 2],
}

/// The tasks an env runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TaskSet {
    /// The D4RL protocol: start at the `S` cell centre (plus the robot's reset noise), goal at
    /// the `G` cell centre plus U(0, 1.5) m per axis, drawn at every reset.
    D4rl,
    /// A fixed list of start/goal pairs, cycled in order over episodes (Random-AntMaze).
    Cycle { pairs: Vec<TaskPair> },
}

impl TaskSet {
    pub fn len(&self) -> usize {
        match self {
            TaskSet::D4rl => 1,
            TaskSet::Cycle { pairs } => pairs.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Upper end of the D4RL goal offset from the goal cell centre, per axis, in metres.
pub const D4RL_GOAL_NOISE: f64 = 1.5;

/// The seed of the rule that draws Random-AntMaze pairs (see [`random_task_pairs`]).
pub const RANDOM_TASK_SEED: u64 = 0;
/// Number of Random-AntMaze pairs per maze.
pub const RANDOM_TASK_COUNT: usize = 50;

/// The Random-AntMaze rule: from a `Pcg64Mcg` seeded with `seed`, draw a start cell and a goal
/// cell uniformly over the free cells (row-major order), keep the pair when its shortest path is
/// at least half the maze's diameter (rounded up), and place each end at its cell centre plus
/// U(-1, 1) m per axis (OGBench's `add_noise`), rounded to the millimetre. Repeat until `count`
/// pairs.
pub fn random_task_pairs(grid: &MazeGrid, seed: u64, count: usize) -> Vec<TaskPair> {
    let free: Vec<CellIdx> = grid.free_cells().collect();
    let min_len = grid.diameter().div_ceil(2);
    let mut rng = rng_from_seed(seed);
    let mut pairs = Vec::with_capacity(count);
    while pairs.len() < count {
        let start_cell = free[rng.random_range(0..free.len())];
        let goal_cell = free[rng.random_range(0..free.len())];
        if grid.path_length(start_cell, goal_cell).is_none_or(|d| d < min_len) {
            continue;
        }
        let mut jitter = |c: CellIdx| {
            let [x, y] = grid.cell_center(c);
            let mm = |v: f64| (v * 1000.0).round() / 1000.0;
            [mm(x + uniform(&mut rng, -1.0, 1.0)), mm(y + uniform(&mut rng, -1.0, 1.0))]
        };
        let start_xy = jitter(start_cell);
        let goal_xy = jitter(goal_cell);
        pairs.push(TaskPair { start_cell, goal_cell, start_xy, goal_xy });
    }
    pairs
}

/// The checked-in Random-AntMaze pairs of the built-in mazes (`envs/mazes/random/<maze>.json`),
/// produced by [`random_task_pairs`] with [`RANDOM_TASK_SEED`] and [`RANDOM_TASK_COUNT`]
/// (`waymark maze random-tasks <maze>` prints them; a test checks they match).
pub const BUILTIN_RANDOM_TASKS: [(&str, &str); 4] = [
    ("medium", include_str!("../mazes/random/medium.json")),
    ("large", include_str!("../mazes/random/large.json")),
    ("ultra", include_str!("../mazes/random/ultra.json")),
    ("extreme", include_str!("../mazes/random/extreme.json")),
];

/// The Random-AntMaze pairs of a maze: the checked-in list for built-ins, the rule otherwise.
pub fn random_tasks_for(maze_name: &str, grid: &MazeGrid) -> Vec<TaskPair> {
    BUILTIN_RANDOM_TASKS
        .iter()
        .find(|(n, _)| *n == maze_name)
        .map(|(_, text)| serde_json::from_str(text).unwrap_or_else(|e| panic!("built-in random tasks of {maze_name}: {e}")))
        .unwrap_or_else(|| random_task_pairs(grid, RANDOM_TASK_SEED, RANDOM_TASK_COUNT))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maze::{BUILTIN_MAZES, builtin_maze};

    #[test]
    fn checked_in_random_tasks_follow_the_rule() {
        for (name, _) in BUILTIN_MAZES {
            let grid = builtin_maze(name).unwrap().grid;
            let checked_in = random_tasks_for(name, &grid);
            assert_eq!(checked_in, random_task_pairs(&grid, RANDOM_TASK_SEED, RANDOM_TASK_COUNT), "{name}");
            assert_eq!(checked_in.len(), 50);
            let half = grid.diameter().div_ceil(2);
            for p in &checked_in {
                assert!(grid.path_length(p.start_cell, p.goal_cell).unwrap() >= half);
                assert_eq!(grid.cell_of(p.start_xy), Some(p.start_cell));
                assert_eq!(grid.cell_of(p.goal_xy), Some(p.goal_cell));
            }
        }
    }
}
