"""Read an EyeLink ``.edf`` in a process of its own and save what was read as ``.npz``.

SR Research's EDF API (the C library that :mod:`eyelinkio` ships and calls) crashes the
process on some damaged files (a file cut inside its header ends in a segmentation fault) and
prints to the standard output; :mod:`cogdata.eyelink_edf` therefore runs this module as a
child process, with only numpy and eyelinkio imported, and reads its ``.npz`` (no pickle).

Two readings of the file: one pass over its items through eyelinkio's bindings of the EDF API
for what :func:`eyelinkio.read_edf` does not keep (each sample's own timestamp: eyelinkio
counts samples from 0 at the rate, so the time between two recording blocks is lost; the
messages' and blinks' tracker times; each block's sampling rate), then
:func:`eyelinkio.read_edf` for the header and the sample values (gaze x/y, pupil; NaN where the
tracker lost the eye). A problem found here is one line on the standard error starting with
``problem:`` and exit status :data:`PROBLEM_EXIT`.
"""

from __future__ import annotations

import importlib
import json
import sys

import numpy as np

#: Exit status of a file this reader refuses (the reason is on the standard error).
PROBLEM_EXIT = 3


class EdfProblem(Exception):
    """A reason to refuse the file, in one line (without the file's name)."""


def _items(path: str) -> dict:
    """Sample times, block of each sample, message and blink times, rates of the blocks."""
    api = importlib.import_module("eyelinkio.edf.read_edf")  # eyelinkio's edfapi bindings
    from eyelinkio.edf import _defines

    names = api.event_constants
    times, blocks, msg_ms = [], [], []
    blink_eye, blink_start, blink_end = [], [], []
    rates: list[float] = []
    n_started = n_ended = 0
    with api._edf_open(path) as edf:
        kind = None
        while kind != names.get("NO_PENDING_ITEMS"):
            kind = api.edf_get_next_data(edf)
            if kind not in names:
                raise EdfProblem(f"holds an item of unknown type {kind}")
            name = names[kind]
            if name == "SAMPLE_TYPE":
                s = api.edf_get_float_data(edf).contents.fs
                half = 0.5 if s.flags & _defines.SAMPLE_ADD_OFFSET else 0.0
                times.append(s.time + half)
                blocks.append(n_started - 1)
            elif name == "MESSAGEEVENT":
                msg_ms.append(float(api.edf_get_float_data(edf).contents.fe.sttime))
            elif name == "ENDBLINK":
                e = api.edf_get_float_data(edf).contents.fe
                blink_eye.append(int(e.eye))
                blink_start.append(float(e.sttime))
                blink_end.append(float(e.entime))
            elif name == "RECORDING_INFO":
                r = api.edf_get_float_data(edf).contents.rec
                if r.state == 0:
                    n_ended += 1
                else:
                    n_started += 1
                    rates.append(float(r.sample_rate))
    return {
        "times_ms": np.asarray(times, dtype=float),
        "block": np.asarray(blocks, dtype=np.int64),
        "msg_ms": np.asarray(msg_ms, dtype=float),
        "blink_eye": np.asarray(blink_eye, dtype=np.int64),
        "blink_start_ms": np.asarray(blink_start, dtype=float),
        "blink_end_ms": np.asarray(blink_end, dtype=float),
        "rates": rates,
        "n_started": n_started,
        "n_ended": n_ended,
    }


def read(path: str) -> dict[str, np.ndarray]:
    """The arrays :mod:`cogdata.eyelink_edf` needs from the EyeLink ``.edf`` at ``path``.

    Raises
    ------
    EdfProblem
        The EDF API cannot open the file, or its blocks were recorded at different rates.
    """
    import eyelinkio

    try:
        items = _items(path)
    except OSError as exc:  # eyelinkio: 'Could not open file ...: (fid, error code)'
        code = str(exc).rsplit(",", 1)[-1].strip(" )")
        raise EdfProblem(
            f"cannot be opened by SR Research's EDF reader (error {code}): the file is "
            "truncated or damaged; copy it from the tracker PC again"
        ) from None
    rates = items.pop("rates")
    if len(set(rates)) > 1:
        listed = ", ".join(f"{r:g}" for r in rates)
        raise EdfProblem(
            f"the sampling rate changes between recording blocks ({listed} Hz): import each "
            "part separately"
        )
    if not len(items["times_ms"]):
        raise EdfProblem("has no samples (recorded with events only): record the samples too")
    edf = eyelinkio.read_edf(path)
    info = edf["info"]
    samples = np.asarray(edf["samples"], dtype=float)
    messages = edf["discrete"]["messages"]
    if samples.shape[1] != len(items["times_ms"]) or len(messages) != len(items["msg_ms"]):
        raise EdfProblem(
            f"eyelinkio read {samples.shape[1]} samples and {len(messages)} messages where "
            f"the file has {len(items['times_ms'])} and {len(items['msg_ms'])}: the file is "
            "damaged; copy it from the tracker PC again"
        )
    text = [m.decode("ascii", "replace").replace("\x00", "").strip() for m in messages["msg"]]
    header = {
        "sfreq": float(info["sfreq"]),
        "eye": str(info["eye"]),
        "sample_fields": list(info["sample_fields"]),
        "ps_units": str(info.get("ps_units", "")),
        "version": str(info.get("version", "")),
        "edfapi_version": str(info.get("edfapi_version", "")),
        "block_rate": rates[0] if rates else None,
        "n_started": items.pop("n_started"),
        "n_ended": items.pop("n_ended"),
    }
    return {
        **items,
        "values": samples,
        "msg_text": np.asarray(text, dtype=str) if text else np.zeros(0, dtype="<U1"),
        "header": np.asarray(json.dumps(header)),
    }


def main(argv: list[str]) -> int:
    """``python -m cogdata.eyelink_edf_read IN.edf OUT.npz`` (see the module's docstring)."""
    source, out = argv
    try:
        arrays = read(source)
    except EdfProblem as exc:
        print(f"problem: {exc}", file=sys.stderr)
        return PROBLEM_EXIT
    with open(out, "wb") as f:
        np.savez(f, **arrays)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
