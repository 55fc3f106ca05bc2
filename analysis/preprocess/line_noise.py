"""Stage 3: line noise (the study: CleanLine, multitaper regression at the mains frequency)."""

from __future__ import annotations

import logging
from collections.abc import Iterable
from typing import Any

import mne
import numpy as np

from ..checks import check_choice, check_number, fail
from .common import check_raw, ordered_names

logger = logging.getLogger(__name__)

#: The stage's parameters with the study's defaults.
DEFAULTS: dict[str, dict[str, Any]] = {
    "line_noise": {
        "freqs": [50.0],
        "harmonics": 2,
        "method": "spectrum_fit",
        "window_s": 4.0,
        "bandwidth_hz": 2.0,
        "p_value": 0.01,
        "flag_sd": 4.0,
    },
}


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
    picks = check_raw(raw, "line_noise")
    freqs = [freqs] if isinstance(freqs, int | float) else list(freqs)
    if not freqs:
        raise fail("line_noise.freqs=[] must name at least one line frequency (Hz)")
    nyquist = raw.info["sfreq"] / 2.0
    for freq in freqs:
        check_number(
            "line_noise.freqs",
            freq,
            low=0.0,
            low_open=True,
            high=nyquist,
            high_open=True,
            hint=f" (Hz, below Nyquist {nyquist:g} Hz)",
        )
    harmonics = check_number("line_noise.harmonics", harmonics, low=1, integer=True)
    method = check_choice("line_noise.method", method, ("spectrum_fit", "fir"))
    window_s = check_number(
        "line_noise.window_s", window_s, low=0.5, high=raw.n_times / raw.info["sfreq"], hint=" (s)"
    )
    bandwidth_hz = check_number(
        "line_noise.bandwidth_hz", bandwidth_hz, low=0.0, low_open=True, high=10.0, hint=" (Hz)"
    )
    p_value = check_number(
        "line_noise.p_value", p_value, low=0.0, high=1.0, low_open=True, high_open=True
    )
    flag_sd = check_number("line_noise.flag_sd", flag_sd, low=0.0)

    targets = sorted({round(f * k, 6) for f in freqs for k in range(1, harmonics + 1)})
    removed = [f for f in targets if f < nyquist - 1.0]
    skipped = [f for f in targets if f not in removed]
    if not removed:
        raise fail(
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
        raw.info["bads"] = ordered_names(raw, list(raw.info["bads"]) + list(flagged))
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
