//! Named environments: Gymnasium-style env ids, serialisable env specs, and the registry of
//! built-in and user mazes.
//!
//! - [`id`]: the id grammar `[namespace/]name-vN`,
//! - [`family`]: what each id pattern makes of a maze (`antmaze-<maze>-v0`, `pointmaze-<maze>-v0`, ...),
//! - [`spec`]: [`EnvSpec`], a serde value that rebuilds its env,
//! - [`registry`]: [`Registry`], the built-in mazes plus user maze files.

pub mod family;
pub mod id;
pub mod registry;
pub mod spec;
mod suggest;

pub use family::{DatasetKind, Family};
pub use id::{EnvId, EnvIdError};
pub use registry::{MAZE_DIR_VAR, MazeSource, RegisteredEnv, RegisteredMaze, Registry, RegistryError, read_maze_file};
pub use spec::{DatasetKindError, EnvSpec};
