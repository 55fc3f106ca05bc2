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

import numpy as np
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
    keep_cols = [*TRIAL_KEYS, "measure_uv", "label"]
    merged = trials.merge(table[keep_cols], on=list(TRIAL_KEYS), how="left")
    merged = merged.rename(columns={"onset": "onset_s"})
    merged["label"] = merged["label"].fillna("n/a")
    columns = [
        *TRIAL_KEYS, "control", "lighting", "onset_s", "reaction_time", "kept", "drop_reason",
        "gaze_checked", "gaze_on_lead", "gaze_fraction", "measure_uv", "label",
    ]  # fmt: skip
    merged = merged[[c for c in columns if c in merged.columns]]
    counts = ep_mod.drop_counts(trials)
    summary["n_trials"] = {
        "total": int(len(trials)),
        "kept": int(counts.loc["total", "kept"]),
        **{f"dropped_{r}": int(counts.loc["total", r]) for r in ep_mod.DROP_REASONS},
    }
    summary["drop_counts_per_subject"] = {
        s: {k: int(v) for k, v in row.items()} for s, row in counts.drop(index="total").iterrows()
    }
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


def as_float(value) -> float | None:
    try:
        out = float(value)
    except (TypeError, ValueError):
        return None
    return out if np.isfinite(out) else None
