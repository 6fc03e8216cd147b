"""The single env: Gymnasium's own checker on every id, bit-identity with `waymark replay`,
rendering, user mazes, and clear errors for bad input."""

import os
import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import waymark

# The D4RL ant's and the point's velocities have no bound (as in Gymnasium's MuJoCo envs and
# OGBench's): the checker's two warnings about infinite Box bounds are the only ones allowed.
UNBOUNDED = ("space minimum value is -infinity", "space maximum value is infinity")


@pytest.mark.parametrize("env_id", waymark.env_ids())
def test_gymnasium_check_env_passes(env_id):
    env = gymnasium.make(f"waymark/{env_id}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    unexpected = [str(w.message) for w in caught if not any(text in str(w.message) for text in UNBOUNDED)]
    assert unexpected == []
    env.close()


@pytest.mark.parametrize("env_id", ["antmaze-medium-v0", "pointmaze-large-v0", "random-antmaze-ultra-v0"])
def test_a_seeded_episode_is_bit_identical_to_waymark_replay(env_id, tmp_path, waymark_bin):
    env = waymark.make(env_id)
    env.reset(seed=7, options={"task": env.num_tasks - 1})
    qpos, qvel = env.state()
    actions = np.random.default_rng(3).uniform(-1, 1, size=(150, env.action_space.shape[0]))
    observations = np.stack([env.step(a)[0] for a in actions])
    np.save(tmp_path / "actions.npy", actions)
    numbers = lambda xs: ",".join(repr(float(x)) for x in xs)  # noqa: E731 (repr round-trips)
    subprocess.run(
        [waymark_bin, "replay", env_id, "--qpos0", numbers(qpos), "--qvel0", numbers(qvel),
         "--actions", str(tmp_path / "actions.npy"), "--out", str(tmp_path / "obs.npy")],
        check=True, capture_output=True,
    )
    replayed = np.load(tmp_path / "obs.npy")
    assert replayed.dtype == np.float64 and replayed.shape == observations.shape
    assert np.array_equal(replayed, observations)


def test_info_and_tasks_follow_the_cli(tiny_maze):
    env = waymark.make("random-antmaze-medium-v0")
    assert env.num_tasks == 50 and env.max_episode_steps == 1000
    _, info = env.reset(seed=0, options={"task": 12})
    assert info["task"] == 12 and info["elapsed_steps"] == 0 and info["success"] is False
    assert info["goal"].shape == (29,) and info["goal_xy"].shape == (2,)
    # The goal observation stands the ant at the goal.
    assert np.allclose(info["goal"][:2], info["goal_xy"])
    assert info["goal_distance"] == pytest.approx(np.linalg.norm(env.state()[0][:2] - info["goal_xy"]))
    # Without a task option the cycle goes on from the last one.
    assert env.reset()[1]["task"] == 13
    # A user maze's env truncates at its own time limit.
    tiny = waymark.make("pointmaze-tiny-v0", maze_file=tiny_maze)
    tiny.reset(seed=1)
    flags = [tiny.step(np.zeros(2))[3] for _ in range(20)]
    assert flags == [False] * 19 + [True]


def test_ids_are_registered_with_gymnasium_including_user_mazes(tiny_maze, tmp_path):
    assert "waymark/antmaze-extreme-v0" in gymnasium.registry
    assert waymark.register_maze(tiny_maze)[0] == "waymark/antmaze-tiny-v0"
    assert gymnasium.make("waymark/random-pointmaze-tiny-v0").unwrapped.num_tasks > 0
    # The WAYMARK_MAZES directory is read at import, as the CLI reads it.
    maze_dir = tmp_path / "mazes"
    maze_dir.mkdir()
    (maze_dir / "tiny.toml").write_text(open(tiny_maze).read())
    code = "import gymnasium, waymark; print(gymnasium.make('waymark/antmaze-tiny-v0').unwrapped.max_episode_steps)"
    out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "WAYMARK_MAZES": str(maze_dir)},
                         check=True, capture_output=True, text=True)
    assert out.stdout.strip() == "20"


def test_the_extension_finds_the_mujoco_wheel_through_its_rpath():
    code = "import waymark; print([l.split()[-1] for l in open('/proc/self/maps') if 'libmujoco' in l][0])"
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
    import mujoco

    assert out.stdout.strip() == os.path.join(os.path.dirname(mujoco.__file__), "libmujoco.so.3.17.0")


def test_rgb_array_frames_show_the_maze():
    env = waymark.make("antmaze-medium-v0", render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 20
    env.step(np.ones(8))
    assert env.render().shape == frame.shape
    env.close()
    with pytest.raises(ValueError, match="not offered"):
        waymark.make("antmaze-medium-v0", render_mode="human")


def test_bad_input_raises_python_exceptions_with_the_rust_message(tmp_path):
    env = waymark.make("antmaze-medium-v0")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((1, 8)))
    with pytest.raises(ValueError, match="dtype"):
        env.step(np.array(["a"] * 8))
    with pytest.raises(ValueError, match=r"action\[3\] is NaN; actions must be finite"):
        env.step(np.array([0, 0, 0, np.nan, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"goal": 3})
    with pytest.raises(ValueError, match="task index"):
        env.reset(options={"task": 1})
    with pytest.raises(KeyError, match="did you mean `antmaze-medium-v0`"):
        waymark.make("antmaze-medum-v0")
    with pytest.raises(gymnasium.error.NameNotFound):
        gymnasium.make("waymark/antmaze-medum-v0")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nepisode_steps = 10\ngrid = """\n####\n#S?#\n####\n"""\n')
    with pytest.raises(ValueError, match=r"bad.toml: line 5, column 3"):
        waymark.make("antmaze-bad-v0", maze_file=bad)
    with pytest.raises(ValueError, match="cannot read maze file"):
        waymark.make("antmaze-bad-v0", maze_file=tmp_path / "missing.toml")
    # A finished episode must be reset before it steps again.
    tiny = waymark.make("pointmaze-medium-v0")
    tiny.reset(seed=0)
    for _ in range(tiny.max_episode_steps):
        tiny.step(np.zeros(2))
    with pytest.raises(RuntimeError, match="call reset"):
        tiny.step(np.zeros(2))
