"""Truths of the preprocessing stages on paired recordings: the same simulated EEG with and
without the P3 (every other component identical), both cleaned with the defaults, so that their
difference is what the cleaning kept of the P3 (:mod:`test_stages` has the single-dataset
truths and the bad-input refusals)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from stage_truth import P3_WINDOW_S, SEED, _injected_p3, _locked, _rows, _truth

from analysis.preprocess.stages import DEFAULTS, run_stages
from cogdata import Dataset

# --------------------------------------------------------------------------- paired


def _study_events(rng: np.random.Generator, duration_s: float):
    """Brake trials every 5-6 s, blinks at ~17/min kept out of trial windows (as the gaze
    model does), saccades about once a second: the inputs of :func:`simulate_eeg`.
    """
    onsets = np.arange(3.0, duration_s - 2.0, 5.5) + rng.uniform(0.0, 0.5, 1)
    erp = pd.DataFrame(
        {
            "onset_s": onsets,
            # the simulator's default P3 model: about half the trials induce a P3 (17 +- 4 uV
            # at Pz), the others a small one (1 +- 1 uV); see docs/simulator.md
            "p3_amplitude_uv": np.where(
                rng.random(onsets.size) < 0.5,
                rng.normal(17.0, 4.0, onsets.size),
                np.maximum(rng.normal(1.0, 1.0, onsets.size), 0.0),
            ),
            "p3_latency_s": rng.uniform(0.33, 0.47, onsets.size),
        }
    )
    blink_onsets, t = [], 0.5
    while t < duration_s - 1.0:
        if not np.any((t > onsets - 0.5) & (t < onsets + 0.6)):
            blink_onsets.append(t)
        t += 0.8 + rng.exponential(2.7)
    blinks = pd.DataFrame(
        {"onset_s": blink_onsets, "duration_s": rng.uniform(0.1, 0.3, len(blink_onsets))}
    )
    sacc = np.sort(rng.uniform(0.5, duration_s - 1.0, int(duration_s)))
    gaze = rng.normal(0.0, 2.0, (sacc.size + 1, 2))
    saccades = pd.DataFrame(
        {
            "onset_s": sacc,
            "duration_s": rng.uniform(0.03, 0.06, sacc.size),
            "dx_deg": np.diff(gaze[:, 0]),
            "dy_deg": np.diff(gaze[:, 1]),
        }
    )
    return erp, blinks, saccades


@pytest.fixture(scope="module")
def paired() -> dict:
    """One 240 s recording simulated twice from the same generator state, with and without
    the P3 (every other component is identical), both cleaned with the defaults; the fitted
    ICA of the first and the simulator's maps (P3, blink, horizontal and vertical EOG)."""
    from cogdata.simulate.eeg import draw_subject, simulate_eeg
    from cogdata.simulate.eeg.head import _eye_topographies, _head_model

    duration_s = 240.0
    rng = np.random.default_rng(SEED + 7)
    subject = draw_subject(rng)
    erp, blinks, saccades = _study_events(rng, duration_s)
    cleaned, keep, findings = [], {}, None
    for scale in (1.0, 0.0):
        events = erp.assign(p3_amplitude_uv=erp["p3_amplitude_uv"] * scale)
        result = simulate_eeg(
            duration_s=duration_s,
            erp_events=events,
            blinks=blinks,
            saccades=saccades,
            rng=np.random.default_rng(SEED + 8),
            subject=subject,
        )
        raw, found = run_stages(result.to_raw(), keep=keep if scale else None)
        if scale:
            findings, clean_info = found, raw.info
            maps = {"p3": result.p3_topography, **_eye_topographies(_head_model()[2])}
        cleaned.append(raw.get_data(picks="Pz")[0] * 1e6)
    return {"erp": erp, "duration_s": duration_s, "cleaned": cleaned, "ica": keep["ica"],
            "findings": findings["ica"], "info": clean_info, "maps": maps}  # fmt: skip


def test_p3_survives_paired(paired):
    """The P3 the pipeline keeps, without background noise: the grand-average difference at
    Pz (300-500 ms) of the paired recordings keeps >= 80 % of the injected P3 passed through
    the same band-pass (and at most 125 %). (The dataset-level test above carries the
    background's sampling noise, about 10 % SE.)
    """
    sfreq = DEFAULTS["resample"]["sfreq"]
    erp, cleaned = paired["erp"], paired["cleaned"]
    onsets = erp["onset_s"].values
    kept, times = _locked(cleaned[0] - cleaned[1], onsets, sfreq, -0.2, 0.8)
    truth = _injected_p3(erp, paired["duration_s"], sfreq)
    expected, _ = _locked(truth, onsets, sfreq, -0.2, 0.8)
    window = (times >= P3_WINDOW_S[0]) & (times <= P3_WINDOW_S[1])
    ratio = kept[:, window].mean() / expected[:, window].mean()
    print(f"P3 kept at Pz (paired recording): {ratio:.3f} of the injected")
    assert 0.80 <= ratio <= 1.25, f"P3 kept at Pz: {ratio:.3f} of the injected"


def _removed_share(ica, info, topography, channel: str, exclude) -> float:
    """Fraction of a scalp map (64 channels, the simulator's order) at ``channel`` that
    removing the components ``exclude`` takes out: ICA applied to the map itself (linear, so
    no background noise enters)."""
    import mne

    from cogdata.layout import EEG_CHANNELS

    index = [EEG_CHANNELS.index(c) for c in ica.ch_names]
    data = np.stack([topography[index], np.zeros(len(index))], axis=1) * 1e-6
    evoked = mne.EvokedArray(data.copy(), mne.pick_info(info, mne.pick_channels(info["ch_names"],
                             ica.ch_names, ordered=True)), tmin=0.0, verbose=False)  # fmt: skip
    solution = ica.copy()
    solution.exclude = []
    out = solution.apply(evoked, exclude=list(exclude), verbose=False).data
    i = ica.ch_names.index(channel)
    return 1.0 - (out[i, 0] - out[i, 1]) / (data[i, 0] - data[i, 1])


def test_ica_removes_the_ocular_maps_and_keeps_the_p3_paired(paired):
    """The removal rule judged on the simulator's own maps: ICA with the default rule takes out
    >= 80 % of the blink map at Fp1 and of the horizontal-EOG map at F8 (the blink test's 20 %
    kept), the components carrying most of them are the ones removed (by the ICLabel artifact
    rule), and <= 10 % of the P3 map at Pz goes with them. Measured on this recording: blink
    0.99, HEOG 1.0, P3 0.0-0.03 removed; on the first recording of the slow paired dataset
    the study's rule (brain < 0.5 or RV > 15 %) removed 61 % of the P3 map, most of it in one
    dipolar component ICLabel called "other" (P(brain) 0.34); the artifact rule 1 %.
    """
    ica, info, maps, found = paired["ica"], paired["info"], paired["maps"], paired["findings"]
    removed = found["excluded"]
    shares = {
        name: round(float(_removed_share(ica, info, maps[name], channel, removed)), 3)
        for name, channel in (("blink", "Fp1"), ("heog", "F8"), ("veog", "Fp1"), ("p3", "Pz"))
    }
    print(f"share of each map removed by ICA ({len(removed)} of {ica.n_components_}): {shares}")
    assert shares["blink"] >= 0.8 and shares["heog"] >= 0.8, shares
    assert shares["p3"] <= 0.10, shares
    for name, channel in (("blink", "Fp1"), ("heog", "F8")):
        per = [
            _removed_share(ica, info, maps[name], channel, [k]) for k in range(ica.n_components_)
        ]
        carrier = int(np.argmax(per))
        assert carrier in removed, (name, carrier, found["components"][carrier])
        flagged = next(c for c in found["removed"] if c["component"] == carrier)
        assert flagged["flagged_by"] == ["iclabel_artifact"], flagged
        assert flagged["label"] == "eye blink", flagged


# --------------------------------------------------------------------------- paired (slow)


@pytest.mark.slow
@pytest.mark.truth
def test_p3_survives_paired_dataset(tmp_path_factory):
    """As :func:`test_p3_survives_paired`, on whole simulated datasets (1 participant x 4
    braking sessions x 240 s, simulated with and without the P3: about 2.5 minutes).
    """
    from cogdata.simulate import SimulationConfig, simulate_dataset

    base = tmp_path_factory.mktemp("paired")
    common = dict(n_subjects=1, seed=SEED + 1, duration_s=240.0, sessions="braking", realism="easy")
    with_p3 = simulate_dataset(base / "with", SimulationConfig(**common), n_jobs=2)
    without = simulate_dataset(
        base / "without",
        SimulationConfig(
            **common,
            p3_induced_uv=0.0,
            p3_induced_sd_uv=0.0,
            p3_baseline_uv=0.0,
            p3_baseline_sd_uv=0.0,
        ),
        n_jobs=2,
    )
    trials = _truth(with_p3, "trials")
    kept, injected, per_recording = [], [], {}
    for rec, twin in zip(Dataset(with_p3), Dataset(without), strict=True):
        clean_with, _ = run_stages(rec.eeg(preload=True))
        clean_without, _ = run_stages(twin.eeg(preload=True))
        sfreq = clean_with.info["sfreq"]
        difference = clean_with.get_data(picks="Pz")[0] - clean_without.get_data(picks="Pz")[0]
        rows = _rows(trials, rec.key)
        onsets = rows["onset_s"].astype(float).values
        truth = _injected_p3(rows, difference.size / sfreq, sfreq)
        after, times = _locked(difference * 1e6, onsets, sfreq, -0.2, 0.8)
        expected, _ = _locked(truth, onsets, sfreq, -0.2, 0.8)
        window = (times >= P3_WINDOW_S[0]) & (times <= P3_WINDOW_S[1])
        kept += list(after[:, window].mean(axis=1))
        injected += list(expected[:, window].mean(axis=1))
        per_recording[rec.key.label] = round(
            float(after[:, window].mean() / expected[:, window].mean()), 3
        )
    ratio = np.mean(kept) / np.mean(injected)
    print(f"P3 kept at Pz (paired dataset): {ratio:.3f}; per recording {per_recording}")
    assert 0.80 <= ratio <= 1.25, f"P3 kept at Pz: {ratio:.3f} of the injected; {per_recording}"
