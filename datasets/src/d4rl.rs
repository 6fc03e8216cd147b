//! D4RL's AntMaze HDF5 files (reference §5.7): `observations` (N, 29), `actions` (N, 8),
//! `timeouts` (N,), and optionally `infos/qpos`, `infos/qvel`, `infos/goal`.
//!
//! Trajectory ends are recovered as HIQL does: D4RL's `terminals` are goal flags relabelled from
//! the evaluation goal, not episode ends, so they are ignored; a trajectory ends at each
//! `timeouts` row (the collector reset the ant right after it) and at the last row.

use std::path::Path;

use hdf5::{Dataset as H5Dataset, File};

use crate::dataset::{Dataset, DatasetParts, Matrix, check_claim};
use crate::error::DatasetError;

/// [`check_claim`] for an HDF5 dataset, read as float32 (4 bytes a value).
fn check_dataset_claim(ds: &H5Dataset, key: &str, file_bytes: u64) -> Result<(), String> {
    check_claim(ds.size() as u64 * 4, file_bytes).map_err(|problem| format!("'{key}' {problem}"))
}

fn read_matrix(file: &File, key: &str, file_bytes: u64) -> Result<Matrix, String> {
    let ds = file.dataset(key).map_err(|e| format!("cannot open '{key}': {e}"))?;
    check_dataset_claim(&ds, key, file_bytes)?;
    let (rows, cols) = match ds.shape().as_slice() {
        [n] => (*n, 1),
        [r, c] => (*r, *c),
        s => {
            return Err(format!("'{key}' has shape {s:?}; one or two dimensions are expected"));
        }
    };
    let data = ds.read_raw::<f32>().map_err(|e| format!("cannot read '{key}' as float32: {e}"))?;
    Matrix::new(rows, cols, data).map_err(|e| format!("'{key}': {e}"))
}

fn read_flags(ds: &H5Dataset, key: &str, file_bytes: u64) -> Result<Vec<bool>, String> {
    check_dataset_claim(ds, key, file_bytes)?;
    if ds.ndim() != 1 {
        return Err(format!("'{key}' has shape {:?}; one dimension is expected", ds.shape()));
    }
    // h5py writes numpy bools as an enum; other writers use integers or floats.
    if let Ok(flags) = ds.read_raw::<bool>() {
        return Ok(flags);
    }
    let values = ds.read_raw::<f32>().map_err(|e| format!("cannot read '{key}' as flags: {e}"))?;
    Ok(values.into_iter().map(|v| v != 0.0).collect())
}

fn read_optional(file: &File, key: &str, file_bytes: u64) -> Result<Option<Matrix>, String> {
    if file.link_exists(key) { read_matrix(file, key, file_bytes).map(Some) } else { Ok(None) }
}

/// Reads a D4RL-layout HDF5 file.
pub fn read_d4rl_hdf5(path: &Path) -> Result<Dataset, DatasetError> {
    let fail = |problem: String| DatasetError::file(path, problem);
    let file_bytes = std::fs::metadata(path).map_err(|e| fail(format!("cannot be opened: {e}")))?.len();
    let file = File::open(path).map_err(|e| fail(format!("is not a readable HDF5 file: {e}")))?;
    let observations = read_matrix(&file, "observations", file_bytes).map_err(fail)?;
    let actions = read_matrix(&file, "actions", file_bytes).map_err(fail)?;
    let timeouts = file.dataset("timeouts").map_err(|e| fail(format!("cannot open 'timeouts': {e}")))?;
    let trajectory_end = read_flags(&timeouts, "timeouts", file_bytes).map_err(fail)?;
    let parts = DatasetParts {
        observations,
        actions,
        qpos: read_optional(&file, "infos/qpos", file_bytes).map_err(fail)?,
        qvel: read_optional(&file, "infos/qvel", file_bytes).map_err(fail)?,
        goals: read_optional(&file, "infos/goal", file_bytes).map_err(fail)?,
        trajectory_end,
    };
    Dataset::new(parts, None).map_err(fail)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes a D4RL-layout file as D4RL's generation script does (gzip, bool flags, infos/).
    fn write_d4rl(path: &Path, rows: usize, timeouts: &[usize]) {
        let file = File::create(path).unwrap();
        let obs: Vec<f32> = (0..rows * 29).map(|v| v as f32 * 0.01).collect();
        let put = |group: &hdf5::Group, key: &str, cols: usize, data: &[f32]| {
            let ds = group.new_dataset::<f32>().shape([rows, cols]).deflate(4).create(key).unwrap();
            ds.write_raw(data).unwrap();
        };
        put(&file, "observations", 29, &obs);
        put(&file, "actions", 8, &vec![0.5; rows * 8]);
        let flags: Vec<bool> = (0..rows).map(|i| timeouts.contains(&i)).collect();
        file.new_dataset::<bool>().shape([rows]).create("timeouts").unwrap().write_raw(&flags).unwrap();
        // Goal flags: must not cut trajectories.
        let terminals: Vec<bool> = (0..rows).map(|i| i % 3 == 0).collect();
        file.new_dataset::<bool>().shape([rows]).create("terminals").unwrap().write_raw(&terminals).unwrap();
        let infos = file.create_group("infos").unwrap();
        put(&infos, "qpos", 15, &vec![1.0; rows * 15]);
        put(&infos, "qvel", 14, &vec![2.0; rows * 14]);
        put(&infos, "goal", 2, &vec![3.0; rows * 2]);
    }

    #[test]
    fn d4rl_files_read_with_trajectories_cut_at_timeouts() {
        let dir = std::env::temp_dir().join(format!("waymark-d4rl-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("antmaze.hdf5");
        write_d4rl(&path, 10, &[3, 6]);
        let d = read_d4rl_hdf5(&path).unwrap();
        assert_eq!((d.rows(), d.obs_dim(), d.action_dim()), (10, 29, 8));
        assert_eq!(d.trajectories().collect::<Vec<_>>(), vec![0..4, 4..7, 7..10]);
        assert_eq!(d.observations().row(1)[0], 29.0 * 0.01);
        assert_eq!(d.qpos().unwrap().cols(), 15);
        assert_eq!(d.goals().unwrap().row(9), &[3.0, 3.0]);
        // Training reads it as it is: with no -val twin, the last trajectory validates.
        let (train, val, split) = crate::read_with_validation(&path).unwrap();
        assert!(split);
        assert_eq!((train.rows(), val.rows(), val.observations().row(0)[0]), (7, 3, (7 * 29) as f32 * 0.01));

        std::fs::write(&path, b"not hdf5").unwrap();
        let e = read_d4rl_hdf5(&path).unwrap_err().to_string();
        assert!(e.contains("antmaze.hdf5") && e.contains("not a readable HDF5 file"), "{e}");
        let missing = File::create(&path).unwrap();
        missing.new_dataset::<f32>().shape([2, 2]).create("observations").unwrap();
        drop(missing);
        let e = read_d4rl_hdf5(&path).unwrap_err().to_string();
        assert!(e.contains("'actions'"), "{e}");
        // A dataset that declares far more than the file holds (the library would fill it in).
        let huge = File::create(&path).unwrap();
        huge.new_dataset::<f32>().chunk([1024, 29]).shape([10_000_000, 29]).create("observations").unwrap();
        drop(huge);
        let e = read_d4rl_hdf5(&path).unwrap_err().to_string();
        assert!(e.contains("more than 64 times"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
