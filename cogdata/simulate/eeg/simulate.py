"""The EEG simulator's entry point: :func:`simulate_eeg` and the :class:`EEGResult` it returns.

:func:`simulate_eeg` checks its inputs, seeds one random stream per component and adds the
components in the order of its signal model: bad channels chosen (:mod:`.bad_channels`), the
background, alpha, P3 and N1 (:mod:`.brain`), blinks and saccades (:mod:`.artifacts`) and line
noise (:mod:`.noise`) mixed through their scalp maps (:mod:`.head`), then muscle bursts and pops
(:mod:`.artifacts`), drifts and amplifier noise (:mod:`.noise`), and last the bad channels'
signals. The participant comes from :mod:`.subject`, the parameters from :mod:`.params`.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field
from typing import NamedTuple

import mne
import numpy as np
import pandas as pd

from cogdata.layout import EEG_CHANNELS, EEG_SFREQ

from .artifacts import add_blinks, add_muscle, add_pops, saccade_courses
from .bad_channels import (
    _choose_bad_channels,
    apply_bad_channels,
    replaced_channels,
    shown_channels,
)
from .brain import add_background, alpha_courses, brain_topographies, erp_courses
from .head import _background_gain, _eye_topographies, _head_model, make_info
from .noise import _add_mixed, add_drifts, add_sensor_noise, line_noise
from .params import DEFAULT_PARAMS, VISUAL_ONSET, EEGParams
from .subject import SubjectEEG

#: One logger for the whole simulator (the name its log lines have always carried).
logger = logging.getLogger("cogdata.simulate.eeg")

_UV = 1e-6  # volts per microvolt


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
        Each bad channel and its kind (one of ``BAD_CHANNEL_KINDS``).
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
       plus ``bridge_noise_uv`` = 0.2 uV white noise); the kinds of the ``study`` realism
       level (:mod:`cogdata.simulate.realism`, which also empties ``protected_channels``) add
       ``moderate`` (2-3x the channel's RMS), ``intermittent`` (noisy 5-10x for stretches,
       one ``bad_channel`` row per stretch), ``drifting`` (30-100 uV of slow drift) and
       ``pop_heavy`` (10-30 pops/min). Applied last, to the finished signal.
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

    ch_pos = _head_model()[2]
    n_ch = len(EEG_CHANNELS)
    # one independent stream per component, seeded from ``rng`` (which advances by a fixed
    # number of draws): the number of events of one kind does not change any other component
    seeds = rng.integers(0, 2**63 - 1, size=len(_Streams._fields), dtype=np.int64)
    streams = _Streams(*(np.random.default_rng(int(seed)) for seed in seeds))
    rows: list[dict[str, object]] = []

    # ---- fixed topographies (no randomness)
    p3_topo, n1_topo, alpha_topo = brain_topographies(subject)
    eye = _eye_topographies(ch_pos)

    # ---- 1. bad channels (chosen first, applied last)
    bad, pairs = _choose_bad_channels(streams.bad_channels, params, ch_pos)
    replaced = replaced_channels(bad)
    with_copies = functools.partial(shown_channels, replaced=replaced, pairs=pairs)

    data = np.zeros((n_ch, n_samples), dtype=np.float64)

    # ---- 2. background: a few dozen fixed dipoles, each with its own non-Gaussian time course
    add_background(data, streams.background, subject, params, sfreq)

    # ---- 3.-7. rank-one volume-conducted sources: alpha, P3, N1, blink, HEOG, VEOG; rows 7-10
    # hold the line noise (11.), so that all fixed-topography sources are mixed in one pass
    courses = np.zeros((11, n_samples))
    alpha_courses(courses[0:2], streams.alpha, subject, params, sfreq)
    erp_courses(courses[2], courses[3], erp_onsets, has_p3, p3_amp, p3_lat, params, sfreq)
    rows += add_blinks(
        courses[4], streams.blinks, blink_on, blink_dur, subject, params, sfreq, eye, with_copies
    )
    rows += saccade_courses(
        courses[5:7], sacc_on, sacc_dur, sacc_dx, sacc_dy, params, sfreq, eye, with_copies
    )
    # ---- 11. line noise (fundamental and second harmonic), mixed with the rank-one sources
    line = line_noise(courses[7:11], streams.line, params, sfreq)
    rank_one = np.column_stack(
        [
            alpha_topo[:, 0],
            alpha_topo[:, 1],
            p3_topo,
            n1_topo,
            eye["blink"],
            params.heog_uv_per_deg * eye["heog"],
            params.veog_uv_per_deg * eye["veog"],
            line.mixing,
        ]
    )
    _add_mixed(data, rank_one, courses)
    del courses

    # ---- 8. muscle bursts on temporal channels; 9. electrode pops on good, unprotected channels
    muscle_rows, n_muscle = add_muscle(
        data, streams.muscle, params, sfreq, duration_s, ch_pos, replaced, with_copies
    )
    pop_rows, n_pops = add_pops(data, streams.pops, params, sfreq, duration_s, bad, with_copies)
    rows += muscle_rows + pop_rows
    # ---- 10. slow drifts, per channel
    add_drifts(data, streams.drift, params, sfreq)
    # ---- 12. amplifier noise (white) and electrode noise (1/f from 0.5 Hz), per channel
    add_sensor_noise(data, streams.sensor, params, sfreq)
    # ---- 1. (applied) bad channels
    line_amplitude_uv, bad_rows = apply_bad_channels(
        data, streams.bad_signals, bad, pairs, line, params, sfreq, duration_s
    )
    rows += bad_rows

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
