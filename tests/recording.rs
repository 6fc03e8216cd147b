//! rerun recordings: write a maze and episodes, read the `.rrd` back with rerun's decoder and
//! check what a user will find in the viewer. No physics involved.

mod common;
use common::TempDir;

use std::path::Path;

use waymark::record::{EpisodeTrace, Recorder, read_recording};
use waymark_envs::maze::builtin_maze;
use waymark_learn::AgentEvent;

const SPEC_JSON: &str = r#"{"id": "antmaze-medium-v0", "episode_steps": 1000}"#;

/// A straight run from the start cell towards +x: `points` positions, `points - 1` actions.
fn straight_episode(index: usize, points: usize, action_dim: usize) -> EpisodeTrace {
    let xy: Vec<[f64; 2]> = (0..points).map(|k| [0.2 * k as f64, 0.0]).collect();
    EpisodeTrace {
        index,
        task: 0,
        start_xy: [0.0, 0.0],
        goal_xy: [20.0, 20.0],
        torso_z: vec![0.75; xy.len()],
        actions: (1..points).map(|k| (0..action_dim).map(|d| ((k + d) as f64 * 0.1).sin()).collect()).collect(),
        waypoints: vec![[4.0, 0.0], [8.0, 0.0]],
        subgoals: (1..points).map(|k| [0.2 * k as f64 + 1.0, 0.5]).collect(),
        values: (1..points).map(|k| k as f64 - points as f64).collect(),
        events: vec![
            AgentEvent { step: 0, kind: "plan", label: "plan [1, 2]".into(), points: vec![[4.0, 0.0], [8.0, 0.0]] },
            AgentEvent {
                step: 0,
                kind: "plan_misses_goal",
                label: "plan ends in landmark 2, the goal is in landmark 3".into(),
                points: vec![[8.0, 0.0]],
            },
            AgentEvent { step: 3, kind: "reached", label: "reached landmark 1".into(), points: vec![[4.0, 0.0]] },
        ],
        success: index.is_multiple_of(2),
        steps: points - 1,
        xy,
    }
}

fn write_recording(path: &Path, episodes: &[EpisodeTrace]) {
    let grid = builtin_maze("medium").unwrap().grid;
    let recorder = Recorder::create(path, "waymark_test", SPEC_JSON).unwrap();
    recorder.log_maze(&grid).unwrap();
    for episode in episodes {
        recorder.log_episode(episode).unwrap();
    }
    recorder.finish().unwrap();
}

#[test]
fn recording_holds_maze_spec_and_episode() {
    let dir = TempDir::new("recording");
    let path = dir.0.join("rollout.rrd");
    write_recording(&path, &[straight_episode(0, 20, 8)]);
    assert_eq!(dir.file_names(), ["rollout.rrd"], "the temporary file must be renamed away");

    let entities = read_recording(&path).unwrap();
    let entity = |name: &str| entities.get(name).unwrap_or_else(|| panic!("no entity {name}; found {:?}", entities.keys()));
    let has = |name: &str, archetype: &str| {
        assert!(entity(name).archetypes.contains(archetype), "{name}: {:?}", entity(name).archetypes);
    };

    has("/maze/walls", "Boxes3D");
    has("/maze/start", "Boxes3D");
    has("/maze/goal", "Boxes3D");
    assert!(entity("/maze/walls").timelines.is_empty(), "walls are static");
    assert!(entity("/maze/walls").components.contains("Boxes3D:half_sizes"));

    has("/env/spec", "TextDocument");
    assert_eq!(entity("/env/spec").documents, [SPEC_JSON]);
    has("/readme", "TextDocument");
    let readme = &entity("/readme").documents[0];
    assert!(readme.contains("rerun-sdk==0.36.3"), "{readme}");

    has("/episodes/0/path", "LineStrips3D");
    assert!(entity("/episodes/0/path").timelines.is_empty(), "the path is static");
    for marker in ["start", "goal", "waypoints"] {
        has(&format!("/episodes/0/{marker}"), "Points3D");
    }

    // Per-step series: one row per step on the step timeline, plus one static row where the
    // styling (radii, series names) is logged.
    for (name, archetype, step_rows, static_rows) in [
        ("/episodes/0/torso", "Points3D", 20, 1),
        ("/episodes/0/torso_z", "Scalars", 20, 0),
        ("/episodes/0/action", "Scalars", 19, 1),
        ("/episodes/0/subgoal", "Points3D", 19, 1),
        ("/episodes/0/value", "Scalars", 19, 0),
    ] {
        has(name, archetype);
        let series = entity(name);
        assert_eq!(series.timelines, ["step".to_string()].into(), "{name}");
        assert_eq!(series.rows, step_rows + static_rows, "{name}");
    }
    has("/episodes/0/action", "SeriesLines");
    // The agent's events on the step timeline: text lines (one per step: the two events of
    // step 0 share a line), a plan's path, a reached landmark.
    has("/episodes/0/events", "TextLog");
    assert_eq!(entity("/episodes/0/events").rows, 2);
    has("/episodes/0/plan_misses_goal", "Points3D");
    has("/episodes/0/plan", "LineStrips3D");
    has("/episodes/0/reached", "Points3D");
    assert_eq!(entity("/episodes/0/plan").timelines, ["step".to_string()].into());

    for name in ["/summary/success", "/summary/steps"] {
        has(name, "Scalars");
        assert_eq!(entity(name).timelines, ["episode".to_string()].into(), "{name}");
    }
}

#[test]
fn dropped_recorder_leaves_no_file() {
    let dir = TempDir::new("recording-dropped");
    let path = dir.0.join("unfinished.rrd");
    let recorder = Recorder::create(&path, "waymark_test", SPEC_JSON).unwrap();
    recorder.log_episode(&straight_episode(0, 5, 2)).unwrap();
    assert_eq!(dir.file_names().len(), 1, "recording goes to a temporary file first");
    drop(recorder);
    assert!(dir.file_names().is_empty(), "left behind: {:?}", dir.file_names());
}

#[test]
fn bad_inputs_are_errors() {
    let dir = TempDir::new("recording-errors");
    let path = dir.0.join("bad.rrd");
    let err = Recorder::create(&path, "waymark_test", "{not json").err().unwrap();
    assert!(format!("{err:#}").contains("not valid JSON"), "{err:#}");

    let recorder = Recorder::create(&path, "waymark_test", SPEC_JSON).unwrap();
    let mut ragged = straight_episode(3, 5, 8);
    ragged.actions[2].pop();
    let err = recorder.log_episode(&ragged).unwrap_err();
    assert!(err.to_string().contains("action 2 has 7 numbers"), "{err}");
    let mut short_z = straight_episode(4, 5, 8);
    short_z.torso_z.pop();
    assert!(recorder.log_episode(&short_z).is_err());
    let mut short_values = straight_episode(5, 5, 8);
    short_values.values.pop();
    let err = recorder.log_episode(&short_values).unwrap_err();
    assert!(err.to_string().contains("3 values for 4 actions"), "{err}");

    let missing_dir = dir.0.join("no-such-dir").join("x.rrd");
    assert!(Recorder::create(&missing_dir, "waymark_test", SPEC_JSON).is_err());
}

/// A full evaluation run (100 episodes of 1000 ant steps) records completely. (Its speed is a
/// bench matter; the batched logging makes it about 6 us per step.)
#[test]
fn hundred_long_episodes_record_completely() {
    let dir = TempDir::new("recording-large");
    let path = dir.0.join("large.rrd");
    let episodes: Vec<EpisodeTrace> = (0..100).map(|i| straight_episode(i, 1001, 8)).collect();
    write_recording(&path, &episodes);

    let entities = read_recording(&path).unwrap();
    assert_eq!(entities.keys().filter(|p| p.ends_with("/path")).count(), 100);
    assert_eq!(entities["/episodes/99/action"].rows, 1000 + 1);
    assert_eq!(entities["/summary/success"].rows, 100);
}
