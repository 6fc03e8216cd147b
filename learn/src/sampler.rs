//! The goal-conditioned sampler every agent trains from: OGBench's `GCDataset` and `HGCDataset`
//! (reference §2.4 and §2.7), on waymark's [`Dataset`].
//!
//! For each batch element a transition row `i` is drawn uniformly; then
//! - value goals: the current state w.p. `value_p_curgoal`, a future state of the same
//!   trajectory w.p. `value_p_trajgoal` (geometric offset with parameter `1 - discount`, capped at
//!   the trajectory's last row, when `value_geom_sample`; else uniform over the future), a random
//!   dataset state otherwise;
//! - actor goals: the same scheme with the `actor_*` probabilities;
//! - reward and mask: `success = (goal row == i)`, `mask = 1 - success`,
//!   `reward = success - 1` with `gc_negative` (else `success`);
//! - with `subgoal_steps = Some(k)` (HIQL), the low-level goal `obs[min(i + k, end)]` and the
//!   high-level goal (uniform future, or w.p. `actor_p_randomgoal` a random state) with its
//!   target `obs[min(i + k, goal)]` (or `obs[min(i + k, end)]` for a random goal).
//!
//! Waymark's rows keep every trajectory's last state (OGBench's compact layout). Both references
//! never make that state a goal: OGBench's compact loader marks it invalid (`valids`) and ends
//! the trajectory one row earlier, and D4RL's layout, which the HIQL repository reads, stores it
//! only as a `next_observation`. `goals_before_last_row` does the same. Batches are gathered by
//! index into buffers that are reused from call to call.

use rand::RngExt;
use serde::{Deserialize, Serialize};
use waymark_base::rng::WaymarkRng;
use waymark_datasets::Dataset;

/// The sampler's settings; defaults are OGBench's for GCIQL and HIQL (γ = 0.99, value goals
/// 0.2 / 0.5 / 0.3 with geometric future offsets, actor goals uniform over the future).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GoalSamplerConfig {
    /// Discount γ; geometric future offsets have mean 1 / (1 - γ).
    pub discount: f64,
    /// Probability that a value goal is the current state.
    pub value_p_curgoal: f64,
    /// Probability that a value goal is a future state of the same trajectory.
    pub value_p_trajgoal: f64,
    /// Probability that a value goal is a random dataset state.
    pub value_p_randomgoal: f64,
    /// Future value goals at geometric offsets (else uniform over the rest of the trajectory).
    pub value_geom_sample: bool,
    /// Probability that an actor goal is the current state.
    pub actor_p_curgoal: f64,
    /// Probability that an actor goal is a future state of the same trajectory.
    pub actor_p_trajgoal: f64,
    /// Probability that an actor goal is a random dataset state (also HIQL's
    /// `high_p_randomgoal` for the high-level goal).
    pub actor_p_randomgoal: f64,
    /// Future actor goals at geometric offsets (else uniform over the rest of the trajectory).
    pub actor_geom_sample: bool,
    /// Rewards are `success - 1` (0 at the goal, -1 elsewhere) rather than `success`.
    pub gc_negative: bool,
    /// Steps to the hierarchical subgoal (HIQL's `subgoal_steps`, 25); `None` for flat agents.
    pub subgoal_steps: Option<usize>,
    /// No goal is a trajectory's last row: future goals stop one row before it (the last
    /// transition's goal is then its own state) and random goals are transition rows, as both
    /// references sample. A config written before this field existed drew goals from every row.
    #[serde(default)]
    pub goals_before_last_row: bool,
}

impl Default for GoalSamplerConfig {
    fn default() -> GoalSamplerConfig {
        GoalSamplerConfig {
            discount: 0.99,
            value_p_curgoal: 0.2,
            value_p_trajgoal: 0.5,
            value_p_randomgoal: 0.3,
            value_geom_sample: true,
            actor_p_curgoal: 0.0,
            actor_p_trajgoal: 1.0,
            actor_p_randomgoal: 0.0,
            actor_geom_sample: false,
            gc_negative: true,
            subgoal_steps: None,
            goals_before_last_row: true,
        }
    }
}

impl GoalSamplerConfig {
    /// Checks that the probabilities are probabilities and each triple sums to 1.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.discount > 0.0 && self.discount < 1.0) {
            return Err(format!("discount must lie in (0, 1), not {}", self.discount));
        }
        let triples = [
            ("value", [self.value_p_curgoal, self.value_p_trajgoal, self.value_p_randomgoal]),
            ("actor", [self.actor_p_curgoal, self.actor_p_trajgoal, self.actor_p_randomgoal]),
        ];
        for (name, p) in triples {
            if p.iter().any(|p| !(0.0..=1.0).contains(p)) || (p.iter().sum::<f64>() - 1.0).abs() > 1e-6 {
                return Err(format!("{name} goal probabilities {p:?} must lie in [0, 1] and sum to 1"));
            }
        }
        if self.subgoal_steps == Some(0) {
            return Err("subgoal_steps must be at least 1".into());
        }
        Ok(())
    }
}

/// One batch, row-major, `size` rows per field. Index fields say which dataset rows were used.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GoalBatch {
    pub size: usize,
    pub rows: Vec<u32>,
    pub observations: Vec<f32>,
    pub next_observations: Vec<f32>,
    pub actions: Vec<f32>,
    pub value_goal_rows: Vec<u32>,
    pub value_goals: Vec<f32>,
    pub actor_goal_rows: Vec<u32>,
    pub actor_goals: Vec<f32>,
    pub rewards: Vec<f32>,
    pub masks: Vec<f32>,
    /// Hierarchical fields (empty unless `subgoal_steps` is set).
    pub low_goal_rows: Vec<u32>,
    pub low_actor_goals: Vec<f32>,
    pub high_goal_rows: Vec<u32>,
    pub high_actor_goals: Vec<f32>,
    pub high_target_rows: Vec<u32>,
    pub high_actor_targets: Vec<f32>,
}

/// How one kind of goal is drawn.
#[derive(Clone, Copy)]
struct GoalRule {
    p_cur: f64,
    p_traj: f64,
    geometric: bool,
}

/// Draws goal-conditioned batches from one dataset.
pub struct GoalSampler<'a> {
    dataset: &'a Dataset,
    config: GoalSamplerConfig,
    /// ln(γ), for inverse-CDF geometric draws.
    ln_discount: f64,
}

impl<'a> GoalSampler<'a> {
    pub fn new(dataset: &'a Dataset, config: GoalSamplerConfig) -> Result<GoalSampler<'a>, String> {
        config.validate()?;
        if dataset.num_transitions() == 0 {
            return Err("the dataset has no transitions (every trajectory is a single row)".into());
        }
        let ln_discount = config.discount.ln();
        Ok(GoalSampler { dataset, config, ln_discount })
    }

    pub fn config(&self) -> &GoalSamplerConfig {
        &self.config
    }

    /// A geometric offset on {1, 2, ...} with success probability 1 - γ (numpy's `geometric`).
    fn geometric_offset(&self, rng: &mut WaymarkRng) -> usize {
        let u: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
        1 + (u.ln() / self.ln_discount).floor() as usize
    }

    /// The last row of `i`'s trajectory that may be a goal.
    fn last_goal_row(&self, i: usize) -> usize {
        let end = self.dataset.final_row(i);
        if self.config.goals_before_last_row { (end - 1).max(i) } else { end }
    }

    /// A state of `i`'s trajectory after `i` (the last goal row if `i` is the last transition).
    fn future_row(&self, i: usize, geometric: bool, rng: &mut WaymarkRng) -> usize {
        let end = self.last_goal_row(i);
        if geometric {
            return (i + self.geometric_offset(rng)).min(end);
        }
        let d: f64 = rng.random();
        let near = (i + 1).min(end) as f64;
        (near * d + end as f64 * (1.0 - d)).round() as usize
    }

    fn random_row(&self, rng: &mut WaymarkRng) -> usize {
        match self.config.goals_before_last_row {
            true => self.dataset.transition_rows()[rng.random_range(0..self.dataset.num_transitions())] as usize,
            false => rng.random_range(0..self.dataset.rows()),
        }
    }

    fn goal_row(&self, i: usize, rule: GoalRule, rng: &mut WaymarkRng) -> usize {
        // OGBench draws both candidates and both coins every time; so do we, so the stream of
        // random numbers does not depend on which branch was taken.
        let random = self.random_row(rng);
        let future = self.future_row(i, rule.geometric, rng);
        let traj_coin: f64 = rng.random();
        let cur_coin: f64 = rng.random();
        let goal = if traj_coin < rule.p_traj / (1.0 - rule.p_cur + 1e-6) { future } else { random };
        if cur_coin < rule.p_cur { i } else { goal }
    }

    /// Fills `batch` with `size` samples, reusing its buffers.
    pub fn sample(&self, size: usize, rng: &mut WaymarkRng, batch: &mut GoalBatch) {
        let d = self.dataset;
        let c = &self.config;
        let value_rule = GoalRule { p_cur: c.value_p_curgoal, p_traj: c.value_p_trajgoal, geometric: c.value_geom_sample };
        let actor_rule = GoalRule { p_cur: c.actor_p_curgoal, p_traj: c.actor_p_trajgoal, geometric: c.actor_geom_sample };
        batch.size = size;
        for v in [&mut batch.rows, &mut batch.value_goal_rows, &mut batch.actor_goal_rows] {
            v.clear();
        }
        for v in [&mut batch.low_goal_rows, &mut batch.high_goal_rows, &mut batch.high_target_rows] {
            v.clear();
        }
        let transitions = d.transition_rows();
        for _ in 0..size {
            let i = transitions[rng.random_range(0..transitions.len())] as usize;
            batch.rows.push(i as u32);
            batch.value_goal_rows.push(self.goal_row(i, value_rule, rng) as u32);
            batch.actor_goal_rows.push(self.goal_row(i, actor_rule, rng) as u32);
            if let Some(k) = c.subgoal_steps {
                let end = self.last_goal_row(i);
                batch.low_goal_rows.push((i + k).min(end) as u32);
                let traj_goal = self.future_row(i, c.actor_geom_sample, rng);
                let random_goal = self.random_row(rng);
                let (goal, target) =
                    if rng.random::<f64>() < c.actor_p_randomgoal { (random_goal, (i + k).min(end)) } else { (traj_goal, (i + k).min(traj_goal)) };
                batch.high_goal_rows.push(goal as u32);
                batch.high_target_rows.push(target as u32);
            }
        }
        let obs = d.observations();
        gather(obs.data(), obs.cols(), &batch.rows, 0, &mut batch.observations);
        gather(obs.data(), obs.cols(), &batch.rows, 1, &mut batch.next_observations);
        gather(d.actions().data(), d.action_dim(), &batch.rows, 0, &mut batch.actions);
        gather(obs.data(), obs.cols(), &batch.value_goal_rows, 0, &mut batch.value_goals);
        gather(obs.data(), obs.cols(), &batch.actor_goal_rows, 0, &mut batch.actor_goals);
        gather(obs.data(), obs.cols(), &batch.low_goal_rows, 0, &mut batch.low_actor_goals);
        gather(obs.data(), obs.cols(), &batch.high_goal_rows, 0, &mut batch.high_actor_goals);
        gather(obs.data(), obs.cols(), &batch.high_target_rows, 0, &mut batch.high_actor_targets);
        batch.rewards.clear();
        batch.masks.clear();
        for (&i, &g) in batch.rows.iter().zip(&batch.value_goal_rows) {
            let success = f32::from(u8::from(i == g));
            batch.masks.push(1.0 - success);
            batch.rewards.push(if c.gc_negative { success - 1.0 } else { success });
        }
    }
}

/// Copies rows `rows[k] + offset` of a `cols`-wide matrix into `out` (cleared first, capacity
/// kept); offset 1 gathers the next observations.
fn gather(data: &[f32], cols: usize, rows: &[u32], offset: usize, out: &mut Vec<f32>) {
    out.clear();
    for &r in rows {
        let r = r as usize + offset;
        out.extend_from_slice(&data[r * cols..(r + 1) * cols]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_base::rng::rng_from_seed;
    use waymark_datasets::dataset::ends_from_lengths;
    use waymark_datasets::{DatasetParts, Matrix};

    /// Trajectories of the given lengths; observation row `i` is `[i]`.
    fn trajectories(lengths: &[usize]) -> Dataset {
        let rows: usize = lengths.iter().sum();
        let parts = DatasetParts {
            observations: Matrix::new(rows, 1, (0..rows).map(|i| i as f32).collect()).unwrap(),
            actions: Matrix::new(rows, 1, vec![0.0; rows]).unwrap(),
            trajectory_end: ends_from_lengths(lengths),
            ..DatasetParts::default()
        };
        Dataset::new(parts, None).unwrap()
    }

    fn draw(dataset: &Dataset, config: GoalSamplerConfig, n: usize) -> GoalBatch {
        let sampler = GoalSampler::new(dataset, config).unwrap();
        let mut batch = GoalBatch::default();
        sampler.sample(n, &mut rng_from_seed(11), &mut batch);
        batch
    }

    #[test]
    fn value_goal_mixture_matches_its_probabilities() {
        let d = trajectories(&[1000; 50]);
        let n = 100_000;
        let b = draw(&d, GoalSamplerConfig::default(), n);
        let current = b.rows.iter().zip(&b.value_goal_rows).filter(|(i, g)| i == g).count() as f64 / n as f64;
        assert!((current - 0.2).abs() < 0.01, "current-state goals: {current}");
        // Same-trajectory future goals (current excluded) are 0.5; random goals land in the same
        // trajectory only 1/50 of the time.
        let same_traj =
            b.rows.iter().zip(&b.value_goal_rows).filter(|&(&i, &g)| i != g && d.final_row(i as usize) == d.final_row(g as usize) && g > i).count()
                as f64
                / n as f64;
        let expected = 0.5 + 0.3 * 0.5 / 50.0;
        assert!((same_traj - expected).abs() < 0.01, "future goals: {same_traj}, expected {expected}");
        // Rewards and masks follow success.
        for k in 0..n {
            let success = b.rows[k] == b.value_goal_rows[k];
            assert_eq!(b.masks[k], if success { 0.0 } else { 1.0 });
            assert_eq!(b.rewards[k], if success { 0.0 } else { -1.0 });
        }
        assert_eq!(b.value_goals[7], b.value_goal_rows[7] as f32);
        assert_eq!(b.next_observations[3], b.observations[3] + 1.0);
    }

    #[test]
    fn geometric_offsets_have_mean_one_over_one_minus_gamma() {
        // One trajectory far longer than any offset: nothing is capped.
        let d = trajectories(&[2_000_000]);
        let config = GoalSamplerConfig { value_p_curgoal: 0.0, value_p_trajgoal: 1.0, value_p_randomgoal: 0.0, ..Default::default() };
        let sampler = GoalSampler::new(&d, config).unwrap();
        let mut rng = rng_from_seed(5);
        let n = 200_000;
        let offsets: Vec<usize> = (0..n).map(|_| sampler.geometric_offset(&mut rng)).collect();
        let mean = offsets.iter().sum::<usize>() as f64 / n as f64;
        // Mean 100, std ~99.5, so the mean of 200k draws is within 0.7 with overwhelming odds.
        assert!((mean - 100.0).abs() < 0.7, "mean offset {mean}");
        assert_eq!(*offsets.iter().min().unwrap(), 1);
        let p1 = offsets.iter().filter(|&&o| o == 1).count() as f64 / n as f64;
        assert!((p1 - 0.01).abs() < 0.001, "P(offset = 1) = {p1}");
    }

    #[test]
    fn goals_never_cross_a_trajectory_end() {
        let d = trajectories(&[5, 40, 3, 120, 2]);
        let config = GoalSamplerConfig {
            value_p_curgoal: 0.0,
            value_p_trajgoal: 1.0,
            value_p_randomgoal: 0.0,
            subgoal_steps: Some(25),
            goals_before_last_row: false,
            ..Default::default()
        };
        let b = draw(&d, config, 20_000);
        for k in 0..b.size {
            let i = b.rows[k] as usize;
            let end = d.final_row(i);
            assert!(!d.is_trajectory_end(i), "row {i} starts no transition");
            for g in [b.value_goal_rows[k], b.actor_goal_rows[k], b.low_goal_rows[k], b.high_goal_rows[k]] {
                let g = g as usize;
                assert!(g > i && g <= end, "goal {g} of row {i} leaves {i}..={end}");
            }
            let (goal, target) = (b.high_goal_rows[k] as usize, b.high_target_rows[k] as usize);
            assert_eq!(target, (i + 25).min(goal));
            assert_eq!(b.low_goal_rows[k] as usize, (i + 25).min(end));
        }
        // The uniform-future actor goals reach the last row too.
        assert!(b.actor_goal_rows.iter().any(|&g| d.is_trajectory_end(g as usize)));
    }

    #[test]
    fn as_the_references_no_goal_is_a_last_row() {
        let d = trajectories(&[5, 40, 3, 120, 2]);
        let config = GoalSamplerConfig { actor_p_trajgoal: 0.5, actor_p_randomgoal: 0.5, subgoal_steps: Some(25), ..Default::default() };
        assert!(config.goals_before_last_row);
        let b = draw(&d, config, 20_000);
        let goals = [&b.value_goal_rows, &b.actor_goal_rows, &b.low_goal_rows, &b.high_goal_rows, &b.high_target_rows];
        for rows in goals {
            assert!(rows.iter().all(|&g| !d.is_trajectory_end(g as usize)), "a goal is a trajectory's last row");
        }
        for k in 0..b.size {
            let i = b.rows[k] as usize;
            // The last transition of a trajectory: its future goals are its own state.
            if d.final_row(i) == i + 1 {
                assert_eq!(b.low_goal_rows[k] as usize, i);
            }
        }
        // A config from before the setting existed keeps drawing from every row.
        let old: GoalSamplerConfig = serde_json::from_str("{}").unwrap();
        assert!(!old.goals_before_last_row);
    }

    #[test]
    fn high_level_random_goals_and_bad_configs() {
        let d = trajectories(&[100; 20]);
        let config =
            GoalSamplerConfig { actor_p_curgoal: 0.0, actor_p_trajgoal: 0.7, actor_p_randomgoal: 0.3, subgoal_steps: Some(10), ..Default::default() };
        let b = draw(&d, config, 50_000);
        let random = (0..b.size)
            .filter(|&k| {
                let i = b.rows[k] as usize;
                // Goals stop one row before a trajectory's last (`goals_before_last_row`).
                b.high_target_rows[k] as usize == (i + 10).min(d.final_row(i) - 1) && d.final_row(b.high_goal_rows[k] as usize) != d.final_row(i)
            })
            .count() as f64
            / b.size as f64;
        // Random goals fall outside the own trajectory 19/20 of the time.
        assert!((random - 0.3 * 0.95).abs() < 0.01, "{random}");
        let bad = GoalSamplerConfig { value_p_curgoal: 0.5, ..Default::default() };
        assert!(GoalSampler::new(&d, bad).err().unwrap().contains("sum to 1"));
        let single = trajectories(&[1, 1]);
        assert!(GoalSampler::new(&single, GoalSamplerConfig::default()).is_err());
    }

    #[test]
    fn buffers_are_reused() {
        let d = trajectories(&[50; 4]);
        let sampler = GoalSampler::new(&d, GoalSamplerConfig::default()).unwrap();
        let mut batch = GoalBatch::default();
        let mut rng = rng_from_seed(1);
        sampler.sample(256, &mut rng, &mut batch);
        let ptr = batch.observations.as_ptr();
        sampler.sample(256, &mut rng, &mut batch);
        assert_eq!(batch.observations.as_ptr(), ptr);
        assert_eq!(batch.observations.len(), 256);
    }
}
