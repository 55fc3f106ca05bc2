"""Reading an EyeLink ``.edf`` recording directly, with :mod:`eyelinkio` (SR Research's EDF API,
which eyelinkio ships): no conversion to ``.asc`` with SR Research's ``edf2asc`` is needed.

:func:`scan_edf` checks the file before the EDF API sees it (a regular, non-empty file whose
first bytes are EyeLink's ``SR_RESEARCH`` signature, not an EEG file in the European Data
Format, which has the same ``.edf`` suffix), reads it in a child process
(:mod:`cogdata.eyelink_edf_read`: the EDF API crashes the process on some damaged files), and
checks what was read as :func:`cogdata.eyelink_asc.scan_asc` checks an ``.asc``: samples in
every recording block, timestamps that only go forward, over at most a day, and a header
sampling rate that agrees with them within :data:`~cogdata.eyelink_asc.RATE_TOLERANCE`. It
returns the recording on the same :class:`~cogdata.eyelink_asc.AscLayout` as an ``.asc``
(each sample at its own timestamp), with its messages and blinks on the same clock, so that
:mod:`cogdata.eyetracking` aligns and writes both alike. Used by :mod:`cogdata.eyetracking`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import DatasetError
from .eyelink_asc import (
    AscLayout,
    _open_regular,
    check_sample_times,
)

#: First bytes of an EyeLink EDF file (``SR_RESEARCH_COMPANY`` or similar follows).
EYELINK_SIGNATURE = b"SR_RESEARCH_"
#: First bytes of an EEG file in the European Data Format (EDF/EDF+: version "0" padded to 8
#: bytes) and of its 24-bit BioSemi variant (BDF), which share the ``.edf``/``.bdf`` suffixes.
EEG_EDF_SIGNATURE = b"0       "
BDF_SIGNATURE = b"\xffBIOSEMI"
#: Longest time the EDF reader may take, in seconds (``test_raw.edf``, 67 000 samples, takes ~1 s).
READ_TIMEOUT_S = 600.0
HINT = "the EyeLink .edf recording (or its .asc export)"
_EYE_NAMES = {"LEFT_EYE": ("left",), "RIGHT_EYE": ("right",), "BINOCULAR": ("left", "right")}


@dataclass
class EdfRecording:
    """What :func:`scan_edf` read: the samples on their layout, the messages and the blinks.

    Times of ``messages`` and ``blinks`` are in s from ``layout.start_ms`` (the first sample).
    """

    layout: AscLayout
    #: Sample values (rows named by ``fields``, one column per sample, NaN where lost).
    values: np.ndarray
    fields: list[str]
    messages: list[tuple[float, str]] = field(default_factory=list)
    #: (onset in s, duration in s, eye index: 0 left, 1 right) of every blink.
    blinks: list[tuple[float, float, int]] = field(default_factory=list)
    header: dict = field(default_factory=dict)

    def gaze(self, eye: str) -> np.ndarray:
        """x, y and pupil of ``eye`` (``"left"``/``"right"``), one column per sample."""
        suffix = f"_{eye}" if len(self.layout.eyes) > 1 else ""
        names = [f"xpos{suffix}", f"ypos{suffix}", f"ps{suffix}"]
        missing = [n for n in names if n not in self.fields]
        if missing:
            raise DatasetError(
                self.layout.path, f"has no {', '.join(missing)} samples of the {eye} eye (it "
                f"has {', '.join(self.fields)}): record gaze position and pupil size",
            )  # fmt: skip
        return self.values[[self.fields.index(n) for n in names]]


def check_edf_file(path: Path) -> None:
    """Refuse, in one line, a path that is not an EyeLink EDF file (before the EDF API sees it).

    Refused: anything but a regular, non-empty file; an EEG file in the European Data Format
    (EDF/EDF+/BDF, same suffix); any other file without EyeLink's signature; a path with
    characters outside ASCII (the EDF API takes ASCII paths only).
    """
    with _open_regular(path, HINT) as fh:
        head = fh.read(len(EYELINK_SIGNATURE))
    if head.startswith(EEG_EDF_SIGNATURE) or head.startswith(BDF_SIGNATURE):
        raise DatasetError(
            path, "is an EEG file in the European Data Format (EDF/EDF+/BDF, which shares the "
            ".edf suffix), not an EyeLink recording: pass the eye tracker's .edf (it starts "
            "with SR_RESEARCH), or import the EEG as the recording's EEG",
        )  # fmt: skip
    if not head.startswith(EYELINK_SIGNATURE):
        raise DatasetError(
            path, f"does not start with {EYELINK_SIGNATURE.decode()}, as an EyeLink .edf "
            "does: this is not an EyeLink recording; pass the .edf the tracker wrote (or "
            "its .asc export)",
        )  # fmt: skip
    try:
        os.path.abspath(path).encode("ascii")
    except UnicodeEncodeError:
        raise DatasetError(
            path, "has characters outside ASCII in its path, which SR Research's EDF reader "
            "cannot open: copy or rename it to a plain ASCII path",
        ) from None  # fmt: skip


def _read_in_child(path: Path) -> dict[str, np.ndarray]:
    """The arrays of :func:`cogdata.eyelink_edf_read.read`, read in a child process."""
    import importlib.util

    from .eyelink_edf_read import PROBLEM_EXIT

    if importlib.util.find_spec("eyelinkio") is None:  # an optional extra (its EDF API's licence)
        raise DatasetError(
            path, "is an EyeLink .edf, and reading it needs eyelinkio: pip install "
            "'cognitive-reward[eyelink]' (or export an .asc with SR Research's edf2asc)",
        )  # fmt: skip
    reader = Path(__file__).with_name("eyelink_edf_read.py")
    with tempfile.TemporaryDirectory(prefix="cogdata-edf-") as tmp:
        out = Path(tmp) / "edf.npz"
        # -I: no user site, no PYTHON* variables, no script folder on sys.path
        cmd = [sys.executable, "-I", str(reader), os.path.abspath(path), str(out)]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, errors="replace",
                                  timeout=READ_TIMEOUT_S, stdin=subprocess.DEVNULL)  # fmt: skip
        except subprocess.TimeoutExpired:
            raise DatasetError(
                path, f"was still being read by SR Research's EDF reader after "
                f"{READ_TIMEOUT_S:g} s: the file is damaged; copy it from the tracker PC again",
            ) from None  # fmt: skip
        lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
        problem = next((ln for ln in lines if ln.startswith("problem: ")), None)
        if proc.returncode == PROBLEM_EXIT and problem:
            raise DatasetError(path, problem.removeprefix("problem: "))
        if proc.returncode != 0 or not out.is_file():
            why = (f"it stopped with signal {-proc.returncode}" if proc.returncode < 0
                   else lines[-1][:200] if lines else f"exit status {proc.returncode}")  # fmt: skip
            raise DatasetError(
                path, f"cannot be read by SR Research's EDF reader ({why}): the file is "
                "truncated or damaged; copy it from the tracker PC again",
            )  # fmt: skip
        with np.load(out, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}


def scan_edf(path: str | Path) -> EdfRecording:
    """Check and read an EyeLink ``.edf``; return its samples, messages and blinks.

    Refused (:class:`DatasetError`, one line naming the file): see :func:`check_edf_file`; a
    file the EDF reader cannot open (truncated or damaged) or that crashes it, a recording
    block without its end (truncated), no samples, a sampling rate that changes between
    blocks, timestamps that go back (or repeat) or span more than a day, and a header
    sampling rate that disagrees with the timestamps' median interval by more than
    :data:`RATE_TOLERANCE`.
    """
    path = Path(path)
    check_edf_file(path)
    arrays = _read_in_child(path)
    return recording_from_arrays(path, arrays)


def recording_from_arrays(path: Path, arrays: dict[str, np.ndarray]) -> EdfRecording:
    """The :class:`EdfRecording` of the reader's ``arrays``, checked (see :func:`scan_edf`)."""
    header = json.loads(str(arrays["header"]))
    times = np.asarray(arrays["times_ms"], dtype=float)
    blocks = np.asarray(arrays["block"], dtype=np.int64)
    if header["n_ended"] < header["n_started"]:
        raise DatasetError(
            path, f"ends inside recording block {header['n_started']} (it has no end): the "
            "file is truncated; copy it from the tracker PC again",
        )  # fmt: skip
    eyes = _EYE_NAMES.get(header["eye"])
    if eyes is None:
        raise DatasetError(path, f"records eye {header['eye']!r}, neither left, right nor "
                           "both: record the gaze of one or both eyes")  # fmt: skip
    rate = float(header["sfreq"])
    if not (np.isfinite(rate) and rate > 0):
        raise DatasetError(path, f"declares a sampling rate of {rate:g} Hz in its header: "
                           "copy it from the tracker PC again")  # fmt: skip
    layout = AscLayout(
        path=path, rate=rate, rate_line=0, eyes=eyes, start_ms=float(times[0]),
        times_ms=times, lines=np.arange(1, len(times) + 1), blocks=blocks,
        n_blocks=int(blocks.max()) + 1 if len(blocks) else 0,
    )  # fmt: skip
    _check_times(layout)
    start = layout.start_ms
    messages = [((float(t) - start) / 1000.0, str(text))
                for t, text in zip(arrays["msg_ms"], arrays["msg_text"], strict=True)]  # fmt: skip
    # edf2asc's EBLINK duration counts both ends (end - start + 1 ms), as MNE reads it
    blinks = [((float(s) - start) / 1000.0, (float(e) - float(s) + 1.0) / 1000.0, int(eye))
              for s, e, eye in zip(arrays["blink_start_ms"], arrays["blink_end_ms"],
                                   arrays["blink_eye"], strict=True)]  # fmt: skip
    return EdfRecording(layout=layout, values=np.asarray(arrays["values"], dtype=float),
                        fields=list(header["sample_fields"]), messages=messages,
                        blinks=blinks, header=header)  # fmt: skip


def _check_times(layout: AscLayout) -> None:
    """Timestamps of an ``.edf`` that go forward, over at most a day, at the header's rate."""
    check_sample_times(
        layout, sample=lambda i: f"sample {i + 1}", rate=f"a sampling rate of {layout.rate:g} Hz "
        "in its header", fix="copy the file from the tracker PC again", edited="the file",
    )  # fmt: skip
