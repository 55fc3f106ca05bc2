"""
Load a dataset and plot an ERP
==============================

Simulate a tiny dataset (one participant, the four emergency-braking sessions of 30 s, the
``easy`` realism level), open it with :class:`cogdata.Dataset`, look at one recording's
streams, then epoch every brake onset with :func:`analysis.erp.dataset_epochs` and plot the
active and passive averages at Pz. On a real study the epochs come from the cleaned
recordings (``cogreward preprocess``); here ``source="raw"`` epochs the band-passed raw EEG,
which is enough to see the P3 of the strong ``easy`` signal.
"""

# %%
# Simulate and open the dataset
# -----------------------------
# :func:`~cogdata.simulate.simulate_dataset` is what ``cogreward simulate`` runs; the same
# seed writes the same bytes. The folder is a temporary one.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import mne
import pandas as pd

import cogdata
from analysis.erp import dataset_epochs
from cogdata.simulate import SimulationConfig, simulate_dataset

mne.set_log_level("ERROR")
root = Path(tempfile.mkdtemp()) / "dataset"
config = SimulationConfig(n_subjects=1, seed=3, duration_s=30.0, sessions="braking", realism="easy")
simulate_dataset(root, config)

ds = cogdata.Dataset(root)
print(ds.subjects, ds.tasks, len(ds), "recordings")

# %%
# One recording and its streams
# -----------------------------
# Every stream is on the EEG clock (seconds from the first EEG sample).
(rec,) = ds.recordings(task="emergencybraking", control="active", lighting="day")
print(rec)
events = rec.events()
print(events.loc[events.trial_type == "brake_onset", ["onset", "reaction_time", "gap_m"]])
frames = rec.frames()
print("frames:", frames.shape, frames.dtype, "gaze samples:", len(rec.gaze()))

# %%
# Epochs around the brake onsets, and the ERP at Pz
# -------------------------------------------------
# Trials whose gaze is off the lead vehicle are dropped (``trials.drop_reason`` says why).
# The simulator's ground truth (``derivatives/simulation/trials.tsv``) says which trials
# carry a P3 (``erp_class``); the averages of those and of the others show what the label
# and the reward model are asked to recover. Eighteen trials make noisy averages: the
# averages are low-passed at 15 Hz for the figure.
epochs, trials = dataset_epochs(root, source="raw")
print(trials.groupby("control")["kept"].agg(["sum", "size"]))

truth = pd.read_csv(root / "derivatives/simulation/trials.tsv", sep="\t", dtype=str)
keys = ["subject", "acq", "run", "trial"]
meta = epochs.metadata[keys].astype(str).merge(truth[[*keys, "erp_class"]], on=keys, how="left")
epochs.metadata = epochs.metadata.assign(erp_class=meta["erp_class"].to_numpy())

curves = [
    ("control == 'active'", "active", "C3", "-"),
    ("control == 'passive'", "passive", "C0", "-"),
    ("erp_class == 'high'", "true class high", "k", "--"),
]
fig, ax = plt.subplots(figsize=(6, 3.5))
for query, name, colour, style in curves:
    evoked = epochs[query].average(picks="Pz").filter(None, 15.0)
    ax.plot(
        evoked.times, evoked.data[0] * 1e6, style, color=colour, label=f"{name} (n={evoked.nave})"
    )
ax.axvspan(0.3, 0.5, color="0.9", zorder=0)
ax.axvline(0, color="k", lw=0.8)
ax.set(xlabel="time from brake onset (s)", ylabel="Pz (uV)", title="ERP at Pz, raw EEG")
ax.legend(fontsize=8)
plt.tight_layout()
