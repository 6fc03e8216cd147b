//! `waymark train <agent> --env <id> [--dataset F] [--preset P] [--seed S] --out RUN`: trains an
//! agent offline with periodic checkpoints and validation losses, and resumes from the last
//! checkpoint when `RUN` holds an unfinished run. The loop is `waymark::train`; the run
//! directory's layout is `waymark::run`.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use waymark::train::{TrainRequest, train};
use waymark_registry::Registry;

#[derive(Args, Clone)]
pub struct TrainArgs {
    /// Agent name (see `waymark agents`), or a `.json` config file with a `"type"` field.
    pub agent: String,
    /// Environment id; a `-play`/`-diverse`/`-navigate` id also names the dataset to collect.
    #[arg(long)]
    pub env: String,
    /// Train on this `.npz` file (its `-val` twin gives the validation loss) instead of
    /// collecting the preset's dataset.
    #[arg(long, value_name = "FILE")]
    pub dataset: Option<PathBuf>,
    /// Budget: smoke, quick, paper, or a preset `.toml` file (`waymark presets show NAME`).
    #[arg(long, default_value = "quick")]
    pub preset: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run directory; an unfinished run there is resumed.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Change one field of the agent config, after the maze and budget settings (repeatable):
    /// `--set low_temperature=1 --set sampler.actor_p_randomgoal=0.3`. `run.json` records the
    /// result, so `eval` and a resumed run use it.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub overrides: Vec<String>,
    /// Print the final report as JSON.
    #[arg(long)]
    pub json: bool,
}

impl TrainArgs {
    pub fn request(&self) -> TrainRequest {
        TrainRequest {
            agent: self.agent.clone(),
            env: self.env.clone(),
            dataset: self.dataset.clone(),
            preset: self.preset.clone(),
            seed: self.seed,
            out: self.out.clone(),
            overrides: self.overrides.clone(),
        }
    }
}

pub fn run(args: TrainArgs, registry: &Registry) -> Result<()> {
    let json = args.json;
    let report = train(&args.request(), registry, !json)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let loss = |m: &BTreeMap<String, f64>| m.iter().map(|(k, v)| format!("{k} {v:.4}")).collect::<Vec<_>>().join(", ");
        println!(
            "trained {} on {} for {} steps ({:.0} steps/s{}): {}",
            report.agent,
            report.env,
            report.steps,
            report.steps_per_second,
            if report.resumed_from > 0 { format!(", resumed from step {}", report.resumed_from) } else { String::new() },
            loss(&report.final_metrics)
        );
        println!("validation: {}", loss(&report.final_validation));
        println!("run: {} (next: waymark eval {})", report.run.display(), report.run.display());
    }
    Ok(())
}
