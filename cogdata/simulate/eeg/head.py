"""The head model of the EEG simulator and the scalp maps it gives.

A three-layer sphere fitted to the standard_1005 positions of the 64-channel cap (MNE), its
forward model for fixed dipoles and for the background grid (average reference), the
participant's background maps, and the blink and EOG maps of the eyes. No randomness: the
dipoles themselves are drawn in :mod:`.subject`, and the maps are mixed with time courses in
:mod:`.simulate`.
"""

from __future__ import annotations

import functools
import logging
from typing import TYPE_CHECKING

import mne
import numpy as np

from cogdata.layout import EEG_CHANNELS, EEG_SFREQ, MONTAGE_NAME

from .params import DEFAULT_PARAMS, EEGParams

if TYPE_CHECKING:
    from .subject import SubjectEEG

#: One logger for the whole simulator (the name its log lines have always carried).
logger = logging.getLogger("cogdata.simulate.eeg")

# Eye geometry in head coordinates (m): eyeball centres and corneal apices, from the nasion of
# the standard_1005 montage (0, 0.114, 0) and an interpupillary distance of 64 mm.
_EYE_CENTRES_M = np.array([[-0.032, 0.093, -0.015], [0.032, 0.093, -0.015]])
_CORNEAS_M = _EYE_CENTRES_M + np.array([0.0, 0.012, 0.0])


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
