//! The native file format: an OGBench-compatible `.npz` (a zip of `.npy` arrays, deflated as
//! `np.savez_compressed` does). `numpy.load` and OGBench's `load_dataset` read it as is.
//!
//! | key | shape | dtype | meaning |
//! |---|---|---|---|
//! | `observations` | (N, obs_dim) | float32 | observation before each step |
//! | `actions` | (N, act_dim) | float32 | action taken at that row |
//! | `terminals` | (N,) | bool | last row of its trajectory (OGBench's meaning) |
//! | `timeouts` | (N,) | bool | same rows: every trajectory ends at the time limit |
//! | `qpos`, `qvel` | (N, nq), (N, nv) | float32 | physics state before the step |
//! | `goals` | (N, 2) | float32 | goal xy the collector walked to |
//! | `waymark_metadata` | () | text | JSON [`Metadata`] |
//!
//! The same reader takes OGBench's own files (only `observations`, `actions` and `terminals` are
//! required) and their `-val` twins.

use std::fs::File;
use std::io::{BufReader, Read, Seek, Write};
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, ZipArchive, ZipWriter};

use crate::dataset::{Dataset, DatasetParts, Matrix, Metadata, check_claim};
use crate::error::DatasetError;
use crate::npy;
use waymark_base::atomic::write_atomic_with;

const METADATA_KEY: &str = "waymark_metadata";

/// Writes `dataset` to `path` atomically (a temporary sibling, then a rename).
pub fn write_npz(path: &Path, dataset: &Dataset) -> Result<(), DatasetError> {
    write_atomic_with(path, |w| write_archive(w, dataset)).map_err(|e| DatasetError::file(path, format!("cannot be written: {e}")))
}

fn write_archive(w: &mut (impl Write + Seek), d: &Dataset) -> std::io::Result<()> {
    let mut zip = ZipWriter::new(w);
    let options = SimpleFileOptions::default().compression_method(CompressionMethod::Deflated).large_file(true);
    let matrix = |zip: &mut ZipWriter<_>, key: &str, m: &Matrix| -> std::io::Result<()> {
        zip.start_file(format!("{key}.npy"), options)?;
        npy::write_f32(zip, &[m.rows(), m.cols()], m.data())
    };
    matrix(&mut zip, "observations", d.observations())?;
    matrix(&mut zip, "actions", d.actions())?;
    let ends = d.trajectory_end_flags();
    for key in ["terminals", "timeouts"] {
        zip.start_file(format!("{key}.npy"), options)?;
        npy::write_flags(&mut zip, &ends)?;
    }
    for (key, m) in [("qpos", d.qpos()), ("qvel", d.qvel()), ("goals", d.goals())] {
        if let Some(m) = m {
            matrix(&mut zip, key, m)?;
        }
    }
    if let Some(meta) = &d.metadata {
        zip.start_file(format!("{METADATA_KEY}.npy"), options)?;
        let json = serde_json::to_string(meta).map_err(std::io::Error::other)?;
        npy::write_text(&mut zip, &json)?;
    }
    zip.finish()?.flush()
}

/// One array of the archive, read into memory.
enum Array {
    Matrix(Matrix),
    Flags(Vec<bool>),
    Text(String),
}

fn open_archive(path: &Path) -> Result<ZipArchive<BufReader<File>>, DatasetError> {
    let file = File::open(path).map_err(|e| DatasetError::file(path, format!("cannot be opened: {e}")))?;
    ZipArchive::new(BufReader::new(file)).map_err(|e| DatasetError::file(path, format!("is not a complete .npz (zip) archive: {e}")))
}

/// Reads array `key`; `file_bytes` is the size of the file, which bounds what it may claim.
fn read_array<R: Read + Seek>(archive: &mut ZipArchive<R>, key: &str, file_bytes: u64) -> Result<Array, String> {
    let mut entry = archive.by_name(&format!("{key}.npy")).map_err(|e| format!("cannot be read: {e}"))?;
    let header = npy::read_header(&mut entry)?;
    check_claim(header.payload_bytes() as u64, file_bytes)?;
    Ok(match key {
        "terminals" | "timeouts" => {
            if header.shape.len() != 1 {
                return Err(format!("has shape {:?}; one dimension is expected", header.shape));
            }
            Array::Flags(npy::read_flags(&mut entry, &header)?)
        }
        METADATA_KEY => Array::Text(npy::read_text(&mut entry, &header)?),
        _ => {
            let (rows, cols) = header.matrix_shape()?;
            Array::Matrix(Matrix::new(rows, cols, npy::read_f32(&mut entry, &header)?)?)
        }
    })
}

/// Reads a native or OGBench `.npz` dataset.
pub fn read_npz(path: &Path) -> Result<Dataset, DatasetError> {
    let archive = open_archive(path)?;
    let names =
        archive.file_names().collect::<Result<Vec<_>, _>>().map_err(|e| DatasetError::file(path, format!("has an unreadable zip directory: {e}")))?;
    let present: Vec<String> = names.iter().filter_map(|n| n.strip_suffix(".npy")).map(str::to_owned).collect();
    for required in ["observations", "actions", "terminals"] {
        if !present.iter().any(|k| k == required) {
            return Err(DatasetError::file(path, format!("has no '{required}' array (it has: {})", present.join(", "))));
        }
    }
    let file_bytes = std::fs::metadata(path).map_err(|e| DatasetError::file(path, format!("cannot be opened: {e}")))?.len();
    let wanted = ["observations", "actions", "terminals", "qpos", "qvel", "goals", METADATA_KEY];
    let keys: Vec<&str> = wanted.into_iter().filter(|k| present.iter().any(|p| p == k)).collect();
    // Arrays decompress in parallel, each from its own handle on the file.
    let arrays = keys
        .par_iter()
        .map(|&key| {
            let mut archive = open_archive(path)?;
            read_array(&mut archive, key, file_bytes)
                .map(|a| (key, a))
                .map_err(|problem| DatasetError::file(path, format!("array '{key}' {problem}")))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut parts = DatasetParts::default();
    let mut metadata = None;
    for (key, array) in arrays {
        match (key, array) {
            ("observations", Array::Matrix(m)) => parts.observations = m,
            ("actions", Array::Matrix(m)) => parts.actions = m,
            ("qpos", Array::Matrix(m)) => parts.qpos = Some(m),
            ("qvel", Array::Matrix(m)) => parts.qvel = Some(m),
            ("goals", Array::Matrix(m)) => parts.goals = Some(m),
            ("terminals", Array::Flags(f)) => parts.trajectory_end = f,
            (METADATA_KEY, Array::Text(json)) => metadata = Some(parse_metadata(path, &json)?),
            (key, _) => unreachable!("read_array gives {key} its own kind"),
        }
    }
    Dataset::new(parts, metadata).map_err(|problem| DatasetError::file(path, problem))
}

/// The metadata of a waymark file without reading its arrays; `None` for files without any
/// (OGBench's own).
pub fn read_metadata(path: &Path) -> Result<Option<Metadata>, DatasetError> {
    let mut archive = open_archive(path)?;
    if archive.index_for_name(&format!("{METADATA_KEY}.npy")).is_none() {
        return Ok(None);
    }
    let file_bytes = std::fs::metadata(path).map_err(|e| DatasetError::file(path, format!("cannot be opened: {e}")))?.len();
    let Array::Text(json) = read_array(&mut archive, METADATA_KEY, file_bytes)
        .map_err(|problem| DatasetError::file(path, format!("array '{METADATA_KEY}' {problem}")))?
    else {
        unreachable!("the metadata key reads as text")
    };
    parse_metadata(path, &json).map(Some)
}

fn parse_metadata(path: &Path, json: &str) -> Result<Metadata, DatasetError> {
    serde_json::from_str(json).map_err(|e| DatasetError::file(path, format!("has unreadable metadata: {e}")))
}

/// OGBench's name for the validation twin of `path`: `x.npz` -> `x-val.npz`.
pub fn val_path(path: &Path) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!("{stem}-val.npz"))
}

/// Reads `path` and, when it exists, its `-val` twin.
pub fn read_npz_with_val(path: &Path) -> Result<(Dataset, Option<Dataset>), DatasetError> {
    let train = read_npz(path)?;
    let val = val_path(path);
    let val = if val.exists() { Some(read_npz(&val)?) } else { None };
    Ok((train, val))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::tests::synthetic;

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("waymark-npz-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn datasets_round_trip_and_bad_files_are_named() {
        let dir = temp_dir("round-trip");
        let path = dir.join("d.npz");
        let d = synthetic(&[3, 5]);
        write_npz(&path, &d).unwrap();
        assert_eq!(read_npz(&path).unwrap(), d);
        assert!(!waymark_base::atomic::temp_path(&path).exists());
        assert!(read_npz_with_val(&path).unwrap().1.is_none());

        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let e = read_npz(&path).unwrap_err().to_string();
        assert!(e.contains("d.npz") && e.contains("not a complete .npz"), "{e}");

        // A key missing: an archive with observations only.
        let mut zip = ZipWriter::new(File::create(&path).unwrap());
        zip.start_file("observations.npy", SimpleFileOptions::default()).unwrap();
        npy::write_f32(&mut zip, &[2, 1], &[0.0, 1.0]).unwrap();
        zip.finish().unwrap();
        let e = read_npz(&path).unwrap_err().to_string();
        assert!(e.contains("no 'actions' array"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// An archive as OGBench's `generate_locomaze.py` writes it (`np.savez_compressed`).
    fn write_ogbench(path: &Path, episodes: usize, rows_per_episode: usize) {
        let rows = episodes * rows_per_episode;
        let mut zip = ZipWriter::new(File::create(path).unwrap());
        let options = SimpleFileOptions::default().compression_method(CompressionMethod::Deflated);
        let obs: Vec<f32> = (0..rows * 29).map(|v| v as f32).collect();
        let arrays: [(&str, usize, Vec<f32>); 4] =
            [("observations", 29, obs), ("actions", 8, vec![0.1; rows * 8]), ("qpos", 15, vec![0.2; rows * 15]), ("qvel", 14, vec![0.3; rows * 14])];
        for (key, cols, data) in arrays {
            zip.start_file(format!("{key}.npy"), options).unwrap();
            npy::write_f32(&mut zip, &[rows, cols], &data).unwrap();
        }
        zip.start_file("terminals.npy", options).unwrap();
        let ends: Vec<bool> = (0..rows).map(|i| (i + 1) % rows_per_episode == 0).collect();
        npy::write_flags(&mut zip, &ends).unwrap();
        zip.finish().unwrap();
    }

    #[test]
    fn ogbench_files_and_their_val_twins_read() {
        let dir = temp_dir("ogbench");
        let path = dir.join("antmaze-medium-navigate-v0.npz");
        write_ogbench(&path, 3, 11);
        write_ogbench(&val_path(&path), 1, 11);
        let (train, val) = read_npz_with_val(&path).unwrap();
        assert_eq!((train.rows(), train.num_trajectories(), train.num_transitions()), (33, 3, 30));
        assert_eq!(train.observations().row(1)[0], 29.0);
        assert_eq!(train.qvel().unwrap().cols(), 14);
        assert!(train.metadata.is_none() && train.goals().is_none());
        assert_eq!(val.unwrap().num_trajectories(), 1);
        assert!(read_metadata(&path).unwrap().is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn corrupt_compressed_data_is_an_error() {
        let dir = temp_dir("corrupt");
        let path = dir.join("d.npz");
        write_npz(&path, &synthetic(&[400, 600])).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        // Flip bytes inside the first entry's compressed data.
        for b in &mut bytes[200..260] {
            *b ^= 0x5a;
        }
        std::fs::write(&path, &bytes).unwrap();
        let e = read_npz(&path).unwrap_err().to_string();
        assert!(e.contains("d.npz") && e.contains("observations"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Mutated `.npz` files (headers, zip directory, payloads) give an error or a dataset,
    /// never a panic or an allocation beyond the file (the chunked reader), within a hang guard.
    #[test]
    fn hostile_npz_files_give_errors_never_panics() {
        let started = std::time::Instant::now();
        let dir = temp_dir("hostile");
        let good = dir.join("good.npz");
        write_npz(&good, &synthetic(&[5, 7])).unwrap();
        let original = std::fs::read(&good).unwrap();
        let path = dir.join("mutated.npz");
        let mut errors = 0;
        for bytes in waymark_base::rng::mutations(&original, 300, 3) {
            std::fs::write(&path, &bytes).unwrap();
            match std::panic::catch_unwind(|| read_npz(&path)) {
                Ok(Ok(d)) => assert!(d.rows() > 0),
                Ok(Err(e)) => {
                    assert!(e.to_string().contains("mutated.npz"), "{e}");
                    errors += 1;
                }
                Err(_) => panic!("reading panicked on a mutation of {}", good.display()),
            }
        }
        assert!(errors > 0);
        assert!(started.elapsed().as_secs() < 120, "hang guard: {:?}", started.elapsed());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_file_that_would_expand_beyond_64_times_its_size_is_refused() {
        let dir = temp_dir("expand");
        let path = dir.join("zeros.npz");
        let rows = 200_000;
        let parts = DatasetParts {
            observations: Matrix::new(rows, 29, vec![0.0; rows * 29]).unwrap(),
            actions: Matrix::new(rows, 8, vec![0.0; rows * 8]).unwrap(),
            trajectory_end: vec![false; rows],
            ..DatasetParts::default()
        };
        write_npz(&path, &Dataset::new(parts, None).unwrap()).unwrap();
        let e = read_npz(&path).unwrap_err().to_string();
        assert!(e.contains("zeros.npz") && e.contains("more than 64 times"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
