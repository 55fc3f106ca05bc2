"""Benchmark of the preprocessing stages: seconds and peak memory per stage for one session.

Simulates one participant's braking sessions (default 360 s, the study's ~6-minute session;
simulation time is not counted) unless ``--root`` names an existing dataset, loads the first
recording and runs :func:`analysis.preprocess.stages.run_stages` with the shipped defaults.
Prints, per stage, the wall-clock seconds and the peak resident memory during the stage (Linux
VmHWM, reset before each stage), then the total against the baseline measured on this 2-core
machine before optimisation (51 s, 2.7 GB peak, ICA 22 s) and the goal (<= 30 s, <= 2 GB).

``--unoptimised`` also runs, in the same process and on the same recording, the configuration
that the optimisation replaced (ICA on every component the rank allows, no decimation), so that
its ratio is measured in the same run. ``--previous-ica`` does the same for the ICA size used
before the default became 99 % of the variance (7 components). ``--study-rule`` does the same for
the study's component-removal rule (``ica.rule = "brain"``: ICLabel brain probability and a
sphere-model dipole fit per component), against the default ICLabel artifact-class rule, which
fits no dipoles; the difference is the time the dipole fits cost. Imports of the heavy packages
(mne-icalabel/torch, meegkit/pyriemann, pyprep) are done first and timed separately: a
pipeline over many recordings pays them once.

``--compare-previous`` runs, in the same process and on the same recording, the stages with the
library calls that the faster code replaced (:data:`PREVIOUS`: MNE's channel-by-channel
``notch_filter(method="spectrum_fit")`` for the line-noise fit) and then with today's code, and
prints the per-stage ratio and the agreement of the two outputs: bad channels, ASR's rejected
time and the removed ICA components equal, and the correlation of the cleaned data (per channel,
the lowest, and over all samples; goal >= 0.999).

Usage::

    python bench/bench_preprocess.py [--root DIR] [--duration-s 360] [--repeats 1]
                                     [--unoptimised] [--linearity] [--previous-ica]
                                     [--study-rule] [--compare-previous]
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import resource
import tempfile
import time
from pathlib import Path

import mne

#: Measured on this machine before optimisation (seconds, MB).
BASELINE_TOTAL_S = 51.0
BASELINE_PEAK_MB = 2700.0
BASELINE_ICA_S = 22.0
GOAL_TOTAL_S = 30.0
GOAL_PEAK_MB = 2000.0

logger = logging.getLogger("bench_preprocess")

#: (module, function, the library call it replaced): what ``--compare-previous`` puts back.
PREVIOUS = (("analysis.preprocess.line_noise", "spectrum_fit", "spectrum_fit_mne"),)


@contextlib.contextmanager
def _previous_implementations():
    """The stages with the library calls of :data:`PREVIOUS` instead of the faster code."""
    saved = []
    try:
        for module_name, name, previous in PREVIOUS:
            module = importlib.import_module(module_name)
            saved.append((module, name, getattr(module, name)))
            setattr(module, name, getattr(module, previous))
        yield
    finally:
        for module, name, current in saved:
            setattr(module, name, current)


def _run_cleaned(raw: mne.io.BaseRaw, config: dict | None) -> tuple[mne.io.BaseRaw, dict]:
    from analysis.preprocess.stages import run_stages

    started = time.perf_counter()
    cleaned, findings = run_stages(raw.copy(), config)
    findings["_total_s"] = time.perf_counter() - started
    return cleaned, findings


def _compare_previous(raw: mne.io.BaseRaw, repeats: int) -> None:
    """Previous implementations vs today's, same process, same recording: time and agreement.

    The two alternate ``repeats`` times (previous first); each stage's fastest run is kept, so
    that load from other work on the machine, which changes within a run, affects both alike.
    """
    import numpy as np

    olds, news = [], []
    for _ in range(max(1, repeats)):  # the last run's cleaned data (250 Hz) are compared
        with _previous_implementations():
            old_raw, found = _run_cleaned(raw, None)
        olds.append(found)
        new_raw, found = _run_cleaned(raw, None)
        news.append(found)
    old, new = _fastest(olds), _fastest(news)
    _print(f"previous implementations (PREVIOUS), same run, fastest of {len(olds)}", old)
    _print(f"today's implementations, same run, fastest of {len(news)}", new)
    print("\nprevious vs today's, same run (seconds, ratio):")
    for stage in (s for s in new if not s.startswith("_")):
        a, b = old[stage]["seconds"], new[stage]["seconds"]
        print(f"  {stage:<14}{a:>8.2f}{b:>8.2f}   x{a / max(b, 1e-9):.1f}")
    print(f"  {'total':<14}{old['_total_s']:>8.2f}{new['_total_s']:>8.2f}   "
          f"x{old['_total_s'] / new['_total_s']:.2f}")  # fmt: skip
    same_bads = old["bad_channels"]["bad_channels"] == new["bad_channels"]["bad_channels"]
    same_asr = old["asr"]["rejected_s"] == new["asr"]["rejected_s"]
    removed = [[c["component"] for c in f["ica"]["removed"]] for f in (old, new)]
    same_ica = removed[0] == removed[1]
    x, y = old_raw.get_data(picks="eeg"), new_raw.get_data(picks="eeg")
    xc = x - x.mean(axis=1, keepdims=True)
    yc = y - y.mean(axis=1, keepdims=True)
    per_channel = (xc * yc).sum(axis=1) / np.sqrt((xc**2).sum(axis=1) * (yc**2).sum(axis=1))
    overall = float(np.corrcoef(x.ravel(), y.ravel())[0, 1])
    print(f"  bad channels equal: {same_bads} ({new['bad_channels']['bad_channels']})")
    print(f"  ASR rejected time equal: {same_asr} ({new['asr']['rejected_s']} s); "
          f"ICA removed components equal: {same_ica} ({removed[1]})")  # fmt: skip
    print(
        f"  cleaned data correlation: lowest channel {per_channel.min():.9f}, all samples "
        f"{overall:.9f}; largest difference {np.abs(x - y).max():.3g} V "
        f"(goal >= 0.999: {'met' if per_channel.min() >= 0.999 else 'NOT met'})"
    )


def _warm_imports() -> float:
    started = time.perf_counter()
    import meegkit.asr  # noqa: F401  (pyriemann, scikit-learn)
    import mne_icalabel  # noqa: F401
    import pyprep  # noqa: F401
    import torch  # noqa: F401

    import analysis.preprocess.stages  # noqa: F401

    return time.perf_counter() - started


def _recording(
    root: Path | None, duration_s: float, tmp: Path, realism: str = "study"
) -> tuple[mne.io.BaseRaw, str]:
    from cogdata import Dataset

    if root is None:
        from cogdata.simulate import SimulationConfig, simulate_dataset

        root = tmp / f"dataset-{realism}"
        started = time.perf_counter()
        config = SimulationConfig(
            n_subjects=1, seed=2024, duration_s=duration_s, sessions="braking", realism=realism
        )
        simulate_dataset(root, config)
        print(f"simulated {root} ({realism} realism) in {time.perf_counter() - started:.1f} s "
              "(not counted)")  # fmt: skip
    rec = Dataset(root).recordings()[0]
    return rec.eeg(preload=True), repr(rec)


def _fastest(runs: list[dict]) -> dict:
    """Per stage the fastest of ``runs`` (findings of the last run, the fastest times)."""
    best = dict(runs[-1])
    for stage in (s for s in best if not s.startswith("_")):
        fastest = min(runs, key=lambda f, stage=stage: f[stage]["seconds"])[stage]
        best[stage] = {**best[stage], "seconds": fastest["seconds"]}
    best["_total_s"] = sum(best[s]["seconds"] for s in best if not s.startswith("_"))
    return best


def _run(raw: mne.io.BaseRaw, config: dict | None) -> dict:
    """Run the stages on a copy of ``raw``; per stage also the process's user and system CPU
    seconds (``os.times`` between stage ends: with one thread, the work itself, which other
    jobs on the machine change far less than the wall clock)."""
    from analysis.preprocess.stages import run_stages

    mark = [os.times()]

    def cpu(stage: str, found: dict) -> None:
        now = os.times()
        found["user_s"] = now.user - mark[0].user
        found["system_s"] = now.system - mark[0].system
        mark[0] = now

    started = time.perf_counter()
    _, findings = run_stages(raw.copy(), config, callback=cpu)
    findings["_total_s"] = time.perf_counter() - started
    return findings


def _print(label: str, findings: dict) -> None:
    print(f"\n{label}")
    print(f"  {'stage':<14}{'seconds':>9}{'user s':>8}{'sys s':>7}{'peak MB':>10}")
    stages = {s: f for s, f in findings.items() if not s.startswith("_")}
    for stage, found in stages.items():
        print(f"  {stage:<14}{found['seconds']:>9.2f}{found.get('user_s', 0):>8.2f}"
              f"{found.get('system_s', 0):>7.2f}{found['peak_mb']:>10.0f}")  # fmt: skip
    peak = max(f["peak_mb"] for f in stages.values())
    user = sum(f.get("user_s", 0) for f in stages.values())
    system = sum(f.get("system_s", 0) for f in stages.values())
    print(f"  {'total':<14}{findings['_total_s']:>9.2f}{user:>8.2f}{system:>7.2f}{peak:>10.0f}")
    method = next(iter(findings.values()))["peak_mb_method"]
    print(f"  (peak MB: {method}; the process holds the recording and the imports too)")
    ica = findings["ica"]
    print(
        f"  ICA: {ica['n_components']} components of rank {ica['rank']}, "
        f"{ica['n_samples']} samples (decim {ica['decim']}), {ica['n_iter']} iterations, "
        f"{ica['n_excluded']} removed"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=None, help="existing dataset to use")
    parser.add_argument("--duration-s", type=float, default=360.0, help="simulated session (s)")
    parser.add_argument("--repeats", type=int, default=1, help="runs; the fastest is reported")
    parser.add_argument(
        "--threads", type=int, default=1,
        help="BLAS/OpenMP threads (threadpoolctl); 1, as the pipeline runs each recording",
    )  # fmt: skip
    parser.add_argument(
        "--unoptimised", action="store_true", help="also run the pre-optimisation ICA config"
    )
    parser.add_argument(
        "--linearity", action="store_true", help="also run the first half, to check time ~ duration"
    )
    parser.add_argument(
        "--previous-ica", action="store_true", help="also run the previous ICA size (7)"
    )
    parser.add_argument(
        "--compare-previous", action="store_true",
        help="also run the library calls the faster code replaced; print ratio and agreement",
    )  # fmt: skip
    parser.add_argument(
        "--study-rule", action="store_true",
        help="also run the study's removal rule (ica.rule = brain: fits the dipoles)",
    )  # fmt: skip
    parser.add_argument(
        "--realism", choices=("study", "easy"), default="study",
        help="the simulated session's realism level (cogreward simulate --realism)",
    )  # fmt: skip
    parser.add_argument(
        "--compare-realism", action="store_true",
        help="also simulate the other realism level (same seed) and run it: per-stage ratio",
    )  # fmt: skip
    args = parser.parse_args()
    mne.set_log_level("ERROR")
    logging.basicConfig(level=logging.WARNING)

    import_s = _warm_imports()
    # the temporary dataset must outlive the runs: mne keeps the file names of the raw
    with tempfile.TemporaryDirectory() as tmp:
        raw, label = _recording(args.root, args.duration_s, Path(tmp), args.realism)
        other = None
        if args.compare_realism and args.root is None:
            level = "easy" if args.realism == "study" else "study"
            other = (level, *_recording(None, args.duration_s, Path(tmp), level))
        from threadpoolctl import threadpool_limits

        print(f"BLAS/OpenMP threads: {args.threads} (--threads; load average before: "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())})")  # fmt: skip
        with threadpool_limits(limits=args.threads):
            best = _benchmark(raw, label, import_s, args)
            if other is not None:
                _compare_realism(args.realism, best, other, args.repeats)
        print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"\nprocess peak RSS over everything (ru_maxrss): {maxrss:.0f} MB")


def _benchmark(raw: mne.io.BaseRaw, label: str, import_s: float, args) -> None:
    duration = raw.n_times / raw.info["sfreq"]
    print(f"{label}: {duration:.0f} s, {len(raw.ch_names)} channels, {raw.info['sfreq']:g} Hz")
    print(f"imports (once per process, not in the totals): {import_s:.2f} s")

    runs = [_run(raw, None) for _ in range(max(1, args.repeats))]
    best = min(runs, key=lambda f: f["_total_s"])
    _print("defaults (analysis.preprocess.stages.DEFAULTS)", best)

    total = best["_total_s"]
    peak = max(f["peak_mb"] for s, f in best.items() if not s.startswith("_"))
    print("\nagainst the baseline measured before optimisation (same machine):")
    print(
        f"  total {total:.1f} s vs {BASELINE_TOTAL_S:.0f} s: x{BASELINE_TOTAL_S / total:.2f} "
        f"faster (goal <= {GOAL_TOTAL_S:.0f} s: {'met' if total <= GOAL_TOTAL_S else 'NOT met'})"
    )
    print(
        f"  peak {peak:.0f} MB vs {BASELINE_PEAK_MB:.0f} MB: x{BASELINE_PEAK_MB / peak:.2f} "
        f"smaller (goal <= {GOAL_PEAK_MB:.0f} MB: {'met' if peak <= GOAL_PEAK_MB else 'NOT met'})"
    )
    print(f"  ICA {best['ica']['seconds']:.1f} s vs {BASELINE_ICA_S:.0f} s")

    if args.linearity:
        half = raw.copy().crop(0.0, duration / 2.0, include_tmax=False)
        short = _run(half, None)
        print(
            f"\nlinearity: {duration / 2:.0f} s took {short['_total_s']:.1f} s, "
            f"{duration:.0f} s took {total:.1f} s: ratio {total / short['_total_s']:.2f} "
            "(2.00 = linear)"
        )

    if args.previous_ica:
        old = _run(raw, {"ica": {"n_components": 7}})
        _print("previous ICA size (n_components=7), same run", old)
        print(
            f"\n  defaults vs n_components=7, same run: total x{total / old['_total_s']:.2f}, "
            f"ICA x{best['ica']['seconds'] / old['ica']['seconds']:.2f}"
        )

    if args.study_rule:
        study = [_run(raw, {"ica": {"rule": "brain"}}) for _ in range(max(1, args.repeats))]
        study_best = min(study, key=lambda f: f["_total_s"])
        _print("the study's rule (ica.rule = brain, dipoles fitted), same run", study_best)
        saved = study_best["ica"]["seconds"] - best["ica"]["seconds"]
        print(
            f"\n  default (artifact rule, no dipoles) vs the study's rule, same run: ICA "
            f"{best['ica']['seconds']:.2f} s vs {study_best['ica']['seconds']:.2f} s "
            f"(saved {saved:.2f} s, x{study_best['ica']['seconds'] / best['ica']['seconds']:.2f}), "
            f"total {total:.2f} s vs {study_best['_total_s']:.2f} s; removed "
            f"{best['ica']['n_excluded']} vs {study_best['ica']['n_excluded']} components"
        )

    if args.compare_previous:
        _compare_previous(raw, args.repeats)

    if args.unoptimised:
        rank = best["ica"]["rank"]
        slow = _run(raw, {"ica": {"n_components": rank, "decim": 1}})
        _print(f"unoptimised ICA (n_components={rank}, decim=1), same run", slow)
        print(
            f"\n  defaults vs unoptimised, same run: total x{slow['_total_s'] / total:.2f}, "
            f"ICA x{slow['ica']['seconds'] / best['ica']['seconds']:.2f}"
        )
    return best


def _compare_realism(level: str, best: dict, other: tuple, repeats: int) -> None:
    """Run the stages on the other realism level's recording and print both, per stage."""
    other_level, raw, label = other
    runs = [_run(raw, None) for _ in range(max(1, repeats))]
    obest = min(runs, key=lambda f: f["_total_s"])
    _print(f"{other_level} realism, same run: {label}", obest)
    print(f"\n  per stage, {level} vs {other_level} realism, same process: wall s and CPU s "
          "(user + system)")  # fmt: skip
    stages = [s for s in best if not s.startswith("_")]

    def cpu(f: dict) -> float:
        return f.get("user_s", 0.0) + f.get("system_s", 0.0)

    for stage in stages:
        a, b = best[stage], obest[stage]
        print(f"    {stage:<14}{a['seconds']:>8.2f}{b['seconds']:>8.2f}{cpu(a):>8.2f}{cpu(b):>8.2f}"
              f"  CPU x{cpu(a) / cpu(b) if cpu(b) else float('nan'):.2f}")  # fmt: skip
    ta, tb = sum(cpu(best[s]) for s in stages), sum(cpu(obest[s]) for s in stages)
    print(f"    {'total':<14}{best['_total_s']:>8.2f}{obest['_total_s']:>8.2f}{ta:>8.2f}{tb:>8.2f}"
          f"  CPU x{ta / tb:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
