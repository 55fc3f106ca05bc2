"""The labelled export the reward-model tests train on (one place to change the labels).

Labels come from the simulator's truth (``derivatives/simulation/trials.tsv``: ``erp_class`` of
the trials with gaze on the lead vehicle). To switch the tests to rule-based labels (the output
of ``cogreward labels``), change :func:`truth_labels` only.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

#: Simulation of the reward model's test dataset at the ``easy`` realism level (the tolerances of
#: the reward-model tests are set for its bimodal P3): whether a
#: trial induces a P3 follows what the frames show (criticality: the gap and its closing), see
#: docs/simulator.md. Session fixtures ``reward_root``, ``export_dir``, ``trained`` (conftest).
REWARD_SIMULATION = dict(n_subjects=5, seed=11, duration_s=75.0, sessions="braking", realism="easy")


def read_trials(root: Path) -> pd.DataFrame:
    """The simulator's truth table, entity columns as str (subject zero-padded, run "1")."""
    return pd.read_csv(
        Path(root) / "derivatives" / "simulation" / "trials.tsv", sep="\t", na_values=["n/a"],
        keep_default_na=False,
        dtype={"subject": str, "task": str, "acq": str, "run": str, "control": str},
    )  # fmt: skip


def truth_labels(root: Path) -> pd.DataFrame:
    """A labels table (``cogdata.export.LABEL_COLUMNS``) from the simulator's ERP classes."""
    trials = read_trials(root)
    gaze = trials["gaze_on_lead"].astype(str).str.lower() == "true"
    trials = trials[gaze & trials["task"].eq("emergencybraking")].copy()
    trials["label"] = trials["erp_class"]
    trials["measure_uv"] = trials["p3_amplitude_uv"]
    cols = ["subject", "task", "acq", "run", "control", "trial", "onset_s", "label", "measure_uv"]
    return trials[cols].reset_index(drop=True)


def make_export(root: Path, out: Path, labels: pd.DataFrame | None = None) -> Path:
    """Write the labelled export of ``root`` (truth labels unless ``labels`` is given)."""
    from cogdata.export import export_frames

    return export_frames(root, truth_labels(root) if labels is None else labels, out)
