"""Hostile input II for `erp`, `labels` and `preprocess` (issue 20): the single-trial latency
on rank-deficient EEG (the crash of a fresh simulator seed), a statistics step that cannot
run, options that used to be taken as given (a condition against itself, a channel twice,
reversed windows, subjects or tasks the dataset does not have) and an unreachable scheduler.
Each case failed on the code before issue 20.
"""

from __future__ import annotations

import json

import mne
import numpy as np
import pytest
from hostile import error_lines, run_cli, tree_digest

from analysis.erp.latency import peak_latencies


def _p3_epochs(n_epochs=120, seed=0):
    """Average-referenced epochs (rank 63 of 64) with a P3 of known single-trial latency."""
    rng = np.random.default_rng(seed)
    sfreq = 250.0
    times = np.arange(-0.2, 0.8, 1 / sfreq)
    names = ["Cz", "Pz", "CPz"] + [f"E{i}" for i in range(61)]
    true_latency = 0.38 + 0.04 * rng.standard_normal(n_epochs)
    topography = rng.standard_normal(len(names))
    topography[:3] = 3.0
    data = 5e-6 * rng.standard_normal((n_epochs, len(names), len(times)))
    for i, lat in enumerate(true_latency):
        wave = np.exp(-0.5 * ((times - lat) / 0.05) ** 2)
        data[i] += 8e-6 / 3 * np.outer(topography, wave)
    data -= data.mean(axis=1, keepdims=True)  # the average reference: one dimension less
    info = mne.create_info(names, sfreq, "eeg")
    return mne.EpochsArray(data, info, tmin=-0.2, baseline=None, verbose=False), true_latency


def test_xdawn_latency_on_average_referenced_epochs():
    """The crash of `erp` on seed 53: xDAWN's generalised eigenproblem on a covariance of rank
    63 (average reference) failed ("leading minor of order 64 of B is not positive
    definite"). Fitted in the data's rank, it recovers the true latencies (r >= 0.95)."""
    epochs, true_latency = _p3_epochs()
    assert mne.compute_rank(epochs, rank=None)["eeg"] == 63
    latency = peak_latencies(epochs, channels=("Cz", "Pz"))
    assert np.isfinite(latency).all()
    assert np.corrcoef(latency, true_latency)[0, 1] >= 0.95


def test_xdawn_latency_on_interpolated_and_referenced_epochs():
    """Two channels fewer than the montage (one interpolated as the mean of two neighbours,
    then the average reference): the same recovery."""
    epochs, true_latency = _p3_epochs(seed=1)
    data = epochs.get_data()
    data[:, 10] = 0.5 * (data[:, 11] + data[:, 12])
    data -= data.mean(axis=1, keepdims=True)
    epochs = mne.EpochsArray(data, epochs.info, tmin=epochs.tmin, baseline=None, verbose=False)
    assert mne.compute_rank(epochs, rank=None)["eeg"] == 62
    latency = peak_latencies(epochs, channels=("Cz", "Pz"))
    assert np.corrcoef(latency, true_latency)[0, 1] >= 0.95


def test_a_latency_step_that_cannot_run_is_reported_and_the_rest_written(
    tiny_copy, monkeypatch, capsys
):
    """A failing single-trial latency step is one line and a `steps` entry; the cluster
    tests, peaks, trials and figures are still written (exit 0)."""
    import analysis.erp.stats as stats_mod

    def broken(*args, **kwargs):
        raise ValueError("Could not compute eigenvalues, ensure proper regularization")

    monkeypatch.setattr(stats_mod, "peak_latencies", broken)
    code, out, err = run_cli(
        ["erp", tiny_copy, "--source", "raw", "--no-spatial", "--n-permutations", "100", "-q"],
        capsys,
    )
    assert code == 0, out + err
    lines = [line for line in out.splitlines() if "latency vs reaction time" in line]
    assert len(lines) == 1 and "failed: Could not compute eigenvalues" in lines[0], out
    dest = tiny_copy / "derivatives" / "erp"
    stats = json.loads((dest / "stats.json").read_text())
    assert stats["steps"]["latency_rt"].startswith("failed: Could not compute eigenvalues")
    assert stats["steps"]["cluster_test"] == "ran"
    assert stats["latency_rt"]["r"] is None and stats["cluster_test"]["clusters"] is not None
    assert (dest / "trials.tsv").is_file() and (dest / "figures" / "erp_Cz.png").is_file()
    assert (dest / "provenance.json").is_file()


# -- options that were taken as given -----------------------------------------------------------
ERP = ["--source", "raw", "--no-spatial", "--n-permutations", "100", "-q"]
CASES = {
    "erp_condition_against_itself": (["erp", *ERP, "--conditions", "active,active"],
                                     "--conditions"),
    "erp_channel_twice": (["erp", *ERP, "--channels", "Cz,Cz"], "--channels"),
    "erp_tmin_after_tmax": (["erp", *ERP, "--tmin", "0.5", "--tmax", "0.1"], "--tmin"),
    "erp_peak_window_outside_the_epoch": (["erp", *ERP, "--peak-window", "0.9,1.2"],
                                          "--peak-window"),
    "erp_gaze_window_reversed": (["erp", *ERP, "--gaze-window", "0.5,-0.2"], "--gaze-window"),
    "erp_subject_not_in_dataset": (["erp", *ERP, "--subjects", "99"], "--subjects 99"),
    "erp_subject_twice": (["erp", *ERP, "--subjects", "01", "01"], "--subjects"),
    "erp_task_not_in_dataset": (["erp", *ERP, "--task", "leftturn"], "--task"),
    "labels_channel_twice": (["labels", "--source", "raw", "-q", "--channels", "Pz,Pz"],
                             "--channels"),
    "labels_subject_not_in_dataset": (["labels", "--source", "raw", "-q", "--subjects", "7"],
                                      "--subjects 7"),
    "labels_tmin_after_tmax": (["labels", "--source", "raw", "-q", "--tmin", "0.9", "--tmax",
                                "0.1"], "--tmin"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
def test_erp_and_labels_refuse(case, tiny_copy, capsys):
    args, names = CASES[case]
    command, *options = args
    before = tree_digest(tiny_copy.parent)  # every path and its bytes, not just names
    code, out, err = run_cli([command, tiny_copy, *options], capsys)
    assert code == 2, out + err
    assert "Traceback" not in out + err
    lines = error_lines(err)
    assert len(lines) == 1 and names in lines[0], err
    assert tree_digest(tiny_copy.parent) == before


def test_ranges_are_written_as_people_write_them(tmp_path, capsys):
    """`--seed -1`: the range reads [0, 4294967295], not [0, 4.29497e+09]."""
    code, out, err = run_cli(["simulate", "--out", tmp_path / "s", "--seed", "-1"], capsys)
    assert code == 2
    assert "[0, 4294967295]" in err and "e+" not in err, err
    assert not (tmp_path / "s").exists()


def test_preprocess_refuses_an_unreachable_scheduler_before_any_work(tiny_copy, capsys):
    """`preprocess --scheduler tcp://127.0.0.1:1` (no scheduler there): one line naming the
    option within seconds, nothing written (it was distributed's traceback after 30 s)."""
    before = tree_digest(tiny_copy)
    code, out, err = run_cli(
        ["preprocess", tiny_copy, "--scheduler", "tcp://127.0.0.1:1", "-q"], capsys
    )
    assert code == 2, out + err
    lines = error_lines(err)
    assert len(lines) == 1 and "--scheduler tcp://127.0.0.1:1" in lines[0], err
    assert "Traceback" not in out + err
    assert tree_digest(tiny_copy) == before
