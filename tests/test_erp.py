"""Epochs, the gaze check, labels and the labelled-frame export, against the simulator's truth.

The fixture ``cleaned_root`` (conftest) is 3 participants x 4 braking sessions x 120 s, cleaned
with the shipped pipeline defaults.
"""

from __future__ import annotations

import shutil
import warnings

import mne
import numpy as np
import pandas as pd
import pytest
from hostile import tree_digest

from analysis.erp.epochs import dataset_epochs, drop_counts, lead_boxes, recording_epochs
from analysis.erp.labels import STUDY_RULE, LabelError, assign_labels
from analysis.erp.outputs import out_dir
from analysis.erp.run_labels import run_labels
from cogdata import Dataset
from cogdata.errors import DatasetError
from cogdata.export import FrameExport, FrameStackDataset
from cogreward.cli import main

KEYS = ["subject", "task", "acq", "run", "trial"]


def _truth(root) -> pd.DataFrame:
    return pd.read_csv(
        root / "derivatives" / "simulation" / "trials.tsv",
        sep="\t",
        dtype={"subject": str, "run": str, "acq": str},
    )


@pytest.fixture(scope="module")
def epoched(cleaned_root):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return dataset_epochs(cleaned_root)


@pytest.fixture(scope="module")
def labelled(cleaned_root):
    """`cogreward labels` with the defaults, once for the module."""
    assert main(["labels", str(cleaned_root), "-q"]) == 0
    return cleaned_root


# ------------------------------------------------------------------------- epochs and gaze


def test_gaze_drops_equal_the_simulator(cleaned_root, epoched):
    """Trials dropped for gaze are exactly the simulator's looked-away trials (count and ids)."""
    _, trials = epoched
    truth = _truth(cleaned_root)
    truth = truth[truth["task"] == "emergencybraking"]
    dropped = trials.loc[trials["drop_reason"] == "gaze", KEYS].astype(str)
    expected = truth.loc[~truth["gaze_on_lead"].astype(bool), KEYS].astype(str)
    assert len(dropped) == len(expected) > 0
    key = lambda df: set(map(tuple, df.to_numpy()))  # noqa: E731
    assert key(dropped) == key(expected)
    counts = drop_counts(trials)
    per_subject = expected.groupby("subject").size()
    for subject, n in per_subject.items():
        assert counts.loc[subject, "gaze"] == n


def test_epochs_carry_the_trial_metadata(cleaned_root, epoched):
    epochs, trials = epoched
    assert epochs.tmin == pytest.approx(-0.2) and epochs.tmax == pytest.approx(0.8)
    assert epochs.baseline == (-0.2, 0.0)
    assert epochs.info["sfreq"] == 250.0
    assert len(epochs) == int(trials["kept"].sum())
    for col in ("reaction_time", "lead_speed", "gap_m", "control", "lighting", "subject"):
        assert col in epochs.metadata.columns
    truth = _truth(cleaned_root)
    merged = epochs.metadata.merge(truth, on=KEYS)
    assert len(merged) == len(epochs)
    np.testing.assert_allclose(merged["onset"], merged["onset_s"], atol=1e-6)
    active = merged["control_x"] == "active"
    np.testing.assert_allclose(
        merged.loc[active, "reaction_time"], merged.loc[active, "reaction_time_s"], atol=1e-6
    )
    assert merged.loc[~active, "reaction_time"].isna().all()  # the automation brakes
    counts = drop_counts(trials)
    assert counts.loc["total"].sum() == len(trials)


def test_bad_annotation_drops_the_trial_as_artifact(cleaned_root, epoched):
    """A BAD_ annotation inside a kept trial drops it as "artifact"; inside a looked-away trial
    the trial stays reported as "gaze" (gaze is checked first); every other trial of the
    recording keeps its verdict."""
    from analysis.erp.epochs import load_raw

    _, trials = epoched
    away = trials[trials["drop_reason"] == "gaze"].iloc[0]
    entities = ["subject", "task", "acq", "run"]
    same = (trials[entities].astype(str) == away[entities].astype(str)).all(axis=1)
    before = trials[same].set_index("trial")[["kept", "drop_reason"]]
    assert before["kept"].any(), before
    kept = before.index[before["kept"]][0]
    rec = Dataset(cleaned_root).recording(subject=away["subject"], task=away["task"],
                                          acq=away["acq"], run=int(away["run"]))  # fmt: skip
    raw = load_raw(rec)
    for trial in (kept, away["trial"]):
        onset = float(trials.loc[same & (trials["trial"] == trial), "onset"].iloc[0])
        raw.annotations.append(onset + 0.3, 0.1, "BAD_test")
    _, after = recording_epochs(rec, raw=raw)
    after = after.set_index("trial")[["kept", "drop_reason"]]
    assert after.loc[kept].tolist() == [False, "artifact"]
    assert after.loc[away["trial"]].tolist() == [False, "gaze"]
    others = before.index.difference([kept, away["trial"]])
    assert len(others) == len(before) - 2 > 0
    pd.testing.assert_frame_equal(after.loc[others], before.loc[others], check_dtype=False)


def test_recording_without_gaze_keeps_trials_unchecked(cleaned_root, tmp_path):
    root = tmp_path / "dataset"
    shutil.copytree(cleaned_root, root)
    rec = Dataset(root).recordings(task="emergencybraking")[0]
    rec.key.gaze_path(root).unlink()
    with pytest.warns(UserWarning, match=r"no gaze stream or frames.*without the gaze check"):
        epochs, trials = recording_epochs(rec)
    assert not trials["gaze_checked"].any()
    assert (trials["drop_reason"] != "gaze").all()
    assert epochs is not None and len(epochs) >= 0.8 * len(trials)


def test_lead_boxes_from_frames():
    frames = np.zeros((3, 45, 80), dtype=np.uint8)
    frames[0, 10:20, 30:40] = 240
    frames[1, 10:20, 30:40] = 190  # another vehicle, not the lead
    boxes = lead_boxes(frames)
    np.testing.assert_allclose(boxes[0], [30 * 24, 10 * 24, 40 * 24, 20 * 24])
    assert np.isnan(boxes[1]).all() and np.isnan(boxes[2]).all()


def test_unknown_event_is_one_clear_line(cleaned_root, capsys):
    assert main(["labels", str(cleaned_root), "--event", "nope", "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "'nope'" in err and "--event" in err


# ------------------------------------------------------------------------- labels


def test_labels_are_balanced_and_agree_with_the_truth(labelled):
    """Balanced mode on the active trials (the default): a 50/50 split (+-1 trial) with the
    threshold reported; the ERP measure correlates with the simulator's true P3 amplitude, and
    the labels agree with the true class on >= 75 % of the trials (the issue's target) and on
    at most the scene's Bayes ceiling of the same trials, mean(max(p_high, 1 - p_high)), plus
    two binomial SEs.

    The upper bound is not a theorem for EEG labels (the EEG sees the drawn class, not only the
    scene), but it is what this simulator's single-trial SNR allows: for equal-variance Gaussian
    classes, agreement at the bound (0.94 here) needs d' ~3, more than twice the measure's
    1.27; a labelling that leaks the truth, the median split of the true amplitude, agrees 98 %.

    Measured on this fixture (seed 11, 112 active trials): 80.4 % agreement against a ceiling
    of 88.0 % (SE 3.1 %), r = 0.58 with the true amplitude, d' = 1.27 (noise SD 4.0 uV); on
    the demo (seed 0, 271 trials) 80.1 %. See docs/labels.md.
    """
    summary = pd.read_json(out_dir(labelled) / "labels.json", typ="series")
    bal = summary["class_balance"]
    assert abs(bal["high"] - bal["low"]) <= 1
    assert summary["threshold_source"] == "median (balance)"
    assert np.isfinite(summary["threshold_uv"])
    agree = summary["agreement_with_simulation"]
    print(f"label agreement with the simulator: {agree}")
    assert agree["n"] == bal["high"] + bal["low"]
    assert agree["measure_vs_true_amplitude"]["r"] > 0
    assert agree["measure_vs_true_amplitude"]["p"] < 0.01, agree
    assert agree["accuracy"] >= 0.75, agree
    assert agree["measure_dprime"] > 1.0, agree
    table = pd.read_csv(out_dir(labelled) / "labels.tsv", sep="\t", dtype={"subject": str})
    truth = _truth(labelled)
    on = table[table["label"].isin(["high", "low"])].astype({"run": str, "acq": str})
    on = on.merge(truth[[*KEYS, "p_high", "erp_class"]].astype({"run": str}), on=KEYS)
    assert len(on) == agree["n"]
    assert (on["label"] == on["erp_class"]).mean() == pytest.approx(agree["accuracy"], abs=1e-4)
    ceiling = float(np.maximum(on["p_high"], 1 - on["p_high"]).mean())
    se = np.sqrt(ceiling * (1 - ceiling) / len(on))
    print(f"scene ceiling of the labelled trials {ceiling:.3f} (SE {se:.3f})")
    assert agree["accuracy"] <= ceiling + 2 * se, (agree["accuracy"], ceiling, se)
    kept = table[table["kept"]]
    # by default the active (driving) trials are labelled, the passive ones are not
    assert summary["conditions"] == ["active"]
    assert set(kept.loc[kept["control"] == "active", "label"]) == {"high", "low"}
    assert kept.loc[kept["control"] == "passive", "label"].isna().all()
    assert (table.loc[~table["kept"], "label"].isna()).all()  # n/a for dropped trials
    assert (out_dir(labelled) / "labels_provenance.json").exists()


def test_study_rule_labels_every_trial_high(labelled, capsys):
    """The literal rule (Pz, 20-sample moving average, ptp, 1.7 uV): every trial is "high" on
    single trials with realistic noise; the command says so, exits 1 and writes nothing (every
    path of the dataset and its bytes unchanged)."""
    before = tree_digest(labelled)
    assert main(["labels", str(labelled), "--study-rule", "-q"]) == 1
    err = capsys.readouterr().err
    assert "puts all" in err and "'high'" in err and "--balance" in err
    assert tree_digest(labelled) == before


def test_assign_labels_rules():
    measure = np.array([0.5, 1.0, 2.0, 3.0])
    labels, summary = assign_labels(measure, {"balance": True})
    assert labels.tolist() == [0, 0, 1, 1] and summary["threshold_uv"] == 1.5
    labels, summary = assign_labels(measure, {**STUDY_RULE})
    assert labels.tolist() == [0, 0, 1, 1] and summary["threshold_uv"] == 1.7
    with pytest.raises(LabelError, match="puts all 4 trials in 'low'"):
        assign_labels(measure, {**STUDY_RULE, "threshold_uv": 10.0})
    with pytest.raises(ValueError, match="measure='rms'"):
        assign_labels(measure, {"measure": "rms"})


def test_labels_on_a_single_subject(cleaned_root, tmp_path):
    """One subject: labels still computed (no group statistics are needed for labels)."""
    summary = run_labels(cleaned_root, subjects=["01"])
    assert summary["n"] > 0
    assert set(summary["drop_counts_per_subject"]) == {"01"}
    run_labels(cleaned_root)  # restore the full table for the other tests


# ------------------------------------------------------------------------- export


@pytest.fixture(scope="module")
def exported(labelled, tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "frames"
    assert main(["export", str(labelled), "--out", str(out), "-q"]) == 0
    return out


def test_export_holds_the_kept_trials_with_their_frames(labelled, exported):
    exp = FrameExport(exported, verify=True)
    labels = pd.read_csv(out_dir(labelled) / "labels.tsv", sep="\t", dtype={"subject": str})
    kept = labels[labels["kept"] & labels["label"].isin(["high", "low"])]
    lab = exp.labelled()
    assert set(lab["control"]) == {"active"}  # the export follows the labels
    assert len(lab) == len(kept)
    assert exp.meta["class_balance"] == {
        "high": int((kept["label"] == "high").sum()),
        "low": int((kept["label"] == "low").sum()),
    }
    assert exp.meta["label_rule"]["threshold_uv"] == pytest.approx(
        pd.read_json(out_dir(labelled) / "labels.json", typ="series")["threshold_uv"]
    )
    # frames: the three consecutive frames ending with the one on display at onset
    ds = Dataset(labelled)
    for row in lab.sample(5, random_state=0).itertuples():
        rec = ds.recording(subject=row.subject, task=row.task, acq=row.acq, run=int(row.run))
        k = int(np.searchsorted(rec.frame_times(), row.onset_s, side="right") - 1)
        np.testing.assert_array_equal(exp.frames[row.index], rec.frames()[k - 2 : k + 1])
    assert exp.frames.dtype == np.uint8 and exp.frames.shape[1:] == (3, 45, 80)


def test_unlabelled_stacks_are_marked_and_away_from_onsets(labelled, exported):
    exp = FrameExport(exported)
    free = exp.manifest[exp.manifest["kind"] == "unlabelled"]
    assert len(free) > 0 and (free["label"] == -1).all() and (free["trial"] == -1).all()
    ds = Dataset(labelled)
    for (subject, task, acq, run), rows in free.groupby(["subject", "task", "acq", "run"]):
        rec = ds.recording(subject=subject, task=task, acq=acq, run=int(run))
        events = rec.events()
        onsets = events.loc[events["trial_type"] == "brake_onset", "onset"].to_numpy()
        gap = np.abs(rows["onset_s"].to_numpy()[:, None] - onsets[None, :]).min(axis=1)
        assert gap.min() >= 1.5


def test_frame_stack_dataset_feeds_torch(exported):
    torch = pytest.importorskip("torch")
    data = FrameStackDataset(exported)
    frames, label = data[0]
    assert frames.dtype == np.uint8 and frames.shape == (3, 45, 80) and label in (0, 1)
    loader = torch.utils.data.DataLoader(data.export.dataset(as_tensors=True), batch_size=8)
    batch, labels = next(iter(loader))
    assert batch.dtype == torch.uint8 and batch.shape == (8, 3, 45, 80)
    assert labels.dtype == torch.int64


def test_export_refuses_existing_out_and_corrupt_files(labelled, exported, tmp_path, capsys):
    assert main(["export", str(labelled), "--out", str(exported), "-q"]) == 2
    assert "already exists" in capsys.readouterr().err
    broken = tmp_path / "broken"
    shutil.copytree(exported, broken)
    with open(broken / "frames.npy", "r+b") as fh:
        fh.seek(-10, 2)
        fh.write(b"\xff" * 10)
    with pytest.raises(DatasetError, match="checksum differs"):
        FrameExport(broken, verify=True)
    (broken / "frames.npy").write_bytes((broken / "frames.npy").read_bytes()[:1000])
    with pytest.raises(DatasetError, match="frames.npy"):
        FrameExport(broken)
    with pytest.raises(DatasetError, match="not a frame export"):
        FrameExport(tmp_path)


def test_export_with_one_class_is_refused(labelled, tmp_path, capsys):
    table = pd.read_csv(out_dir(labelled) / "labels.tsv", sep="\t", dtype={"subject": str})
    table.loc[table["kept"], "label"] = "high"
    one = tmp_path / "labels.tsv"
    table.to_csv(one, sep="\t", index=False, na_rep="n/a")
    out = tmp_path / "out"
    assert main(["export", str(labelled), "--labels", str(one), "--out", str(out), "-q"]) == 1
    assert "every labelled trial is 'high'" in capsys.readouterr().err
    assert not out.exists()


def test_epochs_and_labels_run_on_a_plain_bids_dataset(tmp_path):
    """A BIDS dataset with other event names, no gaze or frames, and no cleaning derivative:
    ``--event`` and ``--source raw`` make the epochs; trials are kept without the gaze check."""
    import mne_bids

    info = mne.create_info(["Cz", "Pz", "Fz", "Oz"], 250.0, "eeg")
    rng = np.random.default_rng(0)
    data = rng.normal(0, 5e-6, (4, 250 * 60))
    onsets = np.arange(2.0, 58.0, 2.0)
    for t in onsets:
        i = int(t * 250)
        data[1, i + 75 : i + 125] += 8e-6  # a "P3" at Pz
    raw = mne.io.RawArray(data, info, verbose=False)
    raw.set_montage("colin27_1020")
    raw.set_annotations(mne.Annotations(onsets, 0.0, ["target"] * len(onsets)))
    root = tmp_path / "bids"
    path = mne_bids.BIDSPath(subject="01", task="oddball", root=root, datatype="eeg")
    mne_bids.write_raw_bids(raw, path, allow_preload=True, format="BrainVision", verbose=False)
    with pytest.warns(UserWarning, match="without the gaze check"):
        epochs, trials = dataset_epochs(root, event="target", source="raw")
    assert len(epochs) == len(onsets) - 1 or len(epochs) == len(onsets)
    summary = run_labels(root, epoch_params={"event": "target", "source": "raw"},
                         rule={"channels": ["Pz"]})  # fmt: skip
    assert summary["class_balance"]["high"] > 0 and "agreement_with_simulation" not in summary
    # no control mode recorded: the default (active trials) labels every trial, and says so
    assert summary["conditions"] == "all" and "no control mode" in summary["conditions_note"]
    assert summary["n"] == len(epochs)


# ------------------------------------------------------------------------- cogreward erp


@pytest.fixture(scope="module")
def erp_done(cleaned_root):
    """`cogreward erp` on the cleaned fixture. 1,000 permutations (p resolution 0.001, enough
    for p < 0.05; the 10,000 of the study cost ~10x more and are benchmarked in bench/)."""
    args = ["erp", str(cleaned_root), "--n-permutations", "1000", "--n-jobs", "2", "-q"]
    assert main(args) == 0
    return cleaned_root


def _stats(root) -> dict:
    import json

    return json.loads((out_dir(root) / "stats.json").read_text())


def test_erp_cluster_truth(erp_done):
    """Active vs passive on the small fixture: no significant cluster starts before 150 ms, and
    the strongest cluster at Pz is active > passive and overlaps 300-500 ms.

    Significance (p < 0.05) is asserted in the slow test below, on a dataset sized for it: the
    active-passive difference of the 300-500 ms mean at Pz is ~1.9 uV in the injected truth
    (less in the average, which the active trials' RT-locked latency jitter smears) against a
    single-trial SD of ~7 uV, so ~115 trials per condition give a power of only ~50 %.
    """
    clusters = _stats(erp_done)["cluster_test"]["clusters"]
    significant = [c for c in clusters if c["p"] < 0.05]
    print("significant clusters:", significant)
    assert not [c for c in significant if c["tmin_s"] < 0.15]
    at_pz = [c for c in clusters if c["channel_or_space"] == "Pz"]
    strongest = max(at_pz, key=lambda c: abs(c["t_sum"]))
    print("strongest cluster at Pz:", strongest)
    assert strongest["sign"] == "positive"
    assert strongest["tmin_s"] <= 0.5 and strongest["tmax_s"] >= 0.3


@pytest.mark.slow
@pytest.mark.truth
def test_erp_cluster_is_significant_with_enough_trials(tmp_path_factory):
    """The issue's truth on a dataset with the power for it: 12 participants x 4 braking
    sessions x 120 s (~450 kept trials per condition), cleaned with the defaults; a cluster
    with p < 0.05 overlapping 300-500 ms at Pz, and none before 150 ms; the latency-RT
    correlation positive with p < 0.01. About 6-8 minutes on two cores."""
    from analysis.preprocess.config import load_config
    from analysis.preprocess.runner import preprocess_dataset
    from cogdata.simulate import SimulationConfig, simulate_dataset

    root = tmp_path_factory.mktemp("powered") / "dataset"
    simulate_dataset(
        root, SimulationConfig(n_subjects=12, seed=21, duration_s=120.0, sessions="braking",
                               realism="easy"),
        n_jobs=2,
    )  # fmt: skip
    outcomes = preprocess_dataset(root, load_config(), n_jobs=2, report=False)
    assert all(o.status == "done" for o in outcomes)
    args = ["erp", str(root), "--n-permutations", "1000", "--n-jobs", "2", "--no-spatial", "-q"]
    assert main(args) == 0
    clusters = _stats(root)["cluster_test"]["clusters"]
    significant = [c for c in clusters if c["p"] < 0.05]
    print("significant clusters:", significant)
    assert any(
        c["channel_or_space"] == "Pz" and c["tmin_s"] <= 0.5 and c["tmax_s"] >= 0.3
        for c in significant
    )
    assert not [c for c in significant if c["tmin_s"] < 0.15]
    lat = _stats(root)["latency_rt"]
    print(f"latency-RT on the powered dataset: r {lat['r']:.3f}, p {lat['p']:.2g}, n {lat['n']}")
    assert lat["r"] > 0 and lat["p"] < 0.01
    # RT-binned averages recover the simulator's latency-RT slope within 30 %
    binned = _stats(root)["latency_rt_binned"]
    truth = _truth(root)
    active = truth[truth["reaction_time_s"].notna() & truth["gaze_on_lead"].astype(bool)]
    x = active["reaction_time_s"] - active.groupby("subject")["reaction_time_s"].transform("mean")
    y = active["p3_latency_s"] - active.groupby("subject")["p3_latency_s"].transform("mean")
    true_slope = float(np.polyfit(x, y, 1)[0])
    print(f"binned latency-RT slope {binned['slope']:.3f} (r {binned['r']:.3f}, {binned['n']} "
          f"bins) against the simulator's {true_slope:.3f}")  # fmt: skip
    assert abs(binned["slope"] - true_slope) <= 0.3 * true_slope


def test_erp_latency_rt_truth(erp_done):
    """P3 latency vs RT (active trials) through the cleaning pipeline, against the simulator.

    The simulator couples latency to RT (slope 0.45, jitter 15 ms), which implies r = 0.83 on
    the kept trials that induced a P3 (``implied_latency_rt_r``: from their RTs, no latency).
    The single-trial estimates of cleaned trials recover much less: measured pooled r 0.19
    (p = 0.05, n = 112), 0.34 on the 58 induced trials, 0.09 on the others: the single-trial
    latency error is of the order of the true latency spread. Asserted:

    * pooled over exactly the kept active trials: r > 0 and at most sqrt(h) * r_implied + 2
      sampling SDs (h the induced fraction; the bound of ``test_erp_stats``; 0.73 here);
    * induced trials: r > 2 / sqrt(n) (positive at about p < 0.05; 0.26 here); trials without a
      P3: |r| < 2 / sqrt(n) (nothing RT-locked but the P3);
    * RT-binned averages (5 bins per subject), which average the error out: the slope at least
      half the simulator's on these trials (measured 0.28 against 0.45), with p < 0.01
      (measured r 0.79, p = 0.0005 over 15 bins).

    Single-trial p < 0.01 and the binned slope within 30 %: the slow test above, with ~4x the
    trials.
    """
    from sim_truth import implied_latency_rt_r

    stats = _stats(erp_done)
    lat = stats["latency_rt"]
    trials = pd.read_csv(
        out_dir(erp_done) / "trials.tsv", sep="\t", dtype={"subject": str, "run": str}
    )
    truth = _truth(erp_done)
    merged = trials[trials["kept"]].merge(truth, on=KEYS, suffixes=("", "_true"))
    merged = merged[np.isfinite(merged["reaction_time"])].reset_index(drop=True)
    assert lat["n"] == len(merged)
    est, rt = merged["p3_latency_s"].to_numpy(), merged["reaction_time"].to_numpy()
    induced = (merged["erp_class"] == "high").to_numpy()
    r_implied = implied_latency_rt_r(erp_done, merged, induced)
    r_induced = np.corrcoef(est[induced], rt[induced])[0, 1]
    r_without = np.corrcoef(est[~induced], rt[~induced])[0, 1]
    bound = np.sqrt(induced.mean()) * implied_latency_rt_r(erp_done, merged)
    bound += 2 * (1 - bound**2) / np.sqrt(len(merged))
    x = merged["reaction_time_s"] - merged.groupby("subject")["reaction_time_s"].transform("mean")
    y = merged["p3_latency_s_true"] - merged.groupby("subject")["p3_latency_s_true"].transform(
        "mean"
    )
    true_slope = float(np.polyfit(x, y, 1)[0])
    binned = stats["latency_rt_binned"]
    print(f"latency-RT: pooled r {lat['r']:.3f} (n {lat['n']}, bound {bound:.3f}); induced "
          f"{r_induced:.3f} (n {induced.sum()}) against {r_implied:.3f} implied; without a P3 "
          f"{r_without:.3f}; binned slope {binned['slope']:.3f} against {true_slope:.3f}, "
          f"r {binned['r']:.3f}, p {binned['p']:.2g}")  # fmt: skip
    assert 0 < lat["r"] <= bound, (lat["r"], bound)
    assert r_induced > 2 / np.sqrt(induced.sum()), r_induced
    assert abs(r_without) < 2 / np.sqrt((~induced).sum()), r_without
    assert binned["slope"] >= 0.5 * true_slope and binned["p"] < 0.01, binned


def test_erp_outputs(erp_done, cleaned_root):
    stats = _stats(erp_done)
    assert stats["cluster_test"]["n_permutations"] == 1000
    truth = _truth(cleaned_root)
    n_away = int((~truth["gaze_on_lead"].astype(bool)).sum())
    assert stats["n_trials"]["dropped_gaze"] == n_away
    assert stats["n_trials"]["kept"] + n_away + stats["n_trials"]["dropped_artifact"] + stats[
        "n_trials"
    ]["dropped_edge"] == len(truth)
    dest = out_dir(erp_done)
    for name in ("erp_Cz", "erp_Pz", "topomaps", "latency_rt", "drop_reasons"):
        assert (dest / "figures" / f"{name}.png").stat().st_size > 10_000, name
    import json

    prov = json.loads((dest / "provenance.json").read_text())
    assert prov["seed"] == 0 and prov["parameters"]["n_permutations"] == 1000
    assert all(len(i["sha256"]) == 64 for i in prov["inputs"])
    trials = pd.read_csv(dest / "trials.tsv", sep="\t")
    assert set(trials["drop_reason"].fillna("")) <= {"", "gaze", "artifact", "edge"}


def test_erp_same_seed_same_stats(erp_done, tmp_path):
    """Rerunning with the same seed gives the same stats.json (permutation p-values included)."""
    before = (out_dir(erp_done) / "stats.json").read_bytes()
    args = ["erp", str(erp_done), "--n-permutations", "1000", "--n-jobs", "1", "-q"]
    assert main(args) == 0
    assert (out_dir(erp_done) / "stats.json").read_bytes() == before


def test_erp_single_subject(erp_done, capsys):
    """One subject: no group-level test is possible; it says so and computes the rest."""
    args = ["erp", str(erp_done), "--subjects", "01", "--n-permutations", "200",
            "--no-spatial", "-q"]  # fmt: skip
    assert main(args) == 0
    stats = _stats(erp_done)
    paired = stats["paired_cluster_test"]
    assert paired.get("skipped") and "subject" in paired["skipped"]
    assert stats["cluster_test"]["clusters"]
    capsys.readouterr()  # (this test runs after every test that reads the full stats.json)


def test_erp_bad_parameters_are_one_line(erp_done, capsys):
    for args, needle in (
        (["--channels", "Xx1"], "--channels"),
        (["--conditions", "active,sleeping"], "--conditions"),
        (["--condition-column", "mood"], "--condition-column"),
    ):
        assert main(["erp", str(erp_done), "-q", *args]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and needle in err, err


def test_subject_without_kept_trials_is_named():
    """A subject whose trials were all dropped is named in one warning line, not an error."""
    from pathlib import Path

    from analysis.erp.outputs import without_kept_trials
    from analysis.erp.run_erp import _summary_lines

    trials = pd.DataFrame(
        {
            "subject": ["01", "01", "02", "02"],
            "kept": [True, False, False, False],
            "drop_reason": ["", "gaze", "gaze", "artifact"],
        }
    )
    counts = drop_counts(trials)
    assert without_kept_trials(counts) == ["02"]
    per_subject = {s: {k: int(v) for k, v in r.items()} for s, r in counts.iterrows()}
    lines = _summary_lines(
        {"n_trials": {"subjects_without_kept_trials": ["02"], "per_subject": per_subject}},
        Path("."),
    )
    assert lines[0] == (
        "warning: sub-02 has no kept trial (1 dropped for gaze, 1 for artifacts): left out of "
        "the statistics"
    )
