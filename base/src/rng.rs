//! Seeding. Every random number in an episode comes from one `rand_pcg` stream seeded at reset.

use rand::{Rng, RngExt, SeedableRng};

/// The generator used everywhere in waymark.
pub type WaymarkRng = rand_pcg::Pcg64Mcg;

pub fn rng_from_seed(seed: u64) -> WaymarkRng {
    WaymarkRng::seed_from_u64(seed)
}

/// A child seed for stream `index` of `seed` (splitmix64 of both), so sub-streams (envs of a
/// vector env, episodes of a rollout) are independent and reproducible.
pub fn derive_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// N(0, 1) by Box-Muller (no extra dependency, identical on every platform).
pub fn standard_normal(rng: &mut (impl Rng + ?Sized)) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// U(low, high).
pub fn uniform(rng: &mut (impl Rng + ?Sized), low: f64, high: f64) -> f64 {
    low + (high - low) * rng.random::<f64>()
}

/// `count` corrupted copies of `original`, for the tests that throw hostile files at parsers:
/// each copy has one to four mutations (a byte flipped or set to 0x00/0xff/a digit, a byte
/// inserted or deleted, a run duplicated, or the copy truncated), drawn from `seed`.
pub fn mutations(original: &[u8], count: usize, seed: u64) -> Vec<Vec<u8>> {
    let mut rng = rng_from_seed(seed);
    (0..count)
        .map(|_| {
            let mut bytes = original.to_vec();
            for _ in 0..rng.random_range(1..=4) {
                let at = if bytes.is_empty() { 0 } else { rng.random_range(0..bytes.len()) };
                match rng.random_range(0..6) {
                    0 if !bytes.is_empty() => bytes[at] ^= 1 << rng.random_range(0..8),
                    1 if !bytes.is_empty() => bytes[at] = [0x00, 0xff, b'9', b'"', b'\n'][rng.random_range(0..5)],
                    2 => bytes.insert(at, rng.random()),
                    3 if !bytes.is_empty() => {
                        bytes.remove(at);
                    }
                    4 if !bytes.is_empty() => {
                        let end = (at + rng.random_range(1..64)).min(bytes.len());
                        let run = bytes[at..end].to_vec();
                        bytes.splice(at..at, run);
                    }
                    _ => bytes.truncate(at),
                }
            }
            bytes
        })
        .collect()
}
