#!/usr/bin/env python3
"""Why QPHIL episodes fail, counted from a `waymark eval RUN --record R.rrd` recording.

Usage (rerun-sdk 0.36 reads waymark's 0.36.3 files; its `catalog` extra brings datafusion):

    python3 -m venv /tmp/rr && /tmp/rr/bin/pip install 'rerun-sdk[catalog]==0.36.0'
    /tmp/rr/bin/python scripts/qphil_recording_stats.py R.rrd EPISODES

For each episode it reads the landmark map (`/landmarks/map`, `/landmarks/centres`) and the
event log (`/episodes/N/events`), and takes the episode's first plan (open loop: its only one).
Printed, summed over the episodes:

- `ends_at_goal`: plans whose last landmark is the goal's;
- `loops`: plans that visit a landmark twice;
- `pairs`, `nonadjacent_pairs`: consecutive plan landmarks, and those that share no border
  (two landmarks are adjacent when map sample points of each lie within 1.5 sample spacings;
  walls are whole cells, so points across a wall are never that close);
- `handed_to_pi_goal`: episodes that consumed the plan;
- `stalled`: episodes that ended with the plan unconsumed, `stalled_on_nonadjacent_target`
  those whose next landmark shares no border with the last one reached,
  `stalled_before_first` those that reached none;
- then the most frequent (last reached, next planned) landmark pairs of the stalled episodes,
  with the two landmarks' decoded positions, and whether they are adjacent.
"""

import collections
import re
import sys

import numpy as np
import rerun as rr


def adjacency(points, tokens):
    """Pairs of landmarks with map points within 1.5 spacings of each other."""
    spacing = np.median(np.diff(np.unique(np.round(points[:, 0], 3))))
    cells = {}
    # Sample points sit at half-spacing offsets, so floor (not round) gives each its own index.
    for p, t in zip(np.floor(points / spacing).astype(int), tokens):
        cells[tuple(p)] = t
    adjacent = set()
    for (x, y), t in cells.items():
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                u = cells.get((x + dx, y + dy))
                if u is not None and u != t:
                    adjacent.add((t, u))
    return adjacent


def main(path, episodes):
    with rr.server.Server(datasets={"d": [path]}) as server:
        ds = server.client().get_dataset("d")
        static = ds.filter_contents(["/landmarks/**"]).reader(index=None).to_pandas()
        centres = np.array([p[:2] for p in static["/landmarks/centres:Points2D:positions"][0]])
        points = np.array([p[:2] for p in static["/landmarks/map:Points2D:positions"][0]])
        tokens = np.array([int(label.split()[-1]) for label in static["/landmarks/map:Points2D:labels"][0]])
        adjacent = adjacency(points, tokens)
        counts, stalls = collections.Counter(), collections.Counter()
        for e in range(episodes):
            column = f"/episodes/{e}/events:TextLog:text"
            frame = ds.filter_contents([f"/episodes/{e}/events"]).reader(index="step").to_pandas()
            # One text row per step; a step's events are joined with "; ".
            labels = [l for texts in frame[column] if texts is not None for l in texts[0].split("; ")]
            plans = [re.match(r"plan \[(.*)\] to goal landmark (\d+)", l) for l in labels]
            first = next(m for m in plans if m)
            plan = [int(t) for t in first.group(1).split(",") if t.strip()]
            goal = int(first.group(2))
            reached = [int(l.split()[-1]) for l in labels if l.startswith("reached")]
            handed = any("pi_goal" in l for l in labels)
            counts["episodes"] += 1
            counts["ends_at_goal"] += bool(plan) and plan[-1] == goal
            counts["loops"] += len(set(plan)) < len(plan)
            counts["pairs"] += max(len(plan) - 1, 0)
            counts["nonadjacent_pairs"] += sum((a, b) not in adjacent for a, b in zip(plan, plan[1:]))
            if handed:
                counts["handed_to_pi_goal"] += 1
            elif len(reached) < len(plan):
                target, last = plan[len(reached)], (reached[-1] if reached else None)
                counts["stalled"] += 1
                counts["stalled_before_first"] += last is None
                counts["stalled_on_nonadjacent_target"] += last is not None and (last, target) not in adjacent
                stalls[(last, target)] += 1
        print(dict(counts))
        for (last, target), n in stalls.most_common(8):
            at = lambda t: "start" if t is None else f"{t} at ({centres[t][0]:.1f}, {centres[t][1]:.1f})"
            print(f"  stalled {n}x: last reached {at(last)}, next {at(target)}, adjacent {(last, target) in adjacent}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
