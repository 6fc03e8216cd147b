"""`WaymarkVectorEnv`: `num_envs` copies of one waymark env stepped in lock-step by Rust
threads with the GIL released, behind Gymnasium's `VectorEnv` interface.

It behaves as `gymnasium.vector.SyncVectorEnv` over `waymark.make` does, bit for bit (a test
holds it to that): sub-env `i` of `reset(seed=s)` gets seed `s + i`, the three autoreset modes
mean what they mean in Gymnasium 1.x, and infos are Gymnasium's vector infos (an array per key
plus its `_key` mask; `final_obs` and `final_info` with same-step autoreset).
"""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _waymark
from .env import PathLike, WaymarkEnv, maze_file_list, reset_task


def autoreset_mode(mode: Union[AutoresetMode, str]) -> AutoresetMode:
    if isinstance(mode, AutoresetMode):
        return mode
    try:
        return AutoresetMode(mode)
    except ValueError:
        names = ", ".join(repr(m.value) for m in AutoresetMode)
        raise ValueError(f"unknown autoreset mode {mode!r}: {names}") from None


class WaymarkVectorEnv(VectorEnv):
    def __init__(
        self,
        env_id: str,
        num_envs: int,
        autoreset_mode: Union[AutoresetMode, str] = AutoresetMode.NEXT_STEP,
        maze_file: Optional[Union[PathLike, Sequence[PathLike]]] = None,
    ):
        mode = globals()["autoreset_mode"](autoreset_mode)
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs is {num_envs!r}; it must be a whole number of at least 1")
        single = WaymarkEnv(env_id, maze_file)
        self.env_id = env_id
        self.num_envs = int(num_envs)
        self.single_observation_space = single.observation_space
        self.single_action_space = single.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.num_tasks = single.num_tasks
        self.max_episode_steps = single.max_episode_steps
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = None
        self._native = _waymark.NativeVectorEnv(env_id, self.num_envs, mode.value, maze_file_list(maze_file))
        self._obs = np.zeros((self.num_envs, *self.single_observation_space.shape), dtype=np.float64)

    def reset(self, *, seed: Optional[Union[int, Sequence[Optional[int]]]] = None, options: Optional[dict[str, Any]] = None):
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"{len(seeds)} seeds for {n} sub-envs")
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            mask = np.ones(n, dtype=np.bool_)
        elif not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,) or not mask.any():
            raise ValueError(f"options['reset_mask'] must be a bool numpy array of shape ({n},) with at least one True")
        tasks = options.get("task")
        if isinstance(tasks, (list, tuple, np.ndarray)):
            # One task per sub-env (an extension of Gymnasium's API, for evaluations that give
            # each sub-env its own share of the tasks); None continues that sub-env's cycle.
            if len(tasks) != n:
                raise ValueError(f"options['task'] has {len(tasks)} entries for {n} sub-envs")
            tasks = [reset_task({**options, "task": task}, self.num_tasks) for task in tasks]
        else:
            tasks = [reset_task(options, self.num_tasks)] * n
        indices, obs, columns = self._native.reset(seeds, tasks, mask.tolist())
        self._obs[indices] = obs
        return self._obs.copy(), self._vector_info(columns, indices)

    def step(self, actions):
        array = np.asarray(actions)
        if array.dtype.kind not in "fiu":
            raise ValueError(f"actions have dtype {array.dtype}; actions are real numbers (float32 or float64)")
        expected = (self.num_envs, *self.single_action_space.shape)
        if array.shape != expected:
            raise ValueError(f"actions have shape {array.shape}; this vector env takes {expected}")
        obs, rewards, terminated, truncated, columns, ended, final_obs, final_columns = self._native.step(
            np.ascontiguousarray(array, dtype=np.float64)
        )
        self._obs = obs
        infos: dict[str, Any] = {}
        if ended:
            last = np.full(self.num_envs, None, dtype=object)
            for row, i in enumerate(ended):
                last[i] = final_obs[row]
            infos["final_obs"], infos["_final_obs"] = last, self._mask(ended)
            infos["final_info"], infos["_final_info"] = self._vector_info(final_columns, ended), self._mask(ended)
        infos.update(self._vector_info(columns, range(self.num_envs)))
        return obs.copy(), rewards, terminated, truncated, infos

    def _mask(self, indices) -> np.ndarray:
        mask = np.zeros(self.num_envs, dtype=np.bool_)
        mask[list(indices)] = True
        return mask

    def _vector_info(self, columns: dict[str, np.ndarray], indices) -> dict[str, Any]:
        """The infos of the sub-envs `indices` (a row of each column per index), laid out as
        Gymnasium's `VectorEnv._add_info` lays out theirs: full-length arrays and `_key` masks."""
        indices = list(indices)
        if not indices:
            return {}
        mask = self._mask(indices)
        infos: dict[str, Any] = {}
        for key, values in columns.items():
            full = np.zeros((self.num_envs, *values.shape[1:]), dtype=values.dtype)
            full[indices] = values
            infos[key], infos[f"_{key}"] = full, mask.copy()
        return infos
