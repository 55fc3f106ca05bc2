"""RLHF's clips: :class:`ClipSet`, the scripted clip drivers (:func:`collect_clips`) and the
clips cut from the agent's own training transitions (:class:`RolloutRecorder`).

A clip is ``T`` consecutive steps of one episode (2 s at 10 Hz by default): the frame stacks
the steps were taken in, the actions, the collisions and the smallest ``info["ttc"]``. Frames
come from the observation on the image track and from ``info["frames"]`` on the state track
(:func:`frame_stack`): the annotator and people judge what they see, whatever the agent
observes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cogdata.errors import DatasetError
from cogdata.io import atomic_dir
from cogdata.layout import FRAME_RATE
from cogdata.scene import DriveParams

from ...demos import action_from_accel
from ...envs.scripted import gap_accepting_action

#: Steps per clip: 2 s at the frame rate.
CLIP_STEPS = int(round(2.0 * FRAME_RATE))


class PreferenceError(DatasetError):
    """A preferences CSV or a clip set that cannot be used (names the file and the fix)."""


def frame_stack(obs, info: dict | None) -> np.ndarray:
    """The uint8 frame stack ``(K, H, W)`` of one env's step: ``info["frames"]`` when the env
    gives it (the state track), else the observation itself (the image track)."""
    if info is not None and info.get("frames") is not None:
        return np.asarray(info["frames"])
    obs = np.asarray(obs)
    if obs.ndim != 3:
        raise ValueError(
            f"observations of shape {obs.shape} are not frame stacks and the env's info has no "
            "'frames': RLHF judges frames (give them in info['frames'] on every step and reset)"
        )
    return obs


@dataclass
class ClipSet:
    """Clips of ``T`` steps.

    Attributes
    ----------
    ids : list of str
        One id per clip: ``ep<episode>-t<step>`` for scripted clips, ``r<round>-e<env>-v<step>``
        for the agent's (round, env index, vectorised step of the clip's first step).
    frames : numpy.ndarray of uint8, shape (n, T + K - 1, H, W)
        The frames of each clip: step ``t`` was taken in the stack ``frames[:, t : t + K]``.
    actions : numpy.ndarray of float32, shape (n, T, A)
    collisions : numpy.ndarray of int, shape (n,)
    min_ttc : numpy.ndarray of float, shape (n,)
        Smallest ``info["ttc"]`` over the clip (s).
    frame_stack : int
        ``K``.
    env_id : str
        The environment the clips were cut in ("" when not known).
    """

    ids: list[str]
    frames: np.ndarray
    actions: np.ndarray
    collisions: np.ndarray
    min_ttc: np.ndarray
    frame_stack: int = 3
    env_id: str = ""

    def __len__(self) -> int:
        return len(self.ids)

    @property
    def steps(self) -> int:
        return self.actions.shape[1]

    def observations(self, idx) -> np.ndarray:
        """Frame stacks of clips ``idx``: uint8 ``(n, T, K, H, W)``."""
        frames = self.frames[idx]
        k = self.frame_stack
        windows = np.lib.stride_tricks.sliding_window_view(frames, k, axis=1)  # (n, T, H, W, K)
        return np.moveaxis(windows, -1, 2)

    def index(self) -> dict[str, int]:
        return {c: i for i, c in enumerate(self.ids)}

    def checksums(self) -> dict[str, str]:
        """``clip id -> SHA-256`` of the clip's frames (``frames[i]`` as uint8 bytes in C
        order): what an export's ``manifest.json`` and a preferences CSV record of each clip."""
        import hashlib

        frames = np.ascontiguousarray(self.frames, dtype=np.uint8)
        return {c: hashlib.sha256(frames[i].tobytes()).hexdigest() for i, c in enumerate(self.ids)}

    def subset(self, idx) -> ClipSet:
        idx = np.asarray(idx)
        return ClipSet([self.ids[i] for i in idx], self.frames[idx], self.actions[idx],
                       self.collisions[idx], self.min_ttc[idx], self.frame_stack,
                       self.env_id)  # fmt: skip

    def extend(self, other: ClipSet) -> ClipSet:
        """This set followed by ``other`` (same clip length and frame stack, new ids)."""
        if len(other) == 0:
            return self
        if other.frames.shape[1:] != self.frames.shape[1:] or other.frame_stack != self.frame_stack:
            raise ValueError(
                f"clips of shape {other.frames.shape[1:]} cannot join clips of shape "
                f"{self.frames.shape[1:]}: cut them with the same clip_steps"
            )
        clash = set(self.ids) & set(other.ids)
        if clash:
            raise ValueError(f"clip ids {sorted(clash)[:3]} are in both sets: ids must be unique")
        return ClipSet(
            self.ids + other.ids, np.concatenate([self.frames, other.frames]),
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.collisions, other.collisions]),
            np.concatenate([self.min_ttc, other.min_ttc]), self.frame_stack, self.env_id,
        )  # fmt: skip

    def save(self, folder: str | Path) -> Path:
        """Write ``clips.tsv`` (``clip, collisions, min_ttc_s``), ``frames.npy``,
        ``actions.npy``, ``frame_stack.txt`` and ``env_id.txt`` to a new ``folder``."""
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
            (tmp / "env_id.txt").write_text(f"{self.env_id}\n")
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
        env_file = folder / "env_id.txt"
        env_id = env_file.read_text().strip() if env_file.is_file() else ""
        if not (len(table) == len(frames) == len(actions)):
            raise PreferenceError(
                folder, "clips.tsv, frames.npy and actions.npy disagree in length"
            )
        return cls(
            list(table["clip"]), frames, actions, table["collisions"].to_numpy(int),
            table["min_ttc_s"].to_numpy(float), k, env_id,
        )  # fmt: skip


# -- scripted clips ------------------------------------------------------------------------------


def _idm_action(info: dict, time_gap_s: float, p: DriveParams) -> float:
    """Car following (IDM) on the gap and speeds in ``info``, as a pedal command."""
    v, gap, dv = info["speed"], max(info["gap_m"], 0.1), info["speed"] - info["lead_speed"]
    free = 1 - (v / p.desired_speed_mps) ** 4
    brake_term = v * dv / (2 * math.sqrt(p.max_accel_mps2 * p.comfort_decel_mps2))
    s_star = p.min_gap_m + max(0.0, v * time_gap_s + brake_term)
    accel = p.max_accel_mps2 * (free - (s_star / gap) ** 2)
    return float(action_from_accel(max(accel, -p.max_decel_mps2), p))


def careful_action(info: dict, caution: float, params: DriveParams) -> float:
    """The careful clip driver on what the scenario's ``info`` gives.

    Car following (``info["gap_m"]``: emergency braking) with time gap ``caution`` s, or gap
    acceptance (``info["oncoming"]``, ``conflict_s_m``, ``route_s_m``: the left turn,
    :func:`~rl_demo.envs.scripted.gap_accepting_action`) with margin ``caution - 1`` s.
    """
    if "gap_m" in info:
        return _idm_action(info, caution, params)
    if "oncoming" in info:
        return float(gap_accepting_action(info, margin_s=caution - 1.0, params=params)[0])
    raise ValueError(
        "the env's info has neither gap_m (car following) nor oncoming, conflict_s_m and "
        "route_s_m (the left turn): no careful clip driver"
    )


def _clip_starts(n: int, crashed_last: bool, clip_steps: int) -> tuple[list[int], int | None]:
    """Aligned clip starts 0, T, 2T, ... of an ``n``-step episode and its collision clip."""
    starts = list(range(0, n - clip_steps + 1, clip_steps))
    crash = n - clip_steps if crashed_last and n >= clip_steps else None
    return [s for s in starts if s != crash], crash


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

    Each episode draws a policy: with probability 0.5 the careful driver
    (:func:`careful_action`: car following with a time gap in [0, 2.5] s on braking, gap
    acceptance with a margin in [-1, 1.5] s on the left turn) with a reaction delay of 0-1.5 s,
    else a constant pedal in [0, 1]. An episode's clips start at steps 0, T, 2T, ...; a
    collision ends the episode and its last clip is the T steps before it. At most
    ``per_episode`` clips are kept from an episode (drawn, the collision clip always kept), so
    that long safe episodes do not crowd out the short ones that end in a collision. Episodes
    shorter than T steps give none.
    """
    rng = np.random.default_rng(seed)
    frames, actions, collisions, min_ttc, ids = [], [], [], [], []
    episode, k = 0, 0
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_clips, desc="collecting clips", unit="clip")
    while len(ids) < n_clips:
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        stack = frame_stack(obs, info)
        k = stack.shape[0]
        ep_frames, ep_actions, ep_crash, ep_ttc = list(stack), [], [], []
        careful = rng.random() < 0.5
        caution, delay = float(rng.uniform(0.0, 2.5)), int(rng.integers(0, 16))
        constant = float(rng.uniform(0.0, 1.0))
        infos = [info]
        done = False
        while not done:
            a = careful_action(infos[max(0, len(infos) - 1 - delay)], caution, params) \
                if careful else constant  # fmt: skip
            obs, _, terminated, truncated, info = env.step(np.array([a], dtype=np.float32))
            done = terminated or truncated
            ep_frames.append(frame_stack(obs, info)[-1])
            ep_actions.append([a])
            ep_crash.append(bool(info.get("crashed", False)))
            ep_ttc.append(float(info.get("ttc", np.inf)))
            infos.append(info)
        starts, crash_clip = _clip_starts(len(ep_actions), bool(ep_crash and ep_crash[-1]),
                                          clip_steps)  # fmt: skip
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
    spec = getattr(getattr(env, "unwrapped", env), "spec", None)
    return ClipSet(
        ids, np.stack(frames), np.asarray(actions, dtype=np.float32), np.array(collisions),
        np.array(min_ttc), k, getattr(spec, "id", "") or "",
    )  # fmt: skip


# -- the agent's clips ---------------------------------------------------------------------------


class _Episode:
    """One env's episode as the agent drove it: frames, actions, collisions, TTCs, steps."""

    def __init__(self, stack: np.ndarray) -> None:
        self.frames = list(stack)
        self.actions: list[np.ndarray] = []
        self.crashed: list[bool] = []
        self.ttc: list[float] = []
        self.vstep: list[int] = []  # vectorised step index of each step


class RolloutRecorder:
    """The agent's recent training transitions, per env, cut into clips on request.

    :class:`~rl_demo.algos.rlhf.model.PreferenceRewardWrapper` feeds it every vectorised
    step (:meth:`start` at a reset, :meth:`step` after each step). :meth:`cut` returns clips of
    ``clip_steps`` steps whose last step came after the previous cut: the aligned windows of
    each episode (steps 0, T, 2T, ... from its start) and, for an episode that ended in a
    collision, the T steps before it; ``n`` of them are drawn (seeded), collision clips first.
    """

    def __init__(self, n_envs: int, clip_steps: int = CLIP_STEPS) -> None:
        self.clip_steps = int(clip_steps)
        self.current: list[_Episode | None] = [None] * n_envs
        self.finished: list[tuple[int, _Episode]] = []
        self.vstep = 0  # vectorised steps recorded
        self.last_cut = 0

    def start(self, i: int, stack: np.ndarray) -> None:
        self.current[i] = _Episode(stack)

    def step(self, stacks, actions, crashed, ttc, dones, reset_stacks) -> None:
        """Record one vectorised step: the frame stack after it, per env (the terminal one for
        finished episodes) and, for those, the next episode's first stack."""
        for i, ep in enumerate(self.current):
            if ep is None:
                continue
            ep.frames.append(np.array(stacks[i][-1]))
            ep.actions.append(np.asarray(actions[i], dtype=np.float32).reshape(-1))
            ep.crashed.append(bool(crashed[i]))
            ep.ttc.append(float(ttc[i]))
            ep.vstep.append(self.vstep)
            if dones[i]:
                self.finished.append((i, ep))
                self.current[i] = _Episode(reset_stacks[i])
        self.vstep += 1

    def cut(self, n: int, rng: np.random.Generator, prefix: str) -> ClipSet | None:
        """Up to ``n`` new clips (ids ``<prefix>-e<env>-v<step>``); None when there is none."""
        t = self.clip_steps
        crash_c, other_c = [], []
        episodes = self.finished + [(i, ep) for i, ep in enumerate(self.current) if ep]
        for i, ep in episodes:
            starts, crash = _clip_starts(len(ep.actions), bool(ep.crashed and ep.crashed[-1]), t)
            for s in starts + ([crash] if crash is not None else []):
                if ep.vstep[s + t - 1] >= self.last_cut:
                    (crash_c if s == crash else other_c).append((i, ep, s))
        self.finished = []
        self.last_cut = self.vstep
        chosen = [crash_c[j] for j in rng.permutation(len(crash_c))]
        chosen += [other_c[j] for j in rng.permutation(len(other_c))]
        chosen = chosen[:n]
        if not chosen:
            return None
        k = len(chosen[0][1].frames) - len(chosen[0][1].actions)
        return ClipSet(
            [f"{prefix}-e{i}-v{ep.vstep[s]:07d}" for i, ep, s in chosen],
            np.stack([np.asarray(ep.frames[s : s + t + k - 1]) for _, ep, s in chosen]),
            np.stack([np.asarray(ep.actions[s : s + t]) for _, ep, s in chosen]),
            np.array([int(np.sum(ep.crashed[s : s + t])) for _, ep, s in chosen]),
            np.array([float(np.min(ep.ttc[s : s + t])) for _, ep, s in chosen]), k,
        )  # fmt: skip
