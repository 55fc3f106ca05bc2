"""Reading an EyeLink ``.asc`` export's text before MNE does: :func:`scan_asc` checks that it
is a regular text file (not a FIFO, a device, a folder or the binary EDF), that every recording
block ends with ``END``, that it has samples, that their timestamps only go forward and that
the ``RATE`` its ``SAMPLES`` line declares agrees with them within :data:`RATE_TOLERANCE`; the
helpers place each sample at its own timestamp and choose the eye of a binocular file.
Used by :mod:`cogdata.eyetracking`.
"""

from __future__ import annotations

import functools
import math
import os
import stat
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import DatasetError

#: Largest relative difference between the declared ``RATE`` and the rate of the timestamps.
RATE_TOLERANCE = 0.01
#: Longest line of an ``.asc`` file, in bytes (edf2asc writes lines of under 200 bytes).
MAX_LINE_BYTES = 1 << 16
#: Longest span of sample timestamps, in ms (24 h, as ``simulate --duration-s``).
MAX_SPAN_MS = 86_400_000.0
EYES = ("left", "right")


# -- the .asc text ---------------------------------------------------------------------------
@dataclass
class AscLayout:
    """What one pass over an ``.asc`` file's text found (see :func:`scan_asc`)."""

    path: Path
    #: Sampling rate the ``SAMPLES`` line declares (Hz), and that line's number.
    rate: float
    rate_line: int
    #: The eyes the ``SAMPLES`` lines name.
    eyes: tuple[str, ...]
    #: Time of the first ``START`` line (ms): time zero of MNE's annotations.
    start_ms: float
    #: Timestamp (ms), line number and recording block of every sample line, in file order.
    times_ms: np.ndarray
    lines: np.ndarray
    blocks: np.ndarray
    #: Number of recording blocks (``START`` ... ``END``).
    n_blocks: int

    @property
    def step_ms(self) -> float:
        return 1000.0 / self.rate

    @property
    def coarse(self) -> bool:
        """Whole-millisecond timestamps of a rate above 1000 Hz (two samples share one)."""
        return self.rate > 1000.0 and bool(np.all(self.times_ms == np.round(self.times_ms)))


def _open_regular(path: Path, hint: str = "the EyeLink .asc export (edf2asc)"):
    """``path`` opened for reading, refused unless it is a regular file (never blocks).

    ``hint`` names what to pass instead, in the refusal.
    """
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise DatasetError(path, f"not found: pass {hint}") from None
    except OSError as exc:
        raise DatasetError(path, f"cannot be read ({exc.strerror}): pass {hint}") from None
    if not stat.S_ISREG(info.st_mode):
        mode = info.st_mode
        kind = ("a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode)
                else "a socket" if stat.S_ISSOCK(mode) else "a device")  # fmt: skip
        link = f", a link to {os.path.realpath(path)}" if path.is_symlink() else ""
        raise DatasetError(
            path, f"is not a regular file ({kind}{link}): pass {hint} itself (the tracker "
            "writes one per recording)",
        )  # fmt: skip
    if info.st_size == 0:
        raise DatasetError(path, f"is empty: pass {hint}, copied or exported again")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise DatasetError(path, f"cannot be read ({exc.strerror}): pass {hint}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):  # replaced since the stat above
        os.close(fd)
        raise DatasetError(path, f"is not a regular file: pass {hint} itself")
    return os.fdopen(fd, "rb")


def scan_asc(path: str | Path) -> AscLayout:
    """Check the text of an EyeLink ``.asc`` file before MNE reads it; return its layout.

    Refused (:class:`DatasetError`, one line naming the file): anything but a regular file,
    an empty or binary file, a line over :data:`MAX_LINE_BYTES`, text that is not UTF-8, no
    recording block, a block without ``END`` (truncated), no sample lines, no ``RATE``,
    timestamps that go back (or repeat), and a ``RATE`` that disagrees with the timestamps'
    median interval by more than :data:`RATE_TOLERANCE`.
    """
    path = Path(path)
    times: list[float] = []
    numbers: list[int] = []
    blocks: list[int] = []
    eyes: set[str] = set()
    rate = rate_line = start_ms = None
    n_blocks, in_block, block_line = 0, False, 0
    with _open_regular(path) as fh:
        lines = iter(functools.partial(fh.readline, MAX_LINE_BYTES + 1), b"")
        for number, raw in enumerate(lines, start=1):
            if len(raw) > MAX_LINE_BYTES:
                raise DatasetError(
                    path, f"line {number} is longer than {MAX_LINE_BYTES} bytes: this is not "
                    "an EyeLink .asc export; convert the EDF with edf2asc",
                )  # fmt: skip
            if b"\x00" in raw:
                raise DatasetError(
                    path, "is a binary file, not the text an EyeLink .asc export is: if it is "
                    "the EyeLink recording itself, name it .edf (import-eyelink reads it); "
                    "otherwise export the .asc again with edf2asc",
                )  # fmt: skip
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise DatasetError(
                    path, f"line {number} is not UTF-8 text (byte 0x{raw[exc.start]:02x}): an "
                    "edf2asc export is plain text; re-encode or remove that character, or "
                    "convert the EDF with edf2asc",
                ) from None  # fmt: skip
            tokens = text.split()
            if not tokens:
                continue
            head = tokens[0]
            if text.startswith("START"):  # as mne.io.read_raw_eyelink reads the blocks
                in_block, block_line = True, number
                if start_ms is None:
                    start_ms = _number(path, number, tokens, 1, "START time")
            if not in_block:
                continue
            if head[0].isnumeric():
                times.append(_number(path, number, tokens, 0, "sample time"))
                numbers.append(number)
                blocks.append(n_blocks)
            elif head == "SAMPLES" and "RATE" in tokens:
                declared = _number(path, number, tokens, tokens.index("RATE") + 1, "RATE")
                if not (math.isfinite(declared) and declared > 0):
                    raise DatasetError(
                        path, f"line {number} declares RATE {declared:g}: not a sampling "
                        "rate; export the recording again with edf2asc",
                    )  # fmt: skip
                if rate is not None and declared != rate:
                    raise DatasetError(
                        path, f"the sampling rate changes between recording blocks (RATE "
                        f"{rate:g} Hz at line {rate_line}, {declared:g} Hz at line {number}): "
                        "export each part separately",
                    )  # fmt: skip
                rate, rate_line = declared, number
                eyes |= {e for e in EYES if e.upper() in tokens}
            elif head == "END":
                in_block = False
                n_blocks += 1
    if in_block:
        raise DatasetError(
            path, f"ends inside the recording block that starts at line {block_line} (no END "
            "line): the file is truncated; copy it or export it again with edf2asc",
        )  # fmt: skip
    if n_blocks == 0:
        raise DatasetError(
            path, "has no recording block (START ... END): this is not an EyeLink .asc "
            "export; convert the EDF with edf2asc",
        )  # fmt: skip
    if not times:
        raise DatasetError(
            path, "has no sample lines (edf2asc -e writes events only): export the samples "
            "too (edf2asc without -e)",
        )  # fmt: skip
    if rate is None:
        raise DatasetError(
            path, "has no SAMPLES line declaring the sampling RATE: export the recording "
            "again with edf2asc",
        )  # fmt: skip
    layout = AscLayout(
        path=path, rate=float(rate), rate_line=int(rate_line), eyes=tuple(sorted(eyes)),
        start_ms=float(start_ms), times_ms=np.asarray(times, dtype=float),
        lines=np.asarray(numbers, dtype=np.int64), blocks=np.asarray(blocks, dtype=np.int64),
        n_blocks=n_blocks,
    )  # fmt: skip
    _check_times(layout)
    return layout


def _number(path: Path, number: int, tokens: list[str], i: int, what: str) -> float:
    try:
        return float(tokens[i])
    except (IndexError, ValueError):
        got = repr(tokens[i]) if i < len(tokens) else "nothing"
        raise DatasetError(
            path, f"line {number}: the {what} is {got}, not a number: export the recording "
            "again with edf2asc",
        ) from None  # fmt: skip


def _check_times(layout: AscLayout) -> None:
    """Timestamps of an ``.asc`` that go forward, over at most a day, at the declared rate."""
    t = layout.times_ms
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise DatasetError(
            layout.path, f"line {layout.lines[i]}: the sample time is {t[i]}: fix it"
        )
    check_sample_times(
        layout, sample=lambda i: f"line {layout.lines[i]}",
        rate=f"RATE {layout.rate:g} Hz (line {layout.rate_line})",
        fix="export the recording again with edf2asc", edited="the RATE",
    )  # fmt: skip


def check_sample_times(layout: AscLayout, *, sample, rate: str, fix: str, edited: str) -> None:
    """Refuse, in one line ending with ``fix``, samples out of time order, spanning over a day,
    or coming at another rate than the header's (``rate``: how the header states it; ``sample``:
    how sample ``i`` is named; ``edited``: what may have been edited to disagree)."""
    path, t, step = layout.path, layout.times_ms, layout.step_ms
    d = np.diff(t)
    wrong = d < 0 if layout.coarse else d <= 0
    if wrong.any():
        i = int(np.flatnonzero(wrong)[0])
        raise DatasetError(
            path, f"the samples are not in time order: {sample(i + 1)} ({t[i + 1]:.10g} ms) "
            f"follows {sample(i)} ({t[i]:.10g} ms); {fix} (was the file edited or joined?)",
        )  # fmt: skip
    if len(t) and t[-1] - t[0] > MAX_SPAN_MS:
        raise DatasetError(
            path, f"its samples span {(t[-1] - t[0]) / 3.6e6:.1f} h (more than 24 h): the "
            f"timestamps are broken; {fix}",
        )  # fmt: skip
    interval = median_interval(layout)
    if interval is not None and abs(interval - step) > RATE_TOLERANCE * step:
        raise DatasetError(
            path, f"declares {rate} but its samples come every {interval:.4g} ms "
            f"({1000.0 / interval:.4g} Hz): the header and the timestamps disagree by more "
            f"than {100 * RATE_TOLERANCE:g} %; {fix} (was {edited} edited?)",
        )  # fmt: skip


def median_interval(layout: AscLayout) -> float | None:
    """Median interval between samples (ms), over ~200 ms within each recording block so that
    whole-millisecond stamps of 2000 Hz average out; None when no block has two samples."""
    t, step = layout.times_ms, layout.step_ms
    lagged = []
    for b in np.unique(layout.blocks):
        tb = t[layout.blocks == b]
        if len(tb) < 2:
            continue
        k = int(min(max(1, round(200.0 / step)), len(tb) - 1))
        lagged.append((tb[k:] - tb[:-k]) / k)
    if not lagged:
        return None
    return float(np.median(np.concatenate(lagged)))


def sample_slots(layout: AscLayout) -> tuple[np.ndarray, np.ndarray]:
    """Where each sample line goes on a regular grid at the declared rate (samples missing
    inside a block and the time between blocks are empty slots), and each slot's time (ms)."""
    t, step = layout.times_ms, layout.step_ms
    d = np.diff(t)
    jump = (layout.blocks[1:] != layout.blocks[:-1]) | (
        d > 1.5 * step + (1.0 if layout.coarse else 0.0)
    )
    inc = np.where(jump, np.maximum(1, np.rint(d / step)), 1).astype(np.int64)
    slot = np.concatenate([[0], np.cumsum(inc)])
    if layout.coarse:  # whole-ms stamps: count samples from the start of each unbroken run
        first = np.flatnonzero(np.concatenate([[True], jump]))
        run = np.cumsum(np.concatenate([[False], jump]))
        t = t[first][run] + (slot - slot[first][run]) * step
    times = np.interp(np.arange(slot[-1] + 1), slot, t)
    return slot, times


def per_sample_line(raw, layout: AscLayout, picks: list[str]) -> np.ndarray:
    """MNE's values of ``picks`` for each sample line of the file, in file order."""
    data = raw.get_data(picks=picks)
    n = len(layout.times_ms)
    if layout.n_blocks == 1:  # MNE keeps the sample lines as they are
        if raw.n_times != n:
            raise DatasetError(
                layout.path, f"MNE read {raw.n_times} samples where the file has {n} sample "
                "lines: export the recording again with edf2asc",
            )  # fmt: skip
        return data
    # several blocks: MNE put the samples on a grid from the first sample at the rate
    index = np.rint((layout.times_ms - layout.times_ms[0]) / layout.step_ms).astype(np.int64)
    if index[-1] >= raw.n_times:
        raise DatasetError(
            layout.path, f"MNE read {raw.n_times} samples where the file's timestamps span "
            f"{index[-1] + 1}: export the recording again with edf2asc",
        )  # fmt: skip
    return data[:, index]


def choose_eye(layout: AscLayout, eye: str | None) -> str:
    recorded = layout.eyes
    if not recorded:
        raise DatasetError(layout.path, "its SAMPLES lines name no eye (LEFT/RIGHT): export "
                           "the recording again with edf2asc")  # fmt: skip
    if eye is None:
        if len(recorded) > 1:
            raise DatasetError(
                layout.path, "records both eyes (binocular): pass --eye left or --eye right "
                "to choose the one to import as the recording's gaze",
            )  # fmt: skip
        return recorded[0]
    if eye not in recorded:
        raise DatasetError(
            layout.path, f"records the {recorded[0]} eye only, not the {eye}: pass --eye "
            f"{recorded[0]} or leave --eye out",
        )  # fmt: skip
    return eye
