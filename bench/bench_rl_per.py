"""Benchmark: sampling cost of PHIL's prioritised replay buffer against SB3's uniform one.

Both buffers hold the same transitions (image observations uint8 ``(3, 45, 80)``, as the
environments'); the timings are ``sample(batch)`` and, for the prioritised buffer,
``sample(batch)`` + ``update_priorities`` (what one PHIL gradient step adds), in the same
process.

Usage::

    python bench/bench_rl_per.py [--size 20000] [--batch 256] [--repeats 200]

Prints milliseconds per call and the ratio prioritised / uniform. Proportional sampling is
O(buffer size) per call (a cumulative sum over the priorities), so the ratio grows with
``--size``.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from gymnasium import spaces  # noqa: E402
from stable_baselines3.common.buffers import ReplayBuffer  # noqa: E402

from rl_demo.algos.phil import PrioritizedDemoReplayBuffer  # noqa: E402


def _fill(buffer, n: int, rng: np.random.Generator) -> None:
    obs = rng.integers(0, 255, (1, 3, 45, 80), dtype=np.uint8)
    for _ in range(n):
        buffer.add(obs, obs, rng.uniform(-1, 1, (1, 1)), np.zeros(1), np.zeros(1), [{}])


def _time(fn, repeats: int) -> float:
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=20000, help="transitions in each buffer")
    parser.add_argument("--batch", type=int, default=256, help="batch size")
    parser.add_argument("--repeats", type=int, default=200, help="calls timed")
    args = parser.parse_args()
    obs_space = spaces.Box(0, 255, (3, 45, 80), np.uint8)
    act_space = spaces.Box(-1, 1, (1,), np.float32)
    rng = np.random.default_rng(0)
    uniform = ReplayBuffer(args.size, obs_space, act_space, "cpu")
    prioritised = PrioritizedDemoReplayBuffer(args.size, obs_space, act_space, "cpu")
    _fill(uniform, args.size, rng)
    _fill(prioritised, args.size, rng)
    prioritised.priorities[:] = rng.exponential(1.0, prioritised.priorities.shape)

    def per_step():
        s = prioritised.sample(args.batch)
        prioritised.update_priorities(s.indices, rng.normal(size=len(s.indices)))

    t_uniform = _time(lambda: uniform.sample(args.batch), args.repeats)
    t_per = _time(lambda: prioritised.sample(args.batch), args.repeats)
    t_step = _time(per_step, args.repeats)
    print(f"buffer {args.size} transitions, batch {args.batch}, {args.repeats} calls")
    print(f"uniform ReplayBuffer.sample        {t_uniform:8.3f} ms")
    print(f"prioritised sample                 {t_per:8.3f} ms  ({t_per / t_uniform:.2f}x)")
    print(f"prioritised sample + update        {t_step:8.3f} ms  ({t_step / t_uniform:.2f}x)")


if __name__ == "__main__":
    main()
