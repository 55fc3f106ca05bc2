"""Hostile input III: the data four commands read (issue 13, continued).

``export`` and the labels table it is given, ``train-reward`` and the export it reads,
``simulate --overwrite`` and the analyses a dataset holds, ``preprocess --config`` and the
ICA fit it sets up, and ``labels`` options. Every refused case asserts exit 2, one stderr line
naming the file or the option (never a temporary or lock file), no traceback, every input
byte-identical afterwards and nothing left beside the output. Each case failed on the code
before (exit 0 on wrong data, a traceback, a wrong message, or a run that never returned),
except those marked "regression" in their comment.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hostile import error_lines, listing, run_cli, tree_digest


@dataclass
class Case:
    """``setup(ctx)`` prepares the case and returns the command line (after ``cogreward``);
    the one stderr line must contain every string of ``names``."""

    setup: Callable[[dict], list]
    names: tuple[str, ...]
    code: int = 2
    extra_inputs: list = field(default_factory=list)


def _assert_refused(capsys, args, *, inputs, around, names, code=2) -> str:
    before = tree_digest(*around, *inputs)  # every path and its bytes, not just names
    rc, out, err = run_cli(args, capsys)
    assert rc == code, out + err
    assert "Traceback" not in out + err
    lines = error_lines(err)
    assert len(lines) == 1, err
    for name in names:
        assert name in lines[0], lines[0]
    assert ".lock" not in lines[0] and ".partial" not in lines[0], lines[0]
    assert tree_digest(*around, *inputs) == before
    return lines[0]


# -- export: the labels table ----------------------------------------------------------------
def _export(ctx, *extra) -> list:
    return ["export", ctx["root"], "--labels", ctx["labels"], "--out", ctx["tmp"] / "frames",
            "-q", *extra]  # fmt: skip


def _edit_labels(edit: Callable[[pd.DataFrame], pd.DataFrame]):
    def setup(ctx):
        table = pd.read_csv(ctx["labels"], sep="\t", dtype=str, keep_default_na=False)
        edit(table).to_csv(ctx["labels"], sep="\t", index=False)
        return _export(ctx)

    return setup


def _day1(t: pd.DataFrame, trial: str = "1") -> pd.Series:
    return (t["acq"] == "day") & (t["run"] == "1") & (t["trial"] == trial)


def _set(column: str, value: str, where=_day1):
    def edit(t):
        t.loc[where(t), column] = value
        return t

    return edit


def _header_only(t):
    return t.iloc[:0]


def _all_na(t):
    return t.assign(label="n/a", measure_uv="n/a")


def _labels_elsewhere(kind: str):
    def setup(ctx):
        path = ctx["tmp"] / "other" / "labels.tsv"
        path.parent.mkdir()
        if kind == "folder":
            path.mkdir()
        elif kind == "fifo":
            os.mkfifo(path)
        elif kind == "device":
            path.symlink_to("/dev/zero")
        ctx["inputs"].append(path.parent)
        return ["export", ctx["root"], "--labels", path, "--out", ctx["tmp"] / "frames", "-q"]

    return setup


def _out_with_fifo_record(name: str):
    def setup(ctx):
        out = ctx["tmp"] / "frames"
        out.mkdir()
        os.mkfifo(out / name)
        ctx["inputs"].append(out)
        return _export(ctx, "--overwrite")

    return setup


EXPORT_CASES = {
    # the case: trial 1 of day run 1 (at 4.91 s) moved to 22.22 s, between trials 4
    # and 5: its stack was cut at the wrong moment, exit 0
    "onset_disagrees_with_events": Case(
        _edit_labels(_set("onset_s", "22.22")), ("labels.tsv", "trial 1", "22.22", "4.91")),
    "onset_off_by_two_samples": Case(
        _edit_labels(_set("onset_s", "4.912")), ("labels.tsv", "trial 1", "4.912", "4.91")),
    # a trial number events.tsv does not have: exported at the row's onset, exit 0
    "trial_not_in_events": Case(_edit_labels(_set("trial", "9")), ("labels.tsv", "trial 9")),
    # a header only, or only n/a labels (`cogreward labels` when no trial is kept): IndexError
    "header_only": Case(_edit_labels(_header_only), ("labels.tsv", "no labelled trial")),
    "only_na_labels": Case(_edit_labels(_all_na), ("labels.tsv", "no labelled trial")),
    # a subject the dataset does not hold: "no recording ..." without the labels table
    "subject_not_in_dataset": Case(
        _edit_labels(_set("subject", "07")), ("labels.tsv", "sub-07", "does not hold")),
    # a run that is not a number: "invalid literal for int() with base 10: 'x'"
    "run_not_a_number": Case(_edit_labels(_set("run", "x")), ("labels.tsv", "run", "'x'")),
    # --labels a folder: IsADirectoryError traceback; a FIFO or a device: never returned
    "labels_is_a_folder": Case(_labels_elsewhere("folder"), ("labels.tsv", "folder")),
    "labels_is_a_fifo": Case(_labels_elsewhere("fifo"), ("labels.tsv", "FIFO")),
    "labels_is_a_device": Case(_labels_elsewhere("device"), ("labels.tsv", "device")),
    # --overwrite onto a folder whose provenance.json is a FIFO: never returned
    "overwrite_provenance_is_a_fifo": Case(_out_with_fifo_record("provenance.json"),
                                           ("frames", "provenance.json")),
    # regression (refused before): 17 offsets
    "offsets_too_many": Case(
        lambda c: _export(c, "--offsets", ",".join(str(-i) for i in range(17))), ("--offsets",)),
}  # fmt: skip


@pytest.mark.parametrize("case", list(EXPORT_CASES), ids=list(EXPORT_CASES))
def test_export_refuses(case, tiny_copy, labels_copy, tmp_path, capsys):
    spec = EXPORT_CASES[case]
    work = tmp_path / "work"
    work.mkdir()
    ctx = {"root": tiny_copy, "labels": labels_copy, "tmp": work,
           "inputs": [tiny_copy, labels_copy]}  # fmt: skip
    args = spec.setup(ctx)
    _assert_refused(capsys, args, inputs=ctx["inputs"], around=(tmp_path, work),
                    names=spec.names, code=spec.code)  # fmt: skip


def test_export_accepts_onsets_within_one_sample(tiny_copy, labels_copy, tmp_path, capsys):
    """An onset written with fewer decimals (within one EEG sample, 1 ms) is the same event
    (a guard of the onset check, exported before and after it)."""
    _edit_labels(_set("onset_s", "4.9104"))({"labels": labels_copy, "root": tiny_copy,
                                             "tmp": tmp_path})  # fmt: skip
    rc, out, err = run_cli(_export({"root": tiny_copy, "labels": labels_copy, "tmp": tmp_path}),
                           capsys)  # fmt: skip
    assert rc == 0, out + err


# -- train-reward: the export it reads -------------------------------------------------------
def _train(ctx) -> list:
    return ["train-reward", ctx["export"], "--out", ctx["tmp"] / "model", "--folds", "2",
            "--epochs", "1", "-q"]  # fmt: skip


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _edit_meta(export: Path, **changes) -> None:
    meta = json.loads((export / "export.json").read_text())
    meta.update(changes)
    (export / "export.json").write_text(json.dumps(meta, indent=2))


def _replace(name: str, kind: str):
    def setup(ctx):
        path = ctx["export"] / name
        if kind == "outside":
            elsewhere = ctx["tmp"] / "elsewhere"
            elsewhere.mkdir()
            shutil.move(path, elsewhere / name)
            ctx["inputs"].append(elsewhere)
            path.symlink_to(elsewhere / name)
            return _train(ctx)
        path.unlink()
        if kind == "zero":
            path.symlink_to("/dev/zero")
        elif kind == "fifo":
            os.mkfifo(path)
        elif kind == "folder":
            path.mkdir()
        return _train(ctx)

    return setup


def _edit_manifest(edit: Callable[[pd.DataFrame], pd.DataFrame]):
    """Rewrite manifest.parquet (and its checksum in export.json, as a script would)."""

    def setup(ctx):
        path = ctx["export"] / "manifest.parquet"
        edit(pd.read_parquet(path)).to_parquet(path, index=False)
        _edit_meta(ctx["export"], manifest_sha256=_sha(path))
        return _train(ctx)

    return setup


def _first_labelled(column: str, value, dtype=None):
    def edit(m):
        if dtype is not None:
            m[column] = m[column].astype(dtype)
        m.loc[m.index[m["kind"] == "labelled"][0], column] = value
        return m

    return edit


def _edit_frames(edit: Callable[[Path], None]):
    def setup(ctx):
        path = ctx["export"] / "frames.npy"
        edit(path)
        _edit_meta(ctx["export"], frames_sha256=_sha(path))
        return _train(ctx)

    return setup


def _append_bytes(path: Path) -> None:
    with open(path, "ab") as fh:
        fh.write(b"\0" * 4096)


def _as_float32(path: Path) -> None:
    array = np.load(path)
    np.save(path, array.astype(np.float32))


def _meta(**changes):
    def setup(ctx):
        _edit_meta(ctx["export"], **changes)
        return _train(ctx)

    return setup


TRAIN_CASES = {
    # the case: frames.npy a link to /dev/zero: the checksum never returned
    "frames_link_to_dev_zero": Case(_replace("frames.npy", "zero"), ("frames.npy", "device")),
    "frames_is_a_fifo": Case(_replace("frames.npy", "fifo"), ("frames.npy", "FIFO")),
    "export_json_link_to_dev_zero": Case(_replace("export.json", "zero"),
                                         ("export.json", "device")),
    # a link out of the export folder: read and trained on, exit 0
    "frames_link_outside": Case(_replace("frames.npy", "outside"),
                                ("frames.npy", "outside the export folder")),
    # manifest.parquet a folder: IsADirectoryError traceback
    "manifest_is_a_folder": Case(_replace("manifest.parquet", "folder"),
                                 ("manifest.parquet", "folder")),
    # frames.npy with bytes its header does not declare (checksum updated): exit 0
    "frames_extra_bytes": Case(_edit_frames(_append_bytes), ("frames.npy", "bytes")),
    # regression (refused before): frames of another dtype
    "frames_float32": Case(_edit_frames(_as_float32), ("frames.npy", "float32")),
    # a label 2 (sklearn: "Target is multiclass ...", naming no file), a label 0.5 (trained
    # on, exit 0), a subject missing (TypeError traceback)
    "manifest_label_2": Case(_edit_manifest(_first_labelled("label", 2)),
                             ("manifest.parquet", "label")),
    "manifest_label_fraction": Case(_edit_manifest(_first_labelled("label", 0.5, float)),
                                    ("manifest.parquet", "label")),
    "manifest_labelled_row_label_minus_1": Case(_edit_manifest(_first_labelled("label", -1)),
                                                ("manifest.parquet", "label")),
    "manifest_subject_missing": Case(_edit_manifest(_first_labelled("subject", None, object)),
                                     ("manifest.parquet", "subject")),
    # export.json edited: counts, subjects and frame offsets that the manifest or the
    # export's provenance contradict were copied into the model's metadata, exit 0
    "export_json_n_labelled_edited": Case(_meta(n_labelled=999), ("export.json", "n_labelled")),
    "export_json_class_balance_edited": Case(_meta(class_balance={"high": 1, "low": 34}),
                                             ("export.json", "class_balance")),
    "export_json_subjects_edited": Case(_meta(subjects=["01", "02", "03"]),
                                        ("export.json", "subjects")),
    "export_json_offsets_edited": Case(_meta(frame_offsets=[-4, -2, 0]),
                                       ("export.json", "frame_offsets")),
}  # fmt: skip


@pytest.mark.parametrize("case", list(TRAIN_CASES), ids=list(TRAIN_CASES))
def test_train_reward_refuses_a_broken_export(case, pair_export, tmp_path, capsys):
    spec = TRAIN_CASES[case]
    export = tmp_path / "export"
    shutil.copytree(pair_export, export)
    work = tmp_path / "work"
    work.mkdir()
    ctx = {"export": export, "tmp": work, "inputs": [export]}
    args = spec.setup(ctx)
    _assert_refused(capsys, args, inputs=ctx["inputs"], around=(tmp_path, work),
                    names=spec.names, code=spec.code)  # fmt: skip


def test_untouched_export_opens(pair_export):
    """The checks above refuse edits, not the export itself (a guard, passes before and
    after)."""
    from cogdata.export import FrameExport

    export = FrameExport(pair_export, verify=True)
    assert len(export) == export.meta["n_stacks"]


# -- simulate --overwrite: the analyses of the dataset it replaces ---------------------------
def _add_analyses(root: Path) -> None:
    """What `preprocess`, `erp` and `labels` leave in a dataset (contents faked: only the
    names matter), and a script the user keeps in the dataset's code/ folder."""
    clean = root / "derivatives" / "cogpipe" / "sub-01" / "eeg"
    clean.mkdir(parents=True)
    for acq in ("day", "night"):
        stem = f"sub-01_task-emergencybraking_acq-{acq}_run-1_desc-clean"
        (clean / f"{stem}_eeg.fif").write_bytes(b"cleaned EEG")
        (clean / f"{stem}_provenance.json").write_text("{}")
    erp = root / "derivatives" / "erp"
    erp.mkdir()
    (erp / "stats.json").write_text("{}")
    (erp / "labels.tsv").write_text("subject\n")
    (root / "code").mkdir()
    (root / "code" / "analysis.py").write_text("print('months of work')\n")


def _simulate(root: Path, *extra) -> list:
    return ["simulate", "--out", root, "--subjects", "1", "--duration-s", "20",
            "--sessions", "braking", "--overwrite", "-q", *extra]  # fmt: skip


def test_simulate_overwrite_refuses_to_discard_analyses(tiny_copy, capsys):
    """Before: `simulate --overwrite` deleted derivatives/cogpipe, derivatives/erp and code/
    without a word. Now it refuses, listing what would be lost, unless confirmed."""
    _add_analyses(tiny_copy)
    line = _assert_refused(
        capsys, _simulate(tiny_copy), inputs=[tiny_copy], around=(tiny_copy.parent,),
        names=("derivatives/cogpipe (2 cleaned recordings)", "derivatives/erp", "code",
               "--discard-derivatives"),
    )  # fmt: skip
    assert "derivatives/simulation" not in line


def test_simulate_overwrite_discards_analyses_when_confirmed(tiny_copy, capsys):
    _add_analyses(tiny_copy)
    around = listing(tiny_copy.parent)
    rc, out, err = run_cli(_simulate(tiny_copy, "--discard-derivatives"), capsys)
    assert rc == 0, out + err
    said = [line for line in out.splitlines() if line.startswith("discarded")]
    assert len(said) == 1, out
    assert "derivatives/cogpipe (2 cleaned recordings)" in said[0] and "code" in said[0]
    assert sorted(p.name for p in (tiny_copy / "derivatives").iterdir()) == ["simulation"]
    assert not (tiny_copy / "code").exists()
    assert listing(tiny_copy.parent) == around


def test_simulate_overwrite_of_a_bare_dataset_needs_no_confirmation(tiny_copy, capsys):
    """Regression: a dataset holding only the simulator's own files is replaced as before."""
    rc, out, err = run_cli(_simulate(tiny_copy), capsys)
    assert rc == 0, out + err
    assert "discarded" not in out


def test_simulate_overwrite_of_a_folder_whose_record_is_a_fifo(tmp_path, capsys):
    """Before: the record derivatives/simulation/simulation.json, a FIFO, was read forever."""
    folder = tmp_path / "dataset"
    (folder / "derivatives" / "simulation").mkdir(parents=True)
    os.mkfifo(folder / "derivatives" / "simulation" / "simulation.json")
    _assert_refused(capsys, _simulate(folder), inputs=[folder], around=(tmp_path,),
                    names=("simulation.json", "not a provenance record"))  # fmt: skip


def test_simulate_refuses_what_the_disk_cannot_hold(tmp_path, monkeypatch, capsys):
    """Before: no check of the space a simulation needs (1000 subjects x 24 h fill any disk,
    then fail half-way). Now refused before any work when the free space is short."""
    free = 10 * 2**20  # 10 MiB free; 2 subjects x 4 sessions x 20 s need about 47 MB

    def usage(path):
        return shutil._ntuple_diskusage(10 * free, 9 * free, free)

    monkeypatch.setattr(shutil, "disk_usage", usage)
    args = ["simulate", "--out", tmp_path / "dataset", "--subjects", "2", "--duration-s",
            "20", "--sessions", "braking", "-q"]  # fmt: skip
    _assert_refused(capsys, args, inputs=[], around=(tmp_path,),
                    names=("--out", "MB", "free", "--subjects"))  # fmt: skip


# -- preprocess --config ---------------------------------------------------------------------
def _no_pipeline(monkeypatch) -> None:
    """A refused run must stop before any recording is cleaned: fail the test if it starts."""
    from analysis.preprocess import runner

    def started(*args, **kwargs):
        raise AssertionError("the pipeline ran on input that should have been refused")

    monkeypatch.setattr(runner, "_run_joblib", started)


def _config(text: bytes | str):
    def setup(ctx):
        path = ctx["tmp"] / "my-config.toml"
        path.write_bytes(text.encode() if isinstance(text, str) else text)
        ctx["inputs"].append(path)
        return ["preprocess", ctx["root"], "--config", path, "-q"]

    return setup


def _config_special(kind: str):
    def setup(ctx):
        path = ctx["tmp"] / "my-config.toml"
        if kind == "folder":
            path.mkdir()
        elif kind == "fifo":
            os.mkfifo(path)
        ctx["inputs"].append(path)
        return ["preprocess", ctx["root"], "--config", path, "-q"]

    return setup


PREPROCESS_CASES = {
    # the case: ICA fitted with its rank taken from about one sample, exit 0
    "ica_decim_huge": Case(_config("[ica]\ndecim = 1000000000\n"),
                           ("my-config.toml", "[ica] decim", "100")),
    # within range, but the 30-s recordings at 250 Hz (7,500 samples) leave 75 samples at
    # decim 100, fewer than the 80 (20 x 2^2) two components need: fitted anyway, exit 0
    "ica_decim_too_few_samples": Case(_config("[ica]\ndecim = 100\n"),
                                      ("ica.decim", "75", "80", "sub-01")),
    "ica_k_too_few_samples": Case(_config("[ica]\nsamples_per_component2 = 1000.0\n"),
                                  ("ica.samples_per_component2", "4000", "sub-01")),
    "ica_k_huge": Case(_config("[ica]\nsamples_per_component2 = 1e12\n"),
                       ("my-config.toml", "[ica] samples_per_component2")),
    # accepted, then refused by MNE or the stage after minutes of cleaning (exit 1)
    "ica_random_state_negative": Case(_config("[ica]\nrandom_state = -1\n"),
                                      ("my-config.toml", "[ica] random_state")),
    "bad_channels_random_state_huge": Case(
        _config("[bad_channels]\nrandom_state = 9223372036854775807\n"),
        ("my-config.toml", "[bad_channels] random_state")),
    # accepted: a billion RANSAC draws, a million torch threads, 10^12 ICA iterations
    "ransac_samples_huge": Case(_config("[bad_channels]\nransac_samples = 1000000000\n"),
                                ("my-config.toml", "[bad_channels] ransac_samples")),
    "torch_threads_huge": Case(_config("[ica]\ntorch_threads = 1000000\n"),
                               ("my-config.toml", "[ica] torch_threads")),
    "ica_max_iter_huge": Case(_config("[ica]\nmax_iter = 1000000000000\n"),
                              ("my-config.toml", "[ica] max_iter")),
    # the file itself: a folder (IsADirectoryError traceback), a FIFO (never returned), not
    # UTF-8 (the decoder's message, naming no file)
    "config_is_a_folder": Case(_config_special("folder"), ("my-config.toml", "folder")),
    "config_is_a_fifo": Case(_config_special("fifo"), ("my-config.toml", "FIFO")),
    "config_not_utf8": Case(_config(b"[ica]\ndecim = 3 # \xff\xfe\n"),
                            ("my-config.toml", "UTF-8")),
    # regression (refused before): NaN
    "asr_cutoff_nan": Case(_config("[asr]\ncutoff = nan\n"), ("my-config.toml", "[asr] cutoff")),
}  # fmt: skip


@pytest.mark.parametrize("case", list(PREPROCESS_CASES), ids=list(PREPROCESS_CASES))
def test_preprocess_refuses(case, tiny_copy, tmp_path, monkeypatch, capsys):
    spec = PREPROCESS_CASES[case]
    _no_pipeline(monkeypatch)
    work = tmp_path / "work"
    work.mkdir()
    ctx = {"root": tiny_copy, "tmp": work, "inputs": [tiny_copy]}
    args = spec.setup(ctx)
    _assert_refused(capsys, args, inputs=ctx["inputs"], around=(tmp_path, work),
                    names=spec.names, code=spec.code)  # fmt: skip


def test_ica_sample_check_before_the_fit():
    """The check run_stages makes before the ICA stage, on the samples left outside BAD spans
    (ASR marks them): refused below k x 2^2 at the configured decim, silent above."""
    from analysis.preprocess.stages import check_ica_samples

    params = {"decim": 3, "samples_per_component2": 20.0}
    check_ica_samples(240, 64, params, recording="rec")
    with pytest.raises(ValueError, match=r"ica.decim = 3 leaves 79 .* fewer than the 80"):
        check_ica_samples(239, 64, params, recording="rec")
    with pytest.raises(ValueError, match="fewer than the 128 EEG channels"):
        check_ica_samples(3 * 100, 128, params, recording="rec")


# -- labels options --------------------------------------------------------------------------
LABELS_CASES = {
    # "window_s=[0.3] must be ...": the setting, not the option
    "window_one_number": (["--window", "0.3"], "--window"),
    "window_reversed": (["--window", "0.5,0.3"], "--window"),
    # "label channels: name at least one channel": no option named
    "no_channels": (["--channels", ","], "--channels"),
    # exit 1, "conditions []: ...": no option named
    "no_conditions": (["--conditions", ","], "--conditions"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(LABELS_CASES), ids=list(LABELS_CASES))
def test_labels_refuses(case, tiny_copy, capsys):
    options, name = LABELS_CASES[case]
    args = ["labels", tiny_copy, "--source", "raw", "-q", *options]
    _assert_refused(capsys, args, inputs=[tiny_copy], around=(tiny_copy.parent,), names=(name,))
