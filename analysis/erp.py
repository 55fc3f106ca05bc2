"""``derivatives/erp``: epochs, statistics, figures and labels of a dataset, with provenance.

:func:`run_labels` writes ``labels.tsv`` (one row per trial, kept or not, with its drop reason,
ERP measure and label), ``labels.json`` (the rule, threshold, class balance, drop counts, and
on simulated data the agreement with the true classes) and ``labels_provenance.json``.
:func:`run_erp` writes ``stats.json``, ``trials.tsv``, the figures and ``provenance.json``.
Every file is written to a temporary name and renamed; a failed run leaves what was there.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd

from cogdata import io as cio
from cogdata.provenance import package_versions, provenance

from . import epochs as ep_mod
from . import labels as lab

OUT = "erp"
TRIAL_KEYS = ("subject", "task", "acq", "run", "trial")


def out_dir(root: str | Path) -> Path:
    return Path(root) / "derivatives" / OUT


def _write_description(root: Path) -> None:
    path = out_dir(root) / "dataset_description.json"
    if path.exists():
        return
    cio.write_json(
        path,
        {
            "Name": "ERP statistics, figures and trial labels (cognitive-reward)",
            "BIDSVersion": "1.10.0",
            "DatasetType": "derivative",
            "GeneratedBy": [
                {
                    "Name": "cognitive-reward erp",
                    "Version": package_versions().get("cognitive-reward", "unknown"),
                }
            ],
            "SourceDatasets": [{"URL": "../../"}, {"URL": "../cogpipe/"}],
        },
    )


def epoch_inputs(root: Path, trials: pd.DataFrame, source: str) -> list[Path]:
    """The files the epochs were read from (for the provenance checksums)."""
    from cogdata import Dataset

    ds = Dataset(root)
    files: list[Path] = []
    seen = trials[["subject", "task", "acq", "run"]].drop_duplicates()
    for row in seen.itertuples(index=False):
        rec = ds.recording(
            subject=row.subject,
            task=row.task,
            acq=None if row.acq == "n/a" else row.acq,
            run=None if row.run == "n/a" else int(row.run),
        )
        files.append(ep_mod.clean_path(rec) if source == "clean" else rec.data_file)
        files.append(rec.key.sidecar_path(rec.root, "events", ".tsv"))
        if rec.has("gaze"):
            files.append(rec.key.gaze_path(rec.root))
    return [f for f in files if Path(f).exists()]


def simulation_truth(root: Path) -> pd.DataFrame | None:
    """The simulator's trials table, when the dataset is simulated."""
    path = Path(root) / "derivatives" / "simulation" / "trials.tsv"
    if not path.exists():
        return None
    truth = pd.read_csv(path, sep="\t", dtype={"subject": str, "run": str, "acq": str})
    return truth


def run_labels(
    root: str | Path,
    *,
    epoch_params: Mapping | None = None,
    rule: Mapping | None = None,
    subjects: Sequence[str] | None = None,
    task: str | None = None,
    progress: bool = False,
) -> dict:
    """Label every kept trial of ``root`` and write ``derivatives/erp/labels.*``.

    Returns the summary written to ``labels.json``.
    """
    started = time.perf_counter()
    root = Path(root)
    params = {**ep_mod.DEFAULTS, **dict(epoch_params or {})}
    rule = lab.check_rule(rule or {})
    epochs, trials = ep_mod.dataset_epochs(
        root, subjects=subjects, task=task, progress=progress, **params
    )
    if epochs is None:
        raise lab.LabelError(
            f"{root}: no trial is kept after the gaze and artifact checks "
            f"({len(trials)} trials): nothing to label"
        )
    table, summary = lab.label_trials(epochs, rule)
    n_trials = trial_counts(trials)
    keep_cols = [*TRIAL_KEYS, "measure_uv", "label"]
    merged = trials.merge(table[keep_cols], on=list(TRIAL_KEYS), how="left")
    merged = merged.rename(columns={"onset": "onset_s"})
    merged["label"] = merged["label"].fillna("n/a")
    columns = [
        *TRIAL_KEYS, "control", "lighting", "onset_s", "reaction_time", "kept", "drop_reason",
        "gaze_checked", "gaze_on_lead", "gaze_fraction", "measure_uv", "label",
    ]  # fmt: skip
    merged = merged[[c for c in columns if c in merged.columns]]
    summary["drop_counts_per_subject"] = n_trials.pop("per_subject")
    summary["subjects_without_kept_trials"] = n_trials.pop("subjects_without_kept_trials")
    summary["n_trials"] = n_trials
    summary["epochs"] = params
    truth = simulation_truth(root)
    if truth is not None:
        summary["agreement_with_simulation"] = lab.agreement(table, truth, list(TRIAL_KEYS))
    dest = out_dir(root)
    inputs = epoch_inputs(root, trials, params["source"])
    record = provenance(
        tool="cogreward labels",
        inputs=inputs,
        parameters={"epochs": params, "rule": rule},
        seed=None,
        root=root,
        duration_s=time.perf_counter() - started,
    )
    record["outputs"] = {"labels": "labels.tsv", "summary": "labels.json"}
    _write_description(root)
    cio.write_tsv(dest / "labels.tsv", merged)
    cio.write_json(dest / "labels.json", summary)
    cio.write_json(dest / "labels_provenance.json", record)
    return summary


def label_rule_for_export(labels_json: Path) -> dict | None:
    """The rule summary in ``labels.json`` (what an export records of its labels)."""
    if not labels_json.exists():
        return None
    summary = cio.read_json(labels_json)
    return {
        k: summary[k]
        for k in ("rule", "threshold_uv", "threshold_source", "class_balance", "n")
        if k in summary
    }


def labels_for_export(labels_tsv: Path) -> pd.DataFrame:
    """The labelled (kept) trials of ``labels.tsv``, with the rule attached (``attrs``)."""
    from cogdata.export import read_labels

    table = read_labels(labels_tsv)
    table = table[table["label"].astype(str).isin(["high", "low"])].copy()
    table["trial"] = table["trial"].astype(int)
    table["measure_uv"] = pd.to_numeric(table.get("measure_uv"), errors="coerce")
    rule = label_rule_for_export(labels_tsv.with_suffix(".json"))
    if rule is not None:
        table.attrs["label_rule"] = rule
    return table


def run_erp(
    root: str | Path,
    *,
    epoch_params: Mapping | None = None,
    channels: Sequence[str] = ("Cz", "Pz"),
    condition_column: str = "control",
    conditions: Sequence[str] = ("active", "passive"),
    n_permutations: int = 10000,
    seed: int = 0,
    n_jobs: int = 1,
    latency_window: Sequence[float] = (0.25, 0.6),
    subjects: Sequence[str] | None = None,
    task: str | None = None,
    spatial: bool = True,
    progress: bool = False,
) -> dict:
    """Epoch, test and plot; write ``derivatives/erp/`` (stats.json, trials.tsv, figures/,
    provenance.json). Returns the stats dict (plus ``_summary_lines`` for the console).
    """
    import matplotlib.pyplot as plt

    from .erp_figures import erp_figures, save_figures
    from .erp_stats import erp_statistics, write_stats

    started = time.perf_counter()
    root = Path(root)
    params = {**ep_mod.DEFAULTS, **dict(epoch_params or {})}
    if len(latency_window) != 2 or latency_window[0] >= latency_window[1]:
        raise ValueError(
            f"--latency-window {list(latency_window)}: give start,stop with start<stop"
        )
    if len(conditions) != 2:
        raise ValueError(f"--conditions {list(conditions)}: give exactly two conditions")
    epochs, trials = ep_mod.dataset_epochs(
        root, subjects=subjects, task=task, progress=progress, **params
    )
    if epochs is None:
        raise ValueError(
            f"{root}: no trial is kept after the gaze and artifact checks ({len(trials)} "
            "trials): nothing to analyse"
        )
    missing = [c for c in channels if c not in epochs.ch_names]
    if missing:
        raise ValueError(f"--channels: {missing} not in the recordings; pick from "
                         f"{', '.join(epochs.ch_names[:8])}, ...")  # fmt: skip
    md = epochs.metadata
    if condition_column not in md.columns:
        raise ValueError(f"--condition-column {condition_column!r} is not a trial column; "
                         f"columns: {', '.join(md.columns)}")  # fmt: skip
    present = set(md[condition_column].astype(str))
    absent = [c for c in conditions if c not in present]
    if absent:
        raise ValueError(f"--conditions: {absent} not found in column {condition_column!r} "
                         f"(levels: {', '.join(sorted(present))})")  # fmt: skip
    n_trials = trial_counts(trials)
    extra = [c for c in ("lighting",) if c in md.columns and c != condition_column]
    stats, table = erp_statistics(
        epochs, condition_column=condition_column, conditions=tuple(conditions),
        channels=tuple(channels), n_permutations=n_permutations, seed=seed, spatial=spatial,
        p3_window=tuple(latency_window), n_trials=n_trials, n_jobs=n_jobs,
        extra_columns=tuple(extra),
    )  # fmt: skip
    # the per-trial table: every trial (kept or dropped, with the reason), with the latencies
    lat_cols = [c for c in table.columns if c == "p3_latency_s" or c.startswith("mean_uv_")]
    full = trials.merge(table[[*TRIAL_KEYS, *lat_cols]], on=list(TRIAL_KEYS), how="left")
    full = full.rename(columns={"onset": "onset_s"}).drop(
        columns=["sample", "value", "duration", "trial_type"], errors="ignore"
    )
    figures = erp_figures(
        epochs, stats, table, condition_column=condition_column, conditions=tuple(conditions),
        channels=tuple(channels), extra_columns=tuple(extra),
    )  # fmt: skip
    dest = out_dir(root)
    _write_description(root)
    fig_paths = save_figures(figures, dest / "figures")
    for fig in figures.values():
        plt.close(fig)
    stats["figures"] = {k: str(Path(v).relative_to(dest)) for k, v in fig_paths.items()}
    stats["epochs"] = params
    write_stats(stats, dest / "stats.json")
    cio.write_tsv(dest / "trials.tsv", full)
    record = provenance(
        tool="cogreward erp",
        inputs=epoch_inputs(root, trials, params["source"]),
        parameters={
            "epochs": params, "channels": list(channels), "condition_column": condition_column,
            "conditions": list(conditions), "n_permutations": n_permutations,
            "latency_window": list(latency_window), "spatial": spatial, "n_jobs": n_jobs,
        },
        seed=seed,
        root=root,
        duration_s=time.perf_counter() - started,
    )  # fmt: skip
    record["outputs"] = {"stats": "stats.json", "trials": "trials.tsv", **stats["figures"]}
    cio.write_json(dest / "provenance.json", record)
    stats["_summary_lines"] = _summary_lines(stats, dest)
    return stats


def trial_counts(trials: pd.DataFrame) -> dict:
    """Trials in total, kept and dropped per reason, per subject, and the subjects left with
    no kept trial (``n_trials`` of stats.json and labels.json)."""
    counts = ep_mod.drop_counts(trials)
    total = counts.loc["total"]
    return {
        "total": int(len(trials)),
        "kept": int(total["kept"]),
        **{f"dropped_{r}": int(total[r]) for r in ep_mod.DROP_REASONS},
        "per_subject": {
            s: {k: int(v) for k, v in row.items()}
            for s, row in counts.drop(index="total").iterrows()
        },
        "subjects_without_kept_trials": without_kept_trials(counts),
    }


def without_kept_trials(counts: pd.DataFrame) -> list[str]:
    """Subjects all of whose trials were dropped (a line in the summary names each)."""
    per_subject = counts.drop(index="total")
    return sorted(str(s) for s in per_subject.index[per_subject["kept"] == 0])


def _summary_lines(stats: Mapping, dest: Path) -> list[str]:
    lines = []
    n = stats.get("n_trials", {})
    for subject in n.get("subjects_without_kept_trials", []):
        row = n.get("per_subject", {}).get(subject, {})
        lines.append(
            f"warning: sub-{subject} has no kept trial ({row.get('gaze', 0)} dropped for gaze, "
            f"{row.get('artifact', 0)} for artifacts): left out of the statistics"
        )
    lines.append(
        f"trials: {n.get('kept')} kept, {n.get('dropped_gaze')} dropped (gaze), "
        f"{n.get('dropped_artifact')} dropped (artifact), {n.get('dropped_edge', 0)} (edge)"
    )
    ct = stats.get("cluster_test", {})
    sig = [c for c in ct.get("clusters", []) if c.get("p") is not None and c["p"] < 0.05]
    lines.append(
        f"cluster test ({ct.get('n_permutations')} permutations): {len(sig)} significant "
        "cluster(s)"
        + "".join(
            f"; {c['channel_or_space']} {c['tmin_s']:.3f}-{c['tmax_s']:.3f} s p={c['p']:.4f}"
            for c in sig
        )
    )
    lat = stats.get("latency_rt", {})
    if lat.get("r") is not None:
        lines.append(
            f"P3 latency vs RT ({lat.get('level')}): r={lat['r']:.3f}, p={lat['p']:.2g}, "
            f"n={lat['n']}"
        )
    figs = stats.get("figures", {})
    if figs:
        lines.append(f"figures: {dest / 'figures'} ({', '.join(sorted(figs))})")
    return lines
