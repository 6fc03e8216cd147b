//! `EnvSpec`: everything needed to rebuild an env, as a serde value. Specs are printed and stored
//! with every output, so a run can be rebuilt from its spec alone, without the registry or the
//! maze file that produced it.

use serde::{Deserialize, Serialize};
use waymark_envs::{EnvError, MazeEnv, MazeEnvConfig};

use crate::family::DatasetKind;

/// Why [`EnvSpec::dataset_kind`] has no kind; each front end words how to give one.
#[derive(Debug, thiserror::Error)]
pub enum DatasetKindError {
    #[error("{id} is bound to {} data; ask for no kind or use the {} id", .bound.name(), .asked.name())]
    Contradicts { id: String, bound: DatasetKind, asked: DatasetKind },
    #[error("{id} is bound to no dataset kind: ask for play, diverse or navigate")]
    Unbound { id: String },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EnvSpec {
    /// The registered id the spec was made from, e.g. `antmaze-medium-play-v0`.
    pub id: String,
    /// The env itself: maze, robot, tasks, time limit, success radius.
    pub config: MazeEnvConfig,
    /// The offline dataset the id is bound to, if any.
    pub dataset: Option<DatasetKind>,
}

impl EnvSpec {
    /// Builds the env.
    pub fn make(&self) -> Result<MazeEnv, EnvError> {
        MazeEnv::new(self.config.clone())
    }

    /// The kind of data to collect for this env: `asked`, or the id's own kind, which `asked`
    /// must not contradict (`collect antmaze-medium-play-v0 --kind navigate` is a mistake).
    pub fn dataset_kind(&self, asked: Option<DatasetKind>) -> Result<DatasetKind, DatasetKindError> {
        match (asked, self.dataset) {
            (Some(asked), Some(bound)) if asked != bound => Err(DatasetKindError::Contradicts { id: self.id.clone(), bound, asked }),
            (Some(kind), _) | (None, Some(kind)) => Ok(kind),
            (None, None) => Err(DatasetKindError::Unbound { id: self.id.clone() }),
        }
    }
}
