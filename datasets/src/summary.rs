//! `waymark dataset inspect`: sizes, trajectory lengths, action statistics and per-cell
//! coverage of a dataset.

use serde::Serialize;
use waymark_envs::maze::CellIdx;
use waymark_envs::{MazeEnvConfig, MazeGrid};

use crate::dataset::{Dataset, Metadata};
use crate::relabel::{RelabelConsistency, relabel_consistency};

/// Per-dimension statistics of the actions.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ActionStats {
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    /// Fraction of action values at the bounds (|a| = 1): how often noise was clipped.
    pub clipped_fraction: f64,
}

/// How often the torso visited each cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Coverage {
    /// Rows of visit counts, `visits[i][j]` for cell (i, j); walls are 0.
    pub visits: Vec<Vec<u64>>,
    pub free_cells: usize,
    pub visited_cells: usize,
    /// Rows whose position lies in no free cell.
    pub rows_outside: usize,
}

#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub rows: usize,
    pub transitions: usize,
    pub trajectories: usize,
    pub trajectory_rows: [usize; 2],
    pub obs_dim: usize,
    pub action_dim: usize,
    pub memory_bytes: usize,
    pub actions: ActionStats,
    /// Mean number of goals a trajectory walked to (from the `goals` array, when present): 1 for
    /// play and diverse data, several for navigate data.
    pub goals_per_trajectory: Option<f64>,
    pub coverage: Option<Coverage>,
    /// How often the expert walks off the shortest path to a relabelled goal (with a maze).
    pub relabel: Option<RelabelConsistency>,
    pub metadata: Option<Metadata>,
}

/// The summary of `d`; with the env it was collected in, its coverage of the maze and the fit
/// of relabelled goals.
pub fn summarize(d: &Dataset, env: Option<&MazeEnvConfig>) -> Summary {
    let grid = env.map(|c| &c.maze.grid);
    let lengths: Vec<usize> = d.trajectories().map(|r| r.len()).collect();
    Summary {
        rows: d.rows(),
        transitions: d.num_transitions(),
        trajectories: d.num_trajectories(),
        trajectory_rows: [lengths.iter().min().copied().unwrap_or(0), lengths.iter().max().copied().unwrap_or(0)],
        obs_dim: d.obs_dim(),
        action_dim: d.action_dim(),
        memory_bytes: d.memory_bytes(),
        actions: action_stats(d),
        goals_per_trajectory: goals_per_trajectory(d),
        coverage: grid.map(|g| coverage(d, g)),
        relabel: env.map(|c| relabel_consistency(d, &c.maze.grid, c.success_radius)),
        metadata: d.metadata.clone(),
    }
}

fn action_stats(d: &Dataset) -> ActionStats {
    let (n, dim) = (d.rows() as f64, d.action_dim());
    let mut sum = vec![0.0; dim];
    let mut sum_sq = vec![0.0; dim];
    let mut clipped = 0usize;
    for i in 0..d.rows() {
        for (k, &a) in d.actions().row(i).iter().enumerate() {
            let a = f64::from(a);
            sum[k] += a;
            sum_sq[k] += a * a;
            clipped += usize::from(a.abs() >= 1.0);
        }
    }
    let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
    let std = sum_sq.iter().zip(&mean).map(|(s, m)| (s / n - m * m).max(0.0).sqrt()).collect();
    ActionStats { mean, std, clipped_fraction: clipped as f64 / (n * dim as f64) }
}

fn goals_per_trajectory(d: &Dataset) -> Option<f64> {
    let goals = d.goals()?;
    let changes = d.transition_rows().iter().filter(|&&i| goals.row(i as usize) != goals.row(i as usize + 1)).count();
    Some((changes + d.num_trajectories()) as f64 / d.num_trajectories() as f64)
}

/// How often the torso of `d` visited each cell of `grid`.
pub fn coverage(d: &Dataset, grid: &MazeGrid) -> Coverage {
    let mut visits = vec![vec![0u64; grid.cols()]; grid.rows()];
    let mut rows_outside = 0;
    for i in 0..d.rows() {
        let o = d.observations().row(i);
        match grid.cell_of([f64::from(o[0]), f64::from(o[1])]).filter(|&c| grid.is_free(c)) {
            Some((ci, cj)) => visits[ci][cj] += 1,
            None => rows_outside += 1,
        }
    }
    let visited_cells = visits.iter().flatten().filter(|&&v| v > 0).count();
    Coverage { visits, free_cells: grid.num_free(), visited_cells, rows_outside }
}

/// The coverage as ASCII: `#` wall, ` ` a free cell never visited, `1`..`9` visits on a log
/// scale relative to the most visited cell.
pub fn heat_map(grid: &MazeGrid, coverage: &Coverage) -> String {
    let max = coverage.visits.iter().flatten().copied().max().unwrap_or(0);
    let level = |v: u64| -> char {
        if v == 0 {
            return ' ';
        }
        let l = (9.0 * ((1 + v) as f64).ln() / ((1 + max) as f64).ln()).ceil().clamp(1.0, 9.0);
        char::from_digit(l as u32, 10).expect("a digit")
    };
    let mut out = String::new();
    for i in 0..grid.rows() {
        for j in 0..grid.cols() {
            let cell: CellIdx = (i, j);
            out.push(if grid.is_free(cell) { level(coverage.visits[i][j]) } else { '#' });
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collect::collect;
    use crate::settings::{CollectSettings, DatasetKind};
    use waymark_envs::maze::builtin_maze;
    use waymark_envs::{MazeEnvConfig, Robot, TaskSet};

    #[test]
    fn coverage_and_action_statistics() {
        let config = MazeEnvConfig::new(builtin_maze("medium").unwrap(), Robot::Point, TaskSet::D4rl);
        let settings = CollectSettings { episodes: 4, steps: 200, ..CollectSettings::d4rl(DatasetKind::Navigate, 2) };
        let (d, _) = collect("pointmaze-medium-v0", &config, &settings, &|| {}).unwrap();
        let s = summarize(&d, Some(&config));
        assert_eq!((s.rows, s.transitions, s.trajectories), (804, 800, 4));
        assert_eq!(s.trajectory_rows, [201, 201]);
        let cov = s.coverage.as_ref().unwrap();
        assert_eq!(cov.visits.iter().flatten().sum::<u64>(), 804);
        assert_eq!(cov.rows_outside, 0);
        assert!(cov.visited_cells > 10 && cov.visited_cells <= cov.free_cells, "{cov:?}");
        // The point mass moves at full speed with noise 0.2: most values sit at the bounds.
        assert!(s.actions.clipped_fraction > 0.2, "{:?}", s.actions);
        // In 200 steps the point mass reaches goals and is given new ones (2.5 per episode here).
        assert!(s.goals_per_trajectory.unwrap() >= 2.0, "{:?}", s.goals_per_trajectory);
        // With one goal per episode the goal array never changes within one.
        let diverse = CollectSettings { kind: DatasetKind::Diverse, ..settings };
        let (d1, _) = collect("pointmaze-medium-v0", &config, &diverse, &|| {}).unwrap();
        let one_goal = summarize(&d1, Some(&config));
        assert_eq!(one_goal.goals_per_trajectory, Some(1.0));
        for fit in [s.relabel.as_ref().unwrap(), one_goal.relabel.as_ref().unwrap()] {
            assert!(fit.pairs > 1000 && (0.0..=1.0).contains(&fit.off_45) && fit.off_90 <= fit.off_45, "{fit:?}");
        }
        let map = heat_map(&config.maze.grid, cov);
        assert_eq!(map.lines().count(), config.maze.grid.rows());
        assert!(map.lines().next().unwrap().chars().all(|c| c == '#'));
        assert!(map.contains('9'));
    }
}
