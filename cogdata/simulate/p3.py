"""The P3 of each simulated brake trial: its class, probability, amplitude and latency.

The P3 model depends on the realism level (:mod:`.realism`, ``SimulationConfig.realism``;
``docs/simulator.md`` explains both). ``easy`` (the bimodal model, its parameters in
:class:`SimulationConfig`):

* each brake trial is **ERP-inducing** with probability
  ``p_high = sigmoid((criticality - p_high_criticality_mid) / p_high_criticality_scale)`` for
  active driving, times ``p_high_passive_factor`` for passive driving. ``criticality`` in
  [0, 1] is a function of the gap and time-to-collision at brake onset
  (:func:`cogdata.scene.criticality`), i.e. of what the frames at onset show (the lead
  vehicle's size and its growth);
* the true class (``erp_class``) is drawn from ``p_high``: ``high`` (induced) or ``low``;
* amplitude at Pz (uV, average reference): induced ``N(p3_induced_uv, p3_induced_sd_uv)``
  (times ``p3_passive_amplitude_factor`` for passive driving), not induced
  ``N(p3_baseline_uv, p3_baseline_sd_uv)``, clipped at 0;
* peak latency (s) = ``base + slope * (reaction_time - subject's mean RT) + N(0, sd)``,
  clipped to a plausible window; passive trials (no response) use the subject's mean RT.

``study`` (the graded model, :class:`~cogdata.simulate.realism.Realism`): the amplitude is a
continuous function of the criticality plus the participant's offset and the trial's own
variability; ``erp_class`` is ``high`` where that amplitude exceeds a fixed threshold and
``p_high`` is the probability of that given the scene and the control mode (a normal CDF). The
latency model is the same with a weaker slope and a larger jitter.

The Bayes ceiling of a scene-only classifier of the true class, ``mean(max(p_high, 1 -
p_high))`` (:func:`bayes_ceiling`), is written to ``simulation.json``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from ..ceilings import bayes_ceiling  # noqa: F401 - re-exported (cogdata.simulate.dataset)

if TYPE_CHECKING:
    from .dataset import SimulationConfig


def p_high_for_trials(
    criticality: np.ndarray, control: str, config: SimulationConfig
) -> np.ndarray:
    """Probability that each brake trial is ``high`` given its scene (see the module docstring).

    Bimodal model (easy): ``sigmoid((criticality - mid) / scale)``, times
    ``p_high_passive_factor`` for passive driving. Graded model (study):
    ``Phi((mu - threshold) / sqrt(p3_subject_sd_uv**2 + p3_trial_sd_uv**2))`` with ``mu`` the
    scene's mean amplitude (:func:`graded_mean_uv`).
    """
    crit = np.asarray(criticality, dtype=float)
    level = config.realism_level()
    if level.p3_model == "graded":
        from scipy.stats import norm

        sd = float(np.hypot(level.p3_subject_sd_uv, level.p3_trial_sd_uv))
        mu = graded_mean_uv(crit, control, config)
        return norm.cdf((mu - level.p3_class_threshold_uv()) / sd)
    z = (crit - config.p_high_criticality_mid) / config.p_high_criticality_scale
    p = 1.0 / (1.0 + np.exp(-np.clip(z, -50.0, 50.0)))
    return p if control == "active" else config.p_high_passive_factor * p


def graded_mean_uv(criticality: np.ndarray, control: str, config: SimulationConfig) -> np.ndarray:
    """Graded model: the mean P3 amplitude (uV at Pz) of a scene, over participants and trials.

    ``f * (p3_graded_floor_uv + p3_graded_range_uv * sigmoid((criticality - mid) / scale))``
    with ``f`` = 1 for active and ``p3_passive_amplitude_factor`` for passive driving.
    """
    level = config.realism_level()
    crit = np.asarray(criticality, dtype=float)
    z = (crit - config.p_high_criticality_mid) / config.p_high_criticality_scale
    mu = level.p3_graded_floor_uv + level.p3_graded_range_uv / (1.0 + np.exp(-np.clip(z, -50, 50)))
    return mu if control == "active" else config.p3_passive_amplitude_factor * mu


def p3_for_trials(
    trials: pd.DataFrame, control: str, rt_mean_s: float, config: SimulationConfig,
    rng: np.random.Generator, p3_offset_uv: float = 0.0,
) -> pd.DataFrame:  # fmt: skip
    """Decide ``p_high``, the ERP class, the P3 amplitude (uV) and latency (s) of each trial.

    ``p3_offset_uv`` is the participant's offset of the graded model (``draw_participant``;
    unused by the bimodal one).
    """
    n = len(trials)
    crit = trials["criticality"].to_numpy(dtype=float)
    p_high = p_high_for_trials(crit, control, config)
    level = config.realism_level()
    if level.p3_model == "graded":
        amplitude = (
            graded_mean_uv(crit, control, config)
            + p3_offset_uv
            + rng.normal(0.0, level.p3_trial_sd_uv, n)
        )
        induced = amplitude > level.p3_class_threshold_uv()
    else:
        induced = rng.random(n) < p_high
        factor = 1.0 if control == "active" else config.p3_passive_amplitude_factor
        amplitude = np.where(
            induced,
            factor * rng.normal(config.p3_induced_uv, config.p3_induced_sd_uv, n),
            rng.normal(config.p3_baseline_uv, config.p3_baseline_sd_uv, n),
        )
    amplitude = np.maximum(amplitude, 0.0)
    rt = trials["reaction_time_s"].to_numpy(dtype=float)
    rt_eff = np.where(np.isfinite(rt), rt, rt_mean_s)
    latency = (
        config.p3_latency_base_s
        + config.p3_latency_rt_slope * (rt_eff - rt_mean_s)
        + rng.normal(0, config.p3_latency_sd_s, n)
    )
    latency = np.clip(latency, *config.p3_latency_range_s)
    return pd.DataFrame(
        {
            "onset_s": trials["onset_s"].to_numpy(dtype=float),
            "p_high": np.round(p_high, 4),
            "erp_class": np.where(induced, "high", "low"),
            "p3_amplitude_uv": np.round(amplitude, 4),
            "p3_latency_s": np.round(latency, 4),
        }
    )
