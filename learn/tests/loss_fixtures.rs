//! The shared losses against the same formulas computed in numpy
//! (`scripts/loss_fixtures.py` wrote `fixtures/losses.json`).

use candle_core::Tensor;
use serde_json::Value;
use waymark_learn::nn::goal_value::{ivl_loss_from_values, length_normalize};
use waymark_learn::nn::losses::{awr_loss, ddpg_bc_loss};
use waymark_learn::nn::tensor;

fn fixtures() -> Value {
    serde_json::from_str(include_str!("fixtures/losses.json")).unwrap()
}

fn vector(v: &Value) -> Tensor {
    let data: Vec<f32> = v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap() as f32).collect();
    let n = data.len();
    tensor(data, n).unwrap()
}

fn rows(v: &Value) -> Vec<Tensor> {
    v.as_array().unwrap().iter().map(vector).collect()
}

fn scalar(t: &Tensor) -> f64 {
    t.to_scalar::<f32>().unwrap() as f64
}

fn close(got: f64, want: &Value, what: &str) {
    let want = want.as_f64().unwrap();
    assert!((got - want).abs() <= 1e-4 * want.abs().max(1.0), "{what}: {got} vs numpy {want}");
}

#[test]
fn ivl_double_v_loss_matches_numpy() {
    let f = &fixtures()["ivl"];
    let (online, target, next) = (rows(&f["online_values"]), rows(&f["target_values"]), rows(&f["target_next_values"]));
    let (discount, expectile) = (f["discount"].as_f64().unwrap(), f["expectile"].as_f64().unwrap());
    let got = ivl_loss_from_values(&online, &target, &next, &vector(&f["rewards"]), &vector(&f["masks"]), discount, expectile).unwrap();
    close(scalar(&got.loss), &f["loss"], "IVL loss");
    close(got.advantage_mean, &f["advantage_mean"], "IVL advantage");
}

#[test]
fn awr_and_ddpg_bc_losses_match_numpy() {
    let f = &fixtures()["awr"];
    let (loss, _) = awr_loss(&vector(&f["log_probs"]), &vector(&f["advantages"]), f["temperature"].as_f64().unwrap()).unwrap();
    close(scalar(&loss), &f["loss"], "AWR loss");
    let f = &fixtures()["ddpg_bc"];
    let loss = ddpg_bc_loss(&vector(&f["q"]), &vector(&f["log_probs"]), f["alpha"].as_f64().unwrap()).unwrap();
    close(scalar(&loss), &f["loss"], "DDPG+BC loss");
}

#[test]
fn length_normalisation_matches_numpy() {
    let f = &fixtures()["length_normalize"];
    let z = Tensor::stack(&rows(&f["z"]), 0).unwrap();
    let got = length_normalize(&z).unwrap().to_vec2::<f32>().unwrap();
    for (row, want) in got.iter().zip(f["normalized"].as_array().unwrap()) {
        for (g, w) in row.iter().zip(want.as_array().unwrap()) {
            close(*g as f64, w, "normalised representation");
        }
    }
}
