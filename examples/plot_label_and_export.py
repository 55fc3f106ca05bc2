"""
Label the trials and export the frames
======================================

``cogreward labels`` gives every kept brake trial a high or low ERP label (the study's rule:
a moving average, a measure in a window, a threshold; by default the mean 300-500 ms of a
centro-parietal channel mean, balanced to a 50/50 split), and ``cogreward export`` cuts the
stack of scene frames on display at each labelled onset: the training data of the reward
model. Here both run through their Python functions on a tiny simulated dataset, on the raw
EEG (``source="raw"``; a study labels the cleaned recordings).
"""

# %%
# A tiny dataset, labelled
# ------------------------
# :func:`analysis.erp.run_labels` writes ``derivatives/erp/labels.tsv`` and ``labels.json``
# and returns the summary: the threshold, the class balance and, on simulated data, the
# agreement with the simulator's true class.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import mne
import pandas as pd

from analysis.erp import run_labels
from cogdata.export import FrameExport, export_frames
from cogdata.simulate import SimulationConfig, simulate_dataset

mne.set_log_level("ERROR")
work = Path(tempfile.mkdtemp())
root = work / "dataset"
config = SimulationConfig(n_subjects=1, seed=3, duration_s=30.0, sessions="braking", realism="easy")
simulate_dataset(root, config)

summary = run_labels(root, epoch_params={"source": "raw"})
print("threshold (uV):", summary["threshold_uv"])
print("balance:", summary["class_balance"])
print("agreement with the true class:", summary["agreement_with_simulation"]["accuracy"])

labels = pd.read_csv(root / "derivatives/erp/labels.tsv", sep="\t", dtype={"subject": str})
print(labels.loc[labels["label"].notna(), ["acq", "run", "trial", "measure_uv", "label"]])

# %%
# The frame export
# ----------------
# Only the labelled (active) trials are exported; the passive ones have label ``n/a``. One
# stack of three consecutive frames per labelled trial (the frame on display at onset and the
# two before it), plus unlabelled stacks every 2 s away from the onsets.
out = export_frames(root, labels, work / "frames")
export = FrameExport(out)
print(export)
table = export.labelled()
print(table[["acq", "run", "trial", "label", "true_class", "p_high"]])

# %%
# The last frame of each labelled stack, by label (1 = high ERP). The lead vehicle is the
# box ahead on the road; the simulator makes a close, critical lead more likely to induce a
# P3 (``p_high``), so a high label goes with a larger lead box more often than not.
frames = export.frames
fig, axes = plt.subplots(2, 4, figsize=(8, 2.6))
for row, label in enumerate((1, 0)):
    picked = table[table["label"] == label].head(4)
    for ax, index in zip(axes[row], picked["index"], strict=False):
        ax.imshow(frames[index, -1], cmap="gray", vmin=0, vmax=255)
        ax.set_title(f"label {label}", fontsize=8)
for ax in axes.ravel():
    ax.axis("off")
plt.tight_layout()
