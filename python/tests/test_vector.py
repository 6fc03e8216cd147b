"""The vector env against Gymnasium's own SyncVectorEnv over `waymark.make`: the same
observations, rewards, flags and infos, bit for bit, in every autoreset mode."""

import gymnasium
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv

import waymark


def assert_same(ours, theirs, where="infos"):
    """Equal values, dtypes and shapes, recursively through dicts and object arrays."""
    if isinstance(theirs, dict):
        assert isinstance(ours, dict) and sorted(ours) == sorted(theirs), where
        for key in theirs:
            assert_same(ours[key], theirs[key], f"{where}[{key!r}]")
    elif isinstance(theirs, np.ndarray) and theirs.dtype == object:
        assert ours.dtype == object and ours.shape == theirs.shape, where
        for i, (a, b) in enumerate(zip(ours, theirs)):
            assert (a is None) == (b is None), f"{where}[{i}]"
            if b is not None:
                assert_same(a, b, f"{where}[{i}]")
    else:
        ours, theirs = np.asarray(ours), np.asarray(theirs)
        assert ours.dtype == theirs.dtype and ours.shape == theirs.shape, f"{where}: {ours.dtype}{ours.shape} vs {theirs.dtype}{theirs.shape}"
        assert np.array_equal(ours, theirs), where


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("robot", ["ant", "point"])
def test_matches_sync_vector_env(mode, robot, tiny_maze):
    env_id, n = f"random-{robot}maze-tiny-v0", 3
    ours = waymark.make_vec(env_id, n, autoreset_mode=mode, maze_file=tiny_maze)
    theirs = SyncVectorEnv([lambda: waymark.make(env_id, maze_file=tiny_maze)] * n, autoreset_mode=mode)
    assert ours.observation_space == theirs.observation_space and ours.action_space == theirs.action_space
    assert ours.metadata["autoreset_mode"] == theirs.metadata["autoreset_mode"] == mode
    for a, b in zip(ours.reset(seed=11), theirs.reset(seed=11)):
        assert_same(a, b, "reset")
    rng = np.random.default_rng(0)
    ended = 0
    # 20-step episodes: 45 steps end two episodes of every sub-env.
    for t in range(45):
        actions = rng.uniform(-1, 1, size=ours.action_space.shape).astype(np.float32)
        a, b = ours.step(actions), theirs.step(actions)
        for name, x, y in zip(["obs", "rewards", "terminated", "truncated", "infos"], a, b):
            assert_same(x, y, f"step {t} {name}")
        done = b[2] | b[3]
        ended += int(done.sum())
        if mode == AutoresetMode.DISABLED and done.any():
            options = {"reset_mask": done}
            for x, y in zip(ours.reset(options=dict(options)), theirs.reset(options=dict(options))):
                assert_same(x, y, f"masked reset at {t}")
    assert ended >= 2 * n


def test_vector_env_errors():
    envs = waymark.make_vec("antmaze-medium-v0", 2)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        envs.step(np.zeros((3, 8)))
    with pytest.raises(ValueError, match="dtype"):
        envs.step(np.full((2, 8), "x"))
    with pytest.raises(ValueError, match=r"sub-env 1: action\[0\] is inf"):
        envs.step(np.array([[0.0] * 8, [np.inf] + [0.0] * 7]))
    with pytest.raises(ValueError, match="autoreset mode"):
        waymark.make_vec("antmaze-medium-v0", 2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="num_envs"):
        waymark.make_vec("antmaze-medium-v0", 0)
    with pytest.raises(ValueError, match="reset_mask"):
        envs.reset(options={"reset_mask": np.zeros(2, dtype=bool)})
    with pytest.raises(KeyError):
        waymark.make_vec("antmaze-nowhere-v0", 2)
    # Gymnasium's own vector API accepts the env.
    assert isinstance(envs, gymnasium.vector.VectorEnv)


def test_each_sub_env_can_take_its_own_task():
    envs = waymark.make_vec("random-antmaze-medium-v0", 3, autoreset_mode="Disabled")
    _, info = envs.reset(seed=0, options={"task": [4, None, 49]})
    assert info["task"].tolist() == [4, 0, 49]
    envs.step(np.zeros((3, 8)))
    _, info = envs.reset(options={"reset_mask": np.array([False, True, False]), "task": [None, 7, None]})
    assert info["_task"].tolist() == [False, True, False] and info["task"][1] == 7
    with pytest.raises(ValueError, match="3 sub-envs"):
        envs.reset(options={"task": [1, 2]})
    with pytest.raises(ValueError, match="task index"):
        envs.reset(options={"task": [0, 50, 1]})


def test_step_releases_the_gil():
    """Other Python threads run while the Rust threads step: a thread counting in a loop moves on
    during a `step` call. The switch interval is set far beyond the test's length, so the only
    way the counting thread gets the GIL from the main thread is the main thread letting go of
    it: the count cannot move between two reads around a call that holds it."""
    import sys
    import threading
    import time

    envs = waymark.make_vec("antmaze-medium-v0", 64)
    envs.reset(seed=0)
    actions = np.zeros((64, 8), dtype=np.float64)
    count, stop, running = [0], threading.Event(), threading.Event()

    def spin():
        running.set()
        while not stop.is_set():
            count[0] += 1
            if count[0] % 1000 == 0:
                time.sleep(0)  # lets the main thread have the GIL back between its calls

    interval = sys.getswitchinterval()
    sys.setswitchinterval(60.0)
    thread = threading.Thread(target=spin)
    try:
        thread.start()
        running.wait()
        moved = []
        for _ in range(5):
            before = count[0]
            envs.step(actions)
            moved.append(count[0] - before)
    finally:
        stop.set()
        thread.join()
        sys.setswitchinterval(interval)
        envs.close()
    assert min(moved) > 0, moved
