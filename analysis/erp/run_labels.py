"""The ``labels`` command: label the kept trials and write ``derivatives/erp/labels.*``.

By default only the active-driving trials are labelled (the study's driving sessions, whose
frames train the reward model; its passive sessions are the ERP baseline), with the balanced
threshold computed on them; ``conditions`` selects other control modes. Trials of other
conditions keep their row in ``labels.tsv`` with label ``n/a``, so the export leaves them out.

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

import numpy as np
import pandas as pd

from cogdata import io as cio
from cogdata.provenance import provenance
from cogdata.safety import check_writable, output_lock

from . import epochs as ep_mod
from . import labels as lab
from .outputs import (
    TRIAL_KEYS,
    epoch_inputs,
    out_dir,
    quiet_mne,
    simulation_truth,
    trial_counts,
    write_description,
)

#: Control modes labelled by default: the driving sessions.
DEFAULT_CONDITIONS: tuple[str, ...] = ("active",)


def check_conditions(conditions: Sequence[str] | str | None) -> list[str] | None:
    """The control modes to label (None: all), checked against ``cogdata.layout.CONTROL_MODES``."""
    from cogdata.layout import CONTROL_MODES

    if conditions is None:
        return None
    if isinstance(conditions, str):
        conditions = [c.strip() for c in conditions.split(",") if c.strip()]
    conditions = list(conditions)
    if conditions == ["all"]:
        return None
    unknown = [c for c in conditions if c not in CONTROL_MODES]
    if unknown or not conditions:
        raise lab.LabelError(
            f"conditions {conditions}: use one or more of {', '.join(CONTROL_MODES)}, or all"
        )
    return conditions


def run_labels(
    root: str | Path,
    *,
    epoch_params: Mapping | None = None,
    rule: Mapping | None = None,
    subjects: Sequence[str] | None = None,
    task: str | None = None,
    conditions: Sequence[str] | None = DEFAULT_CONDITIONS,
    progress: bool = False,
) -> dict:
    """Label the kept trials of ``root`` and write ``derivatives/erp/labels.*``.

    Parameters
    ----------
    conditions : sequence of str | None
        Control modes whose trials are labelled (default ``("active",)``); None for every
        trial. The balanced threshold is computed on these trials only. A dataset that
        records no control mode has every trial labelled (``conditions_note`` says so).

    Returns the summary written to ``labels.json``.
    """
    started = time.perf_counter()
    root = Path(root)
    params = {**ep_mod.DEFAULTS, **dict(epoch_params or {})}
    rule = lab.check_rule(rule or {})
    conditions = check_conditions(conditions)
    check_writable(out_dir(root), option="derivatives/erp")
    with (
        output_lock(out_dir(root) / "labels.tsv", what="`cogreward labels`"),
        quiet_mne(not progress),
    ):
        return _run_labels(root, params, rule, subjects, task, conditions, progress, started)


def _run_labels(root, params, rule, subjects, task, conditions, progress, started) -> dict:
    epochs, trials = ep_mod.dataset_epochs(
        root, subjects=subjects, task=task, progress=progress, **params
    )
    if epochs is None:
        raise lab.LabelError(
            f"{root}: no trial is kept after the gaze and artifact checks "
            f"({len(trials)} trials): nothing to label"
        )
    from cogdata.layout import CONTROL_MODES

    known = epochs.metadata["control"].astype(str).isin(CONTROL_MODES)
    no_control_mode = conditions is not None and not known.any()
    if no_control_mode:  # a dataset that records no control mode: every trial is labelled
        conditions = None
    if conditions is not None:
        selected = epochs.metadata["control"].astype(str).isin(conditions).to_numpy()
        if not selected.any():
            present = sorted(set(epochs.metadata["control"].astype(str)))
            raise lab.LabelError(
                f"{root}: no kept trial of condition(s) {', '.join(conditions)} (kept trials are "
                f"{', '.join(present)}): pass --conditions with one of those, or all"
            )
        epochs = epochs[np.flatnonzero(selected)]
    table, summary = lab.label_trials(epochs, rule)
    summary["conditions"] = list(conditions) if conditions is not None else "all"
    if no_control_mode:
        summary["conditions_note"] = (
            "the dataset records no control mode (scans.tsv / eeg.json): every kept trial "
            "is labelled"
        )
    n_trials = trial_counts(trials)
    keep_cols = [*TRIAL_KEYS, "measure_uv", "label"]
    merged = trials.merge(table[keep_cols], on=list(TRIAL_KEYS), how="left")
    merged = merged.rename(columns={"onset": "onset_s"})
    not_kept = ~merged["kept"].astype(bool)  # a duplicated event shares its trial's number
    merged.loc[not_kept, "measure_uv"] = float("nan")
    merged["label"] = merged["label"].where(~not_kept, None).fillna("n/a")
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
