"""The policy, TD3 with the TTC loss, TD3-Lagrangian, batched r_cog and the driving metrics."""

from __future__ import annotations

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("highway_env")
pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

import rl_demo.envs  # noqa: E402,F401  (registers the environments)
from rl_demo.algos import CogTD3, TD3Lagrangian  # noqa: E402
from rl_demo.metrics import (  # noqa: E402
    Episode,
    driving_score,
    infraction_penalty,
    markdown_table,
    mean_std_table,
    summarize,
)
from rl_demo.reward import ttc_target_s  # noqa: E402

ENV_ID = "cogreward/EmergencyBraking-v0"
SMALL = dict(buffer_size=500, learning_starts=1000, batch_size=16, seed=0)


def _venv(n: int = 1, **kwargs):
    from stable_baselines3.common.vec_env import DummyVecEnv

    venv = DummyVecEnv([lambda: gym.make(ENV_ID, **kwargs) for _ in range(n)])
    venv.seed(0)
    return venv


@pytest.fixture(scope="module")
def filled():
    """A CogTD3 and a TD3Lagrangian whose buffers hold 48 real transitions (no training)."""
    torch.set_num_threads(1)
    models = {}
    for cls in (CogTD3, TD3Lagrangian):
        model = cls(env=_venv(route_length_m=60.0), **SMALL)
        model.learn(48)  # all before learning_starts: random actions, buffer filled
        models[cls.__name__] = model
    return models


def _batch(model, n: int = 16):
    np.random.seed(0)
    return model.replay_buffer.sample(n)


# -- policy ----------------------------------------------------------------------------------
def test_attention_output_feeds_both_heads(filled):
    model = filled["CogTD3"]
    actor = model.actor
    extractor = actor.features_extractor
    assert extractor.grid == (3, 5)  # h/16 x w/16 of 45 x 80 (padded to 48 rows)
    obs = _batch(model).observations
    for head in ("action", "ttc"):
        actor.zero_grad()
        action, ttc = actor.forward_with_ttc(obs)
        (action.sum() if head == "action" else ttc.sum()).backward()
        grad = extractor.attention.in_proj_weight.grad
        assert grad is not None and grad.abs().sum() > 0, head
    # Changing the attention's value projection changes both heads' outputs.
    with torch.no_grad():
        a0, t0 = actor.forward_with_ttc(obs)
        saved = extractor.attention.out_proj.weight.clone()
        extractor.attention.out_proj.weight.mul_(3.0)
        a1, t1 = actor.forward_with_ttc(obs)
        extractor.attention.out_proj.weight.copy_(saved)
    assert not torch.allclose(a0, a1) and not torch.allclose(t0, t1)
    assert a0.abs().max() <= 1.0  # tanh action head


def test_attention_map_is_a_distribution_over_cells(filled):
    policy = filled["CogTD3"].policy
    obs = filled["CogTD3"].replay_buffer.observations[:4, 0]
    maps = policy.attention_map(obs)
    assert maps.shape == (4, 45, 80) and np.all(maps >= 0)
    cells = policy.actor.features_extractor.last_attention.mean(dim=1)
    assert torch.allclose(cells.sum(dim=1), torch.ones(4), atol=1e-5)
    # One encoder for the actor and the critics (CogTD3's default share_encoder=True).
    assert policy.critic.features_extractor is policy.actor.features_extractor


# -- TD3 + TTC -------------------------------------------------------------------------------
def test_replay_buffer_stores_the_ttc_of_next_obs():
    venv = _venv(route_length_m=60.0)
    model = CogTD3(env=venv, **SMALL)
    obs = venv.reset()
    buffer = model.replay_buffer
    for _ in range(12):
        action = np.full((1, 1), 0.8, dtype=np.float32)
        next_obs, reward, done, infos = venv.step(action)
        buffer.add(obs, next_obs, action, reward, done, infos)
        info = infos[0]
        expected = ttc_target_s(info["gap_m"], info["speed"], info["lead_speed"])
        assert buffer.ttc[buffer.pos - 1, 0] == pytest.approx(float(expected), rel=1e-6)
        assert np.array_equal(buffer.next_observations[buffer.pos - 1, 0], next_obs[0])
        obs = next_obs


def test_actor_loss_adds_0_1_times_the_ttc_mse(filled):
    model = filled["CogTD3"]
    batch = _batch(model)
    torch.manual_seed(0)
    loss, parts = model.actor_loss(batch)
    with torch.no_grad():
        mse = torch.nn.functional.mse_loss(
            model.actor.predict_ttc(batch.next_observations), batch.ttc
        ).item()
    assert model.ttc_weight == 0.1
    assert parts["ttc_loss"] == pytest.approx(mse, rel=1e-5)
    assert loss.item() == pytest.approx(parts["q_loss"] + 0.1 * mse, rel=1e-5)
    assert batch.ttc.min() >= 0 and batch.ttc.max() <= 5


@pytest.mark.slow
@pytest.mark.truth
def test_ttc_head_learns_the_ttc(filled):
    """150 gradient steps on the TTC loss alone bring the head near the target."""
    model = filled["CogTD3"]
    actor = model.actor
    batch = _batch(model, 64)
    opt = torch.optim.Adam(actor.parameters(), lr=1e-3)
    before = float(model.ttc_loss(batch))
    for _ in range(150):
        opt.zero_grad()
        loss = model.ttc_loss(batch)
        loss.backward()
        opt.step()
    after = float(model.ttc_loss(batch))
    variance = float(batch.ttc.var())
    assert after < 0.25 * max(before, variance)


def test_pre_tanh_penalty_is_the_mean_square_of_the_action_head_input(filled):
    """``pre_tanh_weight * mean(u^2)`` with ``pi(s) = tanh(u)``, and its gradient pulls u to 0."""
    model = filled["CogTD3"]
    batch = _batch(model)
    actions, pre = model.policy_actions(batch.observations)
    with torch.no_grad():
        assert torch.allclose(actions, model.actor(batch.observations), atol=1e-6)
        assert torch.allclose(actions, torch.tanh(pre), atol=1e-6)
    torch.manual_seed(0)
    plain, parts = model.actor_loss(batch)
    assert "pre_tanh_l2" not in parts  # off by default: TD3's loss
    model.pre_tanh_weight = 0.5
    try:
        torch.manual_seed(0)
        loss, parts = model.actor_loss(batch)
        expected = float(pre.detach().pow(2).mean())
        assert parts["pre_tanh_l2"] == pytest.approx(expected, rel=1e-5)
        assert loss.item() == pytest.approx(plain.item() + 0.5 * expected, rel=1e-5)
        # The penalty's gradient on the action layer's bias is 0.5 * 2 * mean(u): it moves u to 0.
        bias = model.actor.mu[-2].bias
        model.actor.optimizer.zero_grad()
        (
            model.pre_tanh_weight * model.policy_actions(batch.observations)[1].pow(2).mean()
        ).backward()
        assert bias.grad.item() == pytest.approx(float(pre.detach().mean()), rel=1e-4)
    finally:
        model.pre_tanh_weight = 0.0
        model.actor.optimizer.zero_grad()
    with pytest.raises(ValueError, match="pre_tanh_weight"):
        CogTD3(env=_venv(), pre_tanh_weight=-1.0, **SMALL)


def test_random_shift_moves_each_image_within_the_padding():
    from rl_demo.algos.td3 import random_shift

    rng = np.random.default_rng(0)
    images = torch.as_tensor(rng.integers(0, 256, (64, 3, 45, 80), dtype=np.uint8))
    torch.manual_seed(1)
    shifted = random_shift(images, 4)
    assert shifted.shape == images.shape and shifted.dtype == torch.float32
    assert torch.equal(random_shift(images, 0), images.float())  # no padding: unchanged
    padded = torch.nn.functional.pad(images.float(), (4, 4, 4, 4), mode="replicate")
    offsets = set()
    for k in range(len(images)):  # every output is a crop of its own padded image
        found = [(dy, dx) for dy in range(9) for dx in range(9)
                 if torch.equal(padded[k, :, dy:dy + 45, dx:dx + 80], shifted[k])]  # fmt: skip
        assert len(found) == 1
        offsets.add(found[0])
    assert len(offsets) > 20  # offsets drawn per image, not one for the batch


def test_augmented_training_step_sees_shifted_observations(filled):
    model = filled["CogTD3"]
    batch = _batch(model)
    assert model.augment(batch) is batch  # off by default
    model.augment_shift_px = 4
    try:
        torch.manual_seed(0)
        out = model.augment(batch)
        assert out.observations.shape == batch.observations.shape
        assert not torch.equal(out.observations, batch.observations.float())
        assert torch.equal(out.actions, batch.actions) and torch.equal(out.ttc, batch.ttc)
        model.train(gradient_steps=2, batch_size=8)
    finally:
        model.augment_shift_px = 0


def test_train_step_runs_and_logs(filled):
    model = filled["CogTD3"]
    model.train(gradient_steps=2, batch_size=8)
    assert {"train/critic_loss", "train/ttc_loss"} <= set(model.logger.name_to_value)


def _encoder_state(model) -> list:
    return [p.detach().clone() for p in model.policy.encoder.parameters()]


def _same(a: list, b: list) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_shared_encoder_is_trained_by_the_critics_only(filled):
    """One encoder for actor and critics (targets: one target encoder); the actor's loss leaves
    it as it is, a critic step moves it; the old layout stays available."""
    model = filled["CogTD3"]
    policy = model.policy
    assert model.shares_encoder and policy.share_features_extractor
    assert policy.critic.features_extractor is policy.actor.features_extractor
    assert policy.critic_target.features_extractor is policy.actor_target.features_extractor
    assert policy.actor_target.features_extractor is not policy.actor.features_extractor
    encoder_ids = {id(p) for p in policy.encoder.parameters()}
    actor_opt = {id(p) for g in policy.actor.optimizer.param_groups for p in g["params"]}
    critic_opt = {id(p) for g in policy.critic.optimizer.param_groups for p in g["params"]}
    assert not encoder_ids & actor_opt and encoder_ids <= critic_opt
    assert {id(p) for p in policy.actor.ttc.parameters()} <= actor_opt  # the TTC head trains
    batch = _batch(model)

    before, heads = _encoder_state(model), [p.detach().clone() for p in policy.actor.parameters()]
    loss, parts = model.actor_loss(batch)
    assert parts["ttc_loss"] > 0
    policy.actor.optimizer.zero_grad()
    policy.critic.optimizer.zero_grad()
    loss.backward()
    assert all(p.grad is None for p in policy.encoder.parameters())  # detached features
    policy.actor.optimizer.step()
    assert _same(before, _encoder_state(model))
    assert not torch.equal(heads[-1], list(policy.actor.parameters())[-1])  # heads moved
    ttc_head = [p.detach().clone() for p in policy.actor.ttc.parameters()]

    loss = model.critic_loss(batch)
    policy.critic.optimizer.zero_grad()
    loss.backward()
    policy.critic.optimizer.step()
    assert not _same(before, _encoder_state(model))
    assert _same(ttc_head, [p.detach() for p in policy.actor.ttc.parameters()])

    own = CogTD3(env=_venv(), share_encoder=False, **SMALL)  # the previous layout
    assert not own.shares_encoder
    assert own.critic.features_extractor is not own.actor.features_extractor


def _encoder_calls(model, gradient_steps: int) -> dict:
    """Forward calls of the encoder and of the target encoder during ``model.train``."""
    calls = {"online": 0, "target": 0}

    def counter(key):
        def hook(*_):
            calls[key] += 1

        return hook

    hooks = [
        model.policy.encoder.register_forward_hook(counter("online")),
        model.actor_target.features_extractor.register_forward_hook(counter("target")),
    ]
    try:
        model.train(gradient_steps=gradient_steps, batch_size=8)
    finally:
        for hook in hooks:
            hook.remove()
    return calls


def test_a_shared_encoder_gradient_step_encodes_each_batch_once(filled):
    """Per gradient step: one forward of the encoder (observations) and one of the target
    encoder (next observations), vanilla and Lagrangian alike (4 steps, 2 update the actor)."""
    for name in ("CogTD3", "TD3Lagrangian"):
        assert _encoder_calls(filled[name], 4) == {"online": 4, "target": 4}, name


# -- TD3-Lagrangian --------------------------------------------------------------------------
def test_multiplier_rises_while_cost_exceeds_the_limit():
    venv = _venv(route_length_m=60.0)
    model = TD3Lagrangian(env=venv, cost_limit=0.1, lambda_init=0.5, lambda_lr=0.05, **SMALL)
    lams = [model.multiplier]
    for _ in range(20):
        lams.append(model.update_multiplier(mean_cost=0.6))
    assert all(b > a for a, b in zip(lams, lams[1:], strict=False))
    falling = [model.update_multiplier(mean_cost=0.0) for _ in range(20)]
    assert all(b < a for a, b in zip(falling, falling[1:], strict=False))
    assert min(falling) > 0  # log space: stays positive


def test_multiplier_changes_the_actor_gradient(filled):
    model = filled["TD3Lagrangian"]
    batch = _batch(model)
    # A cost critic that sees a cost: the multiplier's term has a gradient to give.
    for _ in range(20):
        batch_c = batch._replace(costs=torch.ones_like(batch.costs))
        loss = model.cost_critic_loss(batch_c)
        model.cost_critic.optimizer.zero_grad()
        loss.backward()
        model.cost_critic.optimizer.step()

    def actor_grad(log_lambda: float) -> torch.Tensor:
        with torch.no_grad():
            model.log_lambda.fill_(log_lambda)
        model.actor.zero_grad()
        loss, _ = model.actor_loss(batch)
        loss.backward()
        return torch.cat([p.grad.flatten() for p in model.actor.mu.parameters()])

    g0, g0b = actor_grad(-float("inf")), actor_grad(-float("inf"))  # lambda = 0
    g5 = actor_grad(float(np.log(5.0)))
    assert torch.allclose(g0, g0b)  # deterministic on the fixed batch
    assert (g5 - g0).norm() > 1e-3 * g0.norm()


def test_lagrangian_cost_critic_reads_the_shared_encoder(filled):
    """The cost critic is Q heads on the shared encoder (its target on the target encoder);
    its loss trains its heads, not the encoder."""
    model = filled["TD3Lagrangian"]
    policy = model.policy
    assert model.cost_critic.features_extractor is policy.encoder
    assert model.cost_critic_target.features_extractor is policy.actor_target.features_extractor
    encoder_ids = {id(p) for p in policy.encoder.parameters()}
    cost_opt = {id(p) for g in model.cost_critic.optimizer.param_groups for p in g["params"]}
    assert cost_opt and not encoder_ids & cost_opt
    batch = _batch(model)._replace(costs=torch.ones(16, 1))
    before = _encoder_state(model)
    q_heads = [p.detach().clone() for p in model.cost_critic.qf0.parameters()]
    loss = model.cost_critic_loss(batch)
    model.cost_critic.optimizer.zero_grad()
    loss.backward()
    model.cost_critic.optimizer.step()
    assert _same(before, _encoder_state(model))
    assert not _same(q_heads, [p.detach() for p in model.cost_critic.qf0.parameters()])
    own = TD3Lagrangian(env=_venv(), share_encoder=False, **SMALL)
    assert own.cost_critic.features_extractor is not own.actor.features_extractor


def test_lagrangian_training_updates_the_multiplier(filled):
    model = filled["TD3Lagrangian"]
    before = model.multiplier
    model.train(gradient_steps=3, batch_size=8)
    assert model.multiplier != before
    assert "train/lambda" in model.logger.name_to_value


# -- batched r_cog ---------------------------------------------------------------------------
def test_cog_wrapper_one_call_per_step_and_info():
    from rl_demo.cog import CognitiveRewardVecEnv

    calls = []

    def r_cog(batch):
        calls.append(batch.shape)
        return batch.reshape(len(batch), -1).mean(axis=1) / 255.0

    plain = _venv(3, route_length_m=30.0)
    wrapped = CognitiveRewardVecEnv(_venv(3, route_length_m=30.0), r_cog, beta=-1.0)
    plain.reset(), wrapped.reset()
    action = np.full((3, 1), 1.0, dtype=np.float32)
    ended = False
    for _ in range(60):
        obs_p, rew_p, dones_p, _ = plain.step(action)
        obs_w, rew_w, dones_w, infos = wrapped.step(action)
        scored = np.array(obs_w)
        for i in np.flatnonzero(dones_w):
            scored[i] = infos[i]["terminal_observation"]
            ended = True
        expected = scored.reshape(3, -1).mean(axis=1) / 255.0
        np.testing.assert_allclose(rew_w, rew_p - expected, rtol=1e-5, atol=1e-5)
        for info, value in zip(infos, expected, strict=True):
            assert info["reward_terms"]["cog"] == pytest.approx(value)
            assert info["rewards"]["cog"] == pytest.approx(-value)
            assert sum(info["rewards"].values()) == pytest.approx(
                rew_w[infos.index(info)], rel=1e-4, abs=1e-4
            )
    assert ended  # the terminal observation, not the reset one, was scored
    assert calls == [(3, 3, 45, 80)] * 60
    assert 0 < wrapped.cog_share < 1


# -- metrics ---------------------------------------------------------------------------------
def test_metrics_on_hand_made_episodes():
    assert infraction_penalty(0) == 1.0
    assert infraction_penalty(1) == pytest.approx(0.6)
    assert infraction_penalty(2) == pytest.approx(0.36)
    assert driving_score(Episode(1.0, 0)) == pytest.approx(100.0)
    assert driving_score(Episode(0.5, 1)) == pytest.approx(30.0)
    assert driving_score(Episode(0.25, 2)) == pytest.approx(9.0)
    s = summarize([Episode(1.0, 0), Episode(0.5, 1), Episode(0.25, 2)])
    assert s["RC"] == pytest.approx(175 / 3)
    assert s["IP"] == pytest.approx((1 + 0.6 + 0.36) / 3)
    assert s["DS"] == pytest.approx((100 + 30 + 9) / 3)  # mean of per-episode scores
    assert s["collision_rate"] == pytest.approx(2 / 3)
    with pytest.raises(ValueError, match="route_completion"):
        Episode(1.5, 0)


def test_table2_mean_and_std_over_seeds():
    import pandas as pd

    runs = pd.DataFrame({
        "scenario": ["braking"] * 3, "method": ["vanilla", "vanilla", "ours"],
        "RC": [80.0, 100.0, 90.0], "IP": [0.6, 1.0, 1.0], "DS": [48.0, 100.0, 90.0],
    })  # fmt: skip
    table = mean_std_table(runs)
    van = table.set_index("method").loc["vanilla"]
    assert van["RC_mean"] == 90.0 and van["RC_std"] == pytest.approx(np.std([80, 100], ddof=1))
    assert van["n_seeds"] == 2 and table.set_index("method").loc["ours", "DS_std"] == 0.0
    md = markdown_table(table)
    assert "| braking | vanilla | 90.0 +- 14.1 | 0.80 +- 0.28 | 74.0 +- 36.8 | 2 |" in md
