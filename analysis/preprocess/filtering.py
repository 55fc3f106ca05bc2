"""Stages 1-2: zero-phase band-pass filter and resampling (the study: 0.5-100 Hz and
1000 -> 250 Hz)."""

from __future__ import annotations

import logging
from typing import Any

import mne

from ..checks import check_number, fail
from .common import check_raw

logger = logging.getLogger(__name__)

#: The stages' parameters with the study's defaults.
DEFAULTS: dict[str, dict[str, Any]] = {
    "filter": {"l_freq": 0.5, "h_freq": 100.0},
    "resample": {"sfreq": 250.0},
}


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
    picks = check_raw(raw, "filter")
    nyquist = raw.info["sfreq"] / 2.0
    l_freq = check_number(
        "filter.l_freq", l_freq, low=0.0, low_open=True, high=nyquist, high_open=True, hint=" (Hz)"
    )
    h_freq = check_number(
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
    check_raw(raw, "resample")
    sfreq_in = float(raw.info["sfreq"])
    sfreq = check_number(
        "resample.sfreq",
        sfreq,
        low=0.0,
        low_open=True,
        high=sfreq_in,
        hint=f" (Hz, at most the current {sfreq_in:g} Hz)",
    )
    if raw.info["lowpass"] is not None and raw.info["lowpass"] > sfreq / 2.0 + 1e-9:
        if raw.info["lowpass"] < sfreq_in / 2.0:  # a low-pass was applied that sfreq breaks
            raise fail(
                f"resample.sfreq={sfreq:g} Hz puts the Nyquist frequency below the "
                f"{raw.info['lowpass']:g} Hz low-pass already applied; use at least "
                f"{2 * raw.info['lowpass']:g} Hz or lower filter.h_freq"
            )
    if sfreq != sfreq_in:
        raw.resample(sfreq, npad="auto", verbose=False)
    logger.info("resample: %g -> %g Hz", sfreq_in, sfreq)
    return raw, {"sfreq_in": sfreq_in, "sfreq": float(raw.info["sfreq"])}
