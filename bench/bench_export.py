"""Benchmark of the labelled-frame export: frame stacks and frames per second.

Simulates a small braking dataset (not counted) unless ``--root`` names one, takes the
simulator's looked-at trials as the labels (so that no preprocessing is needed), and times
:func:`cogdata.export.export_frames` (reading the memory-mapped frames, writing frames.npy, the
Parquet manifest, checksums and provenance). The baseline, in the same process, is the bare
copy of the same frame stacks from the memory-mapped arrays into one array (no I/O of the
outputs). Then it times reading the export back through :class:`FrameStackDataset`.

Usage: ``python bench/bench_export.py [--root DIR] [--subjects 2] [--duration-s 360]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd


def _labels(root: Path) -> pd.DataFrame:
    truth = pd.read_csv(
        root / "derivatives" / "simulation" / "trials.tsv",
        sep="\t",
        dtype={"subject": str, "run": str, "acq": str},
    )
    truth = truth[truth["gaze_on_lead"].astype(bool)]
    return truth.assign(label=truth["erp_class"])[
        ["subject", "task", "acq", "run", "trial", "onset_s", "label", "control"]
    ]


def _baseline(root: Path, labels: pd.DataFrame, offsets) -> tuple[float, int]:
    from cogdata import Dataset
    from cogdata.export import frame_stack_indices

    ds = Dataset(root)
    started = time.perf_counter()
    stacks = []
    for (subject, task, acq, run), rows in labels.groupby(["subject", "task", "acq", "run"]):
        rec = ds.recording(subject=subject, task=task, acq=acq, run=int(run))
        idx = frame_stack_indices(rec.frame_times(), rows["onset_s"].to_numpy(), offsets)
        stacks.append(np.asarray(rec.frames()[idx.ravel()]))
    n = int(sum(len(s) for s in stacks))
    np.concatenate(stacks)
    return time.perf_counter() - started, n


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=None, help="existing simulated dataset")
    parser.add_argument("--subjects", type=int, default=2)
    parser.add_argument("--duration-s", type=float, default=360.0)
    args = parser.parse_args()

    from cogdata.export import FrameExport, export_frames

    offsets = [-2, -1, 0]
    with tempfile.TemporaryDirectory() as tmp:
        root = args.root
        if root is None:
            from cogdata.simulate import SimulationConfig, simulate_dataset

            root = Path(tmp) / "dataset"
            started = time.perf_counter()
            simulate_dataset(
                root,
                SimulationConfig(n_subjects=args.subjects, seed=0, duration_s=args.duration_s,
                                 sessions="braking"),
                n_jobs=2,
            )  # fmt: skip
            print(f"simulated {root} in {time.perf_counter() - started:.1f} s (not counted)")
        labels = _labels(root)
        base_s, n_frames = _baseline(root, labels, offsets)
        for every in (0.0, 2.0):
            out = Path(tmp) / f"export-{every:g}"
            started = time.perf_counter()
            export_frames(root, labels, out, frame_offsets=offsets, unlabelled_every_s=every)
            took = time.perf_counter() - started
            exp = FrameExport(out)
            n = len(exp) * len(offsets)
            print(
                f"export (unlabelled every {every:g} s): {len(exp)} stacks, {n} frames in "
                f"{took:.2f} s: {n / took:,.0f} frames/s"
            )
        print(
            f"baseline (bare copy of the {n_frames} labelled frames from the memmaps): "
            f"{base_s:.3f} s: {n_frames / base_s:,.0f} frames/s"
        )
        data = exp.dataset(kind="all")
        started = time.perf_counter()
        for i in range(len(data)):
            data[i]
        took = time.perf_counter() - started
        print(
            f"read back item by item (FrameStackDataset): {len(data) / took:,.0f} stacks/s, "
            f"{len(data) * len(offsets) / took:,.0f} frames/s"
        )


if __name__ == "__main__":
    main()
