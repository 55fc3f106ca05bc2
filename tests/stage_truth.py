"""The simulator's truths as the stage tests read them (imported as ``stage_truth``, like
``hostile``): the ground-truth tables, a recording's rows, epochs of a trace around onsets, and
the injected P3 through the pipeline's linear steps."""

from __future__ import annotations

import numpy as np
import pandas as pd

from analysis.preprocess.stages import filter_raw, resample_raw

#: Seed of the stage tests' simulated data.
SEED = 2025
#: The P3 window the stage tests average over (s after onset).
P3_WINDOW_S = (0.3, 0.5)


def _truth(root, name: str) -> pd.DataFrame:
    return pd.read_csv(
        root / "derivatives" / "simulation" / f"{name}.tsv",
        sep="\t",
        dtype={"subject": str, "run": str, "bad_channels": str, "bad_channel_kinds": str},
        keep_default_na=False,
    )


def _rows(table: pd.DataFrame, key) -> pd.DataFrame:
    return table[
        (table["subject"] == key.subject)
        & (table["task"] == key.task)
        & (table["acq"] == key.acq)
        & (table["run"] == str(key.run))
    ]


def _locked(trace: np.ndarray, onsets, sfreq: float, tmin: float, tmax: float, mask=None):
    """Baseline-corrected segments (n, n_times) and their times; ``mask`` drops BAD samples."""
    i0, i1 = int(round(tmin * sfreq)), int(round(tmax * sfreq))
    segments = []
    for onset in onsets:
        centre = int(round(onset * sfreq))
        if centre + i0 < 0 or centre + i1 > trace.size:
            continue
        if mask is not None and mask[centre + i0 : centre + i1].any():
            continue
        segment = trace[centre + i0 : centre + i1]
        segments.append(segment - segment[:-i0].mean())
    return np.array(segments), np.arange(i0, i1) / sfreq


def _injected_p3(trials: pd.DataFrame, duration_s: float, sfreq_out: float) -> np.ndarray:
    """The injected P3 at Pz (uV) as a time course, through the pipeline's band-pass and
    resampling (a linear, intended change), so that it compares like with like.
    """
    import mne

    from cogdata.simulate.eeg import DEFAULT_PARAMS

    sfreq = 1000.0
    times = np.arange(int(duration_s * sfreq)) / sfreq
    sigma = DEFAULT_PARAMS.p3_fwhm_s / (2 * np.sqrt(2 * np.log(2)))
    wave = np.zeros(times.size)
    for onset, amp, lat in zip(
        trials["onset_s"].astype(float),
        trials["p3_amplitude_uv"].astype(float),
        trials["p3_latency_s"].astype(float),
        strict=True,
    ):
        near = np.abs(times - onset - lat) < 6 * sigma
        wave[near] += amp * np.exp(-0.5 * ((times[near] - onset - lat) / sigma) ** 2)
    raw = mne.io.RawArray(wave[None] * 1e-6, mne.create_info(["Pz"], sfreq, "eeg"), verbose=False)
    filter_raw(raw)
    resample_raw(raw, sfreq=sfreq_out)
    return raw.get_data()[0] * 1e6
