"""Entities, schemas and atomic IO: the small parts everything else relies on."""

from __future__ import annotations

import json
import os

import numpy as np
import pandas as pd
import pytest

from cogdata import io
from cogdata.entities import RecordingKey, key_from_filename
from cogdata.errors import DatasetError
from cogdata.schemas_io import check_json, check_table, load_schema, schema_names


@pytest.mark.parametrize("bad", ["..", "a/b", "0_1", "x-y", "", "sub 1", "../../etc"])
def test_unsafe_entity_values_are_refused(bad):
    with pytest.raises(DatasetError, match="not alphanumeric"):
        RecordingKey(bad, "emergencybraking", "day", 1)
    with pytest.raises(DatasetError):
        RecordingKey("01", "emergencybraking", bad or "..", 1)


def test_paths_are_built_inside_the_root(tmp_path):
    key = RecordingKey("03", "emergencybraking", "night", 2)
    for path in (key.eeg_path(tmp_path), key.gaze_path(tmp_path), key.vehicle_path(tmp_path),
                 key.frames_path(tmp_path), key.frames_index_path(tmp_path)):  # fmt: skip
        assert path.resolve().is_relative_to(tmp_path.resolve())
        assert key_from_filename(path) == key
    assert key.eeg_path(tmp_path).name == "sub-03_task-emergencybraking_acq-night_run-2_eeg.vhdr"
    assert key.vehicle_path(tmp_path).parent.name == "beh"
    assert key.frames_path(tmp_path).parent.name == "scene"


def test_every_schema_is_valid_json_schema():
    names = schema_names()
    assert {"events", "participants", "scans", "physio_eyetrack", "frames", "sim_trials"} <= set(
        names
    )
    for name in names:
        assert load_schema(name)["title"]


def test_table_check_finds_each_kind_of_problem():
    good = pd.DataFrame(
        {
            "onset": [1.0, 2.5],
            "duration": [0.0, 0.0],
            "trial_type": ["brake_onset", "response"],
            "trial": [1, 1],
        }  # fmt: skip
    )
    assert check_table(good, "events") == []
    missing = good.drop(columns="trial")
    assert any("missing required column(s) trial" in p for p in check_table(missing, "events"))
    wrong_enum = good.assign(trial_type=["brake_onset", "honk"])
    assert any("honk" in p for p in check_table(wrong_enum, "events"))
    negative = good.assign(onset=[-1.0, 2.0])
    assert any("below 0" in p for p in check_table(negative, "events"))
    text = good.assign(trial=["one", "two"])
    assert any("numeric" in p for p in check_table(text, "events"))


def test_json_check_reports_the_field():
    problems = check_json({"Name": "x", "BIDSVersion": "v1"}, "dataset_description")
    assert problems and problems[0].startswith("BIDSVersion")
    assert check_json({"Name": "x", "BIDSVersion": "1.10.0"}, "dataset_description") == []


def test_atomic_write_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.json"
    with pytest.raises(RuntimeError):
        with io.atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("crash")
    assert list(tmp_path.iterdir()) == []
    io.write_json(target, {"a": 1})
    assert json.loads(target.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_atomic_dir_is_all_or_nothing(tmp_path):
    out = tmp_path / "ds"
    with pytest.raises(ValueError):
        with io.atomic_dir(out) as tmp:
            (tmp / "a.txt").write_text("x")
            raise ValueError("halfway")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with io.atomic_dir(out) as tmp:
        (tmp / "a.txt").write_text("x")
    assert (out / "a.txt").read_text() == "x"
    with pytest.raises(DatasetError, match="already exists"):
        with io.atomic_dir(out):
            pass


@pytest.mark.parametrize("mask", [0o022, 0o077])
def test_atomic_outputs_get_a_plain_writes_permissions(tmp_path, mask):
    """Files and folders written atomically get 0666/0777 less the umask (a shared dataset
    is readable where the umask allows it), not mkstemp's 0600 or mkdtemp's 0700."""
    old = os.umask(mask)
    try:
        assert io.umask() == mask
        io.write_json(tmp_path / "a.json", {"a": 1})
        with io.atomic_dir(tmp_path / "ds") as tmp:
            (tmp / "b.txt").write_text("x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o666 & ~mask
    assert (tmp_path / "ds").stat().st_mode & 0o777 == 0o777 & ~mask


def test_physio_roundtrip_and_deterministic_gzip(tmp_path):
    df = pd.DataFrame({"timestamp": np.arange(5) / 120, "x": [1.0, np.nan, 3, 4, 5]})
    a, b = tmp_path / "a_physio.tsv.gz", tmp_path / "b_physio.tsv.gz"
    io.write_physio(a, df)
    io.write_physio(b, df)
    assert a.read_bytes() == b.read_bytes()
    io.write_json(tmp_path / "a_physio.json", {"Columns": ["timestamp", "x"]})
    back, _ = io.read_physio(a, tmp_path / "a_physio.json")
    assert np.isnan(back["x"][1]) and np.allclose(back["timestamp"], df["timestamp"], atol=1e-6)


def test_npy_refuses_pickled_objects(tmp_path):
    path = tmp_path / "frames.npy"
    np.save(path, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(DatasetError, match="plain numeric"):
        io.open_npy(path)
