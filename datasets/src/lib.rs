//! waymark datasets: offline data for goal-conditioned agents.
//!
//! - [`dataset`]: the in-memory [`Dataset`] every reader produces (contiguous `f32` rows,
//!   trajectory boundaries precomputed),
//! - [`collect`]: play/diverse (D4RL's) and navigate (OGBench's) collection with the scripted
//!   oracle,
//! - [`npz`]: the native, OGBench-compatible `.npz` files (and OGBench's own),
//! - [`d4rl`]: D4RL's HDF5 files (feature `hdf5`),
//! - [`check`]: `dataset validate`, [`summary`]: `dataset inspect`, with [`relabel`]'s figure
//!   of how well hindsight goals fit the expert's heading,
//! - [`npy`]: `.npy` arrays.

pub mod cache;
#[cfg(feature = "collect")]
pub mod check;
#[cfg(feature = "collect")]
pub mod collect;
#[cfg(feature = "hdf5")]
pub mod d4rl;
pub mod dataset;
pub mod error;
pub mod npy;
pub mod npz;
pub mod relabel;
pub mod settings;
pub mod summary;

#[cfg(feature = "collect")]
pub use collect::collect;
pub use dataset::{Dataset, DatasetParts, Matrix, Metadata, Split};
pub use error::DatasetError;
pub use npz::{read_npz, read_npz_with_val, write_npz};
pub use settings::{CollectSettings, DatasetKind};

use std::path::Path;

/// Reads a dataset by its extension: `.npz` (native or OGBench) or `.hdf5`/`.h5` (D4RL).
pub fn read_dataset(path: &Path) -> Result<Dataset, DatasetError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("npz") => read_npz(path),
        #[cfg(feature = "hdf5")]
        Some("hdf5" | "h5") => d4rl::read_d4rl_hdf5(path),
        #[cfg(not(feature = "hdf5"))]
        Some("hdf5" | "h5") => Err(DatasetError::file(path, "is HDF5, and this build has no HDF5 support (feature `hdf5`)")),
        _ => Err(DatasetError::file(path, "has an unknown extension; datasets are .npz (native, OGBench) or .hdf5 (D4RL)")),
    }
}

/// A training dataset and the one its validation loss comes from: a `.npz` and its `-val`
/// twin; a file without one (D4RL's HDF5, an OGBench file alone) gives its last tenth of
/// trajectories (at least one) to validation, and the third value says so.
pub fn read_with_validation(path: &Path) -> Result<(Dataset, Dataset, bool), DatasetError> {
    let data = if path.extension().is_some_and(|e| e == "npz") {
        match read_npz_with_val(path)? {
            (train, Some(val)) => return Ok((train, val, false)),
            (train, None) => train,
        }
    } else {
        read_dataset(path)?
    };
    let n = data.num_trajectories();
    let (train, val) = data.split_at_trajectory(n - (n / 10).max(1)).ok_or_else(|| {
        DatasetError::file(path, format!("has no -val twin and {n} trajectory: a validation split needs at least two trajectories"))
    })?;
    Ok((train, val, true))
}
