//! Weight initialisation from waymark's own seeded RNG (candle's CPU RNG cannot be seeded).

use rand::RngExt;
use waymark_base::rng::WaymarkRng;

/// jaxrl_m's `default_init(scale)`: `variance_scaling(scale, "fan_avg", "uniform")`, i.e.
/// `U(-l, l)` with `l = sqrt(3 * scale / ((fan_in + fan_out) / 2))`.
pub fn variance_scaling_uniform(weights: &mut [f32], fan_in: usize, fan_out: usize, scale: f64, rng: &mut WaymarkRng) {
    let limit = (3.0 * scale / ((fan_in + fan_out) as f64 / 2.0)).sqrt();
    for w in weights {
        *w = rng.random_range(-limit..limit) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use waymark_base::rng::rng_from_seed;

    #[test]
    fn variance_matches_the_scaling_rule() {
        let (fan_in, fan_out) = (300, 100);
        let mut w = vec![0.0f32; fan_in * fan_out];
        variance_scaling_uniform(&mut w, fan_in, fan_out, 1.0, &mut rng_from_seed(0));
        let var = w.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / w.len() as f64;
        // U(-l, l) has variance l^2 / 3 = scale / fan_avg = 1 / 200.
        assert!((var - 1.0 / 200.0).abs() < 2e-4, "variance {var}");
        let limit = (3.0f64 / 200.0).sqrt() as f32;
        assert!(w.iter().all(|v| v.abs() <= limit));
    }
}
