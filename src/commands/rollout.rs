//! `waymark rollout <id> --policy oracle|random`: runs episodes in parallel (one env per worker
//! thread), reports the success rate per task and overall, and optionally records them to rerun.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use rayon::prelude::*;
use serde::Serialize;

use waymark::record::{EpisodeTrace, Layout, Recorder, task_counts};
use waymark_base::rng::{derive_seed, rng_from_seed};
use waymark_datasets::collect::MAX_ACTION_NOISE;
use waymark_datasets::settings::D4RL_ACTION_NOISE;
use waymark_envs::oracle::{GaitParams, OracleNavigator};
use waymark_envs::{Env, MazeEnv, ResetOptions};
use waymark_learn::preset::MAX_EPISODES;
use waymark_registry::{EnvSpec, Registry};

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum PolicyKind {
    /// The scripted expert: BFS waypoints plus the trot gait (ant) or straight steps (point).
    Oracle,
    /// Uniform random actions.
    Random,
}

#[derive(Args)]
pub struct RolloutArgs {
    /// Environment id, e.g. antmaze-medium-v0 (see `waymark envs list`).
    pub id: String,
    #[arg(long, value_enum, default_value = "oracle")]
    pub policy: PolicyKind,
    /// Number of episodes; episode k uses task k mod (number of tasks).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    /// Std of the Gaussian noise added to the oracle's actions before clipping (D4RL: 0.2).
    #[arg(long, default_value_t = D4RL_ACTION_NOISE)]
    pub noise: f64,
    /// The oracle's ant gait: the default parameters (what dataset collection uses), or
    /// parameters drawn per episode from `GaitParams::randomized` (how robust the gait is).
    #[arg(long)]
    pub random_gait: bool,
    /// Seed of the whole rollout; episode k derives its own seeds from it.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write a rerun recording of every episode to this `.rrd` file.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Print one JSON document instead of text.
    #[arg(long)]
    pub json: bool,
}

/// What the command reports.
#[derive(Serialize)]
struct RolloutReport {
    id: String,
    policy: PolicyKind,
    episodes: usize,
    noise: f64,
    seed: u64,
    successes: usize,
    success_rate: f64,
    per_task: Vec<TaskReport>,
    /// Steps of the successful episodes.
    steps_to_goal: Option<StepStats>,
    max_episode_steps: usize,
    spec: EnvSpec,
}

#[derive(Serialize)]
struct TaskReport {
    task: usize,
    episodes: usize,
    successes: usize,
    success_rate: f64,
}

#[derive(Serialize)]
struct StepStats {
    mean: f64,
    p50: usize,
    p90: usize,
    max: usize,
}

pub fn run(args: RolloutArgs, registry: &Registry) -> Result<()> {
    anyhow::ensure!((1..=MAX_EPISODES).contains(&args.episodes), "--episodes must be between 1 and {MAX_EPISODES}, not {}", args.episodes);
    anyhow::ensure!(
        args.noise.is_finite() && (0.0..=MAX_ACTION_NOISE).contains(&args.noise),
        "--noise must be a number from 0 to {MAX_ACTION_NOISE}, not {}",
        args.noise
    );
    let spec = registry.spec(&args.id)?;
    // Build one env up front so a bad spec fails before any worker starts.
    let probe = spec.make().with_context(|| format!("cannot build {}", spec.id))?;
    let num_tasks = probe.num_tasks();
    let traces: Vec<EpisodeTrace> = (0..args.episodes)
        .into_par_iter()
        .map_init(|| spec.make().expect("the spec built once already"), |env, k| run_episode(env, &args, k, num_tasks))
        .collect::<Result<_>>()?;
    let report = summarise(&args, spec.clone(), &traces, probe.max_episode_steps(), num_tasks);
    if let Some(path) = &args.record {
        let spec_json = serde_json::to_string_pretty(&spec)?;
        let recorder = Recorder::create(path, "waymark-rollout", &spec_json)?;
        recorder.log_maze(probe.grid())?;
        for trace in &traces {
            recorder.log_episode(trace)?;
        }
        recorder.log_document("rollout/report", &serde_json::to_string_pretty(&report)?)?;
        recorder.send_layout(Layout::Episodes(&traces))?;
        recorder.finish()?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_report(&report, args.record.as_deref());
    }
    Ok(())
}

fn run_episode(env: &mut MazeEnv, args: &RolloutArgs, k: usize, num_tasks: usize) -> Result<EpisodeTrace> {
    let episode_seed = derive_seed(args.seed, k as u64);
    let mut policy_rng = rng_from_seed(derive_seed(episode_seed, 1));
    let options = ResetOptions { task: Some(k % num_tasks) };
    let (mut obs, info) = env.reset(Some(episode_seed), &options)?;
    let robot = env.robot();
    let gait = if args.random_gait { GaitParams::randomized(&mut policy_rng) } else { GaitParams::default() };
    let mut oracle = OracleNavigator::new(env.grid(), robot, gait, args.noise);
    oracle.set_goal(info.goal_xy);
    let mut trace = EpisodeTrace::start(k, env, &obs, &info);
    loop {
        let action = match args.policy {
            PolicyKind::Oracle => {
                let a = oracle.act(&obs, &mut policy_rng);
                trace.waypoints.push(oracle.waypoint());
                a
            }
            PolicyKind::Random => env.action_space().sample(&mut policy_rng),
        };
        let step = env.step(&action)?;
        trace.push_step(env, &step, action);
        if step.done() {
            return Ok(trace);
        }
        obs = step.obs;
    }
}

fn summarise(args: &RolloutArgs, spec: EnvSpec, traces: &[EpisodeTrace], max_steps: usize, num_tasks: usize) -> RolloutReport {
    let rate = |s: usize, n: usize| if n == 0 { 0.0 } else { s as f64 / n as f64 };
    let successes = traces.iter().filter(|t| t.success).count();
    let per_task = task_counts(traces, num_tasks)
        .into_iter()
        .enumerate()
        .map(|(task, (episodes, s))| TaskReport { task, episodes, successes: s, success_rate: rate(s, episodes) })
        .collect();
    let mut steps: Vec<usize> = traces.iter().filter(|t| t.success).map(|t| t.steps).collect();
    steps.sort_unstable();
    let quantile = |q: f64| steps[((steps.len() - 1) as f64 * q).round() as usize];
    let steps_to_goal = (!steps.is_empty()).then(|| StepStats {
        mean: steps.iter().sum::<usize>() as f64 / steps.len() as f64,
        p50: quantile(0.5),
        p90: quantile(0.9),
        max: quantile(1.0),
    });
    RolloutReport {
        id: spec.id.clone(),
        policy: args.policy,
        episodes: traces.len(),
        noise: args.noise,
        seed: args.seed,
        successes,
        success_rate: rate(successes, traces.len()),
        per_task,
        steps_to_goal,
        max_episode_steps: max_steps,
        spec,
    }
}

fn print_report(r: &RolloutReport, record: Option<&std::path::Path>) {
    let policy = match r.policy {
        PolicyKind::Oracle => format!("oracle (action noise {})", r.noise),
        PolicyKind::Random => "random".to_string(),
    };
    println!("{}: {policy}, {} episodes, seed {}", r.id, r.episodes, r.seed);
    println!("success {:.1}% ({}/{})", 100.0 * r.success_rate, r.successes, r.episodes);
    if let Some(s) = &r.steps_to_goal {
        println!("steps to goal: mean {:.0}, p50 {}, p90 {}, max {} (limit {})", s.mean, s.p50, s.p90, s.max, r.max_episode_steps);
    }
    if r.per_task.len() > 1 {
        let rates: Vec<String> = r.per_task.iter().map(|t| format!("{}:{}/{}", t.task, t.successes, t.episodes)).collect();
        println!("per task: {}", rates.join(" "));
    }
    if let Some(path) = record {
        println!("recording: {} (open with `rerun {}`, rerun-sdk 0.36.3)", path.display(), path.display());
    }
}
