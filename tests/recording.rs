//! rerun recordings: write a maze and episodes, read the `.rrd` back with rerun's decoder and
//! check what a user will find in the viewer. No physics involved.

mod common;
use common::TempDir;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use waymark::record::{EpisodeTrace, Layout, Recorder, read_layout, read_recording};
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
    recorder.send_layout(Layout::Episodes(episodes)).unwrap();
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

    has("/maze/grid", "Image");
    has("/maze/grid", "Transform3D");
    has("/maze/start", "Boxes2D");
    has("/maze/goal", "Boxes2D");
    assert!(entity("/maze/grid").timelines.is_empty(), "the maze is static");
    assert!(entity("/maze/grid").components.contains("Image:buffer"));
    assert!(!entities.keys().any(|e| e.starts_with("/view/") || e.starts_with("/container/")), "the blueprint is not recording data");

    has("/env/spec", "TextDocument");
    assert_eq!(entity("/env/spec").documents, [SPEC_JSON]);
    has("/readme", "TextDocument");
    let readme = &entity("/readme").documents[0];
    assert!(readme.contains("rerun-sdk==0.36.3"), "{readme}");

    has("/episodes/0/path", "LineStrips2D");
    assert!(entity("/episodes/0/path").timelines.is_empty(), "the path is static");
    for marker in ["start", "goal", "waypoints"] {
        has(&format!("/episodes/0/{marker}"), "Points2D");
    }

    // Per-step series: one row per step on the step timeline, plus one static row where the
    // styling (radii, series names) is logged.
    for (name, archetype, step_rows, static_rows) in [
        ("/episodes/0/torso", "Points2D", 20, 1),
        ("/episodes/0/goal_distance", "Scalars", 20, 0),
        ("/episodes/0/torso_z", "Scalars", 20, 0),
        ("/episodes/0/action", "Scalars", 19, 1),
        ("/episodes/0/subgoal", "Points2D", 19, 1),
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
    has("/episodes/0/plan_misses_goal", "Points2D");
    has("/episodes/0/plan", "LineStrips2D");
    has("/episodes/0/reached", "Points2D");
    assert_eq!(entity("/episodes/0/plan").timelines, ["step".to_string()].into());

    for name in ["/summary/success", "/summary/steps"] {
        has(name, "Scalars");
        assert_eq!(entity(name).timelines, ["episode".to_string()].into(), "{name}");
    }
}

/// An evaluation opens on an overview of every episode, then a tab per episode with the failed
/// ones first, each with its path, distance to the goal, value and events, then the documents.
#[test]
fn episode_layout_puts_failed_episodes_first_with_their_curves() {
    let dir = TempDir::new("recording-layout");
    let path = dir.0.join("eval.rrd");
    // Even indices succeed: episodes 1 and 3 failed.
    let episodes: Vec<EpisodeTrace> = (0..4).map(|i| straight_episode(i, 10, 8)).collect();
    write_recording(&path, &episodes);
    let layout = read_layout(&path).unwrap();
    let tabs = layout.top_names();
    assert_eq!(tabs.len(), 6, "{tabs:?}");
    assert_eq!(tabs[0], "overview");
    // Each failed episode ends 1.8 m along x from the start: sqrt(18.2^2 + 20^2) = 27.0 m short.
    assert_eq!(tabs[1..5], ["✗ 1: task 0, 27.0 m short", "✗ 3: task 0, 27.0 m short", "✓ 0: task 0, 9 steps", "✓ 2: task 0, 9 steps"]);
    assert_eq!(tabs[5], "documents");

    let all: Vec<_> = layout.views_showing("/episodes/**").collect();
    assert_eq!(all.len(), 1, "one overview of every episode");
    assert_eq!(all[0].class, "2D");
    assert!(all[0].contents.contains(&"/maze/**".to_string()), "{:?}", all[0].contents);
    for (entity, class) in [
        ("/episodes/3/**", "2D"),
        ("/episodes/3/goal_distance", "TimeSeries"),
        ("/episodes/3/value", "TimeSeries"),
        ("/episodes/3/events", "TextLog"),
    ] {
        let views: Vec<_> = layout.views_showing(entity).collect();
        assert_eq!(views.len(), 1, "{entity}: {views:?}");
        assert_eq!(views[0].class, class, "{entity}");
    }
    let documents: BTreeSet<&str> =
        layout.views().filter(|v| v.class == "TextDocument").flat_map(|v| v.contents.iter().map(String::as_str)).collect();
    assert!(documents.contains("/env/spec") && documents.contains("/readme"), "{documents:?}");
}

/// Training curves are grouped per network, a plot per quantity; a dataset gets its coverage map.
#[test]
fn training_and_dataset_layouts_group_what_belongs_together() {
    let dir = TempDir::new("recording-layouts");
    let path = dir.0.join("train.rrd");
    let recorder = Recorder::create(&path, "waymark_test", SPEC_JSON).unwrap();
    // As `train` names them: `<split>/<metric>`, a preparation stage's split `prepare/<stage>`.
    let curves = [
        "train/value/loss",
        "val/value/loss",
        "train/value/mean",
        "train/value.0/grad_norm",
        "train/value.goal_rep/grad_norm",
        "train/low_actor/loss",
        "train/low_actor.mean/grad_norm",
        "train/steps_per_second",
        "eval/success_rate",
        "prepare/planner/planner/loss",
        "prepare/planner/planner/grad_norm",
        "prepare/planner/epoch",
    ];
    for curve in curves {
        recorder.log_curve(&format!("curves/{curve}"), &[0, 100], &[1.0, 0.5]).unwrap();
    }
    recorder.log_document("run/config", "{}").unwrap();
    recorder.send_layout(Layout::Training(&curves.map(String::from))).unwrap();
    recorder.finish().unwrap();
    let layout = read_layout(&path).unwrap();
    assert_eq!(layout.top_names(), ["overview", "evaluation", "low_actor", "planner", "speed", "value", "documents"]);
    // Every plot by name (the overview repeats some: the same name holds the same curves).
    let plots: BTreeMap<&str, BTreeSet<&str>> =
        layout.views().filter(|v| v.class == "TimeSeries").map(|v| (v.name.as_str(), v.contents.iter().map(String::as_str).collect())).collect();
    let expected: BTreeMap<&str, BTreeSet<&str>> = [
        ("value: loss", ["/curves/train/value/loss", "/curves/val/value/loss"].into()),
        ("value: mean", ["/curves/train/value/mean"].into()),
        ("value: gradient norm", ["/curves/train/value.0/grad_norm", "/curves/train/value.goal_rep/grad_norm"].into()),
        ("low_actor: loss", ["/curves/train/low_actor/loss"].into()),
        ("low_actor: gradient norm", ["/curves/train/low_actor.mean/grad_norm"].into()),
        ("speed: steps per second", ["/curves/train/steps_per_second"].into()),
        ("evaluation: success rate", ["/curves/eval/success_rate"].into()),
        ("planner: loss", ["/curves/prepare/planner/planner/loss"].into()),
        ("planner: gradient norm", ["/curves/prepare/planner/planner/grad_norm"].into()),
        ("planner: epoch", ["/curves/prepare/planner/epoch"].into()),
    ]
    .into();
    assert_eq!(plots, expected);
    let tab = |name: &str| {
        let root = layout.root().unwrap();
        let tab = layout.children(root).find(|t| t.name == name).unwrap();
        layout.children(tab).map(|v| v.name.as_str()).collect::<BTreeSet<_>>()
    };
    assert_eq!(tab("overview"), ["value: loss", "low_actor: loss", "planner: loss", "speed: steps per second", "evaluation: success rate"].into());
    assert_eq!(tab("value"), ["value: loss", "value: mean", "value: gradient norm"].into());

    let path = dir.0.join("dataset.rrd");
    let recorder = Recorder::create(&path, "waymark_test", SPEC_JSON).unwrap();
    let grid = builtin_maze("medium").unwrap().grid;
    recorder.log_maze(&grid).unwrap();
    let visits = vec![vec![1; grid.cols()]; grid.rows()];
    recorder.log_dataset(&grid, &[vec![[0.0, 0.0], [1.0, 0.0]]], &visits).unwrap();
    recorder.send_layout(Layout::Dataset).unwrap();
    recorder.finish().unwrap();
    let layout = read_layout(&path).unwrap();
    let maps: Vec<_> = layout.views_showing("/dataset/**").collect();
    assert_eq!(maps.len(), 1);
    assert_eq!(maps[0].class, "2D");
    assert!(read_recording(&path).unwrap()["/dataset/coverage"].archetypes.contains("Image"));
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
