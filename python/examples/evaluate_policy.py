"""Evaluate a goal-conditioned policy on a waymark env, the two ways Python users do.

1. OGBench's way: one env, every task of the env in turn (`options={"task": k}`), the goal
   from `info["goal"]`, success from `info["success"]`, several episodes per task.
2. Vectorised, as CleanRL-style code steps its envs: a vector env whose sub-envs each take
   the next task left when their episode ends (autoreset disabled, `reset_mask`). Counting the
   first N episodes of an autoreset loop instead would favour short, successful episodes and
   the tasks every sub-env starts with.

The policy here is a stand-in anyone can run without training: steer the point mass straight
at the goal (it fails where a wall is in the way). Replace `policy` with your agent's
`(observations, goal observations) -> actions`.

    python python/examples/evaluate_policy.py --env random-pointmaze-medium-v0
"""

import argparse
import time

import numpy as np

import waymark


def policy(observations: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """Straight at the goal: for the point mass, whose observation is its x, y (as OGBench's)."""
    return np.clip(goals[..., :2] - observations[..., :2], -1.0, 1.0)


def evaluate_per_task(env_id: str, episodes_per_task: int, seed: int) -> dict[int, float]:
    env = waymark.make(env_id)
    success = {}
    for task in range(env.num_tasks):
        reached = 0
        for episode in range(episodes_per_task):
            obs, info = env.reset(seed=seed + episode, options={"task": task})
            goal, done = info["goal"], False
            while not done:
                obs, _, terminated, truncated, info = env.step(policy(obs, goal))
                done = terminated or truncated
            reached += info["success"]
        success[task] = reached / episodes_per_task
    return success


def evaluate_vectorised(env_id: str, num_envs: int, seed: int) -> dict[int, float]:
    envs = waymark.make_vec(env_id, num_envs, autoreset_mode="Disabled")
    pending = list(range(envs.num_tasks))
    running = [pending.pop(0) if pending else None for _ in range(num_envs)]
    obs, info = envs.reset(seed=seed, options={"task": running})
    goals, success = info["goal"], {}
    active = np.array([task is not None for task in running])
    while active.any():
        obs, _, terminated, truncated, info = envs.step(policy(obs, goals))
        ended = (terminated | truncated) & active
        for i in np.flatnonzero(ended):
            success[running[i]] = float(terminated[i])  # terminated: the goal was reached
            running[i] = pending.pop(0) if pending else None
            active[i] = running[i] is not None
        if ended.any() and active.any():
            # Sub-envs without a task left are reset too (and ignored), as every sub-env steps.
            obs, info = envs.reset(options={"reset_mask": ended, "task": running})
            goals = np.where(ended[:, None], info["goal"], goals)
    return success


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="random-pointmaze-medium-v0")
    parser.add_argument("--episodes-per-task", type=int, default=1)
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    start = time.perf_counter()
    per_task = evaluate_per_task(args.env, args.episodes_per_task, args.seed)
    overall = np.mean(list(per_task.values()))
    print(f"{args.env}: success {100 * overall:.1f}% over {len(per_task)} tasks ({time.perf_counter() - start:.1f} s)")
    start = time.perf_counter()
    vectorised = evaluate_vectorised(args.env, args.num_envs, args.seed)
    overall = np.mean(list(vectorised.values()))
    print(f"{args.env}, {args.num_envs} envs: success {100 * overall:.1f}% over {len(vectorised)} tasks ({time.perf_counter() - start:.1f} s)")


if __name__ == "__main__":
    main()
