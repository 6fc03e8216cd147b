//! `waymark dataset inspect|validate <file>`: what a dataset holds, and whether it is sound.
//! Files are `.npz` (waymark's own or OGBench's) or `.hdf5` (D4RL). The env a file belongs to
//! comes from `--env`, else from the env embedded in a waymark file.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::Subcommand;
use serde::Serialize;

use waymark::record::{Layout, Recorder};
use waymark_datasets::check::{CheckReport, ensure_fits, validate};
use waymark_datasets::summary::{Summary, heat_map, summarize};
use waymark_datasets::{Dataset, read_dataset};
use waymark_envs::MazeEnvConfig;
use waymark_registry::Registry;

#[derive(Subcommand)]
pub enum DatasetCommand {
    /// Sizes, trajectories, action statistics and per-cell coverage.
    Inspect {
        file: PathBuf,
        /// The env the data belongs to (default: the one recorded in the file).
        #[arg(long)]
        env: Option<String>,
        /// Also write the trajectories and coverage over the maze to this rerun file.
        #[arg(long, value_name = "FILE")]
        record: Option<PathBuf>,
        /// Print one JSON document instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Check shapes, jumps, trajectory ends, action bounds and agreement with the env's physics.
    /// Exits non-zero when a check fails.
    Validate {
        file: PathBuf,
        /// The env the data belongs to (default: the one recorded in the file).
        #[arg(long)]
        env: Option<String>,
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: DatasetCommand, registry: &Registry) -> Result<()> {
    match command {
        DatasetCommand::Inspect { file, env, record, json } => inspect(&file, env.as_deref(), record.as_deref(), json, registry),
        DatasetCommand::Validate { file, env, json } => check(&file, env.as_deref(), json, registry),
    }
}

/// The dataset and the env config it is judged against.
fn load(file: &Path, env: Option<&str>, registry: &Registry) -> Result<(Dataset, Option<MazeEnvConfig>)> {
    let dataset = read_dataset(file)?;
    let config = match env {
        Some(id) => Some(registry.spec(id)?.config),
        None => dataset.metadata.as_ref().map(|m| m.env.clone()),
    };
    Ok((dataset, config))
}

/// At most this many trajectories go into a recording; more only slow the viewer down.
const MAX_RECORDED_TRAJECTORIES: usize = 500;

fn inspect(file: &Path, env: Option<&str>, record: Option<&Path>, json: bool, registry: &Registry) -> Result<()> {
    let (dataset, config) = load(file, env, registry)?;
    if let Some(config) = &config {
        ensure_fits(file, &dataset, config)?;
    }
    let summary = summarize(&dataset, config.as_ref());
    if let Some(path) = record {
        let (Some(config), Some(coverage)) = (&config, &summary.coverage) else {
            bail!("{}: recording needs the maze; pass --env <id>", file.display())
        };
        let meta_json = serde_json::to_string_pretty(&dataset.metadata)?;
        let recorder = Recorder::create(path, "waymark-dataset", &meta_json)?;
        recorder.log_maze(&config.maze.grid)?;
        let obs = dataset.observations();
        let paths: Vec<Vec<[f64; 2]>> = dataset
            .trajectories()
            .take(MAX_RECORDED_TRAJECTORIES)
            .map(|rows| rows.map(|i| [f64::from(obs.row(i)[0]), f64::from(obs.row(i)[1])]).collect())
            .collect();
        recorder.log_dataset(&config.maze.grid, &paths, &coverage.visits)?;
        recorder.send_layout(Layout::Dataset)?;
        recorder.finish()?;
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print_summary(file, &summary, config.as_ref());
    }
    Ok(())
}

fn print_summary(file: &Path, s: &Summary, config: Option<&MazeEnvConfig>) {
    println!("{}", file.display());
    if let Some(m) = &s.metadata {
        let c = &m.collector;
        println!("  {} {} ({:?} split), seed {}, noise {}, collector v{}", m.env_id, c.kind.name(), m.split, c.seed, c.noise, c.collector_version);
    }
    println!(
        "  {} rows, {} transitions, {} trajectories of {}..{} rows",
        s.rows, s.transitions, s.trajectories, s.trajectory_rows[0], s.trajectory_rows[1]
    );
    println!("  observation {}, action {}, {:.1} MB in memory", s.obs_dim, s.action_dim, s.memory_bytes as f64 / 1e6);
    let fmt = |v: &[f64]| v.iter().map(|x| format!("{x:+.2}")).collect::<Vec<_>>().join(" ");
    println!("  action mean {}", fmt(&s.actions.mean));
    println!("  action std  {}", fmt(&s.actions.std));
    println!("  {:.1}% of action values at the bounds", 100.0 * s.actions.clipped_fraction);
    if let Some(goals) = s.goals_per_trajectory {
        println!("  {goals:.1} goals walked to per trajectory");
    }
    if let Some(r) = &s.relabel {
        println!(
            "  relabelled goals: the expert heads more than 45 degrees off the shortest path to a uniform-future goal in {:.1}% of {} (state, goal) pairs (more than 90: {:.1}%; heading over {} steps); {:.1}% of the pairs drawn were already at their goal",
            100.0 * r.off_45,
            r.pairs,
            100.0 * r.off_90,
            r.heading_steps,
            100.0 * r.reached
        );
    }
    if let (Some(cov), Some(config)) = (&s.coverage, config) {
        println!(
            "  coverage: {} of {} free cells visited ({} rows outside free cells); visits, log scale 1..9:",
            cov.visited_cells, cov.free_cells, cov.rows_outside
        );
        for line in heat_map(&config.maze.grid, cov).lines() {
            println!("    {line}");
        }
    }
}

#[derive(Serialize)]
struct ValidateReport<'a> {
    file: &'a Path,
    passed: bool,
    #[serde(flatten)]
    report: &'a CheckReport,
}

fn check(file: &Path, env: Option<&str>, json: bool, registry: &Registry) -> Result<()> {
    let (dataset, config) = load(file, env, registry)?;
    let report = validate(&dataset, config.as_ref())?;
    if json {
        let doc = ValidateReport { file, passed: report.passed(), report: &report };
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        for c in &report.checks {
            println!("{} {}: {}", if c.passed { "ok  " } else { "FAIL" }, c.name, c.detail);
        }
        if config.is_none() {
            println!("(no env known: pass --env <id> to check against the maze and its physics)");
        }
    }
    if !report.passed() {
        bail!("{}: {} of {} checks failed", file.display(), report.checks.iter().filter(|c| !c.passed).count(), report.checks.len());
    }
    Ok(())
}
