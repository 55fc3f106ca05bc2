"""
Clean a recording and open its report
=====================================

``cogreward preprocess`` runs the study's cleaning on every recording of a dataset:
band-pass 0.5-100 Hz, resampling to 250 Hz, line-noise removal, bad-channel detection, ASR,
interpolation and average reference, ICA with ICLabel. Each recording gets a cleaned FIF, a
log of what every stage found, its config, a provenance record and an HTML report
(:class:`mne.Report`) under ``derivatives/cogpipe/``.

This example is not run when the guide is built: cleaning takes about 10 s per 30-s
recording on one core (ICA and its labels are most of it). Run it as a script.
"""

# %%
# A tiny dataset, cleaned
# -----------------------
# :func:`analysis.preprocess.preprocess_dataset` is what the command runs; the config is the
# shipped default (``analysis/preprocess/default_config.toml``; ``--config FILE`` overrides
# it). A second call finds every recording up to date and skips it (``status`` ``cached``).
import json
import tempfile
import webbrowser
from pathlib import Path

import mne

from analysis.preprocess import load_config, preprocess_dataset
from cogdata.simulate import SimulationConfig, simulate_dataset

mne.set_log_level("ERROR")
root = Path(tempfile.mkdtemp()) / "dataset"
config = SimulationConfig(n_subjects=1, seed=3, duration_s=30.0, sessions="braking", realism="easy")
simulate_dataset(root, config)

outcomes = preprocess_dataset(root, load_config(), tasks=["emergencybraking"])
for outcome in outcomes:
    print(outcome.recording, outcome.status, f"{outcome.seconds:.1f} s")

# %%
# What the log says
# -----------------
# The log of one recording: the bad channels found (and which criterion flagged each), the
# seconds ASR repaired, the ICA components removed and why, and each stage's time and memory.
clean = root / "derivatives" / "cogpipe" / "sub-01" / "eeg"
stem = "sub-01_task-emergencybraking_acq-day_run-1_desc-clean"
log = json.loads((clean / f"{stem}_log.json").read_text())
print("bad channels:", log["bad_channels"])
print("ASR repaired:", log["repaired_s"], "s")
print("ICA:", log["ica"]["n_components"], "components; removed:")
for component in log["ica"]["removed"]:
    print(f"  component {component['component']}: {'; '.join(component['reasons'])}")
for stage in log["stages"]:
    print(f"  {stage['name']:<12} {stage['seconds']:6.2f} s  {stage['peak_mb']:7.1f} MB")

# %%
# The truth it is checked against
# -------------------------------
# On simulated data ``derivatives/simulation/recordings.tsv`` lists the bad channels the
# simulator injected, with their kind.
truth = (root / "derivatives" / "simulation" / "recordings.tsv").read_text()
print(truth)

# %%
# The cleaned recording and its report
# ------------------------------------
# The cleaned FIF is an ordinary :class:`mne.io.Raw`; the report opens in any browser,
# offline.
raw = mne.io.read_raw_fif(clean / f"{stem}_eeg.fif")
print(raw)
webbrowser.open((clean / f"{stem}_report.html").as_uri())
