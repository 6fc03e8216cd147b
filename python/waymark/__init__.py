"""waymark for Python: the benchmark's mazes as Gymnasium environments, and its datasets.

    import gymnasium, waymark
    env = waymark.make("antmaze-ultra-v0")                 # or gymnasium.make("waymark/antmaze-ultra-v0")
    envs = waymark.make_vec("random-antmaze-ultra-v0", 8)  # stepped by Rust threads
    data = waymark.load_dataset("antmaze-ultra-diverse-v0") # OGBench's layout, collected on first use

Every registry id is registered with Gymnasium as `waymark/<id>` at import, including the mazes
of the `WAYMARK_MAZES` directory; `register_maze(file)` adds a maze file's ids later.
"""

from __future__ import annotations

from typing import Optional, Sequence, Union

import gymnasium

from . import _waymark
from .datasets import collect, load_dataset, make_env_and_datasets
from .env import PathLike, WaymarkEnv, maze_file_list
from .vector import WaymarkVectorEnv

__all__ = [
    "WaymarkEnv",
    "WaymarkVectorEnv",
    "collect",
    "env_ids",
    "load_dataset",
    "make",
    "make_env_and_datasets",
    "make_vec",
    "register_maze",
]

NAMESPACE = "waymark"


def env_ids(maze_file: Optional[Union[PathLike, Sequence[PathLike]]] = None) -> list[str]:
    """Every registered id: the built-in mazes', `maze_file`'s and `WAYMARK_MAZES`' (unnamespaced)."""
    return _waymark.env_ids(maze_file_list(maze_file))


def make(env_id: str, maze_file: Optional[Union[PathLike, Sequence[PathLike]]] = None, **kwargs) -> WaymarkEnv:
    """The env registered as `env_id` (`antmaze-ultra-v0`, `random-antmaze-extreme-v0`, ..., or
    an id of the maze in `maze_file`). `kwargs`: `render_mode="rgb_array"`, `width`, `height`."""
    return WaymarkEnv(_unnamespaced(env_id), maze_file, **kwargs)


def make_vec(
    env_id: str,
    num_envs: int,
    autoreset_mode: Union[gymnasium.vector.AutoresetMode, str] = gymnasium.vector.AutoresetMode.NEXT_STEP,
    maze_file: Optional[Union[PathLike, Sequence[PathLike]]] = None,
) -> WaymarkVectorEnv:
    """`num_envs` copies of `env_id` in one `gymnasium.vector.VectorEnv`, stepped in parallel."""
    return WaymarkVectorEnv(_unnamespaced(env_id), num_envs, autoreset_mode, maze_file)


def _unnamespaced(env_id: str) -> str:
    prefix = NAMESPACE + "/"
    return env_id[len(prefix) :] if env_id.startswith(prefix) else env_id


def _register(ids: Sequence[str], maze_files: list[str]) -> list[str]:
    names = []
    for env_id in ids:
        name = f"{NAMESPACE}/{env_id}"
        if name not in gymnasium.registry:
            gymnasium.register(
                id=name,
                entry_point="waymark.env:WaymarkEnv",
                # No `max_episode_steps`: the env truncates itself at its own time limit, and
                # a TimeLimit wrapper on top would only repeat it.
                kwargs={"env_id": env_id, "maze_file": maze_files or None},
            )
        names.append(name)
    return names


def register_maze(maze_file: PathLike) -> list[str]:
    """Registers the ids of a maze file with Gymnasium (`waymark/antmaze-<name>-v0`, ...); returns them."""
    files = maze_file_list(maze_file)
    builtin = set(_waymark.env_ids([]))
    return _register([i for i in _waymark.env_ids(files) if i not in builtin], files)


_register(_waymark.env_ids([]), [])
