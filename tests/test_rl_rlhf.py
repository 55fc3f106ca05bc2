"""Truth tests of RLHF's loop: valid scripted clips on both scenarios, clips of the agent's own
transitions at the stated schedule, frames from the observation or ``info["frames"]``, people's
preferences from a CSV, and the preference model's held-out accuracy."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402
from rl_tiny import synthetic_clips, tiny_cnn_config  # noqa: E402

from rl_demo.algos.rlhf import (  # noqa: E402
    RLHF_DEFAULTS,
    ClipSet,
    PreferenceError,
    PreferenceLearner,
    SimulatedAnnotator,
    build_rlhf,
    careful_action,
    collect_clips,
    read_preferences,
)

# -- scripted clips on both scenarios ------------------------------------------------------------


def test_left_turn_careful_clip_driver_waits_or_goes_and_never_coasts_to_a_timeout():
    """The careful clip driver on LeftTurn-v0 reads what the env gives (oncoming vehicles, the
    conflict zone, the route position): over 10 seeded episodes with the drawn caution and
    reaction delay of collect_clips, none times out; each reaches the exit or collides, at least
    half reach the exit, and some wait at the zone (>= 3 steps below 0.2 m/s)."""
    from cogdata.scene import DriveParams
    from rl_demo.envs import LeftTurnEnv

    env, params = LeftTurnEnv(), DriveParams()
    rng = np.random.default_rng(0)
    outcomes, waited = [], 0
    for episode in range(10):
        _, info = env.reset(seed=episode)
        caution, delay = float(rng.uniform(0.0, 2.5)), int(rng.integers(0, 16))
        infos, done, slow = [info], False, 0
        while not done:
            action = careful_action(infos[max(0, len(infos) - 1 - delay)], caution, params)
            _, _, terminated, truncated, info = env.step(np.array([action], np.float32))
            infos.append(info)
            done = terminated or truncated
            slow += info["speed"] < 0.2 and info["route_s_m"] < info["conflict_s_m"][0]
        waited += slow >= 3
        assert not info["timeout"], (episode, caution, delay)
        outcomes.append("exit" if info["success"] else "crash" if info["crashed"] else "?")
    assert "?" not in outcomes and outcomes.count("exit") >= 5, outcomes
    assert waited >= 1
    clips = collect_clips(env, 30, seed=1)
    assert clips.frames.shape == (30, 22, 45, 80) and clips.frames.dtype == np.uint8
    assert 0 < (clips.collisions > 0).sum() < 30  # both collisions and safe driving to compare
    with pytest.raises(ValueError, match="neither gap_m"):
        careful_action({"speed": 1.0}, 1.0, params)
    env.close()


# -- the agent's own clips -----------------------------------------------------------------------


def test_agent_clips_follow_the_schedule_and_are_the_agents_transitions():
    """Two envs, 400 steps, rounds=3: refits at env steps 100, 200 and 300 (total / 4), each
    with <= 3 new clips whose steps are the replay buffer's transitions (the same actions and
    frame stacks at the clip's env and steps) and ended after the previous round; the 40-answer
    budget is spent: 20 before training, then 7, 7, 6."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rl_demo.envs import EmergencyBrakingEnv

    venv = DummyVecEnv([lambda: EmergencyBrakingEnv(max_duration_s=5.0) for _ in range(2)])
    venv.seed(0)
    config = tiny_cnn_config(rlhf={"n_pairs": 40, "initial_share": 0.5, "rounds": 3,
                                   "round_clips": 3, "epochs": 1, "refit_epochs": 1,
                                   "holdout": 0.2})  # fmt: skip
    model = build_rlhf(venv, config, seed=0, clips=synthetic_clips(30, 0))
    model.learn(400)
    rounds = model.rlhf_history["rounds"]
    assert [r["timestep"] for r in rounds] == [0, 100, 200, 300]
    assert [r["n_preferences"] for r in rounds] == [20, 27, 34, 40]
    assert model.rlhf_summary["rlhf_preferences"] == 40
    assert model.rlhf_summary["rlhf_rounds"] == 3
    pool = model.preference_learner.pool
    agent = [i for i, c in enumerate(pool.ids) if c.startswith("r")]
    assert 3 <= len(agent) <= 9 and model.rlhf_summary["rlhf_agent_clips"] == len(agent)
    buffer, t = model.replay_buffer, pool.steps
    for i in agent:
        round_, env, vstep = pool.ids[i].split("-")
        r, e, v = int(round_[1:]), int(env[1:]), int(vstep[1:])
        assert 50 * (r - 1) <= v + t - 1 < 50 * r  # ended in this round's 50 vectorised steps
        np.testing.assert_allclose(pool.actions[i], buffer.actions[v : v + t, e], atol=1e-6)
        np.testing.assert_array_equal(pool.observations([i])[0], buffer.observations[v : v + t, e])
    # every new answer has a clip of its round among its two
    answers = model.preference_learner.answers
    for r in (1, 2, 3):
        rows = answers[answers["round"] == r]
        new = rows["left"].str.startswith(f"r{r:02d}") | rows["right"].str.startswith(f"r{r:02d}")
        assert new.all()
    venv.close()


def test_preference_reward_and_clips_are_the_same_on_the_state_track():
    """Driven by the same actions, the image track (frames = observations) and the state track
    (frames in info["frames"]) get the same preference reward on every step, episode ends
    included, and the same clips; a vector observation without info["frames"] is refused."""
    import torch as th
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rl_demo.algos.rlhf import (
        PreferenceReward,
        PreferenceRewardNet,
        PreferenceRewardWrapper,
        RolloutRecorder,
    )
    from rl_demo.envs import EmergencyBrakingEnv

    th.manual_seed(0)
    reward = PreferenceReward(PreferenceRewardNet())
    make = lambda: EmergencyBrakingEnv(max_duration_s=3.0)  # noqa: E731
    image = PreferenceRewardWrapper(DummyVecEnv([make]), reward, 1.0, RolloutRecorder(1, 10))
    state_env = lambda: EmergencyBrakingEnv(max_duration_s=3.0, observation="state")  # noqa: E731
    state = PreferenceRewardWrapper(DummyVecEnv([state_env]), reward, 1.0, RolloutRecorder(1, 10))
    for venv in (image, state):
        venv.seed(3)
        venv.reset()
    ends = 0
    for step in range(70):  # two 30-step episodes and a part
        action = np.array([[1.0 if step % 40 < 20 else -0.5]], np.float32)
        obs_i, _, done_i, info_i = image.step(action)
        obs_s, _, done_s, info_s = state.step(action)
        assert obs_s.dtype == np.float32 and obs_s.ndim == 2 and done_i[0] == done_s[0]
        assert info_s[0]["rewards"]["pref"] == pytest.approx(info_i[0]["rewards"]["pref"])
        ends += int(done_i[0])
    assert ends >= 2
    a = image.recorder.cut(20, np.random.default_rng(0), "r01")
    b = state.recorder.cut(20, np.random.default_rng(0), "r01")
    assert a.ids == b.ids and len(a) >= 4
    np.testing.assert_array_equal(a.frames, b.frames)
    np.testing.assert_array_equal(a.actions, b.actions)
    np.testing.assert_array_equal(collect_clips(state_env(), 4, seed=0).frames,
                                  collect_clips(make(), 4, seed=0).frames)  # fmt: skip
    space = gym.spaces.Box(0, 1, (2,), np.float32)
    zeros = lambda o: np.zeros(2, np.float32)  # noqa: E731
    bare = DummyVecEnv([lambda: gym.wrappers.TransformObservation(make(), zeros, space)])
    bare = PreferenceRewardWrapper(bare, reward)
    bare.reset()
    with pytest.raises(ValueError, match="not frame stacks"):
        bare.step(np.array([[0.0]], np.float32))


# -- people's preferences ------------------------------------------------------------------------


def test_preferences_from_a_csv_train_the_model_and_a_bad_csv_is_refused(tmp_path):
    """A CSV answering a saved clip set (extra columns ignored) trains the model before TD3,
    with no rounds (nobody to ask); without the clip set, or with a file that is not a CSV, the
    run is refused with one line naming the file and the fix."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rl_demo.algos.rlhf import safer
    from rl_demo.envs import EmergencyBrakingEnv

    clips = ClipSet.load(synthetic_clips(16, 5).save(tmp_path / "clips"))
    rng = np.random.default_rng(0)
    left = rng.integers(0, 16, 40)
    right = (left + rng.integers(1, 16, 40)) % 16
    answers = [c.replace("_", "-") for c in safer(clips, left, right, 0.5)]
    rows = [f"{clips.ids[a]},{clips.ids[b]},{c},anna" for a, b, c in zip(left, right, answers,
                                                                          strict=True)]  # fmt: skip
    csv = tmp_path / "answers.csv"
    csv.write_text("left,right,choice,annotator\n" + "\n".join(rows) + "\n")
    assert len(read_preferences(csv, clips.ids)) == 40
    venv = DummyVecEnv([lambda: EmergencyBrakingEnv(max_duration_s=5.0)])
    model = build_rlhf(venv, tiny_cnn_config(rlhf={"epochs": 2, "rounds": 3}), seed=0, clips=clips,
                       preferences=csv)  # fmt: skip
    model.learn(120)
    assert [r["timestep"] for r in model.rlhf_history["rounds"]] == [0]  # no rounds
    assert model.rlhf_history["n_pairs"] == 40 and model.preference_learner.annotator is None
    with pytest.raises(ValueError, match="need the clip set"):
        build_rlhf(venv, tiny_cnn_config(), seed=0, preferences=csv)
    binary = tmp_path / "answers.xlsx"
    binary.write_bytes(b"PK\x03\x04\xff\xfe\x00\x81" * 20)
    with pytest.raises(PreferenceError) as info:
        build_rlhf(venv, tiny_cnn_config(), seed=0, clips=clips, preferences=binary)
    message = str(info.value)
    assert "\n" not in message and str(binary) in message and "left,right,choice" in message
    venv.close()


# -- the preference model ------------------------------------------------------------------------


def test_learner_orders_held_out_pairs_as_the_annotator():
    """150 clips, 300 answers of an annotator with a 10 % error rate, a fifth held out: the
    fitted model orders > 85 % of the decided held-out pairs as the annotator's rule (without
    its errors) and > 75 % as its noisy answers (at most ~90 % is reachable); the held-out
    answers are never trained on."""
    options = {**RLHF_DEFAULTS, "n_pairs": 300, "initial_share": 1.0, "epochs": 4}
    learner = PreferenceLearner(synthetic_clips(150, 7), options, seed=0,
                                annotator=SimulatedAnnotator(0.1, 0.5, seed=0))  # fmt: skip
    (fit,) = learner.history
    assert fit["n_preferences"] == 300 and 35 <= fit["n_heldout"] <= 85  # 60 +- 3 sd
    assert fit["n_train"] + fit["n_heldout"] == 300
    assert fit["heldout_truth_accuracy"] > 0.85, fit
    assert fit["heldout_accuracy"] > 0.75, fit


def test_bench_rl_takes_a_clip_set_and_people_s_preferences(tmp_path, monkeypatch, capsys):
    """``bench-rl --rlhf-clips DIR --rlhf-preferences CSV``: checked before any run (a CSV
    without its clip set, a clip set of another scenario, a bad row: one line each, exit 2);
    accepted, the RLHF run's config names both with their checksum and its builder gets the
    loaded clips and the CSV."""
    from cogreward.cli import main
    from rl_demo import bench
    from rl_demo.presets import PRESETS

    clips = synthetic_clips(6, 1)
    clips.env_id = "cogreward/EmergencyBraking-v0"
    folder = clips.save(tmp_path / "clips")
    csv = tmp_path / "answers.csv"
    csv.write_text(f"left,right,choice\n{clips.ids[0]},{clips.ids[1]},left\n")
    bad = tmp_path / "bad.csv"
    bad.write_text(f"left,right,choice\n{clips.ids[0]},nope,left\n")
    base = ["bench-rl", "--out", str(tmp_path / "out"), "--methods", "rlhf", "-q"]
    refusals = {
        ("--scenarios", "braking", "--rlhf-preferences", str(csv)): "needs --rlhf-clips",
        ("--scenarios", "leftturn", "--rlhf-clips", str(folder)): "not cogreward/LeftTurn-v0",
        ("--scenarios", "braking", "--rlhf-clips", str(folder), "--rlhf-preferences",
         str(bad)): "line 2: right clip 'nope'",
    }  # fmt: skip
    for args, message in refusals.items():
        assert main([*base, *args]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err, err
    assert not (tmp_path / "out").exists()
    seen = {}

    class Built(Exception):
        pass

    def spy(env, config, seed, **context):
        seen.update(context)
        raise Built

    monkeypatch.setitem(bench.METHODS, "rlhf", bench.Method(spy))
    spec = bench.RunSpec("braking", "rlhf", 0, PRESETS["smoke"], rlhf_clips=str(folder),
                         rlhf_preferences=str(csv), rlhf_sha256="abc")  # fmt: skip
    config = spec.config()
    assert (config["rlhf_clips"], config["rlhf_preferences"]) == (str(folder), str(csv))
    assert config["rlhf_sha256"] == "abc"
    with pytest.raises(Built):
        bench.run_one(spec, tmp_path / "runs")
    assert seen["clips"].ids == clips.ids and seen["preferences"] == str(csv)
    other = bench.RunSpec("braking", "vanilla", 0, PRESETS["smoke"], rlhf_clips=str(folder))
    assert other.config()["rlhf_clips"] is None


# -- preference model, annotator, CSV and wrapper -----------------------------------------------


def test_bradley_terry_model_recovers_a_known_preference():
    """Trained on 360 pairs of 120 clips labelled by an annotator with a 10 % error rate (and
    cannot-tell answers), the model orders > 90 % of the decided pairs of 80 unseen clips as
    the truth does (fewer collisions, then larger smallest TTC)."""
    from rl_demo.algos.rlhf import (
        SimulatedAnnotator,
        preference_accuracy,
        safer,
        train_preference_model,
    )

    train, held = synthetic_clips(120, 0), synthetic_clips(80, 1)
    annotator = SimulatedAnnotator(error_rate=0.1, ttc_margin_s=0.5, seed=0)
    prefs = annotator.annotate(train, 360)
    index = train.index()
    left, right = prefs["left"].map(index).to_numpy(), prefs["right"].map(index).to_numpy()
    truth = safer(train, left, right, 0.5)
    decided = truth != "cannot_tell"
    error = np.mean(prefs["choice"].to_numpy()[decided] != truth[decided])
    assert 0.05 < error < 0.16, error  # the stated error rate (binomial, ~300 decided pairs)
    assert (prefs["choice"] == "cannot_tell").sum() == (~decided).sum() > 10
    net, history = train_preference_model(
        train, prefs, epochs=4, learning_rate=3e-3, batch_pairs=32, seed=0
    )
    rng = np.random.default_rng(5)
    hl = rng.integers(0, len(held), 400)
    hr = (hl + rng.integers(1, len(held), 400)) % len(held)
    held_truth = safer(held, hl, hr, 0.5)
    assert (held_truth != "cannot_tell").sum() > 250
    accuracy = preference_accuracy(net, held, hl, hr, held_truth)
    assert accuracy > 0.9, (accuracy, history["loss"])
    # standardised on the training clips' steps
    from rl_demo.algos.rlhf import PreferenceReward

    r = PreferenceReward(net)(train.observations(np.arange(20)).reshape(-1, 3, 45, 80))
    assert abs(r.mean()) < 0.6 and 0.3 < r.std() < 2.0


def test_annotator_is_seeded_and_cannot_tell_close_clips():
    from rl_demo.algos.rlhf import SimulatedAnnotator

    clips = synthetic_clips(30, 2, steps=4)
    clips.min_ttc[:] = np.linspace(0, 5, 30)
    clips.collisions[:] = 0
    clips.collisions[0] = 1
    left, right = np.array([0, 2, 10, 29]), np.array([1, 3, 20, 28])
    exact = SimulatedAnnotator(error_rate=0.0, ttc_margin_s=0.5)(clips, left, right)
    # a collision loses; 0.17 s apart is too close to tell; 1.7 s is not
    assert list(exact) == ["right", "cannot_tell", "right", "cannot_tell"]
    a = SimulatedAnnotator(error_rate=0.3, seed=4).annotate(clips, 200)
    b = SimulatedAnnotator(error_rate=0.3, seed=4).annotate(clips, 200)
    assert a.equals(b) and set(a["choice"]) <= {"left", "right", "cannot_tell"}
    with pytest.raises(ValueError, match="error_rate"):
        SimulatedAnnotator(error_rate=0.7)


def test_preferences_csv_and_clip_set_round_trip(tmp_path):
    from rl_demo.algos.rlhf import ClipSet, PreferenceError, read_preferences

    clips = synthetic_clips(4, 3, steps=5)
    folder = clips.save(tmp_path / "clips")
    back = ClipSet.load(folder)
    assert back.ids == clips.ids and np.array_equal(back.frames, clips.frames)
    np.testing.assert_allclose(back.min_ttc, clips.min_ttc, atol=1e-4)
    a, b, c = clips.ids[:3]
    good = tmp_path / "good.csv"
    good.write_text(f"left,right,choice\n{a},{b},LEFT\n{b}, {c},cannot tell\n{c},{a},right\n")
    table = read_preferences(good, clips.ids)
    assert list(table["choice"]) == ["left", "cannot_tell", "right"]
    assert list(table["right"]) == [b, c, a]
    bad = {
        "left,right\nx,y\n": "no choice column",
        f"left,right,choice\n{a},nope,left\n": "line 2: right clip 'nope' is not in the clip set",
        f"left,right,choice\n{a},{a},left\n": "against itself",
        f"left,right,choice\n{a},{b},both\n": "line 2: choice 'both' is not left, right",
        "left,right,choice\n": "holds no preference",
    }
    for i, (text, message) in enumerate(bad.items()):
        path = tmp_path / f"bad{i}.csv"
        path.write_text(text)
        with pytest.raises(PreferenceError, match=message) as info:
            read_preferences(path, clips.ids)
        assert "\n" not in str(info.value) and str(path) in str(info.value)
    with pytest.raises(PreferenceError, match="not found"):
        read_preferences(tmp_path / "missing.csv", clips.ids)


def test_preference_reward_wrapper_adds_the_model_reward(braking_env):
    import torch as th
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rl_demo.algos.rlhf import PreferenceReward, PreferenceRewardNet, PreferenceRewardWrapper
    from rl_demo.envs import EmergencyBrakingEnv

    th.manual_seed(0)
    reward = PreferenceReward(PreferenceRewardNet())
    plain = DummyVecEnv([lambda: EmergencyBrakingEnv(max_duration_s=5.0)])
    wrapped = PreferenceRewardWrapper(
        DummyVecEnv([lambda: EmergencyBrakingEnv(max_duration_s=5.0)]), reward, weight=2.0
    )
    plain.seed(3)
    wrapped.seed(3)
    plain.reset()
    wrapped.reset()
    for _ in range(5):
        action = np.array([[0.3]], dtype=np.float32)
        obs_p, r_p, _, _ = plain.step(action)
        obs_w, r_w, _, info = wrapped.step(action)
        np.testing.assert_array_equal(obs_p, obs_w)
        expected = r_p + 2.0 * reward(obs_w)
        np.testing.assert_allclose(r_w, expected, rtol=1e-5)
        assert info[0]["rewards"]["pref"] == pytest.approx(2.0 * info[0]["reward_terms"]["pref"])
        assert sum(info[0]["rewards"].values()) == pytest.approx(float(r_w[0]), rel=1e-5)


@pytest.mark.slow
def test_rlhf_on_braking_clips_then_td3(tmp_path):
    """End to end on the braking env: scripted clips hold both collisions and safe driving; the
    model trained on the simulated annotator's answers orders > 80 % of the decided pairs of
    held-out env clips as the truth does; TD3 then runs on the wrapped reward."""
    from rl_demo.algos.rlhf import (
        ClipSet,
        SimulatedAnnotator,
        build_rlhf,
        collect_clips,
        preference_accuracy,
        safer,
    )
    from rl_demo.envs import EmergencyBrakingEnv

    env = EmergencyBrakingEnv(max_duration_s=20.0)
    clips = collect_clips(env, 240, seed=0)
    assert 0.1 < (clips.collisions > 0).mean() < 0.9
    assert clips.min_ttc.max() >= 4.0

    def sub(idx):
        ids = [clips.ids[i] for i in idx]
        return ClipSet(ids, clips.frames[idx], clips.actions[idx], clips.collisions[idx],
                       clips.min_ttc[idx], clips.frame_stack)  # fmt: skip

    train, held = sub(np.arange(160)), sub(np.arange(160, 240))
    prefs = SimulatedAnnotator(0.1, 0.5, seed=0).annotate(train, 480)
    config = tiny_cnn_config(rlhf={"epochs": 6, "learning_rate": 3e-3, "weight": 1.0})
    model = build_rlhf(env, config, seed=0, clips=train, preferences=prefs)
    rng = np.random.default_rng(5)
    hl = rng.integers(0, 80, 400)
    hr = (hl + rng.integers(1, 80, 400)) % 80
    truth = safer(held, hl, hr, 0.5)
    accuracy = preference_accuracy(model.preference_reward.net, held, hl, hr, truth)
    assert accuracy > 0.8, accuracy
    model.learn(100)
    assert model.num_timesteps == 100


def test_rlhf_from_a_saved_clip_set_and_a_csv_of_preferences(tmp_path, braking_env):
    """The real-preference path: clips saved for people, their answers as a CSV, TD3 on top."""
    from rl_demo.algos.rlhf import ClipSet, PreferenceRewardWrapper, build_rlhf, safer

    folder = synthetic_clips(12, 4).save(tmp_path / "clips")
    clips = ClipSet.load(folder)
    rng = np.random.default_rng(0)
    left = rng.integers(0, 12, 30)
    right = (left + rng.integers(1, 12, 30)) % 12
    answers = [c.replace("_", "-") for c in safer(clips, left, right, 0.5)]
    lines = [
        f"{clips.ids[a]},{clips.ids[b]},{c}" for a, b, c in zip(left, right, answers, strict=True)
    ]
    csv = tmp_path / "answers.csv"
    csv.write_text("left,right,choice\n" + "\n".join(lines) + "\n")
    config = tiny_cnn_config(rlhf={"epochs": 1, "weight": 0.5})
    config["td3"] = {**config["td3"], "learning_starts": 10}
    model = build_rlhf(braking_env, config, seed=0, clips=clips, preferences=csv)
    assert model.rlhf_history["n_pairs"] == 30
    assert isinstance(model.get_env(), PreferenceRewardWrapper)
    model.learn(20)
    assert model.num_timesteps == 20
