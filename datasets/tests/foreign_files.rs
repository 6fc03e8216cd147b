//! Files written by the original tools (h5py for D4RL's layout, `np.savez_compressed` for
//! OGBench's), read by waymark's readers. `tests/fixtures/make_fixtures.py` wrote them.

use std::path::PathBuf;

use waymark_datasets::{read_dataset, read_npz_with_val};

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name)
}

/// Row r, column c of the fixtures' observations is r + c / 100.
fn expected(r: usize, c: usize) -> f32 {
    (r as f64 + c as f64 / 100.0) as f32
}

#[test]
fn d4rl_hdf5_written_by_h5py() {
    let d = read_dataset(&fixture("d4rl-antmaze-small.hdf5")).unwrap();
    assert_eq!((d.rows(), d.obs_dim(), d.action_dim()), (15, 29, 8));
    // Trajectories end at the timeouts, not at D4RL's goal-flag terminals.
    assert_eq!(d.trajectories().collect::<Vec<_>>(), vec![0..5, 5..10, 10..15]);
    assert_eq!(d.num_transitions(), 12);
    for r in [0, 7, 14] {
        assert_eq!(d.observations().row(r)[3], expected(r, 3));
    }
    assert_eq!(d.qvel().unwrap().row(2)[0], expected(2, 0) + 1000.0);
    assert_eq!(d.goals().unwrap().row(4), &[7.0, 7.0]);
    assert_eq!(d.actions().row(9), &[0.25; 8]);
}

#[test]
fn ogbench_npz_written_by_numpy_with_its_val_twin() {
    let (train, val) = read_npz_with_val(&fixture("ogbench-antmaze-small.npz")).unwrap();
    assert_eq!((train.rows(), train.num_trajectories(), train.num_transitions()), (24, 4, 20));
    assert_eq!(train.observations().row(23)[28], expected(23, 28));
    assert_eq!(train.qpos().unwrap().cols(), 15);
    assert!(train.metadata.is_none());
    let val = val.expect("the -val twin is found next to the file");
    assert_eq!((val.rows(), val.num_trajectories()), (6, 1));
}
