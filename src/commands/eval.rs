//! `waymark eval RUN [--episodes N] [--record out.rrd]`: evaluates a trained run under the
//! shared protocol (reference §2.5, §2.8): deterministic actions (temperature 0), the goal given
//! as a full observation of the robot at the goal, success = reaching the goal within the
//! success radius before the time limit, episode k on task k mod (number of tasks).
//!
//! Episodes run on a batch of envs stepped in parallel; the agent acts for all running envs in
//! one batched forward pass per step.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use rayon::prelude::*;
use serde::Serialize;

use waymark::record::{EpisodeTrace, Recorder, task_counts};
use waymark_base::atomic::write_atomic;
use waymark_base::rng::{derive_seed, rng_from_seed};
use waymark_envs::maze::{CELL_SIZE, MazeGrid};
use waymark_envs::{Env, MazeEnv, ResetOptions};
use waymark_learn::Agent;
use waymark_learn::agent::config_with_overrides;
use waymark_registry::{EnvSpec, Registry};

use super::train::{RunFile, load_agent, maze_facts};

/// Envs stepped together; more only adds memory once both cores are busy.
const MAX_PARALLEL_ENVS: usize = 64;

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
    #[arg(long)]
    pub json: bool,
}

/// What evaluation reports (also written into the run, see [`report_file`]).
#[derive(Debug, Serialize)]
pub struct EvalReport {
    pub run: PathBuf,
    pub agent: String,
    pub env: String,
    pub checkpoint_step: u64,
    pub temperature: f64,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    /// Success rate of each task, in task order.
    pub per_task_success: Vec<f64>,
    /// Mean distance (m) from the robot to the goal at the start and at the end of an
    /// episode: how far a policy that fails still got.
    pub mean_start_distance: f64,
    pub mean_final_distance: f64,
    pub seconds: f64,
    /// The `--set` overrides the agent ran with, when any.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub overrides: Vec<String>,
    /// The successful and the failed episodes, with what the agent did in them.
    pub succeeded: Outcome,
    pub failed: Outcome,
}

/// A set of episodes (the successful or the failed ones) and the agent's events in them
/// (QPHIL's `plan`, `reached`, `left_plan`, `pi_goal`): why episodes fail, without opening the
/// recording.
#[derive(Debug, Default, Serialize)]
pub struct Outcome {
    pub episodes: usize,
    /// Mean distance (m) to the goal at the end; 0 when there are no such episodes.
    pub mean_final_distance: f64,
    /// Per event kind, how often it happened in these episodes.
    pub events: BTreeMap<&'static str, EventCounts>,
}

#[derive(Debug, Default, Serialize)]
pub struct EventCounts {
    /// Episodes with at least one event of the kind.
    pub episodes: usize,
    /// Events of the kind per episode, over all the outcome's episodes.
    pub mean_per_episode: f64,
    /// Points per event (a plan's landmarks), over the events.
    pub mean_points: f64,
}

impl Outcome {
    fn of<'a>(traces: impl Iterator<Item = &'a EpisodeTrace>) -> Outcome {
        // Sums first (events and points per kind), divided into means at the end.
        let mut outcome = Outcome::default();
        for trace in traces {
            outcome.episodes += 1;
            outcome.mean_final_distance += final_distance(trace);
            let mut seen = BTreeSet::new();
            for event in &trace.events {
                let counts = outcome.events.entry(event.kind).or_default();
                counts.mean_per_episode += 1.0;
                counts.mean_points += event.points.len() as f64;
                if seen.insert(event.kind) {
                    counts.episodes += 1;
                }
            }
        }
        if outcome.episodes > 0 {
            outcome.mean_final_distance /= outcome.episodes as f64;
            for counts in outcome.events.values_mut() {
                counts.mean_points /= counts.mean_per_episode;
                counts.mean_per_episode /= outcome.episodes as f64;
            }
        }
        outcome
    }

    /// One line: `43 failed, ending 10.7 m from the goal; pi_goal in 26 (1.0 each), ...`.
    fn describe(&self, what: &str) -> String {
        let mut line = format!("{} {what}, ending {:.1} m from the goal", self.episodes, self.mean_final_distance);
        for (kind, c) in &self.events {
            line += &format!("; {kind} in {} ({:.1} per episode", c.episodes, c.mean_per_episode);
            if c.mean_points > 0.0 {
                line += &format!(", {:.1} points each", c.mean_points);
            }
            line += ")";
        }
        line
    }
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// How far from the goal an episode ended (m).
fn final_distance(trace: &EpisodeTrace) -> f64 {
    distance(*trace.xy.last().expect("a trace has its start"), trace.goal_xy)
}

/// How an evaluation departs from the run's own protocol, which names its report.
struct ReportKey<'a> {
    run_env: &'a str,
    env: &'a str,
    overridden: bool,
    /// `Some(n)` when the episode count differs from the preset's.
    episodes: Option<usize>,
    seed: u64,
    temperature: f64,
}

/// Where evaluation writes its report in the run directory: `eval.json` for the run's own env,
/// config and protocol; `eval@ENV.json` on another env; then `.set` under `--set`, `.eN` for
/// another episode count, `.seedS` and `.tT` for another seed or temperature, so a quick
/// 5-episode look never overwrites the full report.
fn report_file(key: &ReportKey) -> String {
    let mut name = String::from("eval");
    if key.env != key.run_env {
        name += &format!("@{}", key.env);
    }
    if key.overridden {
        name += ".set";
    }
    if let Some(n) = key.episodes {
        name += &format!(".e{n}");
    }
    if key.seed != 0 {
        name += &format!(".seed{}", key.seed);
    }
    if key.temperature != 0.0 {
        name += &format!(".t{}", key.temperature);
    }
    name + ".json"
}

pub fn run(args: EvalArgs, registry: &Registry) -> Result<()> {
    let (report, _) = evaluate(&args, registry)?;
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

/// Evaluates the run's last checkpoint; returns the report and the episode traces.
pub fn evaluate(args: &EvalArgs, registry: &Registry) -> Result<(EvalReport, Vec<EpisodeTrace>)> {
    let mut run = RunFile::load(&args.run)?;
    if !args.overrides.is_empty() {
        run.agent = config_with_overrides(run.agent.as_ref(), &args.overrides)?;
    }
    let env_id = args.env.clone().unwrap_or_else(|| run.env.clone());
    let spec = registry.spec(&env_id)?;
    let probe = spec.make().with_context(|| format!("cannot build {env_id}"))?;
    let obs_dim = probe.observation_space().dim();
    let action_dim = probe.action_space().dim();
    let ctx = waymark_learn::AgentContext { obs_dim, goal_dim: obs_dim, action_dim, seed: 0, maze: Some(maze_facts(probe.grid())) };
    // A checkpoint for other dimensions fails to load with the mismatching tensor named.
    let (agent, restored) = load_agent(&run, &args.run, &ctx)?;
    let step = restored.step;
    anyhow::ensure!(step > 0, "{} has no checkpoint yet: train it first", args.run.display());
    let episodes = args.episodes.unwrap_or(run.preset.eval_episodes);
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let started = Instant::now();
    anyhow::ensure!(args.temperature.is_finite() && args.temperature >= 0.0, "--temperature must be a non-negative number");
    let traces = run_episodes(&spec, agent.as_ref(), episodes, args.seed, args.temperature, args.record.is_some())?;
    let seconds = started.elapsed().as_secs_f64();
    let num_tasks = probe.num_tasks();
    let per_task_success = task_counts(&traces, num_tasks).into_iter().map(|(n, s)| s as f64 / n as f64).collect();
    let successes = traces.iter().filter(|t| t.success).count();
    let mean = |f: &dyn Fn(&EpisodeTrace) -> f64| traces.iter().map(f).sum::<f64>() / traces.len() as f64;
    let report = EvalReport {
        run: args.run.clone(),
        agent: run.agent.name().to_string(),
        env: env_id,
        checkpoint_step: step,
        temperature: args.temperature,
        episodes,
        successes,
        success_rate: successes as f64 / episodes as f64,
        per_task_success,
        mean_start_distance: mean(&|t| distance(t.start_xy, t.goal_xy)),
        mean_final_distance: mean(&final_distance),
        seconds,
        overrides: args.overrides.clone(),
        succeeded: Outcome::of(traces.iter().filter(|t| t.success)),
        failed: Outcome::of(traces.iter().filter(|t| !t.success)),
    };
    let file = report_file(&ReportKey {
        run_env: &run.env,
        env: &report.env,
        overridden: !args.overrides.is_empty(),
        episodes: (episodes != run.preset.eval_episodes).then_some(episodes),
        seed: args.seed,
        temperature: args.temperature,
    });
    write_atomic(&args.run.join(file), serde_json::to_string_pretty(&report)?.as_bytes())?;
    if let Some(path) = &args.record {
        let spec_json = serde_json::to_string_pretty(&spec)?;
        let recorder = Recorder::create(path, "waymark-eval", &spec_json)?;
        recorder.log_document("run/config", &serde_json::to_string_pretty(&run)?)?;
        recorder.log_document("eval/report", &serde_json::to_string_pretty(&report)?)?;
        recorder.log_maze(probe.grid())?;
        log_landmarks(&recorder, agent.as_ref(), probe.grid())?;
        for trace in &traces {
            recorder.log_episode(trace)?;
        }
        recorder.finish()?;
    }
    Ok((report, traces))
}

/// The agent's landmark map over the free cells (a 0.5 m lattice), if it has landmarks.
fn log_landmarks(recorder: &Recorder, agent: &dyn Agent, grid: &MazeGrid) -> Result<()> {
    const SPACING: f64 = 0.5;
    let per_cell = (CELL_SIZE / SPACING) as usize;
    let points: Vec<[f32; 2]> = grid
        .free_cells()
        .flat_map(|c| {
            let [cx, cy] = grid.cell_center(c);
            (0..per_cell * per_cell).map(move |k| {
                let offset = |i: usize| (i as f64 + 0.5) * SPACING - CELL_SIZE / 2.0;
                [(cx + offset(k % per_cell)) as f32, (cy + offset(k / per_cell)) as f32]
            })
        })
        .collect();
    let flat: Vec<f32> = points.iter().flatten().copied().collect();
    if let Some((tokens, centres)) = agent.landmark_map(&flat)? {
        recorder.log_landmarks(&points, &tokens, &centres)?;
    }
    Ok(())
}

/// One env slot of the batch: the episode it runs and what it has seen.
struct Slot {
    env: MazeEnv,
    obs: Vec<f64>,
    goal: Vec<f32>,
    trace: EpisodeTrace,
}

fn start_episode(env: &mut MazeEnv, k: usize, seed: u64) -> Result<(Vec<f64>, Vec<f32>, EpisodeTrace)> {
    let num_tasks = env.num_tasks();
    let (obs, info) = env.reset(Some(derive_seed(seed, k as u64)), &ResetOptions { task: Some(k % num_tasks) })?;
    let trace = EpisodeTrace::start(k, env, &obs, &info);
    Ok((obs, info.goal_obs.iter().map(|v| *v as f32).collect(), trace))
}

/// Runs `episodes` episodes; the traces come back in episode order. With `diagnostics` the
/// traces also hold the agent's value and subgoal at every step (for recordings).
pub fn run_episodes(spec: &EnvSpec, agent: &dyn Agent, episodes: usize, seed: u64, temperature: f64, diagnostics: bool) -> Result<Vec<EpisodeTrace>> {
    let width = episodes.min(MAX_PARALLEL_ENVS);
    let mut slots: Vec<Option<Slot>> = Vec::with_capacity(width);
    for k in 0..width {
        let mut env = spec.make()?;
        let (obs, goal, trace) = start_episode(&mut env, k, seed)?;
        agent.start_episode(k);
        slots.push(Some(Slot { env, obs, goal, trace }));
    }
    let mut next = width;
    let mut finished = Vec::with_capacity(episodes);
    let mut rng = rng_from_seed(derive_seed(seed, u64::MAX));
    while slots.iter().any(Option::is_some) {
        let active: Vec<usize> = (0..slots.len()).filter(|&i| slots[i].is_some()).collect();
        let mut observations = Vec::new();
        let mut goals = Vec::new();
        for &i in &active {
            let slot = slots[i].as_ref().expect("active");
            observations.extend(slot.obs.iter().map(|v| *v as f32));
            goals.extend_from_slice(&slot.goal);
        }
        let actions = agent.act_episodes(&active, &observations, &goals, temperature, &mut rng)?;
        if diagnostics {
            let values = agent.value(&observations, &goals, active.len())?;
            let subgoals = agent.episode_subgoals(&active, &observations, &goals)?;
            for (k, slot) in slots.iter_mut().filter_map(Option::as_mut).enumerate() {
                if let Some(v) = &values {
                    slot.trace.values.push(f64::from(v[k]));
                }
                if let Some(g) = &subgoals {
                    slot.trace.subgoals.push([f64::from(g[k][0]), f64::from(g[k][1])]);
                }
            }
        }
        let mut stepping: Vec<(&mut Slot, Vec<f64>)> = Vec::with_capacity(active.len());
        for (slot, action) in slots.iter_mut().filter_map(Option::as_mut).zip(actions) {
            stepping.push((slot, action.into_iter().map(f64::from).collect()));
        }
        let done: Vec<bool> = stepping
            .into_par_iter()
            .map(|(slot, action)| -> Result<bool> {
                let step = slot.env.step(&action)?;
                slot.trace.push_step(&slot.env, &step, action);
                let done = step.done();
                slot.obs = step.obs;
                Ok(done)
            })
            .collect::<Result<_>>()?;
        for (&i, done) in active.iter().zip(done) {
            if !done {
                continue;
            }
            let slot = slots[i].as_mut().expect("active");
            slot.trace.events = agent.episode_events(i);
            if next < episodes {
                let (obs, goal, trace) = start_episode(&mut slot.env, next, seed)?;
                agent.start_episode(i);
                next += 1;
                slot.obs = obs;
                slot.goal = goal;
                finished.push(std::mem::replace(&mut slot.trace, trace));
            } else {
                finished.push(slots[i].take().expect("active").trace);
            }
        }
    }
    finished.sort_by_key(|t| t.index);
    Ok(finished)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_departure_from_the_protocol_names_its_own_report() {
        let protocol = ReportKey { run_env: "a-v0", env: "a-v0", overridden: false, episodes: None, seed: 0, temperature: 0.0 };
        assert_eq!(report_file(&protocol), "eval.json");
        assert_eq!(report_file(&ReportKey { env: "random-a-v0", ..protocol }), "eval@random-a-v0.json");
        let quick = ReportKey { overridden: true, episodes: Some(5), ..protocol };
        assert_eq!(report_file(&quick), "eval.set.e5.json");
        assert_eq!(report_file(&ReportKey { seed: 3, temperature: 1.0, ..protocol }), "eval.seed3.t1.json");
    }
}
