"""A run's saved policy (rl_demo.checkpoint), ``cogreward bench-rl-replay`` and ``--device``."""

from __future__ import annotations

import json
import os
import runpy
import shutil
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("highway_env")
pytest.importorskip("stable_baselines3")

import torch  # noqa: E402
from hostile import tree_digest  # noqa: E402
from rl_tiny import tiny_preset  # noqa: E402

from cogdata.io import umask  # noqa: E402
from cogreward.cli import main  # noqa: E402
from rl_demo import checkpoint  # noqa: E402
from rl_demo.bench.replay import ReplayError, replay_run  # noqa: E402
from rl_demo.bench.run import RUN_FILES, RunSpec, build_run, run_one  # noqa: E402

#: Smaller than ``smoke``: 150 training steps (50 gradient steps), two evaluation episodes.
TINY = tiny_preset(eval_episodes=2)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two finished runs: image-track braking and state-track left turn (vanilla, seed 0)."""
    runs_dir = tmp_path_factory.mktemp("ckpt") / "runs"
    runs_dir.mkdir()
    image = RunSpec("braking", "vanilla", 0, TINY)
    state = RunSpec("leftturn", "vanilla", 0, TINY, track="state")
    for spec in (image, state):
        run_one(spec, runs_dir)
    return runs_dir / image.name, runs_dir / state.name


def _eval_observations(model, n=40):
    """Observations of the evaluation env under the model's own driving (real frames)."""
    import gymnasium as gym

    env = gym.make("cogreward/EmergencyBraking-v0", map="eval")
    obs, _ = env.reset(seed=10_000)
    out = []
    for _ in range(n):
        out.append(obs)
        obs, *_ = env.step(model.predict(obs[None], deterministic=True)[0][0])
    env.close()
    return np.stack(out)


def test_loaded_policy_predicts_the_trained_actions_and_ttc(tmp_path):
    torch.set_num_threads(1)
    model, _ = build_run(RunSpec("braking", "vanilla", 0, TINY))
    model.learn(TINY.total_timesteps)
    checkpoint.save_policy(model.policy, tmp_path, td3=TINY.td3, track="image")
    policy, meta = checkpoint.load_policy(tmp_path)
    obs = _eval_observations(model)
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, size=(16, *obs.shape[1:]), dtype=np.uint8)
    for batch in (obs, noise):
        trained = model.predict(batch, deterministic=True)[0]
        np.testing.assert_array_equal(policy.predict(batch, deterministic=True)[0], trained)
        np.testing.assert_array_equal(policy.predict_ttc(batch), model.policy.predict_ttc(batch))
    assert np.ptp(model.predict(obs, deterministic=True)[0]) > 0  # not a constant policy
    # every tensor came back: critics and targets too
    for name, value in model.policy.state_dict().items():
        assert torch.equal(policy.state_dict()[name], value), name
    assert meta["track"] == "image" and meta["td3"]["batch_size"] == 8
    assert meta["policy_class"] == "rl_demo.policy:TTCTD3Policy"


_SAVE = """
import sys, numpy as np, torch
from gymnasium import spaces
from rl_demo.checkpoint import save_policy
from rl_demo.policy import TTCTD3Policy
torch.manual_seed(0)
policy = TTCTD3Policy(spaces.Box(0, 255, (3, 45, 80), np.uint8),
                      spaces.Box(-1, 1, (1,), np.float32), lambda _: 1e-3,
                      share_features_extractor=True)
save_policy(policy, sys.argv[1], td3={"batch_size": 8})
"""


def test_saved_bytes_are_the_same_in_another_process(tmp_path, monkeypatch):
    # safetensors writes its header's metadata (here the shared encoder's aliases) in a
    # per-process random order; the saved files must not depend on it
    here, there = tmp_path / "here", tmp_path / "there"
    script = tmp_path / "save.py"
    script.write_text(_SAVE)
    monkeypatch.setattr(sys, "argv", [str(script), str(here)])
    runpy.run_path(str(script), run_name="__main__")  # this process
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    subprocess.run([sys.executable, str(script), str(there)], check=True, env=env)
    for name in checkpoint.POLICY_FILES:
        assert (here / name).read_bytes() == (there / name).read_bytes(), name
    # the shared encoder is stored once: fewer tensors in the file than in the state_dict
    meta = json.loads((here / checkpoint.META).read_text())
    policy, _ = checkpoint.load_policy(here)
    assert len(meta["weights"]["tensors"]) < len(policy.state_dict())


def test_run_saves_its_policy_and_records_its_device(runs):
    image, state = runs
    for run in runs:
        assert checkpoint.has_policy(run)
        assert set(checkpoint.POLICY_FILES) <= RUN_FILES  # a redone run may replace them
        config = json.loads((run / "config.json").read_text())
        assert config["device"] == "cpu"
        record = json.loads((run / "policy.json").read_text())
        assert record["track"] == config["track"]
        for name in checkpoint.POLICY_FILES:  # a plain file's permissions, not mkstemp's 0600
            assert (run / name).stat().st_mode & 0o777 == 0o666 & ~umask(), name
    assert json.loads((state / "policy.json").read_text())["observation_space"]["low"] == "-inf"


def test_replay_repeats_the_runs_evaluation_episodes_and_attention(runs, tmp_path):
    image, state = runs
    png = tmp_path / "attention.png"
    for run in runs:
        result = replay_run(run, attention=png if run == image else None)
        assert result["matches_run"] is True
        want = pd.read_csv(run / "episodes.csv")
        got = result["table"]
        assert list(got.columns) == list(want.columns)
        for col in ("route_completion", "n_collisions", "length", "ep_return", "DS"):
            np.testing.assert_allclose(
                got[col].to_numpy(float), want[col].to_numpy(float), rtol=1e-12, atol=1e-12,
                err_msg=f"{run.name} {col}",
            )  # fmt: skip
    # the attention maps of the run's first evaluation episode, at the run's steps
    assert png.stat().st_size > 0 and (tmp_path / "attention_provenance.json").exists()
    with np.load(image / "attention.npz") as saved:
        policy, _ = checkpoint.load_policy(image)
        np.testing.assert_allclose(policy.attention_map(saved["frames"]), saved["maps"],
                                   atol=1e-6)  # fmt: skip
    # another map or other seeds are not the run's episodes: no comparison is claimed
    assert replay_run(state, episodes=1, seed0=5)["matches_run"] is None


def test_gif_has_one_frame_per_step_and_the_rendered_frames(runs, tmp_path):
    from PIL import Image

    _, state = runs  # the left turn's episodes are short: the whole episode fits
    gif = tmp_path / "drive.gif"
    result = replay_run(state, episodes=1, gif=gif, csv=tmp_path / "episodes.csv")
    length = int(result["table"]["length"].iloc[0])
    assert 1 < length < 600
    record = json.loads((tmp_path / "drive_provenance.json").read_text())
    assert record["tool"] == "cogreward bench-rl-replay" and record["parameters"]["episodes"] == 1
    with Image.open(gif) as im:
        assert im.n_frames == length + 1  # every step and the last state
        assert im.info["duration"] == 100  # real time: 10 actions per second
        im.seek(0)
        first = np.asarray(im.convert("RGB"))
    import gymnasium as gym

    env = gym.make("cogreward/LeftTurn-v0", map="eval", observation="state",
                   render_mode="rgb_array")  # fmt: skip
    env.reset(seed=10_000)
    frame = env.render()
    env.close()
    big = np.repeat(np.repeat(frame, 4, 0), 4, 1)
    np.testing.assert_array_equal(first[: big.shape[0]], big)  # the scene, upscaled, exactly
    # a cap keeps the GIF short
    capped = tmp_path / "short.gif"
    replay_run(state, episodes=1, gif=capped, gif_max_frames=5)
    with Image.open(capped) as im:
        assert im.n_frames == 5


def test_replay_refusals(runs, tmp_path, capsys):
    image, state = runs
    # a run without a saved policy: one line saying to rerun it
    old = tmp_path / "old-run"
    shutil.copytree(image, old)
    for name in checkpoint.POLICY_FILES:
        (old / name).unlink()
    with pytest.raises(ReplayError, match="holds no saved policy.*rerun it"):
        replay_run(old)
    assert main(["bench-rl-replay", str(old)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "rerun it with `cogreward bench-rl`" in err
    # a folder that is not a run
    with pytest.raises(ReplayError, match="not a finished run"):
        replay_run(tmp_path)
    # outputs inside the run folder (unless asked), existing files (unless --overwrite)
    before = tree_digest(image)
    with pytest.raises(ReplayError, match="inside the run folder"):
        replay_run(image, gif=image / "drive.gif")
    assert tree_digest(image) == before
    taken = tmp_path / "taken.csv"
    taken.write_text("mine\n")
    with pytest.raises(ReplayError, match="the file exists"):
        replay_run(image, csv=taken)
    assert taken.read_text() == "mine\n"
    with pytest.raises(ReplayError, match="no attention map"):
        replay_run(state, attention=tmp_path / "a.png")
    with pytest.raises(ValueError, match="render-episode"):
        replay_run(image, episodes=2, render_episode=2)


def test_damaged_or_foreign_policy_files_are_refused_in_one_line(runs, tmp_path):
    image, _ = runs

    def copy(name):
        folder = tmp_path / name
        shutil.copytree(image, folder)
        return folder

    # weights replaced: the checksum says so
    swapped = copy("swapped")
    data = bytearray((swapped / checkpoint.WEIGHTS).read_bytes())
    data[-4:] = b"\0\0\0\0"
    (swapped / checkpoint.WEIGHTS).write_bytes(bytes(data))
    with pytest.raises(checkpoint.PolicyCheckpointError, match="policy.safetensors: checksum"):
        checkpoint.load_policy(swapped)
    # policy.json describing another network: the shapes are checked before loading
    other = copy("other")
    meta = json.loads((other / checkpoint.META).read_text())
    meta["policy_kwargs"]["net_arch"] = [32, 32]
    (other / checkpoint.META).write_text(json.dumps(meta))
    with pytest.raises(checkpoint.PolicyCheckpointError, match="has shape .* another policy"):
        checkpoint.load_policy(other)
    # a class outside the toolkit's packages is never imported
    hostile = copy("hostile")
    meta = json.loads((hostile / checkpoint.META).read_text())
    meta["policy_kwargs"]["activation_fn"] = {"class": "os:system"}
    (hostile / checkpoint.META).write_text(json.dumps(meta))
    with pytest.raises(checkpoint.PolicyCheckpointError, match="only classes of rl_demo"):
        checkpoint.load_policy(hostile)
    for folder in (swapped, other, hostile):
        try:
            checkpoint.load_policy(folder)
        except checkpoint.PolicyCheckpointError as exc:
            assert "\n" not in str(exc) and str(folder) in str(exc)


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal without CUDA")
def test_cuda_without_a_gpu_is_refused_before_any_work(tmp_path, capsys):
    with pytest.raises(ValueError, match="CUDA is not available.*--device cpu"):
        checkpoint.check_device("cuda")
    out = tmp_path / "out"
    assert main(["bench-rl", "--out", str(out), "--methods", "vanilla", "--scenarios",
                 "braking", "--device", "cuda", "-q"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--device cuda: CUDA is not available" in err
    assert not out.exists()
    with pytest.raises(ValueError, match="not a device"):
        checkpoint.check_device("tpu")
    assert checkpoint.check_device("cpu") == "cpu"
