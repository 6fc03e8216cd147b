"""Datasets: OGBench's own loader reads what `waymark.collect` writes, and
`waymark.load_dataset` returns the same arrays; damaged files raise ValueError."""

import numpy as np
import ogbench.utils
import pytest

import waymark


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / "point.npz"
    report = waymark.collect("pointmaze-medium-navigate-v0", episodes=4, steps=100, seed=2, out=out)
    assert report["reused"] is False and report["transitions"] == 400
    assert waymark.collect("pointmaze-medium-navigate-v0", episodes=4, steps=100, seed=2, out=out)["reused"] is True
    return report


@pytest.mark.parametrize("compact", [False, True])
@pytest.mark.parametrize("add_info", [False, True])
@pytest.mark.parametrize("split", ["train", "val"])
def test_load_dataset_matches_ogbench(collected, compact, add_info, split):
    path = collected["path"] if split == "train" else collected["val_path"]
    theirs = ogbench.utils.load_dataset(path, compact_dataset=compact, add_info=add_info)
    ours = waymark.load_dataset(collected["path"], compact_dataset=compact, add_info=add_info, split=split)
    assert sorted(ours) == sorted(theirs)
    for key in theirs:
        assert ours[key].dtype == theirs[key].dtype and np.array_equal(ours[key], theirs[key]), key
    episodes = 4 if split == "train" else 1
    assert len(ours["observations"]) == episodes * (101 if compact else 100)


def test_an_id_collects_into_the_cache_and_make_env_and_datasets_returns_both_splits(tmp_path, monkeypatch):
    monkeypatch.setenv("WAYMARK_DATA", str(tmp_path))
    env, train, val = waymark.make_env_and_datasets("pointmaze-medium-navigate-v0", episodes=3, steps=50)
    assert env.observation_space.shape == train["observations"].shape[1:]
    assert len(train["observations"]) == 3 * 50 and len(val["observations"]) == 50
    assert len(list(tmp_path.rglob("*.npz"))) == 2
    with pytest.raises(ValueError, match="bound to no dataset kind"):
        waymark.collect("pointmaze-medium-v0", episodes=2, steps=10)
    with pytest.raises(ValueError, match="bound to navigate data"):
        waymark.collect("pointmaze-medium-navigate-v0", kind="diverse", episodes=2, steps=10)


def test_damaged_files_raise_value_errors(collected, tmp_path):
    data = open(collected["path"], "rb").read()
    for cut in [0, 10, len(data) // 2, len(data) - 1]:
        path = tmp_path / f"cut{cut}.npz"
        path.write_bytes(data[:cut])
        with pytest.raises(ValueError, match=str(path)):
            waymark.load_dataset(path)
    with pytest.raises(ValueError, match="HDF5 needs the CLI"):
        waymark.load_dataset(tmp_path / "d4rl.hdf5")
    with pytest.raises(ValueError, match="split"):
        waymark.load_dataset(collected["path"], split="test")
