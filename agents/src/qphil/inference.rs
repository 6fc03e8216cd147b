//! QPHIL's inference state machine (paper Algorithm 1 and the replanning appendix), apart from
//! the networks: it reads the landmark of each visited state and says which policy acts and
//! toward what, and when a (new) plan is needed.
//!
//! - At the start, the history is `[phi(s_0)]` and a plan is requested.
//! - While the plan is not empty, `pi_landmark` heads for its first landmark; when the agent's
//!   landmark equals it, the landmark moves from the plan to the history.
//! - With the plan consumed, `pi_goal` heads for the goal itself.
//! - [`Replan::OnUnplannedLandmark`] (appendix "replanning"): entering a landmark that is
//!   neither the current one nor the planned next one appends it to the history and requests a
//!   new plan from there.
//! - [`Replan::Resync`]: entering such a landmark that lies on the route (visited or still
//!   planned) makes its successor on the route the target, so `pi_landmark` is asked only for
//!   pairs it was trained on (its own landmark and the next one); off the route, plan again.

use std::collections::HashSet;

use serde::{Deserialize, Serialize};

use super::sequences::Token;

/// When to plan again after the first plan.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Replan {
    /// Open loop: one plan per episode (Algorithm 1).
    Never,
    /// Plan again whenever the agent enters a landmark the plan did not lead to.
    OnUnplannedLandmark,
    /// On entering a landmark the plan did not lead to: if it is on the route (the history
    /// and the remaining plan), resume the route from it, heading for its successor; if not,
    /// plan again from it. Open loop keeps heading for a landmark that is, after a drift, no
    /// longer next to the agent's: a (state, target) pair `pi_landmark` never trained on.
    Resync,
}

/// Which plan to follow when none of the sampled plans ends at the goal's landmark.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fallback {
    /// The shortest (the first rule, which on a long maze picks the plan that gives up
    /// soonest).
    #[default]
    Shortest,
    /// The one whose last landmark is nearest the goal's landmark (decoded positions).
    NearestGoal,
}

/// Inference settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InferenceConfig {
    /// What entering a landmark off the plan does.
    pub replan: Replan,
    /// Plans sampled per planning event; the shortest one that ends at the goal's landmark is
    /// followed ([`InferenceConfig::fallback`] when none does). 1 is Algorithm 1.
    pub plan_samples: usize,
    /// The plan to follow when no sample ends at the goal's landmark (runs written before
    /// this setting existed read `shortest`).
    pub fallback: Fallback,
    /// Before choosing, drop the samples that take a step `pi_landmark` was not trained on (a
    /// change of landmark no training trajectory makes, such as a jump across the maze): it
    /// stands still before a target that is not next to its landmark. When every sample takes
    /// such a step, all are kept. Algorithm 1 has no such rule (`false`); it acts only with
    /// `plan_samples` above 1.
    pub seen_steps_only: bool,
}

impl Default for InferenceConfig {
    fn default() -> InferenceConfig {
        InferenceConfig { replan: Replan::Never, plan_samples: 1, fallback: Fallback::Shortest, seen_steps_only: false }
    }
}

/// Which low-level policy acts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Control {
    /// `pi_landmark` toward this landmark.
    Landmark(Token),
    /// `pi_goal` toward the episode's goal.
    Goal,
}

/// Something that happened in an episode, for recordings.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PlanEvent {
    /// A plan (first or re-plan) from the history's last landmark, `from`.
    Planned { step: usize, plan: Vec<Token>, from: Token },
    /// The plan's next landmark was reached.
    Reached { step: usize, landmark: Token },
    /// A landmark off the plan was entered (replanning follows when enabled).
    LeftPlan { step: usize, landmark: Token },
    /// The plan is consumed: `pi_goal` takes over.
    SwitchedToGoal { step: usize },
}

/// One episode's plan state.
#[derive(Clone, Debug)]
pub struct PlanFollower {
    goal: Token,
    history: Vec<Token>,
    plan: std::collections::VecDeque<Token>,
    replan: Replan,
    needs_plan: bool,
    on_goal: bool,
    step: usize,
    events: Vec<PlanEvent>,
}

impl PlanFollower {
    /// A new episode starting in landmark `start` with its goal in landmark `goal`.
    pub fn new(start: Token, goal: Token, replan: Replan) -> PlanFollower {
        PlanFollower { goal, history: vec![start], plan: Default::default(), replan, needs_plan: true, on_goal: false, step: 0, events: Vec::new() }
    }

    pub fn goal(&self) -> Token {
        self.goal
    }

    /// The landmarks visited so far, as the planner reads them.
    pub fn history(&self) -> &[Token] {
        &self.history
    }

    /// Whether [`PlanFollower::set_plan`] must be called before [`PlanFollower::control`].
    pub fn needs_plan(&self) -> bool {
        self.needs_plan
    }

    pub fn events(&self) -> &[PlanEvent] {
        &self.events
    }

    /// Installs a plan (the landmarks after the history's last one).
    pub fn set_plan(&mut self, plan: Vec<Token>) {
        let from = *self.history.last().expect("the history starts with the start landmark");
        self.events.push(PlanEvent::Planned { step: self.step, plan: plan.clone(), from });
        self.plan = plan.into();
        self.needs_plan = false;
        self.pop_reached();
    }

    /// The landmark of the state the agent is in now (call once per step, before acting).
    pub fn observe(&mut self, landmark: Token) {
        if self.step > 0 && !self.on_goal {
            if self.plan.front() == Some(&landmark) {
                self.events.push(PlanEvent::Reached { step: self.step, landmark });
                self.history.push(landmark);
                self.plan.pop_front();
            } else if self.history.last() != Some(&landmark) {
                self.events.push(PlanEvent::LeftPlan { step: self.step, landmark });
                let replan = match self.replan {
                    Replan::Never => false,
                    Replan::OnUnplannedLandmark => true,
                    Replan::Resync => !self.resync(landmark),
                };
                if replan {
                    self.history.push(landmark);
                    self.plan.clear();
                    self.needs_plan = true;
                }
            }
        }
        self.step += 1;
        self.pop_reached();
    }

    /// Resumes the route (history, then plan) from its last visit of `landmark`, which becomes
    /// the history's end, the rest the plan; `false` when the route does not pass it.
    fn resync(&mut self, landmark: Token) -> bool {
        let route: Vec<Token> = self.history.iter().chain(self.plan.iter()).copied().collect();
        let Some(at) = route.iter().rposition(|&t| t == landmark) else {
            return false;
        };
        self.history = route[..=at].to_vec();
        self.plan = route[at + 1..].iter().copied().collect();
        true
    }

    /// Leading plan entries equal to the current landmark are already reached; an empty plan
    /// hands over to `pi_goal` (for good: the goal policy then finishes the episode).
    fn pop_reached(&mut self) {
        while !self.plan.is_empty() && self.plan.front() == self.history.last() {
            self.plan.pop_front();
        }
        if !self.needs_plan && self.plan.is_empty() && !self.on_goal {
            self.on_goal = true;
            self.events.push(PlanEvent::SwitchedToGoal { step: self.step.saturating_sub(1) });
        }
    }

    /// Who acts now.
    pub fn control(&self) -> Control {
        match self.plan.front() {
            Some(&landmark) if !self.on_goal => Control::Landmark(landmark),
            _ => Control::Goal,
        }
    }

    /// The remaining plan.
    pub fn plan(&self) -> impl Iterator<Item = Token> + '_ {
        self.plan.iter().copied()
    }
}

/// The plans (each from landmark `from`) whose every change of landmark is in `seen`, or all of
/// them when none is.
pub fn seen_step_plans(plans: Vec<Vec<Token>>, from: Token, seen: &HashSet<(Token, Token)>) -> Vec<Vec<Token>> {
    let walkable = |plan: &Vec<Token>| std::iter::once(&from).chain(plan).zip(plan).all(|(&a, &b)| a == b || seen.contains(&(a, b)));
    if plans.iter().any(walkable) { plans.into_iter().filter(walkable).collect() } else { plans }
}

/// Of several sampled plans, the shortest that ends at `goal`; when none does, the one
/// `fallback` picks (`landmark_xy`: each landmark's decoded position).
pub fn best_plan(plans: Vec<Vec<Token>>, goal: Token, fallback: Fallback, landmark_xy: &[[f32; 2]]) -> Vec<Token> {
    if let Some(reaching) = plans.iter().filter(|p| p.last() == Some(&goal)).min_by_key(|p| p.len()) {
        return reaching.clone();
    }
    match fallback {
        Fallback::Shortest => plans.into_iter().min_by_key(Vec::len).unwrap_or_default(),
        Fallback::NearestGoal => {
            let at = |t: Token| landmark_xy.get(t as usize).copied().unwrap_or([f32::INFINITY; 2]);
            let [gx, gy] = at(goal);
            // Ties (and empty plans, which end nowhere) go to the shorter plan.
            let miss = |p: &Vec<Token>| p.last().map_or(f32::INFINITY, |&t| (at(t)[0] - gx).hypot(at(t)[1] - gy));
            plans.into_iter().min_by(|a, b| miss(a).total_cmp(&miss(b)).then(a.len().cmp(&b.len()))).unwrap_or_default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds one landmark per step and records who acted.
    fn run(follower: &mut PlanFollower, stream: &[Token]) -> Vec<Control> {
        stream
            .iter()
            .map(|&t| {
                follower.observe(t);
                if follower.needs_plan() {
                    follower.set_plan(vec![9, 9]);
                }
                follower.control()
            })
            .collect()
    }

    #[test]
    fn open_loop_follows_the_plan_then_hands_over_to_the_goal_policy() {
        let mut f = PlanFollower::new(1, 4, Replan::Never);
        assert!(f.needs_plan());
        f.set_plan(vec![2, 3, 4]);
        let controls = run(&mut f, &[1, 1, 2, 2, 7, 3, 4, 4, 5]);
        use Control::*;
        assert_eq!(controls, vec![Landmark(2), Landmark(2), Landmark(3), Landmark(3), Landmark(3), Landmark(4), Goal, Goal, Goal]);
        assert_eq!(f.history(), &[1, 2, 3, 4]);
        // Straying into 7 is noted but, open loop, changes nothing.
        assert!(f.events().contains(&PlanEvent::LeftPlan { step: 4, landmark: 7 }));
        assert!(f.events().contains(&PlanEvent::SwitchedToGoal { step: 6 }));
    }

    #[test]
    fn replanning_starts_from_the_unplanned_landmark() {
        let mut f = PlanFollower::new(1, 4, Replan::OnUnplannedLandmark);
        f.set_plan(vec![2, 3, 4]);
        f.observe(1);
        f.observe(2);
        assert_eq!(f.control(), Control::Landmark(3));
        f.observe(6);
        assert!(f.needs_plan());
        assert_eq!(f.history(), &[1, 2, 6]);
        f.set_plan(vec![3, 4]);
        assert_eq!(f.control(), Control::Landmark(3));
        assert_eq!(f.events().iter().filter(|e| matches!(e, PlanEvent::Planned { .. })).count(), 2);
    }

    #[test]
    fn an_empty_plan_or_a_start_in_the_goal_landmark_uses_the_goal_policy() {
        let mut f = PlanFollower::new(4, 4, Replan::Never);
        f.set_plan(vec![]);
        f.observe(4);
        assert_eq!(f.control(), Control::Goal);
        // A plan whose first entries are the current landmark skips them.
        let mut f = PlanFollower::new(1, 3, Replan::Never);
        f.set_plan(vec![1, 2, 3]);
        assert_eq!(f.control(), Control::Landmark(2));
    }

    #[test]
    fn best_of_n_prefers_the_shortest_plan_that_reaches_the_goal() {
        let xy = [[0.0, 0.0]; 8];
        assert_eq!(best_plan(vec![vec![2, 3, 5, 4], vec![2, 4], vec![2]], 4, Fallback::Shortest, &xy), vec![2, 4]);
        assert_eq!(best_plan(vec![vec![2, 3, 5], vec![2, 6]], 4, Fallback::Shortest, &xy), vec![2, 6]);
        assert_eq!(best_plan(vec![], 4, Fallback::NearestGoal, &xy), Vec::<Token>::new());
    }

    #[test]
    fn plans_with_a_step_the_data_never_takes_are_dropped_unless_all_take_one() {
        // The data walks 1 -> 2 -> 3 -> 4 and back from 4 to 3.
        let seen: HashSet<(Token, Token)> = [(1, 2), (2, 3), (3, 4), (4, 3)].into_iter().collect();
        let jump = vec![4];
        let walk = vec![2, 3, 4];
        // A plan may start with the landmark it is planned from.
        let from_itself = vec![1, 2, 3];
        let kept = seen_step_plans(vec![jump.clone(), walk.clone(), from_itself.clone()], 1, &seen);
        assert_eq!(kept, vec![walk.clone(), from_itself]);
        // The first step counts: 2 -> 3 -> 4 is walkable from 1, not from 3 (3 -> 2 is unseen).
        assert_eq!(seen_step_plans(vec![walk.clone(), jump.clone()], 3, &seen), vec![jump.clone()]);
        // None walkable: all kept, for best_plan's rule.
        assert_eq!(seen_step_plans(vec![jump.clone(), vec![3, 1]], 2, &seen), vec![jump, vec![3, 1]]);
        // With the filter, best of n picks the walk; without, the shortest plan that reaches 4 is the jump.
        let xy = [[0.0, 0.0]; 5];
        assert_eq!(best_plan(vec![vec![4], walk.clone()], 4, Fallback::Shortest, &xy), vec![4]);
        assert_eq!(best_plan(seen_step_plans(vec![vec![4], walk.clone()], 1, &seen), 4, Fallback::Shortest, &xy), walk);
    }

    #[test]
    fn the_fallback_can_keep_the_plan_that_ends_nearest_the_goal() {
        // Landmarks on a line, 4 m apart; the goal is landmark 7 at x = 28.
        let xy: Vec<[f32; 2]> = (0..8).map(|t| [4.0 * t as f32, 0.0]).collect();
        let plans = vec![vec![1, 2, 3, 4, 5, 6], vec![1, 2], vec![1, 2, 3, 4]];
        assert_eq!(best_plan(plans.clone(), 7, Fallback::Shortest, &xy), vec![1, 2]);
        assert_eq!(best_plan(plans.clone(), 7, Fallback::NearestGoal, &xy), vec![1, 2, 3, 4, 5, 6]);
        // A plan that reaches the goal still wins, however long.
        let with_goal = [plans, vec![vec![1, 2, 3, 4, 5, 6, 5, 6, 7]]].concat();
        assert_eq!(best_plan(with_goal, 7, Fallback::NearestGoal, &xy).last(), Some(&7));
    }

    #[test]
    fn resync_heads_for_the_successor_of_the_landmark_drifted_into() {
        use Control::*;
        let mut f = PlanFollower::new(1, 5, Replan::Resync);
        f.set_plan(vec![2, 3, 4, 5]);
        f.observe(1);
        f.observe(2);
        assert_eq!(f.control(), Landmark(3));
        // Drifted back from 2 into 1: the target is 2 again, not 3 (a pair pi_landmark never saw).
        f.observe(1);
        assert_eq!((f.control(), f.history()), (Landmark(2), &[1][..]));
        assert!(!f.needs_plan());
        // Skipped ahead into 4: the target is 5.
        f.observe(4);
        assert_eq!((f.control(), f.history()), (Landmark(5), &[1, 2, 3, 4][..]));
        // Off the route altogether: plan again from there.
        f.observe(9);
        assert!(f.needs_plan());
        assert_eq!(f.history(), &[1, 2, 3, 4, 9]);
        // Open loop, the same drift keeps the old target.
        let mut open = PlanFollower::new(1, 5, Replan::Never);
        open.set_plan(vec![2, 3, 4, 5]);
        for t in [1, 2, 1] {
            open.observe(t);
        }
        assert_eq!(open.control(), Landmark(3));
    }
}
