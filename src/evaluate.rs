//! Evaluation under the shared protocol (reference §2.5, §2.8): deterministic actions
//! (temperature 0), the goal given as a full observation of the robot at the goal, success =
//! reaching the goal within the success radius before the time limit, episode k on task
//! k mod (number of tasks), seeded `derive_seed(eval seed, k)`.
//!
//! Episodes run on a [`VectorEnv`] stepped in parallel; the agent acts for all running
//! episodes in one batched forward pass per step.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, ensure};
use serde::{Deserialize, Serialize};

use waymark_base::atomic::write_atomic;
use waymark_base::rng::{derive_seed, rng_from_seed};
use waymark_envs::maze::{CELL_SIZE, MazeGrid};
use waymark_envs::vector::{AutoresetMode, VectorEnv};
use waymark_envs::{Env, MazeEnv, ResetOptions};
use waymark_learn::agent::config_with_overrides;
use waymark_learn::preset::MAX_EPISODES;
use waymark_learn::{Agent, RecordingHooks, Rows};
use waymark_registry::{EnvSpec, Registry};

use crate::progress::Progress;
use crate::record::{EpisodeTrace, Layout, Recorder, distance, task_counts};
use crate::run::{RunFile, agent_context, load_agent, streams};

/// Envs stepped together; more only adds memory once both cores are busy.
const MAX_PARALLEL_ENVS: usize = 64;
/// The stream of `derive_seed(eval seed, stream)` the policy's action noise draws from; the
/// episodes take the streams `0..episodes`.
const ACTION_NOISE_STREAM: u64 = u64::MAX;

/// What to evaluate.
#[derive(Clone, Debug, Default)]
pub struct EvalRequest {
    /// A run directory written by [`crate::train::train`].
    pub run: PathBuf,
    /// Episodes (default: the run's preset).
    pub episodes: Option<usize>,
    /// Evaluate on this env id instead of the one trained on (same maze and robot dimensions).
    pub env: Option<String>,
    /// Seed of the episodes (starts, goals, physics noise) and of the action noise.
    pub seed: u64,
    /// Policy temperature: 0 (the protocol) acts with the mean; 1 samples the learned Gaussian.
    pub temperature: f64,
    /// Write the episodes to this rerun recording (over the maze).
    pub record: Option<PathBuf>,
    /// `PATH=VALUE` changes to the run's agent config for this evaluation.
    pub overrides: Vec<String>,
    /// Evaluate the checkpoint of this step instead of the last one (the steps of the preset's
    /// `eval_at` are kept).
    pub checkpoint: Option<u64>,
    /// Report progress on stderr ([`Progress`]).
    pub show_progress: bool,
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
    /// The first [`PATHS_KEPT`] episodes' paths, compact, for reports to draw.
    pub paths: Vec<EpisodePath>,
}

/// What readers take back from a written [`EvalReport`] file (see [`report_file`]): the
/// numbers, not the events.
#[derive(Debug, Deserialize)]
pub struct SavedReport {
    pub env: String,
    pub checkpoint_step: u64,
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub per_task_success: Vec<f64>,
    pub mean_final_distance: f64,
    pub seconds: f64,
    /// Empty in reports written before paths were kept.
    #[serde(default)]
    pub paths: Vec<EpisodePath>,
}

impl SavedReport {
    /// Reads the report file at `path`; `hint` says what to do when it is missing.
    pub fn load(path: &Path, hint: &str) -> Result<SavedReport> {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}: {hint}", path.display()))?;
        serde_json::from_str(&text).with_context(|| format!("reading {}", path.display()))
    }
}

/// Episodes whose paths an [`EvalReport`] keeps: enough to see how a policy moves, small
/// enough that cells stay a few kilobytes.
pub const PATHS_KEPT: usize = 8;
/// A kept path holds every this-many-th position (and the last).
const PATH_STRIDE: usize = 10;

/// One episode's torso path, kept compact for reports: every [`PATH_STRIDE`]th position and
/// the last, to the centimetre.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodePath {
    /// The episode's index in the evaluation.
    pub episode: usize,
    pub task: usize,
    pub success: bool,
    pub goal_xy: [f64; 2],
    pub xy: Vec<[f32; 2]>,
}

impl EpisodePath {
    pub fn of(trace: &EpisodeTrace) -> EpisodePath {
        let centimetres = |p: &[f64; 2]| p.map(|v| ((v * 100.0).round() / 100.0) as f32);
        let last = trace.xy.len() - 1;
        let xy = trace.xy.iter().enumerate().filter(|&(k, _)| k % PATH_STRIDE == 0 || k == last).map(|(_, p)| centimetres(p)).collect();
        EpisodePath { episode: trace.index, task: trace.task, success: trace.success, goal_xy: trace.goal_xy, xy }
    }
}

/// A set of episodes (the successful or the failed ones) and the agent's events in them
/// (QPHIL's `plan`, `reached`, `left_plan`, `pi_goal`): why episodes fail, without opening the
/// recording.
#[derive(Debug, Default, Serialize)]
pub struct Outcome {
    pub episodes: usize,
    /// Mean distance (m) to the goal at the end; 0 when there are no such episodes.
    pub mean_final_distance: f64,
    /// Episodes that ended with the ant on the floor ([`EpisodeTrace::ended_fallen`]): a
    /// policy's failures split into falls and the rest, for every agent alike.
    pub fallen: usize,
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
            outcome.mean_final_distance += trace.final_distance();
            outcome.fallen += usize::from(trace.ended_fallen());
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

    /// One line: `43 failed, ending 10.7 m from the goal, 5 of them on the floor; pi_goal in 26
    /// (1.0 each), ...`.
    pub fn describe(&self, what: &str) -> String {
        let mut line = format!("{} {what}, ending {:.1} m from the goal", self.episodes, self.mean_final_distance);
        if self.fallen > 0 {
            line += &format!(", {} of them on the floor", self.fallen);
        }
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

/// How an evaluation departs from the run's own protocol, which names its report.
pub struct ReportKey<'a> {
    pub run_env: &'a str,
    pub env: &'a str,
    pub overridden: bool,
    /// `Some(n)` when the episode count differs from the preset's.
    pub episodes: Option<usize>,
    pub seed: u64,
    pub temperature: f64,
    /// `Some(step)` when an earlier checkpoint than the last is evaluated.
    pub checkpoint: Option<u64>,
}

/// Where evaluation writes its report in the run directory: `eval.json` for the run's own env,
/// config and protocol; `eval@ENV.json` on another env; then `.set` under `--set`, `.eN` for
/// another episode count, `.seedS` and `.tT` for another seed or temperature, so a quick
/// 5-episode look never overwrites the full report.
pub fn report_file(key: &ReportKey) -> String {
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
    if let Some(step) = key.checkpoint {
        name += &format!(".step{step}");
    }
    name + ".json"
}

/// The headline numbers of a set of episodes.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Summary {
    pub episodes: usize,
    pub successes: usize,
    pub success_rate: f64,
    /// Mean distance (m) from the robot to the goal at the start and at the end.
    pub mean_start_distance: f64,
    pub mean_final_distance: f64,
}

impl Summary {
    pub fn of(traces: &[EpisodeTrace]) -> Summary {
        let successes = traces.iter().filter(|t| t.success).count();
        let mean = |f: &dyn Fn(&EpisodeTrace) -> f64| traces.iter().map(f).sum::<f64>() / traces.len().max(1) as f64;
        Summary {
            episodes: traces.len(),
            successes,
            success_rate: successes as f64 / traces.len().max(1) as f64,
            mean_start_distance: mean(&|t| distance(t.start_xy, t.goal_xy)),
            mean_final_distance: mean(&EpisodeTrace::final_distance),
        }
    }
}

/// Evaluates the run's last checkpoint; returns the report (also written into the run, see
/// [`report_file`]) and the episode traces.
pub fn evaluate(req: &EvalRequest, registry: &Registry) -> Result<(EvalReport, Vec<EpisodeTrace>)> {
    let mut run = RunFile::load(&req.run)?;
    if !req.overrides.is_empty() {
        run.agent = config_with_overrides(run.agent.as_ref(), &req.overrides)?;
    }
    let spec = match &req.env {
        Some(id) => registry.spec(id)?,
        None => run.env_spec(registry)?,
    };
    let env_id = spec.id.clone();
    let probe = spec.make().with_context(|| format!("cannot build {env_id}"))?;
    let ctx = agent_context(probe.observation_space().dim(), probe.action_space().dim(), probe.grid(), run.seed);
    // A checkpoint for other dimensions fails to load with the mismatching tensor named.
    let (mut agent, restored) = load_agent(&run, &req.run, &ctx, req.checkpoint)?;
    let step = restored.step;
    ensure!(step > 0, "{} has no checkpoint yet: train it first", req.run.display());
    if agent.needs_training_data() {
        // The split training used, so the agent derives what it derived then.
        let (train_data, _, _) = run.datasets(&run.env_spec(registry)?.config)?;
        agent
            .prepare(&train_data, None, derive_seed(run.seed, streams::PREPARE), &|_| {})
            .context("preparing the restored agent on its training data")?;
    }
    let episodes = req.episodes.unwrap_or(run.preset.eval_episodes);
    ensure!((1..=MAX_EPISODES).contains(&episodes), "--episodes must be between 1 and {MAX_EPISODES}, not {episodes}");
    ensure!(req.temperature.is_finite() && req.temperature >= 0.0, "--temperature must be a non-negative number");
    let started = Instant::now();
    let progress = Progress::new(format!("evaluating {} on {env_id}", run.agent.name()), "episodes", episodes as u64, req.show_progress);
    let traces = run_episodes(&spec, agent.as_mut(), episodes, req.seed, req.temperature, req.record.is_some(), &progress)?;
    progress.finish();
    let seconds = started.elapsed().as_secs_f64();
    let per_task_success = task_counts(&traces, probe.num_tasks()).into_iter().map(|(n, s)| s as f64 / n as f64).collect();
    let summary = Summary::of(&traces);
    let report = EvalReport {
        run: req.run.clone(),
        agent: run.agent.name().to_string(),
        env: env_id,
        checkpoint_step: step,
        temperature: req.temperature,
        episodes,
        successes: summary.successes,
        success_rate: summary.success_rate,
        per_task_success,
        mean_start_distance: summary.mean_start_distance,
        mean_final_distance: summary.mean_final_distance,
        seconds,
        overrides: req.overrides.clone(),
        succeeded: Outcome::of(traces.iter().filter(|t| t.success)),
        failed: Outcome::of(traces.iter().filter(|t| !t.success)),
        paths: traces.iter().take(PATHS_KEPT).map(EpisodePath::of).collect(),
    };
    let file = report_file(&ReportKey {
        checkpoint: (!restored.newest).then_some(step),
        run_env: &run.env,
        env: &report.env,
        overridden: !req.overrides.is_empty(),
        episodes: (episodes != run.preset.eval_episodes).then_some(episodes),
        seed: req.seed,
        temperature: req.temperature,
    });
    write_atomic(&req.run.join(file), serde_json::to_string_pretty(&report)?.as_bytes())?;
    if let Some(path) = &req.record {
        let recorder = Recorder::create(path, "waymark-eval", &serde_json::to_string_pretty(&spec)?)?;
        recorder.log_document("run/config", &serde_json::to_string_pretty(&run)?)?;
        recorder.log_document("eval/report", &serde_json::to_string_pretty(&report)?)?;
        recorder.log_maze(probe.grid())?;
        if let Some(hooks) = agent.recording() {
            log_landmarks(&recorder, hooks, probe.grid())?;
        }
        for trace in &traces {
            recorder.log_episode(trace)?;
        }
        recorder.send_layout(Layout::Episodes(&traces))?;
        recorder.finish()?;
    }
    Ok((report, traces))
}

/// The agent's landmark map over the free cells (a 0.5 m lattice), if it has landmarks.
fn log_landmarks(recorder: &Recorder, hooks: &dyn RecordingHooks, grid: &MazeGrid) -> Result<()> {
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
    if let Some((tokens, centres)) = hooks.landmark_map(&flat)? {
        recorder.log_landmarks(&points, &tokens, &centres)?;
    }
    Ok(())
}

/// What one sub-env of the batch is running: the episode's latest observation, its goal and
/// its trace so far.
struct Running {
    obs: Vec<f64>,
    goal: Vec<f32>,
    trace: EpisodeTrace,
}

/// Resets sub-env `slot` into episode `k` (task k mod tasks, seed `derive_seed(seed, k)`) and
/// tells the agent.
fn start_episode(envs: &mut VectorEnv<MazeEnv>, agent: &mut dyn Agent, slot: usize, k: usize, seed: u64) -> Result<Running> {
    let num_tasks = envs.envs()[slot].num_tasks();
    let (obs, info) = envs.reset_one(slot, Some(derive_seed(seed, k as u64)), &ResetOptions { task: Some(k % num_tasks) })?;
    let trace = EpisodeTrace::start(k, &envs.envs()[slot], &obs, &info);
    agent.start_episode(slot);
    Ok(Running { obs, goal: info.goal_obs.iter().map(|v| *v as f32).collect(), trace })
}

/// Runs `episodes` episodes; the traces come back in episode order. With `diagnostics` the
/// traces also hold the agent's value and subgoal at every step (for recordings). Each
/// finished episode counts one on `progress`.
pub fn run_episodes(
    spec: &EnvSpec,
    agent: &mut dyn Agent,
    episodes: usize,
    seed: u64,
    temperature: f64,
    diagnostics: bool,
    progress: &Progress,
) -> Result<Vec<EpisodeTrace>> {
    let width = episodes.min(MAX_PARALLEL_ENVS);
    let mut envs = VectorEnv::new((0..width).map(|_| spec.make()).collect::<Result<_, _>>()?, AutoresetMode::Disabled);
    let mut slots: Vec<Option<Running>> = Vec::with_capacity(width);
    for k in 0..width {
        slots.push(Some(start_episode(&mut envs, agent, k, k, seed)?));
    }
    let mut next = width;
    let mut finished = Vec::with_capacity(episodes);
    let mut rng = rng_from_seed(derive_seed(seed, ACTION_NOISE_STREAM));
    while slots.iter().any(Option::is_some) {
        let active: Vec<usize> = (0..slots.len()).filter(|&i| slots[i].is_some()).collect();
        let mut observations = Vec::new();
        let mut goals = Vec::new();
        for &i in &active {
            let running = slots[i].as_ref().expect("active");
            observations.extend(running.obs.iter().map(|v| *v as f32));
            goals.extend_from_slice(&running.goal);
        }
        let (observations, goals) = (Rows::split(&observations, active.len())?, Rows::split(&goals, active.len())?);
        let actions = agent.act_episodes(&active, observations, goals, temperature, &mut rng)?;
        if diagnostics && let Some(hooks) = agent.recording() {
            let values = hooks.values(observations, goals)?;
            let subgoals = hooks.subgoals(&active, observations, goals)?;
            for (k, &i) in active.iter().enumerate() {
                let trace = &mut slots[i].as_mut().expect("active").trace;
                if let Some(v) = &values {
                    trace.values.push(f64::from(v[k]));
                }
                if let Some(g) = &subgoals {
                    trace.subgoals.push([f64::from(g[k][0]), f64::from(g[k][1])]);
                }
            }
        }
        let mut stepped: Vec<Option<Vec<f64>>> = vec![None; width];
        for (&i, action) in active.iter().zip(actions) {
            stepped[i] = Some(action.into_iter().map(f64::from).collect());
        }
        let steps = envs.step_some(&stepped)?;
        for (i, (step, action)) in steps.into_iter().zip(stepped).enumerate() {
            let (Some(step), Some(action)) = (step, action) else { continue };
            let running = slots[i].as_mut().expect("an env given an action runs an episode");
            running.trace.push_step(&envs.envs()[i], &step, action);
            running.obs = step.obs.clone();
            if !step.done() {
                continue;
            }
            running.trace.events = agent.recording().map(|hooks| hooks.events(i)).unwrap_or_default();
            progress.inc(1);
            if next < episodes {
                let fresh = start_episode(&mut envs, agent, i, next, seed)?;
                next += 1;
                finished.push(std::mem::replace(slots[i].as_mut().expect("running"), fresh).trace);
            } else {
                finished.push(slots[i].take().expect("running").trace);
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
        let protocol = ReportKey { run_env: "a-v0", env: "a-v0", overridden: false, episodes: None, seed: 0, temperature: 0.0, checkpoint: None };
        assert_eq!(report_file(&protocol), "eval.json");
        assert_eq!(report_file(&ReportKey { env: "random-a-v0", ..protocol }), "eval@random-a-v0.json");
        let quick = ReportKey { overridden: true, episodes: Some(5), ..protocol };
        assert_eq!(report_file(&quick), "eval.set.e5.json");
        assert_eq!(report_file(&ReportKey { seed: 3, temperature: 1.0, ..protocol }), "eval.seed3.t1.json");
        assert_eq!(report_file(&ReportKey { checkpoint: Some(5000), ..protocol }), "eval.step5000.json");
    }

    #[test]
    fn outcomes_count_the_ants_that_ended_on_the_floor() {
        let trace = |torso_z: Vec<f64>| EpisodeTrace {
            index: 0,
            task: 0,
            start_xy: [0.0, 0.0],
            goal_xy: [3.0, 4.0],
            xy: vec![[0.0, 0.0]; torso_z.len().max(1)],
            torso_z,
            actions: Vec::new(),
            waypoints: Vec::new(),
            subgoals: Vec::new(),
            values: Vec::new(),
            events: Vec::new(),
            success: false,
            steps: 0,
        };
        // Down and staying down, down for a moment and up again, walking, the point mass.
        let traces = [trace(vec![0.75, 0.5, 0.27]), trace(vec![0.75, 0.3, 0.55]), trace(vec![0.75, 0.6]), trace(Vec::new())];
        let outcome = Outcome::of(traces.iter());
        assert_eq!((outcome.episodes, outcome.fallen), (4, 1));
        assert_eq!(outcome.mean_final_distance, 5.0);
        let line = outcome.describe("failed");
        assert!(line.starts_with("4 failed, ending 5.0 m from the goal, 1 of them on the floor"), "{line}");
    }
}
