//! What a collection is: its kind (D4RL's play and diverse, OGBench's navigate) and settings,
//! as plain data every file records (`Metadata`), apart from the collector that needs the
//! physics ([`crate::collect`], feature `collect`).

use serde::{Deserialize, Serialize};

/// Bumped whenever the same settings would collect different data (v2: runs of fewer than ten
/// episodes get one validation episode of their own instead of a copy of the last one; v3: the ant
/// gait reads its phase from the legs instead of running a hidden clock; v4: the ant gait holds the
/// body's heading at 0 instead of letting it drift; v5: every episode walks with the default
/// gait instead of a randomised one; v6: `play` and `diverse` keep one goal per episode, as D4RL,
/// with D4RL's waypoint jitter, and `navigate` is v5's `diverse`).
pub const COLLECTOR_VERSION: u32 = 6;

/// Which goals the collector walks to, and when it draws the next.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DatasetKind {
    /// D4RL's play data: one goal per episode from the maze's hand-picked goal cells (`g`).
    Play,
    /// D4RL's diverse data: one goal per episode, anywhere in the maze.
    Diverse,
    /// OGBench's navigate data: goals anywhere in the maze, a new one on each arrival.
    Navigate,
}

impl DatasetKind {
    /// Every kind, in listing order.
    pub const ALL: [DatasetKind; 3] = [DatasetKind::Play, DatasetKind::Diverse, DatasetKind::Navigate];

    /// The kind's name, as JSON and the CLI spell it.
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Play => "play",
            DatasetKind::Diverse => "diverse",
            DatasetKind::Navigate => "navigate",
        }
    }

    /// Whether the robot gets a new goal when it arrives (else it keeps its one goal).
    pub fn redraws_goals(self) -> bool {
        self == DatasetKind::Navigate
    }
}

/// How a dataset is collected. The defaults are D4RL's: 1000 episodes of 1000 steps, noise 0.2.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CollectSettings {
    pub kind: DatasetKind,
    /// Training episodes; another tenth (at least one) goes to the validation split.
    pub episodes: usize,
    /// Transitions per episode: each episode stores `steps + 1` rows, the last one ending it.
    pub steps: usize,
    /// Standard deviation of the Gaussian action noise, added before clipping to [-1, 1].
    pub noise: f64,
    pub seed: u64,
    /// [`COLLECTOR_VERSION`] of the collector that ran.
    pub collector_version: u32,
}

/// Std of the Gaussian noise D4RL's generator adds to the expert's actions, before clipping.
pub const D4RL_ACTION_NOISE: f64 = 0.2;

impl CollectSettings {
    /// D4RL's sizes: 1000 episodes of 1000 steps at [`D4RL_ACTION_NOISE`].
    pub fn d4rl(kind: DatasetKind, seed: u64) -> CollectSettings {
        CollectSettings { kind, episodes: 1000, steps: 1000, noise: D4RL_ACTION_NOISE, seed, collector_version: COLLECTOR_VERSION }
    }

    /// Episodes of the validation split: a tenth of the training episodes (OGBench), at least one.
    pub fn val_episodes(&self) -> usize {
        (self.episodes / 10).max(1)
    }
}
