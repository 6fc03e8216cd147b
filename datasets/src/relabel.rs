//! How well hindsight relabelling fits a dataset: for (state, uniform-future goal) pairs, the
//! angle between where the expert walks next and the shortest path's direction to that goal.
//!
//! Goal-conditioned learners relabel a state with a later state of its trajectory as the goal
//! and clone the action taken (GCBC), or weight it (AWR). When an episode walks to one goal
//! (D4RL), a later state lies on the way and the expert's heading points along the shortest
//! path to it. When the episode draws a new goal on arrival (OGBench's navigate data), a later
//! state is often past a turn the expert had not yet taken toward it, and the label points
//! elsewhere. This module measures that fraction.

use rand::RngExt;
use serde::Serialize;
use std::collections::HashMap;
use waymark_base::rng::rng_from_seed;
use waymark_envs::MazeGrid;
use waymark_envs::maze::{CellIdx, DistanceMap};

use crate::dataset::Dataset;

/// Pairs drawn: enough for the fractions to be within about 0.005 (one standard error).
pub const RELABEL_PAIRS: usize = 10_000;

/// The expert's heading at row `t` is its displacement to row `t + HEADING_STEPS` (or the
/// trajectory's last row): about half a metre for the oracle's ant, long enough to average
/// the gait's sway, short enough to stay within one cell.
pub const HEADING_STEPS: usize = 10;

/// Displacements shorter than this (m) have no heading; such pairs are not counted.
const STANDING: f64 = 0.05;

/// The figure `dataset inspect` reports.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RelabelConsistency {
    /// Pairs counted, out of [`RELABEL_PAIRS`] drawn: those whose expert moved and whose goal
    /// was not already reached.
    pub pairs: usize,
    /// Fraction of the drawn pairs whose goal lies within the success radius of the state:
    /// already reached, so without a direction (an expert that stays at its goal, as D4RL's
    /// does once there, makes many).
    pub reached: f64,
    /// Fraction of them whose heading is more than 45 degrees off the shortest-path direction.
    pub off_45: f64,
    /// Fraction more than 90 degrees off (walking away from the goal's path).
    pub off_90: f64,
    /// The heading window, in steps.
    pub heading_steps: usize,
}

/// The shortest-path direction from `xy` to `goal` through `grid`: toward the centre of the next
/// cell on a BFS path, or straight at the goal when it is in the same or the next cell. `None`
/// when either point is outside every free cell or no path joins them.
fn path_direction(grid: &MazeGrid, distances: &DistanceMap, xy: [f64; 2], goal: [f64; 2]) -> Option<[f64; 2]> {
    let here = grid.cell_of(xy).filter(|&c| grid.is_free(c))?;
    let to_go = distances.get(here)?;
    let target = match to_go {
        0 | 1 => goal,
        _ => {
            let next = grid.free_neighbours(here).find(|&n| distances.get(n) == Some(to_go - 1))?;
            grid.cell_center(next)
        }
    };
    Some([target[0] - xy[0], target[1] - xy[1]])
}

fn angle_degrees(a: [f64; 2], b: [f64; 2]) -> f64 {
    let cos = (a[0] * b[0] + a[1] * b[1]) / (a[0].hypot(a[1]) * b[0].hypot(b[1]));
    cos.clamp(-1.0, 1.0).acos().to_degrees()
}

/// The figure for `d` in `grid`, from [`RELABEL_PAIRS`] pairs drawn as GCBC draws its goals:
/// a transition row, then a uniform future row of its trajectory; a goal within
/// `success_radius` of the state counts as reached. Deterministic (seed 0).
pub fn relabel_consistency(d: &Dataset, grid: &MazeGrid, success_radius: f64) -> RelabelConsistency {
    let xy = |i: usize| {
        let o = d.observations().row(i);
        [f64::from(o[0]), f64::from(o[1])]
    };
    let transitions = d.transition_rows();
    let mut rng = rng_from_seed(0);
    let mut maps: HashMap<CellIdx, DistanceMap> = HashMap::new();
    let (mut pairs, mut reached, mut off_45, mut off_90) = (0usize, 0usize, 0usize, 0usize);
    let drawn = if transitions.is_empty() { 0 } else { RELABEL_PAIRS };
    for _ in 0..drawn {
        let t = transitions[rng.random_range(0..transitions.len())] as usize;
        let end = d.final_row(t);
        let u: f64 = rng.random();
        let g = (((t + 1) as f64) * u + end as f64 * (1.0 - u)).round() as usize;
        let (here, later, goal) = (xy(t), xy((t + HEADING_STEPS).min(end)), xy(g));
        if (goal[0] - here[0]).hypot(goal[1] - here[1]) <= success_radius {
            reached += 1;
            continue;
        }
        let heading = [later[0] - here[0], later[1] - here[1]];
        if heading[0].hypot(heading[1]) < STANDING {
            continue;
        }
        let Some(goal_cell) = grid.cell_of(goal).filter(|&c| grid.is_free(c)) else {
            continue;
        };
        let distances = maps.entry(goal_cell).or_insert_with(|| grid.distance_map(goal_cell));
        let Some(direction) = path_direction(grid, distances, here, goal) else {
            continue;
        };
        if direction[0].hypot(direction[1]) < 1e-9 {
            continue;
        }
        let angle = angle_degrees(heading, direction);
        pairs += 1;
        off_45 += usize::from(angle > 45.0);
        off_90 += usize::from(angle > 90.0);
    }
    let fraction = |n: usize, of: usize| if of == 0 { 0.0 } else { n as f64 / of as f64 };
    RelabelConsistency {
        pairs,
        reached: fraction(reached, drawn),
        off_45: fraction(off_45, pairs),
        off_90: fraction(off_90, pairs),
        heading_steps: HEADING_STEPS,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{DatasetParts, Matrix, ends_from_lengths};

    /// A corridor one cell high and 30 long (x from -4 to 112 m, cells 4 m wide).
    fn corridor() -> MazeGrid {
        let row = format!("#S{}G#", ".".repeat(28));
        let text = format!("{}\n{row}\n{}\n", "#".repeat(32), "#".repeat(32));
        MazeGrid::parse(&text, 1, 1).unwrap()
    }

    /// Trajectories through the corridor given as x positions per row (y on the centre line).
    fn walks(xs: &[Vec<f64>]) -> Dataset {
        let y = corridor().cell_center((1, 1))[1];
        let lengths: Vec<usize> = xs.iter().map(Vec::len).collect();
        let rows: usize = lengths.iter().sum();
        let obs = xs.iter().flatten().flat_map(|&x| [x as f32, y as f32]).collect();
        let parts = DatasetParts {
            observations: Matrix::new(rows, 2, obs).unwrap(),
            actions: Matrix::new(rows, 1, vec![0.0; rows]).unwrap(),
            trajectory_end: ends_from_lengths(&lengths),
            ..DatasetParts::default()
        };
        Dataset::new(parts, None).unwrap()
    }

    #[test]
    fn a_walk_to_one_goal_is_consistent_and_a_u_turn_is_not() {
        let grid = corridor();
        let x0 = grid.cell_center((1, 1))[0];
        // 0.05 m per step: 100 m, inside the corridor's 116.
        let (n, speed) = (1000, 0.05);
        // Straight east for 2000 steps: every later state lies ahead.
        let straight: Vec<f64> = (0..=2 * n).map(|t| x0 + speed * t as f64).collect();
        let fit = relabel_consistency(&walks(&[straight]), &grid, 0.5);
        assert_eq!((fit.off_45, fit.off_90), (0.0, 0.0), "{fit:?}");
        // Only goals within 0.5 m (10 rows) of their state count as reached: about
        // (10 / 2000) (ln(2000 / 10) + 1) = 3.1% of uniform-future draws.
        assert!((fit.reached - 0.031).abs() < 0.01 && fit.pairs > RELABEL_PAIRS * 95 / 100, "{fit:?}");
        // East for n steps, then back west (a new goal on arrival). From row t < n of the first
        // leg, a uniform future row g lies behind the walker when g > 2n - t: a fraction
        // t / (2n - t) of its future. Averaged over all rows: (2 ln 2 - 1) / 2 = 0.193, every
        // such pair 180 degrees off.
        let u_turn: Vec<f64> = (0..=2 * n).map(|t| x0 + speed * (n as f64 - (n as f64 - t as f64).abs())).collect();
        let fit = relabel_consistency(&walks(&[u_turn]), &grid, 0.5);
        let expected = (2.0 * 2f64.ln() - 1.0) / 2.0;
        assert!((fit.off_45 - expected).abs() < 0.02, "{fit:?}, expected {expected}");
        assert!((fit.off_90 - fit.off_45).abs() < 0.01, "{fit:?}");
    }

    #[test]
    fn standing_still_has_no_heading() {
        let grid = corridor();
        let x0 = grid.cell_center((1, 1))[0];
        let fit = relabel_consistency(&walks(&[vec![x0; 500]]), &grid, 0.5);
        assert_eq!((fit.pairs, fit.off_45, fit.reached), (0, 0.0, 1.0));
        // Standing still far from every later state: no heading, so not counted either.
        let mut away = vec![x0 + 20.0; 300];
        away.extend((0..200).map(|t| x0 + 20.0 - 0.1 * t as f64));
        let fit = relabel_consistency(&walks(&[away]), &grid, 0.5);
        assert!(fit.pairs < RELABEL_PAIRS / 2, "{fit:?}");
    }
}
