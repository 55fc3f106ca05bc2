"""Truth tests of ``phil-demos`` (demonstrations in a prioritised buffer, the named variant of
PHIL) and of its prioritised replay buffer."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from rl_tiny import tiny_cnn_config  # noqa: E402

# -- PHIL ------------------------------------------------------------------------------------------


def _vector_buffer(size: int, n_envs: int = 1, **kwargs):
    from gymnasium import spaces

    from rl_demo.algos.phil import PrioritizedDemoReplayBuffer

    obs_space = spaces.Box(-1e6, 1e6, shape=(2,), dtype=np.float32)
    act_space = spaces.Box(-1, 1, shape=(1,), dtype=np.float32)
    return PrioritizedDemoReplayBuffer(size, obs_space, act_space, "cpu", n_envs=n_envs, **kwargs)


def _vector_demos(n: int):
    """Demonstrations with 2-d observations ``(i, -1)`` (``frames`` rows are the observations)."""
    from rl_demo.demos import Demonstrations

    frames = np.stack([np.arange(n + 1), -np.ones(n + 1)], axis=1).astype(np.float32)
    idx = np.arange(n)
    return Demonstrations(
        frames=frames, obs_index=idx, next_index=idx + 1,
        actions=np.full((n, 1), 0.5, np.float32), rewards=np.ones(n, np.float32), terms={},
        dones=np.zeros(n, bool), truncated=np.zeros(n, bool), accel=np.zeros(n),
        speed=np.zeros(n), gap=np.zeros(n), ttc=np.full(n, 5.0, np.float32),
        episode=np.zeros(n, int),
    )  # fmt: skip


def _add_agent(buffer, i: int) -> None:
    n = buffer.n_envs
    obs = np.tile([[float(i), 1.0]], (n, 1)).astype(np.float32)
    buffer.add(obs, obs, np.zeros((n, 1)), np.zeros(n), np.zeros(n), [{"ttc": 5.0}] * n)


def test_per_sampling_follows_the_priorities_and_weights_correct_them():
    """Proportional sampling: the frequencies of 40,000 draws match p^alpha / sum p^alpha (within
    4 standard errors) and the importance weights are (N P)^-beta / max over the buffer."""
    buffer = _vector_buffer(64, alpha=0.7, beta=0.5, priority_eps=1e-3, demo_eps=0.0)
    for i in range(8):
        _add_agent(buffer, i)
    td = np.array([0.0, 0.5, 1.0, 2.0, 4.0, 0.1, 8.0, 0.0])
    buffer.update_priorities(np.arange(8), td)
    expected = (np.abs(td) + 1e-3) ** 0.7
    expected /= expected.sum()
    np.random.seed(0)
    counts = np.zeros(8)
    for _ in range(40):
        s = buffer.sample(1000)
        counts += np.bincount(s.indices, minlength=8)[:8]
        assert (s.observations[:, 0].numpy() == s.indices).all()  # the rows drawn are returned
        w = (8 * expected[s.indices]) ** -0.5
        w_max = (8 * expected.min()) ** -0.5  # the weight of the least likely transition
        np.testing.assert_allclose(s.weights.numpy()[:, 0], w / w_max, rtol=1e-5)
    freq = counts / counts.sum()
    se = np.sqrt(expected * (1 - expected) / counts.sum())
    assert (np.abs(freq - expected) < 4 * se + 1e-4).all(), (freq, expected)
    # alpha = 0: uniform, whatever the priorities
    buffer.alpha = 0.0
    np.testing.assert_allclose(buffer.probabilities()[:8], 1 / 8)


def test_per_demonstrations_survive_a_full_wrap_and_keep_their_bonus():
    for n_envs in (1, 2):
        buffer = _vector_buffer(40, n_envs=n_envs, demo_eps=0.5)
        demos = _vector_demos(7)
        buffer.add_demonstrations(demos)
        rows = buffer.demo_rows
        assert rows == -(-7 // n_envs) and buffer.n_demos == 7
        for i in range(100, 100 + 3 * buffer.buffer_size):  # three full wraps
            _add_agent(buffer, i)
        assert buffer.full and buffer.n_demos == 7
        demo_obs = buffer.observations[:rows].reshape(-1, 2)[:7]
        np.testing.assert_array_equal(demo_obs[:, 0], np.arange(7))  # untouched
        agent = buffer.observations[rows:, 0, 0]
        newest = 100 + 3 * buffer.buffer_size - 1
        assert agent.max() == newest and agent.min() == newest - (buffer.buffer_size - rows) + 1
        # the demo bonus stays after a priority update; demos are still drawn
        s = buffer.sample(2000)
        assert s.is_demo.any() and (~s.is_demo).any()
        buffer.update_priorities(s.indices, np.zeros(len(s.indices)))
        assert np.allclose(buffer.priorities[buffer.is_demo], 0.5 + buffer.priority_eps)
        assert np.allclose(buffer.priorities[buffer.valid & ~buffer.is_demo], buffer.priority_eps)
        assert not buffer.valid.reshape(-1)[7 : rows * n_envs].any()  # a half row stays empty


def test_phil_demos_trains_from_demos_and_updates_priorities(demos, braking_env):
    from rl_demo.algos.phil import PHILTD3, build_phil_demos

    config = tiny_cnn_config()
    config["td3"] = {**config["td3"], "learning_starts": 20, "buffer_size": 700}
    config["phil"] = {"max_demo_fraction": 0.9}  # all 598 demonstrations in the 700 rows
    model = build_phil_demos(braking_env, config, seed=0, demos=demos)
    assert isinstance(model, PHILTD3)
    buffer = model.replay_buffer
    assert buffer.n_demos == len(demos) == 598
    before = buffer.priorities.copy()
    model.learn(150)  # the agent's 150 transitions wrap the 102 free rows
    assert buffer.full and buffer.n_demos == len(demos)
    np.testing.assert_array_equal(buffer.observations[: len(demos), 0], demos.observations())
    changed = buffer.valid & (buffer.priorities != before)
    assert changed[buffer.is_demo].sum() > 50  # TD errors replaced the initial priorities
    assert (buffer.priorities[buffer.is_demo] >= buffer.demo_eps).all()
    assert 0.4 < buffer.beta <= 1.0


def test_phil_demos_stores_the_ttc_and_its_actor_loss_has_the_ttc_term(demos):
    """Every method's actor loss is TD3's + 0.1 * TTC MSE, PHIL's too: its buffer holds the TTC
    of each next observation (the demonstrations' from the vehicle stream, the agent's from
    ``info``), and its training step is CogTD3's (importance weights on the critic only)."""
    import gymnasium as gym
    import torch as th
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv

    import rl_demo.envs  # noqa: F401
    from rl_demo.algos.phil import build_phil_demos
    from rl_demo.algos.td3 import CogTD3
    from rl_demo.policy import TTCTD3Policy

    th.set_num_threads(1)
    venv = DummyVecEnv([lambda: gym.make("cogreward/EmergencyBraking-v0", route_length_m=60.0)])
    venv.seed(0)
    config = {
        "policy": TTCTD3Policy,
        "td3": {"buffer_size": 700, "learning_starts": 1000, "batch_size": 16},
        "phil": {"max_demo_fraction": 0.9},
    }
    model = build_phil_demos(venv, config, seed=0, demos=demos, td3_class=CogTD3)
    assert isinstance(model, CogTD3) and model.has_ttc_head
    buffer = model.replay_buffer
    np.testing.assert_array_equal(buffer.ttc[: len(demos), 0], demos.ttc)
    np.testing.assert_array_equal(buffer.costs[: len(demos), 0], demos.dones)
    obs = venv.reset()
    for _ in range(40):
        action = np.full((1, 1), 0.9, dtype=np.float32)
        next_obs, reward, done, infos = venv.step(action)
        buffer.add(obs, next_obs, action, reward, done, infos)
        assert buffer.ttc[buffer.pos - 1, 0] == pytest.approx(infos[0]["ttc"], rel=1e-6)
        obs = next_obs
    np.random.seed(0)
    batch = buffer.sample(64)
    assert batch.is_demo.any() and (~batch.is_demo).any()
    np.testing.assert_array_equal(batch.ttc.numpy(), buffer.ttc.reshape(-1)[batch.indices])
    loss, parts = model.actor_loss(batch)
    with th.no_grad():
        mse = th.nn.functional.mse_loss(
            model.actor.predict_ttc(batch.next_observations), batch.ttc
        ).item()
    assert parts["ttc_loss"] == pytest.approx(mse, rel=1e-5)
    assert loss.item() == pytest.approx(parts["q_loss"] + 0.1 * mse, rel=1e-5)
    model.set_logger(configure(None, []))
    model.train(2, 8)
    logged = set(model.logger.name_to_value)
    assert {"train/ttc_loss", "train/critic_loss", "train/demo_share", "train/per_beta"} <= logged
    venv.close()


def test_phil_critic_loss_uses_the_importance_weights(demos, braking_env):
    """With every weight 0 but the first, the critic's gradient ignores the other samples'
    rewards; with equal weights it does not; the new priorities are |TD error| + eps + bonus."""
    import copy

    import torch as th
    from stable_baselines3.common.logger import configure

    from rl_demo.algos.phil import build_phil_demos

    config = tiny_cnn_config()
    config["td3"] = {**config["td3"], "target_policy_noise": 0.0, "buffer_size": 100}
    model = build_phil_demos(braking_env, config, seed=0, demos=demos.subset(slice(0, 64)))
    model.set_logger(configure(None, []))
    buffer = model.replay_buffer
    np.random.seed(0)
    batch = buffer.sample(8)
    critic0 = copy.deepcopy(model.critic.state_dict())

    def critic_grads(weights, rewards):
        model.critic.load_state_dict(critic0)
        model._n_updates = 0  # no actor update on the first step (policy_delay 2)
        fixed = batch._replace(weights=th.tensor(weights).reshape(-1, 1), rewards=rewards)
        buffer.sample = lambda *a, **k: fixed
        model.train(1, 8)
        return th.cat([p.grad.flatten().clone() for p in model.critic.parameters()])

    one = [1.0] + [0.0] * 7
    other = batch.rewards.clone()
    other[1:] += 50.0
    g_a, g_b = critic_grads(one, batch.rewards), critic_grads(one, other)
    assert th.allclose(g_a, g_b)
    g_c, g_d = critic_grads([1.0] * 8, batch.rewards), critic_grads([1.0] * 8, other)
    assert not th.allclose(g_c, g_d)
    assert (buffer.priorities.reshape(-1)[batch.indices] >= buffer.demo_eps).all()


def test_phil_demos_subsamples_demonstrations_beyond_its_share_of_the_buffer(demos, braking_env):
    """More demonstrations than ``phil.max_demo_fraction`` of the buffer: a seeded subset is
    kept (half the rows by default), so the agent's own transitions still fit."""
    from rl_demo.algos.phil import build_phil_demos

    config = tiny_cnn_config()
    size = len(demos)  # 598 demonstrations, a buffer of as many rows: 299 kept
    config["td3"] = {**config["td3"], "buffer_size": size}
    model = build_phil_demos(braking_env, config, seed=0, demos=demos)
    kept = model.replay_buffer.n_demos
    assert kept == size // 2
    again = build_phil_demos(braking_env, config, seed=0, demos=demos)
    np.testing.assert_array_equal(
        again.replay_buffer.actions[:kept], model.replay_buffer.actions[:kept]
    )
    with pytest.raises(ValueError, match="max_demo_fraction"):
        config = {**config, "phil": {"max_demo_fraction": 1.0}}
        build_phil_demos(braking_env, config, 0, demos=demos)
