"""Benchmark: steps per second of ``cogreward/EmergencyBraking-v0`` with image observations.

Three timings in the same process, on the same seeds and the same scripted ACC actions:

* ``env``: the environment as an agent sees it (highway-env world + the semantic renderer +
  reward terms), ``env.step`` in one process;
* ``world only`` (baseline): highway-env's own stepping of the same scene (``road.act()`` /
  ``road.step()`` at the simulation frequency, oncoming spawns, reward terms) with the renderer
  replaced by a constant frame;
* ``render only``: the renderer on the scenes of the episode, to show where the time goes.

Usage::

    python bench/bench_rl_env.py [--steps 3000] [--map train]

Prints steps/s of each and the ratio env / world only. Goal (issue 11): >= 1,500 steps/s for
braking in one process.
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import rl_demo.envs  # noqa: E402,F401
from cogdata.scene import DriveParams, pedals_from_accel  # noqa: E402

_PARAMS = DriveParams()


def acc_action(info: dict, p: DriveParams = _PARAMS) -> np.ndarray:
    v, dv, gap = info["speed"], info["speed"] - info["lead_speed"], info["gap_m"]
    s_star = 4.0 + max(0.0, v * 1.2 + v * dv / (2 * math.sqrt(6.0)))
    throttle, brake = pedals_from_accel(
        2.0 * (1 - (v / 12.0) ** 4 - (s_star / max(gap, 0.1)) ** 2), p
    )
    return np.array([throttle - brake], dtype=np.float32)


def run(env, n_steps: int, seed: int = 0) -> tuple[float, int]:
    """Seconds for ``n_steps`` steps (resets included, as in training) and the episode count."""
    _, info = env.reset(seed=seed)
    episodes = 1
    t0 = time.perf_counter()
    for _ in range(n_steps):
        _, _, terminated, truncated, info = env.step(acc_action(info))
        if terminated or truncated:
            _, info = env.reset(seed=seed + episodes)
            episodes += 1
    return time.perf_counter() - t0, episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000, help="env steps per timing")
    ap.add_argument("--map", default="train", help="map name (train or eval)")
    args = ap.parse_args()

    env = gym.make("cogreward/EmergencyBraking-v0", map=args.map)
    run(env, 50)  # warm-up
    t_env, n_ep = run(env, args.steps)

    base = gym.make("cogreward/EmergencyBraking-v0", map=args.map)
    blank = np.zeros(base.unwrapped.renderer.camera.frame_shape, dtype=np.uint8)
    base.unwrapped.renderer.render = lambda scene: blank  # no renderer: highway-env alone
    run(base, 50)
    t_base, _ = run(base, args.steps)

    u = env.unwrapped
    env.reset(seed=0)
    scenes = []
    for _ in range(200):
        env.step(np.array([0.2], dtype=np.float32))
        scenes.append(u.scene())
    t0 = time.perf_counter()
    reps = max(1, args.steps // len(scenes))
    for _ in range(reps):
        for s in scenes:
            u.renderer.render(s)
    t_render = (time.perf_counter() - t0) / (reps * len(scenes))

    print(f"map {args.map}, {args.steps} steps, {n_ep} episodes, one process")
    print(f"env (world + renderer + rewards): {args.steps / t_env:8.0f} steps/s")
    print(f"world only (baseline)           : {args.steps / t_base:8.0f} steps/s")
    print(
        f"render only                     : {1 / t_render:8.0f} frames/s "
        f"({t_render * 1e3:.2f} ms/frame)"
    )
    print(f"ratio env / world only          : {t_base / t_env:8.2f}")
    print(f"goal >= 1500 steps/s            : {'met' if args.steps / t_env >= 1500 else 'not met'}")


if __name__ == "__main__":
    main()
