"""One :class:`mne.Report` per cleaned recording: what each stage did, as figures.

Sections: raw vs clean power spectra with the line-noise reduction in dB; the bad channels on
a sensor map; the time ASR repaired and rejected; the ICA components with their ICLabel class,
brain probability, dipole residual variance (when fitted) and EOG correlation, kept or removed
with the rule that flagged each and why; the ERPs before and after cleaning for the recording's
own events (``brake_onset`` in the study, otherwise its event types grouped by their first tag)
at Cz and Pz, or the channels nearest to them.
"""

from __future__ import annotations

import html
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import mne  # noqa: E402
import numpy as np  # noqa: E402

from cogdata import io as cio  # noqa: E402

from ..checks import nearest_standard_channels  # noqa: E402


def _psd_figure(raw_before: mne.io.BaseRaw, raw_after: mne.io.BaseRaw, line_db: float | None):
    fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
    for raw, label, color in ((raw_before, "raw", "0.5"), (raw_after, "clean", "C0")):
        fmax = min(raw.info["sfreq"] / 2, 120.0)
        psd = raw.compute_psd(
            method="welch",
            fmin=0.5,
            fmax=fmax,
            picks="eeg",
            n_fft=2048 if raw.info["sfreq"] >= 1000 else 512,
            verbose=False,
        )
        power = 10 * np.log10(np.median(psd.get_data(), axis=0) * 1e12)
        ax.plot(psd.freqs, power, color=color, label=label)
    ax.set(
        xlabel="Frequency (Hz)",
        ylabel="Power (dB re 1 uV²/Hz), median over channels",
        title="Power spectra" + (f" - line noise -{line_db:.1f} dB" if line_db else ""),
    )
    ax.legend()
    return fig


def _bads_figure(raw_before: mne.io.BaseRaw, bads: list[str]):
    info = raw_before.copy().pick("eeg").info
    info["bads"] = [b for b in bads if b in info["ch_names"]]
    pos = np.array([ch["loc"][:3] for ch in info["chs"]])
    if not (np.all(np.isfinite(pos), axis=1) & ~np.all(pos == 0, axis=1)).any():
        fig, ax = plt.subplots(figsize=(4, 1.5))  # no positions: the channels as a list
        ax.axis("off")
        ax.text(0, 0.5, "EEG channels (no positions): " + ", ".join(info["ch_names"]),
                wrap=True, va="center")  # fmt: skip
        ax.set_title(f"Bad channels ({len(bads)}): {', '.join(bads) or 'none'}")
        return fig
    fig = mne.viz.plot_sensors(
        info,
        kind="topomap",
        show_names=True,
        ch_type="eeg",
        title=f"Bad channels ({len(bads)}): {', '.join(bads) or 'none'}",
        show=False,
    )
    return fig


def report_events(raw: mne.io.BaseRaw, preferred: str = "brake_onset") -> list[str]:
    """Event families to show in the report: ``preferred`` when the recording has it, else
    the recording's own event types grouped by their first tag (MNE's ``/`` semantics:
    ``auditory/left`` and ``auditory/right`` make ``auditory``), the three most frequent."""
    names = [d for d in raw.annotations.description if not d.upper().startswith(("BAD", "EDGE"))]
    if preferred in names:
        return [preferred]
    families: dict[str, int] = {}
    for name in names:
        family = name.split("/")[0]
        families[family] = families.get(family, 0) + 1
    ranked = sorted(families, key=lambda f: (-families[f], f))
    return [f for f in ranked if families[f] >= 2][:3]


#: How each bad-channel criterion reads in the table (keys of ``bad_channels_by_criterion``).
BAD_CHANNEL_REASONS = {
    "prior": "marked bad in channels.tsv",
    "flat": "flat",
    "line_noise": "high-frequency noise",
    "deviation": "amplitude deviation",
    "correlation": "low correlation with its neighbours (RANSAC)",
    "bridged": "bridged",
}


def _band_power_db(raw: mne.io.BaseRaw, bads: list[str]) -> dict[str, tuple[float, float]]:
    """Each bad channel's mean power in 1-45 Hz and above 55 Hz, in dB relative to the median
    good EEG channel, in the recording as read (before any cleaning); NaN where the recording
    has no such band."""
    picks = mne.pick_types(raw.info, eeg=True, exclude=[])
    names = [raw.ch_names[p] for p in picks]
    if not any(b in names for b in bads) or len(picks) < 2:
        return {}
    fmax = min(raw.info["sfreq"] / 2.0 - 1.0, 95.0)
    psd = raw.compute_psd(method="welch", fmin=1.0, fmax=fmax, picks=picks, verbose=False,
                          n_fft=min(2048, raw.n_times))  # fmt: skip
    power, freqs = psd.get_data(), psd.freqs
    good = [i for i, n in enumerate(names) if n not in bads] or list(range(len(names)))

    def relative_db(sel: np.ndarray) -> np.ndarray:
        if not sel.any():
            return np.full(len(names), np.nan)
        mean = np.maximum(power[:, sel].mean(axis=1), np.finfo(float).tiny)  # flat: no -inf
        return 10.0 * np.log10(mean / np.median(mean[good]))

    low, high = relative_db(freqs <= 45.0), relative_db(freqs >= 55.0)
    return {n: (float(low[i]), float(high[i])) for i, n in enumerate(names) if n in bads}


def bad_channel_rows(log: dict, raw_before: mne.io.BaseRaw) -> list[dict]:
    """One row per bad channel: the criteria that flagged it and its measure (its band power
    against the median good channel, as recorded; the partner of a bridged channel)."""
    by = log.get("bad_channels_by_criterion") or {}
    reasons: dict[str, list[str]] = {ch: [] for ch in log.get("bad_channels", [])}
    for criterion, channels in by.items():
        for ch in channels or []:
            reasons.setdefault(ch, []).append(criterion)
    pairs = (log.get("findings") or {}).get("bad_channels", {}).get("bridged_pairs") or []
    partner = {mark: keep for mark, keep in pairs}
    power = _band_power_db(raw_before, list(reasons))
    rows = []
    for ch, criteria in reasons.items():
        measure = []
        if ch in power:
            low, high = power[ch]
            bands = [f"{name} {db:+.1f} dB" for name, db in (("1-45 Hz", low), ("> 55 Hz", high))
                     if not np.isnan(db)]  # fmt: skip
            measure.append(f"power {', '.join(bands)} vs the median good channel")
        if ch in partner:
            measure.append(f"bridged to {partner[ch]}")
        rows.append({
            "channel": ch,
            "reason": ", ".join(BAD_CHANNEL_REASONS.get(c, c) for c in criteria) or "bad",
            "measure": "; ".join(measure),
        })  # fmt: skip
    return rows


def _bads_table(rows: list[dict]) -> str:
    if not rows:
        return "<p>No bad channel.</p>"
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(r[k])}</td>" for k in ("channel", "reason", "measure"))
        + "</tr>"
        for r in rows
    )  # fmt: skip
    return (
        "<table class='table table-sm' data-table='bad-channels'><tr><th>channel</th>"
        "<th>reason</th><th>measure</th></tr>" + body + "</table>"
        "<p>Measure: the channel's mean power in the recording as read, before cleaning, "
        "against the median good EEG channel (a flat channel is far below it, a noisy one "
        "above); the criteria themselves ran on the filtered, resampled recording.</p>"
    )


def _erp_figure(raw_before: mne.io.BaseRaw, raw_after: mne.io.BaseRaw, event: str):
    families = report_events(raw_after, event) or [event]
    try:
        channels = nearest_standard_channels(raw_after.info, ("Cz", "Pz"))
    except ValueError:  # no positions and no standard names: the first EEG channels
        channels = [raw_after.ch_names[i] for i in mne.pick_types(raw_after.info, eeg=True)][:3]
    fig, axes = plt.subplots(
        len(families), len(channels), figsize=(4.5 * len(channels), 3.0 * len(families)),
        layout="constrained", sharey=True, squeeze=False,
    )  # fmt: skip
    for row, family in enumerate(families):
        for raw, label, color in ((raw_before, "before", "0.5"), (raw_after, "after", "C0")):
            names = sorted(
                {
                    d
                    for d in raw.annotations.description
                    if d == family or d.startswith(family + "/")
                }
            )
            if not names:
                continue
            events, ids = mne.events_from_annotations(
                raw, event_id={n: 1 for n in names}, verbose=False
            )
            epochs = mne.Epochs(
                raw, events, {family: 1}, tmin=-0.2, tmax=0.8, baseline=(-0.2, 0),
                picks=channels, preload=True, reject=None, reject_by_annotation=False,
                on_missing="ignore", verbose=False,
            )  # fmt: skip
            if not len(epochs):
                continue
            evoked = epochs.average()
            for ax, ch in zip(axes[row], channels, strict=True):
                ax.plot(evoked.times, evoked.copy().pick([ch]).data[0] * 1e6, color=color,
                        label=f"{label} (n={len(epochs)})")  # fmt: skip
        for ax, ch in zip(axes[row], channels, strict=True):
            ax.set(title=f"ERP at {ch} ({family})", xlabel="Time (s)")
    for ax in axes.flat:
        ax.axvline(0, color="k", lw=0.5)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "no such events", ha="center", transform=ax.transAxes)
    for ax in axes[:, 0]:
        ax.set_ylabel("Amplitude (uV)")
    return fig, families, channels


def _ica_table(ica_log: dict, components: list[dict]) -> str:
    removed = ica_log.get("removed", [])
    why = {c["component"]: "; ".join(c.get("reasons", [])) for c in removed}
    flags = {c["component"]: ", ".join(c.get("flagged_by", [])) for c in removed}
    rows = []
    for comp in components:
        status = "removed" if comp.get("removed") else "kept"
        rv = comp.get("residual_variance")
        eog = comp.get("eog_score")
        rows.append(
            f"<tr><td>{comp['component']}</td><td>{html.escape(str(comp.get('label')))}</td>"
            f"<td>{comp.get('probability', float('nan')):.2f}</td>"
            f"<td>{comp.get('brain_probability', float('nan')):.2f}</td>"
            f"<td>{'' if rv is None else f'{100 * rv:.1f} %'}</td>"
            f"<td>{'' if eog is None else f'{eog:.2f}'}</td><td>{status}</td>"
            f"<td>{html.escape(flags.get(comp['component'], ''))}</td>"
            f"<td>{html.escape(why.get(comp['component'], ''))}</td></tr>"
        )
    rule = ica_log.get("rule_text", "")
    dipoles = "" if ica_log.get("dipoles_fitted") else " Dipoles not fitted (ica.fit_dipoles)."
    rule = f" {html.escape(rule[:1].upper() + rule[1:])}." if rule else ""
    return (
        f"<p>{len(removed)} of {len(components)} components removed.{rule}{dipoles}</p>"
        "<table class='table table-sm'><tr><th>IC</th><th>ICLabel class</th><th>P(class)</th>"
        "<th>P(brain)</th><th>dipole RV</th><th>EOG |r|</th><th></th><th>flagged by</th>"
        "<th>why</th></tr>" + "".join(rows) + "</table>"
    )


def make_report(
    *,
    raw_before: mne.io.BaseRaw,
    raw_after: mne.io.BaseRaw,
    log: dict,
    extras: dict,
    title: str,
    path: str | Path,
    event: str = "brake_onset",
) -> Path:
    """Write the HTML report of one cleaned recording."""
    report = mne.Report(title=f"Preprocessing: {title}", verbose=False)
    figs = []
    fig = _psd_figure(raw_before, raw_after, log.get("line_noise_reduction_db"))
    report.add_figure(fig, title="Power spectra, raw vs clean", section="spectra")
    figs.append(fig)
    skipped = log.get("skipped", {})
    if skipped:
        report.add_html(
            "<ul>"
            + "".join(f"<li>{html.escape(k)}: {html.escape(v)}</li>" for k, v in skipped.items())
            + "</ul>",
            title="Stages skipped, and why",
            section="stages",
        )
    fig = _bads_figure(raw_before, log.get("bad_channels", []))
    bad_rows = bad_channel_rows(log, raw_before)
    report.add_figure(
        fig,
        title="Bad channels",
        section="bad channels",
        # mne.Report escapes captions itself: plain text here, the details in the table below
        caption=f"{len(bad_rows)} bad channel(s); each one's criterion and measure below",
    )
    figs.append(fig)
    report.add_html(_bads_table(bad_rows), title="Bad channels: criterion and measure",
                    section="bad channels")  # fmt: skip
    report.add_html(
        f"<p>ASR repaired {log.get('repaired_s', 0):.1f} s; "
        f"{log.get('rejected_s', 0):.1f} s could not be repaired and are marked BAD_ASR.</p>",
        title="Artifact subspace reconstruction",
        section="ASR",
    )
    ica = extras.get("ica")
    components = extras.get("components", [])
    if ica is not None:
        picks = list(range(ica.n_components_))
        comp_figs = ica.plot_components(picks=picks, show=False, verbose=False)
        comp_figs = comp_figs if isinstance(comp_figs, list) else [comp_figs]
        by_index = {c["component"]: c for c in components}
        for fig in comp_figs:
            for ax in fig.axes:
                name = ax.get_title()
                if name.startswith("ICA"):
                    idx = int(name[3:])
                    comp = by_index.get(idx, {})
                    rv = comp.get("residual_variance")
                    mark = "x " if comp.get("removed") else ""
                    text = f"{mark}{idx} {comp.get('label', '')}"
                    if rv is not None:
                        text += f"\nRV {100 * rv:.0f}%"
                    ax.set_title(text, fontsize=7)
            report.add_figure(fig, title="ICA components (x = removed)", section="ICA")
            figs.append(fig)
        report.add_html(
            _ica_table(log.get("ica", {}), components),
            title="ICA components: ICLabel, dipoles and the removal rule",
            section="ICA",
        )
    fig, families, channels = _erp_figure(raw_before, raw_after, event)
    report.add_figure(
        fig, title="ERPs before and after, the recording's own events", section="ERP",
        caption=f"events: {', '.join(families)}; channels: {', '.join(channels)}",
    )  # fmt: skip
    figs.append(fig)
    stages = log.get("stages", [])
    report.add_html(
        "<table class='table table-sm'><tr><th>stage</th><th>s</th><th>peak MB</th>"
        "<th>note</th></tr>"
        + "".join(
            f"<tr><td>{s['name']}</td><td>{s['seconds']:.2f}</td><td>{s['peak_mb']:.0f}</td>"
            f"<td>{html.escape(s.get('skipped', ''))}</td></tr>"
            for s in stages
        )
        + "</table>",
        title="Stages",
        section="stages",
    )
    for fig in figs:
        plt.close(fig)
    path = Path(path)
    with cio.atomic_path(path) as tmp:
        report.save(tmp.with_suffix(".html"), overwrite=True, open_browser=False, verbose=False)
        tmp.with_suffix(".html").replace(tmp)
    return path
