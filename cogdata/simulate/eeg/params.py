"""Parameters of the EEG simulator: :class:`EEGParams` (every knob, with its default) and the
constants naming channels, bad-channel kinds and artifact types.

Drawn from by :mod:`.subject` (a participant's traits) and by the recording-level steps in
:mod:`.brain`, :mod:`.noise`, :mod:`.artifacts` and :mod:`.bad_channels`, which
:func:`~cogdata.simulate.eeg.simulate_eeg` (:mod:`.simulate`) runs in turn.
"""

from __future__ import annotations

from dataclasses import dataclass

from cogdata.layout import EEG_CHANNELS, LINE_FREQ

#: Channels that are never made bad: the blink/EOG channels (so that detectors' false positives
#: on them can be checked) and the P3 channels.
PROTECTED_CHANNELS = ("Fp1", "Fp2", "F7", "F8", "Cz", "Pz", "CPz")
#: Kinds of bad channel the simulator injects (values of ``EEGResult.bad_channels``): the
#: extreme ones (flat, noisy 5-10x, bridged) and the milder or passing faults of the ``study``
#: realism level (moderate 2-3x, intermittent, drifting, pop-heavy).
BAD_CHANNEL_KINDS = (
    "flat", "noisy", "bridged", "moderate", "intermittent", "drifting", "pop_heavy",
)  # fmt: skip
#: The kinds drawn by default (:class:`EEGParams`).
DEFAULT_BAD_CHANNEL_KINDS = ("flat", "noisy", "bridged")
#: Values of the ``type`` column of ``EEGResult.artifacts``.
ARTIFACT_TYPES = ("blink", "saccade", "muscle", "pop", "bad_channel")
#: Channels on which muscle bursts are centred (temporalis / masseter sites).
MUSCLE_CHANNELS = ("FT9", "FT7", "T7", "TP7", "TP9", "FT10", "FT8", "T8", "TP8", "TP10")
#: ``trial_type`` of ``erp_events`` rows that carry only the visual N1 (no P3).
VISUAL_ONSET = "visual_onset"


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
    moderate_factor : tuple of float
        A ``moderate`` channel's RMS relative to its own clean RMS (2-3x): broadband 1/f extra
        noise of ``sqrt(factor**2 - 1)`` times the clean RMS.
    intermittent_fraction : tuple of float
        Fraction of the recording an ``intermittent`` channel is bad for (0.1-0.4).
    intermittent_segment_s : tuple of float
        Duration (s) of each bad stretch of an ``intermittent`` channel; during a stretch it
        carries broadband extra noise of ``noisy_factor`` times its clean RMS (0.2 s ramps).
    drifting_rms_uv : tuple of float
        RMS (uV) of the extra slow drift of a ``drifting`` channel (1/f**2 below
        ``drift_max_hz``; 30-100 uV, a drying or moving electrode).
    pop_heavy_rate_per_min : tuple of float
        Pop rate (1/min) of a ``pop_heavy`` channel (10-30), pops as ``pop_amplitude_uv`` and
        ``pop_decay_s``.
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
    bad_channel_kinds: tuple[str, ...] = DEFAULT_BAD_CHANNEL_KINDS
    protected_channels: tuple[str, ...] = PROTECTED_CHANNELS
    flat_noise_uv: float = 0.1
    noisy_factor: tuple[float, float] = (5.0, 10.0)
    noisy_line_fraction: float = 0.3
    bridge_noise_uv: float = 0.2
    moderate_factor: tuple[float, float] = (2.0, 3.0)
    intermittent_fraction: tuple[float, float] = (0.1, 0.4)
    intermittent_segment_s: tuple[float, float] = (2.0, 8.0)
    drifting_rms_uv: tuple[float, float] = (30.0, 100.0)
    pop_heavy_rate_per_min: tuple[float, float] = (10.0, 30.0)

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
