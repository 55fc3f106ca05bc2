"""Sections 3 and 4 of the study report: the ERP statistics (``derivatives/erp/stats.json``
and its figures) and the trial labels (``labels.json``, ``labels.tsv``), with their agreement
with the simulator's truth on simulated data."""

from __future__ import annotations

import pandas as pd

from cogdata.safety import confined_file

from . import markup
from .context import Context, Section

#: The trial table's key columns (as ``cogreward erp`` and ``labels`` write them).
TRIAL_KEYS = ("subject", "task", "acq", "run", "trial")


def _ms(value: object) -> str:
    return markup.number(None if value is None else 1000 * float(value), "{:.0f}")


def _p(value: object) -> str:
    return markup.number(value, "{:.4g}")


def _cluster_rows(test: str, clusters: list[dict]) -> list[dict]:
    rows = []
    for c in clusters:
        where = c.get("channel_or_space")
        if isinstance(where, list):
            where = ", ".join(map(str, where[:8])) + (" ..." if len(where) > 8 else "")
        rows.append({
            "test": test, "channel / space": where,
            "window (ms)": f"{_ms(c.get('tmin_s'))}-{_ms(c.get('tmax_s'))}",
            "sign": c.get("sign", ""), "t sum": markup.number(c.get("t_sum"), "{:.1f}"),
            "p": _p(c.get("p")), "significant": "yes" if c.get("significant") else "no",
        })  # fmt: skip
    return rows


def _figure_order(stats: dict) -> list[tuple[str, str]]:
    """The figures of stats.json, the ERP at each channel and latency vs RT first."""
    figures = stats.get("figures") or {}
    channels = (stats.get("parameters") or {}).get("channels") or []
    first = [f"erp_{c}" for c in channels] + ["latency_rt"]
    names = [n for n in first if n in figures] + [n for n in figures if n not in first]
    return [(n, figures[n]) for n in names]


FIGURE_CAPTIONS = {
    "latency_rt": "Single-trial latency of the component against reaction time, with the "
    "least-squares line and the RT-bin averages.",
    "erp_subjects": "The ERP of each subject.",
    "topomaps": "Scalp maps of the conditions in the component's window.",
    "drop_reasons": "Trials kept and dropped, per reason.",
}


def erp_section(ctx: Context) -> Section:
    """The ERP figures with the significant clusters, the cluster tests, the peaks and the
    latency-RT relation."""
    section = Section("erp", "3. ERP statistics")
    folder = ctx.derivatives / "erp"
    path = folder / "stats.json"
    section.inputs = ["derivatives/erp/stats.json", "derivatives/erp/figures/*.png"]
    command = ctx.command("erp", ctx.root)
    if not path.is_file():
        section.not_run("No derivatives/erp/stats.json.", [command])
        return section
    stats = ctx.inputs.json(path, command=command)
    ct = stats.get("cluster_test") or {}
    paired = stats.get("paired_cluster_test") or {}
    conditions = " vs ".join(map(str, ct.get("conditions", [])))
    significant = [c for c in ct.get("clusters", []) if c.get("significant")]
    headline = (
        f"{len(significant)} significant cluster(s) of {conditions} "
        f"({ct.get('test', '')} test, {ct.get('n_permutations')} permutations, seed "
        f"{ct.get('seed')}): "
        + (", ".join(f"{c.get('channel_or_space')} {_ms(c.get('tmin_s'))}-"
                     f"{_ms(c.get('tmax_s'))} ms (p = {_p(c.get('p'))})"
                     for c in significant) or "none")
    )  # fmt: skip
    section.html("Result", markup.paragraph(headline))
    section.finding = headline
    for name, rel in _figure_order(stats):
        # a figure named in stats.json must lie in derivatives/erp (a path that leaves it is
        # refused, never embedded)
        confined_file(folder / rel, folder, container="derivatives/erp", owner="the ERP outputs",
                      fix=f"regenerate it with `{command}`")  # fmt: skip
        image = ctx.inputs.image(folder / rel, command=command)
        caption = FIGURE_CAPTIONS.get(name)
        if name.startswith("erp_") and not name.startswith("erp_lighting"):
            caption = ("Grand-average ERP of the conditions, any significant cluster shaded "
                       "and the component's window hatched.")  # fmt: skip
        section.image(f"Figure: {name}", image, caption=caption)
    rows = _cluster_rows("independent (trials)", ct.get("clusters", []))
    rows += _cluster_rows("paired (subjects)", paired.get("clusters", []))
    n_trials = ct.get("n_trials") or {}
    body = markup.paragraph(
        f"Independent test: {', '.join(f'{k} {v}' for k, v in n_trials.items())} trials, "
        f"threshold t = {markup.number(ct.get('threshold'))}. Paired test: "
        + (f"skipped ({paired['skipped']})" if paired.get("skipped") else
           f"{paired.get('n_subjects')} subjects, {paired.get('n_permutations')} sign flips "
           f"(smallest p {_p(paired.get('min_p'))})")
        + "."
    )  # fmt: skip
    significant_rows = [r for r in rows if r["significant"] == "yes"]
    body += markup.table(significant_rows or [{"test": "no significant cluster"}],
                         data_table="clusters-significant")  # fmt: skip
    body += markup.details(f"all {len(rows)} clusters", markup.table(rows, data_table="clusters"))
    section.html("Cluster permutation tests", body)
    peaks = []
    for column, levels in (stats.get("peaks") or {}).items():
        for level, channels in levels.items():
            for ch, peak in channels.items():
                peaks.append({
                    "by": column, "level": level, "channel": ch,
                    "latency (ms)": _ms(peak.get("latency_s")),
                    "amplitude (uV)": markup.number(peak.get("amplitude_uv")),
                })  # fmt: skip
    component = (stats.get("component") or {}).get("name", "component")
    section.html(f"Peaks of the {component}", markup.table(peaks, data_table="peaks"))
    lat = stats.get("latency_rt") or {}
    binned = stats.get("latency_rt_binned") or {}
    subj = lat.get("subject_mean") or {}
    items = [
        ("single trials", f"r = {markup.number(lat.get('r'), '{:.3f}')}, p = {_p(lat.get('p'))}"
         f", permutation p = {_p(lat.get('p_perm'))}, n = {lat.get('n')}"
         + (f" (skipped: {lat['skipped']})" if lat.get("skipped") else "")),
        ("subject means", f"r = {markup.number(subj.get('r'), '{:.3f}')}, n = {subj.get('n')}"
         + (f" (skipped: {subj['skipped']})" if subj.get("skipped") else "")),
        ("RT bins within subjects", f"slope {markup.number(binned.get('slope'), '{:.2f}')}, "
         f"r = {markup.number(binned.get('r'), '{:.3f}')}, {binned.get('n')} bins"
         + (f" (skipped: {binned['skipped']})" if binned.get("skipped") else "")),
        ("latency method", f"{lat.get('method', '')}, {lat.get('spatial_filter', '')} "
         f"spatial filter, window {lat.get('window_s')} s"),
    ]  # fmt: skip
    section.html("Latency vs reaction time", markup.facts(items))
    counts = stats.get("n_trials") or {}
    steps = stats.get("steps") or {}
    section.html("Trials and steps", markup.facts(
        [(k, v) for k, v in counts.items() if not isinstance(v, dict | list)]
        + [(f"step {k}", v) for k, v in steps.items()]
    ))  # fmt: skip
    section.html("Provenance: ERP statistics",
                 ctx.provenance([folder / "provenance.json"], command=command, shown_as="erp"),
                 tags=("provenance",))  # fmt: skip
    return section


# -- 4. labels ---------------------------------------------------------------------------------
def _label_figure(labelled: pd.DataFrame, threshold: float | None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.0), layout="constrained")
    values = labelled["measure_uv"].astype(float)
    bins = 30 if len(values) > 60 else 12
    for label, color in (("low", "C0"), ("high", "C3")):
        sel = values[labelled["label"] == label]
        ax.hist(sel, bins=bins, range=(values.min(), values.max()), alpha=0.6, color=color,
                label=f"{label} (n = {len(sel)})")  # fmt: skip
    if threshold is not None:
        ax.axvline(threshold, color="k", lw=1, label=f"threshold {threshold:.2f} uV")
    ax.set(xlabel="label measure (uV)", ylabel="trials", title="Label measure by class")
    ax.legend(fontsize=8)
    return fig


def labels_section(ctx: Context) -> Section:
    """The label rule, the threshold and the class balance (overall and per subject), and on
    simulated data the confusion of the labels with the true ERP class."""
    section = Section("labels", "4. Labels")
    folder = ctx.derivatives / "erp"
    section.inputs = ["derivatives/erp/labels.json", "derivatives/erp/labels.tsv"]
    command = ctx.command("labels", ctx.root)
    if not (folder / "labels.json").is_file():
        section.not_run("No derivatives/erp/labels.json.", [command])
        return section
    summary = ctx.inputs.json(folder / "labels.json", command=command)
    trials = ctx.inputs.table(folder / "labels.tsv", command=command,
                              required=(*TRIAL_KEYS, "label"))  # fmt: skip
    rule = summary.get("rule") or {}
    balance = summary.get("class_balance") or {}
    items = [
        ("rule", f"{rule.get('measure')} of {', '.join(rule.get('channels', []))} in "
                 f"{rule.get('window_s')} s, moving average {rule.get('moving_average')} "
                 f"samples, detrend {rule.get('detrend')}"),
        ("threshold", f"{markup.number(summary.get('threshold_uv'))} uV "
                      f"({summary.get('threshold_source', '')})"),
        ("labelled trials", f"{summary.get('n')} ({summary.get('conditions')})"),
        ("balance", ", ".join(f"{k} {v}" for k, v in balance.items())
         + f" (high fraction {markup.number(summary.get('high_fraction'), '{:.3f}')})"),
    ]  # fmt: skip
    section.html("Rule and balance", markup.facts(items))
    section.finding = f"{summary.get('n')} trials labelled: " + ", ".join(
        f"{k} {v}" for k, v in balance.items()
    )
    labelled = trials[trials["label"].astype(str).isin(["high", "low"])].copy()
    if len(labelled):
        by = labelled.groupby("subject")["label"].value_counts().unstack(fill_value=0)
        by = by.reindex(columns=["high", "low"], fill_value=0).reset_index()
        by["high fraction"] = (by["high"] / (by["high"] + by["low"])).map(lambda v: f"{v:.2f}")
        section.html("Balance per subject", markup.table(by, data_table="label-balance"))
        if "measure_uv" in labelled:
            section.figure("Label measure by class",
                           _label_figure(labelled, summary.get("threshold_uv")),
                           caption="The label measure of every labelled trial, by label, "
                           "with the threshold.")  # fmt: skip
    truth_path = ctx.derivatives / "simulation" / "trials.tsv"
    if truth_path.is_file():
        truth = ctx.inputs.table(truth_path, command=ctx.command("simulate", "--out", ctx.root),
                                 required=(*TRIAL_KEYS, "erp_class"))  # fmt: skip
        keys = list(TRIAL_KEYS)
        for frame in (labelled, truth):
            frame["trial"] = frame["trial"].astype(int)
            for k in ("subject", "task", "acq", "run"):
                frame[k] = frame[k].astype(str)
        merged = labelled.merge(truth[[*keys, "erp_class"]], on=keys, how="inner")
        confusion = pd.crosstab(merged["label"], merged["erp_class"])
        confusion = confusion.reindex(index=["high", "low"], columns=["high", "low"],
                                      fill_value=0)  # fmt: skip
        rows = [{"label": lab, "true high": int(confusion.loc[lab, "high"]),
                 "true low": int(confusion.loc[lab, "low"])}
                for lab in ("high", "low")]  # fmt: skip
        accuracy = float((merged["label"] == merged["erp_class"]).mean()) if len(merged) else None
        recorded = summary.get("agreement_with_simulation") or {}
        amplitude = recorded.get("measure_vs_true_amplitude") or {}
        items = [
            ("agreement with the true class",
             f"{markup.number(None if accuracy is None else 100 * accuracy, '{:.1f}')} % of "
             f"{len(merged)} trials"),
            ("recall", f"high {markup.number(recorded.get('recall_high'), '{:.3f}')}, low "
                       f"{markup.number(recorded.get('recall_low'), '{:.3f}')}"),
            ("measure vs true P3 amplitude", f"r = {markup.number(amplitude.get('r'), '{:.3f}')}"),
            ("ceilings", f"balance {markup.number(recorded.get('balance_ceiling'), '{:.3f}')}, "
                         "expected from the measure's d' " + markup.number(
                             recorded.get("agreement_expected_from_dprime"), "{:.3f}")),
        ]  # fmt: skip
        if accuracy is not None:
            section.finding += f"; {100 * accuracy:.1f} % agree with the true class"
        section.html(
            "Agreement with the simulator's truth",
            markup.table(rows, data_table="label-confusion",
                         caption="labels (rows) against the true ERP class (columns)")
            + markup.facts(items),
            tags=("truth",),
        )  # fmt: skip
    section.html("Provenance: labels",
                 ctx.provenance([folder / "labels_provenance.json"], command=command,
                                shown_as="labels"), tags=("provenance",))  # fmt: skip
    return section
