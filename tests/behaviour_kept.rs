//! What the code promises to keep across refactors: runs written by an earlier build load and
//! evaluate to the numbers that build reported, training from the same seed gives the same
//! tensors bit for bit, and every committed results table is what its cells say.
//!
//! `tests/fixtures/runs-before-layers/` holds five smoke runs (GCBC, GCIVL, GCIQL, HIQL, QPHIL on
//! `pointmaze-medium-navigate-v0`, seed 0) trained and evaluated by the binary of commit e47dbed,
//! before the harness moved into the library and the agents' losses were split per network
//! (issue 21): `run.json`, the final checkpoint and the `eval.json` that build wrote.

mod common;

use std::path::{Path, PathBuf};

use common::{TempDir, json, waymark};
use waymark::matrix::{Table, load_table};

const AGENTS: [&str; 5] = ["gcbc", "gcivl", "gciql", "hiql", "qphil"];
const FIXTURE_STEP: &str = "step-000000300.safetensors";

fn fixture(agent: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/runs-before-layers").join(agent)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn runs_of_an_earlier_build_evaluate_to_the_same_numbers() {
    let tmp = TempDir::new("kept-eval");
    for agent in AGENTS {
        let run = tmp.0.join(agent);
        copy_dir(&fixture(agent), &run);
        let before: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(fixture(agent).join("eval.json")).unwrap()).unwrap();
        let now = json(&waymark(&tmp.0, &["eval", run.to_str().unwrap(), "--json"]));
        for field in ["checkpoint_step", "episodes", "successes", "per_task_success", "mean_start_distance", "mean_final_distance"] {
            assert_eq!(now[field], before[field], "{agent}: {field} changed");
        }
        assert_eq!(now["failed"]["events"], before["failed"]["events"], "{agent}: the failed episodes' events changed");
    }
}

#[test]
fn training_from_the_same_seed_gives_the_earlier_builds_tensors() {
    let tmp = TempDir::new("kept-train");
    for agent in AGENTS {
        let run = tmp.0.join(agent);
        json(&waymark(
            &tmp.0,
            &["train", agent, "--env", "pointmaze-medium-navigate-v0", "--preset", "smoke", "--seed", "0", "--out", run.to_str().unwrap(), "--json"],
        ));
        let (before, _) = waymark_learn::nn::checkpoint::load(&fixture(agent).join("checkpoints").join(FIXTURE_STEP)).unwrap();
        let (now, _) = waymark_learn::nn::checkpoint::load(&run.join("checkpoints").join(FIXTURE_STEP)).unwrap();
        let mut names: Vec<&String> = before.keys().collect();
        names.sort();
        assert_eq!(
            names,
            {
                let mut n: Vec<&String> = now.keys().collect();
                n.sort();
                n
            },
            "{agent}: the checkpoint's tensors changed names"
        );
        for name in names {
            let bits = |t: &candle_core::Tensor| {
                t.flatten_all()
                    .unwrap()
                    .to_dtype(candle_core::DType::F32)
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<u32>>()
            };
            assert_eq!(bits(&before[name]), bits(&now[name]), "{agent}: tensor {name} differs from the earlier build's");
        }
    }
}

#[test]
fn committed_tables_are_what_their_cells_say() {
    let results = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/results");
    let mut checked = 0;
    for entry in std::fs::read_dir(&results).unwrap() {
        let dir = entry.unwrap().path();
        if !dir.join("plan.json").exists() {
            continue;
        }
        let committed: Table = serde_json::from_str(&std::fs::read_to_string(dir.join("table.json")).unwrap()).unwrap();
        assert_eq!(load_table(&dir).unwrap(), committed, "{}: the table no longer follows from its cells", dir.display());
        checked += 1;
    }
    assert!(checked >= 4, "found {checked} committed bench dirs");
}

/// The committed presets load, and one built on another (`base`) keeps every setting of its
/// base that it does not state: the runs of its tables ran with what `presets show` prints.
#[test]
fn committed_presets_load_and_variants_change_only_what_they_state() {
    let presets = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/results/presets");
    let mut variants = 0;
    for entry in std::fs::read_dir(&presets).unwrap() {
        let path = entry.unwrap().path();
        let preset = waymark_learn::Preset::load(path.to_str().unwrap()).unwrap();
        let own: toml::Table = toml::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let Some(base) = own.get("base").and_then(toml::Value::as_str) else { continue };
        let base = waymark_learn::Preset::load(presets.join(base).to_str().unwrap()).unwrap();
        let (preset, base) = (serde_json::to_value(&preset).unwrap(), serde_json::to_value(&base).unwrap());
        for (key, value) in base.as_object().unwrap() {
            if !own.contains_key(key) {
                assert_eq!(&preset[key], value, "{}: `{key}` is not its base's", path.display());
            }
        }
        variants += 1;
    }
    assert!(variants >= 4, "found {variants} presets with a base");
}
