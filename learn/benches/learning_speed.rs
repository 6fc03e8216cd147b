//! One training step of the two reference networks, timed: forward + MSE loss against a fixed
//! random target + backward + Adam + reading the loss back. The PyTorch twin is
//! `benches/torch_step.py`; `scripts/bench-vs-torch.sh` runs both side by side.
//!
//! - value: 58 -> 512x3 (GELU(tanh) + LayerNorm) -> 1, batch 1024
//! - policy: 58 -> 256x2 (ReLU) -> 16, batch 1024
//!
//! `cargo bench -p waymark-learn --bench learning_speed -- [--threads N] [--warmup W]
//! [--steps S] [--only value|policy] [--json]`

use std::time::Instant;

use candle_core::Tensor;
use rand::RngExt;
use waymark_base::rng::rng_from_seed;
use waymark_learn::nn::{Activation, Adam, AdamConfig, Mlp, MlpSpec, tensor};

const BATCH: usize = 1024;
const INPUT: usize = 58;

struct Options {
    threads: usize,
    warmup: usize,
    steps: usize,
    only: Option<String>,
    json: bool,
}

fn parse() -> Options {
    let mut o = Options { threads: 2, warmup: 10, steps: 50, only: None, json: false };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--threads" => o.threads = value().parse().expect("--threads N"),
            "--warmup" => o.warmup = value().parse().expect("--warmup N"),
            "--steps" => o.steps = value().parse().expect("--steps N"),
            "--only" => o.only = Some(value()),
            "--json" => o.json = true,
            "--bench" => {}
            other => panic!("unknown argument {other}"),
        }
    }
    o
}

/// Median step time in ms, with the forward+loss and backward medians.
fn time_steps(spec: MlpSpec, o: &Options) -> (f64, f64, f64) {
    let mut rng = rng_from_seed(0);
    let mlp = Mlp::new(spec.clone(), &mut rng).unwrap();
    let x = tensor((0..BATCH * INPUT).map(|_| rng.random_range(-1.0f32..1.0)).collect(), (BATCH, INPUT)).unwrap();
    let y = tensor((0..BATCH * spec.output).map(|_| rng.random_range(-1.0f32..1.0)).collect(), (BATCH, spec.output)).unwrap();
    let mut adam = Adam::new(AdamConfig::default(), vec![("net".into(), mlp.params().clone())]);
    let (mut step, mut fwd, mut bwd) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..o.warmup + o.steps {
        let t0 = Instant::now();
        let loss: Tensor = (mlp.forward(&x).unwrap() - &y).unwrap().sqr().unwrap().mean_all().unwrap();
        let t1 = Instant::now();
        let grads = loss.backward().unwrap();
        let t2 = Instant::now();
        adam.step(&grads).unwrap();
        let _ = loss.to_scalar::<f32>().unwrap();
        let t3 = Instant::now();
        if i >= o.warmup {
            step.push((t3 - t0).as_secs_f64() * 1e3);
            fwd.push((t1 - t0).as_secs_f64() * 1e3);
            bwd.push((t2 - t1).as_secs_f64() * 1e3);
        }
    }
    (median(step), median(fwd), median(bwd))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let o = parse();
    rayon::ThreadPoolBuilder::new().num_threads(o.threads).build_global().expect("rayon pool");
    let value = MlpSpec { input: INPUT, hidden: vec![512; 3], output: 1, activation: Activation::Gelu, layer_norm: true, output_init_scale: 1.0 };
    let policy = MlpSpec { input: INPUT, hidden: vec![256; 2], output: 16, activation: Activation::Relu, layer_norm: false, output_init_scale: 0.01 };
    let mut fields = vec![format!("\"framework\": \"waymark\""), format!("\"threads\": {}", o.threads)];
    for (name, spec) in [("value", value), ("policy", policy)] {
        if o.only.as_deref().is_some_and(|only| only != name) {
            continue;
        }
        let (step, fwd, bwd) = time_steps(spec, &o);
        if !o.json {
            println!("{name:>6}: step {step:.2} ms (forward+loss {fwd:.2}, backward {bwd:.2}), {} threads", o.threads);
        }
        fields.push(format!("\"{name}_ms\": {step:.3}, \"{name}_forward_ms\": {fwd:.3}, \"{name}_backward_ms\": {bwd:.3}"));
    }
    if o.json {
        println!("{{{}}}", fields.join(", "));
    }
}
