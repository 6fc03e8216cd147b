//! Shards: which runs of a plan one job (a Slurm array task, a `--jobs` child) owns.

use std::fmt;
use std::str::FromStr;

use anyhow::{Result, bail, ensure};
use serde::{Deserialize, Serialize};

use super::*;

/// A share of a plan's cells: shard `index` of `count` owns the cells at positions `i` with
/// `i % count == index` (0-based).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Shard {
    /// 0-based shard index, below `count`.
    pub index: usize,
    /// Number of shards, at least 1.
    pub count: usize,
}

impl Shard {
    /// The single shard that owns every cell, `0/1`.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// A checked shard: `count >= 1` and `index < count`.
    pub fn new(index: usize, count: usize) -> Result<Shard> {
        ensure!(count >= 1, "a shard count of 0; shards are `I/N` with N >= 1, e.g. `0/4`");
        ensure!(index < count, "shard {index}/{count} does not exist: shard indices are 0-based, 0 to {}", count - 1);
        Ok(Shard { index, count })
    }

    /// Parses `"I/N"`, shard `I` (0-based) of `N`, e.g. `"0/4"` to `"3/4"`.
    pub fn parse(s: &str) -> Result<Shard> {
        let spec = s.trim();
        let Some((i, n)) = spec.split_once('/') else {
            bail!("shard `{spec}` is not of the form `I/N` (shard I of N, 0-based), e.g. `0/4`");
        };
        let number = |part: &str, what: &str| -> Result<usize> {
            part.trim()
                .parse()
                .map_err(|_| anyhow::anyhow!("the {what} `{}` of shard `{spec}` is not a non-negative integer; write e.g. `0/4`", part.trim()))
        };
        Shard::new(number(i, "index")?, number(n, "count")?)
    }

    /// The shard of a Slurm job-array task, from the process environment; see
    /// [`Shard::from_lookup`].
    pub fn from_env() -> Result<Option<Shard>> {
        Shard::from_lookup(|key| std::env::var_os(key).map(|v| v.to_string_lossy().into_owned()))
    }

    /// The shard of a Slurm job-array task, reading variables through `lookup`: index
    /// `SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN`, count `SLURM_ARRAY_TASK_COUNT`.
    ///
    /// `None` when none of the three is set (not an array task). Errors when only some are set,
    /// when one is not a number, and when they do not give a shard (`--array` with a step or a
    /// list with gaps, such as `0-7:2` or `1,4`): waymark needs a contiguous array like `0-7`.
    pub fn from_lookup(lookup: impl Fn(&str) -> Option<String>) -> Result<Option<Shard>> {
        let vars = [SLURM_ID, SLURM_COUNT, SLURM_MIN].map(|k| (k, lookup(k)));
        if vars.iter().all(|(_, v)| v.is_none()) {
            return Ok(None);
        }
        let missing: Vec<&str> = vars.iter().filter(|(_, v)| v.is_none()).map(|(k, _)| *k).collect();
        ensure!(
            missing.is_empty(),
            "the Slurm job-array variables are incomplete: {} not set, but {} set; pass --shard I/N",
            missing.join(" and "),
            vars.iter().filter(|(_, v)| v.is_some()).map(|(k, _)| *k).collect::<Vec<_>>().join(" and ")
        );
        let [id, count, min] = vars.map(|(k, v)| {
            let v = v.unwrap_or_default();
            v.trim().parse::<usize>().map_err(|_| anyhow::anyhow!("{k}=`{v}` is not a non-negative integer; pass --shard I/N"))
        });
        let (id, count, min) = (id?, count?, min?);
        let inconsistent = |why: &str| {
            anyhow::anyhow!(
                "{SLURM_ID}={id}, {SLURM_MIN}={min} and {SLURM_COUNT}={count} do not give a shard ({why}); \
                 waymark needs a contiguous job array without a step, e.g. `#SBATCH --array=0-7`, or pass --shard I/N"
            )
        };
        ensure!(count >= 1, inconsistent("the task count is 0"));
        ensure!(id >= min, inconsistent("the task id is below the minimum"));
        let index = id - min;
        ensure!(index < count, inconsistent(&format!("index {index} is not below the task count")));
        Ok(Some(Shard { index, count }))
    }

    /// Whether the run at position `i` among the plan's distinct runs belongs to this shard
    /// (shards are dealt runs: [`Plan::shard_cells`]).
    pub fn owns(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

impl FromStr for Shard {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Shard> {
        Shard::parse(s)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}
