"""The simulated dataset: layout, loader, official validator, determinism and ERP truth."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import mne
import mne_bids
import numpy as np
import pandas as pd
import pytest

import cogdata
from cogdata import Dataset, StreamNotAvailable
from cogdata.layout import EEG_CHANNELS, FRAME_SHAPE, GAZE_SFREQ, STUDY_SESSIONS, VEHICLE_SFREQ

REPO = Path(__file__).resolve().parents[1]


def _truth(root: Path, name: str) -> pd.DataFrame:
    path = root / "derivatives" / "simulation" / f"{name}.tsv"
    return pd.read_csv(path, sep="\t", dtype={"subject": str}, na_values=["n/a"],
                       keep_default_na=False)  # fmt: skip


def test_layout_and_index(sim_root):
    ds = Dataset(sim_root)
    assert ds.subjects == ["01", "02"]
    assert ds.tasks == ["emergencybraking", "leftturn"]
    assert len(ds) == 2 * len(STUDY_SESSIONS)
    assert len(ds.recordings(task="emergencybraking", control="passive")) == 4
    night = ds.recordings(task="emergencybraking", control="active", lighting="night")
    assert [r.key.acq for r in night] == ["night", "night"]
    rec = ds.recording(subject="01", task="emergencybraking", acq="day", run=1)
    assert rec.control == "active" and rec.lighting == "day"
    for name in ("README", ".bidsignore", "participants.tsv", "participants.json"):
        assert (sim_root / name).exists()
    participants = ds.participants
    assert {"age", "sex", "license_years", "dsi_perceptual_motor", "dsi_safety", "excluded",
            "exclusion_reason"} <= set(participants.columns)  # fmt: skip
    scans = pd.read_csv(sim_root / "sub-01" / "sub-01_scans.tsv", sep="\t")
    assert set(scans["control"]) == {"active", "passive"}
    assert json.loads((sim_root / "dataset_description.json").read_text())["BIDSVersion"] >= "1.10"


def test_streams_share_one_clock(sim_root):
    ds = Dataset(sim_root)
    rec = ds.recording(subject="02", task="emergencybraking", acq="night", run=1)
    raw = rec.eeg()
    assert raw.ch_names == list(EEG_CHANNELS)
    assert raw.info["sfreq"] == 1000.0
    assert raw.get_montage() is not None
    duration = raw.times[-1]
    gaze, veh = rec.gaze(), rec.vehicle()
    assert np.all(np.diff(gaze["timestamp"]) > 0)
    assert np.isclose(np.median(np.diff(gaze["timestamp"])), 1 / GAZE_SFREQ, rtol=1e-3)
    assert np.isclose(np.median(np.diff(veh["timestamp"])), 1 / VEHICLE_SFREQ, rtol=1e-3)
    assert gaze["timestamp"].iloc[0] >= 0 and gaze["timestamp"].iloc[-1] <= duration + 0.01
    frames, times = rec.frames(), rec.frame_times()
    assert isinstance(frames, np.memmap) and frames.dtype == np.uint8
    assert frames.shape[1:] == FRAME_SHAPE and len(frames) == len(times)
    ev = rec.events()
    brakes = ev[ev["trial_type"] == "brake_onset"]
    resp = ev[ev["trial_type"] == "response"]
    assert len(brakes) >= 8 and len(resp) == len(brakes)
    merged = brakes.merge(resp, on="trial", suffixes=("_b", "_r"))
    assert np.allclose(merged["onset_r"] - merged["onset_b"], merged["reaction_time_b"], atol=2e-3)
    # vehicle state agrees with the events: the ego brakes after each response
    for _, row in merged.iterrows():
        after = veh[(veh["timestamp"] > row["onset_r"]) & (veh["timestamp"] < row["onset_r"] + 0.3)]
        assert after["brake"].max() > 0.1
    # the window cuts every stream to the same interval
    win = rec.window(20.0, 30.0)
    assert win.eeg.n_times == 10_000
    assert win.gaze["timestamp"].between(20, 30).all() and len(win.gaze) == pytest.approx(
        1200, abs=2
    )
    assert win.frames.shape[0] == len(win.frame_times) == 100
    assert win.events["onset"].between(20, 30).all()


def test_passive_has_no_responses(sim_root):
    rec = Dataset(sim_root).recording(subject="01", task="emergencybraking", acq="day", run=1)
    ds = Dataset(sim_root)
    passive = ds.recording(subject="01", task="emergencybraking", acq="day", run=2)
    assert passive.control == "passive"
    ev = passive.events()
    assert (ev["trial_type"] == "response").sum() == 0
    assert ev["reaction_time"].isna().all()
    assert (rec.events()["trial_type"] == "response").sum() > 0


def test_every_recording_reads_with_mne_bids_unchanged(sim_root):
    for vhdr in sorted(sim_root.glob("sub-*/eeg/*_eeg.vhdr")):
        bids_path = mne_bids.get_bids_path_from_fname(vhdr)
        bids_path.update(root=sim_root)
        raw = mne_bids.read_raw_bids(bids_path, verbose=False)
        assert raw.info["sfreq"] == 1000.0 and len(raw.ch_names) == 64
        assert abs(raw.times[-1] - 90.0) < 0.01
        assert {"brake_onset", "turn_onset"} & set(raw.annotations.description)


def test_official_bids_validator_passes(sim_root):
    exe = REPO / "node_modules" / ".bin" / "bids-validator"
    assert exe.exists(), "the BIDS validator is not installed: run `make node` (npm ci)"
    proc = subprocess.run([str(exe), str(sim_root), "--json"], capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    report = json.loads(proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else "{}")
    errors = report["issues"]["errors"]
    detail = [
        f"{e['key']}: {(f.get('file') or {}).get('relativePath')} {f.get('evidence')}"
        for e in errors
        for f in e["files"][:3]
    ]
    assert errors == [], "\n".join(detail)
    assert "EEG" in report["summary"]["modalities"]


def test_own_validator_passes(sim_root):
    assert cogdata.validate(sim_root) == []


def test_ground_truth_tables(sim_root):
    recs = _truth(sim_root, "recordings")
    assert len(recs) == 10
    kinds = recs["bad_channel_kinds"].str.split(",")
    assert kinds.map(len).between(1, 3).all()
    assert set(kinds.explode()) <= {"flat", "noisy", "bridged"}
    trials = _truth(sim_root, "trials")
    assert set(trials["erp_class"]) == {"high", "low"}
    assert trials["gaze_on_lead"].dtype == bool and (~trials["gaze_on_lead"]).sum() >= 1
    active = trials[trials["control"] == "active"]
    passive = trials[trials["control"] == "passive"]
    assert active["p3_amplitude_uv"].mean() > passive["p3_amplitude_uv"].mean() + 2
    assert passive["reaction_time_s"].isna().all() and active["reaction_time_s"].notna().all()
    assert np.corrcoef(active["reaction_time_s"], active["p3_latency_s"])[0, 1] > 0.5
    # the scene decides part of the amplitude: criticality and amplitude correlate
    assert np.corrcoef(active["criticality"], active["p3_amplitude_uv"])[0, 1] > 0.3
    # events.tsv and trials.tsv agree on onsets
    ds = Dataset(sim_root)
    rec = ds.recording(subject="01", task="emergencybraking", acq="night", run=1)
    ev = rec.events()
    onsets = ev.loc[ev["trial_type"] == "brake_onset", "onset"].to_numpy()
    sel = trials[(trials["subject"] == "01") & (trials["acq"] == "night")
                 & (trials["control"] == "active")]  # fmt: skip
    assert np.allclose(onsets, sel["onset_s"], atol=1e-3)
    from cogdata.schemas_io import check_json, check_table

    for name, schema in (("recordings", "sim_recordings"), ("artifacts", "sim_artifacts"),
                         ("trials", "sim_trials")):  # fmt: skip
        table = _truth(sim_root, name)
        assert check_table(table, schema) == [], name
    sim = json.loads((sim_root / "derivatives/simulation/simulation.json").read_text())
    assert check_json(sim, "provenance") == []
    assert sim["seed"] == 7 and sim["parameters"]["duration_s"] == 90.0


def test_p3_model_and_bayes_ceiling(sim_root):
    """The scene decides the ERP: p_high follows criticality, the true class is drawn from it
    (high fraction matches mean p_high), induced P3s are several uV, and simulation.json holds
    the frame-only Bayes ceiling mean(max(p, 1 - p)) of the active trials, >= 0.85."""
    from cogdata.simulate import SimulationConfig
    from cogdata.simulate.dataset import p_high_for_trials

    trials = _truth(sim_root, "trials")
    config = SimulationConfig(realism="easy")  # sim_root is an easy dataset
    for control, sel in trials.groupby("control"):
        expected = p_high_for_trials(sel["criticality"].to_numpy(), control, config)
        np.testing.assert_allclose(sel["p_high"], expected, atol=2e-3)  # criticality rounded
        high = sel["erp_class"] == "high"
        # the class is drawn: its high fraction is mean(p_high) within 3 binomial SEs
        se = np.sqrt(np.mean(sel["p_high"] * (1 - sel["p_high"])) / len(sel))
        assert abs(high.mean() - sel["p_high"].mean()) <= 3 * se + 1e-9, control
        assert sel.loc[high, "p3_amplitude_uv"].mean() > 8 > sel.loc[~high, "p3_amplitude_uv"].max()
    ceiling = json.loads((sim_root / "derivatives" / "simulation" / "simulation.json").read_text())[
        "bayes_ceiling"
    ]
    active = trials[trials["control"] == "active"]
    p = active["p_high"].to_numpy()
    assert ceiling["n_active"] == len(active)
    assert ceiling["active"] == pytest.approx(np.mean(np.maximum(p, 1 - p)), abs=1e-3)
    assert ceiling["active"] >= 0.85


def test_plain_average_at_pz_shows_the_p3(sim_root):
    """A plain average of raw simulated epochs at Pz peaks at 300-500 ms, and the active-passive
    difference of its 300-500 ms mean is positive and matches the injected difference within
    3 standard errors (the SE of the difference of the single-trial window means: ~1.5 uV on
    this small raw fixture, whose blinks and background are not cleaned).
    """
    from cogdata.simulate.eeg import DEFAULT_PARAMS

    ds = Dataset(sim_root)
    trials = _truth(sim_root, "trials")
    sigma = DEFAULT_PARAMS.p3_fwhm_s / (2.0 * np.sqrt(2.0 * np.log(2.0)))
    peaks, window_means, injected = {}, {}, {}
    for control in ("active", "passive"):
        data = []
        for rec in ds.recordings(task="emergencybraking", control=control):
            raw = rec.eeg(preload=True)
            events, event_id = mne.events_from_annotations(raw, verbose=False)
            epochs = mne.Epochs(raw, events, event_id={"brake_onset": event_id["brake_onset"]},
                                tmin=-0.2, tmax=0.8, baseline=(-0.2, 0), picks=["Pz"],
                                preload=True, reject=None, verbose=False)  # fmt: skip
            data.append(epochs.get_data()[:, 0])
        single = np.concatenate(data) * 1e6
        evoked = single.mean(axis=0)
        times = epochs.times
        window = (times >= 0) & (times <= 0.8)
        i = np.argmax(evoked[window])
        peaks[control] = (times[window][i], evoked[window][i])
        assert 0.3 <= peaks[control][0] <= 0.5, f"{control} peak at {peaks[control][0]:.3f} s"
        p3_window = (times >= 0.3) & (times <= 0.5)
        window_means[control] = single[:, p3_window].mean(axis=1)
        rows = trials[(trials["control"] == control) & (trials["task"] == "emergencybraking")]
        gauss = np.exp(
            -0.5
            * ((times[p3_window][None, :] - rows["p3_latency_s"].to_numpy()[:, None]) / sigma) ** 2
        )
        injected[control] = float((rows["p3_amplitude_uv"].to_numpy()[:, None] * gauss).mean())
    measured = window_means["active"].mean() - window_means["passive"].mean()
    se = np.sqrt(sum(w.var(ddof=1) / w.size for w in window_means.values()))
    expected = injected["active"] - injected["passive"]
    assert expected > 2.0, injected  # the simulator makes active trials respond more
    assert measured > 0 and abs(measured - expected) < 3 * se, (measured, expected, se, peaks)


def test_trials_view_is_torch_compatible(sim_root):
    torch = pytest.importorskip("torch")  # torch is part of the [reward] extra
    ds = Dataset(sim_root)
    view = ds.trials(task="emergencybraking", subject="01", control="active")
    assert len(view) == len(view.metadata) >= 16
    item = view[3]
    assert item["eeg"].shape == (64, 1001) and item["eeg"].dtype == np.float32
    assert item["frames"].shape == (3, *FRAME_SHAPE) and item["frames"].dtype == np.uint8
    loader = torch.utils.data.DataLoader(view, batch_size=4, shuffle=False)
    batch = next(iter(loader))
    assert batch["frames"].shape == (4, 3, *FRAME_SHAPE) and batch["frames"].dtype == torch.uint8
    assert torch.equal(batch["frames"][3], torch.from_numpy(item["frames"]))


def test_cogdata_imports_without_heavy_packages():
    code = ("import sys, cogdata, cogdata.validation, cogdata.trials, cogdata.simulate; "
            "heavy = [m for m in ('torch', 'gymnasium', 'matplotlib', 'highway_env') "
            "if m in sys.modules]; print(heavy); assert not heavy")  # fmt: skip
    subprocess.run([sys.executable, "-c", code], check=True)


def _tree_digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.slow
@pytest.mark.truth
def test_same_seed_same_bytes_whatever_n_jobs(tmp_path):
    from cogdata.simulate import SimulationConfig, simulate_dataset

    config = SimulationConfig(n_subjects=2, seed=11, duration_s=20.0, sessions="braking")
    a = simulate_dataset(tmp_path / "a", config, n_jobs=1)
    b = simulate_dataset(tmp_path / "b", config, n_jobs=2)
    assert _tree_digest(a) == _tree_digest(b)
    c = simulate_dataset(tmp_path / "c", SimulationConfig(n_subjects=2, seed=12, duration_s=20.0,
                                                          sessions="braking"))  # fmt: skip
    assert _tree_digest(a) != _tree_digest(c)
    shutil.rmtree(tmp_path)


def test_reads_plain_bids_in_other_formats(sim_root, tmp_path):
    """A plain BIDS EEG dataset (no gaze, vehicle, frames) in EEGLAB, EDF, BDF and FIF."""
    src = Dataset(sim_root).recording(subject="01", task="emergencybraking", acq="day", run=1)
    raw = src.eeg(preload=True).crop(0, 20)
    for fmt, ext in (("EEGLAB", ".set"), ("EDF", ".edf"), ("BDF", ".bdf"), ("FIF", ".fif")):
        root = tmp_path / fmt
        bp = mne_bids.BIDSPath(subject="05", task="oddball", run=1, datatype="eeg", root=root)
        if fmt == "FIF":
            # BIDS does not list FIF for EEG (mne-bids converts it to BrainVision), but datasets
            # converted with MNE hold it: write BrainVision, then swap the data file for FIF.
            mne_bids.write_raw_bids(raw, bp, format="BrainVision", allow_preload=True,
                                    verbose=False)  # fmt: skip
            vhdr = bp.copy().update(suffix="eeg", extension=".vhdr").fpath
            for ext_ in (".vhdr", ".vmrk", ".eeg"):
                vhdr.with_suffix(ext_).unlink()
            raw.save(vhdr.with_suffix(".fif"), verbose=False)
            scans = root / "sub-05" / "sub-05_scans.tsv"
            scans.write_text(scans.read_text().replace("_eeg.vhdr", "_eeg.fif"))
        else:
            mne_bids.write_raw_bids(raw, bp, format=fmt, allow_preload=True, verbose=False)
        ds = Dataset(root)
        (rec,) = ds.recordings()
        assert rec.eeg_file.suffix == ext
        assert rec.control is None
        loaded = rec.eeg(preload=True)
        assert len(loaded.ch_names) == 64 and loaded.get_montage() is not None
        resolution = 1e-6 if fmt in ("EDF", "BDF") else 1e-9
        n = raw.n_times  # EDF/BDF pad the last data record
        assert loaded.n_times >= n
        assert np.allclose(loaded.get_data(picks="Pz")[:, :n], raw.get_data(picks="Pz"),
                           atol=resolution)  # fmt: skip
        assert not rec.has("gaze") and not rec.has("frames")
        with pytest.raises(StreamNotAvailable, match="no gaze stream"):
            rec.gaze()
        with pytest.raises(StreamNotAvailable, match="no frames stream"):
            rec.frames()
        assert cogdata.validate(root) == []


def test_info_command(sim_root, capsys):
    from cogreward.cli import main

    assert main(["info", str(sim_root)]) == 0
    out = capsys.readouterr().out
    assert "subjects  2: 01, 02" in out and "emergencybraking" in out
    # one disk line names both sizes, the recordings' (the table's size_mb) and the folder's
    from cogdata.info import summarize

    rec_mb, all_mb = map(
        float, re.search(r"disk +([\d.]+) MB of recordings, ([\d.]+) MB in all", out).groups()
    )
    assert rec_mb == pytest.approx(summarize(cogdata.Dataset(sim_root))["size_mb"].sum(), abs=0.06)
    assert 0 < rec_mb <= all_mb
