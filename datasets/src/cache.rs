//! The dataset cache: collected files live under one data directory, named by everything that
//! determines their content, so `waymark collect` can reuse a finished file instead of
//! collecting it again.
//!
//! The directory is `$WAYMARK_DATA` if set, else `$XDG_DATA_HOME/waymark`, else
//! `~/.local/share/waymark`.

use std::path::{Path, PathBuf};

use crate::collect::CollectSettings;
use crate::dataset::Metadata;
use crate::error::DatasetError;
use crate::npz;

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
