"""``cogreward``: the command line of the toolkit, one subcommand per stage.

Every subcommand takes ``--help``, exits non-zero with a one-line reason on bad input and never
leaves a half-written output (outputs are written to a temporary name and renamed).
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from cogdata.errors import DatasetError
from cogdata.eyetracking import MIN_SHARED_TRIGGERS, message_regex_problem
from cogdata.eyetracking import TOLERANCE_MS as EYELINK_TOLERANCE_MS
from cogdata.safety import bounded, describe_range
from rewardmodel import cli as reward_cli

logger = logging.getLogger("cogreward")

#: Most parallel workers any command accepts.
MAX_JOBS = 256


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose usage errors are one line (the option and the fix), exit 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _read_json(path: Path) -> dict:
    import json

    return json.loads(Path(path).read_text())


def _cmd_simulate(args: argparse.Namespace) -> int:
    from cogdata.simulate import SimulationConfig, simulate_dataset
    from cogdata.simulate.dataset import lost_on_overwrite

    config = SimulationConfig(
        n_subjects=args.subjects,
        seed=args.seed,
        duration_s=args.duration_s,
        sessions=args.sessions,
        realism=args.realism,
    )
    discard = args.overwrite and args.discard_derivatives
    lost = lost_on_overwrite(args.out) if discard else []
    root = simulate_dataset(
        args.out, config, n_jobs=args.n_jobs, scheduler=args.scheduler,
        overwrite=args.overwrite, discard_derivatives=discard, progress=not args.quiet,
    )  # fmt: skip
    if lost:
        print(f"discarded {', '.join(lost)} (--discard-derivatives): they described the "
              "dataset replaced")  # fmt: skip
    print(f"simulated {args.subjects} subject(s) into {root}")
    print(f"ground truth: {root / 'derivatives' / 'simulation'}")
    ceiling = _read_json(root / "derivatives" / "simulation" / "simulation.json")["bayes_ceiling"]
    if "active" in ceiling:
        print(
            f"Bayes ceiling of a frame-only classifier on the {ceiling['n_active']} active brake "
            f"trials: {100 * ceiling['active']:.1f} % (true high fraction "
            f"{100 * ceiling['high_fraction_active']:.1f} %)"
        )
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from cogdata import io
    from cogdata.validation import declared_layout, validate

    layout = args.layout
    if layout is None:
        try:
            layout = declared_layout(io.read_json(Path(args.root) / "dataset_description.json"))
        except DatasetError:
            layout = "bids"  # validate() reports the missing or broken file
    problems = validate(
        args.root, layout=layout, read_signals=not args.quick, progress=not args.quiet
    )
    rules = "the study layout" if layout == "study" else "plain BIDS EEG"
    for problem in problems:
        print(f"{args.root}/{problem}", file=sys.stdout)
    if problems:
        print(f"{len(problems)} problem(s) in {args.root} (checked as {rules})", file=sys.stderr)
        return 1
    print(f"{args.root}: valid ({rules})")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from cogdata.dataset import Dataset
    from cogdata.info import format_summary

    print(format_summary(Dataset(args.root)))
    return 0


def _eyelink_label(entity: str, prefix: str):
    """An ``argparse`` type: a BIDS label (letters and digits), as the file names carry it."""
    from cogdata.entities import check_entity

    def parse(text: str) -> str:
        try:
            return check_entity(entity, text)
        except DatasetError:
            bare = text.removeprefix(f"{prefix}-")
            hint = (
                f"pass {bare!r}, without '{prefix}-'"
                if bare != text and bare.isalnum()
                else f"give the label as it appears after '{prefix}-' in the file names"
            )
            raise argparse.ArgumentTypeError(
                f"{text!r} is not a {entity} label (letters and digits only): {hint}"
            ) from None  # fmt: skip

    parse.__name__ = f"{entity} label"
    return parse


def _eyelink_message_regex(text: str) -> str:
    """An ``argparse`` type: a regular expression with a group (the trigger code)."""
    problem = message_regex_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return text


def _cmd_import_eyelink(args: argparse.Namespace) -> int:
    from cogdata.dataset import Dataset
    from cogdata.entities import RecordingKey
    from cogdata.eyetracking import import_eyelink

    dataset = Dataset(args.root)
    matches = dataset.recordings(subject=args.subject, task=args.task, acq=args.acq, run=args.run)
    if len(matches) != 1:
        what = RecordingKey(args.subject, args.task, args.acq, args.run).label
        listed = [r.key.label for r in (matches or dataset)]
        shown = ", ".join(listed[:6]) + (f" ... ({len(listed)} in all)" if len(listed) > 6 else "")
        if matches:
            problem = f"has {len(matches)} recordings of {what}: pass --acq and --run ({shown})"
        else:
            problem = (f"has no recording {what}: check --subject, --task, --acq and --run "
                       f"(it has: {shown or 'none'})")  # fmt: skip
        raise DatasetError(args.root, problem)
    rec = matches[0]
    path, found = import_eyelink(
        args.asc, rec, message_regex=args.message_regex, tolerance_s=args.tolerance_ms / 1000.0,
        overwrite=args.overwrite, eye=args.eye,
    )  # fmt: skip
    missing = f", {found['missing_samples']} missing" if found.get("missing_samples") else ""
    print(
        f"{rec.key.label}: {found['n_samples']} gaze samples on the EEG clock "
        f"({found['n_shared_events']} shared triggers, largest misfit "
        f"{found['max_residual_ms']:.2f} ms; {found['blink_samples']} blink and "
        f"{found['lost_samples']} lost{missing} samples marked NaN) -> {path}"
    )
    if found.get("bids_version_raised"):
        print(f"BIDSVersion raised {found['bids_version_raised']} (eye-tracking physio)")
    return 0


def _cmd_preprocess(args: argparse.Namespace) -> int:
    from analysis.preprocess.config import ConfigError, load_config
    from analysis.preprocess.runner import preprocess_dataset

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    outcomes = preprocess_dataset(
        args.root, config, subjects=args.subjects, tasks=args.tasks, n_jobs=args.n_jobs,
        scheduler=args.scheduler, report=not args.no_report, force=args.force,
        progress=not args.quiet,
    )  # fmt: skip
    failed = [o for o in outcomes if o.status == "failed"]
    done = sum(o.status == "done" for o in outcomes)
    cached = sum(o.status == "cached" for o in outcomes)
    for o in failed:
        print(f"error: {o.error}", file=sys.stderr)
    out = Path(args.root) / "derivatives" / "cogpipe"
    print(f"preprocessed {done}, up to date {cached}, failed {len(failed)} of {len(outcomes)} "
          f"recording(s); outputs and reports in {out}")  # fmt: skip
    if failed:
        print(f"failed: {', '.join(o.recording for o in failed)}", file=sys.stderr)
        return 1
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="cogreward",
        description="Neuro-cognitive reward modelling in driving: dataset, EEG pipeline, ERP "
        "statistics, labels, reward model and TD3 benchmark.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log more")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "simulate",
        help="write a simulated dataset with known ground truth",
        description="Simulate a multimodal driving EEG dataset (BIDS + scene frames) with its "
        "ground truth in derivatives/simulation/. Same seed, same bytes.",
    )
    p.add_argument("--out", required=True, type=Path, help="dataset root to create")
    p.add_argument("--subjects", type=bounded(int, 1, 1000), default=2,
                   help="number of participants, 1-1000 (default 2)")  # fmt: skip
    p.add_argument("--seed", type=bounded(int, 0, 2**32 - 1), default=0,
                   help="random seed, 0-4294967295 (default 0)")  # fmt: skip
    p.add_argument(
        "--duration-s", type=bounded(float, 20, 86400), default=360.0,
        help="seconds per recording, 20-86400 (default 360, the study's ~6 minutes)",
    )  # fmt: skip
    p.add_argument(
        "--sessions", default="all",
        help="'all' (the study's five sessions) or 'braking' (the four emergency-braking ones)",
    )  # fmt: skip
    p.add_argument(
        "--realism", choices=("study", "easy"), default="study",
        help="'study' (default): graded P3s, 10-20 uV background, bad channels of every kind "
        "(Cz/Pz included), blinks and partial glances in trial windows; 'easy': strong "
        "bimodal P3s and clean trial windows (the fast tests' level); docs/simulator.md",
    )  # fmt: skip
    p.add_argument("--n-jobs", type=bounded(int, 1, MAX_JOBS), default=1,
                   help=f"parallel workers (joblib), 1-{MAX_JOBS} (default 1)")  # fmt: skip
    p.add_argument(
        "--scheduler", default=None,
        help="Dask scheduler address (tcp://host:port): participants run as tasks on that "
        "cluster (same bytes; --n-jobs unused); --out must be on a file system the workers "
        "share",
    )  # fmt: skip
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a previous dataset written by `cogreward simulate` at --out",
    )
    p.add_argument(
        "--discard-derivatives", action="store_true",
        help="with --overwrite: also replace a dataset that holds other tools' results "
        "(derivatives/cogpipe, derivatives/erp, ...) or files of yours, which describe the "
        "old dataset and are lost; without it such a dataset is refused, listing them",
    )  # fmt: skip
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser(
        "validate",
        help="check a dataset (schemas, streams, one clock)",
        description="Validate a dataset in two levels. Plain BIDS EEG: dataset description, "
        "participants, scans, EEG sidecars and channels, events (onset, duration), safe entity "
        "labels, and the loader's consistency checks (sample counts, NaNs, events and streams "
        "inside the recording, frames vs index). The study layout adds its rules (events "
        "brake_onset/response with trial numbers, gaze and vehicle physio schemas, scene "
        'frames) when dataset_description.json declares "CognitiveRewardLayout": "study" '
        "(the simulator writes it) or with --layout study. Exit 0 when valid, 1 with one line "
        "per problem otherwise.",
    )
    p.add_argument("root", type=Path, help="dataset root")
    p.add_argument(
        "--layout", choices=("bids", "study"), default=None,
        help="rules to apply (default: the layout the dataset declares, else bids)",
    )  # fmt: skip
    p.add_argument("--quick", action="store_true", help="do not read every EEG sample")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_validate)

    p = sub.add_parser(
        "info",
        help="summarise a dataset",
        description="Print subjects, tasks, durations, trial counts and disk size.",
    )
    p.add_argument("root", type=Path, help="dataset root")
    p.set_defaults(func=_cmd_info)

    p = sub.add_parser(
        "import-eyelink",
        help="import an EyeLink .edf recording or .asc export as a recording's gaze (on the "
        "EEG clock)",
        description="Read an EyeLink .edf recording (eyelinkio, the 'eyelink' extra; no "
        "conversion needed) or its .asc export (mne.io.read_raw_eyelink), put it on the EEG "
        "clock through the trigger messages that match the recording's EEG events "
        "(trial_type or value; offset and drift fitted), mark blinks and lost samples (NaN) "
        "and write the recording's BIDS eye-tracking physio file. Refused, with nothing "
        "changed: a file that is not a regular, complete EyeLink .edf or .asc (an EEG file in "
        "the European Data Format is named as one), whose sampling rate disagrees with its "
        f"timestamps, or with fewer than {MIN_SHARED_TRIGGERS} shared triggers.",
    )
    p.add_argument("asc", type=Path, metavar="EYELINK",
                   help="EyeLink .edf recording or its .asc export")  # fmt: skip
    p.add_argument("root", type=Path, help="dataset root")
    p.add_argument("--subject", required=True, type=_eyelink_label("subject", "sub"),
                   help="subject label, letters and digits (01, not sub-01)")  # fmt: skip
    p.add_argument("--task", required=True, type=_eyelink_label("task", "task"),
                   help="task label, letters and digits")  # fmt: skip
    p.add_argument("--acq", default=None, type=_eyelink_label("acq", "acq"),
                   help="acq label, if the recording has one")  # fmt: skip
    p.add_argument("--run", default=None, type=bounded(int, 0, 9999),
                   help="run number, 0-9999, if the recording has one")  # fmt: skip
    p.add_argument(
        "--message-regex", default=None, type=_eyelink_message_regex,
        help="regular expression with one group taking the trigger code out of a message, "
        "e.g. 'TRIGGER (\\d+)' (default: the message or its last word)",
    )  # fmt: skip
    lo, hi = EYELINK_TOLERANCE_MS
    p.add_argument(
        "--tolerance-ms", type=bounded(float, lo, hi, lo_open=True), default=5.0,
        help="largest misfit of a shared trigger after alignment, in "
        f"{describe_range(lo, hi, lo_open=True)} ms (default 5)",
    )  # fmt: skip
    p.add_argument("--eye", choices=("left", "right"), default=None,
                   help="the eye to import from a binocular recording (default: the one "
                   "eye a monocular recording has)")  # fmt: skip
    p.add_argument("--overwrite", action="store_true", help="replace an existing gaze file")
    p.set_defaults(func=_cmd_import_eyelink)

    p = sub.add_parser(
        "preprocess",
        help="clean the EEG with the study's pipeline (derivatives/cogpipe)",
        description="Band-pass, resample, line-noise removal, bad channels, ASR, interpolation "
        "+ average reference, ICA with ICLabel and dipole fits; writes cleaned FIF, a log, "
        "provenance and an HTML report per recording under derivatives/cogpipe/. Recordings "
        "already cleaned with the same inputs and config are skipped.",
    )
    p.add_argument("root", type=Path, help="dataset root")
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="TOML file overriding the defaults (see analysis/preprocess/default_config.toml)",
    )
    p.add_argument("--subjects", nargs="+", default=None, help="only these subject labels")
    p.add_argument("--tasks", nargs="+", default=None, help="only these tasks")
    p.add_argument("--n-jobs", type=bounded(int, 1, MAX_JOBS), default=1,
                   help=f"parallel recordings (joblib), 1-{MAX_JOBS} (default 1)")  # fmt: skip
    p.add_argument(
        "--scheduler",
        default=None,
        help="Dask scheduler address (tcp://host:port) to run on a cluster",
    )
    p.add_argument("--no-report", action="store_true", help="skip the HTML reports")
    p.add_argument("--force", action="store_true", help="ignore the cache")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_preprocess)
    from analysis.cli import add_parsers as add_analysis_parsers

    add_analysis_parsers(sub)
    reward_cli.add_parser(sub)
    from rl_demo.bench.cli import add_parsers as add_bench_parsers
    from rl_demo.prefs.cli import add_parser as add_prefs_parser

    add_bench_parsers(sub)  # bench-rl, bench-rl-replay
    add_prefs_parser(sub)
    from cogreward.report.cli import add_parser as add_report_parser

    add_report_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError, KeyError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"error: {msg}", file=sys.stderr)
        return 2
    except PermissionError as exc:  # checked before work; this is the last line of defence
        where = exc.filename or "the output"
        print(f"error: {where}: permission denied: choose a writable location", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
