"""The state track of ``cogreward bench-rl``: the state vectors, the frames in ``info``, r_cog
on the state track, the state policy and a seeded two-seed mini grid."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("highway_env")
pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402
from rl_tiny import tiny_preset  # noqa: E402

import rl_demo.envs  # noqa: E402, F401
from rl_demo.envs import state  # noqa: E402
from rl_demo.envs.scripted import acc_action, gap_accepting_action  # noqa: E402
from rl_demo.presets import PRESETS  # noqa: E402

BRAKING, LEFTTURN = "cogreward/EmergencyBraking-v0", "cogreward/LeftTurn-v0"


def _drive(env_id, seed, act, steps, **kwargs):
    """Observations and infos of ``steps`` steps of ``act(info)`` from a seeded reset."""
    env = gym.make(env_id, **kwargs)
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(act(info))
        out.append((obs, info))
        if terminated or truncated:
            break
    env.close()
    return out


def test_braking_state_fields_equal_the_envs_quantities():
    rows = _drive(BRAKING, 3, acc_action, 120, observation="state")
    for obs, info in rows:
        assert obs.dtype == np.float32 and obs.shape == (4,)
        gap, speed, lead, ttc = obs * np.array(list(state.BRAKING_FIELDS.values()))
        assert gap == pytest.approx(info["gap_m"], abs=1e-4)
        assert speed == pytest.approx(info["speed"], abs=1e-5)
        assert lead == pytest.approx(info["lead_speed"], abs=1e-5)
        assert ttc == pytest.approx(info["ttc"], abs=1e-5)
    assert len({round(float(o[3]), 3) for o, _ in rows}) > 3  # the TTC moves, not a constant


def test_lowdim_braking_is_the_state_vector():
    from rl_demo.lowdim import LowDimBraking

    env = LowDimBraking(gym.make(BRAKING))
    obs, _ = env.reset(seed=5)
    ref = gym.make(BRAKING, observation="state")
    want, _ = ref.reset(seed=5)
    np.testing.assert_array_equal(obs, want)
    sub = LowDimBraking(gym.make(BRAKING), fields=("ttc", "gap"))
    np.testing.assert_array_equal(sub.reset(seed=5)[0], want[[3, 0]])


def test_leftturn_state_fields_equal_the_envs_quantities():
    rows = _drive(LEFTTURN, 1, gap_accepting_action, 300, observation="state")
    seen_vehicle = False
    for obs, info in rows:
        assert obs.shape == (len(state.LEFTTURN_FIELDS),) == (13,)
        s_in, s_out = info["conflict_s_m"]
        assert obs[0] * 30 == pytest.approx(s_in - info["route_s_m"], abs=1e-4)
        assert obs[1] * 30 == pytest.approx(s_out - info["route_s_m"], abs=1e-4)
        assert obs[2] * 10 == pytest.approx(info["speed"], abs=1e-5)
        assert obs[3] * 5 == pytest.approx(info["ttc"], abs=1e-5)
        cars = obs[4:].reshape(3, 3)
        times = cars[:, 2]
        assert np.all(np.diff(times) >= -1e-6)  # sorted by arrival time
        # vehicle k's time is its distance over its speed (west-bound: speed along the lane)
        x_lo, x_hi = info["conflict_x_m"]
        ahead = [(x - 2.25 - x_hi, v) for x, v in info["oncoming"] if x + 2.25 > x_lo]
        expect = sorted(min(max(d, 0) / v, 10.0) if d > 0 else 0.0 for d, v in ahead)[:3]
        np.testing.assert_allclose(times[: len(expect)] * 10, expect, atol=1e-3)
        padded = cars[len(expect) :]
        np.testing.assert_array_equal(padded, np.tile(state.NO_VEHICLE, (len(padded), 1)))
        seen_vehicle |= bool(expect)
    assert seen_vehicle
    assert rows[-1][1]["success"]  # the gap-accepting driver got through


def test_leftturn_state_from_poses_matches_a_hand_computation():
    onc = np.array([[60.0, 3.5, math.pi, 4.0], [45.0, 3.5, math.pi, 5.0], [30.0, 3.5, math.pi, 4.0],
                    [90.0, 3.5, math.pi, 0.0]])  # fmt: skip
    vec = state.leftturn_state(10.0, 4.0, 2.5, (35.0, 42.0), (40.0, 49.0), onc)
    np.testing.assert_allclose(vec[:4], [25 / 30, 32 / 30, 0.4, 0.5], atol=1e-6)
    # in the zone (front 42.75 < 49): time 0; then 60 m (front 57.75: 8.75 m at 4 m/s);
    # the one at 30 m has left (rear 32.25 < 40); the standing one at 90 m: 10 s (the clip)
    np.testing.assert_allclose(vec[4:7], [(42.75 - 49) / 50, 0.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(vec[7:10], [8.75 / 50, 0.4, 8.75 / 4 / 10], atol=1e-6)
    np.testing.assert_allclose(vec[10:13], [(87.75 - 49) / 50, 0.0, 1.0], atol=1e-6)
    empty = state.leftturn_state(10.0, 4.0, 5.0, (35.0, 42.0), (40.0, 49.0), np.zeros((0, 4)))
    np.testing.assert_array_equal(empty[4:], np.tile(state.NO_VEHICLE, 3))


@pytest.mark.parametrize("env_id,act", [(BRAKING, acc_action), (LEFTTURN, gap_accepting_action)])
def test_frames_in_info_equal_the_frames_track_observation(env_id, act):
    frames = _drive(env_id, 2, act, 40)
    states = _drive(env_id, 2, act, 40, observation="state")
    assert len(frames) == len(states)
    for (obs, info_f), (_, info_s) in zip(frames, states, strict=True):
        assert info_s["frames"].dtype == np.uint8 and info_s["frames"].shape == (3, 45, 80)
        np.testing.assert_array_equal(info_s["frames"], obs)
        assert "frames" not in info_f
        assert info_s["ttc"] == info_f["ttc"]


@pytest.mark.parametrize("env_id,act", [(BRAKING, acc_action), (LEFTTURN, gap_accepting_action)])
def test_state_track_without_frames_is_the_same_episode_and_still_renders(env_id, act):
    """``state_frames=False`` (the methods that read no frames) leaves ``info["frames"]`` out
    and changes nothing else; ``render()`` then draws the current scene, the same frame the
    frame stack would hold."""
    with_frames = _drive(env_id, 3, act, 30, observation="state")
    env = gym.make(env_id, observation="state", state_frames=False, render_mode="rgb_array")
    obs, info = env.reset(seed=3)
    from rl_demo.envs.braking import frame_rgb

    for k, (obs_f, info_f) in enumerate(with_frames):
        if k:
            obs, _, terminated, truncated, info = env.step(act(info))
        assert "frames" not in info
        np.testing.assert_array_equal(obs, obs_f)
        assert info["ttc"] == info_f["ttc"] and info["rewards"] == info_f["rewards"]
        np.testing.assert_array_equal(env.render(), frame_rgb(info_f["frames"][-1]))
    env.close()


def _fake_r_cog(batch):
    """A deterministic stand-in reward model: the share of lead-vehicle pixels of the newest
    frame (it varies with the gap)."""
    from cogdata.layout import SEMANTIC_CLASSES

    batch = np.asarray(batch)
    assert batch.dtype == np.uint8 and batch.shape[1:] == (3, 45, 80)
    return (batch[:, -1] == SEMANTIC_CLASSES["lead_vehicle"]).mean(axis=(1, 2)) * 10


@pytest.mark.parametrize("shaping", ["additive", "pbrs"])
def test_r_cog_on_the_state_track_equals_the_frames_track(shaping):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rl_demo.cog import CognitiveRewardVecEnv

    def venv(observation):
        # 25-m routes: episodes end (truncation) inside the test, so resets are scored too
        fns = [lambda: gym.make(BRAKING, observation=observation, route_length_m=25.0)] * 2
        v = DummyVecEnv(fns)
        v.seed(7)
        return CognitiveRewardVecEnv(v, _fake_r_cog, beta=-1.0, shaping=shaping, gamma=0.9)

    image, vec = venv("frames"), venv("state")
    assert image.obs_are_frames and not vec.obs_are_frames
    image.reset(), vec.reset()
    rng = np.random.default_rng(0)
    ends, nonzero = 0, 0
    for _ in range(60):
        actions = rng.uniform(0.3, 1.0, size=(2, 1)).astype(np.float32)
        image.step_async(actions), vec.step_async(actions)
        (_, r_i, d_i, inf_i), (_, r_s, d_s, inf_s) = image.step_wait(), vec.step_wait()
        np.testing.assert_array_equal(d_i, d_s)
        np.testing.assert_allclose(r_s, r_i, rtol=0, atol=1e-6)
        cog = [i["reward_terms"]["cog"] for i in inf_s]
        assert cog == [i["reward_terms"]["cog"] for i in inf_i]
        ends += int(d_s.sum())
        nonzero += sum(c != 0 for c in cog)
    assert ends >= 2 and nonzero > 20  # episodes ended and r_cog was not a constant 0


def test_state_policy_trains_with_cogtd3_and_has_no_attention_map():
    import torch

    from rl_demo.algos.td3 import CogTD3
    from rl_demo.policy import StateTD3Policy

    torch.set_num_threads(1)
    env = gym.make(BRAKING, observation="state", route_length_m=40.0)
    model = CogTD3(StateTD3Policy, env, learning_starts=50, batch_size=16, seed=0,
                   augment_shift_px=4, pre_tanh_weight=0.1)  # fmt: skip
    assert model.shares_encoder and model.has_ttc_head
    before = [p.detach().clone() for p in model.actor.ttc.parameters()]
    model.learn(120)
    after = list(model.actor.ttc.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before, strict=True))
    assert model.policy.predict_ttc(np.zeros((2, 4), np.float32)).shape == (2,)
    with pytest.raises(TypeError, match="AttentionCNN"):
        model.policy.attention_map(np.zeros((1, 4), np.float32))


def test_preset_for_track_merges_the_overrides():
    base = PRESETS["smoke"].replace(
        tracks=("image", "state"),
        track_overrides={"state": {"seeds": [4, 5], "td3": {"batch_size": 256}}},
    )
    st = base.for_track("state")
    assert st.seeds == (4, 5) and st.td3["batch_size"] == 256
    assert st.td3["learning_rate"] == base.td3["learning_rate"]
    assert st.tracks == ("state",) and st.track_overrides == {}
    assert base.for_track("image").seeds == base.seeds
    with pytest.raises(ValueError, match="tracks must be among"):
        base.replace(tracks=("pixels",))


def test_scenario_overrides_apply_per_run_and_keep_other_runs_configs():
    """A scenario's overrides (laptop: the state track's left turn trains 20,000 steps) reach
    that scenario's runs only; the other runs' configs are what they were without the field (so
    their finished runs stay reusable); a pilot's ``--timesteps`` wins over them; a scenario may
    not set seeds (runs are paired by seed across methods)."""
    from rl_demo.bench.run import RunSpec

    laptop = PRESETS["laptop"]
    assert laptop.for_run("state", "leftturn").total_timesteps == 20_000
    assert laptop.for_run("state", "braking").total_timesteps == 10_000
    assert laptop.for_run("image", "leftturn").total_timesteps == 7_000
    assert laptop.steps_text("state") == "10000 (leftturn 20000)"
    braking = RunSpec("braking", "vanilla", 0, laptop, track="state").config()["preset"]
    assert "scenario_overrides" not in braking and "methods" not in braking
    plain = laptop.replace(
        track_overrides={
            "state": {
                k: v
                for k, v in laptop.track_overrides["state"].items()
                if k != "scenario_overrides"
            }
        }
    )
    assert RunSpec("braking", "vanilla", 0, plain, track="state").config()["preset"] == braking
    left = RunSpec("leftturn", "vanilla", 0, laptop, track="state").config()["preset"]
    assert {k for k in left if left[k] != braking[k]} == {"total_timesteps"}
    pilot = laptop.with_timesteps(500)
    assert pilot.for_run("state", "leftturn").total_timesteps == 500
    merged = PRESETS["smoke"].replace(scenario_overrides={"leftturn": {"td3": {"batch_size": 7}}})
    run = merged.for_run("image", "leftturn")
    assert run.td3["batch_size"] == 7 and run.td3["learning_rate"] == merged.td3["learning_rate"]
    with pytest.raises(ValueError, match="a scenario may set"):
        PRESETS["smoke"].replace(scenario_overrides={"leftturn": {"seeds": (1,)}})


#: A smoke-size state-track grid: 150 steps (50 gradient steps), one evaluation episode.
TINY_STATE = tiny_preset("tiny-state", tracks=("state",))


def test_paper_preset_is_the_laptops_learning_at_the_studys_scale_and_pilots():
    """``paper`` trains with the laptop's learning settings (every TD3 key but the buffer) for
    1M steps on both tracks; ``with_timesteps`` (``--timesteps``) changes only the steps."""
    laptop, paper = PRESETS["laptop"], PRESETS["paper"]
    for track in ("image", "state"):
        lt, pp = laptop.for_track(track), paper.for_track(track)
        assert pp.total_timesteps == 1_000_000 and len(pp.seeds) >= 5
        assert {k: v for k, v in pp.td3.items() if k != "buffer_size"} == {
            k: v for k, v in lt.td3.items() if k != "buffer_size"
        }
        assert pp.route_length_m == lt.route_length_m and pp.n_envs == lt.n_envs == 1
        pilot = paper.with_timesteps(20_000).for_track(track)
        assert pilot.total_timesteps == 20_000
        assert pilot.replace(total_timesteps=pp.total_timesteps) == pp
    with pytest.raises(ValueError, match="total_timesteps"):
        paper.with_timesteps(0)


def test_two_seed_state_track_grid_writes_the_rliable_table(tmp_path):
    from cogreward.cli import main

    out = tmp_path / "out"
    from rl_demo import presets

    presets.PRESETS["tiny-state"] = TINY_STATE
    try:
        args = ["bench-rl", "--out", str(out), "--preset", "tiny-state", "--methods",
                "vanilla,lagrangian", "--scenarios", "braking", "--seeds", "0,1",
                "--quiet"]  # fmt: skip
        assert main(args) == 0
        first = pd.read_csv(out / "table2.csv")
        assert main(args) == 0  # resumed: every run reused, the same table
    finally:
        del presets.PRESETS["tiny-state"]
    table = pd.read_csv(out / "table2.csv")
    pd.testing.assert_frame_equal(first, table)
    assert list(table["track"]) == ["state", "state"]
    assert list(table["n_seeds"]) == [2, 2]
    assert {"DS_iqm", "DS_iqm_lo", "DS_iqm_hi", "learned"} <= set(table.columns)
    assert (table["DS_iqm_lo"] <= table["DS_iqm"] + 1e-9).all()
    assert (table["DS_iqm"] <= table["DS_iqm_hi"] + 1e-9).all()
    improvement = pd.read_csv(out / "improvement.csv")
    assert improvement.empty  # no "ours" in this grid: nothing to compare
    assert "| state | braking | vanilla |" in (out / "table2.md").read_text()
    for seed in (0, 1):
        run = out / "runs" / f"braking-state-vanilla-seed{seed}"
        config = json.loads((run / "config.json").read_text())
        assert config["track"] == "state" and config["policy"] == "StateTD3Policy"
        assert config["env"]["train"]["observation"] == "state"
        assert config["env"]["eval"]["observation"] == "state"
        assert not (run / "attention.npz").exists()  # the state policy has no attention map
    runs = pd.read_csv(out / "runs.csv")
    assert set(runs["track"]) == {"state"} and sorted(runs["seed"]) == [0, 0, 1, 1]
    assert (out / "curves.png").stat().st_size > 0 and (out / "attention.png").exists()


def test_state_track_bc_clones_state_vectors_of_the_dataset(tiny_root):
    """``bench-rl --tracks state`` gives BC (and ``phil-demos``) the dataset's demonstrations
    as state vectors: :func:`~rl_demo.bench.run.build_run` asks for the track's observation,
    and the cloned actor's inputs are the env's vector (4 values for braking)."""
    from rl_demo.bench.run import RunSpec, build_run

    preset = PRESETS["demo"]
    spec = RunSpec("braking", "bc", 0, preset, track="state", dataset=str(tiny_root))
    model, _ = build_run(spec)
    assert model.observation_space.shape == (len(state.BRAKING_FIELDS),)
    assert model.bc_history["n"] > 0
    model.get_env().close()
