"""What the policy's network can read from the observation: a supervised ceiling for TD3.

Drives ``--episodes`` episodes of emergency braking on the training map with a noisy scripted
ACC driver (``rl_demo.envs.scripted.acc_action`` plus a per-episode bias and Gaussian noise, so
that gaps, speeds and closing speeds spread), keeps every observation with the true gap, ego
speed and TTC, and trains the policy's features extractor (``rl_demo.policy.AttentionCNN``) with
a small head to regress the three at once (Adam, batch 64). It prints the held-out R^2 of each
(20 % of the frames, split by episode) every ``--report`` steps.

TD3 has to learn at least this much from its reward alone: a quantity the extractor cannot
read even with direct supervision is one the critic and the actor cannot use either. The
low-dimensional variant of the task (``rl_demo.lowdim.LowDimBraking``) is given all three.

Usage::

    OMP_NUM_THREADS=1 python bench/bench_rl_observability.py [--episodes 30] [--steps 3000]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

TARGETS = ("gap_m", "speed_mps", "ttc_s")


def collect(episodes: int, seed: int):
    """Observations ``(N, 3, H, W)`` uint8, targets ``(N, 3)`` and episode ids ``(N,)``."""
    import gymnasium as gym

    import rl_demo.envs  # noqa: F401
    from rl_demo.envs.scripted import acc_action

    env = gym.make("cogreward/EmergencyBraking-v0", map="train")
    rng = np.random.default_rng(seed)
    frames, targets, ids = [], [], []
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        bias, done = rng.uniform(-0.3, 0.3), False
        while not done:
            action = np.clip(acc_action(info) + bias + rng.normal(0, 0.3), -1, 1)
            obs, _, terminated, truncated, info = env.step(np.atleast_1d(action).astype("f4"))
            done = terminated or truncated
            frames.append(obs)
            targets.append((info["gap_m"], info["speed"], info["ttc"]))
            ids.append(ep)
    return np.stack(frames), np.asarray(targets, dtype=np.float32), np.asarray(ids), env


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--steps", type=int, default=3000, help="gradient steps")
    parser.add_argument("--report", type=int, default=500)
    parser.add_argument("--lr", type=float, default=3e-4)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    import torch
    from torch import nn

    from rl_demo.policy import AttentionCNN

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    frames, y, ids, env = collect(args.episodes, args.seed)
    stats = zip(TARGETS, y.mean(0), y.std(0), strict=True)
    print(
        f"{len(frames)} frames from {args.episodes} episodes in {time.perf_counter() - t0:.0f} s;"
        " targets mean / std: " + ", ".join(f"{n} {m:.2f} / {s:.2f}" for n, m, s in stats)
    )
    test = ids >= np.quantile(np.unique(ids), 0.8)  # the last fifth of the episodes
    x = torch.as_tensor(frames).float() / 255.0
    mean, std = y[~test].mean(0), y[~test].std(0)
    target = torch.as_tensor((y - mean) / std)
    torch.manual_seed(args.seed)
    extractor = AttentionCNN(env.observation_space)
    head = nn.Sequential(nn.Linear(extractor.features_dim, 64), nn.ReLU(), nn.Linear(64, 3))
    params = list(extractor.parameters()) + list(head.parameters())
    optimizer = torch.optim.Adam(params, lr=args.lr)
    train_idx = torch.as_tensor(np.flatnonzero(~test))
    test_idx = torch.as_tensor(np.flatnonzero(test))
    generator = torch.Generator().manual_seed(args.seed)
    t_train = time.perf_counter()
    for step in range(1, args.steps + 1):
        batch = train_idx[torch.randint(len(train_idx), (64,), generator=generator)]
        loss = (head(extractor(x[batch])) - target[batch]).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if step % args.report == 0 or step == args.steps:
            with torch.no_grad():
                pred = head(extractor(x[test_idx]))
                truth = target[test_idx]
                r2 = 1 - (pred - truth).pow(2).mean(0) / truth.var(0)
            print(f"step {step:5d}  held-out R^2  " + "  ".join(
                f"{n} {v:.3f}" for n, v in zip(TARGETS, r2.tolist(), strict=True)) +
                f"   ({time.perf_counter() - t_train:.0f} s)", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
