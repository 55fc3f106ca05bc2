"""The ``labels`` command: label every kept trial and write ``derivatives/erp/labels.*``.

:func:`run_labels` writes ``labels.tsv`` (one row per trial, kept or not, with its drop reason,
ERP measure and label), ``labels.json`` (the rule, threshold, class balance, drop counts, and
on simulated data the agreement with the true classes) and ``labels_provenance.json``. The
export reads them back through :func:`labels_for_export`. Every file is written to a temporary
name and renamed; a failed run leaves what was there.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd

from cogdata import io as cio
from cogdata.provenance import provenance

from . import epochs as ep_mod
from . import labels as lab
from .outputs import (
    TRIAL_KEYS,
    epoch_inputs,
    out_dir,
    simulation_truth,
    trial_counts,
    write_description,
)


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
    write_description(root)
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
