"""``import-eyelink`` on real EyeLink ``.edf`` recordings (read with eyelinkio, no edf2asc).

The recordings are the ones eyelinkio 0.3.0 ships in its wheel, fetched by ``make realdata``
(:data:`cogdata.realdata.EYELINK_EDF`); without them these tests skip with "real data not
fetched: run make realdata" (and fail under CI, whose ``make install`` fetches them). The EEG
is written by the test: noise, with one event per ``SYNCTIME`` message of the EDF, on a clock
that starts 1 s before the tracker's and runs 1.0001 times faster.

Facts of ``test_raw.edf`` used below, read from the file with the EDF API (each sample's own
timestamp, which eyelinkio's ``read_edf`` does not keep): left eye, 1000 Hz; block 1 holds
136 samples from 415839 ms, block 2 66691 samples from 464321 to 531011 ms (48.3 s later); 20
``SYNCTIME`` messages; 7 blinks, the first from 475483 to 475572 ms.
"""

from __future__ import annotations

import json
import os
import shutil

import mne
import numpy as np
import pytest

from cogdata import realdata

pytestmark = pytest.mark.truth

SFREQ = 250.0
CHANNELS = ("Fz", "Cz", "Pz", "Oz", "C3", "C4")
LEAD_S, DRIFT = 1.0, 1.0001  # EEG time = LEAD_S + DRIFT * (tracker time from the first sample)
FIRST_MS, BLOCK2_MS, LAST_MS, N_BLOCK1, N_SAMPLES = 415839, 464321, 531011, 136, 66827
EVENT_ID = {"SYNCTIME": 100}  # 100: no "TRIALID n" message ends in it (n is 1-20)


@pytest.fixture(scope="module")
def edf_folder():
    folder = realdata.fetched_path(realdata.EYELINK_EDF)
    if folder is None:
        if os.environ.get("CI"):
            pytest.fail(f"eyelink_edf: {realdata.SKIP_REASON} (CI fetches it in make install)")
        pytest.skip(realdata.SKIP_REASON)
    return folder


@pytest.fixture(scope="module")
def edf(edf_folder):
    from cogdata.eyelink_edf import scan_edf

    return scan_edf(edf_folder / "test_raw.edf")


def _sync_onsets(edf) -> np.ndarray:
    """EEG onsets (s) of the recording's SYNCTIME messages, on the 250 Hz EEG sample grid."""
    t = np.array([t for t, text in edf.messages if text == "SYNCTIME"])
    return np.round((LEAD_S + DRIFT * t) * SFREQ) / SFREQ


def _eeg_root(path, onsets, duration_s: float = 120.0):
    """A plain BIDS EEG dataset (sub-01, task-edf) with a SYNCTIME event at each onset."""
    import mne_bids

    rng = np.random.default_rng(0)
    n = int(duration_s * SFREQ)
    info = mne.create_info(list(CHANNELS), SFREQ, "eeg")
    raw = mne.io.RawArray(rng.standard_normal((len(CHANNELS), n)) * 10e-6, info, verbose=False)
    raw.set_montage("colin27_1020", verbose=False)
    raw.info["line_freq"] = 50.0
    events = np.column_stack([np.round(np.asarray(onsets) * SFREQ).astype(int),
                              np.zeros(len(onsets), int), np.full(len(onsets), 100)])  # fmt: skip
    bids_path = mne_bids.BIDSPath(subject="01", task="edf", datatype="eeg", root=path)
    mne_bids.write_raw_bids(raw, bids_path, events=events, event_id=EVENT_ID,
                            format="BrainVision", allow_preload=True, verbose="error")  # fmt: skip
    return path


@pytest.fixture(scope="module")
def eeg_root(edf, tmp_path_factory):
    return _eeg_root(tmp_path_factory.mktemp("edf") / "bids", _sync_onsets(edf))


def _import(source, root, *extra):
    from cogreward.cli import main

    return main(["import-eyelink", str(source), str(root), "--subject", "01", "--task", "edf",
                 *map(str, extra)])  # fmt: skip


def _copy(root, tmp_path):
    out = tmp_path / "bids"
    shutil.copytree(root, out)
    return out


def _refused(capsys, root, rc, *words):
    """Exit 2, one line naming the file with ``words``, and no gaze or provenance written."""
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err, err
    assert all(w in err for w in words), err
    assert not list(root.rglob("*physio*")) and not (root / "derivatives").exists()
    return err


# -- the real recording --------------------------------------------------------------------
def test_scan_reads_the_recordings_own_timestamps(edf):
    layout = edf.layout
    assert layout.rate == 1000.0 and layout.eyes == ("left",) and layout.n_blocks == 2
    assert len(layout.times_ms) == N_SAMPLES and edf.values.shape == (3, N_SAMPLES)
    assert layout.times_ms[0] == FIRST_MS and layout.times_ms[-1] == LAST_MS
    assert layout.times_ms[N_BLOCK1] == BLOCK2_MS  # the 48.3-s gap between the blocks is kept
    assert sum(text == "SYNCTIME" for _, text in edf.messages) == 20
    assert [text for _, text in edf.messages if text.startswith("TRIALID")] == [
        f"TRIALID {i}" for i in range(1, 21)
    ]
    assert len(edf.blinks) == 7
    # the first blink: 475483 to 475572 ms, which edf2asc writes "EBLINK L 475483 475572 90"
    onset, duration, eye = edf.blinks[0]
    assert (round(onset * 1000, 6), round(duration * 1000, 6), eye) == (475483 - FIRST_MS, 90, 0)
    # lost samples are NaN, as eyelinkio reads them (710 in this file, all in x and y)
    assert int(np.isnan(edf.values[0]).sum()) == 710
    assert np.array_equal(np.isnan(edf.values[0]), np.isnan(edf.values[1]))


def test_real_edf_imports_on_the_eeg_clock(edf, edf_folder, eeg_root, tmp_path, capsys):
    import eyelinkio

    from cogdata import Dataset
    from cogdata.validation import validate

    root = _copy(eeg_root, tmp_path)
    assert _import(edf_folder / "test_raw.edf", root) == 0
    out = capsys.readouterr().out
    assert "20 shared triggers" in out and "loadEvents" not in out  # the EDF API is quiet
    rec = Dataset(root).recordings()[0]
    gaze = rec.gaze()
    n_slots = LAST_MS - FIRST_MS + 1  # a row per ms from the first to the last sample
    assert len(gaze) == n_slots
    t = gaze["timestamp"].to_numpy()
    # the clock: 1 s lead and 1.0001 drift. The EEG's events sit on its 4-ms sample grid
    # (+-2 ms), which over the 58 s the 20 triggers span bounds the slope's error by
    # 4 ms / 58 s < 7e-5, and the clock's by 5 ms over the 115 s of the recording
    assert np.max(np.abs(t - (LEAD_S + DRIFT * np.arange(n_slots) / 1000.0))) < 5e-3
    record = json.loads(next((root / "derivatives" / "eyelinkimport").rglob("*_provenance.json"))
                        .read_text())  # fmt: skip
    found = record["alignment"]
    assert found["n_shared_events"] == 20 and found["max_residual_ms"] <= 2.5
    assert abs(found["rate"] - DRIFT) < 7e-5 and abs(found["offset_s"] - LEAD_S) < 5e-3
    assert found["missing_samples"] == n_slots - N_SAMPLES  # the gap between the blocks
    assert found["reader"].startswith("eyelinkio")
    sidecar = json.loads(rec.key.gaze_path(rec.root, ".json").read_text())
    assert abs(sidecar["SamplingFrequency"] - 1000.0 / DRIFT) < 0.05
    assert record["inputs"][0]["path"].endswith("test_raw.edf")
    # values: eyelinkio's samples at their own times, NaN in the gap, in blinks and where lost
    ref = eyelinkio.read_edf(edf_folder / "test_raw.edf")["samples"]
    i = np.arange(N_SAMPLES)
    slot = np.where(i < N_BLOCK1, i, BLOCK2_MS - FIRST_MS + i - N_BLOCK1)
    x = gaze["x_coordinate"].to_numpy()
    in_gap = np.ones(n_slots, dtype=bool)
    in_gap[slot] = False
    assert np.isnan(x[in_gap]).all()
    blink = np.zeros(n_slots, dtype=bool)
    for onset, duration, _ in edf.blinks:
        blink[int(round(onset * 1000)) : int(round((onset + duration) * 1000)) + 1] = True
    assert found["blink_samples"] == int(blink.sum())
    assert np.isnan(x[blink]).all()
    keep = ~blink[slot]
    np.testing.assert_allclose(x[slot][keep], ref[0][keep], rtol=0, atol=1e-3)
    np.testing.assert_allclose(gaze["pupil_size"].to_numpy()[slot][keep & ~np.isnan(ref[0])],
                               ref[2][keep & ~np.isnan(ref[0])], rtol=0, atol=1e-3)  # fmt: skip
    assert found["lost_samples"] == int((np.isnan(ref[0]) & ~blink[slot]).sum())
    assert validate(root) == []


def _write_asc(edf, path):
    """The recording as edf2asc writes it (its documented ASCII format: ``START``, ``SAMPLES``
    with the rate, one line per sample with ``.`` for lost values, ``MSG``, ``SBLINK``/
    ``EBLINK`` with the duration counting both ends, ``END``), from the EDF's own timestamps.
    eyelinkio writes no .asc and no package ships both files of one recording."""
    lay = edf.layout
    start = lay.start_ms
    events: dict[int, list[str]] = {}
    for t, text in edf.messages:
        events.setdefault(int(round(start + t * 1000)), []).append(
            f"MSG\t{round(start + t * 1000)} {text}"
        )
    for onset, duration, _ in edf.blinks:
        s, e = round(start + onset * 1000), round(start + (onset + duration) * 1000) - 1
        events.setdefault(s, []).append(f"SBLINK L {s}")
        events.setdefault(e, []).append(f"EBLINK L {s}\t{e}\t{e - s + 1}")
    lines = ["** CONVERTED FROM TEST_RAW.EDF", "**"]
    x, y, p = edf.values
    for b in range(lay.n_blocks):
        idx = np.flatnonzero(lay.blocks == b)
        t0, t1 = int(lay.times_ms[idx[0]]), int(lay.times_ms[idx[-1]])
        lines += [f"START\t{t0} \tLEFT\tSAMPLES\tEVENTS",
                  "EVENTS\tGAZE\tLEFT\tRATE\t1000.00\tTRACKING\tCR\tFILTER\t2",
                  "SAMPLES\tGAZE\tLEFT\tRATE\t1000.00\tTRACKING\tCR\tFILTER\t2"]  # fmt: skip
        for i in idx:
            t = int(lay.times_ms[i])
            lines += events.pop(t, [])
            if np.isnan(x[i]) or np.isnan(y[i]):
                lines.append(f"{t}\t   .\t   .\t    0.0\t...")
            else:
                lines.append(f"{t}\t{x[i]:7.1f}\t{y[i]:7.1f}\t{p[i]:7.1f}\t...")
        lines.append(f"END\t{t1 + 1} \tSAMPLES\tEVENTS\tRES\t  38.00\t  35.00")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_asc_and_edf_of_one_recording_give_the_same_gaze(edf, edf_folder, eeg_root, tmp_path):
    from cogdata import Dataset

    gazes = []
    for name, source in (("edf", edf_folder / "test_raw.edf"),
                         ("asc", _write_asc(edf, tmp_path / "test_raw.asc"))):  # fmt: skip
        root = _copy(eeg_root, tmp_path / name)
        assert _import(source, root) == 0
        gazes.append(Dataset(root).recordings()[0].gaze())
    from_edf, from_asc = gazes
    assert len(from_edf) == len(from_asc)
    np.testing.assert_allclose(from_edf["timestamp"], from_asc["timestamp"], rtol=0, atol=1e-6)
    for column in ("x_coordinate", "y_coordinate", "pupil_size"):
        a, b = from_edf[column].to_numpy(), from_asc[column].to_numpy()
        assert np.array_equal(np.isnan(a), np.isnan(b)), column
        np.testing.assert_allclose(a, b, rtol=0, atol=0.051, equal_nan=True)  # .asc: 0.1 px


def test_binocular_edf_needs_the_eye(edf_folder, eeg_root, tmp_path, capsys):
    root = _copy(eeg_root, tmp_path)
    rc = _import(edf_folder / "test_raw_binocular.edf", root)
    _refused(capsys, root, rc, "test_raw_binocular.edf", "--eye")


# -- refusals ------------------------------------------------------------------------------
def test_eeg_edf_is_refused(eeg_root, tmp_path, capsys):
    """An EEG file in the European Data Format (written with edfio via MNE), under an
    upper-case ``.EDF``: the suffix is read case-insensitively and the signature decides."""
    raw = mne.io.RawArray(np.zeros((2, 500)), mne.create_info(["Cz", "Pz"], 250.0, "eeg"),
                          verbose=False)  # fmt: skip
    path = tmp_path / "eeg.EDF"
    raw.export(path, fmt="edf", verbose=False)
    assert path.read_bytes()[:8] == b"0       "
    root = _copy(eeg_root, tmp_path)
    _refused(capsys, root, _import(path, root), "eeg.EDF", "European Data Format")


def test_other_suffix_is_refused(edf_folder, eeg_root, tmp_path, capsys):
    path = tmp_path / "recording.dat"
    shutil.copy(edf_folder / "test_raw.edf", path)
    root = _copy(eeg_root, tmp_path)
    _refused(capsys, root, _import(path, root), "recording.dat", "neither .edf nor .asc")


@pytest.mark.parametrize("size", [200, 1_000_000])
def test_truncated_edf_is_refused(edf_folder, eeg_root, tmp_path, capsys, size):
    """Cut inside the header (the EDF API crashes: the child process's signal) or in the
    samples (the EDF API cannot open it)."""
    path = tmp_path / "cut.edf"
    path.write_bytes((edf_folder / "test_raw.edf").read_bytes()[:size])
    root = _copy(eeg_root, tmp_path)
    _refused(capsys, root, _import(path, root), "cut.edf", "truncated or damaged")


def test_header_rate_that_disagrees_with_the_timestamps_is_refused(
    edf_folder, eeg_root, tmp_path, capsys, monkeypatch
):
    from cogdata import eyelink_edf

    read = eyelink_edf._read_in_child

    def half_rate(path):
        arrays = read(path)
        header = json.loads(str(arrays["header"]))
        arrays["header"] = np.asarray(json.dumps({**header, "sfreq": 500.0}))
        return arrays

    monkeypatch.setattr(eyelink_edf, "_read_in_child", half_rate)
    root = _copy(eeg_root, tmp_path)
    rc = _import(edf_folder / "test_raw.edf", root)
    _refused(capsys, root, rc, "test_raw.edf", "500 Hz", "every 1 ms", "1 %")


def test_fewer_than_three_shared_triggers_are_refused(edf, edf_folder, tmp_path, capsys):
    root = _eeg_root(tmp_path / "bids", _sync_onsets(edf)[:2])
    rc = _import(edf_folder / "test_raw.edf", root)
    _refused(capsys, root, rc, "test_raw.edf", "only 2 shared trigger", "at least 3")


def test_edf_without_eyelinkio_is_refused_naming_the_extra(
    edf_folder, eeg_root, tmp_path, capsys, monkeypatch
):
    """eyelinkio is an optional extra (the EDF API it bundles has SR Research's licence):
    without it an ``.edf`` is refused in one line naming the extra and the .asc alternative."""
    import importlib.util

    find_spec = importlib.util.find_spec

    def without_eyelinkio(name, *args):
        return None if name == "eyelinkio" else find_spec(name, *args)

    monkeypatch.setattr(importlib.util, "find_spec", without_eyelinkio)
    root = _copy(eeg_root, tmp_path)
    rc = _import(edf_folder / "test_raw.edf", root)
    _refused(capsys, root, rc, "test_raw.edf", "cognitive-reward[eyelink]", "edf2asc")
