"""One run of the grid: its spec and configuration (:class:`RunSpec`), its untrained model
(:func:`build_run`), the training episodes' log (:class:`_EpisodeLog`) and :func:`run_one`,
which trains, evaluates and writes ``OUT/runs/<scenario>-<method>-seed<k>/`` (the state
track's: ``<scenario>-state-<method>-seed<k>``, :func:`run_name`) atomically."""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cogdata import io
from cogdata.provenance import provenance
from cogdata.safety import PROVENANCE, make_temp_dir, remove_stale, temp_prefix

from ..checkpoint import POLICY_FILES, save_policy
from ..metrics import episode_table, summarize
from ..presets import Preset
from .methods import METHODS, _td3_kwargs
from .rollouts import _add_terms, evaluate
from .scenarios import DEMO_TASKS, ROUTE_LENGTH_SCENARIOS, SCENARIOS

TOOL = "cogreward bench-rl"
#: The tool a run's own ``runs/<name>/provenance.json`` names.
RUN_TOOL = f"{TOOL} (run)"
#: The files :func:`run_one` writes into a run folder; anything else there is someone else's.
RUN_FILES = frozenset({"config.json", "episodes.csv", "episodes_step0.csv", "curve.csv",
                       "attention.npz", "summary.json", *POLICY_FILES, PROVENANCE})  # fmt: skip


@dataclass(frozen=True)
class RunSpec:
    """One cell of the grid; :meth:`config` is everything its result depends on."""

    scenario: str
    method: str
    seed: int
    preset: Preset
    reward_model: str | None = None
    reward_model_sha256: str | None = None
    dataset: str | None = None
    beta: float = -1.0
    #: ``"image"`` (frames, the attention CNN) or ``"state"`` (the state vector):
    #: :data:`~rl_demo.presets.TRACKS`. ``preset`` becomes the run's: the track's, then the
    #: scenario's (:meth:`Preset.for_run`).
    track: str = "image"
    #: Where the policy and r_cog run: ``"cpu"``, ``"cuda"`` (checked by the grid,
    #: :func:`~rl_demo.checkpoint.check_device`).
    device: str = "cpu"
    #: RLHF: a saved clip set (``ClipSet.save``) to start from instead of scripted clips, and
    #: people's answers about it (a CSV, in place of the simulated annotator), with the
    #: checksum of both (:func:`model_checksum` of the folder, then the CSV's SHA-256).
    rlhf_clips: str | None = None
    rlhf_preferences: str | None = None
    rlhf_sha256: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "preset", self.preset.for_run(self.track, self.scenario))

    @property
    def name(self) -> str:
        return run_name(self.scenario, self.method, self.seed, self.track)

    def config(self) -> dict:
        method = METHODS[self.method]
        return {
            "scenario": self.scenario,
            "env_id": SCENARIOS[self.scenario],
            "method": self.method,
            "seed": self.seed,
            "track": self.track,
            "device": self.device,
            # the grid's default methods are not a property of one run (nor in its config);
            # the scenario's overrides are applied (Preset.for_run), so none are left to record
            "preset": {k: v for k, v in asdict(self.preset).items()
                       if k not in ("methods", "scenario_overrides")},  # fmt: skip
            "policy": TRACK_POLICY_NAMES[self.track],
            "beta": self.beta if method.uses_cog else 0.0,
            "reward_model": self.reward_model if method.uses_cog else None,
            "reward_model_sha256": self.reward_model_sha256 if method.uses_cog else None,
            "dataset": self.dataset if method.needs_dataset else None,
            "demo_task": DEMO_TASKS[self.scenario] if method.needs_dataset else None,
            "env": env_configs(self.scenario, self.preset, self.track,
                               needs_frames(self.method)),  # fmt: skip
            **{k: getattr(self, k) if self.method == "rlhf" else None
               for k in ("rlhf_clips", "rlhf_preferences", "rlhf_sha256")},
        }  # fmt: skip


#: The policy class of each track, by name (``config.json``'s ``policy``).
TRACK_POLICY_NAMES = {"image": "TTCTD3Policy", "state": "StateTD3Policy"}
#: Each track's environment observation (the envs' ``observation`` option).
TRACK_OBSERVATIONS = {"image": "frames", "state": "state"}


def run_name(scenario: str, method: str, seed: int, track: str = "image") -> str:
    """A run's folder name: ``<scenario>-<method>-seed<k>`` on the image track,
    ``<scenario>-state-<method>-seed<k>`` on the state track (both tracks share one ``OUT``)."""
    middle = "" if track == "image" else f"{track}-"
    return f"{scenario}-{middle}{method}-seed{int(seed)}"


def train_env_kwargs(
    scenario: str, preset: Preset, track: str = "image", frames: bool = True
) -> dict:
    """``gym.make`` keywords of a run's training env: the training map, the track's
    observation, and the preset's route length where the scenario has one. On the state
    track ``frames`` says whether the frame stack is rendered into ``info["frames"]`` (the
    methods that score frames: r_cog, RLHF; :func:`needs_frames`)."""
    kwargs = {"map": "train", "observation": TRACK_OBSERVATIONS[track]}
    if track != "image":
        kwargs["state_frames"] = bool(frames)
    if preset.route_length_m is not None and scenario in ROUTE_LENGTH_SCENARIOS:
        kwargs["route_length_m"] = preset.route_length_m
    return kwargs


def eval_env_kwargs(track: str = "image") -> dict:
    """``gym.make`` keywords of a run's evaluation env: the evaluation map, the track's
    observation (the scenario's default route); the state track's evaluation renders no
    frames (it saves no attention map and scores no r_cog)."""
    kwargs = {"map": "eval", "observation": TRACK_OBSERVATIONS[track]}
    if track != "image":
        kwargs["state_frames"] = False
    return kwargs


def needs_frames(method: str) -> bool:
    """Whether a method's training reads frames on the state track (r_cog, RLHF's clips)."""
    m = METHODS[method]
    return bool(m.uses_cog or m.needs_frames)


def env_configs(scenario: str, preset: Preset, track: str = "image", frames: bool = True) -> dict:
    """Every field of the training and the evaluation env's configuration (the reward weights
    and the scenario's own reward terms included), as in each env's ``config``."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    import rl_demo.envs  # noqa: F401  (registers the environments)

    config_class = load_env_creator(gym.spec(SCENARIOS[scenario]).entry_point).config_class
    return {
        "train": asdict(config_class(**train_env_kwargs(scenario, preset, track, frames))),
        "eval": asdict(config_class(**eval_env_kwargs(track))),
    }


def model_checksum(folder: str | Path) -> str:
    """SHA-256 over a reward-model folder's files (names and contents, sorted)."""
    import hashlib

    digest = hashlib.sha256()
    for path in sorted(p for p in Path(folder).iterdir() if p.is_file()):
        digest.update(path.name.encode() + b"\0" + io.sha256sum(path).encode() + b"\n")
    return digest.hexdigest()


def _make_vec_env(env_id: str, n_envs: int, seed: int, **env_kwargs):
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    import rl_demo.envs  # noqa: F401

    venv = DummyVecEnv([lambda: gym.make(env_id, **env_kwargs) for _ in range(n_envs)])
    venv.seed(seed)
    return venv


#: The columns of ``curve.csv`` before the reward terms (``r_<term>``, sums over the episode).
CURVE_COLUMNS = ("timestep", "return", "length", "crashed", "route_completion")
#: Per-episode columns a method may add (``model.episode_extra(i)``): PHIL's guided steps.
EXTRA_CURVE_COLUMNS = ("guided_steps", "guided_episode")


def _term_columns(rows: Sequence[dict]) -> list[str]:
    """The ``r_<term>`` columns found in ``rows``, in the order they first appear."""
    return list(dict.fromkeys(k for row in rows for k in row if k.startswith("r_")))


class _EpisodeLog:
    """Training episodes seen by an SB3 callback: return, collision, completion, length and the
    sum of every weighted reward term (``r_<term>``: the env's, ``cog`` of "ours", ``pref`` of
    RLHF: whatever the training env's ``info["rewards"]`` holds; they add up to the return)."""

    def __init__(self, n_envs: int, total: int, progress: bool, desc: str) -> None:
        from stable_baselines3.common.callbacks import BaseCallback
        from tqdm.auto import tqdm

        self.rows: list[dict] = []
        #: perf_counter() when the first gradient step was due (``learning_starts`` reached)
        self.t_learning_starts: float | None = None
        log = self
        returns, lengths = np.zeros(n_envs), np.zeros(n_envs, dtype=int)
        sums: list[dict[str, float]] = [{} for _ in range(n_envs)]
        bar = tqdm(total=total, desc=desc, unit="step", disable=not progress, leave=False)
        rows = self.rows

        class Callback(BaseCallback):
            def _on_step(self) -> bool:
                rewards, dones, infos = (self.locals[k] for k in ("rewards", "dones", "infos"))
                model = getattr(self, "model", None)  # None: driven by hand (tests)
                starts = getattr(model, "learning_starts", 0)
                if log.t_learning_starts is None and self.num_timesteps >= starts:
                    log.t_learning_starts = time.perf_counter()
                returns[:] += rewards
                lengths[:] += 1
                for i, done in enumerate(dones):
                    _add_terms(sums[i], infos[i])
                    if done:
                        info = infos[i]
                        rows.append({
                            "timestep": int(self.num_timesteps),
                            "return": float(returns[i]),
                            "length": int(lengths[i]),
                            "crashed": bool(info.get("crashed", False)),
                            "route_completion": float(info.get("route_completion", np.nan)),
                            **{f"r_{k}": v for k, v in sums[i].items()},
                            # a method's own per-episode counts (PHIL: guided steps)
                            **(model.episode_extra(i) if hasattr(model, "episode_extra")
                               else {}),
                        })  # fmt: skip
                        returns[i], lengths[i], sums[i] = 0.0, 0, {}
                bar.update(len(dones))
                return True

            def _on_training_end(self) -> None:
                bar.close()

        self.callback = Callback()


def build_run(spec: RunSpec):
    """A run's untrained model on its training env, as :func:`run_one` trains it (also for the
    benches): the training map (with the preset's route length where the scenario has one),
    ``beta * r_cog`` added by :class:`~rl_demo.cog.CognitiveRewardVecEnv` for the methods that
    use it, and the method's builder with the shared network, ``CogTD3``, the preset's TD3
    arguments and per-method options, and the scenario's demonstration task.

    Returns the model and the r_cog wrapper (None for methods without r_cog).
    """
    from ..algos.td3 import CogTD3
    from ..cog import CognitiveRewardVecEnv
    from ..policy import TRACK_POLICIES

    config = spec.config()
    preset, method = spec.preset, METHODS[spec.method]
    train_kwargs = train_env_kwargs(spec.scenario, preset, spec.track, needs_frames(spec.method))
    venv = _make_vec_env(config["env_id"], preset.n_envs, spec.seed, **train_kwargs)
    wrapper = None
    if method.uses_cog:
        from rewardmodel import CognitiveReward

        reward = CognitiveReward.load(spec.reward_model, device=spec.device)
        venv = wrapper = CognitiveRewardVecEnv(venv, reward, beta=spec.beta)
    # Every method gets the same network and TD3 class (the builders of rl_demo.algos take
    # them as config["policy"] and context["td3_class"]) and SB3-ready TD3 arguments.
    context = {"td3_class": CogTD3, **({"dataset": spec.dataset} if spec.dataset else {})}
    if spec.method == "rlhf" and spec.rlhf_clips:
        from ..algos.rlhf import ClipSet

        context["clips"] = ClipSet.load(spec.rlhf_clips)
        if spec.rlhf_preferences:
            context["preferences"] = spec.rlhf_preferences
    td3 = {**_td3_kwargs({"td3": preset.td3}), "device": spec.device}
    build_config = {"policy": TRACK_POLICIES[spec.track], "td3": td3}
    build_config.update({k: dict(v) for k, v in preset.method_options.items()})
    if config["demo_task"]:
        build_config["demos"] = {**build_config.get("demos", {}), "task": config["demo_task"],
                                 "observation": TRACK_OBSERVATIONS[spec.track]}  # fmt: skip
    return method.builder()(venv, build_config, spec.seed, **context), wrapper


def run_one(spec: RunSpec, runs_dir: str | Path, progress: bool = False) -> dict:
    """Train, evaluate and write one run (atomically); returns its summary."""
    import torch
    from stable_baselines3.common.logger import Logger

    torch.set_num_threads(1)
    t0, cpu0 = time.perf_counter(), time.process_time()
    runs_dir = Path(runs_dir)
    config = spec.config()
    preset = spec.preset
    env_id = config["env_id"]
    model, wrapper = build_run(spec)
    # SB3's default logger (configure() with folder=None) makes an empty SB3-<time> folder in
    # the system's temp directory on every learn(); the run keeps its own episode log instead.
    model.set_logger(Logger(folder=None, output_formats=[]))
    log = _EpisodeLog(preset.n_envs, preset.total_timesteps, progress, spec.name)
    step0 = None  # a model asking for it (BC: the cloned actor) is scored before any TD3 step
    if getattr(model, "evaluate_at_step0", False):
        step0 = evaluate(model, env_id, preset.eval_episodes,
                         env_kwargs=eval_env_kwargs(spec.track))  # fmt: skip
    t_train = time.perf_counter()
    build_s = t_train - t0
    model.learn(preset.total_timesteps, callback=log.callback)
    t_eval = time.perf_counter()
    train_s = t_eval - t_train
    # The state track has no attention map: no frames kept, no attention.npz written.
    attention_at = preset.attention_frames if spec.track == "image" else ()
    episodes, (frames, maps), eval_terms = evaluate(
        model, env_id, preset.eval_episodes, attention_at=attention_at,
        env_kwargs=eval_env_kwargs(spec.track),
    )  # fmt: skip
    eval_s = time.perf_counter() - t_eval
    warmup_s = (log.t_learning_starts or t_eval) - t_train
    model.get_env().close()
    summary = {
        "scenario": spec.scenario, "method": spec.method, "seed": spec.seed,
        "track": spec.track,
        **summarize(episodes),
        "train_episodes": len(log.rows),
        "train_collision_rate": float(np.mean([r["crashed"] for r in log.rows]))
        if log.rows else None,
        "train_s": round(train_s, 2),
        # Phases of the wall time (for budgets: bench/bench_rl_budget.py): building the model
        # (BC's cloning, RLHF's clips and preferences, loading demonstrations), the steps
        # before learning_starts, the evaluation; cpu_s is the process's CPU time so far.
        "build_s": round(build_s, 2),
        "warmup_s": round(warmup_s, 2),
        "eval_s": round(eval_s, 2),
        "cpu_s": round(time.process_time() - cpu0, 2),
        "train_steps_per_s": round(preset.total_timesteps / train_s, 2),
        "r_cog_s": round(wrapper.cog_time_s, 3) if wrapper else 0.0,
        "r_cog_share": round(wrapper.cog_time_s / train_s, 4) if wrapper else 0.0,
    }  # fmt: skip
    if hasattr(model, "multiplier"):
        summary["lagrange_multiplier"] = model.multiplier
    # RLHF: preferences asked, rounds, the agent's clips, held-out accuracy after each fit
    summary.update(getattr(model, "rlhf_summary", {}))
    if step0 is not None:
        summary["step0"] = summarize(step0[0])
    summary.update(getattr(model, "summary_extra", dict)())  # e.g. PHIL's guidance counts

    remove_stale(runs_dir, temp_prefix(spec.name))
    tmp = make_temp_dir(runs_dir, spec.name)
    try:
        io.write_json(tmp / "config.json", config)
        table = episode_table(episodes)
        table = table.join(pd.DataFrame(eval_terms, index=table.index,
                                        columns=_term_columns(eval_terms)))  # fmt: skip
        io.write_text(tmp / "episodes.csv", table.to_csv(index=False))
        if step0 is not None:
            table0 = episode_table(step0[0])
            table0 = table0.join(pd.DataFrame(step0[2], index=table0.index,
                                              columns=_term_columns(step0[2])))  # fmt: skip
            io.write_text(tmp / "episodes_step0.csv", table0.to_csv(index=False))
        extra = [k for k in EXTRA_CURVE_COLUMNS if any(k in row for row in log.rows)]
        columns = [*CURVE_COLUMNS, *extra, *_term_columns(log.rows)]
        curve = pd.DataFrame(log.rows, columns=columns)
        io.write_text(tmp / "curve.csv", curve.to_csv(index=False))
        if spec.track == "image":
            with io.atomic_path(tmp / "attention.npz") as path:
                with open(path, "wb") as fh:
                    np.savez_compressed(fh, frames=frames, maps=maps,
                                        steps=np.asarray(preset.attention_frames))  # fmt: skip
        io.write_json(tmp / "summary.json", summary)
        # the trained policy (bench-rl-replay re-evaluates, renders and plots it)
        save_policy(model.policy, tmp, td3=preset.td3, track=spec.track)
        inputs = []
        if config["reward_model"]:
            inputs = sorted(p for p in Path(spec.reward_model).iterdir() if p.is_file())
        inputs += list(getattr(model, "input_files", []))  # the demonstrations' files
        record = provenance(tool=f"{TOOL} (run)", inputs=inputs, parameters=config,
                            seed=spec.seed, duration_s=time.perf_counter() - t0)  # fmt: skip
        io.write_json(tmp / "provenance.json", record)  # written last: the run is complete
        target = runs_dir / spec.name
        io.replace_dir(tmp, target, old_prefix=f"{temp_prefix(spec.name)}{os.getpid()}-old-")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return summary
