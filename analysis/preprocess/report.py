"""One :class:`mne.Report` per cleaned recording: what each stage did, as figures.

Sections: raw vs clean power spectra with the line-noise reduction in dB; the bad channels on
a sensor map; the time ASR repaired and rejected; the ICA components with their ICLabel class,
brain probability and dipole residual variance, kept or removed; the ERP at Cz and Pz before
and after cleaning.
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
    fig = mne.viz.plot_sensors(
        info,
        kind="topomap",
        show_names=True,
        ch_type="eeg",
        title=f"Bad channels ({len(bads)}): {', '.join(bads) or 'none'}",
        show=False,
    )
    return fig


def _erp_figure(raw_before: mne.io.BaseRaw, raw_after: mne.io.BaseRaw, event: str):
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), layout="constrained", sharey=True)
    for raw, label, color in ((raw_before, "before", "0.5"), (raw_after, "after", "C0")):
        if event not in set(raw.annotations.description):
            continue
        events, ids = mne.events_from_annotations(raw, event_id={event: 1}, verbose=False)
        epochs = mne.Epochs(
            raw,
            events,
            ids,
            tmin=-0.2,
            tmax=0.8,
            baseline=(-0.2, 0),
            picks=["Cz", "Pz"],
            preload=True,
            reject=None,
            reject_by_annotation=False,
            verbose=False,
        )
        evoked = epochs.average()
        for ax, ch in zip(axes, ("Cz", "Pz"), strict=True):
            ax.plot(
                evoked.times,
                evoked.copy().pick([ch]).data[0] * 1e6,
                color=color,
                label=f"{label} (n={len(epochs)})",
            )
            ax.set(title=f"ERP at {ch} ({event})", xlabel="Time (s)")
    axes[0].set_ylabel("Amplitude (uV)")
    for ax in axes:
        ax.axvline(0, color="k", lw=0.5)
        ax.axvspan(0.3, 0.5, color="0.9", zorder=0)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, f"no {event} events", ha="center", transform=ax.transAxes)
    return fig


def _ica_table(removed: list[dict], components: list[dict]) -> str:
    rows = []
    for comp in components:
        status = "removed" if comp.get("removed") else "kept"
        rv = comp.get("residual_variance")
        rows.append(
            f"<tr><td>{comp['component']}</td><td>{html.escape(str(comp.get('label')))}</td>"
            f"<td>{comp.get('brain_probability', float('nan')):.2f}</td>"
            f"<td>{'' if rv is None else f'{100 * rv:.1f} %'}</td><td>{status}</td></tr>"
        )
    return (
        f"<p>{len(removed)} of {len(components)} components removed.</p>"
        "<table class='table table-sm'><tr><th>IC</th><th>ICLabel class</th>"
        "<th>P(brain)</th><th>dipole RV</th><th></th></tr>" + "".join(rows) + "</table>"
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
    fig = _bads_figure(raw_before, log.get("bad_channels", []))
    report.add_figure(
        fig,
        title="Bad channels",
        section="bad channels",
        caption=html.escape(json_line(log.get("bad_channels_by_criterion", {}))),
    )
    figs.append(fig)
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
            _ica_table(log.get("ica", {}).get("removed", []), components),
            title="ICA components: ICLabel and dipoles",
            section="ICA",
        )
    fig = _erp_figure(raw_before, raw_after, event)
    report.add_figure(fig, title="ERP at Cz/Pz before and after", section="ERP")
    figs.append(fig)
    stages = log.get("stages", [])
    report.add_html(
        "<table class='table table-sm'><tr><th>stage</th><th>s</th><th>peak MB</th></tr>"
        + "".join(
            f"<tr><td>{s['name']}</td><td>{s['seconds']:.2f}</td><td>{s['peak_mb']:.0f}</td></tr>"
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


def json_line(obj: object) -> str:
    import json

    return json.dumps(obj, default=str)
