"""Benchmark the dataset core: simulator, index, EEG reading, frames into torch.

Prints figures (and ratios to a baseline measured in the same run):

* simulator seconds per recording (and per minute of recording);
* opening the index of a dataset (``Dataset(root)``) vs listing its files with ``os.walk``;
* reading one recording's EEG (``rec.eeg(preload=True)``) vs ``mne.io.read_raw_brainvision``;
* frames per second from the memory-mapped frames into a torch tensor in batches, vs a copy
  of an in-memory array.

Usage: ``python bench/bench_dataset.py [--subjects 2] [--duration-s 120] [--root DIR]``;
with ``--root`` it uses an existing dataset (e.g. a 20-subject one) instead of simulating.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np


def _best(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=2)
    parser.add_argument("--duration-s", type=float, default=120.0)
    parser.add_argument("--root", type=Path, default=None, help="use this dataset")
    parser.add_argument("--n-jobs", type=int, default=1)
    args = parser.parse_args()

    import mne

    mne.set_log_level("ERROR")
    from cogdata import Dataset
    from cogdata.simulate import SimulationConfig, simulate_dataset

    tmp = None
    root = args.root
    if root is None:
        tmp = tempfile.TemporaryDirectory()
        root = Path(tmp.name) / "dataset"
        config = SimulationConfig(n_subjects=args.subjects, seed=0, duration_s=args.duration_s)
        t = time.perf_counter()
        simulate_dataset(root, config, n_jobs=args.n_jobs)
        elapsed = time.perf_counter() - t
        n_rec = args.subjects * len(config.session_list())
        size = sum(p.stat().st_size for p in root.rglob("*") if p.is_file()) / 1e6
        print(f"simulate: {n_rec} recordings of {args.duration_s:g} s in {elapsed:.1f} s "
              f"({elapsed / n_rec:.2f} s/recording, "
              f"{elapsed / n_rec / (args.duration_s / 60):.2f} s per recorded minute, "
              f"n_jobs={args.n_jobs}); {size:.0f} MB on disk")  # fmt: skip

    walk = _best(lambda: sum(len(f) for _, _, f in os.walk(root)))
    index = _best(lambda: Dataset(root))
    ds = Dataset(root)
    print(f"open index: {index * 1e3:.1f} ms for {len(ds)} recordings "
          f"(os.walk of the tree: {walk * 1e3:.1f} ms, ratio {index / walk:.1f}x)")  # fmt: skip

    rec = ds.recordings()[0]
    eeg = _best(lambda: rec.eeg(preload=True))
    base = _best(lambda: mne.io.read_raw_brainvision(rec.eeg_file, preload=True))
    n_mb = rec.eeg_file.with_suffix(".eeg").stat().st_size / 1e6
    print(f"read one recording's EEG ({n_mb:.0f} MB): {eeg:.2f} s via mne-bids "
          f"(plain read_raw_brainvision {base:.2f} s, ratio {eeg / base:.2f}x)")  # fmt: skip

    import torch

    torch.set_num_threads(1)
    frames = rec.frames()
    in_memory = np.array(frames)
    batch = 256
    n = (len(frames) // batch) * batch

    def from_memmap():
        for i in range(0, n, batch):
            torch.from_numpy(np.array(frames[i : i + batch])).float().div_(255)

    def from_memory():
        for i in range(0, n, batch):
            torch.from_numpy(in_memory[i : i + batch].copy()).float().div_(255)

    t_map, t_mem = _best(from_memmap), _best(from_memory)
    print(f"frames -> torch float batches of {batch}: {n / t_map:,.0f} frames/s from the memmap "
          f"(in-memory copy {n / t_mem:,.0f} frames/s, ratio {t_map / t_mem:.2f}x)")  # fmt: skip
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak memory of this process: {peak:.0f} MB")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
