//! `waymark eval RUN [--episodes N] [--record out.rrd]`: evaluates a trained run under the
//! shared protocol (`waymark::evaluate`) and prints the report.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use waymark::evaluate::{EvalRequest, evaluate};
use waymark_registry::Registry;

#[derive(Args, Clone)]
pub struct EvalArgs {
    /// A run directory written by `waymark train`.
    pub run: PathBuf,
    /// Episodes (default: the run's preset).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Evaluate on this env instead of the one trained on (same maze and robot dimensions).
    #[arg(long)]
    pub env: Option<String>,
    /// Seed of the episodes (starts, goals, physics noise) and of the action noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Policy temperature: 0 (the protocol) acts with the mean; 1 samples the learned Gaussian.
    #[arg(long, default_value_t = 0.0)]
    pub temperature: f64,
    /// Write the episodes to this rerun recording (over the maze).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Override a field of the run's agent config for this evaluation: a dotted path into the
    /// config's JSON (`waymark agents NAME`) and a JSON value (a bare word is a string), e.g.
    /// `--set inference.replan=on_unplanned_landmark --set inference.plan_samples=8`.
    /// Repeatable. A field that changes a network's shape fails when the checkpoint loads.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub overrides: Vec<String>,
    /// Evaluate the checkpoint of this step instead of the last (a preset's `eval_at` steps
    /// are kept).
    #[arg(long, value_name = "STEP")]
    pub checkpoint: Option<u64>,
    #[arg(long)]
    pub json: bool,
}

impl EvalArgs {
    pub fn request(&self) -> EvalRequest {
        EvalRequest {
            run: self.run.clone(),
            episodes: self.episodes,
            env: self.env.clone(),
            seed: self.seed,
            temperature: self.temperature,
            record: self.record.clone(),
            overrides: self.overrides.clone(),
            checkpoint: self.checkpoint,
            show_progress: !self.json,
        }
    }
}

pub fn run(args: EvalArgs, registry: &Registry) -> Result<()> {
    let (report, _) = evaluate(&args.request(), registry)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} on {} (checkpoint step {}): success {:.1}% ({}/{}), distance to goal {:.1} m -> {:.1} m, in {:.1} s",
            report.agent,
            report.env,
            report.checkpoint_step,
            100.0 * report.success_rate,
            report.successes,
            report.episodes,
            report.mean_start_distance,
            report.mean_final_distance,
            report.seconds
        );
        if report.per_task_success.len() > 1 {
            let tasks: Vec<String> = report.per_task_success.iter().enumerate().map(|(t, s)| format!("{t}:{:.0}%", 100.0 * s)).collect();
            println!("per task: {}", tasks.join(" "));
        }
        for (outcome, what) in [(&report.succeeded, "succeeded"), (&report.failed, "failed")] {
            if outcome.episodes > 0 {
                println!("{}", outcome.describe(what));
            }
        }
        if let Some(path) = &args.record {
            println!("recording: {} (open with `rerun {}`)", path.display(), path.display());
        }
    }
    Ok(())
}
