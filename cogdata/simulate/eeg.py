"""Simulated 64-channel EEG of the emergency-braking study, with exact ground truth.

The simulator builds a recording as a sum of components whose every parameter it knows, so that
the later preprocessing and ERP-statistics stages can be tested against the truth:

* volume-conducted brain activity (a background of a few dozen dipolar sources with independent,
  amplitude-modulated 1/f or rhythmic time courses, occipito-parietal alpha, the P3 and a visual
  N1) projected through a three-layer sphere head model computed with
  MNE and converted to the average reference;
* ocular artifacts (blinks, horizontal and vertical saccades) from fixed scalp topographies, at
  exactly the times the gaze simulator decided;
* channel-local artifacts (muscle bursts, electrode pops, slow drifts, line noise, amplifier
  noise) and one to three bad channels (flat, noisy or bridged).

Everything is drawn from the ``numpy.random.Generator`` the caller passes, so that the same
generator state gives identical bytes. Parameters are in uV, Hz, s and m; the returned data are in
volts, as MNE expects.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import mne
import numpy as np
import pandas as pd
import scipy.fft
import scipy.signal

from cogdata.layout import EEG_CHANNELS, EEG_SFREQ, LINE_FREQ, MONTAGE_NAME

logger = logging.getLogger(__name__)

#: Channels that are never made bad: the blink/EOG channels (so that detectors' false positives
#: on them can be checked) and the P3 channels.
PROTECTED_CHANNELS = ("Fp1", "Fp2", "F7", "F8", "Cz", "Pz", "CPz")
#: Kinds of bad channel the simulator injects (values of ``EEGResult.bad_channels``).
BAD_CHANNEL_KINDS = ("flat", "noisy", "bridged")
#: Values of the ``type`` column of ``EEGResult.artifacts``.
ARTIFACT_TYPES = ("blink", "saccade", "muscle", "pop", "bad_channel")
#: Channels on which muscle bursts are centred (temporalis / masseter sites).
MUSCLE_CHANNELS = ("FT9", "FT7", "T7", "TP7", "TP9", "FT10", "FT8", "T8", "TP8", "TP10")
#: ``trial_type`` of ``erp_events`` rows that carry only the visual N1 (no P3).
VISUAL_ONSET = "visual_onset"

_UV = 1e-6  # volts per microvolt
_FWHM_PER_SIGMA = 2.0 * np.sqrt(2.0 * np.log(2.0))
_N_GAUSS_SIGMA = 6.0  # Gaussian waveforms are evaluated within +-6 sigma (exp(-18) beyond)
_SERIES_BLOCK = 8  # noise series generated at once (bounds the memory of the FFT step)
_TIME_CHUNK = 2**16  # samples per chunk when mixing sources into channels
# Eye geometry in head coordinates (m): eyeball centres and corneal apices, from the nasion of
# the standard_1005 montage (0, 0.114, 0) and an interpupillary distance of 64 mm.
_EYE_CENTRES_M = np.array([[-0.032, 0.093, -0.015], [0.032, 0.093, -0.015]])
_CORNEAS_M = _EYE_CENTRES_M + np.array([0.0, 0.012, 0.0])


class _Streams(NamedTuple):
    """Independent random streams, one per component (see ``simulate_eeg``)."""

    bad_channels: np.random.Generator
    background: np.random.Generator
    alpha: np.random.Generator
    blinks: np.random.Generator
    line: np.random.Generator
    muscle: np.random.Generator
    pops: np.random.Generator
    drift: np.random.Generator
    sensor: np.random.Generator
    bad_signals: np.random.Generator


@dataclass(frozen=True)
class EEGParams:
    """Parameters of the EEG simulator; ranges ``(low, high)`` are drawn uniformly.

    Subject-level ranges (``background_rms_uv``, ``aperiodic_exponent``, ``alpha_*``,
    ``blink_amplitude_uv``) are drawn once per participant by :func:`draw_subject`; recording-
    level ranges (artifacts, line noise, bad channels) are drawn by :func:`simulate_eeg` for each
    recording.

    Attributes
    ----------
    background_rms_uv : tuple of float
        Median over channels of the RMS (uV) of the background brain sources. 6-12 uV with the
        other components gives the 10-30 uV per channel of a scalp recording (Pz: see
        docs/simulator.md), and a 40-trial raw average at Pz whose P3 peak is within about 30 %
        of the injected amplitude.
    aperiodic_exponent : tuple of float
        Exponent beta of the power spectrum ``1 / (f**2 + knee**2) ** (beta / 2)`` of the
        broadband background sources; scalp EEG has beta of 1-2.
    aperiodic_knee_hz : float
        Knee (Hz) below which the background spectrum flattens (slower activity is in the drift).
    background_spacing_mm : float
        Spacing (mm) of the grid the background source positions are drawn from (18 mm: about
        330 candidate positions).
    background_shell_frac : float
        Candidate positions lie between this fraction of the inner-skull radius and the inner
        skull minus 5 mm (a cortical shell).
    background_n_sources : int
        Number of background brain sources per participant, each one fixed dipole (position
        from the grid, orientation ``background_orientation_deg`` about the radial direction).
        A few dozen independent sources, as the brain components ICA finds in real EEG.
    background_orientation_deg : float
        Standard deviation (degrees) of a background dipole's orientation about the radial
        direction (cortical columns: mostly radial, tilted by the folding).
    source_weight_sigma : float
        Standard deviation of the log of each background source's amplitude (per subject).
    background_rhythmic_fraction : float
        Fraction of the background sources that are rhythmic (theta or beta, in bursts) rather
        than broadband 1/f.
    background_rhythm_hz : tuple of tuple of float
        Frequency ranges (Hz) a rhythmic source's peak frequency is drawn from (one range
        chosen uniformly per source): theta and beta.
    background_envelope_hz : float
        Bandwidth (Hz) of the slow amplitude modulation of each background source.
    background_envelope_depth : tuple of float
        Standard deviation of the log of a source's amplitude envelope, for broadband and for
        rhythmic sources: log-normal modulation makes the time courses super-Gaussian (heavy
        tails, kurtosis above 3), the property ICA uses to unmix them.
    alpha_freq_hz : tuple of float
        Individual alpha peak frequency (Hz).
    alpha_rms_uv : tuple of float
        RMS (uV) of the alpha rhythm at the channel where it is largest (parieto-occipital).
    alpha_bandwidth_hz : float
        Standard deviation (Hz) of the Gaussian spectral peak of alpha.
    alpha_envelope_hz : float
        Bandwidth (Hz) of the slow waxing and waning of the alpha amplitude.
    alpha_envelope_depth : float
        Standard deviation of the log of the alpha envelope (0.6: bursts two to three times the
        quiet level).
    p3_fwhm_s : float
        Full width at half maximum (s) of the Gaussian P3 waveform.
    p3_depth_frac : float
        Distance of the P3 dipole from the sphere centre, as a fraction of the inner-skull radius,
        below the point midway between Pz and CPz.
    p3_position_jitter_m : float
        Standard deviation (m, per axis) of the subject's P3 dipole position.
    p3_orientation_jitter_deg : float
        Standard deviation (degrees) of the P3 dipole orientation about the radial direction.
    n1_amplitude_uv : float
        Visual N1 amplitude (uV) at Oz (negative), identical in every trial; 0 disables it.
    n1_latency_s : float
        N1 peak latency (s) after each onset.
    n1_fwhm_s : float
        Full width at half maximum (s) of the Gaussian N1 waveform.
    blink_amplitude_uv : tuple of float
        Mean of Fp1 and Fp2 (uV) at the peak of a subject's blinks.
    blink_amplitude_jitter : float
        Relative standard deviation of single-blink amplitudes.
    blink_peak_frac : float
        Time of the blink peak as a fraction of the blink duration (fast closing, slower
        opening).
    heog_uv_per_deg : float
        Horizontal EOG gain: F8 rises and F7 falls by this much (uV) per degree of rightward gaze
        (``(F8 - F7) / 2``).
    veog_uv_per_deg : float
        Vertical EOG gain: mean of Fp1 and Fp2 (uV) per degree of upward gaze (``dy_deg`` is
        positive downward, so Fp1/Fp2 fall by this much per degree of ``dy_deg``).
    eog_relax_s : float
        Time constant (s) with which the eye-position potential relaxes towards primary gaze
        (keeps random-walk gaze sequences bounded); ``inf`` keeps pure steps.
    muscle_rate_per_min : float
        Mean number of muscle bursts per minute (Poisson).
    muscle_duration_s : tuple of float
        Duration (s) of a muscle burst.
    muscle_rms_uv : tuple of float
        RMS (uV) of a burst at its centre channel.
    muscle_band_hz : tuple of float
        Pass band (Hz) of muscle activity (upper edge is limited to 0.45 * sfreq).
    muscle_spread_m : float
        Length constant (m) of the exponential decay of a burst away from its centre channel;
        channels below 20 % are untouched.
    pop_rate_per_min : float
        Mean number of electrode pops per minute (Poisson).
    pop_amplitude_uv : tuple of float
        Size (uV) of the step of a pop (sign random).
    pop_decay_s : tuple of float
        Time constant (s) of the exponential return of a pop; a pop lasts 7 time constants.
    drift_rms_uv : tuple of float
        RMS (uV) of each channel's slow drift (power spectrum 1/f**2 below ``drift_max_hz``).
    drift_max_hz : float
        Highest frequency (Hz) of the drifts.
    line_freq_hz : float
        Mains frequency (Hz).
    line_amplitude_uv : tuple of float
        Amplitude (uV, peak) of the line-frequency sinusoid, per channel.
    line_harmonic_ratio : tuple of float
        Amplitude of the second harmonic relative to the fundamental, per channel.
    line_phase_jitter_rad : float
        Standard deviation (rad) of the per-channel phase of line noise around a common phase.
    line_modulation : float
        Relative standard deviation of the slow (< 0.05 Hz) common modulation of line amplitude.
    sensor_noise_uv : float
        RMS (uV) of white amplifier noise on every channel.
    electrode_noise_uv : float
        RMS (uV) of independent 1/f electrode (skin-electrode interface) noise on every channel,
        from 0.5 Hz up.
    n_bad_channels : tuple of int
        Smallest and largest number of bad channels per recording (inclusive).
    bad_channel_kinds : tuple of str
        Kinds drawn (uniformly) for each bad channel, from ``BAD_CHANNEL_KINDS``.
    protected_channels : tuple of str
        Channels never made bad, never bridged to and never given pops.
    flat_noise_uv : float
        RMS (uV) of the residual noise of a flat channel.
    noisy_factor : tuple of float
        RMS of the extra noise of a noisy channel, relative to the channel's own RMS.
    noisy_line_fraction : float
        Probability that a noisy channel carries strong extra line noise instead of broadband
        (1/f, 1 Hz to 0.45 * sfreq) noise.
    bridge_noise_uv : float
        RMS (uV) of the noise that distinguishes a bridged channel from its neighbour.
    """

    background_rms_uv: tuple[float, float] = (6.0, 12.0)
    aperiodic_exponent: tuple[float, float] = (1.2, 1.8)
    aperiodic_knee_hz: float = 1.0
    background_spacing_mm: float = 18.0
    background_shell_frac: float = 0.5
    background_n_sources: int = 30
    background_orientation_deg: float = 30.0
    source_weight_sigma: float = 0.5
    background_rhythmic_fraction: float = 0.3
    background_rhythm_hz: tuple[tuple[float, float], ...] = ((4.0, 7.0), (14.0, 25.0))
    background_envelope_hz: float = 0.5
    background_envelope_depth: tuple[float, float] = (0.6, 1.0)
    alpha_freq_hz: tuple[float, float] = (8.0, 12.0)
    alpha_rms_uv: tuple[float, float] = (3.0, 8.0)
    alpha_bandwidth_hz: float = 0.8
    alpha_envelope_hz: float = 0.2
    alpha_envelope_depth: float = 0.6
    p3_fwhm_s: float = 0.15
    p3_depth_frac: float = 0.6
    p3_position_jitter_m: float = 0.005
    p3_orientation_jitter_deg: float = 10.0
    n1_amplitude_uv: float = -2.0
    n1_latency_s: float = 0.17
    n1_fwhm_s: float = 0.06
    blink_amplitude_uv: tuple[float, float] = (100.0, 200.0)
    blink_amplitude_jitter: float = 0.1
    blink_peak_frac: float = 0.4
    heog_uv_per_deg: float = 15.0
    veog_uv_per_deg: float = 10.0
    eog_relax_s: float = 10.0
    muscle_rate_per_min: float = 3.0
    muscle_duration_s: tuple[float, float] = (0.5, 2.0)
    muscle_rms_uv: tuple[float, float] = (10.0, 40.0)
    muscle_band_hz: tuple[float, float] = (20.0, 150.0)
    muscle_spread_m: float = 0.03
    pop_rate_per_min: float = 1.0
    pop_amplitude_uv: tuple[float, float] = (50.0, 300.0)
    pop_decay_s: tuple[float, float] = (0.1, 1.0)
    drift_rms_uv: tuple[float, float] = (2.0, 8.0)
    drift_max_hz: float = 0.5
    line_freq_hz: float = LINE_FREQ
    line_amplitude_uv: tuple[float, float] = (5.0, 20.0)
    line_harmonic_ratio: tuple[float, float] = (0.1, 0.3)
    line_phase_jitter_rad: float = 0.3
    line_modulation: float = 0.15
    sensor_noise_uv: float = 0.5
    electrode_noise_uv: float = 1.5
    n_bad_channels: tuple[int, int] = (1, 3)
    bad_channel_kinds: tuple[str, ...] = BAD_CHANNEL_KINDS
    protected_channels: tuple[str, ...] = PROTECTED_CHANNELS
    flat_noise_uv: float = 0.1
    noisy_factor: tuple[float, float] = (5.0, 10.0)
    noisy_line_fraction: float = 0.3
    bridge_noise_uv: float = 0.2

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if (
                isinstance(value, tuple)
                and len(value) == 2
                and all(isinstance(v, int | float) for v in value)
                and value[0] > value[1]
            ):
                raise ValueError(f"EEGParams.{name}={value}: the low end exceeds the high end")
        unknown = set(self.bad_channel_kinds) - set(BAD_CHANNEL_KINDS)
        if unknown or not self.bad_channel_kinds:
            raise ValueError(
                f"EEGParams.bad_channel_kinds={self.bad_channel_kinds}: use a non-empty subset "
                f"of {BAD_CHANNEL_KINDS}"
            )
        missing = set(self.protected_channels) - set(EEG_CHANNELS)
        if missing:
            raise ValueError(f"EEGParams.protected_channels names unknown channels {missing}")
        if self.background_n_sources < 1:
            raise ValueError(
                f"EEGParams.background_n_sources={self.background_n_sources} must be >= 1"
            )
        if not 0.0 <= self.background_rhythmic_fraction <= 1.0:
            raise ValueError(
                f"EEGParams.background_rhythmic_fraction={self.background_rhythmic_fraction} "
                "must be in [0, 1]"
            )
        if self.n_bad_channels[0] < 0:
            raise ValueError(f"EEGParams.n_bad_channels={self.n_bad_channels} must be >= 0")


#: The defaults, used where no parameters are passed.
DEFAULT_PARAMS = EEGParams()


@dataclass(frozen=True, eq=False)
class SubjectEEG:
    """Traits of one simulated participant, drawn by :func:`draw_subject`.

    Attributes
    ----------
    alpha_freq_hz : float
        Individual alpha peak frequency (Hz).
    alpha_rms_uv : float
        Alpha RMS (uV) at the channel where it is largest.
    alpha_positions_m : ndarray, shape (2, 3)
        Left and right parieto-occipital alpha dipoles (m, head coordinates).
    alpha_orientations : ndarray, shape (2, 3)
        Their unit orientations.
    background_rms_uv : float
        Median channel RMS (uV) of the background brain sources.
    aperiodic_exponent : float
        Exponent of the power spectrum of the broadband background sources.
    source_index : ndarray of int, shape (n_sources,)
        Position of each background source on the candidate grid of ``EEGParams``.
    source_orientations : ndarray, shape (n_sources, 3)
        Unit orientation of each background dipole.
    source_weights : ndarray, shape (n_sources,)
        Relative RMS of each background source.
    source_rhythm_hz : ndarray, shape (n_sources,)
        Peak frequency (Hz) of each rhythmic background source; 0 for broadband (1/f) ones.
    p3_position_m : ndarray, shape (3,)
        P3 dipole position (m, head coordinates).
    p3_orientation : ndarray, shape (3,)
        P3 dipole unit orientation (outward, so that Pz is positive).
    n1_position_m : ndarray, shape (3,)
        Visual N1 dipole position (m, head coordinates).
    n1_orientation : ndarray, shape (3,)
        N1 dipole unit orientation (inward, so that Oz is negative for a negative amplitude).
    blink_amplitude_uv : float
        Mean blink peak (uV) at Fp1/Fp2.
    """

    alpha_freq_hz: float
    alpha_rms_uv: float
    alpha_positions_m: np.ndarray
    alpha_orientations: np.ndarray
    background_rms_uv: float
    aperiodic_exponent: float
    source_index: np.ndarray
    source_orientations: np.ndarray
    source_weights: np.ndarray
    source_rhythm_hz: np.ndarray
    p3_position_m: np.ndarray
    p3_orientation: np.ndarray
    n1_position_m: np.ndarray
    n1_orientation: np.ndarray
    blink_amplitude_uv: float


@dataclass(eq=False)
class EEGResult:
    """A simulated recording and its ground truth.

    Attributes
    ----------
    data : ndarray, shape (64, n_samples), float64
        EEG in volts, channels in the order of ``ch_names``.
    sfreq : float
        Sampling rate (Hz).
    ch_names : tuple of str
        Channel names (``cogdata.layout.EEG_CHANNELS``).
    bad_channels : dict of str to str
        Each bad channel and its kind (``"flat"``, ``"noisy"`` or ``"bridged"``).
    bridged_pairs : dict of str to str
        For each bridged channel, the good neighbour it copies. A bridge detector sees both as
        bridged; the truth names the copy as the bad one.
    artifacts : pandas.DataFrame
        One row per injected event: ``type`` (one of ``ARTIFACT_TYPES``), ``onset_s``,
        ``duration_s``, ``channels`` (comma-separated names) and ``detail`` (sizes, kinds). For
        blinks and saccades, ``channels`` are those where the artifact reaches 20 % of its peak
        (it is volume-conducted to all); flat and bridged channels are left out of other rows
        (their signal is replaced) and bridged copies are added where their source is listed.
        Bad channels have one ``bad_channel`` row spanning the recording, with the kind in
        ``detail`` (``flat``, ``noisy:broadband,...``, ``noisy:line,...``, ``bridged:to=X``).
    p3_topography : ndarray, shape (64,)
        P3 at each channel (uV) for a P3 of 1 uV: exactly 1.0 at Pz, zero mean (average
        reference).
    n1_topography : ndarray, shape (64,)
        N1 at each channel per uV of ``EEGParams.n1_amplitude_uv``: exactly 1.0 at Oz.
    line_amplitude_uv : ndarray, shape (64,)
        Amplitude (uV, peak) of the line-frequency sinusoid on each channel before its slow
        common modulation (0 on flat channels).
    """

    data: np.ndarray
    sfreq: float
    ch_names: tuple[str, ...]
    bad_channels: dict[str, str]
    bridged_pairs: dict[str, str]
    artifacts: pd.DataFrame
    p3_topography: np.ndarray
    n1_topography: np.ndarray
    line_amplitude_uv: np.ndarray = field(repr=False)

    def to_raw(self) -> mne.io.RawArray:
        """Wrap the data as an MNE Raw with montage; ``info['bads']`` is left empty.

        Returns
        -------
        raw : mne.io.RawArray
            The recording (volts); the bad channels are for the pipeline to find.
        """
        return mne.io.RawArray(self.data, make_info(self.sfreq), verbose=False)


def make_info(sfreq: float = EEG_SFREQ) -> mne.Info:
    """Create the measurement info of the 64-channel cap with the standard_1005 montage.

    Parameters
    ----------
    sfreq : float
        Sampling rate (Hz).

    Returns
    -------
    info : mne.Info
        EEG channels ``EEG_CHANNELS`` with positions in head coordinates (m).
    """
    info = mne.create_info(list(EEG_CHANNELS), float(sfreq), ch_types="eeg")
    info.set_montage(mne.channels.make_standard_montage(MONTAGE_NAME), verbose=False)
    return info


# --------------------------------------------------------------------------- head model


@functools.lru_cache(maxsize=1)
def _head_model() -> tuple[mne.Info, mne.bem.ConductorModel, np.ndarray]:
    """Info, fitted three-layer sphere model and channel positions (m), computed once."""
    info = make_info(EEG_SFREQ)
    sphere = mne.make_sphere_model("auto", "auto", info, verbose=False)
    ch_pos = np.array([ch["loc"][:3] for ch in info["chs"]])
    ch_pos.setflags(write=False)
    return info, sphere, ch_pos


def _inner_radius(sphere: mne.bem.ConductorModel) -> float:
    return float(sphere["layers"][0]["rad"])


def _gain_avg_ref(src: mne.SourceSpaces) -> tuple[np.ndarray, np.ndarray]:
    """Free-orientation EEG gain (V / A m, average reference) and source positions (m)."""
    info, sphere, _ = _head_model()
    fwd = mne.make_forward_solution(
        info, trans=None, src=src, bem=sphere, eeg=True, meg=False, verbose=False
    )
    gain = np.array(fwd["sol"]["data"], dtype=np.float64)
    gain -= gain.mean(axis=0, keepdims=True)
    return gain, np.array(fwd["source_rr"])


@functools.lru_cache(maxsize=4)
def _background_gain(spacing_mm: float, shell_frac: float) -> tuple[np.ndarray, np.ndarray]:
    """Average-referenced gain (64, 3 n_sources) of the background dipole grid, computed once."""
    _, sphere, _ = _head_model()
    src = mne.setup_volume_source_space(
        pos=spacing_mm,
        sphere=sphere,
        exclude=shell_frac * _inner_radius(sphere) * 1e3,
        mindist=5.0,
        verbose=False,
    )
    gain, source_rr = _gain_avg_ref(src)
    gain.setflags(write=False)
    source_rr.setflags(write=False)
    logger.debug("Background leadfield: %d dipoles", source_rr.shape[0])
    return gain, source_rr


@functools.lru_cache(maxsize=64)
def _dipole_topographies_cached(key: tuple[float, ...]) -> np.ndarray:
    arr = np.array(key).reshape(-1, 2, 3)
    positions, orientations = arr[:, 0], arr[:, 1]
    src = mne.setup_volume_source_space(pos=dict(rr=positions, nn=orientations), verbose=False)
    gain, _ = _gain_avg_ref(src)
    topo = np.einsum("ckj,kj->ck", gain.reshape(gain.shape[0], -1, 3), orientations)
    topo.setflags(write=False)
    return topo


def background_topographies(subject: SubjectEEG, params: EEGParams | None = None) -> np.ndarray:
    """Scalp maps of a participant's background sources (average reference, unit norm).

    Parameters
    ----------
    subject : SubjectEEG
        The participant (:func:`draw_subject`).
    params : EEGParams | None
        The parameters the subject was drawn with; None for the defaults.

    Returns
    -------
    topographies : ndarray, shape (64, n_sources)
        One column per background dipole (``subject.source_index``, oriented as
        ``subject.source_orientations``), scaled to unit Euclidean norm; the simulator mixes
        them with ``subject.source_weights`` and the subject's background level.
    """
    params = DEFAULT_PARAMS if params is None else params
    gain, _ = _background_gain(params.background_spacing_mm, params.background_shell_frac)
    cols = gain.reshape(gain.shape[0], -1, 3)[:, subject.source_index, :]
    topo = np.einsum("cks,ks->ck", cols, subject.source_orientations)
    return topo / np.sqrt(np.sum(topo**2, axis=0, keepdims=True))


def _dipole_topographies(positions: np.ndarray, orientations: np.ndarray) -> np.ndarray:
    """Average-referenced scalp topographies (64, k) of fixed dipoles (V / A m)."""
    key = np.stack([positions, orientations], axis=1).ravel()
    return _dipole_topographies_cached(tuple(float(v) for v in key))


def _eye_topographies(ch_pos: np.ndarray) -> dict[str, np.ndarray]:
    """Blink, horizontal- and vertical-EOG topographies (average reference, normalised).

    Each is the potential of a pair of current dipoles in an infinite medium: blinks from
    upward dipoles at the corneas (eyelid sliding over the cornea), saccades from the rotation of
    the corneo-retinal dipoles at the eyeball centres (rightward for HEOG, upward for VEOG).
    """
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}

    def dipole_pair(sources: np.ndarray, axis: int) -> np.ndarray:
        diff = ch_pos[:, None, :] - sources[None, :, :]
        dist = np.linalg.norm(diff, axis=2)
        potential = (diff[:, :, axis] / dist**3).sum(axis=1)
        return potential - potential.mean()

    blink = dipole_pair(_CORNEAS_M, axis=2)
    blink /= 0.5 * (blink[idx["Fp1"]] + blink[idx["Fp2"]])
    veog = dipole_pair(_EYE_CENTRES_M, axis=2)
    veog /= 0.5 * (veog[idx["Fp1"]] + veog[idx["Fp2"]])
    heog = dipole_pair(_EYE_CENTRES_M, axis=0)
    heog /= 0.5 * (heog[idx["F8"]] - heog[idx["F7"]])
    return {"blink": blink, "heog": heog, "veog": veog}


# --------------------------------------------------------------------------- subject


def _unit(vector: np.ndarray) -> np.ndarray:
    return vector / np.linalg.norm(vector)


def _jitter_orientation(
    rng: np.random.Generator, direction: np.ndarray, sd_deg: float
) -> np.ndarray:
    return _unit(_unit(direction) + rng.normal(0.0, np.deg2rad(sd_deg), 3))


def _place(r0: np.ndarray, inner: float, direction: np.ndarray, frac: float) -> np.ndarray:
    return r0 + frac * inner * _unit(direction)


def _clip_inside(position: np.ndarray, r0: np.ndarray, max_radius: float) -> np.ndarray:
    offset = position - r0
    radius = np.linalg.norm(offset)
    return position if radius <= max_radius else r0 + offset * (max_radius / radius)


def draw_subject(rng: np.random.Generator, params: EEGParams | None = None) -> SubjectEEG:
    """Draw the EEG traits of one participant.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of all randomness.
    params : EEGParams | None
        Ranges the traits are drawn from; None for the defaults (``DEFAULT_PARAMS``).

    Returns
    -------
    subject : SubjectEEG
        Alpha peak frequency (Hz) and amplitude (uV), background level (uV) and exponent,
        background sources (grid positions, orientations, weights, rhythms), P3 dipole
        position (m; below the Pz/CPz midpoint at ``p3_depth_frac`` of the inner-skull radius,
        jittered) and orientation (radial, jittered), N1 and alpha dipoles, blink amplitude
        (uV).
    """
    params = DEFAULT_PARAMS if params is None else params
    _, sphere, ch_pos = _head_model()
    r0 = np.asarray(sphere["r0"], dtype=float)
    inner = _inner_radius(sphere)
    max_radius = inner - 0.005
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}
    _, source_rr = _background_gain(params.background_spacing_mm, params.background_shell_frac)

    alpha_freq = float(rng.uniform(*params.alpha_freq_hz))
    alpha_rms = float(rng.uniform(*params.alpha_rms_uv))
    background_rms = float(rng.uniform(*params.background_rms_uv))
    exponent = float(rng.uniform(*params.aperiodic_exponent))
    n_sources = min(int(params.background_n_sources), source_rr.shape[0])
    source_index = np.sort(rng.choice(source_rr.shape[0], size=n_sources, replace=False))
    source_ori = np.array(
        [
            _jitter_orientation(rng, source_rr[i] - r0, params.background_orientation_deg)
            for i in source_index
        ]
    ).reshape(n_sources, 3)
    weights = rng.lognormal(0.0, params.source_weight_sigma, n_sources)
    rhythmic = rng.random(n_sources) < params.background_rhythmic_fraction
    bands = np.asarray(params.background_rhythm_hz, dtype=float).reshape(-1, 2)
    band = bands[rng.integers(0, len(bands), n_sources)]
    rhythm_hz = np.where(rhythmic, rng.uniform(band[:, 0], band[:, 1]), 0.0)

    p3_dir = 0.5 * (ch_pos[idx["Pz"]] + ch_pos[idx["CPz"]]) - r0
    p3_pos = _place(r0, inner, p3_dir, params.p3_depth_frac)
    p3_pos = _clip_inside(p3_pos + rng.normal(0.0, params.p3_position_jitter_m, 3), r0, max_radius)
    p3_ori = _jitter_orientation(rng, p3_pos - r0, params.p3_orientation_jitter_deg)

    n1_dir = ch_pos[idx["Oz"]] - r0
    n1_pos = _place(r0, inner, n1_dir, 0.75)
    n1_pos = _clip_inside(n1_pos + rng.normal(0.0, 0.005, 3), r0, max_radius)
    n1_ori = _jitter_orientation(rng, -(n1_pos - r0), 10.0)

    alpha_pos = np.empty((2, 3))
    alpha_ori = np.empty((2, 3))
    for k, name in enumerate(("PO3", "PO4")):
        pos = _place(r0, inner, ch_pos[idx[name]] - r0, 0.7) + rng.normal(0.0, 0.005, 3)
        alpha_pos[k] = _clip_inside(pos, r0, max_radius)
        alpha_ori[k] = _jitter_orientation(rng, alpha_pos[k] - r0, 20.0)

    blink = float(rng.uniform(*params.blink_amplitude_uv))
    return SubjectEEG(
        alpha_freq_hz=alpha_freq,
        alpha_rms_uv=alpha_rms,
        alpha_positions_m=alpha_pos,
        alpha_orientations=alpha_ori,
        background_rms_uv=background_rms,
        aperiodic_exponent=exponent,
        source_index=source_index,
        source_orientations=source_ori,
        source_weights=weights,
        source_rhythm_hz=rhythm_hz,
        p3_position_m=p3_pos,
        p3_orientation=p3_ori,
        n1_position_m=n1_pos,
        n1_orientation=n1_ori,
        blink_amplitude_uv=blink,
    )


# --------------------------------------------------------------------------- signal helpers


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


def _window(onset_s: float, duration_s: float, sfreq: float, n: int) -> tuple[int, int]:
    """Samples [start, stop) whose times lie in [onset, onset + duration]."""
    start = max(int(np.ceil(onset_s * sfreq - 1e-9)), 0)
    stop = min(int(np.floor((onset_s + duration_s) * sfreq + 1e-9)) + 1, n)
    return start, stop


def _channel_list(names: list[str] | tuple[str, ...]) -> str:
    return ",".join(names)


def _require_columns(frame: pd.DataFrame, columns: tuple[str, ...], what: str) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise ValueError(
            f"{what} lacks column(s) {missing}; it has {list(frame.columns)}: pass a DataFrame "
            f"with columns {list(columns)}"
        )


def _as_frame(frame: pd.DataFrame | None, columns: tuple[str, ...], what: str) -> pd.DataFrame:
    if frame is None or (len(frame) == 0 and len(frame.columns) == 0):
        return pd.DataFrame({c: pd.Series(dtype=float) for c in columns})
    _require_columns(frame, columns, what)
    return frame


def _check_onsets(onsets: np.ndarray, duration_s: float, what: str) -> None:
    bad = ~np.isfinite(onsets) | (onsets < 0) | (onsets >= duration_s)
    if bad.any():
        raise ValueError(
            f"{what}: {int(bad.sum())} onset(s) outside [0, {duration_s}) s, first "
            f"{onsets[bad][0]!r}: drop them or lengthen duration_s"
        )


# --------------------------------------------------------------------------- simulator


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


def simulate_eeg(
    *,
    duration_s: float,
    erp_events: pd.DataFrame | None,
    blinks: pd.DataFrame | None,
    saccades: pd.DataFrame | None,
    rng: np.random.Generator,
    subject: SubjectEEG,
    params: EEGParams | None = None,
    sfreq: float = EEG_SFREQ,
    verbose: bool = False,
) -> EEGResult:
    """Simulate one 64-channel EEG recording with known ERPs, artifacts and bad channels.

    Signal model (the sum of the components below; amplitudes in uV until the final conversion
    to volts):

    1. **Bad channels** (chosen first so that other artifacts can avoid them): 1-3
       (``n_bad_channels``) of the channels outside ``protected_channels`` (never Fp1, Fp2, F7,
       F8, Cz, Pz, CPz), each ``flat`` (whole recording replaced by ``flat_noise_uv`` = 0.1 uV
       white noise), ``noisy`` (extra noise of ``noisy_factor`` = 5-10 times the channel's RMS;
       broadband with a 1/f power spectrum from 1 Hz to 0.45 sfreq, or, with probability
       ``noisy_line_fraction``, a line-frequency sinusoid in phase with the channel's line
       noise) or ``bridged`` (copy of the nearest channel that is neither bad nor protected,
       plus ``bridge_noise_uv`` = 0.2 uV white noise). Applied last, to the finished signal.
    2. **Background**: ``background_n_sources`` (30) fixed dipoles of the subject, at positions
       drawn from an 18 mm grid in the cortical shell of a three-layer sphere head model
       fitted to the montage (MNE forward model), oriented radially with 30 degrees of
       jitter, each with its own independent time course: 70 % broadband with power spectrum
       ``1 / (f**2 + 1) ** (beta / 2)``, 30 % rhythmic (theta 4-7 Hz or beta 14-25 Hz,
       spectral peak of 10 % relative width). Every course is multiplied by its own slow
       (< 0.5 Hz) log-normal envelope (log-SD 0.6 broadband, 1.0 rhythmic: bursts), which
       makes it super-Gaussian, and scaled to unit RMS times the subject's log-normal
       ``source_weights``; the sum is scaled so that the median channel RMS is
       ``background_rms_uv``. Like the brain components of real EEG, these are dipolar and
       independent, so ICA can unmix them (a sum of hundreds of Gaussian dipoles it cannot).
    3. **Alpha**: two parieto-occipital dipoles (below PO3 and PO4) with independent narrowband
       activity (Gaussian spectral peak at the subject's ``alpha_freq_hz``, sd 0.8 Hz) whose
       amplitude waxes and wanes with a shared log-normal envelope (< 0.2 Hz); RMS
       ``alpha_rms_uv`` at the channel where alpha is largest.
    4. **P3**: for each ``erp_events`` row, a Gaussian (FWHM ``p3_fwhm_s`` = 150 ms) peaking at
       ``onset_s + p3_latency_s`` from one radial dipole below the Pz/CPz midpoint, with the
       subject's position and orientation jitter. Its topography is average-referenced and
       normalised so that the peak at Pz is exactly ``p3_amplitude_uv`` (continuous-time peak,
       before any noise; the sampled peak is within 1e-4 of it). The topography is broad and
       centro-parietal, usually largest at CPz (1.1-1.3 times Pz), negative frontally and
       temporally. Rows whose ``trial_type`` is ``"visual_onset"`` carry no P3.
    5. **Visual N1**: at every row's onset, a Gaussian (FWHM 60 ms) at ``n1_latency_s`` (170 ms)
       from an inward occipital dipole, ``n1_amplitude_uv`` (-2 uV) at Oz, the same in every
       trial.
    6. **Blinks**: at each ``blinks`` row, a smooth bump exactly from ``onset_s`` to
       ``onset_s + duration_s`` (zero outside; rises to its peak at 40 % of the duration), of
       peak ``blink_amplitude_uv`` (subject, 100-200 uV, jittered 10 % per blink) as the mean of
       Fp1/Fp2; topography of upward dipoles at the corneas (decays with distance from the eyes,
       slightly negative posteriorly in the average reference).
    7. **Saccades**: the eye position ramps linearly by ``dx_deg`` / ``dy_deg`` over each
       saccade and then holds (steps, and boxes for there-and-back sequences), relaxing to
       primary gaze with time constant ``eog_relax_s`` (10 s). Rightward ``dx_deg`` makes F8
       (and FT10) positive and F7 (and FT9) negative by ``heog_uv_per_deg`` (15 uV/deg);
       upward gaze (negative ``dy_deg``: y points down, as on the display) makes Fp1/Fp2
       positive by ``veog_uv_per_deg`` (10 uV/deg).
    8. **Muscle bursts**: Poisson, ``muscle_rate_per_min`` (3/min), 0.5-2 s, centred on a
       temporal channel (``MUSCLE_CHANNELS``) and decaying over neighbours; 20-150 Hz band-passed
       noise (half shared, half per channel) with a Tukey envelope, 10-40 uV RMS at the centre.
    9. **Electrode pops**: Poisson, 1/min, on one good, unprotected channel: a step of 50-300 uV
       (random sign) decaying exponentially (0.1-1 s), listed with a duration of 7 time
       constants.
    10. **Drifts**: per channel, Gaussian noise with a 1/f**2 power spectrum below 0.5 Hz, 2-8 uV
        RMS.
    11. **Line noise**: per channel, amplitude 5-20 uV at ``line_freq_hz`` (50 Hz) with a
        common phase plus per-channel jitter (sd 0.3 rad) and a slow common amplitude
        modulation (15 %), plus a second harmonic at 10-30 % of that amplitude.
    12. **Amplifier and electrode noise**: white, ``sensor_noise_uv`` (0.5 uV) RMS, plus 1/f
        (from 0.5 Hz), ``electrode_noise_uv`` (1.5 uV) RMS, independent on every channel: the
        part of the data no spatial filter can explain (it keeps the data at full rank).

    Items 2-7 are volume-conducted and average-referenced (zero channel mean); items 8-12 and
    the bad channels are local to their channels and added after referencing, so the written
    data's channel mean is not exactly zero. Events running past the end are cut at the end.

    ``rng`` only seeds one independent stream per component (it advances by the same 10 draws
    whatever the inputs), so two calls from the same state that differ in one input (say, the
    blinks) give data that differ only by that component, except on a noisy channel, whose
    extra noise scales with the channel's own RMS.

    Parameters
    ----------
    duration_s : float
        Length of the recording (s); ``n_samples = round(duration_s * sfreq)``.
    erp_events : pandas.DataFrame | None
        One row per trial: ``onset_s`` (s), ``p3_amplitude_uv`` (uV at Pz), ``p3_latency_s``
        (s after onset); optional ``trial_type`` (rows ``"visual_onset"`` get only the N1).
    blinks : pandas.DataFrame | None
        ``onset_s`` (s), ``duration_s`` (s) of each blink.
    saccades : pandas.DataFrame | None
        ``onset_s`` (s), ``duration_s`` (s), ``dx_deg`` (degrees, positive rightward),
        ``dy_deg`` (degrees, positive DOWNWARD, the display convention of
        ``cogdata.scene.gaze``).
    rng : numpy.random.Generator
        Source of all randomness; the same state gives identical output bytes.
    subject : SubjectEEG
        The participant's traits (:func:`draw_subject`).
    params : EEGParams | None
        Simulation parameters, None for the defaults; must be those ``subject`` was drawn
        with.
    sfreq : float
        Sampling rate (Hz).
    verbose : bool
        Log a summary at INFO level (otherwise DEBUG).

    Returns
    -------
    result : EEGResult
        Data in volts and the ground truth (bad channels, artifact table, P3 and N1
        topographies, line-noise amplitudes).
    """
    params = DEFAULT_PARAMS if params is None else params
    level = logging.INFO if verbose else logging.DEBUG
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s={duration_s!r}: pass a positive number of seconds")
    if not (np.isfinite(sfreq) and sfreq > 0):
        raise ValueError(f"sfreq={sfreq!r}: pass a positive sampling rate in Hz")
    n_samples = int(round(duration_s * sfreq))
    if n_samples < 2:
        raise ValueError(f"duration_s={duration_s} at sfreq={sfreq} gives under 2 samples")
    gain, _ = _background_gain(params.background_spacing_mm, params.background_shell_frac)
    n_grid = gain.shape[1] // 3
    if subject.source_index.size and int(subject.source_index.max()) >= n_grid:
        raise ValueError(
            f"subject.source_index reaches {int(subject.source_index.max())}, but the "
            f"background grid of these params has {n_grid} positions: draw the subject with "
            "the same EEGParams"
        )

    erp_events = _as_frame(erp_events, ("onset_s", "p3_amplitude_uv", "p3_latency_s"), "erp_events")
    blinks = _as_frame(blinks, ("onset_s", "duration_s"), "blinks")
    saccades = _as_frame(saccades, ("onset_s", "duration_s", "dx_deg", "dy_deg"), "saccades")
    erp_onsets = erp_events["onset_s"].to_numpy(dtype=float)
    _check_onsets(erp_onsets, duration_s, "erp_events")
    if "trial_type" in erp_events.columns:
        has_p3 = (erp_events["trial_type"] != VISUAL_ONSET).to_numpy()
    else:
        has_p3 = np.ones(len(erp_events), dtype=bool)
    p3_amp = erp_events["p3_amplitude_uv"].to_numpy(dtype=float)[has_p3]
    p3_lat = erp_events["p3_latency_s"].to_numpy(dtype=float)[has_p3]
    if not (np.all(np.isfinite(p3_amp)) and np.all(np.isfinite(p3_lat)) and np.all(p3_lat > 0)):
        raise ValueError(
            "erp_events: p3_amplitude_uv must be finite and p3_latency_s positive on every "
            "brake trial; mark N1-only rows with trial_type='visual_onset'"
        )
    blink_on = blinks["onset_s"].to_numpy(dtype=float)
    blink_dur = blinks["duration_s"].to_numpy(dtype=float)
    sacc_on = saccades["onset_s"].to_numpy(dtype=float)
    sacc_dur = saccades["duration_s"].to_numpy(dtype=float)
    sacc_dx = saccades["dx_deg"].to_numpy(dtype=float)
    sacc_dy = saccades["dy_deg"].to_numpy(dtype=float)
    _check_onsets(blink_on, duration_s, "blinks")
    _check_onsets(sacc_on, duration_s, "saccades")
    for what, dur in (("blinks", blink_dur), ("saccades", sacc_dur)):
        if not np.all(np.isfinite(dur) & (dur > 0)):
            raise ValueError(f"{what}: every duration_s must be positive and finite")
    if not (np.all(np.isfinite(sacc_dx)) and np.all(np.isfinite(sacc_dy))):
        raise ValueError("saccades: dx_deg and dy_deg must be finite")

    _, sphere, ch_pos = _head_model()
    idx = {name: i for i, name in enumerate(EEG_CHANNELS)}
    n_ch = len(EEG_CHANNELS)
    # one independent stream per component, seeded from ``rng`` (which advances by a fixed
    # number of draws): the number of events of one kind does not change any other component
    seeds = rng.integers(0, 2**63 - 1, size=len(_Streams._fields), dtype=np.int64)
    streams = _Streams(*(np.random.default_rng(int(seed)) for seed in seeds))
    nyquist = 0.5 * sfreq
    rows: list[dict[str, object]] = []

    # ---- fixed topographies (no randomness)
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
    eye = _eye_topographies(ch_pos)

    # ---- 1. bad channels (chosen first, applied last)
    bad, pairs = _choose_bad_channels(streams.bad_channels, params, ch_pos)
    replaced = {name for name, kind in bad.items() if kind in ("flat", "bridged")}

    def with_copies(names: list[str]) -> list[str]:
        """Channels that show an artifact: the injected ones and the bridged copies of them."""
        shown = [c for c in names if c not in replaced]
        shown += [copy for copy, source in pairs.items() if source in shown]
        return sorted(shown, key=idx.__getitem__)

    data = np.zeros((n_ch, n_samples), dtype=np.float64)

    # ---- 2. background: a few dozen fixed dipoles, each with its own non-Gaussian time course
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
                streams.background, 1, n_samples, sfreq,
                lambda f, fc=freq: np.exp(-0.25 * ((f - fc) / (0.1 * fc)) ** 2),
            )[0]  # fmt: skip
            depth = depth_rhythm
        else:
            course = _colored_noise(streams.background, 1, n_samples, sfreq, aperiodic)[0]
            depth = depth_broad
        env = _colored_noise(
            streams.background, 1, n_samples, sfreq, lambda f: np.exp(-0.25 * (f / env_hz) ** 2)
        )[0]
        course *= np.exp(depth * env)
        series[k] = course / (np.sqrt(np.mean(course**2)) + 1e-30)
    _add_mixed(data, mixing, series)
    del series

    # ---- 3.-7. rank-one volume-conducted sources: alpha, P3, N1, blink, HEOG, VEOG; rows 7-10
    # hold the line noise (11.), so that all fixed-topography sources are mixed in one pass
    courses = np.zeros((11, n_samples))
    fa, bw = subject.alpha_freq_hz, params.alpha_bandwidth_hz
    courses[0:2] = _colored_noise(
        streams.alpha, 2, n_samples, sfreq, lambda f: np.exp(-0.25 * ((f - fa) / bw) ** 2)
    )
    env_bw = params.alpha_envelope_hz
    envelope = _colored_noise(
        streams.alpha, 1, n_samples, sfreq, lambda f: np.exp(-0.25 * (f / env_bw) ** 2)
    )
    envelope = np.exp(params.alpha_envelope_depth * envelope[0])
    envelope /= np.sqrt(np.mean(envelope**2))
    courses[0:2] *= envelope

    _gaussian_train(courses[2], sfreq, erp_onsets[has_p3] + p3_lat, p3_amp, params.p3_fwhm_s)
    if params.n1_amplitude_uv != 0.0 and erp_onsets.size:
        _gaussian_train(
            courses[3],
            sfreq,
            erp_onsets + params.n1_latency_s,
            np.full(erp_onsets.size, params.n1_amplitude_uv),
            params.n1_fwhm_s,
        )

    blink_amp = subject.blink_amplitude_uv * np.clip(
        1.0 + params.blink_amplitude_jitter * streams.blinks.standard_normal(blink_on.size),
        0.3,
        None,
    )
    peak = params.blink_peak_frac
    fall = 3.0  # bump u**rise (1 - u)**fall peaks at u = rise / (rise + fall) = peak
    rise = fall * peak / (1.0 - peak)
    blink_channels = _channel_list(
        with_copies([c for c, v in zip(EEG_CHANNELS, eye["blink"], strict=True) if abs(v) >= 0.2])
    )
    for onset, dur, amp in zip(blink_on, blink_dur, blink_amp, strict=True):
        start, stop = _window(onset, dur, sfreq, n_samples)
        u_frac = np.clip((np.arange(start, stop) / sfreq - onset) / dur, 0.0, 1.0)
        bump = u_frac**rise * (1.0 - u_frac) ** fall / (peak**rise * (1.0 - peak) ** fall)
        courses[4, start:stop] += amp * bump
        rows.append(
            dict(type="blink", onset_s=onset, duration_s=dur, channels=blink_channels,
                 detail=f"amplitude_uv={amp:.1f}")
        )  # fmt: skip

    increments = np.zeros((2, n_samples))
    for onset, dur, dx, dy in zip(sacc_on, sacc_dur, sacc_dx, sacc_dy, strict=True):
        start, stop = _window(onset, dur, sfreq, n_samples)
        # ramp 0 -> 1 across the saccade, evaluated at samples start-1 .. stop (held after)
        t = np.arange(start - 1, min(stop + 1, n_samples)) / sfreq
        ramp = np.clip((t - onset) / dur, 0.0, 1.0)
        step = np.diff(ramp)
        increments[0, start : start + step.size] += dx * step
        increments[1, start : start + step.size] -= dy * step  # upward angle; dy points down
        combined = (
            params.heog_uv_per_deg * dx * eye["heog"] - params.veog_uv_per_deg * dy * eye["veog"]
        )
        peak_abs = np.max(np.abs(combined))
        names = (
            [c for c, v in zip(EEG_CHANNELS, combined, strict=True) if abs(v) >= 0.2 * peak_abs]
            if peak_abs > 0
            else []
        )
        rows.append(
            dict(type="saccade", onset_s=onset, duration_s=dur,
                 channels=_channel_list(with_copies(names)),
                 detail=f"dx_deg={dx:.3f},dy_deg={dy:.3f}")
        )  # fmt: skip
    leak = np.exp(-1.0 / (params.eog_relax_s * sfreq)) if np.isfinite(params.eog_relax_s) else 1.0
    courses[5:7] = scipy.signal.lfilter([1.0], [1.0, -leak], increments, axis=1)
    del increments

    # ---- 11. line noise (fundamental and second harmonic), mixed with the rank-one sources
    line_amp = streams.line.uniform(*params.line_amplitude_uv, n_ch)
    common_phase = float(streams.line.uniform(0.0, 2.0 * np.pi))
    phase = common_phase + params.line_phase_jitter_rad * streams.line.standard_normal(n_ch)
    harmonic = line_amp * streams.line.uniform(*params.line_harmonic_ratio, n_ch)
    phase2 = 2.0 * phase + params.line_phase_jitter_rad * streams.line.standard_normal(n_ch)
    modulation = _colored_noise(
        streams.line, 1, n_samples, sfreq, lambda f: np.exp(-0.25 * (f / 0.05) ** 2)
    )
    modulation = 1.0 + params.line_modulation * modulation[0]
    times = np.arange(n_samples) / sfreq
    omega = 2.0 * np.pi * params.line_freq_hz
    line_mix = np.zeros((n_ch, 4))  # sin(k w t + ph) = sin(k w t) cos(ph) + cos(k w t) sin(ph)
    for k, (amp, ph) in enumerate(((line_amp, phase), (harmonic, phase2))):
        if (k + 1) * params.line_freq_hz < nyquist:
            line_mix[:, 2 * k] = amp * np.cos(ph)
            line_mix[:, 2 * k + 1] = amp * np.sin(ph)
            courses[7 + 2 * k] = modulation * np.sin((k + 1) * omega * times)
            courses[8 + 2 * k] = modulation * np.cos((k + 1) * omega * times)
    if params.line_freq_hz >= nyquist:
        line_amp = np.zeros(n_ch)
    del times

    rank_one = np.column_stack(
        [
            alpha_topo[:, 0],
            alpha_topo[:, 1],
            p3_topo,
            n1_topo,
            eye["blink"],
            params.heog_uv_per_deg * eye["heog"],
            params.veog_uv_per_deg * eye["veog"],
            line_mix,
        ]
    )
    _add_mixed(data, rank_one, courses)
    del courses

    # ---- 8. muscle bursts on temporal channels
    duration_min = duration_s / 60.0
    low, high = params.muscle_band_hz[0], min(params.muscle_band_hz[1], 0.45 * sfreq)
    n_muscle = (
        int(streams.muscle.poisson(params.muscle_rate_per_min * duration_min)) if low < high else 0
    )
    if n_muscle:
        sos = scipy.signal.butter(4, [low, high], btype="bandpass", fs=sfreq, output="sos")
    for _ in range(n_muscle):
        centre = MUSCLE_CHANNELS[int(streams.muscle.integers(len(MUSCLE_CHANNELS)))]
        dur = float(streams.muscle.uniform(*params.muscle_duration_s))
        onset = float(streams.muscle.uniform(0.0, max(duration_s - dur, 0.0)))
        rms = float(streams.muscle.uniform(*params.muscle_rms_uv))
        weight = np.exp(
            -np.linalg.norm(ch_pos - ch_pos[idx[centre]], axis=1) / params.muscle_spread_m
        )
        weight /= weight[idx[centre]]
        chans = [i for i in np.flatnonzero(weight >= 0.2) if EEG_CHANNELS[i] not in replaced]
        start, stop = _window(onset, dur, sfreq, n_samples)
        length = stop - start
        if length < 2 or not chans:
            continue
        noise = streams.muscle.standard_normal((len(chans) + 1, length + 2 * int(sfreq // 10)))
        noise = scipy.signal.sosfiltfilt(sos, noise, axis=1)[:, int(sfreq // 10) :][:, :length]
        noise /= noise.std(axis=1, keepdims=True) + 1e-12
        burst = np.sqrt(0.5) * (noise[:1] + noise[1:])  # half shared, half per channel
        burst *= scipy.signal.windows.tukey(length, 0.3)[None, :]
        data[chans, start:stop] += (rms * weight[chans])[:, None] * burst
        rows.append(
            dict(type="muscle", onset_s=onset, duration_s=dur,
                 channels=_channel_list(with_copies([EEG_CHANNELS[i] for i in chans])),
                 detail=f"centre={centre},rms_uv={rms:.1f}")
        )  # fmt: skip

    # ---- 9. electrode pops on good, unprotected channels
    pop_pool = [c for c in EEG_CHANNELS if c not in bad and c not in params.protected_channels]
    n_pops = int(streams.pops.poisson(params.pop_rate_per_min * duration_min))
    for _ in range(n_pops):
        name = pop_pool[int(streams.pops.integers(len(pop_pool)))]
        onset = float(streams.pops.uniform(0.0, duration_s))
        amp = float(streams.pops.uniform(*params.pop_amplitude_uv)) * (
            1.0 if streams.pops.random() < 0.5 else -1.0
        )
        tau = float(streams.pops.uniform(*params.pop_decay_s))
        start, stop = _window(onset, 7.0 * tau, sfreq, n_samples)
        t = np.arange(start, stop) / sfreq - onset
        data[idx[name], start:stop] += amp * np.exp(-t / tau)
        rows.append(
            dict(type="pop", onset_s=onset, duration_s=7.0 * tau,
                 channels=_channel_list(with_copies([name])),
                 detail=f"amplitude_uv={amp:.1f},decay_s={tau:.3f}")
        )  # fmt: skip

    # ---- 10. slow drifts, per channel
    fmax = params.drift_max_hz

    def drift_spectrum(f: np.ndarray) -> np.ndarray:
        taper = np.clip((fmax - f) / (0.5 * fmax), 0.0, 1.0)  # linear roll-off to fmax
        with np.errstate(divide="ignore"):
            return np.where(f > 0, taper / np.maximum(f, 1e-12), 0.0)

    drift_rms = streams.drift.uniform(*params.drift_rms_uv, n_ch)
    for start in range(0, n_ch, _SERIES_BLOCK):
        stop = min(start + _SERIES_BLOCK, n_ch)
        series = _colored_noise(
            streams.drift, stop - start, n_samples, sfreq, drift_spectrum, dtype=np.float32
        )
        data[start:stop] += drift_rms[start:stop, None] * series

    # ---- 12. amplifier noise (white) and electrode noise (1/f from 0.5 Hz), per channel
    def electrode_spectrum(f: np.ndarray) -> np.ndarray:
        return np.where(f >= 0.5, 1.0 / np.sqrt(np.maximum(f, 0.5)), 0.0)

    for start in range(0, n_ch, _SERIES_BLOCK):
        stop = min(start + _SERIES_BLOCK, n_ch)
        noise = streams.sensor.standard_normal((stop - start, n_samples), dtype=np.float32)
        data[start:stop] += params.sensor_noise_uv * noise
        if params.electrode_noise_uv > 0:
            noise = _colored_noise(
                streams.sensor, stop - start, n_samples, sfreq, electrode_spectrum,
                dtype=np.float32,
            )  # fmt: skip
            data[start:stop] += params.electrode_noise_uv * noise

    # ---- 1. (applied) bad channels
    hf_edge = 0.45 * sfreq

    def broadband(f: np.ndarray) -> np.ndarray:
        return np.where((f >= 1.0) & (f <= hf_edge), 1.0 / np.sqrt(np.maximum(f, 1.0)), 0.0)

    line_amplitude_uv = line_amp.copy()
    for name, kind in bad.items():
        ch = idx[name]
        detail = kind
        if kind == "noisy":
            factor = float(streams.bad_signals.uniform(*params.noisy_factor))
            own_rms = float(np.std(data[ch]))
            if (
                streams.bad_signals.random() < params.noisy_line_fraction
                and params.line_freq_hz < nyquist
            ):
                extra = factor * own_rms * np.sqrt(2.0)  # sinusoid of RMS factor * own_rms
                t = np.arange(n_samples) / sfreq
                data[ch] += extra * np.sin(omega * t + phase[ch])
                line_amplitude_uv[ch] += extra
                detail = f"noisy:line,extra_amplitude_uv={extra:.1f}"
            else:
                noise = _colored_noise(streams.bad_signals, 1, n_samples, sfreq, broadband)[0]
                data[ch] += factor * own_rms * noise
                detail = f"noisy:broadband,factor={factor:.2f}"
        elif kind == "flat":
            data[ch] = params.flat_noise_uv * streams.bad_signals.standard_normal(n_samples)
            line_amplitude_uv[ch] = 0.0
        else:  # bridged
            source = pairs[name]
            noise = streams.bad_signals.standard_normal(n_samples)
            data[ch] = data[idx[source]] + params.bridge_noise_uv * noise
            line_amplitude_uv[ch] = line_amplitude_uv[idx[source]]
            detail = f"bridged:to={source}"
        rows.append(
            dict(type="bad_channel", onset_s=0.0, duration_s=float(duration_s), channels=name,
                 detail=detail)
        )  # fmt: skip

    data *= _UV
    artifacts = pd.DataFrame(rows, columns=["type", "onset_s", "duration_s", "channels", "detail"])
    artifacts = artifacts.sort_values(["onset_s", "type"], kind="stable").reset_index(drop=True)
    artifacts["onset_s"] = artifacts["onset_s"].astype(float)
    artifacts["duration_s"] = artifacts["duration_s"].astype(float)
    logger.log(
        level,
        "Simulated %.1f s of EEG at %g Hz: %d P3 trials, %d blinks, %d saccades, %d muscle "
        "bursts, %d pops, bad channels %s",
        duration_s, sfreq, int(has_p3.sum()), blink_on.size, sacc_on.size, n_muscle, n_pops, bad,
    )  # fmt: skip
    return EEGResult(
        data=data,
        sfreq=float(sfreq),
        ch_names=tuple(EEG_CHANNELS),
        bad_channels=bad,
        bridged_pairs=pairs,
        artifacts=artifacts,
        p3_topography=p3_topo,
        n1_topography=n1_topo,
        line_amplitude_uv=line_amplitude_uv,
    )
