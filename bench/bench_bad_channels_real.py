"""Bad-channel criteria on the simulator (F1 against the truth) and on a real recording (false
positives against a reading of the data), for the shipped defaults and alternatives.

    python bench/bench_bad_channels_real.py [--subjects 2] [--duration-s 120] [--seed 2025]

Prints one line per setting: simulated F1 (tp, fp, fn) over every braking session, and the
channels flagged on the MNE sample recording (``make realdata``), whose only bad channel is
EEG 053. This is how ``bad_channels.line_noise_sd`` and ``correlation`` were chosen
(docs/design-notes.md).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import mne
import pandas as pd

SETTINGS = {
    "defaults": {},
    "study (hf z 4, corr 0.8)": {"line_noise_sd": 4.0, "correlation": 0.8},
    "hf z 6, corr 0.8": {"correlation": 0.8},
    "corr 0.8 in 1-30 Hz": {"correlation": 0.8, "correlation_band_hz": [1.0, 30.0]},
    "corr 0.8 in 4-30 Hz": {"correlation": 0.8, "correlation_band_hz": [4.0, 30.0]},
    "corr 0.6": {"correlation": 0.6},
}
REAL_BADS = {"EEG 053"}


def _prepared(rec):
    from analysis.preprocess.stages import filter_raw, remove_line_noise, resample_raw

    raw = rec.eeg(preload=True)
    for stage in (filter_raw, resample_raw, remove_line_noise):
        raw, _ = stage(raw)
    return raw


def main() -> None:
    from analysis.preprocess.stages import find_bad_channels
    from cogdata import Dataset, realdata
    from cogdata.simulate import SimulationConfig, simulate_dataset

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=2)
    parser.add_argument("--duration-s", type=float, default=120.0)
    parser.add_argument("--seed", type=int, default=2025)
    args = parser.parse_args()
    mne.set_log_level("error")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "sim"
        simulate_dataset(root, SimulationConfig(n_subjects=args.subjects, seed=args.seed,
                                                duration_s=args.duration_s,
                                                sessions="braking"), n_jobs=2)  # fmt: skip
        truth = pd.read_csv(root / "derivatives" / "simulation" / "recordings.tsv", sep="\t",
                            dtype=str, keep_default_na=False)  # fmt: skip
        sims = []
        for rec in Dataset(root):
            row = truth[(truth.subject == rec.subject) & (truth.acq == rec.key.acq)
                        & (truth.run == str(rec.key.run))].iloc[0]  # fmt: skip
            sims.append((_prepared(rec), {c for c in row.bad_channels.split(",") if c}))
        folder = realdata.fetched_path(realdata.MNE_SAMPLE_AV)
        real = None
        if folder is not None:
            real_root = realdata.write_bids(realdata.MNE_SAMPLE_AV, Path(tmp) / "real")
            real = _prepared(Dataset(real_root).recordings()[0])
        else:
            print(f"(MNE sample recording: {realdata.SKIP_REASON})")
        for name, params in SETTINGS.items():
            tp = fp = fn = 0
            for raw, bads in sims:
                _, found = find_bad_channels(raw.copy(), **params)
                flagged = set(found["bad_channels"])
                tp, fp, fn = (
                    tp + len(flagged & bads),
                    fp + len(flagged - bads),
                    fn + len(bads - flagged),
                )
            f1 = 2 * tp / (2 * tp + fp + fn)
            line = f"{name:28s} simulated F1 {f1:.3f} (tp {tp} fp {fp} fn {fn})"
            if real is not None:
                _, found = find_bad_channels(real.copy(), **params)
                flagged = set(found["bad_channels"])
                line += (
                    f" | real: {len(flagged)} of 60 flagged, {len(flagged - REAL_BADS)} false "
                    f"positive(s), EEG 053 {'found' if REAL_BADS <= flagged else 'missed'}"
                )
            print(line, flush=True)


if __name__ == "__main__":
    main()
