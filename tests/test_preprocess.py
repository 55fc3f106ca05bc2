"""The preprocessing runner: config, cache, provenance, atomicity, Dask, kill-and-resume, faults.

The stages' truth checks (bad channels, line noise, blinks, P3) are in ``test_stages.py``; here
the pipeline around them is checked on a small simulated dataset.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import mne
import pytest

from analysis.preprocess.config import ConfigError, default_config, load_config
from analysis.preprocess.runner import PIPELINE, output_paths, preprocess_dataset
from cogdata import Dataset
from cogdata.schemas_io import check_json

LOG_KEYS = {"bad_channels", "rejected_s", "ica", "line_noise_reduction_db", "stages"}


def _fast_config() -> dict:
    """The shipped defaults with a 7-component ICA. These tests are about the runner (outputs,
    provenance, cache, resume, Dask, failures), not about ICA, and the default ICA size (99 %
    of the variance, ~25 components here) would only make them slower; the ICA default is
    tested in tests/test_stages.py."""
    return load_config(overrides={"ica": {"n_components": 7}})


@pytest.fixture(scope="module")
def pp_root(tmp_path_factory) -> Path:
    """One participant, the two day braking sessions (active, passive), 60 s, cleaned once."""
    from cogdata.simulate import SimulationConfig, simulate_dataset

    root = tmp_path_factory.mktemp("pp") / "dataset"
    simulate_dataset(
        root,
        SimulationConfig(n_subjects=1, seed=5, duration_s=60.0, sessions="braking", realism="easy"),
    )
    for run in ("night",):  # keep the fixture small: drop the night sessions
        for p in root.glob(f"sub-01/*/*acq-{run}*"):
            p.unlink()
    scans = root / "sub-01" / "sub-01_scans.tsv"
    scans.write_text(
        "".join(line for line in scans.read_text().splitlines(True) if "acq-night" not in line)
    )
    outcomes = preprocess_dataset(root, _fast_config())
    assert [o.status for o in outcomes] == ["done", "done"], [o.error for o in outcomes]
    return root


def _digests(root: Path) -> dict[str, bytes]:
    out = {}
    for p in sorted((root / "derivatives" / PIPELINE).rglob("*_eeg.fif")):
        out[p.name] = p.read_bytes()
    return out


def test_outputs_log_and_provenance(pp_root):
    ds = Dataset(pp_root)
    for rec in ds:
        paths = output_paths(pp_root, rec.key)
        assert all(p.exists() for p in paths.values())
        log = json.loads(paths["log"].read_text())
        assert LOG_KEYS <= set(log)
        assert {"n_components", "removed"} <= set(log["ica"])
        for comp in log["ica"]["removed"]:
            assert {"label", "residual_variance"} <= set(comp)
        assert [s["name"] for s in log["stages"]][:3] == ["filter", "resample", "line_noise"]
        assert all({"name", "seconds", "peak_mb"} <= set(s) for s in log["stages"])
        prov = json.loads(paths["provenance"].read_text())
        assert check_json(prov, "provenance") == []
        assert prov["parameters"] == _fast_config()
        assert any(i["path"].endswith("_eeg.eeg") for i in prov["inputs"])
        clean = mne.io.read_raw_fif(paths["clean"], verbose=False)
        assert clean.info["sfreq"] == 250.0 and clean.info["bads"] == []
        assert "html" in paths["report"].read_text()[:200].lower()
    assert (pp_root / "derivatives" / PIPELINE / "dataset_description.json").exists()


def test_rerun_is_a_no_op_and_a_changed_parameter_reruns(pp_root):
    paths = output_paths(pp_root, Dataset(pp_root).recordings()[0].key)
    before = {k: p.stat().st_mtime_ns for k, p in paths.items()}
    outcomes = preprocess_dataset(pp_root, _fast_config())
    assert [o.status for o in outcomes] == ["cached", "cached"]
    assert {k: p.stat().st_mtime_ns for k, p in paths.items()} == before
    changed = load_config(overrides={"ica": {"rv_threshold": 0.2}})
    copy = pp_root.parent / "changed"
    shutil.copytree(pp_root, copy)
    outcomes = preprocess_dataset(copy, changed, report=False)
    assert [o.status for o in outcomes] == ["done", "done"]
    shutil.rmtree(copy)


@pytest.mark.slow
@pytest.mark.truth
def test_dask_cluster_gives_the_serial_result(pp_root, tmp_path):
    """Same input and config give byte-identical FIFs: a fresh copy run on 2 Dask worker
    processes reproduces the serial run of the fixture."""
    from dask.distributed import LocalCluster

    copy = tmp_path / "dataset"
    shutil.copytree(pp_root, copy, ignore=shutil.ignore_patterns(PIPELINE))
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        outcomes = preprocess_dataset(
            copy, _fast_config(), scheduler=cluster.scheduler_address, report=False
        )
    assert [o.status for o in outcomes] == ["done", "done"]
    assert _digests(copy) == _digests(pp_root)


def test_sigkill_mid_recording_then_resume(pp_root, tmp_path):
    copy = tmp_path / "dataset"
    shutil.copytree(pp_root, copy, ignore=shutil.ignore_patterns(PIPELINE))
    recs = Dataset(copy).recordings()
    first = output_paths(copy, recs[0].key)["provenance"]
    second = output_paths(copy, recs[1].key)
    config = tmp_path / "fast.toml"  # the subprocess runs the same config as the resume
    config.write_text(f"[ica]\nn_components = {_fast_config()['ica']['n_components']}\n")
    command = [sys.executable, "-m", "cogreward", "preprocess", str(copy), "-q", "--no-report"]
    proc = subprocess.Popen(
        [*command, "--config", str(config)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 300
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert first.exists() and proc.poll() is None, "first recording did not finish in time"
    time.sleep(1.0)  # now inside the second recording
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not any(p.exists() for p in second.values() if p.suffix != ".html")
    outcomes = preprocess_dataset(copy, _fast_config(), report=False)
    assert [o.status for o in outcomes] == ["cached", "done"]
    assert _digests(copy) == _digests(pp_root)
    assert not list((copy / "derivatives" / PIPELINE).rglob(".*.partial-*"))  # owner killed


def test_config_errors_name_the_setting(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ica]\nn_comps = 10\n")
    with pytest.raises(ConfigError, match=r"bad.toml: unknown setting \[ica\] n_comps"):
        load_config(bad)
    bad.write_text("[filtre]\nl_freq = 1\n")
    with pytest.raises(ConfigError, match=r"unknown section \[filtre\]"):
        load_config(bad)
    bad.write_text("[filter]\nl_freq = -1.0\n")
    with pytest.raises(ConfigError, match=r"\[filter\] l_freq = -1.0 is out of range"):
        load_config(bad)
    bad.write_text("[resample]\nsfreq = 'fast'\n")
    with pytest.raises(ConfigError, match=r"\[resample\] sfreq = 'fast' must be a number"):
        load_config(bad)
    from cogreward.cli import main

    assert main(["preprocess", str(tmp_path), "--config", str(bad)]) == 2


def test_shipped_toml_matches_the_stage_defaults():
    from analysis.preprocess import stages

    assert default_config() == stages.DEFAULTS


def _add_recording(root: Path, raw: mne.io.BaseRaw, task: str) -> None:
    import mne_bids

    bp = mne_bids.BIDSPath(
        subject="09", task=task, acquisition="day", run=1, datatype="eeg", root=root
    )
    mne_bids.write_raw_bids(
        raw, bp, format="BrainVision", allow_preload=True, overwrite=True, verbose=False
    )


def test_bad_recordings_fail_alone_with_one_line(pp_root, tmp_path, capsys):
    from cogreward.cli import main

    copy = tmp_path / "dataset"
    shutil.copytree(pp_root, copy, ignore=shutil.ignore_patterns(PIPELINE))
    good = Dataset(copy).recordings()[0].eeg(preload=True)
    short = good.copy().crop(0, 8.0)
    _add_recording(copy, short, "short")
    flat = good.copy()
    flat._data[:] = 0.0
    _add_recording(copy, flat, "flat")
    renamed = good.copy().rename_channels({"Oz": "XYZ1"})
    renamed.set_montage("colin27_1005", on_missing="ignore")
    _add_recording(copy, renamed, "unknown")
    code = main(["preprocess", str(copy), "-q", "--no-report"])
    err = capsys.readouterr().err
    assert code == 1
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 3, err
    assert any("sub-09 task-short" in line and "10 s" in line for line in lines), lines
    assert any("task-flat" in line and "flat" in line for line in lines), lines
    assert any("task-unknown" in line and "XYZ1" in line for line in lines), lines
    assert "failed: " in err and "Traceback" not in err
    ok = list((copy / "derivatives" / PIPELINE).rglob("*_provenance.json"))
    assert len(ok) == 2  # the good recordings were still cleaned
