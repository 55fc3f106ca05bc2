"""The ``erp``, ``labels``, ``export`` and ``power`` subcommands of ``cogreward``."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from cogdata.safety import bounded

from .erp.epochs import DEFAULTS as EPOCH_DEFAULTS
from .erp.labels import DEFAULTS as LABEL_DEFAULTS
from .erp.labels import STUDY_RULE
from .erp.run_erp import MAX_JOBS, N_PERMUTATIONS


def _floats(text: str, lo: float = -5.0, hi: float = 5.0) -> list[float]:
    """Comma-separated finite numbers within [lo, hi] (windows in s: [-5, 5])."""
    try:
        values = [float(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers like 0.3,0.5") from None
    if not values or not all(math.isfinite(v) and lo <= v <= hi for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: give numbers in [{lo:g}, {hi:g}]")
    return values


def _ints(text: str) -> list[int]:
    """Comma-separated frame offsets in [-100, 100]."""
    try:
        values = [int(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected integers like -2,-1,0") from None
    if not values or not all(-100 <= v <= 100 for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: give 1-16 integers in [-100, 100]")
    return values


def _names(text: str) -> list[str]:
    """``"Cz,Pz"`` or ``"Cz Pz"``; with commas, names may hold spaces (``"EEG 021,EEG 056"``)."""
    parts = text.split(",") if "," in text else text.split()
    return [v.strip() for v in parts if v.strip()]


def _add_epoch_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("epochs and trial rejection")
    g.add_argument(
        "--source",
        choices=("clean", "raw"),
        default=EPOCH_DEFAULTS["source"],
        help="cleaned recordings of `cogreward preprocess` (default) or the raw data, "
        "band-passed only (a quick look, not the study's cleaning)",
    )
    g.add_argument(
        "--event",
        default=EPOCH_DEFAULTS["event"],
        help="trial_type(s) to epoch, with MNE's tag semantics: 'auditory' selects "
        "auditory/left and auditory/right; a list: 'auditory,visual' (default brake_onset)",
    )
    g.add_argument("--tmin", type=bounded(float, -5, 5), default=EPOCH_DEFAULTS["tmin"],
                   help="epoch start, s, -5 to 5 (default %(default)s)")  # fmt: skip
    g.add_argument("--tmax", type=bounded(float, -5, 5), default=EPOCH_DEFAULTS["tmax"],
                   help="epoch end, s, -5 to 5 (default %(default)s)")  # fmt: skip
    g.add_argument(
        "--no-gaze-check",
        action="store_true",
        help="keep trials whatever the gaze (default: drop trials not looking at the lead vehicle)",
    )
    g.add_argument(
        "--gaze-window",
        type=_floats,
        default=EPOCH_DEFAULTS["gaze_window_s"],
        help="gaze window around onset, s, each in [-5, 5] (default -0.2,0.5)",
    )
    g.add_argument(
        "--aoi-margin-px",
        type=bounded(float, 0, 2000),
        default=EPOCH_DEFAULTS["aoi_margin_px"],
        help="lead-vehicle AOI margin, display pixels, 0-2000 (default 100)",
    )
    g.add_argument(
        "--min-on-fraction",
        type=bounded(float, 0, 1),
        default=EPOCH_DEFAULTS["min_on_fraction"],
        help="fraction of valid gaze samples that must be on the lead, 0-1 (default 0.5)",
    )
    g.add_argument("--subjects", nargs="+", default=None, help="only these subject labels")
    g.add_argument(
        "--task", default=None, help="only this task (default: every task with the event)"
    )
    g.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _epoch_params(args: argparse.Namespace) -> dict:
    if len(args.gaze_window) != 2:
        raise ValueError(f"--gaze-window {args.gaze_window}: give two numbers, start,stop (s)")
    return {
        **EPOCH_DEFAULTS,
        "event": args.event, "tmin": args.tmin, "tmax": args.tmax, "source": args.source,
        "baseline": [args.tmin, 0.0] if args.tmin < 0 else None,
        "gaze_check": not args.no_gaze_check, "gaze_window_s": list(args.gaze_window),
        "aoi_margin_px": args.aoi_margin_px, "min_on_fraction": args.min_on_fraction,
    }  # fmt: skip


def _check_label_options(args: argparse.Namespace) -> None:
    """Refuse, naming the option, a ``labels`` window that is not start,stop and an empty
    channel or condition list (before: messages naming the setting, or exit 1)."""
    window = args.window
    if window is not None and (len(window) != 2 or not window[0] < window[1]):
        shown = ",".join(f"{v:g}" for v in window)
        raise ValueError(f"--window {shown}: give start,stop in s with start < stop, e.g. "
                         "0.3,0.5")  # fmt: skip
    if args.channels is not None and not args.channels:
        raise ValueError("--channels: name at least one channel, e.g. Pz or Cz,CPz,Pz")
    if not args.conditions:
        raise ValueError("--conditions: name active, passive (comma-separated) or all")


def _cmd_labels(args: argparse.Namespace) -> int:
    from .erp.labels import LabelError
    from .erp.outputs import out_dir
    from .erp.run_labels import run_labels

    _check_label_options(args)
    rule = dict(STUDY_RULE) if args.study_rule else dict(LABEL_DEFAULTS)
    for key, value in (("channels", args.channels), ("measure", args.measure),
                       ("window_s", args.window), ("moving_average", args.moving_average),
                       ("threshold_uv", args.threshold_uv)):  # fmt: skip
        if value is not None:
            rule[key] = value
    if args.balance is not None:
        rule["balance"] = args.balance
    elif args.threshold_uv is not None:
        rule["balance"] = False  # an explicit threshold means: use it
    try:
        summary = run_labels(
            args.root,
            epoch_params=_epoch_params(args),
            rule=rule,
            subjects=args.subjects,
            task=args.task,
            conditions=args.conditions,
            progress=not args.quiet,
        )
    except LabelError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    bal = summary["class_balance"]
    n = summary["n_trials"]
    conditions = summary["conditions"]
    conditions = conditions if isinstance(conditions, str) else ",".join(conditions)
    print(
        f"labelled {summary['n']} {conditions} trials: {bal['high']} high / {bal['low']} low "
        f"(threshold {summary['threshold_uv']:.3f} uV, {summary['threshold_source']}; "
        f"{summary['rule']['measure']} of {','.join(summary['rule']['channels'])} "
        f"{summary['rule']['window_s'][0]:g}-{summary['rule']['window_s'][1]:g} s)"
    )
    print(
        f"trials: {n['total']} total, {n['kept']} kept, {n['dropped_gaze']} dropped (gaze), "
        f"{n['dropped_artifact']} dropped (artifact), {n['dropped_edge']} dropped (edge)"
        + (
            f", {n['dropped_duplicate']} dropped (duplicate event)"
            if n.get("dropped_duplicate")
            else ""
        )  # fmt: skip
    )
    for subject in summary.get("subjects_without_kept_trials", []):
        print(f"warning: sub-{subject} has no kept trial: it has no labels", file=sys.stderr)
    agree = summary.get("agreement_with_simulation")
    if agree and agree.get("n"):
        print(
            f"agreement with the simulator's true class: {100 * agree['accuracy']:.1f} % "
            f"of {agree['n']} trials (ceiling of these class counts "
            f"{100 * agree['balance_ceiling']:.1f} %)"
        )
        if "measure_vs_true_amplitude" in agree and "measure_dprime" in agree:
            print(
                f"measure vs true amplitude: r = {agree['measure_vs_true_amplitude']['r']:.2f}; "
                f"single-trial SNR d' = {agree['measure_dprime']:.2f} "
                f"({agree['measure_separation_uv']:.2f} uV between true classes, noise SD "
                f"{agree['measure_noise_sd_uv']:.2f} uV: about "
                f"{100 * agree['agreement_expected_from_dprime']:.0f} % expected)"
            )
    print(f"wrote {out_dir(args.root) / 'labels.tsv'} and labels.json")
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from cogdata.export import FrameExport, export_frames

    from .erp.outputs import out_dir
    from .erp.run_labels import labels_for_export

    labels_path = args.labels or out_dir(args.root) / "labels.tsv"
    table = labels_for_export(Path(labels_path))
    if table["label"].nunique() < 2:
        print(
            f"error: {labels_path}: every labelled trial is '{table['label'].iloc[0]}': "
            "relabel with `cogreward labels --balance`",
            file=sys.stderr,
        )
        return 1
    out = export_frames(
        args.root,
        table,
        args.out,
        frame_offsets=args.offsets,
        unlabelled_every_s=args.unlabelled_every_s,
        overwrite=args.overwrite,
        labels_path=labels_path,
        progress=not args.quiet,
    )
    exp = FrameExport(out)
    print(repr(exp))
    print(f"class balance {json.dumps(exp.meta['class_balance'])}; wrote {out}")
    return 0


def _cmd_erp(args: argparse.Namespace) -> int:
    from .erp.outputs import out_dir
    from .erp.run_erp import run_erp

    stats = run_erp(
        args.root,
        epoch_params=_epoch_params(args),
        channels=args.channels,
        condition_column=args.condition_column,
        conditions=args.conditions,
        n_permutations=args.n_permutations,
        seed=args.seed,
        n_jobs=args.n_jobs,
        latency_window=args.latency_window,
        rt_bins=args.rt_bins,
        subjects=args.subjects,
        task=args.task,
        spatial=not args.no_spatial,
        progress=not args.quiet,
        component=args.component,
        peak_polarity=args.peak_polarity,
    )
    for line in stats.get("_summary_lines", []):
        print(line)
    print(f"wrote {out_dir(args.root)} (stats.json, trials.tsv, figures/)")
    return 0


def add_parsers(sub) -> None:
    """Register ``erp``, ``labels``, ``export`` and ``power`` on the ``cogreward`` subparsers."""
    p = sub.add_parser(
        "erp",
        help="ERPs, cluster permutation tests, latency vs RT, figures (derivatives/erp)",
        description="Epoch the cleaned recordings around an event (brake onsets by default; "
        "any event type with --event; gaze and artifact checks), average per subject and "
        "condition, test the two conditions (active vs passive, or two event types such as "
        "--conditions auditory,visual) with cluster permutation tests (per channel, "
        "spatio-temporal, and paired at the group level), find each condition's peak of the "
        "component in its window (the P3 by default; --component N1 --peak-window 0.07,0.15 "
        "for an N1, found as the window's minimum), correlate its single-trial latency with "
        "reaction time, and write stats.json, trials.tsv, figures and provenance under "
        "derivatives/erp/. Steps without their data (gaze, reaction times) are skipped with "
        "one line each; stats.json lists what ran under 'steps'.",
    )
    p.add_argument("root", type=Path, help="dataset root")
    p.add_argument(
        "--channels",
        type=_names,
        default=None,
        help="channels of interest by name, e.g. 'Cz,Pz' or 'EEG 021,EEG 031' (default Cz,Pz, "
        "or the channels nearest to them in another montage)",
    )
    p.add_argument(
        "--condition-column",
        default=None,
        help="metadata column that holds the conditions (default control; without it, "
        "conditions that match event types compare those event types)",
    )
    p.add_argument(
        "--conditions",
        type=_names,
        default=["active", "passive"],
        help="the two conditions to compare: levels of --condition-column, or event types "
        "with MNE's tag semantics, e.g. auditory,visual (default active,passive)",
    )
    p.add_argument("--n-permutations", type=bounded(int, *N_PERMUTATIONS), default=10000,
                   help=f"permutations, {N_PERMUTATIONS[0]}-{N_PERMUTATIONS[1]} (default "
                   "10000)")  # fmt: skip
    p.add_argument("--seed", type=bounded(int, 0, 2**32 - 1), default=0,
                   help="permutation seed, 0-4294967295 (default 0)")  # fmt: skip
    p.add_argument("--n-jobs", type=bounded(int, 1, MAX_JOBS), default=1,
                   help=f"parallel permutation jobs, 1-{MAX_JOBS} (default 1)")  # fmt: skip
    p.add_argument(
        "--peak-window",
        "--latency-window",
        dest="latency_window",
        metavar="START,STOP",
        type=_floats,
        default=[0.25, 0.6],
        help="search window of the component's peak (and of the single-trial latencies), s, "
        "each in [-5, 5] (default 0.25,0.6, the P3's)",
    )
    p.add_argument(
        "--component",
        default="P3",
        metavar="NAME",
        help="name of the component in --peak-window, used in stats.json, the summary and the "
        "figures, e.g. N1, P2, N400 (default P3)",
    )
    p.add_argument(
        "--peak-polarity",
        choices=("auto", "pos", "neg", "abs"),
        default="auto",
        help="the peak is the window's maximum (pos), minimum (neg) or largest magnitude "
        "(abs); auto (default) takes it from --component: P... pos, N... neg, else abs",
    )
    p.add_argument(
        "--rt-bins",
        type=bounded(int, 2, 50),
        default=5,
        help="RT quantile bins per subject for the binned latency-RT analysis, 2-50 (default 5)",
    )
    p.add_argument(
        "--no-spatial", action="store_true", help="skip the spatio-temporal test over all channels"
    )
    _add_epoch_options(p)
    p.set_defaults(func=_cmd_erp)

    p = sub.add_parser(
        "labels",
        help="label each kept trial high/low ERP (derivatives/erp/labels.tsv)",
        description="The study's label rule with its parameters: a moving average of N "
        "samples, a measure (peak-to-peak, mean or peak) of a channel or channel mean in a "
        "window, and a threshold; --balance picks the threshold giving a 50/50 split. The "
        "defaults are the measure that best recovers the simulator's classes (mean 300-500 ms "
        "of a centro-parietal mean, balanced); --study-rule is the literal rule (Pz, "
        "peak-to-peak, 1.7 uV). Always reports the threshold and the class balance.",
    )
    p.add_argument("root", type=Path, help="dataset root")
    p.add_argument(
        "--study-rule",
        action="store_true",
        help="start from the study's rule (Pz, ptp 250-600 ms, 1.7 uV, no balance)",
    )
    p.add_argument(
        "--channels",
        type=_names,
        default=None,
        help=f"channel or channels to average (default {','.join(LABEL_DEFAULTS['channels'])})",
    )
    p.add_argument(
        "--measure",
        choices=("ptp", "mean", "peak"),
        default=None,
        help="ERP measure (default mean)",
    )
    p.add_argument("--window", type=_floats, default=None,
                   help="measure window, s, each in [-5, 5] (default 0.3,0.5)")  # fmt: skip
    p.add_argument("--moving-average", type=bounded(int, 1, 1000), default=None,
                   help="samples, 1-1000 (default 20)")  # fmt: skip
    p.add_argument(
        "--threshold-uv",
        type=bounded(float, -1000, 1000),
        default=None,
        help="fixed threshold in uV, -1000 to 1000 (implies --no-balance unless --balance)",
    )
    p.add_argument(
        "--balance",
        dest="balance",
        action="store_true",
        default=None,
        help="threshold = median of the measure: a 50/50 split (the default)",
    )
    p.add_argument(
        "--no-balance", dest="balance", action="store_false", help="use --threshold-uv as given"
    )
    p.add_argument(
        "--conditions",
        type=_names,
        default=["active"],
        help="control modes to label, comma-separated, or 'all' (default active: the driving "
        "sessions; the balanced threshold is computed on them)",
    )
    _add_epoch_options(p)
    p.set_defaults(func=_cmd_labels)

    p = sub.add_parser(
        "export",
        help="export labelled frame stacks for the reward model",
        description="For every labelled trial (derivatives/erp/labels.tsv), the stack of "
        "consecutive segmentation frames at onset, with its label; plus unlabelled stacks "
        "sampled away from the brake onsets of the same recordings (kind=unlabelled). Writes "
        "manifest.parquet, frames.npy (uint8 N x K x H x W, memory-mappable), export.json and "
        "provenance.json into --out.",
    )
    p.add_argument("root", type=Path, help="dataset root")
    p.add_argument("--out", type=Path, required=True, help="export folder to create")
    p.add_argument(
        "--labels",
        type=Path,
        default=None,
        help="labels table (default ROOT/derivatives/erp/labels.tsv)",
    )
    p.add_argument(
        "--offsets",
        type=_ints,
        default=[-2, -1, 0],
        help="frames per stack relative to the frame at onset, 1-16 distinct integers in "
        "[-100, 100] (default -2,-1,0)",
    )
    p.add_argument(
        "--unlabelled-every-s",
        type=bounded(float, 0, 3600),
        default=2.0,
        help="one unlabelled stack every N s away from onsets, 0 (none) or 0.1-3600 (default 2)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a previous export of `cogreward export` at --out (recognised by its "
        "provenance.json); nothing else is replaced. --out may not be, contain or lie inside "
        "the dataset (except under ROOT/derivatives/) or the labels table",
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_export)
    _add_power_parser(sub)


def _subject_counts(text: str) -> list[int]:
    """``--subjects 10,20,40``: numbers of subjects, each 1-500, each once."""
    from .power import MAX_SUBJECTS

    try:
        values = [int(v) for v in text.replace(",", " ").split()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers like 10,20,40") from None
    if not values or not all(1 <= v <= MAX_SUBJECTS for v in values):
        raise argparse.ArgumentTypeError(f"{text!r}: give subject counts in 1-{MAX_SUBJECTS}")
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"{text!r}: give each number of subjects once")
    return values


def _cmd_power(args: argparse.Namespace) -> int:
    from .power import PowerSettings, parse_effects, run_power
    from .power_summary import summary_paragraph

    settings = PowerSettings(
        duration_s=args.duration_s, realism=args.realism, effects=parse_effects(args.effect),
        n_permutations=args.n_permutations, seed=args.seed,
        model_accuracy=args.model_accuracy, model_epochs=args.model_epochs,
    )  # fmt: skip
    table = run_power(
        args.out, args.subjects, n_sim=args.n_sim, settings=settings, n_jobs=args.n_jobs,
        scheduler=args.scheduler, overwrite=args.overwrite, progress=not args.quiet,
    )  # fmt: skip
    if not table.empty:
        print((args.out / "power.md").read_text(), end="")
    print(summary_paragraph(table, args.out))
    return 0


def _add_power_parser(sub) -> None:
    from .power import MAX_JOBS, MAX_SIMULATIONS, MAX_SUBJECTS

    p = sub.add_parser(
        "power",
        help="power analysis: repeated simulated studies, the chance of detecting the effects "
        "at N subjects",
        description="For each number of subjects and each of --n-sim simulations: simulate a "
        "braking-only study (4 sessions per subject) into a scratch folder inside OUT, clean "
        "it with the default preprocessing, run the study's tests (the trial-level and the "
        "paired cluster permutation tests of active vs passive, read at Pz over 300-500 ms, "
        "and the latency-RT correlation), label the active trials with the default rule of "
        "`cogreward labels` and compare the labels with the simulator's true class (and, with "
        "--model-accuracy, cross-validate the light reward model on the exported frames); "
        "then remove the scratch folder. Reads nothing but the simulator's defaults. Writes "
        "OUT/runs/n{N}-sim{I}.json (one per study, as it finishes), OUT/power_runs.csv (all "
        "of them), OUT/power.csv and OUT/power.md (per number of subjects: the power of each "
        "test with its 95 % Clopper-Pearson interval, the labels' and the model's mean "
        "accuracy against the truth with a 95 % t interval, the mean Bayes ceiling), "
        "OUT/power.png and OUT/provenance.json. A killed run resumes where it stopped (same "
        "OUT, same configuration); OUT holding another configuration is refused unless "
        "--overwrite. Study (N, I) is seeded with SeedSequence([SEED, N, I]) (docs/power.md).",
    )
    p.add_argument("--subjects", type=_subject_counts, required=True,
                   help=f"numbers of subjects per study, comma-separated, each 1-{MAX_SUBJECTS}, "
                   "e.g. 10,20,40")  # fmt: skip
    p.add_argument("--out", type=Path, required=True,
                   help="output folder: new, empty, or a power output to resume")  # fmt: skip
    p.add_argument("--n-sim", type=bounded(int, 1, MAX_SIMULATIONS), default=50,
                   help=f"simulated studies per number of subjects, 1-{MAX_SIMULATIONS} "
                   "(default 50)")  # fmt: skip
    p.add_argument("--realism", default=None, metavar="LEVEL",
                   help="simulator realism level, easy or study, where the simulator has "
                   "levels (default: the simulator's default level)")  # fmt: skip
    p.add_argument("--effect", action="append", default=None, metavar="NAME=VALUE",
                   help="override a simulator knob, e.g. p3_graded_range_uv=8 (study level) "
                   "or p3_induced_uv=12 (easy level), p3_latency_rt_slope=0.05; repeat or "
                   "comma-separate for several; any float "
                   "field of SimulationConfig or of the realism level (an unknown name lists "
                   "known ones); recorded in provenance.json (default: none)")  # fmt: skip
    p.add_argument("--duration-s", type=bounded(float, 20, 3600), default=360.0,
                   help="seconds per session, 20-3600 (default 360, the study's)")  # fmt: skip
    p.add_argument("--n-permutations", type=bounded(int, 100, 100_000), default=1000,
                   help="permutations per test, 100-100000 (default 1000)")  # fmt: skip
    p.add_argument("--seed", type=bounded(int, 0, 2**32 - 1), default=0,
                   help="master seed, 0-4294967295 (default 0)")  # fmt: skip
    p.add_argument("--model-accuracy", action="store_true",
                   help="also export the labelled frames and cross-validate the light reward "
                   "model (needs torch; costly, default off)")  # fmt: skip
    p.add_argument("--model-epochs", type=bounded(int, 1, 1000), default=8,
                   help="epochs per fold of the light model with --model-accuracy, 1-1000 "
                   "(default 8)")  # fmt: skip
    p.add_argument("--n-jobs", type=bounded(int, 1, MAX_JOBS), default=1,
                   help=f"studies at once (joblib), 1-{MAX_JOBS} (default 1)")  # fmt: skip
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="Dask scheduler address (tcp://host:port): run the studies on that "
                   "cluster instead (checked before anything is written; OUT on a file system "
                   "the workers share is not needed, their scratch is their own)")  # fmt: skip
    p.add_argument("--overwrite", action="store_true",
                   help="discard the runs of another configuration in OUT (a previous power "
                   "output only) and start again")  # fmt: skip
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_power)
