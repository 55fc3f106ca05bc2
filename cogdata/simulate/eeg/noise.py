"""Random time courses of the EEG simulator and the channel-local noise built from them.

Gaussian noise of any spectrum (:func:`_colored_noise`, the generator behind the background,
alpha, drifts and noisy channels), the mixing of source time courses into channels
(:func:`_add_mixed`), and the noise that is local to the channels: line noise (step 11 of
:func:`~cogdata.simulate.eeg.simulate_eeg`), slow drifts (10), amplifier and electrode noise
(12). The brain's courses are in :mod:`.brain`, the artifacts in :mod:`.artifacts` and
:mod:`.bad_channels`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import scipy.fft

from cogdata.layout import EEG_CHANNELS

from .params import EEGParams

_SERIES_BLOCK = 8  # noise series generated at once (bounds the memory of the FFT step)
_TIME_CHUNK = 2**16  # samples per chunk when mixing sources into channels


class LineNoise(NamedTuple):
    """The per-channel line noise drawn by :func:`line_noise`.

    Attributes
    ----------
    amplitude_uv : ndarray, shape (64,)
        Peak amplitude (uV) of the fundamental on each channel; zeros when the line frequency
        is at or above Nyquist.
    phase : ndarray, shape (64,)
        Phase (rad) of the fundamental on each channel.
    mixing : ndarray, shape (64, 4)
        Weights (uV) of the sin and cos courses of the fundamental and the second harmonic.
    """

    amplitude_uv: np.ndarray
    phase: np.ndarray
    mixing: np.ndarray


def _colored_noise(
    rng: np.random.Generator,
    n_series: int,
    n_samples: int,
    sfreq: float,
    amplitude: Callable[[np.ndarray], np.ndarray],
    dtype: type = np.float64,
) -> np.ndarray:
    """Gaussian noise (n_series, n_samples) of unit expected variance and given spectrum shape.

    ``amplitude(freqs)`` gives the amplitude spectrum (the square root of the power spectrum) up
    to a constant; the DC bin is zeroed. Random numbers are drawn only for the bins where the
    spectrum is not negligible (>= 1e-8 of its maximum including DC), so narrowband series are
    cheap, and a recording too short to hold a slow spectrum gets zeros rather than a sinusoid.
    """
    freqs = scipy.fft.rfftfreq(n_samples, 1.0 / sfreq)
    amp = np.asarray(amplitude(freqs), dtype=np.float64).copy()
    amp[amp < 1e-8 * amp.max()] = 0.0
    amp[0] = 0.0
    even = n_samples % 2 == 0
    power = 2.0 * np.sum(amp**2) - (amp[-1] ** 2 if even else 0.0)
    if power <= 0.0:
        return np.zeros((n_series, n_samples), dtype=dtype)
    amp *= np.sqrt(n_samples / power)
    if even:  # the Nyquist bin is real: its real part carries the full variance
        amp[-1] *= np.sqrt(2.0)
    live = np.flatnonzero(amp)
    lo, hi = int(live[0]), int(live[-1]) + 1
    complex_dtype = np.complex64 if dtype == np.float32 else np.complex128
    spectrum = np.zeros((n_series, freqs.size), dtype=complex_dtype)
    part = spectrum[:, lo:hi]
    part.real = rng.standard_normal((n_series, hi - lo), dtype=dtype)
    part.imag = rng.standard_normal((n_series, hi - lo), dtype=dtype)
    part *= (amp[lo:hi] / np.sqrt(2.0)).astype(dtype)
    return scipy.fft.irfft(spectrum, n=n_samples, axis=-1, norm="ortho")


def _add_mixed(data: np.ndarray, mixing: np.ndarray, sources: np.ndarray) -> None:
    """``data += mixing @ sources`` in time chunks (no full-size temporary).

    The product is computed in the precision of ``sources`` (float32 for noise) and accumulated
    into the float64 ``data``.
    """
    mixing = mixing.astype(sources.dtype, copy=False)
    for start in range(0, data.shape[1], _TIME_CHUNK):
        stop = start + _TIME_CHUNK
        data[:, start:stop] += mixing @ sources[:, start:stop]


def line_noise(
    out: np.ndarray, rng: np.random.Generator, params: EEGParams, sfreq: float
) -> LineNoise:
    """Line noise (step 11): fill ``out`` with its courses and return its per-channel mixing.

    Parameters
    ----------
    out : ndarray, shape (4, n_samples)
        Receives the slowly modulated sin and cos of the fundamental and of the second
        harmonic (rows left at zero for a frequency at or above Nyquist).
    rng : numpy.random.Generator
        The line-noise stream.
    params : EEGParams
        ``line_*`` parameters.
    sfreq : float
        Sampling rate (Hz).

    Returns
    -------
    line : LineNoise
        Amplitudes, phases and the (64, 4) mixing of ``out`` into the channels.
    """
    n_ch = len(EEG_CHANNELS)
    n_samples = out.shape[1]
    nyquist = 0.5 * sfreq
    line_amp = rng.uniform(*params.line_amplitude_uv, n_ch)
    common_phase = float(rng.uniform(0.0, 2.0 * np.pi))
    phase = common_phase + params.line_phase_jitter_rad * rng.standard_normal(n_ch)
    harmonic = line_amp * rng.uniform(*params.line_harmonic_ratio, n_ch)
    phase2 = 2.0 * phase + params.line_phase_jitter_rad * rng.standard_normal(n_ch)
    modulation = _colored_noise(rng, 1, n_samples, sfreq, lambda f: np.exp(-0.25 * (f / 0.05) ** 2))
    modulation = 1.0 + params.line_modulation * modulation[0]
    times = np.arange(n_samples) / sfreq
    omega = 2.0 * np.pi * params.line_freq_hz
    line_mix = np.zeros((n_ch, 4))  # sin(k w t + ph) = sin(k w t) cos(ph) + cos(k w t) sin(ph)
    for k, (amp, ph) in enumerate(((line_amp, phase), (harmonic, phase2))):
        if (k + 1) * params.line_freq_hz < nyquist:
            line_mix[:, 2 * k] = amp * np.cos(ph)
            line_mix[:, 2 * k + 1] = amp * np.sin(ph)
            out[2 * k] = modulation * np.sin((k + 1) * omega * times)
            out[1 + 2 * k] = modulation * np.cos((k + 1) * omega * times)
    if params.line_freq_hz >= nyquist:
        line_amp = np.zeros(n_ch)
    return LineNoise(amplitude_uv=line_amp, phase=phase, mixing=line_mix)


def add_drifts(data: np.ndarray, rng: np.random.Generator, params: EEGParams, sfreq: float) -> None:
    """Add each channel's slow drift (step 10; uV) to ``data`` (64, n_samples) in place.

    Gaussian noise with a 1/f**2 power spectrum below ``params.drift_max_hz``, of RMS drawn
    from ``params.drift_rms_uv`` per channel; ``rng`` is the drift stream.
    """
    n_ch, n_samples = data.shape
    fmax = params.drift_max_hz

    def drift_spectrum(f: np.ndarray) -> np.ndarray:
        taper = np.clip((fmax - f) / (0.5 * fmax), 0.0, 1.0)  # linear roll-off to fmax
        with np.errstate(divide="ignore"):
            return np.where(f > 0, taper / np.maximum(f, 1e-12), 0.0)

    drift_rms = rng.uniform(*params.drift_rms_uv, n_ch)
    for start in range(0, n_ch, _SERIES_BLOCK):
        stop = min(start + _SERIES_BLOCK, n_ch)
        series = _colored_noise(
            rng, stop - start, n_samples, sfreq, drift_spectrum, dtype=np.float32
        )
        data[start:stop] += drift_rms[start:stop, None] * series


def add_sensor_noise(
    data: np.ndarray, rng: np.random.Generator, params: EEGParams, sfreq: float
) -> None:
    """Add amplifier (white) and electrode (1/f from 0.5 Hz) noise (step 12; uV) in place.

    Independent on every channel of ``data`` (64, n_samples), of RMS
    ``params.sensor_noise_uv`` and ``params.electrode_noise_uv``; ``rng`` is the sensor stream.
    """
    n_ch, n_samples = data.shape

    def electrode_spectrum(f: np.ndarray) -> np.ndarray:
        return np.where(f >= 0.5, 1.0 / np.sqrt(np.maximum(f, 0.5)), 0.0)

    for start in range(0, n_ch, _SERIES_BLOCK):
        stop = min(start + _SERIES_BLOCK, n_ch)
        noise = rng.standard_normal((stop - start, n_samples), dtype=np.float32)
        data[start:stop] += params.sensor_noise_uv * noise
        if params.electrode_noise_uv > 0:
            noise = _colored_noise(
                rng, stop - start, n_samples, sfreq, electrode_spectrum,
                dtype=np.float32,
            )  # fmt: skip
            data[start:stop] += params.electrode_noise_uv * noise
