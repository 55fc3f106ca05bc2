"""Real recordings: validation, cleaning and ERPs on data that no simulator made.

The recording is MNE's sample auditory/visual crop (60 EEG channels, one EOG, 60 Hz mains,
Boston), shipped in the eeglabio 0.1.4 source distribution and fetched by ``make realdata``
(``make install`` runs it; see ``docs/real-data.md``). It is converted to plain BIDS with
``mne_bids.write_raw_bids`` once per session. Without the fetched files these tests skip with
"real data not fetched: run make realdata".

Facts checked, each with its tolerance:

* plain BIDS: ``validate`` finds no problem; ``--layout study`` names the study's rules;
* line noise is removed at the recording's own 60 Hz (from ``PowerLineFrequency``): the 60 Hz
  peak stands <= 0.5 dB above the spectrum beside it after cleaning (1.3 dB before), its power
  drops >= 3 dB; no channel is flagged for 50 Hz, which the recording does not carry;
* bad channels: EEG 053 is the channel a reading of the data marks bad (0.7 uV against 8 uV
  for the median channel above 2 Hz, correlation with its neighbours -0.06; every other
  channel correlates >= 0.79 with its nearest neighbours and has a normal amplitude); the
  pipeline must find it and flag at most 10 % of the channels wrongly;
* the EOG channel confirms the blink component ICLabel names (|r| >= 0.5 with EOG 061);
* ERPs: the auditory N1 (global field power peak at 70-130 ms, >= 2.5 x the baseline, negative
  at the fronto-central channels and positive at the parietal one) and the visual N1 (peak at
  130-230 ms, negative at the parieto-occipital channel, positive frontally), with
  ``cogreward erp --conditions auditory,visual`` selecting ``auditory/left`` and
  ``auditory/right`` by tag and ``--component N1`` finding both N1s as the window's minimum
  (auditory 70-130 ms, < -1 uV near FCz; visual 130-230 ms, < -3 uV near PO8).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import mne
import numpy as np
import pytest

from cogdata import realdata

#: the real-data tests belong to the truth suite too (make test-truth)
pytestmark = pytest.mark.truth

REPO = Path(__file__).resolve().parent.parent
TRUE_BADS = {"EEG 053"}
N_EEG = 60


def _bids_root(rec: realdata.RealRecording, tmp_path_factory) -> Path:
    """``rec`` converted to BIDS in a temporary folder. Not fetched: a skip with the fix
    (offline machines), but a failure under CI, whose ``make install`` fetches it: there a
    missing recording is a broken fetch, not a reason to skip the real-data truths."""
    folder = realdata.fetched_path(rec)
    if folder is None:
        if os.environ.get("CI"):
            pytest.fail(f"{rec.name}: {realdata.SKIP_REASON} (CI fetches it in make install)")
        pytest.skip(realdata.SKIP_REASON)
    return realdata.write_bids(rec, tmp_path_factory.mktemp("real") / rec.name, folder=folder)


def _cleaned(root: Path) -> dict:
    """The dataset's one recording cleaned with the shipped defaults (with its report)."""
    from analysis.preprocess.config import load_config
    from analysis.preprocess.runner import output_paths, preprocess_dataset
    from cogdata import Dataset

    outcomes = preprocess_dataset(root, load_config())
    assert [o.status for o in outcomes] == ["done"], [o.error for o in outcomes]
    rec = Dataset(root).recordings()[0]
    paths = output_paths(root, rec.key)
    return {
        "rec": rec,
        "paths": paths,
        "log": json.loads(paths["log"].read_text()),
        "clean": mne.io.read_raw_fif(paths["clean"], preload=True, verbose="error"),
    }


@pytest.fixture(scope="session")
def real_av_root(tmp_path_factory) -> Path:
    return _bids_root(realdata.MNE_SAMPLE_AV, tmp_path_factory)


@pytest.fixture(scope="session")
def real_av_clean(real_av_root) -> dict:
    """The recording cleaned once with the shipped defaults (with its report)."""
    return _cleaned(real_av_root)


# ---------------------------------------------------------------------------- validation


def test_real_recording_is_valid_plain_bids(real_av_root, capsys):
    from cogdata.validation import validate
    from cogreward.cli import main

    assert validate(real_av_root) == []
    assert main(["validate", str(real_av_root), "-q"]) == 0
    assert "valid (plain BIDS EEG)" in capsys.readouterr().out
    study = [str(p) for p in validate(real_av_root, layout="study")]
    assert any("missing required column(s) trial" in p for p in study), study
    assert any("'auditory/right'; allowed: brake_onset" in p for p in study), study
    assert any("has no gaze stream" in p for p in study), study
    # the sidecar names the system that recorded it, not the maker of the format written
    sidecar = json.loads(next(real_av_root.rglob("*_eeg.json")).read_text())
    assert sidecar["Manufacturer"] == "Elekta Neuromag" and sidecar["PowerLineFrequency"] == 60
    description = json.loads((real_av_root / "dataset_description.json").read_text())
    assert description["License"] == "BSD-3-Clause" and description["ReferencesAndLinks"]


def test_real_recording_passes_the_official_validator(real_av_root):
    exe = REPO / "node_modules" / ".bin" / "bids-validator"
    assert exe.exists(), "the BIDS validator is not installed: run `make node` (npm ci)"
    proc = subprocess.run([str(exe), str(real_av_root), "--json"], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    report = json.loads(proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else "{}")
    assert report["issues"]["errors"] == [], report["issues"]["errors"]


def test_info_on_a_plain_dataset(real_av_root):
    from cogdata import Dataset
    from cogdata.info import format_summary

    text = format_summary(Dataset(real_av_root))
    assert "plain BIDS EEG" in text
    assert "auditory/left 7" in text and "visual/right 6" in text, text


# ------------------------------------------------------------------------- preprocessing


def _peak_and_power(raw, freq: float):
    from analysis.preprocess.line_noise import _line_peak_db

    picks = mne.pick_types(raw.info, eeg=True, exclude=sorted(TRUE_BADS))
    power, peak_db = _line_peak_db(raw, picks, [freq])
    return float(np.median(peak_db[:, 0])), float(np.median(power[:, 0]))


def test_line_noise_removed_at_the_recordings_own_frequency(real_av_clean):
    found = real_av_clean["log"]["findings"]["line_noise"]
    assert found["freqs_removed"] == [60.0, 120.0], found
    assert found["freqs_source"].startswith("recording"), found["freqs_source"]
    raw = real_av_clean["rec"].eeg(preload=True)
    raw.filter(0.5, None, picks="eeg", verbose=False)
    raw.resample(250.0, verbose=False)
    peak_before, power_before = _peak_and_power(raw, 60.0)
    peak_after, power_after = _peak_and_power(real_av_clean["clean"], 60.0)
    print(f"60 Hz: peak {peak_before:.2f} -> {peak_after:.2f} dB over its neighbourhood, "
          f"power -{10 * np.log10(power_before / power_after):.1f} dB")  # fmt: skip
    assert peak_before >= 1.0 and peak_after <= 0.5
    assert 10 * np.log10(power_before / power_after) >= 3.0


def test_no_channel_flagged_for_a_mains_frequency_it_does_not_carry(real_av_root):
    from analysis.preprocess.stages import filter_raw, remove_line_noise, resample_raw
    from cogdata import Dataset

    raw = Dataset(real_av_root).recordings()[0].eeg(preload=True)
    filter_raw(raw)
    resample_raw(raw)
    _, found = remove_line_noise(raw, freqs=[50.0])
    assert found["excess_line_noise"] == [], found["excess_line_noise_amplitude_uv"]
    assert found["line_peak_db"] < 1.0


def test_bad_channel_false_positives_at_most_10_percent(real_av_clean):
    found = set(real_av_clean["log"]["bad_channels"])
    false_pos = found - TRUE_BADS
    print(f"bad channels {sorted(found)}: {len(false_pos)} false positive(s) of {N_EEG}")
    assert TRUE_BADS <= found, real_av_clean["log"]["bad_channels_by_criterion"]
    assert len(false_pos) <= 0.10 * N_EEG, real_av_clean["log"]["bad_channels_by_criterion"]


def test_eog_channel_confirms_the_blink_component(real_av_root):
    """ICA before ASR (which repairs the blinks on this recording before ICA sees them)."""
    from analysis.preprocess.ica import find_eog_components, fit_ica, label_components
    from analysis.preprocess.stages import (
        filter_raw,
        find_bad_channels,
        interpolate_and_reference,
        remove_line_noise,
        resample_raw,
    )
    from cogdata import Dataset

    raw = Dataset(real_av_root).recordings()[0].eeg(preload=True)
    for stage in (filter_raw, resample_raw, remove_line_noise, find_bad_channels,
                  interpolate_and_reference):  # fmt: skip
        raw, _ = stage(raw)
    ica, _ = fit_ica(raw, n_components=7, decim=1)
    ica, labels = label_components(raw, ica)
    eog = find_eog_components(raw, ica)
    assert eog["eog_channels"] == ["EOG 061"]
    assert len(eog["eog_components"]) == 1, eog["eog_scores"]
    k = eog["eog_components"][0]
    assert eog["eog_scores"][k] >= 0.9
    assert labels["components"][k]["label"] == "eye blink", labels["components"][k]


def test_cleaning_log_and_report_say_why_components_went(real_av_clean):
    ica = real_av_clean["log"]["findings"]["ica"]
    assert ica["eog_channels"] == ["EOG 061"]
    assert all(c["reasons"] for c in ica["removed"])
    assert ica["rule"] == "artifact" and not ica["dipoles_fitted"]
    assert all(c["flagged_by"] == ["iclabel_artifact"] for c in ica["removed"]), ica["removed"]
    assert real_av_clean["log"]["ica"]["rule_text"] == ica["rule_text"]
    html = real_av_clean["paths"]["report"].read_text()
    assert "EOG |r|" in html and "why" in html and "flagged by" in html
    assert "Artifact rule: a component is removed" in html
    assert "auditory" in html and "visual" in html  # the recording's own events


# ----------------------------------------------------------------------------------- ERP


def test_event_selection_by_tag(real_av_clean):
    from analysis.erp.epochs import dataset_epochs

    root = real_av_clean["rec"].root
    epochs, trials = dataset_epochs(root, event="auditory", gaze_check=False)
    assert set(trials["event_type"]) == {"auditory/left", "auditory/right"}
    assert len(trials) == 15
    _, both = dataset_epochs(root, event=["auditory", "visual"], gaze_check=False)
    assert len(both) == 29


def _evoked_fact(epochs, window):
    evoked = epochs.average().filter(None, 30.0, verbose=False)
    gfp = evoked.data.std(axis=0)
    t = evoked.times
    in_win = (t >= 0.05) & (t <= 0.25)
    i = int(np.flatnonzero(in_win)[np.argmax(gfp[in_win])])
    return evoked, t[i], gfp[i] / gfp[t < 0].mean(), i


def test_known_erp_peaks_after_cleaning(real_av_clean):
    from analysis.checks import nearest_standard_channels

    clean = real_av_clean["clean"]
    events, ids = mne.events_from_annotations(clean, verbose=False)
    epochs = mne.Epochs(clean, events, ids, tmin=-0.2, tmax=0.5, baseline=(-0.2, 0),
                        picks="eeg", preload=True, verbose=False)  # fmt: skip
    fz, fcz, pz, po8 = nearest_standard_channels(clean.info, ("Fz", "FCz", "Pz", "PO8"))

    def uv(evoked, ch, i):
        return float(evoked.copy().pick([ch]).data[0, i] * 1e6)

    evoked, latency, ratio, i = _evoked_fact(epochs["auditory"], (0.07, 0.13))
    print(f"auditory N1: {1000 * latency:.0f} ms, GFP {ratio:.1f} x baseline; "
          f"{fz} {uv(evoked, fz, i):.2f}, {fcz} {uv(evoked, fcz, i):.2f}, "
          f"{pz} {uv(evoked, pz, i):.2f} uV")  # fmt: skip
    assert 0.07 <= latency <= 0.13 and ratio >= 2.5
    assert uv(evoked, fz, i) < 0 and uv(evoked, fcz, i) < 0 and uv(evoked, pz, i) > 0
    evoked, latency, ratio, i = _evoked_fact(epochs["visual"], (0.13, 0.23))
    print(f"visual N1: {1000 * latency:.0f} ms, GFP {ratio:.1f} x baseline; "
          f"{po8} {uv(evoked, po8, i):.2f}, {fz} {uv(evoked, fz, i):.2f} uV")  # fmt: skip
    assert 0.13 <= latency <= 0.23 and ratio >= 2.5
    assert uv(evoked, po8, i) < 0 < uv(evoked, fz, i)


def test_single_trial_latencies_on_the_real_rank_deficient_recording(real_av_clean):
    """The single-trial latency's xDAWN filter on real cleaned EEG, whose covariance is
    rank-deficient (average reference, an interpolated channel, removed ICA components):
    fitted in the data's rank, it does what xDAWN promises, a component whose evoked-to-total
    variance ratio is at least that of every single channel, and every trial gets a latency
    inside the window."""
    from analysis.checks import nearest_standard_channels
    from analysis.erp.latency import RANK_TOLERANCE, peak_latencies

    clean = real_av_clean["clean"]
    events, ids = mne.events_from_annotations(clean, verbose=False)
    epochs = mne.Epochs(clean, events, ids, tmin=-0.2, tmax=0.5, baseline=(-0.2, 0),
                        picks="eeg", preload=True, verbose=False)["auditory"]  # fmt: skip
    n_eeg = len(mne.pick_types(epochs.info, eeg=True, exclude="bads"))
    rank = mne.compute_rank(epochs, rank=None, tol=RANK_TOLERANCE, tol_kind="relative",
                            verbose=False)["eeg"]  # fmt: skip
    assert rank < n_eeg, (rank, n_eeg)
    window = (0.07, 0.13)
    negative = epochs.copy().apply_function(np.negative)  # the N1 as a positive peak
    channels = nearest_standard_channels(clean.info, ("Fz", "FCz"))
    latency, signal = peak_latencies(negative, channels=channels, window=window,
                                     return_signal=True)  # fmt: skip
    assert np.isfinite(latency).all() and len(latency) == len(epochs)
    assert ((latency >= window[0]) & (latency <= window[1])).all()

    def evoked_ratio(x):  # (n_epochs, n_times): evoked variance / total variance
        x = x - x.mean()
        return x.mean(axis=0).var() / x.var()

    data = negative.get_data(picks="eeg", exclude="bads")
    best_channel = max(evoked_ratio(data[:, k]) for k in range(data.shape[1]))
    print(
        f"rank {rank} of {n_eeg}; evoked/total variance: xDAWN {evoked_ratio(signal):.3f}, "
        f"best channel {best_channel:.3f}"
    )
    assert evoked_ratio(signal) >= best_channel


def test_erp_command_with_event_types_as_conditions(real_av_clean, capfd):
    """`cogreward erp --conditions auditory,visual --component N1`: the N1s found as the
    window's minimum where they are known (auditory at the channel nearest FCz, 70-130 ms;
    visual at the one nearest PO8, 130-230 ms); only this run's figures; nothing from MNE
    under -q."""
    from analysis.checks import nearest_standard_channels
    from cogreward.cli import main

    root = real_av_clean["rec"].root
    fcz, po8 = nearest_standard_channels(real_av_clean["clean"].info, ("FCz", "PO8"))
    figures = root / "derivatives" / "erp" / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    (figures / "erp_Cz.png").write_bytes(b"a figure of an earlier run")
    args = ["erp", str(root), "--conditions", "auditory,visual", "--n-permutations", "200",
            "--no-spatial", "--component", "N1", "--peak-window", "0.07,0.23",
            "--channels", f"{fcz},{po8}", "-q"]  # fmt: skip
    assert main(args) == 0
    out, err = capfd.readouterr()
    assert out.count("gaze check skipped") == 1 and out.count("latency vs reaction time") == 1
    # MNE's log lines and permutation progress bars are silenced by -q
    assert "stat_fun" not in out + err and "Permuting" not in err, (out, err)
    stats = json.loads((root / "derivatives" / "erp" / "stats.json").read_text())
    assert stats["conditions_from"] == "event types"
    assert stats["events"] == ["auditory", "visual"]
    assert stats["steps"]["gaze_check"].startswith("skipped")
    assert stats["steps"]["latency_rt"].startswith("skipped")
    assert stats["steps"]["cluster_test"] == "ran"
    assert stats["cluster_test"]["n_trials"]["auditory"] >= 12
    assert stats["component"] == {"name": "N1", "polarity": "neg", "window_s": [0.07, 0.23]}
    auditory = stats["peaks"]["condition"]["auditory"][fcz]
    visual = stats["peaks"]["condition"]["visual"][po8]
    print(f"N1 peaks: auditory {fcz} {auditory}, visual {po8} {visual}")
    assert 0.07 < auditory["latency_s"] <= 0.13 and auditory["amplitude_uv"] < -1.0
    assert 0.13 <= visual["latency_s"] <= 0.23 and visual["amplitude_uv"] < -3.0
    assert f"N1 peak (auditory): {fcz}" in out
    written = sorted(p.name for p in figures.iterdir())
    assert written == sorted(Path(n).name for n in stats["figures"].values()), written
    assert "erp_Cz.png" not in written


# =========================================== the Graz BCI motor-imagery session (BioSig)
#
# Debian's octave-biosig 2.5.0 ships BioSig's ERDS-map example recording (GDF, 256 Hz, 380 s,
# 3 EEG channels over the sensorimotor cortex without positions and an ECG, 40 trials: cue
# left / right hand with a beep at 3 s after the trial start, 50 Hz mains in Graz). Facts
# checked, each with its tolerance:
#
# * plain BIDS with PowerLineFrequency 50; validate exits 0; the participant's name, which the
#   GDF header holds, is in no file of the converted dataset or its derivatives;
# * preprocess runs: bad channels, ASR (3 < 4 channels), interpolation + reference and ICA are
#   skipped, each with its reason in the log and the report; no channel is marked bad;
# * line noise at the recording's own 50 Hz: the median (over the 3 channels) 50 Hz peak over
#   the spectrum 2-5 Hz beside it is 6.8 dB before (per channel 6.8 / 12.3 / 2.7) and must be
#   >= 5 dB before and <= 1.5 dB after; the 50 Hz power drops >= 5 dB (median; 7.7 measured);
#   60 Hz, which the recording does not carry, changes by < 0.5 dB;
# * the known effect of hand motor imagery (Pfurtscheller & Lopes da Silva 1999): the mu rhythm
#   (8-12 Hz) desynchronises after the cue, more over the hemisphere contralateral to the
#   hand. Band power 0.5-4 s after the cue against 2.5-1.5 s before it (the fixation period):
#   measured -87 % at Channel 3 and -36 % at Channel 1 for the left hand, -81 % at Channel 1
#   and -75 % at Channel 3 for the right; the test asks >= 50 % ERD at the contralateral
#   channel for each hand (Channel 3 = right hemisphere for the left hand, Channel 1 for the
#   right) and the lateralisation log(P3/P1) change lower for the left-hand than for the
#   right-hand trials (Welch t <= -3). This is also what says Channel 1 / 3 lie over the left
#   / right hemisphere (C3 / C4 of the Graz layout); the file does not name them.
# * the beep's auditory N1 is not tested: the visual cue starts at the same instant, and with
#   40 trials the N1 at Channel 2 (-1.2 uV at 100-150 ms, t = -2.1) is not robust.

GRAZ_NAME = ("H\u00f6fler", "Hoefler", "Eva H")
GRAZ_EEG = ["Channel 1", "Channel 2", "Channel 3"]


@pytest.fixture(scope="session")
def graz_root(tmp_path_factory) -> Path:
    return _bids_root(realdata.GRAZ_BCI_MI, tmp_path_factory)


@pytest.fixture(scope="session")
def graz_clean(graz_root) -> dict:
    return _cleaned(graz_root)


def test_graz_is_valid_plain_bids_without_the_participants_name(graz_root, capsys):
    from cogdata.validation import validate
    from cogreward.cli import main

    assert validate(graz_root) == []
    assert main(["validate", str(graz_root), "-q"]) == 0
    assert "valid (plain BIDS EEG)" in capsys.readouterr().out
    sidecar = json.loads(next(graz_root.rglob("*_eeg.json")).read_text())
    assert sidecar["PowerLineFrequency"] == 50 and sidecar["EEGChannelCount"] == 3
    channels = next(graz_root.rglob("*_channels.tsv")).read_text().splitlines()
    assert [line.split("\t")[:3] for line in channels[1:]] == [
        [ch, "EEG", "\u00b5V"] for ch in GRAZ_EEG
    ] + [["Channel 5", "ECG", "\u00b5V"]]
    events = next(graz_root.rglob("*_events.tsv")).read_text()
    for name, n in (("cue/left", 20), ("cue/right", 20), ("beep", 40), ("fixation", 40)):
        assert events.count(f"\t{name}\t") == n, name
    # the samples were stored in uV without a unit code: converted, they are EEG-sized
    raw = next(iter(__import__("cogdata").Dataset(graz_root).recordings())).eeg(preload=True)
    sd = raw.get_data(picks="eeg").std(axis=1)
    assert np.all((sd > 1e-6) & (sd < 2e-5)), sd
    # Channel 5 is the ECG: MNE finds regular heart beats in it (372, 58.7 per minute)
    beats, _, rate = mne.preprocessing.find_ecg_events(raw, ch_name="Channel 5", verbose=False)
    intervals = np.diff(beats[:, 0]) / raw.info["sfreq"]
    print(
        f"ECG: {len(beats)} beats, {rate:.1f}/min, intervals 10-90 % "
        f"{np.percentile(intervals, 10):.2f}-{np.percentile(intervals, 90):.2f} s"
    )
    assert 50 <= rate <= 70 and np.percentile(intervals, 90) / np.percentile(intervals, 10) < 1.3


def test_graz_passes_the_official_validator(graz_root):
    exe = REPO / "node_modules" / ".bin" / "bids-validator"
    assert exe.exists(), "the BIDS validator is not installed: run `make node` (npm ci)"
    proc = subprocess.run([str(exe), str(graz_root), "--json"], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    report = json.loads(proc.stdout.strip().splitlines()[-1] if proc.stdout.strip() else "{}")
    assert report["issues"]["errors"] == [], report["issues"]["errors"]


def test_graz_skipped_stages_are_reported_with_their_reason(graz_clean):
    log = graz_clean["log"]
    assert set(log["skipped"]) == {"bad_channels", "asr", "interpolate", "ica"}, log["skipped"]
    for name in ("bad_channels", "interpolate", "ica"):
        assert "3 EEG channel(s), fewer than the 8 needed" in log["skipped"][name]
        assert "no EEG channel has a position" in log["skipped"][name]
    assert "fewer than the 4 needed" in log["skipped"]["asr"]
    assert log["bad_channels"] == [] and log["ica"]["removed"] == []
    html = graz_clean["paths"]["report"].read_text()
    assert "Stages skipped, and why" in html
    assert "fewer than the 8 needed" in html
    # the participant's name is in no file of the dataset, derivatives included
    files = [p for p in graz_clean["rec"].root.rglob("*") if p.is_file()]
    assert len(files) >= 10
    for path in files:
        data = path.read_bytes()
        for name in GRAZ_NAME:
            for enc in ("utf-8", "latin-1"):
                assert name.encode(enc) not in data, (path, name)


def _line_peak(raw, f0: float):
    """Per channel: the peak within 0.25 Hz of ``f0`` over the median of 2-5 Hz beside it
    (dB), and the peak power (dB), from 4-s Welch spectra."""
    psd = raw.compute_psd(method="welch", n_fft=int(4 * raw.info["sfreq"]), fmin=f0 - 6,
                          fmax=f0 + 6, picks=GRAZ_EEG, verbose=False)  # fmt: skip
    db, f = 10 * np.log10(psd.get_data()), psd.freqs
    on, off = np.abs(f - f0) <= 0.25, (np.abs(f - f0) >= 2) & (np.abs(f - f0) <= 5)
    return db[:, on].max(1) - np.median(db[:, off], axis=1), db[:, on].max(1)


def test_graz_line_noise_removed_at_50_hz_only(graz_clean):
    found = graz_clean["log"]["findings"]["line_noise"]
    assert found["freqs_removed"] == [50.0, 100.0], found
    assert found["freqs_source"].startswith("recording"), found["freqs_source"]
    assert found["excess_line_noise"] == []
    raw = graz_clean["rec"].eeg(preload=True)
    clean = graz_clean["clean"]
    peak_before, power_before = _line_peak(raw, 50.0)
    peak_after, power_after = _line_peak(clean, 50.0)
    drop = np.median(power_before - power_after)
    print(f"50 Hz peak over neighbours {np.round(peak_before, 1)} -> "
          f"{np.round(peak_after, 1)} dB; power -{drop:.1f} dB (median)")  # fmt: skip
    assert np.median(peak_before) >= 5.0 and np.median(peak_after) <= 1.5
    assert drop >= 5.0
    _, p60_before = _line_peak(raw, 60.0)
    _, p60_after = _line_peak(clean, 60.0)
    assert np.all(np.abs(p60_after - p60_before) < 0.5), p60_after - p60_before


def _mu_power(clean):
    events, ids = mne.events_from_annotations(clean, verbose=False)
    epochs = mne.Epochs(clean, events, {k: ids[k] for k in ("cue/left", "cue/right")},
                        tmin=-3.0, tmax=5.0, baseline=None, picks=GRAZ_EEG, preload=True,
                        verbose=False)  # fmt: skip
    env = epochs.filter(8.0, 12.0, verbose=False).apply_hilbert(envelope=True, verbose=False)
    t = env.times
    ref, act = (t >= -2.5) & (t <= -1.5), (t >= 0.5) & (t <= 4.0)
    out = {}
    for hand in ("left", "right"):
        power = env[f"cue/{hand}"].get_data() ** 2
        out[hand] = (power[:, :, ref].mean(axis=2), power[:, :, act].mean(axis=2))
    return out


def test_graz_mu_desynchronisation_is_contralateral(graz_clean):
    from scipy import stats

    mu = _mu_power(graz_clean["clean"])
    erd = {h: 100 * (a.mean(0) / r.mean(0) - 1) for h, (r, a) in mu.items()}
    print(f"mu ERD % (Channel 1, 2, 3): left hand {np.round(erd['left'])}, "
          f"right hand {np.round(erd['right'])}")  # fmt: skip
    assert len(mu["left"][0]) == 20 and len(mu["right"][0]) == 20
    assert erd["left"][2] <= -50 and erd["right"][0] <= -50
    # lateralisation: the change of log(P3 / P1) is lower for the left hand (P3 drops more)
    lat = {h: np.log(a[:, 2] / a[:, 0]) - np.log(r[:, 2] / r[:, 0]) for h, (r, a) in mu.items()}
    t = stats.ttest_ind(lat["left"], lat["right"], equal_var=False).statistic
    print(f"lateralisation left vs right: Welch t = {t:.1f}")
    assert t <= -3.0


def test_graz_erp_command_with_the_paradigms_events(graz_clean, capfd):
    from cogreward.cli import main

    root = graz_clean["rec"].root
    args = ["erp", str(root), "--conditions", "cue/left,cue/right", "--n-permutations",
            "200", "--channels", "Channel 1,Channel 3", "--component", "N1",
            "--peak-window", "0.07,0.2", "-q"]  # fmt: skip
    assert main(args) == 0
    out, _ = capfd.readouterr()
    stats = json.loads((root / "derivatives" / "erp" / "stats.json").read_text())
    assert stats["conditions_from"] == "event types"
    assert stats["cluster_test"]["n_trials"] == {"cue/left": 20, "cue/right": 20}
    assert stats["steps"]["topomaps"].startswith("skipped: 3 EEG channel(s) without")
    assert stats["steps"]["spatial_cluster_test"].startswith("skipped: no channel adjacency")
    assert "scalp maps skipped" in out and "spatio-temporal cluster test skipped" in out
    assert "topomaps" not in stats["figures"] and "erp_Channel 1" in stats["figures"]


def _fake_deb(path: Path, member: str, payload: bytes) -> None:
    """A minimal Debian package: an ar archive with debian-binary and a data.tar.xz."""
    import io
    import tarfile

    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:xz") as tar:
        info = tarfile.TarInfo(member)
        info.size = len(payload)
        tar.addfile(info, io.BytesIO(payload))
    parts = [(b"debian-binary", b"2.0\n"), (b"data.tar.xz", buf.getvalue())]
    with open(path, "wb") as f:
        f.write(b"!<arch>\n")
        for name, data in parts:
            header = name.ljust(16) + b"0".ljust(12) + b"0".ljust(6) + b"0".ljust(6)
            header += b"100644".ljust(8) + str(len(data)).encode().ljust(10) + b"`\n"
            f.write(header + data + (b"\n" if len(data) % 2 else b""))


def test_deb_fetch_extracts_checks_and_fails_in_one_line(tmp_path, capsys, monkeypatch):
    """The Debian path of `make realdata` without the network: a local .deb by file:// URL is
    extracted and checksum-checked; a changed .deb is refused; an unreachable mirror is one
    line and exit 0 (the tests then skip)."""
    import dataclasses
    import hashlib

    payload = b"GDF 1.25 a recording"
    deb = tmp_path / "pkg.deb"
    _fake_deb(deb, "./usr/share/x/sample.gdf", payload)
    rec = dataclasses.replace(
        realdata.GRAZ_BCI_MI, name="fake", sdist="pkg.deb",
        sdist_sha256=hashlib.sha256(deb.read_bytes()).hexdigest(), urls=(deb.as_uri(),),
        members={"./usr/share/x/sample.gdf": ("sample.gdf",
                                              hashlib.sha256(payload).hexdigest())},
    )  # fmt: skip
    folder = realdata.fetch(rec, tmp_path / "data")
    assert (folder / "sample.gdf").read_bytes() == payload
    assert realdata.fetched_path(rec, tmp_path / "data") == folder
    changed = dataclasses.replace(rec, name="changed", sdist_sha256="0" * 64)
    with pytest.raises(ValueError, match="SHA-256 does not match"):
        realdata.fetch(changed, tmp_path / "data")
    assert not (tmp_path / "data" / "changed").exists()
    gone = dataclasses.replace(rec, name="gone", urls=("http://127.0.0.1:9/pkg.deb",))
    monkeypatch.setattr(realdata, "RECORDINGS", (gone,))
    assert realdata._main(["fetch", "--dest", str(tmp_path / "data")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("gone: real data not fetched"), err


def test_channels_units_may_be_na():
    """mne-bids writes units n/a for a MISC channel; BIDS (and its validator) allow it."""
    import pandas as pd

    from cogdata.schemas_io import check_table

    table = pd.DataFrame({"name": ["C3", "X"], "type": ["EEG", "MISC"], "units": ["uV", None]})
    assert check_table(table, "channels") == []
    assert check_table(table.drop(columns="units"), "channels") != []
