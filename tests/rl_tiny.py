"""Small parts for the RL tests (imported as ``rl_tiny``, like ``hostile``).

- :func:`tiny_preset`: ``smoke`` cut to 150 training steps of which the first 100 fill the
  buffer (50 gradient steps, batch 8), 40-m training routes;
- :func:`tiny_cnn_config`: TD3 with a two-layer CNN (any SB3 policy works for the baselines'
  plumbing);
- :func:`synthetic_clips`: RLHF clips whose truth (TTC, collisions) is known from how their
  frames are drawn.
"""

from __future__ import annotations

import numpy as np

from rl_demo.presets import PRESETS, Preset


def tiny_preset(name: str = "tiny", eval_episodes: int = 1, **changes) -> Preset:
    """``smoke`` cut to 150 steps, ``eval_episodes`` evaluation episodes, attention at steps 2
    and 5; ``changes`` replace further fields (e.g. ``tracks=("state",)``)."""
    smoke = PRESETS["smoke"]
    fields = {"total_timesteps": 150, "eval_episodes": eval_episodes, "route_length_m": 40.0,
              "attention_frames": (2, 5),
              "td3": {**smoke.td3, "learning_starts": 100, "batch_size": 8}}  # fmt: skip
    return smoke.replace(name=name, **{**fields, **changes})


def tiny_cnn_config(**extra) -> dict:
    """TD3 with a two-layer CNN; ``extra`` config sections (``bc``, ``rlhf``, ...) on top."""
    import torch as th
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class TinyCnn(BaseFeaturesExtractor):
        def __init__(self, observation_space, features_dim: int = 32):
            super().__init__(observation_space, features_dim)
            c = observation_space.shape[0]
            self.net = th.nn.Sequential(
                th.nn.Conv2d(c, 8, 5, stride=3), th.nn.ReLU(),
                th.nn.Conv2d(8, 16, 3, stride=2), th.nn.ReLU(),
                th.nn.AdaptiveAvgPool2d((3, 4)), th.nn.Flatten(),
                th.nn.Linear(16 * 12, features_dim), th.nn.ReLU(),
            )  # fmt: skip

        def forward(self, obs):
            return self.net(obs)

    config = {
        "policy": "CnnPolicy",
        "policy_kwargs": {"features_extractor_class": TinyCnn, "net_arch": [32, 32]},
        "td3": {"buffer_size": 2000, "learning_starts": 50, "batch_size": 32},
    }
    config.update(extra)
    return config


def synthetic_clips(n: int, seed: int, steps: int = 20, k: int = 3):
    """Clips closing in on a lead box at 2 m/s from a gap drawn in [1, 16] m.

    The box is drawn in perspective (bottom edge, height and width ~ 1 / distance), so the
    frames show the gap; the truth is TTC = gap / 2 s (capped at 5 s as ``info["ttc"]``) and
    a collision on every step with gap <= 0.
    """
    from rl_demo.algos.rlhf import ClipSet

    rng = np.random.default_rng(seed)
    g0 = rng.uniform(1.0, 16.0, n)
    t = (np.arange(-(k - 1), steps) + 1) * 0.1  # frame times; step j ends with frame j + k - 1
    gap = g0[:, None] - 2.0 * t[None, :]
    frames = np.zeros((n, steps + k - 1, 45, 80), np.uint8)
    frames[:, :, 20:] = 90  # sky above the horizon, road below
    d = np.maximum(gap, 0.05) + 2.25  # from the driver's eye
    bottom, half_w = np.minimum(20 + 48 / d, 45), np.minimum(36 / d, 40)
    top = np.maximum(bottom - 60 / d, 0)
    for i in range(n):
        for j in range(steps + k - 1):
            rows = slice(int(top[i, j]), int(np.ceil(bottom[i, j])))
            cols = slice(int(40 - half_w[i, j]), int(np.ceil(40 + half_w[i, j])))
            frames[i, j, rows, cols] = 240
    step_gap = gap[:, k - 1 :]
    ttc = np.clip(step_gap / 2.0, 0, 5)
    ids = [f"ep{seed}-t{i:04d}" for i in range(n)]
    actions = np.zeros((n, steps, 1), np.float32)
    return ClipSet(ids, frames, actions, (step_gap <= 0).sum(1), ttc.min(1), k)
