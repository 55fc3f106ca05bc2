"""One scenario specification: the dataset simulator and the braking environment show the reward
model the same brake onsets.

Both sides are driven by the dataset's simulated participant (``CarFollowingDriver``; in the
environment through :class:`rl_demo.envs.scripted.CarFollowingPolicy`, from the time gap the
scenario starts it at). At every brake onset of the lead vehicle we take what the reward model
sees: the gap, the TTC (``clip(gap / closing speed, 0, 5)``, as ``info["ttc"]``) at the onset
and its minimum over the 2 s after it (the criticality that builds up), and the trained reward
model's output on the onset's frame stack (the first frame at or after the onset and the two
before it). Their means must agree within 10 %.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("highway_env")
pytest.importorskip("torch")

import rl_demo.envs  # noqa: E402,F401
from cogdata.layout import FRAME_RATE  # noqa: E402
from cogdata.scene import SemanticRenderer, simulate_drive  # noqa: E402
from rl_demo.envs.scripted import CarFollowingPolicy  # noqa: E402
from rl_demo.reward import ttc_target_s  # noqa: E402

N_DRIVES = 6
DURATION_S = 60.0
WINDOW_S = 2.0


def _dataset_onsets(renderer: SemanticRenderer) -> tuple[np.ndarray, np.ndarray]:
    """(gap, TTC at onset, minimum TTC after) per onset, and the onset frame stacks."""
    rows, stacks = [], []
    for k in range(N_DRIVES):
        drive = simulate_drive(
            "emergencybraking", "active", "day", DURATION_S, np.random.default_rng(100 + k)
        )
        v = drive.vehicle
        for onset in drive.trials["onset_s"]:
            f = math.ceil(onset * FRAME_RATE - 1e-9)  # first frame at or after the onset
            if f + WINDOW_S * FRAME_RATE >= DURATION_S * FRAME_RATE:
                continue
            i = drive.sample_at(onset)
            ttc0 = ttc_target_s(v["gap_m"][i], v["ego_speed_mps"][i], v["lead_speed_mps"][i])
            idx = [drive.sample_at((f + j) / FRAME_RATE) for j in range(int(WINDOW_S * 10) + 1)]
            w = v.iloc[idx]
            ttc = ttc_target_s(w["gap_m"], w["ego_speed_mps"], w["lead_speed_mps"])
            rows.append((v["gap_m"][i], float(ttc0), float(np.min(ttc))))
            stacks.append(
                np.stack(
                    [renderer.render(drive.scene_at((f + j) / FRAME_RATE)) for j in (-2, -1, 0)]
                )
            )
    return np.array(rows), np.stack(stacks)


def _env_onsets() -> tuple[np.ndarray, np.ndarray]:
    env = gym.make(
        "cogreward/EmergencyBraking-v0", route_length_m=5000.0, max_duration_s=DURATION_S
    )
    rows, stacks, crashed = [], [], 0
    for k in range(N_DRIVES):
        obs, info = env.reset(seed=200 + k)
        policy = CarFollowingPolicy(
            np.random.default_rng(300 + k), env.unwrapped.initial_time_gap_s
        )
        before, done, pending = False, False, []
        while not done:
            obs, _, terminated, truncated, info = env.step(policy(info))
            done = terminated or truncated
            if info["lead_braking"] and not before:
                pending.append([info["gap_m"], info["ttc"], info["ttc"], 1])
                stacks.append(obs)
            before = info["lead_braking"]
            for p in pending:
                if p[3] <= WINDOW_S * FRAME_RATE:
                    p[2] = min(p[2], info["ttc"])
                    p[3] += 1
        crashed += info["crashed"]
        complete = [p for p in pending if p[3] > WINDOW_S * FRAME_RATE]
        stacks = stacks[: len(stacks) - (len(pending) - len(complete))]
        rows += [p[:3] for p in complete]
    assert crashed == 0
    return np.array(rows), np.stack(stacks)


def test_dataset_and_env_show_the_reward_model_the_same_onsets(trained):
    from rewardmodel import CognitiveReward

    reward = CognitiveReward.load(trained)
    data_rows, data_stacks = _dataset_onsets(SemanticRenderer())
    env_rows, env_stacks = _env_onsets()
    assert len(data_rows) >= 40 and len(env_rows) >= 40
    assert 0.8 <= len(env_rows) / len(data_rows) <= 1.25  # the same brake schedule
    data_mean, env_mean = data_rows.mean(axis=0), env_rows.mean(axis=0)
    names = ("gap at onset", "TTC at onset", f"min TTC over {WINDOW_S:.0f} s")
    for name, a, b in zip(names, data_mean, env_mean, strict=True):
        assert abs(b - a) <= 0.1 * abs(a), f"{name}: dataset {a:.3f}, env {b:.3f}"
    # The minimum TTC really varies (the check is not of two constants).
    assert data_rows[:, 2].std() > 0.3 and data_rows[:, 2].min() < 4.0
    p_data, p_env = reward(data_stacks), reward(env_stacks)
    assert p_data.std() > 0.01  # the model responds to the scenes
    assert abs(p_env.mean() - p_data.mean()) <= 0.1 * p_data.mean(), (p_data.mean(), p_env.mean())
