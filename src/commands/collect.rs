//! `waymark collect <id> --kind play|diverse`: D4RL-style datasets from the scripted oracle,
//! collected on all cores, cached and written atomically.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::{Args, ValueEnum};
use serde::Serialize;

use waymark::run::collect_with_progress;
use waymark_datasets::cache::{cached_path, data_dir};
use waymark_datasets::npz::val_path;
use waymark_datasets::settings::{COLLECTOR_VERSION, CollectSettings, D4RL_ACTION_NOISE, DatasetKind};
use waymark_registry::{DatasetKindError, Registry};

/// The dataset kinds, as the CLI spells them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum KindArg {
    Play,
    Diverse,
    Navigate,
}

impl From<KindArg> for DatasetKind {
    fn from(k: KindArg) -> DatasetKind {
        match k {
            KindArg::Play => DatasetKind::Play,
            KindArg::Diverse => DatasetKind::Diverse,
            KindArg::Navigate => DatasetKind::Navigate,
        }
    }
}

#[derive(Args)]
pub struct CollectArgs {
    /// Environment id; a `-play`/`-diverse`/`-navigate` id implies its kind.
    pub id: String,
    /// One goal per episode from the maze's goal cells (play) or from every free cell (diverse),
    /// as D4RL; or a new goal from every free cell on each arrival (navigate, as OGBench).
    #[arg(long, value_enum)]
    pub kind: Option<KindArg>,
    /// Training episodes; a tenth more (at least one) go to the `-val` file (D4RL size: 1000).
    #[arg(long, default_value_t = 1000)]
    pub episodes: usize,
    /// Transitions per episode (D4RL: 1000).
    #[arg(long, default_value_t = 1000)]
    pub steps: usize,
    /// Std of the Gaussian action noise, added before clipping (D4RL: 0.2).
    #[arg(long, default_value_t = D4RL_ACTION_NOISE)]
    pub noise: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file (`.npz`); by default the cache under the data directory ($WAYMARK_DATA).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Collect again even when a finished file with the same settings exists.
    #[arg(long)]
    pub force: bool,
    /// Print one JSON document instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct CollectReport {
    id: String,
    kind: DatasetKind,
    path: PathBuf,
    val_path: PathBuf,
    /// The file existed with the same settings and was kept.
    reused: bool,
    rows: Option<usize>,
    transitions: Option<usize>,
    seconds: Option<f64>,
    steps_per_second: Option<f64>,
    threads: usize,
}

pub fn run(args: CollectArgs, registry: &Registry) -> Result<()> {
    let spec = registry.spec(&args.id)?;
    let kind = match spec.dataset_kind(args.kind.map(DatasetKind::from)) {
        Ok(kind) => kind,
        Err(DatasetKindError::Unbound { id }) => bail!("{id} is bound to no dataset kind: pass --kind play, diverse or navigate"),
        Err(contradiction) => bail!("{contradiction}"),
    };
    let settings = CollectSettings {
        kind,
        episodes: args.episodes,
        steps: args.steps,
        noise: args.noise,
        seed: args.seed,
        collector_version: COLLECTOR_VERSION,
    };
    let path = match args.out {
        Some(p) => p,
        None => cached_path(&data_dir()?, &args.id, &settings),
    };
    if path.extension().and_then(|e| e.to_str()) != Some("npz") {
        bail!("{}: the output must be a .npz file", path.display());
    }
    let threads = rayon::current_num_threads();
    let mut report = CollectReport {
        id: args.id.clone(),
        kind,
        val_path: val_path(&path),
        path: path.clone(),
        reused: false,
        rows: None,
        transitions: None,
        seconds: None,
        steps_per_second: None,
        threads,
    };
    if let Some(stats) = collect_with_progress(&args.id, &spec.config, &settings, &path, args.force, !args.json)? {
        report.rows = Some(stats.rows);
        report.transitions = Some(stats.transitions);
        report.seconds = Some(stats.seconds);
        report.steps_per_second = Some(stats.steps_per_second);
    } else {
        report.reused = true;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else if report.reused {
        println!("reusing {} (same env, settings and collector)", path.display());
    } else {
        println!(
            "collected {} {} transitions in {:.1} s on {threads} threads ({:.0} steps/s): {} (+ {})",
            report.transitions.unwrap_or(0),
            kind.name(),
            report.seconds.unwrap_or(0.0),
            report.steps_per_second.unwrap_or(0.0),
            path.display(),
            report.val_path.display()
        );
    }
    Ok(())
}
