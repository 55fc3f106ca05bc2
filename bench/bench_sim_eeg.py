"""Benchmark of the EEG simulator: seconds and peak memory per recording.

Prints the time to simulate one recording (default 360 s at 1000 Hz, with brake trials, blinks
and saccades at the study's rates), the one-off cost of building the head model, the peak memory
the simulation allocates (tracemalloc, which sees numpy's buffers) and, as a baseline measured in
the same run, the time to draw white noise of the same shape.

Usage::

    python bench/bench_sim_eeg.py [--duration-s 360] [--sfreq 1000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import resource
import time
import tracemalloc

import numpy as np
import pandas as pd

from cogdata.layout import EEG_SFREQ
from cogdata.simulate import eeg


def study_inputs(rng: np.random.Generator, duration_s: float):
    """Brake trials every ~8 s, blinks every ~4 s, saccades about once a second."""
    n_trials = int(duration_s // 8)
    onsets = 2.0 + 8.0 * np.arange(n_trials) + rng.uniform(0.0, 2.0, n_trials)
    onsets = onsets[onsets < duration_s - 1.0]
    erp_events = pd.DataFrame(
        {
            "onset_s": onsets,
            "p3_amplitude_uv": rng.uniform(6.0, 12.0, onsets.size),
            "p3_latency_s": rng.uniform(0.33, 0.47, onsets.size),
        }
    )
    blink_onsets = np.cumsum(0.5 + rng.exponential(3.5, int(duration_s)))
    blink_onsets = blink_onsets[blink_onsets < duration_s - 1.0]
    blinks = pd.DataFrame(
        {"onset_s": blink_onsets, "duration_s": rng.uniform(0.15, 0.3, blink_onsets.size)}
    )
    sacc_onsets = np.cumsum(rng.exponential(1.0, int(2 * duration_s)))
    sacc_onsets = sacc_onsets[sacc_onsets < duration_s - 1.0]
    gaze = rng.normal(0.0, 3.0, (sacc_onsets.size + 1, 2))
    saccades = pd.DataFrame(
        {
            "onset_s": sacc_onsets,
            "duration_s": rng.uniform(0.03, 0.06, sacc_onsets.size),
            "dx_deg": np.diff(gaze[:, 0]),
            "dy_deg": np.diff(gaze[:, 1]),
        }
    )
    return erp_events, blinks, saccades


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=360.0)
    parser.add_argument("--sfreq", type=float, default=EEG_SFREQ)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    n_samples = int(round(args.duration_s * args.sfreq))
    erp_events, blinks, saccades = study_inputs(rng, args.duration_s)

    start = time.perf_counter()
    subject = eeg.draw_subject(rng)
    setup_s = time.perf_counter() - start

    def run() -> eeg.EEGResult:
        return eeg.simulate_eeg(
            duration_s=args.duration_s,
            erp_events=erp_events,
            blinks=blinks,
            saccades=saccades,
            rng=rng,
            subject=subject,
            sfreq=args.sfreq,
        )

    start = time.perf_counter()
    result = run()
    first_s = time.perf_counter() - start
    del result

    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        result = run()
        times.append(time.perf_counter() - start)
        del result

    tracemalloc.start()
    result = run()
    _, peak_bytes = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    output_bytes = result.data.nbytes
    del result

    baseline = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        noise = np.random.default_rng(1).standard_normal((64, n_samples))
        baseline.append(time.perf_counter() - start)
        del noise

    per_recording = float(np.median(times))
    print(f"recording: {args.duration_s:g} s at {args.sfreq:g} Hz, 64 channels")
    print(
        f"  inputs: {len(erp_events)} brake trials, {len(blinks)} blinks, {len(saccades)} saccades"
    )
    print(f"head model + first subject draw: {setup_s:.2f} s (once per process)")
    print(f"first simulate_eeg call: {first_s:.2f} s")
    print(
        f"simulate_eeg: {per_recording:.2f} s per recording (median of {args.repeats}; "
        f"min {min(times):.2f}, max {max(times):.2f})"
    )
    print(f"  seconds per 360 s of recording: {per_recording * 360.0 / args.duration_s:.2f}")
    print(
        f"baseline, white noise of the same shape: {np.median(baseline):.2f} s "
        f"(simulator / baseline = {per_recording / np.median(baseline):.1f}x)"
    )
    print(
        f"peak memory allocated during simulate_eeg: {peak_bytes / 2**20:.0f} MiB "
        f"(output array {output_bytes / 2**20:.0f} MiB; "
        f"ratio {peak_bytes / output_bytes:.2f})"
    )
    print(f"process max RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
