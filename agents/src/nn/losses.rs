//! The losses IQL-family agents share (reference §2.3, §2.6), as tensor functions.

use candle_core::Tensor;

use super::NnError;

/// AWR weights are clipped here (HIQL, OGBench).
pub const AWR_MAX_WEIGHT: f64 = 100.0;

/// Expectile regression: `mean(|tau - 1[adv < 0]| * diff^2)`, i.e. weight `tau` where
/// `adv >= 0` and `1 - tau` elsewhere. HIQL's value loss passes the target-net advantage as
/// `adv` and `q_i - V_i(s, g)` as `diff`; plain IQL passes the same tensor twice. `adv` gets
/// no gradient.
pub fn expectile_loss(adv: &Tensor, diff: &Tensor, expectile: f64) -> Result<Tensor, NnError> {
    let positive = adv.detach().ge(0.0)?.to_dtype(candle_core::DType::F32)?;
    let weight = ((positive * (2.0 * expectile - 1.0))? + (1.0 - expectile))?;
    Ok((weight * diff.sqr()?)?.mean_all()?)
}

/// AWR weights `min(exp(temperature * adv), 100)`, outside the graph.
pub fn awr_weights(adv: &Tensor, temperature: f64) -> Result<Tensor, NnError> {
    Ok((adv.detach() * temperature)?.exp()?.minimum(AWR_MAX_WEIGHT as f32)?)
}

#[cfg(test)]
mod tests {
    use super::super::tensor;
    use super::*;

    #[test]
    fn expectile_weights_follow_the_sign_of_the_advantage() {
        let adv = tensor(vec![1.0, -1.0, 0.0, -2.0], 4).unwrap();
        let diff = tensor(vec![2.0, 2.0, 1.0, 3.0], 4).unwrap();
        // weights 0.7, 0.3, 0.7 (adv = 0 counts as positive), 0.3
        let expected = (0.7 * 4.0 + 0.3 * 4.0 + 0.7 * 1.0 + 0.3 * 9.0) / 4.0;
        let got = expectile_loss(&adv, &diff, 0.7).unwrap().to_scalar::<f32>().unwrap() as f64;
        assert!((got - expected).abs() < 1e-6, "{got} vs {expected}");
        // tau = 0.5 is half the mean squared error.
        let half = expectile_loss(&adv, &diff, 0.5).unwrap().to_scalar::<f32>().unwrap() as f64;
        assert!((half - 0.5 * (4.0 + 4.0 + 1.0 + 9.0) / 4.0).abs() < 1e-6);
    }

    #[test]
    fn awr_weights_are_exponentiated_and_clipped_at_100() {
        let adv = tensor(vec![0.0, 1.0, -1.0, 10.0], 4).unwrap();
        let w = awr_weights(&adv, 3.0).unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(w[0], 1.0);
        assert!((w[1] as f64 - 3f64.exp()).abs() < 1e-4);
        assert!((w[2] as f64 - (-3f64).exp()).abs() < 1e-6);
        assert_eq!(w[3], 100.0);
    }
}
