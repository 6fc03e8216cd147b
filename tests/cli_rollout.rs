//! `waymark rollout` and `waymark replay` end to end, through the built binary.

mod common;
use common::TempDir;

use std::path::PathBuf;
use std::process::Command;

use waymark::record::{read_layout, read_recording};
use waymark_datasets::npy::{self, Array2};

fn waymark(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_waymark")).args(args).output().expect("run waymark")
}

fn json(out: &std::process::Output) -> serde_json::Value {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("one JSON document on stdout")
}

#[test]
fn oracle_beats_random_and_records_every_episode() {
    let tmp = TempDir::new("rollout");
    let dir = tmp.0.clone();
    let rrd = dir.join("r.rrd");
    let oracle = json(&waymark(&["rollout", "antmaze-medium-v0", "--episodes", "3", "--json", "--record", rrd.to_str().unwrap()]));
    assert_eq!(oracle["success_rate"], 1.0, "{oracle}");
    assert_eq!(oracle["spec"]["id"], "antmaze-medium-v0");
    let entities = read_recording(&rrd).unwrap();
    for e in ["/maze/grid", "/env/spec", "/episodes/0/path", "/episodes/2/torso_z", "/episodes/2/action"] {
        assert!(entities.contains_key(e), "{e} missing: {:?}", entities.keys());
    }
    let tabs = read_layout(&rrd).unwrap().top_names().into_iter().map(String::from).collect::<Vec<_>>();
    assert_eq!(tabs.len(), 5, "overview, 3 episodes, documents: {tabs:?}");
    assert!(tabs[0] == "overview" && tabs[1].starts_with("✓ 0: task 0, ") && tabs[4] == "documents", "{tabs:?}");
    let random = json(&waymark(&["rollout", "pointmaze-large-v0", "--policy", "random", "--episodes", "3", "--json"]));
    assert_eq!(random["success_rate"], 0.0, "{random}");
    // The same seed gives the same report.
    let again = json(&waymark(&["rollout", "antmaze-medium-v0", "--episodes", "3", "--json"]));
    assert_eq!(again["steps_to_goal"], oracle["steps_to_goal"]);
}

#[test]
fn random_antmaze_cycles_its_tasks() {
    let r = json(&waymark(&["rollout", "random-antmaze-medium-v0", "--policy", "random", "--episodes", "3", "--json"]));
    let tasks: Vec<u64> = r["per_task"].as_array().unwrap().iter().map(|t| t["task"].as_u64().unwrap()).collect();
    assert_eq!(tasks, vec![0, 1, 2]);
}

#[test]
fn replay_reproduces_a_state_and_rejects_bad_input() {
    let tmp = TempDir::new("replay");
    let dir = tmp.0.clone();
    let actions = dir.join("a.npy");
    let out = dir.join("obs.npy");
    npy::write_file(&actions, &Array2 { rows: 3, cols: 2, data: vec![1.0, 0.0, 1.0, 0.0, 0.0, -1.0] }).unwrap();
    let run = |acts: &PathBuf| {
        waymark(&[
            "replay",
            "pointmaze-medium-v0",
            "--qpos0",
            "0,0",
            "--qvel0",
            "0 0",
            "--actions",
            acts.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
    };
    assert!(run(&actions).status.success());
    let obs = npy::read_file(&out).unwrap();
    assert_eq!((obs.rows, obs.cols), (3, 2));
    // The point moves 0.2 m per unit action along +x twice, then -y once.
    assert!((obs.row(1)[0] - 0.4).abs() < 1e-6 && (obs.row(2)[1] + 0.2).abs() < 1e-6, "{obs:?}");
    // An 8-dimensional action file for a 2-dimensional env is a clear error.
    npy::write_file(&actions, &Array2 { rows: 1, cols: 8, data: vec![0.0; 8] }).unwrap();
    let bad = run(&actions);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("8 columns"), "{}", String::from_utf8_lossy(&bad.stderr));
    // A truncated action file names the file and the problem.
    std::fs::write(&actions, b"\x93NUMPY\x01\x00").unwrap();
    let bad = run(&actions);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("a.npy"));
}
