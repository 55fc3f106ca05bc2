"""Stages 4 and 6: bad-channel detection (the study: clean_rawdata flatline, channel and line
criteria; here pyprep and MNE) and spherical-spline interpolation with average reference."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any

import mne
import numpy as np

from ..checks import check_number, fail
from .common import FLAT_ABS_V, check_raw, ordered_names, single_thread

logger = logging.getLogger(__name__)

#: The stages' parameters with the study's defaults.
DEFAULTS: dict[str, dict[str, Any]] = {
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
    "interpolate": {"reset_bads": True},
}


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

    picks = check_raw(raw, "bad_channels", positions=True)
    sfreq = raw.info["sfreq"]
    duration = raw.n_times / sfreq
    flatline_s = check_number(
        "bad_channels.flatline_s", flatline_s, low=0.0, low_open=True, hint=" (s)"
    )
    flat_ratio = check_number(
        "bad_channels.flat_ratio", flat_ratio, low=0.0, high=1.0, high_open=True
    )
    correlation = check_number(
        "bad_channels.correlation", correlation, low=0.0, high=1.0, low_open=True, high_open=True
    )
    correlation_max_bad = check_number(
        "bad_channels.correlation_max_bad", correlation_max_bad, low=0.0, high=1.0, high_open=True
    )
    correlation_window_s = check_number(
        "bad_channels.correlation_window_s",
        correlation_window_s,
        low=0.5,
        high=duration / 2,
        hint=f" (s, at most half the {duration:.1f} s recording)",
    )
    band = [float(b) for b in correlation_band_hz]
    if len(band) != 2 or not 0.0 <= band[0] < band[1] < sfreq / 2.0:
        raise fail(
            f"bad_channels.correlation_band_hz={band} must be [low, high] with "
            f"0 <= low < high < {sfreq / 2:g} Hz (Nyquist)"
        )
    ransac_samples = check_number(
        "bad_channels.ransac_samples", ransac_samples, low=3, integer=True
    )
    ransac_fraction = check_number(
        "bad_channels.ransac_fraction",
        ransac_fraction,
        low=0.0,
        high=1.0,
        low_open=True,
        high_open=True,
    )
    line_noise_sd = check_number(
        "bad_channels.line_noise_sd", line_noise_sd, low=0.0, low_open=True
    )
    deviation_sd = check_number("bad_channels.deviation_sd", deviation_sd, low=0.0, low_open=True)
    deviation_highpass_hz = check_number(
        "bad_channels.deviation_highpass_hz",
        deviation_highpass_hz,
        low=0.0,
        low_open=True,
        high=sfreq / 2.0,
        high_open=True,
        hint=" (Hz)",
    )
    if not isinstance(bridged, bool):
        raise fail(f"bad_channels.bridged={bridged!r} must be true or false")
    random_state = check_number("bad_channels.random_state", random_state, low=0, integer=True)

    names = [raw.ch_names[p] for p in picks]
    prior = ordered_names(raw, [b for b in raw.info["bads"] if b in names])
    by: dict[str, list[str]] = {"prior": prior}

    # flat: constant runs (clean_flatlines, 20 eps relative to the data's scale) + relative
    data = raw.get_data(picks=picks)  # (n_channels, n_times), a copy
    usable = np.array([n not in prior for n in names])
    scale = float(np.max(np.abs(data[usable]))) if usable.any() else 1.0
    run = _longest_flat_run(data, 20.0 * np.finfo(float).eps * max(scale, 1e-300))
    q75, q25 = np.percentile(data, [75, 25], axis=1)
    amplitude = 0.7413 * (q75 - q25)  # robust SD (V)
    median_amp = float(np.median(amplitude[usable])) if usable.any() else 0.0
    flat = (run > flatline_s * sfreq) | (amplitude < FLAT_ABS_V)
    flat |= amplitude < flat_ratio * median_amp
    by["flat"] = [n for n, f, u in zip(names, flat, usable, strict=True) if f and u]
    del data

    # deviation and line-noise criteria: pyprep (its flat/NaN test runs on construction; it
    # copies the recording and leaves out the channels in info["bads"], set here for the call)
    if len(prior) + len(by["flat"]) > len(names) - 4:
        raise fail(
            f"bad_channels: {len(prior) + len(by['flat'])} of {len(names)} channels are flat or "
            "already bad; too few are left to judge the others"
        )
    original_bads = list(raw.info["bads"])
    raw.info["bads"] = ordered_names(raw, original_bads + by["flat"])
    try:
        noisy = NoisyChannels(raw, do_detrend=False, random_state=random_state, ransac=False)
    finally:
        raw.info["bads"] = original_bads
    by["flat"] = ordered_names(raw, by["flat"] + noisy.bad_by_flat + noisy.bad_by_nan)
    noisy.find_bad_by_hfnoise(HF_zscore_threshold=line_noise_sd)
    by["line_noise"] = ordered_names(raw, noisy.bad_by_hf_noise)
    usable_names = list(noisy.ch_names_new)
    eeg = np.asarray(noisy.EEGData)
    del noisy

    # deviation: pyprep's robust amplitude z-score, above deviation_highpass_hz
    above = mne.filter.filter_data(eeg, sfreq, deviation_highpass_hz, None, verbose=False)
    z = _robust_amplitude_z(above)
    del above
    by["deviation"] = ordered_names(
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
        with single_thread():  # many small products: threads only contend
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
        raise fail(f"bad_channels: the correlation criterion cannot run: {exc}") from None
    del banded
    by["correlation"] = ordered_names(raw, ransac_bad)

    # bridges among the channels that are still good
    by["bridged"] = []
    pairs: list[list[str]] = []
    bad_so_far = set(prior) | {c for key in by for c in by[key]}
    if bridged:
        from mne.preprocessing import compute_bridged_electrodes

        original_bads = list(raw.info["bads"])
        raw.info["bads"] = ordered_names(raw, original_bads + sorted(bad_so_far))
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
        by["bridged"] = ordered_names(raw, by["bridged"])
    del eeg

    bads = ordered_names(raw, [c for key in by for c in by[key]])
    raw.info["bads"] = ordered_names(raw, list(raw.info["bads"]) + bads)
    findings = {
        "bad_channels": bads,
        "by_criterion": by,
        "bridged_pairs": pairs,
        "n_good": len(names) - len(bads),
    }
    logger.info("bad_channels: %s", bads or "none")
    return raw, findings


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
    picks = check_raw(raw, "interpolate", positions=True, min_good=4)
    if not isinstance(reset_bads, bool):
        raise fail(f"interpolate.reset_bads={reset_bads!r} must be true or false")
    bads = ordered_names(raw, [b for b in raw.info["bads"] if raw.ch_names.index(b) in set(picks)])
    if len(bads) > 0.5 * picks.size:
        raise fail(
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
