"""A low-dimensional view of emergency braking, for fast learning tests and sanity checks.

:class:`LowDimBraking` replaces the frames by ``[gap / 50 m, v_ego / 10 m/s, v_lead / 10 m/s,
ttc / 5 s]`` (float32) read from the highway-env scene, or a subset of them (``fields``);
rewards, ``info`` and episodes are the environment's. It separates "can TD3 learn the task"
from "can it learn it from pixels", and, with a subset, "which quantities does it need".
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from .reward import ttc_target_s

#: The observation's quantities, in order, with their scales.
FIELDS = {"gap": 50.0, "speed": 10.0, "lead_speed": 10.0, "ttc": 5.0}


class LowDimBraking(gym.ObservationWrapper):
    """``EmergencyBrakingEnv`` with ``[gap/50, v/10, v_lead/10, ttc/5]`` observations.

    Parameters
    ----------
    env : gymnasium.Env
        ``cogreward/EmergencyBraking-v0``.
    fields : sequence of str
        The quantities observed, a subset of :data:`FIELDS` (default all four, in that order).
    """

    def __init__(self, env: gym.Env, fields: Sequence[str] = tuple(FIELDS)) -> None:
        super().__init__(env)
        unknown = sorted(set(fields) - set(FIELDS))
        if unknown or not fields:
            raise ValueError(f"fields must be a non-empty subset of {list(FIELDS)}, got {fields}")
        self.fields = tuple(fields)
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(len(self.fields),), dtype=np.float32
        )

    def observation(self, observation) -> np.ndarray:
        env = self.env.unwrapped
        gap, v, v_lead = env.gap_m, env.vehicle.speed, env.lead.speed
        values = {"gap": gap, "speed": v, "lead_speed": v_lead,
                  "ttc": float(ttc_target_s(gap, v, v_lead, env.cfg.ttc_max_s))}  # fmt: skip
        return np.array([values[f] / FIELDS[f] for f in self.fields], dtype=np.float32)
