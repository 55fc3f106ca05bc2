"""What every preprocessing stage shares: the input check of a recording, EEG picks,
channel-name lists and a one-thread BLAS context."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import mne
import numpy as np

from ..checks import fail

#: Shortest recording (s) any stage accepts.
MIN_DURATION_S = 10.0
#: A channel whose robust amplitude is below this (V) is flat whatever the other channels do.
FLAT_ABS_V = 1e-15


def eeg_picks(raw: mne.io.BaseRaw, *, exclude: str | list = ()) -> np.ndarray:
    return mne.pick_types(raw.info, eeg=True, exclude=exclude)


def check_raw(raw: Any, stage: str, *, positions: bool = False, min_good: int = 1) -> np.ndarray:
    """Validate the recording a stage receives; return the EEG picks (bads included).

    Raises ValueError for: not a preloaded Raw, no EEG channels, fewer than
    ``MIN_DURATION_S`` seconds, non-finite samples, all channels flat, and (``positions``) EEG
    channels without montage positions.
    """
    if not isinstance(raw, mne.io.BaseRaw):
        raise fail(f"{stage}: expected an mne.io.Raw, got {type(raw).__name__}")
    if not raw.preload:
        raise fail(f"{stage}: the recording is not loaded; call raw.load_data() first")
    picks = eeg_picks(raw)
    if picks.size == 0:
        raise fail(f"{stage}: the recording has no EEG channels")
    duration = raw.n_times / raw.info["sfreq"]
    if duration < MIN_DURATION_S:
        raise fail(
            f"{stage}: the recording is {duration:.2f} s long; at least {MIN_DURATION_S:g} s "
            "of data are needed"
        )
    data = raw._data  # read only: rows are views, nothing is copied
    good = [p for p in picks if raw.ch_names[p] not in raw.info["bads"]]
    sums = np.array([np.sum(data[p]) for p in picks])  # NaN and inf propagate into the sum
    if not np.all(np.isfinite(sums)):
        bad = [raw.ch_names[p] for p, v in zip(picks, sums, strict=True) if not np.isfinite(v)]
        raise fail(f"{stage}: channels {', '.join(bad[:5])} hold NaN or infinite samples")
    if good:
        stride = max(1, raw.n_times // 20000)  # flatness needs no more than ~20 000 samples
        spread = np.array([np.ptp(data[p, ::stride]) for p in good])
        if np.all(spread < FLAT_ABS_V):
            raise fail(
                f"{stage}: all {len(good)} EEG channels are flat (peak-to-peak < 1e-15 V); "
                "check the recording or its units"
            )
    if len(good) < min_good:
        raise fail(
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
            raise fail(
                f"{stage}: {len(missing)} EEG channels have no montage position "
                f"({', '.join(missing[:5])}{', ...' if len(missing) > 5 else ''}); "
                "set one with raw.set_montage(...)"
            )
    return picks


def ordered_names(raw: mne.io.BaseRaw, names: Iterable[str]) -> list[str]:
    """``names`` as plain strings, in the recording's channel order, without duplicates."""
    wanted = {str(n) for n in names}
    return [ch for ch in raw.ch_names if ch in wanted]


def single_thread():
    """Context limiting BLAS/OpenMP to one thread (threadpoolctl), or a no-op without it."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        import contextlib

        return contextlib.nullcontext()
    return threadpool_limits(limits=1)
