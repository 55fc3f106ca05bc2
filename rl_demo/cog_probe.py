"""r_cog on the environment's own frames: how the reward model's output varies with the TTC and
the gap along driven episodes.

:func:`probe_rcog` rolls out drivers that read ``info`` (by default the scenario's scripted
driver and constant full throttle, :func:`rl_demo.bench.references.reference_drivers`) through
a scenario's environment for a few seeded episodes, scores every observation (the reset one
and each step's) with the reward model and returns one row per observation: scenario, driver,
episode, step, TTC, gap (braking; NaN for the left turn), crashed, ``p_high`` (the reward
model's P(high ERP)) and, for braking, ``p_high_sim``: the dataset simulator's own P(high) of a
brake onset in that state (:func:`simulated_p_high`, the truth the reward model's labels are
drawn from; NaN for the left turn, whose intersection the dataset does not have).
:func:`spearman_table` gives per scenario (and driver) the Spearman rank correlation of
``p_high`` with the TTC and with the gap. ``bench/bench_rl_cog_probe.py`` plots it
(docs/figures/rcog_vs_ttc.png); docs/rl-benchmark.md, "The cognitive reward on the
environment's frames", has the measurements.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from .reward import CognitiveRewardFn

#: The drivers :func:`probe_rcog` uses by default (names of ``reference_drivers``' drivers).
DEFAULT_DRIVERS = ("scripted", "full throttle")

COLUMNS = ("scenario", "driver", "episode", "step", "ttc", "gap_m", "crashed", "p_high_sim",
           "p_high")  # fmt: skip


def simulated_p_high(
    gap_m, ego_speed_mps, lead_speed_mps, realism: str | None = None
) -> np.ndarray:
    """The dataset simulator's P(high ERP) of an active driver's brake onset at this gap and
    closing speed (``cogdata.scene.criticality`` of the gap and the unclipped TTC, then
    ``cogdata.simulate.dataset.p_high_for_trials``; docs/simulator.md), at the simulator's
    realism level ``realism`` (None: its default): the level of the dataset the reward model's
    labels came from."""
    from cogdata.scene import criticality
    from cogdata.simulate.dataset import SimulationConfig, p_high_for_trials

    gap = np.asarray(gap_m, dtype=float)
    closing = np.asarray(ego_speed_mps, dtype=float) - np.asarray(lead_speed_mps, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        ttc = np.where(closing > 0, gap / np.where(closing > 0, closing, 1.0), np.nan)
    ttc = np.where(gap <= 0, 0.0, ttc)
    config = SimulationConfig() if realism is None else SimulationConfig(realism=realism)
    return p_high_for_trials(criticality(gap, ttc), "active", config)


def _drivers(scenario: str, names: Sequence[str]) -> dict[str, Callable[[dict], np.ndarray]]:
    from .bench.references import reference_drivers

    have = reference_drivers(scenario)
    out = {}
    for name in names:
        match = [k for k in have if k == name or k.startswith(f"{name} ")]
        if not match:
            raise ValueError(f"no driver {name!r} for {scenario} (have: {', '.join(have)})")
        out[match[0]] = have[match[0]]
    return out


def probe_rcog(
    r_cog: CognitiveRewardFn,
    scenarios: Sequence[str] = ("braking", "leftturn"),
    *,
    episodes: int = 3,
    seed0: int = 0,
    drivers: Sequence[str] = DEFAULT_DRIVERS,
    env_kwargs: Mapping[str, Mapping] | None = None,
    batch_size: int = 256,
    realism: str | None = None,
) -> pd.DataFrame:
    """P(high ERP) of the reward model on every observation of driven episodes.

    Parameters
    ----------
    r_cog : callable
        The reward model: observations ``(N, 3, 45, 80)`` uint8 to ``(N,)`` P(high).
    scenarios : sequence of str
        Names of :data:`rl_demo.bench.scenarios.SCENARIOS`.
    episodes : int
        Episodes per driver, seeds ``seed0, seed0 + 1, ...`` (the same for every driver).
    drivers : sequence of str
        Drivers of :func:`~rl_demo.bench.references.reference_drivers` by name or first word
        (``"scripted"``, ``"full throttle"``, ``"stand still"``).
    env_kwargs : mapping, optional
        Per scenario, keyword arguments of its environment (default: the training map).
    batch_size : int
        Observations per reward-model call.
    realism : str | None
        The simulator's realism level for ``p_high_sim`` (:func:`simulated_p_high`; None: its
        default): that of the dataset the reward model was trained on.

    Returns
    -------
    pandas.DataFrame
        Columns :data:`COLUMNS`; ``step`` 0 is the reset observation.
    """
    import gymnasium as gym

    import rl_demo.envs  # noqa: F401

    from .bench.scenarios import SCENARIOS

    rows, frames = [], []
    for scenario in scenarios:
        env = gym.make(SCENARIOS[scenario], **dict((env_kwargs or {}).get(scenario, {})))
        for name, driver in _drivers(scenario, drivers).items():
            for k in range(episodes):
                obs, info = env.reset(seed=seed0 + k)
                step, done = 0, False
                while True:
                    gap = float(info.get("gap_m", np.nan))
                    p_sim = np.nan
                    if "lead_speed" in info:
                        p_sim = float(simulated_p_high(gap, info["speed"], info["lead_speed"],
                                                      realism))  # fmt: skip
                    rows.append((scenario, name, k, step, float(info["ttc"]), gap,
                                 bool(info.get("crashed", False)), p_sim))  # fmt: skip
                    frames.append(obs)
                    if done:
                        break
                    obs, _, terminated, truncated, info = env.step(driver(info))
                    step += 1
                    done = terminated or truncated
        env.close()
    table = pd.DataFrame(rows, columns=list(COLUMNS[:-1]))
    if not frames:
        return table.assign(p_high=pd.Series(dtype=float))
    stack = np.stack(frames)
    p = [np.asarray(r_cog(stack[i : i + batch_size]), dtype=np.float64).reshape(-1)
         for i in range(0, len(stack), batch_size)]  # fmt: skip
    table["p_high"] = np.concatenate(p)
    return table


def spearman_table(table: pd.DataFrame, by: Sequence[str] = ("scenario",)) -> pd.DataFrame:
    """Spearman correlation of ``p_high`` with ``ttc`` and with ``gap_m`` per group of ``by``,
    with the number of observations and the range of ``p_high`` (NaN where a column is
    constant or missing)."""
    from scipy.stats import spearmanr

    def rho(x: pd.Series, y: pd.Series) -> float:
        ok = x.notna() & y.notna()
        if ok.sum() < 3 or x[ok].nunique() < 2 or y[ok].nunique() < 2:
            return float("nan")
        return float(spearmanr(x[ok], y[ok]).statistic)

    rows = []
    for key, group in table.groupby(list(by), sort=False):
        key = key if isinstance(key, tuple) else (key,)
        rows.append({
            **dict(zip(by, key, strict=True)),
            "n": len(group),
            "spearman_ttc": rho(group["p_high"], group["ttc"]),
            "spearman_gap": rho(group["p_high"], group["gap_m"]),
            "p_high_min": float(group["p_high"].min()),
            "p_high_median": float(group["p_high"].median()),
            "p_high_max": float(group["p_high"].max()),
        })  # fmt: skip
    return pd.DataFrame(rows)
