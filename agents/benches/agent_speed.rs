//! Update steps per second of each baseline agent at each built-in preset's network and batch
//! sizes, on synthetic AntMaze-shaped data (29-dim observations and goals, 8-dim actions).
//!
//! `cargo bench -p waymark-agents --bench agent_speed -- [--agents gcbc,hiql] [--presets smoke,quick,paper]
//! [--steps 50] [--threads 2]`; every registered agent by default. `--threads` sizes rayon's pool
//! (waymark's fused kernels); candle's own ops (CRL's and the transformer's matmuls) size their
//! pool from `RAYON_NUM_THREADS` or `CANDLE_NUM_THREADS` in the environment, so set that too.

use std::time::Instant;

use rand::RngExt;
use waymark_base::rng::rng_from_seed;
use waymark_datasets::dataset::ends_from_lengths;
use waymark_datasets::{Dataset, DatasetParts, Matrix};
use waymark_learn::agent::{default_config, named_configs};
use waymark_learn::{AgentContext, GoalBatch, GoalSampler, Preset};
// Linked so its agents register themselves.
use waymark_agents as _;

const OBS_DIM: usize = 29;
const ACTION_DIM: usize = 8;

fn synthetic_data() -> Dataset {
    let lengths = vec![1001; 100];
    let rows: usize = lengths.iter().sum();
    let mut rng = rng_from_seed(0);
    let obs = (0..rows * OBS_DIM).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let actions = (0..rows * ACTION_DIM).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let parts = DatasetParts {
        observations: Matrix::new(rows, OBS_DIM, obs).unwrap(),
        actions: Matrix::new(rows, ACTION_DIM, actions).unwrap(),
        trajectory_end: ends_from_lengths(&lengths),
        ..DatasetParts::default()
    };
    Dataset::new(parts, None).unwrap()
}

fn main() {
    let mut agents = named_configs().iter().map(|c| c.name).collect::<Vec<_>>().join(",");
    let mut presets = "smoke,quick,paper".to_string();
    let mut steps = 50usize;
    let mut threads = 2usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().unwrap_or_else(|| panic!("{a} needs a value"));
        match a.as_str() {
            "--agents" => agents = value(),
            "--presets" => presets = value(),
            "--steps" => steps = value().parse().expect("--steps N"),
            "--threads" => threads = value().parse().expect("--threads N"),
            "--bench" => {}
            other => panic!("unknown argument {other}"),
        }
    }
    rayon::ThreadPoolBuilder::new().num_threads(threads).build_global().expect("rayon pool");
    let data = synthetic_data();
    println!("{:<11} {:<7} {:>6} {:>12} {:>10}", "agent", "preset", "batch", "steps/s", "ms/step");
    for agent in agents.split(',') {
        for preset_name in presets.split(',') {
            let preset = Preset::load(preset_name).unwrap();
            let mut config = default_config(agent).unwrap();
            config.apply_preset(&preset);
            let ctx = AgentContext { obs_dim: OBS_DIM, goal_dim: OBS_DIM, action_dim: ACTION_DIM, seed: 0, maze: None };
            let mut learner = config.build(&ctx).unwrap();
            let sampler = GoalSampler::new(&data, config.sampler()).unwrap();
            let mut batch = GoalBatch::default();
            let mut rng = rng_from_seed(1);
            let mut times = Vec::with_capacity(steps);
            for i in 0..steps + 5 {
                sampler.sample(preset.batch_size, &mut rng, &mut batch);
                let t = Instant::now();
                learner.update(&batch).unwrap();
                if i >= 5 {
                    times.push(t.elapsed().as_secs_f64());
                }
            }
            times.sort_by(f64::total_cmp);
            let median = times[times.len() / 2];
            println!("{agent:<11} {preset_name:<7} {:>6} {:>12.0} {:>10.2}", preset.batch_size, 1.0 / median, 1e3 * median);
        }
    }
}
