"""The cognitive reward model: truth on simulated data, checkpoints, ONNX, input checks, CLI.

One small simulated dataset per test session (5 subjects, the four braking sessions, 75 s each),
labelled with the simulator's ERP classes (:mod:`reward_export`), trained once through the
command line (fixtures in ``conftest.py``); the tests read what that run wrote.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from reward_export import make_export, read_trials, truth_labels

from cogdata.export import FrameExport
from cogreward.cli import main
from rewardmodel import CheckpointError, CognitiveReward, checkpoint, load_model, train
from rewardmodel.models import MODEL_NAMES, build_model
from rewardmodel.speed import random_stacks

# The dataset, its export and the trained light model are session fixtures of conftest.py
# (reward_root, export_dir, trained), shared with tests/test_rl_spec.py.


def _cv(trained: Path) -> pd.DataFrame:
    return pd.read_csv(trained / "cv.csv")


# -- truth -----------------------------------------------------------------------------------
def test_light_cv_accuracy_above_chance_and_control(trained):
    cv = _cv(trained)
    light = cv[(cv["model"] == "light") & ~cv["shuffled"]]
    control = cv[(cv["model"] == "light") & cv["shuffled"]]
    assert len(light) == len(control) == 5
    assert light["accuracy"].mean() >= 0.65, light
    assert light["auc"].mean() >= 0.7, light
    assert 0.35 <= control["accuracy"].mean() <= 0.65, control
    assert light["accuracy"].mean() > control["accuracy"].mean() + 0.1
    # the control was trained on the same folds
    assert list(light["test_subjects"]) == list(control["test_subjects"])


def test_folds_grouped_by_subject(export_dir, trained):
    folds = json.loads((trained / "folds.json").read_text())["folds"]
    tested = [s for f in folds for s in f["test_subjects"]]
    assert sorted(tested) == ["01", "02", "03", "04", "05"]  # each subject tested exactly once
    data = train.load_labelled(export_dir, n_folds=5)
    for fold in train.make_folds(data.labels, data.subjects, 5, seed=0, val_fraction=0.2):
        parts = [set(data.subjects[p]) for p in (fold.train, fold.val, fold.test)]
        assert not (parts[0] & parts[1]) and not (parts[0] & parts[2]) and not (parts[1] & parts[2])
        assert len(fold.val) and len(fold.test)


def test_high_criticality_scenes_score_higher(reward_root, export_dir, trained):
    """Out-of-fold predictions (each stack scored by a model that never saw its subject)."""
    pred = pd.read_parquet(trained / "predictions.parquet")
    pred = pred[(pred["model"] == "light") & ~pred["shuffled"]]
    manifest = FrameExport(export_dir).manifest
    keys = ["subject", "task", "acq", "run", "trial"]
    joined = pred.drop(columns=["subject"]).merge(manifest[["index", *keys]], on="index")
    joined = joined.astype({"subject": str, "run": str})
    joined = joined.merge(read_trials(reward_root)[[*keys, "criticality", "p_high"]], on=keys)
    assert len(joined) == len(pred)
    low, high = joined["criticality"].quantile([1 / 3, 2 / 3])
    p_high = joined.loc[joined["criticality"] >= high, "probability"].mean()
    p_low = joined.loc[joined["criticality"] <= low, "probability"].mean()
    assert p_high > p_low + 0.2, (p_high, p_low)
    # predictions.parquet carries the simulator's truth of each stack
    np.testing.assert_allclose(joined["p_high_x"], joined["p_high_y"], atol=1e-9)


def test_predictions_and_truth_accuracy(export_dir, trained):
    """Every labelled stack has one out-of-fold prediction per model; cv.csv's accuracy against
    the true class is recomputed from them; the Bayes ceiling is in the caption."""
    pred = pd.read_parquet(trained / "predictions.parquet")
    light = pred[(pred["model"] == "light") & ~pred["shuffled"]]
    labelled = FrameExport(export_dir).labelled()
    assert sorted(light["index"]) == sorted(labelled["index"])
    assert set(pred.columns) >= {"trial_id", "subject", "fold", "model", "probability", "label",
                                 "true_class", "p_high"}  # fmt: skip
    assert (light["true_class"] >= 0).all() and light["p_high"].between(0, 1).all()
    cv = _cv(trained)
    row = cv[(cv["model"] == "light") & ~cv["shuffled"]].iloc[0]
    part = light[light["fold"] == row["fold"]]
    acc = ((part["probability"] >= 0.5).astype(int) == part["true_class"]).mean()
    assert abs(row["accuracy_true"] - acc) < 1e-4
    sim = FrameExport(export_dir).meta["simulation"]
    caption = (trained / "summary.md").read_text()
    assert (
        f"{100 * sim['bayes_ceiling']:.1f} % for a classifier that knows each trial's p_high"
        in caption
    )
    assert (
        f"{100 * sim['footprint_ceiling']:.1f} % for one that sees only the vehicles' pixels"
        in caption
    )


def test_footprint_ceiling_groups_stacks_the_vehicles_cannot_tell_apart(export_dir):
    """The export's footprint ceiling, recomputed independently (pandas groupby over the bytes
    of each stack's vehicle mask), is the majority-class accuracy within groups of identical
    vehicle pixels; it is at most the Bayes ceiling, and on a hand-made case exact."""
    from cogdata.ceilings import footprint_ceiling
    from cogdata.layout import SEMANTIC_CLASSES

    export = FrameExport(export_dir)
    sim = export.meta["simulation"]
    labelled = export.labelled()
    labelled = labelled[labelled["true_class"] >= 0]
    frames = np.load(export_dir / "frames.npy", mmap_mode="r")[labelled["index"].to_numpy()]
    lead, other = SEMANTIC_CLASSES["lead_vehicle"], SEMANTIC_CLASSES["other_vehicle"]
    mask = (frames == lead).astype(np.uint8) + 2 * (frames == other)
    table = pd.DataFrame({"key": [m.tobytes() for m in mask],
                          "p": labelled["p_high"].to_numpy(float)})  # fmt: skip
    g = table.groupby("key")["p"].agg(["sum", "count"])
    expected = float(np.maximum(g["sum"], g["count"] - g["sum"]).sum() / len(table))
    assert sim["footprint_ceiling"] == pytest.approx(expected, abs=1e-4)
    assert sim["n_footprints"] == len(g)
    assert 0.5 <= sim["footprint_ceiling"] <= sim["bayes_ceiling"] + 1e-9
    # hand-made: two stacks alike (p 0.9 and 0.2), two unique (0.7, 0.4): (1.1 + 0.7 + 0.6) / 4
    stacks = np.zeros((4, 3, 45, 80), np.uint8)
    stacks[:2, :, 10, 10] = lead
    stacks[2, :, 20, 20] = lead
    stacks[1, :, 30:, :] = SEMANTIC_CLASSES["road"]  # other pixels differ: the same footprint
    got = footprint_ceiling(stacks, np.array([0.9, 0.2, 0.7, 0.4]))
    assert got["footprint_ceiling"] == pytest.approx(0.6) and got["n_footprints"] == 3
    assert got["shared_fraction"] == pytest.approx(0.5)


def test_training_is_deterministic(export_dir):
    data = train.load_labelled(export_dir)
    config = train.TrainConfig(max_epochs=2, seed=3)
    states = []
    for _ in range(2):
        with train.deterministic(1):
            result = train.fit("light", data.frames[:64], data.labels[:64], config, seed=3)
        states.append(result.model.state_dict())
    assert all(torch.equal(states[0][k], states[1][k]) for k in states[0])


def test_parallel_folds_give_the_serial_result(export_dir):
    data = train.load_labelled(export_dir, n_folds=2)
    config = train.TrainConfig(max_epochs=5, model_epochs={"light": 2}, patience=1, seed=3)
    serial, parallel = (train.cross_validate(data, "light", n_folds=2, config=config, n_jobs=n)
                        for n in (1, 2))  # fmt: skip
    pd.testing.assert_frame_equal(serial.table, parallel.table)
    pd.testing.assert_frame_equal(serial.predictions, parallel.predictions)
    assert (serial.table["epochs_run"] <= 2).all()  # the per-model limit, not max_epochs


def test_epochs_per_model():
    assert train.parse_epochs("60") == (60, {})
    assert train.parse_epochs("40,resnet18=8") == (40, {"resnet18": 8})
    assert train.parse_epochs("light=60, resnet18=12") == (60, {"light": 60, "resnet18": 12})
    assert train.TrainConfig(model_epochs={"resnet18": 8}).epochs_for("resnet18") == 8
    assert train.TrainConfig(model_epochs={"resnet18": 8}).epochs_for("light") == 60
    for text, message in (("vgg=3", "unknown model 'vgg'"), ("resnet18=0", "in 1-10000"),
                          ("100000", "in 1-10000"),
                          ("ten", "not a whole number")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            train.parse_epochs(text)


def test_every_registry_model_maps_stacks_to_logits():
    x = torch.zeros(2, 3, 45, 80)
    for name in MODEL_NAMES:
        torch.manual_seed(0)
        assert build_model(name, 3).eval()(x).shape == (2,), name


# -- outputs, checkpoint, ONNX ---------------------------------------------------------------
def test_outputs_and_metadata(export_dir, trained):
    for name in ("cv.csv", "summary.csv", "summary.md", "history.csv", "predictions.parquet",
                 "folds.json", "model.safetensors", "model.json", "model.onnx",
                 "provenance.json"):  # fmt: skip
        assert (trained / name).is_file(), name
    assert not list(trained.parent.glob(".*partial*")) and not list(trained.parent.glob(".*lock"))
    meta = json.loads((trained / "model.json").read_text())
    export_meta = FrameExport(export_dir).meta
    assert meta["input"] == {**meta["input"], "shape": [3, 45, 80], "dtype": "uint8"}
    assert meta["frame_offsets"] == export_meta["frame_offsets"] == [-2, -1, 0]
    assert meta["training_data"]["frames_sha256"] == export_meta["frames_sha256"]
    assert meta["normalisation"]["formula"] == "(uint8 - 127.5) / 127.5"
    assert meta["threshold"] == 0.5 and "label_rule" in meta
    assert {"torch", "torchvision", "safetensors", "onnxruntime"} <= set(meta["versions"])
    summary = (trained / "summary.md").read_text()
    assert "| Light CNN (ours) |" in summary and "shuffled" in summary
    table = pd.read_csv(trained / "summary.csv")
    assert {"F1", "F5", "mean", "fps"} <= set(table.columns)


def test_checkpoint_round_trip_numpy_torch_onnx(export_dir, trained):
    frames = np.array(FrameExport(export_dir).frames[:40])
    model, _ = load_model(trained)
    with torch.inference_mode():
        expected = torch.sigmoid(model((torch.from_numpy(frames).float() - 127.5) / 127.5))
    reward = CognitiveReward.load(trained)
    p = reward(frames)
    assert p.dtype == np.float32 and p.shape == (40,)
    np.testing.assert_allclose(p, expected.numpy(), atol=1e-6)
    np.testing.assert_allclose(reward(torch.from_numpy(frames)), p, atol=1e-6)
    assert reward(frames[0]).shape == (1,)
    onnx = CognitiveReward.load(trained, backend="onnx")
    np.testing.assert_allclose(onnx(frames), p, atol=1e-5)
    meta = json.loads((trained / "model.json").read_text())
    assert meta["onnx"]["max_abs_diff_probability"] <= 1e-5
    assert meta["onnx"]["max_abs_diff_logit"] <= 1e-5


def _copy(trained: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "model"
    shutil.copytree(trained, dst)
    return dst


def _set_meta(folder: Path, **changes) -> None:
    meta = json.loads((folder / "model.json").read_text())
    for key, value in changes.items():
        target = meta
        *parents, leaf = key.split(".")
        for part in parents:
            target = target[part]
        target[leaf] = value
    (folder / "model.json").write_text(json.dumps(meta))


class _Payload:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


def test_pickled_code_checkpoint_refused(trained, tmp_path):
    from cogdata.io import sha256sum

    folder = _copy(trained, tmp_path)
    marker = tmp_path / "code-ran"
    torch.save({"conv.weight": torch.zeros(1), "x": _Payload(str(marker))}, folder / "model.pt")
    _set_meta(folder, **{"weights.file": "model.pt",
                         "weights.sha256": sha256sum(folder / "model.pt")})  # fmt: skip
    with pytest.raises(CheckpointError, match="pickled code") as err:
        CognitiveReward.load(folder)
    assert not marker.exists()
    assert "\n" not in str(err.value)
    # a pickle passed off as safetensors is refused too
    shutil.copy(folder / "model.pt", folder / "model.safetensors")
    _set_meta(folder, **{"weights.file": "model.safetensors",
                         "weights.sha256": sha256sum(folder / "model.safetensors")})  # fmt: skip
    with pytest.raises(CheckpointError, match="safetensors"):
        CognitiveReward.load(folder)
    assert not marker.exists()


def test_truncated_checkpoint_refused(trained, tmp_path):
    folder = _copy(trained, tmp_path)
    weights = folder / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        CognitiveReward.load(folder)
    _set_meta(folder, **{"weights.sha256": None})  # no checksum: the parser refuses it
    with pytest.raises(CheckpointError, match="not a readable safetensors"):
        CognitiveReward.load(folder)
    (folder / "model.json").write_text('{"format": "cogreward-reward-')
    with pytest.raises(CheckpointError, match="not valid JSON"):
        CognitiveReward.load(folder)


def test_metadata_mismatch_refused(trained, tmp_path):
    with pytest.raises(
        CheckpointError, match="trained on 45x80 frames, the observations are 45x90"
    ):
        CognitiveReward.load(trained, frame_shape=(45, 90))
    with pytest.raises(CheckpointError, match="frame offsets"):
        CognitiveReward.load(trained, frame_offsets=[-1, 0, 1])
    folder = _copy(trained, tmp_path)
    _set_meta(folder, **{"input.shape": [3, 45, 90]})  # metadata of another frame size
    with pytest.raises(CheckpointError, match=r"input\.shape \[3, 45, 90\] differs from what "
                       r"the weights were saved with \(\[3, 45, 80\]\)"):  # fmt: skip
        CognitiveReward.load(folder)
    _set_meta(folder, **{"input.shape": [3, 45, 80], "model": "resnet18"})
    with pytest.raises(CheckpointError, match='model "resnet18" differs from what the weights'):
        CognitiveReward.load(folder)


def test_onnx_for_another_input_size_refused(trained, tmp_path):
    folder = _copy(trained, tmp_path)
    model, meta = load_model(trained)
    other = {**meta, "input": {**meta["input"], "shape": [3, 45, 90]}}
    checkpoint.export_onnx(model, other, folder / "model.onnx")
    for backend in ("torch", "onnx"):
        with pytest.raises(CheckpointError, match=r"takes uint8 \[Bx3x45x90\]"):
            CognitiveReward.load(folder, backend=backend)


def test_reward_refuses_bad_input(trained):
    reward = CognitiveReward.load(trained)
    good = random_stacks(4).numpy()
    with pytest.raises(TypeError, match="float32.*uint8"):
        reward(good.astype(np.float32) / 255)
    with pytest.raises(ValueError, match="looks transposed"):
        reward(good.transpose(0, 1, 3, 2))
    with pytest.raises(ValueError, match="channels-last"):
        reward(good.transpose(0, 2, 3, 1))
    with pytest.raises(ValueError, match=r"shape \(4, 2, 45, 80\)"):
        reward(good[:, :2])
    bad = good.copy()
    bad[1, 0, 3, 3] = 255
    with pytest.raises(ValueError, match="value 255, not a segmentation gray level"):
        reward(bad)
    with pytest.raises(TypeError, match="list"):
        reward(good.tolist())
    with pytest.raises(ValueError, match="batch size 0"):
        reward(good[:0])
    assert reward(good).shape == (4,)
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="CUDA is not available"):
            CognitiveReward.load(trained, device="cuda")


@pytest.mark.skipif(
    not torch.cuda.is_available(),
    reason="needs a CUDA GPU (none on this machine); the CPU path is tested above, and asking "
    "for cuda without one is refused with a clear error (test_reward_refuses_bad_input)",
)
def test_reward_on_gpu_matches_cpu(trained):
    frames = random_stacks(16).numpy()
    gpu = CognitiveReward.load(trained, device="cuda")
    np.testing.assert_allclose(gpu(frames), CognitiveReward.load(trained)(frames), atol=1e-5)
    assert gpu.probabilities(torch.from_numpy(frames).cuda()).device.type == "cuda"


# -- bad input on the command line -----------------------------------------------------------
def _fails(capsys, argv: list[str], match: str) -> None:
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert err.startswith("error:") and "\n" not in err and match in err, err


def test_one_class_export_refused(reward_root, tmp_path, capsys):
    labels = truth_labels(reward_root).assign(label="high")
    export = make_export(reward_root, tmp_path / "export", labels=labels)
    out = tmp_path / "model"
    _fails(capsys, ["train-reward", str(export), "--out", str(out)], "one class only")
    assert not out.exists() and not list(tmp_path.glob(".model*"))


def test_fewer_subjects_than_folds_refused(export_dir, tmp_path, capsys):
    out = tmp_path / "model"
    _fails(capsys, ["train-reward", str(export_dir), "--out", str(out), "--folds", "6"],
           "fewer than the 6 folds")  # fmt: skip
    assert not out.exists()


def test_other_bad_cli_input(export_dir, trained, tmp_path, capsys):
    _fails(capsys, ["train-reward", str(tmp_path), "--out", str(tmp_path / "m")],
           "is not a frame export")  # fmt: skip
    _fails(capsys, ["train-reward", str(export_dir), "--out", str(tmp_path / "m"),
                    "--models", "light,vgg"], "unknown model(s) vgg")  # fmt: skip
    _fails(capsys, ["train-reward", str(export_dir), "--out", str(trained)], "already exists")
    _fails(capsys, ["train-reward", str(export_dir), "--out", str(tmp_path / "m"),
                    "--epochs", "60,resnet=8"], "unknown model 'resnet' in --epochs")  # fmt: skip


def test_cli_does_not_import_torch():
    code = "import sys, cogreward.cli as c; c.build_parser(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.slow
@pytest.mark.truth
def test_cli_all_four_models(export_dir, tmp_path):
    out = tmp_path / "all"
    rc = main(["train-reward", str(export_dir), "--out", str(out), "--epochs", "1", "-q",
               "--models", "light,resnet18,swin_t,convnext_t"])  # fmt: skip
    assert rc == 0
    cv = pd.read_csv(out / "cv.csv")
    assert sorted(cv["model"].unique()) == sorted(MODEL_NAMES)
    assert len(cv) == 4 * 5
    summary = (out / "summary.md").read_text()
    for label in ("Light CNN (ours)", "ResNet-18", "Swin-T", "ConvNeXt-T"):
        assert f"| {label} |" in summary
    assert (out / "model.onnx").is_file() and (out / "model.safetensors").is_file()


@pytest.mark.slow
@pytest.mark.truth
def test_weights_file_is_the_same_bytes_in_every_process(tmp_path):
    """safetensors writes its header's metadata in a per-process random order; the saved
    weights are canonicalised (sorted header), so the same tensors and metadata give the same
    bytes (and model.json's weights.sha256) in every process, and load back unchanged."""
    from safetensors.torch import load_file, safe_open

    code = (
        "import sys, torch\n"
        "from safetensors.torch import save\n"
        "from rewardmodel.checkpoint import canonical_safetensors\n"
        "torch.manual_seed(0)\n"
        "state = {f'w{i}': torch.randn(3, 2) for i in range(6)}\n"
        "meta = {f'k{i}': str(i) for i in range(8)}\n"
        "sys.stdout.buffer.write(canonical_safetensors(save(state, metadata=meta)))\n"
    )
    outputs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, check=True).stdout
        for _ in range(4)
    ]
    assert len(set(outputs)) == 1
    path = tmp_path / "w.safetensors"
    path.write_bytes(outputs[0])
    torch.manual_seed(0)
    expected = {f"w{i}": torch.randn(3, 2) for i in range(6)}
    loaded = load_file(str(path))
    assert set(loaded) == set(expected)
    assert all(torch.equal(loaded[k], expected[k]) for k in expected)
    with safe_open(str(path), "pt") as f:
        assert f.metadata() == {f"k{i}": str(i) for i in range(8)}
