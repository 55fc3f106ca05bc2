"""The preferences CSV the page writes (:class:`AnswerLog`): one row per answer, appended and
flushed to disk (``fsync``) before the page is told it was recorded.

Columns (:data:`COLUMNS`): ``pair`` (the manifest's pair id), ``left``, ``right`` (clip ids, as
shown), ``choice`` (``left``, ``right`` or ``cannot-tell``), ``annotator``, ``timestamp_utc``
(ISO 8601, ``...Z``), ``left_sha256``, ``right_sha256`` (the clips' frame checksums from the
manifest). ``read_preferences`` reads ``left,right,choice`` and checks the checksums; the
other columns are for the people who collect the answers.

A second run on the same file goes on where the first stopped: its rows are read back and
checked against the manifest (a file of another export or another tool is refused), and
each annotator is asked only the pairs they have not answered. While a page writes a file it
holds an exclusive lock on it (``flock``): a second ``cogreward prefs`` on it is refused.
"""

from __future__ import annotations

import csv
import fcntl
import io
import os
import re
import threading
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

from cogdata.errors import DatasetError

from .manifest import Manifest, Pair

COLUMNS = ("pair", "left", "right", "choice", "annotator", "timestamp_utc", "left_sha256",
           "right_sha256")  # fmt: skip
#: The choices, as the page sends them and the CSV records them.
CHOICES = ("left", "right", "cannot-tell")
#: Annotator ids: 1-40 letters, digits, '_', '-', '.', starting with a letter or digit.
ANNOTATOR_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,39}$")


class AnswerError(Exception):
    """A request the log refuses: ``status`` (HTTP) and a one-line ``message``."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status, self.message = status, message


def check_annotator(annotator) -> str:
    if not isinstance(annotator, str) or not ANNOTATOR_PATTERN.match(annotator):
        raise AnswerError(400, "annotator must be 1-40 letters, digits, '_', '-' or '.'")
    return annotator


def _fix(path: Path) -> str:
    return f"choose a new --out, or move {path.name} aside"


class AnswerLog:
    """The CSV at ``path`` for the pairs of ``manifest``: read back, then appended to.

    Parameters
    ----------
    path : path
        The CSV (``--out``): a new file in an existing folder, or one this class wrote for the
        same export. Nothing else is ever written.
    manifest : Manifest
        The export the answers are about.
    """

    def __init__(self, path: str | Path, manifest: Manifest) -> None:
        self.path, self.manifest = Path(path), manifest
        self.pairs = manifest.pair_index
        self.done: dict[str, set[str]] = {}
        self.written: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._check_path()
        new = not self.path.exists()
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW,
                           0o644)  # fmt: skip
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            raise DatasetError(self.path, "is being written by another `cogreward prefs`: "
                               "stop it, or choose another --out") from None  # fmt: skip
        try:
            if new or os.fstat(self._fd).st_size == 0:
                self._append(",".join(COLUMNS) + "\n")
                dir_fd = os.open(self.path.parent, os.O_RDONLY)
                try:
                    os.fsync(dir_fd)
                finally:
                    os.close(dir_fd)
            else:
                self._read_back()
        except BaseException:
            self.close()
            raise

    def _check_path(self) -> None:
        path = self.path
        if path.is_symlink():
            raise DatasetError(path, f"is a link: pass the file itself, or {_fix(path)}")
        if path.exists() and not path.is_file():
            raise DatasetError(path, "is not a regular file: choose a new --out (a .csv file)")
        if not path.parent.is_dir():
            raise DatasetError(path, "its folder does not exist: create it, or choose "
                               "another --out")  # fmt: skip
        if not os.access(path.parent if not path.exists() else path, os.W_OK):
            raise DatasetError(path, "cannot be written (permission denied): choose a "
                               "writable --out")  # fmt: skip

    def _read_back(self) -> None:
        path = self.path
        try:
            text = path.read_bytes().decode("utf-8")
        except UnicodeDecodeError:
            raise DatasetError(path, f"is not a text CSV: {_fix(path)}") from None
        if not text.endswith("\n"):
            raise DatasetError(path, "its last line is incomplete (a write cut short): remove "
                               "that line and start again")  # fmt: skip
        rows = list(csv.reader(io.StringIO(text)))
        if not rows or tuple(rows[0]) != COLUMNS:
            raise DatasetError(path, "is not a CSV written by `cogreward prefs` (header "
                               f"{','.join(COLUMNS)}): {_fix(path)}")  # fmt: skip
        clips = self.manifest.clips
        for line, row in enumerate(rows[1:], start=2):
            if len(row) != len(COLUMNS):
                raise DatasetError(path, f"line {line} has {len(row)} fields, not "
                                   f"{len(COLUMNS)}: fix or remove it")  # fmt: skip
            rec = dict(zip(COLUMNS, row, strict=True))
            pair = self.pairs.get(rec["pair"])
            if (pair is None or (rec["left"], rec["right"]) != (pair.left, pair.right)
                    or rec["left_sha256"] != clips[pair.left].sha256
                    or rec["right_sha256"] != clips[pair.right].sha256):  # fmt: skip
                raise DatasetError(path, f"line {line} answers pair {rec['pair']!r} of "
                                   f"another clip set than {self.manifest.folder}: "
                                   f"{_fix(path)}")  # fmt: skip
            if rec["choice"] not in CHOICES or not ANNOTATOR_PATTERN.match(rec["annotator"]):
                raise DatasetError(path, f"line {line}: choice {rec['choice']!r} or "
                                   f"annotator {rec['annotator']!r} is not valid: fix or "
                                   "remove it")  # fmt: skip
            done = self.done.setdefault(rec["annotator"], set())
            if rec["pair"] in done:
                raise DatasetError(path, f"line {line}: {rec['annotator']} answered "
                                   f"{rec['pair']} twice: remove one of the rows")  # fmt: skip
            done.add(rec["pair"])

    def _append(self, text: str) -> None:
        data = text.encode("utf-8")
        while data:  # one write for a short row; the loop only if the kernel takes less
            data = data[os.write(self._fd, data) :]
        os.fsync(self._fd)

    # -- what the page asks

    def answered(self, annotator: str) -> int:
        return len(self.done.get(annotator, ()))

    def next_pair(self, annotator: str) -> Pair | None:
        """The first pair of the manifest ``annotator`` has not answered (None: all done)."""
        done = self.done.get(annotator, set())
        return next((p for p in self.manifest.pairs if p.pair not in done), None)

    def record(self, annotator, pair_id, choice) -> dict:
        """Append one answer (validated first; nothing is written for a refused one)."""
        annotator = check_annotator(annotator)
        if not isinstance(pair_id, str) or pair_id not in self.pairs:
            raise AnswerError(404, f"unknown pair {str(pair_id)[:80]!r}")
        if choice not in CHOICES:
            raise AnswerError(400, f"choice must be one of {', '.join(CHOICES)}")
        pair, clips = self.pairs[pair_id], self.manifest.clips
        with self._lock:
            if self._fd is None:
                raise AnswerError(503, "the page is stopping: nothing was written")
            if pair_id in self.done.get(annotator, set()):
                raise AnswerError(409, f"{annotator} has answered {pair_id} already")
            stamp = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")
            row = [pair_id, pair.left, pair.right, choice, annotator, stamp,
                   clips[pair.left].sha256, clips[pair.right].sha256]  # fmt: skip
            buffer = io.StringIO()
            csv.writer(buffer, lineterminator="\n").writerow(row)
            self._append(buffer.getvalue())
            self.done.setdefault(annotator, set()).add(pair_id)
            self.written[annotator] += 1
        return dict(zip(COLUMNS, row, strict=True))

    def close(self) -> None:
        """Close the file (an answer being written first ends; later ones are refused)."""
        with self._lock:
            if self._fd is not None:
                os.close(self._fd)  # releases the file lock
                self._fd = None

    def summary(self) -> str:
        """One line: what this log wrote, and where each annotator stands."""
        n = len(self.manifest.pairs)
        total = sum(self.written.values())
        who = ", ".join(f"{a} {k}" for a, k in sorted(self.written.items()))
        standing = "; ".join(f"{a}: {len(d)} of {n}" for a, d in sorted(self.done.items()))
        return (f"prefs: wrote {total} answer(s) to {self.path}" + (f" ({who})" if who else "")
                + f"; answered so far: {standing or 'none'}")  # fmt: skip
