"""Benchmark: a study simulated and cleaned on a Dask cluster (``--scheduler``), projected.

Starts a :class:`dask.distributed.LocalCluster` (``--workers`` worker processes, one thread
each, ``--memory-limit`` each), simulates a study into ``OUT/dataset`` through
``simulate_dataset(..., scheduler=ADDRESS)`` (one task per participant, ``cogreward simulate
--scheduler``), restarts the workers (so that each phase's memory peak is its own), then cleans
every recording through ``preprocess_dataset(..., scheduler=ADDRESS)`` (one task per
recording, ``cogreward preprocess --scheduler``). Both are the toolkit's public Python API
called in this process; the cluster's workers do the work.

What it measures, per phase (``simulate``, ``preprocess``):

* task times: each task's compute time from Dask's task stream
  (:func:`distributed.get_task_stream`, the ``compute`` start/stop recorded on the worker):
  mean, median, max. A simulate task is one participant (all its sessions); its time per
  recording is the task time divided by the sessions. ``preprocess`` also reports the time
  each recording's own run measured (``Outcome.seconds``), as a cross-check;
* wall time of the phase (the API call, in this process);
* scheduling overhead: ``wall x workers - sum of task times`` (in worker-seconds; also per
  task), split into ``pre`` (call start to the first task start: checks, listing, connecting),
  ``post`` (last task end to call end: work in this process, e.g. moving the participants'
  folders and writing the ground truth), ``dispatch`` (on each worker, the gap before each
  of its tasks: from the previous task's end, or for its first task from the first task start
  of the phase) and ``tail`` (workers idle after their last task, waiting for the others);
* peak memory per worker: the worker process's ``resource.getrusage(RUSAGE_SELF).ru_maxrss``
  (the kernel's high-water mark of its resident set, read with ``client.run`` at the end of
  the phase; the workers are restarted between phases), and its resident set when idle
  (psutil, at the start), which the peak includes.

Projection to 8, 32 and 128 workers (and the measured count, to check the model against the
measured wall), per phase::

    wall(W) = pre + list_schedule([w_i + dispatch for each task i], W, cold) + post

``list_schedule`` is the greedy list schedule of the tasks in submission order (each task
starts on the first worker to become free: close to what Dask's scheduler does with
independent tasks submitted together); a worker's first task in it takes ``cold`` seconds
more. ``cold`` is the cold start measured here: the mean time of the tasks that were a
worker's first (the workers are fresh: imports, caches) less the mean of the others (unknown,
``n/a``, and 0 in the model when every task was a worker's first).
``w_i`` is task ``i``'s measured time, less ``cold`` if it was a worker's first. So
``wall(W) >= pre + max(w_i) + cold + post``: the longest task is the floor however many
workers there are. ``pre``, ``post`` and ``dispatch`` are the values measured here (``post``
grows with the number of participants, measured at this study size). The model assumes the
file system shared by the workers keeps up (reading and writing one recording per task) and
leaves out starting the workers.

With ``--compare-joblib``, the same study is then simulated and cleaned with ``n_jobs=
--workers`` (joblib processes) in this process into ``OUT/joblib/dataset``: the wall times,
their ratio to the cluster's, and whether the simulated files and the cleaned FIFs are
byte-identical to the cluster's.

Prints a table and writes ``OUT/bench_study.json`` (every figure, each task's time and worker,
the parameters, seed, package versions and the machine). ``OUT`` must not exist or be empty.

Usage::

    python bench/bench_study.py --out OUT [--subjects 20] [--duration-s 360]
        [--sessions braking] [--seed 0] [--workers 2] [--memory-limit 4GiB]
        [--config TOML] [--no-report] [--compare-joblib] [-q]
"""

from __future__ import annotations

import argparse
import hashlib
import heapq
import logging
import os
import platform
import resource
import statistics
import sys
import time
from importlib import metadata
from pathlib import Path

#: Worker counts the wall time is projected to.
PROJECT_WORKERS = (8, 32, 128)
#: Task-key prefixes of the two phases (``simulate_dataset``'s and ``preprocess_dataset``'s).
KEY_PREFIX = {"simulate": "simulate-", "preprocess": "cogpipe-"}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bench_study.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        help="folder to create (must not exist, or be empty): OUT/dataset, "
        "OUT/bench_study.json, OUT/joblib/ with --compare-joblib",
    )
    parser.add_argument("--subjects", type=int, default=20, help="participants (default 20)")
    parser.add_argument(
        "--duration-s", type=float, default=360.0, help="seconds per recording, >= 20 (default 360)"
    )
    parser.add_argument(
        "--sessions",
        choices=("braking", "all"),
        default="braking",
        help="'braking' (4 emergency-braking sessions, default) or 'all' (5)",
    )
    parser.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
    parser.add_argument(
        "--workers",
        type=int,
        default=2,
        help="LocalCluster worker processes, one thread each (default 2)",
    )
    parser.add_argument(
        "--memory-limit",
        default="4GiB",
        help="memory limit per worker, as Dask reads it ('4GiB', 'auto': the "
        "machine's memory split between the workers; default 4GiB)",
    )
    parser.add_argument(
        "--config",
        type=Path,
        default=None,
        help="preprocessing TOML (default: the shipped defaults)",
    )
    parser.add_argument(
        "--malloc-trim",
        choices=("off", "dask"),
        default="off",
        help="'off' (default): the workers start without Dask's MALLOC_TRIM_THRESHOLD_=65536 "
        "(distributed.nanny.pre-spawn-environ), which fixes glibc's mmap threshold at 128 KiB "
        "and makes every large array fault its pages in afresh (docs/cluster.md); 'dask': "
        "Dask's default",
    )
    parser.add_argument(
        "--no-report",
        action="store_true",
        help="skip the HTML report of each recording (written by default, as "
        "`cogreward preprocess` does)",
    )
    parser.add_argument(
        "--compare-joblib",
        action="store_true",
        help="then run the same study with n_jobs=--workers (joblib) in this "
        "process: wall times, ratios and byte identity (doubles the time)",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    return parser


# -- the model ------------------------------------------------------------------------------
def list_schedule(times: list[float], workers: int, first_extra: float = 0.0) -> float:
    """Makespan of the greedy list schedule: tasks in order, each on the first free worker;
    a worker's first task takes ``first_extra`` seconds more (its cold start)."""
    if not times:
        return 0.0
    free = [(0.0, False)] * min(workers, len(times))  # (free at, has run a task)
    for t in times:
        at, warm = heapq.heappop(free)
        heapq.heappush(free, (at + t + (0.0 if warm else first_extra), True))
    return max(at for at, _ in free)


def task_records(stream: list[dict], prefix: str) -> list[dict]:
    """One row per task of the phase (key, worker, compute start/stop and seconds), by key."""
    rows = []
    for rec in stream:
        key = str(rec["key"])
        if not key.startswith(prefix):
            continue
        comp = [s for s in rec["startstops"] if s["action"] == "compute"]
        if not comp:
            continue
        start, stop = min(s["start"] for s in comp), max(s["stop"] for s in comp)
        seconds = sum(s["stop"] - s["start"] for s in comp)
        rows.append(
            {
                "key": key,
                "worker": rec.get("worker"),
                "status": rec.get("status"),
                "start": start,
                "stop": stop,
                "seconds": seconds,
            }
        )
    return sorted(rows, key=lambda r: r["key"])


def phase_stats(rows: list[dict], t0: float, t1: float, workers: int) -> dict:
    """Task times, wall, overhead and its parts, cold start (see the module docstring) of one
    phase; marks each row's ``first_on_worker``."""
    times = [r["seconds"] for r in rows]
    wall = t1 - t0
    first = min(r["start"] for r in rows)
    last = max(r["stop"] for r in rows)
    dispatch = 0.0
    by_worker: dict[str, list[dict]] = {}
    for r in rows:
        by_worker.setdefault(r["worker"], []).append(r)
    for mine in by_worker.values():
        mine.sort(key=lambda r: r["start"])
        prev = first
        for i, r in enumerate(mine):
            r["first_on_worker"] = i == 0
            dispatch += max(0.0, r["start"] - prev)
            prev = r["stop"]
    tail = sum(last - max(r["stop"] for r in mine) for mine in by_worker.values())
    cold = [r["seconds"] for r in rows if r["first_on_worker"]]
    warm = [r["seconds"] for r in rows if not r["first_on_worker"]]
    overhead = wall * workers - sum(times)
    n = len(rows)
    return {
        "n_tasks": n,
        "wall_s": wall,
        "task_mean_s": statistics.fmean(times),
        "task_median_s": statistics.median(times),
        "task_max_s": max(times),
        "task_sum_s": sum(times),
        "warm_task_mean_s": statistics.fmean(warm) if warm else None,
        # a worker's first task beyond the others (imports, caches); unknown (None, 0 in the
        # model) when every task was a worker's first
        "cold_start_s": max(0.0, statistics.fmean(cold) - statistics.fmean(warm)) if warm else None,
        "overhead_worker_s": overhead,
        "overhead_per_task_s": overhead / n,
        "pre_s": first - t0,
        "post_s": t1 - last,
        "dispatch_per_task_s": dispatch / n,
        "tail_worker_s": tail,
        "idle_workers_s": (workers - len(by_worker)) * wall,
    }


def project(rows: list[dict], stats: dict, counts: tuple[int, ...]) -> dict[str, float]:
    """Projected wall seconds of the phase on each worker count (the module's model): the
    measured first tasks less the cold start, each worker's first task in the schedule plus
    it."""
    cold, d = stats["cold_start_s"] or 0.0, stats["dispatch_per_task_s"]
    times = [r["seconds"] - (cold if r["first_on_worker"] else 0.0) + d for r in rows]
    return {
        str(w): stats["pre_s"] + list_schedule(times, w, cold) + stats["post_s"] for w in counts
    }


# -- measuring ------------------------------------------------------------------------------
def _rss_mb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def _cpu_and_faults() -> dict:
    """This process's user and system CPU seconds and minor page faults so far."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return {"user_s": usage.ru_utime, "system_s": usage.ru_stime, "minor_faults": usage.ru_minflt}


def _peak_rss_mb() -> float:
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024  # bytes on macOS, KiB


def _digests(root: Path, pattern: str = "*", skip: str | None = None) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob(pattern))
        if p.is_file() and not (skip and str(p.relative_to(root)).startswith(skip))
    }


def _clean_fifs(root: Path) -> dict[str, str]:
    return _digests(root / "derivatives" / "cogpipe", "*_desc-clean_eeg.fif")


def _check_outcomes(outcomes) -> None:
    failed = [o for o in outcomes if o.status != "done"]
    if failed:
        raise SystemExit(
            f"bench_study.py: {len(failed)} recording(s) not cleaned: "
            f"{failed[0].recording}: {failed[0].error or failed[0].status}"
        )


def run_cluster(args, sim_config, pp_config, root: Path) -> dict:
    """Both phases on a fresh LocalCluster; their task rows, stats and worker memory."""
    import dask
    from dask.distributed import Client, LocalCluster, get_task_stream
    from distributed.metrics import time as dask_time

    from analysis.preprocess.runner import preprocess_dataset
    from cogdata.simulate import simulate_dataset

    result: dict = {}
    # None unsets the variable for the worker processes (distributed.nanny._get_env_variables)
    from cogdata.scheduler import MALLOC_TRIM_CONFIG

    trim = {} if args.malloc_trim == "dask" else {MALLOC_TRIM_CONFIG: None}
    with (
        dask.config.set(trim),
        LocalCluster(
            n_workers=args.workers,
            threads_per_worker=1,
            processes=True,
            memory_limit=args.memory_limit,
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        address = cluster.scheduler_address
        result["scheduler"] = address
        result["idle_rss_mb"] = client.run(_rss_mb)
        for phase in ("simulate", "preprocess"):
            if phase == "preprocess":
                client.restart()  # fresh worker processes: this phase's own memory peak
            with get_task_stream(client=client) as stream:
                t0 = dask_time()
                if phase == "simulate":
                    simulate_dataset(root, sim_config, scheduler=address, progress=not args.quiet)
                else:
                    outcomes = preprocess_dataset(
                        root,
                        pp_config,
                        scheduler=address,
                        report=not args.no_report,
                        progress=not args.quiet,
                    )
                t1 = dask_time()
            rows = task_records(stream.data, KEY_PREFIX[phase])
            if not rows:
                raise SystemExit(f"bench_study.py: no {phase} task in Dask's task stream")
            stats = phase_stats(rows, t0, t1, args.workers)
            stats["projected_wall_s"] = project(rows, stats, (args.workers, *PROJECT_WORKERS))
            stats["peak_rss_mb"] = client.run(_peak_rss_mb)
            stats["worker_cpu"] = client.run(_cpu_and_faults)
            if phase == "preprocess":
                _check_outcomes(outcomes)
                stats["inside_task_mean_s"] = statistics.fmean(o.seconds for o in outcomes)
            for r in rows:
                r["start"], r["stop"] = r["start"] - t0, r["stop"] - t0  # from phase start
            result[phase] = {"stats": stats, "tasks": rows}
    return result


def run_joblib(args, sim_config, pp_config, root: Path, cluster_root: Path) -> dict:
    """The same study with ``n_jobs=--workers`` in this process: walls and byte identity."""
    from analysis.preprocess.runner import preprocess_dataset
    from cogdata.simulate import simulate_dataset

    t = time.perf_counter()
    simulate_dataset(root, sim_config, n_jobs=args.workers, progress=not args.quiet)
    simulate_s = time.perf_counter() - t
    skip = "derivatives/cogpipe"
    same_sim = _digests(root) == _digests(cluster_root, skip=skip)
    t = time.perf_counter()
    outcomes = preprocess_dataset(
        root, pp_config, n_jobs=args.workers, report=not args.no_report, progress=not args.quiet
    )
    preprocess_s = time.perf_counter() - t
    _check_outcomes(outcomes)
    return {
        "n_jobs": args.workers,
        "simulate_wall_s": simulate_s,
        "preprocess_wall_s": preprocess_s,
        "simulated_files_identical": same_sim,
        "clean_fifs_identical": _clean_fifs(root) == _clean_fifs(cluster_root),
    }


# -- reporting ------------------------------------------------------------------------------
def _versions() -> dict[str, str]:
    from cogdata.provenance import package_versions

    out = package_versions()
    for name in ("dask", "distributed", "psutil", "joblib"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def print_table(res: dict) -> None:
    par = res["parameters"]
    print(
        f"\n{par['subjects']} subject(s) x {par['n_sessions']} session(s) x "
        f"{par['duration_s']:g} s on a LocalCluster of {res['workers']} worker(s) x 1 thread "
        f"(memory limit {par['memory_limit']})"
    )
    head = f"{'':40}{'simulate':>12}{'preprocess':>12}"
    print(head + "\n" + "-" * len(head))
    sim, pp = res["simulate"]["stats"], res["preprocess"]["stats"]

    def row(label: str, a: float | None, b: float | None, fmt: str = "{:.1f}") -> None:
        cells = ["n/a" if v is None else fmt.format(v) for v in (a, b)]
        print(f"{label:40}{cells[0]:>12}{cells[1]:>12}")

    def stat(label: str, key: str, fmt: str = "{:.1f}") -> None:
        row(label, sim[key], pp[key], fmt)

    stat("tasks (participant | recording)", "n_tasks", "{:.0f}")
    stat("task time mean, s", "task_mean_s")
    stat("task time median, s", "task_median_s")
    stat("task time max, s", "task_max_s")
    row("time per recording (mean), s", sim["task_mean_s"] / par["n_sessions"], pp["task_mean_s"])
    stat("cold start (a worker's first task), s", "cold_start_s")
    stat("wall, s", "wall_s")
    stat("overhead = wall x W - sum, worker-s", "overhead_worker_s")
    stat("overhead per task, s", "overhead_per_task_s", "{:.2f}")
    stat("  pre (call start -> first task), s", "pre_s", "{:.2f}")
    stat("  post (last task -> call end), s", "post_s", "{:.2f}")
    stat("  dispatch gap per task, s", "dispatch_per_task_s", "{:.3f}")
    stat("  tail idle, worker-s", "tail_worker_s")
    stat("  workers without a task, worker-s", "idle_workers_s")
    peaks = [sorted(s["peak_rss_mb"].values()) for s in (sim, pp)]
    row("peak RSS per worker, max, MB", peaks[0][-1], peaks[1][-1], "{:.0f}")
    row("peak RSS per worker, min, MB", peaks[0][0], peaks[1][0], "{:.0f}")
    print(f"{'  (idle worker RSS at start, MB)':40}{max(res['idle_rss_mb'].values()):>12.0f}")
    cpu = [list(s["worker_cpu"].values()) for s in (sim, pp)]
    row("worker user CPU, s (sum)", *(sum(c["user_s"] for c in x) for x in cpu), "{:.0f}")
    row("worker system CPU, s (sum)", *(sum(c["system_s"] for c in x) for x in cpu), "{:.0f}")
    row("minor page faults, millions (sum)",
        *(sum(c["minor_faults"] for c in x) / 1e6 for x in cpu), "{:.2f}")  # fmt: skip
    print(f"  (workers started {'with' if par['malloc_trim'] == 'dask' else 'without'} Dask's "
          "MALLOC_TRIM_THRESHOLD_; simulate's figures include the workers' start-up)")  # fmt: skip
    w = str(res["workers"])
    row(
        f"model on {w} workers (measured above), s",
        sim["projected_wall_s"][w],
        pp["projected_wall_s"][w],
    )
    for count in PROJECT_WORKERS:
        row(
            f"projected wall on {count} workers, s",
            sim["projected_wall_s"][str(count)],
            pp["projected_wall_s"][str(count)],
        )
    total = {
        c: sim["projected_wall_s"][str(c)] + pp["projected_wall_s"][str(c)] for c in PROJECT_WORKERS
    }
    print(
        "projected study, both phases: "
        + ", ".join(f"{c} workers {t:.0f} s" for c, t in total.items())
    )
    print(f"model: {res['model']}")
    jl = res.get("joblib")
    if jl:
        print(
            f"joblib n_jobs={jl['n_jobs']} in this process: simulate "
            f"{jl['simulate_wall_s']:.1f} s (cluster / joblib "
            f"{sim['wall_s'] / jl['simulate_wall_s']:.2f}), preprocess "
            f"{jl['preprocess_wall_s']:.1f} s ({pp['wall_s'] / jl['preprocess_wall_s']:.2f}); "
            f"simulated files identical: {jl['simulated_files_identical']}, cleaned FIFs "
            f"identical: {jl['clean_fifs_identical']}"
        )


MODEL = (
    "wall(W) = pre + list_schedule([w_i + dispatch], W, cold) + post; w_i: measured task "
    "compute times (Dask task stream), less the cold start for a worker's first task; "
    "list_schedule: tasks in submission order, each on the first free worker, a worker's first "
    "task + cold; pre, post, dispatch, cold: measured here; floor: pre + max task + post; "
    "shared file system assumed to keep up, worker start-up left out"
)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    out = args.out
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        parser.error(f"--out {out}: exists and is not an empty folder: choose a new one")
    if args.workers < 1:
        parser.error(f"--workers {args.workers}: must be >= 1")
    import mne

    from analysis.preprocess.config import load_config
    from cogdata.simulate import SimulationConfig

    mne.set_log_level("WARNING")
    logging.getLogger("distributed").setLevel(logging.ERROR)  # restarts, closing workers
    try:
        sim_config = SimulationConfig(
            n_subjects=args.subjects,
            seed=args.seed,
            duration_s=args.duration_s,
            sessions=args.sessions,
        )
        pp_config = load_config(args.config)
    except ValueError as exc:  # ConfigError is a ValueError
        parser.error(str(exc))
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    res: dict = {
        "tool": "bench/bench_study.py",
        "command": " ".join(sys.argv) if argv is None else "bench_study.py " + " ".join(argv),
        "parameters": {
            "subjects": args.subjects,
            "duration_s": args.duration_s,
            "sessions": args.sessions,
            "n_sessions": len(sim_config.session_list()),
            "seed": args.seed,
            "workers": args.workers,
            "threads_per_worker": 1,
            "memory_limit": args.memory_limit,
            "malloc_trim": args.malloc_trim,
            "report": not args.no_report,
            "preprocess_config": str(args.config) if args.config else "defaults",
        },
        "seed": args.seed,
        "workers": args.workers,
        "model": MODEL,
        "memory": "peak_rss_mb: each worker process's getrusage(RUSAGE_SELF).ru_maxrss at "
        "the end of the phase (workers restarted between phases); idle_rss_mb: psutil RSS "
        "of each worker at the start",
        "versions": _versions(),
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "load_average_start": list(os.getloadavg()),
        },
    }
    res.update(run_cluster(args, sim_config, pp_config, out / "dataset"))
    if args.compare_joblib:
        (out / "joblib").mkdir()
        res["joblib"] = run_joblib(
            args, sim_config, pp_config, out / "joblib" / "dataset", out / "dataset"
        )
    res["machine"]["load_average_end"] = list(os.getloadavg())
    res["bench_wall_s"] = time.perf_counter() - started
    from cogdata import io

    io.write_json(out / "bench_study.json", res)
    print_table(res)
    print(f"bench {res['bench_wall_s']:.0f} s; figures in {out / 'bench_study.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
