//! `waymark envs` and `waymark maze` as a user runs them: the built binary, its exit code, and its
//! `--json` output parsed with serde_json.

mod common;
use common::TempDir;

use std::path::Path;
use std::process::{Command, Output};

use serde_json::Value;

const BUILTIN_MAZES: [&str; 4] = ["medium", "large", "ultra", "extreme"];
const FAMILIES: [&str; 8] =
    ["antmaze", "antmaze-play", "antmaze-diverse", "antmaze-navigate", "random-antmaze", "pointmaze", "pointmaze-navigate", "random-pointmaze"];

/// The binary with `args`, without any `WAYMARK_MAZES` the test runner may have.
fn waymark(args: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_waymark"));
    command.args(args).env_remove("WAYMARK_MAZES");
    command
}

fn run(command: &mut Command) -> Output {
    command.output().expect("the waymark binary runs")
}

/// Runs a command that must succeed and returns its stdout as one JSON document.
fn json_of(command: &mut Command) -> Value {
    let output = run(command);
    assert!(output.status.success(), "{:?} failed: {}", command, String::from_utf8_lossy(&output.stderr));
    serde_json::from_slice(&output.stdout).expect("stdout is one JSON document")
}

fn maze_text(name: &str) -> String {
    format!("name = \"{name}\"\ngrid = \"\"\"\n######\n#S...#\n#.##G#\n######\n\"\"\"\n")
}

/// Line 5, column 3 holds the unknown cell 'x'.
const MALFORMED_MAZE: &str = "name = \"broken\"\ngrid = \"\"\"\n#####\n#S.G#\n#.x.#\n#####\n\"\"\"\n";

fn listed_ids(list: &Value) -> Vec<&str> {
    list.as_array().expect("an array").iter().map(|row| row["id"].as_str().expect("an id")).collect()
}

fn path_str(path: &Path) -> &str {
    path.to_str().expect("temp paths are UTF-8")
}

#[test]
fn envs_list_has_every_family_of_every_builtin_maze() {
    let list = json_of(&mut waymark(&["envs", "list", "--json"]));
    let rows = list.as_array().unwrap();
    assert_eq!(rows.len(), BUILTIN_MAZES.len() * FAMILIES.len());
    for maze in BUILTIN_MAZES {
        for family in FAMILIES {
            let row = rows.iter().find(|r| r["maze"] == maze && r["family"] == family).unwrap_or_else(|| panic!("no {family} env for {maze}"));
            assert!(row["file"].is_null());
            let robot = if family.contains("pointmaze") { "point" } else { "ant" };
            assert_eq!(row["robot"], robot);
        }
    }
    let ids = listed_ids(&list);
    for id in ["antmaze-medium-v0", "antmaze-large-play-v0", "antmaze-ultra-diverse-v0", "random-antmaze-extreme-v0"] {
        assert!(ids.contains(&id), "{id}");
    }
    let play = rows.iter().find(|r| r["id"] == "antmaze-medium-play-v0").unwrap();
    assert_eq!(play["dataset"], "play");
    let navigate = rows.iter().find(|r| r["id"] == "pointmaze-large-navigate-v0").unwrap();
    assert_eq!(navigate["dataset"], "navigate");

    let text = run(&mut waymark(&["envs", "list"]));
    assert!(String::from_utf8_lossy(&text.stdout).contains("pointmaze-extreme-v0"));
}

#[test]
fn envs_describe_reports_the_env() {
    let ultra = json_of(&mut waymark(&["envs", "describe", "antmaze-ultra-v0", "--json"]));
    assert_eq!((ultra["rows"].as_u64(), ultra["cols"].as_u64()), (Some(12), Some(16)));
    assert_eq!(ultra["episode_steps"], 2000);
    assert_eq!((ultra["obs_dim"].as_u64(), ultra["action_dim"].as_u64()), (Some(29), Some(8)));
    assert!((ultra["control_dt"].as_f64().unwrap() - 0.1).abs() < 1e-12);
    assert_eq!(ultra["success_radius"], 0.5);
    assert_eq!(ultra["free_cells"], 89);
    assert_eq!(ultra["tasks"]["kind"], "d4rl");
    assert_eq!(ultra["tasks"]["goal_cell"], serde_json::json!([10, 14]));
    assert_eq!(ultra["spec"]["id"], "antmaze-ultra-v0");
    assert_eq!(ultra["spec"]["config"]["max_episode_steps"], 2000);

    let random = json_of(&mut waymark(&["envs", "describe", "random-antmaze-medium-v0", "--json"]));
    assert_eq!(random["tasks"]["kind"], "cycle");
    assert_eq!(random["tasks"]["pairs"].as_array().unwrap().len(), 50);

    let point = json_of(&mut waymark(&["envs", "describe", "pointmaze-medium-v0", "--json"]));
    assert_eq!((point["obs_dim"].as_u64(), point["action_dim"].as_u64()), (Some(2), Some(2)));
}

#[test]
fn an_unknown_id_suggests_the_nearest_ones() {
    let output = run(&mut waymark(&["envs", "describe", "antmaze-mediun-v0"]));
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.starts_with("error: unknown env id `antmaze-mediun-v0`"), "{stderr}");
    assert!(stderr.contains("did you mean `antmaze-medium-v0`"), "{stderr}");

    let output = run(&mut waymark(&["envs", "describe", "antmaze-medium"]));
    assert_eq!(output.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&output.stderr).contains("no version"));
}

#[test]
fn a_malformed_maze_file_gives_its_line_and_column() {
    let dir = TempDir::new("malformed");
    let bad = dir.write("broken.toml", MALFORMED_MAZE);
    let expected = format!("error: {}: line 5, column 3: unknown cell 'x'", bad.display());

    let output = run(&mut waymark(&["maze", "validate", path_str(&bad)]));
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.starts_with(&expected), "{stderr}");

    let output = run(&mut waymark(&["maze", "validate", path_str(&bad), "--json"]));
    assert_eq!(output.status.code(), Some(1));
    let report: Value = serde_json::from_slice(&output.stdout).unwrap();
    assert_eq!(report["ok"], false);
    assert_eq!((report["line"].as_u64(), report["column"].as_u64()), (Some(5), Some(3)));

    // Registering it fails the same way, whatever the command.
    let output = run(&mut waymark(&["--maze-file", path_str(&bad), "envs", "list"]));
    assert_eq!(output.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&output.stderr).starts_with(&expected));
}

#[test]
fn maze_file_and_maze_dir_register_their_ids() {
    let dir = TempDir::new("user");
    let corridor = dir.write("corridor.toml", &maze_text("corridor"));

    let valid = json_of(&mut waymark(&["maze", "validate", path_str(&corridor), "--json"]));
    assert_eq!(valid["ok"], true);
    assert_eq!(valid["ids"].as_array().unwrap().len(), FAMILIES.len());

    let described = json_of(&mut waymark(&["--maze-file", path_str(&corridor), "envs", "describe", "antmaze-corridor-v0", "--json"]));
    assert_eq!((described["rows"].as_u64(), described["cols"].as_u64()), (Some(4), Some(6)));
    assert_eq!(described["file"], path_str(&corridor));

    let list = json_of(waymark(&["envs", "list", "--json"]).env("WAYMARK_MAZES", &dir.0));
    let ids = listed_ids(&list);
    assert_eq!(ids.len(), (BUILTIN_MAZES.len() + 1) * FAMILIES.len());
    for id in ["antmaze-corridor-v0", "antmaze-corridor-play-v0", "random-antmaze-corridor-v0", "pointmaze-corridor-v0"] {
        assert!(ids.contains(&id), "{id}");
    }

    let clash = dir.write("medium.toml", &maze_text("medium"));
    let output = run(&mut waymark(&["--maze-file", path_str(&clash), "envs", "list"]));
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains(path_str(&clash)) && stderr.contains("built-in"), "{stderr}");
}

#[test]
fn maze_show_gives_bfs_distances_from_the_start() {
    let medium = json_of(&mut waymark(&["maze", "show", "medium", "--json"]));
    assert_eq!(medium["start"], serde_json::json!([1, 1]));
    assert_eq!(medium["goal"], serde_json::json!([6, 6]));
    assert_eq!(medium["grid"].as_array().unwrap().len(), 8);
    assert_eq!(medium["distances"][1][1], 0);
    assert_eq!(medium["distances"][1][2], 1);
    assert!(medium["distances"][0][0].is_null(), "walls have no distance");
    assert_eq!(medium["distances"][6][6], medium["start_goal_path"]);

    let by_id = json_of(&mut waymark(&["maze", "show", "antmaze-extreme-v0", "--json"]));
    assert_eq!((by_id["start_goal_path"].as_u64(), by_id["diameter"].as_u64()), (Some(42), Some(42)));

    let output = run(&mut waymark(&["maze", "show", "mediun"]));
    assert_eq!(output.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&output.stderr).contains("did you mean `medium`"));
}

#[test]
fn random_tasks_regenerate_the_checked_in_files() {
    let output = run(&mut waymark(&["maze", "random-tasks", "medium"]));
    assert!(output.status.success());
    let checked_in = include_str!("../envs/mazes/random/medium.json");
    assert_eq!(String::from_utf8(output.stdout).unwrap(), checked_in);
}
