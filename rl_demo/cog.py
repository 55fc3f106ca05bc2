"""The cognitive reward for a vectorised environment: one model call per vectorised step.

:class:`CognitiveRewardVecEnv` wraps an SB3 ``VecEnv`` whose environments have no ``r_cog`` of
their own. After each step it scores the observations of all environments in one call of the
reward function (for example :class:`rewardmodel.CognitiveReward`; for an environment whose
episode just ended, its terminal observation, not the reset one), adds ``beta * r_cog`` to the
rewards and writes the term into ``info["reward_terms"]["cog"]`` (unweighted) and
``info["rewards"]["cog"]`` (weighted), as the environment itself would. It keeps the time spent
in the reward function (:attr:`cog_time_s`) and in the whole step (:attr:`step_time_s`).
"""

from __future__ import annotations

import time

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from .reward import CognitiveRewardFn


class CognitiveRewardVecEnv(VecEnvWrapper):
    """Add ``beta * r_cog(obs)`` to the rewards of a ``VecEnv``, batched over its environments.

    Parameters
    ----------
    venv : VecEnv
        Environments built without ``r_cog`` (it would be counted twice).
    r_cog : callable
        Batch of observations ``(N, 3, H, W)`` uint8 to ``(N,)`` floats.
    beta : float
        Weight of the term (the study: -1).
    """

    def __init__(self, venv: VecEnv, r_cog: CognitiveRewardFn, beta: float = -1.0) -> None:
        super().__init__(venv)
        self.r_cog, self.beta = r_cog, float(beta)
        self.cog_time_s = 0.0
        self.step_time_s = 0.0
        self.n_calls = 0
        self._t0 = 0.0

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self._t0 = time.perf_counter()
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        scored = np.array(obs, copy=True)
        for i, done in enumerate(dones):
            if done and "terminal_observation" in infos[i]:
                scored[i] = infos[i]["terminal_observation"]
        t0 = time.perf_counter()
        r_cog = np.asarray(self.r_cog(scored), dtype=np.float64).reshape(-1)
        self.cog_time_s += time.perf_counter() - t0
        self.n_calls += 1
        if r_cog.shape != (self.num_envs,):
            raise ValueError(f"r_cog returned shape {r_cog.shape}, expected ({self.num_envs},)")
        rewards = np.asarray(rewards, dtype=np.float32) + (self.beta * r_cog).astype(np.float32)
        for info, value in zip(infos, r_cog, strict=True):
            if "reward_terms" in info:
                info["reward_terms"] = {**info["reward_terms"], "cog": float(value)}
            if "rewards" in info:
                info["rewards"] = {**info["rewards"], "cog": self.beta * float(value)}
        self.step_time_s += time.perf_counter() - self._t0
        return obs, rewards, dones, infos

    @property
    def cog_share(self) -> float:
        """Share of the wrapped steps' wall time spent in ``r_cog`` (0 before any step)."""
        return self.cog_time_s / self.step_time_s if self.step_time_s else 0.0
