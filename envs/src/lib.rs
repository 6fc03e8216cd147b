//! waymark environments: Gymnasium-style goal-conditioned mazes on MuJoCo.
//!
//! - [`maze`]: grids and maze files (the data an env is made of),
//! - [`env`]: the `Env` trait, `Step`, `Info`,
//! - [`config`]: `MazeEnvConfig`, what defines an env, as data,
//! - [`maze_env`]: `MazeEnv`, the D4RL ant or the OGBench point mass in a generated maze (feature
//!   `mujoco`, on by default),
//! - [`tasks`]: the D4RL evaluation protocol and Random-AntMaze task cycles,
//! - [`oracle`]: BFS waypoints and the scripted ant gait that walks any maze,
//! - [`vector`]: many envs stepped in parallel,
//! - [`checker`]: Gymnasium's `check_env`, for every registered env.

pub mod checker;
pub mod config;
pub mod env;
pub mod error;
pub mod maze;
#[cfg(feature = "mujoco")]
pub mod maze_env;
pub mod mjcf;
pub mod oracle;
pub mod robot;
pub mod space;
pub mod tasks;
pub mod vector;

pub use config::MazeEnvConfig;
pub use env::{Env, Info, ResetOptions, Step};
pub use error::EnvError;
pub use maze::{MazeError, MazeFile, MazeGrid};
#[cfg(feature = "mujoco")]
pub use maze_env::MazeEnv;
pub use oracle::{AntGait, BfsNavigator, GaitParams, OracleNavigator};
pub use robot::Robot;
pub use space::BoxSpace;
pub use tasks::TaskSet;
pub use vector::{AutoresetMode, FinalStep, VectorEnv};
