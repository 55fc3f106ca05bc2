"""What study-like eye tracking lets into the brake trials' windows (:mod:`cogdata.scene.gaze`).

With the defaults of :class:`~cogdata.scene.gaze.GazeParams` (the ``easy`` realism level) no
blink and no glance away overlaps a trial window. Two parameters relax that, as the ``study``
level does (:mod:`cogdata.simulate.realism`):

* ``partial_away_fraction``: :func:`partial_glances` gives that fraction of the trials a glance
  away that begins (the gaze leaves the lead partway through the window) or ends (it returns
  partway) inside the window, and :func:`partial_on_lead` decides their ``gaze_on_lead`` from
  the samples: True where at least half of the window's valid (non-blink) samples lie inside
  the lead's box grown by ``on_lead_margin_px``;
* ``trial_blink_probability``: :func:`window_blinks` places a blink inside each trial's window
  with that probability (onset uniform, the whole blink in the window, clear of saccades).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .gaze import GazeParams, _Timeline


def distance_outside_box(x: np.ndarray, y: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Euclidean distance (pixels) from points to boxes ``(x0, y0, x1, y1)``; 0 inside."""
    dx = np.maximum(np.maximum(box[..., 0] - x, x - box[..., 2]), 0.0)
    dy = np.maximum(np.maximum(box[..., 1] - y, y - box[..., 3]), 0.0)
    return np.hypot(dx, dy)


def partial_glances(
    rng: np.random.Generator,
    p: GazeParams,
    tl: _Timeline,
    windows: list[tuple[int, int]],
    eligible: np.ndarray,
    guard: int,
    sep: int,
    primary: Callable[[int, np.ndarray], np.ndarray],
    saccade_samples: Callable[[np.ndarray, np.ndarray], int],
    fs: float,
) -> np.ndarray:
    """Add the partly-away glances to ``tl``.

    Parameters
    ----------
    rng : numpy.random.Generator
        The gaze generator (drawn from only when ``p.partial_away_fraction > 0``).
    p : GazeParams
        ``partial_away_fraction``, ``glance_targets``, ``glance_offset_px``,
        ``glance_dwell_range_s``.
    tl : _Timeline
        The gaze timeline (trial windows protected, glances so far); updated in place.
    windows : list of (int, int)
        First and last sample of each trial's window.
    eligible : numpy.ndarray of bool
        Trials that may get one (lead in view, not looked away).
    guard, sep : int
        Samples of guard around a window and of separation between glances.
    primary, saccade_samples : callable
        The gaze position on the primary target at a sample (with a fixation offset), and the
        duration (samples) of a saccade between two points.
    fs : float
        Gaze sampling rate (Hz).

    Returns
    -------
    numpy.ndarray of bool
        Per trial, whether it got a partial glance.
    """
    partial = np.zeros(len(windows), dtype=bool)
    if not (p.partial_away_fraction > 0 and len(windows)):
        return partial
    n = tl.n
    zero = np.zeros(2)
    pool = np.flatnonzero(eligible)
    n_part = min(int(round(p.partial_away_fraction * len(windows))), len(pool))
    chosen = np.sort(rng.choice(pool, size=n_part, replace=False)) if n_part else []
    names = [g[0] for g in p.glance_targets]
    targets = np.array([g[1:] for g in p.glance_targets])
    for k in chosen:
        lo, hi = windows[k]
        edge = int(rng.integers(lo, hi + 1))
        leaves = rng.random() < 0.5
        dwell = int(round(rng.uniform(*p.glance_dwell_range_s) * fs))
        best = int(rng.integers(len(p.glance_targets)))
        target = targets[best] + rng.uniform(-p.glance_offset_px, p.glance_offset_px, 2)
        if leaves:  # the saccade out starts at the edge
            j0 = edge
            ja = j0 + saccade_samples(primary(min(j0, n - 1), zero), target)
            jb = ja + dwell
            j1 = jb + saccade_samples(target, primary(min(jb, n - 1), zero))
        else:  # the saccade back lands at the edge
            j1 = edge
            jb = j1 - saccade_samples(target, primary(min(j1, n - 1), zero))
            ja = jb - dwell
            j0 = ja - saccade_samples(primary(max(ja, 0), zero), target)
        own = np.zeros(n, dtype=bool)
        own[max(lo - guard, 0) : hi + guard + 1] = True
        if not tl.free(j0 - sep, j1 + sep, tl.protected & ~own, tl.glancing):
            continue
        tl.glances.append((j0, ja, jb, j1, names[best], target))
        tl.glancing[j0 - sep : j1 + sep + 1] = True
        partial[k] = True
    return partial


def window_blinks(
    rng: np.random.Generator,
    p: GazeParams,
    windows: list[tuple[int, int]],
    busy: np.ndarray,
    fs: float,
) -> list[tuple[int, int]]:
    """Blinks placed inside the trial windows: ``(first sample, n_samples)`` each.

    Each window gets one with probability ``p.trial_blink_probability``, of a duration drawn
    from ``p.blink_duration_range_s``, at a uniform place inside the window clear of ``busy``
    (saccades and the blinks so far; updated in place); up to 20 places are tried.
    """
    n = busy.size
    blinks = []
    for lo, hi in windows:
        if rng.random() >= p.trial_blink_probability:
            continue
        n_b = int(round(rng.uniform(*p.blink_duration_range_s) * fs))
        for _ in range(20):  # a place clear of saccades (a window holds few)
            if hi - n_b < lo:
                break
            a = int(rng.integers(lo, hi - n_b + 1))
            if 0 < a and a + n_b < n - 1 and not busy[a : a + n_b].any():
                blinks.append((a, n_b))
                busy[a : a + n_b] = True
                break
    return blinks


def partial_on_lead(
    xy: np.ndarray,
    frame: np.ndarray,
    lead_box: np.ndarray,
    windows: list[tuple[int, int]],
    partial: np.ndarray,
    blinking: np.ndarray,
    p: GazeParams,
) -> np.ndarray:
    """``gaze_on_lead`` of the partly-away trials: at least half of the window's valid samples
    inside the lead box (of the frame on display) grown by ``p.on_lead_margin_px``."""

    out = []
    for k in np.flatnonzero(partial):
        lo, hi = windows[k]
        valid = ~blinking[lo : hi + 1]
        grown = lead_box[frame[lo : hi + 1]] + np.array([-1, -1, 1, 1]) * p.on_lead_margin_px
        inside = distance_outside_box(xy[lo : hi + 1, 0], xy[lo : hi + 1, 1], grown) == 0
        out.append(bool(valid.any() and inside[valid].mean() >= 0.5))
    return np.array(out, dtype=bool)
