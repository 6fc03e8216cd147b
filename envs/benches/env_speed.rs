//! Environment speed, side by side in one run (`make bench`, i.e. `cargo bench -p waymark-envs --bench env_speed`):
//!
//! 1. `MazeEnv::step` against a bare loop of 5 `mj_step` calls on the same model and the same
//!    action sequence, one thread, every maze (ratio = env steps/s / bare steps/s);
//! 2. the vector env on all cores against one thread;
//! 3. merged wall boxes against D4RL's one box per wall cell: speed, and how far oracle
//!    trajectories on the two models drift apart.
//!
//! Flags (after `--`): `--steps N` per measurement (default 20000), `--quick` (2000, for a smoke
//! run), `--vector-envs N,M,...` vector-env sizes (default 1, 4 and 16 per core), `--only-vector`
//! (section 2 alone), `--only-env-vs-bare` (section 1 alone; for instruction counts under
//! callgrind, which are immune to the machine's drifting speed:
//! `valgrind --tool=callgrind --toggle-collect='*env_steps_per_s*' <bench> --steps 500 --only-env-vs-bare`,
//! then the same with `*bare_steps_per_s*`).

use std::time::Instant;

use mujoco_rs::prelude::*;
use rand::SeedableRng;
use waymark_base::rng::{derive_seed, rng_from_seed};
use waymark_envs::maze::{BUILTIN_MAZES, builtin_maze};
use waymark_envs::mjcf::{WallLayout, maze_mjcf};
use waymark_envs::oracle::{GaitParams, OracleNavigator};
use waymark_envs::{AutoresetMode, Env, MazeEnv, MazeEnvConfig, ResetOptions, Robot, TaskSet, VectorEnv};

fn ant_env(maze: &str, walls: WallLayout, steps: usize) -> MazeEnv {
    let mut config = MazeEnvConfig::new(builtin_maze(maze).unwrap(), Robot::Ant, TaskSet::D4rl);
    config.walls = walls;
    config.max_episode_steps = steps + 1;
    MazeEnv::new(config).unwrap()
}

/// A fixed, seeded action sequence shared by every loop that is compared.
fn actions(steps: usize) -> Vec<Vec<f64>> {
    let mut rng = rng_from_seed(7);
    let space = waymark_envs::BoxSpace::symmetric(8, 1.0);
    (0..steps).map(|_| space.sample(&mut rng)).collect()
}

#[inline(never)]
fn env_steps_per_s(env: &mut MazeEnv, actions: &[Vec<f64>]) -> f64 {
    env.reset(Some(0), &ResetOptions::default()).unwrap();
    let t = Instant::now();
    for a in actions {
        std::hint::black_box(env.step(a).unwrap());
    }
    actions.len() as f64 / t.elapsed().as_secs_f64()
}

/// The same model and start state as `env`, stepped with raw mujoco-rs calls.
#[inline(never)]
fn bare_steps_per_s(env: &MazeEnv, maze: &str, walls: WallLayout, actions: &[Vec<f64>]) -> f64 {
    let model = MjModel::from_xml_string(&maze_mjcf(&builtin_maze(maze).unwrap().grid, Robot::Ant, walls)).unwrap();
    let mut data = MjData::new(&model);
    data.qpos_mut().copy_from_slice(env.qpos());
    data.qvel_mut().copy_from_slice(env.qvel());
    data.forward();
    let t = Instant::now();
    for a in actions {
        data.ctrl_mut().copy_from_slice(a);
        for _ in 0..5 {
            data.step();
        }
        std::hint::black_box(data.qpos()[0]);
    }
    actions.len() as f64 / t.elapsed().as_secs_f64()
}

/// Interleaved timing rounds of the compared loops (env vs bare, 1 thread vs all).
const ROUNDS: usize = 5;

fn vector_steps_per_s(threads: usize, envs: usize, steps: usize) -> f64 {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let subs = (0..envs).map(|_| ant_env("medium", WallLayout::Merged, steps)).collect();
        let mut venv = VectorEnv::new(subs, AutoresetMode::NextStep);
        venv.reset(Some(0), &[]).unwrap();
        let acts = actions(steps);
        let batch: Vec<Vec<Vec<f64>>> = acts.chunks(1).map(|a| vec![a[0].clone(); envs]).collect();
        let t = Instant::now();
        for b in &batch {
            std::hint::black_box(venv.step(b).unwrap());
        }
        (steps * envs) as f64 / t.elapsed().as_secs_f64()
    })
}

/// Section 1: the env's step against the bare physics loop, per maze.
fn env_vs_bare(one: &rayon::ThreadPool, acts: &[Vec<f64>], steps: usize) {
    let per_round = &acts[..(steps / ROUNDS).max(1)];
    println!("## 1. env step vs bare 5x mj_step (one thread, merged walls, {ROUNDS} interleaved rounds of {} steps)\n", per_round.len());
    println!("Each round times the env and then the bare loop from the same state; the ratio is the");
    println!("median of the rounds' ratios (the machine's speed drifts between rounds).\n");
    println!("| maze | wall geoms | env steps/s (median) | bare steps/s (median) | ratio (median) | ratio per round |");
    println!("|---|---|---|---|---|---|");
    for (maze, _) in BUILTIN_MAZES {
        let (rounds, geoms) = one.install(|| {
            let mut env = ant_env(maze, WallLayout::Merged, steps);
            let rounds: Vec<(f64, f64)> = (0..ROUNDS)
                .map(|_| {
                    let env_rate = env_steps_per_s(&mut env, per_round);
                    env.reset(Some(0), &ResetOptions::default()).unwrap();
                    (env_rate, bare_steps_per_s(&env, maze, WallLayout::Merged, per_round))
                })
                .collect();
            (rounds, env.num_wall_geoms())
        });
        let ratios: Vec<f64> = rounds.iter().map(|(e, b)| e / b).collect();
        println!("| {maze} | {geoms} | {} |", round_cells(&rounds, &ratios));
    }
}

/// The table cells of interleaved rounds of two loops: the median rate of each, the median of
/// the rounds' ratios, and every round's ratio.
fn round_cells(rounds: &[(f64, f64)], ratios: &[f64]) -> String {
    format!(
        "{:.0} | {:.0} | {:.3} | {}",
        median(rounds.iter().map(|r| r.0).collect()),
        median(rounds.iter().map(|r| r.1).collect()),
        median(ratios.to_vec()),
        ratios.iter().map(|r| format!("{r:.2}")).collect::<Vec<_>>().join(" ")
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Oracle episode on `walls`; returns the torso xy path and success.
fn oracle_path(maze: &str, walls: WallLayout, seed: u64) -> (Vec<[f64; 2]>, bool) {
    let mut config = MazeEnvConfig::new(builtin_maze(maze).unwrap(), Robot::Ant, TaskSet::D4rl);
    config.walls = walls;
    let mut env = MazeEnv::new(config).unwrap();
    let mut rng = waymark_base::rng::WaymarkRng::seed_from_u64(derive_seed(seed, 1));
    let (mut obs, info) = env.reset(Some(seed), &ResetOptions::default()).unwrap();
    let mut oracle = OracleNavigator::new(env.grid(), Robot::Ant, GaitParams::default(), 0.2);
    oracle.set_goal(info.goal_xy);
    let mut path = vec![env.xy()];
    loop {
        let s = env.step(&oracle.act(&obs, &mut rng)).unwrap();
        path.push(env.xy());
        if s.done() {
            return (path, s.terminated);
        }
        obs = s.obs;
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let mut steps = 20_000;
    if args.iter().any(|a| a == "--quick") {
        steps = 2_000;
    }
    if let Some(i) = args.iter().position(|a| a == "--steps") {
        steps = args.get(i + 1).and_then(|s| s.parse().ok()).expect("--steps N");
    }
    let acts = actions(steps);
    let only_vector = args.iter().any(|a| a == "--only-vector");
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    if !only_vector {
        env_vs_bare(&one, &acts, steps);
    }
    if args.iter().any(|a| a == "--only-env-vs-bare") {
        return;
    }

    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let env_counts: Vec<usize> = match args.iter().position(|a| a == "--vector-envs") {
        Some(i) => args.get(i + 1).map(|s| s.split(',').map(|n| n.parse().expect("--vector-envs N,M,...")).collect()),
        None => None,
    }
    .unwrap_or_else(|| vec![cores, 4 * cores, 16 * cores]);
    println!("\n## 2. vector env: ant envs on medium, 1 thread vs {cores}, {ROUNDS} interleaved rounds\n");
    println!("The machine's speed drifts, so each round times one thread and then {cores} back to back;");
    println!("the speed-up is the median of the rounds' ratios.\n");
    println!(
        "| sub-envs | lock-steps per round | 1 thread steps/s (median) | {cores} threads steps/s (median) | speed-up (median) | speed-up per round |"
    );
    println!("|---|---|---|---|---|---|");
    for envs in env_counts {
        let vsteps = (steps / 4 / envs).max(50);
        let mut rounds = Vec::new();
        for _ in 0..ROUNDS {
            rounds.push((vector_steps_per_s(1, envs, vsteps), vector_steps_per_s(cores, envs, vsteps)));
        }
        let ratios: Vec<f64> = rounds.iter().map(|(a, b)| b / a).collect();
        println!("| {envs} | {vsteps} | {} |", round_cells(&rounds, &ratios));
    }
    if only_vector {
        return;
    }

    println!("\n## 3. merged walls vs one box per wall cell (one thread, {steps} steps)\n");
    println!(
        "| maze | boxes per cell | merged | steps/s per cell | steps/s merged | speed-up | oracle paths: same success | mean / max xy gap (m) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for (maze, _) in BUILTIN_MAZES {
        let (per_cell, merged, n_cell, n_merged) = one.install(|| {
            let mut a = ant_env(maze, WallLayout::PerCell, steps);
            let mut b = ant_env(maze, WallLayout::Merged, steps);
            (env_steps_per_s(&mut a, &acts), env_steps_per_s(&mut b, &acts), a.num_wall_geoms(), b.num_wall_geoms())
        });
        let episodes = 10;
        let (mut same, mut gaps, mut max_gap) = (0, Vec::new(), 0.0f64);
        for seed in 0..episodes {
            let (pa, sa) = oracle_path(maze, WallLayout::PerCell, seed);
            let (pb, sb) = oracle_path(maze, WallLayout::Merged, seed);
            same += usize::from(sa == sb);
            let n = pa.len().min(pb.len());
            for k in 0..n {
                let gap = ((pa[k][0] - pb[k][0]).powi(2) + (pa[k][1] - pb[k][1]).powi(2)).sqrt();
                gaps.push(gap);
                max_gap = max_gap.max(gap);
            }
        }
        let mean_gap = gaps.iter().sum::<f64>() / gaps.len() as f64;
        println!(
            "| {maze} | {n_cell} | {n_merged} | {per_cell:.0} | {merged:.0} | {:.2}x | {same}/{episodes} | {mean_gap:.4} / {max_gap:.3} |",
            merged / per_cell
        );
    }
}
