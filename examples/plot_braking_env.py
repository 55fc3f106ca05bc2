"""
Drive the braking environment with a scripted driver
====================================================

``cogreward/EmergencyBraking-v0`` is the benchmark's emergency-braking scenario as a
Gymnasium environment: highway-env's world and vehicles, the dataset's renderer, and a lead
vehicle that brakes hard at random 4-7 s intervals. The action is one pedal command
``a in [-1, 1]`` (throttle ``a > 0``, brake ``a < 0``); the observation is the last three
semantic frames, uint8 ``(3, 45, 80)``. Here the scripted adaptive cruise control of
:mod:`rl_demo.envs.scripted` (IDM on ``info``'s gap and speeds) drives one episode of the
evaluation map, and constant full throttle drives the same episode for comparison.
"""

# %%
# One episode per driver
# ----------------------
# ``info`` holds what the scripted drivers and the metrics read: speeds, the gap, the true
# TTC and every reward term. The same seed gives the same episode.
import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np

import rl_demo.envs  # noqa: F401  (registers the environments)
from rl_demo.envs.scripted import acc_action


def drive(policy, seed=0):
    """One episode of the evaluation map; a row of ``info`` per step."""
    env = gym.make("cogreward/EmergencyBraking-v0", map="eval", render_mode="rgb_array")
    obs, info = env.reset(seed=seed)
    rows, frame = [], None
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(info))
        rows.append({**{k: info[k] for k in ("time_s", "speed", "gap_m", "ttc")}, "r": reward})
        if len(rows) == 80:
            frame = env.render()  # the newest frame, one colour per semantic class
        done = terminated or truncated
    env.close()
    return rows, info, obs, frame


acc_rows, acc_info, acc_obs, acc_frame = drive(acc_action)
full_rows, full_info, _, _ = drive(lambda info: np.array([1.0], dtype=np.float32))
for name, rows, info in (("ACC", acc_rows, acc_info), ("full throttle", full_rows, full_info)):
    ret = sum(r["r"] for r in rows)
    print(f"{name}: {len(rows)} steps, return {ret:.1f}, crashed {info['crashed']}, "
          f"route completion {info['route_completion']:.2f}")  # fmt: skip
print("observation:", acc_obs.shape, acc_obs.dtype)

# %%
# Speed, gap and TTC along the episode
# ------------------------------------
fig, axes = plt.subplots(3, 1, figsize=(6, 5), sharex=True)
for name, rows, style in (("ACC", acc_rows, "-"), ("full throttle", full_rows, "--")):
    t = [r["time_s"] for r in rows]
    for ax, key, unit in zip(axes, ("speed", "gap_m", "ttc"), ("m/s", "m", "s"), strict=True):
        ax.plot(t, [r[key] for r in rows], style, label=name)
        ax.set_ylabel(f"{key} ({unit})")
axes[0].legend(fontsize=8)
axes[-1].set_xlabel("time (s)")
plt.tight_layout()

# %%
# What the agent sees
# -------------------
# ``render()`` gives the newest frame in colour; the observation is the gray-level stack.
fig, axes = plt.subplots(1, 4, figsize=(9, 1.6))
axes[0].imshow(acc_frame)
axes[0].set_title("render() at step 80", fontsize=8)
for i, ax in enumerate(axes[1:]):
    ax.imshow(acc_obs[i], cmap="gray", vmin=0, vmax=255)
    ax.set_title(f"last observation, frame {i}", fontsize=8)
for ax in axes:
    ax.axis("off")
plt.tight_layout()
