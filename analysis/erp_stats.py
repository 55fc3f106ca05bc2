"""ERP statistics on :class:`mne.Epochs`: averages, cluster permutation tests, P3 latency vs RT.

Every function takes the epochs of one recording or several concatenated
(:func:`mne.concatenate_epochs`) with a ``metadata`` table that has one row per epoch. The
condition column, its levels and the channels of interest are parameters, so the same code runs
on the simulated study (``control``: ``active`` / ``passive``; Cz, Pz) and on other BIDS datasets.

* :func:`evoked_by` / :func:`grand_average_by`: per-subject and grand-average ERPs per level of a
  metadata column.
* :func:`cluster_test`: trial-level (independent samples) cluster permutation test between two
  conditions, over time at each channel of interest (:func:`mne.stats.permutation_cluster_test`)
  or spatio-temporally over all EEG channels (:func:`mne.stats.spatio_temporal_cluster_test`
  with :func:`mne.channels.find_ch_adjacency`).
* :func:`paired_cluster_test`: the group-level (within-subject) version, a sign-flip test on
  the per-subject condition differences (:func:`mne.stats.permutation_cluster_1samp_test`).
* :func:`peak_latencies` / :func:`latency_rt`: single-trial P3 latency and its correlation with
  the reaction time (Pearson, :func:`scipy.stats.pearsonr`, with a permutation p).
* :func:`erp_statistics` puts all of it in one JSON-ready dict, :func:`write_stats` writes it as
  ``derivatives/erp/stats.json`` (validated against ``erp_stats.schema.json``) and
  :func:`trial_table` / :func:`write_trials` the per-trial ``trials.tsv``.

Single-trial P3 latency (see :func:`peak_latencies`). Peak picking on one noisy channel
attenuates the latency-RT correlation badly, so the default is a spatial filter, then a
fractional-area latency: the first xDAWN component (Rivet et al. 2009,
:class:`mne.preprocessing.Xdawn`, all epochs as one class) weights the channels by the P3's
topography against the covariance of the background EEG, and the latency is the time at which
the component's positive area in the P3 window reaches half its total (Luck 2014; Kiesel et al.
2008), which integrates over the window instead of trusting one sample. Woody's (1967) iterative
cross-correlation and plain peak picking, with an optional low-pass, are available as
``method=``. Measured on the simulated dataset (3 subjects, 120-s recordings, band-passed
epochs), pooled r with RT, against r = 0.91 from the simulator's true latencies: peak at Pz
0.39; mean of centro-parietal channels + fractional area 0.52, + Woody 0.42; xDAWN + peak 0.52,
+ Woody (8 Hz) 0.61, + fractional area 0.72 (on a second dataset, seed 2: 0.47 against 0.93;
r from ~95 trials varies by +-0.07 from sampling alone). Even an oracle (the true P3
topography as spatial filter and the true Gaussian waveform as matched filter) reaches only 0.68
on the first: with the simulator's background EEG (~7 uV RMS at Pz, 1/f) the single-trial
latency error (~30 ms) is of the order of the true latency spread (~47 ms), which bounds any
single-trial estimate.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import mne
import numpy as np
import pandas as pd
from scipy import stats as sp_stats

logger = logging.getLogger("analysis")

#: Centro-parietal channels averaged by ``spatial_filter="mean"`` (the P3's maximum).
P3_CHANNELS = ("Cz", "CP1", "CPz", "CP2", "P1", "Pz", "P2")
#: The P3 search window (s after onset).
P3_WINDOW_S = (0.25, 0.6)
LATENCY_METHODS = ("fractional_area", "woody", "peak")
SPATIAL_FILTERS = ("xdawn", "mean")
SCHEMA_NAME = "erp_stats"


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


def _peak(evoked: mne.Evoked, channel: str, window: tuple[float, float]) -> dict:
    data = evoked.copy().pick([channel]).crop(*window).data[0]
    times = evoked.copy().crop(*window).times
    i = int(np.argmax(data))
    return {"latency_s": float(times[i]), "amplitude_uv": float(data[i] * 1e6)}


# -- cluster permutation tests -----------------------------------------------------------------
def _t_threshold(alpha: float, df: int, tail: int) -> float:
    if tail not in (-1, 0, 1):
        raise ValueError(f"tail must be -1, 0 or 1, got {tail}")
    q = 1 - alpha / 2 if tail == 0 else 1 - alpha
    t = float(sp_stats.t.ppf(q, df))
    return -t if tail == -1 else t


def ttest_ind_pooled(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Independent-samples t (pooled variance) along the first axis, for the permutation loop.

    The same statistic as ``mne.stats.ttest_ind_no_p(a, b, equal_var=True, sigma=0)``
    (to rounding), computed from sums and one pass of squares (:func:`numpy.einsum`)
    instead of :func:`numpy.var`, which makes each of the 10,000 permutations of the
    spatio-temporal test about twice as fast. Data should be centred per feature (shift
    invariance of t; :func:`cluster_test` does it) so that the sums lose no precision.
    """
    n1, n2 = a.shape[0], b.shape[0]
    s1 = a.sum(axis=0)
    s2 = b.sum(axis=0)
    ss = np.einsum("i...,i...->...", a, a) + np.einsum("i...,i...->...", b, b)
    within = np.maximum(ss - s1 * s1 / n1 - s2 * s2 / n2, 0.0)
    var = within / (n1 + n2 - 2.0) * (1.0 / n1 + 1.0 / n2)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.divide(s1 / n1 - s2 / n2, np.sqrt(var))


class _PermutedPooledT:
    """:func:`ttest_ind_pooled` for relabellings of one fixed set of epochs, from one sum.

    Under a permutation the epochs are only reassigned between the groups, so the sum and the
    sum of squares over all epochs do not change: each call needs only the first group's sum
    (one pass over half the data instead of four). Calls whose arrays do not have the full
    data's shape (MNE's ``buffer_size`` blocks) are computed in full.
    """

    def __init__(self, X: list[np.ndarray]) -> None:
        a, b = X
        self._shape = (a.shape[0], b.shape[0], a.shape[1:])
        self._total = a.sum(axis=0) + b.sum(axis=0)
        flat_a, flat_b = a.reshape(len(a), -1), b.reshape(len(b), -1)
        squares = np.einsum("ij,ij->j", flat_a, flat_a) + np.einsum("ij,ij->j", flat_b, flat_b)
        self._squares = squares.reshape(a.shape[1:])

    def __call__(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        if (a.shape[0], b.shape[0], a.shape[1:]) != self._shape or b.shape[1:] != a.shape[1:]:
            return ttest_ind_pooled(a, b)
        n1, n2 = a.shape[0], b.shape[0]
        s1 = a.sum(axis=0)
        s2 = self._total - s1
        within = np.maximum(self._squares - s1 * s1 / n1 - s2 * s2 / n2, 0.0)
        var = within / (n1 + n2 - 2.0) * (1.0 / n1 + 1.0 / n2)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.divide(s1 / n1 - s2 / n2, np.sqrt(var))


def _centred(X: list[np.ndarray]) -> list[np.ndarray]:
    """Subtract the mean over all epochs of both groups, per feature (t is unchanged)."""
    grand = np.concatenate(X).mean(axis=0)
    return [x - grand for x in X]


def _cluster_records(
    t_obs: np.ndarray,
    clusters: list,
    p_values: np.ndarray,
    times: np.ndarray,
    *,
    label: str,
    ch_names: Sequence[str] | None,
    alpha: float,
) -> list[dict]:
    """One JSON-ready record per cluster; t_obs is (n_times,) or (n_times, n_channels)."""
    records = []
    for cluster, p in zip(clusters, p_values, strict=True):
        if isinstance(cluster, slice):
            time_idx = np.arange(len(times))[cluster]
            space_idx = None
        else:
            time_idx = np.asarray(cluster[0])
            space_idx = np.asarray(cluster[1]) if len(cluster) > 1 else None
        if space_idx is None:
            values = t_obs[time_idx]
        else:
            values = t_obs[time_idx, space_idx]
        record = {
            "channel_or_space": label,
            "tmin_s": round(float(times[time_idx.min()]), 6),
            "tmax_s": round(float(times[time_idx.max()]), 6),
            "p": float(p),
            "significant": bool(p < alpha),
            "t_sum": round(float(values.sum()), 4),
            "sign": "positive" if values.sum() > 0 else "negative",
        }
        if space_idx is not None and ch_names is not None:
            record["channels"] = [ch_names[i] for i in np.unique(space_idx)]
        records.append(record)
    return records


def cluster_test(
    epochs: mne.BaseEpochs,
    *,
    condition_column: str = "control",
    conditions: Sequence[str] = ("active", "passive"),
    channels: Sequence[str] = ("Cz", "Pz"),
    spatial: bool = False,
    n_permutations: int = 10000,
    seed: int | np.random.Generator | None = 0,
    tmin: float | None = None,
    tmax: float | None = None,
    threshold: float | None = None,
    cluster_alpha: float = 0.05,
    alpha: float = 0.05,
    tail: int = 0,
    n_jobs: int | None = 1,
    buffer_size: int | None = None,
    stat_fun=None,
    verbose: bool | str | int | None = None,
) -> dict:
    """Cluster permutation test between two conditions over single trials (independent samples).

    Trials of ``conditions[0]`` and ``conditions[1]`` are compared with an independent-samples
    t-test (pooled variance: the statistic of :func:`mne.stats.ttest_ind_no_p`, computed
    faster, see ``stat_fun``) at every sample; neighbouring
    samples above ``threshold`` form clusters, whose t-sums are compared with the largest
    cluster of each of ``n_permutations`` random relabellings (Maris & Oostenveld 2007).
    With ``spatial=False`` the test runs over time separately at each channel of ``channels``
    (:func:`mne.stats.permutation_cluster_test`); with ``spatial=True`` over time and all EEG
    channels at once (:func:`mne.stats.spatio_temporal_cluster_test`, channel neighbours from
    :func:`mne.channels.find_ch_adjacency`). Trials are pooled over subjects; use
    :func:`paired_cluster_test` for the group-level, within-subject test.

    Parameters
    ----------
    epochs : mne.Epochs
        Epochs (V) with ``metadata[condition_column]``.
    condition_column : str
        Metadata column with the condition of each epoch.
    conditions : (str, str)
        The two levels compared; positive t means ``conditions[0]`` > ``conditions[1]``.
    channels : sequence of str
        Channels tested one at a time when ``spatial=False`` (ignored otherwise).
    spatial : bool
        Test over time and all good EEG channels together.
    n_permutations : int
        Number of permutations (10000: p resolution 1e-4).
    seed : int | numpy.random.Generator | None
        Seed of the permutations (passed to MNE as ``rng``); an int gives reproducible p.
    tmin, tmax : float | None
        Time window tested (s); None for the whole epoch.
    threshold : float | None
        Cluster-forming t threshold; None for the two-sided (``tail=0``) or one-sided t
        quantile at ``cluster_alpha`` with ``n1 + n2 - 2`` degrees of freedom.
    cluster_alpha : float
        Sample-level p that sets the default ``threshold``.
    alpha : float
        Cluster-level significance level, for the ``significant`` flag of each cluster.
    tail : {0, 1, -1}
        Two-sided, ``conditions[0]`` > ``conditions[1]``, or the reverse.
    n_jobs : int | None
        Parallel jobs over permutations (joblib); results do not depend on it.
    buffer_size : int | None
        Passed to MNE (statistic computed in blocks of this many samples); None computes it at
        once, which is fastest for one recording's epochs.
    stat_fun : callable | None
        ``stat_fun(a, b) -> t`` per sample; None for the pooled-variance t of
        :func:`ttest_ind_pooled`, computed once per permutation from the first group's sum
        (the totals over all epochs do not change under relabelling). Pass
        :func:`mne.stats.ttest_ind_no_p` for MNE's own (same values, slower).
    verbose : bool | str | int | None
        MNE verbosity.

    Returns
    -------
    dict
        ``test`` ("independent"), ``statistic``, ``condition_column``, ``conditions``,
        ``n_trials`` per condition, ``space`` (the channels, or ``"all EEG channels"``),
        ``tmin_s``/``tmax_s`` (tested window, s), ``threshold``, ``tail``, ``n_permutations``
        (per test), ``seed`` and ``clusters``: one record per cluster (sorted by channel and
        time) with ``channel_or_space`` (a channel name, or ``"space"``), ``tmin_s``,
        ``tmax_s`` (first and last sample of the cluster, s), ``p``, ``significant``
        (``p < alpha``), ``t_sum``, ``sign`` and, for spatial clusters, ``channels``.
    """
    masks = _condition_masks(epochs, condition_column, conditions)
    a, b = (str(c) for c in conditions)
    n_a, n_b = int(masks[a].sum()), int(masks[b].sum())
    if min(n_a, n_b) < 2:
        raise ValueError(
            f"the cluster test needs at least 2 epochs per condition, got {a}: {n_a}, {b}: {n_b}"
        )
    if threshold is None:
        threshold = _t_threshold(cluster_alpha, n_a + n_b - 2, tail)
    times = _crop_times(epochs, tmin, tmax)
    seed_record = seed if isinstance(seed, int | None) else repr(seed)
    result = {
        "test": "independent",
        "statistic": "t (independent samples, pooled variance), trials pooled over subjects",
        "condition_column": condition_column,
        "conditions": [a, b],
        "n_trials": {a: n_a, b: n_b},
        "tmin_s": float(times[0]),
        "tmax_s": float(times[-1]),
        "threshold": float(threshold),
        "tail": int(tail),
        "alpha": float(alpha),
        "n_permutations": int(n_permutations),
        "seed": seed_record,
    }
    common = dict(
        threshold=threshold,
        n_permutations=int(n_permutations),
        tail=tail,
        n_jobs=n_jobs,
        out_type="indices",
        buffer_size=buffer_size,
        verbose=verbose,
    )
    clusters: list[dict] = []
    if spatial:
        picks = mne.pick_types(epochs.info, eeg=True, exclude="bads")
        info = mne.pick_info(epochs.info, picks)
        adjacency, ch_names = mne.channels.find_ch_adjacency(info, "eeg")
        # (n_epochs, n_times, n_channels), as spatio_temporal_cluster_test expects
        X = [_data(epochs, masks[c], picks, tmin, tmax).transpose(0, 2, 1) for c in (a, b)]
        X = _centred(X)
        t_obs, found, p_values, h0 = _run_mne(
            mne.stats.spatio_temporal_cluster_test, X, adjacency=adjacency, rng=seed,
            stat_fun=stat_fun or _PermutedPooledT(X), **common,
        )  # fmt: skip
        clusters = _cluster_records(
            t_obs, found, p_values, times, label="space", ch_names=ch_names, alpha=alpha
        )
        result["space"] = "all EEG channels"
        result["channels"] = list(ch_names)
    else:
        channels = _check_channels(epochs.info, channels)
        result["space"] = list(channels)
        for ch in channels:
            X = _centred([_data(epochs, masks[c], [ch], tmin, tmax)[:, 0, :] for c in (a, b)])
            t_obs, found, p_values, h0 = _run_mne(
                mne.stats.permutation_cluster_test, X, rng=seed,
                stat_fun=stat_fun or _PermutedPooledT(X), **common,
            )  # fmt: skip
            clusters += _cluster_records(
                t_obs, found, p_values, times, label=ch, ch_names=None, alpha=alpha
            )
    result["clusters"] = sorted(clusters, key=lambda c: (c["channel_or_space"], c["tmin_s"]))
    return result


def _run_mne(test, *args, **kwargs):
    """Call an MNE cluster test; an empty cluster list is a result here, not a warning."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="No clusters found", category=RuntimeWarning)
        return test(*args, **kwargs)


def _skipped(reason: str, **fields) -> dict:
    logger.warning("%s", reason)
    return {"skipped": reason, "clusters": [], **fields}


def paired_cluster_test(
    epochs: mne.BaseEpochs,
    *,
    condition_column: str = "control",
    conditions: Sequence[str] = ("active", "passive"),
    subject_column: str = "subject",
    channels: Sequence[str] = ("Cz", "Pz"),
    spatial: bool = False,
    n_permutations: int = 10000,
    seed: int | np.random.Generator | None = 0,
    tmin: float | None = None,
    tmax: float | None = None,
    threshold: float | None = None,
    cluster_alpha: float = 0.05,
    alpha: float = 0.05,
    tail: int = 0,
    n_jobs: int | None = 1,
    verbose: bool | str | int | None = None,
) -> dict:
    """Group-level (within-subject) cluster permutation test between two conditions.

    Each subject's ERP of ``conditions[0]`` minus its ERP of ``conditions[1]`` is one
    observation; a one-sample t-test against zero is thresholded into clusters and compared
    with random sign flips of the subjects' differences
    (:func:`mne.stats.permutation_cluster_1samp_test`, or its spatio-temporal version with
    ``spatial=True``). With ``n`` subjects there are only ``2 ** n`` sign patterns
    (``2 ** (n - 1)`` distinct ones for ``tail=0``); when ``n_permutations`` exceeds that, MNE
    runs the exact test and ``n_permutations`` in the result is the number used, so the
    smallest attainable p is ``1 / n_permutations``. Subjects without epochs of both conditions
    are left out (listed in ``excluded_subjects``).

    Parameters
    ----------
    subject_column : str
        Metadata column naming the participant.

    The other parameters are those of :func:`cluster_test` (the default ``threshold`` uses
    ``n_subjects - 1`` degrees of freedom).

    Returns
    -------
    dict
        As :func:`cluster_test` (``test`` is ``"paired"``, ``n_subjects`` and ``subjects``
        replace ``n_trials``, ``min_p`` is the p resolution). With fewer than 2 subjects
        having both conditions no test is possible: ``skipped`` says why and ``clusters`` is
        empty; nothing is raised, so the rest of the statistics can still be computed.
    """
    masks = _condition_masks(epochs, condition_column, conditions)
    md = _metadata(epochs, [condition_column, subject_column])
    a, b = (str(c) for c in conditions)
    subjects_col = md[subject_column].astype(str).to_numpy()
    all_subjects = sorted(set(subjects_col))
    complete = [
        s for s in all_subjects if all((masks[c] & (subjects_col == s)).any() for c in (a, b))
    ]
    excluded = [s for s in all_subjects if s not in complete]
    times = _crop_times(epochs, tmin, tmax)
    base = {
        "test": "paired",
        "statistic": "t (one-sample, on per-subject condition differences), sign flips",
        "condition_column": condition_column,
        "conditions": [a, b],
        "subject_column": subject_column,
        "n_subjects": len(complete),
        "subjects": complete,
        "excluded_subjects": excluded,
        "tmin_s": float(times[0]),
        "tmax_s": float(times[-1]),
        "tail": int(tail),
        "alpha": float(alpha),
        "seed": seed if isinstance(seed, int | None) else repr(seed),
    }
    if len(complete) < 2:
        return _skipped(
            f"paired (group-level) cluster test skipped: it needs at least 2 subjects with "
            f"epochs of both {a!r} and {b!r}, found {len(complete)} "
            f"({', '.join(complete) or 'none'}); the trial-level cluster_test still applies",
            n_permutations=0,
            **base,
        )
    if threshold is None:
        threshold = _t_threshold(cluster_alpha, len(complete) - 1, tail)
    if spatial:
        picks = mne.pick_types(epochs.info, eeg=True, exclude="bads")
        ch_names = [epochs.ch_names[i] for i in picks]
    else:
        ch_names = _check_channels(epochs.info, channels)
        picks = ch_names
    # per-subject condition means, (n_subjects, n_channels, n_times)
    diffs = np.stack(
        [
            _data(epochs, masks[a] & (subjects_col == s), picks, tmin, tmax).mean(axis=0)
            - _data(epochs, masks[b] & (subjects_col == s), picks, tmin, tmax).mean(axis=0)
            for s in complete
        ]
    )
    common = dict(
        threshold=threshold,
        n_permutations=int(n_permutations),
        tail=tail,
        n_jobs=n_jobs,
        out_type="indices",
        rng=seed,
        verbose=verbose,
    )
    clusters = []
    if spatial:
        info = mne.pick_info(epochs.info, picks)
        adjacency, names = mne.channels.find_ch_adjacency(info, "eeg")
        t_obs, found, p_values, h0 = _run_mne(
            mne.stats.spatio_temporal_cluster_1samp_test,
            diffs.transpose(0, 2, 1),
            adjacency=adjacency,
            **common,
        )
        clusters = _cluster_records(
            t_obs, found, p_values, times, label="space", ch_names=names, alpha=alpha
        )
        base["space"] = "all EEG channels"
    else:
        base["space"] = list(ch_names)
        for i, ch in enumerate(ch_names):
            t_obs, found, p_values, h0 = _run_mne(
                mne.stats.permutation_cluster_1samp_test, diffs[:, i, :], **common
            )
            clusters += _cluster_records(
                t_obs, found, p_values, times, label=ch, ch_names=None, alpha=alpha
            )
    # MNE runs the exact test when there are fewer sign patterns than permutations asked for
    n_used = min(int(n_permutations), 2 ** (len(complete) - (tail == 0)))
    return {
        **base,
        "threshold": float(threshold),
        "n_permutations": int(n_used),
        "min_p": 1.0 / n_used,
        "clusters": sorted(clusters, key=lambda c: (c["channel_or_space"], c["tmin_s"])),
    }


# -- single-trial P3 latency -------------------------------------------------------------------
def _lowpass(x: np.ndarray, sfreq: float, lowpass: float | None) -> np.ndarray:
    if lowpass is None:
        return x
    if not 0 < lowpass < sfreq / 2:
        raise ValueError(f"lowpass must be in (0, {sfreq / 2:g}) Hz, got {lowpass}")
    iir = dict(order=4, ftype="butter", output="sos")
    return mne.filter.filter_data(
        x, sfreq, None, lowpass, method="iir", iir_params=iir, verbose=False
    )


def _xdawn_component(epochs: mne.BaseEpochs, channels: Sequence[str]) -> np.ndarray:
    """First xDAWN component of all epochs as one class, signed positive at ``channels``."""
    picks = mne.pick_types(epochs.info, eeg=True, exclude="bads")
    one_class = mne.EpochsArray(
        epochs.get_data(picks=picks),
        mne.pick_info(epochs.info, picks),
        events=np.c_[epochs.events[:, :2], np.ones(len(epochs), int)],
        event_id={"p3": 1},
        tmin=epochs.tmin,
        baseline=None,
        verbose=False,
    )
    xdawn = mne.preprocessing.Xdawn(n_components=1, correct_overlap=False)
    xdawn.fit(one_class)
    sources = xdawn.transform(one_class.get_data())[:, 0, :]  # (n_epochs, n_times)
    pattern = xdawn.patterns_["p3"][0]  # (n_channels,), the component's topography
    names = one_class.ch_names
    at = [names.index(ch) for ch in channels if ch in names]
    sign = np.sign(pattern[at].mean()) if at else 1.0
    # scale the component so that its pattern is in V at the channels of interest
    scale = abs(pattern[at].mean()) if at else 1.0
    return sources * (sign or 1.0) * scale


def _woody(
    x: np.ndarray,
    times: np.ndarray,
    window: tuple[float, float],
    max_shift_s: float,
    n_iter: int,
) -> np.ndarray:
    """Woody's (1967) iterative template alignment; returns the peak latency (s) per trial."""
    sfreq = 1.0 / (times[1] - times[0])
    in_win = np.flatnonzero((times >= window[0] - 1e-9) & (times <= window[1] + 1e-9))
    max_shift = int(round(max_shift_s * sfreq))
    # keep the shifted windows inside the epoch
    max_shift = min(max_shift, in_win[0], len(times) - 1 - in_win[-1])
    shifts = np.arange(-max_shift, max_shift + 1)
    # segments[i, k, :] = trial i over the window shifted by shifts[k]
    segments = np.stack([x[:, in_win + s] for s in shifts], axis=1)
    lags = np.zeros(len(x), int)
    for _ in range(n_iter):
        aligned = segments[np.arange(len(x)), lags + max_shift]
        template = aligned.mean(axis=0)
        template = template - template.mean()
        score = segments @ template  # covariance with the template at each shift
        new = shifts[np.argmax(score, axis=1)]
        new = new - int(round(np.median(new)))  # the template stays anchored
        new = np.clip(new, -max_shift, max_shift)
        if np.array_equal(new, lags):
            break
        lags = new
    aligned = segments[np.arange(len(x)), lags + max_shift]
    template = aligned.mean(axis=0)
    peak = times[in_win][int(np.argmax(template))]
    return peak + lags / sfreq


def peak_latencies(
    epochs: mne.BaseEpochs,
    *,
    channels: Sequence[str] = P3_CHANNELS,
    window: tuple[float, float] = P3_WINDOW_S,
    method: str = "fractional_area",
    spatial_filter: str = "xdawn",
    lowpass: float | None = None,
    max_shift_s: float = 0.15,
    n_iter: int = 20,
    fraction: float = 0.5,
    return_signal: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Single-trial P3 peak latency (s after onset).

    The recipe: (1) reduce the channels to one signal per trial with a spatial filter,
    (2) low-pass each trial (zero-phase 4th-order Butterworth), (3) estimate the latency in
    ``window``.

    Parameters
    ----------
    epochs : mne.Epochs
        Baseline-corrected epochs (V).
    channels : sequence of str
        For ``spatial_filter="mean"``: the channels averaged; for ``"xdawn"``: the channels
        where the component's sign (positive P3) and scale (V) are taken. Channels not in the
        epochs are ignored if at least one is present.
    window : (float, float)
        P3 search window (s), default 250-600 ms.
    method : {"fractional_area", "woody", "peak"}
        ``"fractional_area"`` (default): the time at which the positive area in ``window``
        reaches ``fraction`` of its total (Luck 2014). ``"woody"``: Woody's (1967) iterative
        cross-correlation: each trial is shifted (within ``max_shift_s``) to maximise its
        covariance with the average of the aligned trials over ``window``, the template is
        re-estimated, until no shift changes (at most ``n_iter`` passes); latency = the
        template's peak + the trial's shift.
        ``"peak"``: the largest value in ``window``.
    spatial_filter : {"xdawn", "mean"}
        ``"xdawn"``: the first xDAWN component (:class:`mne.preprocessing.Xdawn`, all epochs
        as one class), which weights channels by the evoked topography against the
        background covariance; ``"mean"``: the mean of ``channels``.
    lowpass : float | None
        Low-pass corner (Hz) applied to each trial's signal (zero-phase 4th-order
        Butterworth); None for none (the default: the fractional area integrates already;
        8 Hz suits ``"peak"`` and ``"woody"``).
    max_shift_s : float
        Largest shift (s) of a trial for ``"woody"``.
    n_iter : int
        Most template iterations for ``"woody"``.
    fraction : float
        Area fraction for ``"fractional_area"``.
    return_signal : bool
        Also return the filtered single-trial signals, (n_epochs, n_times), V.

    Returns
    -------
    latencies : numpy.ndarray, shape (n_epochs,)
        Latency (s) of each epoch, in epoch order.
    signal : numpy.ndarray, shape (n_epochs, n_times)
        Only with ``return_signal``.
    """
    if method not in LATENCY_METHODS:
        raise ValueError(f"method must be one of {', '.join(LATENCY_METHODS)}, got {method!r}")
    if spatial_filter not in SPATIAL_FILTERS:
        raise ValueError(
            f"spatial_filter must be one of {', '.join(SPATIAL_FILTERS)}, got {spatial_filter!r}"
        )
    channels = [channels] if isinstance(channels, str) else list(channels)
    present = [ch for ch in channels if ch in epochs.ch_names and ch not in epochs.info["bads"]]
    if not present:
        raise ValueError(
            f"none of the channels {', '.join(channels)} is a good channel of the epochs: "
            "pass channels= naming the P3's centro-parietal channels"
        )
    times = epochs.times
    if window[0] < times[0] or window[1] > times[-1] or window[0] >= window[1]:
        raise ValueError(
            f"window {window} s must be increasing and inside the epochs "
            f"({times[0]:.3f} to {times[-1]:.3f} s)"
        )
    if len(epochs) < 2:
        raise ValueError(f"single-trial latencies need at least 2 epochs, got {len(epochs)}")
    if spatial_filter == "xdawn":
        signal = _xdawn_component(epochs, present)
    else:
        signal = epochs.get_data(picks=present).mean(axis=1)
    signal = _lowpass(signal, epochs.info["sfreq"], lowpass)
    in_win = (times >= window[0] - 1e-9) & (times <= window[1] + 1e-9)
    t_win = times[in_win]
    if method == "woody":
        lat = _woody(signal, times, window, max_shift_s, n_iter)
    elif method == "peak":
        lat = t_win[np.argmax(signal[:, in_win], axis=1)]
    else:
        area = np.cumsum(np.clip(signal[:, in_win], 0, None), axis=1)
        total = area[:, -1:]
        with np.errstate(invalid="ignore", divide="ignore"):
            reached = area >= fraction * np.where(total > 0, total, np.inf)
        idx = np.where(reached.any(axis=1), np.argmax(reached, axis=1), len(t_win) // 2)
        lat = t_win[idx]
    lat = np.asarray(lat, float)
    return (lat, signal) if return_signal else lat


def _pearson(x: np.ndarray, y: np.ndarray, n_permutations: int, seed, level: str) -> dict:
    n = int(len(x))
    skipped = None
    if n < 3:
        skipped = f"a correlation needs at least 3 {level}s with a reaction time, got {n}"
    elif np.ptp(x) == 0 or np.ptp(y) == 0:
        skipped = f"latency or reaction time is constant over the {n} {level}s"
    if skipped:
        return {"level": level, "n": n, "r": None, "p": None, "p_perm": None, "skipped": skipped}
    res = sp_stats.pearsonr(x, y)
    rng = np.random.default_rng(seed) if not isinstance(seed, np.random.Generator) else seed
    perm = sp_stats.pearsonr(
        x, y, method=sp_stats.PermutationMethod(n_resamples=n_permutations, random_state=rng)
    )
    n_used = min(n_permutations, math.factorial(n)) if n <= 12 else n_permutations
    return {
        "level": level,
        "n": n,
        "r": float(res.statistic),
        "p": float(res.pvalue),
        "p_perm": float(perm.pvalue),
        "n_permutations": int(n_used),
    }


def latency_rt(
    epochs: mne.BaseEpochs,
    *,
    latencies: np.ndarray | None = None,
    rt_column: str = "reaction_time",
    subject_column: str = "subject",
    n_permutations: int = 10000,
    seed: int | np.random.Generator | None = 0,
    **latency_kwargs,
) -> dict:
    """Correlate single-trial P3 latency with reaction time (Pearson r, p and a permutation p).

    Only epochs with a finite reaction time enter (in the study: active trials; passive
    trials have none). Two levels: ``pooled``, every such trial pooled over subjects
    (``level="trial"``), and ``subject_mean``, one point per subject (its mean latency vs
    its mean RT; ``level="subject"``). The permutation p (:func:`scipy.stats.pearsonr` with
    :class:`scipy.stats.PermutationMethod`, two-sided) shuffles the pairing of latency and RT;
    it is exact when ``n!`` does not exceed ``n_permutations``.

    Parameters
    ----------
    epochs : mne.Epochs
        Epochs with ``metadata[rt_column]`` (s; NaN where there is no response).
    latencies : numpy.ndarray | None
        Latency (s) of every epoch, as from :func:`peak_latencies`; None computes them with
        ``latency_kwargs`` (on all epochs, so that passive trials help the spatial filter and
        the template).
    rt_column, subject_column : str
        Metadata columns with the reaction time (s) and the participant.
    n_permutations : int
        Resamples of the permutation p.
    seed : int | numpy.random.Generator | None
        Seed of the permutations.
    **latency_kwargs
        Passed to :func:`peak_latencies` (``method``, ``spatial_filter``, ``window``, ...).

    Returns
    -------
    dict
        ``{"pooled": {r, p, p_perm, n, level, n_permutations}, "subject_mean": {...},
        "method": {...}}``; a level with too few points has ``r``/``p`` None and a
        ``skipped`` reason.
    """
    md = _metadata(epochs, [rt_column, subject_column])
    if latencies is None:
        latencies = peak_latencies(epochs, **latency_kwargs)
    latencies = np.asarray(latencies, float)
    if latencies.shape != (len(epochs),):
        raise ValueError(
            f"latencies has shape {latencies.shape}, expected ({len(epochs)},): one per epoch"
        )
    rt = pd.to_numeric(md[rt_column], errors="coerce").to_numpy(float)
    ok = np.isfinite(rt) & np.isfinite(latencies)
    pooled = _pearson(latencies[ok], rt[ok], n_permutations, seed, "trial")
    by_subject = (
        pd.DataFrame(
            {"subject": md[subject_column].astype(str)[ok], "lat": latencies[ok], "rt": rt[ok]}
        )  # fmt: skip
        .groupby("subject", sort=True)
        .mean()
    )
    subject_mean = _pearson(
        by_subject["lat"].to_numpy(), by_subject["rt"].to_numpy(), n_permutations, seed,
        "subject",
    )  # fmt: skip
    method = {
        "method": latency_kwargs.get("method", "fractional_area"),
        "spatial_filter": latency_kwargs.get("spatial_filter", "xdawn"),
        "lowpass_hz": latency_kwargs.get("lowpass"),
        "window_s": list(latency_kwargs.get("window", P3_WINDOW_S)),
        "rt_column": rt_column,
    }
    return {"pooled": pooled, "subject_mean": subject_mean, "method": method}


# -- drop counts, the trial table ----------------------------------------------------------------
def drop_log_counts(epochs: mne.BaseEpochs) -> dict[str, int]:
    """Count kept and dropped epochs from ``epochs.drop_log``.

    Reasons containing ``"gaze"`` (case-insensitive) count as ``dropped_gaze``; other reasons
    (annotations such as ``BAD_blink``, rejection thresholds, channel names) as
    ``dropped_artifact``; epochs running past the data (``NO_DATA``, ``TOO_SHORT``) as
    ``dropped_other``; ``IGNORED`` entries (events not epoched) are not counted. When
    epoching records its drops differently, pass the counts to :func:`erp_statistics`.

    Returns
    -------
    dict
        ``kept``, ``dropped_gaze``, ``dropped_artifact``, ``dropped_other`` and ``by_reason``
        (reason -> count).
    """
    gaze = artifact = other = 0
    by_reason: dict[str, int] = {}
    for entry in epochs.drop_log:
        reasons = [r for r in entry if r != "IGNORED"]
        if not reasons:
            continue
        for r in reasons:
            by_reason[r] = by_reason.get(r, 0) + 1
        if any("gaze" in r.lower() for r in reasons):
            gaze += 1
        elif all(r in ("NO_DATA", "TOO_SHORT") for r in reasons):
            other += 1
        else:
            artifact += 1
    return {
        "kept": len(epochs),
        "dropped_gaze": gaze,
        "dropped_artifact": artifact,
        "dropped_other": other,
        "by_reason": dict(sorted(by_reason.items())),
    }


def trial_table(
    epochs: mne.BaseEpochs,
    *,
    latencies: np.ndarray | None = None,
    channels: Sequence[str] = ("Cz", "Pz"),
    window: tuple[float, float] = P3_WINDOW_S,
) -> pd.DataFrame:
    """One row per kept epoch: its metadata, P3 latency and mean amplitude in ``window``.

    Columns added to the metadata: ``p3_latency_s`` (s, from ``latencies``, omitted if None)
    and ``mean_uv_<channel>`` (uV, mean over ``window`` at each channel of ``channels``).
    """
    md = _metadata(epochs, []).copy()
    channels = _check_channels(epochs.info, channels)
    if latencies is not None:
        md["p3_latency_s"] = np.round(np.asarray(latencies, float), 4)
    data = epochs.get_data(picks=channels, tmin=window[0], tmax=window[1])
    for i, ch in enumerate(channels):
        md[f"mean_uv_{ch}"] = np.round(data[:, i, :].mean(axis=1) * 1e6, 4)
    return md


def write_trials(table: pd.DataFrame, path: str | Path) -> Path:
    """Write the per-trial table as a BIDS TSV (``n/a`` for missing values), atomically."""
    from cogdata.io import write_tsv

    return write_tsv(path, table)


# -- everything together -----------------------------------------------------------------------
def erp_statistics(
    epochs: mne.BaseEpochs,
    *,
    condition_column: str = "control",
    conditions: Sequence[str] = ("active", "passive"),
    channels: Sequence[str] = ("Cz", "Pz"),
    subject_column: str = "subject",
    rt_column: str = "reaction_time",
    extra_columns: Sequence[str] = ("lighting",),
    n_permutations: int = 10000,
    seed: int = 0,
    spatial: bool = True,
    tmin: float | None = None,
    tmax: float | None = None,
    p3_window: tuple[float, float] = P3_WINDOW_S,
    latency_kwargs: Mapping | None = None,
    n_trials: Mapping[str, int] | None = None,
    n_jobs: int | None = 1,
    verbose: bool | str | int | None = None,
) -> tuple[dict, pd.DataFrame]:
    """All ERP statistics of the issue, as the ``stats.json`` dict and the per-trial table.

    Runs :func:`cluster_test` (each channel of ``channels``, plus the spatio-temporal test
    over all channels when ``spatial``), :func:`paired_cluster_test` (at ``channels``;
    ``skipped`` with one subject), :func:`latency_rt`, the grand-average P3 peaks, and the
    trial counts.

    Parameters
    ----------
    n_trials : mapping | None
        ``kept``, ``dropped_gaze``, ``dropped_artifact`` as counted by the epoching; None
        derives them from ``epochs.drop_log`` (:func:`drop_log_counts`).
    extra_columns : sequence of str
        Further metadata columns whose levels get grand-average peaks (e.g. ``lighting``);
        columns absent from the metadata are skipped.

    The other parameters are those of :func:`cluster_test` and :func:`latency_rt`.

    Returns
    -------
    stats : dict
        ``cluster_test`` (``clusters``, ``n_permutations``, ``channels`` / ``spatial``
        details), ``paired_cluster_test``, ``latency_rt`` (the pooled trial-level ``r``,
        ``p``, ``p_perm``, ``n``, ``level`` with ``subject_mean`` inside), ``peaks``,
        ``n_trials`` and ``parameters``.
    trials : pandas.DataFrame
        :func:`trial_table` with the single-trial latencies.
    """
    latency_kwargs = {"window": p3_window, **dict(latency_kwargs or {})}
    common = dict(
        condition_column=condition_column,
        conditions=conditions,
        n_permutations=n_permutations,
        seed=seed,
        tmin=tmin,
        tmax=tmax,
        n_jobs=n_jobs,
        verbose=verbose,
    )
    by_channel = cluster_test(epochs, channels=channels, **common)
    tests = [by_channel]
    if spatial:
        tests.append(cluster_test(epochs, spatial=True, **common))
    cluster = {
        "test": "independent",
        "condition_column": condition_column,
        "conditions": by_channel["conditions"],
        "n_trials": by_channel["n_trials"],
        "n_permutations": by_channel["n_permutations"],
        "seed": seed,
        "threshold": by_channel["threshold"],
        "tail": by_channel["tail"],
        "tmin_s": by_channel["tmin_s"],
        "tmax_s": by_channel["tmax_s"],
        "clusters": [c for t in tests for c in t["clusters"]],
        "channels": {k: v for k, v in by_channel.items() if k != "clusters"},
    }
    if spatial:
        cluster["spatial"] = {k: v for k, v in tests[1].items() if k != "clusters"}
    paired = paired_cluster_test(epochs, channels=channels, subject_column=subject_column, **common)
    latencies = peak_latencies(epochs, **latency_kwargs)
    lat = latency_rt(
        epochs, latencies=latencies, rt_column=rt_column, subject_column=subject_column,
        n_permutations=n_permutations, seed=seed, **latency_kwargs,
    )  # fmt: skip
    latency_record = {**lat["pooled"], "subject_mean": lat["subject_mean"], **lat["method"]}
    peaks = {}
    md = _metadata(epochs, [condition_column])
    for column in [condition_column, *extra_columns]:
        if column not in md.columns:
            continue
        grand = grand_average_by(epochs, column, subject_column=subject_column)
        peaks[column] = {
            level: {ch: _peak(ev, ch, p3_window) for ch in channels} for level, ev in grand.items()
        }
    counts = dict(n_trials) if n_trials is not None else drop_log_counts(epochs)
    counts.setdefault("kept", len(epochs))
    subjects = sorted(md[subject_column].astype(str).unique()) if subject_column in md else []
    stats = {
        "cluster_test": cluster,
        "paired_cluster_test": paired,
        "latency_rt": latency_record,
        "peaks": peaks,
        "n_trials": counts,
        "n_subjects": len(subjects),
        "subjects": subjects,
        "parameters": {
            "condition_column": condition_column,
            "conditions": [str(c) for c in conditions],
            "channels": list(channels),
            "subject_column": subject_column,
            "rt_column": rt_column,
            "n_permutations": int(n_permutations),
            "seed": int(seed),
            "p3_window_s": list(p3_window),
            "sfreq_hz": float(epochs.info["sfreq"]),
            "epoch_tmin_s": float(epochs.tmin),
            "epoch_tmax_s": float(epochs.tmax),
            "mne_version": mne.__version__,
        },
    }
    table = trial_table(epochs, latencies=latencies, channels=channels, window=p3_window)
    return stats, table


def write_stats(stats: dict, path: str | Path) -> Path:
    """Validate ``stats`` against ``erp_stats.schema.json`` and write it as JSON, atomically.

    Raises
    ------
    cogdata.errors.DatasetError
        If ``stats`` does not match the schema (nothing is written).
    """
    from cogdata.io import write_json
    from cogdata.schemas_io import assert_valid_json

    stats = _jsonable(stats)
    assert_valid_json(stats, SCHEMA_NAME, path)
    return write_json(path, stats)


def _jsonable(obj):
    """Plain Python types (and None for NaN) so that the schema check sees what JSON holds."""
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return None if not np.isfinite(obj) else float(obj)
    return obj
