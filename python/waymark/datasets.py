"""Datasets: `collect` (the CLI's oracle collector and cache) and `load_dataset`, which returns
OGBench's dict layout, so code written for `ogbench.utils.load_dataset` runs unchanged.

Files are read by the Rust reader (`waymark dataset validate`'s checks: shapes, trajectory
ends, sizes a file can really hold), then laid out in numpy as OGBench lays them out.
"""

from __future__ import annotations

import os
from typing import Any, Optional, Sequence, Union

import numpy as np

from . import _waymark
from .env import PathLike, WaymarkEnv, maze_file_list


def collect(
    env_id: str,
    kind: Optional[str] = None,
    episodes: int = 1000,
    steps: int = 1000,
    noise: float = _waymark.D4RL_ACTION_NOISE,
    seed: int = 0,
    out: Optional[PathLike] = None,
    force: bool = False,
    maze_file: Optional[Union[PathLike, Sequence[PathLike]]] = None,
) -> dict[str, Any]:
    """Collects `episodes` oracle episodes of `steps` transitions (and a tenth more for the
    `-val` twin) on all cores, as `waymark collect` does, or reuses the cached file with the same
    env, settings and collector. `kind` is `play` or `diverse` (one goal per episode, D4RL) or
    `navigate` (a new goal on each arrival, OGBench); a `-play`/`-diverse`/`-navigate` id implies
    it. The file goes to `out` or the cache under `$WAYMARK_DATA`. Returns `path`, `val_path`,
    `reused`, and for a fresh collection its size and speed."""
    report = _waymark.collect(
        env_id,
        kind=kind,
        episodes=episodes,
        steps=steps,
        noise=noise,
        seed=seed,
        out=None if out is None else os.fspath(out),
        force=force,
        maze_files=maze_file_list(maze_file),
    )
    report["path"], report["val_path"] = os.fspath(report["path"]), os.fspath(report["val_path"])
    return report


def _dataset_path(path_or_id: Union[PathLike, str], split: str, collect_kwargs: dict[str, Any]) -> str:
    if split not in ("train", "val"):
        raise ValueError(f"split is {split!r}: 'train' or 'val'")
    text = os.fspath(path_or_id)
    if text.endswith(".npz") or os.path.sep in text:
        if collect_kwargs:
            raise ValueError(f"collection settings {sorted(collect_kwargs)} apply to env ids, not to a file path")
        path = text
    else:
        path = collect(text, **collect_kwargs)["path"]
    return os.fspath(_waymark.validation_path(path)) if split == "val" else path


def load_dataset(
    path_or_id: Union[PathLike, str],
    ob_dtype=np.float32,
    action_dtype=np.float32,
    compact_dataset: bool = False,
    add_info: bool = False,
    split: str = "train",
    **collect_kwargs: Any,
) -> dict[str, np.ndarray]:
    """A dataset in OGBench's layout, as `ogbench.utils.load_dataset` returns it.

    `path_or_id` is a `.npz` file (waymark's or OGBench's) or an env id bound to a dataset kind
    (`antmaze-ultra-diverse-v0`), which is collected first unless the cache has it
    (`collect_kwargs`: `episodes`, `steps`, `noise`, `seed`, `maze_file`). `split="val"` reads the
    validation twin. With `compact_dataset=False`: `observations`, `actions`,
    `next_observations`, `terminals` (1.0 at each trajectory's last transition), one row per
    transition. With `compact_dataset=True`: every row, `terminals` at each trajectory's last
    two rows, `valids` (0.0 at the last row, which has no next observation). `add_info` adds
    `qpos` and `qvel`.
    """
    arrays = _waymark.read_dataset(_dataset_path(path_or_id, split, collect_kwargs))
    dataset = {
        "observations": arrays["observations"].astype(ob_dtype, copy=False),
        "actions": arrays["actions"].astype(action_dtype, copy=False),
        "terminals": arrays["terminals"].astype(np.float32),
    }
    info_keys = [key for key in ("qpos", "qvel") if add_info and key in arrays]
    for key in info_keys:
        dataset[key] = arrays[key]
    last_row = dataset["terminals"]
    # A trajectory's second-to-last row is the last one with a successor: the row after it is
    # a trajectory end (the array's final row is always one).
    next_is_last = np.concatenate([last_row[1:], np.ones(1, dtype=np.float32)])
    if compact_dataset:
        dataset["valids"] = 1.0 - last_row
        dataset["terminals"] = np.minimum(last_row + next_is_last, 1.0).astype(np.float32)
        return dataset
    has_next = last_row == 0.0
    is_next = np.concatenate([[False], has_next[:-1]])
    dataset["next_observations"] = dataset["observations"][is_next]
    for key in ("observations", "actions", *info_keys):
        dataset[key] = dataset[key][has_next]
    dataset["terminals"] = next_is_last[has_next].astype(np.float32)
    return dataset


def make_env_and_datasets(
    env_id: str,
    compact_dataset: bool = False,
    add_info: bool = False,
    maze_file: Optional[Union[PathLike, Sequence[PathLike]]] = None,
    **collect_kwargs: Any,
):
    """(env, train dataset, validation dataset), as `ogbench.make_env_and_datasets` returns
    them: the env of `env_id` and its data, collected first unless the cache has it."""
    env = WaymarkEnv(env_id, maze_file)
    kwargs = dict(collect_kwargs, maze_file=maze_file)
    train = load_dataset(env_id, compact_dataset=compact_dataset, add_info=add_info, **kwargs)
    val = load_dataset(env_id, compact_dataset=compact_dataset, add_info=add_info, split="val", **kwargs)
    return env, train, val
