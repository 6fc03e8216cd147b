"""Checks the rerun viewer's screenshots of scripts/viewer-test.sh: each shows what its layout
puts first, drawn in waymark's colours (src/record.rs), not a blank or half-loaded window.

usage: viewer_check.py SHOTS   (SHOTS holds rollout.png, eval.png, dataset.png, train.png)
"""

import sys
from pathlib import Path

import numpy as np
from PIL import Image

# The colours src/record.rs draws with; the viewer shows them exactly (no lighting in 2D views).
FLOOR = (235, 235, 228)
WALL = (90, 90, 100)
START = (60, 120, 230)
GOAL = (240, 180, 30)
SUCCESS = (40, 170, 80)
FAILURE = (220, 50, 50)
TORSO = (30, 200, 220)


def share(image, colour):
    """The share of the image's pixels within 10 levels of `colour` in every channel."""
    return float((np.abs(image - np.array(colour)).max(axis=-1) <= 10).mean())


def coverage_share(image):
    """Pixels of the dataset's coverage heat map: red and blue summing to 255, green 60."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    return float(((np.abs(g - 60) <= 3) & (np.abs(r + b - 255) <= 6) & (np.maximum(r, b) > 100)).mean())


def curve_columns(image):
    """The share of the image's columns, between the tab bar and the time panel, where a
    coloured line crosses: the plots' curves run the width of their plots, the viewer's own
    coloured bits (buttons, a notification) are small."""
    height = image.shape[0]
    body = image[height // 10 : height - height // 20]
    colourful = (body.max(axis=-1) - body.min(axis=-1)) > 60
    return float(colourful.any(axis=0).mean())


def colour(rgb):
    """The check of a colour: the share of the image's pixels drawn in it."""
    return lambda image: share(image, rgb)


# Per screenshot: (what it must show, how much of it the image holds, the least share).
MAZE = [
    ("maze floor", colour(FLOOR), 0.05),
    ("walls", colour(WALL), 0.05),
    ("start cell", colour(START), 5e-4),
    ("goal cell", colour(GOAL), 5e-4),
]
CHECKS = {
    "rollout": MAZE + [("the oracle's paths, all successes (green)", colour(SUCCESS), 1e-3)],
    "eval": MAZE + [("episode paths (green or red)", lambda image: share(image, SUCCESS) + share(image, FAILURE), 2e-4)],
    "dataset": [("walls", colour(WALL), 0.05), ("trajectories", colour(TORSO), 2e-3), ("coverage heat map", coverage_share, 0.05)],
    "train": [("columns crossed by curves", curve_columns, 0.4)],
}


def main(shots):
    failures = []
    for kind, checks in CHECKS.items():
        image = np.asarray(Image.open(Path(shots) / f"{kind}.png").convert("RGB")).astype(int)
        for name, measure, least in checks:
            value = measure(image)
            ok = value >= least
            print(f"viewer-check: {kind}.png {name}: {value:.4f} (at least {least}) {'ok' if ok else 'MISSING'}")
            if not ok:
                failures.append(f"{kind}: {name}")
    if failures:
        sys.exit(f"viewer-check: the viewer does not show {', '.join(failures)} (screenshots in {shots})")


if __name__ == "__main__":
    main(sys.argv[1])
