"""``cogreward prefs CLIPS_DIR --out prefs.csv``: the local preference page (registered in
:mod:`cogreward.cli` through :func:`add_parser`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cogdata.safety import bounded


def _cmd_prefs(args: argparse.Namespace) -> int:
    from .server import PrefsServer

    server = PrefsServer(args.clips_dir, args.out, host=args.host, port=args.port,
                         annotator=args.annotator, allow_remote=args.allow_remote)  # fmt: skip
    m = server.manifest
    who = f"annotator {args.annotator}" if args.annotator else "each annotator gives their id"
    print(f"prefs: {len(m.pairs)} pairs of {len(m.clips)} {m.scenario} clips ({who}); answers "
          f"to {args.out}; open {server.url} (Ctrl-C to stop)", flush=True)  # fmt: skip
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        print(server.log.summary(), file=sys.stdout, flush=True)
    return 0


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``prefs`` subcommand to ``subparsers``."""
    from .manifest import QUESTION
    from .server import DEFAULT_HOST, DEFAULT_PORT

    p = subparsers.add_parser(
        "prefs",
        help="a local page that asks people which of two clips shows the safer driving (RLHF "
        "preferences, to CSV)",
        description="Serve a page on this machine (http://127.0.0.1:PORT/, the Python "
        "standard library's server; no network, database or CDN) that shows the pairs of an "
        "exported clip set (cogreward bench-rl --export-clips DIR) side by side as animations "
        f"and asks {QUESTION!r}: left, right or cannot tell (buttons, or the keys <-, ->, "
        "space / down), with the annotator's id and a UTC timestamp. Each answer is appended "
        "to --out and flushed to disk before the next pair is shown; a second run on the same "
        "file goes on where each annotator stopped. Only --out is written; only the clips the "
        "manifest lists are served. Ctrl-C stops it with a one-line summary. Train RLHF on the "
        "answers with cogreward bench-rl --methods rlhf --rlhf-clips DIR --preferences CSV.",
    )
    p.add_argument("clips_dir", type=Path, metavar="CLIPS_DIR",
                   help="folder written by cogreward bench-rl --export-clips")  # fmt: skip
    p.add_argument("--out", required=True, type=Path,
                   help="the answers' CSV: a new file, or one written for the same clips "
                   "(resumed); not inside CLIPS_DIR")  # fmt: skip
    p.add_argument("--port", type=bounded(int, 0, 65535), default=DEFAULT_PORT,
                   help=f"port, 0-65535 (default {DEFAULT_PORT}; 0: any free port, "
                   "printed)")  # fmt: skip
    p.add_argument("--host", default=DEFAULT_HOST,
                   help=f"address to listen on (default {DEFAULT_HOST}); a non-loopback "
                   "address is refused without --allow-remote")  # fmt: skip
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a non-loopback --host: anyone who reaches the port can answer, "
                   "as any annotator (there is no login)")  # fmt: skip
    p.add_argument("--annotator", default=None,
                   help="the annotator's id (1-40 letters, digits, '_', '-', '.'); default: "
                   "the page asks for it, so several people can use one server")  # fmt: skip
    p.set_defaults(func=_cmd_prefs)
    return p
