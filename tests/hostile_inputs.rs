//! Every command that reads a file, on a corpus of damaged copies of good files: it ends with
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
        let filled: Vec<&str> = args.iter().map(|a| if *a == "{}" { path_s } else { a }).collect();
        let out = waymark(&tmp.0, &filled);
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
