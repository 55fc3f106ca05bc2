"""Benchmark: training steps per second per method on emergency braking, and the r_cog share.

For each method (vanilla TD3, ours = TD3 + batched r_cog, TD3-Lagrangian), in the same process
and on the same seed: the attention policy of ``rl_demo.policy``, ``--n-envs`` environments in
one ``DummyVecEnv``, ``--warmup`` steps to fill the buffer, then ``--steps`` training steps
(one gradient step per environment step, batch ``--batch-size``). Prints

* training steps/s (environment + gradient steps) and its ratio to vanilla;
* the time of one gradient step (``model.train(1)``, averaged);
* for ``ours``: the share of the training wall time spent in ``r_cog``
  (:class:`rl_demo.cog.CognitiveRewardVecEnv`; goal <= 10 %).

``--reward-model DIR`` scores with a trained model folder; without it an untrained light model
of the same architecture is timed (same cost; its values are meaningless, its speed is not).

Usage::

    OMP_NUM_THREADS=1 python bench/bench_rl_train.py [--steps 300] [--reward-model DIR]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from rl_demo.bench import METHODS, _make_vec_env  # noqa: E402
from rl_demo.cog import CognitiveRewardVecEnv  # noqa: E402


def reward_fn(folder: str | None):
    from rewardmodel import CognitiveReward

    if folder:
        return CognitiveReward.load(folder, device="cpu")
    from rewardmodel.models import build_model

    torch.manual_seed(0)
    meta = {"model": "light (untrained)", "input": {"shape": [3, 45, 80]}}
    return CognitiveReward(build_model("light"), meta)


def time_method(name: str, args, r_cog) -> dict:
    torch.set_num_threads(1)
    method = METHODS[name]
    venv = _make_vec_env("cogreward/EmergencyBraking-v0", args.n_envs, 0)
    wrapper = None
    if method.uses_cog:
        venv = wrapper = CognitiveRewardVecEnv(venv, r_cog, beta=-1.0)
    td3 = {"buffer_size": 20_000, "learning_starts": args.warmup, "batch_size": args.batch_size,
           "action_noise_sigma": 0.1}  # fmt: skip
    model = method.builder()(venv, {"policy": "TTCTD3Policy", "td3": td3}, 0)
    model.learn(args.warmup)
    if wrapper is not None:
        wrapper.cog_time_s = wrapper.step_time_s = 0.0
    t0 = time.perf_counter()
    model.learn(args.steps, reset_num_timesteps=False)
    train_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.train(gradient_steps=20, batch_size=args.batch_size)
    grad_ms = (time.perf_counter() - t0) / 20 * 1e3
    venv.close()
    return {
        "steps_per_s": args.steps * args.n_envs / train_s,
        "grad_ms": grad_ms,
        "r_cog_share": wrapper.cog_time_s / train_s if wrapper else float("nan"),
        "r_cog_ms_per_call": wrapper.cog_time_s / max(wrapper.n_calls, 1) * 1e3
        if wrapper else float("nan"),
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=300, help="timed training steps per method")
    parser.add_argument("--warmup", type=int, default=200, help="steps before training starts")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--n-envs", type=int, default=1)
    parser.add_argument("--methods", default="vanilla,ours,lagrangian")
    parser.add_argument("--reward-model", default=None, help="trained model folder (optional)")
    args = parser.parse_args()
    r_cog = reward_fn(args.reward_model)
    results = {name: time_method(name, args, r_cog) for name in args.methods.split(",")}
    base = results.get("vanilla", next(iter(results.values())))["steps_per_s"]
    print(f"load average {os.getloadavg()[0]:.1f}; {args.steps} steps x {args.n_envs} env(s), "
          f"batch {args.batch_size}, torch threads {torch.get_num_threads()}")  # fmt: skip
    print(f"{'method':12s} {'steps/s':>9s} {'x vanilla':>9s} {'grad step':>10s} "
          f"{'r_cog share':>11s} {'r_cog/call':>10s}")  # fmt: skip
    for name, r in results.items():
        share = "" if np.isnan(r["r_cog_share"]) else f"{100 * r['r_cog_share']:.1f} %"
        call = "" if np.isnan(r["r_cog_ms_per_call"]) else f"{r['r_cog_ms_per_call']:.2f} ms"
        print(f"{name:12s} {r['steps_per_s']:9.1f} {r['steps_per_s'] / base:9.2f} "
              f"{r['grad_ms']:8.1f} ms {share:>11s} {call:>10s}")  # fmt: skip


if __name__ == "__main__":
    main()
