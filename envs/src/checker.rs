//! An environment checker in the spirit of Gymnasium's `check_env`: small named checks that
//! every registered env must pass (run over all ids in `cargo test`).

use crate::env::{Env, ResetOptions};
use crate::error::EnvError;
use crate::space::BoxSpace;
use waymark_base::rng::rng_from_seed;

/// A failed check: which one and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckFailure {
    pub check: &'static str,
    pub message: String,
}

impl std::fmt::Display for CheckFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.check, self.message)
    }
}

impl std::error::Error for CheckFailure {}

/// Steps compared by the determinism check.
const DETERMINISM_STEPS: usize = 50;

fn fail(check: &'static str, message: impl Into<String>) -> CheckFailure {
    CheckFailure { check, message: message.into() }
}

fn ensure(ok: bool, check: &'static str, message: impl FnOnce() -> String) -> Result<(), CheckFailure> {
    if ok { Ok(()) } else { Err(fail(check, message())) }
}

fn env_err(check: &'static str) -> impl Fn(EnvError) -> CheckFailure {
    move |e| fail(check, format!("unexpected error: {e}"))
}

fn check_obs(space: &BoxSpace, obs: &[f64], check: &'static str) -> Result<(), CheckFailure> {
    ensure(obs.len() == space.dim(), check, || format!("observation has {} numbers, space has {}", obs.len(), space.dim()))?;
    if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
        return Err(fail(check, format!("observation[{i}] is {}", obs[i])));
    }
    ensure(space.contains(obs), check, || format!("observation {obs:?} is outside the observation space"))
}

/// Runs every check on `env`; the first failure is returned. Takes a full episode of zero
/// actions, so the env's start must not already satisfy its goal.
pub fn check_env(env: &mut dyn Env, seed: u64) -> Result<(), CheckFailure> {
    check_spaces(env)?;
    check_reset(env, seed)?;
    check_reset_determinism(env, seed)?;
    check_step_determinism(env, seed)?;
    check_bad_actions(env, seed)?;
    check_truncation(env, seed)
}

fn check_spaces(env: &dyn Env) -> Result<(), CheckFailure> {
    let (obs, act) = (env.observation_space(), env.action_space());
    ensure(obs.dim() > 0 && act.dim() > 0, "spaces", || "empty observation or action space".into())?;
    ensure(act.low.iter().chain(&act.high).all(|v| v.is_finite()), "spaces", || "action bounds must be finite".into())?;
    ensure(env.max_episode_steps() > 0 && env.num_tasks() > 0, "spaces", || "no steps or no tasks".into())
}

fn check_reset(env: &mut dyn Env, seed: u64) -> Result<(), CheckFailure> {
    let (obs, info) = env.reset(Some(seed), &ResetOptions::default()).map_err(env_err("reset"))?;
    check_obs(env.observation_space(), &obs, "reset")?;
    check_obs(env.observation_space(), &info.goal_obs, "reset goal observation")?;
    ensure(info.goal_xy.iter().all(|v| v.is_finite()), "reset", || "goal xy is not finite".into())?;
    ensure(!info.success, "reset", || "the episode starts inside the goal".into())?;
    ensure(info.elapsed_steps == 0, "reset", || "elapsed steps is not 0 after reset".into())?;
    let n = env.num_tasks();
    let bad = env.reset(None, &ResetOptions { task: Some(n) });
    ensure(matches!(bad, Err(EnvError::InvalidOption(_))), "reset options", || {
        format!("reset with task {n} of {n} should be an InvalidOption error, got {bad:?}")
    })
}

fn check_reset_determinism(env: &mut dyn Env, seed: u64) -> Result<(), CheckFailure> {
    let check = "reset determinism";
    let a = env.reset(Some(seed), &ResetOptions::default()).map_err(env_err(check))?;
    let b = env.reset(Some(seed), &ResetOptions::default()).map_err(env_err(check))?;
    ensure(a == b, check, || "two resets with the same seed differ".into())?;
    let c = env.reset(Some(seed.wrapping_add(1)), &ResetOptions::default()).map_err(env_err(check))?;
    ensure(a.0 != c.0, check, || "resets with different seeds give the same observation".into())
}

fn check_step_determinism(env: &mut dyn Env, seed: u64) -> Result<(), CheckFailure> {
    let check = "step determinism";
    let mut rng = rng_from_seed(seed);
    let actions: Vec<Vec<f64>> = (0..DETERMINISM_STEPS).map(|_| env.action_space().sample(&mut rng)).collect();
    let run = |env: &mut dyn Env| -> Result<Vec<crate::Step>, CheckFailure> {
        env.reset(Some(seed), &ResetOptions::default()).map_err(env_err(check))?;
        let mut steps = Vec::new();
        for a in &actions {
            let s = env.step(a).map_err(env_err(check))?;
            check_obs(env.observation_space(), &s.obs, check)?;
            ensure(s.reward.is_finite(), check, || format!("reward {}", s.reward))?;
            let done = s.done();
            steps.push(s);
            if done {
                break;
            }
        }
        Ok(steps)
    };
    let first = run(env)?;
    let second = run(env)?;
    ensure(first == second, check, || "the same seed and actions gave different steps".into())
}

fn check_bad_actions(env: &mut dyn Env, seed: u64) -> Result<(), CheckFailure> {
    let check = "action validation";
    let dim = env.action_space().dim();
    env.reset(Some(seed), &ResetOptions::default()).map_err(env_err(check))?;
    let short = env.step(&vec![0.0; dim - 1]);
    ensure(matches!(short, Err(EnvError::ActionLength { .. })), check, || format!("short action gave {short:?}"))?;
    let mut nan = vec![0.0; dim];
    nan[dim - 1] = f64::NAN;
    let r = env.step(&nan);
    ensure(matches!(r, Err(EnvError::NonFiniteAction { .. })), check, || format!("NaN action gave {r:?}"))?;
    // Out-of-range actions are clipped: 10x the bound acts exactly like the bound.
    let high = env.action_space().high.clone();
    let big: Vec<f64> = high.iter().map(|h| 10.0 * h).collect();
    env.reset(Some(seed), &ResetOptions::default()).map_err(env_err(check))?;
    let clipped = env.step(&big).map_err(env_err(check))?;
    env.reset(Some(seed), &ResetOptions::default()).map_err(env_err(check))?;
    let bound = env.step(&high).map_err(env_err(check))?;
    ensure(clipped == bound, check, || "an action outside the space was not clipped to it".into())
}

fn check_truncation(env: &mut dyn Env, seed: u64) -> Result<(), CheckFailure> {
    let check = "truncation";
    let limit = env.max_episode_steps();
    let zero = vec![0.0; env.action_space().dim()];
    env.reset(Some(seed), &ResetOptions::default()).map_err(env_err(check))?;
    for t in 1..=limit {
        let s = env.step(&zero).map_err(env_err(check))?;
        ensure(s.info.elapsed_steps == t, check, || format!("elapsed steps {} at step {t}", s.info.elapsed_steps))?;
        if s.terminated {
            return Err(fail(check, format!("a zero-action episode reached the goal at step {t}")));
        }
        ensure(s.truncated == (t == limit), check, || format!("truncated = {} at step {t} of a {limit}-step limit", s.truncated))?;
    }
    let after = env.step(&zero);
    ensure(matches!(after, Err(EnvError::NeedsReset)), check, || format!("step after truncation gave {after:?}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maze::builtin_maze;
    use crate::{MazeEnv, MazeEnvConfig, Robot, TaskSet};

    #[test]
    fn medium_ant_and_point_pass() {
        for robot in [Robot::Ant, Robot::Point] {
            let config = MazeEnvConfig::new(builtin_maze("medium").unwrap(), robot, TaskSet::D4rl);
            let mut env = MazeEnv::new(config).unwrap();
            check_env(&mut env, 7).unwrap();
        }
    }

    #[test]
    fn a_wrong_time_limit_is_caught() {
        // An env that truncates one step late must fail the truncation check.
        struct Late(MazeEnv);
        impl Env for Late {
            fn observation_space(&self) -> &BoxSpace {
                self.0.observation_space()
            }
            fn action_space(&self) -> &BoxSpace {
                self.0.action_space()
            }
            fn max_episode_steps(&self) -> usize {
                self.0.max_episode_steps() - 1
            }
            fn num_tasks(&self) -> usize {
                self.0.num_tasks()
            }
            fn reset(&mut self, seed: Option<u64>, o: &ResetOptions) -> Result<(Vec<f64>, crate::Info), EnvError> {
                self.0.reset(seed, o)
            }
            fn step(&mut self, a: &[f64]) -> Result<crate::Step, EnvError> {
                self.0.step(a)
            }
        }
        let mut config = MazeEnvConfig::new(builtin_maze("medium").unwrap(), Robot::Point, TaskSet::D4rl);
        config.max_episode_steps = 20;
        let mut env = Late(MazeEnv::new(config).unwrap());
        let err = check_env(&mut env, 0).unwrap_err();
        assert_eq!(err.check, "truncation", "{err}");
    }
}
