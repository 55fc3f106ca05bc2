"""Broken datasets give one clear line naming the file, a non-zero exit, and no traceback."""

from __future__ import annotations

import gzip
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hostile import tree_digest

import cogdata
from cogdata import Dataset, DatasetError
from cogreward.cli import main

REC = "sub-01_task-emergencybraking_acq-day_run-1"


def _eeg(root: Path, suffix: str) -> Path:
    return root / "sub-01" / "eeg" / f"{REC}_{suffix}"


def truncate_eeg(root: Path) -> str:
    path = _eeg(root, "eeg.eeg")
    size = path.stat().st_size
    with open(path, "r+b") as fh:
        fh.truncate(size // 2 + 3)
    return path.name


def sfreq_mismatch(root: Path) -> str:
    path = _eeg(root, "eeg.json")
    meta = json.loads(path.read_text())
    meta["SamplingFrequency"] = 500
    path.write_text(json.dumps(meta))
    return path.name


def missing_channels(root: Path) -> str:
    path = _eeg(root, "channels.tsv")
    path.unlink()
    return path.name


def nan_samples(root: Path) -> str:
    path = _eeg(root, "eeg.eeg")
    data = np.memmap(path, dtype="<f4", mode="r+")
    data[64 * 5000 + 31] = np.nan  # sample 5000 of channel 32 (Cz)
    data.flush()
    return path.name


def gaze_not_monotonic(root: Path) -> str:
    path = _eeg(root, "recording-eye1_physio.tsv.gz")
    lines = gzip.decompress(path.read_bytes()).decode().splitlines()
    lines[100], lines[101] = lines[101], lines[100]
    path.write_bytes(gzip.compress(("\n".join(lines) + "\n").encode()))
    return path.name


def events_past_end(root: Path) -> str:
    path = _eeg(root, "events.tsv")
    ev = pd.read_csv(path, sep="\t", keep_default_na=False)
    ev.loc[len(ev) - 1, "onset"] = 999.0
    ev.to_csv(path, sep="\t", index=False)
    return path.name


def frames_index_too_long(root: Path) -> str:
    path = root / "sub-01" / "scene" / f"{REC}_frames.tsv"
    index = pd.read_csv(path, sep="\t")
    extra = pd.DataFrame({"frame": [len(index), len(index) + 1],
                          "onset": index["onset"].iloc[-1] + np.array([0.1, 0.2])})  # fmt: skip
    pd.concat([index, extra]).to_csv(path, sep="\t", index=False)
    return path.name


def unsafe_entity(root: Path) -> str:
    src = _eeg(root, "events.json")
    bad = src.with_name("sub-01_task-emergency..braking_acq-day_run-1_events.json")
    bad.write_text(src.read_text())
    return bad.name


def empty_recording(root: Path) -> str:
    path = _eeg(root, "eeg.eeg")
    path.write_bytes(b"")
    return path.name


def tsv_missing_column(root: Path) -> str:
    path = _eeg(root, "events.tsv")
    ev = pd.read_csv(path, sep="\t", keep_default_na=False)
    ev.drop(columns="trial_type").to_csv(path, sep="\t", index=False)
    return path.name


BREAKERS = [truncate_eeg, sfreq_mismatch, missing_channels, nan_samples, gaze_not_monotonic,
            events_past_end, frames_index_too_long, unsafe_entity, empty_recording,
            tsv_missing_column]  # fmt: skip


@pytest.mark.parametrize("breaker", BREAKERS, ids=[b.__name__ for b in BREAKERS])
def test_broken_dataset_is_reported_by_file(breaker, tiny_copy, capsys):
    fname = breaker(tiny_copy)
    before = tree_digest(tiny_copy.parent)
    problems = cogdata.validate(tiny_copy)
    assert problems, f"{breaker.__name__}: no problem found"
    assert any(fname in str(p.path) for p in problems), [str(p) for p in problems]
    for p in problems:
        assert "\n" not in str(p)
    code = main(["validate", str(tiny_copy), "--quiet"])
    captured = capsys.readouterr()
    assert code == 1
    assert "Traceback" not in captured.out + captured.err
    assert fname in captured.out
    # validating writes nothing: every path under the dataset's folder and its bytes unchanged
    assert tree_digest(tiny_copy.parent) == before


def test_loader_raises_one_line_errors(tiny_copy):
    sfreq_mismatch(tiny_copy)
    rec = Dataset(tiny_copy).recording(subject="01", task="emergencybraking", acq="day", run=1)
    with pytest.raises(DatasetError, match=r"SamplingFrequency \(500 Hz\) does not match"):
        rec.eeg()
    rec2 = Dataset(tiny_copy).recording(subject="01", task="emergencybraking", acq="night", run=1)
    path = rec2.eeg_file.with_suffix(".eeg")
    with open(path, "r+b") as fh:
        fh.truncate(path.stat().st_size // 3)
    with pytest.raises(DatasetError, match="truncated") as info:
        rec2.eeg()
    assert path.name in str(info.value) and "\n" not in str(info.value)


def test_cli_exit_code_and_message_in_a_real_process(tiny_copy, tmp_path):
    missing_channels(tiny_copy)
    proc = subprocess.run([sys.executable, "-m", "cogreward", "validate", str(tiny_copy), "-q"],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert f"{REC}_channels.tsv" in proc.stdout
    proc = subprocess.run([sys.executable, "-m", "cogreward", "info", str(tmp_path / "nope")],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "not a folder" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "cogreward", "simulate", "--out",
                           str(tmp_path / "x"), "--subjects", "0"],
                          capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2 and "--subjects: 0 is outside [1, 1000]" in proc.stderr
    assert proc.stderr.count("\n") == 1
    assert not (tmp_path / "x").exists()


def test_unsafe_subject_folder_is_refused(tiny_copy):
    (tiny_copy / "sub-a..b").mkdir()
    with pytest.raises(DatasetError, match="not alphanumeric"):
        Dataset(tiny_copy)
    assert any("sub-a..b" in str(p) for p in cogdata.validate(tiny_copy))


def test_simulate_failing_halfway_leaves_nothing(tmp_path, monkeypatch):
    from cogdata.simulate import SimulationConfig, dataset, simulate_dataset

    real = dataset.simulate_recording
    calls = {"n": 0}

    def flaky(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("simulated crash")
        return real(*args, **kwargs)

    monkeypatch.setattr(dataset, "simulate_recording", flaky)
    out = tmp_path / "ds"
    with pytest.raises(RuntimeError, match="simulated crash"):
        simulate_dataset(out, SimulationConfig(n_subjects=1, duration_s=20.0, sessions="braking"))
    assert list(tmp_path.iterdir()) == []


def test_old_bids_version_is_refused_for_the_multimodal_layout(tiny_copy):
    path = tiny_copy / "dataset_description.json"
    desc = json.loads(path.read_text())
    desc["BIDSVersion"] = "1.9.0"
    path.write_text(json.dumps(desc))
    problems = [str(p) for p in cogdata.validate(tiny_copy, read_signals=False)]
    assert problems == [
        "dataset_description.json: BIDSVersion 1.9.0: eye-tracking physio needs BIDS 1.10 or newer"
    ]
