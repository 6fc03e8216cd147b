//! `waymark collect` and `waymark dataset inspect|validate` end to end, through the built binary.

mod common;
use common::{TempDir, json, stderr, waymark};

use std::path::Path;

use waymark::record::{read_layout, read_recording};

const SMALL: [&str; 4] = ["--episodes", "4", "--steps", "100"];

#[test]
fn collect_caches_inspects_records_and_validates() {
    let tmp = TempDir::new("collect");
    let collect = |extra: &[&str]| {
        let mut args = vec!["collect", "antmaze-medium-play-v0", "--json"];
        args.extend_from_slice(&SMALL);
        args.extend_from_slice(extra);
        json(&waymark(&tmp.0, &args))
    };
    let first = collect(&[]);
    assert_eq!(first["reused"], false);
    assert_eq!(first["transitions"], 400);
    let path = first["path"].as_str().unwrap().to_owned();
    assert!(path.starts_with(tmp.0.to_str().unwrap()), "{path} is in the cache");
    assert!(Path::new(first["val_path"].as_str().unwrap()).exists());
    assert_eq!(collect(&[])["reused"], true);
    let again = collect(&["--force"]);
    assert_eq!(again["reused"], false);

    let rrd = tmp.0.join("d.rrd");
    let summary = json(&waymark(&tmp.0, &["dataset", "inspect", &path, "--json", "--record", rrd.to_str().unwrap()]));
    assert_eq!(summary["rows"], 404);
    assert_eq!(summary["trajectories"], 4);
    assert_eq!(summary["metadata"]["env_id"], "antmaze-medium-play-v0");
    assert_eq!(summary["coverage"]["rows_outside"], 0);
    assert!(summary["coverage"]["visited_cells"].as_u64().unwrap() >= 4);
    let entities = read_recording(&rrd).unwrap();
    for e in ["/maze/grid", "/dataset/paths", "/dataset/coverage"] {
        assert!(entities.contains_key(e), "{e} missing: {:?}", entities.keys());
    }
    assert_eq!(read_layout(&rrd).unwrap().views_showing("/dataset/**").count(), 1, "the coverage map");
    let text = waymark(&tmp.0, &["dataset", "inspect", &path]);
    assert!(String::from_utf8_lossy(&text.stdout).contains("free cells visited"));

    let report = json(&waymark(&tmp.0, &["dataset", "validate", &path, "--json"]));
    assert_eq!(report["passed"], true, "{report}");
    assert!(report["checks"].as_array().unwrap().iter().any(|c| c["name"] == "physics replays the data"));

    // Ant data judged against the point-mass env: it does not fit, and both commands say so.
    let e = stderr(&waymark(&tmp.0, &["dataset", "validate", &path, "--env", "pointmaze-medium-v0"]));
    assert!(e.contains("checks failed"), "{e}");
    let e = stderr(&waymark(&tmp.0, &["dataset", "inspect", &path, "--env", "pointmaze-medium-v0"]));
    assert!(e.contains("was collected with the ant") && e.contains("not the point"), "{e}");
}

#[test]
fn bad_files_and_arguments_are_clear_errors() {
    let tmp = TempDir::new("bad-datasets");
    let e = stderr(&waymark(&tmp.0, &["collect", "antmaze-medium-play-v0", "--kind", "diverse"]));
    assert!(e.contains("bound to play data"), "{e}");
    let e = stderr(&waymark(&tmp.0, &["collect", "antmaze-medium-v0"]));
    assert!(e.contains("--kind"), "{e}");
    // Values out of bounds, negative ones included (read as values, not as flags).
    let bad = tmp.0.join("bad.npz");
    let collect =
        |extra: &[&str]| stderr(&waymark(&tmp.0, &[&["collect", "pointmaze-medium-navigate-v0", "--out", bad.to_str().unwrap()], extra].concat()));
    assert!(collect(&["--noise", "-1"]).contains("action noise must be a number from 0 to 2"));
    assert!(collect(&["--episodes", "100000000"]).contains("at most 20000000"));
    assert!(stderr(&waymark(&tmp.0, &["rollout", "pointmaze-medium-v0", "--episodes", "0"])).contains("between 1 and 100000"));
    assert!(
        stderr(&waymark(&tmp.0, &["train", "gcbc", "--env", "pointmaze-medium-navigate-v0", "--seed", "-1", "--out", "x"]))
            .contains("invalid value '-1'")
    );
    assert!(!bad.exists());

    let out = tmp.0.join("p.npz");
    let mut args = vec!["collect", "pointmaze-medium-v0", "--kind", "diverse", "--out", out.to_str().unwrap(), "--json"];
    args.extend_from_slice(&SMALL);
    json(&waymark(&tmp.0, &args));
    let bytes = std::fs::read(&out).unwrap();
    let truncated = tmp.0.join("truncated.npz");
    std::fs::write(&truncated, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let e = stderr(&waymark(&tmp.0, &["dataset", "inspect", truncated.to_str().unwrap()]));
    assert!(e.contains("truncated.npz") && e.contains("not a complete .npz"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    let text = tmp.write("notes.txt", "hello");
    let e = stderr(&waymark(&tmp.0, &["dataset", "validate", text.to_str().unwrap()]));
    assert!(e.contains("unknown extension"), "{e}");
    let e = stderr(&waymark(&tmp.0, &["dataset", "inspect", "missing.npz"]));
    assert!(e.contains("missing.npz") && e.contains("cannot be opened"), "{e}");
}
