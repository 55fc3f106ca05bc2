"""One simulated participant's EEG traits: :class:`SubjectEEG` and :func:`draw_subject`.

The traits are drawn once per participant from the subject-level ranges of
:class:`~cogdata.simulate.eeg.params.EEGParams`: background level, exponent and sources, alpha,
and the P3, N1 and alpha dipoles, placed in the head model of :mod:`.head`. Every recording of
the participant (:mod:`.simulate`) uses the same traits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cogdata.layout import EEG_CHANNELS

from .head import _background_gain, _head_model, _inner_radius
from .params import DEFAULT_PARAMS, EEGParams


@dataclass(frozen=True, eq=False)
class SubjectEEG:
    """Traits of one simulated participant, drawn by :func:`draw_subject`.

    Attributes
    ----------
    alpha_freq_hz : float
        Individual alpha peak frequency (Hz).
    alpha_rms_uv : float
        Alpha RMS (uV) at the channel where it is largest.
    alpha_positions_m : ndarray, shape (2, 3)
        Left and right parieto-occipital alpha dipoles (m, head coordinates).
    alpha_orientations : ndarray, shape (2, 3)
        Their unit orientations.
    background_rms_uv : float
        Median channel RMS (uV) of the background brain sources.
    aperiodic_exponent : float
        Exponent of the power spectrum of the broadband background sources.
    source_index : ndarray of int, shape (n_sources,)
        Position of each background source on the candidate grid of ``EEGParams``.
    source_orientations : ndarray, shape (n_sources, 3)
        Unit orientation of each background dipole.
    source_weights : ndarray, shape (n_sources,)
        Relative RMS of each background source.
    source_rhythm_hz : ndarray, shape (n_sources,)
        Peak frequency (Hz) of each rhythmic background source; 0 for broadband (1/f) ones.
    p3_position_m : ndarray, shape (3,)
        P3 dipole position (m, head coordinates).
    p3_orientation : ndarray, shape (3,)
        P3 dipole unit orientation (outward, so that Pz is positive).
    n1_position_m : ndarray, shape (3,)
        Visual N1 dipole position (m, head coordinates).
    n1_orientation : ndarray, shape (3,)
        N1 dipole unit orientation (inward, so that Oz is negative for a negative amplitude).
    blink_amplitude_uv : float
        Mean blink peak (uV) at Fp1/Fp2.
    """

    alpha_freq_hz: float
    alpha_rms_uv: float
    alpha_positions_m: np.ndarray
    alpha_orientations: np.ndarray
    background_rms_uv: float
    aperiodic_exponent: float
    source_index: np.ndarray
    source_orientations: np.ndarray
    source_weights: np.ndarray
    source_rhythm_hz: np.ndarray
    p3_position_m: np.ndarray
    p3_orientation: np.ndarray
    n1_position_m: np.ndarray
    n1_orientation: np.ndarray
    blink_amplitude_uv: float


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / np.linalg.norm(vector)


def _jitter_orientation(
    rng: np.random.Generator, direction: np.ndarray, sd_deg: float
) -> np.ndarray:
    return _unit(_unit(direction) + rng.normal(0.0, np.deg2rad(sd_deg), 3))


def _place(r0: np.ndarray, inner: float, direction: np.ndarray, frac: float) -> np.ndarray:
    return r0 + frac * inner * _unit(direction)


def _clip_inside(position: np.ndarray, r0: np.ndarray, max_radius: float) -> np.ndarray:
    offset = position - r0
    radius = np.linalg.norm(offset)
    return position if radius <= max_radius else r0 + offset * (max_radius / radius)


def draw_subject(rng: np.random.Generator, params: EEGParams | None = None) -> SubjectEEG:
    """Draw the EEG traits of one participant.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of all randomness.
    params : EEGParams | None
        Ranges the traits are drawn from; None for the defaults (``DEFAULT_PARAMS``).

    Returns
    -------
    subject : SubjectEEG
        Alpha peak frequency (Hz) and amplitude (uV), background level (uV) and exponent,
        background sources (grid positions, orientations, weights, rhythms), P3 dipole
        position (m; below the Pz/CPz midpoint at ``p3_depth_frac`` of the inner-skull radius,
        jittered) and orientation (radial, jittered), N1 and alpha dipoles, blink amplitude
        (uV).
    """
    params = DEFAULT_PARAMS if params is None else params
    _, sphere, ch_pos = _head_model()
    r0 = np.asarray(sphere["r0"], dtype=float)
    inner = _inner_radius(sphere)
    max_radius = inner - 0.005
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}
    _, source_rr = _background_gain(params.background_spacing_mm, params.background_shell_frac)

    alpha_freq = float(rng.uniform(*params.alpha_freq_hz))
    alpha_rms = float(rng.uniform(*params.alpha_rms_uv))
    background_rms = float(rng.uniform(*params.background_rms_uv))
    exponent = float(rng.uniform(*params.aperiodic_exponent))
    n_sources = min(int(params.background_n_sources), source_rr.shape[0])
    source_index = np.sort(rng.choice(source_rr.shape[0], size=n_sources, replace=False))
    source_ori = np.array(
        [
            _jitter_orientation(rng, source_rr[i] - r0, params.background_orientation_deg)
            for i in source_index
        ]
    ).reshape(n_sources, 3)
    weights = rng.lognormal(0.0, params.source_weight_sigma, n_sources)
    rhythmic = rng.random(n_sources) < params.background_rhythmic_fraction
    bands = np.asarray(params.background_rhythm_hz, dtype=float).reshape(-1, 2)
    band = bands[rng.integers(0, len(bands), n_sources)]
    rhythm_hz = np.where(rhythmic, rng.uniform(band[:, 0], band[:, 1]), 0.0)

    p3_dir = 0.5 * (ch_pos[idx["Pz"]] + ch_pos[idx["CPz"]]) - r0
    p3_pos = _place(r0, inner, p3_dir, params.p3_depth_frac)
    p3_pos = _clip_inside(p3_pos + rng.normal(0.0, params.p3_position_jitter_m, 3), r0, max_radius)
    p3_ori = _jitter_orientation(rng, p3_pos - r0, params.p3_orientation_jitter_deg)

    n1_dir = ch_pos[idx["Oz"]] - r0
    n1_pos = _place(r0, inner, n1_dir, 0.75)
    n1_pos = _clip_inside(n1_pos + rng.normal(0.0, 0.005, 3), r0, max_radius)
    n1_ori = _jitter_orientation(rng, -(n1_pos - r0), 10.0)

    alpha_pos = np.empty((2, 3))
    alpha_ori = np.empty((2, 3))
    for k, name in enumerate(("PO3", "PO4")):
        pos = _place(r0, inner, ch_pos[idx[name]] - r0, 0.7) + rng.normal(0.0, 0.005, 3)
        alpha_pos[k] = _clip_inside(pos, r0, max_radius)
        alpha_ori[k] = _jitter_orientation(rng, alpha_pos[k] - r0, 20.0)

    blink = float(rng.uniform(*params.blink_amplitude_uv))
    return SubjectEEG(
        alpha_freq_hz=alpha_freq,
        alpha_rms_uv=alpha_rms,
        alpha_positions_m=alpha_pos,
        alpha_orientations=alpha_ori,
        background_rms_uv=background_rms,
        aperiodic_exponent=exponent,
        source_index=source_index,
        source_orientations=source_ori,
        source_weights=weights,
        source_rhythm_hz=rhythm_hz,
        p3_position_m=p3_pos,
        p3_orientation=p3_ori,
        n1_position_m=n1_pos,
        n1_orientation=n1_ori,
        blink_amplitude_uv=blink,
    )
