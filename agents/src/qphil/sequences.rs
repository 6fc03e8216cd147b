//! Landmark token sequences for QPHIL's planner (paper §3.3, appendix "Data cleaning",
//! Algorithm 2, and "Trajectory stitching").
//!
//! A trajectory's per-state tokens become a plan-like sequence in three steps:
//! 1. [`compress`]: consecutive repeats go ("1 1 1 2 2 3 3 3 4 4" -> "1 2 3 4");
//! 2. [`clean`] (Algorithm 2): a token already among the last [`WOBBLE_WINDOW`] kept tokens is
//!    dropped (wobble between two landmarks), cycles are cut out, and duplicate sequences are
//!    dropped with a hash set;
//! 3. [`stitch`] (optional): new sequences made by crossing two sequences at a shared landmark,
//!    kept only when both share a later landmark, then cleaned like the rest.
//!
//! Choices the paper leaves open, made here:
//! - Algorithm 2 cuts "a cycle" and breaks; here every cycle is cut (`a b c b d c e` ->
//!   `a b d c e` -> ... until no token repeats), so a cleaned sequence visits each landmark once,
//!   which is what a plan must do.
//! - Stitching is sampled, not enumerated (a thousand sequences of 30 tokens over 24 landmarks
//!   share ~10^8 crossings): crossings are drawn from a seeded RNG until `max_new` new
//!   sequences were added or `max_new x ATTEMPTS_PER_NEW` draws were made. Each crossing of `a`
//!   at position `i` with `b` at `j` (same token) yields `a[..=i] + b[j+1..=q]`, `q` the last
//!   position of `b` whose token also appears in `a` after `i`: the longest stitched sequence
//!   the paper's rule admits for that crossing (its shorter ones are its prefixes, which the
//!   planner's teacher forcing sees anyway).

use std::collections::{HashMap, HashSet};

use rand::RngExt;
use serde::{Deserialize, Serialize};
use waymark_base::rng::WaymarkRng;

/// A landmark index (a codebook entry).
pub type Token = u32;

/// How many recently kept tokens a new token must differ from (Algorithm 2: "the last 4 steps").
pub const WOBBLE_WINDOW: usize = 4;

/// Stitching gives up after this many crossing draws per wanted new sequence.
pub const ATTEMPTS_PER_NEW: usize = 20;

/// Removes consecutive repeats.
pub fn compress(tokens: &[Token]) -> Vec<Token> {
    let mut out: Vec<Token> = Vec::with_capacity(tokens.len());
    for &t in tokens {
        if out.last() != Some(&t) {
            out.push(t);
        }
    }
    out
}

/// Drops a token that is among the last [`WOBBLE_WINDOW`] kept ones ("1 2 1 2 3" -> "1 2 3").
pub fn remove_wobble(tokens: &[Token]) -> Vec<Token> {
    let mut out: Vec<Token> = Vec::with_capacity(tokens.len());
    for &t in tokens {
        if !out.iter().rev().take(WOBBLE_WINDOW).any(|&k| k == t) {
            out.push(t);
        }
    }
    out
}

/// Cuts out every cycle: when a token comes back, everything after its first visit up to the
/// return goes. The result visits each token once.
pub fn remove_cycles(tokens: &[Token]) -> Vec<Token> {
    let mut out: Vec<Token> = Vec::with_capacity(tokens.len());
    let mut position: HashMap<Token, usize> = HashMap::new();
    for &t in tokens {
        if let Some(&first) = position.get(&t) {
            for dropped in out.drain(first + 1..) {
                position.remove(&dropped);
            }
        } else {
            position.insert(t, out.len());
            out.push(t);
        }
    }
    out
}

/// Algorithm 2 on one compressed sequence: wobble, then cycles.
pub fn clean_one(tokens: &[Token]) -> Vec<Token> {
    remove_cycles(&remove_wobble(&compress(tokens)))
}

/// What [`clean`] and [`stitch`] did, for the logs.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SequenceStats {
    /// Trajectories tokenised.
    pub trajectories: usize,
    /// Distinct cleaned sequences kept from them.
    pub unique: usize,
    /// Cleaned sequences dropped as duplicates.
    pub duplicates: usize,
    /// Cleaned sequences dropped for having fewer than two tokens (nothing to plan).
    pub too_short: usize,
    /// Mean length of the kept sequences.
    pub mean_length: f64,
    /// Stitching: crossings drawn, crossings with a shared later landmark, new sequences kept.
    pub stitch_draws: usize,
    pub stitch_crossings: usize,
    pub stitched: usize,
}

/// Cleans every trajectory's tokens and keeps the distinct sequences of at least two tokens, in
/// first-seen order.
pub fn clean<'a>(trajectories: impl IntoIterator<Item = &'a [Token]>) -> (Vec<Vec<Token>>, SequenceStats) {
    let mut stats = SequenceStats::default();
    let mut seen: HashSet<Vec<Token>> = HashSet::new();
    let mut kept = Vec::new();
    for tokens in trajectories {
        stats.trajectories += 1;
        let sequence = clean_one(tokens);
        if sequence.len() < 2 {
            stats.too_short += 1;
        } else if seen.insert(sequence.clone()) {
            kept.push(sequence);
        } else {
            stats.duplicates += 1;
        }
    }
    stats.unique = kept.len();
    stats.mean_length = mean_length(&kept);
    (kept, stats)
}

fn mean_length(sequences: &[Vec<Token>]) -> f64 {
    if sequences.is_empty() {
        return 0.0;
    }
    sequences.iter().map(Vec::len).sum::<usize>() as f64 / sequences.len() as f64
}

/// The stitched sequence of crossing `a` at `i` with `b` at `j` (`a[i] == b[j]`), cleaned, or
/// `None` when `b` never reaches a landmark that `a` visits after `i`.
pub fn crossing(a: &[Token], i: usize, b: &[Token], j: usize) -> Option<Vec<Token>> {
    debug_assert_eq!(a[i], b[j]);
    let later_in_a: HashSet<Token> = a[i + 1..].iter().copied().collect();
    let q = (j + 1..b.len()).rev().find(|&q| later_in_a.contains(&b[q]))?;
    let joined: Vec<Token> = a[..=i].iter().chain(&b[j + 1..=q]).copied().collect();
    Some(clean_one(&joined))
}

/// Adds up to `max_new` stitched sequences (paper appendix "Trajectory stitching") to
/// `sequences`, drawing crossings from `rng`; returns how many draws, crossings and new
/// sequences there were.
pub fn stitch(sequences: &mut Vec<Vec<Token>>, max_new: usize, rng: &mut WaymarkRng, stats: &mut SequenceStats) {
    let originals = sequences.len();
    // Where each token occurs: (sequence, position).
    let mut occurrences: HashMap<Token, Vec<(usize, usize)>> = HashMap::new();
    for (s, sequence) in sequences.iter().enumerate() {
        for (p, &t) in sequence.iter().enumerate() {
            occurrences.entry(t).or_default().push((s, p));
        }
    }
    let mut seen: HashSet<Vec<Token>> = sequences.iter().cloned().collect();
    let mut added = 0;
    let draws = max_new.saturating_mul(ATTEMPTS_PER_NEW);
    for _ in 0..draws {
        if added == max_new || originals < 2 {
            break;
        }
        stats.stitch_draws += 1;
        let a = rng.random_range(0..originals);
        if sequences[a].len() < 2 {
            continue;
        }
        let i = rng.random_range(0..sequences[a].len() - 1);
        let partners = &occurrences[&sequences[a][i]];
        let (b, j) = partners[rng.random_range(0..partners.len())];
        if b == a {
            continue;
        }
        let Some(new) = crossing(&sequences[a], i, &sequences[b], j) else {
            continue;
        };
        stats.stitch_crossings += 1;
        if new.len() >= 2 && seen.insert(new.clone()) {
            sequences.push(new);
            added += 1;
        }
    }
    stats.stitched += added;
    stats.mean_length = mean_length(sequences);
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_base::rng::rng_from_seed;

    #[test]
    fn compress_is_the_papers_example() {
        assert_eq!(compress(&[1, 1, 1, 2, 2, 3, 3, 3, 4, 4]), vec![1, 2, 3, 4]);
        assert_eq!(compress(&[]), Vec::<Token>::new());
    }

    #[test]
    fn wobble_between_two_landmarks_is_dropped() {
        assert_eq!(remove_wobble(&[1, 2, 1, 2, 1, 3, 4]), vec![1, 2, 3, 4]);
        // Beyond the window a return is kept (and is a cycle, for remove_cycles).
        assert_eq!(remove_wobble(&[1, 2, 3, 4, 5, 1]), vec![1, 2, 3, 4, 5, 1]);
    }

    #[test]
    fn every_cycle_is_cut() {
        assert_eq!(remove_cycles(&[1, 2, 3, 4, 5, 2, 6]), vec![1, 2, 6]);
        // Two cycles, the second through a token the first cut removed.
        assert_eq!(remove_cycles(&[1, 2, 3, 2, 4, 3, 5, 4, 6]), vec![1, 2, 4, 6]);
        assert_eq!(remove_cycles(&[1, 2, 3, 4, 5, 6, 7, 1]), vec![1]);
    }

    #[test]
    fn clean_keeps_distinct_plans_and_counts_the_rest() {
        let trajectories: Vec<Vec<Token>> = vec![vec![1, 1, 2, 2, 3], vec![1, 2, 2, 3, 3], vec![7, 7, 7], vec![4, 5, 4, 5, 6, 7, 8, 9, 4, 10]];
        let (kept, stats) = clean(trajectories.iter().map(Vec::as_slice));
        assert_eq!(kept, vec![vec![1, 2, 3], vec![4, 10]]);
        assert_eq!((stats.trajectories, stats.unique, stats.duplicates, stats.too_short), (4, 2, 1, 1));
        assert!((stats.mean_length - 2.5).abs() < 1e-12);
    }

    /// A tiny landmark graph: two corridors that cross at landmark 5 and meet again at 9.
    ///   a: 1 2 5 6 9 10      b: 3 4 5 7 8 9 11
    #[test]
    fn crossings_need_a_shared_later_landmark() {
        let a = [1, 2, 5, 6, 9, 10];
        let b = [3, 4, 5, 7, 8, 9, 11];
        assert_eq!(crossing(&a, 2, &b, 2), Some(vec![1, 2, 5, 7, 8, 9]));
        assert_eq!(crossing(&b, 2, &a, 2), Some(vec![3, 4, 5, 6, 9]));
        // At 9 the futures share nothing: no stitch.
        assert_eq!(crossing(&a, 4, &b, 5), None);
    }

    #[test]
    fn stitching_adds_both_crossings_once_and_is_seeded() {
        let base = vec![vec![1, 2, 5, 6, 9, 10], vec![3, 4, 5, 7, 8, 9, 11]];
        let run = |seed| {
            let mut sequences = base.clone();
            let mut stats = SequenceStats::default();
            stitch(&mut sequences, 10, &mut rng_from_seed(seed), &mut stats);
            (sequences, stats)
        };
        let (sequences, stats) = run(0);
        assert_eq!(sequences.len(), 4, "{sequences:?}");
        assert!(sequences.contains(&vec![1, 2, 5, 7, 8, 9]) && sequences.contains(&vec![3, 4, 5, 6, 9]));
        assert_eq!(stats.stitched, 2);
        // Only two new sequences exist, so it used every draw it was allowed.
        assert_eq!(stats.stitch_draws, 10 * ATTEMPTS_PER_NEW);
        assert!(stats.stitch_crossings >= 2);
        assert_eq!(run(0), (sequences, stats));
        // The budget bounds the additions.
        let mut sequences = base.clone();
        stitch(&mut sequences, 1, &mut rng_from_seed(1), &mut SequenceStats::default());
        assert_eq!(sequences.len(), 3);
    }
}
