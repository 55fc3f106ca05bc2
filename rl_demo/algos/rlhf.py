"""RLHF: a reward model trained on pairwise preferences between 2-s clips, used during TD3.

* **Clips** (:class:`ClipSet`): 20 consecutive steps (2 s at 10 Hz) of an environment, with
  the observations after each step, the actions, the collisions and the smallest TTC
  (``info["ttc"]``). :func:`collect_clips` rolls out scripted behaviour policies of varied
  caution (car following with a drawn time gap and reaction delay, or a constant pedal) and
  cuts each episode into clips; a clip set is saved and read back (``.npy`` and ``.tsv``, no
  pickle) so that people can be shown the clips and asked.
* **Preferences**: ``left`` / ``right`` / ``cannot_tell`` for a pair of clip ids.
  :class:`SimulatedAnnotator` (seeded) prefers the safer clip: fewer collisions, then the larger
  smallest TTC; "cannot tell" when the collisions are equal and the smallest TTCs are within
  ``ttc_margin_s``; a decided answer is flipped with probability ``error_rate`` (cannot-tell
  answers are not). :func:`read_preferences` reads real ones from a CSV (``left,right,choice``).
* **Reward model** (:class:`PreferenceRewardNet`, a small CNN on the observation's frame stack):
  trained by :func:`train_preference_model` with the Bradley-Terry loss,
  ``P(left > right) = sigmoid(R_left - R_right)`` with ``R`` the sum of the per-step rewards
  of a clip, binary cross-entropy against 1 / 0 / 0.5 (cannot tell). Its output is standardised
  on the training clips. ``imitation``'s preference comparisons was considered: version 1.0.1
  imports with our packages when installed with ``--no-deps``, but it declares
  ``gymnasium~=0.29`` and ``stable-baselines3~=2.2.1``, so ``pip install -c constraints.txt``
  cannot resolve it; this small torch module is used instead (see docs/rl-benchmark.md).
* **During TD3** (:class:`PreferenceRewardWrapper`, an SB3 ``VecEnvWrapper``): the reward of
  every vectorised step becomes ``r_env + weight * r_pref(next obs)``, computed in one batch;
  ``info["reward_terms"]["pref"]`` and ``info["rewards"]["pref"]`` record it.

Config (``config["rlhf"]``): ``n_clips`` (200), ``n_pairs`` (600), ``error_rate`` (0.1),
``ttc_margin_s`` (0.5), ``epochs`` (20), ``learning_rate`` (3e-3), ``weight`` (1.0),
``clip_steps`` (20).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch as th
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper
from torch import nn
from torch.nn import functional as F

from cogdata.errors import DatasetError
from cogdata.io import atomic_dir
from cogdata.layout import FRAME_RATE
from cogdata.scene import DriveParams

from ..demos import action_from_accel
from ._build import make_td3

#: Steps per clip: 2 s at the frame rate.
CLIP_STEPS = int(round(2.0 * FRAME_RATE))
CHOICES = ("left", "right", "cannot_tell")
#: Spellings of the choices accepted in a CSV (case-insensitive).
CHOICE_ALIASES = {
    "left": "left", "right": "right", "cannot_tell": "cannot_tell", "cannot-tell": "cannot_tell",
    "cannot tell": "cannot_tell",
}  # fmt: skip
#: Target probability that the left clip is preferred, per choice.
TARGETS = {"left": 1.0, "right": 0.0, "cannot_tell": 0.5}
RLHF_DEFAULTS = {
    "n_clips": 200, "n_pairs": 600, "error_rate": 0.1, "ttc_margin_s": 0.5, "epochs": 20,
    "learning_rate": 3e-3, "weight": 1.0, "clip_steps": CLIP_STEPS,
}  # fmt: skip


class PreferenceError(DatasetError):
    """A preferences CSV or a clip set that cannot be used (names the file and the fix)."""


# -- clips ---------------------------------------------------------------------------------------


@dataclass
class ClipSet:
    """Clips of ``T`` steps.

    Attributes
    ----------
    ids : list of str
        One id per clip.
    frames : numpy.ndarray of uint8, shape (n, T + K - 1, H, W)
        The frames of each clip: step ``t``'s observation is ``frames[:, t : t + K]``.
    actions : numpy.ndarray of float32, shape (n, T, A)
    collisions : numpy.ndarray of int, shape (n,)
    min_ttc : numpy.ndarray of float, shape (n,)
        Smallest ``info["ttc"]`` over the clip (s).
    frame_stack : int
        ``K``.
    """

    ids: list[str]
    frames: np.ndarray
    actions: np.ndarray
    collisions: np.ndarray
    min_ttc: np.ndarray
    frame_stack: int = 3

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def steps(self) -> int:
        return self.actions.shape[1]

    def observations(self, idx) -> np.ndarray:
        """Observations of clips ``idx``: uint8 ``(n, T, K, H, W)``."""
        frames = self.frames[idx]
        k = self.frame_stack
        windows = np.lib.stride_tricks.sliding_window_view(frames, k, axis=1)  # (n, T, H, W, K)
        return np.moveaxis(windows, -1, 2)

    def index(self) -> dict[str, int]:
        return {c: i for i, c in enumerate(self.ids)}

    def save(self, folder: str | Path) -> Path:
        """Write ``clips.tsv``, ``frames.npy`` and ``actions.npy`` to a new ``folder``."""
        folder = Path(folder)
        if folder.exists():
            raise FileExistsError(f"{folder} exists: choose a new folder for the clips")
        with atomic_dir(folder) as tmp:
            np.save(tmp / "frames.npy", self.frames)
            np.save(tmp / "actions.npy", self.actions)
            table = pd.DataFrame(
                {"clip": self.ids, "collisions": self.collisions, "min_ttc_s": self.min_ttc}
            )
            table.to_csv(tmp / "clips.tsv", sep="\t", index=False, float_format="%.4f")
            (tmp / "frame_stack.txt").write_text(f"{self.frame_stack}\n")
        return folder

    @classmethod
    def load(cls, folder: str | Path) -> ClipSet:
        folder = Path(folder)
        table_path = folder / "clips.tsv"
        if not table_path.exists():
            raise PreferenceError(table_path, "missing: pass a folder written by ClipSet.save")
        for name in ("frames.npy", "actions.npy", "frame_stack.txt"):
            if not (folder / name).is_file():
                raise PreferenceError(folder / name, "missing: the clip set is incomplete")
        table = pd.read_csv(table_path, sep="\t", dtype={"clip": str})
        frames = np.load(folder / "frames.npy", allow_pickle=False)
        actions = np.load(folder / "actions.npy", allow_pickle=False)
        k = int((folder / "frame_stack.txt").read_text().strip())
        if not (len(table) == len(frames) == len(actions)):
            raise PreferenceError(
                folder, "clips.tsv, frames.npy and actions.npy disagree in length"
            )
        return cls(
            list(table["clip"]), frames, actions, table["collisions"].to_numpy(int),
            table["min_ttc_s"].to_numpy(float), k,
        )  # fmt: skip


def _idm_action(info: dict, time_gap_s: float, p: DriveParams) -> float:
    """Car following (IDM) on the gap and speeds in ``info``, as a pedal command."""
    v, gap, dv = info["speed"], max(info["gap_m"], 0.1), info["speed"] - info["lead_speed"]
    free = 1 - (v / p.desired_speed_mps) ** 4
    brake_term = v * dv / (2 * math.sqrt(p.max_accel_mps2 * p.comfort_decel_mps2))
    s_star = p.min_gap_m + max(0.0, v * time_gap_s + brake_term)
    accel = p.max_accel_mps2 * (free - (s_star / gap) ** 2)
    return float(action_from_accel(max(accel, -p.max_decel_mps2), p))


def collect_clips(
    env,
    n_clips: int,
    seed: int,
    *,
    clip_steps: int = CLIP_STEPS,
    per_episode: int = 3,
    params: DriveParams = DriveParams(),  # noqa: B008 - frozen dataclass
    progress: bool = False,
) -> ClipSet:
    """Roll out scripted behaviour policies in ``env`` (a gymnasium env) and cut clips.

    Each episode draws a policy: with probability 0.5 car following (IDM) with a time gap in
    [0, 2.5] s and a reaction delay of 0-1.5 s, else a constant pedal in [0, 1]. An episode's
    clips start at steps 0, T, 2T, ...; a collision ends the episode and its last clip is the T
    steps before it. At most ``per_episode`` clips are kept from an episode (drawn, the
    collision clip always kept), so that long safe episodes do not crowd out the short ones
    that end in a collision. Episodes shorter than T steps give none.
    """
    rng = np.random.default_rng(seed)
    frames, actions, collisions, min_ttc, ids = [], [], [], [], []
    episode = 0
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_clips, desc="collecting clips", unit="clip")
    while len(ids) < n_clips:
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        k = obs.shape[0]
        ep_frames, ep_actions, ep_crash, ep_ttc = list(obs), [], [], []
        careful = rng.random() < 0.5
        time_gap, delay = float(rng.uniform(0.0, 2.5)), int(rng.integers(0, 16))
        constant = float(rng.uniform(0.0, 1.0))
        infos = [info]
        done = False
        while not done:
            if careful:
                seen = infos[max(0, len(infos) - 1 - delay)]
                a = _idm_action(seen, time_gap, params) if "gap_m" in seen else 0.0
            else:
                a = constant
            obs, _, terminated, truncated, info = env.step(np.array([a], dtype=np.float32))
            done = terminated or truncated
            ep_frames.append(obs[-1])
            ep_actions.append([a])
            ep_crash.append(bool(info.get("crashed", False)))
            ep_ttc.append(float(info.get("ttc", np.inf)))
            infos.append(info)
        n = len(ep_actions)
        starts = list(range(0, n - clip_steps + 1, clip_steps))
        crash_clip = None
        if ep_crash and ep_crash[-1] and n >= clip_steps:
            crash_clip = n - clip_steps
            starts = [st for st in starts if st != crash_clip]
        starts = list(rng.permutation(starts)[: per_episode - (crash_clip is not None)])
        starts = sorted(int(st) for st in starts + ([crash_clip] if crash_clip is not None else []))
        ep_frames = np.asarray(ep_frames)
        for s in starts:
            if len(ids) >= n_clips:
                break
            frames.append(ep_frames[s : s + clip_steps + k - 1])
            actions.append(ep_actions[s : s + clip_steps])
            collisions.append(int(np.sum(ep_crash[s : s + clip_steps])))
            min_ttc.append(float(np.min(ep_ttc[s : s + clip_steps])))
            ids.append(f"ep{episode:04d}-t{s:04d}")
            if bar is not None:
                bar.update(1)
        episode += 1
    if bar is not None:
        bar.close()
    return ClipSet(
        ids, np.stack(frames), np.asarray(actions, dtype=np.float32), np.array(collisions),
        np.array(min_ttc), k,
    )  # fmt: skip


# -- preferences ---------------------------------------------------------------------------------


def safer(clips: ClipSet, left: np.ndarray, right: np.ndarray, ttc_margin_s: float) -> np.ndarray:
    """The true preference: ``left``, ``right`` or ``cannot_tell`` for each pair of indices."""
    cl, cr = clips.collisions[left], clips.collisions[right]
    tl, tr = clips.min_ttc[left], clips.min_ttc[right]
    out = np.where(tl > tr, "left", "right").astype(object)
    out[np.abs(tl - tr) < ttc_margin_s] = "cannot_tell"
    out[cl < cr] = "left"
    out[cl > cr] = "right"
    return out.astype(str)


@dataclass
class SimulatedAnnotator:
    """Prefers the safer clip (fewer collisions, then larger smallest TTC), with errors.

    Parameters
    ----------
    error_rate : float
        Probability that a decided answer is flipped (cannot-tell answers are kept).
    ttc_margin_s : float
        With equal collisions, smallest TTCs closer than this are "cannot tell" (s).
    seed : int
        Seeds the errors.
    """

    error_rate: float = 0.1
    ttc_margin_s: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.error_rate <= 0.5:
            raise ValueError(f"error_rate must be in [0, 0.5], got {self.error_rate}")

    def __call__(self, clips: ClipSet, left: np.ndarray, right: np.ndarray) -> np.ndarray:
        rng = np.random.default_rng(self.seed)
        truth = safer(clips, left, right, self.ttc_margin_s)
        flip = (rng.random(len(truth)) < self.error_rate) & (truth != "cannot_tell")
        out = truth.copy()
        out[flip & (truth == "left")] = "right"
        out[flip & (truth == "right")] = "left"
        return out

    def annotate(self, clips: ClipSet, n_pairs: int) -> pd.DataFrame:
        """``n_pairs`` random pairs of different clips, annotated: ``left, right, choice``."""
        rng = np.random.default_rng([self.seed, 1])
        left = rng.integers(0, len(clips), n_pairs)
        right = (left + rng.integers(1, len(clips), n_pairs)) % len(clips)
        ids = np.asarray(clips.ids)
        return pd.DataFrame(
            {"left": ids[left], "right": ids[right], "choice": self(clips, left, right)}
        )


def read_preferences(path: str | Path, clip_ids) -> pd.DataFrame:
    """Read ``left,right,choice`` rows (clip ids; ``left``/``right``/``cannot-tell``).

    Raises :class:`PreferenceError` (one line naming the file, the row and the fix) for a
    missing column, an unknown clip id, a clip against itself or an unknown choice.
    """
    path = Path(path)
    if not path.is_file():
        raise PreferenceError(path, "not found: pass the CSV of preferences (left,right,choice)")
    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PreferenceError(
            path, f"is not a CSV ({first}): write left,right,choice rows"
        ) from None
    table.columns = [str(c).strip().lower() for c in table.columns]
    missing = [c for c in ("left", "right", "choice") if c not in table.columns]
    if missing:
        raise PreferenceError(
            path, f"has no {', '.join(missing)} column: the header must be left,right,choice"
        )
    if table.empty:
        raise PreferenceError(path, "holds no preference: add left,right,choice rows")
    known = set(clip_ids)
    choices = []
    for i, row in enumerate(table.itertuples(index=False), start=2):
        left, right = str(row.left).strip(), str(row.right).strip()
        for side, clip in (("left", left), ("right", right)):
            if clip not in known:
                raise PreferenceError(
                    path, f"line {i}: {side} clip {clip!r} is not in the clip set: use its ids"
                )
        if left == right:
            raise PreferenceError(path, f"line {i}: clip {left!r} against itself: remove the row")
        choice = CHOICE_ALIASES.get(str(row.choice).strip().lower())
        if choice is None:
            raise PreferenceError(
                path,
                f"line {i}: choice {row.choice!r} is not left, right or cannot-tell: fix the row",
            )
        choices.append(choice)
    return pd.DataFrame(
        {"left": table["left"].str.strip(), "right": table["right"].str.strip(), "choice": choices}
    )


# -- the reward model ----------------------------------------------------------------------------


class PreferenceRewardNet(nn.Module):
    """A per-step reward from the observation's frame stack (uint8 ``(N, K, H, W)``).

    A 3x4 average pooling (to 15x20), two convolutions, pooling to 2x4 cells and a linear
    layer (~0.05 ms per stack forward and backward on one core); the output is
    standardised with ``mean`` / ``std`` (buffers set after training on the training clips).
    """

    def __init__(self, frame_stack: int = 3, width: int = 8) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.AvgPool2d((3, 4)),  # 45x80 -> 15x20: cheap, and the vehicles stay visible
            nn.Conv2d(frame_stack, width, 3), nn.ReLU(),
            nn.Conv2d(width, width, 3, stride=2), nn.ReLU(),
            nn.AdaptiveAvgPool2d((2, 4)), nn.Flatten(), nn.Linear(width * 8, 1),
        )  # fmt: skip
        self.register_buffer("mean", th.zeros(()))
        self.register_buffer("std", th.ones(()))

    def raw(self, obs: th.Tensor) -> th.Tensor:
        return self.net(obs.float() / 255.0).squeeze(-1)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return (self.raw(obs) - self.mean) / self.std


def _pairs(table: pd.DataFrame, clips: ClipSet) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    index = clips.index()
    left = table["left"].map(index).to_numpy()
    right = table["right"].map(index).to_numpy()
    target = table["choice"].map(TARGETS).to_numpy(dtype=np.float32)
    return left, right, target


def _clip_returns(net: PreferenceRewardNet, clips: ClipSet, idx: np.ndarray) -> th.Tensor:
    obs = clips.observations(idx)  # (n, T, K, H, W)
    n, t = obs.shape[:2]
    flat = th.as_tensor(np.ascontiguousarray(obs.reshape(n * t, *obs.shape[2:])))
    return net.raw(flat).reshape(n, t).sum(dim=1)


def train_preference_model(
    clips: ClipSet,
    preferences: pd.DataFrame,
    *,
    epochs: int = 40,
    learning_rate: float = 1e-3,
    batch_pairs: int = 64,
    seed: int = 0,
    progress: bool = False,
) -> tuple[PreferenceRewardNet, dict]:
    """Fit a :class:`PreferenceRewardNet` with the Bradley-Terry loss; return it and a history.

    ``preferences``: ``left``, ``right`` (clip ids) and ``choice`` columns.
    """
    th.set_num_threads(1)
    th.manual_seed(seed)
    rng = np.random.default_rng(seed)
    left, right, target = _pairs(preferences, clips)
    if len(left) == 0:
        raise ValueError("no preferences to train on")
    net = PreferenceRewardNet(clips.frame_stack)
    optimiser = th.optim.Adam(net.parameters(), lr=learning_rate)
    history = []
    it = range(epochs)
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="preference model", unit="epoch")
    for _ in it:
        order = rng.permutation(len(left))
        losses = []
        for start in range(0, len(order), batch_pairs):
            b = order[start : start + batch_pairs]
            used, inverse = np.unique(np.r_[left[b], right[b]], return_inverse=True)
            returns = _clip_returns(net, clips, used)
            r_left, r_right = returns[inverse[: len(b)]], returns[inverse[len(b) :]]
            loss = F.binary_cross_entropy_with_logits(r_left - r_right, th.as_tensor(target[b]))
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(float(loss.detach()))
        history.append(float(np.mean(losses)))
    # standardise the per-step output over the training clips' steps
    used = np.unique(np.r_[left, right])
    with th.no_grad():
        steps = th.cat(
            [_step_rewards(net, clips, used[i : i + 32]) for i in range(0, len(used), 32)]
        )
        net.mean.fill_(float(steps.mean()))
        net.std.fill_(float(steps.std().clamp_min(1e-6)))
    net.eval()
    return net, {"loss": history, "n_pairs": len(left), "n_clips": len(used)}


def _step_rewards(net: PreferenceRewardNet, clips: ClipSet, idx: np.ndarray) -> th.Tensor:
    obs = clips.observations(idx)
    flat = th.as_tensor(np.ascontiguousarray(obs.reshape(-1, *obs.shape[2:])))
    return net.raw(flat)


def preference_accuracy(
    net: PreferenceRewardNet, clips: ClipSet, left: np.ndarray, right: np.ndarray, truth
) -> float:
    """Share of decided pairs (``truth`` left/right) where the model's clip returns agree."""
    truth = np.asarray(truth)
    decided = truth != "cannot_tell"
    with th.no_grad():
        ret = _clip_returns(net, clips, np.arange(len(clips))).numpy()
    predicted = np.where(ret[left] > ret[right], "left", "right")
    return float(np.mean(predicted[decided] == truth[decided]))


class PreferenceReward:
    """The trained model as a reward: a batch of observations ``(N, K, H, W)`` to ``(N,)``."""

    def __init__(self, net: PreferenceRewardNet, device: str = "cpu") -> None:
        self.net = net.to(device).eval()
        self.device = device

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            return self.net(th.as_tensor(np.asarray(obs), device=self.device)).cpu().numpy()

    def save(self, path: str | Path) -> None:
        th.save(self.net.state_dict(), path)

    @classmethod
    def load(cls, path: str | Path, frame_stack: int = 3) -> PreferenceReward:
        net = PreferenceRewardNet(frame_stack)
        net.load_state_dict(th.load(path, weights_only=True, map_location="cpu"))
        return cls(net)


class PreferenceRewardWrapper(VecEnvWrapper):
    """``r = r_env + weight * r_pref(next observation)``, one batch per vectorised step."""

    def __init__(self, venv: VecEnv, reward: PreferenceReward, weight: float = 1.0) -> None:
        super().__init__(venv)
        self.reward, self.weight = reward, float(weight)

    def reset(self):
        return self.venv.reset()

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        after = np.array(obs, copy=True)
        for i, done in enumerate(dones):  # the episode's last observation, not the reset one
            if done and "terminal_observation" in infos[i]:
                after[i] = infos[i]["terminal_observation"]
        r_pref = self.reward(after)
        rewards = rewards + self.weight * r_pref.astype(rewards.dtype)
        for i, info in enumerate(infos):
            info.setdefault("reward_terms", {})["pref"] = float(r_pref[i])
            info.setdefault("rewards", {})["pref"] = self.weight * float(r_pref[i])
        return obs, rewards, dones, infos


def build_rlhf(env, config: dict, seed: int, **context):
    """TD3 on the environment reward plus a preference reward model learned before training.

    Clips come from ``context["clips"]`` (a :class:`ClipSet`) or are collected in
    ``context["clip_env"]`` (default: ``env`` itself when it is a gymnasium env, or the first
    env of a ``DummyVecEnv``); preferences from ``context["preferences"]`` (a CSV path or a
    table) or the :class:`SimulatedAnnotator` (``error_rate``, ``ttc_margin_s``, seeded).
    The model is ``model.preference_reward``, its training history ``model.rlhf_history``.
    """
    options = {**RLHF_DEFAULTS, **dict(config.get("rlhf", {}))}
    clips = context.get("clips")
    if clips is None:
        clip_env = context.get("clip_env")
        if clip_env is None:
            if isinstance(env, DummyVecEnv):
                clip_env = env.envs[0]
            elif isinstance(env, VecEnv):
                raise ValueError("pass clip_env= (a gymnasium env) to collect clips for RLHF")
            else:
                clip_env = env
        clips = collect_clips(
            clip_env, int(options["n_clips"]), seed, clip_steps=int(options["clip_steps"]),
            progress=bool(context.get("progress", False)),
        )  # fmt: skip
    prefs = context.get("preferences")
    if prefs is None:
        annotator = SimulatedAnnotator(options["error_rate"], options["ttc_margin_s"], seed)
        prefs = annotator.annotate(clips, int(options["n_pairs"]))
    elif not isinstance(prefs, pd.DataFrame):
        prefs = read_preferences(prefs, clips.ids)
    net, history = train_preference_model(
        clips, prefs, epochs=int(options["epochs"]), learning_rate=float(options["learning_rate"]),
        seed=seed, progress=bool(context.get("progress", False)),
    )  # fmt: skip
    reward = PreferenceReward(net)
    venv = env if isinstance(env, VecEnv) else DummyVecEnv([lambda: Monitor(env)])
    venv = PreferenceRewardWrapper(venv, reward, float(options["weight"]))
    model = make_td3(venv, config, seed, context.get("td3_class"))
    model.preference_reward = reward
    model.rlhf_history = {**history, "clips": len(clips)}
    return model
