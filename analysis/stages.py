"""The stages of the study's EEGLAB preprocessing pipeline, in MNE.

Each stage is a plain function that takes a preloaded :class:`mne.io.Raw` and keyword parameters
whose defaults are the study's, changes the recording in place, and returns ``(raw, findings)``,
where ``findings`` is a JSON-serialisable dict (plain floats, ints, strings, lists and dicts) of
what the stage measured or decided. The ICA stages take and return the fitted
:class:`mne.preprocessing.ICA` instead. No stage reads or writes files.

==============  ==========================================  ====================================
stage           study (EEGLAB)                              here
==============  ==========================================  ====================================
filter          zero-phase band-pass 0.5-100 Hz             :func:`filter_raw` (FIR, firwin)
resample        1000 -> 250 Hz                              :func:`resample_raw`
line_noise      CleanLine (multitaper regression), 50 Hz    :func:`remove_line_noise`
bad_channels    clean_rawdata flatline / channel / line     :func:`find_bad_channels` (pyprep)
asr             clean_rawdata burst criterion (ASR)         :func:`repair_bursts_asr` (meegkit)
interpolate     spherical spline, average reference         :func:`interpolate_and_reference`
ica             AMICA; ICLabel brain < 50 %; dipole RV      :func:`fit_ica`,
                > 15 %                                      :func:`label_components`,
                                                            :func:`fit_component_dipoles`,
                                                            :func:`select_components`,
                                                            :func:`apply_ica`
==============  ==========================================  ====================================

:func:`run_stages` runs them in order from a nested config ``{stage: {parameter: value}}``
(defaults: :data:`DEFAULTS`) and records each stage's run time and peak memory.

Every problem with the input or a parameter raises :class:`ValueError` with one line that
names the setting (``"asr.cutoff=0 must be > 0 ..."``) or what is wrong with the data.
"""

from __future__ import annotations

import logging
import math
import resource
import sys
import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import mne
import numpy as np

logger = logging.getLogger(__name__)

#: Shortest recording (s) any stage accepts.
MIN_DURATION_S = 10.0
#: A channel whose robust amplitude is below this (V) is flat whatever the other channels do.
_FLAT_ABS_V = 1e-15
#: Names of ICLabel's seven classes, in the order of ``ica.labels_scores_`` columns.
ICLABEL_CLASSES = (
    "brain",
    "muscle artifact",
    "eye blink",
    "heart beat",
    "line noise",
    "channel noise",
    "other",
)

#: Every stage's parameters with the study's defaults (TOML-friendly: no None, lists not tuples).
DEFAULTS: dict[str, dict[str, Any]] = {
    "filter": {"l_freq": 0.5, "h_freq": 100.0},
    "resample": {"sfreq": 250.0},
    "line_noise": {
        "freqs": [50.0],
        "harmonics": 2,
        "method": "spectrum_fit",
        "window_s": 4.0,
        "bandwidth_hz": 2.0,
        "p_value": 0.01,
        "flag_sd": 4.0,
    },
    "bad_channels": {
        "flatline_s": 5.0,
        "flat_ratio": 0.05,
        "correlation": 0.8,
        "correlation_max_bad": 0.4,
        "correlation_window_s": 5.0,
        "correlation_band_hz": [8.0, 45.0],
        "ransac_samples": 50,
        "ransac_fraction": 0.25,
        "line_noise_sd": 4.0,
        "deviation_sd": 5.0,
        "deviation_highpass_hz": 2.0,
        "bridged": True,
        "random_state": 97,
    },
    "asr": {
        "cutoff": 30.0,
        "method": "euclid",
        "window_s": 0.5,
        "step_s": 0.125,
        "calibration_max_bad": 0.075,
        "window_criterion": 0.25,
        "window_tolerance_sd": 7.0,
    },
    "interpolate": {"reset_bads": True},
    "ica": {
        "method": "picard",
        "extended": True,
        "ortho": False,
        "n_components": 7,
        "highpass_hz": 1.0,
        "decim": 3,
        "max_iter": 500,
        "random_state": 97,
        "brain_threshold": 0.5,
        "rv_threshold": 0.15,
        "torch_threads": 1,
    },
}

#: Stage names in the order :func:`run_stages` runs them.
STAGE_ORDER = tuple(DEFAULTS)


# --------------------------------------------------------------------------- checks


def _fail(message: str) -> ValueError:
    """A one-line ValueError (newlines folded), raised by the caller."""
    return ValueError(" ".join(str(message).split()))


def _check_number(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
    hint: str = "",
) -> float:
    """Return ``value`` as a float (or int) after checking its type and range."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise _fail(f"{name}={value!r} must be a number{hint}")
    if not math.isfinite(float(value)):
        raise _fail(f"{name}={value!r} must be finite{hint}")
    if integer and float(value) != int(value):
        raise _fail(f"{name}={value!r} must be an integer{hint}")
    if low is not None and (value < low or (low_open and value == low)):
        raise _fail(
            f"{name}={value!r} is out of range: must be {'>' if low_open else '>='} {low}{hint}"
        )
    if high is not None and (value > high or (high_open and value == high)):
        raise _fail(
            f"{name}={value!r} is out of range: must be {'<' if high_open else '<='} {high}{hint}"
        )
    return int(value) if integer else float(value)


def _check_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    choices = tuple(choices)
    if value not in choices:
        raise _fail(f"{name}={value!r} must be one of {', '.join(map(repr, choices))}")
    return str(value)


def _eeg_picks(raw: mne.io.BaseRaw, *, exclude: str | list = ()) -> np.ndarray:
    return mne.pick_types(raw.info, eeg=True, exclude=exclude)


def _check_raw(raw: Any, stage: str, *, positions: bool = False, min_good: int = 1) -> np.ndarray:
    """Validate the recording a stage receives; return the EEG picks (bads included).

    Raises ValueError for: not a preloaded Raw, no EEG channels, fewer than
    ``MIN_DURATION_S`` seconds, non-finite samples, all channels flat, and (``positions``) EEG
    channels without montage positions.
    """
    if not isinstance(raw, mne.io.BaseRaw):
        raise _fail(f"{stage}: expected an mne.io.Raw, got {type(raw).__name__}")
    if not raw.preload:
        raise _fail(f"{stage}: the recording is not loaded; call raw.load_data() first")
    picks = _eeg_picks(raw)
    if picks.size == 0:
        raise _fail(f"{stage}: the recording has no EEG channels")
    duration = raw.n_times / raw.info["sfreq"]
    if duration < MIN_DURATION_S:
        raise _fail(
            f"{stage}: the recording is {duration:.2f} s long; at least {MIN_DURATION_S:g} s "
            "of data are needed"
        )
    data = raw._data  # read only: rows are views, nothing is copied
    good = [p for p in picks if raw.ch_names[p] not in raw.info["bads"]]
    sums = np.array([np.sum(data[p]) for p in picks])  # NaN and inf propagate into the sum
    if not np.all(np.isfinite(sums)):
        bad = [raw.ch_names[p] for p, v in zip(picks, sums, strict=True) if not np.isfinite(v)]
        raise _fail(f"{stage}: channels {', '.join(bad[:5])} hold NaN or infinite samples")
    if good:
        stride = max(1, raw.n_times // 20000)  # flatness needs no more than ~20 000 samples
        spread = np.array([np.ptp(data[p, ::stride]) for p in good])
        if np.all(spread < _FLAT_ABS_V):
            raise _fail(
                f"{stage}: all {len(good)} EEG channels are flat (peak-to-peak < 1e-15 V); "
                "check the recording or its units"
            )
    if len(good) < min_good:
        raise _fail(
            f"{stage}: only {len(good)} good EEG channels of {picks.size} are left; "
            f"at least {min_good} are needed"
        )
    if positions:
        pos = np.array([raw.info["chs"][p]["loc"][:3] for p in picks])
        missing = [
            raw.ch_names[p]
            for p, xyz in zip(picks, pos, strict=True)
            if not np.all(np.isfinite(xyz)) or np.allclose(xyz, 0.0)
        ]
        if missing:
            raise _fail(
                f"{stage}: {len(missing)} EEG channels have no montage position "
                f"({', '.join(missing[:5])}{', ...' if len(missing) > 5 else ''}); "
                "set one with raw.set_montage(...)"
            )
    return picks


def _names(raw: mne.io.BaseRaw, names: Iterable[str]) -> list[str]:
    """``names`` as plain strings, in the recording's channel order, without duplicates."""
    wanted = {str(n) for n in names}
    return [ch for ch in raw.ch_names if ch in wanted]


def _single_thread():
    """Context limiting BLAS/OpenMP to one thread (threadpoolctl), or a no-op without it."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


# --------------------------------------------------------------------------- 1. filter


def filter_raw(
    raw: mne.io.BaseRaw, *, l_freq: float = 0.5, h_freq: float = 100.0
) -> tuple[mne.io.BaseRaw, dict]:
    """Zero-phase FIR band-pass filter of the EEG channels (the study's 0.5-100 Hz).

    Parameters
    ----------
    raw : mne.io.Raw
        Preloaded recording; filtered in place.
    l_freq : float
        High-pass edge (Hz), > 0.
    h_freq : float
        Low-pass edge (Hz), above ``l_freq`` and below the Nyquist frequency.

    Returns
    -------
    raw : mne.io.Raw
        The filtered recording.
    findings : dict
        ``l_freq``, ``h_freq`` (Hz), ``filter_length_s``, ``design``.
    """
    picks = _check_raw(raw, "filter")
    nyquist = raw.info["sfreq"] / 2.0
    l_freq = _check_number(
        "filter.l_freq", l_freq, low=0.0, low_open=True, high=nyquist, high_open=True, hint=" (Hz)"
    )
    h_freq = _check_number(
        "filter.h_freq",
        h_freq,
        low=l_freq,
        low_open=True,
        high=nyquist,
        high_open=True,
        hint=f" (Hz, above filter.l_freq and below Nyquist {nyquist:g} Hz)",
    )
    kernel = mne.filter.create_filter(
        None,
        raw.info["sfreq"],
        l_freq,
        h_freq,
        method="fir",
        phase="zero",
        fir_design="firwin",
        fir_window="hamming",
        verbose=False,
    )
    raw.filter(
        l_freq,
        h_freq,
        picks=picks,
        method="fir",
        phase="zero",
        fir_design="firwin",
        fir_window="hamming",
        verbose=False,
    )
    findings = {
        "l_freq": l_freq,
        "h_freq": h_freq,
        "filter_length_s": round(kernel.size / raw.info["sfreq"], 4),
        "design": "FIR, firwin, Hamming window, zero phase",
    }
    logger.info("filter: %g-%g Hz zero-phase FIR (%d taps)", l_freq, h_freq, kernel.size)
    return raw, findings


# --------------------------------------------------------------------------- 2. resample


def resample_raw(raw: mne.io.BaseRaw, *, sfreq: float = 250.0) -> tuple[mne.io.BaseRaw, dict]:
    """Resample the recording (the study: 1000 -> 250 Hz); annotations keep their times.

    Parameters
    ----------
    raw : mne.io.Raw
        Preloaded recording; resampled in place.
    sfreq : float
        New sampling rate (Hz), > 0 and not above the current one; it must leave the Nyquist
        frequency above the low-pass edge already applied (``raw.info["lowpass"]``).

    Returns
    -------
    raw : mne.io.Raw
        The resampled recording.
    findings : dict
        ``sfreq_in``, ``sfreq`` (Hz).
    """
    _check_raw(raw, "resample")
    sfreq_in = float(raw.info["sfreq"])
    sfreq = _check_number(
        "resample.sfreq",
        sfreq,
        low=0.0,
        low_open=True,
        high=sfreq_in,
        hint=f" (Hz, at most the current {sfreq_in:g} Hz)",
    )
    if raw.info["lowpass"] is not None and raw.info["lowpass"] > sfreq / 2.0 + 1e-9:
        if raw.info["lowpass"] < sfreq_in / 2.0:  # a low-pass was applied that sfreq breaks
            raise _fail(
                f"resample.sfreq={sfreq:g} Hz puts the Nyquist frequency below the "
                f"{raw.info['lowpass']:g} Hz low-pass already applied; use at least "
                f"{2 * raw.info['lowpass']:g} Hz or lower filter.h_freq"
            )
    if sfreq != sfreq_in:
        raw.resample(sfreq, npad="auto", verbose=False)
    logger.info("resample: %g -> %g Hz", sfreq_in, sfreq)
    return raw, {"sfreq_in": sfreq_in, "sfreq": float(raw.info["sfreq"])}


# --------------------------------------------------------------------------- 3. line noise


def _line_power(
    raw: mne.io.BaseRaw, picks: np.ndarray, freqs: list[float], half_width_hz: float = 1.0
) -> np.ndarray:
    """Power (V^2) within +-``half_width_hz`` of each frequency, shape (n_picks, n_freqs)."""
    sfreq = raw.info["sfreq"]
    n_fft = int(min(raw.n_times, round(4.0 * sfreq)))  # 0.25 Hz resolution
    psd = raw.compute_psd(
        method="welch",
        picks=picks,
        fmin=0.0,
        fmax=sfreq / 2.0,
        n_fft=n_fft,
        n_overlap=n_fft // 2,
        exclude=(),
        verbose=False,
    )
    data, f = psd.get_data(return_freqs=True)
    df = f[1] - f[0]
    out = np.empty((len(picks), len(freqs)))
    for k, freq in enumerate(freqs):
        band = np.abs(f - freq) <= half_width_hz
        out[:, k] = data[:, band].sum(axis=1) * df
    return out


def remove_line_noise(
    raw: mne.io.BaseRaw,
    *,
    freqs: Iterable[float] = (50.0,),
    harmonics: int = 2,
    method: str = "spectrum_fit",
    window_s: float = 4.0,
    bandwidth_hz: float = 2.0,
    p_value: float = 0.01,
    flag_sd: float = 4.0,
) -> tuple[mne.io.BaseRaw, dict]:
    """Remove mains interference in the spirit of CleanLine (multitaper regression).

    CleanLine fits, in sliding windows, the sinusoid at each line frequency whose multitaper
    F-test is significant and subtracts it; ``raw.notch_filter(method="spectrum_fit")`` does
    the same (windows of ``window_s`` with 50 % overlap). CleanLine's defaults are used: 4 s
    windows, 2 Hz multitaper bandwidth, p = 0.01. ``method="fir"`` uses a zero-phase FIR
    notch instead.

    Channels whose line-noise amplitude before removal is an outlier (more than ``flag_sd``
    robust standard deviations above the median channel) are marked bad in
    ``raw.info["bads"]``: a large line pick-up means a poor electrode contact, and once the
    sinusoid is removed no later criterion can see it (clean_rawdata's line-noise criterion
    runs after CleanLine in the study's pipeline and misses them).

    Parameters
    ----------
    raw : mne.io.Raw
        Preloaded recording; cleaned in place.
    freqs : sequence of float
        Line frequencies (Hz), e.g. ``(50.0,)``.
    harmonics : int
        Multiples of each frequency removed: 1 the fundamental only, 2 also twice it, etc.
        Multiples at or above the Nyquist frequency are skipped (listed in the findings).
    method : {"spectrum_fit", "fir"}
        Multitaper regression (CleanLine) or FIR notch.
    window_s : float
        Sliding-window length (s) of the multitaper fit.
    bandwidth_hz : float
        Multitaper bandwidth (Hz).
    p_value : float
        Significance of the F-test for a sinusoid to be removed, in (0, 1).
    flag_sd : float
        Outlier threshold (robust SD) for marking channels with excess line noise; 0 disables.

    Returns
    -------
    raw : mne.io.Raw
        The cleaned recording (with excess-line-noise channels added to ``info["bads"]``).
    findings : dict
        ``freqs_removed`` (Hz), ``freqs_skipped`` (Hz), ``line_noise_reduction_db`` (median
        over good channels of the power within +-1 Hz of the first line frequency, before
        over after, from a Welch PSD with 4 s segments on the same data), ``reduction_db_by_freq``,
        ``line_amplitude_uv`` (median over channels, before), ``excess_line_noise`` (channels
        marked bad) with their amplitude (uV).
    """
    picks = _check_raw(raw, "line_noise")
    freqs = [freqs] if isinstance(freqs, int | float) else list(freqs)
    if not freqs:
        raise _fail("line_noise.freqs=[] must name at least one line frequency (Hz)")
    nyquist = raw.info["sfreq"] / 2.0
    for freq in freqs:
        _check_number(
            "line_noise.freqs",
            freq,
            low=0.0,
            low_open=True,
            high=nyquist,
            high_open=True,
            hint=f" (Hz, below Nyquist {nyquist:g} Hz)",
        )
    harmonics = _check_number("line_noise.harmonics", harmonics, low=1, integer=True)
    method = _check_choice("line_noise.method", method, ("spectrum_fit", "fir"))
    window_s = _check_number(
        "line_noise.window_s", window_s, low=0.5, high=raw.n_times / raw.info["sfreq"], hint=" (s)"
    )
    bandwidth_hz = _check_number(
        "line_noise.bandwidth_hz", bandwidth_hz, low=0.0, low_open=True, high=10.0, hint=" (Hz)"
    )
    p_value = _check_number(
        "line_noise.p_value", p_value, low=0.0, high=1.0, low_open=True, high_open=True
    )
    flag_sd = _check_number("line_noise.flag_sd", flag_sd, low=0.0)

    targets = sorted({round(f * k, 6) for f in freqs for k in range(1, harmonics + 1)})
    removed = [f for f in targets if f < nyquist - 1.0]
    skipped = [f for f in targets if f not in removed]
    if not removed:
        raise _fail(
            f"line_noise.freqs={freqs} lie within 1 Hz of the Nyquist frequency ({nyquist:g} Hz); "
            "nothing can be removed"
        )
    before = _line_power(raw, picks, removed)
    if method == "spectrum_fit":
        raw.notch_filter(
            removed,
            picks=picks,
            method="spectrum_fit",
            filter_length=f"{window_s}s",
            mt_bandwidth=bandwidth_hz,
            p_value=p_value,
            verbose=False,
        )
    else:
        raw.notch_filter(removed, picks=picks, method="fir", phase="zero", verbose=False)
    after = _line_power(raw, picks, removed)

    names = [raw.ch_names[p] for p in picks]
    good = np.array([n not in raw.info["bads"] for n in names])
    tiny = np.finfo(float).tiny
    reduction = 10.0 * np.log10((before + tiny) / (after + tiny))
    by_freq = {f"{f:g}": float(np.median(reduction[good, k])) for k, f in enumerate(removed)}
    # amplitude (uV) of the fundamental's sinusoid: power = A^2 / 2
    amplitude_uv = np.sqrt(2.0 * before[:, 0]) * 1e6
    flagged: dict[str, float] = {}
    if flag_sd > 0 and good.sum() >= 4:
        med = np.median(amplitude_uv[good])
        sd = 1.4826 * np.median(np.abs(amplitude_uv[good] - med))
        if sd > 0:
            z = (amplitude_uv - med) / sd
            flagged = {
                n: round(float(a), 2)
                for n, a, zz, g in zip(names, amplitude_uv, z, good, strict=True)
                if g and zz > flag_sd
            }
    if flagged:
        raw.info["bads"] = _names(raw, list(raw.info["bads"]) + list(flagged))
    findings = {
        "method": method,
        "freqs_removed": removed,
        "freqs_skipped": skipped,
        "line_noise_reduction_db": by_freq[f"{removed[0]:g}"],
        "reduction_db_by_freq": by_freq,
        "line_amplitude_uv": float(np.median(amplitude_uv[good])) if good.any() else 0.0,
        "excess_line_noise": list(flagged),
        "excess_line_noise_amplitude_uv": flagged,
    }
    logger.info(
        "line_noise: removed %s Hz, %.1f dB at %g Hz; excess line noise on %s",
        removed,
        findings["line_noise_reduction_db"],
        removed[0],
        list(flagged) or "none",
    )
    return raw, findings


# --------------------------------------------------------------------------- 4. bad channels


def _longest_flat_run(data: np.ndarray, tol: float) -> np.ndarray:
    """Longest run (samples) of successive differences below ``tol``, per row."""
    out = np.zeros(data.shape[0], dtype=int)
    for i, row in enumerate(data):
        still = np.abs(np.diff(row)) <= tol
        if not still.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate(([0], still.astype(np.int8), [0]))))
        out[i] = int(np.max(edges[1::2] - edges[::2])) + 1
    return out


def _robust_amplitude_z(data: np.ndarray) -> np.ndarray:
    """pyprep's deviation z-score: (IQR amplitude - median) / IQR spread of the amplitudes."""
    iqr_to_sd = 0.7413
    q75, q25 = np.percentile(data, [75, 25], axis=1)
    amplitude = iqr_to_sd * (q75 - q25)
    spread = iqr_to_sd * np.subtract(*np.percentile(amplitude, [75, 25]))
    return (amplitude - np.median(amplitude)) / max(spread, np.finfo(float).tiny)


def _sphere_origin(info: mne.Info) -> np.ndarray:
    """Centre (m) of the sphere fitted to the EEG positions (MNE's ``origin="auto"``)."""
    _, origin, _ = mne.bem.fit_sphere_to_headshape(
        info, dig_kinds=("eeg",), units="m", verbose=False
    )
    return np.asarray(origin, dtype=float)


def _spline_prediction_corr(
    data: np.ndarray, pos: np.ndarray, predict: list[int], sources: list[int]
) -> np.ndarray:
    """Correlation of rows ``predict`` with their spherical-spline prediction from ``sources``."""
    from mne.channels.interpolation import _make_interpolation_matrix

    mat = _make_interpolation_matrix(pos[sources], pos[predict])
    predicted = mat @ data[sources]
    actual = data[predict]
    actual = actual - actual.mean(axis=1, keepdims=True)
    predicted = predicted - predicted.mean(axis=1, keepdims=True)
    num = np.sum(actual * predicted, axis=1)
    den = np.sqrt(np.sum(actual**2, axis=1) * np.sum(predicted**2, axis=1)) + 1e-30
    return num / den


def find_bad_channels(
    raw: mne.io.BaseRaw,
    *,
    flatline_s: float = 5.0,
    flat_ratio: float = 0.05,
    correlation: float = 0.8,
    correlation_max_bad: float = 0.4,
    correlation_window_s: float = 5.0,
    correlation_band_hz: Iterable[float] = (8.0, 45.0),
    ransac_samples: int = 50,
    ransac_fraction: float = 0.25,
    line_noise_sd: float = 4.0,
    deviation_sd: float = 5.0,
    deviation_highpass_hz: float = 2.0,
    bridged: bool = True,
    random_state: int = 97,
) -> tuple[mne.io.BaseRaw, dict]:
    """Find bad channels with clean_rawdata's criteria (via pyprep) and a bridge check.

    Criteria (a channel is bad if any applies; channels already in ``raw.info["bads"]`` are
    kept and reported as ``prior``):

    ``flat``
        clean_rawdata's FlatlineCriterion (a run of constant samples longer than
        ``flatline_s``), pyprep's flat/NaN test, and a relative test: robust amplitude below
        ``flat_ratio`` times the median channel's. A disconnected input often shows amplifier
        noise (0.1-1 uV) rather than a true flat line, which the first two miss.
    ``deviation``
        pyprep's robust amplitude z-score (IQR-based amplitude against the channels' median and
        IQR-based spread) above ``deviation_sd`` (the "std" criterion), computed above
        ``deviation_highpass_hz``. Below 2 Hz, ocular potentials (blinks; in driving, more
        than one saccade a second) raise the amplitude of the frontal channels legitimately:
        on 0.5 Hz data AF7/AF8 reached z = 4.5-5.4 in simulated recordings (flagged once in
        eight), above 2 Hz they stay below 2 while noisy channels reach z > 40.
    ``line_noise``
        clean_rawdata's LineNoiseCriterion: noise above 50 Hz relative to the signal below
        45 Hz, robust z-score above ``line_noise_sd`` (pyprep's ``find_bad_by_hfnoise`` uses the
        same filter as clean_channels).
    ``correlation``
        clean_rawdata's ChannelCriterion: correlation of each channel with its RANSAC
        reconstruction (``ransac_samples`` random subsets of ``ransac_fraction`` of the
        channels, spherical splines, median prediction; pyprep's implementation) below
        ``correlation`` in more than ``correlation_max_bad`` of ``correlation_window_s``
        windows. Two deviations from clean_rawdata, both against false positives: positions are
        taken relative to the sphere fitted to the montage (as MNE's interpolation does, not
        the head-frame origin, which distorts the inferior channels), and the correlation is
        computed in ``correlation_band_hz`` (8-45 Hz) rather than below 45 Hz. Ocular
        potentials (blinks and, in driving, more than one saccade a second) have steep
        gradients at the inferior-lateral and frontal channels that splines cannot predict:
        in 0.5-45 Hz the criterion flagged the good channels FT9/FT10 in 12 of 12 simulated
        recordings, in 8-45 Hz in none, while broken channels still correlate far below 0.8.
    ``bridged``
        :func:`mne.preprocessing.compute_bridged_electrodes` (electrical distance) on the
        channels not yet bad. A bridged pair carries one signal, which belongs to one site;
        the member whose signal agrees less with the spherical-spline prediction of its own
        site from all other good channels (both members left out, 1-45 Hz) is the one not
        reading its own site and is marked bad; the other keeps its data. The pair is listed
        in ``bridged_pairs`` as ``[marked, kept]``.

    Parameters
    ----------
    raw : mne.io.Raw
        Preloaded, high-passed recording with montage positions; ``info["bads"]`` is updated.
    flatline_s : float
        Longest tolerated flat stretch (s).
    flat_ratio : float
        Robust amplitude, relative to the median channel's, below which a channel is flat.
    correlation : float
        Lowest tolerated correlation with the RANSAC reconstruction, in (0, 1).
    correlation_max_bad : float
        Largest tolerated fraction of windows below ``correlation``, in (0, 1).
    correlation_window_s : float
        Window (s) of the correlation criterion.
    correlation_band_hz : pair of float
        Band (Hz) in which the correlation criterion is computed.
    ransac_samples : int
        Random channel subsets of RANSAC.
    ransac_fraction : float
        Fraction of the good channels in each subset, in (0, 1).
    line_noise_sd : float
        Robust z-score threshold of the line-noise criterion.
    deviation_sd : float
        Robust z-score threshold of the deviation criterion.
    deviation_highpass_hz : float
        High-pass (Hz) of the data the deviation criterion measures.
    bridged : bool
        Run the bridge check.
    random_state : int
        Seed of RANSAC's random subsets.

    Returns
    -------
    raw : mne.io.Raw
        The recording with ``info["bads"]`` set.
    findings : dict
        ``bad_channels`` (montage order), ``by_criterion`` (criterion -> channels),
        ``bridged_pairs`` and ``n_good``.
    """
    from pyprep.find_noisy_channels import NoisyChannels
    from pyprep.ransac import find_bad_by_ransac

    picks = _check_raw(raw, "bad_channels", positions=True)
    sfreq = raw.info["sfreq"]
    duration = raw.n_times / sfreq
    flatline_s = _check_number(
        "bad_channels.flatline_s", flatline_s, low=0.0, low_open=True, hint=" (s)"
    )
    flat_ratio = _check_number(
        "bad_channels.flat_ratio", flat_ratio, low=0.0, high=1.0, high_open=True
    )
    correlation = _check_number(
        "bad_channels.correlation", correlation, low=0.0, high=1.0, low_open=True, high_open=True
    )
    correlation_max_bad = _check_number(
        "bad_channels.correlation_max_bad", correlation_max_bad, low=0.0, high=1.0, high_open=True
    )
    correlation_window_s = _check_number(
        "bad_channels.correlation_window_s",
        correlation_window_s,
        low=0.5,
        high=duration / 2,
        hint=f" (s, at most half the {duration:.1f} s recording)",
    )
    band = [float(b) for b in correlation_band_hz]
    if len(band) != 2 or not 0.0 <= band[0] < band[1] < sfreq / 2.0:
        raise _fail(
            f"bad_channels.correlation_band_hz={band} must be [low, high] with "
            f"0 <= low < high < {sfreq / 2:g} Hz (Nyquist)"
        )
    ransac_samples = _check_number(
        "bad_channels.ransac_samples", ransac_samples, low=3, integer=True
    )
    ransac_fraction = _check_number(
        "bad_channels.ransac_fraction",
        ransac_fraction,
        low=0.0,
        high=1.0,
        low_open=True,
        high_open=True,
    )
    line_noise_sd = _check_number(
        "bad_channels.line_noise_sd", line_noise_sd, low=0.0, low_open=True
    )
    deviation_sd = _check_number("bad_channels.deviation_sd", deviation_sd, low=0.0, low_open=True)
    deviation_highpass_hz = _check_number(
        "bad_channels.deviation_highpass_hz",
        deviation_highpass_hz,
        low=0.0,
        low_open=True,
        high=sfreq / 2.0,
        high_open=True,
        hint=" (Hz)",
    )
    if not isinstance(bridged, bool):
        raise _fail(f"bad_channels.bridged={bridged!r} must be true or false")
    random_state = _check_number("bad_channels.random_state", random_state, low=0, integer=True)

    names = [raw.ch_names[p] for p in picks]
    prior = _names(raw, [b for b in raw.info["bads"] if b in names])
    by: dict[str, list[str]] = {"prior": prior}

    # flat: constant runs (clean_flatlines, 20 eps relative to the data's scale) + relative
    data = raw.get_data(picks=picks)  # (n_channels, n_times), a copy
    usable = np.array([n not in prior for n in names])
    scale = float(np.max(np.abs(data[usable]))) if usable.any() else 1.0
    run = _longest_flat_run(data, 20.0 * np.finfo(float).eps * max(scale, 1e-300))
    q75, q25 = np.percentile(data, [75, 25], axis=1)
    amplitude = 0.7413 * (q75 - q25)  # robust SD (V)
    median_amp = float(np.median(amplitude[usable])) if usable.any() else 0.0
    flat = (run > flatline_s * sfreq) | (amplitude < _FLAT_ABS_V)
    flat |= amplitude < flat_ratio * median_amp
    by["flat"] = [n for n, f, u in zip(names, flat, usable, strict=True) if f and u]
    del data

    # deviation and line-noise criteria: pyprep (its flat/NaN test runs on construction; it
    # copies the recording and leaves out the channels in info["bads"], set here for the call)
    if len(prior) + len(by["flat"]) > len(names) - 4:
        raise _fail(
            f"bad_channels: {len(prior) + len(by['flat'])} of {len(names)} channels are flat or "
            "already bad; too few are left to judge the others"
        )
    original_bads = list(raw.info["bads"])
    raw.info["bads"] = _names(raw, original_bads + by["flat"])
    try:
        noisy = NoisyChannels(raw, do_detrend=False, random_state=random_state, ransac=False)
    finally:
        raw.info["bads"] = original_bads
    by["flat"] = _names(raw, by["flat"] + noisy.bad_by_flat + noisy.bad_by_nan)
    noisy.find_bad_by_hfnoise(HF_zscore_threshold=line_noise_sd)
    by["line_noise"] = _names(raw, noisy.bad_by_hf_noise)
    usable_names = list(noisy.ch_names_new)
    eeg = np.asarray(noisy.EEGData)
    del noisy

    # deviation: pyprep's robust amplitude z-score, above deviation_highpass_hz
    above = mne.filter.filter_data(eeg, sfreq, deviation_highpass_hz, None, verbose=False)
    z = _robust_amplitude_z(above)
    del above
    by["deviation"] = _names(
        raw, [n for n, zz in zip(usable_names, z, strict=True) if zz > deviation_sd]
    )

    # correlation criterion: RANSAC (pyprep) in the given band, positions about the sphere centre
    excluded = set(by["flat"] + by["deviation"] + by["line_noise"])
    origin = _sphere_origin(raw.info)
    pos = np.array([raw.info["chs"][raw.ch_names.index(n)]["loc"][:3] for n in usable_names])
    pos -= origin
    banded = mne.filter.filter_data(
        eeg, sfreq, band[0] if band[0] > 0 else None, band[1], verbose=False
    )
    # the band-limited data need no more than 2.5 x the band's upper edge: decimate (speed)
    q = max(1, int(sfreq // (2.5 * band[1])))
    banded = banded[:, ::q]
    try:
        with _single_thread():  # many small products: threads only contend
            ransac_bad, _ = find_bad_by_ransac(
                banded,
                sfreq / q,
                np.asarray(usable_names),
                pos,
                sorted(excluded),
                n_samples=ransac_samples,
                sample_prop=ransac_fraction,
                corr_thresh=correlation,
                frac_bad=correlation_max_bad,
                corr_window_secs=correlation_window_s,
                random_state=random_state,
            )
    except OSError as exc:  # pyprep's "too few channels" / "too many noisy channels"
        raise _fail(f"bad_channels: the correlation criterion cannot run: {exc}") from None
    del banded
    by["correlation"] = _names(raw, ransac_bad)

    # bridges among the channels that are still good
    by["bridged"] = []
    pairs: list[list[str]] = []
    bad_so_far = set(prior) | {c for key in by for c in by[key]}
    if bridged:
        from mne.preprocessing import compute_bridged_electrodes

        original_bads = list(raw.info["bads"])
        raw.info["bads"] = _names(raw, original_bads + sorted(bad_so_far))
        try:  # it copies the recording and leaves out the channels in info["bads"]
            bridged_idx, _ = compute_bridged_electrodes(raw, verbose=False)
        finally:
            raw.info["bads"] = original_bads
        found = [(raw.ch_names[i], raw.ch_names[j]) for i, j in bridged_idx]
        if found:
            good_names = [n for n in usable_names if n not in bad_so_far]
            index = {n: k for k, n in enumerate(usable_names)}
            low = mne.filter.filter_data(eeg, sfreq, 1.0, 45.0, verbose=False)
            for a, b in found:
                if a in by["bridged"] or b in by["bridged"]:
                    continue  # chains: one member already marked
                sources = [index[n] for n in good_names if n not in (a, b)]
                corr = _spline_prediction_corr(low, pos, [index[a], index[b]], sources)
                mark, keep = (a, b) if corr[0] < corr[1] else (b, a)
                by["bridged"].append(mark)
                pairs.append([mark, keep])
            del low
        by["bridged"] = _names(raw, by["bridged"])
    del eeg

    bads = _names(raw, [c for key in by for c in by[key]])
    raw.info["bads"] = _names(raw, list(raw.info["bads"]) + bads)
    findings = {
        "bad_channels": bads,
        "by_criterion": by,
        "bridged_pairs": pairs,
        "n_good": len(names) - len(bads),
    }
    logger.info("bad_channels: %s", bads or "none")
    return raw, findings


# --------------------------------------------------------------------------- 5. ASR


def _window_rms(data: np.ndarray, n: int, step: int) -> tuple[np.ndarray, np.ndarray]:
    """RMS of each row in windows of ``n`` samples every ``step``; also the window starts."""
    starts = np.arange(0, data.shape[1] - n + 1, step)
    csum = np.zeros((data.shape[0], data.shape[1] + 1))
    np.cumsum(data**2, axis=1, out=csum[:, 1:])
    return np.sqrt((csum[:, starts + n] - csum[:, starts]) / n), starts


def _unrepaired(
    cleaned: np.ndarray,
    original: np.ndarray,
    calibration: np.ndarray,
    sfreq: float,
    window_s: float,
    criterion: float,
    tolerance_sd: float,
) -> np.ndarray:
    """Samples in windows where more than ``criterion`` of the channels' RMS after repair is
    above ``tolerance_sd`` robust SD of the calibration windows' RMS (66 % window overlap).
    """
    n = max(2, int(round(window_s * sfreq)))
    step = max(1, int(round(n * (1 - 0.66))))
    rms, starts = _window_rms(cleaned, n, step)
    ref, ref_starts = _window_rms(original, n, step)
    inside = np.array([calibration[s : s + n].all() for s in ref_starts], dtype=bool)
    if inside.sum() < 10:
        inside = np.ones(ref_starts.size, dtype=bool)
    ref = ref[:, inside]
    mu = np.median(ref, axis=1, keepdims=True)
    sig = 1.4826 * np.median(np.abs(ref - mu), axis=1, keepdims=True) + 1e-12
    frac_bad = np.mean((rms - mu) / sig > tolerance_sd, axis=0)
    mask = np.zeros(cleaned.shape[1], dtype=bool)
    for s in starts[frac_bad > criterion]:
        mask[s : s + n] = True
    return mask


def repair_bursts_asr(
    raw: mne.io.BaseRaw,
    *,
    cutoff: float = 30.0,
    method: str = "euclid",
    window_s: float = 0.5,
    step_s: float = 0.125,
    calibration_max_bad: float = 0.075,
    window_criterion: float = 0.25,
    window_tolerance_sd: float = 7.0,
) -> tuple[mne.io.BaseRaw, dict]:
    """Repair high-variance bursts with Artifact Subspace Reconstruction (meegkit's ASR).

    clean_rawdata's BurstCriterion is the ``cutoff``: the number of standard deviations of the
    clean calibration data's component RMS above which a component of a window is treated as
    artifact and reconstructed from the rest. Its scripted default (``clean_artifacts``) is 5,
    aggressive; the GUI (``pop_clean_rawdata``) proposes 20; the ASR evaluation of Chang et al.
    (2020, IEEE TBME) recommends 20-30 so that brain activity is not distorted. The default
    here is 30, the conservative end of that range, because this task is gaze-heavy (more than
    one saccade a second). On simulated recordings, cutoff 5 repaired 70-95 % of the time and
    halved the P3 at Pz; in paired simulations (the same recording with and without the P3,
    eight seeds) 20 repaired 12-49 % of the time (ocular activity) and kept 81-95 % of the P3,
    30 repaired 2-28 % and kept 84-100 % (92-100 % after ICA). Pops and muscle bursts are still
    repaired at 30; ocular activity is left to ICA.

    Calibration follows clean_rawdata: the windows of the recording itself in which at most
    ``calibration_max_bad`` of the channels are beyond [-3.5, 5] SD (``ASR.fit``). The
    reconstruction follows ``asr_process``: at every ``step_s`` the covariance of the
    (Yule-Walker-shaped) data in a ``window_s`` window centred on that point decides which
    components exceed the thresholds; the reconstruction matrix is blended (raised cosine)
    between update points. Windows the reconstruction cannot repair -- clean_rawdata's
    WindowCriterion: more than ``window_criterion`` of the channels whose RMS after repair is
    still more than ``window_tolerance_sd`` robust SD (median, MAD) above their RMS in the
    calibration windows -- become ``BAD_ASR`` annotations (the data there are kept; epoching
    with ``reject_by_annotation`` drops them).
    Channels in ``raw.info["bads"]`` are neither used nor changed.

    Parameters
    ----------
    raw : mne.io.Raw
        Preloaded, high-passed recording; repaired in place.
    cutoff : float
        Burst criterion (SD), > 0.
    method : {"euclid", "riemann"}
        Covariance geometry of meegkit's ASR (``"euclid"`` is clean_rawdata's).
    window_s : float
        Window (s) of the covariance statistics; at least 1.5 channels/sfreq.
    step_s : float
        Interval (s) between updates of the reconstruction matrix.
    calibration_max_bad : float
        Fraction of channels that may be off in a calibration window, in (0, 1).
    window_criterion : float
        Fraction of channels still bad after repair that rejects a window, in (0, 1].
    window_tolerance_sd : float
        SD above the clean RMS for a channel to count as bad in a repaired window.

    Returns
    -------
    raw : mne.io.Raw
        The repaired recording with ``BAD_ASR`` annotations.
    findings : dict
        ``repaired_s`` (time in which any component was reconstructed), ``rejected_s`` (time
        annotated ``BAD_ASR``), ``n_rejected_segments``, ``calibration_s``, ``cutoff``.
    """
    from meegkit.asr import ASR, asr_process
    from meegkit.utils.asr import yulewalk_filter

    _check_raw(raw, "asr", min_good=4)
    sfreq = raw.info["sfreq"]
    good = _eeg_picks(raw, exclude="bads")
    n_ch = good.size
    cutoff = _check_number("asr.cutoff", cutoff, low=0.0, low_open=True, hint=" (SD)")
    method = _check_choice("asr.method", method, ("euclid", "riemann"))
    min_window = max(1.5 * n_ch / sfreq, 2.0 / sfreq)
    window_s = _check_number(
        "asr.window_s",
        window_s,
        low=min_window,
        high=10.0,
        hint=f" (s, at least 1.5 x channels / sfreq = {min_window:.3f} s)",
    )
    step_s = _check_number(
        "asr.step_s", step_s, low=1.0 / sfreq, high=window_s, hint=" (s, at most asr.window_s)"
    )
    calibration_max_bad = _check_number(
        "asr.calibration_max_bad",
        calibration_max_bad,
        low=0.0,
        high=1.0,
        low_open=True,
        high_open=True,
    )
    window_criterion = _check_number(
        "asr.window_criterion", window_criterion, low=0.0, high=1.0, low_open=True
    )
    window_tolerance_sd = _check_number(
        "asr.window_tolerance_sd", window_tolerance_sd, low=0.0, low_open=True, hint=" (SD)"
    )

    data_uv = raw.get_data(picks=good) * 1e6  # meegkit's tolerances assume microvolts
    n_times = data_uv.shape[1]
    asr = ASR(
        sfreq=sfreq,
        cutoff=cutoff,
        method=method,
        win_len=window_s,
        max_bad_chans=calibration_max_bad,
    )
    try:
        _, calib_mask = asr.fit(data_uv)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise _fail(
            f"asr: calibration failed ({exc}); the recording has too little clean data"
        ) from None
    calibration_s = float(np.sum(calib_mask) / sfreq)
    state = dict(asr.state_)
    filtered, _ = yulewalk_filter(data_uv, sfreq, ab=asr.ab_)

    half = int(round(window_s * sfreq / 2.0))
    step = max(1, int(round(step_s * sfreq)))
    cleaned = np.empty_like(data_uv)
    eye = np.eye(n_ch)
    repaired = np.zeros(n_times, dtype=bool)
    last, last_trivial = 0, True
    with _single_thread():  # thousands of 64 x 64 decompositions: threads only contend
        for update in [*range(step, n_times, step), n_times]:
            lo, hi = max(0, update - half), min(n_times, update + half)
            seg = filtered[:, lo:hi]
            cov = seg @ seg.T / seg.shape[1]
            out, state = asr_process(data_uv[:, last:update], None, state, cov=cov, method=method)
            cleaned[:, last:update] = out
            trivial = np.array_equal(state["R"], eye)
            if not (trivial and last_trivial):
                repaired[last:update] = True
            last, last_trivial = update, trivial
    del filtered

    # windows the reconstruction could not repair (clean_rawdata's window criterion), with the
    # clean RMS distribution of each channel taken from the calibration windows
    rejected = _unrepaired(
        cleaned,
        data_uv,
        np.asarray(calib_mask).ravel(),
        sfreq,
        window_s,
        window_criterion,
        window_tolerance_sd,
    )
    del data_uv
    cleaned *= 1e-6  # back to volts
    raw.apply_function(lambda _, out=cleaned: out, picks=good, channel_wise=False)
    del cleaned

    edges = np.flatnonzero(np.diff(np.concatenate(([0], rejected.astype(np.int8), [0]))))
    starts, stops = edges[::2], edges[1::2]
    if starts.size:
        annotations = mne.Annotations(
            onset=raw.first_time + starts / sfreq,
            duration=(stops - starts) / sfreq,
            description=["BAD_ASR"] * starts.size,
            orig_time=raw.annotations.orig_time,
        )
        raw.set_annotations(raw.annotations + annotations)
    findings = {
        "cutoff": cutoff,
        "repaired_s": round(float(repaired.sum() / sfreq), 3),
        "rejected_s": round(float(rejected.sum() / sfreq), 3),
        "n_rejected_segments": int(starts.size),
        "calibration_s": round(calibration_s, 3),
    }
    logger.info(
        "asr: cutoff %g SD, repaired %.1f s, rejected %.1f s in %d segments",
        cutoff,
        findings["repaired_s"],
        findings["rejected_s"],
        starts.size,
    )
    return raw, findings


# --------------------------------------------------------------------------- 6. interpolate


def interpolate_and_reference(
    raw: mne.io.BaseRaw, *, reset_bads: bool = True
) -> tuple[mne.io.BaseRaw, dict]:
    """Spherical-spline interpolation of the bad channels, then the average reference.

    Parameters
    ----------
    raw : mne.io.Raw
        Preloaded recording with montage positions and ``info["bads"]``; changed in place.
    reset_bads : bool
        Clear ``info["bads"]`` after interpolation (otherwise they stay marked and are left
        out of the average).

    Returns
    -------
    raw : mne.io.Raw
        The interpolated, average-referenced recording.
    findings : dict
        ``interpolated`` (channels), ``rank`` (EEG channels - interpolated - 1, the rank ICA
        can use), ``reference``.
    """
    picks = _check_raw(raw, "interpolate", positions=True, min_good=4)
    if not isinstance(reset_bads, bool):
        raise _fail(f"interpolate.reset_bads={reset_bads!r} must be true or false")
    bads = _names(raw, [b for b in raw.info["bads"] if raw.ch_names.index(b) in set(picks)])
    if len(bads) > 0.5 * picks.size:
        raise _fail(
            f"interpolate: {len(bads)} of {picks.size} EEG channels are bad; more than half "
            "cannot be interpolated reliably (loosen the bad_channels criteria or drop the "
            "recording)"
        )
    if bads:
        raw.interpolate_bads(reset_bads=reset_bads, mode="accurate", origin="auto", verbose=False)
    raw.set_eeg_reference("average", projection=False, verbose=False)
    rank = int(picks.size - len(bads) - 1)
    logger.info("interpolate: %s; average reference (rank %d)", bads or "none", rank)
    return raw, {"interpolated": bads, "rank": rank, "reference": "average"}


# --------------------------------------------------------------------------- 7. ICA


def _data_rank(raw: mne.io.BaseRaw, picks: np.ndarray, decim: int) -> int:
    """Numerical rank of the EEG data (eigenvalues above 1e-10 of the largest)."""
    data = raw._data[picks, ::decim]  # a strided view: no copy of the recording
    cov = data @ data.T / data.shape[1]
    eig = np.linalg.eigvalsh(cov)
    return int(np.sum(eig > eig[-1] * 1e-10))


def _check_ica_highpass(raw: mne.io.BaseRaw, highpass_hz: float) -> float:
    """``ica.highpass_hz`` checked against the recording: in (0, min(Nyquist, 100)) Hz."""
    return _check_number(
        "ica.highpass_hz", highpass_hz, low=0.0, low_open=True,
        high=min(raw.info["sfreq"] / 2.0, 100.0), high_open=True, hint=" (Hz)",
    )  # fmt: skip


def _ica_copy(raw: mne.io.BaseRaw, highpass_hz: float) -> mne.io.BaseRaw:
    """The copy ICA is fitted and labelled on: high-passed at ``highpass_hz``, 100 Hz low-pass
    where the data extend above it (ICLabel's 1-100 Hz), average reference.
    """
    copy_ = raw.copy().pick("eeg", exclude=())
    h_freq = None
    if copy_.info["lowpass"] is not None and copy_.info["lowpass"] > 100.0:
        h_freq = 100.0 if copy_.info["sfreq"] / 2.0 > 100.0 else None
    copy_.filter(
        highpass_hz, h_freq, method="fir", phase="zero", fir_design="firwin", verbose=False
    )
    if not copy_.info["custom_ref_applied"]:
        copy_.set_eeg_reference("average", projection=False, verbose=False)
    return copy_


def fit_ica(
    raw: mne.io.BaseRaw,
    *,
    method: str = "picard",
    extended: bool = True,
    ortho: bool = False,
    n_components: int | float = 7,
    highpass_hz: float = 1.0,
    decim: int = 3,
    max_iter: int = 500,
    random_state: int = 97,
) -> tuple[mne.preprocessing.ICA, dict]:
    """Fit ICA on a high-passed (and decimated) copy of the recording.

    Picard with ``extended=True, ortho=False`` converges to the extended-infomax solution
    (ICLabel's training decompositions); the study used AMICA. The copy is high-passed at
    ``highpass_hz`` (1 Hz: slow drifts make ICA unstable) and the fit uses every ``decim``-th
    sample (ICA needs the spatial statistics, not the spectrum; 360 s at 250 Hz with decim 3
    leave 30 000 samples, 600 per squared component for 7 components). ``BAD_*`` annotated
    spans are left out. The number of components is capped at the data's rank, which
    interpolation and the average reference reduce (64 channels, k interpolated: 63 - k); the
    PCA dimensions beyond ``n_components`` are kept unchanged by :func:`apply_ica`.

    Why 7 components: the removal rule (brain probability < 0.5 OR dipole residual variance
    > 0.15) removes every component that is not a clean dipolar brain source. The simulated
    background is Gaussian activity of ~300 dipoles, which no ICA can unmix: every component
    beyond the ocular and alpha ones is an arbitrary, non-dipolar mixture (residual variance
    0.2-0.7), and each one removed takes part of the P3 with it. In paired simulations the
    fraction of the P3 kept at Pz was 0.92-1.04 with 7 components (blinks at Fp1 reduced to
    3-6 %), 0.61-1.06 with 8, 0.18-0.95 with 10 and 0.41-0.74 with 15 (about 0.3-0.4 with 30
    on whole datasets); with 4 the ocular components absorb part of the P3. On real recordings
    with dipolar brain components (the study's AMICA at full rank) raise ``n_components``.

    Parameters
    ----------
    raw : mne.io.Raw
        Preloaded, interpolated, average-referenced recording (0.5 Hz data); not changed.
    method : {"picard", "infomax", "fastica"}
        ICA algorithm.
    extended : bool
        Extended (sub- and super-Gaussian) density, for picard and infomax.
    ortho : bool
        Picard's orthogonality constraint (False for the infomax solution).
    n_components : int or float
        Components (int, capped at the rank) or fraction of variance (float in (0, 1)).
    highpass_hz : float
        High-pass (Hz) of the copy ICA is fitted on.
    decim : int
        Use every ``decim``-th sample for fitting.
    max_iter : int
        Iteration limit.
    random_state : int
        Seed of the ICA's initialisation.

    Returns
    -------
    ica : mne.preprocessing.ICA
        The fitted decomposition.
    findings : dict
        ``n_components``, ``rank``, ``n_samples`` (used for fitting), ``n_iter``, ``method``,
        ``decim``, ``highpass_hz``.
    """
    _check_raw(raw, "ica", positions=True, min_good=4)
    method = _check_choice("ica.method", method, ("picard", "infomax", "fastica"))
    for name, value in (("ica.extended", extended), ("ica.ortho", ortho)):
        if not isinstance(value, bool):
            raise _fail(f"{name}={value!r} must be true or false")
    highpass_hz = _check_ica_highpass(raw, highpass_hz)
    decim = _check_number("ica.decim", decim, low=1, integer=True)
    max_iter = _check_number("ica.max_iter", max_iter, low=1, integer=True)
    random_state = _check_number("ica.random_state", random_state, low=0, integer=True)
    if isinstance(n_components, float) and not float(n_components).is_integer():
        n_components = _check_number(
            "ica.n_components",
            n_components,
            low=0.0,
            high=1.0,
            low_open=True,
            high_open=True,
            hint=" (a fraction of variance, or a number of components)",
        )
    else:
        n_components = _check_number("ica.n_components", n_components, low=2, integer=True)
    if raw.info["bads"]:
        logger.warning("ica: channels %s are still marked bad and are left out", raw.info["bads"])
    good = _eeg_picks(raw, exclude="bads")
    rank = _data_rank(raw, good, max(decim, 1))
    if isinstance(n_components, int):
        n_components = min(n_components, rank)
    fit_data = _ica_copy(raw, highpass_hz)
    n_fit = int(np.ceil(raw.n_times / decim))
    if isinstance(n_components, int) and n_fit < 5 * n_components**2:
        logger.warning(
            "ica: %d samples for %d components (fewer than 5 per squared component); the "
            "decomposition may be unstable: lower ica.decim or ica.n_components",
            n_fit,
            n_components,
        )
    fit_params: dict[str, Any] = {}
    if method == "picard":
        fit_params = {"extended": extended, "ortho": ortho}
    elif method == "infomax":
        fit_params = {"extended": extended}
    ica = mne.preprocessing.ICA(
        n_components=n_components,
        method=method,
        fit_params=fit_params,
        max_iter=max_iter,
        random_state=random_state,
        verbose=False,
    )
    ica.fit(
        fit_data,
        picks=_eeg_picks(fit_data, exclude="bads"),
        decim=decim,
        reject_by_annotation=True,
        verbose=False,
    )
    del fit_data
    findings = {
        "method": method,
        "extended": extended,
        "ortho": ortho,
        "n_components": int(ica.n_components_),
        "rank": rank,
        "n_samples": int(ica.n_samples_),
        "n_iter": int(getattr(ica, "n_iter_", 0) or 0),
        "decim": decim,
        "highpass_hz": highpass_hz,
        "random_state": random_state,
    }
    logger.info(
        "ica: %s, %d components (rank %d) from %d samples, %d iterations",
        method,
        findings["n_components"],
        rank,
        findings["n_samples"],
        findings["n_iter"],
    )
    return ica, findings


def label_components(
    raw: mne.io.BaseRaw,
    ica: mne.preprocessing.ICA,
    *,
    brain_threshold: float = 0.5,
    highpass_hz: float = 1.0,
    torch_threads: int = 1,
) -> tuple[mne.preprocessing.ICA, dict]:
    """Classify the components with ICLabel (mne-icalabel) and flag those unlikely brain.

    ICLabel expects an extended-infomax decomposition of average-referenced data filtered at
    1-100 Hz (mne-icalabel warns otherwise): the components are labelled on the copy the ICA
    was fitted on (:func:`fit_ica`: high-passed at ``highpass_hz``, low-passed at 100 Hz where
    needed, average reference), and :func:`fit_ica` fits picard with ``extended=True,
    ortho=False``.

    Parameters
    ----------
    raw : mne.io.Raw
        The recording the ICA was fitted on (0.5 Hz data; the copy is made here); not changed.
    ica : mne.preprocessing.ICA
        Fitted decomposition; ``ica.labels_`` and ``ica.labels_scores_`` are filled in.
    brain_threshold : float
        Components whose brain probability is below this are flagged, in [0, 1].
    highpass_hz : float
        High-pass (Hz) of the labelling copy; the same as :func:`fit_ica`'s.
    torch_threads : int
        Threads torch may use for the network (1 is fastest for this small network); the
        previous setting is restored afterwards.

    Returns
    -------
    ica : mne.preprocessing.ICA
        The decomposition with labels.
    findings : dict
        ``components``: one dict per component (``component``, ``label``, ``probability`` of
        that label, ``brain_probability``); ``below_brain_threshold`` (component indices).
    """
    from mne_icalabel import label_components as icalabel

    _check_raw(raw, "ica", positions=True)
    brain_threshold = _check_number("ica.brain_threshold", brain_threshold, low=0.0, high=1.0)
    highpass_hz = _check_ica_highpass(raw, highpass_hz)
    torch_threads = _check_number("ica.torch_threads", torch_threads, low=1, integer=True)
    if ica.current_fit == "unfitted":
        raise _fail("ica: the ICA is not fitted; run fit_ica first")
    data = _ica_copy(raw, highpass_hz)
    try:
        import torch
    except ImportError:  # mne-icalabel falls back to onnxruntime
        torch = None
    previous = torch.get_num_threads() if torch is not None else None
    try:
        if torch is not None:
            torch.set_num_threads(torch_threads)
        icalabel(data, ica, method="iclabel")
    finally:
        if torch is not None and previous is not None:
            torch.set_num_threads(previous)
    del data
    scores = np.asarray(ica.labels_scores_)
    components = []
    for k, row in enumerate(scores):
        best = int(np.argmax(row))
        components.append(
            {
                "component": k,
                "label": ICLABEL_CLASSES[best],
                "probability": round(float(row[best]), 4),
                "brain_probability": round(float(row[0]), 4),
            }
        )
    flagged = [c["component"] for c in components if c["brain_probability"] < brain_threshold]
    logger.info(
        "ica: %d of %d components below brain probability %g",
        len(flagged),
        len(components),
        brain_threshold,
    )
    return ica, {
        "components": components,
        "below_brain_threshold": flagged,
        "brain_threshold": brain_threshold,
    }


def fit_component_dipoles(
    raw: mne.io.BaseRaw, ica: mne.preprocessing.ICA, *, rv_threshold: float = 0.15
) -> tuple[mne.preprocessing.ICA, dict]:
    """Fit one equivalent dipole to each component's topography (sphere model, no MRI).

    The component maps (``ica.get_components()``) are fitted as the time points of an
    :class:`mne.Evoked` with :func:`mne.fit_dipole` in a sphere model fitted to the montage
    (``mne.make_sphere_model("auto", "auto", info)``) and an ad-hoc noise covariance (equal
    weights for all channels, as DIPFIT's residual variance). The residual variance is
    ``1 - GOF``.

    Parameters
    ----------
    raw : mne.io.Raw
        The recording (for its montage); not changed.
    ica : mne.preprocessing.ICA
        Fitted decomposition.
    rv_threshold : float
        Components whose residual variance exceeds this are flagged, in (0, 1].

    Returns
    -------
    ica : mne.preprocessing.ICA
        The decomposition (unchanged).
    findings : dict
        ``residual_variance`` (per component), ``above_rv_threshold`` (indices),
        ``positions_m`` (per component, head frame), ``rv_threshold``.
    """
    _check_raw(raw, "ica", positions=True)
    rv_threshold = _check_number("ica.rv_threshold", rv_threshold, low=0.0, high=1.0, low_open=True)
    if ica.current_fit == "unfitted":
        raise _fail("ica: the ICA is not fitted; run fit_ica first")
    info = mne.pick_info(raw.info, [raw.ch_names.index(c) for c in ica.ch_names])
    with info._unlock():
        info["bads"] = []
        info["projs"] = []
    evoked = mne.EvokedArray(ica.get_components(), info, tmin=0.0, verbose=False)
    evoked.set_eeg_reference("average", projection=True, verbose=False)
    sphere = mne.make_sphere_model("auto", "auto", info, verbose=False)
    cov = mne.make_ad_hoc_cov(info, verbose=False)
    dipoles, _ = mne.fit_dipole(evoked, cov, sphere, n_jobs=1, verbose=False)
    rv = np.clip(1.0 - dipoles.gof / 100.0, 0.0, 1.0)
    flagged = [int(k) for k in np.flatnonzero(rv > rv_threshold)]
    logger.info(
        "ica: %d of %d components above residual variance %g", len(flagged), rv.size, rv_threshold
    )
    return ica, {
        "residual_variance": [round(float(v), 4) for v in rv],
        "above_rv_threshold": flagged,
        "positions_m": [[round(float(x), 4) for x in p] for p in dipoles.pos],
        "rv_threshold": rv_threshold,
    }


def select_components(labels: Mapping, dipoles: Mapping) -> tuple[list[int], list[dict]]:
    """Components to remove: brain probability below threshold OR residual variance above.

    Parameters
    ----------
    labels : dict
        Findings of :func:`label_components`.
    dipoles : dict
        Findings of :func:`fit_component_dipoles`.

    Returns
    -------
    exclude : list of int
        Component indices to remove.
    removed : list of dict
        One dict per removed component: ``component``, ``label`` (ICLabel class),
        ``probability`` (of that class), ``brain_probability``, ``residual_variance``,
        ``reasons``.
    """
    rv = dipoles["residual_variance"]
    low_brain = set(labels["below_brain_threshold"])
    high_rv = set(dipoles["above_rv_threshold"])
    removed = []
    for comp in labels["components"]:
        k = comp["component"]
        reasons = []
        if k in low_brain:
            reasons.append(f"brain probability < {labels['brain_threshold']:g}")
        if k in high_rv:
            reasons.append(f"residual variance > {dipoles['rv_threshold']:g}")
        if reasons:
            removed.append({**comp, "residual_variance": rv[k], "reasons": reasons})
    return [c["component"] for c in removed], removed


def apply_ica(
    raw: mne.io.BaseRaw, ica: mne.preprocessing.ICA, *, exclude: Iterable[int]
) -> tuple[mne.io.BaseRaw, dict]:
    """Remove components from the (0.5 Hz) recording; the others and the PCA rest stay.

    Parameters
    ----------
    raw : mne.io.Raw
        Preloaded recording with the channels the ICA was fitted on; cleaned in place.
    ica : mne.preprocessing.ICA
        Fitted decomposition; ``ica.exclude`` is set to ``exclude``.
    exclude : sequence of int
        Components to remove.

    Returns
    -------
    raw : mne.io.Raw
        The cleaned recording.
    findings : dict
        ``excluded`` (indices), ``n_excluded``, ``n_kept``.
    """
    _check_raw(raw, "ica")
    if ica.current_fit == "unfitted":
        raise _fail("ica: the ICA is not fitted; run fit_ica first")
    exclude = sorted({int(k) for k in exclude})
    if any(k < 0 or k >= ica.n_components_ for k in exclude):
        raise _fail(f"ica.exclude={exclude} names components outside 0..{ica.n_components_ - 1}")
    missing = [c for c in ica.ch_names if c not in raw.ch_names]
    if missing:
        raise _fail(f"ica: the recording lacks the ICA's channels {', '.join(missing[:5])}")
    ica.exclude = list(exclude)
    ica.apply(raw, exclude=exclude, verbose=False)
    logger.info("ica: removed %d of %d components", len(exclude), ica.n_components_)
    return raw, {
        "excluded": exclude,
        "n_excluded": len(exclude),
        "n_kept": int(ica.n_components_ - len(exclude)),
    }


# --------------------------------------------------------------------------- run them all


def _peak_rss_reset() -> bool:
    """Reset the kernel's peak-RSS mark of this process (Linux); False where unsupported."""
    try:
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
        return True
    except OSError:
        return False


def _peak_rss_mb() -> float:
    """Peak resident set size (MB): VmHWM (Linux), else ru_maxrss."""
    try:
        with open("/proc/self/status") as handle:
            for line in handle:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return maxrss / (1024.0 * 1024.0) if sys.platform == "darwin" else maxrss / 1024.0


def merge_config(config: Mapping | None) -> dict[str, dict[str, Any]]:
    """:data:`DEFAULTS` overridden by ``config`` (``{stage: {param: value}}``).

    Raises ValueError (:class:`analysis.config.ConfigError`) for an unknown stage or parameter.
    """
    from .config import merge_sections

    return merge_sections(DEFAULTS, config, "config")


def _ica_stage(
    raw: mne.io.BaseRaw, params: Mapping, keep: dict | None = None
) -> tuple[mne.io.BaseRaw, dict]:
    fit_keys = (
        "method",
        "extended",
        "ortho",
        "n_components",
        "highpass_hz",
        "decim",
        "max_iter",
        "random_state",
    )
    ica, fit = fit_ica(raw, **{k: params[k] for k in fit_keys})
    ica, labels = label_components(
        raw,
        ica,
        brain_threshold=params["brain_threshold"],
        highpass_hz=params["highpass_hz"],
        torch_threads=params["torch_threads"],
    )
    ica, dipoles = fit_component_dipoles(raw, ica, rv_threshold=params["rv_threshold"])
    exclude, removed = select_components(labels, dipoles)
    raw, applied = apply_ica(raw, ica, exclude=exclude)
    if keep is not None:
        keep["ica"] = ica
    components = [
        {**comp, "residual_variance": dipoles["residual_variance"][comp["component"]]}
        for comp in labels["components"]
    ]
    findings = {
        **fit,
        "brain_threshold": labels["brain_threshold"],
        "rv_threshold": dipoles["rv_threshold"],
        "components": components,
        "removed": removed,
        **applied,
    }
    return raw, findings


def run_stages(
    raw: mne.io.BaseRaw,
    config: Mapping | None = None,
    *,
    callback: Callable[[str, dict], None] | None = None,
    keep: dict | None = None,
) -> tuple[mne.io.BaseRaw, dict[str, dict]]:
    """Run every stage in order (filter, resample, line_noise, bad_channels, asr, interpolate,
    ica) on ``raw``, in place.

    Parameters
    ----------
    raw : mne.io.Raw
        Preloaded recording (64 EEG channels with positions, volts).
    config : dict | None
        ``{stage: {parameter: value}}`` overriding :data:`DEFAULTS`; the ``ica`` stage covers
        fitting, labelling, dipole fitting and removal.
    callback : callable | None
        Called as ``callback(stage, findings)`` after each stage (e.g. for progress).
    keep : dict | None
        When given, receives the objects behind the findings: ``keep["ica"]`` is the fitted
        :class:`mne.preprocessing.ICA` with ``exclude`` set (for topographies in a report).

    Returns
    -------
    raw : mne.io.Raw
        The cleaned recording.
    findings : dict
        ``{stage: findings}``; each stage's findings also hold ``seconds`` (wall clock) and
        ``peak_mb``: the process's peak resident set size (MB) during the stage (Linux: the
        kernel's VmHWM, reset before each stage through ``/proc/self/clear_refs``; elsewhere
        ``ru_maxrss``, the peak since the process started). It includes the recording and
        everything else the process holds, not only the stage's own allocations.
    """
    params = merge_config(config)
    _check_raw(raw, "run_stages", positions=True)
    steps: list[tuple[str, Callable[[mne.io.BaseRaw], tuple[mne.io.BaseRaw, dict]]]] = [
        ("filter", lambda r: filter_raw(r, **params["filter"])),
        ("resample", lambda r: resample_raw(r, **params["resample"])),
        ("line_noise", lambda r: remove_line_noise(r, **params["line_noise"])),
        ("bad_channels", lambda r: find_bad_channels(r, **params["bad_channels"])),
        ("asr", lambda r: repair_bursts_asr(r, **params["asr"])),
        ("interpolate", lambda r: interpolate_and_reference(r, **params["interpolate"])),
        ("ica", lambda r: _ica_stage(r, params["ica"], keep)),
    ]
    findings: dict[str, dict] = {}
    for name, step in steps:
        reset = _peak_rss_reset()
        started = time.perf_counter()
        raw, found = step(raw)
        found = dict(found)
        found["seconds"] = round(time.perf_counter() - started, 3)
        found["peak_mb"] = round(_peak_rss_mb(), 1)
        found["peak_mb_method"] = "VmHWM (reset per stage)" if reset else "ru_maxrss (process)"
        findings[name] = found
        logger.info("%s: %.2f s, peak %.0f MB", name, found["seconds"], found["peak_mb"])
        if callback is not None:
            callback(name, found)
    return raw, findings
