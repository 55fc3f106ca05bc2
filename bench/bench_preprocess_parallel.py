"""Benchmark parallel preprocessing: 4 recordings with 1 worker vs 2 workers (joblib).

Prints wall time for each and the speed-up (goal >= 1.6x on this 2-core machine), plus the
peak memory of the largest worker (from each recording's log).

Usage: ``python bench/bench_preprocess_parallel.py [--duration-s 120] [--dask]``
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=120.0)
    parser.add_argument("--dask", action="store_true", help="also time a 2-worker LocalCluster")
    args = parser.parse_args()

    from analysis.preprocess.config import load_config
    from analysis.preprocess.runner import PIPELINE, preprocess_dataset
    from cogdata.simulate import SimulationConfig, simulate_dataset

    config = load_config()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "dataset"
        simulate_dataset(root, SimulationConfig(n_subjects=1, seed=0, duration_s=args.duration_s,
                                                sessions="braking"), n_jobs=2)  # fmt: skip
        times = {}
        for n_jobs in (1, 2):
            shutil.rmtree(root / "derivatives" / PIPELINE, ignore_errors=True)
            t = time.perf_counter()
            outcomes = preprocess_dataset(root, config, n_jobs=n_jobs, report=False)
            times[n_jobs] = time.perf_counter() - t
            assert all(o.status == "done" for o in outcomes), [o.error for o in outcomes]
            peaks = [max(s["peak_mb"] for s in json.loads(Path(o.outputs["log"]).read_text())
                         ["stages"]) for o in outcomes]  # fmt: skip
            print(
                f"{n_jobs} worker(s): {times[n_jobs]:.1f} s for {len(outcomes)} recordings of "
                f"{args.duration_s:g} s; peak per worker {max(peaks):.0f} MB"
            )
        print(f"speed-up 2 vs 1 worker: {times[1] / times[2]:.2f}x (goal >= 1.6x)")
        if args.dask:
            from dask.distributed import LocalCluster

            shutil.rmtree(root / "derivatives" / PIPELINE, ignore_errors=True)
            with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as c:
                t = time.perf_counter()
                preprocess_dataset(root, config, scheduler=c.scheduler_address, report=False)
                elapsed = time.perf_counter() - t
            print(
                f"dask LocalCluster, 2 workers: {elapsed:.1f} s "
                f"({times[1] / elapsed:.2f}x vs 1 joblib worker)"
            )


if __name__ == "__main__":
    main()
