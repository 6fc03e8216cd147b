//! `waymark train`, `eval` and `bench` end to end through the built binary: a smoke run,
//! resuming a killed run, and a sharded benchmark merged into the table or run as parallel jobs.

mod common;
use common::{TempDir, json, stderr, waymark};

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use waymark::record::{read_layout, read_recording};
use waymark_learn::nn::checkpoint;

/// A preset small enough for tests: tiny nets and data, checkpoints every 100 steps.
fn tiny_preset(tmp: &TempDir, steps: u64) -> String {
    let text = format!(
        "name = \"tiny\"\ndescription = \"tests\"\ntrain_steps = {steps}\nbatch_size = 64\nlog_every = 50\n\
         validate_every = 100\ncheckpoint_every = 100\neval_episodes = 4\nactor_hidden = [32, 32]\n\
         value_hidden = [32, 32]\n\n[dataset]\nepisodes = 6\nsteps = 200\n"
    );
    tmp.write(&format!("tiny-{steps}.toml"), &text).display().to_string()
}

#[test]
fn train_then_eval_with_recordings() {
    let tmp = TempDir::new("train-eval");
    let run = tmp.0.join("run");
    let run_s = run.to_str().unwrap();
    let report = json(&waymark(&tmp.0, &["train", "gcbc", "--env", "antmaze-medium-diverse-v0", "--preset", "smoke", "--out", run_s, "--json"]));
    assert_eq!(report["steps"], 300);
    assert_eq!(report["resumed_from"], 0);
    let loss = report["final_metrics"]["actor/loss"].as_f64().unwrap();
    assert!(loss.is_finite());
    assert!(report["final_validation"]["actor/loss"].as_f64().unwrap().is_finite());
    // Loss rows fall over training (BC on the oracle's actions).
    let rows: Vec<serde_json::Value> =
        std::fs::read_to_string(run.join("metrics.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let train_losses: Vec<f64> = rows.iter().filter(|r| r["split"] == "train").map(|r| r["metrics"]["actor/loss"].as_f64().unwrap()).collect();
    assert!(train_losses.last().unwrap() < train_losses.first().unwrap(), "{train_losses:?}");
    let curves = read_recording(&run.join("train.rrd")).unwrap();
    assert!(curves.contains_key("/curves/train/actor/loss") && curves.contains_key("/curves/val/actor/loss"), "{:?}", curves.keys());
    // A row per logged step, and the two static rows that give a curve of so few points markers.
    assert_eq!(curves["/curves/train/actor/loss"].rows, train_losses.len() + 2);
    assert!(curves["/curves/train/actor/loss"].archetypes.contains("SeriesPoints"));
    let layout = read_layout(&run.join("train.rrd")).unwrap();
    assert_eq!(layout.top_names(), ["overview", "actor", "speed", "documents"]);
    let actor: Vec<_> = layout.views_showing("/curves/train/actor/loss").collect();
    assert!(actor.len() == 2 && actor.iter().all(|v| v.class == "TimeSeries" && v.name == "actor: loss"), "in the overview and its tab: {actor:?}");

    let rrd = tmp.0.join("eval.rrd");
    let eval = json(&waymark(&tmp.0, &["eval", run_s, "--episodes", "3", "--record", rrd.to_str().unwrap(), "--json"]));
    assert_eq!(eval["episodes"], 3);
    assert_eq!(eval["checkpoint_step"], 300);
    let rate = eval["success_rate"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&rate));
    // 3 episodes, not the preset's 4: the report names them and leaves eval.json to the protocol.
    assert!(run.join("eval.e3.json").exists() && !run.join("eval.json").exists());
    assert_eq!(eval["succeeded"]["episodes"].as_u64().unwrap() + eval["failed"]["episodes"].as_u64().unwrap(), 3, "{eval}");
    let entities = read_recording(&rrd).unwrap();
    for e in ["/episodes/0/path", "/episodes/2/torso", "/maze/grid", "/run/config"] {
        assert!(entities.contains_key(e), "{e} missing from {:?}", entities.keys());
    }
    let tabs = read_layout(&rrd).unwrap().top_names().into_iter().map(String::from).collect::<Vec<_>>();
    assert_eq!(tabs.len(), 5, "overview, 3 episodes, documents: {tabs:?}");

    // An ant run evaluated on the point mass: the checkpoint's shapes do not fit, said in words.
    let err = stderr(&waymark(&tmp.0, &["eval", run_s, "--env", "pointmaze-medium-v0", "--episodes", "1"]));
    assert!(err.contains("observation/action widths"), "{err}");
    // The same --out with other settings is refused rather than mixed.
    let err = stderr(&waymark(&tmp.0, &["train", "gcbc", "--env", "antmaze-medium-diverse-v0", "--preset", "smoke", "--seed", "1", "--out", run_s]));
    assert!(err.contains("holds a different run"), "{err}");
    // A damaged newest checkpoint gives way to the older one kept for that case, with a
    // warning naming it; with both damaged, the error names the newest.
    let ckpt = run.join("checkpoints/step-000000300.safetensors");
    std::fs::write(&ckpt, b"not a checkpoint").unwrap();
    let out = waymark(&tmp.0, &["eval", run_s, "--episodes", "1", "--json"]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("step-000000300.safetensors is damaged; using step 200"));
    assert_eq!(json(&out)["checkpoint_step"], 200);
    std::fs::write(run.join("checkpoints/step-000000200.safetensors"), b"also not one").unwrap();
    let err = stderr(&waymark(&tmp.0, &["eval", run_s]));
    assert!(err.contains("step-000000300.safetensors"), "{err}");
}

#[test]
fn progress_shows_as_lines_off_a_terminal() {
    let tmp = TempDir::new("progress");
    let run = tmp.0.join("run");
    let run_s = run.to_str().unwrap();
    let logged = |every: Option<&str>, args: &[&str]| -> String {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_waymark"));
        cmd.env("WAYMARK_DATA", &tmp.0).args(args);
        if let Some(every) = every {
            cmd.env("WAYMARK_PROGRESS_EVERY", every);
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    // stderr is a pipe here, as in a Slurm log: lines, not a bar.
    let log = logged(Some("0"), &["train", "gcbc", "--env", "pointmaze-medium-navigate-v0", "--preset", "smoke", "--out", run_s]);
    assert!(log.contains("collecting pointmaze-medium-navigate-v0 navigate: 22/22 episodes (100%)"), "{log}");
    assert!(log.contains("training gcbc: 1/300 steps") && log.contains("training gcbc: 300/300 steps (100%)"), "{log}");
    // At the default interval (30 s) a short run logs only its end.
    let log = logged(None, &["eval", run_s]);
    assert!(log.contains("evaluating gcbc on pointmaze-medium-navigate-v0: 10/10 episodes (100%)") && !log.contains(": 1/10"), "{log}");
}

#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    // `true` exits without reading, so every write of waymark's hits a closed pipe.
    let cmd = format!("{} agents hiql | true", env!("CARGO_BIN_EXE_waymark"));
    let out = Command::new("sh").args(["-c", &cmd]).stderr(Stdio::piped()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn unknown_agents_presets_and_runs_are_clear_errors() {
    let tmp = TempDir::new("train-errors");
    let err = stderr(&waymark(&tmp.0, &["train", "gcbx", "--env", "antmaze-medium-diverse-v0", "--out", "x"]));
    assert!(err.contains("gcbx") && err.contains("gcbc"), "{err}");
    let err = stderr(&waymark(&tmp.0, &["train", "gcbc", "--env", "antmaze-medium-diverse-v0", "--preset", "huge", "--out", "x"]));
    assert!(err.contains("smoke, quick, paper"), "{err}");
    let err = stderr(&waymark(&tmp.0, &["eval", tmp.0.to_str().unwrap()]));
    assert!(err.contains("not a run directory"), "{err}");
    let shown = waymark(&tmp.0, &["presets", "show", "paper"]);
    assert!(String::from_utf8_lossy(&shown.stdout).contains("train_steps = 1000000"));
    let config = json(&waymark(&tmp.0, &["agents", "gcbc"]));
    assert_eq!(config["type"], "gcbc");
}

/// Asserts that the checkpoint `file` of run `b` holds the same tensors, bit for bit, as run `a`'s.
fn assert_same_weights(a: &std::path::Path, b: &std::path::Path, file: &str) {
    let (a, _) = checkpoint::load(&a.join(file)).unwrap();
    let (b, _) = checkpoint::load(&b.join(file)).unwrap();
    assert_eq!(a.len(), b.len());
    for (name, tensor) in &a {
        let values = |t: &candle_core::Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        assert_eq!(values(tensor), values(&b[name]), "{name} differs");
    }
}

#[test]
fn a_killed_run_resumes_to_the_same_result() {
    let tmp = TempDir::new("resume");
    let preset = tiny_preset(&tmp, 1500);
    let args = |out: &str| -> Vec<String> {
        ["train", "gcbc", "--env", "antmaze-medium-diverse-v0", "--preset", &preset, "--out", out, "--json"].map(String::from).to_vec()
    };
    // Collect the data first so the kill lands in training.
    let straight = tmp.0.join("straight");
    json(&waymark(&tmp.0, &args(straight.to_str().unwrap()).iter().map(String::as_str).collect::<Vec<_>>()));

    let killed = tmp.0.join("killed");
    let mut child = Command::new(env!("CARGO_BIN_EXE_waymark"))
        .env("WAYMARK_DATA", &tmp.0)
        .args(args(killed.to_str().unwrap()))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let checkpoints = killed.join("checkpoints");
    // A finished checkpoint, not the temporary file an atomic write renames into place.
    let finished_checkpoint =
        |dir: &std::path::Path| std::fs::read_dir(dir).is_ok_and(|d| d.flatten().any(|e| e.file_name().to_string_lossy().ends_with(".safetensors")));
    while !finished_checkpoint(&checkpoints) {
        assert!(Instant::now() < deadline, "no checkpoint appeared");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(!status.success(), "the run was killed before it finished");

    let resumed = json(&waymark(&tmp.0, &args(killed.to_str().unwrap()).iter().map(String::as_str).collect::<Vec<_>>()));
    let from = resumed["resumed_from"].as_u64().unwrap();
    assert!((100..1500).contains(&from), "resumed from {from}");
    assert_eq!(resumed["steps"], 1500);
    // The run's training time counts the killed call's time up to its checkpoint too.
    let (this_call, total) = (resumed["seconds"].as_f64().unwrap(), resumed["total_seconds"].as_f64().unwrap());
    assert!(total > this_call && this_call > 0.0, "total {total} s, this call {this_call} s");
    // Batches depend only on (seed, step) and the optimiser state is checkpointed, so the
    // resumed run ends bit-identical to the uninterrupted one.
    assert_same_weights(&straight, &killed, "checkpoints/step-000001500.safetensors");
    // The metrics log has no duplicated rows from the steps trained twice.
    let steps: Vec<u64> = std::fs::read_to_string(killed.join("metrics.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|r| r["split"] == "train")
        .map(|r| r["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, (1..=30).map(|k| 50 * k).collect::<Vec<u64>>());
}

#[test]
fn a_preset_with_eval_at_gives_learning_curves() {
    let tmp = TempDir::new("curves");
    let preset = tiny_preset(&tmp, 200);
    let text = std::fs::read_to_string(&preset).unwrap().replace("eval_episodes = 4\n", "eval_episodes = 4\neval_at = [100]\n");
    let preset = tmp.write("curves.toml", &text).display().to_string();
    let out = tmp.0.join("bench");
    let envs = "antmaze-medium-diverse-v0,random-antmaze-medium-v0@antmaze-medium-diverse-v0";
    json_free_run(&waymark(
        &tmp.0,
        &["bench", "--agents", "gcbc", "--envs", envs, "--seeds", "0", "--preset", &preset, "--out", out.to_str().unwrap()],
    ));
    let run = out.join("runs/gcbc__antmaze-medium-diverse-v0__seed0");
    // The curve's checkpoint is kept beside the last two; the run's recording has the curve.
    assert!(run.join("checkpoints/step-000000100.safetensors").exists());
    let curves = read_recording(&run.join("train.rrd")).unwrap();
    // One evaluation, and the two static rows that give so short a curve its markers.
    assert_eq!(curves["/curves/eval/success_rate"].rows, 1 + 2, "{:?}", curves.keys());
    // Both cells hold a curve: the own env's from training, the other env's from the kept checkpoint.
    for (cell, report) in [
        ("gcbc__antmaze-medium-diverse-v0__seed0", None),
        ("gcbc__random-antmaze-medium-v0@antmaze-medium-diverse-v0__seed0", Some("eval@random-antmaze-medium-v0.step100.json")),
    ] {
        let cell: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("cells").join(format!("{cell}.json"))).unwrap()).unwrap();
        assert_eq!(cell["curve"].as_array().unwrap().len(), 1, "{cell}");
        assert_eq!((cell["curve"][0]["steps"].as_u64(), cell["curve"][0]["episodes"].as_u64()), (Some(100), Some(4)), "{cell}");
        if let Some(report) = report {
            assert!(run.join(report).exists());
        }
    }
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(
        table.starts_with("| env | updates | gcbc |") && table.contains("| antmaze-medium-diverse-v0 | 100 |") && table.contains("| 200 (final) |"),
        "{table}"
    );
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).unwrap()).unwrap();
    assert_eq!(json["budgets"], serde_json::json!([100]));
    assert_eq!(json["entries"][0]["curve"][0]["n"], 1);
    // An eval_at past the budget is refused when the preset loads.
    let bad = tmp.write("bad.toml", &text.replace("eval_at = [100]", "eval_at = [100, 200]"));
    let err = stderr(&waymark(
        &tmp.0,
        &["train", "gcbc", "--env", "antmaze-medium-diverse-v0", "--preset", bad.to_str().unwrap(), "--out", tmp.0.join("bad").to_str().unwrap()],
    ));
    assert!(err.contains("eval_at"), "{err}");
}

/// Asserts that a command without `--json` succeeded.
fn json_free_run(out: &Output) {
    assert!(out.status.success(), "{}\n{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
}

#[test]
fn sharded_bench_skips_finished_cells_and_merges_the_table() {
    let tmp = TempDir::new("bench");
    let preset = tiny_preset(&tmp, 200);
    let out = tmp.0.join("bench");
    let out_s = out.to_str().unwrap();
    // GCBC on three seeds of one env, into `out`, with the extra arguments.
    let matrix = |out: &str, extra: &[&str]| -> Output {
        let base = ["bench", "--agents", "gcbc", "--envs", "antmaze-medium-diverse-v0", "--seeds", "0..3", "--preset", &preset, "--out", out];
        waymark(&tmp.0, &[&base[..], extra].concat())
    };
    let bench = |shard: &str| {
        let o = matrix(out_s, &["--shard", shard]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let first = bench("0/2");
    assert!(first.contains("2 of 3 cells in shard 0/2"), "{first}");
    assert!(first.contains("1 of 3 cells finished") || first.contains("2 of 3 cells finished"), "{first}");
    assert!(bench("0/2").contains("finished, skipped"));
    bench("1/2");
    let merged = waymark(&tmp.0, &["bench", "merge", out_s]);
    assert!(merged.status.success(), "{}", String::from_utf8_lossy(&merged.stderr));
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(table.contains("| antmaze-medium-diverse-v0 |") && table.contains("gcbc"), "{table}");
    assert!(table.contains("3/3 cells finished") && !table.contains("(2/3)"), "all three seeds are in: {table}");
    let csv = std::fs::read_to_string(out.join("table.csv")).unwrap();
    assert!(csv.lines().nth(1).unwrap().starts_with("antmaze-medium-diverse-v0,gcbc,3,"), "{csv}");
    // Each cell keeps its final evaluation's distance left, and the table its mean over seeds.
    assert!(table.contains("Mean distance (m) from the robot to the goal"), "{table}");
    let cell_file = out.join("cells/gcbc__antmaze-medium-diverse-v0__seed1.json");
    let cell: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&cell_file).unwrap()).unwrap();
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("runs/gcbc__antmaze-medium-diverse-v0__seed1/eval.json")).unwrap()).unwrap();
    assert_eq!(cell["mean_final_distance"], eval["mean_final_distance"]);
    // A cell from before distances were kept: the table has no final distance for gcbc (so no
    // distance table) until `merge --fill-distances` reads the cell's back from its run, the
    // very same number.
    let mut old = cell.clone();
    old.as_object_mut().unwrap().remove("mean_final_distance");
    std::fs::write(&cell_file, serde_json::to_string_pretty(&old).unwrap()).unwrap();
    assert!(waymark(&tmp.0, &["bench", "merge", out_s]).status.success());
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(!table.contains("Mean distance"), "{table}");
    let filled = waymark(&tmp.0, &["bench", "merge", out_s, "--fill-distances"]);
    assert!(String::from_utf8_lossy(&filled.stdout).contains("1 cell given the final distance"), "{}", String::from_utf8_lossy(&filled.stderr));
    let back: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&cell_file).unwrap()).unwrap();
    assert_eq!(back, cell);
    assert!(std::fs::read_to_string(out.join("table.md")).unwrap().contains("Mean distance (m)"));
    // `--jobs 2`: the same matrix as two child processes of one thread each, into one dir,
    // with the table written at the end; every run ends bit-identical to the sharded one.
    let jobs = tmp.0.join("bench-jobs");
    let o = matrix(jobs.to_str().unwrap(), &["--jobs", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("[job 0] bench: 2 of 3 cells in shard 0/2") && stdout.contains("[job 1] bench: 1 of 3 cells in shard 1/2"), "{stdout}");
    assert!(std::fs::read_to_string(jobs.join("table.md")).unwrap().contains("3/3 cells finished"));
    let last_checkpoint = |run: &std::path::Path| {
        let mut names: Vec<_> = std::fs::read_dir(run.join("checkpoints")).unwrap().map(|e| e.unwrap().path()).collect();
        names.sort();
        checkpoint::load(names.last().unwrap()).unwrap().0
    };
    for seed in 0..3 {
        let run = format!("runs/gcbc__antmaze-medium-diverse-v0__seed{seed}");
        let (a, b) = (last_checkpoint(&out.join(&run)), last_checkpoint(&jobs.join(&run)));
        assert_eq!(a.len(), b.len());
        for (name, tensor) in &a {
            let values = |t: &candle_core::Tensor| t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert_eq!(values(tensor), values(&b[name]), "seed {seed}: {name} differs between the sharded and the --jobs bench");
        }
    }
    let o = waymark(
        &tmp.0,
        &["bench", "--agents", "gcbc", "--envs", "antmaze-medium-diverse-v0", "--seeds", "0", "--preset", &preset, "--out", out_s, "--jobs", "0"],
    );
    assert!(stderr(&o).contains("--jobs 0"), "{}", stderr(&o));
    let o = waymark(
        &tmp.0,
        &[
            "bench",
            "--agents",
            "gcbc",
            "--envs",
            "antmaze-medium-diverse-v0",
            "--seeds",
            "0",
            "--preset",
            &preset,
            "--out",
            out_s,
            "--jobs",
            "100000",
        ],
    );
    assert!(stderr(&o).contains("from 1 to 256"), "{}", stderr(&o));
    // A typo in an agent's name leaves the out dir as it was: no plan.json of the bad matrix.
    let typo = tmp.0.join("typo");
    let o =
        waymark(&tmp.0, &["bench", "--agents", "gcbcc", "--envs", "antmaze-medium-diverse-v0", "--preset", &preset, "--out", typo.to_str().unwrap()]);
    assert!(stderr(&o).contains("unknown agent \"gcbcc\"") && !typo.join("plan.json").exists(), "{}", stderr(&o));

    // Another matrix in the same out dir is refused.
    let o =
        waymark(&tmp.0, &["bench", "--agents", "gcbc", "--envs", "antmaze-large-diverse-v0", "--seeds", "0", "--preset", &preset, "--out", out_s]);
    assert!(stderr(&o).contains("different"));

    // `EVAL@TRAIN`: the run trained for the diverse cell is evaluated again on the random tasks,
    // not trained twice, and the table has a row for each.
    let both = tmp.0.join("bench-random");
    let envs = "antmaze-medium-diverse-v0,random-antmaze-medium-v0@antmaze-medium-diverse-v0";
    let o = waymark(&tmp.0, &["bench", "--agents", "gcbc", "--envs", envs, "--seeds", "0", "--preset", &preset, "--out", both.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let runs: Vec<_> = std::fs::read_dir(both.join("runs")).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(runs, ["gcbc__antmaze-medium-diverse-v0__seed0"]);
    // Each evaluation keeps its own report in the run.
    for report in ["eval.json", "eval@random-antmaze-medium-v0.json"] {
        assert!(both.join("runs/gcbc__antmaze-medium-diverse-v0__seed0").join(report).exists(), "{report}");
    }
    let table = std::fs::read_to_string(both.join("table.md")).unwrap();
    assert!(table.contains("| random-antmaze-medium-v0@antmaze-medium-diverse-v0 |") && table.contains("2/2 cells finished"), "{table}");
    let cell: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(both.join("cells/gcbc__random-antmaze-medium-v0@antmaze-medium-diverse-v0__seed0.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(cell["per_task_success"].as_array().unwrap().len(), 4, "4 episodes over 4 of the 50 random pairs: {cell}");
    // The cell names the commit the binary was built from (the checkout's HEAD here).
    let head = Command::new("git").args(["rev-parse", "--short", "HEAD"]).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap();
    if head.status.success() {
        let head = String::from_utf8_lossy(&head.stdout).trim().to_string();
        assert!(cell["commit"].as_str().is_some_and(|c| c == head || c == format!("{head}-dirty")), "{} vs HEAD {head}", cell["commit"]);
    }
}

/// A U-shaped maze: S and G are 8 m apart with a wall between them, the path is 6 cells.
const U_MAZE: &str = "name = \"u\"\nepisode_steps = 300\neval_goal_in_play_goals = false\ngrid = \"\"\"\n#####\n#S..#\n###.#\n#G..#\n#####\n\"\"\"\n";

/// The U-maze file and 100 diverse PointMaze episodes of 300 steps on it, in `tmp`.
fn u_maze_data(tmp: &TempDir) -> (String, String) {
    let maze = tmp.write("u.toml", U_MAZE).display().to_string();
    let data = tmp.0.join("u.npz").display().to_string();
    json(&waymark(
        &tmp.0,
        &["--maze-file", &maze, "collect", "pointmaze-u-v0", "--kind", "diverse", "--episodes", "100", "--steps", "300", "--out", &data, "--json"],
    ));
    (maze, data)
}

#[test]
fn baselines_learn_to_reach_pointmaze_goals_from_many_starts() {
    // Trained on the U-maze's diverse data, evaluated on `random-pointmaze-u-v0`: 20 episodes
    // over 20 of its 50 fixed start/goal pairs (path of at least 3 cells), so no agent passes by
    // getting one turn right. Random actions reach 0/20. Measured at these 6000 steps: GCBC 19,
    // GCIQL 18, GCIVL 13, HIQL 14 and HIQL without representation 15 of 20
    // (docs/results/baselines.md). HGCBC reached 0/20 (1/20 at 20k steps) and is not asserted:
    // its behaviour-cloned high policy does not fit the 25-step offsets (validation NLL flat at
    // 3.9, std 1.7), see the same page.
    let tmp = TempDir::new("baselines-pointmaze");
    let (maze, data) = u_maze_data(&tmp);
    let (maze, data) = (maze.as_str(), data.as_str());
    let tasks = "random-pointmaze-u-v0";
    let random = json(&waymark(&tmp.0, &["--maze-file", maze, "rollout", tasks, "--policy", "random", "--episodes", "20", "--json"]));
    assert_eq!(random["success_rate"], 0.0);
    let preset = tmp.write(
        "u-preset.toml",
        "name = \"u\"\ndescription = \"test\"\ntrain_steps = 6000\nbatch_size = 256\nlog_every = 500\nvalidate_every = 2000\n\
         checkpoint_every = 6000\neval_episodes = 20\nactor_hidden = [64, 64]\nvalue_hidden = [64, 64]\n\n[dataset]\nepisodes = 100\nsteps = 300\n",
    );
    for agent in ["gcbc", "gciql", "gcivl", "hiql", "hiql-norep"] {
        let run = tmp.0.join(format!("run-{agent}"));
        let run_s = run.to_str().unwrap();
        json(&waymark(
            &tmp.0,
            &[
                "--maze-file",
                maze,
                "train",
                agent,
                "--env",
                "pointmaze-u-v0",
                "--dataset",
                data,
                "--preset",
                preset.to_str().unwrap(),
                "--out",
                run_s,
                "--json",
            ],
        ));
        let record = run.join("eval.rrd");
        let eval = json(&waymark(&tmp.0, &["--maze-file", maze, "eval", run_s, "--env", tasks, "--record", record.to_str().unwrap(), "--json"]));
        let rate = eval["success_rate"].as_f64().unwrap();
        assert!(rate >= 0.4, "{agent} reached {rate} of pointmaze goals");
        assert!(eval["mean_final_distance"].as_f64().unwrap() < 0.5 * eval["mean_start_distance"].as_f64().unwrap(), "{agent}");
        // Agents with a value function record it along every evaluated path; the hierarchical
        // ones their subgoal, HIQL's representation decoded to a place.
        let entities = read_recording(&record).unwrap();
        assert_eq!(entities.contains_key("/episodes/0/value"), agent != "gcbc", "{agent}: {:?}", entities.keys());
        assert_eq!(entities.contains_key("/episodes/0/subgoal"), agent.starts_with("hiql"), "{agent}: {:?}", entities.keys());
    }
}

#[test]
fn qphil_trains_plans_and_reaches_pointmaze_goals() {
    // QPHIL end to end on the U-maze: the tokenizer and planner fitted by `prepare`, the two
    // low-level policies by the batch updates, then Algorithm 1 in `waymark eval`, recorded.
    let tmp = TempDir::new("qphil-pointmaze");
    let (maze, data) = u_maze_data(&tmp);
    let (maze, data) = (maze.as_str(), data.as_str());
    let preset = tmp.write(
        "q-preset.toml",
        "name = \"q\"\ndescription = \"test\"\ntrain_steps = 3000\nbatch_size = 256\nlog_every = 500\nvalidate_every = 1000\n\
         checkpoint_every = 1000\neval_episodes = 20\nactor_hidden = [64, 64]\nvalue_hidden = [64, 64]\n\n[dataset]\nepisodes = 100\nsteps = 300\n\n\
         [agents.qphil]\ntokenizer = { codebook_size = 6, epochs = 20, batch_size = 4096 }\n\
         planner = { epochs = 60, epochs_stitched = 20, optimizer = { lr = 1e-3 }, transformer = { d_model = 32, heads = 2, feed_forward = 32, encoder_layers = 1, decoder_layers = 1 } }\n",
    );
    let run = tmp.0.join("run");
    let run_s = run.to_str().unwrap();
    let train = ["--maze-file", maze, "train", "qphil", "--env", "pointmaze-u-v0", "--dataset", data];
    let train = [&train[..], &["--preset", preset.to_str().unwrap(), "--out", run_s, "--json"]].concat();
    json(&waymark(&tmp.0, &train));
    let rows: Vec<serde_json::Value> =
        std::fs::read_to_string(run.join("metrics.jsonl")).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let stage =
        |split: &str, key: &str| -> Vec<f64> { rows.iter().filter(|r| r["split"] == split).map(|r| r["metrics"][key].as_f64().unwrap()).collect() };
    let tokenizer_loss = stage("prepare/tokenizer", "tokenizer/loss");
    assert!(tokenizer_loss.len() >= 10 && tokenizer_loss.last() < tokenizer_loss.first(), "{tokenizer_loss:?}");
    assert_eq!(stage("prepare/tokenizer", "tokenizer/codes_used").last(), Some(&6.0));
    let planner_loss = stage("prepare/planner", "planner/loss");
    assert!(planner_loss.last() < planner_loss.first(), "{planner_loss:?}");
    assert!(stage("prepare/sequences", "sequences/stitched")[0] > 0.0);
    // Both low-level learners train in the batch updates, and validate on the validation
    // data's own landmarks (relabelling them with the training rows' once gave 1000x the loss).
    let (train_value, val_value) = (stage("train", "landmark/value/loss"), stage("val", "landmark/value/loss"));
    assert!(!stage("train", "goal/actor/loss").is_empty());
    assert!(*val_value.last().unwrap() < 5.0 * train_value.last().unwrap() + 1.0, "{train_value:?} vs {val_value:?}");
    // Training again resumes from the last checkpoint: the fitted tokenizer and planner are
    // restored, not fitted again.
    let again = json(&waymark(&tmp.0, &train));
    assert_eq!(again["resumed_from"], 3000);
    let rows_after = std::fs::read_to_string(run.join("metrics.jsonl")).unwrap().lines().filter(|l| l.contains("prepare/")).count();
    assert_eq!(rows_after, rows.iter().filter(|r| r["split"].as_str().unwrap().starts_with("prepare/")).count());

    // Measured: 5/20 goals (random actions: 0/20), final distance 5.1 m from 8.8 m.
    let record = run.join("eval.rrd");
    let eval = json(&waymark(&tmp.0, &["--maze-file", maze, "eval", run_s, "--record", record.to_str().unwrap(), "--json"]));
    assert!(eval["success_rate"].as_f64().unwrap() >= 0.15, "{eval}");
    // Plans are sampled (temperature 0.9) from the evaluation's seeded RNG: the same again,
    // and without the maze file: run.json holds the env's whole spec, maze included.
    let again = json(&waymark(&tmp.0, &["eval", run_s, "--json"]));
    assert_eq!(again["mean_final_distance"], eval["mean_final_distance"]);
    // The appendix's closed loop on the same checkpoint, by overriding the inference settings;
    // misspelt fields and wrong types are refused with the field named.
    let set = |overrides: &[&str]| {
        let mut args = vec!["--maze-file", maze, "eval", run_s, "--episodes", "4", "--json"];
        args.extend(overrides.iter().flat_map(|o| ["--set", *o]));
        waymark(&tmp.0, &args)
    };
    let replan = json(&set(&["inference.replan=on_unplanned_landmark", "inference.plan_samples=4"]));
    assert_eq!(replan["overrides"].as_array().unwrap().len(), 2, "{replan}");
    // Its report goes beside the default one, not over it, and names the 4 episodes that
    // depart from the preset's 20.
    assert!(run.join("eval.set.e4.json").exists() && run.join("eval.json").exists());
    // Issue 20's inference changes, by name: resync after a drift, the nearest-to-goal fallback.
    let resync = json(&set(&["inference.replan=resync", "inference.fallback=nearest_goal", "inference.plan_samples=4"]));
    assert_eq!(resync["episodes"], 4, "{resync}");
    // Plans that take a step the data never takes are dropped: the restored agent reads the
    // run's dataset for the data's landmark changes, and says so when it is gone.
    let seen = json(&set(&["inference.seen_steps_only=true", "inference.plan_samples=4"]));
    assert_eq!(seen["episodes"], 4, "{seen}");
    let away = format!("{data}.away");
    std::fs::rename(data, &away).unwrap();
    let err = stderr(&set(&["inference.seen_steps_only=true", "inference.plan_samples=4"]));
    assert!(err.contains("loading") && err.contains(data), "{err}");
    std::fs::rename(&away, data).unwrap();
    assert!(
        stderr(&set(&["inference.replann=never"]))
            .contains("no field `replann` there; its fields are fallback, plan_samples, replan, seen_steps_only")
    );
    assert!(stderr(&set(&["inference.plan_samples=many"])).contains("plan_samples"));
    assert!(stderr(&set(&["type=hiql"])).contains("agent type"));
    // The report sums up the events of the failed and the successful episodes: every episode
    // planned once (open loop).
    let failed = &eval["failed"];
    assert_eq!(failed["episodes"].as_u64().unwrap() + eval["succeeded"]["episodes"].as_u64().unwrap(), 20);
    for outcome in [&eval["succeeded"], failed].into_iter().filter(|o| o["episodes"].as_u64() > Some(0)) {
        assert_eq!(outcome["events"]["plan"]["mean_per_episode"], 1.0, "{outcome}");
    }
    let entities = read_recording(&record).unwrap();
    for e in ["/landmarks/map", "/landmarks/centres", "/episodes/0/events", "/episodes/0/subgoal"] {
        assert!(entities.contains_key(e), "{e} missing from {:?}", entities.keys());
    }
    // Plans (and the landmarks reached along them) are drawn for the episodes that had one.
    for kind in ["plan", "reached"] {
        assert!(entities.keys().any(|k| k.starts_with("/episodes/") && k.ends_with(&format!("/{kind}"))), "no {kind}: {:?}", entities.keys());
    }
}

/// Sends `signal` to the process `pid`.
fn send(pid: u32, signal: i32) {
    // SAFETY: kill has no memory effects.
    assert_eq!(unsafe { libc::kill(pid as i32, signal) }, 0, "kill failed");
}

/// Waits until the run `dir` has logged its first training row, so a signal lands in training.
fn wait_for_training(dir: &std::path::Path) {
    let deadline = Instant::now() + Duration::from_secs(120);
    while !std::fs::read_to_string(dir.join("metrics.jsonl")).is_ok_and(|m| m.contains("\"split\":\"train\"")) {
        assert!(Instant::now() < deadline, "{} logged no training row", dir.display());
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[test]
fn a_schedulers_signal_stops_training_at_a_checkpoint_that_resumes_bit_identically() {
    let tmp = TempDir::new("signal");
    let preset = tiny_preset(&tmp, 1500);
    let args = |out: &str| -> Vec<String> {
        ["train", "gcbc", "--env", "antmaze-medium-diverse-v0", "--preset", &preset, "--out", out, "--json"].map(String::from).to_vec()
    };
    let straight = tmp.0.join("straight");
    json(&waymark(&tmp.0, &args(straight.to_str().unwrap()).iter().map(String::as_str).collect::<Vec<_>>()));

    // Slurm's time limit: SIGTERM. The run checkpoints the step it is at and exits with 75.
    let stopped = tmp.0.join("stopped");
    let child = Command::new(env!("CARGO_BIN_EXE_waymark"))
        .env("WAYMARK_DATA", &tmp.0)
        .args(args(stopped.to_str().unwrap()))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_training(&stopped);
    send(child.id(), libc::SIGTERM);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(75), "{err}");
    let step: u64 = err.split("stopped by SIGTERM after ").nth(1).and_then(|r| r.split(' ').next()).and_then(|s| s.parse().ok()).expect(&err);
    assert!((50..1500).contains(&step), "{err}");
    assert!(stopped.join(format!("checkpoints/step-{step:09}.safetensors")).exists(), "no checkpoint at step {step}");
    let resumed = json(&waymark(&tmp.0, &args(stopped.to_str().unwrap()).iter().map(String::as_str).collect::<Vec<_>>()));
    assert_eq!(resumed["resumed_from"].as_u64(), Some(step));
    assert_same_weights(&straight, &stopped, "checkpoints/step-000001500.safetensors");

    // Preemption's warning, SIGUSR1, to a bench running two jobs: it reaches both, each
    // checkpoints, and the rerun finishes the table.
    let bench = tmp.0.join("bench");
    let bench_args = ["bench", "--agents", "gcbc", "--envs", "antmaze-medium-diverse-v0", "--seeds", "0..2", "--preset", &preset, "--jobs", "2"];
    let child = Command::new(env!("CARGO_BIN_EXE_waymark"))
        .env("WAYMARK_DATA", &tmp.0)
        .args(bench_args)
        .arg("--out")
        .arg(&bench)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    for seed in 0..2 {
        wait_for_training(&bench.join(format!("runs/gcbc__antmaze-medium-diverse-v0__seed{seed}")));
    }
    send(child.id(), libc::SIGUSR1);
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(75), "{err}");
    assert_eq!(err.matches("stopped by SIGUSR1 after").count(), 2, "both jobs checkpointed: {err}");
    let rerun = waymark(&tmp.0, &[&bench_args[..], &["--out", bench.to_str().unwrap()]].concat());
    assert!(rerun.status.success(), "{}", String::from_utf8_lossy(&rerun.stderr));
    assert!(std::fs::read_to_string(bench.join("table.md")).unwrap().contains("2/2 cells finished"));
}

#[test]
fn bench_prepare_writes_a_job_array_that_runs_and_status_counts_its_cells() {
    let tmp = TempDir::new("prepare");
    let preset = tiny_preset(&tmp, 200);
    let out = tmp.0.join("bench");
    let out_s = out.to_str().unwrap();
    let envs = "pointmaze-medium-navigate-v0,random-pointmaze-medium-v0@pointmaze-medium-navigate-v0";
    let plan = ["--agents", "gcbc,gcivl", "--envs", envs, "--seeds", "0..2", "--preset", &preset, "--out", out_s];
    let prepared = waymark(&tmp.0, &[&["bench", "prepare"][..], &plan, &["--cpus-per-task", "1", "--time", "0:30:00"]].concat());
    let said = String::from_utf8_lossy(&prepared.stdout);
    assert!(prepared.status.success() && said.contains("4 runs of 8 cells"), "{said}{}", String::from_utf8_lossy(&prepared.stderr));
    let script = std::fs::read_to_string(out.join("bench.sbatch")).unwrap();
    for line in ["#SBATCH --array=0-3", "#SBATCH --cpus-per-task=1", "#SBATCH --time=0:30:00", "#SBATCH --signal=USR1@120", "#SBATCH --chdir="] {
        assert!(script.contains(line), "{line} missing:\n{script}");
    }
    // The dataset is collected once, here, not by each task.
    let datasets = tmp.0.join("datasets/pointmaze-medium-navigate-v0");
    assert_eq!(std::fs::read_dir(&datasets).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().ends_with("-val.npz")).count(), 1);
    // Array task 0 of 4, as Slurm starts it: the script runs shard 0/4 into the out dir.
    run_array_task(&out.join("bench.sbatch"), &tmp.0, 0, 4);
    // Another run trained but not yet evaluated counts as started, with its checkpoint.
    let run = out.join("runs/gcivl__pointmaze-medium-navigate-v0__seed1");
    json(&waymark(
        &tmp.0,
        &["train", "gcivl", "--env", "pointmaze-medium-navigate-v0", "--preset", &preset, "--seed", "1", "--out", run.to_str().unwrap(), "--json"],
    ));
    let status = json(&waymark(&tmp.0, &["bench", "status", out_s, "--shards", "4", "--json"]));
    let counts: Vec<(u64, u64, u64)> = status["shards"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["done"].as_u64().unwrap(), s["started"].as_u64().unwrap(), s["missing"].as_u64().unwrap()))
        .collect();
    assert_eq!(counts, [(2, 0, 0), (0, 0, 2), (0, 0, 2), (0, 2, 0)], "{status}");
    let started: Vec<&serde_json::Value> = status["cells"].as_array().unwrap().iter().filter(|c| c["state"] == "started").collect();
    assert!(started.iter().all(|c| c["checkpoint_step"] == 200 && c["cell"]["agent"] == "gcivl"), "{started:?}");
    // Its training is done: the last logged update is the preset's last, nothing of it left.
    let progress = &started[0]["progress"];
    assert!(progress["step"] == 200 && progress["train_steps"] == 200 && progress["seconds_left"] == 0.0, "{progress}");
    assert!(progress["steps_per_second"].as_f64().unwrap() > 0.0, "{progress}");
    let text = String::from_utf8_lossy(&waymark(&tmp.0, &["bench", "status", out_s]).stdout).into_owned();
    assert!(text.contains("2 cells done, 2 started, 4 missing of 8"), "{text}");
    assert!(text.contains("(shard 3): trained all 200 updates, evaluation left; checkpoint at step 200"), "{text}");
    // Midway (its log cut back to update 100): the rest at the last interval's speed.
    let metrics = run.join("metrics.jsonl");
    let rows = std::fs::read_to_string(&metrics).unwrap();
    let kept: String = rows
        .lines()
        .filter(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["step"].as_u64().unwrap() <= 100)
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&metrics, kept).unwrap();
    let status = json(&waymark(&tmp.0, &["bench", "status", out_s, "--shards", "4", "--json"]));
    let progress = &status["cells"].as_array().unwrap().iter().find(|c| c["state"] == "started").unwrap()["progress"];
    let speed = progress["steps_per_second"].as_f64().unwrap();
    assert!(progress["step"] == 100 && (progress["seconds_left"].as_f64().unwrap() - 100.0 / speed).abs() < 1e-9, "{progress}");
    let text = String::from_utf8_lossy(&waymark(&tmp.0, &["bench", "status", out_s]).stdout).into_owned();
    assert!(
        text.contains(&format!("(shard 3): update 100 of 200 (50%) at {speed:.0} steps/s, 0 min {} s of training left;", (100.0 / speed) as u64)),
        "{text}"
    );
    // Each shard names the runs it trains, so one run can be started by its shard.
    assert!(text.contains("shard 1/4: 0 done, 0 started, 2 missing: gcbc__pointmaze-medium-navigate-v0__seed1\n"), "{text}");
    assert_eq!(status["shards"][3]["runs"], serde_json::json!(["gcivl__pointmaze-medium-navigate-v0__seed1"]), "{status}");
}

#[test]
fn bench_set_changes_every_agent_and_a_list_sweeps_in_columns_of_its_own() {
    let tmp = TempDir::new("sweep");
    let preset = tiny_preset(&tmp, 100);
    let out = tmp.0.join("bench");
    let out_s = out.to_str().unwrap();
    let plan = ["--agents", "gcbc", "--envs", "pointmaze-medium-navigate-v0", "--seeds", "0", "--preset", &preset, "--out", out_s];
    let sets = ["--set", "optimizer.lr=0.001,0.0001", "--set", "actor.hidden=[16,16]"];
    // Two jobs: the children get the settings on their command line.
    json_free_run(&waymark(&tmp.0, &[&["bench"][..], &plan, &sets, &["--jobs", "2"]].concat()));
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(table.starts_with("| env | gcbc[optimizer.lr=0.001] | gcbc[optimizer.lr=0.0001] |") && table.contains("2/2 cells finished"), "{table}");
    for lr in [0.001, 0.0001] {
        let cell: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(out.join("cells").join(format!("gcbc%5Boptimizer.lr%3D{lr}%5D__pointmaze-medium-navigate-v0__seed0.json")))
                .unwrap(),
        )
        .unwrap();
        let run: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(Path::new(cell["run_dir"].as_str().unwrap()).join("run.json")).unwrap()).unwrap();
        assert_eq!(run["agent"]["optimizer"]["lr"], serde_json::json!(lr), "{run}");
        assert_eq!(run["agent"]["actor"]["hidden"], serde_json::json!([16, 16]), "{run}");
    }
    // The settings are part of the plan: another value into the same out dir is refused.
    let other = waymark(&tmp.0, &[&["bench"][..], &plan, &["--set", "optimizer.lr=0.01,0.0001"]].concat());
    assert!(stderr(&other).contains("--set optimizer.lr=0.01,0.0001 vs optimizer.lr=0.001,0.0001"), "{}", stderr(&other));
    // A field the agent lacks fails before anything is written; so does a value no column can show.
    let typo = tmp.0.join("typo");
    let err = stderr(&waymark(
        &tmp.0,
        &[
            "bench",
            "--agents",
            "gcbc",
            "--envs",
            "pointmaze-medium-navigate-v0",
            "--preset",
            &preset,
            "--out",
            typo.to_str().unwrap(),
            "--set",
            "optimizer.lrr=1,2",
        ],
    ));
    assert!(err.contains("no field `lrr`") && !typo.exists(), "{err}");
    let err = stderr(&waymark(&tmp.0, &[&["bench"][..], &plan, &["--set", "optimizer.lr=1|2"]].concat()));
    assert!(err.contains("cannot show"), "{err}");
    // The job array runs the same columns.
    let array = tmp.0.join("array");
    let prepared = waymark(
        &tmp.0,
        &[
            "bench",
            "prepare",
            "--agents",
            "gcbc",
            "--envs",
            "pointmaze-medium-navigate-v0",
            "--seeds",
            "0",
            "--preset",
            &preset,
            "--out",
            array.to_str().unwrap(),
            "--set",
            "optimizer.lr=0.001,0.0001",
        ],
    );
    assert!(String::from_utf8_lossy(&prepared.stdout).contains("2 runs of 2 cells"), "{}", stderr(&prepared));
    assert!(std::fs::read_to_string(array.join("bench.sbatch")).unwrap().contains("--set optimizer.lr=0.001,0.0001"));
    // Array task 1 of 2, as Slurm starts it, trains the second column.
    run_array_task(&array.join("bench.sbatch"), &tmp.0, 1, 2);
    let cells: Vec<String> = std::fs::read_dir(array.join("cells")).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(cells, ["gcbc%5Boptimizer.lr%3D0.0001%5D__pointmaze-medium-navigate-v0__seed0.json"]);
}

/// Runs task `task` of a `count`-task job array's script as Slurm starts it (the array's
/// environment variables set, data cache in `data_dir`) and checks that it succeeded.
fn run_array_task(script: &Path, data_dir: &Path, task: usize, count: usize) {
    let (task, count) = (task.to_string(), count.to_string());
    let out = Command::new("bash")
        .arg(script)
        .env("WAYMARK_DATA", data_dir)
        .envs([("SLURM_ARRAY_TASK_ID", task.as_str()), ("SLURM_ARRAY_TASK_MIN", "0"), ("SLURM_ARRAY_TASK_COUNT", count.as_str())])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}
