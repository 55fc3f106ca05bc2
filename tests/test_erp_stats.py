"""ERP statistics and figures (analysis.erp.stats, analysis.erp.figures) against the simulator.

The epochs here are built from the raw simulated EEG by a short route, not the cleaning
pipeline (an end-to-end test through it lives with the epoching): band-pass 0.5-30 Hz, resample
to 250 Hz, and then what the cleaning and epoching would do, taken from the simulator's truth:
bad channels interpolated, pops and muscle bursts annotated ``BAD_`` (epochs overlapping them
dropped), epochs with gaze off the lead car dropped (reason ``GAZE_OFF_LEAD``). Epochs: brake
onset, -0.2 to 0.8 s, baseline -0.2 to 0 s. Blinks are kept out of trial windows by the
simulator.

Permutation counts: the default tests use 1000 permutations (p resolution 0.001, ample for the
p < 0.05 decisions they check) to keep the module under two minutes; the 10,000-permutation
spatio-temporal run is the slow test (and bench/bench_cluster.py).
"""

from __future__ import annotations

import json
import warnings

import mne
import numpy as np
import pandas as pd
import pytest
from sim_truth import implied_latency_rt_r

from analysis.erp import figures as erp_figures
from analysis.erp import stats as erp_stats
from cogdata.errors import DatasetError

N_PERM = 1000


def _read_truth(root, name: str) -> pd.DataFrame:
    return pd.read_csv(
        root / "derivatives" / "simulation" / name, sep="\t", na_values="n/a",
        dtype={"subject": str, "run": str},
    )  # fmt: skip


def build_epochs(root) -> mne.Epochs:
    """Epochs of every braking recording of ``root``, concatenated (see the module docstring)."""
    import cogdata

    recordings = _read_truth(root, "recordings.tsv")
    artifacts = _read_truth(root, "artifacts.tsv")
    truth = _read_truth(root, "trials.tsv")
    out = []
    for rec in cogdata.Dataset(root).recordings(task="emergencybraking"):
        key = rec.key

        def of_rec(df, key=key, rec=rec):
            return df[(df.subject == rec.subject) & (df.acq == key.acq) & (df.run == str(key.run))]

        raw = rec.eeg(preload=True)
        bads = of_rec(recordings)["bad_channels"].iloc[0]
        raw.info["bads"] = [] if pd.isna(bads) else bads.split(",")
        raw.interpolate_bads(reset_bads=True, verbose=False)
        bad = of_rec(artifacts)
        bad = bad[bad["type"].isin(["pop", "muscle"])]
        extra = mne.Annotations(
            bad["onset_s"].to_numpy(), bad["duration_s"].to_numpy(),
            ["BAD_" + t for t in bad["type"]], orig_time=raw.annotations.orig_time,
        )  # fmt: skip
        with warnings.catch_warnings():  # a pop at the very end runs past the data
            warnings.filterwarnings("ignore", message="Limited .* outside the data range")
            raw.set_annotations(raw.annotations + extra)
        raw.filter(0.5, 30.0, verbose=False)
        raw.resample(250.0, verbose=False)
        events_table = rec.events()
        brake = events_table[events_table["trial_type"] == "brake_onset"].sort_values("onset")
        samples = raw.time_as_index(brake["onset"].to_numpy(), use_rounding=True) + raw.first_samp
        events = np.c_[samples, np.zeros(len(brake), int), np.ones(len(brake), int)]
        metadata = pd.DataFrame(
            {
                "subject": rec.subject, "task": rec.task, "acq": key.acq, "run": str(key.run),
                "control": rec.control, "lighting": rec.lighting,
                "trial": brake["trial"].astype(int).to_numpy(),
                "reaction_time": brake["reaction_time"].to_numpy(float),
                "lead_speed": brake["lead_speed"].to_numpy(float),
                "gap_m": brake["gap_m"].to_numpy(float),
            }
        )  # fmt: skip
        epochs = mne.Epochs(
            raw, events, {"brake_onset": 1}, -0.2, 0.8, baseline=(None, 0), metadata=metadata,
            preload=True, reject_by_annotation=True, verbose=False,
        )  # fmt: skip
        gaze = of_rec(truth).set_index("trial").loc[epochs.metadata["trial"], "gaze_on_lead"]
        epochs.drop(~gaze.to_numpy(bool), reason="GAZE_OFF_LEAD", verbose=False)
        out.append(epochs)
    with pytest.warns(RuntimeWarning, match="Annotations"):
        return mne.concatenate_epochs(out, verbose=False)


@pytest.fixture(scope="module")
def erp_root(tmp_path_factory):
    """Three participants, the four braking sessions, 120 s each (seed 1)."""
    from cogdata.simulate import SimulationConfig, simulate_dataset

    root = tmp_path_factory.mktemp("erp") / "dataset"
    config = SimulationConfig(
        n_subjects=3, seed=1, duration_s=120.0, sessions="braking", realism="easy"
    )
    simulate_dataset(root, config, n_jobs=2)
    return root


@pytest.fixture(scope="module")
def epochs(erp_root) -> mne.Epochs:
    return build_epochs(erp_root)


@pytest.fixture(scope="module")
def truth(erp_root, epochs) -> pd.DataFrame:
    """The simulator's truth for each kept epoch, in epoch order."""
    trials = _read_truth(erp_root, "trials.tsv")
    md = epochs.metadata.reset_index(drop=True)
    merged = md.merge(trials, on=["subject", "task", "acq", "run", "trial"], how="left",
                      suffixes=("", "_true"), validate="one_to_one")  # fmt: skip
    assert merged["p3_latency_s"].notna().all()
    return merged


@pytest.fixture(scope="module")
def stats_and_trials(epochs):
    return erp_stats.erp_statistics(epochs, n_permutations=N_PERM, seed=0, spatial=False)


def test_epochs_fixture_is_the_contract(epochs):
    assert epochs.info["sfreq"] == 250.0
    assert np.isclose(epochs.tmin, -0.2) and np.isclose(epochs.tmax, 0.8)
    md = epochs.metadata
    assert {"subject", "control", "lighting", "trial", "reaction_time"} <= set(md.columns)
    assert md.loc[md.control == "passive", "reaction_time"].isna().all()
    assert md.loc[md.control == "active", "reaction_time"].notna().all()


def test_cluster_test_finds_the_p3_difference(epochs):
    """Truth: a significant cluster overlapping 300-500 ms, none starting before 150 ms."""
    result = erp_stats.cluster_test(epochs, channels=("Cz", "Pz"), n_permutations=N_PERM, seed=0)
    assert result["n_permutations"] == N_PERM
    significant = [c for c in result["clusters"] if c["p"] < 0.05]
    assert any(c["tmin_s"] <= 0.5 and c["tmax_s"] >= 0.3 for c in significant), result
    assert all(c["tmin_s"] >= 0.15 for c in significant), significant
    # active > passive
    assert all(c["sign"] == "positive" for c in significant if c["tmax_s"] >= 0.3)
    # seeded: the same p-values again
    again = erp_stats.cluster_test(epochs, channels=("Pz",), n_permutations=N_PERM, seed=0)
    pz = [c["p"] for c in result["clusters"] if c["channel_or_space"] == "Pz"]
    assert [c["p"] for c in again["clusters"]] == pz


def test_spatio_temporal_cluster_test(epochs):
    result = erp_stats.cluster_test(epochs, spatial=True, n_permutations=200, seed=0, n_jobs=1)
    assert result["space"] == "all EEG channels" and len(result["channels"]) == 64
    assert result["n_permutations"] == 200
    p3 = [c for c in result["clusters"] if c["tmin_s"] <= 0.5 and c["tmax_s"] >= 0.3
          and c["sign"] == "positive"]  # fmt: skip
    assert p3, "no positive spatio-temporal cluster over the P3 window"
    best = min(p3, key=lambda c: c["p"])
    assert {"Pz", "CPz"} & set(best["channels"])
    assert all(c["channel_or_space"] == "space" for c in result["clusters"])


def test_ttest_matches_mne():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(30, 500)), rng.normal(0.3, 1.0, size=(25, 500))
    expected = mne.stats.ttest_ind_no_p(a, b)
    np.testing.assert_allclose(erp_stats.ttest_ind_pooled(a, b), expected, rtol=1e-10)


def test_paired_cluster_test_reports_exact_permutations(epochs):
    result = erp_stats.paired_cluster_test(epochs, n_permutations=N_PERM, seed=0)
    assert result["n_subjects"] == 3
    # 3 subjects, two-sided sign flips: 2 ** (3 - 1) = 4 distinct permutations, the exact test
    assert result["n_permutations"] == 4 and result["min_p"] == 0.25
    assert all(c["p"] >= 0.25 for c in result["clusters"])


def _true_within_subject_slope(truth: pd.DataFrame) -> float:
    """The simulator's latency-RT slope on these trials (after its latency clipping)."""
    active = truth[truth["reaction_time_s"].notna()]
    x = active["reaction_time_s"] - active.groupby("subject")["reaction_time_s"].transform("mean")
    y = active["p3_latency_s"] - active.groupby("subject")["p3_latency_s"].transform("mean")
    return float(np.polyfit(x, y, 1)[0])


def test_latency_rt_binned_recovers_the_slope(epochs, truth):
    """Truth: the P3 latency of RT-binned averages (5 bins per subject) against the bins' mean
    RT has the simulator's latency-RT slope within 30 %, though single-trial latencies are
    too noisy for their r to approach the true one."""
    result = erp_stats.latency_rt_binned(epochs, n_bins=5)
    true_slope = _true_within_subject_slope(truth)
    print(f"binned: { ({k: v for k, v in result.items() if k != 'bins'}) }; true {true_slope:.3f}")
    assert result["n_bins"] == 5 and result["n"] == 5 * result["subjects"].__len__()
    assert result["n_trials"] == int(truth["reaction_time"].notna().sum())
    assert abs(result["slope"] - true_slope) <= 0.3 * true_slope, (result["slope"], true_slope)
    assert result["r"] > 0


def test_latency_rt_recovers_a_positive_correlation(erp_root, epochs, truth):
    """Truth: the single-trial latency-RT correlation against the one the simulator's
    parameters imply (:func:`implied_latency_rt_r`: slope 0.45, jitter 15 ms, these trials'
    RTs), split by what the simulator injected.

    Only about half of the active trials induce a P3 (``docs/simulator.md``); the others carry
    ~1 uV, whose latency no estimate can see. Hence three checks:

    * induced trials: r within 0.15 of the implied r (measured 0.82 against 0.92 at n = 48;
      the sampling SD of r there is ~(1 - r**2) / sqrt(n) = 0.05, and the latency error of
      a 17 uV P3 in the background EEG attenuates r by ~0.1);
    * trials without a P3: |r| < 2 / sqrt(n) (measured 0.06 at n = 47): their estimates
      follow no RT-locked signal, so a latency leaked from the truth or read off another
      RT-locked deflection fails here;
    * all active trials: significant, r > 0.3 and at most sqrt(h) * r_implied + 2 sampling
      SDs, h the induced fraction: if only the induced trials' estimates covary with RT, the
      covariance is h times theirs while the estimates' variance is at least h times theirs
      (measured 0.36, bound 0.76).
    """
    result = erp_stats.latency_rt(epochs, n_permutations=N_PERM, seed=0)
    pooled = result["pooled"]
    active = truth["reaction_time"].notna().to_numpy()
    assert pooled["level"] == "trial" and pooled["n"] == active.sum()
    assert pooled["r"] > 0.3, pooled
    assert pooled["p"] < 1e-3 and pooled["p_perm"] <= 2 / N_PERM
    lat = erp_stats.peak_latencies(epochs)
    rt = truth["reaction_time"].to_numpy()
    true_lat = truth["p3_latency_s"].to_numpy()
    induced = active & (truth["erp_class"] == "high").to_numpy()
    without = active & ~induced
    r_implied = implied_latency_rt_r(erp_root, truth[active], induced[active])
    r_induced = np.corrcoef(lat[induced], rt[induced])[0, 1]
    r_without = np.corrcoef(lat[without], rt[without])[0, 1]
    h = induced.sum() / active.sum()
    bound = np.sqrt(h) * implied_latency_rt_r(erp_root, truth[active])
    bound += 2 * (1 - bound**2) / np.sqrt(active.sum())
    print(f"single-trial latency-RT r: induced {r_induced:.3f} (n {induced.sum()}) against "
          f"{r_implied:.3f} implied; without a P3 {r_without:.3f} (n {without.sum()}); all "
          f"{pooled['r']:.3f}, bound {bound:.3f}")  # fmt: skip
    assert abs(r_induced - r_implied) <= 0.15, (r_induced, r_implied)
    assert abs(r_without) < 2 / np.sqrt(without.sum()), r_without
    assert pooled["r"] <= bound, (pooled["r"], bound)
    # the error regresses towards the window middle: the estimates of trials without a P3 sit
    # near it whatever their true latency
    err = lat[active] - true_lat[active]
    assert np.cov(err, rt[active])[0, 1] < 0
    # the estimates track the true latencies of the trials that induced a P3, and the spatial
    # filter + fractional area beats naive peak picking at Pz there (0.85 vs 0.76 with RT)
    assert np.corrcoef(lat[induced], true_lat[induced])[0, 1] > 0.5
    naive = erp_stats.peak_latencies(
        epochs, channels=("Pz",), spatial_filter="mean", method="peak", lowpass=None
    )
    naive_r = np.corrcoef(naive[induced], rt[induced])[0, 1]
    filtered_r = np.corrcoef(lat[induced], rt[induced])[0, 1]
    assert filtered_r > naive_r + 0.05, (filtered_r, naive_r, pooled["r"])


def test_evoked_by_and_grand_average(epochs):
    per_subject = erp_stats.evoked_by(epochs, "lighting")
    assert set(per_subject) == {"day", "night"}
    assert set(per_subject["day"]) == {"01", "02", "03"}
    grand = erp_stats.grand_average_by(epochs, "control")
    assert "n = 3 subjects" in grand["active"].comment
    assert grand["active"].nave == (epochs.metadata.control == "active").sum()
    # truth: the P3 at Pz peaks in 300-500 ms and is larger when driving
    peaks = {c: erp_stats._peak(ev, "Pz", (0.25, 0.6)) for c, ev in grand.items()}
    assert 0.3 <= peaks["active"]["latency_s"] <= 0.5
    assert peaks["active"]["amplitude_uv"] > peaks["passive"]["amplitude_uv"] + 1.0


def test_statistics_written_and_valid(stats_and_trials, epochs, tmp_path):
    stats, trials = stats_and_trials
    path = erp_stats.write_stats(stats, tmp_path / "derivatives" / "erp" / "stats.json")
    written = json.loads(path.read_text())
    assert written["cluster_test"]["n_permutations"] == N_PERM
    for c in written["cluster_test"]["clusters"]:
        assert {"channel_or_space", "tmin_s", "tmax_s", "p"} <= set(c)
    lat = written["latency_rt"]
    assert lat["level"] == "trial" and lat["r"] > 0 and lat["n"] > 0
    assert lat["subject_mean"]["level"] == "subject"
    counts = written["n_trials"]
    assert counts["kept"] == len(epochs)
    assert counts["dropped_gaze"] > 0 and counts["dropped_artifact"] > 0
    assert counts["by_reason"]["GAZE_OFF_LEAD"] == counts["dropped_gaze"]
    assert not list(path.parent.glob(".*.tmp"))
    tsv = erp_stats.write_trials(trials, path.parent / "trials.tsv")
    table = pd.read_csv(tsv, sep="\t", na_values="n/a")
    assert len(table) == len(epochs)
    assert {"subject", "trial", "p3_latency_s", "mean_uv_Pz", "reaction_time"} <= set(table)


def test_write_stats_refuses_an_invalid_dict(tmp_path):
    with pytest.raises(DatasetError, match="n_trials"):
        erp_stats.write_stats(
            {"cluster_test": {"clusters": [], "n_permutations": 10},
             "latency_rt": {"r": 0.5, "p": 0.01, "n": 10, "level": "trial"}},
            tmp_path / "stats.json",
        )  # fmt: skip
    assert not (tmp_path / "stats.json").exists()


def test_single_subject_skips_the_group_test(epochs, tmp_path, caplog):
    one = epochs[np.flatnonzero(epochs.metadata["subject"].to_numpy() == "01")]
    stats, _ = erp_stats.erp_statistics(one, n_permutations=200, seed=0, spatial=False)
    paired = stats["paired_cluster_test"]
    assert "skipped" in paired and "at least 2 subjects" in paired["skipped"]
    assert paired["clusters"] == [] and paired["n_subjects"] == 1
    # the rest is still computed
    assert stats["cluster_test"]["clusters"] and stats["latency_rt"]["r"] is not None
    assert stats["latency_rt"]["subject_mean"]["r"] is None
    assert "at least 3" in stats["latency_rt"]["subject_mean"]["skipped"]
    erp_stats.write_stats(stats, tmp_path / "stats.json")


def test_bad_input_messages(epochs):
    with pytest.raises(ValueError, match="no column.*'condition'"):
        erp_stats.cluster_test(epochs, condition_column="condition")
    with pytest.raises(ValueError, match="levels present: active, passive"):
        erp_stats.cluster_test(epochs, conditions=("active", "manual"))
    with pytest.raises(ValueError, match="channel.*XYZ"):
        erp_stats.cluster_test(epochs, channels=("XYZ",))
    bare = epochs.copy()
    bare.metadata = None
    with pytest.raises(ValueError, match="metadata is None"):
        erp_stats.latency_rt(bare)


def test_figures(stats_and_trials, epochs, tmp_path):
    stats, trials = stats_and_trials
    figs = erp_figures.erp_figures(epochs, stats, trials)
    assert {"erp_Cz", "erp_Pz", "erp_lighting_Cz", "topomaps", "latency_rt",
            "drop_reasons", "erp_subjects"} <= set(figs)  # fmt: skip
    # the figure of a channel with a significant cluster shades it (significance itself is
    # asserted in test_cluster_test_finds_the_p3_difference)
    significant = {c["channel_or_space"] for c in stats["cluster_test"]["clusters"]
                   if c.get("significant")}  # fmt: skip
    assert significant & {"Cz", "Pz"}, stats["cluster_test"]["clusters"]
    for channel in ("Cz", "Pz"):
        ax = figs[f"erp_{channel}"].axes[0]
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any("active (n = 3 subjects" in t for t in legend)
        assert ("significant cluster" in legend) == (channel in significant), (channel, legend)
    assert "µV" in ax.get_ylabel() and "(s)" in ax.get_xlabel()
    paths = erp_figures.save_figures(figs, tmp_path / "figures")
    for path in paths.values():
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list((tmp_path / "figures").glob(".*"))


@pytest.mark.slow
@pytest.mark.truth
def test_spatio_temporal_cluster_test_10000_permutations(epochs):
    result = erp_stats.cluster_test(epochs, spatial=True, n_permutations=10000, seed=0, n_jobs=2)
    assert result["n_permutations"] == 10000
    assert all(c["tmin_s"] >= 0.15 for c in result["clusters"] if c["p"] < 0.05)


# ------------------------------------------------------- components other than the P3
def _n1_p2_epochs(n: int = 60, seed: int = 3) -> tuple[mne.EpochsArray, np.ndarray]:
    """Synthetic epochs with a known N1 (-5 uV at 80-130 ms, its latency rising with the
    reaction time) and a larger P2 (+8 uV at 220 ms) on every channel, over 2 uV noise."""
    names = ["Fz", "F3", "F4", "FCz", "C3", "Cz", "C4", "CP1", "CPz", "CP2", "P1", "Pz", "P2",
             "O1", "Oz", "O2"]  # fmt: skip
    info = mne.create_info(names, 250.0, "eeg")
    info.set_montage("colin27_1020")
    rng = np.random.default_rng(seed)
    times = np.arange(-0.2, 0.5, 1 / 250.0)
    rt = rng.uniform(0.3, 0.7, n)
    n1_latency = 0.08 + 0.05 * (rt - 0.3) / 0.4
    data = rng.normal(0, 2e-6, (n, len(names), len(times)))
    gauss = lambda mu, sd: np.exp(-0.5 * ((times[None, :] - mu[:, None]) / sd) ** 2)  # noqa: E731
    data += (-5e-6 * gauss(n1_latency, 0.015) + 8e-6 * gauss(np.full(n, 0.22), 0.025))[:, None]
    metadata = pd.DataFrame({"subject": "01", "reaction_time": rt,
                             "condition": np.where(np.arange(n) % 2, "a", "b")})  # fmt: skip
    return mne.EpochsArray(data, info, tmin=-0.2, metadata=metadata, verbose=False), n1_latency


def test_peak_polarity_from_the_component_name():
    from analysis.erp.evoked import peak_polarity

    assert [peak_polarity(c) for c in ("P3", "P300", "p2", "N1", "N400", "MMN", "ERN")] == [
        "pos", "pos", "pos", "neg", "neg", "abs", "abs"]  # fmt: skip
    assert peak_polarity("P3", "neg") == "neg"
    with pytest.raises(ValueError, match="--peak-polarity"):
        peak_polarity("P3", "down")


def test_a_negative_component_is_found_as_the_windows_minimum(tmp_path):
    """The N1 window 70-250 ms holds the N1 and a larger P2: the N1's peak is the minimum
    (at its mean latency, 105 ms), the maximum would be the P2's (220 ms)."""
    epochs, n1_latency = _n1_p2_epochs()
    window = (0.07, 0.25)
    evoked = epochs.average()
    n1 = erp_stats._peak(evoked, "Cz", window, "neg")
    assert abs(n1["latency_s"] - n1_latency.mean()) <= 0.015 and n1["amplitude_uv"] < -2
    assert erp_stats._peak(evoked, "Cz", window, "pos")["latency_s"] == pytest.approx(
        0.22, abs=0.01
    )
    stats, _ = erp_stats.erp_statistics(
        epochs, condition_column="condition", conditions=("a", "b"), channels=("Cz",),
        n_permutations=100, spatial=False, p3_window=(0.07, 0.16), component="N1",
        extra_columns=(),
    )  # fmt: skip
    assert stats["component"] == {"name": "N1", "polarity": "neg", "window_s": [0.07, 0.16]}
    for level in ("a", "b"):
        assert stats["peaks"]["condition"][level]["Cz"]["amplitude_uv"] < -2
    # single-trial latencies of the sign-flipped signal track the N1's true latency and the RT
    assert stats["latency_rt"]["r"] > 0.5, stats["latency_rt"]
    figs = erp_figures.erp_figures(
        epochs, stats, condition_column="condition", conditions=("a", "b"), channels=("Cz",),
        extra_columns=(),
    )  # fmt: skip
    titles = [ax.get_title() for ax in figs["topomaps"].axes]
    assert any("N1 peak at" in t for t in titles) and not any("P3" in t for t in titles), titles
    texts = [t.get_text() for t in figs["erp_Cz"].axes[0].texts]
    assert any(t.startswith("N1 ") and "ms" in t for t in texts), texts
    # a component without a sign: peaks by magnitude, no single-trial latency
    stats, _ = erp_stats.erp_statistics(
        epochs, condition_column="condition", conditions=("a", "b"), channels=("Cz",),
        n_permutations=100, spatial=False, p3_window=(0.07, 0.16), component="MMN",
        extra_columns=(),
    )  # fmt: skip
    assert stats["component"]["polarity"] == "abs"
    assert "no sign" in stats["latency_rt"]["skipped"]
    # the figures folder holds exactly the figures written last
    out = tmp_path / "figures"
    out.mkdir()
    (out / "erp_stale.png").write_bytes(b"old")
    paths = erp_figures.save_figures({"topomaps": figs["topomaps"]}, out, replace=True)
    assert sorted(p.name for p in out.iterdir()) == ["topomaps.png"] == [paths["topomaps"].name]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
