"""Hostile and careless input to ``cogreward import-eyelink`` (issue 13, the EyeLink part).

Every refused case asserts exit 2, one stderr line naming the file or the option (and no
temporary or lock file), no traceback, and the dataset and the ``.asc`` byte-identical
afterwards with nothing left beside them. The handled cases check the gaze that is written.

The ``.asc`` files are written by ``test_plain_bids._write_asc`` (EyeLink's documented ASCII
format) and then broken; the dataset is the small plain BIDS recording of ``test_plain_bids``.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hostile import error_lines, listing, run_cli, tree_digest
from test_plain_bids import _eeg_events, _write_asc, plain_root  # noqa: F401 - fixture

from cogdata import Dataset

SUBJECT, TASK = "01", "oddball"
LEAD_S, RATE = 1.5, 1.0002  # _write_asc's clocks: EEG time = tracker time * RATE - LEAD_S


def _gaze_path(root: Path) -> Path:
    return root / "sub-01" / "eeg" / f"sub-01_task-{TASK}_recording-eye1_physio.tsv.gz"


def _provenance(root: Path) -> list[Path]:
    return sorted((root / "derivatives").rglob("*_desc-import_provenance.json"))


def _args(ctx: dict, asc, *extra) -> list:
    return ["import-eyelink", asc, ctx["root"], "--subject", SUBJECT, "--task", TASK, *extra]


def _asc_text(ctx: dict, name: str, text: str | bytes) -> Path:
    path = ctx["tmp"] / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    ctx["inputs"].append(path)
    return path


def _sample_lines(lines: list[str]) -> list[int]:
    return [i for i, line in enumerate(lines) if line[:1].isdigit()]


def _shifted_asc(ctx: dict, name: str, shifts: dict[int, float], keep=None) -> Path:
    """The .asc of the EEG's events, event ``i`` moved by ``shifts[i]`` s; only the events
    in ``keep`` (indices) get a matching code, the others code 99 (no EEG event)."""
    onsets, codes = _eeg_events(ctx["root"])
    onsets = onsets.copy()
    for i, shift in shifts.items():
        onsets[i] += shift
    if keep is not None:
        codes = [c if i in keep else 99 for i, c in enumerate(codes)]
    path = _write_asc(ctx["tmp"] / name, onsets, codes)
    ctx["inputs"].append(path)
    return path


def _binocular(text: str) -> str:
    """Both eyes: the right eye's x, y, pupil after the left's, 5-character flags."""
    out = []
    for line in text.splitlines():
        if line.startswith(("START", "EVENTS", "SAMPLES")):
            line = line.replace("LEFT", "LEFT\tRIGHT")
        elif line[:1].isdigit():
            fields = line.split("\t")
            line = "\t".join([*fields[:4], " 100.0", " 200.0", " 900.0", "....."])
        out.append(line)
    return "\n".join(out) + "\n"


# -- the cases -------------------------------------------------------------------------------
def _overwrite_with_inf(ctx):
    """A first import succeeds; a second with --overwrite and an infinite tolerance used to
    replace the gaze and then fail writing the provenance (exit 2, gaze changed)."""
    code, _, err = run_cli(_args(ctx, ctx["asc"]), ctx["capsys"])
    assert code == 0, err
    return _args(ctx, ctx["asc"], "--overwrite", "--tolerance-ms", "inf")


def _nan_tolerance(ctx):
    """An 81 ms misfit used to be accepted with --tolerance-ms nan (every comparison false)."""
    return _args(ctx, _shifted_asc(ctx, "misfit.asc", {3: 0.081}), "--tolerance-ms", "nan")


def _rate_disagrees(ctx):
    """RATE 250 while the samples come every 2 ms: the gaze was written on a clock running
    at half speed (exit 0), and validate called it valid."""
    text = ctx["text"].replace("RATE\t 500.00", "RATE\t 250.00")
    return _args(ctx, _asc_text(ctx, "rate.asc", text))


def _fifo(ctx):
    path = ctx["tmp"] / "fifo.asc"
    os.mkfifo(path)
    return _args(ctx, path)


def _dev_zero(ctx):
    path = ctx["tmp"] / "zero.asc"
    path.symlink_to("/dev/zero")
    return _args(ctx, path)


def _folder(ctx):
    path = ctx["tmp"] / "recording.asc"
    path.mkdir()
    return _args(ctx, path)


def _truncated(ctx):
    lines = ctx["text"].splitlines(keepends=True)
    cut = _sample_lines(lines)[len(_sample_lines(lines)) // 2]
    text = "".join(lines[:cut]) + lines[cut][:7]  # a copy that stopped mid-line
    return _args(ctx, _asc_text(ctx, "copy.asc", text))


def _no_samples(ctx):
    """Events only (edf2asc -e): START, MSG, END but no sample line."""
    text = "".join(line for line in ctx["text"].splitlines(keepends=True) if not line[:1].isdigit())
    return _args(ctx, _asc_text(ctx, "events-only.asc", text))


def _out_of_order(ctx):
    lines = ctx["text"].splitlines()
    samples = _sample_lines(lines)
    i, j = samples[3000], samples[3100]
    lines[i], lines[j] = lines[j], lines[i]
    return _args(ctx, _asc_text(ctx, "swapped.asc", "\n".join(lines) + "\n"))


def _two_triggers(ctx):
    """Two shared triggers, the second 10 ms late: a line through two points always fits, so
    the pairing was never checked (exit 0, largest misfit 0 ms, clock 0.8 % fast)."""
    return _args(ctx, _shifted_asc(ctx, "two.asc", {1: 0.010}, keep={0, 1}))


def _lock_held(ctx):
    from cogdata.safety import output_lock

    ctx["stack"].enter_context(output_lock(_gaze_path(ctx["root"])))
    return _args(ctx, ctx["asc"])


def _read_only_eeg(ctx):
    ctx["read_only"](ctx["root"] / "sub-01" / "eeg")
    return _args(ctx, ctx["asc"])


def _read_only_derivatives(ctx):
    """The gaze used to be written and the provenance then refused (exit 2, gaze changed)."""
    ctx["read_only"](ctx["root"] / "derivatives")
    return _args(ctx, ctx["asc"])


def _gaze_present(ctx):
    code, _, err = run_cli(_args(ctx, ctx["asc"]), ctx["capsys"])
    assert code == 0, err
    return _args(ctx, ctx["asc"])


def _unknown_subject(ctx):
    return ["import-eyelink", ctx["asc"], ctx["root"], "--subject", "99", "--task", TASK]


def _subject_path(ctx):
    return ["import-eyelink", ctx["asc"], ctx["root"], "--subject", "../x", "--task", TASK]


@dataclass
class EyeCase:
    """``setup(ctx)`` returns the command line; the one stderr line must contain ``names``
    (``"{asc}"`` stands for the .asc file's name). ``fails_today`` says whether the case
    failed before this fix (False: kept as a regression test)."""

    setup: Callable[[dict], list]
    names: tuple[str, ...]
    fails_today: bool = True


CASES = {
    "overwrite_tolerance_inf": EyeCase(_overwrite_with_inf, ("--tolerance-ms", "finite")),
    "tolerance_nan": EyeCase(_nan_tolerance, ("--tolerance-ms", "finite")),
    "tolerance_huge": EyeCase(
        lambda c: _args(c, c["asc"], "--tolerance-ms", "5000"), ("--tolerance-ms", "(0, 100]")),
    "rate_disagrees_with_timestamps": EyeCase(
        _rate_disagrees, ("rate.asc", "RATE 250", "500 Hz", "edf2asc")),
    "fifo": EyeCase(_fifo, ("fifo.asc", "not a regular file")),
    "link_to_dev_zero": EyeCase(_dev_zero, ("zero.asc", "not a regular file")),
    "folder": EyeCase(_folder, ("recording.asc", "not a regular file")),
    "empty": EyeCase(lambda c: _args(c, _asc_text(c, "blank.asc", "")), ("blank.asc", "is empty")),
    "binary_edf": EyeCase(
        lambda c: _args(c, _asc_text(c, "rec.asc", b"SR_RESEARCH\x00\x01\x02" + os.urandom(4000))),
        ("rec.asc", "binary", "edf2asc")),
    "truncated_mid_line": EyeCase(_truncated, ("copy.asc", "truncated")),
    "no_samples": EyeCase(_no_samples, ("events-only.asc", "no sample")),
    "timestamps_out_of_order": EyeCase(_out_of_order, ("swapped.asc", "line", "order")),
    "only_two_shared_triggers": EyeCase(_two_triggers, ("two.asc", "at least 3")),
    "message_regex_invalid": EyeCase(
        lambda c: _args(c, c["asc"], "--message-regex", "TRIGGER ("), ("--message-regex",)),
    "message_regex_without_group": EyeCase(
        lambda c: _args(c, c["asc"], "--message-regex", "TRIGGER"), ("--message-regex", "group")),
    "binocular_without_eye": EyeCase(
        lambda c: _args(c, _asc_text(c, "both.asc", _binocular(c["text"]))), ("both.asc", "--eye")),
    "eye_not_recorded": EyeCase(
        lambda c: _args(c, c["asc"], "--eye", "right"), ("sub01.asc", "--eye", "left")),
    "another_run_writing": EyeCase(_lock_held, ("another run",)),
    "read_only_eeg_folder": EyeCase(_read_only_eeg, ("eeg", "not writable")),
    "read_only_derivatives": EyeCase(_read_only_derivatives, ("derivatives", "not writable")),
    "run_not_a_number": EyeCase(lambda c: _args(c, c["asc"], "--run", "abc"), ("--run",)),
    "subject_with_path": EyeCase(_subject_path, ("--subject", "../x")),
    "subject_not_in_dataset": EyeCase(_unknown_subject, ("sub-99", "--subject", "sub-01")),
    # passed before the fix; kept as regression tests
    "gaze_present_without_overwrite": EyeCase(_gaze_present, ("--overwrite",), False),
    "asc_missing": EyeCase(lambda c: _args(c, c["tmp"] / "nope.asc"), ("nope.asc",), False),
    "no_shared_trigger": EyeCase(
        lambda c: _args(c, _shifted_asc(c, "other.asc", {}, keep=set())), ("other.asc",), False),
    "triggers_misfit": EyeCase(
        lambda c: _args(c, _shifted_asc(c, "late.asc", {5: 0.030})), ("late.asc", "misfit"),
        False),
    "root_missing": EyeCase(
        lambda c: ["import-eyelink", c["asc"], c["tmp"] / "none", "--subject", SUBJECT,
                   "--task", TASK], ("none",), False),
    "root_not_a_dataset": EyeCase(
        lambda c: ["import-eyelink", c["asc"], c["tmp"], "--subject", SUBJECT, "--task", TASK],
        ("dataset_description.json",), False),
}  # fmt: skip


@contextlib.contextmanager
def _deadline(seconds: int):
    """Fail instead of hanging (a FIFO or /dev/zero read to the end never returns)."""

    def expired(signum, frame):
        raise TimeoutError(f"import-eyelink still running after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@pytest.fixture()
def eye_ctx(plain_root, tmp_path, read_only, capsys):  # noqa: F811 - the fixture
    root = tmp_path / "bids"
    shutil.copytree(plain_root, root)
    work = tmp_path / "work"
    work.mkdir()
    onsets, codes = _eeg_events(root)
    asc = _write_asc(work / "sub01.asc", onsets, codes)
    with contextlib.ExitStack() as stack:
        yield {"root": root, "tmp": work, "asc": asc, "text": asc.read_text(), "capsys": capsys,
               "read_only": read_only, "inputs": [root, asc], "stack": stack}  # fmt: skip


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_import_eyelink_refuses(case, eye_ctx, tmp_path, capsys):
    spec = CASES[case]
    ctx = eye_ctx
    args = spec.setup(ctx)
    before = tree_digest(tmp_path, *ctx["inputs"])  # every path and its bytes, not just names
    with _deadline(120):
        code, out, err = run_cli(args, capsys)
    assert code == 2, out + err
    assert "Traceback" not in out + err
    lines = error_lines(err)
    assert len(lines) == 1, err
    for name in spec.names:
        assert name in lines[0], lines[0]
    for hidden in (".tmp", ".lock", ".partial", "partial-"):
        assert hidden not in lines[0], lines[0]
    assert tree_digest(tmp_path, *ctx["inputs"]) == before


# -- handled, not refused ----------------------------------------------------------------------
def _x_expected(t_eeg: np.ndarray) -> np.ndarray:
    """_write_asc's left-eye x at EEG time ``t_eeg``."""
    sample = np.round((t_eeg + LEAD_S) / RATE * 500.0)
    return 960 + 50 * np.sin(sample / 200)


def test_import_writes_gaze_sidecar_and_provenance_together(eye_ctx, capsys):
    root = eye_ctx["root"]
    code, out, err = run_cli(_args(eye_ctx, eye_ctx["asc"]), capsys)
    assert code == 0, err
    gaze = _gaze_path(root)
    sidecar = json.loads(gaze.with_name(gaze.name.replace(".tsv.gz", ".json")).read_text())
    assert sidecar["RecordedEye"] == "left"
    assert abs(sidecar["SamplingFrequency"] - 500.0 / RATE) < 0.05
    (record,) = _provenance(root)
    data = json.loads(record.read_text())
    assert data["parameters"]["tolerance_s"] == 0.005
    assert data["outputs"]["gaze"] == str(gaze.relative_to(root))
    everything = [p.name for p in root.rglob("*")] + listing(eye_ctx["tmp"])
    assert not [n for n in everything if n.startswith(".")], everything  # no temp, no lock


def test_tolerance_range_is_in_help(capsys):
    code, out, _ = run_cli(["import-eyelink", "--help"], capsys)
    assert code == 0
    text = " ".join(out.split())
    assert "(0, 100] ms" in text and "--eye" in text


def test_samples_missing_inside_a_block_stay_on_the_clock(eye_ctx, capsys):
    """50 sample lines (100 ms) missing inside one recording block: the samples after the gap
    used to move 100 ms early (MNE numbers samples, not timestamps; exit 0, up to 12 px off).
    Now each sample sits at its own timestamp and the gap is NaN."""
    lines = eye_ctx["text"].splitlines()
    samples = _sample_lines(lines)
    gone = set(samples[7000:7050])  # tracker 14.0-14.1 s: EEG ~12.50-12.60 s
    text = "\n".join(line for i, line in enumerate(lines) if i not in gone) + "\n"
    asc = _asc_text(eye_ctx, "gap.asc", text)
    code, out, err = run_cli(_args(eye_ctx, asc), capsys)
    assert code == 0, err
    rec = Dataset(eye_ctx["root"]).recording(subject=SUBJECT, task=TASK)
    gaze = rec.gaze()
    t, x = gaze["timestamp"].to_numpy(), gaze["x_coordinate"].to_numpy()
    assert abs(np.median(np.diff(t)) - RATE / 500.0) < 1e-6
    in_gap = (t > 14.0 * RATE - LEAD_S + 0.001) & (t < 14.1 * RATE - LEAD_S - 0.001)
    assert in_gap.sum() >= 45 and np.isnan(x[in_gap]).all()
    after = (t > 13.0) & (t < 20.0) & np.isfinite(x)
    assert np.abs(x[after] - _x_expected(t[after])).max() < 1.0
    from cogdata.validation import validate

    assert validate(eye_ctx["root"], read_signals=False) == []


def test_binocular_recording_with_eye_chosen(eye_ctx, capsys):
    asc = _asc_text(eye_ctx, "both.asc", _binocular(eye_ctx["text"]))
    code, out, err = run_cli(_args(eye_ctx, asc, "--eye", "left"), capsys)
    assert code == 0, err
    rec = Dataset(eye_ctx["root"]).recording(subject=SUBJECT, task=TASK)
    assert rec.gaze_sidecar()["RecordedEye"] == "left"
    x = rec.gaze()["x_coordinate"].to_numpy()
    assert 900 < np.nanmedian(x) < 1020  # the left eye's sinusoid, not the right's 100 px


def test_validate_reports_a_rate_that_disagrees_with_the_timestamps(eye_ctx, capsys):
    """Regression (passed before the fix): a gaze physio whose SamplingFrequency disagrees
    with its timestamp column is reported by validate."""
    root = eye_ctx["root"]
    code, _, err = run_cli(_args(eye_ctx, eye_ctx["asc"]), capsys)
    assert code == 0, err
    sidecar = _gaze_path(root).with_name(_gaze_path(root).name.replace(".tsv.gz", ".json"))
    meta = json.loads(sidecar.read_text())
    meta["SamplingFrequency"] = 250.0
    sidecar.write_text(json.dumps(meta))
    code, out, err = run_cli(["validate", root, "--quick", "-q"], capsys)
    assert code == 1
    assert any(_gaze_path(root).name in line and "SamplingFrequency 250" in line
               for line in out.splitlines()), out  # fmt: skip


def test_a_failure_while_moving_into_place_changes_nothing(eye_ctx, capsys, monkeypatch):
    """The files are moved in at the end; when one move fails (here the provenance record's:
    a full disk, a quota), the ones already moved are put back: the previous import stays."""
    root = eye_ctx["root"]
    code, _, err = run_cli(_args(eye_ctx, eye_ctx["asc"]), capsys)
    assert code == 0, err
    (record,) = _provenance(root)
    before = tree_digest(root)
    replace = os.replace

    def failing(src, dst):
        if Path(dst) == record and ".partial-" in str(src) and "previous" not in str(src):
            raise OSError(28, "No space left on device")
        return replace(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    # another export of the recording (y one pixel lower): every output file would differ
    asc = _asc_text(eye_ctx, "later.asc", eye_ctx["text"].replace(" 540.0\t", " 541.0\t"))
    code, out, err = run_cli(_args(eye_ctx, asc, "--overwrite"), capsys)
    monkeypatch.undo()
    assert code == 2, out + err
    lines = error_lines(err)
    assert len(lines) == 1 and record.name in lines[0] and "nothing" in lines[0], err
    assert ".partial" not in lines[0] and ".tmp" not in lines[0]
    assert tree_digest(root) == before


def test_two_recording_blocks_stay_on_the_clock(eye_ctx, capsys):
    """Recording stopped and restarted (END ... START) for a second with no trigger in it:
    the second block's samples keep their times and the pause is NaN. (Regression: MNE puts
    several blocks on one grid, which the import read correctly before as well.)"""
    lines = eye_ctx["text"].splitlines()
    samples = _sample_lines(lines)
    first, last = samples[6450], samples[6950]  # tracker 12.9-13.9 s, between two triggers
    t_end, t_start = lines[first - 1].split("\t")[0], lines[last].split("\t")[0]
    header = [line for line in lines[:20] if line.startswith(("PRE", "VPRE", "PUPIL", "EVENTS",
                                                             "SAMPLES"))]  # fmt: skip
    pause = [f"END\t{t_end} \tSAMPLES\tEVENTS\tRES\t  38.00\t  35.00",
             f"START\t{t_start} \tLEFT\tSAMPLES\tEVENTS", *header]  # fmt: skip
    kept = [line for line in lines[first:last] if not line[:1].isdigit()]  # events, messages
    text = "\n".join([*lines[:first], *kept, *pause, *lines[last:]]) + "\n"
    asc = _asc_text(eye_ctx, "blocks.asc", text)
    code, out, err = run_cli(_args(eye_ctx, asc), capsys)
    assert code == 0, err
    gaze = Dataset(eye_ctx["root"]).recording(subject=SUBJECT, task=TASK).gaze()
    t, x = gaze["timestamp"].to_numpy(), gaze["x_coordinate"].to_numpy()
    pause_eeg = (t > 12.9 * RATE - LEAD_S + 0.002) & (t < 13.9 * RATE - LEAD_S - 0.002)
    assert pause_eeg.sum() > 480 and np.isnan(x[pause_eeg]).all()
    after = (t > 13.0) & (t < 25.0) & np.isfinite(x)
    assert np.abs(x[after] - _x_expected(t[after])).max() < 1.0
