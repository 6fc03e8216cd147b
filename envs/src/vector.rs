//! A vector env: N envs stepped in lock-step, in parallel on all cores (rayon).
//!
//! Autoreset is explicit, as in Gymnasium 1.x ([`AutoresetMode`]), because its semantics are the
//! part of vector envs that users most often get wrong.

use rayon::prelude::*;

use crate::env::{Env, Info, ResetOptions, Step};
use crate::error::EnvError;
use waymark_base::rng::derive_seed;

/// What happens to a sub-env whose episode ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AutoresetMode {
    /// The step after the one that ended the episode resets the sub-env: its action is ignored
    /// and the reset observation comes back with reward 0 and both flags false (Gymnasium's default).
    NextStep,
    /// The sub-env is reset within the step that ended the episode: the step returns the reset
    /// observation, the episode's last observation is in [`VectorStep::final_obs`].
    SameStep,
    /// No autoreset: stepping a finished sub-env is an error until [`VectorEnv::reset_one`].
    Disabled,
}

/// One lock-step of all sub-envs.
#[derive(Clone, Debug)]
pub struct VectorStep {
    pub obs: Vec<Vec<f64>>,
    pub rewards: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub infos: Vec<Info>,
    /// With [`AutoresetMode::SameStep`]: the last observation and info of episodes that ended
    /// this step (their `obs` and `infos` entries are the next episode's reset).
    pub finals: Vec<Option<FinalStep>>,
}

/// How an episode ended, when the same step already reset its sub-env.
#[derive(Clone, Debug)]
pub struct FinalStep {
    pub obs: Vec<f64>,
    pub info: Info,
}

/// Per sub-env, the reset [`VectorEnv::reset_some`] did (`None`: left alone).
type SomeResets = Vec<Option<(Vec<f64>, Info)>>;

/// Either a wrapped step or an error, per sub-env, before they are gathered.
type SlotResult = Result<(Step, Option<FinalStep>), EnvError>;

pub struct VectorEnv<E: Env> {
    envs: Vec<E>,
    mode: AutoresetMode,
    /// Sub-env `i` finished its episode in the previous step (NextStep mode).
    pending_reset: Vec<bool>,
}

/// An error of sub-env `index`.
#[derive(Debug, thiserror::Error)]
#[error("sub-env {index}: {source}")]
pub struct VectorError {
    pub index: usize,
    #[source]
    pub source: EnvError,
}

impl<E: Env> VectorEnv<E> {
    pub fn new(envs: Vec<E>, mode: AutoresetMode) -> VectorEnv<E> {
        let n = envs.len();
        VectorEnv { envs, mode, pending_reset: vec![false; n] }
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// Resets every sub-env; sub-env `i` gets seed `derive_seed(seed, i)` and `options[i]`
    /// (or the defaults when `options` is empty).
    pub fn reset(&mut self, seed: Option<u64>, options: &[ResetOptions]) -> Result<Vec<(Vec<f64>, Info)>, VectorError> {
        let default = ResetOptions::default();
        let resets: Vec<_> =
            (0..self.len()).map(|i| Some((seed.map(|s| derive_seed(s, i as u64)), options.get(i).unwrap_or(&default).clone()))).collect();
        Ok(self.reset_some(&resets)?.into_iter().map(|r| r.expect("every sub-env was reset")).collect())
    }

    /// Resets, in parallel, each sub-env given a seed and options (`Some`); the others stay as
    /// they are and get `None` (Gymnasium's `reset_mask`).
    pub fn reset_some(&mut self, resets: &[Option<(Option<u64>, ResetOptions)>]) -> Result<SomeResets, VectorError> {
        if resets.len() != self.envs.len() {
            return Err(VectorError {
                index: resets.len().min(self.envs.len()),
                source: EnvError::InvalidOption(format!("{} resets for {} sub-envs", resets.len(), self.envs.len())),
            });
        }
        self.envs
            .par_iter_mut()
            .zip(self.pending_reset.par_iter_mut())
            .zip(resets.par_iter())
            .enumerate()
            .map(|(index, ((env, pending), reset))| {
                let Some((seed, options)) = reset else { return Ok(None) };
                *pending = false;
                env.reset(*seed, options).map(Some).map_err(|source| VectorError { index, source })
            })
            .collect()
    }

    /// Resets sub-env `index` alone (the way to continue in [`AutoresetMode::Disabled`]).
    pub fn reset_one(&mut self, index: usize, seed: Option<u64>, options: &ResetOptions) -> Result<(Vec<f64>, Info), VectorError> {
        self.pending_reset[index] = false;
        self.envs[index].reset(seed, options).map_err(|source| VectorError { index, source })
    }

    /// Steps every sub-env with its action (`actions[i]` for sub-env `i`).
    pub fn step(&mut self, actions: &[Vec<f64>]) -> Result<VectorStep, VectorError> {
        if actions.len() != self.envs.len() {
            return Err(VectorError {
                index: actions.len().min(self.envs.len()),
                source: EnvError::InvalidOption(format!("{} actions for {} sub-envs", actions.len(), self.envs.len())),
            });
        }
        let mode = self.mode;
        let results: Vec<SlotResult> = self
            .envs
            .par_iter_mut()
            .zip(self.pending_reset.par_iter_mut())
            .zip(actions.par_iter())
            .map(|((env, pending), action)| step_one(env, pending, action, mode))
            .collect();
        let n = results.len();
        let mut out = VectorStep {
            obs: Vec::with_capacity(n),
            rewards: Vec::with_capacity(n),
            terminated: Vec::with_capacity(n),
            truncated: Vec::with_capacity(n),
            infos: Vec::with_capacity(n),
            finals: Vec::with_capacity(n),
        };
        for (index, r) in results.into_iter().enumerate() {
            let (s, last) = r.map_err(|source| VectorError { index, source })?;
            out.obs.push(s.obs);
            out.rewards.push(s.reward);
            out.terminated.push(s.terminated);
            out.truncated.push(s.truncated);
            out.infos.push(s.info);
            out.finals.push(last);
        }
        Ok(out)
    }
}

impl<E: Env> VectorEnv<E> {
    /// Steps only the sub-envs given an action (`Some`), each with its own; the others stay
    /// as they are and get `None`. This is how evaluation runs a fixed number of episodes:
    /// a sub-env whose episode ended waits, with autoreset [`AutoresetMode::Disabled`], until
    /// [`VectorEnv::reset_one`] gives it the next episode or it has none left.
    pub fn step_some(&mut self, actions: &[Option<Vec<f64>>]) -> Result<Vec<Option<Step>>, VectorError> {
        if actions.len() != self.envs.len() || self.mode != AutoresetMode::Disabled {
            return Err(VectorError {
                index: actions.len().min(self.envs.len()),
                source: EnvError::InvalidOption(format!(
                    "step_some takes one optional action per sub-env ({} for {}) and autoreset disabled ({:?})",
                    actions.len(),
                    self.envs.len(),
                    self.mode
                )),
            });
        }
        self.envs
            .par_iter_mut()
            .zip(actions.par_iter())
            .enumerate()
            .map(|(index, (env, action))| action.as_ref().map(|a| env.step(a)).transpose().map_err(|source| VectorError { index, source }))
            .collect()
    }
}

fn step_one<E: Env>(env: &mut E, pending: &mut bool, action: &[f64], mode: AutoresetMode) -> SlotResult {
    if *pending {
        *pending = false;
        let (obs, info) = env.reset(None, &ResetOptions::default())?;
        return Ok((Step { obs, reward: 0.0, terminated: false, truncated: false, info }, None));
    }
    let step = env.step(action)?;
    if !step.done() {
        return Ok((step, None));
    }
    match mode {
        AutoresetMode::NextStep => {
            *pending = true;
            Ok((step, None))
        }
        AutoresetMode::SameStep => {
            let (obs, info) = env.reset(None, &ResetOptions::default())?;
            let Step { obs: last_obs, reward, terminated, truncated, info: last_info } = step;
            Ok((Step { obs, reward, terminated, truncated, info }, Some(FinalStep { obs: last_obs, info: last_info })))
        }
        AutoresetMode::Disabled => Ok((step, None)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maze::builtin_maze;
    use crate::{MazeEnv, MazeEnvConfig, Robot, TaskSet};

    fn point_envs(n: usize, limit: usize) -> Vec<MazeEnv> {
        (0..n)
            .map(|_| {
                let mut c = MazeEnvConfig::new(builtin_maze("medium").unwrap(), Robot::Point, TaskSet::D4rl);
                c.max_episode_steps = limit;
                MazeEnv::new(c).unwrap()
            })
            .collect()
    }

    #[test]
    fn matches_single_envs_with_derived_seeds() {
        let mut venv = VectorEnv::new(point_envs(3, 50), AutoresetMode::Disabled);
        let resets = venv.reset(Some(9), &[]).unwrap();
        let actions: Vec<Vec<f64>> = (0..3).map(|i| vec![0.3 * i as f64, -0.5]).collect();
        let v = venv.step(&actions).unwrap();
        for i in 0..3 {
            let mut single = point_envs(1, 50).pop().unwrap();
            let (obs, _) = single.reset(Some(derive_seed(9, i as u64)), &ResetOptions::default()).unwrap();
            assert_eq!(obs, resets[i].0);
            assert_eq!(single.step(&actions[i]).unwrap().obs, v.obs[i]);
        }
    }

    #[test]
    fn autoreset_modes() {
        let zero = vec![vec![0.0, 0.0]; 2];
        // NextStep: the step after the truncation returns the reset observation, flags false.
        let mut venv = VectorEnv::new(point_envs(2, 3), AutoresetMode::NextStep);
        venv.reset(Some(1), &[]).unwrap();
        for t in 1..=3 {
            let s = venv.step(&zero).unwrap();
            assert_eq!(s.truncated, vec![t == 3; 2]);
        }
        let s = venv.step(&zero).unwrap();
        assert_eq!((s.truncated[0], s.rewards[0], s.infos[0].elapsed_steps), (false, 0.0, 0));
        // SameStep: the truncating step already carries the reset observation and the final one.
        let mut venv = VectorEnv::new(point_envs(2, 3), AutoresetMode::SameStep);
        venv.reset(Some(1), &[]).unwrap();
        venv.step(&zero).unwrap();
        venv.step(&zero).unwrap();
        let s = venv.step(&zero).unwrap();
        let last = s.finals[0].as_ref().expect("the truncated episode's last step");
        assert!(s.truncated[0] && last.info.elapsed_steps == 3);
        assert_eq!(s.infos[0].elapsed_steps, 0);
        // Disabled: stepping a finished sub-env is an error until it is reset.
        let mut venv = VectorEnv::new(point_envs(2, 1), AutoresetMode::Disabled);
        venv.reset(Some(1), &[]).unwrap();
        venv.step(&zero).unwrap();
        let err = venv.step(&zero).unwrap_err();
        assert!(matches!(err.source, EnvError::NeedsReset));
        venv.reset_one(0, None, &ResetOptions::default()).unwrap();
        venv.reset_one(1, None, &ResetOptions::default()).unwrap();
        assert!(venv.step(&zero).is_ok());
        // A wrong number of actions is an error, not a panic.
        assert!(venv.step(&zero[..1]).is_err());
    }

    #[test]
    fn step_some_steps_only_the_envs_given_an_action() {
        let mut venv = VectorEnv::new(point_envs(3, 50), AutoresetMode::Disabled);
        let resets = venv.reset(Some(4), &[]).unwrap();
        let steps = venv.step_some(&[Some(vec![0.5, 0.0]), None, Some(vec![0.0, -0.5])]).unwrap();
        assert!(steps[0].is_some() && steps[1].is_none() && steps[2].is_some());
        let mut single = point_envs(1, 50).pop().unwrap();
        single.reset(Some(derive_seed(4, 2)), &ResetOptions::default()).unwrap();
        assert_eq!(steps[2].as_ref().unwrap().obs, single.step(&[0.0, -0.5]).unwrap().obs);
        // The idle env did not move: its next step starts from the reset state.
        let idle = venv.step_some(&[None, Some(vec![0.0, 0.0]), None]).unwrap();
        assert_eq!(idle[1].as_ref().unwrap().info.elapsed_steps, 1);
        assert_ne!(resets[1].0, vec![0.0; resets[1].0.len()]);
        assert!(venv.step_some(&[None]).is_err());
        assert!(VectorEnv::new(point_envs(1, 5), AutoresetMode::NextStep).step_some(&[None]).is_err());
    }

    #[test]
    fn reset_some_resets_only_the_envs_given_a_seed() {
        let mut venv = VectorEnv::new(point_envs(2, 50), AutoresetMode::Disabled);
        venv.reset(Some(3), &[]).unwrap();
        venv.step(&[vec![0.5, 0.5], vec![0.5, 0.5]]).unwrap();
        let resets = venv.reset_some(&[None, Some((Some(7), ResetOptions::default()))]).unwrap();
        assert!(resets[0].is_none());
        let mut single = point_envs(1, 50).pop().unwrap();
        assert_eq!(resets[1].as_ref().unwrap().0, single.reset(Some(7), &ResetOptions::default()).unwrap().0);
        // Sub-env 0 goes on with its episode: the next step is its second.
        let s = venv.step(&[vec![0.0, 0.0], vec![0.0, 0.0]]).unwrap();
        assert_eq!((s.infos[0].elapsed_steps, s.infos[1].elapsed_steps), (2, 1));
        assert!(venv.reset_some(&[None]).is_err());
    }
}
