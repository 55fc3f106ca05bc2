"""The brain's activity in the EEG simulator: background sources, alpha, P3 and N1.

Steps 2-5 of :func:`~cogdata.simulate.eeg.simulate_eeg`: the scalp maps of a participant's P3,
N1 and alpha dipoles (from the head model of :mod:`.head`), the background sources' time courses
mixed into the channels, and the time courses of alpha and of the ERPs, which :mod:`.simulate`
mixes with the other fixed-topography sources (blinks and saccades from :mod:`.artifacts`, line
noise from :mod:`.noise`). The noise generator they use is in :mod:`.noise`.
"""

from __future__ import annotations

import numpy as np

from cogdata.layout import EEG_CHANNELS

from .head import _dipole_topographies, background_topographies
from .noise import _add_mixed, _colored_noise
from .params import EEGParams
from .subject import SubjectEEG

_FWHM_PER_SIGMA = 2.0 * np.sqrt(2.0 * np.log(2.0))
_N_GAUSS_SIGMA = 6.0  # Gaussian waveforms are evaluated within +-6 sigma (exp(-18) beyond)


def brain_topographies(subject: SubjectEEG) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scalp maps of the participant's P3, N1 and alpha dipoles (average reference).

    Parameters
    ----------
    subject : SubjectEEG
        The participant (:func:`~cogdata.simulate.eeg.draw_subject`).

    Returns
    -------
    p3_topography : ndarray, shape (64,)
        P3 per uV at Pz (exactly 1.0 at Pz).
    n1_topography : ndarray, shape (64,)
        N1 per uV at Oz (exactly 1.0 at Oz).
    alpha_topographies : ndarray, shape (64, 2)
        The two alpha dipoles' maps (uV), scaled so that the channel where alpha is largest
        has RMS ``subject.alpha_rms_uv`` for unit-variance courses.
    """
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}
    dipole_topo = _dipole_topographies(
        np.vstack([subject.p3_position_m, subject.n1_position_m, subject.alpha_positions_m]),
        np.vstack([subject.p3_orientation, subject.n1_orientation, subject.alpha_orientations]),
    )
    if dipole_topo[idx["Pz"], 0] <= 0:  # the outward dipole below Pz makes Pz positive
        raise RuntimeError("P3 dipole gives a non-positive Pz gain; check the subject's dipole")
    p3_topo = dipole_topo[:, 0] / dipole_topo[idx["Pz"], 0]
    n1_topo = dipole_topo[:, 1] / dipole_topo[idx["Oz"], 1]
    alpha_topo = dipole_topo[:, 2:4]
    alpha_topo = alpha_topo * (
        subject.alpha_rms_uv / np.sqrt(np.max(np.sum(alpha_topo**2, axis=1)))
    )
    return p3_topo, n1_topo, alpha_topo


def add_background(
    data: np.ndarray,
    rng: np.random.Generator,
    subject: SubjectEEG,
    params: EEGParams,
    sfreq: float,
) -> None:
    """Add the background brain sources (step 2; uV) to ``data`` (64, n_samples) in place.

    Each of the participant's background dipoles gets its own broadband (1/f) or rhythmic
    course times a log-normal envelope, scaled to unit RMS and to the dipole's weight; the sum
    is scaled so that the median channel RMS is ``subject.background_rms_uv``. ``rng`` is the
    background stream.
    """
    n_samples = data.shape[1]
    n_src = subject.source_index.size
    mixing = background_topographies(subject, params) * subject.source_weights[None, :]
    mixing *= subject.background_rms_uv / np.median(np.sqrt(np.sum(mixing**2, axis=1)))
    beta, knee = subject.aperiodic_exponent, params.aperiodic_knee_hz

    def aperiodic(f: np.ndarray) -> np.ndarray:
        return (f**2 + knee**2) ** (-beta / 4.0)

    env_hz = params.background_envelope_hz
    depth_broad, depth_rhythm = params.background_envelope_depth
    series = np.empty((n_src, n_samples), dtype=np.float32)
    for k in range(n_src):
        freq = float(subject.source_rhythm_hz[k])
        if freq > 0:
            course = _colored_noise(
                rng, 1, n_samples, sfreq,
                lambda f, fc=freq: np.exp(-0.25 * ((f - fc) / (0.1 * fc)) ** 2),
            )[0]  # fmt: skip
            depth = depth_rhythm
        else:
            course = _colored_noise(rng, 1, n_samples, sfreq, aperiodic)[0]
            depth = depth_broad
        env = _colored_noise(rng, 1, n_samples, sfreq, lambda f: np.exp(-0.25 * (f / env_hz) ** 2))
        course *= np.exp(depth * env[0])
        series[k] = course / (np.sqrt(np.mean(course**2)) + 1e-30)
    _add_mixed(data, mixing, series)


def alpha_courses(
    out: np.ndarray,
    rng: np.random.Generator,
    subject: SubjectEEG,
    params: EEGParams,
    sfreq: float,
) -> None:
    """Fill ``out`` (2, n_samples) with the two alpha dipoles' courses (step 3).

    Independent narrowband noise at the participant's alpha frequency, times a shared
    log-normal envelope of unit RMS; ``rng`` is the alpha stream.
    """
    n_samples = out.shape[1]
    fa, bw = subject.alpha_freq_hz, params.alpha_bandwidth_hz
    out[:] = _colored_noise(
        rng, 2, n_samples, sfreq, lambda f: np.exp(-0.25 * ((f - fa) / bw) ** 2)
    )
    env_bw = params.alpha_envelope_hz
    envelope = _colored_noise(rng, 1, n_samples, sfreq, lambda f: np.exp(-0.25 * (f / env_bw) ** 2))
    envelope = np.exp(params.alpha_envelope_depth * envelope[0])
    envelope /= np.sqrt(np.mean(envelope**2))
    out *= envelope


def _gaussian_train(
    course: np.ndarray,
    sfreq: float,
    centres_s: np.ndarray,
    amplitudes: np.ndarray,
    fwhm_s: float,
) -> None:
    """Add Gaussians of peak ``amplitudes`` centred at ``centres_s`` to ``course`` in place."""
    sigma = fwhm_s / _FWHM_PER_SIGMA
    half = int(np.ceil(_N_GAUSS_SIGMA * sigma * sfreq))
    n = course.size
    for centre, amp in zip(centres_s, amplitudes, strict=True):
        mid = int(round(centre * sfreq))
        start, stop = max(mid - half, 0), min(mid + half + 1, n)
        if start >= stop:
            continue
        t = np.arange(start, stop) / sfreq - centre
        course[start:stop] += amp * np.exp(-0.5 * (t / sigma) ** 2)


def erp_courses(
    p3: np.ndarray,
    n1: np.ndarray,
    onsets: np.ndarray,
    has_p3: np.ndarray,
    p3_amp: np.ndarray,
    p3_lat: np.ndarray,
    params: EEGParams,
    sfreq: float,
) -> None:
    """Add the P3 (step 4) and visual N1 (step 5) waveforms to their courses in place.

    Parameters
    ----------
    p3, n1 : ndarray, shape (n_samples,)
        The courses (uV at Pz and at Oz) that receive the Gaussians.
    onsets : ndarray
        Onset (s) of every ``erp_events`` row; each gets an N1.
    has_p3 : ndarray of bool
        The rows that also get a P3.
    p3_amp, p3_lat : ndarray
        P3 peak (uV at Pz) and latency (s after onset) of the rows in ``has_p3``.
    params : EEGParams
        ``p3_fwhm_s`` and the ``n1_*`` parameters.
    sfreq : float
        Sampling rate (Hz).
    """
    _gaussian_train(p3, sfreq, onsets[has_p3] + p3_lat, p3_amp, params.p3_fwhm_s)
    if params.n1_amplitude_uv != 0.0 and onsets.size:
        _gaussian_train(
            n1,
            sfreq,
            onsets + params.n1_latency_s,
            np.full(onsets.size, params.n1_amplitude_uv),
            params.n1_fwhm_s,
        )
