//! Every registered agent, through the plugin interface: it builds from its name, trains on a
//! toy dataset with its losses falling, reports finite metrics, and a rebuilt agent with the
//! saved state acts identically. The tests iterate the registry, so a new agent is covered
//! without editing them.

use std::collections::HashMap;

use candle_core::Tensor;
use waymark_agents as _;
use waymark_base::rng::rng_from_seed;
use waymark_datasets::dataset::ends_from_lengths;
use waymark_datasets::{Dataset, DatasetParts, Matrix};
use waymark_learn::agent::{config_from_json, default_config, named_configs};
use waymark_learn::{Agent, AgentContext, GoalBatch, GoalSampler, Rows};

/// Names the registry must hold (the committed results use them).
const KNOWN: [&str; 16] = [
    "crl",
    "gcbc",
    "gcbc-paper",
    "gcbc-xy",
    "gciql",
    "gcivl",
    "gcivl-paper",
    "hgcbc",
    "hiql",
    "hiql-paper",
    "hiql-norep",
    "hiql-norep-paper",
    "qphil",
    "qphil-noaug",
    "qphil-seen-steps",
    "qrl",
];

/// Every registered agent name.
fn registered() -> Vec<&'static str> {
    named_configs().iter().map(|c| c.name).collect()
}

/// Three trajectories on a circle whose action is a smooth function of the state.
fn circle_data() -> Dataset {
    // Longer than QPHIL's contrastive window of 100 steps.
    let lengths = [150, 220, 130];
    let rows: usize = lengths.iter().sum();
    let obs = (0..rows).flat_map(|i| [(0.1 * i as f32).sin(), (0.1 * i as f32).cos()]).collect();
    let actions = (0..rows).map(|i| 0.8 * (0.2 * i as f32).sin()).collect();
    let parts = DatasetParts {
        observations: Matrix::new(rows, 2, obs).unwrap(),
        actions: Matrix::new(rows, 1, actions).unwrap(),
        trajectory_end: ends_from_lengths(&lengths),
        ..DatasetParts::default()
    };
    Dataset::new(parts, None).unwrap()
}

/// The agent `name` with small networks and a fast learning rate.
fn small_config(name: &str) -> Box<dyn waymark_learn::AgentConfig> {
    let mut json = serde_json::to_value(default_config(name).unwrap()).unwrap();
    shrink(&mut json);
    config_from_json(json).unwrap()
}

/// Every `hidden` list becomes [32, 32], latents wider than 32 (CRL's and QRL's) 32, every
/// learning rate 3e-3, and whole-dataset stages (QPHIL's tokenizer and planner) run two epochs.
fn shrink(value: &mut serde_json::Value) {
    if let Some(map) = value.as_object_mut() {
        for (key, v) in map.iter_mut() {
            if key.ends_with("hidden") {
                *v = serde_json::json!([32, 32]);
            } else if key == "latent_dim" && v.as_u64() > Some(32) {
                *v = serde_json::json!(32);
            } else if key == "lr" {
                *v = serde_json::json!(3e-3);
            } else if key.starts_with("epochs") {
                *v = serde_json::json!(2);
            } else {
                shrink(v);
            }
        }
    }
}

#[test]
fn every_agent_is_registered_under_its_name() {
    let names = registered();
    for name in KNOWN {
        assert!(names.contains(&name), "{name} not in {names:?}");
    }
    for name in names {
        let config = default_config(name).unwrap();
        assert_eq!(config.name(), name);
        // The run file's JSON rebuilds the same config.
        let json = serde_json::to_value(&config).unwrap();
        assert_eq!(config_from_json(json.clone()).unwrap().name(), name);
        let mut bad = json;
        bad["not_a_field"] = serde_json::json!(1);
        let err = config_from_json(bad).unwrap_err().to_string();
        assert!(err.contains("not_a_field"), "{name}: {err}");
    }
    let err = default_config("hiqx").unwrap_err().to_string();
    assert!(err.contains("hiql") && err.contains("gcbc"), "{err}");
}

#[test]
fn every_agent_trains_and_its_state_round_trips() {
    let data = circle_data();
    // The circle spans 2 x 2 m; agents that size themselves by the maze (QPHIL's codebook) read this.
    let maze = waymark_learn::MazeFacts { free_cells: 4, extent: [2.0, 2.0] };
    let ctx = AgentContext { obs_dim: 2, goal_dim: 2, action_dim: 1, seed: 0, maze: Some(maze) };
    for name in registered() {
        let config = small_config(name);
        let mut agent = config.build(&ctx).unwrap();
        agent.prepare(&data, Some(&data), 5, &|_| {}).unwrap();
        let sampler = GoalSampler::new(&data, config.sampler()).unwrap();
        let mut rng = rng_from_seed(1);
        let mut batch = GoalBatch::default();
        sampler.sample(128, &mut rng, &mut batch);
        let first: HashMap<String, f64> = agent.validate(&batch).unwrap().into_iter().collect();
        for _ in 0..150 {
            sampler.sample(128, &mut rng, &mut batch);
            let metrics = agent.update(&batch).unwrap();
            assert!(metrics.iter().all(|(_, v)| v.is_finite()), "{name}: {metrics:?}");
        }
        sampler.sample(128, &mut rng_from_seed(1), &mut batch);
        let last: HashMap<String, f64> = agent.validate(&batch).unwrap().into_iter().collect();
        // Each network learns on the same validation batch: value losses fall; actors fit the
        // data, so the log-likelihood of its actions rises (an AWR loss weights it by
        // exp(beta adv), which grows as the value learns, so the loss itself need not fall at
        // OGBench's beta = 10; the DDPG+BC actor loss is normalised by |Q| and need not fall
        // either). Plain BC's loss is that log-likelihood; with the std fixed at 1 (OGBench's
        // `gcbc`) it cannot go below 0.5 ln(2 pi) = 0.92 per action dimension, so its excess over
        // that floor must shrink. CRL's actor is led by its Q term (BC weight 0.1), so its
        // likelihood need not rise here; its contrastive critic must rank each row's own goal
        // above the others' (positive logits above negative ones). QRL's value loss rewards
        // spreading random pairs with a softplus that flattens only past 500 steps, so it falls
        // slowly; its distance must spread random pairs apart while one transition stays within
        // about a step.
        let json = serde_json::to_value(&config).unwrap();
        if json["type"] == "crl" {
            assert!(last["critic/logits_pos"] > last["critic/logits_neg"], "{name}: {last:?}");
        }
        let qrl = json["type"] == "qrl";
        if qrl {
            assert!(last["value/d_neg_mean"] > 3.0 * first["value/d_neg_mean"].max(1.0), "{name}: {first:?} -> {last:?}");
            assert!(last["value/d_pos_mean"] < 0.2 * last["value/d_neg_mean"], "{name}: {last:?}");
            // The multiplier grows while the constraint is broken on average.
            assert!(last["value/lambda"] > 1.0 || last["value/step_violation"] < 0.05, "{name}: {last:?}");
        }
        let fixed_std_bc = json["type"] == "gcbc" && json["actor"]["learned_log_std"] == false;
        for (key, before) in &first {
            let after = last[key];
            match key.as_str() {
                "value/loss" if qrl => assert!(after < *before, "{name} {key}: {before} -> {after}"),
                "value/loss" | "critic/loss" => {
                    assert!(after < 0.7 * before, "{name} {key}: {before} -> {after}")
                }
                "actor/loss" if fixed_std_bc => {
                    let floor = 0.5 * (2.0 * std::f64::consts::PI).ln() * ctx.action_dim as f64;
                    assert!(after - floor < 0.25 * (before - floor), "{name} {key}: {before} -> {after} (floor {floor})")
                }
                "actor/loss" if json["type"] == "gcbc" => {
                    assert!(after < before - 0.2, "{name} {key}: {before} -> {after}")
                }
                "actor/log_prob" if json["type"] == "crl" => {}
                "actor/bc_log_prob" | "low_actor/bc_log_prob" | "high_actor/bc_log_prob" | "actor/log_prob" => {
                    assert!(after > before + 0.02, "{name} {key}: {before} -> {after}")
                }
                _ => {}
            }
        }
        let state: HashMap<String, Tensor> = agent.state().unwrap().into_iter().collect();
        let mut other = config.build(&AgentContext { seed: 99, ..ctx.clone() }).unwrap();
        other.load_state(&state).unwrap();
        // As evaluation does: what the agent derives from the data is rebuilt from it.
        if other.needs_training_data() {
            other.prepare(&data, None, 5, &|_| {}).unwrap();
        }
        let (obs, goals) = (Rows::new(&batch.observations[..8], 2).unwrap(), Rows::new(&batch.actor_goals[..8], 2).unwrap());
        let a = agent.act(obs, goals, 0.0, &mut rng_from_seed(7)).unwrap();
        assert_eq!(a, other.act(obs, goals, 0.0, &mut rng_from_seed(7)).unwrap(), "{name}");
        assert!(a.iter().all(|row| row.len() == 1 && row[0].abs() <= 1.0), "{name}: {a:?}");
        let values = |agent: &dyn Agent| agent.recording().map(|hooks| hooks.values(obs, goals).unwrap());
        assert_eq!(values(agent.as_ref()), values(other.as_ref()), "{name}");
        // Observations and goals that do not pair up are an error, not a panic.
        assert!(agent.act(obs, Rows::new(&batch.actor_goals[..6], 2).unwrap(), 0.0, &mut rng).is_err(), "{name}");
        // A truncated state is an error naming the missing tensor, not a panic.
        let mut partial = state.clone();
        let removed = partial.keys().next().unwrap().clone();
        partial.remove(&removed);
        let err = other.load_state(&partial).unwrap_err().to_string();
        assert!(err.contains(&removed), "{name}: {err}");
    }
}

#[test]
fn hiql_norep_subgoals_are_state_offsets() {
    let data = circle_data();
    let ctx = AgentContext { obs_dim: 2, goal_dim: 2, action_dim: 1, seed: 0, maze: None };
    let mut batch = GoalBatch::default();
    let config = small_config("hiql-norep");
    GoalSampler::new(&data, config.sampler()).unwrap().sample(4, &mut rng_from_seed(0), &mut batch);
    let (obs, goals) = (Rows::new(&batch.observations, 2).unwrap(), Rows::new(&batch.actor_goals, 2).unwrap());
    let agent = config.build(&ctx).unwrap();
    let subgoals = agent.recording().unwrap().subgoals(&[0, 1, 2, 3], obs, goals).unwrap().unwrap();
    assert_eq!(subgoals.len(), 4);
    // Untrained, the high policy's offsets start near 0 (mean head init 0.01): subgoal ~ state.
    for (s, row) in subgoals.iter().zip(obs.iter()) {
        assert!((s[0] - row[0]).abs() < 0.1 && (s[1] - row[1]).abs() < 0.1, "{s:?} vs {row:?}");
    }
    let hgcbc = small_config("hgcbc").build(&ctx).unwrap();
    assert!(hgcbc.recording().unwrap().values(obs, goals).unwrap().is_none());
}

#[test]
fn maze_settings_name_real_fields_and_reach_the_config() {
    use waymark_learn::preset::{MAZE_SETTINGS, apply_maze_settings};
    let table: toml::Table = toml::from_str(MAZE_SETTINGS).unwrap();
    for (maze, agents) in &table {
        for agent in agents.as_table().unwrap().keys() {
            let (_, applied) = apply_maze_settings(default_config(agent).unwrap(), maze).unwrap_or_else(|e| panic!("{maze}.{agent}: {e}"));
            assert!(applied);
        }
    }
    let (hiql, _) = apply_maze_settings(default_config("hiql-paper").unwrap(), "extreme").unwrap();
    let json = serde_json::to_value(&hiql).unwrap();
    assert_eq!(json["sampler"]["subgoal_steps"], 100);
    assert_eq!(json["sampler"]["discount"], 0.995);
    assert_eq!(json["high_temperature"], 10.0);
    // OGBench's HIQL keeps its temperature; HGCBC, a hiql config, takes only its own table.
    let (hiql, _) = apply_maze_settings(default_config("hiql").unwrap(), "extreme").unwrap();
    assert_eq!(serde_json::to_value(&hiql).unwrap()["high_temperature"], 3.0);
    for maze in ["ultra", "extreme"] {
        let (hgcbc, _) = apply_maze_settings(default_config("hgcbc").unwrap(), maze).unwrap();
        let json = serde_json::to_value(&hgcbc).unwrap();
        assert_eq!((json["low_temperature"].as_f64(), json["sampler"]["discount"].as_f64()), (Some(0.0), Some(0.99)), "{maze}");
    }
    // Untouched fields keep their defaults; other mazes change nothing.
    assert_eq!(json["sampler"]["value_p_curgoal"], 0.2);
    assert!(!apply_maze_settings(default_config("hiql").unwrap(), "medium").unwrap().1);
}

#[test]
fn a_preset_sets_every_network_of_an_agent() {
    let mut preset = waymark_learn::Preset::load("smoke").unwrap();
    preset.actor_hidden = Some(vec![16]);
    preset.value_hidden = Some(vec![24]);
    for (name, actors, values) in [
        ("gcbc", &["/actor/hidden"][..], &[][..]),
        ("gcivl", &["/actor/hidden"], &["/value/hidden"]),
        ("gciql", &["/actor/hidden"], &["/value_hidden", "/critic_hidden"]),
        ("crl", &["/actor/hidden"], &["/critic_hidden"]),
        ("qrl", &["/actor/hidden"], &["/value_hidden", "/dynamics_hidden"]),
        ("hiql", &["/low_actor/hidden", "/high_actor/hidden"], &["/value/hidden", "/value/goal_rep/hidden"]),
    ] {
        let mut config = default_config(name).unwrap();
        config.apply_preset(&preset);
        let json = serde_json::to_value(&config).unwrap();
        for path in actors {
            assert_eq!(json.pointer(path).unwrap(), &serde_json::json!([16]), "{name} {path}");
        }
        for path in values {
            assert_eq!(json.pointer(path).unwrap(), &serde_json::json!([24]), "{name} {path}");
        }
    }
}

#[test]
fn a_representation_subgoal_decodes_to_the_place_it_represents() {
    use waymark_learn::nn::{GoalRepConfig, GoalValue, GoalValueConfig};
    let mut rng = rng_from_seed(3);
    let config = GoalValueConfig {
        hidden: vec![32, 32],
        goal_rep: Some(GoalRepConfig { dim: 10, hidden: vec![32, 32], ..GoalRepConfig::default() }),
        members: 2,
    };
    let value = GoalValue::new(&config, 4, 4, &mut rng).unwrap();
    // Two states (xy plus two other values) and the places 0.3-1.1 m away whose representation
    // the high policy would propose.
    let obs = [1.0f32, 2.0, 0.5, -0.5, 4.0, 1.0, -0.2, 0.1];
    let targets = [1.7f32, 1.2, 0.5, -0.5, 3.1, 1.3, -0.2, 0.1];
    let t = |v: &[f32]| waymark_learn::agent::rows_tensor(v, 2).unwrap();
    let z = value.goal_rep_detached(&t(&obs), &t(&targets)).unwrap();
    let decoded = waymark_agents::hiql::decode_subgoal(&value, &obs, &z, 2.5).unwrap();
    for (k, goal) in decoded.iter().enumerate() {
        let (tx, ty) = (targets[4 * k], targets[4 * k + 1]);
        // The fine grid's spacing is 2.5 / 16 m; measured: 0.08 and 0.04 m off.
        assert!((goal[0] - tx).hypot(goal[1] - ty) < 0.3, "row {k}: {goal:?} for ({tx}, {ty})");
        assert_eq!(&goal[2..], &obs[4 * k + 2..4 * k + 4], "only xy moves");
    }
    // Every drawable agent now returns subgoals, HIQL with its representation included.
    let ctx = AgentContext { obs_dim: 2, goal_dim: 2, action_dim: 1, seed: 0, maze: None };
    let (obs, goals) = ([0.1f32, 0.2, 0.3, 0.4], [0.9f32, 0.9, -0.9, 0.9]);
    let (obs, goals) = (Rows::new(&obs, 2).unwrap(), Rows::new(&goals, 2).unwrap());
    let hiql = small_config("hiql").build(&ctx).unwrap();
    assert_eq!(hiql.recording().unwrap().subgoals(&[0, 1], obs, goals).unwrap().unwrap().len(), 2);
}

/// The named configs carry their sources' settings (reference §2.1-2.2 for the HIQL repository,
/// §2.6 for OGBench's antmaze-navigate commands): the values issue 18 found to differ.
#[test]
fn named_configs_carry_their_sources_settings() {
    let get = |name: &str| serde_json::to_value(default_config(name).unwrap()).unwrap();
    let actor =
        |json: &serde_json::Value, key: &str| (json[key]["activation"].clone(), json[key]["learned_log_std"].clone(), json[key]["hidden"].clone());
    let ogbench_actor = (serde_json::json!("gelu"), serde_json::json!(false), serde_json::json!([512, 512, 512]));
    let paper_actor = (serde_json::json!("relu"), serde_json::json!(true), serde_json::json!([256, 256]));
    let (hiql, paper) = (get("hiql"), get("hiql-paper"));
    assert_eq!((hiql["low_temperature"].as_f64(), hiql["high_temperature"].as_f64()), (Some(3.0), Some(3.0)));
    assert_eq!((paper["low_temperature"].as_f64(), paper["high_temperature"].as_f64()), (Some(1.0), Some(1.0)));
    for key in ["low_actor", "high_actor"] {
        assert_eq!(actor(&hiql, key), ogbench_actor);
        assert_eq!(actor(&paper, key), paper_actor);
    }
    assert_eq!(hiql["sampler"]["actor_p_randomgoal"], 0.0);
    assert_eq!(paper["sampler"]["actor_p_randomgoal"], 0.3);
    for json in [&hiql, &paper] {
        // Both sources: the target value reads the live representation; no goal is a last row.
        assert_eq!(json["value"]["goal_rep"]["polyak_target"], false);
        assert_eq!(json["sampler"]["goals_before_last_row"], true);
    }
    let (gcivl, gcivl_paper) = (get("gcivl"), get("gcivl-paper"));
    assert_eq!((gcivl["temperature"].as_f64(), gcivl_paper["temperature"].as_f64()), (Some(10.0), Some(3.0)));
    assert_eq!(actor(&gcivl, "actor"), ogbench_actor);
    assert_eq!(actor(&gcivl_paper, "actor"), paper_actor);
    assert_eq!(actor(&get("gcbc"), "actor"), ogbench_actor);
    assert_eq!(actor(&get("gcbc-paper"), "actor"), paper_actor);
    assert_eq!(actor(&get("gciql"), "actor"), ogbench_actor);
    // OGBench's crl config and antmaze-navigate command: BC weight 0.1, value goals all from the
    // trajectory at a geometric offset, latent 512.
    let crl = get("crl");
    assert_eq!(actor(&crl, "actor"), ogbench_actor);
    assert_eq!((crl["alpha"].as_f64(), crl["latent_dim"].as_u64()), (Some(0.1), Some(512)));
    assert_eq!((crl["sampler"]["value_p_trajgoal"].as_f64(), crl["sampler"]["value_geom_sample"].as_bool()), (Some(1.0), Some(true)));
    // OGBench's qrl config and antmaze-navigate command: BC weight 0.003, margin 0.05, IQE
    // components of 8 over a latent of 512, value goals all random states.
    let qrl = get("qrl");
    assert_eq!(actor(&qrl, "actor"), ogbench_actor);
    assert_eq!((qrl["alpha"].as_f64(), qrl["eps"].as_f64()), (Some(0.003), Some(0.05)));
    assert_eq!((qrl["latent_dim"].as_u64(), qrl["dim_per_component"].as_u64()), (Some(512), Some(8)));
    assert_eq!((qrl["sampler"]["value_p_randomgoal"].as_f64(), qrl["sampler"]["actor_p_trajgoal"].as_f64()), (Some(1.0), Some(1.0)));
    // HGCBC is the HIQL repository's command: its actors and no weighting.
    let hgcbc = get("hgcbc");
    assert_eq!((actor(&hgcbc, "low_actor"), hgcbc["low_temperature"].as_f64()), (paper_actor, Some(0.0)));
}

/// The budgets the committed results ran on stay loadable, `[agents]` tables included.
#[test]
fn results_presets_load_and_apply_to_qphil() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/results/presets");
    let mut loaded = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let preset = waymark_learn::Preset::load(path.to_str().unwrap()).unwrap();
        let config: Box<dyn waymark_learn::AgentConfig> = Box::new(waymark_agents::QphilConfig::default());
        let (_, applied) = waymark_learn::preset::apply_preset_settings(config, &preset).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(applied, preset.agents.contains_key("qphil"), "{}", path.display());
        loaded += 1;
    }
    assert!(loaded >= 2, "{loaded} presets in {}", dir.display());
}

/// The ablation of issue 20: pi_landmark trained on targets up to 3 landmarks ahead trains on
/// other targets than the paper's next-landmark rule (other losses from the same seed and
/// batches), and a lookahead out of range is refused when the agent is built.
#[test]
fn qphil_landmark_targets_further_ahead_change_what_pi_landmark_learns() {
    let data = circle_data();
    let maze = waymark_learn::MazeFacts { free_cells: 4, extent: [2.0, 2.0] };
    let ctx = AgentContext { obs_dim: 2, goal_dim: 2, action_dim: 1, seed: 0, maze: Some(maze) };
    let with_ahead = |ahead: usize| {
        let mut json = serde_json::to_value(small_config("qphil")).unwrap();
        json["landmark"]["landmarks_ahead"] = serde_json::json!(ahead);
        config_from_json(json).unwrap()
    };
    let landmark_losses = |ahead: usize| -> Vec<f64> {
        let config = with_ahead(ahead);
        let mut agent = config.build(&ctx).unwrap();
        agent.prepare(&data, None, 5, &|_| {}).unwrap();
        let sampler = GoalSampler::new(&data, config.sampler()).unwrap();
        let (mut rng, mut batch) = (rng_from_seed(1), GoalBatch::default());
        (0..20)
            .map(|_| {
                sampler.sample(128, &mut rng, &mut batch);
                let metrics: HashMap<String, f64> = agent.update(&batch).unwrap().into_iter().collect();
                metrics["landmark/value/loss"]
            })
            .collect()
    };
    let (one, three) = (landmark_losses(1), landmark_losses(3));
    assert!(one.iter().chain(&three).all(|v| v.is_finite()));
    assert_eq!(one, landmark_losses(1), "one landmark ahead is deterministic");
    assert_ne!(one, three);
    for ahead in [0, waymark_agents::qphil::agent::MAX_LANDMARKS_AHEAD + 1] {
        let err = with_ahead(ahead).build(&ctx).err().unwrap().to_string();
        assert!(err.contains("landmarks_ahead must be 1 to"), "{err}");
    }
}

/// With `inference.seen_steps_only`, a restored QPHIL cannot plan until `prepare` has given it
/// the data's landmark changes (checkpoints do not hold them); then it acts as the agent it was
/// restored from.
#[test]
fn qphil_seen_steps_only_plans_after_the_training_data_is_read_again() {
    let data = circle_data();
    let maze = waymark_learn::MazeFacts { free_cells: 4, extent: [2.0, 2.0] };
    let ctx = AgentContext { obs_dim: 2, goal_dim: 2, action_dim: 1, seed: 0, maze: Some(maze) };
    let mut json = serde_json::to_value(small_config("qphil")).unwrap();
    assert!(!small_config("qphil").build(&ctx).unwrap().needs_training_data(), "Algorithm 1 needs no data to act");
    json["inference"]["seen_steps_only"] = serde_json::json!(true);
    json["inference"]["plan_samples"] = serde_json::json!(4);
    let config = config_from_json(json).unwrap();
    let mut agent = config.build(&ctx).unwrap();
    agent.prepare(&data, None, 5, &|_| {}).unwrap();
    let state: HashMap<String, Tensor> = agent.state().unwrap().into_iter().collect();
    let mut restored = config.build(&ctx).unwrap();
    restored.load_state(&state).unwrap();
    assert!(restored.needs_training_data());
    let obs: Vec<f32> = data.observations().data()[..16].to_vec();
    let goals: Vec<f32> = data.observations().data()[400..416].to_vec();
    let (obs, goals) = (Rows::new(&obs, 2).unwrap(), Rows::new(&goals, 2).unwrap());
    let err = restored.act(obs, goals, 0.0, &mut rng_from_seed(7)).unwrap_err().to_string();
    assert!(err.contains("seen_steps_only") && err.contains("prepare"), "{err}");
    restored.prepare(&data, None, 5, &|_| {}).unwrap();
    let expected = agent.act(obs, goals, 0.0, &mut rng_from_seed(7)).unwrap();
    assert_eq!(restored.act(obs, goals, 0.0, &mut rng_from_seed(7)).unwrap(), expected);
}
