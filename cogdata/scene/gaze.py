"""Eye tracking of a drive: gaze on the display, pupil size, blinks and saccades.

The driver mostly fixates the lead vehicle (its display bounding box is the renderer's frame
bounding box scaled by 24, :func:`~cogdata.scene.render.frame_to_display`), with fixational
drift, small refixation saccades within the vehicle, and now and then a glance at a mirror or
the speedometer and back. Without a lead vehicle (left turns) the driver fixates the road's far
point, ``preview_time_s`` ahead on the ego lane. Blinks come at ~17/min and last 100-300 ms.

Ground truth by construction, per brake trial and window ``[onset - 0.2, onset + 0.5]`` s:

* a fraction ``look_away_fraction`` of the trials is *looked away*: the driver is glancing
  elsewhere throughout the window, at least ``away_distance_px`` (150) display pixels outside
  the lead's bounding box;
* in every other trial the gaze lies inside the lead's bounding box grown by
  ``on_lead_margin_px`` (60) throughout the window;
* no blink, and in looked-away trials no saccade, overlaps the window.

Two parameters, both 0 by default (the ``easy`` realism level), relax this for study-like data
(the ``study`` level, :mod:`cogdata.simulate.realism`): ``partial_away_fraction`` of the trials
get a glance away that begins or ends inside the window (the gaze is on the lead for part of
it: ``gaze_on_lead`` is then True where at least half of the window's valid samples lie inside
the lead box grown by ``on_lead_margin_px``), and with probability ``trial_blink_probability`` a
blink is placed inside a trial's window (uniformly, clear of saccades).

"The lead's bounding box" at a gaze sample is that of the frame on display: frame
``floor(t * frame_rate)``. The construction leaves enough room that the guarantees also hold
against the box of the nearest vehicle sample. They are checked before returning.

The blinks and saccades returned are exactly those in the samples: gaze and pupil are nan at
the samples of each blink (``onset_s <= t < onset_s + duration_s``) and nowhere else, and each
saccade moves the gaze from its sample at ``onset_s`` to its sample at
``onset_s + duration_s``, by ``dx_deg, dy_deg``. Onsets and durations are on the 120 Hz grid.

Degrees of visual angle: the display shows the camera's field of view, seen from its centre of
projection, so one degree near the centre is ``focal_px * 24 * tan(1 deg)`` = 23.9 display
pixels with the default camera (``GazeParams.px_per_deg`` overrides it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..layout import DISPLAY_SIZE, EVENT_BRAKE_ONSET, FRAME_RATE, GAZE_SFREQ
from .drive import Drive
from .gaze_windows import (
    distance_outside_box,
    partial_glances,
    partial_on_lead,
    window_blinks,
)
from .render import SemanticRenderer

#: Columns of :attr:`GazeResult.samples`.
GAZE_COLUMNS = ("timestamp", "x_coordinate", "y_coordinate", "pupil_size")


@dataclass(frozen=True)
class GazeParams:
    """Parameters of the simulated eye tracking.

    Parameters
    ----------
    px_per_deg : float | None
        Display pixels per degree of visual angle; None derives it from the renderer's camera
        (23.9 px/deg by default).
    look_away_fraction : float
        Fraction of brake trials that are looked away (rounded to a whole number of trials).
    trial_window_s : (float, float)
        The window around each brake onset the guarantees cover (s).
    window_guard_s : float
        Extra time either side of the window kept free of blinks and glances (s).
    on_lead_margin_px, away_distance_px : float
        The guarantees: inside the lead box grown by the margin; at least this far outside it.
    away_clearance_px : float
        A looked-away glance target is at least this far from the lead box (display pixels);
        the rest of ``away_clearance_px - away_distance_px`` absorbs drift and noise.
    blink_rate_per_min : float
        Mean rate of candidate blinks (1/min); candidates that would overlap a trial window are
        dropped (not postponed, which would lock them to the trials), so the rate kept is
        about 10-15 % lower in braking drives.
    blink_duration_range_s : (float, float)
        Blink duration, uniform (s).
    blink_min_interval_s : float
        Shortest time between blink onsets (s).
    glance_interval_s : float
        Mean time between spontaneous glances away (s, exponential).
    glance_dwell_range_s : (float, float)
        How long a glance rests on its target, uniform (s).
    glance_targets : tuple of (str, float, float)
        Named glance targets and their display position (pixels): rear-view mirror, side
        mirrors, speedometer.
    glance_offset_px : float
        Fixations on a glance target scatter uniformly by up to this much per axis (pixels).
    refixation_interval_range_s : (float, float)
        Time between small refixation saccades on the lead / road, uniform (s).
    fixation_offset_frac : float
        Fixation points on the lead lie within this fraction of its half-size of its centre.
    target_half_size_px : (float, float)
        Half-size (pixels) of the region fixated when the target is the road's far point.
    drift_sd_px, drift_tau_s, drift_max_px : float
        Fixational drift: Ornstein-Uhlenbeck per axis (pixels, s), clipped to the maximum.
    noise_sd_px, noise_max_px : float
        Tracker noise per axis (pixels), Gaussian clipped to the maximum.
    saccade_intercept_ms, saccade_slope_ms_per_deg : float
        Main sequence: duration = intercept + slope * amplitude.
    preview_time_s : float
        The road's far point lies this far ahead (s at the ego's speed; at least 10 m).
    pupil_day_mm, pupil_night_mm : float
        Baseline pupil diameter (mm).
    pupil_sd_mm, pupil_tau_s : float
        Slow pupil fluctuation (Ornstein-Uhlenbeck, mm and s).
    pupil_response_mm, pupil_response_peak_s : float
        Dilation after a brake onset at criticality 0.5 (mm), scaled by ``0.5 + criticality``,
        and its time to peak (s).
    partial_away_fraction : float
        Fraction of the brake trials (of those not looked away, rounded) during whose window a
        glance away begins (the gaze leaves the lead partway) or ends (it returns partway),
        each with probability 1/2; the glance's edge falls uniformly in the window. 0 (default)
        for none.
    trial_blink_probability : float
        Probability that a blink is placed inside each brake trial's window (onset uniform, the
        whole blink in the window and clear of saccades); 0 (default) keeps every blink out of
        the windows.
    """

    px_per_deg: float | None = None
    look_away_fraction: float = 0.10
    trial_window_s: tuple[float, float] = (-0.2, 0.5)
    window_guard_s: float = 0.05
    on_lead_margin_px: float = 60.0
    away_distance_px: float = 150.0
    away_clearance_px: float = 260.0
    blink_rate_per_min: float = 17.0
    blink_duration_range_s: tuple[float, float] = (0.10, 0.30)
    blink_min_interval_s: float = 0.8
    glance_interval_s: float = 7.0
    glance_dwell_range_s: tuple[float, float] = (0.3, 0.9)
    glance_targets: tuple[tuple[str, float, float], ...] = (
        ("rear_mirror", 960.0, 90.0),
        ("left_mirror", 110.0, 620.0),
        ("right_mirror", 1810.0, 620.0),
        ("speedometer", 960.0, 1020.0),
    )
    glance_offset_px: float = 20.0
    refixation_interval_range_s: tuple[float, float] = (0.4, 1.2)
    fixation_offset_frac: float = 0.4
    target_half_size_px: tuple[float, float] = (40.0, 30.0)
    drift_sd_px: float = 5.0
    drift_tau_s: float = 0.4
    drift_max_px: float = 12.0
    noise_sd_px: float = 2.0
    noise_max_px: float = 6.0
    saccade_intercept_ms: float = 21.0
    saccade_slope_ms_per_deg: float = 2.2
    preview_time_s: float = 1.5
    pupil_day_mm: float = 3.5
    pupil_night_mm: float = 5.0
    pupil_sd_mm: float = 0.15
    pupil_tau_s: float = 3.0
    pupil_response_mm: float = 0.3
    pupil_response_peak_s: float = 1.0
    partial_away_fraction: float = 0.0
    trial_blink_probability: float = 0.0

    def __post_init__(self) -> None:
        jitter = self.drift_max_px + self.noise_max_px
        if jitter + 20 > self.on_lead_margin_px:
            raise ValueError(
                f"drift_max_px + noise_max_px ({jitter:g}) must stay 20 px below "
                f"on_lead_margin_px ({self.on_lead_margin_px:g}) for the on-lead guarantee"
            )
        if (
            self.away_clearance_px - math.sqrt(2) * (jitter + self.glance_offset_px)
            < self.away_distance_px
        ):
            raise ValueError(
                "away_clearance_px must exceed away_distance_px by sqrt(2) * (drift_max_px + "
                "noise_max_px + glance_offset_px) for the looked-away guarantee"
            )
        for name in ("look_away_fraction", "partial_away_fraction", "trial_blink_probability"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")


@dataclass
class GazeResult:
    """Simulated eye tracking of one drive.

    Attributes
    ----------
    samples : pandas.DataFrame
        At ``GAZE_SFREQ``: ``timestamp`` (s, EEG clock), ``x_coordinate``, ``y_coordinate``
        (display pixels, origin top-left), ``pupil_size`` (mm); nan during blinks.
    blinks : pandas.DataFrame
        ``onset_s``, ``duration_s`` (s).
    saccades : pandas.DataFrame
        ``onset_s``, ``duration_s`` (s), ``dx_deg``, ``dy_deg`` (deg of visual angle; x to the
        right, y downwards, as on the display).
    fixations : pandas.DataFrame
        ``onset_s``, ``duration_s`` (s), ``x_mean_px``, ``y_mean_px``, ``target`` ("lead",
        "road" or a glance target's name).
    gaze_on_lead : numpy.ndarray of bool
        One per drive trial: True where the gaze is on the lead throughout the trial window.
        False for the looked-away trials, for every trial of a drive without a lead (left
        turns), and for a brake trial whose lead is out of view somewhere in its window (which
        the default drives never produce; such a trial carries neither guarantee).
    px_per_deg : float
        Display pixels per degree of visual angle used for the saccade amplitudes.
    """

    samples: pd.DataFrame
    blinks: pd.DataFrame
    saccades: pd.DataFrame
    fixations: pd.DataFrame
    gaze_on_lead: np.ndarray
    px_per_deg: float


def display_px_per_deg(renderer: SemanticRenderer) -> float:
    """Display pixels per degree of visual angle at the centre, from the renderer's camera."""
    cam = renderer.camera
    scale = DISPLAY_SIZE[0] / cam.frame_shape[1]
    return float(cam.focal_px * scale * math.tan(math.radians(1.0)))


def lead_display_bboxes(
    drive: Drive, renderer: SemanticRenderer, times_s: np.ndarray
) -> np.ndarray:
    """The lead vehicle's display bounding box at each time (nearest vehicle sample).

    Returns
    -------
    numpy.ndarray, shape (N, 4)
        ``(x0, y0, x1, y1)`` display pixels; nan rows where the lead is not in view.
    """
    idx = np.clip(np.round(np.asarray(times_s) * _vehicle_sfreq(drive)).astype(int),
                  0, drive.n_samples - 1)  # fmt: skip
    v = drive.vehicle
    p = drive.params
    box = renderer.box_bboxes(
        v["ego_x_m"].to_numpy()[idx], v["ego_y_m"].to_numpy()[idx],
        v["ego_heading_rad"].to_numpy()[idx], v["lead_x_m"].to_numpy()[idx],
        v["lead_y_m"].to_numpy()[idx], v["lead_heading_rad"].to_numpy()[idx],
        p.vehicle_length_m, p.vehicle_width_m, p.vehicle_height_m,
    )  # fmt: skip
    h, w = renderer.camera.frame_shape
    scale = np.array([DISPLAY_SIZE[0] / w, DISPLAY_SIZE[1] / h] * 2)
    return box * scale


def _vehicle_sfreq(drive: Drive) -> float:
    t = drive.vehicle["time_s"].to_numpy()
    return 1.0 / float(t[1] - t[0])


def _far_point_display(drive: Drive, renderer: SemanticRenderer, times_s: np.ndarray,
                       preview_time_s: float) -> np.ndarray:  # fmt: skip
    """Display position of the ego lane's centre ``preview_time_s`` ahead (clipped to it)."""
    lane = drive.ego_lane if drive.ego_lane is not None else drive.road.lanes[0]
    idx = np.clip(np.round(times_s * _vehicle_sfreq(drive)).astype(int), 0, drive.n_samples - 1)
    v = drive.vehicle
    ego = v[["ego_x_m", "ego_y_m"]].to_numpy()[idx]
    heading = v["ego_heading_rad"].to_numpy()[idx]
    index, s_ego, _ = lane.near_coordinates(ego, max_offset_m=2.0)
    s = np.zeros(len(idx))
    s[index] = s_ego
    ahead = np.maximum(10.0, v["ego_speed_mps"].to_numpy()[idx] * preview_time_s)
    far = lane.position(s + ahead)
    x_c, y_c, z_c = renderer._camera_from_world(
        far[:, 0], far[:, 1], np.zeros(len(idx)), ego[:, 0], ego[:, 1], heading
    )
    u, vv = renderer._to_pixels(x_c, y_c, np.maximum(z_c, renderer.camera.near_m))
    h, w = renderer.camera.frame_shape
    u = np.clip(np.nan_to_num(u, nan=w / 2), 1, w - 1)
    vv = np.clip(np.nan_to_num(vv, nan=h / 2), 1, h - 1)
    return np.column_stack([u * DISPLAY_SIZE[0] / w, vv * DISPLAY_SIZE[1] / h])


class _Timeline:
    """Sample-level bookkeeping of what the eyes do (indices on the gaze clock)."""

    def __init__(self, n: int):
        self.n = n
        self.protected = np.zeros(n, dtype=bool)  # trial windows (+ guard)
        self.glancing = np.zeros(n, dtype=bool)  # glance spans, saccades included (+ separation)
        self.glances: list[tuple[int, int, int, int, str, np.ndarray]] = []  # j0, ja, jb, j1
        self.saccades: list[tuple[int, int]] = []  # (start, landing) sample indices

    def free(self, a: int, b: int, *masks: np.ndarray) -> bool:
        """Whether samples a..b (inclusive) lie inside the recording and in none of masks."""
        if a < 1 or b > self.n - 2:
            return False
        return not any(m[a : b + 1].any() for m in masks)


def simulate_gaze(
    drive: Drive,
    renderer: SemanticRenderer | None,
    rng: np.random.Generator,
    params: GazeParams = GazeParams(),
) -> GazeResult:
    """Simulate the eye tracker's recording during a drive.

    Parameters
    ----------
    drive : Drive
        The drive (its trials decide the guaranteed windows).
    renderer : SemanticRenderer | None
        The renderer that made the frames (its camera gives the lead's screen position and
        the pixels per degree); None for the default.
    rng : numpy.random.Generator
        Source of randomness.
    params : GazeParams
        Parameters.

    Returns
    -------
    GazeResult
    """
    p = params
    renderer = renderer or SemanticRenderer()
    fs = GAZE_SFREQ
    ppd = p.px_per_deg or display_px_per_deg(renderer)
    n = int(math.floor(drive.duration_s * fs + 1e-6))
    t = np.arange(n) / fs
    n_frames = int(math.floor(drive.duration_s * FRAME_RATE + 1e-6))
    frame_times = np.arange(n_frames) / FRAME_RATE
    frame = np.minimum(np.floor(t * FRAME_RATE + 1e-9).astype(int), n_frames - 1)

    # What the eyes aim at, per frame: the lead's box, or the road's far point.
    lead_box = lead_display_bboxes(drive, renderer, frame_times)
    lead_seen = np.isfinite(lead_box[:, 0])
    far = _far_point_display(drive, renderer, frame_times, p.preview_time_s)
    centre = np.where(lead_seen[:, None], (lead_box[:, :2] + lead_box[:, 2:]) / 2, far)
    half = np.where(
        lead_seen[:, None], (lead_box[:, 2:] - lead_box[:, :2]) / 2, p.target_half_size_px
    )
    target_name = np.where(lead_seen, "lead", "road")

    def primary(j: np.ndarray | int, offset: np.ndarray) -> np.ndarray:
        f = frame[j]
        return centre[f] + offset * half[f]

    def saccade_samples(a: np.ndarray, b: np.ndarray) -> int:
        amp = float(np.hypot(*(np.asarray(b) - np.asarray(a)))) / ppd
        dur_s = (p.saccade_intercept_ms + p.saccade_slope_ms_per_deg * amp) / 1000
        return max(2, int(math.ceil(dur_s * fs - 1e-9)))

    tl = _Timeline(n)
    trials = drive.trials
    braking = drive.event_type == EVENT_BRAKE_ONSET and bool(lead_seen.any())
    n_trials = len(trials)
    guard = int(round(p.window_guard_s * fs))
    windows = []
    if braking:
        for onset in trials["onset_s"].to_numpy(dtype=float):
            lo = int(math.ceil((onset + p.trial_window_s[0]) * fs - 1e-9))
            hi = int(math.floor((onset + p.trial_window_s[1]) * fs + 1e-9))
            windows.append((lo, hi))
            tl.protected[max(lo - guard, 0) : hi + guard + 1] = True
    # A trial counts only where the lead is in view on every frame of its (guarded) window.
    visible = np.array(
        [bool(lead_seen[frame[max(lo - guard, 0) : min(hi + guard, n - 1) + 1]].all())
         for lo, hi in windows], dtype=bool,
    )  # fmt: skip
    on_lead = visible.copy()

    # 1. Looked-away trials: a glance elsewhere that covers the whole window.
    sep = int(round(0.15 * fs))
    eligible = np.flatnonzero(visible)
    n_away = min(int(round(p.look_away_fraction * len(windows))), len(eligible))
    away = np.sort(rng.choice(eligible, size=n_away, replace=False)) if n_away else []
    zero = np.zeros(2)
    for k in away:
        lo, hi = windows[k]
        ja = lo - guard - int(rng.integers(0, int(0.3 * fs)))
        jb = hi + guard + int(rng.integers(0, int(0.5 * fs)))
        span_frames = frame[max(ja - 12, 0) : min(jb + 12, n - 1) + 1]
        boxes = lead_box[span_frames]
        names = [g[0] for g in p.glance_targets]
        xy = np.array([g[1:] for g in p.glance_targets])
        clearance = np.array([distance_outside_box(x, y, boxes).min() for x, y in xy])
        far_enough = np.flatnonzero(clearance >= p.away_clearance_px)
        if len(far_enough) == 0:
            continue  # no target far enough: the trial stays on the lead
        best = int(rng.choice(far_enough))
        jitter = rng.uniform(-p.glance_offset_px, p.glance_offset_px, 2)
        target = xy[best] + jitter
        n_out = saccade_samples(primary(ja, zero), target)
        n_back = saccade_samples(target, primary(jb, zero))
        j0, j1 = ja - n_out, jb + n_back
        own = np.zeros(n, dtype=bool)
        own[max(lo - guard, 0) : hi + guard + 1] = True
        others = tl.protected & ~own
        if not tl.free(j0 - sep, j1 + sep, others, tl.glancing):
            continue
        tl.glances.append((j0, ja, jb, j1, names[best], target))
        tl.glancing[j0 - sep : j1 + sep + 1] = True
        on_lead[k] = False

    # 1b. Partly-away trials: a glance that begins or ends inside the window (study-like).
    partial = partial_glances(rng, p, tl, windows, visible & on_lead, guard, sep, primary,
                              saccade_samples, fs)  # fmt: skip

    # 2. Spontaneous glances, kept out of every trial window.
    j = int(rng.exponential(p.glance_interval_s) * fs)
    while j < n:
        g = int(rng.integers(len(p.glance_targets)))
        name, gx, gy = p.glance_targets[g]
        target = np.array([gx, gy]) + rng.uniform(-p.glance_offset_px, p.glance_offset_px, 2)
        dwell = int(round(rng.uniform(*p.glance_dwell_range_s) * fs))
        n_out = saccade_samples(primary(min(j, n - 1), zero), target)
        ja = j + n_out
        jb = ja + dwell
        n_back = saccade_samples(target, primary(min(jb, n - 1), zero)) if jb < n else 2
        j1 = jb + n_back
        if tl.free(j - sep, j1 + sep, tl.protected, tl.glancing):
            tl.glances.append((j, ja, jb, j1, name, target))
            tl.glancing[j - sep : j1 + sep + 1] = True
        j += max(int(rng.exponential(p.glance_interval_s) * fs), 1)
    tl.glances.sort(key=lambda g: g[0])

    # 3. Fixation offsets on the primary target, changed by small refixation saccades.
    in_glance = np.zeros(n, dtype=bool)
    for j0, _, _, j1, _, _ in tl.glances:
        in_glance[j0 : j1 + 1] = True
    frac = p.fixation_offset_frac
    offset = np.empty((n, 2))
    current = rng.uniform(-frac, frac, 2)
    refix: list[tuple[int, int]] = []
    j_prev = 0
    j = int(rng.uniform(*p.refixation_interval_range_s) * fs)
    while j < n:
        new = rng.uniform(-frac, frac, 2)
        n_r = saccade_samples(primary(j, current), primary(j, new))
        if tl.free(j - 1, j + n_r + 1, in_glance):
            offset[j_prev : j + n_r] = current
            refix.append((j, j + n_r))
            current, j_prev = new, j + n_r
        j += max(int(rng.uniform(*p.refixation_interval_range_s) * fs), n_r + 2)
    offset[j_prev:] = current

    # 4. Intended positions, then the saccade trajectories between them.
    samples = np.arange(n)
    xy = primary(samples, offset)
    fix_target = target_name[frame].astype(object)
    for _, ja, jb, _, name, target in tl.glances:
        xy[ja : jb + 1] = target
        fix_target[ja : jb + 1] = name
    sacc = sorted([(j0, ja) for j0, ja, _, _, _, _ in tl.glances]
                  + [(jb, j1) for _, _, jb, j1, _, _ in tl.glances if j1 < n] + refix)  # fmt: skip
    sacc = [(a, b) for a, b in sacc if b < n]
    moving = np.zeros(n, dtype=bool)
    for a, b in sacc:
        tau = (np.arange(a, b + 1) - a) / (b - a)
        prof = tau**3 * (10 - 15 * tau + 6 * tau**2)  # minimum-jerk profile
        xy[a : b + 1] = xy[a] + (xy[b] - xy[a]) * prof[:, None]
        moving[a + 1 : b] = True
    drift = _bounded_ou(rng, n, 2, p.drift_sd_px, p.drift_tau_s, fs, p.drift_max_px)
    noise = np.clip(rng.normal(0, p.noise_sd_px, (n, 2)), -p.noise_max_px, p.noise_max_px)
    xy = xy + drift + noise
    xy[:, 0] = np.clip(xy[:, 0], 0, DISPLAY_SIZE[0] - 1)
    xy[:, 1] = np.clip(xy[:, 1], 0, DISPLAY_SIZE[1] - 1)

    # 5. Blinks: a renewal process of candidates. A candidate that overlaps a saccade is
    # postponed past it (saccades are not locked to the trials); one that overlaps a trial
    # window is dropped, not postponed: postponing to the end of the window piled blinks up at a
    # fixed latency after every onset and left a systematic dip in the ERP averages.
    window = tl.protected
    busy = np.zeros(n, dtype=bool)
    for a, b in sacc:
        busy[max(a - 2, 0) : b + 3] = True
    blinks = []
    mean_interval = 60.0 / p.blink_rate_per_min
    j = int(rng.uniform(0, mean_interval) * fs)
    while j < n:
        n_b = int(round(rng.uniform(*p.blink_duration_range_s) * fs))
        while j + n_b < n and busy[j : j + n_b].any() and not window[j : j + n_b].any():
            j += int(np.flatnonzero(busy[j : j + n_b])[-1]) + 1
        if j + n_b >= n - 1:
            break
        if not window[j : j + n_b].any():
            blinks.append((j, n_b))
            busy[j : j + n_b] = True
        j += int((p.blink_min_interval_s
                  + rng.exponential(mean_interval - p.blink_min_interval_s)) * fs)  # fmt: skip
    if p.trial_blink_probability > 0:  # blinks inside the trial windows (study-like data)
        blinks = sorted(blinks + window_blinks(rng, p, windows, busy, fs))
    blinking = np.zeros(n, dtype=bool)
    for a, n_b in blinks:
        blinking[a : a + n_b] = True

    pupil = _pupil(drive, rng, t, p, fs)
    xy[blinking] = np.nan
    pupil[blinking] = np.nan

    samples_df = pd.DataFrame(
        {"timestamp": t, "x_coordinate": xy[:, 0], "y_coordinate": xy[:, 1], "pupil_size": pupil}
    )
    blinks_df = pd.DataFrame(
        {
            "onset_s": np.array([a for a, _ in blinks], dtype=float) / fs,
            "duration_s": np.array([b for _, b in blinks], dtype=float) / fs,
        }
    )
    a_idx = np.array([a for a, _ in sacc], dtype=int)
    b_idx = np.array([b for _, b in sacc], dtype=int)
    saccades_df = pd.DataFrame(
        {
            "onset_s": a_idx / fs,
            "duration_s": (b_idx - a_idx) / fs,
            "dx_deg": (xy[b_idx, 0] - xy[a_idx, 0]) / ppd,
            "dy_deg": (xy[b_idx, 1] - xy[a_idx, 1]) / ppd,
        }
    )
    fixations_df = _fixations(xy, ~(moving | blinking), fix_target, fs)
    if partial.any():  # on the lead for at least half of the window's valid samples
        on_lead[partial] = partial_on_lead(xy, frame, lead_box, windows, partial, blinking, p)
    gaze_on_lead = on_lead if braking else np.zeros(n_trials, dtype=bool)
    if braking:
        checked = visible & ~partial
        _check_guarantees(xy, t, frame, lead_box, windows, checked, on_lead, blinking, p,
                          blinks_allowed=p.trial_blink_probability > 0)  # fmt: skip
    return GazeResult(
        samples=samples_df, blinks=blinks_df, saccades=saccades_df, fixations=fixations_df,
        gaze_on_lead=np.asarray(gaze_on_lead, dtype=bool), px_per_deg=float(ppd),
    )  # fmt: skip


def _bounded_ou(rng: np.random.Generator, n: int, dims: int, sd: float, tau: float, fs: float,
                bound: float) -> np.ndarray:  # fmt: skip
    """Ornstein-Uhlenbeck noise (stationary SD ``sd``, time constant ``tau``), clipped."""
    a = math.exp(-1.0 / (tau * fs))
    innov = rng.normal(0, sd * math.sqrt(1 - a * a), (n, dims))
    x = np.empty((n, dims))
    state = rng.normal(0, sd, dims)
    block = 512  # x[k] = a^k * (x[-1] + sum_i a^-i e_i) within a block, without overflow
    powers = a ** np.arange(1, block + 1)
    for b0 in range(0, n, block):
        e = innov[b0 : b0 + block]
        m = len(e)
        x[b0 : b0 + m] = powers[:m, None] * (state + np.cumsum(e / powers[:m, None], axis=0))
        state = x[b0 + m - 1]
    return np.clip(x, -bound, bound)


def _pupil(drive: Drive, rng: np.random.Generator, t: np.ndarray, p: GazeParams,
           fs: float) -> np.ndarray:  # fmt: skip
    """Pupil diameter (mm): lighting baseline, slow fluctuation, dilation after brake onsets."""
    base = p.pupil_night_mm if drive.lighting == "night" else p.pupil_day_mm
    pupil = (
        base
        + _bounded_ou(rng, len(t), 1, p.pupil_sd_mm, p.pupil_tau_s, fs, 4 * p.pupil_sd_mm)[:, 0]
    )
    if drive.event_type == EVENT_BRAKE_ONSET:
        crit = np.nan_to_num(drive.trials["criticality"].to_numpy(dtype=float), nan=0.5)
        for onset, c in zip(drive.trials["onset_s"].to_numpy(dtype=float), crit, strict=True):
            lag = t - onset
            sel = (lag > 0) & (lag < 6 * p.pupil_response_peak_s)
            x = lag[sel] / p.pupil_response_peak_s
            pupil[sel] += p.pupil_response_mm * (0.5 + c) * x * np.exp(1 - x)
    return np.clip(pupil, 1.5, 9.0)


def _fixations(xy: np.ndarray, still: np.ndarray, target: np.ndarray, fs: float) -> pd.DataFrame:
    """Runs of samples that are neither in a saccade nor a blink."""
    edges = np.diff(np.r_[0, still.astype(np.int8), 0])
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1)
    sums = np.r_[np.zeros((1, 2)), np.cumsum(np.nan_to_num(xy), axis=0)]
    mean = (sums[ends] - sums[starts]) / (ends - starts)[:, None]
    return pd.DataFrame(
        {
            "onset_s": starts / fs,
            "duration_s": (ends - starts) / fs,
            "x_mean_px": mean[:, 0],
            "y_mean_px": mean[:, 1],
            "target": target[starts].astype(str) if len(starts) else np.array([], dtype=str),
        }
    )


def _check_guarantees(xy, t, frame, lead_box, windows, visible, on_lead, blinking,
                      p: GazeParams, blinks_allowed: bool = False) -> None:  # fmt: skip
    """Raise if a trial window breaks the on-lead / looked-away construction (the samples of
    blinks, where ``blinks_allowed``, carry no gaze and are left out)."""
    for k, (lo, hi) in enumerate(windows):
        if not visible[k]:
            continue
        box = lead_box[frame[lo : hi + 1]]
        x, y = xy[lo : hi + 1, 0], xy[lo : hi + 1, 1]
        if blinking[lo : hi + 1].any():
            if not blinks_allowed:
                raise RuntimeError(f"gaze simulation: a blink overlaps trial {k + 1}'s window")
            seen = ~blinking[lo : hi + 1]
            box, x, y = box[seen], x[seen], y[seen]
            if not seen.any():
                continue
        if on_lead[k]:
            grown = box + np.array([-1, -1, 1, 1]) * p.on_lead_margin_px
            ok = distance_outside_box(x, y, grown).max() == 0
        else:
            ok = distance_outside_box(x, y, box).min() >= p.away_distance_px
        if not ok:
            raise RuntimeError(
                f"gaze simulation: trial {k + 1} at {t[lo] - p.trial_window_s[0]:.2f} s breaks "
                "its gaze guarantee; check GazeParams"
            )
