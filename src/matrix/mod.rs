//! The benchmark matrix behind `waymark bench`: which (agent, env, seed) cells to run, which
//! shard runs which cell, where finished cells live, and the paper-style table built from them.
//!
//! - [`plan`](Plan): the cells, parsed from the command line; [`Shard`]: which runs one job
//!   owns; the cell files ([`CellResult`], [`write_cell`], [`merge`]); the [`Table`];
//! - [`run_bench`]: trains and evaluates the cells ([`crate::train`], [`crate::evaluate`]);
//!   [`prepare`] and [`status`]: a bench's Slurm job script and where its cells stand.
//!
//! All but `run_bench` is bookkeeping that knows nothing about agents or envs.
//!
//! # Layout of an out dir
//!
//! | path | written by | content |
//! |---|---|---|
//! | `DIR/plan.json` | every shard, before its first cell ([`Plan::save_or_check`]) | the intended matrix: agents, envs, seeds, preset |
//! | `DIR/cells/<agent>__<env>__seed<S>.json` | the shard that owns the cell ([`write_cell`]) | one [`CellResult`] |
//! | `DIR/table.md`, `table.csv`, `table.json` | [`write_table`] | the [`Table`] of the cells present |
//!
//! Every file is written atomically (`waymark_base::atomic::write_atomic`), so a killed job
//! never leaves a half-written cell: a rerun of the same command skips the finished cells
//! ([`is_finished`]) and runs the rest. In file names, `/` and `:` (env namespaces) are written
//! as `%2F` and `%3A`, a sweep column's `[`, `=`, `,` and `]` percent-encoded too, and an
//! underscore that would touch the `__` separator as `%5F`, so two cells never share a file.
//!
//! # Sweeps
//!
//! `--set PATH=VALUE` changes every agent's config, as `train --set` does; `--set PATH=V1,V2`
//! makes a sweep axis ([`Setting`]): each agent runs once per value, in a column of its own
//! labelled `agent[PATH=V1]` ([`Column`]), with its own cells and runs. Several axes make
//! their product. The settings are part of the plan, so shards and reruns agree on them.
//!
//! # Plan, shards, merge
//!
//! A [`Plan`] lists the cells agents outer, then envs, then seeds. An env entry `EVAL@TRAIN`
//! evaluates on `EVAL` the run trained on `TRAIN` (Random-AntMaze's task cycle on the diverse
//! data); it shares the run directory `runs/<agent>__<TRAIN>__seed<S>` with a `TRAIN` entry, so
//! the run trains once. A [`Shard`] `I/N` owns the runs whose position `i` among the plan's
//! distinct runs has `i % N == I`, with all their cells: round-robin, so the slow cells (a
//! large maze, an expensive agent) spread over all shards instead of piling up in one. Without
//! `--shard`, [`Shard::from_env`] takes the shard from a Slurm job array
//! (`SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN` of `SLURM_ARRAY_TASK_COUNT`); outside an array
//! the whole plan is one shard ([`Shard::ALL`]).
//!
//! On a cluster with a shared file system every array task writes into the same out dir:
//!
//! ```text
//! #!/bin/bash
//! #SBATCH --array=0-7
//! waymark bench --agents gcbc,hiql --envs antmaze-medium-diverse-v0 --seeds 0..8 --preset quick --out runs/bench
//! # then, once: waymark bench merge runs/bench
//! ```
//!
//! The eight tasks agree on `runs/bench/plan.json` (a task started with another matrix stops
//! with an error instead of mixing two benchmarks), each runs its share of the 16 cells, and the
//! final [`merge`] reads `runs/bench/cells/` and builds the table, with `(n/8)` on entries whose
//! seeds are not all finished yet and `–` where none are. Without a shared file system, give
//! each shard its own out dir and merge them all: `merge(&[a, b, ...], out)` checks that they
//! share one plan, copies their cells into `out/cells/` and fails on two different results for
//! the same cell (identical copies are fine).
//!
//! # In code
//!
//! ```no_run
//! # fn main() -> anyhow::Result<()> {
//! use std::path::Path;
//! use waymark::matrix::{Plan, Shard, is_finished, load_table, parse_list, parse_seeds, write_table};
//! let out = Path::new("runs/bench");
//! let plan = Plan::new(parse_list("gcbc,hiql")?, parse_list("antmaze-medium-diverse-v0")?, parse_seeds("0..8")?, "quick")?;
//! plan.save_or_check(out)?;
//! let shard = Shard::from_env()?.unwrap_or(Shard::ALL); // `--shard I/N` (Shard::parse) wins over this
//! for cell in plan.shard_cells(shard) {
//!     if is_finished(out, &cell, &plan.preset)? {
//!         continue;
//!     }
//!     // train and evaluate, then `write_cell(out, &CellResult { .. })?`
//! }
//! write_table(out, &load_table(out)?)?; // `waymark bench merge` gives the final table
//! # Ok(())
//! # }
//! ```

mod bench;
mod cells;
mod cluster;
mod plan;
mod shard;
mod table;

pub use bench::{BenchOptions, run_bench};
pub use cells::*;
pub use cluster::*;
pub use plan::*;
pub use shard::*;
pub use table::*;

/// File name of the plan inside an out dir.
pub const PLAN_FILE: &str = "plan.json";
/// Folder of the cell files inside an out dir.
pub const CELLS_DIR: &str = "cells";
/// The most seeds [`parse_seeds`] accepts, so that a typo like `0..80000000` fails at once.
pub const MAX_SEEDS: usize = 100_000;
/// Separates the two envs of an `EVAL@TRAIN` entry (`random-antmaze-ultra-v0@antmaze-ultra-diverse-v0`:
/// trained on the diverse data, evaluated on the random task cycle). Env ids never contain it.
pub const TRAINED_ON: char = '@';
/// What the Markdown table shows for an entry without any finished seed.
pub const MISSING: &str = "–";

const SLURM_ID: &str = "SLURM_ARRAY_TASK_ID";
const SLURM_COUNT: &str = "SLURM_ARRAY_TASK_COUNT";
const SLURM_MIN: &str = "SLURM_ARRAY_TASK_MIN";

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Result;
    use std::collections::{BTreeSet, HashMap};
    use std::fmt;
    use std::path::PathBuf;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    fn plan(agents: &[&str], envs: &[&str], seeds: &[u64]) -> Plan {
        Plan::new(names(agents), names(envs), seeds.to_vec(), "quick").unwrap()
    }

    fn result(agent: &str, env: &str, seed: u64, success_rate: f64) -> CellResult {
        CellResult {
            agent: agent.into(),
            env: env.into(),
            seed,
            preset: "quick".into(),
            success_rate,
            per_task_success: vec![success_rate],
            episodes: 10,
            mean_final_distance: None,
            train_steps: 1000,
            train_seconds: 12.5,
            eval_seconds: 3.25,
            run_dir: format!("runs/{agent}/{env}/{seed}"),
            commit: Some("abc123".into()),
            curve: Vec::new(),
            paths: Vec::new(),
        }
    }

    /// A fresh empty directory under the system temp dir, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> TempDir {
            static COUNTER: AtomicUsize = AtomicUsize::new(0);
            let k = COUNTER.fetch_add(1, Ordering::Relaxed);
            let path = std::env::temp_dir().join(format!("waymark-matrix-{name}-{}-{k}", std::process::id()));
            let _ = std::fs::remove_dir_all(&path);
            std::fs::create_dir_all(&path).unwrap();
            TempDir(path)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn err<T: fmt::Debug>(r: Result<T>) -> String {
        format!("{:#}", r.unwrap_err())
    }

    #[test]
    fn parse_list_trims_and_rejects_empty_items_and_duplicates() {
        assert_eq!(parse_list("gcbc, hiql ,gciql").unwrap(), names(&["gcbc", "hiql", "gciql"]));
        assert_eq!(parse_list("hiql").unwrap(), names(&["hiql"]));
        assert!(err(parse_list("")).contains("empty"));
        assert!(err(parse_list("  ")).contains("empty"));
        assert!(err(parse_list("a,,b")).contains("item 2 of `a,,b` is empty"));
        assert!(err(parse_list("a,b,")).contains("item 3"));
        assert!(err(parse_list("a,b, a")).contains("`a` is listed twice"));
    }

    #[test]
    fn parse_seeds_accepts_ranges_single_seeds_and_lists() {
        assert_eq!(parse_seeds("0..8").unwrap(), (0..8).collect::<Vec<u64>>());
        assert_eq!(parse_seeds("0..=7").unwrap(), (0..8).collect::<Vec<u64>>());
        assert_eq!(parse_seeds("3").unwrap(), vec![3]);
        assert_eq!(parse_seeds(" 0, 2,5 ").unwrap(), vec![0, 2, 5]);
        assert_eq!(parse_seeds("5..=5").unwrap(), vec![5]);
        assert_eq!(parse_seeds("10..12,0..=1").unwrap(), vec![10, 11, 0, 1]);
    }

    #[test]
    fn parse_seeds_rejects_bad_lists_clearly() {
        assert!(err(parse_seeds("")).contains("no seeds"));
        assert!(err(parse_seeds("3..3")).contains("`3..3` is empty"));
        assert!(err(parse_seeds("8..0")).contains("`8..0` is reversed"));
        assert!(err(parse_seeds("7..=0")).contains("`7..=0` is reversed"));
        assert!(err(parse_seeds("0..x")).contains("`x` in `0..x` is not a seed"));
        assert!(err(parse_seeds("-1")).contains("not a seed"));
        assert!(err(parse_seeds("..8")).contains("lacks a bound"));
        assert!(err(parse_seeds("0,,1")).contains("item 2"));
        assert!(err(parse_seeds("0..4,3")).contains("seed 3 appears twice"));
        assert!(err(parse_seeds("0..1000000000")).contains("more than"));
    }

    #[test]
    fn shard_parsing_and_errors() {
        assert_eq!(Shard::parse("2/4").unwrap(), Shard { index: 2, count: 4 });
        assert_eq!(" 0 / 1 ".parse::<Shard>().unwrap(), Shard::ALL);
        assert_eq!(Shard::parse("3/8").unwrap().to_string(), "3/8");
        assert!(err(Shard::parse("4/4")).contains("0-based, 0 to 3"));
        assert!(err(Shard::parse("0/0")).contains("count of 0"));
        assert!(err(Shard::parse("3")).contains("form `I/N`"));
        assert!(err(Shard::parse("a/4")).contains("index `a`"));
        assert!(err(Shard::parse("1/-4")).contains("count `-4`"));
    }

    fn slurm(vars: &[(&str, &str)]) -> Result<Option<Shard>> {
        let map: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        Shard::from_lookup(|k| map.get(k).cloned())
    }

    #[test]
    fn slurm_array_variables_give_the_shard() {
        assert_eq!(slurm(&[]).unwrap(), None);
        let full = [(SLURM_ID, "3"), (SLURM_COUNT, "8"), (SLURM_MIN, "0")];
        assert_eq!(slurm(&full).unwrap(), Some(Shard { index: 3, count: 8 }));
        // `--array=1-8`: ids 1..=8 map to shards 0..8.
        assert_eq!(slurm(&[(SLURM_ID, "8"), (SLURM_COUNT, "8"), (SLURM_MIN, "1")]).unwrap(), Some(Shard { index: 7, count: 8 }));
        assert_eq!(slurm(&[(SLURM_ID, "1"), (SLURM_COUNT, "8"), (SLURM_MIN, "1")]).unwrap(), Some(Shard { index: 0, count: 8 }));
        // Unrelated variables do not matter.
        assert_eq!(slurm(&[("SLURM_JOB_ID", "42")]).unwrap(), None);
    }

    #[test]
    fn inconsistent_slurm_variables_are_errors() {
        let e = err(slurm(&[(SLURM_ID, "3")]));
        assert!(e.contains("SLURM_ARRAY_TASK_COUNT and SLURM_ARRAY_TASK_MIN not set"), "{e}");
        assert!(err(slurm(&[(SLURM_ID, "x"), (SLURM_COUNT, "8"), (SLURM_MIN, "0")])).contains("SLURM_ARRAY_TASK_ID=`x`"));
        // `--array=0-7:2`: 4 tasks with ids 0, 2, 4, 6.
        let e = err(slurm(&[(SLURM_ID, "6"), (SLURM_COUNT, "4"), (SLURM_MIN, "0")]));
        assert!(e.contains("index 6 is not below the task count") && e.contains("--array=0-7"), "{e}");
        assert!(err(slurm(&[(SLURM_ID, "0"), (SLURM_COUNT, "4"), (SLURM_MIN, "2")])).contains("below the minimum"));
        assert!(err(slurm(&[(SLURM_ID, "0"), (SLURM_COUNT, "0"), (SLURM_MIN, "0")])).contains("count is 0"));
    }

    #[test]
    fn plan_cells_are_agents_then_envs_then_seeds() {
        let p = plan(&["gcbc", "hiql"], &["m", "l"], &[0, 1]);
        let order: Vec<(String, String, u64)> = p.cells().into_iter().map(|c| (c.agent, c.env, c.seed)).collect();
        let expected = [
            ("gcbc", "m", 0),
            ("gcbc", "m", 1),
            ("gcbc", "l", 0),
            ("gcbc", "l", 1),
            ("hiql", "m", 0),
            ("hiql", "m", 1),
            ("hiql", "l", 0),
            ("hiql", "l", 1),
        ];
        assert_eq!(order, expected.map(|(a, e, s)| (a.to_string(), e.to_string(), s)));
        assert!(err(Plan::new(names(&["a", "a"]), names(&["m"]), vec![0], "quick")).contains("agent `a` is listed twice"));
        assert!(err(Plan::new(names(&["a"]), vec![], vec![0], "quick")).contains("no envs"));
        assert!(err(Plan::new(names(&["a b"]), names(&["m"]), vec![0], "quick")).contains("' ' at column 2"));
        assert!(err(Plan::new(names(&["a"]), names(&["m"]), vec![], "quick")).contains("no seeds"));
    }

    #[test]
    fn shards_partition_the_plan_round_robin() {
        for p in [plan(&["a", "b"], &["x", "y", "z"], &[0, 1, 2, 3]), plan(&["a"], &["x"], &[0, 1, 2])] {
            let all = p.cells();
            for count in 1..=5 {
                let mut owner = vec![0usize; all.len()];
                let mut sizes = Vec::new();
                for index in 0..count {
                    let shard = Shard::new(index, count).unwrap();
                    let cells = p.shard_cells(shard);
                    sizes.push(cells.len());
                    for cell in cells {
                        let i = all.iter().position(|c| *c == cell).unwrap();
                        assert_eq!(i % count, index);
                        owner[i] += 1;
                    }
                }
                assert!(owner.iter().all(|&o| o == 1), "count {count}: {owner:?}");
                let (min, max) = (sizes.iter().min().unwrap(), sizes.iter().max().unwrap());
                assert!(max - min <= 1, "count {count}: unbalanced {sizes:?}");
            }
        }
        // Round-robin: consecutive seeds of one agent and env go to different shards.
        let p = plan(&["a"], &["x"], &[0, 1, 2, 3]);
        assert_eq!(p.shard_cells(Shard::new(1, 2).unwrap()).iter().map(|c| c.seed).collect::<Vec<_>>(), vec![1, 3]);
    }

    #[test]
    fn mean_std_matches_hand_computed_values() {
        assert_eq!(mean_std(&[]), None);
        assert_eq!(mean_std(&[42.0]), Some((42.0, 0.0)));
        // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, squared deviations sum 32, sample variance 32 / 7.
        let (m, s) = mean_std(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]).unwrap();
        assert!((m - 5.0).abs() < 1e-12);
        assert!((s - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        // 50, 60: mean 55, sample std sqrt(50) = 7.0711.
        let (m, s) = mean_std(&[50.0, 60.0]).unwrap();
        assert!((m - 55.0).abs() < 1e-12 && (s - 50f64.sqrt()).abs() < 1e-12);
    }

    /// `text` without its bootstrap intervals (` [lo, hi]`), whose values the bootstrap test
    /// checks.
    fn without_intervals(text: &str) -> String {
        let mut out = String::new();
        let mut rest = text;
        while let Some(start) = rest.find(" [") {
            out.push_str(&rest[..start]);
            rest = &rest[start + rest[start..].find(']').expect("a closed interval") + 1..];
        }
        out + rest
    }

    fn small_table() -> Table {
        let p = plan(&["gcbc", "hiql"], &["antmaze-medium-diverse-v0", "antmaze-large-diverse-v0"], &[0, 1, 2]);
        let results = [
            // gcbc on medium: all three seeds, 50 %, 60 %, 70 %: 60.0 ± 10.0.
            result("gcbc", "antmaze-medium-diverse-v0", 0, 0.5),
            result("gcbc", "antmaze-medium-diverse-v0", 1, 0.6),
            result("gcbc", "antmaze-medium-diverse-v0", 2, 0.7),
            // hiql on medium: two seeds, 80 %, 90 %: 85.0 ± 7.07 (2/3).
            result("hiql", "antmaze-medium-diverse-v0", 0, 0.8),
            result("hiql", "antmaze-medium-diverse-v0", 2, 0.9),
            // gcbc on large: one seed, 12.34 %: 12.3 (1/3), no std; hiql on large: none.
            result("gcbc", "antmaze-large-diverse-v0", 1, 0.1234),
        ];
        Table::new(&p, &results).unwrap()
    }

    #[test]
    fn table_entries_hold_the_statistics() {
        let t = small_table();
        let e = t.entry("antmaze-medium-diverse-v0", "gcbc").unwrap();
        assert_eq!((e.n, e.planned), (3, 3));
        assert!((e.mean.unwrap() - 60.0).abs() < 1e-9 && (e.std.unwrap() - 10.0).abs() < 1e-9);
        let e = t.entry("antmaze-medium-diverse-v0", "hiql").unwrap();
        assert_eq!(e.per_seed.iter().map(|s| s.seed).collect::<Vec<_>>(), vec![0, 2]);
        assert_eq!(without_intervals(&e.render()), "85.0 ± 7.1 (2/3)");
        let [lo, hi] = e.ci95.unwrap();
        assert!(lo < 85.0 && 85.0 < hi && e.render().contains(&format!("[{lo:.1}, {hi:.1}]")), "{}", e.render());
        let e = t.entry("antmaze-large-diverse-v0", "hiql").unwrap();
        assert_eq!((e.n, e.mean, e.std), (0, None, None));
        assert_eq!(t.progress(), (6, 12));
        assert!(!t.is_complete());
    }

    #[test]
    fn markdown_shows_full_partial_and_missing_entries() {
        let md = small_table().to_markdown();
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(lines[0], "| env | gcbc | hiql |");
        assert_eq!(lines[1], "|---|---|---|");
        assert_eq!(without_intervals(lines[2]), "| antmaze-medium-diverse-v0 | 60.0 ± 10.0 | 85.0 ± 7.1 (2/3) |");
        assert_eq!(without_intervals(lines[3]), "| antmaze-large-diverse-v0 | 12.3 (1/3) | – |");
        assert_eq!(lines[4], "");
        assert!(lines[5].contains("over 3 seeds") && lines[5].contains("preset `quick`") && lines[5].contains("6/12"));
    }

    #[test]
    fn csv_and_json_are_machine_readable() {
        let t = small_table();
        let csv = t.to_csv();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], "env,agent,n,mean,std,ci95_low,ci95_high,seeds,mean_final_distance");
        assert_eq!(lines.len(), 5);
        assert!(lines[1].starts_with("antmaze-medium-diverse-v0,gcbc,3,"));
        assert!(lines[1].ends_with(",0 1 2,"), "no distances recorded: {}", lines[1]);
        assert_eq!(lines[4], "antmaze-large-diverse-v0,hiql,0,,,,,,");
        let fields: Vec<&str> = lines[2].split(',').collect();
        assert_eq!(fields[..3], ["antmaze-medium-diverse-v0", "hiql", "2"]);
        assert!((fields[3].parse::<f64>().unwrap() - 85.0).abs() < 1e-9);
        assert!((fields[4].parse::<f64>().unwrap() - 50f64.sqrt()).abs() < 1e-9);

        let json: serde_json::Value = serde_json::from_str(&t.to_json().unwrap()).unwrap();
        let hiql = &json["entries"][1];
        assert_eq!(hiql["agent"], "hiql");
        assert_eq!(hiql["per_seed"][1]["seed"], 2);
        assert!((hiql["per_seed"][1]["success"].as_f64().unwrap() - 90.0).abs() < 1e-9);
        assert!(json["entries"][3]["mean"].is_null());
        let back: Table = serde_json::from_value(json).unwrap();
        assert_eq!(back, t);
    }

    #[test]
    fn eval_at_train_entries_share_their_training_run_and_shard() {
        let envs = parse_list("antmaze-u-diverse-v0,random-antmaze-u-v0@antmaze-u-diverse-v0,antmaze-w-diverse-v0").unwrap();
        let plan = Plan::new(vec!["gcbc".into(), "hiql".into()], envs, vec![0, 1], "quick").unwrap();
        let cell = &plan.cells()[2];
        assert_eq!((cell.eval_env(), cell.train_env()), ("random-antmaze-u-v0", "antmaze-u-diverse-v0"));
        assert_eq!(cell.run_name(), "gcbc__antmaze-u-diverse-v0__seed0");
        assert_eq!(cell.run_name(), plan.cells()[0].run_name());
        assert_ne!(cell.file_name(), plan.cells()[0].file_name());
        let plain = &plan.cells()[4];
        assert_eq!((plain.eval_env(), plain.train_env()), ("antmaze-w-diverse-v0", "antmaze-w-diverse-v0"));
        // 12 cells, 8 distinct runs; each run's cells land in one shard, and every cell in one.
        for count in 1..=4 {
            let shards: Vec<Vec<Cell>> = (0..count).map(|index| plan.shard_cells(Shard { index, count })).collect();
            assert_eq!(shards.iter().map(Vec::len).sum::<usize>(), 12);
            for cell in plan.cells() {
                let owners: Vec<usize> = (0..count).filter(|&k| shards[k].iter().any(|c| c.run_name() == cell.run_name())).collect();
                assert_eq!(owners.len(), 1, "{cell} with {count} shards: {owners:?}");
            }
            // Run by run: once a shard moves on from a run, none of its cells come later.
            for shard in &shards {
                let mut done: Vec<String> = Vec::new();
                for cell in shard {
                    if done.last() != Some(&cell.run_name()) {
                        assert!(!done.contains(&cell.run_name()), "{cell} with {count} shards comes after its run's other cells");
                        done.push(cell.run_name());
                    }
                }
            }
        }
        for bad in ["@antmaze-u-v0", "random-antmaze-u-v0@", "a@b@c", "a@a", "a b@c"] {
            assert!(Plan::new(vec!["gcbc".into()], vec![bad.into()], vec![0], "quick").is_err(), "{bad}");
        }
    }

    #[test]
    fn file_names_are_plain_and_never_collide() {
        let cell = |a: &str, e: &str| Cell { agent: a.into(), env: e.into(), seed: 3 };
        assert_eq!(cell("gcbc", "antmaze-medium-diverse-v0").file_name(), "gcbc__antmaze-medium-diverse-v0__seed3.json");
        assert_eq!(cell("gc_iql", "lab/maze-v0").file_name(), "gc_iql__lab%2Fmaze-v0__seed3.json");
        let tricky = [cell("a_", "b"), cell("a", "_b"), cell("a__b", "c"), cell("a", "b__c"), cell("a_", "_b"), cell("a", "b")];
        let files: BTreeSet<String> = tricky.iter().map(Cell::file_name).collect();
        assert_eq!(files.len(), tricky.len(), "{files:?}");
        assert!(files.iter().all(|f| f.matches("__").count() == 2), "{files:?}");
    }

    #[test]
    fn settings_parse_json_lists_as_one_value_and_refuse_what_a_column_cannot_show() {
        let s = Setting::parse("actor.hidden=[256,256], [512,512]").unwrap();
        assert_eq!((s.path.as_str(), s.values.clone(), s.is_axis()), ("actor.hidden", names(&["[256,256]", "[512,512]"]), true));
        assert!(!Setting::parse("low_temperature=1").unwrap().is_axis());
        for bad in ["low_temperature", "=1", "a b=1", "x=1,,2", "x=1,1", "x=a|b", "x=1 2", "x=50%", "x=,"] {
            assert!(Setting::parse(bad).is_err(), "{bad}");
        }
        let many = format!("x={}", (0..=MAX_SWEEP_VALUES).map(|k| k.to_string()).collect::<Vec<_>>().join(","));
        assert!(format!("{:#}", Setting::parse(&many).unwrap_err()).contains("at most"));
    }

    #[test]
    fn sweep_axes_make_labelled_columns_with_their_own_cells_and_runs() {
        let sets = ["optimizer.lr=0.001,0.0001", "actor.hidden=[16,16]", "sampler.discount=0.9,0.99"].map(|s| Setting::parse(s).unwrap());
        let p = plan(&["gcbc", "hiql"], &["antmaze-medium-v0"], &[0, 1]).with_sets(sets.to_vec()).unwrap();
        let columns = p.columns();
        assert_eq!(columns.len(), 8);
        assert_eq!(columns[0].label, "gcbc[optimizer.lr=0.001,sampler.discount=0.9]");
        assert_eq!(columns[0].overrides, names(&["actor.hidden=[16,16]", "optimizer.lr=0.001", "sampler.discount=0.9"]));
        assert_eq!(columns[7].label, "hiql[optimizer.lr=0.0001,sampler.discount=0.99]");
        let cells = p.cells();
        assert_eq!(cells.len(), 16);
        let runs: BTreeSet<String> = cells.iter().map(Cell::run_name).collect();
        assert_eq!(runs.len(), 16, "every column and seed trains its own run");
        assert!(cells.iter().all(|c| c.file_name().matches("__").count() == 2 && !c.file_name().contains(['[', '=', ',', ']'])));
        assert_eq!(cells[0].file_name(), "gcbc%5Boptimizer.lr%3D0.001%2Csampler.discount%3D0.9%5D__antmaze-medium-v0__seed0.json");
        assert!(p.contains(&cells[5]) && !p.contains(&Cell { agent: "gcbc".into(), env: "antmaze-medium-v0".into(), seed: 0 }));
        // A fixed setting alone keeps the agents' names as the labels.
        let fixed = plan(&["gcbc"], &["e"], &[0]).with_sets(vec![sets[1].clone()]).unwrap();
        assert_eq!((fixed.columns()[0].label.as_str(), fixed.columns()[0].overrides.clone()), ("gcbc", names(&["actor.hidden=[16,16]"])));
        // The plan records its settings; a plan without any reads and writes as before.
        assert!(!serde_json::to_string(&plan(&["gcbc"], &["e"], &[0])).unwrap().contains("sets"));
        let err = p.check_same(&plan(&["gcbc", "hiql"], &["antmaze-medium-v0"], &[0, 1]), std::path::Path::new("plan.json")).unwrap_err();
        assert!(err.to_string().contains("--set optimizer.lr=0.001,0.0001"), "{err}");
        let twice = plan(&["gcbc"], &["e"], &[0]).with_sets(vec![sets[0].clone(), sets[0].clone()]);
        assert!(twice.unwrap_err().to_string().contains("set twice"));
        let wide = (0..3).map(|k| Setting::parse(&format!("f{k}=1,2,3,4,5,6,7")).unwrap()).collect();
        assert!(plan(&["gcbc"], &["e"], &[0]).with_sets(wide).unwrap_err().to_string().contains("at most"));
        // The table's columns are the labels; the CSV quotes the ones with commas.
        let table = Table::new(&p, &[]).unwrap();
        assert_eq!(table.agents, columns.iter().map(|c| c.label.clone()).collect::<Vec<_>>());
        assert!(table.to_csv().lines().nth(1).unwrap().starts_with("antmaze-medium-v0,\"gcbc[optimizer.lr=0.001,sampler.discount=0.9]\",0,"));
    }

    /// `result` with a final distance and a curve point at 500 updates.
    fn with_distances(mut r: CellResult, last: f64, at_500: f64) -> CellResult {
        r.mean_final_distance = Some(last);
        r.curve = vec![crate::train::CurvePoint { steps: 500, success_rate: r.success_rate / 2.0, episodes: 10, mean_final_distance: at_500 }];
        r
    }

    #[test]
    fn tables_give_the_mean_final_distance_where_every_seed_has_one() {
        let p = plan(&["gcbc", "hiql"], &["m"], &[0, 1]);
        let results = [
            with_distances(result("gcbc", "m", 0, 0.0), 40.0, 50.0),
            with_distances(result("gcbc", "m", 1, 0.0), 30.0, 44.0),
            // hiql's seed 1 is a cell from before distances: no final distance for hiql.
            with_distances(result("hiql", "m", 0, 0.1), 20.0, 25.0),
            CellResult { mean_final_distance: None, ..with_distances(result("hiql", "m", 1, 0.1), 0.0, 27.0) },
        ];
        let t = Table::new(&p, &results).unwrap();
        let gcbc = t.entry("m", "gcbc").unwrap();
        assert_eq!((gcbc.mean_final_distance, gcbc.curve[0].mean_final_distance), (Some(35.0), Some(47.0)));
        assert_eq!(gcbc.per_seed.iter().map(|s| s.mean_final_distance).collect::<Vec<_>>(), [Some(40.0), Some(30.0)]);
        let hiql = t.entry("m", "hiql").unwrap();
        assert_eq!((hiql.mean_final_distance, hiql.curve[0].mean_final_distance), (None, Some(26.0)));
        assert!(t.has_distances());
        let md = t.to_markdown();
        let distance_table = &md[md.match_indices("| env |").nth(1).expect("a second table").0..];
        assert!(distance_table.contains("| m | 500 | 47.0 | 26.0 |"), "{md}");
        assert!(distance_table.contains("| m | 1000 (final) | 35.0 | – |"), "{md}");
        // Both agents fail alike; the distance table is where gcbc's 0 % still differs from
        // another 0 %. The CSV ends each line with it.
        assert!(t.to_csv().lines().nth(1).unwrap().ends_with(",0 1,35"), "{}", t.to_csv());
        let back: Table = serde_json::from_str(&t.to_json().unwrap()).unwrap();
        assert_eq!(back, t);
        // A table without any distance has no distance table.
        assert!(!small_table().has_distances() && !small_table().to_markdown().contains("Mean distance"));
        // A cell with an impossible distance is never written.
        let dir = TempDir::new("distance");
        let e = err(write_cell(&dir.0, &with_distances(result("a", "m", 0, 0.5), f64::NAN, 1.0)));
        assert!(e.contains("not a finite distance"), "{e}");
        let e = err(write_cell(&dir.0, &with_distances(result("a", "m", 0, 0.5), 1.0, -2.0)));
        assert!(e.contains("at step 500"), "{e}");
    }

    #[test]
    fn fill_distances_reads_only_the_evaluation_the_cell_came_from() {
        let dir = TempDir::new("fill");
        let run = dir.0.join("runs").join("gcbc__l__seed0");
        std::fs::create_dir_all(&run).unwrap();
        // The own-env cell and the EVAL@TRAIN cell of one run read two reports of that run.
        let own = CellResult { run_dir: run.display().to_string(), ..result("gcbc", "l", 0, 0.3) };
        let other = CellResult { env: "r@l".into(), ..own.clone() };
        let report = |env: &str, successes: usize, distance: f64| {
            serde_json::json!({"env": env, "checkpoint_step": 1000, "episodes": 10, "successes": successes, "success_rate": successes as f64 / 10.0,
                "per_task_success": [0.3], "mean_final_distance": distance, "seconds": 1.0})
            .to_string()
        };
        std::fs::write(run.join("eval.json"), report("l", 3, 12.5)).unwrap();
        std::fs::write(run.join("eval@r.json"), report("r", 3, 30.0)).unwrap();
        write_cell(&dir.0, &own).unwrap();
        write_cell(&dir.0, &other).unwrap();
        assert_eq!(fill_distances(&dir.0).unwrap(), 2);
        let distances: Vec<Option<f64>> = read_cells(&dir.0).unwrap().into_iter().map(|(_, r)| r.mean_final_distance).collect();
        assert_eq!(distances, vec![Some(12.5), Some(30.0)]);
        // Filled cells are left alone: the reports may go now.
        std::fs::remove_file(run.join("eval.json")).unwrap();
        assert_eq!(fill_distances(&dir.0).unwrap(), 0);

        // A report of another evaluation (here 4 successes, not the cell's 3) is refused, and
        // so is a missing one; no cell is rewritten when one cannot be filled.
        write_cell(&dir.0, &own).unwrap();
        write_cell(&dir.0, &other).unwrap();
        std::fs::write(run.join("eval@r.json"), report("r", 4, 30.0)).unwrap();
        let e = err(fill_distances(&dir.0));
        assert!(e.contains("eval.json") && e.contains("run directory is gone"), "{e}");
        std::fs::write(run.join("eval.json"), report("l", 3, 12.5)).unwrap();
        let e = err(fill_distances(&dir.0));
        assert!(e.contains("is not the evaluation of gcbc on r@l seed 0") && e.contains("4 of 10"), "{e}");
        assert!(read_cells(&dir.0).unwrap().iter().all(|(_, r)| r.mean_final_distance.is_none()));
    }

    #[test]
    fn cell_files_round_trip_and_mark_cells_finished() {
        let dir = TempDir::new("cells");
        let r = result("hiql", "ns/antmaze-medium-v0", 4, 0.75);
        let cell = r.cell();
        assert!(!is_finished(&dir.0, &cell, "quick").unwrap());
        let path = write_cell(&dir.0, &r).unwrap();
        assert_eq!(path, dir.0.join("cells").join("hiql__ns%2Fantmaze-medium-v0__seed4.json"));
        assert_eq!(read_cell(&path).unwrap(), r);
        assert!(is_finished(&dir.0, &cell, "quick").unwrap());
        let e = err(is_finished(&dir.0, &cell, "full"));
        assert!(e.contains("belongs to a different preset"), "{e}");
        assert_eq!(read_cells(&dir.0).unwrap(), vec![(path.clone(), r.clone())]);

        // A file under another cell's name is an error, not a finished cell.
        let other = Cell { seed: 5, ..cell.clone() };
        std::fs::copy(&path, other.path(&dir.0)).unwrap();
        assert!(err(is_finished(&dir.0, &other, "quick")).contains("was it renamed"));
        // So is a broken file, and a result out of range is never written.
        std::fs::write(&path, "{").unwrap();
        assert!(err(is_finished(&dir.0, &cell, "quick")).contains("delete it to rerun"));
        assert!(err(write_cell(&dir.0, &result("a", "m", 0, 1.5))).contains("not in [0, 1]"));
    }

    #[test]
    fn plan_save_load_and_agreement() {
        let dir = TempDir::new("plan");
        let p = plan(&["gcbc", "hiql"], &["antmaze-medium-diverse-v0"], &[0, 1, 2]);
        assert!(err(Plan::load(&dir.0)).contains("out dir"));
        p.save_or_check(&dir.0).unwrap();
        assert_eq!(Plan::load(&dir.0).unwrap(), p);
        p.save_or_check(&dir.0).unwrap();
        let more_seeds = plan(&["gcbc", "hiql"], &["antmaze-medium-diverse-v0"], &[0, 1, 2, 3]);
        let e = err(more_seeds.save_or_check(&dir.0));
        assert!(e.contains("a different matrix") && e.contains("seeds 0,1,2,3 vs 0,1,2"), "{e}");
        let other_preset = Plan { preset: "full".into(), ..p.clone() };
        assert!(err(other_preset.save_or_check(&dir.0)).contains("belongs to a different preset"));
        assert_eq!(Plan::load(&dir.0).unwrap(), p);
    }

    #[test]
    fn merge_gathers_shard_dirs() {
        let root = TempDir::new("merge");
        let p = plan(&["gcbc", "hiql"], &["m", "l"], &[0, 1]);
        let shards = [root.0.join("shard0"), root.0.join("shard1")];
        let all: Vec<CellResult> = p.cells().iter().enumerate().map(|(i, c)| result(&c.agent, &c.env, c.seed, i as f64 / 10.0)).collect();
        for (index, dir) in shards.iter().enumerate() {
            p.save_or_check(dir).unwrap();
            for cell in p.shard_cells(Shard::new(index, 2).unwrap()) {
                // Shard 1 is one cell short: hiql on l, seed 1 (the last cell) never finished.
                if cell != p.cells()[7] {
                    write_cell(dir, all.iter().find(|r| r.cell() == cell).unwrap()).unwrap();
                }
            }
        }
        // An identical copy of a shard-0 cell in shard 1 is fine.
        write_cell(&shards[1], &all[0]).unwrap();

        let out = root.0.join("merged");
        let table = merge(&shards, &out).unwrap();
        assert_eq!(Plan::load(&out).unwrap(), p);
        assert_eq!(read_cells(&out).unwrap().len(), 7);
        assert_eq!(table, Table::new(&p, &all[..7]).unwrap());
        assert_eq!(table.progress(), (7, 8));
        assert_eq!(without_intervals(&table.entry("l", "hiql").unwrap().render()), "60.0 (1/2)");
        assert_eq!(without_intervals(&table.entry("m", "gcbc").unwrap().render()), "5.0 ± 7.1");

        write_table(&out, &table).unwrap();
        assert_eq!(std::fs::read_to_string(out.join("table.md")).unwrap(), table.to_markdown());
        assert_eq!(std::fs::read_to_string(out.join("table.csv")).unwrap(), table.to_csv());
        let back: Table = serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).unwrap()).unwrap();
        assert_eq!(back, table);

        // The common cluster case: one shared dir, merged into itself; also a re-merge of out.
        assert_eq!(merge(std::slice::from_ref(&out), &out).unwrap(), table);
        assert_eq!(load_table(&out).unwrap(), table);
    }

    #[test]
    fn merge_detects_conflicts_and_plan_mismatches() {
        let root = TempDir::new("conflict");
        let p = plan(&["gcbc"], &["m"], &[0, 1]);
        let (a, b) = (root.0.join("a"), root.0.join("b"));
        p.save_or_check(&a).unwrap();
        p.save_or_check(&b).unwrap();
        write_cell(&a, &result("gcbc", "m", 0, 0.5)).unwrap();
        write_cell(&b, &result("gcbc", "m", 0, 0.6)).unwrap();
        let out = root.0.join("out");
        let e = err(merge(&[a.clone(), b.clone()], &out));
        assert!(e.contains("two different results for gcbc on m seed 0"), "{e}");
        assert!(e.contains("a/cells/gcbc__m__seed0.json") && e.contains("b/cells/gcbc__m__seed0.json"), "{e}");
        assert!(!out.exists(), "a failed merge writes nothing");

        // Shards of different benches do not merge.
        let c = root.0.join("c");
        plan(&["gcbc"], &["m"], &[0, 1, 2]).save_or_check(&c).unwrap();
        let e = err(merge(&[a.clone(), c], &out));
        assert!(e.contains("are not shards of one bench") && e.contains("a different matrix"), "{e}");
        // Nor does a dir without a plan.
        assert!(err(merge(&[root.0.join("missing")], &out)).contains("missing"));

        // A cell of another preset is an error too.
        let mut other = result("gcbc", "m", 1, 0.5);
        other.preset = "full".into();
        write_cell(&a, &other).unwrap();
        assert!(err(merge(std::slice::from_ref(&a), &out)).contains("preset `full`"));
        // Conflicting duplicates are also caught when building a table directly.
        let e = err(Table::new(&p, &[result("gcbc", "m", 0, 0.5), result("gcbc", "m", 0, 0.6)]));
        assert!(e.contains("two different results"), "{e}");
    }

    #[test]
    fn bootstrap_intervals_cover_seed_and_episode_noise() {
        assert_eq!(bootstrap_ci95(&[]), None);
        assert_eq!(bootstrap_ci95(&[(100.0, 50), (100.0, 50)]), Some([100.0, 100.0]));
        // One seed at 50 % of 10 episodes: the binomial's 2.5 and 97.5 percentiles, 20 and 80 %.
        let [lo, hi] = bootstrap_ci95(&[(50.0, 10)]).unwrap();
        assert!((10.0..=30.0).contains(&lo) && (70.0..=90.0).contains(&hi), "[{lo}, {hi}]");
        // More episodes narrow it; the same input gives the same interval.
        let [lo1000, hi1000] = bootstrap_ci95(&[(50.0, 1000)]).unwrap();
        assert!(hi1000 - lo1000 < 0.25 * (hi - lo), "[{lo1000}, {hi1000}]");
        assert_eq!(bootstrap_ci95(&[(50.0, 10)]), Some([lo, hi]));
        // Seeds at 0, 0 and 100 %: all three drawn at 0 % happens 30 % of the time, at 100 % 3.7 %.
        assert_eq!(bootstrap_ci95(&[(0.0, 1000), (0.0, 1000), (100.0, 1000)]), Some([0.0, 100.0]));
    }

    #[test]
    fn iqm_trims_a_quarter_at_each_end_and_bootstraps_within_envs() {
        assert_eq!(iqm(&[]), None);
        // scipy.stats.trim_mean([0, 10, 20, 30, 100, 40, 50, 60], 0.25) == 35.0: 0, 10 and 60, 100 cut.
        assert_eq!(iqm(&[0.0, 10.0, 20.0, 30.0, 100.0, 40.0, 50.0, 60.0]), Some(35.0));
        // Fewer than four values cut nothing.
        assert_eq!(iqm(&[0.0, 30.0, 90.0]), Some(40.0));
        assert_eq!(iqm_ci95(&[vec![], vec![]]), None);
        // Every run equal: a point interval. One broken seed barely moves the IQM.
        assert_eq!(iqm_ci95(&[vec![50.0; 3], vec![50.0; 3]]), Some((50.0, [50.0, 50.0])));
        let (point, [lo, hi]) = iqm_ci95(&[vec![40.0, 50.0, 60.0, 0.0], vec![45.0, 55.0, 50.0, 50.0]]).unwrap();
        // Sorted: 0, 40, 45, 50, 50, 50, 55, 60; the middle four average 48.75.
        assert_eq!(point, 48.75);
        assert!(lo <= point && point <= hi && lo >= 0.0 && hi <= 60.0, "[{lo}, {hi}]");
        // An env without scores is skipped, not counted as zeros.
        assert_eq!(iqm_ci95(&[vec![], vec![80.0, 80.0]]), Some((80.0, [80.0, 80.0])));
    }

    #[test]
    fn table_leaves_out_unplanned_cells() {
        let p = plan(&["gcbc"], &["m"], &[0]);
        let t = Table::new(&p, &[result("gcbc", "m", 0, 1.0), result("gcbc", "m", 9, 0.0), result("hiql", "m", 0, 0.0)]).unwrap();
        assert_eq!(t.entry("m", "gcbc").unwrap().render(), "100.0 [100.0, 100.0]");
        assert_eq!(t.unplanned.len(), 2);
        assert!(t.is_complete());
    }
}
