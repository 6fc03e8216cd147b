//! `waymark report` opened in a real browser: a small bench (2 agents x 1 env x 2 seeds, with a
//! learning-curve point) is turned into `report.html`, headless Chromium (Debian's `chromium`,
//! installed by `scripts/setup-system.sh`) loads it from `file://`, and the DOM it rendered must
//! hold every chart: a bar per agent and env, a dot per seed, a loss curve per run, the
//! dataset's cells and the kept evaluation episodes; its screenshot and the `--png` charts must
//! not be blank.

mod common;
use common::{TempDir, json, stderr, waymark};

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

use resvg::tiny_skia::Pixmap;

/// The browser: `WAYMARK_CHROMIUM`, else `chromium` on the PATH (what the setup installs).
fn chromium() -> PathBuf {
    if let Some(path) = std::env::var_os("WAYMARK_CHROMIUM") {
        return PathBuf::from(path);
    }
    let found = std::env::var_os("PATH").and_then(|paths| std::env::split_paths(&paths).map(|d| d.join("chromium")).find(|p| p.is_file()));
    found.expect("no chromium on the PATH: `make setup` (scripts/setup-system.sh) installs Debian's chromium")
}

/// Headless Chromium as the workplace runs it: no sandbox (root), no GPU, nothing that reaches
/// for the network, a fresh profile; `args` say what to do with `page`.
fn headless(tmp: &Path, page: &Path, args: &[&str]) -> std::process::Output {
    let profile = tmp.join(format!("chromium-profile-{}", args.len()));
    let out = Command::new(chromium())
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking"])
        .args(["--disable-component-update", "--disable-sync", "--hide-scrollbars"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .args(args)
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("start chromium");
    assert!(out.status.success(), "chromium failed: {}", String::from_utf8_lossy(&out.stderr));
    out
}

/// The values of `attr` on the elements of the DOM whose class list is exactly `class`.
fn attribute_values(dom: &str, class: &str, attr: &str) -> Vec<String> {
    let marker = format!("class=\"{class}\"");
    dom.match_indices(&marker)
        .map(|(at, _)| {
            // The element's own tag: from the last '<' before the class to the next '>'.
            let start = dom[..at].rfind('<').unwrap();
            let end = at + dom[at..].find('>').unwrap();
            let tag = &dom[start..end];
            let key = format!("{attr}=\"");
            tag.find(&key).map(|k| tag[k + key.len()..].split('"').next().unwrap().to_string()).unwrap_or_default()
        })
        .collect()
}

fn count(dom: &str, class: &str) -> usize {
    dom.matches(&format!("class=\"{class}\"")).count()
}

/// Distinct colours of a PNG: a blank image has one or two.
fn colours(png: &Path) -> usize {
    let pixmap = Pixmap::load_png(png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
    pixmap.pixels().iter().map(|p| (p.red(), p.green(), p.blue())).collect::<BTreeSet<_>>().len()
}

#[test]
fn a_bench_report_renders_every_chart_in_a_real_browser() {
    let tmp = TempDir::new("report");
    let text = "name = \"tiny\"\ndescription = \"tests\"\ntrain_steps = 200\nbatch_size = 64\nlog_every = 50\n\
                validate_every = 100\ncheckpoint_every = 100\neval_episodes = 6\neval_at = [100]\nactor_hidden = [32, 32]\n\
                value_hidden = [32, 32]\n\n[dataset]\nepisodes = 6\nsteps = 200\n";
    let preset = tmp.write("tiny.toml", text).display().to_string();
    let bench = tmp.0.join("bench");
    let env = "pointmaze-medium-navigate-v0";
    let bench_s = bench.to_str().unwrap();
    let out = waymark(&tmp.0, &["bench", "--agents", "gcbc,gcivl", "--envs", env, "--seeds", "0..2", "--preset", &preset, "--out", bench_s]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let png_dir = tmp.0.join("png");
    let written = json(&waymark(&tmp.0, &["report", bench_s, "--png", png_dir.to_str().unwrap(), "--json"]));
    let page = bench.join("report.html");
    assert_eq!(PathBuf::from(written["html"].as_str().unwrap()), page);
    assert_eq!(written["notes"], serde_json::json!([]), "every part is on this machine");

    let dom = String::from_utf8(headless(&tmp.0, &page, &["--dump-dom"]).stdout).unwrap();
    assert!(dom.contains("<h1>waymark report:"), "{dom}");
    // One bar per agent and env, one dot per seed, one IQM per agent.
    let bars = attribute_values(&dom, "bar", "data-agent");
    assert_eq!(bars, ["gcbc", "gcivl"], "bars");
    assert_eq!(count(&dom, "seed"), 4, "a dot per seed");
    assert_eq!(attribute_values(&dom, "iqm", "data-agent"), ["gcbc", "gcivl"]);
    // The learning curve (eval_at 100 and the final 200) of each agent.
    assert_eq!(attribute_values(&dom, "success-curve", "data-agent"), ["gcbc", "gcivl"]);
    // Loss curves: every run has one in every chart of its agent's losses.
    let runs: BTreeSet<String> = attribute_values(&dom, "run-curve", "data-run").into_iter().collect();
    let expected: BTreeSet<String> = ["gcbc", "gcivl"].iter().flat_map(|a| (0..2).map(move |s| format!("{a}__{env}__seed{s}"))).collect();
    assert_eq!(runs, expected, "one curve per run");
    let losses = dom.matches("class=\"chart loss-curves\"").count();
    assert_eq!(count(&dom, "mean-curve"), losses, "a mean over the two seeds in every loss chart");
    assert!(losses >= 3, "gcbc's actor loss, gcivl's value and actor losses: {losses}");
    // The dataset over the medium maze (26 free cells), and each cell's kept episodes.
    assert_eq!(count(&dom, "cell"), 26);
    assert_eq!(count(&dom, "path"), 2 * 6, "the first seed's six episodes per agent");
    assert!(dom.contains("<table class=\"results\">") && dom.contains("<th>pointmaze-medium-navigate-v0</th>"));
    assert!(dom.contains("<h3>Distance left to the goal</h3>"), "the cells keep their final distances");
    // The whole page as a picture (looked at by hand: the README's report section), and every chart as a
    // PNG, none blank.
    let shot = tmp.0.join("report.png");
    headless(&tmp.0, &page, &["--window-size=1400,3000", &format!("--screenshot={}", shot.display())]);
    assert!(colours(&shot) > 50, "the screenshot is blank");
    let pngs = written["png"].as_array().unwrap();
    assert_eq!(pngs.len(), written["charts"].as_array().unwrap().len());
    for png in pngs {
        let png = PathBuf::from(png.as_str().unwrap());
        assert!(colours(&png) > 8, "{} is blank", png.display());
    }

    // One run has a report of its own; a directory that is neither is a clear error.
    let run = bench.join(format!("runs/gcbc__{env}__seed0"));
    let single = json(&waymark(&tmp.0, &["report", run.to_str().unwrap(), "--json"]));
    assert!(single["charts"].as_array().unwrap().iter().any(|c| c == "paths-pointmaze-medium-navigate-v0-gcbc"), "{single}");
    let err = stderr(&waymark(&tmp.0, &["report", tmp.0.to_str().unwrap()]));
    assert!(err.contains("neither a bench directory"), "{err}");
    // Several directories make one page, each chart named after its directory.
    let err = stderr(&waymark(&tmp.0, &["report", bench_s, run.to_str().unwrap()]));
    assert!(err.contains("needs --out"), "{err}");
    let both = tmp.0.join("both.html");
    let joint = json(&waymark(&tmp.0, &["report", bench_s, run.to_str().unwrap(), "--out", both.to_str().unwrap(), "--json"]));
    let names: Vec<&str> = joint["charts"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    assert!(names.contains(&"bench-aggregate-iqm") && names.contains(&"gcbc__pointmaze-medium-navigate-v0__seed0-aggregate-iqm"), "{names:?}");
    let html = std::fs::read_to_string(&both).unwrap();
    assert_eq!(html.matches("<section class=\"report\">").count(), 2);

    // Damaged cell files: a report or a clear error naming the file, never a crash.
    let cell = bench.join(format!("cells/gcivl__{env}__seed1.json"));
    let original = std::fs::read(&cell).unwrap();
    let mut refused = 0;
    for (k, bytes) in waymark_base::rng::mutations(&original, 30, 5).into_iter().enumerate() {
        std::fs::write(&cell, &bytes).unwrap();
        let out = waymark(&tmp.0, &["report", bench_s]);
        let err = String::from_utf8_lossy(&out.stderr);
        match out.status.code() {
            Some(0) => {}
            Some(1) => {
                assert!(err.starts_with("error: ") && err.contains("gcivl__"), "copy {k}: {err}");
                refused += 1;
            }
            other => panic!("copy {k} ended with {other:?}: {err}"),
        }
    }
    assert!(refused > 10, "{refused}");
}
