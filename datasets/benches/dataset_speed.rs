//! Dataset speed: collection steps/s on one thread and on all cores (side by side, same work),
//! and the load time and memory of a 1M-transition file.
//!
//! `cargo bench -p waymark-datasets --bench dataset_speed`. Set `WAYMARK_BENCH_DATASET` to a
//! collected `.npz` to time loading that file; otherwise a synthetic file of D4RL's size
//! (1000 episodes x 1001 rows, ant dimensions, random-walk contents) is written first.

use std::time::Instant;

use rand::RngExt;
use waymark_base::rng::{rng_from_seed, standard_normal};
use waymark_datasets::collect::collect;
use waymark_datasets::settings::{CollectSettings, DatasetKind};
use waymark_datasets::{Dataset, DatasetParts, Matrix, read_npz, write_npz};
use waymark_envs::maze::builtin_maze;
use waymark_envs::{MazeEnvConfig, Robot, TaskSet};

fn collection() {
    println!("## Collection (oracle ant, noise 0.2, 16 episodes x 500 steps)");
    println!("| maze | threads | steps/s | speed-up |");
    println!("|---|---|---|---|");
    for maze in ["medium", "large", "ultra", "extreme"] {
        let config = MazeEnvConfig::new(builtin_maze(maze).unwrap(), Robot::Ant, TaskSet::D4rl);
        let settings = CollectSettings { episodes: 16, steps: 500, ..CollectSettings::d4rl(DatasetKind::Diverse, 0) };
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let mut one_thread = 0.0;
        for threads in [1, cores] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let start = Instant::now();
            let (train, val) = pool.install(|| collect("bench", &config, &settings, &|| {}).unwrap());
            let steps = (train.num_transitions() + val.num_transitions()) as f64;
            let rate = steps / start.elapsed().as_secs_f64();
            if threads == 1 {
                one_thread = rate;
            }
            println!("| {maze} | {threads} | {rate:.0} | {:.2}x |", rate / one_thread);
        }
    }
}

/// A dataset of D4RL's size with ant dimensions; positions random-walk, the rest is noise.
fn synthetic_d4rl_size() -> Dataset {
    let (episodes, rows_per) = (1000, 1001);
    let rows = episodes * rows_per;
    let mut rng = rng_from_seed(0);
    let mut column = |cols: usize, walk: bool| {
        let mut data = vec![0f32; rows * cols];
        for r in 0..rows {
            for c in 0..cols {
                let noise = 0.1 * standard_normal(&mut rng) as f32;
                data[r * cols + c] = if walk && r % rows_per > 0 { data[(r - 1) * cols + c] + noise } else { noise };
            }
        }
        Matrix::new(rows, cols, data).unwrap()
    };
    let qpos = column(15, true);
    let qvel = column(14, false);
    let observations: Vec<f32> = (0..rows).flat_map(|r| qpos.row(r).iter().chain(qvel.row(r)).copied().collect::<Vec<_>>()).collect();
    let actions = column(8, false);
    let goals = Matrix::new(rows, 2, (0..rows * 2).map(|_| rng.random::<f32>() * 20.0).collect()).unwrap();
    let parts = DatasetParts {
        observations: Matrix::new(rows, 29, observations).unwrap(),
        actions,
        qpos: Some(qpos),
        qvel: Some(qvel),
        goals: Some(goals),
        trajectory_end: (0..rows).map(|i| (i + 1) % rows_per == 0).collect(),
    };
    Dataset::new(parts, None).unwrap()
}

fn resident_bytes() -> usize {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    statm.split_whitespace().nth(1).and_then(|p| p.parse::<usize>().ok()).unwrap_or(0) * 4096
}

fn loading() {
    let (path, source) = match std::env::var_os("WAYMARK_BENCH_DATASET") {
        Some(p) => (std::path::PathBuf::from(p), "collected"),
        None => {
            let path = std::env::temp_dir().join(format!("waymark-bench-{}.npz", std::process::id()));
            let d = synthetic_d4rl_size();
            let start = Instant::now();
            write_npz(&path, &d).unwrap();
            println!("wrote the synthetic file in {:.2} s", start.elapsed().as_secs_f64());
            (path, "synthetic")
        }
    };
    let file_mb = std::fs::metadata(&path).unwrap().len() as f64 / 1e6;
    println!("\n## Loading {} ({source}, {file_mb:.0} MB on disk)", path.display());
    println!("| run | seconds | rows | transitions | memory / raw bytes | resident growth / raw bytes |");
    println!("|---|---|---|---|---|---|");
    for run in 0..3 {
        let before = resident_bytes();
        let start = Instant::now();
        let d = read_npz(&path).unwrap();
        let seconds = start.elapsed().as_secs_f64();
        let grown = resident_bytes().saturating_sub(before) as f64;
        println!(
            "| {run} | {seconds:.2} | {} | {} | {:.3} | {:.3} |",
            d.rows(),
            d.num_transitions(),
            d.memory_bytes() as f64 / d.raw_bytes() as f64,
            grown / d.raw_bytes() as f64
        );
    }
    if source == "synthetic" {
        let _ = std::fs::remove_file(&path);
    }
}

fn main() {
    if std::env::args().any(|a| a == "--test") {
        return; // `cargo test --benches` only checks that the bench builds
    }
    loading();
    collection();
}
