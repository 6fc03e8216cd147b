"""`WaymarkEnv`: one waymark env behind Gymnasium's `Env` interface.

The physics, the tasks and the success rule are the Rust env's (`waymark._waymark.NativeEnv`),
the same code the CLI steps; this class only converts between numpy and Gymnasium's API.
"""

from __future__ import annotations

import json
import os
from typing import Any, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _waymark

PathLike = Union[str, "os.PathLike[str]"]


def maze_file_list(maze_file: Optional[Union[PathLike, Sequence[PathLike]]]) -> list[str]:
    """`maze_file` as the list of paths the native registry loads (besides `WAYMARK_MAZES`)."""
    if maze_file is None:
        return []
    if isinstance(maze_file, (str, os.PathLike)):
        return [os.fspath(maze_file)]
    return [os.fspath(path) for path in maze_file]


def action_array(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """`action` as a contiguous float64 array of `shape`; a ValueError for anything else.

    Integers and floats of any width are accepted (Gymnasium's own spaces sample float32);
    booleans, strings, objects and complex numbers are not actions.
    """
    array = np.asarray(action)
    if array.dtype.kind not in "fiu":
        raise ValueError(f"action has dtype {array.dtype}; actions are real numbers (float32 or float64)")
    if array.shape != shape:
        raise ValueError(f"action has shape {array.shape}; the action space has shape {shape}")
    return np.ascontiguousarray(array, dtype=np.float64)


def reset_task(options: Optional[dict[str, Any]], num_tasks: int) -> Optional[int]:
    """The task index that `reset(options={"task": k})` asks for; other keys are errors."""
    if not options:
        return None
    unknown = set(options) - {"task"}
    if unknown:
        raise ValueError(f"unknown reset options {sorted(unknown)}: the one option is 'task' (an index below {num_tasks})")
    task = options["task"]
    if task is None:
        return None
    if isinstance(task, bool) or not isinstance(task, (int, np.integer)) or not 0 <= task < num_tasks:
        raise ValueError(f"options['task'] is {task!r}; it must be a task index from 0 to {num_tasks - 1}")
    return int(task)


class WaymarkEnv(gym.Env):
    """A waymark maze env (`waymark.make(id)` or `gymnasium.make("waymark/<id>")`).

    Observations are float64 (the D4RL ant's 29 numbers: torso xyz, orientation, joint angles,
    velocities; the point's 4), actions float32 in [-1, 1]. `reset(seed=s)` fixes the episode
    (start, goal, reset noise) and restarts the task cycle; `options={"task": k}` picks task k
    of the env's list (D4RL's one task, or the 50 Random-AntMaze pairs). The env truncates
    itself at its time limit and terminates when the goal is reached; `info` holds `success`,
    `goal` (the observation of the robot at the goal, as OGBench), `goal_xy`, `task`,
    `elapsed_steps`, `goal_distance` and, for the ant, `torso_z`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        env_id: str,
        maze_file: Optional[Union[PathLike, Sequence[PathLike]]] = None,
        render_mode: Optional[str] = None,
        width: int = 480,
        height: int = 480,
    ):
        self._native = _waymark.NativeEnv(env_id, maze_file_list(maze_file))
        self.env_id = env_id
        low, high = self._native.observation_bounds()
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        low, high = self._native.action_bounds()
        self.action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.max_episode_steps = self._native.max_episode_steps
        self.num_tasks = self._native.num_tasks
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._native.control_dt)}
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not offered; waymark renders 'rgb_array'")
        self.render_mode = render_mode
        self._render_size = (int(height), int(width))
        self._renderer = None

    @property
    def spec_dict(self) -> dict[str, Any]:
        """The env's spec as waymark writes it (maze, robot, tasks, time limit, success radius)."""
        return json.loads(self._native.spec_json)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict[str, Any]] = None):
        super().reset(seed=seed)
        task = reset_task(options, self.num_tasks)
        return self._native.reset(seed, task)

    def step(self, action):
        return self._native.step(action_array(action, self.action_space.shape))

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """The physics state now, (qpos, qvel): what `waymark replay` starts from."""
        return self._native.state()

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            from .render import TopDownRenderer

            self._renderer = TopDownRenderer(self._native.model_xml, *self._render_size)
        return self._renderer.render(*self._native.state())

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
