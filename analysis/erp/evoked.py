"""Selecting trials and averaging: per-subject and grand-average ERPs per level of a
metadata column, the peak of an average (of either polarity), and the P3 channels and window."""

from __future__ import annotations

from collections.abc import Sequence

import mne
import numpy as np
import pandas as pd

#: Centro-parietal channels averaged by ``spatial_filter="mean"`` (the P3's maximum).
P3_CHANNELS = ("Cz", "CP1", "CPz", "CP2", "P1", "Pz", "P2")
#: The P3 search window (s after onset).
P3_WINDOW_S = (0.25, 0.6)
#: How a peak is found in its window: the largest value (``pos``, a P1/P2/P3), the most
#: negative one (``neg``, an N1/N2/N400) or the largest magnitude (``abs``).
PEAK_POLARITIES = ("pos", "neg", "abs")


def peak_polarity(component: str, polarity: str | None = "auto") -> str:
    """The polarity of ``component``'s peak: ``polarity`` when given (pos, neg, abs), else
    from the name as ERP components are named: P... (P1, P300) positive, N... (N1, N400)
    negative, anything else (MMN, ERN, a name of the user's own) ``abs``."""
    if polarity not in (None, "auto"):
        if polarity not in PEAK_POLARITIES:
            raise ValueError(
                f"--peak-polarity {polarity!r}: choose one of {', '.join(PEAK_POLARITIES)} "
                "(or auto, from the component's name)"
            )
        return polarity
    name = str(component).strip().upper()
    if len(name) > 1 and name[0] in "PN" and name[1].isdigit():
        return "pos" if name[0] == "P" else "neg"
    return "abs"


def peak_index(data: np.ndarray, polarity: str = "pos") -> np.ndarray:
    """Index of the peak along the last axis: maximum, minimum or largest magnitude."""
    if polarity == "pos":
        return np.argmax(data, axis=-1)
    if polarity == "neg":
        return np.argmin(data, axis=-1)
    if polarity == "abs":
        return np.argmax(np.abs(data), axis=-1)
    raise ValueError(f"peak polarity {polarity!r}: choose one of {', '.join(PEAK_POLARITIES)}")


# -- selecting trials --------------------------------------------------------------------------
def _metadata(epochs: mne.BaseEpochs, columns: Sequence[str]) -> pd.DataFrame:
    md = epochs.metadata
    if md is None:
        raise ValueError(
            "epochs.metadata is None: the ERP statistics need one metadata row per epoch "
            f"with the column(s) {', '.join(columns)}; set epochs.metadata = DataFrame(...)"
        )
    missing = [c for c in columns if c not in md.columns]
    if missing:
        raise ValueError(
            f"epochs.metadata has no column(s) {', '.join(map(repr, missing))} (it has "
            f"{', '.join(map(str, md.columns))}): pass condition_column=/subject_column= "
            "naming existing columns"
        )
    return md.reset_index(drop=True)


def _condition_masks(
    epochs: mne.BaseEpochs, condition_column: str, conditions: Sequence[str]
) -> dict[str, np.ndarray]:
    md = _metadata(epochs, [condition_column])
    if len(conditions) != 2:
        raise ValueError(f"conditions must name exactly two levels, got {list(conditions)}")
    values = md[condition_column].astype(str)
    masks = {str(c): (values == str(c)).to_numpy() for c in conditions}
    empty = [c for c, m in masks.items() if not m.any()]
    if empty:
        levels = sorted(values.unique())
        raise ValueError(
            f"no epochs with {condition_column} == {', '.join(map(repr, empty))} (levels "
            f"present: {', '.join(levels) or 'none'}): pass conditions= with two of them"
        )
    return masks


def _check_channels(info: mne.Info, channels: Sequence[str]) -> list[str]:
    channels = [channels] if isinstance(channels, str) else list(channels)
    missing = [ch for ch in channels if ch not in info["ch_names"]]
    if missing:
        some = ", ".join(info["ch_names"][:5])
        raise ValueError(
            f"channel(s) {', '.join(missing)} not in the epochs (they have {some}, ...): "
            "pass channels= naming existing channels"
        )
    bads = [ch for ch in channels if ch in info["bads"]]
    if bads:
        raise ValueError(
            f"channel(s) {', '.join(bads)} are marked bad: interpolate them "
            "(epochs.interpolate_bads()) or choose other channels"
        )
    return channels


def _data(epochs: mne.BaseEpochs, mask: np.ndarray, picks, tmin, tmax) -> np.ndarray:
    """Data of the epochs in ``mask``, ``picks``, cropped to [tmin, tmax]: (n, ch, times), V."""
    return epochs.get_data(picks=picks, tmin=tmin, tmax=tmax, item=np.flatnonzero(mask))


def _crop_times(epochs: mne.BaseEpochs, tmin: float | None, tmax: float | None) -> np.ndarray:
    times = epochs.times
    keep = np.ones(len(times), bool)
    if tmin is not None:
        keep &= times >= tmin - 1e-9
    if tmax is not None:
        keep &= times <= tmax + 1e-9
    if keep.sum() < 2:
        raise ValueError(
            f"tmin={tmin}, tmax={tmax} leave fewer than two samples of the epochs "
            f"({times[0]:.3f} to {times[-1]:.3f} s): widen the window"
        )
    return times[keep]


# -- averages ----------------------------------------------------------------------------------
def evoked_by(
    epochs: mne.BaseEpochs,
    column: str = "control",
    *,
    levels: Sequence[str] | None = None,
    subject_column: str | None = "subject",
) -> dict[str, dict[str, mne.Evoked]]:
    """Average the epochs per level of a metadata column and per subject.

    Parameters
    ----------
    epochs : mne.Epochs
        Epochs with ``metadata`` holding ``column`` (and ``subject_column``).
    column : str
        Metadata column that defines the conditions (e.g. ``"control"``, ``"lighting"``).
    levels : sequence of str | None
        Levels to average, in order; None for all levels present (sorted).
    subject_column : str | None
        Metadata column naming the participant; None averages all epochs of a level together
        (the single key is then ``"all"``).

    Returns
    -------
    dict
        ``{level: {subject: mne.Evoked}}``; each Evoked's ``comment`` is ``"level, sub-XX"``
        and its ``nave`` the number of epochs averaged. Subjects without epochs of a level are
        left out of that level.
    """
    md = _metadata(epochs, [column] + ([subject_column] if subject_column else []))
    values = md[column].astype(str)
    levels = sorted(values.unique()) if levels is None else [str(v) for v in levels]
    subjects = md[subject_column].astype(str) if subject_column else pd.Series("all", md.index)
    out: dict[str, dict[str, mne.Evoked]] = {}
    for level in levels:
        out[level] = {}
        for subject in sorted(subjects[values == level].unique()):
            idx = np.flatnonzero((values == level) & (subjects == subject))
            evoked = epochs[idx].average()
            evoked.comment = f"{level}, sub-{subject}" if subject_column else level
            out[level][subject] = evoked
    return out


def grand_average_by(
    epochs: mne.BaseEpochs,
    column: str = "control",
    *,
    levels: Sequence[str] | None = None,
    subject_column: str | None = "subject",
) -> dict[str, mne.Evoked]:
    """Grand-average ERP per level of ``column``: the mean of the per-subject averages.

    Each subject weighs the same (:func:`mne.grand_average`), whatever its number of trials.
    The Evoked's ``nave`` is the total number of epochs and its ``comment`` says
    ``"<level> (n = <subjects> subjects, <trials> trials)"``, ready for a legend. See
    :func:`evoked_by` for the parameters.
    """
    out = {}
    for level, by_subject in evoked_by(
        epochs, column, levels=levels, subject_column=subject_column
    ).items():
        if not by_subject:
            continue
        evokeds = list(by_subject.values())
        n_trials = int(sum(e.nave for e in evokeds))
        if len(evokeds) == 1:
            grand = evokeds[0].copy()
        else:
            grand = mne.grand_average(evokeds, interpolate_bads=False, drop_bads=False)
        grand.nave = n_trials
        grand.comment = f"{level} (n = {len(evokeds)} subjects, {n_trials} trials)"
        out[level] = grand
    return out


def _peak(
    evoked: mne.Evoked, channel: str, window: tuple[float, float], polarity: str = "pos"
) -> dict:
    """Latency (s) and amplitude (uV) of the peak of ``polarity`` at ``channel`` in ``window``."""
    seg = evoked.copy().pick([channel]).crop(*window)
    data = seg.data[0]
    i = int(peak_index(data, polarity))
    return {"latency_s": float(seg.times[i]), "amplitude_uv": float(data[i] * 1e6)}
