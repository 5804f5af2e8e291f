"""Speed and turn rate of the video camera paths that ``cass generate --video`` draws.

    python benchmarks/camera_paths.py [--paths 200] [--frames 60]

Draws ``--paths`` paths of ``--frames`` frames at 30 Hz around a scene centre with the default
ranges (:class:`cass.datasets.camera_path.PathConfig`, :class:`cass.datasets.scene.SceneConfig`)
and prints percentiles of the camera's speed and of the turn rate of its view.
"""

from __future__ import annotations

import argparse

import numpy as np

from cass.datasets.camera_path import PathConfig, camera_path, path_speeds
from cass.datasets.scene import Scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", type=int, default=200)
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    scene = Scene([], [], [], np.zeros(3), (0.5, 0.5))
    speeds, turns = [], []
    for seed in range(args.paths):
        v, w = path_speeds(camera_path(scene, np.random.default_rng(seed), args.frames))
        speeds.append(v)
        turns.append(w)
    q = (1, 50, 99)
    v, w = np.concatenate(speeds), np.concatenate(turns)
    print("| | 1st percentile | median | 99th percentile |\n|---|---:|---:|---:|")
    print("| speed, m/s | " + " | ".join(f"{np.percentile(v, p):.3f}" for p in q) + " |")
    print("| view turn rate, deg/s | " + " | ".join(f"{np.percentile(w, p):.1f}" for p in q) + " |")
    print(f"({args.paths} paths of {args.frames} frames at {PathConfig().fps:g} Hz)")


if __name__ == "__main__":
    main()
