"""Benchmark the semantic renderer: frames per second over whole simulated drives.

Usage::

    python bench/bench_render.py [--duration-s 360] [--repeats 3]

Prints, per task, the time to simulate the drive, to render all its frames (10 Hz) and to
simulate its gaze, and the rendering rate against a baseline measured in the same run: the
same number of frames of a straight two-lane road (``StraightLane``) with one lead vehicle.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from cogdata.layout import FRAME_RATE
from cogdata.scene import (
    Road,
    SceneState,
    SemanticRenderer,
    StraightLane,
    VehicleState,
    render_frames,
    simulate_drive,
    simulate_gaze,
)


def _best_of(repeats: int, fn) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=360.0, help="drive length (s)")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    args = parser.parse_args()
    renderer = SemanticRenderer()
    n_frames = int(args.duration_s * FRAME_RATE)
    print(f"python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}")
    shape = renderer.camera.frame_shape
    print(f"frames {shape}, {n_frames} frames per drive ({args.duration_s:g} s)")

    road = Road([StraightLane((-50, 0), (5000, 0)), StraightLane((-50, 3.5), (5000, 3.5))])
    scenes = [
        SceneState(k * 0.8, 0.0, 0.0, road, (VehicleState(k * 0.8 + 20.0, 0.0, 0.0, 8.0),))
        for k in range(n_frames)
    ]
    baseline_s = _best_of(args.repeats, lambda: [renderer.render(s) for s in scenes])
    baseline_fps = n_frames / baseline_s
    print(f"baseline (straight road, 1 lead): {baseline_fps:8.0f} frames/s")

    for task in ("emergencybraking", "leftturn"):
        start = time.perf_counter()
        drive = simulate_drive(task, "active", "day", args.duration_s, np.random.default_rng(0))
        simulate_s = time.perf_counter() - start
        render_frames(drive, renderer)  # builds the lanes' spatial index once
        render_s = _best_of(args.repeats, lambda d=drive: render_frames(d, renderer))
        start = time.perf_counter()
        simulate_gaze(drive, renderer, np.random.default_rng(1))
        gaze_s = time.perf_counter() - start
        fps = n_frames / render_s
        print(
            f"{task:17s} simulate {simulate_s:5.2f} s | render {render_s:5.2f} s = "
            f"{fps:6.0f} frames/s ({fps / baseline_fps:4.2f} x baseline) | gaze {gaze_s:5.2f} s"
        )


if __name__ == "__main__":
    main()
