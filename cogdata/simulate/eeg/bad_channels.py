"""Bad channels of the EEG simulator: which channels, of which kind, and their signals.

Step 1 of :func:`~cogdata.simulate.eeg.simulate_eeg`: the bad channels are chosen first
(:func:`_choose_bad_channels`), so that the artifacts of :mod:`.artifacts` can leave out the
channels whose signal is replaced and list the bridged copies (:func:`shown_channels`), and
applied last (:func:`apply_bad_channels`), to the finished signal: flat, noisy (broadband or
line) or bridged to a neighbour, and (the ``study`` realism level) moderate, intermittent,
drifting or pop-heavy. Their kinds and limits are in :mod:`.params`.
"""

from __future__ import annotations

import numpy as np

from cogdata.layout import EEG_CHANNELS

from .noise import LineNoise, _colored_noise
from .params import EEGParams

#: Bad-channel kinds whose whole signal is replaced (artifacts added before do not show).
REPLACED_KINDS = ("flat", "bridged")


def _choose_bad_channels(
    rng: np.random.Generator, params: EEGParams, ch_pos: np.ndarray
) -> tuple[dict[str, str], dict[str, str]]:
    """Bad channels with kinds, and the neighbour each bridged channel copies."""
    protected = set(params.protected_channels)
    candidates = [name for name in EEG_CHANNELS if name not in protected]
    n_bad = int(rng.integers(params.n_bad_channels[0], params.n_bad_channels[1] + 1))
    n_bad = min(n_bad, len(candidates) // 2)
    chosen = rng.choice(len(candidates), size=n_bad, replace=False)
    names = [candidates[i] for i in chosen]
    kinds = [
        str(params.bad_channel_kinds[i])
        for i in rng.integers(0, len(params.bad_channel_kinds), n_bad)
    ]
    bad = dict(zip(names, kinds, strict=True))
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}
    pairs: dict[str, str] = {}
    for name, kind in bad.items():
        if kind != "bridged":
            continue
        taken = set(bad) | set(pairs.values()) | protected
        allowed = [c for c in EEG_CHANNELS if c not in taken]
        dist = np.linalg.norm(ch_pos[[idx[c] for c in allowed]] - ch_pos[idx[name]], axis=1)
        pairs[name] = allowed[int(np.argmin(dist))]
    return bad, pairs


def replaced_channels(bad: dict[str, str]) -> set[str]:
    """The bad channels whose signal is replaced (flat or bridged)."""
    return {name for name, kind in bad.items() if kind in REPLACED_KINDS}


def shown_channels(names: list[str], replaced: set[str], pairs: dict[str, str]) -> list[str]:
    """Channels that show an artifact: the injected ones and the bridged copies of them.

    Parameters
    ----------
    names : list of str
        Channels the artifact is injected on.
    replaced : set of str
        Channels whose signal is replaced (:func:`replaced_channels`): left out.
    pairs : dict of str to str
        Each bridged channel and the channel it copies: a copy of a listed channel is added.

    Returns
    -------
    channels : list of str
        In the order of ``EEG_CHANNELS``.
    """
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}
    shown = [c for c in names if c not in replaced]
    shown += [copy for copy, source in pairs.items() if source in shown]
    return sorted(shown, key=idx.__getitem__)


def apply_bad_channels(
    data: np.ndarray,
    rng: np.random.Generator,
    bad: dict[str, str],
    pairs: dict[str, str],
    line: LineNoise,
    params: EEGParams,
    sfreq: float,
    duration_s: float,
) -> tuple[np.ndarray, list[dict[str, object]]]:
    """Turn the ``bad`` channels of the finished ``data`` (64, n_samples; uV) bad in place.

    Parameters
    ----------
    data : ndarray, shape (64, n_samples)
        The recording with every other component added.
    rng : numpy.random.Generator
        The bad-signal stream.
    bad : dict of str to str
        Each bad channel and its kind (:func:`_choose_bad_channels`).
    pairs : dict of str to str
        The channel each bridged channel copies.
    line : LineNoise
        The recording's line noise: a line-noisy channel's extra sinusoid is in phase with it.
    params : EEGParams
        ``noisy_*``, ``flat_noise_uv``, ``bridge_noise_uv`` and ``line_freq_hz``.
    sfreq : float
        Sampling rate (Hz).
    duration_s : float
        Length (s) of the recording, the duration of each ``bad_channel`` row.

    Returns
    -------
    line_amplitude_uv : ndarray, shape (64,)
        Line amplitude of each channel (uV, peak) with the bad channels' changes.
    rows : list of dict
        One ``bad_channel`` row of the artifact table per bad channel.
    """
    n_samples = data.shape[1]
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}
    nyquist = 0.5 * sfreq
    omega = 2.0 * np.pi * params.line_freq_hz
    line_amp, phase = line.amplitude_uv, line.phase
    rows: list[dict[str, object]] = []
    hf_edge = 0.45 * sfreq

    def broadband(f: np.ndarray) -> np.ndarray:
        return np.where((f >= 1.0) & (f <= hf_edge), 1.0 / np.sqrt(np.maximum(f, 1.0)), 0.0)

    line_amplitude_uv = line_amp.copy()
    for name, kind in bad.items():
        ch = idx[name]
        detail = kind
        if kind == "noisy":
            factor = float(rng.uniform(*params.noisy_factor))
            own_rms = float(np.std(data[ch]))
            if rng.random() < params.noisy_line_fraction and params.line_freq_hz < nyquist:
                extra = factor * own_rms * np.sqrt(2.0)  # sinusoid of RMS factor * own_rms
                t = np.arange(n_samples) / sfreq
                data[ch] += extra * np.sin(omega * t + phase[ch])
                line_amplitude_uv[ch] += extra
                detail = f"noisy:line,extra_amplitude_uv={extra:.1f}"
            else:
                noise = _colored_noise(rng, 1, n_samples, sfreq, broadband)[0]
                data[ch] += factor * own_rms * noise
                detail = f"noisy:broadband,factor={factor:.2f}"
        elif kind == "flat":
            data[ch] = params.flat_noise_uv * rng.standard_normal(n_samples)
            line_amplitude_uv[ch] = 0.0
        elif kind == "bridged":
            source = pairs[name]
            noise = rng.standard_normal(n_samples)
            data[ch] = data[idx[source]] + params.bridge_noise_uv * noise
            line_amplitude_uv[ch] = line_amplitude_uv[idx[source]]
            detail = f"bridged:to={source}"
        else:
            detail, stretches = _apply_mild_kind(data, ch, kind, rng, params, sfreq, broadband)
            if stretches:  # intermittent: one row per bad stretch
                rows += [
                    dict(type="bad_channel", onset_s=on, duration_s=dur, channels=name,
                         detail=detail)
                    for on, dur in stretches
                ]  # fmt: skip
                continue
        rows.append(
            dict(type="bad_channel", onset_s=0.0, duration_s=float(duration_s), channels=name,
                 detail=detail)
        )  # fmt: skip
    return line_amplitude_uv, rows


def _apply_mild_kind(
    data: np.ndarray,
    ch: int,
    kind: str,
    rng: np.random.Generator,
    params: EEGParams,
    sfreq: float,
    broadband,
) -> tuple[str, list[tuple[float, float]]]:
    """Make channel ``ch`` of ``data`` (uV) ``moderate``, ``intermittent``, ``drifting`` or
    ``pop_heavy`` in place.

    Returns
    -------
    detail : str
        The ``detail`` of its ``bad_channel`` row(s).
    stretches : list of (float, float)
        For ``intermittent``: onset and duration (s) of each bad stretch (one row each);
        empty for the kinds that last the whole recording.
    """
    n_samples = data.shape[1]
    own_rms = float(np.std(data[ch]))
    if kind == "moderate":
        factor = float(rng.uniform(*params.moderate_factor))
        noise = _colored_noise(rng, 1, n_samples, sfreq, broadband)[0]
        data[ch] += np.sqrt(factor**2 - 1.0) * own_rms * noise
        return f"moderate:factor={factor:.2f}", []
    if kind == "intermittent":
        factor = float(rng.uniform(*params.noisy_factor))
        duration_s = n_samples / sfreq
        target = float(rng.uniform(*params.intermittent_fraction)) * duration_s
        noise = _colored_noise(rng, 1, n_samples, sfreq, broadband)[0]
        gate = np.zeros(n_samples)
        ramp = max(int(0.2 * sfreq), 1)
        stretches: list[tuple[float, float]] = []
        covered = 0.0
        while covered < target:
            seg = min(float(rng.uniform(*params.intermittent_segment_s)), duration_s)
            onset = float(rng.uniform(0.0, max(duration_s - seg, 0.0)))
            start, stop = (
                int(round(onset * sfreq)),
                min(int(round((onset + seg) * sfreq)), n_samples),
            )
            if stop - start < 2 or gate[start:stop].any():
                covered += seg  # an overlapping draw still counts: the loop always ends
                continue
            window = np.ones(stop - start)
            r = min(ramp, (stop - start) // 2)
            if r:
                window[:r] = np.linspace(0.0, 1.0, r)
                window[-r:] = np.linspace(1.0, 0.0, r)
            gate[start:stop] = window
            stretches.append((start / sfreq, (stop - start) / sfreq))
            covered += seg
        data[ch] += factor * own_rms * gate * noise
        return f"intermittent:factor={factor:.2f}", sorted(stretches)
    if kind == "drifting":
        rms = float(rng.uniform(*params.drifting_rms_uv))
        fmax = params.drift_max_hz

        def drift_spectrum(f: np.ndarray) -> np.ndarray:
            taper = np.clip((fmax - f) / (0.5 * fmax), 0.0, 1.0)
            with np.errstate(divide="ignore"):
                return np.where(f > 0, taper / np.maximum(f, 1e-12), 0.0)

        data[ch] += rms * _colored_noise(rng, 1, n_samples, sfreq, drift_spectrum)[0]
        return f"drifting:rms_uv={rms:.1f}", []
    if kind == "pop_heavy":
        rate = float(rng.uniform(*params.pop_heavy_rate_per_min))
        duration_s = n_samples / sfreq
        n_pops = int(rng.poisson(rate * duration_s / 60.0))
        t = np.arange(n_samples) / sfreq
        for _ in range(n_pops):
            onset = float(rng.uniform(0.0, duration_s))
            amp = float(rng.uniform(*params.pop_amplitude_uv)) * (
                1.0 if rng.random() < 0.5 else -1.0
            )
            tau = float(rng.uniform(*params.pop_decay_s))
            start = int(np.ceil(onset * sfreq - 1e-9))
            stop = min(int(np.floor((onset + 7.0 * tau) * sfreq + 1e-9)) + 1, n_samples)
            data[ch, start:stop] += amp * np.exp(-(t[start:stop] - onset) / tau)
        return f"pop_heavy:rate_per_min={rate:.1f},n_pops={n_pops}", []
    raise ValueError(f"unknown bad-channel kind {kind!r}")
