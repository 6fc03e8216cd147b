use std::path::{Path, PathBuf};

use waymark_envs::EnvError;

/// Why a dataset could not be read, written, collected or checked.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// A file problem, always naming the file.
    #[error("{}: {problem}", path.display())]
    File { path: PathBuf, problem: String },
    #[error("the environment failed: {0}")]
    Env(#[from] EnvError),
    #[error("{0}")]
    Invalid(String),
}

impl DatasetError {
    pub fn file(path: &Path, problem: impl Into<String>) -> DatasetError {
        DatasetError::File { path: path.to_path_buf(), problem: problem.into() }
    }
}
