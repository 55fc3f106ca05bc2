"""Artifacts of the EEG simulator: blinks, saccades, muscle bursts and electrode pops.

Steps 6-9 of :func:`~cogdata.simulate.eeg.simulate_eeg`. Blinks and saccades are
volume-conducted: these functions fill their time courses, which :mod:`.simulate` mixes with
the eye maps of :mod:`.head`; muscle bursts and pops are added to their channels directly.
Each function returns its rows of the artifact table (``EEGResult.artifacts``), whose
``channels`` leave out the channels a bad channel replaces and add the bridged copies
(:func:`~cogdata.simulate.eeg.bad_channels.shown_channels`). Bad channels themselves are in
:mod:`.bad_channels`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.signal

from cogdata.layout import EEG_CHANNELS

from .params import MUSCLE_CHANNELS, EEGParams
from .subject import SubjectEEG

#: One row of the artifact table (``type``, ``onset_s``, ``duration_s``, ``channels``,
#: ``detail``).
Row = dict[str, object]
#: The channels that show an artifact injected on the given ones.
Shown = Callable[[list[str]], list[str]]


def _window(onset_s: float, duration_s: float, sfreq: float, n: int) -> tuple[int, int]:
    """Samples [start, stop) whose times lie in [onset, onset + duration]."""
    start = max(int(np.ceil(onset_s * sfreq - 1e-9)), 0)
    stop = min(int(np.floor((onset_s + duration_s) * sfreq + 1e-9)) + 1, n)
    return start, stop


def _channel_list(names: list[str] | tuple[str, ...]) -> str:
    return ",".join(names)


def add_blinks(
    course: np.ndarray,
    rng: np.random.Generator,
    blink_on: np.ndarray,
    blink_dur: np.ndarray,
    subject: SubjectEEG,
    params: EEGParams,
    sfreq: float,
    eye: dict[str, np.ndarray],
    with_copies: Shown,
) -> list[Row]:
    """Add the blinks (step 6; uV at Fp1/Fp2) to ``course`` (n_samples,) in place.

    Each blink is a smooth bump exactly from its onset to its end, peaking at
    ``params.blink_peak_frac`` of its duration, of the participant's amplitude jittered per
    blink (``rng``, the blink stream); ``eye`` holds the maps of
    :func:`~cogdata.simulate.eeg.head._eye_topographies`. Returns the blinks' rows.
    """
    n_samples = course.size
    rows: list[Row] = []
    blink_amp = subject.blink_amplitude_uv * np.clip(
        1.0 + params.blink_amplitude_jitter * rng.standard_normal(blink_on.size),
        0.3,
        None,
    )
    peak = params.blink_peak_frac
    fall = 3.0  # bump u**rise (1 - u)**fall peaks at u = rise / (rise + fall) = peak
    rise = fall * peak / (1.0 - peak)
    blink_channels = _channel_list(
        with_copies([c for c, v in zip(EEG_CHANNELS, eye["blink"], strict=True) if abs(v) >= 0.2])
    )
    for onset, dur, amp in zip(blink_on, blink_dur, blink_amp, strict=True):
        start, stop = _window(onset, dur, sfreq, n_samples)
        u_frac = np.clip((np.arange(start, stop) / sfreq - onset) / dur, 0.0, 1.0)
        bump = u_frac**rise * (1.0 - u_frac) ** fall / (peak**rise * (1.0 - peak) ** fall)
        course[start:stop] += amp * bump
        rows.append(
            dict(type="blink", onset_s=onset, duration_s=dur, channels=blink_channels,
                 detail=f"amplitude_uv={amp:.1f}")
        )  # fmt: skip
    return rows


def saccade_courses(
    out: np.ndarray,
    sacc_on: np.ndarray,
    sacc_dur: np.ndarray,
    sacc_dx: np.ndarray,
    sacc_dy: np.ndarray,
    params: EEGParams,
    sfreq: float,
    eye: dict[str, np.ndarray],
    with_copies: Shown,
) -> list[Row]:
    """Fill ``out`` (2, n_samples) with the horizontal and vertical eye position (step 7).

    The position (degrees; row 1 upward) ramps linearly over each saccade and then holds,
    relaxing to primary gaze with time constant ``params.eog_relax_s``. Returns the saccades'
    rows (the channels where the saccade reaches 20 % of its peak).
    """
    n_samples = out.shape[1]
    rows: list[Row] = []
    increments = np.zeros((2, n_samples))
    for onset, dur, dx, dy in zip(sacc_on, sacc_dur, sacc_dx, sacc_dy, strict=True):
        start, stop = _window(onset, dur, sfreq, n_samples)
        # ramp 0 -> 1 across the saccade, evaluated at samples start-1 .. stop (held after)
        t = np.arange(start - 1, min(stop + 1, n_samples)) / sfreq
        ramp = np.clip((t - onset) / dur, 0.0, 1.0)
        step = np.diff(ramp)
        increments[0, start : start + step.size] += dx * step
        increments[1, start : start + step.size] -= dy * step  # upward angle; dy points down
        combined = (
            params.heog_uv_per_deg * dx * eye["heog"] - params.veog_uv_per_deg * dy * eye["veog"]
        )
        peak_abs = np.max(np.abs(combined))
        names = (
            [c for c, v in zip(EEG_CHANNELS, combined, strict=True) if abs(v) >= 0.2 * peak_abs]
            if peak_abs > 0
            else []
        )
        rows.append(
            dict(type="saccade", onset_s=onset, duration_s=dur,
                 channels=_channel_list(with_copies(names)),
                 detail=f"dx_deg={dx:.3f},dy_deg={dy:.3f}")
        )  # fmt: skip
    leak = np.exp(-1.0 / (params.eog_relax_s * sfreq)) if np.isfinite(params.eog_relax_s) else 1.0
    out[:] = scipy.signal.lfilter([1.0], [1.0, -leak], increments, axis=1)
    return rows


def add_muscle(
    data: np.ndarray,
    rng: np.random.Generator,
    params: EEGParams,
    sfreq: float,
    duration_s: float,
    ch_pos: np.ndarray,
    replaced: set[str],
    with_copies: Shown,
) -> tuple[list[Row], int]:
    """Add muscle bursts (step 8; uV) to ``data`` (64, n_samples) in place.

    Poisson bursts centred on a temporal channel (``MUSCLE_CHANNELS``), decaying over its
    neighbours (``ch_pos``, m), never on the ``replaced`` channels; ``rng`` is the muscle
    stream. Returns the bursts' rows and the number of bursts drawn.
    """
    n_samples = data.shape[1]
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}
    rows: list[Row] = []
    duration_min = duration_s / 60.0
    low, high = params.muscle_band_hz[0], min(params.muscle_band_hz[1], 0.45 * sfreq)
    n_muscle = int(rng.poisson(params.muscle_rate_per_min * duration_min)) if low < high else 0
    if n_muscle:
        sos = scipy.signal.butter(4, [low, high], btype="bandpass", fs=sfreq, output="sos")
    for _ in range(n_muscle):
        centre = MUSCLE_CHANNELS[int(rng.integers(len(MUSCLE_CHANNELS)))]
        dur = float(rng.uniform(*params.muscle_duration_s))
        onset = float(rng.uniform(0.0, max(duration_s - dur, 0.0)))
        rms = float(rng.uniform(*params.muscle_rms_uv))
        weight = np.exp(
            -np.linalg.norm(ch_pos - ch_pos[idx[centre]], axis=1) / params.muscle_spread_m
        )
        weight /= weight[idx[centre]]
        chans = [i for i in np.flatnonzero(weight >= 0.2) if EEG_CHANNELS[i] not in replaced]
        start, stop = _window(onset, dur, sfreq, n_samples)
        length = stop - start
        if length < 2 or not chans:
            continue
        noise = rng.standard_normal((len(chans) + 1, length + 2 * int(sfreq // 10)))
        noise = scipy.signal.sosfiltfilt(sos, noise, axis=1)[:, int(sfreq // 10) :][:, :length]
        noise /= noise.std(axis=1, keepdims=True) + 1e-12
        burst = np.sqrt(0.5) * (noise[:1] + noise[1:])  # half shared, half per channel
        burst *= scipy.signal.windows.tukey(length, 0.3)[None, :]
        data[chans, start:stop] += (rms * weight[chans])[:, None] * burst
        rows.append(
            dict(type="muscle", onset_s=onset, duration_s=dur,
                 channels=_channel_list(with_copies([EEG_CHANNELS[i] for i in chans])),
                 detail=f"centre={centre},rms_uv={rms:.1f}")
        )  # fmt: skip
    return rows, n_muscle


def add_pops(
    data: np.ndarray,
    rng: np.random.Generator,
    params: EEGParams,
    sfreq: float,
    duration_s: float,
    bad: dict[str, str],
    with_copies: Shown,
) -> tuple[list[Row], int]:
    """Add electrode pops (step 9; uV) to ``data`` (64, n_samples) in place.

    Poisson pops, each on one channel that is neither ``bad`` nor protected: a step of random
    sign decaying exponentially; ``rng`` is the pop stream. Returns the pops' rows and their
    number.
    """
    n_samples = data.shape[1]
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}
    duration_min = duration_s / 60.0
    rows: list[Row] = []
    pop_pool = [c for c in EEG_CHANNELS if c not in bad and c not in params.protected_channels]
    n_pops = int(rng.poisson(params.pop_rate_per_min * duration_min))
    for _ in range(n_pops):
        name = pop_pool[int(rng.integers(len(pop_pool)))]
        onset = float(rng.uniform(0.0, duration_s))
        amp = float(rng.uniform(*params.pop_amplitude_uv)) * (1.0 if rng.random() < 0.5 else -1.0)
        tau = float(rng.uniform(*params.pop_decay_s))
        start, stop = _window(onset, 7.0 * tau, sfreq, n_samples)
        t = np.arange(start, stop) / sfreq - onset
        data[idx[name], start:stop] += amp * np.exp(-t / tau)
        rows.append(
            dict(type="pop", onset_s=onset, duration_s=7.0 * tau,
                 channels=_channel_list(with_copies([name])),
                 detail=f"amplitude_uv={amp:.1f},decay_s={tau:.3f}")
        )  # fmt: skip
    return rows, n_pops
