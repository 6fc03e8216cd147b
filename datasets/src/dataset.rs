//! The in-memory dataset every reader produces and every agent samples from.
//!
//! Rows are stored steps (OGBench's compact layout): row `i` holds the observation before step
//! `i` and the action taken there. A transition `i -> i+1` exists unless row `i` ends its
//! trajectory. Arrays are contiguous `f32`; trajectory boundaries are precomputed once, so a
//! sampler finds a row's trajectory end in O(1).

use serde::{Deserialize, Serialize};
use waymark_envs::MazeEnvConfig;

use crate::settings::CollectSettings;

/// A row-major `f32` matrix.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Matrix {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
}

impl Matrix {
    /// A matrix over `data`; an error when the length is not `rows * cols`.
    pub fn new(rows: usize, cols: usize, data: Vec<f32>) -> Result<Matrix, String> {
        if data.len() != rows * cols {
            return Err(format!("{} values do not fill a {rows} x {cols} matrix", data.len()));
        }
        Ok(Matrix { rows, cols, data })
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn cols(&self) -> usize {
        self.cols
    }

    pub fn data(&self) -> &[f32] {
        &self.data
    }

    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    fn bytes(&self) -> usize {
        self.data.len() * size_of::<f32>()
    }

    /// The first row and column holding a NaN or infinity.
    fn first_non_finite(&self) -> Option<(usize, usize)> {
        let at = self.data.iter().position(|v| !v.is_finite())?;
        Some((at / self.cols.max(1), at % self.cols.max(1)))
    }
}

/// The split of a collected dataset (OGBench's `-val` twin holds the validation episodes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Split {
    Train,
    Val,
}

/// What a waymark-collected file says about itself; stored inside the file as JSON.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Metadata {
    /// Version of the file layout ([`FORMAT_VERSION`]).
    pub format_version: u32,
    /// The registered env id the data was collected in.
    pub env_id: String,
    /// The env itself, so a file can be checked against its maze without the registry.
    pub env: MazeEnvConfig,
    pub collector: CollectSettings,
    pub split: Split,
    /// The waymark version that wrote the file.
    pub waymark_version: String,
}

/// How many times its file's size one array of a dataset file may claim. Dataset files
/// compress 1-3x (their observations dominate); deflate alone would let a crafted `.npz`
/// expand 1000x in memory, and an HDF5 file may declare any shape and let the library fill it.
pub const MAX_EXPANSION: u64 = 64;

/// An error unless an array that claims `claimed` bytes fits [`MAX_EXPANSION`] times its file's
/// `file_bytes`: the check every reader makes before allocating an array.
pub fn check_claim(claimed: u64, file_bytes: u64) -> Result<(), String> {
    if claimed > MAX_EXPANSION * file_bytes.max(1) {
        return Err(format!(
            "claims {claimed} bytes of data, more than {MAX_EXPANSION} times the whole file's {file_bytes}: the file is damaged or made to exhaust memory"
        ));
    }
    Ok(())
}

/// Version of the file layout written by [`crate::npz::write_npz`].
pub const FORMAT_VERSION: u32 = 1;

/// The arrays a reader hands to [`Dataset::new`].
#[derive(Clone, Debug, Default)]
pub struct DatasetParts {
    pub observations: Matrix,
    pub actions: Matrix,
    pub qpos: Option<Matrix>,
    pub qvel: Option<Matrix>,
    /// The goal the collector was walking to at each row (D4RL's `infos/goal`).
    pub goals: Option<Matrix>,
    /// `true` on the last row of each trajectory (OGBench's `terminals`).
    pub trajectory_end: Vec<bool>,
}

/// Trajectory-end flags for consecutive trajectories of the given row counts.
pub fn ends_from_lengths(lengths: &[usize]) -> Vec<bool> {
    lengths.iter().flat_map(|&len| (0..len).map(move |k| k + 1 == len)).collect()
}

/// An offline dataset: rows of observations and actions, cut into trajectories.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    observations: Matrix,
    actions: Matrix,
    qpos: Option<Matrix>,
    qvel: Option<Matrix>,
    goals: Option<Matrix>,
    /// For every row, the last row of its trajectory (HIQL's `final_idx`).
    final_row: Vec<u32>,
    /// The rows that start a transition, ascending.
    transition_rows: Vec<u32>,
    /// Number of trajectories.
    trajectories: usize,
    pub metadata: Option<Metadata>,
}

impl Dataset {
    /// Checks the parts against each other and precomputes the trajectory boundaries. The last
    /// row always ends a trajectory. Errors name the array at fault.
    pub fn new(parts: DatasetParts, metadata: Option<Metadata>) -> Result<Dataset, String> {
        let DatasetParts { observations, actions, qpos, qvel, goals, mut trajectory_end } = parts;
        let rows = observations.rows();
        if rows == 0 {
            return Err("observations is empty".into());
        }
        if rows > u32::MAX as usize {
            return Err(format!("{rows} rows are more than this reader indexes (2^32)"));
        }
        let named = [
            ("observations", Some(&observations)),
            ("actions", Some(&actions)),
            ("qpos", qpos.as_ref()),
            ("qvel", qvel.as_ref()),
            ("goals", goals.as_ref()),
        ];
        for (name, matrix) in named {
            let Some(m) = matrix else { continue };
            if m.rows() != rows {
                return Err(format!("{name} has {} rows but observations has {rows}", m.rows()));
            }
            if let Some((row, col)) = m.first_non_finite() {
                return Err(format!("{name} holds a non-finite value ({}) at row {row}, column {col}", m.row(row)[col]));
            }
        }
        if trajectory_end.len() != rows {
            return Err(format!("terminals has {} entries but observations has {rows} rows", trajectory_end.len()));
        }
        trajectory_end[rows - 1] = true;
        let mut final_row = vec![0u32; rows];
        let mut end = (rows - 1) as u32;
        for i in (0..rows).rev() {
            if trajectory_end[i] {
                end = i as u32;
            }
            final_row[i] = end;
        }
        let transition_rows: Vec<u32> = (0..rows as u32).filter(|&i| !trajectory_end[i as usize]).collect();
        let trajectories = trajectory_end.iter().filter(|&&e| e).count();
        Ok(Dataset { observations, actions, qpos, qvel, goals, final_row, transition_rows, trajectories, metadata })
    }

    /// The dataset cut in two before trajectory `at`: its first `at` trajectories, and the
    /// rest. `None` unless both parts hold at least one trajectory.
    pub fn split_at_trajectory(&self, at: usize) -> Option<(Dataset, Dataset)> {
        let start = self.trajectories().nth(at)?.start;
        if at == 0 {
            return None;
        }
        let rows = |m: &Matrix, range: std::ops::Range<usize>| {
            Matrix::new(range.len(), m.cols(), m.data()[range.start * m.cols()..range.end * m.cols()].to_vec()).expect("a row range of a matrix")
        };
        let part = |range: std::ops::Range<usize>| {
            let parts = DatasetParts {
                observations: rows(&self.observations, range.clone()),
                actions: rows(&self.actions, range.clone()),
                qpos: self.qpos.as_ref().map(|m| rows(m, range.clone())),
                qvel: self.qvel.as_ref().map(|m| rows(m, range.clone())),
                goals: self.goals.as_ref().map(|m| rows(m, range.clone())),
                trajectory_end: range.clone().map(|i| self.is_trajectory_end(i)).collect(),
            };
            Dataset::new(parts, self.metadata.clone()).expect("a part of a valid dataset is valid")
        };
        Some((part(0..start), part(start..self.rows())))
    }

    /// Number of stored rows.
    pub fn rows(&self) -> usize {
        self.observations.rows()
    }

    pub fn obs_dim(&self) -> usize {
        self.observations.cols()
    }

    pub fn action_dim(&self) -> usize {
        self.actions.cols()
    }

    pub fn observations(&self) -> &Matrix {
        &self.observations
    }

    pub fn actions(&self) -> &Matrix {
        &self.actions
    }

    pub fn qpos(&self) -> Option<&Matrix> {
        self.qpos.as_ref()
    }

    pub fn qvel(&self) -> Option<&Matrix> {
        self.qvel.as_ref()
    }

    pub fn goals(&self) -> Option<&Matrix> {
        self.goals.as_ref()
    }

    /// The last row of row `i`'s trajectory.
    pub fn final_row(&self, i: usize) -> usize {
        self.final_row[i] as usize
    }

    /// Row `i` is the last of its trajectory (it starts no transition).
    pub fn is_trajectory_end(&self, i: usize) -> bool {
        self.final_row(i) == i
    }

    /// The rows that start a transition (`i -> i + 1`), ascending.
    pub fn transition_rows(&self) -> &[u32] {
        &self.transition_rows
    }

    pub fn num_transitions(&self) -> usize {
        self.transition_rows.len()
    }

    pub fn num_trajectories(&self) -> usize {
        self.trajectories
    }

    /// The row ranges of the trajectories, in order.
    pub fn trajectories(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let mut start = 0;
        std::iter::from_fn(move || {
            (start < self.rows()).then(|| {
                let end = self.final_row(start) + 1;
                let range = start..end;
                start = end;
                range
            })
        })
    }

    /// `true` on the last row of each trajectory (OGBench's `terminals`).
    pub fn trajectory_end_flags(&self) -> Vec<bool> {
        (0..self.rows()).map(|i| self.is_trajectory_end(i)).collect()
    }

    /// Bytes of the stored arrays (observations, actions, qpos, qvel, goals, one flag a row).
    pub fn raw_bytes(&self) -> usize {
        self.matrices().map(Matrix::bytes).sum::<usize>() + self.rows()
    }

    /// Bytes this dataset holds in memory, index arrays included.
    pub fn memory_bytes(&self) -> usize {
        self.matrices().map(Matrix::bytes).sum::<usize>() + (self.final_row.len() + self.transition_rows.len()) * size_of::<u32>()
    }

    fn matrices(&self) -> impl Iterator<Item = &Matrix> {
        [Some(&self.observations), Some(&self.actions), self.qpos.as_ref(), self.qvel.as_ref(), self.goals.as_ref()].into_iter().flatten()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Trajectories of the given lengths; observation row `i` is `[i, 10 i]`, actions `[-i]`.
    pub fn synthetic(lengths: &[usize]) -> Dataset {
        let rows: usize = lengths.iter().sum();
        let obs = (0..rows).flat_map(|i| [i as f32, 10.0 * i as f32]).collect();
        let actions = (0..rows).map(|i| -(i as f32)).collect();
        let parts = DatasetParts {
            observations: Matrix::new(rows, 2, obs).unwrap(),
            actions: Matrix::new(rows, 1, actions).unwrap(),
            trajectory_end: ends_from_lengths(lengths),
            ..DatasetParts::default()
        };
        Dataset::new(parts, None).unwrap()
    }

    #[test]
    fn a_split_keeps_whole_trajectories_on_each_side() {
        let d = synthetic(&[3, 4, 5]);
        let (a, b) = d.split_at_trajectory(2).unwrap();
        assert_eq!((a.rows(), a.num_trajectories(), b.rows(), b.num_trajectories()), (7, 2, 5, 1));
        assert_eq!(b.observations().row(0), d.observations().row(7));
        assert!(d.split_at_trajectory(0).is_none() && d.split_at_trajectory(3).is_none());
    }

    #[test]
    fn trajectory_boundaries_are_precomputed() {
        let d = synthetic(&[3, 1, 4]);
        assert_eq!(d.rows(), 8);
        assert_eq!(d.num_trajectories(), 3);
        assert_eq!(d.trajectories().collect::<Vec<_>>(), vec![0..3, 3..4, 4..8]);
        assert_eq!((0..8).map(|i| d.final_row(i)).collect::<Vec<_>>(), vec![2, 2, 2, 3, 7, 7, 7, 7]);
        assert_eq!(d.transition_rows(), &[0, 1, 4, 5, 6]);
        assert_eq!(d.observations().row(5), &[5.0, 50.0]);
        assert!(d.memory_bytes() as f64 <= 1.1 * d.raw_bytes() as f64 + 64.0);
    }

    #[test]
    fn inconsistent_parts_are_rejected() {
        let parts = |obs_rows: usize, act_rows: usize, ends: usize| DatasetParts {
            observations: Matrix::new(obs_rows, 1, vec![0.0; obs_rows]).unwrap(),
            actions: Matrix::new(act_rows, 1, vec![0.0; act_rows]).unwrap(),
            trajectory_end: vec![false; ends],
            ..DatasetParts::default()
        };
        assert!(Dataset::new(parts(3, 2, 3), None).unwrap_err().contains("actions has 2 rows"));
        assert!(Dataset::new(parts(3, 3, 4), None).unwrap_err().contains("terminals has 4"));
        assert!(Dataset::new(parts(0, 0, 0), None).unwrap_err().contains("empty"));
        let mut nan = parts(3, 3, 3);
        nan.observations = Matrix::new(3, 1, vec![0.0, f32::NAN, 0.0]).unwrap();
        assert!(Dataset::new(nan, None).unwrap_err().contains("non-finite value (NaN) at row 1"));
        assert!(Matrix::new(2, 2, vec![0.0; 3]).is_err());
        // The last row always ends a trajectory.
        assert_eq!(Dataset::new(parts(3, 3, 3), None).unwrap().num_trajectories(), 1);
    }
}
