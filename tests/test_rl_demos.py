"""Truth tests of the dataset's human demonstrations and of BC cloned from them (image track)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from rl_tiny import tiny_cnn_config  # noqa: E402

from cogdata import Dataset  # noqa: E402
from cogdata.errors import DatasetError  # noqa: E402
from cogdata.scene import DriveParams, accel_from_pedals  # noqa: E402
from rl_demo.demos import (  # noqa: E402
    accel_from_action,
    action_from_accel,
    load_demonstrations,
)

# -- demonstrations ----------------------------------------------------------------------------


def test_demo_actions_reproduce_the_vehicle_stream(tiny_root, demos):
    """Through the env's own pedal model (EgoVehicle.longitudinal_accel), each demo action gives
    the acceleration of the recorded speed change over its frame interval (within 0.01 m/s^2),
    and equals throttle - brake where one pedal is held over the interval."""
    from rl_demo.envs import EmergencyBrakingEnv

    env = EmergencyBrakingEnv()
    env.reset(seed=0)
    ego = env.unwrapped.vehicle
    ds = Dataset(tiny_root)
    recs = ds.recordings(task="emergencybraking", control="active")
    assert len(demos.sources) == len(recs) == 2  # day and night, active only
    checked = 0
    for i, rec in enumerate(recs):
        v = rec.vehicle()
        ts, speed = v["timestamp"].to_numpy(), v["ego_speed"].to_numpy()
        ft = rec.frame_times()
        mask = demos.episode == i
        n = int(mask.sum())
        assert n == len(ft) - 1  # every frame interval, no collision in the simulated drive
        dv = (np.interp(ft[1 : n + 1], ts, speed) - np.interp(ft[:n], ts, speed)) / np.diff(
            ft[: n + 1]
        )
        env_accel = []
        for a in demos.actions[mask, 0]:
            ego.command = float(a)
            env_accel.append(ego.longitudinal_accel())
        np.testing.assert_allclose(env_accel, dv, atol=0.01)
        # throttle - brake where a single pedal position is held over the interval
        k = np.searchsorted(ts, ft[:n])
        th = v["throttle"].to_numpy()
        br = v["brake"].to_numpy()
        held = np.array([np.ptp(th[j : j + 10]) + np.ptp(br[j : j + 10]) < 1e-9 for j in k])
        np.testing.assert_allclose(demos.actions[mask, 0][held], (th - br)[k][held], atol=1e-5)
        checked += held.sum()
    assert checked > 50
    assert demos.actions.min() < -0.1 and demos.actions.max() > 0.1  # brakes and throttles


def test_demo_observations_stack_frames_as_the_env_does(tiny_root, demos):
    rec = Dataset(tiny_root).recordings(task="emergencybraking", control="active")[0]
    frames = np.asarray(rec.frames())
    obs = demos.observations(slice(0, 4))
    assert obs.dtype == np.uint8 and obs.shape == (4, 3, 45, 80)
    np.testing.assert_array_equal(obs[0], frames[[0, 0, 0]])  # reset repeats the first frame
    np.testing.assert_array_equal(obs[1], frames[[0, 0, 1]])
    np.testing.assert_array_equal(obs[3], frames[[1, 2, 3]])
    np.testing.assert_array_equal(demos.next_observations([2])[0], obs[3])
    # rewards: the gap term of the state after the step (no collision, no idling here)
    from rl_demo.reward import r_gap

    np.testing.assert_allclose(demos.terms["gap"], r_gap(demos.gap, demos.speed), rtol=1e-5)
    np.testing.assert_allclose(demos.rewards, sum(demos.terms.values()), rtol=1e-5)
    assert not demos.dones.any() and demos.truncated.sum() == 2  # one time limit per session


def test_demo_ttc_is_the_env_formula_on_the_vehicle_stream(tiny_root, demos, monkeypatch):
    """``demos.ttc`` is ``info["ttc"]``'s formula at the next frame: the vehicle stream's own
    ``ttc`` column (gap / closing speed, nan when not closing) clipped to [0, 5], and 5 when
    not closing in; without a ``lead_speed`` column the closing speed comes from the gap's
    rate of change and gives the same TTC."""
    from cogdata.dataset import Recording

    recs = Dataset(tiny_root).recordings(task="emergencybraking", control="active")
    for i, rec in enumerate(recs):
        v = rec.vehicle()
        ts = v["timestamp"].to_numpy()
        ft = rec.frame_times()
        mask = demos.episode == i
        j = np.clip(np.searchsorted(ts, ft[1 : int(mask.sum()) + 1]), 0, len(ts) - 1)
        column = v["ttc"].to_numpy()[j]
        expected = np.where(np.isfinite(column), np.clip(column, 0, 5), 5.0)
        np.testing.assert_allclose(demos.ttc[mask], expected, atol=1e-3)  # the TSV rounds
    assert demos.ttc.dtype == np.float32 and 0 <= demos.ttc.min() and demos.ttc.max() <= 5
    assert (demos.ttc < 4).sum() >= 10  # the participant does close in on the lead (21 here)

    original = Recording.vehicle
    no_lead_speed = lambda self: original(self).drop(columns="lead_speed")  # noqa: E731
    monkeypatch.setattr(Recording, "vehicle", no_lead_speed)
    derived = load_demonstrations(tiny_root)
    closing = demos.ttc < 4.5
    assert np.median(np.abs(derived.ttc - demos.ttc)[closing]) < 0.05


def test_action_from_accel_inverts_the_pedal_model_with_both_pedals():
    p = DriveParams()
    rng = np.random.default_rng(0)
    throttle, brake = rng.uniform(0, 1, 200), rng.uniform(0, 0.3, 200)
    accel = accel_from_pedals(throttle, brake, p)
    ok = (accel > -p.coast_decel_mps2 - p.brake_decel_full_mps2) & (accel < p.throttle_accel_mps2)
    np.testing.assert_allclose(accel_from_action(action_from_accel(accel, p), p)[ok], accel[ok])
    # throttle - brake would not: the pedal model has a coasting offset
    assert np.abs(accel_from_action(throttle - brake, p) - accel).max() > 0.5


def test_demos_refuse_frames_of_another_shape(tiny_copy):
    rec = Dataset(tiny_copy).recordings(task="emergencybraking", control="active")[0]
    path = rec.key.frames_path(tiny_copy)
    n = len(np.load(path, mmap_mode="r"))
    np.save(path, np.zeros((n, 40, 80), dtype=np.uint8))
    with pytest.raises(DatasetError, match="re-render or resize"):
        load_demonstrations(tiny_copy)


# -- a small policy for fast tests ---------------------------------------------------------------


# -- BC --------------------------------------------------------------------------------------------


def test_bc_lowers_the_actor_mse_on_held_out_sessions(demos, braking_env):
    """Cloned on one session, the actor's MSE on the other (held out) is well below the
    untrained actor's, and no worse than a constant guess (the held-out actions' variance).

    Measured ceiling: the simulated participant's pedals depend on hidden state (a time gap drawn
    anew after each braking, reaction delays), so even a regressor on the true gap and speeds
    (gradient boosting, one session held out of four 90-s ones) reaches only 0.5-0.9 of the
    variance; on these 30-s sessions BC gets ~1.0 of it and 0.4 of the untrained MSE."""
    from rl_demo.algos._build import make_td3
    from rl_demo.algos.bc import actor_mse, build_bc

    train, held = demos.split_sessions(0.5, seed=0)
    assert set(train.episode).isdisjoint(held.episode)
    config = tiny_cnn_config(bc={"epochs": 15, "batch_size": 32, "learning_rate": 3e-3,
                              "critic_warmup_steps": 20, "actor_delay_steps": 10})  # fmt: skip
    untrained = make_td3(braking_env, config, seed=1)
    before = actor_mse(untrained, held)
    model = build_bc(braking_env, config, seed=1, demos=train)
    after = actor_mse(model, held)
    variance = float(np.var(held.actions))
    assert after < 0.5 * before, (before, after)
    assert after < 1.1 * variance, (after, variance)
    assert model.bc_history["loss"][-1] < model.bc_history["loss"][0]
    for p, q in zip(model.actor.parameters(), model.actor_target.parameters(), strict=True):
        assert th_equal(p, q)  # the target actor starts from the cloned actor
    model.learn(60)  # then TD3 goes on


def th_equal(a, b) -> bool:
    import torch as th

    return bool(th.equal(a.detach(), b.detach()))


@pytest.mark.slow
def test_bc_and_phil_build_from_a_dataset_root(tiny_root, braking_env):
    from rl_demo.algos._build import demos_from_context
    from rl_demo.algos.bc import build_bc
    from rl_demo.algos.phil import build_phil_demos
    from rl_demo.envs import EmergencyBrakingEnv
    from rl_demo.reward import RewardConfig

    config = tiny_cnn_config(bc={"epochs": 2, "critic_warmup_steps": 20},
                          demos={"action_from": "speed"})  # fmt: skip
    model = build_bc(braking_env, config, seed=0, dataset=tiny_root)
    assert model.bc_history["n"] == 598
    assert len(model.input_files) == 6 and all(p.is_file() for p in model.input_files)
    # the demos' rewards take the env's weights
    env = EmergencyBrakingEnv(max_duration_s=5.0, reward=RewardConfig(delta=0.5))
    half = demos_from_context({}, {"dataset": tiny_root}, env)
    full = demos_from_context({}, {"dataset": tiny_root}, braking_env)
    np.testing.assert_allclose(half.terms["gap"], 0.5 * full.terms["gap"], rtol=1e-6)
    model = build_phil_demos(braking_env, tiny_cnn_config(), seed=0, dataset=tiny_root)
    assert model.replay_buffer.n_demos == 598
    model.learn(80)
    with pytest.raises(ValueError, match="needs human demonstrations"):
        build_bc(braking_env, config, seed=0)


@pytest.mark.slow
def test_left_turn_bc_and_phil_clone_the_left_turn_sessions(sim_root):
    """For LeftTurn-v0 the demonstrations are the dataset's left-turn sessions (the env's own
    intersection, docs/rl-benchmark.md): every source is a leftturn recording, the TTC is the
    env's box TTC (no lead, no gap), and BC and PHIL build on the left-turn env from them."""
    from rl_demo.algos.bc import build_bc
    from rl_demo.algos.phil import build_phil_demos
    from rl_demo.envs import LeftTurnEnv

    env = LeftTurnEnv()
    config = tiny_cnn_config(
        bc={"epochs": 1, "critic_warmup_steps": 20}, demos={"task": "leftturn"}
    )
    model = build_bc(env, config, seed=0, dataset=sim_root)
    demos = load_demonstrations(sim_root, task="leftturn")
    assert len(demos.sources) == 2 and all("task-leftturn" in s for s in demos.sources)
    assert model.bc_history["n"] == len(demos) > 0
    assert np.all((demos.ttc > 0) & (demos.ttc <= 5.0)) and np.all(np.isnan(demos.gap))
    assert all("task-leftturn" in p.name for p in model.input_files)
    config["td3"] = {**config["td3"], "buffer_size": 2 * len(demos) + 100}
    model = build_phil_demos(env, config, seed=0, dataset=sim_root)
    assert model.replay_buffer.n_demos == len(demos)
    model.learn(60)
    env.close()


@pytest.mark.slow
@pytest.mark.truth
def test_bc_beats_a_constant_guess_with_more_demonstrations(sim_root, braking_env):
    """With three 90-s sessions to clone (2,700 transitions), the held-out session's MSE falls
    below a constant guess (measured 0.88 of the variance; a regressor on the true gap and
    speeds reaches 0.53 on this session: the ceiling)."""
    from rl_demo.algos._build import make_td3
    from rl_demo.algos.bc import actor_mse, behaviour_clone

    demos = load_demonstrations(sim_root)
    assert len(demos.sources) == 4
    held = demos.subset(demos.episode == 3)
    train = demos.subset(demos.episode != 3)
    model = make_td3(braking_env, tiny_cnn_config(), seed=1)
    behaviour_clone(model, train, epochs=9, learning_rate=1e-3, batch_size=64, seed=0)
    ratio = actor_mse(model, held) / float(np.var(held.actions))
    assert ratio < 0.95, ratio
