"""The study's drives: a lead vehicle that brakes without warning, and a road of left bends.

Two parts are kept apart so that a reinforcement learning agent can later replace the driver:

* the **world** (:class:`DrivingWorld`, built by :class:`EmergencyBrakingWorld` or
  :class:`LeftTurnWorld`): the road, the lead vehicle's behaviour (drawn up front, independent
  of the ego) and oncoming traffic. The caller moves the ego with
  ``world.step(ego_accel_mps2, dt)``; the ego keeps to the centre of its lane;
* the **driver** (:class:`CarFollowingDriver`): an IDM car follower that presses the pedals.
  ``active`` control is the simulated participant, who reacts to each brake onset after a
  reaction time drawn per trial; ``passive`` control is an automated system that brakes after
  a fixed latency (no participant response).

:func:`simulate_drive` runs the two at :data:`~cogdata.layout.VEHICLE_SFREQ` and returns a
:class:`Drive`: the vehicle stream, the trials and :meth:`Drive.scene_at` for the renderer.
Time 0 is the first EEG sample. Everything is deterministic given the ``numpy`` generator.

Criticality of a brake trial (documented in :func:`criticality`) is a function of the gap and
time-to-collision at brake onset, so that it is visible in the frames as the lead vehicle's
size and position.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..layout import (
    CONTROL_MODES,
    EVENT_BRAKE_ONSET,
    EVENT_TURN_ONSET,
    FRAME_RATE,
    LIGHTING,
    TASKS,
    VEHICLE_SFREQ,
)
from .geometry import Lane, PolylineLane, Road, SceneState, VehicleState
from .render import SemanticRenderer

logger = logging.getLogger(__name__)

#: Columns of :attr:`Drive.vehicle`.
VEHICLE_COLUMNS = (
    "time_s", "steering", "throttle", "brake", "ego_speed_mps", "lead_speed_mps", "gap_m",
    "ttc_s", "ego_x_m", "ego_y_m", "ego_heading_rad", "lead_x_m", "lead_y_m", "lead_heading_rad",
)  # fmt: skip
#: Columns of :attr:`Drive.trials`.
TRIAL_COLUMNS = (
    "trial", "onset_s", "response_s", "reaction_time_s", "lead_speed_mps", "ego_speed_mps",
    "gap_m", "ttc_s", "criticality",
)  # fmt: skip
#: Columns of :attr:`Drive.other_vehicles` (one row per vehicle and vehicle sample).
OTHER_VEHICLE_COLUMNS = ("sample", "time_s", "vehicle_id", "x_m", "y_m", "heading_rad", "speed_mps")

_EPS_S = 1e-9


@dataclass(frozen=True)
class DriveParams:
    """Parameters of the drives; defaults follow the study's design.

    Grouped as: lead vehicle, driver and automation, vehicle, road, oncoming traffic,
    criticality.

    Parameters
    ----------
    lead_speed_range_mps : (float, float)
        Cruising speed, drawn anew after every braking (m/s); at most 8 m/s in the study.
    lead_accel_mps2 : float
        The lead's acceleration back to cruising speed (m/s^2).
    brake_interval_range_s : (float, float)
        Time between brake onsets, uniform (s); the first onset comes as long after the start.
    brake_decel_range_mps2 : (float, float)
        Deceleration of a sudden braking, uniform (m/s^2).
    brake_duration_range_s : (float, float)
        How long the lead brakes (brake lights on), uniform (s); then it re-accelerates.
    lead_min_speed_mps : float
        The lead slows to no less than this (m/s): it brakes hard but does not stop.
    end_margin_s : float
        No trial starts later than this before the end (s), so a response and 1 s follow it.

    desired_speed_mps : float
        Free-road speed the driver wants (m/s); IDM car following with the parameters below.
    time_gap_range_s : (float, float)
        Desired time gap, drawn anew after each braking episode (s); together with the lead's
        speed it spreads the gap at brake onset over roughly 8-35 m.
    min_gap_m : float
        IDM standstill gap (m).
    max_accel_mps2, comfort_decel_mps2 : float
        IDM acceleration and comfortable deceleration (m/s^2).
    max_decel_mps2 : float
        Hardest braking the driver applies (m/s^2).
    response_decel_mps2, response_hold_s : float
        At the response the driver brakes at least this hard (m/s^2) for this long (s).
    rt_trial_sd_s : float
        Trial-to-trial SD of the reaction time (s); reaction times are log-normal with mean
        ``rt_mean_s`` (plus ``rt_night_shift_s`` at night).
    rt_night_shift_s : float
        Extra mean reaction time at night (s).
    rt_min_s : float
        Floor of a reaction time (s).
    passive_latency_s : float
        Latency of the automated system's braking after a brake onset (s).

    throttle_accel_mps2, brake_decel_full_mps2, coast_decel_mps2 : float
        Acceleration at full throttle, deceleration at full brake, and the coasting
        deceleration with both pedals released (m/s^2): ``a = A_t * throttle - A_b * brake
        - coast * (1 - throttle)``.
    wheelbase_m, max_wheel_angle_rad : float
        Kinematic bicycle: steering ``= atan(wheelbase * curvature) / max_wheel_angle``.
    vehicle_length_m, vehicle_width_m, vehicle_height_m : float
        Size of every vehicle (m).

    lane_width_m : float
        Lane width (m). Both tasks have two lanes: the ego's, and an oncoming lane on its left.
    road_step_m : float
        Sampling of the road's centreline (m).
    road_curvature_max_per_m : float
        Emergency braking: the road curves gently, ``kappa(s) = k_max * sin(2 pi s / L + phi)``
        (1/m); small enough that the lead stays near the frame centre.
    road_curvature_wavelength_range_m : (float, float)
        Range of ``L`` (m).
    turn_radius_m, turn_angle_deg : float
        Left turn: radius (m) and angle (deg) of each left bend.
    recovery_radius_m : float
        Radius of the gentle right bend that restores the heading after each left bend (m),
        so the road zig-zags instead of circling; right bends are not events.
    straight_range_m : (float, float)
        Length of the straights between bends, uniform (m).
    curve_ramp_m : float
        Length of the curvature ramps into and out of a bend (m).
    lateral_accel_mps2 : float
        The driver slows for bends to keep the lateral acceleration below this (m/s^2).
    cruise_speed_mps : float
        Left turn: the driver's speed on straights (m/s).

    oncoming_interval_range_s, leftturn_oncoming_interval_range_s : (float, float)
        Time between oncoming vehicles, uniform (s), in emergency braking and left turn drives.
    oncoming_speed_range_mps : (float, float)
        Their speed (m/s).
    oncoming_spawn_ahead_m : float
        They appear this far ahead of the ego (m).

    criticality_gap_near_m, criticality_gap_far_m : float
        Gap (m) at which the gap term of the criticality is 1 and 0 (linear between).
    criticality_ttc_near_s, criticality_ttc_far_s : float
        Time-to-collision (s) at which the TTC term is 1 and 0 (linear between).
    """

    lead_speed_range_mps: tuple[float, float] = (6.0, 8.0)
    lead_accel_mps2: float = 2.5
    brake_interval_range_s: tuple[float, float] = (4.0, 7.0)
    brake_decel_range_mps2: tuple[float, float] = (4.0, 7.0)
    brake_duration_range_s: tuple[float, float] = (0.8, 1.5)
    lead_min_speed_mps: float = 2.0
    end_margin_s: float = 3.0

    desired_speed_mps: float = 12.0
    time_gap_range_s: tuple[float, float] = (0.8, 5.5)
    min_gap_m: float = 2.0
    max_accel_mps2: float = 2.0
    comfort_decel_mps2: float = 2.5
    max_decel_mps2: float = 8.0
    response_decel_mps2: float = 3.0
    response_hold_s: float = 0.4
    rt_trial_sd_s: float = 0.1
    rt_night_shift_s: float = 0.05
    rt_min_s: float = 0.25
    passive_latency_s: float = 0.2

    throttle_accel_mps2: float = 3.0
    brake_decel_full_mps2: float = 9.0
    coast_decel_mps2: float = 0.6
    wheelbase_m: float = 2.7
    max_wheel_angle_rad: float = 0.5
    vehicle_length_m: float = 4.5
    vehicle_width_m: float = 1.8
    vehicle_height_m: float = 1.5

    lane_width_m: float = 3.5
    road_step_m: float = 4.0
    road_curvature_max_per_m: float = 1.0 / 600.0
    road_curvature_wavelength_range_m: tuple[float, float] = (300.0, 700.0)
    turn_radius_m: float = 20.0
    turn_angle_deg: float = 90.0
    recovery_radius_m: float = 40.0
    straight_range_m: tuple[float, float] = (25.0, 50.0)
    curve_ramp_m: float = 8.0
    lateral_accel_mps2: float = 2.0
    cruise_speed_mps: float = 10.0

    oncoming_interval_range_s: tuple[float, float] = (6.0, 18.0)
    leftturn_oncoming_interval_range_s: tuple[float, float] = (3.0, 9.0)
    oncoming_speed_range_mps: tuple[float, float] = (8.0, 13.0)
    oncoming_spawn_ahead_m: float = 150.0

    criticality_gap_near_m: float = 8.0
    criticality_gap_far_m: float = 35.0
    criticality_ttc_near_s: float = 2.0
    criticality_ttc_far_s: float = 10.0


def criticality(
    gap_m: np.ndarray | float, ttc_s: np.ndarray | float, params: DriveParams = DriveParams()
) -> np.ndarray:
    """Criticality of a brake onset, in [0, 1].

    ``max(gap_term, ttc_term)`` with ``gap_term = clip((35 - gap) / (35 - 8), 0, 1)`` and
    ``ttc_term = clip((10 - ttc) / (10 - 2), 0, 1)`` (0 where the ego is not closing in, TTC
    nan). A small gap or a short TTC gives 1; the gap term is what the frames show directly
    (the lead's size and height in the image), the TTC term its growth across frames.

    Parameters
    ----------
    gap_m : array-like
        Bumper-to-bumper gap at onset (m).
    ttc_s : array-like
        Time to collision at onset (s), nan when not closing.
    params : DriveParams
        Gives the near / far gap (m) and TTC (s) of the two linear terms.
    """
    gap = np.asarray(gap_m, dtype=float)
    ttc = np.asarray(ttc_s, dtype=float)
    p = params
    gap_far, gap_near = p.criticality_gap_far_m, p.criticality_gap_near_m
    ttc_far, ttc_near = p.criticality_ttc_far_s, p.criticality_ttc_near_s
    gap_term = (gap_far - gap) / (gap_far - gap_near)
    ttc_term = (ttc_far - ttc) / (ttc_far - ttc_near)
    ttc_term = np.where(np.isfinite(ttc_term), ttc_term, 0.0)
    return np.clip(np.maximum(gap_term, ttc_term), 0.0, 1.0)


# -- the world ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class BrakeEvent:
    """One sudden braking of the lead vehicle."""

    onset_s: float
    decel_mps2: float
    duration_s: float
    cruise_speed_mps: float  # the speed it returns to afterwards


@dataclass
class DriverObservation:
    """What the driver (or an agent) perceives at one instant.

    Attributes
    ----------
    time_s : float
        Time (s).
    ego_speed_mps : float
        Own speed (m/s).
    road_speed_mps : float
        Safe speed for the road ahead, slowing for bends (m/s; inf when unlimited).
    lead_present : bool
        Whether there is a lead vehicle.
    lead_speed_mps, gap_m : float
        Its speed (m/s) and the bumper-to-bumper gap (m); nan without a lead.
    lead_brake_lights : bool
        Whether the lead is braking suddenly (the stimulus).
    """

    time_s: float
    ego_speed_mps: float
    road_speed_mps: float
    lead_present: bool
    lead_speed_mps: float
    gap_m: float
    lead_brake_lights: bool


def _ramped_bend(kappa: np.ndarray, start: int, n_ramp: int, n_plateau: int, k: float) -> int:
    """Write a bend (ramp in, plateau, ramp out) of curvature ``k`` (1/m); return its end index."""
    ramp = (np.arange(n_ramp) + 0.5) / n_ramp * k
    profile = np.r_[ramp, np.full(n_plateau, k), ramp[::-1]]
    end = min(start + len(profile), len(kappa))
    kappa[start:end] = profile[: end - start]
    return start + len(profile)


class DrivingWorld:
    """The road, the lead vehicle and oncoming traffic around an ego that the caller drives.

    The ego keeps to the centre of ``ego_lane``; the caller sets its longitudinal acceleration
    with :meth:`step`. The lead's behaviour (``brake_events``) is fixed at construction and
    does not depend on the ego, so a learning agent can take the driver's place.

    Parameters
    ----------
    road : Road
        The road drawn by the renderer.
    ego_lane, oncoming_lane : Lane
        The ego's lane; the lane oncoming vehicles drive (against its ``s``, which runs the
        same way as the ego's), or None.
    params : DriveParams
        Parameters.
    rng : numpy.random.Generator
        Draws the oncoming traffic.
    duration_s : float
        Length of the drive (s): traffic is drawn up to it.
    ego_s0_m, ego_speed0_mps : float
        Ego start along ``ego_lane`` (m) and speed (m/s).
    lead_gap0_m, lead_speed0_mps : float | None
        Initial gap (m) and speed (m/s) of the lead, or None for no lead vehicle.
    brake_events : list of BrakeEvent
        The lead's sudden brakings.
    oncoming_interval_range_s : (float, float)
        Time between oncoming vehicles (s).
    road_speed_mps : numpy.ndarray | None
        Safe speed for the road ahead, one value per metre of ``ego_lane`` (m/s).
    """

    def __init__(
        self,
        road: Road,
        ego_lane: Lane,
        oncoming_lane: Lane | None,
        params: DriveParams,
        rng: np.random.Generator,
        duration_s: float,
        *,
        ego_s0_m: float,
        ego_speed0_mps: float,
        lead_gap0_m: float | None = None,
        lead_speed0_mps: float | None = None,
        brake_events: list[BrakeEvent] | None = None,
        oncoming_interval_range_s: tuple[float, float] = (6.0, 18.0),
        road_speed_mps: np.ndarray | None = None,
    ):
        self.road = road
        self.ego_lane = ego_lane
        self.oncoming_lane = oncoming_lane
        self.params = params
        self.time_s = 0.0
        self.ego_s = float(ego_s0_m)
        self.ego_speed = float(ego_speed0_mps)
        self.lead_present = lead_gap0_m is not None
        # Centre to centre = gap + two half lengths.
        self.lead_s = self.ego_s + (lead_gap0_m or 0.0) + params.vehicle_length_m
        self.lead_speed = float(lead_speed0_mps or 0.0)
        self.brake_events = list(brake_events or [])
        self._cruise_speed = self.lead_speed
        self._event = -1  # index of the latest brake event that has begun
        self.road_speed_mps = road_speed_mps
        # Oncoming traffic: spawn times and speeds drawn now; positions follow the ego.
        lo, hi = oncoming_interval_range_s
        spawn, t = [], float(rng.uniform(0, hi))
        while oncoming_lane is not None and t < duration_s:
            spawn.append((t, float(rng.uniform(*params.oncoming_speed_range_mps))))
            t += float(rng.uniform(lo, hi))
        self._spawns = spawn
        self._next_spawn = 0
        #: Active oncoming vehicles: [vehicle id, s along the oncoming lane (m), speed (m/s)].
        self.oncoming: list[list] = []
        if oncoming_lane is not None:
            # Arc length along the oncoming lane abreast of each metre of the ego lane.
            s_ego = np.arange(0.0, ego_lane.length, 1.0)
            # (the ego lane lies at -offset from the oncoming lane's centreline)
            centre_d = oncoming_lane.local_coordinates(ego_lane.position(s_ego[:50]))[1]
            offset = -float(np.median(centre_d))
            index, s_onc, _ = oncoming_lane.near_coordinates(
                ego_lane.position(s_ego, offset), max_offset_m=0.5
            )
            self._s_map = (s_ego[index], s_onc)

    # observation ------------------------------------------------------------------------------

    @property
    def gap_m(self) -> float:
        """Bumper-to-bumper gap to the lead (m, along the lane), nan without a lead."""
        if not self.lead_present:
            return math.nan
        return self.lead_s - self.ego_s - self.params.vehicle_length_m

    @property
    def lead_brake_lights(self) -> bool:
        """Whether the lead is in a sudden braking (its brake lights are on)."""
        if self._event < 0:
            return False
        ev = self.brake_events[self._event]
        return self.time_s < ev.onset_s + ev.duration_s - _EPS_S

    def road_speed(self, s_m: float) -> float:
        """Safe speed for the road ahead at arc length ``s_m`` (m/s)."""
        if self.road_speed_mps is None:
            return math.inf
        i = min(max(int(s_m), 0), len(self.road_speed_mps) - 1)
        return float(self.road_speed_mps[i])

    def _sync_events(self) -> None:
        """Start the brake events whose onset has come (idempotent)."""
        t = self.time_s
        while (
            self._event + 1 < len(self.brake_events)
            and self.brake_events[self._event + 1].onset_s <= t + _EPS_S
        ):
            self._event += 1
            self._cruise_speed = self.brake_events[self._event].cruise_speed_mps

    def observe(self) -> DriverObservation:
        """What the driver perceives now."""
        self._sync_events()
        return DriverObservation(
            time_s=self.time_s,
            ego_speed_mps=self.ego_speed,
            road_speed_mps=self.road_speed(self.ego_s),
            lead_present=self.lead_present,
            lead_speed_mps=self.lead_speed if self.lead_present else math.nan,
            gap_m=self.gap_m,
            lead_brake_lights=self.lead_brake_lights,
        )

    def _oncoming_s(self, ego_s: float) -> float:
        return float(np.interp(ego_s, *self._s_map))

    def scene(self) -> SceneState:
        """The current scene for the renderer."""
        p = self.params
        ex, ey = self.ego_lane.position(self.ego_s)
        vehicles = []
        size = (p.vehicle_length_m, p.vehicle_width_m, p.vehicle_height_m)
        if self.lead_present:
            lx, ly = self.ego_lane.position(self.lead_s)
            lh = float(self.ego_lane.heading_at(self.lead_s))
            vehicles.append(VehicleState(float(lx), float(ly), lh, self.lead_speed, *size))
        for _, s, v in self.oncoming:
            ox, oy = self.oncoming_lane.position(s)
            oh = float(self.oncoming_lane.heading_at(s)) + math.pi
            vehicles.append(VehicleState(float(ox), float(oy), oh, v, *size, kind="other"))
        return SceneState(
            float(ex), float(ey), float(self.ego_lane.heading_at(self.ego_s)), self.road,
            tuple(vehicles),
        )  # fmt: skip

    # dynamics ---------------------------------------------------------------------------------

    @property
    def oncoming_spawns(self) -> list[tuple[float, float]]:
        """The oncoming traffic drawn up front: ``(spawn time (s), speed (m/s))`` per vehicle."""
        return list(self._spawns)

    def lead_accel_mps2(self) -> float:
        """The lead's acceleration now (m/s^2), given :attr:`time_s` and :attr:`lead_speed`.

        For a caller that moves the lead itself (the RL benchmark's highway-env lead); the
        lead also slows to no less than ``params.lead_min_speed_mps``, which the caller applies.
        """
        return self._lead_accel()

    def _lead_accel(self) -> float:
        p = self.params
        self._sync_events()
        if self.lead_brake_lights:
            return -self.brake_events[self._event].decel_mps2
        # Back to cruising speed: proportional, at most lead_accel_mps2 (time constant 0.5 s).
        return float(np.clip((self._cruise_speed - self.lead_speed) / 0.5,
                             -p.comfort_decel_mps2, p.lead_accel_mps2))  # fmt: skip

    def step(self, ego_accel_mps2: float, dt: float) -> None:
        """Advance the world by ``dt`` seconds with the ego accelerating at ``ego_accel_mps2``.

        Speeds do not go below zero (the ego stops, it does not reverse).
        """
        v0 = self.ego_speed
        v1 = max(0.0, v0 + ego_accel_mps2 * dt)
        self.ego_s += 0.5 * (v0 + v1) * dt
        self.ego_speed = v1
        if self.lead_present:
            a = self._lead_accel()
            w0 = self.lead_speed
            w1 = max(w0 + a * dt, min(w0, self.params.lead_min_speed_mps))
            self.lead_s += 0.5 * (w0 + w1) * dt
            self.lead_speed = w1
        if self.oncoming_lane is not None:
            self._step_oncoming(dt)
        self.time_s += dt

    def _step_oncoming(self, dt: float) -> None:
        p = self.params
        for veh in self.oncoming:
            veh[1] -= veh[2] * dt
        behind = self._oncoming_s(self.ego_s) - 30.0
        self.oncoming = [veh for veh in self.oncoming if veh[1] > behind]
        while self._next_spawn < len(self._spawns) and (
            self._spawns[self._next_spawn][0] <= self.time_s + _EPS_S
        ):
            _, speed = self._spawns[self._next_spawn]
            s_spawn = self._oncoming_s(self.ego_s + p.oncoming_spawn_ahead_m)
            if s_spawn < self.oncoming_lane.length:
                self.oncoming.append([self._next_spawn, s_spawn, speed])
            self._next_spawn += 1


def _road_length(params: DriveParams, duration_s: float, ego_s0: float) -> float:
    travel = duration_s * params.desired_speed_mps * 1.05  # the ego never exceeds its v0
    return ego_s0 + travel + 2 * params.oncoming_spawn_ahead_m + 250.0


def _two_lane_road(centre: PolylineLane, params: DriveParams) -> tuple[Road, PolylineLane]:
    oncoming = centre.offset(params.lane_width_m)
    return Road([centre, oncoming]), oncoming


class EmergencyBrakingWorld(DrivingWorld):
    """Follow a lead vehicle that brakes without warning every 4-7 s, on a gently curving road.

    Parameters
    ----------
    params : DriveParams
        Parameters.
    rng : numpy.random.Generator
        Draws the road, the brake schedule and the traffic.
    duration_s : float
        Length of the drive (s); brake onsets lie in ``[first interval, duration - end_margin_s]``.
    time_gap_s : float
        The follower's initial time gap (s): sets the initial gap at equilibrium.
    """

    def __init__(
        self, params: DriveParams, rng: np.random.Generator, duration_s: float,
        time_gap_s: float = 1.8,
    ):  # fmt: skip
        p = params
        ego_s0 = 30.0
        length = _road_length(p, duration_s, ego_s0)
        n = int(math.ceil(length / p.road_step_m))
        wavelength = rng.uniform(*p.road_curvature_wavelength_range_m)
        phase = rng.uniform(0, 2 * np.pi)
        s = (np.arange(n) + 0.5) * p.road_step_m
        kappa = p.road_curvature_max_per_m * np.sin(2 * np.pi * s / wavelength + phase)
        centre = PolylineLane.from_curvature(kappa, p.road_step_m, width=p.lane_width_m)
        road, oncoming = _two_lane_road(centre, p)
        events, i = [], 0  # onsets on the vehicle-sample grid
        while True:
            i += int(round(rng.uniform(*p.brake_interval_range_s) * VEHICLE_SFREQ))
            if i / VEHICLE_SFREQ > duration_s - p.end_margin_s:
                break
            events.append(
                BrakeEvent(
                    onset_s=i / VEHICLE_SFREQ,
                    decel_mps2=float(rng.uniform(*p.brake_decel_range_mps2)),
                    duration_s=float(rng.uniform(*p.brake_duration_range_s)),
                    cruise_speed_mps=float(rng.uniform(*p.lead_speed_range_mps)),
                )
            )
        v0 = float(rng.uniform(*p.lead_speed_range_mps))
        gap0 = _idm_equilibrium_gap(v0, time_gap_s, p)
        super().__init__(
            road, centre, oncoming, p, rng, duration_s, ego_s0_m=ego_s0, ego_speed0_mps=v0,
            lead_gap0_m=gap0, lead_speed0_mps=v0, brake_events=events,
            oncoming_interval_range_s=p.oncoming_interval_range_s,
        )  # fmt: skip


class LeftTurnWorld(DrivingWorld):
    """A two-lane road of periodic left bends, with oncoming traffic and no lead vehicle.

    Each left bend (``turn_angle_deg`` at ``turn_radius_m``) is followed, after a straight, by a
    gentle right bend that restores the heading. :attr:`turn_starts_m` are the arc lengths where
    the left bends begin (start of the curvature ramp): the ``turn_onset`` events.
    """

    def __init__(self, params: DriveParams, rng: np.random.Generator, duration_s: float):
        p = params
        ego_s0 = 30.0
        step = 2.0  # m; bends of radius 20 m turn 0.1 rad per step
        length = _road_length(p, duration_s, ego_s0)
        n = int(math.ceil(length / step))
        kappa = np.zeros(n)
        n_ramp = max(1, int(round(p.curve_ramp_m / step)))
        angle = np.deg2rad(p.turn_angle_deg)

        def plateau(radius: float) -> int:
            return max(0, int(round((angle * radius - p.curve_ramp_m) / step)))

        starts = []
        i = int(round((ego_s0 + rng.uniform(*p.straight_range_m)) / step))
        while i < n:
            starts.append(i * step)
            i = _ramped_bend(kappa, i, n_ramp, plateau(p.turn_radius_m), 1.0 / p.turn_radius_m)
            i += int(round(rng.uniform(*p.straight_range_m) / step))
            if i >= n:
                break
            i = _ramped_bend(
                kappa, i, n_ramp, plateau(p.recovery_radius_m), -1.0 / p.recovery_radius_m
            )
            i += int(round(rng.uniform(*p.straight_range_m) / step))
        centre = PolylineLane.from_curvature(kappa, step, width=p.lane_width_m)
        road, oncoming = _two_lane_road(centre, p)
        #: Arc lengths (m) along the ego lane where the left bends begin.
        self.turn_starts_m = np.array(starts)
        road_speed = _road_speed_profile(kappa, step, p)
        v0 = float(road_speed[int(ego_s0)])
        super().__init__(
            road, centre, oncoming, p, rng, duration_s, ego_s0_m=ego_s0, ego_speed0_mps=v0,
            oncoming_interval_range_s=p.leftturn_oncoming_interval_range_s,
            road_speed_mps=road_speed,
        )  # fmt: skip


@dataclass(frozen=True)
class IntersectionParams:
    """The unprotected left turn at an intersection (the RL benchmark's ``LeftTurn-v0``).

    The bend itself (radius, angle, curvature ramps), the lane width, the vehicles and the
    pedal model are those of :class:`DriveParams`, shared with the dataset's
    :class:`LeftTurnWorld`; these are the parts an intersection adds.

    Parameters
    ----------
    approach_m : float
        Straight from the ego's start to the start of the bend (m).
    exit_m : float
        Straight after the bend; its end is the exit (success) (m).
    road_length_m : float
        Length of the main and the crossing road either side of the intersection (m).
    ego_speed0_range_mps : (float, float)
        Ego speed at the start (m/s).
    oncoming_speed_range_mps : (float, float)
        Speed of each oncoming vehicle (m/s), never above the one ahead of it; they keep it and
        never yield.
    oncoming_headway_range_s : (float, float)
        Time between oncoming vehicles (s), uniform: the traffic density.
    oncoming_entry_m : float
        Oncoming vehicles enter this far before the conflict point (m); at the start the lane
        is already filled as if the stream had been running.
    timeout_s : float
        The turn fails if the exit is not reached within this time (s).
    """

    approach_m: float = 30.0
    exit_m: float = 15.0
    road_length_m: float = 150.0
    ego_speed0_range_mps: tuple[float, float] = (3.0, 5.0)
    oncoming_speed_range_mps: tuple[float, float] = (3.0, 5.0)
    oncoming_headway_range_s: tuple[float, float] = (3.5, 10.0)
    oncoming_entry_m: float = 90.0
    timeout_s: float = 30.0


class LeftTurnIntersection:
    """An unprotected left turn across one oncoming lane at a four-way intersection.

    The ego drives east on the main road's right lane (the world's ``+x``, starting at the
    origin), turns left through the dataset's bend shape (``turn_radius_m``, ``turn_angle_deg``,
    ramps of ``curve_ramp_m``: :class:`LeftTurnWorld`'s bend) onto the crossing road, and
    succeeds at ``exit_m`` after the bend. The oncoming lane (west-bound, left of the ego's)
    runs straight through the intersection; its vehicles (:attr:`oncoming_initial` at the
    start, then :attr:`oncoming_schedule`) keep their speed (slowing only for the vehicle ahead,
    in the environment) and never yield, so the ego must accept a gap.

    Parameters
    ----------
    params : DriveParams
        The shared specification (bend, lane width, vehicles).
    spec : IntersectionParams
        The intersection's own numbers.
    rng : numpy.random.Generator
        Draws the ego's start speed and the oncoming traffic.
    """

    def __init__(
        self, params: DriveParams, spec: IntersectionParams, rng: np.random.Generator
    ) -> None:
        p, q = params, spec
        self.params, self.spec = p, q
        w = p.lane_width_m
        step = 1.0
        n_ramp = max(1, int(round(p.curve_ramp_m / step)))
        angle = np.deg2rad(p.turn_angle_deg)
        plateau = max(0, int(round((angle * p.turn_radius_m - p.curve_ramp_m) / step)))
        start = int(round(q.approach_m / step))
        n = start + 2 * n_ramp + plateau + int(round((q.exit_m + 40.0) / step))
        kappa = np.zeros(n)
        end = _ramped_bend(kappa, start, n_ramp, plateau, 1.0 / p.turn_radius_m)
        #: The ego's route: approach, bend, exit (a lane without markings of its own).
        self.path = PolylineLane.from_curvature(kappa, step, width=w)
        #: Arc lengths (m) along :attr:`path`: bend start and end, and the exit.
        self.bend_start_s, self.bend_end_s = start * step, end * step
        self.exit_s = self.bend_end_s + q.exit_m
        exit_xy = self.path.position(self.bend_end_s)
        exit_heading = float(self.path.heading_at(self.bend_end_s))
        half = q.road_length_m
        x_far = float(exit_xy[0]) + half
        east = PolylineLane(np.array([[-half, 0.0], [x_far, 0.0]]), width=w)
        #: The oncoming lane: west-bound, through the intersection.
        self.oncoming_lane = PolylineLane(np.array([[x_far, w], [-half, w]]), width=w)
        u = np.array([np.cos(exit_heading), np.sin(exit_heading)])
        left = np.array([-u[1], u[0]])
        cross_in = PolylineLane(np.array([exit_xy - half * u, exit_xy + half * u]), width=w)
        cross_out = PolylineLane(
            np.array([exit_xy + w * left + half * u, exit_xy + w * left - half * u]), width=w
        )
        self.road = Road(
            [east, self.oncoming_lane, cross_in, cross_out, self.path],
            line_types=[
                ("dashed", "solid"), ("none", "solid"), ("dashed", "solid"), ("none", "solid"),
                ("none", "none"),
            ],
        )  # fmt: skip
        # Conflict zone: where the ego's body overlaps the oncoming lane (its half extent
        # across the lane is L/2 |sin h| + W/2 |cos h| at heading h).
        s = np.arange(0.0, self.exit_s, 0.1)
        y = self.path.position(s)[:, 1]
        h = self.path.heading_at(s)
        extent = (
            p.vehicle_length_m * np.abs(np.sin(h)) + p.vehicle_width_m * np.abs(np.cos(h))
        ) / 2
        inside = np.abs(y - w) <= p.vehicle_width_m / 2 + extent  # the oncoming bodies
        #: Arc lengths (m) along :attr:`path` where the ego enters and leaves the conflict zone.
        self.conflict_s = (float(s[inside][0]), float(s[inside][-1]))
        zone_x = self.path.position(s[inside])[:, 0]
        #: x range (m) of the ego's route inside the conflict zone.
        self.conflict_x_range = (float(zone_x.min()), float(zone_x.max()))
        crossing = s[np.argmin(np.abs(y - w))]
        #: x (m) where the ego's route crosses the oncoming lane's centreline.
        self.conflict_x = float(self.path.position(crossing)[0])
        self.ego_s0 = 0.0
        self.ego_speed0 = float(rng.uniform(*q.ego_speed0_range_mps))
        # Oncoming stream: vehicles spaced by headway x speed, from 40 m past the conflict
        # point up to the entry point at the start, then entering there one headway apart.
        #: Where oncoming vehicles enter (x, m) and where they leave the scenario.
        self.oncoming_entry_x = float(min(self.conflict_x + q.oncoming_entry_m, x_far - 1.0))
        self.oncoming_exit_x = self.conflict_x - 40.0
        x = self.oncoming_exit_x + float(rng.uniform(0, 1)) * 10.0
        initial = []
        while True:
            v = float(rng.uniform(*q.oncoming_speed_range_mps))
            spacing = max(float(rng.uniform(*q.oncoming_headway_range_s)) * v,
                          p.vehicle_length_m + p.min_gap_m)  # fmt: skip
            if x > self.oncoming_entry_x:
                break
            initial.append((x, v))
            x += spacing
        #: Oncoming vehicles at the start: ``(x (m), speed (m/s))``, downstream first.
        self.oncoming_initial = initial
        t = (x - self.oncoming_entry_x) / v
        schedule = []
        while t < q.timeout_s + 5.0:
            schedule.append((t, v))
            v = float(rng.uniform(*q.oncoming_speed_range_mps))
            t += float(rng.uniform(*q.oncoming_headway_range_s))
        #: Oncoming vehicles entering later: ``(entry time (s), speed (m/s))``, in order.
        self.oncoming_schedule = schedule


def _road_speed_profile(kappa: np.ndarray, step: float, p: DriveParams) -> np.ndarray:
    """Safe speed per metre of road: bend speed limit, anticipated at comfortable deceleration."""
    with np.errstate(divide="ignore"):
        v_bend = np.sqrt(p.lateral_accel_mps2 / np.abs(kappa))
    v = np.minimum(v_bend, p.cruise_speed_mps)
    b = 0.75 * p.comfort_decel_mps2
    for i in range(len(v) - 2, -1, -1):  # braking distance before each bend
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2 * b * step))
    return np.interp(np.arange(int(len(v) * step)), np.arange(len(v)) * step, v)


# -- the driver --------------------------------------------------------------------------------


def _idm_equilibrium_gap(speed: float, time_gap: float, p: DriveParams) -> float:
    free = 1 - (speed / p.desired_speed_mps) ** 4
    return (p.min_gap_m + speed * time_gap) / math.sqrt(max(free, 1e-3))


def pedals_from_accel(accel_mps2: float, params: DriveParams) -> tuple[float, float]:
    """Throttle and brake (each in [0, 1]) that give ``accel_mps2`` (m/s^2)."""
    p = params
    if accel_mps2 >= -p.coast_decel_mps2:
        throttle = (accel_mps2 + p.coast_decel_mps2) / (p.throttle_accel_mps2 + p.coast_decel_mps2)
        return min(throttle, 1.0), 0.0
    return 0.0, min((-accel_mps2 - p.coast_decel_mps2) / p.brake_decel_full_mps2, 1.0)


def accel_from_pedals(throttle: float, brake: float, params: DriveParams) -> float:
    """Longitudinal acceleration (m/s^2) of the pedal positions."""
    p = params
    return (
        throttle * p.throttle_accel_mps2
        - brake * p.brake_decel_full_mps2
        - (1 - throttle) * p.coast_decel_mps2
    )


class CarFollowingDriver:
    """IDM car follower that reacts to the lead's brake onsets after a delay.

    Parameters
    ----------
    params : DriveParams
        Parameters.
    rng : numpy.random.Generator
        Draws the time gaps and reaction times.
    control : {"active", "passive"}
        ``active``: the simulated participant; the delay is a log-normal reaction time per
        trial and the first brake press after it is the response. ``passive``: the automated
        system; the delay is ``passive_latency_s`` and there is no response.
    rt_mean_s : float
        Mean reaction time of this participant (s), before the night shift.
    lighting : {"day", "night"}
        Night adds ``rt_night_shift_s`` to the mean.

    Notes
    -----
    Between a brake onset and the reaction the pedals stay where they were; at the reaction
    the driver brakes at least ``response_decel_mps2`` for ``response_hold_s``, then follows
    IDM until it no longer asks for the brake, and then draws a new desired time gap.
    """

    def __init__(
        self, params: DriveParams, rng: np.random.Generator, control: str = "active",
        rt_mean_s: float = 0.55, lighting: str = "day",
    ):  # fmt: skip
        if control not in CONTROL_MODES:
            raise ValueError(f"control must be one of {CONTROL_MODES}, got {control!r}")
        self.params = params
        self.rng = rng
        self.control = control
        mean = rt_mean_s + (params.rt_night_shift_s if lighting == "night" else 0.0)
        sigma2 = math.log(1 + (params.rt_trial_sd_s / mean) ** 2)
        self._rt_mu, self._rt_sigma = math.log(mean) - sigma2 / 2, math.sqrt(sigma2)
        self.time_gap_s = float(rng.uniform(*params.time_gap_range_s))
        self._state = "follow"
        self._pending: list[tuple[float, float]] = []  # (onset, reaction due)
        self._held = (0.0, 0.0)
        self._hold_until = -math.inf
        self._lights_before = False
        #: (brake onset, response) times of the participant's reactions (s); empty if passive.
        self.responses: list[tuple[float, float]] = []

    def draw_reaction_time(self) -> float:
        """A reaction time (s) for the next trial."""
        rt = math.exp(self._rt_mu + self._rt_sigma * self.rng.standard_normal())
        return max(rt, self.params.rt_min_s)

    def _idm(self, obs: DriverObservation) -> float:
        p = self.params
        v = obs.ego_speed_mps
        v0 = max(min(p.desired_speed_mps, obs.road_speed_mps), 0.1)
        free = 1 - (v / v0) ** 4
        if not obs.lead_present:
            return p.max_accel_mps2 * free
        dv = v - obs.lead_speed_mps
        braking_term = v * dv / (2 * math.sqrt(p.max_accel_mps2 * p.comfort_decel_mps2))
        s_star = p.min_gap_m + max(0.0, v * self.time_gap_s + braking_term)
        return p.max_accel_mps2 * (free - (s_star / max(obs.gap_m, 0.1)) ** 2)

    def act(self, obs: DriverObservation) -> tuple[float, float]:
        """Pedal positions ``(throttle, brake)`` for this instant."""
        p = self.params
        t = obs.time_s
        if obs.lead_brake_lights and not self._lights_before:
            delay = self.draw_reaction_time() if self.control == "active" else p.passive_latency_s
            self._pending.append((t, t + delay))
            if self._state == "follow":
                self._state = "perceive"
        self._lights_before = obs.lead_brake_lights
        while self._pending and self._pending[0][1] <= t + _EPS_S:
            onset, _ = self._pending.pop(0)
            if self.control == "active":
                self.responses.append((onset, t))
            self._state = "respond"
            self._hold_until = t + p.response_hold_s
        accel = min(max(self._idm(obs), -p.max_decel_mps2), p.max_accel_mps2)
        if self._state == "perceive":
            return self._held
        if self._state == "respond":
            if t < self._hold_until - _EPS_S:
                accel = min(accel, -p.response_decel_mps2)
            elif not obs.lead_brake_lights and accel >= -p.coast_decel_mps2:
                self._state = "follow"
                self.time_gap_s = float(self.rng.uniform(*p.time_gap_range_s))
        self._held = pedals_from_accel(accel, p)
        return self._held


# -- the drive ---------------------------------------------------------------------------------


@dataclass
class Drive:
    """One simulated drive.

    Attributes
    ----------
    task, control, lighting : str
        The session.
    duration_s : float
        Length (s).
    vehicle : pandas.DataFrame
        Controls and vehicle state at ``VEHICLE_SFREQ`` (columns :data:`VEHICLE_COLUMNS`):
        ``time_s`` (s from the first EEG sample), ``steering`` ([-1, 1], left positive),
        ``throttle`` and ``brake`` ([0, 1]), speeds (m/s), ``gap_m`` (bumper to bumper, m),
        ``ttc_s`` (gap / closing speed while closing faster than 1 mm/s, else nan), world poses
        (m, rad). Lead columns are nan when there is no lead (left turn).
    trials : pandas.DataFrame
        One row per event (columns :data:`TRIAL_COLUMNS`); nan where meaningless (no response
        when passive; no lead in left turns).
    event_type : str
        ``"brake_onset"`` or ``"turn_onset"``: what ``trials.onset_s`` marks.
    road : Road
        The road.
    other_vehicles : pandas.DataFrame
        Oncoming traffic, one row per vehicle and vehicle sample (:data:`OTHER_VEHICLE_COLUMNS`).
    params : DriveParams
        Parameters of the drive.
    rt_mean_s : float
        The participant's mean reaction time (s, day).
    """

    task: str
    control: str
    lighting: str
    duration_s: float
    vehicle: pd.DataFrame
    trials: pd.DataFrame
    event_type: str
    road: Road
    other_vehicles: pd.DataFrame
    params: DriveParams = field(default_factory=DriveParams)
    rt_mean_s: float = 0.55

    def __post_init__(self) -> None:
        v = self.vehicle
        self._ego = v[["ego_x_m", "ego_y_m", "ego_heading_rad"]].to_numpy(dtype=float)
        self._lead = v[["lead_x_m", "lead_y_m", "lead_heading_rad", "lead_speed_mps"]].to_numpy(
            dtype=float
        )
        o = self.other_vehicles
        self._other_sample = o["sample"].to_numpy(dtype=np.int64)
        self._other = o[["x_m", "y_m", "heading_rad", "speed_mps"]].to_numpy(dtype=float)

    @property
    def n_samples(self) -> int:
        """Number of vehicle samples."""
        return len(self.vehicle)

    def sample_at(self, time_s: float) -> int:
        """Index of the vehicle sample nearest ``time_s`` (s), clipped to the recording."""
        i = int(round(float(time_s) * VEHICLE_SFREQ))
        return min(max(i, 0), self.n_samples - 1)

    def scene_at(self, time_s: float) -> SceneState:
        """The scene at ``time_s`` (s): the nearest vehicle sample (10 ms resolution)."""
        i = self.sample_at(time_s)
        p = self.params
        size = (p.vehicle_length_m, p.vehicle_width_m, p.vehicle_height_m)
        vehicles = []
        lx, ly, lh, lv = self._lead[i]
        if np.isfinite(lx):
            vehicles.append(VehicleState(float(lx), float(ly), float(lh), float(lv), *size))
        a, b = np.searchsorted(self._other_sample, [i, i + 1])
        for ox, oy, oh, ov in self._other[a:b]:
            vehicles.append(
                VehicleState(float(ox), float(oy), float(oh), float(ov), *size, kind="other")
            )
        ex, ey, eh = self._ego[i]
        return SceneState(float(ex), float(ey), float(eh), self.road, tuple(vehicles))


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def simulate_drive(
    task: str,
    control: str,
    lighting: str,
    duration_s: float,
    rng: np.random.Generator,
    params: DriveParams = DriveParams(),
    rt_mean_s: float = 0.55,
) -> Drive:
    """Simulate one drive of the study.

    Parameters
    ----------
    task : {"emergencybraking", "leftturn"}
        ``emergencybraking``: follow a lead vehicle that brakes suddenly every 4-7 s on a gently
        curving two-lane road with oncoming traffic; trials are the brake onsets.
        ``leftturn``: a two-lane road of periodic left bends with oncoming traffic and no lead
        vehicle; trials are the starts of the left bends.
    control : {"active", "passive"}
        Who drives the pedals: the participant, or an automated system (no responses).
    lighting : {"day", "night"}
        Night lengthens the reaction times by ``params.rt_night_shift_s`` on average.
    duration_s : float
        Length (s); at least 10 s.
    rng : numpy.random.Generator
        Source of all randomness: the same generator state gives the same drive.
    params : DriveParams
        Parameters.
    rt_mean_s : float
        The participant's mean reaction time (s, day).

    Returns
    -------
    Drive
    """
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    if control not in CONTROL_MODES:
        raise ValueError(f"control must be one of {CONTROL_MODES}, got {control!r}")
    if lighting not in LIGHTING:
        raise ValueError(f"lighting must be one of {LIGHTING}, got {lighting!r}")
    if not duration_s >= 10:
        raise ValueError(f"duration_s must be >= 10 s, got {duration_s}")
    if not rt_mean_s > 0:
        raise ValueError(f"rt_mean_s must be > 0 s, got {rt_mean_s}")
    p = params
    if task == "emergencybraking":
        time_gap = float(rng.uniform(*p.time_gap_range_s))
        world: DrivingWorld = EmergencyBrakingWorld(p, rng, duration_s, time_gap_s=time_gap)
    else:
        world = LeftTurnWorld(p, rng, duration_s)
    driver = CarFollowingDriver(p, rng, control, rt_mean_s, lighting)
    if task == "emergencybraking":
        driver.time_gap_s = time_gap

    n = int(math.floor(duration_s * VEHICLE_SFREQ + 1e-6))
    dt = 1.0 / VEHICLE_SFREQ
    rec = {k: np.empty(n) for k in ("throttle", "brake", "ego_s", "ego_v", "lead_s", "lead_v")}
    others: list[tuple[int, int, float, float]] = []
    for i in range(n):
        world.time_s = i / VEHICLE_SFREQ  # no drift of the clock
        obs = world.observe()
        throttle, brake = driver.act(obs)
        rec["throttle"][i], rec["brake"][i] = throttle, brake
        rec["ego_s"][i], rec["ego_v"][i] = world.ego_s, world.ego_speed
        rec["lead_s"][i], rec["lead_v"][i] = world.lead_s, world.lead_speed
        others.extend((i, vid, s, v) for vid, s, v in world.oncoming)
        world.step(accel_from_pedals(throttle, brake, p), dt)

    time_s = np.arange(n) / VEHICLE_SFREQ
    lane = world.ego_lane
    ego_xy = lane.position(rec["ego_s"])
    kappa = lane.curvature_at(rec["ego_s"])
    steering = np.clip(np.arctan(p.wheelbase_m * kappa) / p.max_wheel_angle_rad, -1, 1)
    ego_v = rec["ego_v"]
    if world.lead_present:
        lead_xy = lane.position(rec["lead_s"])
        lead_heading = _wrap(lane.heading_at(rec["lead_s"]))
        lead_v = rec["lead_v"]
        gap = rec["lead_s"] - rec["ego_s"] - p.vehicle_length_m
        closing = ego_v - lead_v
        with np.errstate(divide="ignore", invalid="ignore"):
            ttc = np.where(closing > 1e-3, gap / closing, np.nan)
    else:
        lead_xy = np.full((n, 2), np.nan)
        lead_heading = lead_v = gap = ttc = np.full(n, np.nan)
    vehicle = pd.DataFrame(
        {
            "time_s": time_s,
            "steering": steering,
            "throttle": rec["throttle"],
            "brake": rec["brake"],
            "ego_speed_mps": ego_v,
            "lead_speed_mps": lead_v,
            "gap_m": gap,
            "ttc_s": ttc,
            "ego_x_m": ego_xy[:, 0],
            "ego_y_m": ego_xy[:, 1],
            "ego_heading_rad": _wrap(lane.heading_at(rec["ego_s"])),
            "lead_x_m": lead_xy[:, 0],
            "lead_y_m": lead_xy[:, 1],
            "lead_heading_rad": lead_heading,
        }
    )
    if world.lead_present and np.nanmin(gap) <= 0:
        logger.warning("collision with the lead vehicle at %.2f s", time_s[np.argmin(gap)])

    other_vehicles = _other_vehicle_table(others, world)
    if task == "emergencybraking":
        trials = _brake_trials(world, driver, vehicle, p)
        event_type = EVENT_BRAKE_ONSET
    else:
        trials = _turn_trials(world, rec["ego_s"], vehicle, p, duration_s)
        event_type = EVENT_TURN_ONSET
    return Drive(
        task=task, control=control, lighting=lighting, duration_s=float(duration_s),
        vehicle=vehicle, trials=trials, event_type=event_type, road=world.road,
        other_vehicles=other_vehicles, params=p, rt_mean_s=float(rt_mean_s),
    )  # fmt: skip


def _other_vehicle_table(others: list, world: DrivingWorld) -> pd.DataFrame:
    arr = np.array(others, dtype=float).reshape(-1, 4)
    lane = world.oncoming_lane
    if len(arr):
        xy = lane.position(arr[:, 2])
        heading = _wrap(lane.heading_at(arr[:, 2]) + np.pi)
    else:
        xy, heading = np.empty((0, 2)), np.empty(0)
    return pd.DataFrame(
        {
            "sample": arr[:, 0].astype(np.int64),
            "time_s": arr[:, 0] / VEHICLE_SFREQ,
            "vehicle_id": arr[:, 1].astype(np.int64),
            "x_m": xy[:, 0],
            "y_m": xy[:, 1],
            "heading_rad": heading,
            "speed_mps": arr[:, 3],
        }
    )


def _brake_trials(
    world: DrivingWorld, driver: CarFollowingDriver, vehicle: pd.DataFrame, p: DriveParams
) -> pd.DataFrame:
    onsets = np.array([ev.onset_s for ev in world.brake_events])
    idx = np.round(onsets * VEHICLE_SFREQ).astype(int)
    response = dict(driver.responses)
    resp = np.array([response.get(t, np.nan) for t in onsets])
    at = vehicle.iloc[idx]
    gap = at["gap_m"].to_numpy()
    ttc = at["ttc_s"].to_numpy()
    return pd.DataFrame(
        {
            "trial": np.arange(1, len(onsets) + 1),
            "onset_s": onsets,
            "response_s": resp,
            "reaction_time_s": resp - onsets,
            "lead_speed_mps": at["lead_speed_mps"].to_numpy(),
            "ego_speed_mps": at["ego_speed_mps"].to_numpy(),
            "gap_m": gap,
            "ttc_s": ttc,
            "criticality": criticality(gap, ttc, p),
        }
    )


def _turn_trials(
    world: LeftTurnWorld, ego_s: np.ndarray, vehicle: pd.DataFrame, p: DriveParams,
    duration_s: float,
) -> pd.DataFrame:  # fmt: skip
    idx = np.searchsorted(ego_s, world.turn_starts_m)
    ok = idx < len(ego_s)
    onsets = idx[ok] / VEHICLE_SFREQ
    keep = (onsets >= 1.0) & (onsets <= duration_s - p.end_margin_s)
    idx = idx[ok][keep]
    n = len(idx)
    nan = np.full(n, np.nan)
    return pd.DataFrame(
        {
            "trial": np.arange(1, n + 1),
            "onset_s": idx / VEHICLE_SFREQ,
            "response_s": nan,
            "reaction_time_s": nan,
            "lead_speed_mps": nan,
            "ego_speed_mps": vehicle["ego_speed_mps"].to_numpy()[idx],
            "gap_m": nan,
            "ttc_s": nan,
            "criticality": nan,
        }
    )


def render_frames(
    drive: Drive, renderer: SemanticRenderer | None = None, frame_rate: float = FRAME_RATE
) -> tuple[np.ndarray, np.ndarray]:
    """Render the driver's view of a drive.

    Frame ``k`` shows the scene at ``k / frame_rate`` seconds and stays on the display until
    the next one.

    Parameters
    ----------
    drive : Drive
        The drive.
    renderer : SemanticRenderer | None
        The renderer (default: :class:`SemanticRenderer` with the default camera).
    frame_rate : float
        Frames per second (Hz).

    Returns
    -------
    frames : numpy.ndarray of uint8, shape (N, H, W)
        Semantic frames.
    frame_times_s : numpy.ndarray, shape (N,)
        Onset of each frame (s from the first EEG sample).
    """
    renderer = renderer or SemanticRenderer()
    n = int(math.floor(drive.duration_s * frame_rate + 1e-6))
    times = np.arange(n) / frame_rate
    frames = np.empty((n, *renderer.camera.frame_shape), dtype=np.uint8)
    for k, t in enumerate(times):
        frames[k] = renderer.render(drive.scene_at(t))
    return frames, times
