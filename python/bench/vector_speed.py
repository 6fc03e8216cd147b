"""Steps per second of waymark's vector env against Gymnasium's SyncVectorEnv over
`waymark.make` and against OGBench's own env on the same maze, side by side in one run.

    python python/bench/vector_speed.py [--num-envs 8] [--steps 1000] [--json out.json]

Every contender steps `num_envs` copies with the same uniform random actions and next-step
autoreset; OGBench's env is its `antmaze-medium-v0` / `pointmaze-medium-v0`
(the same 8 x 8 maze; its ant is the same model as ours, bit for bit). Each is timed after a
warm-up, best of `--repeats`.
"""

import argparse
import json
import os
import platform
import time

import gymnasium
import numpy as np
from gymnasium.vector import SyncVectorEnv

import waymark


def cpu_name() -> str:
    """The CPU's model name and its widest vector unit (machines here differ in AVX-512)."""
    name, flags = platform.processor(), set()
    with open("/proc/cpuinfo") as f:
        for line in f:
            key, _, value = line.partition(":")
            if key.strip() == "model name":
                name = value.strip()
            elif key.strip() == "flags":
                flags = set(value.split())
                break
    return f"{name} ({'AVX-512' if 'avx512f' in flags else 'AVX2' if 'avx2' in flags else 'no AVX2'})"


def steps_per_second(envs, steps: int, repeats: int, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, size=(steps, *envs.action_space.shape)).astype(np.float32)
    envs.reset(seed=seed)
    for a in actions[: steps // 10]:
        envs.step(a)
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for a in actions:
            envs.step(a)
        best = max(best, steps * envs.num_envs / (time.perf_counter() - start))
    return best


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json")
    args = parser.parse_args()

    import ogbench  # noqa: F401 (registers OGBench's envs with Gymnasium)

    n = args.num_envs
    results = []
    for robot in ["ant", "point"]:
        ours_id = ogbench_id = f"{robot}maze-medium-v0"
        contenders = {
            "waymark.make_vec": lambda: waymark.make_vec(ours_id, n),
            "SyncVectorEnv(waymark.make)": lambda: SyncVectorEnv([lambda: waymark.make(ours_id)] * n),
            "SyncVectorEnv(OGBench env)": lambda: SyncVectorEnv([lambda: gymnasium.make(ogbench_id)] * n),
        }
        row = {"robot": robot, "env": ours_id, "ogbench_env": ogbench_id, "num_envs": n}
        for name, make in contenders.items():
            envs = make()
            row[name] = steps_per_second(envs, args.steps, args.repeats)
            envs.close()
        results.append(row)
    report = {
        "cpu": cpu_name(),
        "cores": os.cpu_count(),
        "rayon_threads": os.environ.get("RAYON_NUM_THREADS", "all cores"),
        "steps": args.steps,
        "repeats": args.repeats,
        "results": results,
    }
    print(f"{report['cpu']}, {report['cores']} cores; {n} envs, {args.steps} steps, best of {args.repeats}")
    print("| env | waymark.make_vec | SyncVectorEnv(waymark.make) | SyncVectorEnv(OGBench env) | vs Sync | vs OGBench |")
    print("|---|---|---|---|---|---|")
    for r in results:
        ours, sync, og = r["waymark.make_vec"], r["SyncVectorEnv(waymark.make)"], r["SyncVectorEnv(OGBench env)"]
        print(f"| {r['env']} | {ours:,.0f} | {sync:,.0f} | {og:,.0f} | {ours / sync:.2f}x | {ours / og:.2f}x |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)


if __name__ == "__main__":
    main()
