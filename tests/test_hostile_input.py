"""Hostile and careless input (issue 13): no command destroys an input, reads outside the
dataset, trusts a sidecar blindly, takes an unbounded number, or leaves a half-written output.

One parametrised test per command family (`validate` and the loader are in
test_hostile_dataset.py). Every case asserts the exit code, one line naming the file or the
option, no traceback, and every path under the test's folder (the inputs and what lies beside
them) unchanged afterwards: a SHA-256 digest of the whole tree before and after, so nothing was
destroyed, written or left behind. Each case failed on the code before issue 13 (most exited 0
after destroying or misreading something).
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pytest
from hostile import (  # noqa: F401
    REC,
    edit_events,
    edit_header,
    edit_json,
    eeg_path,
    error_lines,
    events_path,
    listing,
    recording,
    run_cli,
    tree_digest,
)
from test_hostile_dataset import _physio_fewer_names, _trial_fraction, _trial_reused  # noqa: E402

from cogdata import Dataset, DatasetError


# -- export ------------------------------------------------------------------------------------
@dataclass
class CommandCase:
    """``setup(ctx)`` prepares the case and returns the arguments after the command name;
    the run must exit ``code`` with one stderr line containing ``names``."""

    setup: Callable[[dict], list]
    names: str
    code: int = 2
    needs_read_only: bool = False


def _export_args(ctx: dict, out, *extra) -> list:
    return [ctx["root"], "--labels", ctx["labels"], "--out", out, "-q", *extra]


def _foreign_folder(ctx: dict) -> Path:
    folder = ctx["tmp"] / "my-thesis"
    folder.mkdir()
    (folder / "chapter1.tex").write_text("months of work\n")
    ctx["inputs"].append(folder)
    return folder


def _edit_labels(ctx: dict, edit: Callable[[pd.DataFrame], pd.DataFrame]) -> None:
    table = pd.read_csv(ctx["labels"], sep="\t", dtype=str, keep_default_na=False)
    edit(table).to_csv(ctx["labels"], sep="\t", index=False)


def _labels_row(column: str, value: str):
    def setup(ctx):
        def edit(t):
            t.loc[0, column] = value
            return t

        _edit_labels(ctx, edit)
        return _export_args(ctx, ctx["tmp"] / "frames")

    return setup


def _labels_duplicate(ctx):
    _edit_labels(ctx, lambda t: pd.concat([t, t.iloc[:1]]).reset_index(drop=True))
    return _export_args(ctx, ctx["tmp"] / "frames")


def _export_over_model(ctx):
    model = ctx["tmp"] / "model"
    model.mkdir()
    (model / "provenance.json").write_text(json.dumps({"tool": "cogreward train-reward"}))
    ctx["inputs"].append(model)
    return _export_args(ctx, model, "--overwrite")


EXPORT_CASES = {
    "out_is_root_overwrite": CommandCase(
        lambda c: _export_args(c, c["root"], "--overwrite"), "is the input"),
    "out_inside_root": CommandCase(
        lambda c: _export_args(c, c["root"] / "sub-01" / "frames"), "lies inside the input"),
    "out_contains_root_overwrite": CommandCase(
        lambda c: _export_args(c, c["root"].parent, "--overwrite"), "contains the input"),
    "out_is_labels_overwrite": CommandCase(
        lambda c: _export_args(c, c["labels"], "--overwrite"), "is the input"),
    "out_contains_labels": CommandCase(
        lambda c: _export_args(c, c["labels"].parent, "--overwrite"), "contains the input"),
    "overwrite_foreign_folder": CommandCase(
        lambda c: _export_args(c, _foreign_folder(c), "--overwrite"), "no provenance.json"),
    "overwrite_other_command": CommandCase(_export_over_model, "cogreward train-reward"),
    "unlabelled_every_negative": CommandCase(
        lambda c: _export_args(c, c["tmp"] / "f", "--unlabelled-every-s", "-1"),
        "--unlabelled-every-s"),
    "unlabelled_every_inf": CommandCase(
        lambda c: _export_args(c, c["tmp"] / "f", "--unlabelled-every-s", "inf"),
        "--unlabelled-every-s"),
    "unlabelled_every_nan": CommandCase(
        lambda c: _export_args(c, c["tmp"] / "f", "--unlabelled-every-s", "nan"),
        "--unlabelled-every-s"),
    "unlabelled_every_huge": CommandCase(
        lambda c: _export_args(c, c["tmp"] / "f", "--unlabelled-every-s", "1e9"),
        "--unlabelled-every-s"),
    "unlabelled_every_tiny": CommandCase(
        lambda c: _export_args(c, c["tmp"] / "f", "--unlabelled-every-s", "0.0001"),
        "--unlabelled-every-s"),
    "offsets_huge": CommandCase(
        lambda c: _export_args(c, c["tmp"] / "f", "--offsets", "-2,-1,100000"), "--offsets"),
    "offsets_repeated": CommandCase(
        lambda c: _export_args(c, c["tmp"] / "f", "--offsets", "0,0,0"), "--offsets"),
    "labels_onset_past_end": CommandCase(_labels_row("onset_s", "999.0"), "labels.tsv"),
    "labels_onset_na": CommandCase(_labels_row("onset_s", "n/a"), "labels.tsv"),
    "labels_onset_negative": CommandCase(_labels_row("onset_s", "-4.0"), "labels.tsv"),
    "labels_trial_fraction": CommandCase(_labels_row("trial", "1.5"), "labels.tsv"),
    "labels_duplicate_row": CommandCase(_labels_duplicate, "labels.tsv"),
    "read_only_location": CommandCase(
        lambda c: _export_args(c, c["read_only"](c["tmp"] / "ro") / "frames"), "not writable",
        needs_read_only=True),
}  # fmt: skip


@pytest.mark.parametrize("case", list(EXPORT_CASES), ids=list(EXPORT_CASES))
def test_export_refuses(case, tiny_copy, labels_copy, read_only, tmp_path, capsys):
    spec = EXPORT_CASES[case]
    work = tmp_path / "work"
    work.mkdir()
    ctx = {"root": tiny_copy, "labels": labels_copy, "tmp": work, "read_only": read_only,
           "inputs": [tiny_copy, labels_copy]}  # fmt: skip
    args = spec.setup(ctx)
    before = tree_digest(tmp_path, *ctx["inputs"])  # every path and its bytes, not just names
    code, out, err = run_cli(["export", *args], capsys)
    assert code == spec.code, out + err
    assert "Traceback" not in out + err
    lines = error_lines(err)
    assert len(lines) == 1 and spec.names in lines[0], err
    assert tree_digest(tmp_path, *ctx["inputs"]) == before


# -- train-reward ----------------------------------------------------------------------------
def _train_args(ctx: dict, out, *extra) -> list:
    return [ctx["export"], "--out", out, "--folds", "2", "--epochs", "1", "-q", *extra]


def _over_dataset(ctx):
    ctx["inputs"].append(ctx["root"])
    return _train_args(ctx, ctx["root"], "--overwrite")


TRAIN_CASES = {
    "out_is_export_overwrite": CommandCase(
        lambda c: _train_args(c, c["export"], "--overwrite"), "is the input"),
    "out_inside_export": CommandCase(
        lambda c: _train_args(c, c["export"] / "model"), "lies inside the input"),
    "out_contains_export_overwrite": CommandCase(
        lambda c: _train_args(c, c["export"].parent, "--overwrite"), "contains the input"),
    "overwrite_dataset_root": CommandCase(_over_dataset, "no provenance.json"),
    "overwrite_foreign_folder": CommandCase(
        lambda c: _train_args(c, _foreign_folder(c), "--overwrite"), "no provenance.json"),
    "folds_text": CommandCase(lambda c: _train_args(c, c["tmp"] / "m") + ["--folds", "five"],
                              "--folds"),
    "epochs_huge": CommandCase(
        lambda c: _train_args(c, c["tmp"] / "m", "--epochs", "1000000"), "--epochs"),
    "epochs_unknown_model": CommandCase(
        lambda c: _train_args(c, c["tmp"] / "m", "--epochs", "60,resnet=8"), "--epochs"),
    "patience_huge": CommandCase(
        lambda c: _train_args(c, c["tmp"] / "m", "--patience", "1000000"), "--patience"),
    "batch_size_huge": CommandCase(
        lambda c: _train_args(c, c["tmp"] / "m", "--batch-size", "100000"), "--batch-size"),
    "lr_negative": CommandCase(lambda c: _train_args(c, c["tmp"] / "m", "--lr", "-1"), "--lr"),
    "lr_inf": CommandCase(lambda c: _train_args(c, c["tmp"] / "m", "--lr", "inf"), "--lr"),
    "seed_negative": CommandCase(lambda c: _train_args(c, c["tmp"] / "m", "--seed", "-1"),
                                 "--seed"),
    "read_only_location": CommandCase(
        lambda c: _train_args(c, c["read_only"](c["tmp"] / "ro") / "m"), "not writable",
        needs_read_only=True),
}  # fmt: skip


@pytest.mark.parametrize("case", list(TRAIN_CASES), ids=list(TRAIN_CASES))
def test_train_reward_refuses(case, pair_export, tiny_copy, read_only, tmp_path, capsys):
    spec = TRAIN_CASES[case]
    export = tmp_path / "export"
    shutil.copytree(pair_export, export)
    work = tmp_path / "work"
    work.mkdir()
    ctx = {"export": export, "root": tiny_copy, "tmp": work, "read_only": read_only,
           "inputs": [export]}  # fmt: skip
    args = spec.setup(ctx)
    before = tree_digest(tmp_path, *ctx["inputs"])  # every path and its bytes, not just names
    code, out, err = run_cli(["train-reward", *args], capsys)
    assert code == spec.code, out + err
    assert "Traceback" not in out + err
    lines = error_lines(err)
    assert len(lines) == 1 and spec.names in lines[0], err
    assert tree_digest(tmp_path, *ctx["inputs"]) == before


# -- model folders ---------------------------------------------------------------------------
def _meta_edit(**changes):
    def edit(folder: Path, other: Path) -> None:
        meta = json.loads((folder / "model.json").read_text())
        for dotted, value in changes.items():
            node = meta
            *parents, last = dotted.split("__")
            for p in parents:
                node = node[p]
            node[last] = value
        (folder / "model.json").write_text(json.dumps(meta))

    return edit


def _without_onnx(edit):
    def run(folder: Path, other: Path) -> None:
        meta = json.loads((folder / "model.json").read_text())
        meta.pop("onnx")
        (folder / "model.json").write_text(json.dumps(meta))
        (folder / "model.onnx").unlink()
        edit(folder, other)

    return run


def _onnx_elsewhere(folder: Path, other: Path) -> None:
    _meta_edit(onnx__file=f"../{other.name}/model.onnx")(folder, other)


def _onnx_absolute(folder: Path, other: Path) -> None:
    _meta_edit(onnx__file=str(other / "model.onnx"))(folder, other)


def _weights_link(folder: Path, other: Path) -> None:
    (folder / "model.safetensors").unlink()
    (folder / "model.safetensors").symlink_to(other / "model.safetensors")


def _load_model(folder: Path):
    from rewardmodel import load_model

    return load_model(folder)


def _load_onnx(folder: Path):
    from rewardmodel.checkpoint import load_onnx

    return load_onnx(folder)


def _reward(folder: Path):
    from rewardmodel import CognitiveReward

    return CognitiveReward.load(folder)


MODEL_CASES = {
    "onnx_file_elsewhere": (_onnx_elsewhere, _load_onnx, "onnx.file"),
    "onnx_file_absolute": (_onnx_absolute, _load_onnx, "onnx.file"),
    "onnx_file_elsewhere_torch": (_onnx_elsewhere, _load_model, "onnx.file"),
    "weights_link_outside": (_weights_link, _load_model, "weights.file"),
    "frame_size_edited_no_onnx": (_without_onnx(_meta_edit(input__shape=[3, 90, 160])),
                                  _load_model, "input.shape"),
    "frame_size_edited_reward": (_without_onnx(_meta_edit(input__shape=[3, 90, 160])),
                                 _reward, "input.shape"),
    "frame_offsets_edited": (_without_onnx(_meta_edit(frame_offsets=[-4, -2, 0])),
                             _load_model, "frame_offsets"),
    "threshold_edited": (_meta_edit(threshold=0.05), _load_model, "threshold"),
    "label_rule_edited": (_meta_edit(label_rule={"source": "my own"}), _load_onnx,
                          "label_rule"),
    "frame_rate_edited": (_without_onnx(_meta_edit(frame_rate_hz=60.0)), _load_model,
                          "frame_rate_hz"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(MODEL_CASES), ids=list(MODEL_CASES))
def test_model_folder_refused(case, pair_model, tmp_path):
    from rewardmodel import CheckpointError

    edit, load, names = MODEL_CASES[case]
    folder, other = tmp_path / "model", tmp_path / "other"
    shutil.copytree(pair_model, folder)
    shutil.copytree(pair_model, other)
    edit(folder, other)
    before = tree_digest(tmp_path)
    with pytest.raises(CheckpointError) as info:
        load(folder)
    message = str(info.value)
    assert names in message and "\n" not in message, message
    assert tree_digest(tmp_path) == before
    assert listing(tmp_path) == ["model", "other"]


def test_untouched_model_loads(pair_model, pair_export):
    """The checks above refuse edits, not the model itself (with and without ONNX): the loaded
    reward maps the export's stacks to float32 probabilities in [0, 1], the sigmoid of the
    network's logit on the normalised frames, the same from ONNX (1e-5) and for a stack alone
    as inside its batch (1e-6: the network is in eval mode)."""
    import numpy as np
    import torch

    from cogdata.export import FrameExport
    from rewardmodel import CognitiveReward, load_model
    from rewardmodel.checkpoint import load_onnx

    model, meta = load_model(pair_model)
    assert meta["input"]["shape"] == [3, 45, 80]
    load_onnx(pair_model)
    reward = CognitiveReward.load(pair_model)
    frames = np.array(FrameExport(pair_export).frames[:16])
    p = reward(frames)
    assert p.dtype == np.float32 and p.shape == (16,), (p.dtype, p.shape)
    assert np.all((p >= 0.0) & (p <= 1.0)), p
    with torch.inference_mode():
        logit = model((torch.from_numpy(frames).float() - 127.5) / 127.5)
    np.testing.assert_allclose(p, torch.sigmoid(logit).reshape(-1).numpy(), atol=1e-6)
    np.testing.assert_allclose(CognitiveReward.load(pair_model, backend="onnx")(frames), p,
                               atol=1e-5)  # fmt: skip
    np.testing.assert_allclose(reward(frames[5]), p[5:6], atol=1e-6)


# -- the other commands: simulate, preprocess, erp, labels -----------------------------------
def _simulate_over(ctx):
    folder = _foreign_folder(ctx)
    return ["simulate", "--out", folder, "--subjects", "1", "--duration-s", "20",
            "--sessions", "braking", "--overwrite", "-q"]  # fmt: skip


OTHER_CASES = {
    "simulate_overwrite_foreign_folder": CommandCase(_simulate_over, "no derivatives/"),
    "simulate_duration_inf": CommandCase(
        lambda c: ["simulate", "--out", c["tmp"] / "s", "--duration-s", "inf"], "--duration-s"),
    "simulate_subjects_huge": CommandCase(
        lambda c: ["simulate", "--out", c["tmp"] / "s", "--subjects", "1000000"], "--subjects"),
    "simulate_jobs_zero": CommandCase(
        lambda c: ["simulate", "--out", c["tmp"] / "s", "--n-jobs", "0"], "--n-jobs"),
    "preprocess_jobs_zero": CommandCase(
        lambda c: ["preprocess", c["root"], "--n-jobs", "0", "-q"], "--n-jobs"),
    "preprocess_read_only": CommandCase(
        lambda c: ["preprocess", c["root"], "-q"] if c["read_only"](c["root"] / "derivatives")
        else [], "not writable", needs_read_only=True),
    "labels_read_only": CommandCase(
        lambda c: ["labels", c["root"], "-q"] if c["read_only"](c["root"] / "derivatives")
        else [], "not writable", needs_read_only=True),
    "erp_read_only": CommandCase(
        lambda c: ["erp", c["root"], "-q"] if c["read_only"](c["root"] / "derivatives")
        else [], "not writable", needs_read_only=True),
    "erp_permutations_zero": CommandCase(
        lambda c: ["erp", c["root"], "--n-permutations", "0", "-q"], "--n-permutations"),
    "erp_permutations_huge": CommandCase(
        lambda c: ["erp", c["root"], "--n-permutations", "1000000000", "-q"],
        "--n-permutations"),
    "erp_jobs_zero": CommandCase(lambda c: ["erp", c["root"], "--n-jobs", "0", "-q"],
                                 "--n-jobs"),
    "erp_tmin_nan": CommandCase(lambda c: ["erp", c["root"], "--tmin", "nan", "-q"], "--tmin"),
    "erp_latency_window_inf": CommandCase(
        lambda c: ["erp", c["root"], "--latency-window", "0.3,inf", "-q"], "--latency-window"),
    "labels_moving_average_huge": CommandCase(
        lambda c: ["labels", c["root"], "--moving-average", "100000000", "-q"],
        "--moving-average"),
    "labels_threshold_nan": CommandCase(
        lambda c: ["labels", c["root"], "--threshold-uv", "nan", "-q"], "--threshold-uv"),
    "labels_window_inf": CommandCase(
        lambda c: ["labels", c["root"], "--window", "0.3,inf", "-q"], "--window"),
    "labels_trial_fraction_in_events": CommandCase(
        lambda c: ["labels", c["root"], "--source", "raw", "-q"]
        if _trial_fraction(c["root"], c["tmp"]) else [], f"{REC}_events.tsv"),
    "erp_duplicate_trial_number": CommandCase(
        lambda c: ["erp", c["root"], "--source", "raw", "-q"] if _trial_reused(c["root"])
        else [], f"{REC}_events.tsv"),
    "labels_aoi_margin_huge": CommandCase(
        lambda c: ["labels", c["root"], "--aoi-margin-px", "1e12", "-q"], "--aoi-margin-px"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(OTHER_CASES), ids=list(OTHER_CASES))
def test_other_commands_refuse(case, tiny_copy, read_only, tmp_path, capsys):
    spec = OTHER_CASES[case]
    work = tmp_path / "work"
    work.mkdir()
    ctx = {"root": tiny_copy, "tmp": work, "read_only": read_only, "inputs": [tiny_copy]}
    args = spec.setup(ctx)
    names = spec.names
    before = tree_digest(tmp_path, *ctx["inputs"])  # every path and its bytes, not just names
    code, out, err = run_cli(args, capsys)
    assert code == spec.code, out + err
    assert "Traceback" not in out + err
    lines = error_lines(err)
    assert len(lines) == 1 and names in lines[0], err
    assert tree_digest(tmp_path, *ctx["inputs"]) == before


# -- handled, not refused: duplicates are counted, JSON is strict, runs do not collide -------
def test_duplicated_event_is_dropped_and_counted(tiny_copy, capsys):
    """A copied brake-onset row is one trial: labels drops the copy as a duplicate (never
    labelled) and the counts add up."""
    edit_events(tiny_copy, lambda ev: pd.concat([ev.iloc[:1], ev]).reset_index(drop=True))
    # every control mode labelled, so that each kept trial has a label (default: active only)
    args = ["labels", tiny_copy, "--source", "raw", "--no-gaze-check", "--conditions", "all", "-q"]
    code, out, err = run_cli(args, capsys)
    assert code == 0, err
    summary = json.loads((tiny_copy / "derivatives" / "erp" / "labels.json").read_text())
    n = summary["n_trials"]
    dropped = sum(v for k, v in n.items() if k.startswith("dropped_"))
    assert n["dropped_duplicate"] == 1
    assert n["total"] == n["kept"] + dropped
    table = pd.read_csv(tiny_copy / "derivatives" / "erp" / "labels.tsv", sep="\t",
                        dtype={"subject": str, "run": str}, keep_default_na=False)  # fmt: skip
    labelled = table[table["label"].isin(["high", "low"])]
    assert len(labelled) == n["kept"] == summary["n"]
    assert not labelled.duplicated(["subject", "task", "acq", "run", "trial"]).any()
    assert (table["drop_reason"] == "duplicate").sum() == 1
    assert "duplicate" in out


def test_json_outputs_are_strict(tmp_path):
    from cogdata import io as cio

    path = cio.write_json(tmp_path / "a.json", {"x": float("nan"), "y": [1.0, float("nan")]})
    text = path.read_text()
    assert "NaN" not in text and json.loads(text) == {"x": None, "y": [1.0, None]}
    with pytest.raises(ValueError, match=r"b\.json\.z"):
        cio.write_json(tmp_path / "b.json", {"z": float("inf")})
    assert listing(tmp_path) == ["a.json"]


def test_output_lock_refuses_a_second_writer(tmp_path):
    from cogdata.safety import OutputError, output_lock

    out = tmp_path / "export"
    with output_lock(out):
        with pytest.raises(OutputError, match="being written by another run"):
            with output_lock(out):
                pass
    with output_lock(out):  # released: a later run gets it
        pass
    assert listing(tmp_path) == []


def test_stale_temp_folder_is_removed_only_when_its_owner_is_gone(tmp_path):
    from cogdata.safety import remove_stale, temp_prefix

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    prefix = temp_prefix("sub-01_task-x")
    live_dir = tmp_path / f"{prefix}{os.getpid()}-abc"
    dead_dir = tmp_path / f"{prefix}{dead.pid}-def"
    other = tmp_path / f"{temp_prefix('sub-02_task-x')}{dead.pid}-ghi"
    for d in (live_dir, dead_dir, other):
        d.mkdir()
        (d / "part.fif").write_bytes(b"x")
    assert remove_stale(tmp_path, prefix) == [dead_dir]
    assert live_dir.exists() and other.exists() and not dead_dir.exists()


def test_preprocess_refuses_a_recording_another_run_is_writing(tiny_copy):
    """While one run holds a recording's lock, a second run fails that recording in one line
    and touches none of the first run's files (its live temporary folder included)."""
    from analysis.preprocess.config import load_config
    from analysis.preprocess.runner import output_paths, preprocess_recording
    from cogdata.safety import output_lock, temp_prefix

    rec = recording(tiny_copy)
    paths = output_paths(tiny_copy, rec.key, report=False)
    out_dir = paths["clean"].parent
    out_dir.mkdir(parents=True)
    stem = paths["clean"].name.removesuffix("_desc-clean_eeg.fif")
    live = out_dir / f"{temp_prefix(stem)}{os.getpid()}-live"
    live.mkdir()
    entities = {"subject": "01", "task": "emergencybraking", "acq": "day", "run": 1}
    with output_lock(paths["clean"]):
        outcome = preprocess_recording(str(tiny_copy), entities, load_config(), report=False)
    assert outcome.status == "failed" and "being written by another run" in outcome.error
    assert "\n" not in outcome.error
    assert live.is_dir()


def test_cache_key_covers_every_file_read(tiny_copy):
    """The preprocessing inputs are every file the EEG reader reads, the data file named by
    the header included (renamed here), so editing any of them invalidates the cache."""
    from analysis.preprocess.runner import input_files

    data = eeg_path(tiny_copy, "eeg.eeg")
    data.rename(data.with_name("renamed.eeg"))
    edit_header(tiny_copy, "DataFile", "renamed.eeg")
    files = {p.name for p in input_files(recording(tiny_copy))}
    expected = {"renamed.eeg", f"{REC}_eeg.vhdr", f"{REC}_eeg.vmrk", f"{REC}_eeg.json",
                f"{REC}_channels.tsv", f"{REC}_events.tsv", "sub-01_scans.tsv"}  # fmt: skip
    assert expected <= files, files
    assert f"{REC}_eeg.eeg" not in files


def test_gzip_physio_with_fewer_names_is_not_shifted(tiny_copy):
    """The case that used to shift every gaze column by one: now refused, never misread."""
    _physio_fewer_names(tiny_copy, tiny_copy)
    path = eeg_path(tiny_copy, "recording-eye1_physio.tsv.gz")
    n_fields = len(gzip.decompress(path.read_bytes()).decode().splitlines()[0].split("\t"))
    assert n_fields == 4
    with pytest.raises(DatasetError, match="has 4 columns but 'Columns'"):
        recording(tiny_copy).gaze()


def test_eeglab_data_file_outside_is_refused(tmp_path):
    """An EEGLAB ``.set`` whose ``EEG.data`` names a ``.fdt`` outside the dataset: MNE follows
    it; the loader refuses it and validate reports it."""
    import mne
    import mne_bids
    import numpy as np
    import scipy.io

    import cogdata

    rng = np.random.default_rng(0)
    info = mne.create_info(["Fz", "Cz", "Pz", "Oz"], 250.0, "eeg")
    raw = mne.io.RawArray(rng.normal(size=(4, 2500)) * 1e-6, info, verbose=False)
    root = tmp_path / "eeglab"
    bp = mne_bids.BIDSPath(subject="05", task="oddball", run=1, datatype="eeg", root=root)
    mne_bids.write_raw_bids(raw, bp, format="EEGLAB", allow_preload=True, verbose=False)
    (rec,) = Dataset(root).recordings()
    rec.eeg()  # the intact dataset reads
    mat = {k: v for k, v in scipy.io.loadmat(rec.eeg_file).items() if not k.startswith("__")}
    outside = tmp_path / "outside" / "x.fdt"
    outside.parent.mkdir()
    np.asarray(mat["data"], dtype="<f4").ravel(order="F").tofile(outside)
    mat["data"] = "../../../outside/x.fdt"
    scipy.io.savemat(rec.eeg_file, mat, appendmat=False)
    followed = mne.io.read_raw_eeglab(rec.eeg_file, verbose=False)
    assert Path(followed.filenames[0]).resolve() == outside  # what MNE alone would read
    with pytest.raises(DatasetError, match="EEGLAB data file .* outside the dataset root"):
        Dataset(root).recordings()[0].eeg()
    problems = [str(p) for p in cogdata.validate(root, read_signals=False)]
    assert any(rec.eeg_file.name in p and "outside the dataset root" in p for p in problems)
