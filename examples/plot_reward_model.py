"""
Score frames with the reward model
==================================

The cognitive reward model maps a stack of three semantic frames to the probability that the
driver's brain responded with a high ERP; in the RL benchmark it is the reward term
``r_cog``. ``cogreward train-reward`` writes a model folder (safetensors weights, ``model.json``
metadata, an ONNX copy) and :class:`rewardmodel.reward.CognitiveReward` (importable as
``rewardmodel.CognitiveReward``) loads it, checks it and scores batches of uint8 stacks.

To run in seconds this example trains the light CNN on a tiny export (two simulated
participants of 30 s, two folds, at most 30 epochs): its numbers mean nothing. ``make demo``
trains a real one on six participants into ``demo_output/model``; load that folder the same
way.
"""

# %%
# A tiny labelled export and a model trained on it
# ------------------------------------------------
# The command line, called from Python (``cogreward.cli.main`` takes the arguments of
# ``cogreward``); the model folder holds the cross-validation table and the final model.
import contextlib
import io
import tempfile
from pathlib import Path

import gymnasium as gym
import matplotlib.pyplot as plt
import mne
import numpy as np
import pandas as pd

import rl_demo.envs  # noqa: F401  (registers the environments)
from analysis.erp import run_labels
from cogdata.export import FrameExport, export_frames
from cogdata.simulate import SimulationConfig, simulate_dataset
from cogreward.cli import main
from rewardmodel import CognitiveReward
from rl_demo.envs.scripted import acc_action

mne.set_log_level("ERROR")
work = Path(tempfile.mkdtemp())
root = work / "dataset"
config = SimulationConfig(n_subjects=2, seed=5, duration_s=30.0, sessions="braking", realism="easy")
simulate_dataset(root, config)
run_labels(root, epoch_params={"source": "raw"})
labels = pd.read_csv(root / "derivatives/erp/labels.tsv", sep="\t", dtype={"subject": str})
export_frames(root, labels, work / "frames")

args = ["train-reward", str(work / "frames"), "--out", str(work / "model"), "--folds", "2"]
with contextlib.redirect_stdout(io.StringIO()):  # the command prints its table and paths
    assert main([*args, "--epochs", "30", "-q"]) == 0
print(sorted(p.name for p in (work / "model").iterdir()))
print((work / "model" / "summary.md").read_text().split("\n\n")[0])

# %%
# Load and score
# --------------
# The model refuses input of another shape, dtype or value range; a batch of ``B`` stacks
# gives ``B`` probabilities.
reward = CognitiveReward.load(work / "model", device="cpu")
export = FrameExport(work / "frames")
stacks = np.asarray(export.frames[:8])
print(stacks.shape, stacks.dtype, "->", np.round(reward(stacks), 3))

# %%
# Along an episode of the braking environment
# -------------------------------------------
# The environment's observations are the same frame stacks, so the model scores them as they
# come: here along an episode of the scripted ACC driver, against the true TTC.
env = gym.make("cogreward/EmergencyBraking-v0", map="eval")
obs, info = env.reset(seed=0)
p_high, ttc, done = [], [], False
while not done:
    obs, _, terminated, truncated, info = env.step(acc_action(info))
    p_high.append(float(reward(obs)[0]))
    ttc.append(info["ttc"])
    done = terminated or truncated
env.close()

fig, ax = plt.subplots(figsize=(6, 3))
t = np.arange(len(p_high)) / 10.0
ax.plot(t, p_high, label="P(high ERP)")
ax.plot(t, np.asarray(ttc) / 5.0, label="TTC / 5 s")
ax.set(xlabel="time (s)", ylim=(0, 1.05), title="reward model along an ACC episode")
ax.legend(fontsize=8)
plt.tight_layout()
