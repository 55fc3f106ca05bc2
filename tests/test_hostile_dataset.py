"""Hostile and careless input to `validate` and the loader (issue 13): a dataset whose files
point outside it, whose sidecars disagree with the data, or whose events are malformed is
reported by `validate` (one line naming the file) and refused by the loader with a
DatasetError naming it. Each case failed on the code before issue 13.
"""

from __future__ import annotations

import json
import shutil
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

from cogdata import DatasetError


# -- validate and the loader -----------------------------------------------------------------
@dataclass
class DatasetCase:
    """A broken dataset: ``breaker(root, outside)`` breaks it and returns the file name that
    ``validate`` must report; ``loader(root)`` (optional) must raise a DatasetError naming it."""

    breaker: Callable[[Path, Path], str]
    loader: Callable | None = None


def _datafile_outside(root: Path, outside: Path) -> str:
    shutil.copy(eeg_path(root, "eeg.eeg"), outside / "x.eeg")
    edit_header(root, "DataFile", "../../../outside/x.eeg")
    return f"{REC}_eeg.vhdr"


def _datafile_etc_passwd(root: Path, outside: Path) -> str:
    edit_header(root, "DataFile", "../../../../../../../../../etc/passwd")
    return f"{REC}_eeg.vhdr"


def _datafile_absolute(root: Path, outside: Path) -> str:
    shutil.copy(eeg_path(root, "eeg.eeg"), outside / "x.eeg")
    edit_header(root, "DataFile", str(outside / "x.eeg"))
    return f"{REC}_eeg.vhdr"


def _markerfile_outside(root: Path, outside: Path) -> str:
    shutil.copy(eeg_path(root, "eeg.vmrk"), outside / "x.vmrk")
    edit_header(root, "MarkerFile", "../../../outside/x.vmrk")
    return f"{REC}_eeg.vhdr"


def _eeg_link_outside(root: Path, outside: Path) -> str:
    data = eeg_path(root, "eeg.eeg")
    shutil.move(data, outside / "x.eeg")
    data.symlink_to(outside / "x.eeg")
    return data.name


def _events_link_outside(root: Path, outside: Path) -> str:
    path = events_path(root)
    shutil.move(path, outside / "events.tsv")
    path.symlink_to(outside / "events.tsv")
    return path.name


def _physio_columns(root: Path, columns: list[str]) -> str:
    path = eeg_path(root, "recording-eye1_physio.json")
    edit_json(path, Columns=columns)
    return f"{REC}_recording-eye1_physio.tsv.gz"


def _physio_fewer_names(root: Path, outside: Path) -> str:
    return _physio_columns(root, ["timestamp", "x_coordinate", "y_coordinate"])


def _physio_more_names(root: Path, outside: Path) -> str:
    return _physio_columns(root, ["timestamp", "x_coordinate", "y_coordinate", "pupil_size",
                                  "blink"])  # fmt: skip


def _physio_name_twice(root: Path, outside: Path) -> str:
    _physio_columns(root, ["timestamp", "x_coordinate", "x_coordinate", "pupil_size"])
    return f"{REC}_recording-eye1_physio.json"


def _vehicle_fewer_names(root: Path, outside: Path) -> str:
    path = root / "sub-01" / "beh" / f"{REC}_recording-vehicle_physio.json"
    columns = json.loads(path.read_text())["Columns"]
    edit_json(path, Columns=columns[:-1])
    return f"{REC}_recording-vehicle_physio.tsv.gz"


def _duplicated_event(root: Path, outside: Path) -> str:
    edit_events(root, lambda ev: pd.concat([ev.iloc[:1], ev]).reset_index(drop=True))
    return events_path(root).name


def _onset_na(root: Path, outside: Path) -> str:
    def edit(ev):
        ev.loc[2, "onset"] = "n/a"
        return ev

    edit_events(root, edit)
    return events_path(root).name


def _onset_text(root: Path, outside: Path) -> str:
    def edit(ev):
        ev.loc[0, "onset"] = "soon"
        return ev

    edit_events(root, edit)
    return events_path(root).name


def _trial_fraction(root: Path, outside: Path) -> str:
    def edit(ev):
        ev.loc[0, "trial"] = "1.5"
        return ev

    edit_events(root, edit)
    return events_path(root).name


def _trial_reused(root: Path) -> str:
    """Two brake onsets numbered as the same trial."""

    def edit(ev):
        brakes = ev.index[ev["trial_type"] == "brake_onset"]
        ev.loc[brakes[1], "trial"] = ev.loc[brakes[0], "trial"]
        return ev

    edit_events(root, edit)
    return events_path(root).name


def _duration_text(root: Path, outside: Path) -> str:
    edit_json(eeg_path(root, "eeg.json"), RecordingDuration="sixty")
    return f"{REC}_eeg.json"


def _sfreq_text(root: Path, outside: Path) -> str:
    edit_json(eeg_path(root, "eeg.json"), SamplingFrequency="fast")
    return f"{REC}_eeg.json"


def _frame_onset_text(root: Path, outside: Path) -> str:
    path = root / "sub-01" / "scene" / f"{REC}_frames.tsv"
    index = pd.read_csv(path, sep="\t", dtype=str)
    index.loc[3, "onset"] = "later"
    index.to_csv(path, sep="\t", index=False)
    return path.name


def _eeg_raises(root: Path):
    recording(root).eeg()


def _gaze_raises(root: Path):
    recording(root).gaze()


def _vehicle_raises(root: Path):
    recording(root).vehicle()


def _events_raise(root: Path):
    recording(root).events()


def _frames_raise(root: Path):
    recording(root).frame_times()


DATASET_CASES = {
    "datafile_outside": DatasetCase(_datafile_outside, _eeg_raises),
    "datafile_etc_passwd": DatasetCase(_datafile_etc_passwd, _eeg_raises),
    "datafile_absolute": DatasetCase(_datafile_absolute, _eeg_raises),
    "markerfile_outside": DatasetCase(_markerfile_outside, _eeg_raises),
    "eeg_link_outside": DatasetCase(_eeg_link_outside, _eeg_raises),
    "events_link_outside": DatasetCase(_events_link_outside, _events_raise),
    "physio_fewer_names": DatasetCase(_physio_fewer_names, _gaze_raises),
    "physio_more_names": DatasetCase(_physio_more_names, _gaze_raises),
    "physio_name_twice": DatasetCase(_physio_name_twice, _gaze_raises),
    "vehicle_fewer_names": DatasetCase(_vehicle_fewer_names, _vehicle_raises),
    "duplicated_event": DatasetCase(_duplicated_event),
    "onset_na": DatasetCase(_onset_na, _events_raise),
    "onset_text": DatasetCase(_onset_text, _events_raise),
    "duration_text": DatasetCase(_duration_text, _eeg_raises),
    "sfreq_text": DatasetCase(_sfreq_text, _eeg_raises),
    "frame_onset_text": DatasetCase(_frame_onset_text, _frames_raise),
}


@pytest.mark.parametrize("case", list(DATASET_CASES), ids=list(DATASET_CASES))
def test_validate_and_loader_refuse(case, tiny_copy, outside, capsys):
    spec = DATASET_CASES[case]
    name = spec.breaker(tiny_copy, outside)
    before = tree_digest(tiny_copy.parent, outside)  # every path and its bytes
    code, out, err = run_cli(["validate", tiny_copy, "--quick", "-q"], capsys)
    assert code == 1, out + err
    assert "Traceback" not in out + err
    named = [line for line in out.splitlines() if name in line]
    assert named, f"{name} not named in: {out}"
    assert len(error_lines(err)) == 1, err  # the "N problem(s)" summary
    if spec.loader is not None:
        with pytest.raises(DatasetError) as info:
            spec.loader(tiny_copy)
        assert name.split("_")[-1] in str(info.value) and "\n" not in str(info.value)
    assert tree_digest(tiny_copy.parent, outside) == before
