"""``cogreward report``: one self-contained HTML file of a study's findings.

Registered in :mod:`cogreward.cli` through :func:`add_parser`.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``report`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "report",
        help="write one self-contained HTML report of a study's findings",
        description="Gather a study's results into one HTML file that opens offline (figures "
        "and tables embedded, no external resource), built on mne.Report: 1. the dataset "
        "(subjects, sessions, recordings, trials, durations); 2. the cleaning of each "
        "recording (bad channels and why, ASR, ICA components removed and why, a link to its "
        "MNE report); 3. the ERP statistics (figures with the significant clusters, the "
        "cluster tests, latency vs reaction time); 4. the labels, their balance and, on "
        "simulated data, their agreement with the truth; 5. the reward model's "
        "cross-validation with the control and the ceilings (--model); 6. Table 2 with the "
        "reference drivers and confidence intervals, training curves and attention maps "
        "(--bench-rl). Each section shows the provenance of its inputs; a step without "
        "output says 'Not run' with the command that produces it. Writes OUT atomically and "
        "OUT's <stem>_provenance.json beside it; replaces only a previous report.",
    )
    p.add_argument("root", type=Path, help="dataset root")
    p.add_argument("--bench-rl", type=Path, default=None, metavar="DIR",
                   help="a `cogreward bench-rl` output folder (section 6)")  # fmt: skip
    p.add_argument("--model", type=Path, default=None, metavar="DIR",
                   help="a `cogreward train-reward` output folder (section 5)")  # fmt: skip
    p.add_argument("--out", required=True, type=Path,
                   help="the .html file to write (e.g. report.html)")  # fmt: skip
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``report``; bad input raises (the CLI prints one line and exits 2)."""
    from .build import build_report

    result = build_report(args.root, args.out, bench_rl=args.bench_rl, model=args.model,
                          progress=not args.quiet)  # fmt: skip
    states = result["sections"]
    filled = sum(s == "filled" for s in states.values())
    not_run = [t for t, s in states.items() if s == "not run"]
    partial = [t for t, s in states.items() if s == "partial"]
    text = f"report: {filled} of {len(states)} sections filled"
    if partial:
        text += f", partial: {', '.join(partial)}"
    if not_run:
        text += f", not run: {', '.join(not_run)} (the report says which command makes each)"
    print(
        f"{text}; wrote {result['out']} ({result['size_mb']:.1f} MB, self-contained) and "
        f"{result['provenance']}"
    )
    return 0
