//! Every command that reads a file (maze validate and show, dataset inspect and validate,
//! train, replay, eval), on a corpus of damaged copies of good files: it ends with
//! exit code 0 or 1 (never a panic's 101, an abort or another signal) and, when it fails, says
//! which file and what is wrong.

mod common;
use common::{TempDir, json, waymark};

use std::path::Path;

/// Runs `args` with `{}` replaced by each damaged copy of `good` and checks the outcome.
fn each_damaged_copy(tmp: &TempDir, good: &Path, copies: usize, args: &[&str]) -> (usize, usize) {
    let original = std::fs::read(good).unwrap();
    let extension = good.extension().unwrap().to_str().unwrap();
    let (mut ok, mut failed) = (0, 0);
    for (k, bytes) in waymark_base::rng::mutations(&original, copies, 17).into_iter().enumerate() {
        let path = tmp.0.join(format!("damaged-{k}.{extension}"));
        std::fs::write(&path, &bytes).unwrap();
        let path_s = path.to_str().unwrap();
        let filled: Vec<String> = args.iter().map(|a| a.replace("{}", path_s)).collect();
        let out = waymark(&tmp.0, &filled.iter().map(String::as_str).collect::<Vec<_>>());
        let stderr = String::from_utf8_lossy(&out.stderr);
        match out.status.code() {
            Some(0) => ok += 1,
            Some(1) => {
                assert!(stderr.contains(&format!("damaged-{k}")) && stderr.starts_with("error: "), "{args:?} on copy {k}: {stderr}");
                failed += 1;
            }
            other => panic!("{args:?} on copy {k} ended with {other:?} (signal or panic): {stderr}"),
        }
    }
    (ok, failed)
}

/// A `.npy` file (format 1.0) of `rows` x `cols` little-endian float32 values.
fn npy_f32(values: &[f32], rows: usize, cols: usize) -> Vec<u8> {
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend(values.iter().flat_map(|v| v.to_le_bytes()));
    bytes
}

#[test]
fn damaged_maze_dataset_and_run_files_are_clear_errors() {
    let tmp = TempDir::new("hostile");
    // Maze files: validate and show.
    let maze = tmp.write(
        "good.toml",
        "name = \"good\"\nepisode_steps = 300\nsuccess_radius = 1.0\ngrid = \"\"\"\n######\n#S..##\n##.#.#\n#..G.#\n######\n\"\"\"\n",
    );
    let (_, failed) = each_damaged_copy(&tmp, &maze, 40, &["maze", "validate", "{}"]);
    assert!(failed > 10, "{failed}");
    each_damaged_copy(&tmp, &maze, 10, &["maze", "show", "{}"]);
    // Datasets: inspect, validate, and training on them.
    let data = tmp.0.join("good.npz");
    json(&waymark(
        &tmp.0,
        &["collect", "pointmaze-medium-navigate-v0", "--episodes", "3", "--steps", "60", "--out", data.to_str().unwrap(), "--json"],
    ));
    let (_, failed) = each_damaged_copy(&tmp, &data, 25, &["dataset", "inspect", "{}"]);
    assert!(failed > 10, "{failed}");
    each_damaged_copy(&tmp, &data, 10, &["dataset", "validate", "{}"]);
    // Training on a damaged copy (each into its own run directory).
    let train = ["train", "gcbc", "--env", "pointmaze-medium-navigate-v0", "--dataset", "{}", "--preset", "smoke", "--out", "{}.run"];
    each_damaged_copy(&tmp, &data, 8, &train);
    // Replay of a damaged actions file.
    let actions = tmp.0.join("actions.npy");
    std::fs::write(&actions, npy_f32(&[0.5, -0.5, 0.1, 0.2, -1.0, 1.0], 3, 2)).unwrap();
    let replay = ["replay", "pointmaze-medium-v0", "--qpos0", "1,1", "--qvel0", "0,0", "--actions", "{}", "--out", "{}.out.npy"];
    let (ok, failed) = each_damaged_copy(&tmp, &actions, 30, &replay);
    assert!(ok + failed == 30 && failed > 5, "{ok} ok, {failed} failed");
    // A run file: evaluation of a run whose run.json is damaged.
    let run = tmp.0.join("run");
    json(&waymark(
        &tmp.0,
        &[
            "train",
            "gcbc",
            "--env",
            "pointmaze-medium-navigate-v0",
            "--dataset",
            data.to_str().unwrap(),
            "--preset",
            "smoke",
            "--out",
            run.to_str().unwrap(),
            "--json",
        ],
    ));
    let good_run = std::fs::read(run.join("run.json")).unwrap();
    for (k, bytes) in waymark_base::rng::mutations(&good_run, 15, 23).into_iter().enumerate() {
        std::fs::write(run.join("run.json"), &bytes).unwrap();
        let out = waymark(&tmp.0, &["eval", run.to_str().unwrap(), "--episodes", "1"]);
        let code = out.status.code();
        assert!(matches!(code, Some(0) | Some(1)), "damaged run.json {k}: {code:?} {}", String::from_utf8_lossy(&out.stderr));
    }
}
