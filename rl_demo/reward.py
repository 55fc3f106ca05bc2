"""Reward terms of the driving benchmark, one function each; weights in :class:`RewardConfig`.

``r = beta * r_cog + r_collide * [collision] + omega * r_idle * [speed < idle] + delta * r_gap``

The gap term follows the study's authors' public code: with the time gap
``t = (gap - standstill_gap) / v_ego``, ``r_gap = +t`` for ``1 <= t < 2`` s, ``max(-1/t, -10)``
below 1 s and ``max(-t, -10)`` from 2 s. One deviation: for ``t <= 0`` (closer than the 4 m
standstill gap, or touching) ``-1/t`` would be *positive* and reward tailgating, so it is set to
the floor (-10) instead; see ``docs/rl-benchmark.md``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: A cognitive reward: a batch of observations ``(N, 3, H, W)`` uint8 to ``(N,)`` floats.
CognitiveRewardFn = Callable[[np.ndarray], np.ndarray]

#: Names of the terms in ``info["reward_terms"]`` (unweighted) and ``info["rewards"]`` (weighted).
TERMS = ("cog", "collide", "idle", "gap")


@dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward terms (the study's values by default).

    Parameters
    ----------
    beta : float
        Weight of the cognitive reward ``r_cog`` (negative: a high predicted error is bad).
    r_collide : float
        Reward on the step of a collision.
    omega, r_idle : float
        Weight and value of the idle term, given while the ego is slower than ``idle_speed_mps``.
    idle_speed_mps : float
        Speed below which the ego counts as idle (m/s).
    delta : float
        Weight of the gap term.
    standstill_gap_m : float
        Gap subtracted before dividing by the speed (m).
    gap_floor : float
        Lowest value of the gap term.
    """

    beta: float = -1.0
    r_collide: float = -100.0
    omega: float = 1.0
    r_idle: float = -1.0
    idle_speed_mps: float = 0.2
    delta: float = 1.0
    standstill_gap_m: float = 4.0
    gap_floor: float = -10.0


def time_gap_s(
    gap_m: np.ndarray | float, ego_speed_mps: np.ndarray | float, standstill_gap_m: float = 4.0
) -> np.ndarray:
    """``(gap - standstill_gap) / v_ego`` (s); +-inf at standstill (sign of the numerator)."""
    gap = np.asarray(gap_m, dtype=float) - standstill_gap_m
    v = np.asarray(ego_speed_mps, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(v > 0, gap / np.where(v > 0, v, 1.0), np.where(gap > 0, np.inf, -np.inf))
    return t


def r_gap(
    gap_m: np.ndarray | float,
    ego_speed_mps: np.ndarray | float,
    config: RewardConfig = RewardConfig(),
) -> np.ndarray:
    """Gap term: ``+t`` for 1 <= t < 2 s, ``max(-1/t, floor)`` below 1 s, ``max(-t, floor)`` above.

    ``t <= 0`` (within the standstill gap) gives the floor.
    """
    t = time_gap_s(gap_m, ego_speed_mps, config.standstill_gap_m)
    floor = config.gap_floor
    with np.errstate(divide="ignore", invalid="ignore"):
        below = np.where(t > 0, np.maximum(-1.0 / np.where(t > 0, t, 1.0), floor), floor)
    above = np.maximum(-t, floor)
    return np.where(t < 1, below, np.where(t < 2, t, above))


def ttc_target_s(
    gap_m: np.ndarray | float,
    ego_speed_mps: np.ndarray | float,
    front_speed_mps: np.ndarray | float,
    ttc_max_s: float = 5.0,
) -> np.ndarray:
    """``clip(gap / (v_ego - v_front), 0, ttc_max)`` (s): ``ttc_max`` when not closing in."""
    gap = np.asarray(gap_m, dtype=float)
    closing = np.asarray(ego_speed_mps, dtype=float) - np.asarray(front_speed_mps, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing > 0, gap / np.where(closing > 0, closing, 1.0), np.inf)
    ttc = np.where(gap <= 0, 0.0, ttc)
    return np.clip(ttc, 0.0, ttc_max_s)


def reward_terms(
    collided: bool,
    ego_speed_mps: float,
    gap_m: float,
    r_cog: float = 0.0,
    config: RewardConfig = RewardConfig(),
) -> dict[str, float]:
    """The unweighted terms of one step: ``cog``, ``collide``, ``idle`` and ``gap``."""
    return {
        "cog": float(r_cog),
        "collide": float(config.r_collide) if collided else 0.0,
        "idle": float(config.r_idle) if ego_speed_mps < config.idle_speed_mps else 0.0,
        "gap": float(r_gap(gap_m, ego_speed_mps, config)) if np.isfinite(gap_m) else 0.0,
    }


def weighted_terms(
    terms: dict[str, float], config: RewardConfig = RewardConfig()
) -> dict[str, float]:
    """Each term times its weight (``beta``, 1, ``omega``, ``delta``); their sum is the reward."""
    return {
        "cog": config.beta * terms["cog"],
        "collide": terms["collide"],
        "idle": config.omega * terms["idle"],
        "gap": config.delta * terms["gap"],
    }
