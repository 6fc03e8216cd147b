"""Shared fixtures: a small user maze, and the `waymark` binary the Rust build made."""

import os
import pathlib

import pytest

# A 5 x 5 maze whose episodes end after 20 steps, so autoreset happens within a short test.
TINY_MAZE = '''name = "tiny"
episode_steps = 20
eval_goal_in_play_goals = false
grid = """
#####
#S..#
###.#
#G..#
#####
"""
'''


@pytest.fixture
def tiny_maze(tmp_path: pathlib.Path) -> str:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY_MAZE)
    return str(path)


@pytest.fixture
def waymark_bin() -> str:
    """The CLI to compare against: $WAYMARK_BIN (scripts/python-test.sh sets it)."""
    path = os.environ.get("WAYMARK_BIN")
    if not path:
        pytest.fail("WAYMARK_BIN is not set: run the Python tests through scripts/python-test.sh")
    return path
