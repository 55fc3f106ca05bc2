"""The cognitive reward on the environment's own frames (:mod:`rl_demo.cog_probe`) and r_cog as
potential-based shaping (``CognitiveRewardVecEnv(shaping="pbrs")``, the ``ours-pbrs`` method).
"""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("highway_env")
pytest.importorskip("stable_baselines3")

import rl_demo.envs  # noqa: E402,F401
from rl_demo.cog import CognitiveRewardVecEnv, potential_shaping  # noqa: E402

ENV_ID = "cogreward/EmergencyBraking-v0"
GAMMA, BETA = 0.9, -1.0

#: Smallest gap of the simulator's brake onsets (the reward model's training frames), m.
TRAINED_GAP_M = 9.3
#: Least difference of the reward model's mean P(high) between gaps of 9.3-15 m and 20-30 m.
P_HIGH_SEPARATION = 0.3


def _mean_frame(batch: np.ndarray) -> np.ndarray:
    """A stand-in r_cog in [0, 1] that depends on the observation (its mean gray level)."""
    return np.asarray(batch, dtype=np.float64).reshape(len(batch), -1).mean(axis=1) / 255.0


# -- r_cog on the environment's frames (rl_demo.cog_probe) -----------------------------------
@pytest.fixture(scope="module")
def braking_probe():
    """The probe's braking table with the stand-in r_cog (scripted ACC and full throttle);
    ``p_high_sim`` at the ``easy`` level, that of the tests' reward-model datasets."""
    from rl_demo.cog_probe import probe_rcog

    return probe_rcog(_mean_frame, ["braking"], episodes=2, realism="easy")


def test_probe_scores_every_observation_of_the_episodes(braking_probe):
    from rl_demo.cog_probe import COLUMNS

    table = braking_probe
    assert list(table.columns) == list(COLUMNS)
    assert set(table["driver"]) == {"scripted ACC", "full throttle"}
    for (_, _), ep in table.groupby(["driver", "episode"]):
        assert list(ep["step"]) == list(range(len(ep)))  # the reset observation is step 0
        assert ep["crashed"].iloc[:-1].eq(False).all()  # a collision ends the episode
    assert table.loc[table["driver"] == "full throttle"].groupby("episode")["crashed"].last().all()
    # the probe's P(high) is r_cog of the observation at that step: replay one episode
    env = gym.make(ENV_ID)
    obs, info = env.reset(seed=0)
    from rl_demo.envs.scripted import acc_action

    ep = table[(table["driver"] == "scripted ACC") & (table["episode"] == 0)]
    for row in ep.head(30).itertuples():
        assert row.p_high == pytest.approx(_mean_frame(obs[None])[0])
        assert row.ttc == pytest.approx(info["ttc"]) and row.gap_m == pytest.approx(info["gap_m"])
        obs, _, _, _, info = env.step(acc_action(info))
    env.close()


def test_the_simulators_p_high_on_braking_states_is_a_tax_below_20m(braking_probe):
    """Truth of the labels the reward model learns (docs/simulator.md): on the environment's
    own states the easy simulator's P(high) of a brake onset is >= 0.93 at every gap <= 20 m
    and falls as the gap and the TTC grow; at the study level it is graded (below 0.93
    everywhere, still falling with the gap)."""
    from scipy.stats import spearmanr

    table = braking_probe
    near = table["gap_m"] <= 20.0
    assert near.mean() > 0.5  # most of the driving is in that band
    assert (table.loc[near, "p_high_sim"] >= 0.93).all()
    assert spearmanr(table["p_high_sim"], table["gap_m"]).statistic < -0.8
    assert spearmanr(table["p_high_sim"], table["ttc"]).statistic < 0.0
    from rl_demo.cog_probe import simulated_p_high

    study = simulated_p_high(table["gap_m"], 10.0, 8.0, realism="study")
    assert study.max() < 0.93 and spearmanr(study, table["gap_m"]).statistic < -0.8


def test_reward_model_p_high_falls_with_the_gap_inside_its_training_range(trained):
    """On the braking environment's frames (scripted ACC and full throttle, 3 seeded episodes
    each), inside the gaps the reward model was trained on (the simulator's brake onsets:
    gap >= 9.3 m), its P(high) is high where the labels it learned are (gaps up to 15 m: the
    simulator's P(high) ~1) and low where they fall (20-30 m: 0.6 to 0.06). Measured: 0.76
    against 0.17.

    Below that range it is no criticality signal: it falls in the last 2 s before a collision
    (0.39 at 5-9 m, 0.02 under 5 m; Spearman with TTC over every observation +0.17), because
    no training frame shows a near-crash; docs/rl-benchmark.md, "The cognitive reward on the
    environment's frames"."""
    from rewardmodel import CognitiveReward
    from rl_demo.cog_probe import probe_rcog

    reward = CognitiveReward.load(trained, device="cpu")
    table = probe_rcog(reward, ["braking"], episodes=3)
    near = table[(table["gap_m"] >= TRAINED_GAP_M) & (table["gap_m"] < 15.0)]["p_high"]
    far = table[(table["gap_m"] >= 20.0) & (table["gap_m"] < 30.0)]["p_high"]
    assert len(near) > 100 and len(far) > 30
    print(f"P(high) at {TRAINED_GAP_M}-15 m {near.mean():.2f}, at 20-30 m {far.mean():.2f}")
    assert near.mean() - far.mean() >= P_HIGH_SEPARATION


# -- r_cog as potential-based shaping (CognitiveRewardVecEnv(shaping="pbrs"), "ours-pbrs") ---
def _two_envs():
    """env 0 drives at full throttle into the braking lead (terminated by the collision);
    env 1 stands still until the 2 s time limit (truncated)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([
        lambda: gym.make(ENV_ID, route_length_m=5000.0, max_duration_s=20.0),
        lambda: gym.make(ENV_ID, route_length_m=5000.0, max_duration_s=2.0),
    ])  # fmt: skip
    venv.seed(0)
    return venv


ACTIONS = np.array([[1.0], [-1.0]], dtype=np.float32)


def _trajectories(venv, n_steps: int):
    """Per env: the observations of its first episode s_0..s_T (s_T the real last one), the
    shaping terms F_0..F_{T-1}, how it ended, and the steps after it (F, obs, previous obs)."""
    obs = venv.reset()
    states = [[obs[i].copy()] for i in range(2)]
    shaping = [[] for _ in range(2)]
    ended: list[dict | None] = [None, None]
    after = [[] for _ in range(2)]
    for _ in range(n_steps):
        prev = obs.copy()
        obs, rewards, dones, infos = venv.step(ACTIONS)
        for i in range(2):
            f = infos[i]["rewards"]["cog_pbrs"]
            assert sum(infos[i]["rewards"].values()) == pytest.approx(rewards[i], abs=1e-4)
            if ended[i] is None:
                shaping[i].append(f)
                states[i].append(infos[i]["terminal_observation"] if dones[i] else obs[i].copy())
                if dones[i]:
                    ended[i] = infos[i]
            else:
                after[i].append((f, obs[i].copy(), prev[i]))
        if all(e is not None for e in ended) and min(len(a) for a in after) >= 3:
            break
    return states, shaping, ended, after


def test_pbrs_telescopes_and_uses_zero_potential_at_termination():
    """On fixed trajectories sum_t gamma^t F_t = gamma^T phi(s_T) - phi(s_0) exactly, with
    phi(s_T) = 0 when the episode terminated (a collision) and the real last observation's
    potential when it was truncated (the time limit); the next episode's first F starts from
    its reset observation."""
    venv = CognitiveRewardVecEnv(_two_envs(), _mean_frame, beta=BETA, shaping="pbrs",
                                 gamma=GAMMA)  # fmt: skip
    states, shaping, ended, after = _trajectories(venv, 400)
    assert ended[0]["crashed"] and not ended[0]["TimeLimit.truncated"]
    assert ended[1]["TimeLimit.truncated"] and not ended[1]["crashed"]
    for i, terminated in ((0, True), (1, False)):
        phi = BETA * _mean_frame(np.stack(states[i]))
        f = np.asarray(shaping[i])
        n = len(f)
        assert n == len(phi) - 1 >= 10
        # each step's F is gamma * phi(s') - phi(s), with phi(s') = 0 at the terminal step
        expected = GAMMA * phi[1:] - phi[:-1]
        if terminated:
            expected[-1] = -phi[-2]
        np.testing.assert_allclose(f, expected, rtol=1e-5, atol=1e-6)
        discounted = float(np.sum(GAMMA ** np.arange(n) * f))
        end = 0.0 if terminated else GAMMA**n * phi[-1]
        assert discounted == pytest.approx(end - phi[0], rel=1e-5, abs=1e-6)
        # the terminated episode's last F is -phi(s_{T-1}), not gamma * phi(s_T) - phi(s_{T-1})
        if terminated:
            assert f[-1] == pytest.approx(-phi[-2], abs=1e-6)
            assert abs(phi[-1]) > 0.01  # so the two differ
        # after the end: F = gamma * phi(s') - phi(reset observation)
        for f_next, obs, prev in after[i]:
            want = GAMMA * BETA * _mean_frame(obs[None])[0] - BETA * _mean_frame(prev[None])[0]
            assert f_next == pytest.approx(want, abs=1e-6)
    venv.close()


def test_potential_shaping_formula():
    phi, phi_next = np.array([-0.5, -0.2]), np.array([-0.9, -0.7])
    f = potential_shaping(phi, phi_next, 0.99, np.array([False, True]))
    np.testing.assert_allclose(f, [0.99 * -0.9 + 0.5, 0.2])


def test_pbrs_needs_a_gamma_and_a_reset():
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: gym.make(ENV_ID, route_length_m=30.0)])
    with pytest.raises(ValueError, match="gamma"):
        CognitiveRewardVecEnv(venv, _mean_frame, shaping="pbrs")
    with pytest.raises(ValueError, match="shaping"):
        CognitiveRewardVecEnv(venv, _mean_frame, shaping="multiplicative")
    wrapped = CognitiveRewardVecEnv(venv, _mean_frame, shaping="pbrs", gamma=0.99)
    with pytest.raises(RuntimeError, match="reset"):
        wrapped.step(np.zeros((1, 1), dtype=np.float32))
    venv.close()


def test_ours_pbrs_is_registered_and_uses_the_models_gamma():
    """``ours-pbrs`` reads r_cog (``uses_cog``), and its builder switches the env's wrapper to
    PBRS with the TD3 model's own gamma; a few training steps log ``cog_pbrs``."""
    import torch

    from rl_demo.bench.methods import METHODS, available_methods
    from rl_demo.policy import TTCTD3Policy

    torch.set_num_threads(1)
    method = METHODS["ours-pbrs"]
    assert method.uses_cog and "ours-pbrs" in available_methods()
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: gym.make(ENV_ID, route_length_m=20.0)])
    venv.seed(0)
    wrapper = CognitiveRewardVecEnv(venv, _mean_frame, beta=-1.0)
    config = {
        "policy": TTCTD3Policy,
        "td3": {"gamma": 0.95, "buffer_size": 200, "learning_starts": 30, "batch_size": 4},
    }
    model = method.builder()(wrapper, config, 0)
    assert model.gamma == 0.95
    assert wrapper.shaping == "pbrs" and wrapper.gamma == model.gamma
    seen = []

    from stable_baselines3.common.callbacks import BaseCallback

    class Spy(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(self.locals["infos"][0]["rewards"])
            return True

    model.learn(40, callback=Spy())
    assert len(seen) == 40 and all("cog_pbrs" in r for r in seen)
    with pytest.raises(ValueError, match="CognitiveRewardVecEnv"):
        method.builder()(DummyVecEnv([lambda: gym.make(ENV_ID)]), config, 0)
    venv.close()
