"""Realism levels of the simulator: every knob that differs between ``easy`` and ``study``.

A :class:`Realism` holds, in one frozen dataclass, the P3 model, the EEG knobs and the gaze
knobs that make a simulated dataset easy (the signal strong, the artifacts kept out of the
trials) or study-like. :data:`REALISM_LEVELS` names the two levels; ``cogreward simulate
--realism {easy,study}`` and ``SimulationConfig(realism=...)`` pick one (``study`` by default).
From the level the :class:`~cogdata.simulate.dataset.SimulationConfig` takes its P3 fields
(:meth:`Realism.config_fields`), the recording its :class:`~cogdata.simulate.eeg.EEGParams`
(:meth:`Realism.eeg_params`) and the eye tracking its
:class:`~cogdata.scene.gaze.GazeParams` (:meth:`Realism.gaze_params`). The level's name and every
knob are written to ``derivatives/simulation/simulation.json`` (``realism``), which is the
dataset's provenance record.

``easy`` is the simulator as its tests were built against (same seed, same bytes). ``study``
aims at what a real recording of the study could look like; each of its choices and the reason
for it is stated at its field, and ``docs/simulator.md`` tabulates what each level builds in.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

#: P3 models (:attr:`Realism.p3_model`).
P3_MODELS = ("bimodal", "graded")


@dataclass(frozen=True)
class Realism:
    """Every knob that differs between the realism levels.

    Parameters
    ----------
    name : str
        The level's name (``easy`` or ``study`` for the built-in ones).
    p3_model : {"bimodal", "graded"}
        ``bimodal`` (easy): each trial is ERP-inducing with probability
        ``p_high = sigmoid((criticality - mid) / scale)`` (times ``p_high_passive_factor`` for
        passive driving), the class is drawn from it and the amplitude is ``N(p3_induced_uv,
        p3_induced_sd_uv)`` (times ``p3_passive_amplitude_factor`` passive) for an induced
        trial and ``N(p3_baseline_uv, p3_baseline_sd_uv)`` otherwise: two separated amplitude
        groups. ``graded`` (study): the amplitude is continuous, ``mu + b + e`` with the scene's
        mean ``mu = f * (p3_graded_floor_uv + p3_graded_range_uv * sigmoid((criticality -
        mid) / scale))`` (``f`` = 1 active, ``p3_passive_amplitude_factor`` passive), a
        participant's offset ``b ~ N(0, p3_subject_sd_uv)`` and the trial's own ``e ~ N(0,
        p3_trial_sd_uv)``, clipped at 0; the true class is ``high`` where that noiseless
        amplitude exceeds :meth:`p3_class_threshold_uv`, and ``p_high`` is its probability
        given the scene and the control mode, ``Phi((mu - threshold) / sqrt(p3_subject_sd_uv**2
        + p3_trial_sd_uv**2))`` (the participant's offset is not in the scene), so that
        ``mean(max(p_high, 1 - p_high))`` stays the Bayes ceiling of a scene-only classifier.
    p_high_criticality_mid : float
        Criticality at the middle of the logistic (both models). 0.45 is the median
        criticality of the drives (gap ~23 m), so about half of the active trials are ``high``.
    p_high_criticality_scale : float
        Scale of the logistic (criticality units; 0.04 is about 1 m of gap). Easy 0.04: the
        class is nearly a step in the gap. Study 0.10 (about 2.7 m of gap) for the mean
        amplitude, on top of which the participant's offset and the trial's variability blur
        the class further (the effective probit scale of ``p_high`` near the mid point is
        ``sqrt(3**2 + 5**2) / (14 / (4 * 0.10))`` = 0.17, about 4.5 m of gap).
    p_high_passive_factor : float
        Bimodal model: ``p_high`` of a passive trial relative to an active one.
    p3_induced_uv, p3_induced_sd_uv : float
        Bimodal model: mean and SD (uV at Pz) of an induced active P3 (17 and 4).
    p3_passive_amplitude_factor : float
        Passive P3 relative to active: of an induced P3 (bimodal, 0.7) or of the scene's mean
        amplitude (graded, 0.6: passive observers of an event show a smaller P3 than the agent
        who must respond to it, the study's active > passive hypothesis, here at a moderate
        size).
    p3_baseline_uv, p3_baseline_sd_uv : float
        Bimodal model: mean and SD (uV) of the P3 of a trial that induces none (1 and 1).
    p3_graded_floor_uv, p3_graded_range_uv : float
        Graded model: the active mean amplitude runs from the floor (a safe scene, 2 uV) to
        floor + range (the most critical, 16 uV). Single-trial P3s of 10-20 uV at Pz are what
        target and oddball paradigms report for salient, task-relevant events; a brake of the
        car ahead at a short gap is such an event, a distant one much less.
    p3_subject_sd_uv : float
        Graded model: SD (uV) of a participant's offset of all their P3s (3 uV: P3 amplitude
        differs between healthy adults by several uV, about a third of its mean).
    p3_trial_sd_uv : float
        Graded model: SD (uV) of a trial's P3 around its participant's mean in the same scene
        (5 uV: single-trial P3 amplitudes vary by about half their mean from trial to trial).
    p3_latency_base_s, p3_latency_rt_slope, p3_latency_sd_s : float
        Peak latency at the participant's mean RT, extra latency per s of RT (within the
        participant) and the trial's jitter. Easy: 0.38 s, 0.45, 15 ms (true r with RT ~0.9).
        Study: 0.38 s, 0.105, 50 ms (single-trial P3 latencies spread by tens of ms): an effect
        whose pooled trial-level test at 20 participants has a median p near the study's
        0.0438 under the measurement error of the whole pipeline (cleaning, xDAWN, fractional
        area), measured on a 20-participant study dataset (derivation in ``docs/simulator.md``).
    p3_latency_range_s : (float, float)
        Latencies are clipped to this window (s).
    background_rms_uv : (float, float)
        ``EEGParams.background_rms_uv``: median channel RMS of the background sources, drawn
        per participant. Easy (6, 12): 7.6 uV RMS at Pz on average. Study (15, 21): 10-21 uV
        at Pz (mean 14.2 over seeds 0-9, artifacts off), the 10-20 uV of real scalp EEG.
    n_bad_channels : (int, int)
        ``EEGParams.n_bad_channels``: bad channels per recording. Easy 1-3, study 1-5 (real
        64-channel recordings lose up to ~10 % of their channels).
    bad_channel_kinds : tuple of str
        ``EEGParams.bad_channel_kinds``. Easy: the extreme kinds only (flat, noisy 5-10x,
        bridged). Study: also ``moderate`` (2-3x the channel's RMS), ``intermittent`` (noisy
        5-10x for stretches), ``drifting`` (large slow drift) and ``pop_heavy`` (frequent
        electrode pops), the faults of a long recording with gel electrodes.
    protected_channels : tuple of str
        ``EEGParams.protected_channels``: never bad, never bridged to, never given pops. Easy:
        Fp1, Fp2, F7, F8, Cz, Pz, CPz. Study: none (any electrode can fail, the P3 channels
        included).
    gaze_drift_sd_px, gaze_drift_max_px : float
        ``GazeParams.drift_sd_px`` / ``drift_max_px``: fixational drift (display pixels). Easy
        5 / 12, study 10 / 30.
    gaze_noise_sd_px, gaze_noise_max_px : float
        ``GazeParams.noise_sd_px`` / ``noise_max_px``: tracker noise. Easy 2 / 6, study 3 / 9
        (drift + noise stay 20 px inside the 60 px on-lead margin).
    gaze_fixation_offset_frac : float
        ``GazeParams.fixation_offset_frac``: fixations scatter over this fraction of the lead's
        half-size. Easy 0.4, study 0.8 (anywhere on the vehicle).
    gaze_partial_away_fraction : float
        ``GazeParams.partial_away_fraction``: fraction of brake trials during whose window a
        glance away begins or ends, so that the gaze is on the lead for part of the window
        only. Easy 0, study 0.15.
    gaze_trial_blink_probability : float
        ``GazeParams.trial_blink_probability``: probability that a blink is placed inside a
        brake trial's window. Easy 0 (no blink ever overlaps a window). Study 0.15: at 17
        blinks/min of 0.1-0.3 s a 0.7 s window would overlap a blink in ~25 % of trials without
        inhibition; blinks are partly suppressed around visual events, so about half that.
    """

    name: str
    p3_model: str = "bimodal"
    p_high_criticality_mid: float = 0.45
    p_high_criticality_scale: float = 0.04
    p_high_passive_factor: float = 0.4
    p3_induced_uv: float = 17.0
    p3_induced_sd_uv: float = 4.0
    p3_passive_amplitude_factor: float = 0.7
    p3_baseline_uv: float = 1.0
    p3_baseline_sd_uv: float = 1.0
    p3_graded_floor_uv: float = 2.0
    p3_graded_range_uv: float = 14.0
    p3_subject_sd_uv: float = 3.0
    p3_trial_sd_uv: float = 5.0
    p3_latency_base_s: float = 0.38
    p3_latency_rt_slope: float = 0.45
    p3_latency_sd_s: float = 0.015
    p3_latency_range_s: tuple[float, float] = (0.29, 0.52)
    background_rms_uv: tuple[float, float] = (6.0, 12.0)
    n_bad_channels: tuple[int, int] = (1, 3)
    bad_channel_kinds: tuple[str, ...] = ("flat", "noisy", "bridged")
    protected_channels: tuple[str, ...] = ("Fp1", "Fp2", "F7", "F8", "Cz", "Pz", "CPz")
    gaze_drift_sd_px: float = 5.0
    gaze_drift_max_px: float = 12.0
    gaze_noise_sd_px: float = 2.0
    gaze_noise_max_px: float = 6.0
    gaze_fixation_offset_frac: float = 0.4
    gaze_partial_away_fraction: float = 0.0
    gaze_trial_blink_probability: float = 0.0

    def __post_init__(self) -> None:
        if self.p3_model not in P3_MODELS:
            raise ValueError(f"Realism.p3_model must be one of {P3_MODELS}, got {self.p3_model!r}")
        if not self.p_high_criticality_scale > 0:
            raise ValueError(
                f"Realism.p_high_criticality_scale must be > 0, got {self.p_high_criticality_scale}"
            )
        if (
            self.p3_model == "graded"
            and not (self.p3_subject_sd_uv**2 + self.p3_trial_sd_uv**2) > 0
        ):
            raise ValueError(
                "Realism: the graded P3 model needs p3_subject_sd_uv or p3_trial_sd_uv > 0"
            )

    def p3_class_threshold_uv(self) -> float:
        """Amplitude (uV) above which a graded trial is ``high``: the active mean at the mid
        point, ``p3_graded_floor_uv + p3_graded_range_uv / 2``."""
        return self.p3_graded_floor_uv + 0.5 * self.p3_graded_range_uv

    def config_fields(self) -> dict:
        """The :class:`~cogdata.simulate.dataset.SimulationConfig` P3 fields of this level."""
        names = (
            "p_high_criticality_mid", "p_high_criticality_scale", "p_high_passive_factor",
            "p3_induced_uv", "p3_induced_sd_uv", "p3_passive_amplitude_factor",
            "p3_baseline_uv", "p3_baseline_sd_uv", "p3_latency_base_s", "p3_latency_rt_slope",
            "p3_latency_sd_s", "p3_latency_range_s",
        )  # fmt: skip
        return {name: getattr(self, name) for name in names}

    def eeg_params(self):
        """The :class:`~cogdata.simulate.eeg.EEGParams` of this level (the defaults otherwise)."""
        from .eeg.params import DEFAULT_PARAMS

        return dataclasses.replace(
            DEFAULT_PARAMS,
            background_rms_uv=self.background_rms_uv,
            n_bad_channels=self.n_bad_channels,
            bad_channel_kinds=self.bad_channel_kinds,
            protected_channels=self.protected_channels,
        )

    def gaze_params(self):
        """The :class:`~cogdata.scene.gaze.GazeParams` of this level (the defaults otherwise)."""
        from ..scene.gaze import GazeParams

        return GazeParams(
            drift_sd_px=self.gaze_drift_sd_px,
            drift_max_px=self.gaze_drift_max_px,
            noise_sd_px=self.gaze_noise_sd_px,
            noise_max_px=self.gaze_noise_max_px,
            fixation_offset_frac=self.gaze_fixation_offset_frac,
            partial_away_fraction=self.gaze_partial_away_fraction,
            trial_blink_probability=self.gaze_trial_blink_probability,
        )

    def to_dict(self) -> dict:
        """Every knob, JSON-ready (tuples as lists)."""
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }


#: The easy level: the simulator its fast tests were built against (same seed, same bytes).
EASY = Realism(name="easy")

#: The study level (the default): see each field of :class:`Realism` for its value and reason.
STUDY = Realism(
    name="study",
    p3_model="graded",
    p_high_criticality_scale=0.10,
    p3_passive_amplitude_factor=0.6,
    p3_latency_rt_slope=0.105,
    p3_latency_sd_s=0.05,
    p3_latency_range_s=(0.27, 0.58),
    background_rms_uv=(15.0, 21.0),
    n_bad_channels=(1, 5),
    bad_channel_kinds=(
        "flat",
        "noisy",
        "bridged",
        "moderate",
        "intermittent",
        "drifting",
        "pop_heavy",
    ),  # fmt: skip
    protected_channels=(),
    gaze_drift_sd_px=10.0,
    gaze_drift_max_px=30.0,
    gaze_noise_sd_px=3.0,
    gaze_noise_max_px=9.0,
    gaze_fixation_offset_frac=0.8,
    gaze_partial_away_fraction=0.15,
    gaze_trial_blink_probability=0.15,
)

#: The built-in levels by name (``cogreward simulate --realism``).
REALISM_LEVELS = {"easy": EASY, "study": STUDY}
#: The level used where none is named.
DEFAULT_REALISM = "study"


def get_realism(realism: str | Realism) -> Realism:
    """The :class:`Realism` named ``realism`` (or ``realism`` itself)."""
    if isinstance(realism, Realism):
        return realism
    if realism not in REALISM_LEVELS:
        raise ValueError(f"--realism must be one of {', '.join(REALISM_LEVELS)}, got {realism!r}")
    return REALISM_LEVELS[realism]
