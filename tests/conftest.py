"""Shared fixtures: small simulated datasets, built once per test session."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import mne
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
mne.set_log_level("WARNING")


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory) -> Path:
    """Two participants, all five sessions, 90 s each (the main truth fixture)."""
    from cogdata.simulate import SimulationConfig, simulate_dataset

    root = tmp_path_factory.mktemp("sim") / "dataset"
    simulate_dataset(root, SimulationConfig(n_subjects=2, seed=7, duration_s=90.0, realism="easy"))
    return root


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    """One participant, the four braking sessions, 30 s each (copied and broken by tests)."""
    from cogdata.simulate import SimulationConfig, simulate_dataset

    root = tmp_path_factory.mktemp("tiny") / "dataset"
    simulate_dataset(
        root,
        SimulationConfig(n_subjects=1, seed=3, duration_s=30.0, sessions="braking", realism="easy"),
    )
    return root


@pytest.fixture()
def tiny_copy(tiny_root, tmp_path) -> Path:
    """A fresh, writable copy of the tiny dataset for one test to break."""
    dst = tmp_path / "dataset"
    shutil.copytree(tiny_root, dst)
    return dst


@pytest.fixture(scope="session")
def cleaned_root(tmp_path_factory) -> Path:
    """Three participants, the four braking sessions, 120 s each, cleaned with the shipped
    pipeline defaults (``derivatives/cogpipe``, no reports): the ERP, label and export fixture
    (~230 kept trials). About 2 minutes on two cores.
    """
    from analysis.preprocess.config import load_config
    from analysis.preprocess.runner import preprocess_dataset
    from cogdata.simulate import SimulationConfig, simulate_dataset

    root = tmp_path_factory.mktemp("cleaned") / "dataset"
    simulate_dataset(
        root,
        SimulationConfig(
            n_subjects=3, seed=11, duration_s=120.0, sessions="braking", realism="easy"
        ),
        n_jobs=2,
    )
    outcomes = preprocess_dataset(root, load_config(), n_jobs=2, report=False)
    assert all(o.status == "done" for o in outcomes), [o.error for o in outcomes]
    return root


@pytest.fixture(scope="session")
def reward_root(tmp_path_factory) -> Path:
    """The reward model's dataset (``reward_export.REWARD_SIMULATION``)."""
    from reward_export import REWARD_SIMULATION

    from cogdata.simulate import SimulationConfig, simulate_dataset

    root = tmp_path_factory.mktemp("reward") / "dataset"
    simulate_dataset(root, SimulationConfig(**REWARD_SIMULATION), n_jobs=2)
    return root


@pytest.fixture(scope="session")
def export_dir(reward_root, tmp_path_factory) -> Path:
    """The labelled export of :func:`reward_root` (truth labels)."""
    from reward_export import make_export

    return make_export(reward_root, tmp_path_factory.mktemp("reward-export") / "export")


@pytest.fixture(scope="session")
def trained(export_dir, tmp_path_factory) -> Path:
    """``cogreward train-reward`` of the light model with the shuffled-label control: the
    small trained reward model of the tests (reward model, RL specification)."""
    from cogreward.cli import main

    out = tmp_path_factory.mktemp("reward-model") / "light"
    rc = main(["train-reward", str(export_dir), "--out", str(out), "--shuffled-control", "-q"])
    assert rc == 0
    return out


# -- hostile-input fixtures (tests/test_hostile_*.py) ----------------------------------------
@pytest.fixture()
def outside(tmp_path) -> Path:
    """A folder beside the dataset copy: files a hostile dataset points at."""
    folder = tmp_path / "outside"
    folder.mkdir()
    return folder


@pytest.fixture()
def read_only(tmp_path):
    """Make a folder unwritable (chmod, or the immutable flag when running as root)."""
    made: list[Path] = []

    def make(folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        folder.chmod(0o555)
        if os.access(folder, os.W_OK):  # root ignores the mode bits
            folder.chmod(0o755)
            proc = subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
            if proc.returncode != 0:
                pytest.skip("cannot make a folder read-only here (root without chattr +i)")
        made.append(folder)
        return folder

    yield make
    for folder in made:
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
        folder.chmod(0o755)


# a small labelled export and a model trained on it, once per session
@pytest.fixture(scope="session")
def pair_root(tmp_path_factory) -> Path:
    """Two participants (the cross-validation needs two), braking sessions, 30 s each."""
    from cogdata.simulate import SimulationConfig, simulate_dataset

    root = tmp_path_factory.mktemp("hostile-pair") / "dataset"
    simulate_dataset(
        root,
        SimulationConfig(n_subjects=2, seed=5, duration_s=30.0, sessions="braking", realism="easy"),
    )
    return root


@pytest.fixture(scope="session")
def pair_labels(pair_root, tmp_path_factory) -> Path:
    from reward_export import truth_labels

    path = tmp_path_factory.mktemp("hostile-labels") / "labels.tsv"
    truth_labels(pair_root).to_csv(path, sep="\t", index=False, na_rep="n/a")
    return path


@pytest.fixture(scope="session")
def pair_export(pair_root, pair_labels, tmp_path_factory) -> Path:
    from cogreward.cli import main

    out = tmp_path_factory.mktemp("hostile-export") / "export"
    assert main(["export", str(pair_root), "--labels", str(pair_labels), "--out", str(out),
                 "-q"]) == 0  # fmt: skip
    return out


@pytest.fixture(scope="session")
def pair_model(pair_export, tmp_path_factory) -> Path:
    from cogreward.cli import main

    out = tmp_path_factory.mktemp("hostile-model") / "model"
    args = ["train-reward", str(pair_export), "--out", str(out), "--folds", "2", "--epochs",
            "1", "-q"]  # fmt: skip
    assert main(args) == 0
    return out


@pytest.fixture()
def labels_copy(tiny_root, tmp_path) -> Path:
    """The truth labels of the tiny dataset, in a file outside it."""
    from reward_export import truth_labels

    path = tmp_path / "labels" / "labels.tsv"
    path.parent.mkdir()
    truth_labels(tiny_root).to_csv(path, sep="\t", index=False, na_rep="n/a")
    return path


@pytest.fixture(scope="module")
def demos(tiny_root):
    """The tiny dataset's braking demonstrations (rl_demo.demos.load_demonstrations)."""
    from rl_demo.demos import load_demonstrations

    return load_demonstrations(tiny_root)


@pytest.fixture(scope="module")
def braking_env():
    """A 5-s EmergencyBrakingEnv (image track) shared by a module's tests."""
    from rl_demo.envs import EmergencyBrakingEnv

    env = EmergencyBrakingEnv(max_duration_s=5.0)
    yield env
    env.close()
