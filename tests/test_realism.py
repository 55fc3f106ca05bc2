"""The simulator's realism levels (cogdata.simulate.realism): easy is byte for byte the simulator
the fast tests were built against; study has graded P3s, a 10-20 uV background at Pz, bad
channels of every kind on any channel, blinks in trial windows and partial glances."""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np
import pandas as pd
import pytest

from cogdata.layout import EEG_CHANNELS
from cogdata.simulate import SimulationConfig, simulate_dataset
from cogdata.simulate.dataset import p3_for_trials
from cogdata.simulate.eeg import draw_subject, simulate_eeg
from cogdata.simulate.eeg.bad_channels import _choose_bad_channels
from cogdata.simulate.eeg.head import _head_model
from cogdata.simulate.realism import EASY, REALISM_LEVELS, STUDY, Realism

#: sha256 over the lines ``"<sha256 of file>  ./<path>\n"`` (sorted by path) of every file of
#: ``cogreward simulate --subjects 1 --seed 3 --duration-s 20 --sessions braking --realism
#: easy``, recorded with the simulator before the realism levels existed; left out: the files
#: that now record the level or describe its new kinds (simulation.json and the column
#: descriptions recordings.json, trials.json, artifacts.json of derivatives/simulation).
EASY_DIGEST = "28b421f68d8faeb47e1cbf76345891f89fd1ed6e94dd3f55c360a6f8fb2b64c9"
RECORDS = {
    f"derivatives/simulation/{name}.json"
    for name in ("simulation", "recordings", "trials", "artifacts")
}
#: Background-only EEG (the way docs/simulator.md measures the background at Pz).
QUIET = dict(
    n_bad_channels=(0, 0), muscle_rate_per_min=0, pop_rate_per_min=0,
    line_amplitude_uv=(0, 0), drift_rms_uv=(0, 0), n1_amplitude_uv=0,
)  # fmt: skip


def _digest(root) -> str:
    lines = []
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if rel not in RECORDS:
            lines.append(f"{hashlib.sha256(path.read_bytes()).hexdigest()}  ./{rel}\n")
    return hashlib.sha256("".join(lines).encode()).hexdigest()


def _tiny(tmp_path, realism: str):
    config = SimulationConfig(n_subjects=1, seed=3, duration_s=20.0, sessions="braking",
                              realism=realism)  # fmt: skip
    root = simulate_dataset(tmp_path / realism, config)
    return root, json.loads((root / "derivatives/simulation/simulation.json").read_text())


def test_easy_is_the_simulator_byte_for_byte(tmp_path):
    root, record = _tiny(tmp_path, "easy")
    assert _digest(root) == EASY_DIGEST
    assert record["parameters"]["realism"] == "easy"
    assert record["realism"] == EASY.to_dict()
    # today's P3 parameters, derived from the level
    assert record["parameters"]["p3_induced_uv"] == 17.0
    assert record["parameters"]["p_high_criticality_scale"] == 0.04


def test_study_is_the_default_and_recorded(tmp_path):
    assert SimulationConfig().realism == "study"
    root, record = _tiny(tmp_path, "study")
    assert record["parameters"]["realism"] == "study"
    assert record["realism"] == STUDY.to_dict()
    assert record["parameters"]["p3_latency_rt_slope"] == STUDY.p3_latency_rt_slope
    trials = pd.read_csv(root / "derivatives/simulation/trials.tsv", sep="\t")
    threshold = STUDY.p3_class_threshold_uv()
    # the true class is the amplitude above the stated threshold
    assert ((trials["p3_amplitude_uv"] > threshold) == (trials["erp_class"] == "high")).all()


def _amplitudes(level: Realism, n_subjects: int = 10, n: int = 100) -> pd.DataFrame:
    config = SimulationConfig(realism=level)
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(n_subjects):
        crit = rng.uniform(0.0, 1.0, n)
        trials = pd.DataFrame({"onset_s": np.arange(n, dtype=float), "criticality": crit,
                               "reaction_time_s": rng.normal(0.55, 0.09, n)})  # fmt: skip
        offset = float(rng.normal(0.0, level.p3_subject_sd_uv))
        rows.append(p3_for_trials(trials, "active", 0.55, config, rng, offset))
    return pd.concat(rows, ignore_index=True)


def test_study_amplitudes_are_continuous_and_p_high_is_the_class_probability():
    """Study: no gap over 1 uV in the 1,000 sorted amplitudes and a third of them between the
    easy level's two groups (5-12 uV); easy fails both (a gap over 1 uV, under 10 % there).
    p_high is the frequency of high within binomial tolerance (so mean(max(p, 1 - p)) is the
    Bayes ceiling)."""
    for level, continuous in ((STUDY, True), (EASY, False)):
        p3 = _amplitudes(level)
        amp = np.sort(p3["p3_amplitude_uv"].to_numpy())
        amp = amp[amp > 0]
        middle = float(np.mean((amp > 5) & (amp < 12)))
        gap = float(np.max(np.diff(amp)))
        if continuous:
            assert gap < 1.0 and middle > 0.3, (gap, middle)
        else:
            assert gap > 1.0 and middle < 0.1, (gap, middle)
        bins = pd.cut(p3["p_high"], [0, 0.2, 0.4, 0.6, 0.8, 1.0], include_lowest=True)
        for _, part in p3.groupby(bins, observed=True):
            if len(part) < 50:
                continue
            freq = float((part["erp_class"] == "high").mean())
            p = float(part["p_high"].mean())
            assert abs(freq - p) < 4 * np.sqrt(p * (1 - p) / len(part)) + 0.02, (freq, p)


def test_study_background_at_pz_is_10_to_20_uv():
    """Mean of 3 seeded 60-s recordings (background, alpha, channel noise) at Pz in 10-20 uV
    (easy: ~7.6 uV); each within 8-25 uV."""
    params = dataclasses.replace(STUDY.eeg_params(), **QUIET)
    pz = EEG_CHANNELS.index("Pz")
    rms = []
    for seed in range(3):
        rng = np.random.default_rng(seed)
        subject = draw_subject(rng, params=params)
        eeg = simulate_eeg(duration_s=60.0, erp_events=None, blinks=None, saccades=None,
                           rng=rng, subject=subject, params=params)  # fmt: skip
        rms.append(float(np.std(eeg.data[pz])) * 1e6)
    assert 10.0 <= np.mean(rms) <= 20.0, rms
    assert all(8.0 <= r <= 25.0 for r in rms), rms


def test_study_bad_channels_reach_cz_pz_and_every_kind():
    params = STUDY.eeg_params()
    ch_pos = _head_model()[2]
    seen_channels, seen_kinds = set(), set()
    for seed in range(300):
        bad, pairs = _choose_bad_channels(np.random.default_rng(seed), params, ch_pos)
        seen_channels |= set(bad)
        seen_kinds |= set(bad.values())
        assert set(pairs) == {c for c, k in bad.items() if k == "bridged"}
    assert {"Cz", "Pz", "CPz"} <= seen_channels
    assert seen_kinds == set(STUDY.bad_channel_kinds)
    easy = EASY.eeg_params()
    for seed in range(300):
        bad, _ = _choose_bad_channels(np.random.default_rng(seed), easy, ch_pos)
        assert not {"Cz", "Pz", "CPz"} & set(bad)


@pytest.mark.parametrize("kind", ["moderate", "intermittent", "drifting", "pop_heavy"])
def test_new_bad_channel_kinds_change_only_their_channels_as_stated(kind):
    """Same generator state with and without the bad channels: the data differ only on them,
    by what the kind states."""
    base = dataclasses.replace(STUDY.eeg_params(), pop_rate_per_min=0, muscle_rate_per_min=0)
    with_bad = dataclasses.replace(base, n_bad_channels=(2, 2), bad_channel_kinds=(kind,))
    clean_params = dataclasses.replace(base, n_bad_channels=(0, 0))
    subject = draw_subject(np.random.default_rng(1), params=base)
    runs = [
        simulate_eeg(duration_s=30.0, erp_events=None, blinks=None, saccades=None,
                     rng=np.random.default_rng(2), subject=subject, params=p)
        for p in (with_bad, clean_params)
    ]  # fmt: skip
    bad, clean = runs[0], runs[1]
    assert set(bad.bad_channels.values()) == {kind}
    diff = (bad.data - clean.data) * 1e6
    idx = [EEG_CHANNELS.index(c) for c in bad.bad_channels]
    others = np.setdiff1d(np.arange(len(EEG_CHANNELS)), idx)
    assert np.abs(diff[others]).max() == 0.0
    rows = bad.artifacts[bad.artifacts["type"] == "bad_channel"]
    for name, ch in zip(bad.bad_channels, idx, strict=True):
        own = float(np.std(clean.data[ch])) * 1e6
        mine = rows[rows["channels"] == name]
        if kind == "moderate":
            ratio = float(np.std(bad.data[ch])) * 1e6 / own
            assert 1.8 <= ratio <= 3.2, ratio
        elif kind == "intermittent":
            assert len(mine) >= 1 and (mine["duration_s"] < 30.0).all()
            fraction = mine["duration_s"].sum() / 30.0
            assert 0.05 <= fraction <= 0.7, fraction
            in_stretch = np.zeros(diff.shape[1], bool)
            for on, dur in zip(mine["onset_s"], mine["duration_s"], strict=True):
                in_stretch[int(on * 1000) : int((on + dur) * 1000)] = True
            assert np.abs(diff[ch][~in_stretch]).max() == 0.0
            assert np.std(diff[ch][in_stretch]) > 3.0 * own
        elif kind == "drifting":
            slow = diff[ch] - diff[ch].mean()
            assert np.std(slow) > 15.0 and np.std(np.diff(slow)) < 0.1, np.std(slow)
        else:
            n_pops = int(mine["detail"].iloc[0].split("n_pops=")[1])
            assert n_pops >= 1 and np.abs(diff[ch]).max() >= 50.0


def _gaze(level: Realism, seeds=(0, 1)):
    from cogdata.scene import SemanticRenderer, simulate_drive, simulate_gaze

    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        drive = simulate_drive("emergencybraking", "active", "day", 360.0, rng, rt_mean_s=0.55)
        gaze = simulate_gaze(drive, SemanticRenderer(), rng, level.gaze_params())
        out.append((drive, gaze))
    return out


def _in_windows(onsets: np.ndarray, events: pd.DataFrame, window=(-0.2, 0.5)) -> np.ndarray:
    """Per trial: whether an event (onset, duration) overlaps its window."""
    start = events["onset_s"].to_numpy()
    end = start + events["duration_s"].to_numpy()
    return np.array([bool(np.any((start < o + window[1]) & (end > o + window[0])))
                     for o in onsets])  # fmt: skip


def test_study_blinks_and_glances_fall_in_trial_windows_at_the_stated_rate():
    """Study: the fraction of trial windows with a blink is trial_blink_probability (0.15)
    within 3 binomial SDs, some trials are partly looked away (gaze_on_lead from the samples),
    and glance saccades of several degrees start inside windows; easy: no blink in any window."""
    n_with, n_trials, partial_saccades = 0, 0, 0
    for drive, gaze in _gaze(STUDY):
        onsets = drive.trials["onset_s"].to_numpy()
        n_with += int(_in_windows(onsets, gaze.blinks).sum())
        n_trials += len(onsets)
        big = gaze.saccades[np.hypot(gaze.saccades["dx_deg"], gaze.saccades["dy_deg"]) > 5]
        partial_saccades += int(_in_windows(onsets, big.assign(duration_s=0.0)).sum())
    p = STUDY.gaze_trial_blink_probability
    assert abs(n_with / n_trials - p) <= 3 * np.sqrt(p * (1 - p) / n_trials) + 0.01, (
        n_with, n_trials,
    )  # fmt: skip
    assert partial_saccades >= 0.5 * STUDY.gaze_partial_away_fraction * n_trials
    for drive, gaze in _gaze(EASY, seeds=(0,)):
        assert not _in_windows(drive.trials["onset_s"].to_numpy(), gaze.blinks).any()


def test_realism_levels_are_named_and_checked():
    assert set(REALISM_LEVELS) == {"easy", "study"}
    with pytest.raises(ValueError, match="--realism must be one of"):
        SimulationConfig(realism="hard")
    with pytest.raises(ValueError, match="p3_model"):
        Realism(name="x", p3_model="trimodal")
