//! `waymark replay <id> --qpos0 ... --qvel0 ... --actions a.npy --out obs.npy`: open-loop replay
//! of an action sequence from a given physics state, for checking waymark's physics against
//! other simulators. Row t of the output is the observation after action t; the time limit and
//! the goal do not stop the replay.

use std::path::PathBuf;

use anyhow::{Context, Result, ensure};
use clap::Args;

use waymark_datasets::npy::{self, Array2};
use waymark_envs::{Env, ResetOptions};
use waymark_registry::Registry;

#[derive(Args)]
pub struct ReplayArgs {
    /// Environment id, e.g. antmaze-medium-v0.
    pub id: String,
    /// Initial qpos: comma- or space-separated numbers (15 for the ant, 2 for the point).
    #[arg(long, allow_hyphen_values = true)]
    pub qpos0: String,
    /// Initial qvel: comma- or space-separated numbers (14 for the ant, 2 for the point).
    #[arg(long, allow_hyphen_values = true)]
    pub qvel0: String,
    /// Actions as a (T, action_dim) float32 or float64 `.npy` array.
    #[arg(long)]
    pub actions: PathBuf,
    /// Where to write the (T, obs_dim) float64 observations.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_numbers(flag: &str, text: &str) -> Result<Vec<f64>> {
    text.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().with_context(|| format!("{flag}: {s:?} is not a number")))
        .collect()
}

pub fn run(args: ReplayArgs, registry: &Registry) -> Result<()> {
    let spec = registry.spec(&args.id)?;
    let mut env = spec.make()?;
    let qpos = parse_numbers("--qpos0", &args.qpos0)?;
    let qvel = parse_numbers("--qvel0", &args.qvel0)?;
    let actions = npy::read_file(&args.actions).map_err(anyhow::Error::msg)?;
    let dim = env.action_space().dim();
    ensure!(actions.cols == dim, "{}: actions have {} columns but {} takes {dim}-dimensional actions", args.actions.display(), actions.cols, spec.id);
    if let Some(k) = actions.data.iter().position(|a| !a.is_finite()) {
        anyhow::bail!("{}: action {} holds {}, not a finite number", args.actions.display(), k / dim.max(1), actions.data[k]);
    }
    env.reset(Some(0), &ResetOptions::default())?;
    env.set_state(&qpos, &qvel)?;
    let mut out = Array2 { rows: 0, cols: env.observation_space().dim(), data: Vec::new() };
    for t in 0..actions.rows {
        let obs = env.step_physics(actions.row(t)).with_context(|| format!("action {t}"))?;
        out.data.extend_from_slice(&obs);
        out.rows += 1;
    }
    npy::write_file(&args.out, &out).with_context(|| format!("cannot write {}", args.out.display()))?;
    println!("{}: replayed {} actions, wrote {}", spec.id, out.rows, args.out.display());
    Ok(())
}
