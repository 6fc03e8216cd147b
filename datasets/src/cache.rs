//! The dataset cache: collected files live under one data directory, named by everything that
//! determines their content, so a finished file is reused instead of collected again
//! ([`collect_or_reuse`], the one policy `collect`, `train` and `bench` share).
//!
//! The directory is `$WAYMARK_DATA` if set, else `$XDG_DATA_HOME/waymark`, else
//! `~/.local/share/waymark`.

use std::path::{Path, PathBuf};
#[cfg(feature = "collect")]
use std::time::Instant;

#[cfg(feature = "collect")]
use crate::collect::collect;
use crate::dataset::Metadata;
use crate::error::DatasetError;
use crate::npz;
use crate::settings::CollectSettings;

/// The data directory (see the module docs); an error when no variable names one.
pub fn data_dir() -> Result<PathBuf, DatasetError> {
    let var = |name| std::env::var_os(name).filter(|v| !v.is_empty()).map(PathBuf::from);
    if let Some(dir) = var("WAYMARK_DATA") {
        return Ok(dir);
    }
    if let Some(dir) = var("XDG_DATA_HOME") {
        return Ok(dir.join("waymark"));
    }
    var("HOME")
        .map(|home| home.join(".local/share/waymark"))
        .ok_or_else(|| DatasetError::Invalid("no data directory: set WAYMARK_DATA (or HOME)".into()))
}

/// Where the dataset of `env_id` collected with `settings` is cached, under `root`.
pub fn cached_path(root: &Path, env_id: &str, settings: &CollectSettings) -> PathBuf {
    let s = settings;
    root.join("datasets").join(env_id).join(format!(
        "{}-e{}-s{}-n{}-seed{}-c{}.npz",
        s.kind.name(),
        s.episodes,
        s.steps,
        s.noise,
        s.seed,
        s.collector_version
    ))
}

/// The file at `path` holds exactly what collecting `env_id` with `settings` would produce
/// (same env, same settings, same collector), and so does its validation twin.
pub fn is_reusable(path: &Path, env_id: &str, env: &waymark_envs::MazeEnvConfig, settings: &CollectSettings) -> bool {
    let matches =
        |p: &Path| npz::read_metadata(p).ok().flatten().is_some_and(|m: Metadata| m.env_id == env_id && &m.env == env && &m.collector == settings);
    matches(path) && matches(&npz::val_path(path))
}

/// What a fresh collection produced.
#[derive(Clone, Debug)]
pub struct CollectStats {
    pub rows: usize,
    pub transitions: usize,
    pub seconds: f64,
    /// Transitions of both files per second of collection.
    pub steps_per_second: f64,
}

#[cfg(feature = "collect")]
/// Collects `settings` for `env_id` into `path` (and its `-val` twin) unless a finished file
/// with the same env, settings and collector is there already ([`is_reusable`]; `None` then),
/// or `force`. `on_episode` is called after each collected episode, for progress.
pub fn collect_or_reuse(
    env_id: &str,
    env: &waymark_envs::MazeEnvConfig,
    settings: &CollectSettings,
    path: &Path,
    force: bool,
    on_episode: &(dyn Fn() + Sync),
) -> Result<Option<CollectStats>, DatasetError> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| DatasetError::file(dir, format!("cannot create the dataset directory: {e}")))?;
        waymark_base::atomic::remove_stale_temps(dir).map_err(|e| DatasetError::file(dir, format!("cannot clean up old temporary files: {e}")))?;
    }
    if !force && is_reusable(path, env_id, env, settings) {
        return Ok(None);
    }
    // One collector per file, across processes and (on a file system with locks) hosts: the
    // tasks of a job array that start with a cold cache wait here for the first, then reuse
    // its file. The lock goes when the file closes, even if the process is killed.
    let lock_path = path.with_extension("lock");
    let lock = std::fs::File::create(&lock_path).map_err(|e| DatasetError::file(&lock_path, format!("cannot create the collection lock: {e}")))?;
    lock.lock().map_err(|e| DatasetError::file(&lock_path, format!("cannot take the collection lock: {e}")))?;
    if !force && is_reusable(path, env_id, env, settings) {
        return Ok(None);
    }
    let start = Instant::now();
    let (train, val) = collect(env_id, env, settings, on_episode)?;
    let seconds = start.elapsed().as_secs_f64();
    // The validation twin first: a finished training file implies a finished pair.
    npz::write_npz(&npz::val_path(path), &val)?;
    npz::write_npz(path, &train)?;
    let steps = (train.num_transitions() + val.num_transitions()) as f64;
    Ok(Some(CollectStats { rows: train.rows(), transitions: train.num_transitions(), seconds, steps_per_second: steps / seconds }))
}

#[cfg(all(test, feature = "collect"))]
mod tests {
    use super::*;
    use crate::settings::DatasetKind;
    use waymark_envs::maze::builtin_maze;
    use waymark_envs::{MazeEnvConfig, Robot, TaskSet};

    #[test]
    fn two_collectors_of_one_file_collect_it_once() {
        let dir = std::env::temp_dir().join(format!("waymark-cache-lock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let config = MazeEnvConfig::new(builtin_maze("medium").unwrap(), Robot::Point, TaskSet::D4rl);
        let settings = CollectSettings { episodes: 6, steps: 200, ..CollectSettings::d4rl(DatasetKind::Navigate, 2) };
        let path = cached_path(&dir, "pointmaze-medium-v0", &settings);
        // Two job-array tasks with a cold cache: one collects, the other waits and reuses.
        let outcomes: Vec<bool> = std::thread::scope(|scope| {
            let tasks: Vec<_> = (0..2)
                .map(|_| scope.spawn(|| collect_or_reuse("pointmaze-medium-v0", &config, &settings, &path, false, &|| {}).unwrap().is_some()))
                .collect();
            tasks.into_iter().map(|t| t.join().unwrap()).collect()
        });
        assert_eq!(outcomes.iter().filter(|&&collected| collected).count(), 1, "{outcomes:?}");
        assert!(is_reusable(&path, "pointmaze-medium-v0", &config, &settings));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
