//! Gymnasium's `Box` space: a vector of `f64` with per-dimension bounds.

use rand::RngExt;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BoxSpace {
    pub low: Vec<f64>,
    pub high: Vec<f64>,
}

impl BoxSpace {
    pub fn new(low: Vec<f64>, high: Vec<f64>) -> BoxSpace {
        assert_eq!(low.len(), high.len(), "bounds of different lengths");
        assert!(low.iter().zip(&high).all(|(l, h)| l <= h), "low above high");
        BoxSpace { low, high }
    }

    /// `[-1, 1]^n`.
    pub fn symmetric(n: usize, bound: f64) -> BoxSpace {
        BoxSpace::new(vec![-bound; n], vec![bound; n])
    }

    pub fn dim(&self) -> usize {
        self.low.len()
    }

    pub fn contains(&self, x: &[f64]) -> bool {
        x.len() == self.dim() && x.iter().zip(self.low.iter().zip(&self.high)).all(|(v, (l, h))| l <= v && v <= h)
    }

    /// A uniform sample; dimensions with an infinite bound are sampled from N(0, 1) instead.
    pub fn sample(&self, rng: &mut impl rand::Rng) -> Vec<f64> {
        self.low
            .iter()
            .zip(&self.high)
            .map(|(&l, &h)| if l.is_finite() && h.is_finite() { l + (h - l) * rng.random::<f64>() } else { waymark_base::rng::standard_normal(rng) })
            .collect()
    }
}
