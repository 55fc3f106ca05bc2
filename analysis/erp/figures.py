"""The ERP figures of the study, as :class:`matplotlib.figure.Figure` objects.

* :func:`plot_erp`: grand-average ERP at one channel, one line per condition (mean of the
  per-subject averages, with a +-1 SEM band over subjects when there are several), the
  significant clusters of a :func:`~analysis.erp.clusters.cluster_test` shaded grey;
* :func:`plot_subject_erps`: every subject's average per condition at a few channels;
* :func:`plot_topomaps`: scalp maps at each condition's peak of the component (the P3 by
  default; an N1, found as the window's minimum, with ``component="N1"``);
* :func:`plot_latency_rt`: single-trial latency vs reaction time with the least-squares line;
* :func:`plot_drop_reasons`: kept and dropped trials by reason;
* :func:`erp_figures` makes them all from epochs and the ``stats.json`` dict;
  :func:`save_figures` writes PNGs atomically.

Every axis has its unit, every legend its n. Matplotlib is imported here only (the ``analysis``
extra), with the non-interactive figure API (no pyplot state, no display needed).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import mne
import numpy as np
from matplotlib.figure import Figure

from .evoked import P3_WINDOW_S, evoked_by, grand_average_by, peak_index, peak_polarity

#: Line colours of the conditions, in order (colour-blind-safe Okabe-Ito).
COLORS = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")


def _figure(width: float = 7.0, height: float = 4.0) -> Figure:
    return Figure(figsize=(width, height), dpi=120, layout="constrained")


def _significant_windows(clusters: Sequence[Mapping], channel: str) -> list[tuple[float, float]]:
    """Time windows (s) of significant clusters at ``channel`` or spanning space with it."""
    out = []
    for c in clusters or ():
        if not c.get("significant", c.get("p", 1.0) < 0.05):
            continue
        where = c.get("channel_or_space")
        if where == channel or (where == "space" and channel in c.get("channels", ())):
            out.append((float(c["tmin_s"]), float(c["tmax_s"])))
    return out


def plot_erp(
    epochs: mne.BaseEpochs,
    *,
    channel: str = "Cz",
    condition_column: str = "control",
    conditions: Sequence[str] | None = ("active", "passive"),
    subject_column: str | None = "subject",
    clusters: Sequence[Mapping] | None = None,
    title: str | None = None,
    peaks: Mapping[str, Mapping] | None = None,
    component: str | None = None,
    window: tuple[float, float] | None = None,
) -> Figure:
    """Grand-average ERP at ``channel``, one line per condition, significant clusters in grey,
    the component's search window hatched and each condition's peak marked.

    Parameters
    ----------
    epochs : mne.Epochs
        Epochs (V) with ``metadata[condition_column]`` and ``metadata[subject_column]``.
    channel : str
        Channel plotted.
    condition_column : str
        Metadata column of the conditions.
    conditions : sequence of str | None
        Levels plotted, in order; None for all levels present.
    subject_column : str | None
        Participant column; the grand average is the mean of subject averages, the band
        +-1 SEM over subjects.
    clusters : sequence of dict | None
        ``stats["cluster_test"]["clusters"]``: significant clusters at ``channel`` (or
        spatio-temporal clusters containing it) are shaded grey.
    title : str | None
        Axes title; None for a default naming the channel.
    peaks : mapping | None
        ``{condition: {"latency_s", "amplitude_uv"}}`` at ``channel`` (``stats["peaks"]``):
        each is marked with its latency and amplitude.
    component, window : str | None, (float, float) | None
        Name and search window (s) of the component, drawn as a hatched band.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = _figure()
    ax = fig.add_subplot()
    per_subject = evoked_by(
        epochs, condition_column, levels=conditions, subject_column=subject_column
    )
    grand = grand_average_by(
        epochs, condition_column, levels=conditions, subject_column=subject_column
    )
    windows = _significant_windows(clusters, channel)
    for i, (t0, t1) in enumerate(windows):
        ax.axvspan(t0, t1, color="0.85", zorder=0, label="significant cluster" if i == 0 else None)
    if window is not None:
        ax.axvspan(*window, facecolor="none", edgecolor="0.6", hatch="//", lw=0, zorder=0,
                   label=f"{component or 'peak'} window")  # fmt: skip
    for i, (level, evoked) in enumerate(grand.items()):
        color = COLORS[i % len(COLORS)]
        times = evoked.times
        y = evoked.copy().pick([channel]).data[0] * 1e6
        ax.plot(times, y, color=color, lw=2, label=evoked.comment)
        peak = (peaks or {}).get(level)
        if peak:
            t, a = float(peak["latency_s"]), float(peak["amplitude_uv"])
            ax.plot([t], [a], "o", color=color, ms=5, mec="k", mew=0.6)
            ax.annotate(f"{component or 'peak'} {t * 1e3:.0f} ms, {a:.1f} µV", (t, a),
                        xytext=(6, 4 if a >= 0 else -10), textcoords="offset points",
                        fontsize=7, color=color, zorder=5,
                        bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1})  # fmt: skip
        subjects = per_subject[level]
        if len(subjects) > 1:
            stack = np.array([e.copy().pick([channel]).data[0] * 1e6 for e in subjects.values()])
            sem = stack.std(axis=0, ddof=1) / np.sqrt(len(stack))
            ax.fill_between(times, y - sem, y + sem, color=color, alpha=0.2, lw=0)
    ax.axvline(0, color="k", lw=0.8)
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xlabel("Time after onset (s)")
    ax.set_ylabel(f"Amplitude at {channel} (µV)")
    ax.set_xlim(epochs.times[0], epochs.times[-1])
    ax.set_title(title or f"Grand-average ERP at {channel}")
    ax.legend(loc="upper left", fontsize=8, frameon=False)
    return fig


def plot_subject_erps(
    epochs: mne.BaseEpochs,
    *,
    channels: Sequence[str] = ("Cz", "Pz"),
    condition_column: str = "control",
    conditions: Sequence[str] | None = ("active", "passive"),
    subject_column: str = "subject",
) -> Figure:
    """Each subject's average ERP per condition, one panel per subject and channel."""
    per_subject = evoked_by(
        epochs, condition_column, levels=conditions, subject_column=subject_column
    )
    subjects = sorted({s for d in per_subject.values() for s in d})
    fig = _figure(3.2 * len(channels), 1.8 * len(subjects) + 0.6)
    axes = fig.subplots(len(subjects), len(channels), squeeze=False, sharex=True, sharey=True)
    for r, subject in enumerate(subjects):
        for c, ch in enumerate(channels):
            ax = axes[r, c]
            for i, (level, by_subject) in enumerate(per_subject.items()):
                if subject not in by_subject:
                    continue
                ev = by_subject[subject]
                ax.plot(ev.times, ev.copy().pick([ch]).data[0] * 1e6,
                        color=COLORS[i % len(COLORS)], lw=1.2,
                        label=f"{level} (n = {ev.nave})")  # fmt: skip
            ax.axvline(0, color="k", lw=0.6)
            ax.axhline(0, color="k", lw=0.6)
            ax.set_title(f"sub-{subject}, {ch}", fontsize=9)
            ax.legend(fontsize=7, frameon=False, loc="upper left")
            if c == 0:
                ax.set_ylabel("µV")
            if r == len(subjects) - 1:
                ax.set_xlabel("Time (s)")
    return fig


def plot_topomaps(
    epochs: mne.BaseEpochs,
    *,
    condition_column: str = "control",
    conditions: Sequence[str] | None = ("active", "passive"),
    subject_column: str | None = "subject",
    channel: str = "Pz",
    window: tuple[float, float] = P3_WINDOW_S,
    times: Mapping[str, float] | None = None,
    component: str = "P3",
    polarity: str | None = "auto",
) -> Figure:
    """Scalp maps of the grand average at each condition's peak of ``component``, on one
    colour scale.

    Parameters
    ----------
    channel : str
        Channel whose peak in ``window`` (s) defines each condition's peak time.
    times : mapping | None
        ``{condition: time (s)}`` to override the peak times.
    component : str
        Name of the component (titles).
    polarity : str | None
        ``pos`` (the window's maximum), ``neg`` (minimum) or ``abs``; ``auto`` from the
        component's name (:func:`~analysis.erp.evoked.peak_polarity`).

    The other parameters are those of :func:`plot_erp`.
    """
    grand = grand_average_by(
        epochs, condition_column, levels=conditions, subject_column=subject_column
    )
    fig = _figure(3.0 * len(grand) + 0.8, 3.4)
    axes = fig.subplots(1, len(grand) + 1, width_ratios=[1] * len(grand) + [0.08], squeeze=False)[0]
    polarity = peak_polarity(component, polarity)
    peak_times = {}
    for level, ev in grand.items():
        if times and level in times:
            peak_times[level] = float(times[level])
        else:
            seg = ev.copy().pick([channel]).crop(*window)
            peak_times[level] = float(seg.times[int(peak_index(seg.data[0], polarity))])
    maps = {
        lv: ev.copy().pick("eeg").crop(peak_times[lv], peak_times[lv], include_tmax=True)
        for lv, ev in grand.items()
    }
    vmax = max(float(np.abs(m.data[:, 0]).max()) for m in maps.values()) * 1e6
    im = None
    for ax, (level, m) in zip(axes[:-1], maps.items(), strict=True):
        im, _ = mne.viz.plot_topomap(
            m.data[:, 0] * 1e6, m.info, axes=ax, show=False, vlim=(-vmax, vmax), cmap="RdBu_r",
            contours=6,
        )  # fmt: skip
        ax.set_title(f"{grand[level].comment}\n{component} peak at "
                     f"{peak_times[level] * 1e3:.0f} ms ({channel})", fontsize=8)  # fmt: skip
    if im is not None:
        cbar = fig.colorbar(im, cax=axes[-1])
        cbar.set_label("µV")
    return fig


def plot_latency_rt(
    reaction_time: np.ndarray,
    latency: np.ndarray,
    *,
    result: Mapping | None = None,
    subject: Sequence[str] | None = None,
    title: str = "Single-trial P3 latency vs reaction time",
    latency_label: str = "P3 latency (ms)",
    binned: Mapping | None = None,
) -> Figure:
    """Scatter of single-trial P3 latency (ms) against reaction time (ms), with the fit line.

    Parameters
    ----------
    reaction_time, latency : numpy.ndarray
        One value per trial (s); trials with a NaN in either are left out.
    result : mapping | None
        ``stats["latency_rt"]`` (``r``, ``p``, ``p_perm``, ``n``) for the legend; None
        computes r and n from the points.
    subject : sequence of str | None
        Participant of each trial, to colour the points by subject.
    title, latency_label : str
        Axes title and y label (say how the latency was measured).
    binned : mapping | None
        ``stats["latency_rt_binned"]``: its RT-bin averages are drawn as diamonds with their
        within-subject least-squares line.
    """
    rt = np.asarray(reaction_time, float)
    lat = np.asarray(latency, float)
    ok = np.isfinite(rt) & np.isfinite(lat)
    fig = _figure(5.0, 4.2)
    ax = fig.add_subplot()
    subjects = sorted(set(np.asarray(subject, str)[ok])) if subject is not None else []
    if 1 < len(subjects) <= 6:  # beyond 6 a legend entry per subject hides the points
        subject = np.asarray(subject, str)
        for i, s in enumerate(subjects):
            sel = ok & (subject == s)
            color = COLORS[i % len(COLORS)]
            label = f"sub-{s} (n = {sel.sum()})"
            ax.scatter(rt[sel] * 1e3, lat[sel] * 1e3, s=14, alpha=0.7, color=color, label=label)
    else:
        who = f", {len(subjects)} subjects" if len(subjects) > 1 else ""
        ax.scatter(rt[ok] * 1e3, lat[ok] * 1e3, s=14, alpha=0.5, color=COLORS[0],
                   label=f"trials (n = {ok.sum()}{who})")  # fmt: skip
    if ok.sum() >= 2 and np.ptp(rt[ok]) > 0:
        slope, intercept = np.polyfit(rt[ok], lat[ok], 1)
        xs = np.linspace(rt[ok].min(), rt[ok].max(), 2)
        r = result.get("r") if result else float(np.corrcoef(rt[ok], lat[ok])[0, 1])
        label = f"least squares, r = {r:.2f}" if r is not None else "least squares"
        if result and result.get("p") is not None:
            label += f", p = {result['p']:.2g}"
        if result and result.get("p_perm") is not None:
            label += f" (perm. p = {result['p_perm']:.2g})"
        label += f", n = {result.get('n', ok.sum()) if result else ok.sum()}"
        ax.plot(xs * 1e3, (intercept + slope * xs) * 1e3, color="k", lw=1.5, label=label)
    bins = (binned or {}).get("bins") or []
    if bins:
        b_rt = np.array([b["rt_s"] for b in bins]) * 1e3
        b_lat = np.array([b["latency_s"] for b in bins]) * 1e3
        label = f"RT-bin averages ({binned['n_bins']} per subject, n = {len(bins)})"
        ax.scatter(b_rt, b_lat, s=40, marker="D", facecolor="white", edgecolor="k", zorder=3,
                   label=label)  # fmt: skip
        if binned.get("slope") is not None:
            xs = np.array([b_rt.min(), b_rt.max()]) / 1e3
            ys = binned["intercept"] + binned["slope"] * xs
            ax.plot(xs * 1e3, ys * 1e3, color="k", lw=1.5, ls="--",
                    label=f"bins within subjects: slope {binned['slope']:.2f}, "
                    f"r = {binned['r']:.2f}")  # fmt: skip
    ax.set_xlabel("Reaction time (ms)")
    ax.set_ylabel(latency_label)
    ax.set_title(title)
    ax.legend(fontsize=7, frameon=False, loc="upper left")
    return fig


def plot_drop_reasons(n_trials: Mapping) -> Figure:
    """Bar chart of kept trials and trials dropped per reason (``stats["n_trials"]``)."""
    labels, counts = [], []
    for key, label in (("kept", "kept"), ("dropped_gaze", "dropped: gaze off the lead car"),
                       ("dropped_artifact", "dropped: artifact")):  # fmt: skip
        if key in n_trials:
            labels.append(label)
            counts.append(int(n_trials[key]))
    for key, value in n_trials.items():
        if (
            key.startswith("dropped_")
            and key not in ("dropped_gaze", "dropped_artifact")
            and isinstance(value, int | np.integer)
            and value > 0
        ):
            labels.append(f"dropped: {key.removeprefix('dropped_').replace('_', ' ')}")
            counts.append(int(value))
    total = sum(counts)
    fig = _figure(6.0, 0.5 * len(labels) + 1.4)
    ax = fig.add_subplot()
    y = np.arange(len(labels))
    bars = ax.barh(y, counts, color=[COLORS[2]] + [COLORS[1]] * (len(labels) - 1))
    for bar, n in zip(bars, counts, strict=True):
        share = f" ({100 * n / total:.0f} %)" if total else ""
        ax.text(bar.get_width(), bar.get_y() + bar.get_height() / 2, f" {n}{share}",
                va="center", fontsize=8)  # fmt: skip
    ax.set_yticks(y, labels)
    ax.invert_yaxis()
    ax.set_xlabel("Number of trials")
    ax.set_xlim(0, max(counts + [1]) * 1.25)
    ax.set_title(f"Trials kept and dropped (n = {total} onsets)", fontsize=10)
    return fig


def erp_figures(
    epochs: mne.BaseEpochs,
    stats: Mapping,
    trials=None,
    *,
    condition_column: str = "control",
    conditions: Sequence[str] = ("active", "passive"),
    channels: Sequence[str] = ("Cz", "Pz"),
    subject_column: str = "subject",
    rt_column: str = "reaction_time",
    extra_columns: Sequence[str] = ("lighting",),
    topomaps: bool = True,
) -> dict[str, Figure]:
    """All figures of the ERP analysis from epochs, ``stats`` and the trial table (the scalp
    maps only with ``topomaps``: they need channel positions).

    Parameters
    ----------
    stats : mapping
        The dict of :func:`~analysis.erp.stats.erp_statistics`.
    trials : pandas.DataFrame | None
        Its trial table (``p3_latency_s``, ``rt_column``, ``subject_column``); None skips
        the latency figure.

    Returns
    -------
    dict
        ``{name: Figure}``: ``erp_<channel>`` per channel of interest (the study's figure is
        ``erp_Cz``), ``erp_<column>_<channel>`` for each extra column present (e.g. day vs
        night), ``erp_subjects``, ``topomaps``, ``latency_rt`` and ``drop_reasons``.
    """
    clusters = stats.get("cluster_test", {}).get("clusters", [])
    comp = stats.get("component") or {}
    component = comp.get("name", "P3")
    polarity = comp.get("polarity", "auto")
    window = tuple(comp.get("window_s") or stats.get("parameters", {}).get("p3_window_s")
                   or P3_WINDOW_S)  # fmt: skip
    peaks = stats.get("peaks", {}).get(condition_column, {})
    figs = {}
    for ch in channels:
        figs[f"erp_{ch}"] = plot_erp(
            epochs, channel=ch, condition_column=condition_column, conditions=conditions,
            subject_column=subject_column, clusters=clusters,
            title=f"Grand-average ERP at {ch}: {' vs '.join(conditions)}",
            peaks={lv: by_ch[ch] for lv, by_ch in peaks.items() if ch in by_ch},
            component=component, window=window,
        )  # fmt: skip
    md = epochs.metadata
    for column in extra_columns:
        if md is None or column not in md.columns:
            continue
        for ch in channels:
            figs[f"erp_{column}_{ch}"] = plot_erp(
                epochs, channel=ch, condition_column=column, conditions=None,
                subject_column=subject_column, title=f"Grand-average ERP at {ch} by {column}",
            )  # fmt: skip
    figs["erp_subjects"] = plot_subject_erps(
        epochs, channels=channels, condition_column=condition_column, conditions=conditions,
        subject_column=subject_column,
    )  # fmt: skip
    if topomaps:
        figs["topomaps"] = plot_topomaps(
            epochs, condition_column=condition_column, conditions=conditions,
            subject_column=subject_column, channel=channels[-1], window=window,
            component=component, polarity=polarity,
        )  # fmt: skip
    if trials is not None and "p3_latency_s" in trials:
        lat = stats.get("latency_rt", {})
        how = {"fractional_area": "50 % area", "woody": "Woody", "peak": "peak"}
        method = how.get(lat.get("method"), lat.get("method", ""))
        label = f"{component} latency" + (f", {method}" if method else "") + " (ms)"
        figs["latency_rt"] = plot_latency_rt(
            trials[rt_column].to_numpy(float), trials["p3_latency_s"].to_numpy(float),
            result=lat, subject=trials[subject_column].astype(str), latency_label=label,
            binned=stats.get("latency_rt_binned"),
            title=f"Single-trial {component} latency vs reaction time",
        )  # fmt: skip
    if "n_trials" in stats:
        figs["drop_reasons"] = plot_drop_reasons(stats["n_trials"])
    return figs


def save_figures(
    figures: Mapping[str, Figure], out_dir: str | Path, *, dpi: int = 150, replace: bool = False
) -> dict:
    """Write each figure as ``<out_dir>/<name>.png``, atomically; return ``{name: path}``.

    With ``replace`` the folder is written anew beside ``out_dir`` and moved onto it in one
    rename, so that it holds exactly these figures: none is left from an earlier run (whose
    figures may have other names: other channels, conditions or columns).
    """

    from cogdata.io import atomic_dir, atomic_path

    out_dir = Path(out_dir)
    if replace:
        with atomic_dir(out_dir, overwrite=True) as tmp:
            for name, fig in figures.items():
                fig.savefig(tmp / f"{name}.png", format="png", dpi=dpi)
        return {name: out_dir / f"{name}.png" for name in figures}
    paths = {}
    for name, fig in figures.items():
        path = out_dir / f"{name}.png"
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png", dpi=dpi)
        paths[name] = path
    return paths
