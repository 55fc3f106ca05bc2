"""
Read a bench-rl result
======================

``cogreward bench-rl --out OUT`` trains every (track, scenario, method, seed) of its grid and
writes one folder per run under ``OUT/runs/`` and the tables over the runs beside them:
``runs.csv`` (one row per run), ``table2.csv``/``.md`` (the study's Table 2 with the seeds
that learned and the IQM with bootstrap intervals), ``improvement.csv``/``.md`` (probability
of improvement of ``ours``), ``references.csv``/``.md`` (scripted, full-throttle and
standing-still drivers on the same evaluation episodes), ``curves.png`` and ``attention.png``.

This example reads the output ``make demo`` writes (``demo_output/bench-rl``). It is not run
when the guide is built: the benchmark needs minutes. To make a small output of your own:
``cogreward bench-rl --out OUT --preset demo --methods vanilla --scenarios braking``.
"""

# %%
# The tables over the runs
# ------------------------
# ``runs.csv`` holds each run's means over its evaluation episodes: route completion ``RC``
# (%), infraction penalty ``IP`` (0.6 per collision) and driving score ``DS = RC x IP``.
import json
from pathlib import Path

import numpy as np
import pandas as pd

from rl_demo.checkpoint import load_policy
from rl_demo.stats import improvement_table, method_table

OUT = Path("demo_output/bench-rl")
runs = pd.read_csv(OUT / "runs.csv")
print(runs[["track", "scenario", "method", "seed", "RC", "IP", "DS", "collision_rate"]])
print((OUT / "table2.md").read_text())

# %%
# The same statistics from ``runs.csv``: :func:`rl_demo.stats.method_table` and
# :func:`rl_demo.stats.improvement_table` recompute Table 2 and the probability of
# improvement (seeded bootstrap: the same runs give the same tables).
table = method_table(runs)
print(table.filter(regex="track|scenario|method|DS|learned").to_string())
print(improvement_table(runs))

# %%
# One run
# -------
# ``config.json`` is everything the run was made with (preset, environments, reward model's
# checksum), ``summary.json`` its scores and timings, ``episodes.csv`` the evaluation episodes
# (with each reward term summed over the episode, ``r_<term>``), ``curve.csv`` the training
# episodes.
run = sorted((OUT / "runs").iterdir())[0]
summary = json.loads((run / "summary.json").read_text())
print(run.name, {k: summary[k] for k in ("RC", "IP", "DS", "collision_rate", "cpu_s")})
print(pd.read_csv(run / "episodes.csv"))
print(pd.read_csv(run / "curve.csv").tail())

# %%
# Drive the saved policy again
# ----------------------------
# Every run saves its policy (``policy.safetensors`` and ``policy.json``);
# ``cogreward bench-rl-replay RUN`` re-drives the evaluation episodes and says whether they
# equal ``episodes.csv``. From Python, :func:`rl_demo.checkpoint.load_policy` rebuilds it
# (checked against the weights' checksum); here it acts on the frame stacks an image run
# keeps in ``attention.npz`` (the first evaluation episode's, with the attention maps).
policy, meta = load_policy(run)
print(meta["policy_class"], "track:", meta["track"])
if (run / "attention.npz").exists():
    frames = np.load(run / "attention.npz")["frames"]
    actions, _ = policy.predict(frames, deterministic=True)
    print("actions (throttle > 0, brake < 0):", actions.ravel())
