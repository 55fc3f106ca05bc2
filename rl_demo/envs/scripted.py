"""Scripted drivers for the environments: baselines, truth tests, benchmarks, demonstrations.

Both read only ``info`` (what the environment reports after each step), never its internals.
"""

from __future__ import annotations

import math

import numpy as np

from cogdata.scene import CarFollowingDriver, DriveParams, DriverObservation, pedals_from_accel

_PARAMS = DriveParams()


def acc_action(info: dict, params: DriveParams = _PARAMS) -> np.ndarray:
    """Adaptive cruise control for emergency braking: IDM on ``info``'s gap and speeds.

    Desired speed 12 m/s, time gap 1.2 s, standstill gap 4 m, acceleration 2 m/s^2,
    comfortable deceleration 3 m/s^2; the acceleration becomes pedals by the scenario's model.
    """
    v, dv, gap = info["speed"], info["speed"] - info["lead_speed"], info["gap_m"]
    s_star = 4.0 + max(0.0, v * 1.2 + v * dv / (2 * math.sqrt(2.0 * 3.0)))
    accel = 2.0 * (1 - (v / 12.0) ** 4 - (s_star / max(gap, 0.1)) ** 2)
    throttle, brake = pedals_from_accel(accel, params)
    return np.array([throttle - brake], dtype=np.float32)


def _reach_time_s(d: float, v: float, a: float = 2.0, v_max: float = 7.0) -> float:
    """Time to cover ``d`` m from speed ``v`` accelerating at ``a`` up to ``v_max``."""
    if d <= 0:
        return 0.0
    t1 = max(v_max - v, 0.0) / a
    d1 = v * t1 + 0.5 * a * t1 * t1
    if d <= d1:
        return (-v + math.sqrt(v * v + 2 * a * d)) / a
    return t1 + (d - d1) / v_max


def gap_accepting_action(
    info: dict, margin_s: float = 1.0, params: DriveParams = _PARAMS
) -> np.ndarray:
    """Gap acceptance for the left turn.

    Go (accelerate at up to 2 m/s^2 to 7 m/s) when every oncoming vehicle either leaves the
    conflict zone ``margin_s`` before the ego could enter it, or reaches it ``margin_s`` after
    the ego would have left it; otherwise stop 1 m before the zone and wait. Once at the zone
    the driver is committed.
    """
    s, v = info["route_s_m"], info["speed"]
    s_in, s_out = info["conflict_s_m"]
    x_lo, x_hi = info["conflict_x_m"]
    go = np.array([1.0 if v < 7.0 else 0.0], dtype=np.float32)
    if s >= s_in - 0.5:
        return go
    t_in, t_out = _reach_time_s(s_in - s, v), _reach_time_s(s_out - s, v)
    half = params.vehicle_length_m / 2
    if all(
        (x - half - x_hi) / vo > t_out + margin_s or (x + half - x_lo) / vo < t_in - margin_s
        for x, vo in info["oncoming"]
    ):
        return go
    stop = s_in - 1.0 - s
    if stop <= 0.3:
        return np.array([-1.0], dtype=np.float32)
    accel = float(np.clip(2.0 * (min(5.0, math.sqrt(3.0 * stop)) - v), -8.0, 2.0))
    throttle, brake = pedals_from_accel(accel, params)
    return np.array([throttle - brake], dtype=np.float32)


class CarFollowingPolicy:
    """The dataset's simulated participant (:class:`~cogdata.scene.CarFollowingDriver`) driving
    the emergency braking environment: IDM car following, a log-normal reaction time per brake
    onset, pedals held until the reaction, then braking.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the reaction times and time gaps.
    time_gap_s : float | None
        Initial desired time gap (s); the environment's ``initial_time_gap_s`` puts the driver
        where the scenario starts it (as the dataset simulator does).
    control, rt_mean_s, lighting
        As for :class:`~cogdata.scene.CarFollowingDriver`.
    params : DriveParams
        The scenario specification.
    """

    def __init__(
        self, rng: np.random.Generator, time_gap_s: float | None = None, control: str = "active",
        rt_mean_s: float = 0.55, lighting: str = "day", params: DriveParams = _PARAMS,
    ) -> None:  # fmt: skip
        self.driver = CarFollowingDriver(params, rng, control, rt_mean_s, lighting)
        if time_gap_s is not None:
            self.driver.time_gap_s = float(time_gap_s)

    def __call__(self, info: dict) -> np.ndarray:
        obs = DriverObservation(
            time_s=info["time_s"], ego_speed_mps=info["speed"], road_speed_mps=math.inf,
            lead_present=True, lead_speed_mps=info["lead_speed"], gap_m=info["gap_m"],
            lead_brake_lights=info["lead_braking"],
        )  # fmt: skip
        throttle, brake = self.driver.act(obs)
        return np.array([throttle - brake], dtype=np.float32)
