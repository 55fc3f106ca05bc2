"""What a cross-validation run reports: the out-of-fold predictions with the manifest
(``predictions.parquet``), the metrics against the simulator's true class, and the study's
Table 1 (accuracy per fold, mean, std, FPS) as a table and as Markdown."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .cross_validation import CVResult, fold_metrics
from .models import MODELS


def with_manifest(predictions: pd.DataFrame, manifest: pd.DataFrame) -> pd.DataFrame:
    """Out-of-fold predictions with the trial id, subject, control and, on simulated data, the
    true class and ``p_high`` of each stack (``predictions.parquet``)."""
    cols = [c for c in ("index", "trial_id", "subject", "control", "true_class", "p_high")
            if c in manifest.columns]  # fmt: skip
    out = predictions.merge(manifest[cols], on="index", how="left", validate="many_to_one")
    out = out.rename(columns={"proba": "probability"})
    if "true_class" not in out:
        out["true_class"] = -1
        out["p_high"] = np.nan
    order = ["model", "shuffled", "fold", "index", "trial_id", "subject", "control",
             "probability", "label", "true_class", "p_high"]  # fmt: skip
    return out[[c for c in order if c in out.columns]]


def truth_metrics(table: pd.DataFrame, predictions: pd.DataFrame) -> pd.DataFrame:
    """``table`` (cv.csv) with the accuracy and AUC of each fold against the simulator's true
    class (``accuracy_true``, ``auc_true``, nan on real data) and the fold's Bayes ceiling."""
    table = table.copy()
    for col in ("accuracy_true", "auc_true", "bayes_ceiling", "n_true"):
        table[col] = np.nan
    if "true_class" not in predictions:
        return table
    for i, row in table.iterrows():
        sel = (
            (predictions["model"] == row["model"])
            & (predictions["fold"] == row["fold"])
            & (predictions["shuffled"] == row["shuffled"])
            & (predictions["true_class"] >= 0)
        )
        part = predictions[sel]
        if part.empty:
            continue
        metrics = fold_metrics(part["true_class"].to_numpy(), part["probability"].to_numpy())
        p = part["p_high"].to_numpy(dtype=float)
        table.loc[i, ["accuracy_true", "auc_true", "n_true"]] = [
            metrics["accuracy"], metrics["auc"], metrics["n"]]  # fmt: skip
        table.loc[i, "bayes_ceiling"] = float(np.nanmean(np.maximum(p, 1.0 - p)))
    return table


def summary_table(
    cv: CVResult, fps: dict[str, float] | None = None, table: pd.DataFrame | None = None
) -> pd.DataFrame:
    """The study's Table 1: accuracy (%) per fold F1..Fk, mean, std, and FPS at batch 1; with the
    mean accuracy against the true class (``mean_true``) where ``table`` has it."""
    fps = fps or {}
    out = []
    table = cv.table if table is None else table
    for name, group in table.groupby("model", sort=False):
        row = {"model": name, "label": MODELS[name].label}
        for _, r in group.iterrows():
            row[f"F{int(r['fold'])}"] = round(100 * r["accuracy"], 1)
        row["mean"] = round(100 * group["accuracy"].mean(), 1)
        row["std"] = round(100 * group["accuracy"].std(ddof=0), 1)
        if "accuracy_true" in group and group["accuracy_true"].notna().any():
            row["mean_true"] = round(100 * group["accuracy_true"].mean(), 1)
            row["std_true"] = round(100 * group["accuracy_true"].std(ddof=0), 1)
        row["balanced_accuracy"] = round(100 * group["balanced_accuracy"].mean(), 1)
        row["auc"] = round(group["auc"].mean(), 3)
        row["f1_score"] = round(group["f1"].mean(), 3)
        row["fps"] = round(fps[name], 1) if name in fps else np.nan
        out.append(row)
    return pd.DataFrame(out)


def summary_markdown(
    summary: pd.DataFrame, *, shuffled: bool = False, note: str = "",
    bayes_ceiling: float | None = None, footprint_ceiling: float | None = None,
) -> str:  # fmt: skip
    """The summary table as Markdown, with a caption saying what the columns are and, on
    simulated data, the two ceilings of the export (:mod:`cogdata.ceilings`)."""
    folds = [c for c in summary.columns if c.startswith("F") and c[1:].isdigit()]
    truth = "mean_true" in summary.columns and summary["mean_true"].notna().any()
    head = ["Model", *folds, "Mean", *(["Vs true class"] if truth else []), "Bal. acc.", "AUC",
            "FPS"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in summary.iterrows():
        true_cell = (
            ["n/a" if pd.isna(r["mean_true"]) else f"{r['mean_true']:.1f} +- {r['std_true']:.1f}"]
            if truth
            else []
        )
        cells = [r["label"], *(f"{r[f]:.1f}" for f in folds), f"{r['mean']:.1f} +- {r['std']:.1f}",
                 *true_cell, f"{r['balanced_accuracy']:.1f}", f"{r['auc']:.3f}",
                 "n/a" if pd.isna(r["fps"]) else f"{r['fps']:.0f}"]  # fmt: skip
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    caption = (
        f"Accuracy (%) against the labels per subject-grouped fold (F1..F{len(folds)}) and mean "
        "+- std; balanced accuracy (%) and AUC are fold means; FPS: frame stacks per second at "
        "batch 1 on this CPU, one thread. Every model trained from scratch (no pretrained "
        "weights)."
    )
    if truth:
        caption += (
            " 'Vs true class': mean +- std accuracy (%) of the same predictions against the "
            "simulator's true ERP class."
        )
    if bayes_ceiling is not None and np.isfinite(bayes_ceiling):
        caption += (
            " Ceilings of the accuracy against the true class on these stacks: "
            f"{100 * bayes_ceiling:.1f} % for a classifier that knows each trial's p_high "
            "(the scene's gap, TTC and control mode: mean(max(p_high, 1 - p_high)))"
        )
        if footprint_ceiling is not None and np.isfinite(footprint_ceiling):
            caption += (
                f", {100 * footprint_ceiling:.1f} % for one that sees only the vehicles' "
                "pixels in the frames (the majority class of each group of stacks with "
                "identical vehicle footprints)"
            )
        caption += "."
    if shuffled:
        caption += " LABELS SHUFFLED within subject (chance-level control)."
    if note:
        caption += " " + note
    return "\n".join(lines) + "\n\n" + caption + "\n"
