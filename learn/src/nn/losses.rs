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

/// Advantage-weighted regression: `-mean(w * log_prob)` with `w = awr_weights(adv, temperature)`
/// (temperature 0 is plain behaviour cloning). Returns the loss and the weights.
pub fn awr_loss(log_prob: &Tensor, adv: &Tensor, temperature: f64) -> Result<(Tensor, Tensor), NnError> {
    let weights = awr_weights(adv, temperature)?;
    Ok(((&weights * log_prob)?.mean_all()?.neg()?, weights))
}

/// `ln(1 + exp(x))`, written `max(x, 0) + ln(1 + exp(-|x|))` so no large `x` overflows.
pub fn softplus(x: &Tensor) -> Result<Tensor, NnError> {
    Ok((x.relu()? + (x.abs()?.neg()?.exp()? + 1.0)?.log()?)?)
}

/// OGBench's DDPG+BC actor loss: `-mean(q) / stopgrad(mean|q| + 1e-6) - alpha * mean(log_prob)`,
/// where `q` is the critic at the policy's action (differentiable w.r.t. the action only) and
/// `log_prob` the policy's log-density of the dataset action. Dividing by `mean|q|` makes
/// `alpha` independent of the value scale.
pub fn ddpg_bc_loss(q: &Tensor, log_prob: &Tensor, alpha: f64) -> Result<Tensor, NnError> {
    let scale = (q.detach().abs()?.mean_all()? + 1e-6)?;
    let q_loss = q.mean_all()?.neg()?.div(&scale)?;
    Ok((q_loss - (log_prob.mean_all()? * alpha)?)?)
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

    #[test]
    fn awr_loss_weights_the_log_likelihood() {
        let log_prob = tensor(vec![-1.0, -2.0, -0.5], 3).unwrap();
        let adv = tensor(vec![0.0, 0.5, 100.0], 3).unwrap();
        let (loss, w) = awr_loss(&log_prob, &adv, 2.0).unwrap();
        // weights 1, e, 100 (clipped)
        let expected = (1.0 * 1.0 + 1f64.exp() * 2.0 + 100.0 * 0.5) / 3.0;
        assert!((loss.to_scalar::<f32>().unwrap() as f64 - expected).abs() < 1e-4);
        assert_eq!(w.to_vec1::<f32>().unwrap()[2], 100.0);
        // Temperature 0 is behaviour cloning.
        let (bc, _) = awr_loss(&log_prob, &adv, 0.0).unwrap();
        assert!((bc.to_scalar::<f32>().unwrap() - 3.5 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn softplus_is_stable_at_both_ends() {
        let got = softplus(&tensor(vec![-100.0, 0.0, 1.0, 100.0], 4).unwrap()).unwrap().to_vec1::<f32>().unwrap();
        let expected = [(-100f64).exp(), 2f64.ln(), (1.0 + 1f64.exp()).ln(), 100.0];
        for (g, e) in got.iter().zip(expected) {
            assert!((*g as f64 - e).abs() < 1e-6 * e.max(1.0), "{got:?}");
        }
    }

    #[test]
    fn ddpg_bc_normalises_q_by_its_mean_magnitude_without_a_gradient_through_the_scale() {
        let q = candle_core::Var::from_tensor(&tensor(vec![-2.0, -6.0], 2).unwrap()).unwrap();
        let log_prob = tensor(vec![-1.0, -3.0], 2).unwrap();
        let loss = ddpg_bc_loss(q.as_tensor(), &log_prob, 0.3).unwrap();
        // -mean(q) / mean|q| = 4 / 4 = 1; -0.3 * mean(log_prob) = 0.6
        assert!((loss.to_scalar::<f32>().unwrap() as f64 - 1.6).abs() < 1e-5);
        // d loss / d q_i = -1 / (n * mean|q|) = -1/8: the scale is a constant.
        let grad = loss.backward().unwrap().get(q.as_tensor()).unwrap().to_vec1::<f32>().unwrap();
        for g in grad {
            assert!((g as f64 + 0.125).abs() < 1e-6, "{g}");
        }
    }
}
