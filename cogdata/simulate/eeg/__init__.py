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

The simulator's modules (each imports only modules above it in this table):

================  ===============================================================================
module            holds
================  ===============================================================================
``params``        :class:`EEGParams` (every parameter, with its default) and the constants naming
                  protected and muscle channels, bad-channel kinds and artifact types
``head``          the head model (three-layer sphere, MNE forward model), :func:`make_info`, the
                  maps of dipoles, of a participant's background sources and of the eyes
``subject``       :class:`SubjectEEG` and :func:`draw_subject`: one participant's traits
``noise``         Gaussian noise of any spectrum, the mixing of courses into channels, line
                  noise, drifts, amplifier and electrode noise
``brain``         the background sources, alpha, P3 and N1
``artifacts``     blinks, saccades, muscle bursts and electrode pops, with their artifact rows
``bad_channels``  the choice of bad channels and their flat, noisy or bridged signals
``simulate``      :func:`simulate_eeg` (its docstring gives the signal model step by step) and
                  :class:`EEGResult`
================  ===============================================================================

The names in ``__all__`` are re-exported here: import them from ``cogdata.simulate.eeg``.
"""

from __future__ import annotations

from .head import background_topographies, make_info
from .params import (
    ARTIFACT_TYPES,
    BAD_CHANNEL_KINDS,
    DEFAULT_PARAMS,
    MUSCLE_CHANNELS,
    PROTECTED_CHANNELS,
    VISUAL_ONSET,
    EEGParams,
)
from .simulate import EEGResult, simulate_eeg
from .subject import SubjectEEG, draw_subject

__all__ = [
    "ARTIFACT_TYPES",
    "BAD_CHANNEL_KINDS",
    "DEFAULT_PARAMS",
    "MUSCLE_CHANNELS",
    "PROTECTED_CHANNELS",
    "VISUAL_ONSET",
    "EEGParams",
    "EEGResult",
    "SubjectEEG",
    "background_topographies",
    "draw_subject",
    "make_info",
    "simulate_eeg",
]
