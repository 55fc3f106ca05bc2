"""What the ``erp`` and ``labels`` commands share: the output folder ``derivatives/erp``, its
dataset description, the input files of the provenance, the simulator's truth and the trial
counts of ``stats.json`` and ``labels.json``, and the ``-q`` silence of MNE.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import mne
import pandas as pd

from cogdata import io as cio
from cogdata.provenance import package_versions

from . import epochs as ep_mod

OUT = "erp"
TRIAL_KEYS = ("subject", "task", "acq", "run", "trial")


def out_dir(root: str | Path) -> Path:
    return Path(root) / "derivatives" / OUT


def write_description(root: Path) -> None:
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
        if source == "clean":
            files += [ep_mod.clean_path(rec), rec.key.sidecar_path(rec.root, "events", ".tsv")]
        else:
            files += rec.eeg_files()  # the header, the files it names and its sidecars
        # the gaze check reads the gaze samples and the frames on display
        files += [rec.key.gaze_path(rec.root), rec.key.gaze_path(rec.root, ".json"),
                  rec.key.frames_path(rec.root), rec.key.frames_index_path(rec.root)]  # fmt: skip
    unique = dict.fromkeys(Path(f) for f in files if Path(f).exists())
    return list(unique)


def simulation_truth(root: Path) -> pd.DataFrame | None:
    """The simulator's trials table, when the dataset is simulated."""
    path = Path(root) / "derivatives" / "simulation" / "trials.tsv"
    if not path.exists():
        return None
    truth = pd.read_csv(path, sep="\t", dtype={"subject": str, "run": str, "acq": str})
    return truth


def trial_counts(trials: pd.DataFrame) -> dict:
    """Trials in total, kept and dropped per reason, per subject, and the subjects left with
    no kept trial (``n_trials`` of stats.json and labels.json)."""
    counts = ep_mod.drop_counts(trials)
    total = counts.loc["total"]
    return {
        "total": int(len(trials)),
        "kept": int(total["kept"]),
        **{f"dropped_{r}": int(total[r]) for r in ep_mod.DROP_REASONS},
        "per_subject": {
            s: {k: int(v) for k, v in row.items()}
            for s, row in counts.drop(index="total").iterrows()
        },
        "subjects_without_kept_trials": without_kept_trials(counts),
    }


def without_kept_trials(counts: pd.DataFrame) -> list[str]:
    """Subjects all of whose trials were dropped (a line in the summary names each)."""
    per_subject = counts.drop(index="total")
    return sorted(str(s) for s in per_subject.index[per_subject["kept"] == 0])


@contextmanager
def quiet_mne(quiet: bool) -> Iterator[None]:
    """Under ``-q``: MNE's logger at ERROR for the block, which also turns its progress bars
    off (:class:`mne.utils.ProgressBar` is disabled above the INFO level)."""
    if not quiet:
        yield
        return
    with mne.utils.use_log_level("error"):
        yield
