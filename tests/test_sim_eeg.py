"""Truths of the EEG simulator: what it injects is what the data contain.

Exact checks compare two recordings drawn from the same generator state that differ in one input
(the simulator gives every component its own random stream, so the difference is exactly the
injected component). Statistical checks state their tolerance next to the assertion.
"""

from __future__ import annotations

import dataclasses

import mne
import numpy as np
import pandas as pd
import pytest
import scipy.signal
import scipy.stats

from cogdata.layout import EEG_CHANNELS, EEG_SFREQ, LINE_FREQ
from cogdata.simulate.eeg import (
    ARTIFACT_TYPES,
    BAD_CHANNEL_KINDS,
    MUSCLE_CHANNELS,
    PROTECTED_CHANNELS,
    EEGParams,
    EEGResult,
    SubjectEEG,
    background_topographies,
    draw_subject,
    make_info,
    simulate_eeg,
)

IDX = {name: i for i, name in enumerate(EEG_CHANNELS)}
SFREQ = EEG_SFREQ
CENTRO_PARIETAL = ("Cz", "C1", "C2", "CPz", "CP1", "CP2", "Pz", "P1", "P2")
UV = 1e-6


# --------------------------------------------------------------------------- event tables


def brake_events(
    rng: np.random.Generator,
    duration_s: float,
    n_trials: int = 40,
    amplitude_uv: tuple[float, float] = (8.0, 12.0),
    latency_s: tuple[float, float] = (0.33, 0.47),
) -> pd.DataFrame:
    """Brake trials spread evenly over the recording (at least 1 s from either end)."""
    spacing = (duration_s - 2.0) / n_trials
    onsets = 1.0 + spacing * np.arange(n_trials) + rng.uniform(0.0, 0.3 * spacing, n_trials)
    return pd.DataFrame(
        {
            "onset_s": onsets,
            "p3_amplitude_uv": rng.uniform(*amplitude_uv, n_trials),
            "p3_latency_s": rng.uniform(*latency_s, n_trials),
        }
    )


def blink_table(
    rng: np.random.Generator, duration_s: float, mean_gap_s: float = 4.0
) -> pd.DataFrame:
    """Blinks of 150-300 ms, at least 0.5 s apart (mean gap ``mean_gap_s``)."""
    onsets = np.cumsum(0.5 + rng.exponential(mean_gap_s - 0.5, int(duration_s)))
    onsets = onsets[onsets < duration_s - 1.0]
    return pd.DataFrame({"onset_s": onsets, "duration_s": rng.uniform(0.15, 0.3, onsets.size)})


def saccade_table(
    rng: np.random.Generator, duration_s: float, gaze_sd_deg: float = 1.5
) -> pd.DataFrame:
    """Saccades between fixations scattered around the lead vehicle (sd ``gaze_sd_deg``).

    As in ``cogdata.scene.gaze``, ``dx_deg`` points right and ``dy_deg`` down.
    """
    onsets = np.cumsum(rng.exponential(1.0, int(2 * duration_s))) + 0.5
    onsets = onsets[onsets < duration_s - 1.0]
    gaze = rng.normal(0.0, gaze_sd_deg, (onsets.size + 1, 2))
    gaze[0] = 0.0
    step = np.diff(gaze, axis=0)
    return pd.DataFrame(
        {
            "onset_s": onsets,
            "duration_s": rng.uniform(0.03, 0.06, onsets.size),
            "dx_deg": step[:, 0],
            "dy_deg": step[:, 1],
        }
    )


def pz_average(result: EEGResult, onsets_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plain average of raw Pz epochs (-0.2 to 0.8 s), baseline-corrected on -0.2..0 s (uV)."""
    pz = result.data[IDX["Pz"]] / UV
    pre, post = int(0.2 * result.sfreq), int(0.8 * result.sfreq)
    starts = np.round(onsets_s * result.sfreq).astype(int) - pre
    epochs = np.stack([pz[s : s + pre + post] for s in starts])
    epochs -= epochs[:, :pre].mean(axis=1, keepdims=True)
    times = np.arange(-pre, post) / result.sfreq
    return times, epochs.mean(axis=0)


def smooth_20ms(signal: np.ndarray, sfreq: float) -> np.ndarray:
    """20 ms moving average: removes 50 and 100 Hz exactly, leaves a 150 ms P3 nearly intact."""
    width = int(round(0.02 * sfreq))
    return np.convolve(signal, np.ones(width) / width, mode="same")


def rms_uv(result: EEGResult) -> np.ndarray:
    return result.data.std(axis=1) / UV


def good_channels(result: EEGResult) -> list[str]:
    return [c for c in EEG_CHANNELS if c not in result.bad_channels]


def nearest(name: str, k: int) -> list[str]:
    pos = np.array([ch["loc"][:3] for ch in make_info()["chs"]])
    dist = np.linalg.norm(pos - pos[IDX[name]], axis=1)
    return [EEG_CHANNELS[i] for i in np.argsort(dist)[1 : k + 1]]


def simulate(seed: int, subject: SubjectEEG, duration_s: float, **kwargs) -> EEGResult:
    args = {"erp_events": None, "blinks": None, "saccades": None}
    args.update(kwargs)
    return simulate_eeg(
        duration_s=duration_s, rng=np.random.default_rng(seed), subject=subject, **args
    )


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def subject() -> SubjectEEG:
    return draw_subject(np.random.default_rng(7))


@pytest.fixture(scope="module")
def recording(subject):
    """120 s, 40 brake trials of 8-12 uV, blinks every ~4 s, saccades about once a second."""
    rng = np.random.default_rng(11)
    duration = 120.0
    events = brake_events(rng, duration)
    blinks = blink_table(rng, duration)
    saccades = saccade_table(rng, duration)
    result = simulate_eeg(
        duration_s=duration,
        erp_events=events,
        blinks=blinks,
        saccades=saccades,
        rng=rng,
        subject=subject,
    )
    return result, events, blinks, saccades


# --------------------------------------------------------------------------- info, units


def test_make_info_has_cap_with_montage():
    info = make_info(500.0)
    assert info["ch_names"] == list(EEG_CHANNELS)
    assert info["sfreq"] == 500.0
    pos = np.array([ch["loc"][:3] for ch in info["chs"]])
    assert np.all(np.isfinite(pos)) and np.all(np.linalg.norm(pos, axis=1) > 0.05)
    assert info.get_montage() is not None
    assert pos[IDX["Fp1"], 1] > pos[IDX["Oz"], 1]  # head coordinates: +y is anterior


def test_units_shape_and_level(recording):
    result, *_ = recording
    assert result.data.dtype == np.float64
    assert result.data.shape == (64, int(round(120.0 * SFREQ)))
    rms = rms_uv(result)
    good = [IDX[c] for c in good_channels(result)]
    # scalp EEG in volts: every good channel 5-50 uV RMS (the data are not in uV or mV)
    assert np.all((rms[good] > 5.0) & (rms[good] < 50.0)), dict(
        zip(EEG_CHANNELS, rms.round(1), strict=True)
    )
    raw = result.to_raw()
    assert isinstance(raw, mne.io.BaseRaw) and raw.info["bads"] == []


# --------------------------------------------------------------------------- P3


def test_p3_topography_centroparietal_with_unit_pz_gain():
    for seed in range(6):
        subject = draw_subject(np.random.default_rng(100 + seed))
        result = simulate(seed, subject, 2.0)
        topo = result.p3_topography
        assert topo[IDX["Pz"]] == 1.0  # exactly 1 uV at Pz per uV of P3
        assert EEG_CHANNELS[int(np.argmax(topo))] in CENTRO_PARIETAL
        assert abs(topo.sum()) < 1e-9  # average reference
        assert topo[IDX["Pz"]] > 2 * max(topo[IDX["Fz"]], topo[IDX["Oz"]], topo[IDX["T7"]])


def test_p3_injected_with_exact_pz_peak_and_topography(subject):
    rng = np.random.default_rng(5)
    events = brake_events(rng, 30.0, n_trials=10)
    zero = events.assign(p3_amplitude_uv=0.0)
    with_p3 = simulate(3, subject, 30.0, erp_events=events)
    without = simulate(3, subject, 30.0, erp_events=zero)
    p3 = (with_p3.data - without.data) / UV
    for onset, amp, lat in events[["onset_s", "p3_amplitude_uv", "p3_latency_s"]].itertuples(
        index=False
    ):
        window = slice(int(onset * SFREQ), int((onset + 1.0) * SFREQ))
        trace = p3[IDX["Pz"], window]
        # continuous peak = amplitude; the sampled peak is within 0.5 ms of it (< 1e-4 low)
        assert trace.max() == pytest.approx(amp, rel=1e-4)
        peak_time = (window.start + int(np.argmax(trace))) / SFREQ - onset
        assert peak_time == pytest.approx(lat, abs=0.6 / SFREQ)
        # every good channel is the Pz trace scaled by the topography (a noisy channel's extra
        # noise scales with its own RMS, which the P3 changes)
        good = [IDX[c] for c in good_channels(with_p3)]
        np.testing.assert_allclose(
            p3[good, window], np.outer(with_p3.p3_topography[good], trace), atol=1e-9
        )


def test_pz_average_peaks_at_p3_latency_and_amplitude(recording):
    result, events, *_ = recording
    times, average = pz_average(result, events["onset_s"].to_numpy())
    peak_latency = times[int(np.argmax(average))]
    assert 0.3 <= peak_latency <= 0.5
    smoothed = smooth_20ms(average, SFREQ)
    peak = smoothed[(times >= 0.2) & (times <= 0.6)].max()
    mean_amp = events["p3_amplitude_uv"].mean()
    # 40 trials at 8-12 uV with ~15 uV of noise per trial: within 30 % (over 40 simulated
    # recordings the ratio was 0.91 +- 0.11, range 0.75-1.19; latency jitter of +-70 ms smears
    # the average peak by ~18 %, the maximum of a noisy average lifts it by ~9 %)
    assert abs(peak - mean_amp) <= 0.3 * mean_amp, (peak, mean_amp)


def test_pz_average_amplitude_pooled_over_recordings():
    """Four recordings of 40 trials (160 in all): the average peak is within 20 % of the mean."""
    peaks, means = [], []
    for seed in range(4):
        rng = np.random.default_rng(200 + seed)
        subject = draw_subject(rng)
        events = brake_events(rng, 120.0)
        result = simulate_eeg(
            duration_s=120.0,
            erp_events=events,
            blinks=blink_table(rng, 120.0),
            saccades=saccade_table(rng, 120.0),
            rng=rng,
            subject=subject,
        )
        times, average = pz_average(result, events["onset_s"].to_numpy())
        assert 0.3 <= times[int(np.argmax(average))] <= 0.5
        smoothed = smooth_20ms(average, SFREQ)
        peaks.append(smoothed[(times >= 0.2) & (times <= 0.6)].max())
        means.append(events["p3_amplitude_uv"].mean())
    assert np.mean(peaks) == pytest.approx(np.mean(means), rel=0.2)


def test_larger_p3_in_gives_larger_average_out():
    window_means = {}
    for label, amplitude, seed in (("active", (11.0, 13.0), 31), ("passive", (3.0, 5.0), 32)):
        rng = np.random.default_rng(seed)
        subject = draw_subject(rng)
        events = brake_events(rng, 120.0, amplitude_uv=amplitude)
        result = simulate_eeg(
            duration_s=120.0,
            erp_events=events,
            blinks=blink_table(rng, 120.0),
            saccades=saccade_table(rng, 120.0),
            rng=rng,
            subject=subject,
        )
        times, average = pz_average(result, events["onset_s"].to_numpy())
        window_means[label] = average[(times >= 0.3) & (times <= 0.5)].mean()
    assert window_means["active"] > window_means["passive"] + 4.0, window_means


def test_visual_onset_rows_carry_only_the_n1(subject):
    events = pd.DataFrame(
        {
            "onset_s": [2.0, 5.0],
            "p3_amplitude_uv": [np.nan, 10.0],
            "p3_latency_s": [np.nan, 0.4],
            "trial_type": ["visual_onset", "brake_onset"],
        }
    )
    with_events = simulate(4, subject, 8.0, erp_events=events)
    without = simulate(4, subject, 8.0, erp_events=events.iloc[:0])
    diff = (with_events.data - without.data) / UV
    n1 = EEGParams().n1_amplitude_uv
    # visual onset at 2 s: N1 of exactly n1_amplitude_uv at Oz at 170 ms, nothing at 400 ms
    assert diff[IDX["Oz"], int(2.17 * SFREQ)] == pytest.approx(n1, rel=1e-6)
    assert abs(diff[IDX["Pz"], int(2.4 * SFREQ)]) < 1e-3
    # brake onset at 5 s: the P3 at Pz
    assert diff[IDX["Pz"], int(5.4 * SFREQ)] == pytest.approx(10.0, abs=1e-3)


# --------------------------------------------------------------------------- bad channels


def test_bad_channels_default_draw():
    subject = draw_subject(np.random.default_rng(1))
    counts = []
    for seed in range(12):
        result = simulate(seed, subject, 5.0)
        bad = result.bad_channels
        counts.append(len(bad))
        assert 1 <= len(bad) <= 3
        assert set(bad.values()) <= set(BAD_CHANNEL_KINDS)
        assert not set(bad) & set(PROTECTED_CHANNELS)
        rows = result.artifacts[result.artifacts["type"] == "bad_channel"]
        assert sorted(rows["channels"]) == sorted(bad)
        for copy, source in result.bridged_pairs.items():
            assert bad[copy] == "bridged"
            assert source not in bad and source not in PROTECTED_CHANNELS
    assert len(set(counts)) > 1  # the number is random


def _with_kind(kind: str, **overrides) -> EEGParams:
    return dataclasses.replace(
        EEGParams(), bad_channel_kinds=(kind,), n_bad_channels=(3, 3), **overrides
    )


def test_flat_channels_have_near_zero_variance(subject):
    result = simulate_eeg(
        duration_s=30.0,
        erp_events=None,
        blinks=None,
        saccades=None,
        rng=np.random.default_rng(8),
        subject=subject,
        params=_with_kind("flat"),
    )
    rms = rms_uv(result)
    good_median = np.median(rms[[IDX[c] for c in good_channels(result)]])
    assert len(result.bad_channels) == 3
    for name in result.bad_channels:
        assert rms[IDX[name]] < 0.2  # 0.1 uV of residual noise
        assert rms[IDX[name]] < 0.02 * good_median


@pytest.mark.parametrize("line_fraction", [0.0, 1.0], ids=["broadband", "line"])
def test_noisy_channels_much_louder_than_neighbours(subject, line_fraction):
    result = simulate_eeg(
        duration_s=30.0,
        erp_events=None,
        blinks=None,
        saccades=None,
        rng=np.random.default_rng(9),
        subject=subject,
        params=_with_kind("noisy", noisy_line_fraction=line_fraction),
    )
    variance = result.data.var(axis=1)
    kind = "noisy:line" if line_fraction else "noisy:broadband"
    assert result.artifacts["detail"].str.startswith(kind).sum() == 3
    for name in result.bad_channels:
        neighbours = [c for c in nearest(name, 6) if c not in result.bad_channels][:4]
        # 5-10x the channel's RMS: variance 25-100x
        assert variance[IDX[name]] > 15 * np.median(variance[[IDX[c] for c in neighbours]])


def test_bridged_channels_copy_a_neighbour(subject):
    result = simulate_eeg(
        duration_s=30.0,
        erp_events=None,
        blinks=None,
        saccades=None,
        rng=np.random.default_rng(10),
        subject=subject,
        params=_with_kind("bridged"),
    )
    assert set(result.bridged_pairs) == set(result.bad_channels)
    for copy, source in result.bridged_pairs.items():
        assert source in nearest(copy, 6)
        corr = np.corrcoef(result.data[IDX[copy]], result.data[IDX[source]])[0, 1]
        assert corr > 0.99
        # the channels are not identical (tiny independent noise)
        assert np.any(result.data[IDX[copy]] != result.data[IDX[source]])


# --------------------------------------------------------------------------- line noise


def test_line_noise_peak_stands_out(recording):
    result, *_ = recording
    freqs, psd = scipy.signal.welch(result.data, fs=SFREQ, nperseg=int(4 * SFREQ), axis=1)
    good = [IDX[c] for c in good_channels(result)]

    def prominence(f0: float) -> np.ndarray:
        at = np.argmin(np.abs(freqs - f0))
        flank = (np.abs(freqs - f0) > 2.0) & (np.abs(freqs - f0) < 10.0)
        return psd[good, at] / np.median(psd[good][:, flank], axis=1)

    # 5-20 uV of line noise on every channel; muscle bursts raise the flanks of a few
    assert np.all(prominence(LINE_FREQ) > 50.0)
    assert np.median(prominence(LINE_FREQ)) > 300.0
    assert np.median(prominence(2 * LINE_FREQ)) > 10.0
    # amplitude of the fundamental by projection: the truth within 20 % (slow 15 % modulation)
    t = np.arange(result.data.shape[1]) / SFREQ
    basis = np.exp(-2j * np.pi * LINE_FREQ * t)
    amplitude = 2 * np.abs(result.data[good] @ basis) / t.size / UV
    np.testing.assert_allclose(amplitude, result.line_amplitude_uv[good], rtol=0.2)


# --------------------------------------------------------------------------- ocular artifacts


def test_blinks_at_fp1_exactly_at_given_times(subject):
    rng = np.random.default_rng(12)
    blinks = blink_table(rng, 60.0)
    with_blinks = simulate(13, subject, 60.0, blinks=blinks)
    without = simulate(13, subject, 60.0)
    blink = (with_blinks.data[IDX["Fp1"]] - without.data[IDX["Fp1"]]) / UV
    t = np.arange(blink.size) / SFREQ
    inside = np.zeros(blink.size, dtype=bool)
    for onset, duration in blinks.itertuples(index=False):
        inside |= (t >= onset) & (t <= onset + duration)
        segment = blink[(t >= onset) & (t <= onset + duration)]
        assert segment.max() > 50.0  # ~100-200 uV at Fp1/Fp2 (Fp1 itself slightly off)
        assert np.argmax(segment) / segment.size == pytest.approx(0.4, abs=0.05)
    assert np.all(np.abs(blink[~inside]) < 1e-9)  # nothing outside the given intervals
    # in the raw data too, each blink stands out at Fp1 against the 200 ms before it
    fp1 = with_blinks.data[IDX["Fp1"]] / UV
    for onset, duration in blinks.itertuples(index=False):
        before = fp1[(t >= onset - 0.2) & (t < onset)]
        during = fp1[(t >= onset) & (t <= onset + duration)]
        assert during.max() - np.median(before) > 40.0
    rows = with_blinks.artifacts[with_blinks.artifacts["type"] == "blink"]
    np.testing.assert_array_equal(rows["onset_s"].to_numpy(), blinks["onset_s"].to_numpy())
    np.testing.assert_array_equal(rows["duration_s"].to_numpy(), blinks["duration_s"].to_numpy())
    assert set(rows["channels"].iloc[0].split(",")) >= {"Fp1", "Fp2", "AF7", "AF8"}


def test_saccade_steps_heog_with_opposite_polarity(subject):
    saccades = pd.DataFrame({"onset_s": [5.0], "duration_s": [0.05], "dx_deg": [10.0],
                             "dy_deg": [0.0]})  # fmt: skip
    with_saccade = simulate(14, subject, 10.0, saccades=saccades)
    without = simulate(14, subject, 10.0)
    eog = (with_saccade.data - without.data) / UV
    before, after = int(4.9 * SFREQ), int(5.06 * SFREQ)
    assert np.all(np.abs(eog[:, :before]) < 1e-9)
    heog = 0.5 * (eog[IDX["F8"], after] - eog[IDX["F7"], after])
    # the eye turns 10 deg in equal steps over samples 5001..5050 and each step relaxes to
    # primary gaze with the 10 s time constant
    leak = np.exp(-1.0 / (EEGParams().eog_relax_s * SFREQ))
    steps = np.arange(int(5.0 * SFREQ) + 1, int(5.05 * SFREQ) + 1)
    expected_deg = np.sum(10.0 / steps.size * leak ** (after - steps))
    assert heog == pytest.approx(15.0 * expected_deg, rel=1e-9)
    assert expected_deg == pytest.approx(10.0, rel=0.005)
    assert eog[IDX["F8"], after] > 100.0 and eog[IDX["F7"], after] < -100.0
    assert eog[IDX["FT10"], after] > 50.0 and eog[IDX["FT9"], after] < -50.0
    row = with_saccade.artifacts[with_saccade.artifacts["type"] == "saccade"].iloc[0]
    assert (row["onset_s"], row["duration_s"]) == (5.0, 0.05)
    assert {"F7", "F8"} <= set(row["channels"].split(","))


def test_vertical_saccade_polarity_follows_display_convention(subject):
    """dy_deg points down (as on the display): looking down makes Fp1/Fp2 negative."""
    saccades = pd.DataFrame({"onset_s": [3.0], "duration_s": [0.04], "dx_deg": [0.0],
                             "dy_deg": [5.0]})  # fmt: skip
    with_saccade = simulate(22, subject, 6.0, saccades=saccades)
    without = simulate(22, subject, 6.0)
    eog = (with_saccade.data - without.data) / UV
    after = int(3.05 * SFREQ)
    veog = 0.5 * (eog[IDX["Fp1"], after] + eog[IDX["Fp2"], after])
    assert veog == pytest.approx(-10.0 * 5.0, rel=0.01)
    # no horizontal part (the montage is only nearly symmetric)
    assert abs(eog[IDX["F8"], after] - eog[IDX["F7"], after]) < 0.1 * abs(veog)


# --------------------------------------------------------------------------- other artifacts


def test_artifact_table_lists_every_injection(recording):
    result, events, blinks, saccades = recording
    table = result.artifacts
    assert list(table.columns) == ["type", "onset_s", "duration_s", "channels", "detail"]
    assert set(table["type"]) <= set(ARTIFACT_TYPES)
    assert (table["type"] == "blink").sum() == len(blinks)
    assert (table["type"] == "saccade").sum() == len(saccades)
    assert (table["type"] == "muscle").sum() >= 1  # 3 per minute on average
    for row in table[table["type"] == "pop"].itertuples():
        assert not set(row.channels.split(",")) & set(PROTECTED_CHANNELS)
    temporal_side = {"F5", "F6", "F7", "F8", "FC5", "FC6", "C5", "C6", "CP5", "CP6", "P7", "P8"}
    for row in table[table["type"] == "muscle"].itertuples():
        channels = set(row.channels.split(","))
        assert channels <= set(MUSCLE_CHANNELS) | temporal_side | set(result.bridged_pairs)
        assert 0.5 <= row.duration_s <= 2.0


def test_muscle_burst_is_broadband_high_frequency(subject):
    params = dataclasses.replace(EEGParams(), muscle_rate_per_min=12.0, pop_rate_per_min=0.0)
    result = simulate_eeg(
        duration_s=30.0,
        erp_events=None,
        blinks=None,
        saccades=None,
        rng=np.random.default_rng(15),
        subject=subject,
        params=params,
    )
    row = result.artifacts[result.artifacts["type"] == "muscle"].iloc[0]
    centre = row["detail"].split(",")[0].removeprefix("centre=")
    sos = scipy.signal.butter(4, [25.0, 45.0], btype="bandpass", fs=SFREQ, output="sos")
    band = scipy.signal.sosfiltfilt(sos, result.data[IDX[centre]]) / UV
    t = np.arange(band.size) / SFREQ
    core = (t > row["onset_s"] + 0.3 * row["duration_s"]) & (
        t < row["onset_s"] + 0.7 * row["duration_s"]
    )
    busy = result.artifacts[result.artifacts["type"] == "muscle"]
    quiet = np.ones(band.size, dtype=bool)
    for other in busy.itertuples():
        quiet &= ~((t > other.onset_s - 0.5) & (t < other.onset_s + other.duration_s + 0.5))
    assert band[core].std() > 3 * band[quiet].std()


def test_pops_step_and_decay_on_one_channel(subject):
    params = dataclasses.replace(EEGParams(), pop_rate_per_min=6.0)
    result = simulate(16, subject, 30.0, params=params)
    pops = result.artifacts[result.artifacts["type"] == "pop"]
    assert len(pops) >= 1
    for pop in pops.itertuples():
        amplitude = float(pop.detail.split(",")[0].removeprefix("amplitude_uv="))
        channel = pop.channels.split(",")[0]
        start = int(np.ceil(pop.onset_s * SFREQ))
        trace = result.data[IDX[channel]] / UV
        jump = trace[start] - trace[start - 1]
        assert jump == pytest.approx(amplitude, abs=0.25 * abs(amplitude) + 5.0)


# --------------------------------------------------------------------------- background


def test_background_is_a_few_dozen_independent_dipoles_ica_can_unmix():
    """The background is what ICA meets in real EEG: a few dozen dipolar sources with
    independent, super-Gaussian time courses, plus per-channel noise. With every artifact
    switched off, picard (extended infomax) with one component per source (30 background +
    2 alpha) recovers the true background maps: over two participants the median best
    |correlation| of a true map with a component map is >= 0.95 and >= 75 % of the maps are
    found at |r| > 0.9 (measured: medians 0.985/0.979, 23/30 and 25/30; the weakest sources,
    log-normal weights, drown in the electrode noise). The recovered time courses are
    super-Gaussian (median excess kurtosis > 1; measured 2.9). A sum of hundreds of Gaussian
    dipoles (the previous background) has excess kurtosis 0.
    """
    params = EEGParams(
        n_bad_channels=(0, 0), muscle_rate_per_min=0.0, pop_rate_per_min=0.0,
        line_amplitude_uv=(0.0, 0.0), drift_rms_uv=(0.0, 0.0), n1_amplitude_uv=0.0,
    )  # fmt: skip
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        subject = draw_subject(rng, params)
        assert subject.source_index.size == params.background_n_sources == 30
        result = simulate_eeg(
            duration_s=120.0, erp_events=None, blinks=None, saccades=None, rng=rng,
            subject=subject, params=params, sfreq=250.0,
        )  # fmt: skip
        raw = result.to_raw().filter(1.0, None, verbose=False)
        ica = mne.preprocessing.ICA(
            n_components=subject.source_index.size + 2, method="picard",
            fit_params={"extended": True, "ortho": False}, max_iter=1000, random_state=0,
        ).fit(raw, verbose=False)  # fmt: skip
        true = background_topographies(subject, params)
        n_true = true.shape[1]
        corr = np.abs(np.corrcoef(true.T, ica.get_components().T)[:n_true, n_true:])
        best = corr.max(axis=1)
        kurtosis = scipy.stats.kurtosis(ica.get_sources(raw).get_data(), axis=1)
        assert np.median(best) >= 0.95, np.sort(best).round(2)
        assert np.mean(best > 0.9) >= 0.75, np.sort(best).round(2)
        assert np.median(kurtosis) > 1.0, np.sort(kurtosis).round(2)


# --------------------------------------------------------------------------- determinism, inputs


def test_same_generator_state_gives_identical_bytes(subject):
    rng_events = np.random.default_rng(17)
    kwargs = {
        "erp_events": brake_events(rng_events, 30.0, n_trials=8),
        "blinks": blink_table(rng_events, 30.0),
        "saccades": saccade_table(rng_events, 30.0),
    }
    first_rng, second_rng = np.random.default_rng(18), np.random.default_rng(18)
    first = simulate_eeg(duration_s=30.0, rng=first_rng, subject=subject, **kwargs)
    second = simulate_eeg(duration_s=30.0, rng=second_rng, subject=subject, **kwargs)
    assert first.data.tobytes() == second.data.tobytes()
    pd.testing.assert_frame_equal(first.artifacts, second.artifacts)
    assert first.bad_channels == second.bad_channels
    assert first_rng.random() == second_rng.random()  # the caller's generator advanced alike
    other = simulate_eeg(duration_s=30.0, rng=np.random.default_rng(19), subject=subject, **kwargs)
    assert other.data.tobytes() != first.data.tobytes()
    one = draw_subject(np.random.default_rng(3))
    two = draw_subject(np.random.default_rng(3))
    assert one.alpha_freq_hz == two.alpha_freq_hz
    np.testing.assert_array_equal(one.source_weights, two.source_weights)
    np.testing.assert_array_equal(one.source_index, two.source_index)
    np.testing.assert_array_equal(one.source_rhythm_hz, two.source_rhythm_hz)


def test_subject_traits_in_documented_ranges():
    params = EEGParams()
    for seed in range(10):
        subject = draw_subject(np.random.default_rng(seed), params)
        assert 8.0 <= subject.alpha_freq_hz <= 12.0
        assert params.blink_amplitude_uv[0] <= subject.blink_amplitude_uv
        assert subject.blink_amplitude_uv <= params.blink_amplitude_uv[1]
        assert np.linalg.norm(subject.p3_orientation) == pytest.approx(1.0)


def test_invalid_inputs_are_rejected(subject):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="lacks column"):
        simulate_eeg(
            duration_s=5.0,
            erp_events=pd.DataFrame({"onset_s": [1.0]}),
            blinks=None,
            saccades=None,
            rng=rng,
            subject=subject,
        )
    with pytest.raises(ValueError, match="outside"):
        simulate_eeg(
            duration_s=5.0,
            erp_events=None,
            blinks=pd.DataFrame({"onset_s": [6.0], "duration_s": [0.2]}),
            saccades=None,
            rng=rng,
            subject=subject,
        )
    with pytest.raises(ValueError, match="low end"):
        EEGParams(alpha_freq_hz=(12.0, 8.0))


def test_other_sampling_rate(subject):
    result = simulate(20, subject, 10.0, sfreq=250.0)
    assert result.data.shape == (64, 2500)
    assert result.sfreq == 250.0
    good = [IDX[c] for c in good_channels(result)]
    assert np.all(np.isfinite(result.data)) and np.median(rms_uv(result)[good]) > 5.0
