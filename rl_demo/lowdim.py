"""A low-dimensional view of emergency braking, for fast learning tests and sanity checks.

:class:`LowDimBraking` replaces the frames by ``[gap / 50 m, v_ego / 10 m/s, v_lead / 10 m/s,
ttc / 5 s]`` (float32) read from the highway-env scene; rewards, ``info`` and episodes are the
environment's. It separates "can TD3 learn the task" from "can it learn it from pixels".
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from .reward import ttc_target_s


class LowDimBraking(gym.ObservationWrapper):
    """``EmergencyBrakingEnv`` with ``[gap/50, v/10, v_lead/10, ttc/5]`` observations."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float32)

    def observation(self, observation) -> np.ndarray:
        env = self.env.unwrapped
        gap, v, v_lead = env.gap_m, env.vehicle.speed, env.lead.speed
        ttc = float(ttc_target_s(gap, v, v_lead, env.cfg.ttc_max_s))
        return np.array([gap / 50.0, v / 10.0, v_lead / 10.0, ttc / 5.0], dtype=np.float32)
