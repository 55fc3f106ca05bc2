"""Truths of the preprocessing stages: the simulator's ground truth is what the stages recover.

One small dataset (2 participants x 4 braking sessions x 180 s) is simulated once for the module
and every recording is cleaned once with the shipped defaults
(:data:`analysis.preprocess.stages.DEFAULTS`); the truth tests then compare what the stages
found or left with ``derivatives/simulation/``. Each assertion states its tolerance. Bad-input
tests use a short piece of one recording.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
from stage_truth import P3_WINDOW_S, SEED, _injected_p3, _locked, _rows, _truth

from analysis.preprocess import stages
from analysis.preprocess.stages import (
    DEFAULTS,
    filter_raw,
    find_bad_channels,
    fit_component_dipoles,
    fit_ica,
    interpolate_and_reference,
    label_components,
    remove_line_noise,
    repair_bursts_asr,
    resample_raw,
    run_stages,
    select_components,
)
from cogdata import Dataset

N_SUBJECTS = 2
DURATION_S = 180.0
EOG_CHANNELS = ("Fp1", "Fp2", "F7", "F8")


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def braking_root(tmp_path_factory):
    from cogdata.simulate import SimulationConfig, simulate_dataset

    root = tmp_path_factory.mktemp("stages") / "dataset"
    config = SimulationConfig(
        n_subjects=N_SUBJECTS, seed=SEED, duration_s=DURATION_S, sessions="braking", realism="easy"
    )
    simulate_dataset(root, config, n_jobs=2)
    return root


def _line_power_db(raw, channels: list[str], freq: float) -> np.ndarray:
    """Power (dB re V^2) within +-1 Hz of ``freq``, Welch, 4 s segments."""
    n_fft = int(4 * raw.info["sfreq"])
    psd = raw.compute_psd(method="welch", picks=channels, n_fft=n_fft, verbose=False)
    data, f = psd.get_data(return_freqs=True)
    band = np.abs(f - freq) <= 1.0
    return 10 * np.log10(data[:, band].sum(axis=1))


def _bad_mask(raw) -> np.ndarray:
    mask = np.zeros(raw.n_times, dtype=bool)
    sfreq = raw.info["sfreq"]
    for annot in raw.annotations:
        if annot["description"].upper().startswith("BAD"):
            start = int(round((annot["onset"] - raw.first_time) * sfreq))
            mask[max(start, 0) : start + int(round(annot["duration"] * sfreq)) + 1] = True
    return mask


@pytest.fixture(scope="module")
def processed(braking_root) -> list[dict]:
    """Every recording cleaned once; the traces the truth tests need, before and after."""
    recordings = _truth(braking_root, "recordings")
    artifacts = _truth(braking_root, "artifacts")
    trials = _truth(braking_root, "trials")
    out = []
    for rec in Dataset(braking_root):
        raw = rec.eeg(preload=True)
        reference = raw.copy()  # the raw data, band-passed and resampled as the pipeline does
        filter_raw(reference)
        resample_raw(reference)
        cleaned, findings = run_stages(raw)
        truth = _rows(recordings, rec.key).iloc[0]
        blinks = _rows(artifacts, rec.key)
        good = [c for c in cleaned.ch_names if c not in truth["bad_channels"].split(",")]
        out.append(
            {
                "key": rec.key,
                "findings": findings,
                "truth_bads": [c for c in truth["bad_channels"].split(",") if c],
                "truth_kinds": [k for k in truth["bad_channel_kinds"].split(",") if k],
                "sfreq": cleaned.info["sfreq"],
                "reference": reference.get_data(picks=["Fp1", "Pz"]) * 1e6,
                "cleaned": cleaned.get_data(picks=["Fp1", "Pz"]) * 1e6,
                "bad_mask": _bad_mask(cleaned),
                "blinks": blinks.loc[blinks["type"] == "blink", "onset_s"].astype(float).values,
                "trials": _rows(trials, rec.key),
                "line_db_before": _line_power_db(reference, good, 50.0),
                "line_db_after": _line_power_db(cleaned, good, 50.0),
            }
        )
    return out


# --------------------------------------------------------------------------- truths


def test_bad_channels_f1(processed):
    """Detected vs injected bad channels over the dataset: F1 >= 0.9.

    A detected channel is a true positive when the truth names it. For a bridged pair the truth
    names the copy; the detector marks the member whose signal disagrees with the spline
    prediction of its own site, so marking the other member counts as one false positive and
    one false negative (no credit for "found the pair").
    """
    tp = fp = fn = 0
    report = []
    for rec in processed:
        found = set(rec["findings"]["bad_channels"]["bad_channels"])
        truth = set(rec["truth_bads"])
        tp += len(found & truth)
        fp += len(found - truth)
        fn += len(truth - found)
        report.append(f"{rec['key'].label}: truth {sorted(truth)} found {sorted(found)}")
    f1 = 2 * tp / (2 * tp + fp + fn)
    print(f"bad channels: F1 {f1:.3f} (tp {tp}, fp {fp}, fn {fn})")
    assert f1 >= 0.9, f"F1 {f1:.3f} (tp {tp}, fp {fp}, fn {fn}):\n" + "\n".join(report)


def test_no_false_positives_on_eog_channels(processed):
    """Fp1, Fp2, F7 and F8 (blink and saccade channels, never bad in the simulation): 0 flagged."""
    flagged = {
        rec["key"].label: sorted(
            set(rec["findings"]["bad_channels"]["bad_channels"]) & set(EOG_CHANNELS)
        )
        for rec in processed
    }
    assert not any(flagged.values()), flagged


def test_every_bad_channel_kind_is_found(processed):
    """Each kind the simulator injects (flat, noisy, bridged) is found at least once."""
    found_kinds = set()
    for rec in processed:
        found = set(rec["findings"]["bad_channels"]["bad_channels"])
        pairs = zip(rec["truth_bads"], rec["truth_kinds"], strict=True)
        found_kinds |= {kind for channel, kind in pairs if channel in found}
    injected = {k for rec in processed for k in rec["truth_kinds"]}
    assert injected <= found_kinds, (injected, found_kinds)


def test_line_noise_drops_by_20_db(processed):
    """50 Hz power (median over good channels) drops by >= 20 dB in every recording.

    Checked twice: the line-noise stage's own figure (Welch PSD before and after on the same
    data) and, independently, the raw band-passed data against the fully cleaned data.
    """
    stage_db = [rec["findings"]["line_noise"]["line_noise_reduction_db"] for rec in processed]
    end_db = [float(np.median(r["line_db_before"] - r["line_db_after"])) for r in processed]
    print(f"line noise reduction: stage {min(stage_db):.1f}-{max(stage_db):.1f} dB, "
          f"end to end {min(end_db):.1f}-{max(end_db):.1f} dB")  # fmt: skip
    assert min(stage_db) >= 20.0, stage_db
    assert min(end_db) >= 20.0, end_db


def test_blinks_removed(processed):
    """Blink-locked average at Fp1 (peak |amplitude| 0-0.4 s after the truth's blink onsets,
    baseline -0.2-0 s) in the cleaned data is < 20 % of the raw data's, in every recording.
    """
    ratios = {}
    for rec in processed:
        sfreq = rec["sfreq"]
        before, times = _locked(rec["reference"][0], rec["blinks"], sfreq, -0.2, 0.6)
        after, _ = _locked(rec["cleaned"][0], rec["blinks"], sfreq, -0.2, 0.6)
        window = (times >= 0.0) & (times <= 0.4)
        peak_before = np.abs(before.mean(axis=0)[window]).max()
        peak_after = np.abs(after.mean(axis=0)[window]).max()
        ratios[rec["key"].label] = round(float(peak_after / peak_before), 3)
    print(f"blink at Fp1, cleaned/raw: {ratios}")
    assert max(ratios.values()) < 0.2, ratios


def _overlaps_bad(mask: np.ndarray, onset: float, sfreq: float) -> bool:
    start, stop = int(round((onset - 0.2) * sfreq)), int(round((onset + 0.8) * sfreq))
    return bool(mask[max(start, 0) : stop].any())


def test_p3_survives(processed):
    """The P3 at Pz (mean 300-500 ms, baseline -200-0 ms) on the cleaned data keeps >= 80 %
    of the injected one (and is not inflated by more than 25 %): the least-squares slope of
    the cleaned single-trial window means on the injected ones (the fraction of the P3 kept;
    about half the trials induce a 17 uV P3, the others ~1 uV, so the slope is better
    determined than the ratio of the grand averages, which carries the background's sampling
    noise, ~10 % SE). The ratio of the averages is reported alongside.

    Compared with the injected truth (trials.tsv: amplitude, latency, 150 ms FWHM Gaussians at
    Pz), passed through the same band-pass and resampling, rather than with the raw data's
    average: the raw average also holds ocular potentials that cleaning rightly removes, and
    the injected truth is what the study wants to measure. Epochs overlapping ``BAD_ASR`` are
    dropped, as epoching would. The raw data's ratio is reported alongside.
    """
    cleaned, raw_avg, injected = [], [], []
    for rec in processed:
        sfreq = rec["sfreq"]
        onsets = rec["trials"]["onset_s"].astype(float).values
        truth = _injected_p3(rec["trials"], rec["cleaned"].shape[1] / sfreq, sfreq)
        after, times = _locked(rec["cleaned"][1], onsets, sfreq, -0.2, 0.8, rec["bad_mask"])
        kept = [t for t in onsets if not _overlaps_bad(rec["bad_mask"], t, sfreq)]
        before, _ = _locked(rec["reference"][1], kept, sfreq, -0.2, 0.8)
        expected, _ = _locked(truth, kept, sfreq, -0.2, 0.8)
        window = (times >= P3_WINDOW_S[0]) & (times <= P3_WINDOW_S[1])
        cleaned += list(after[:, window].mean(axis=1))
        raw_avg += list(before[:, window].mean(axis=1))
        injected += list(expected[:, window].mean(axis=1))
    ratio = np.mean(cleaned) / np.mean(injected)
    standard_error = np.std(cleaned) / np.sqrt(len(cleaned)) / np.mean(injected)
    raw_ratio = np.mean(raw_avg) / np.mean(injected)
    fit = scipy.stats.linregress(injected, cleaned)
    print(f"P3 at Pz: kept (slope on the injected) {fit.slope:.3f} (+-{fit.stderr:.3f} SE); "
          f"cleaned/injected averages {ratio:.3f} (+-{standard_error:.3f} SE, {len(cleaned)} "
          f"trials), raw/injected {raw_ratio:.3f}")  # fmt: skip
    assert 0.80 <= fit.slope <= 1.25, (
        f"kept {fit.slope:.3f} (+-{fit.stderr:.3f} SE); cleaned/injected {ratio:.3f} "
        f"(+-{standard_error:.3f} SE, {len(cleaned)} trials); raw/injected {raw_ratio:.3f}"
    )


def test_findings_are_json_and_complete(processed):
    """Findings are JSON-serialisable and carry what the runner logs."""
    import json

    findings = processed[0]["findings"]
    json.dumps(findings)
    assert list(findings) == list(DEFAULTS)
    for stage, found in findings.items():
        assert found["seconds"] >= 0 and found["peak_mb"] > 0, stage
    ica = findings["ica"]
    assert ica["n_components"] <= ica["rank"]
    # the default rule: ICLabel's artifact classes, no dipole fit (simulated data have no EOG)
    assert ica["rule"] == "artifact" and ica["keep_classes"] == ["brain", "other"]
    assert ica["dipoles_fitted"] is False and "artifact rule" in ica["rule_text"]
    assert ica["removed"], "no component removed: the blinks are in every recording"
    for comp in ica["removed"]:
        assert {"label", "probability", "brain_probability", "residual_variance"} <= set(comp)
        assert comp["flagged_by"] == ["iclabel_artifact"] and len(comp["reasons"]) == 1, comp
        worst = max(p for c, p in comp["probabilities"].items() if c not in ("brain", "other"))
        assert worst >= ica["artifact_threshold"] == 0.8, comp
        assert comp["residual_variance"] is None
    assert ica["removed_by"]["iclabel_artifact"] == ica["excluded"]
    assert "rejected_s" in findings["asr"] and "repaired_s" in findings["asr"]


def test_ica_size_follows_the_variance_and_the_data(processed, short_raw):
    """The default ICA size is the data's: the fewest components explaining 99 % of the
    variance (measured 26-27 here: 30 background sources plus alpha, P3, N1 and ocular ones;
    the rest is per-channel noise), at most the rank and at most sqrt(samples / 20), with
    ``decim`` lowered where it would leave fewer than 20 samples per squared component. On
    12 s of raw 1000 Hz data asked for 60 components the sample cap decides (there 99 % of
    the variance needs only ~10: line noise dominates the raw data).
    """
    for rec in processed:
        ica = rec["findings"]["ica"]
        assert ica["n_components_requested"] == DEFAULTS["ica"]["n_components"] == 0.99
        expected = min(ica["n_components_variance"], ica["rank"], ica["n_components_cap"])
        assert ica["n_components"] == max(expected, 2), ica
        assert 15 <= ica["n_components"] <= ica["rank"], ica
        assert ica["n_samples"] >= 20 * ica["n_components"] ** 2, ica
    short = short_raw.crop(0.0, 12.0)
    _, found = fit_ica(short, n_components=60)
    assert found["n_components"] == found["n_components_cap"] == int(np.sqrt(short.n_times / 20))
    assert found["decim"] == 1 and found["n_samples"] >= 20 * found["n_components"] ** 2


def test_defaults_are_toml_friendly():
    """DEFAULTS holds only TOML types (no None, no tuples) and run_stages accepts it."""

    def check(value, where):
        assert value is not None, where
        assert not isinstance(value, tuple), where
        if isinstance(value, dict):
            for k, v in value.items():
                check(v, f"{where}.{k}")
        elif isinstance(value, list):
            for v in value:
                check(v, where)

    check(DEFAULTS, "DEFAULTS")
    assert stages.merge_config(DEFAULTS) == DEFAULTS


# --------------------------------------------------------------------------- bad input


@pytest.fixture()
def short_raw(braking_root):
    """20 s of one recording (a fresh copy for each test)."""
    rec = Dataset(braking_root).recordings()[0]
    return rec.eeg(preload=True).crop(0.0, 20.0)


def _one_line(exc: pytest.ExceptionInfo) -> str:
    message = str(exc.value)
    assert "\n" not in message, message
    return message


STAGE_CALLS = [
    ("filter", lambda r: filter_raw(r)),
    ("resample", lambda r: resample_raw(r)),
    ("line_noise", lambda r: remove_line_noise(r)),
    ("bad_channels", lambda r: find_bad_channels(r)),
    ("asr", lambda r: repair_bursts_asr(r)),
    ("interpolate", lambda r: interpolate_and_reference(r)),
    ("ica", lambda r: fit_ica(r)),
    ("run_stages", lambda r: run_stages(r)),
]


@pytest.mark.parametrize(("name", "call"), STAGE_CALLS, ids=[n for n, _ in STAGE_CALLS])
def test_too_short_is_refused(short_raw, name, call):
    raw = short_raw.crop(0.0, 8.0)
    with pytest.raises(ValueError, match=r"at least 10 s") as exc:
        call(raw)
    _one_line(exc)


@pytest.mark.parametrize(("name", "call"), STAGE_CALLS, ids=[n for n, _ in STAGE_CALLS])
def test_all_flat_is_refused(short_raw, name, call):
    short_raw.apply_function(lambda x: np.zeros_like(x), picks="eeg")
    with pytest.raises(ValueError, match=r"all 64 EEG channels are flat") as exc:
        call(short_raw)
    _one_line(exc)


@pytest.mark.parametrize(
    ("name", "call"),
    [c for c in STAGE_CALLS if c[0] in ("bad_channels", "interpolate", "ica")],
    ids=["bad_channels", "interpolate", "ica"],
)
def test_montage_without_positions_is_refused(short_raw, name, call):
    short_raw.set_montage(None)
    short_raw.info["bads"] = ["C3"]
    with pytest.raises(ValueError, match=r"no montage position.*set_montage") as exc:
        call(short_raw)
    _one_line(exc)


def test_pipeline_without_positions_skips_the_spatial_stages(short_raw):
    """The stages that need positions refuse such input when called alone (above); the
    pipeline runs the others and says, per skipped stage, why."""
    short_raw.set_montage(None)
    _, findings = run_stages(short_raw)
    for name in ("bad_channels", "interpolate", "ica"):
        assert "no EEG channel has a position" in findings[name]["skipped"], findings[name]
    assert findings["bad_channels"]["bad_channels"] == []
    for name in ("filter", "resample", "line_noise", "asr"):
        assert "skipped" not in findings[name], (name, findings[name])


OUT_OF_RANGE = [
    (lambda r: filter_raw(r, l_freq=-1.0), r"filter\.l_freq=-1\.0"),
    (lambda r: filter_raw(r, h_freq=600.0), r"filter\.h_freq=600\.0"),
    (lambda r: filter_raw(r, l_freq=40.0, h_freq=30.0), r"filter\.h_freq=30\.0"),
    (lambda r: resample_raw(r, sfreq=0.0), r"resample\.sfreq=0\.0"),
    (lambda r: resample_raw(r, sfreq=2000.0), r"resample\.sfreq=2000\.0"),
    (lambda r: remove_line_noise(r, freqs=[700.0]), r"line_noise\.freqs=700\.0"),
    (lambda r: remove_line_noise(r, harmonics=0), r"line_noise\.harmonics=0"),
    (lambda r: remove_line_noise(r, method="cleanline"), r"line_noise\.method='cleanline'"),
    (lambda r: remove_line_noise(r, p_value=1.5), r"line_noise\.p_value=1\.5"),
    (lambda r: find_bad_channels(r, correlation=1.5), r"bad_channels\.correlation=1\.5"),
    (lambda r: find_bad_channels(r, deviation_sd=-1.0), r"bad_channels\.deviation_sd=-1\.0"),
    (lambda r: find_bad_channels(r, flatline_s=0.0), r"bad_channels\.flatline_s=0\.0"),
    (lambda r: find_bad_channels(r, correlation_band_hz=[50, 10]), r"correlation_band_hz"),
    (lambda r: repair_bursts_asr(r, cutoff=0.0), r"asr\.cutoff=0\.0"),
    (lambda r: repair_bursts_asr(r, window_s=0.01), r"asr\.window_s=0\.01"),
    (lambda r: repair_bursts_asr(r, method="bayes"), r"asr\.method='bayes'"),
    (lambda r: fit_ica(r, n_components=1), r"ica\.n_components=1"),
    (lambda r: fit_ica(r, decim=0), r"ica\.decim=0"),
    (lambda r: fit_ica(r, n_components=1.5), r"ica\.n_components=1\.5"),
    (lambda r: fit_ica(r, samples_per_component2=0.5), r"ica\.samples_per_component2=0\.5"),
    (lambda r: fit_ica(r, method="amica"), r"ica\.method='amica'"),
    (lambda r: run_stages(r, {"filter": {"nope": 1}}), r"unknown setting \[filter\] nope"),
    (lambda r: run_stages(r, {"filtre": {}}), r"unknown section \[filtre\]"),
    (lambda r: run_stages(r, {"asr": {"cutoff": -5.0}}), r"asr\.cutoff=-5\.0"),
]


@pytest.mark.parametrize(("call", "match"), OUT_OF_RANGE, ids=[m for _, m in OUT_OF_RANGE])
def test_out_of_range_parameters_are_refused(short_raw, call, match):
    with pytest.raises(ValueError, match=match) as exc:
        call(short_raw)
    _one_line(exc)


def _labels(*rows):
    """ICLabel findings for made-up components: each row is (brain, muscle, eye, other)."""
    from analysis.preprocess.ica import ICLABEL_CLASSES

    components = []
    for k, (brain, muscle, eye, other) in enumerate(rows):
        probs = dict.fromkeys(ICLABEL_CLASSES, 0.0)
        probs.update({"brain": brain, "muscle artifact": muscle, "eye blink": eye, "other": other})
        label = max(probs, key=probs.get)
        components.append({"component": k, "label": label, "probability": probs[label],
                           "brain_probability": brain, "probabilities": probs})  # fmt: skip
    return {"components": components}


def test_removal_rules_flag_what_they_say():
    """The artifact rule (default) removes a component only when an artifact class reaches
    0.8; ``keep_classes`` decides what counts as artifact; the study's rule removes brain
    probability < 0.5 or residual variance > 0.15; each removed component names its rule."""
    labels = _labels(
        (0.02, 0.00, 0.97, 0.01),  # 0 blink
        (0.10, 0.85, 0.00, 0.05),  # 1 muscle
        (0.34, 0.01, 0.00, 0.65),  # 2 dipolar source ICLabel calls "other" (the simulated P3)
        (0.40, 0.25, 0.05, 0.30),  # 3 spread over classes
        (0.95, 0.00, 0.00, 0.05),  # 4 brain, but not dipolar
        (0.15, 0.75, 0.00, 0.10),  # 5 muscle below 0.8
    )
    dipoles = {"residual_variance": [0.05, 0.2, 0.01, 0.01, 0.35, 0.01]}
    exclude, removed = select_components(labels)
    assert exclude == [0, 1]
    assert [c["flagged_by"] for c in removed] == [["iclabel_artifact"]] * 2
    assert "eye blink 0.97 >= 0.8" in removed[0]["reasons"][0]
    assert removed[0]["residual_variance"] is None
    assert select_components(labels, artifact_threshold=0.7)[0] == [0, 1, 5]
    assert select_components(labels, keep_classes=["brain"], artifact_threshold=0.6)[0] == [
        0, 1, 2, 5,
    ]  # fmt: skip
    assert select_components(labels, keep_classes=["brain", "other", "muscle artifact"])[0] == [0]
    exclude, removed = select_components(labels, dipoles, rule="brain")
    assert exclude == [0, 1, 2, 3, 4, 5]
    by = {c["component"]: c["flagged_by"] for c in removed}
    assert by[0] == ["iclabel_brain"] and by[1] == ["iclabel_brain", "dipole_rv"]
    assert by[4] == ["dipole_rv"] and "(study's rule)" in removed[4]["reasons"][0]
    eog = {"eog_channels": ["VEOG"], "eog_components": [4], "eog_scores": {4: 0.93}}
    exclude, removed = select_components(labels, None, eog)
    assert exclude == [0, 1, 4] and removed[2]["flagged_by"] == ["eog"]


def test_the_studys_rule_fits_dipoles_and_removes_by_them(short_raw):
    """``ica.rule = "brain"`` (the study's EEGLAB rule) fits a dipole per component and removes
    exactly the components with brain probability < 0.5 or residual variance > 0.15."""
    from analysis.preprocess.ica import ica_stage

    params = {**DEFAULTS["ica"], "rule": "brain", "n_components": 8}
    _, found = ica_stage(short_raw.crop(0.0, 12.0), params)
    assert found["dipoles_fitted"] and found["rule"] == "brain", found["rule_text"]
    rv = [c["residual_variance"] for c in found["components"]]
    assert len(rv) == found["n_components"] and all(0.0 <= v <= 1.0 for v in rv)
    expected = [
        c["component"]
        for c in found["components"]
        if c["brain_probability"] < 0.5 or c["residual_variance"] > 0.15
    ]
    assert found["excluded"] == expected, found["removed"]
    for comp in found["removed"]:
        assert set(comp["flagged_by"]) <= {"iclabel_brain", "dipole_rv"} and comp["flagged_by"]
        assert all("(study's rule)" in r for r in comp["reasons"]), comp


def test_component_thresholds_out_of_range_are_refused(short_raw):
    import mne

    labels = _labels((0.9, 0.0, 0.0, 0.1))
    for kwargs, match in (
        ({"brain_threshold": 2.0}, r"ica\.brain_threshold=2\.0"),
        ({"rv_threshold": 0.0}, r"ica\.rv_threshold=0\.0"),
        ({"artifact_threshold": 0.0}, r"ica\.artifact_threshold=0\.0"),
        ({"rule": "amica"}, r"ica\.rule='amica'"),
        ({"keep_classes": ["brains"]}, r"ica\.keep_classes='brains'"),
        ({"keep_classes": "brain"}, r"ica\.keep_classes='brain'"),
        ({"rule": "brain"}, r"ica\.rule='brain' needs the dipoles"),
    ):
        with pytest.raises(ValueError, match=match) as exc:
            select_components(labels, **kwargs)
        _one_line(exc)
    ica = mne.preprocessing.ICA(n_components=5)
    with pytest.raises(ValueError, match=r"not fitted") as exc:
        fit_component_dipoles(short_raw, ica)
    _one_line(exc)
    with pytest.raises(ValueError, match=r"not fitted") as exc:
        label_components(short_raw, ica)
    _one_line(exc)
    with pytest.raises(ValueError, match=r"ica\.rule='amica'") as exc:
        run_stages(short_raw, {"ica": {"rule": "amica"}})
    _one_line(exc)
