"""``cogreward bench-rl``: the grid of (scenario, method, seed) runs and the study's Table 2.

Each run trains one method on a scenario's training map, evaluates it on the evaluation map
(:mod:`rl_demo.metrics`) and writes, into ``OUT/runs/<scenario>-<method>-seed<k>/``:
``config.json`` (everything the run depends on), ``episodes.csv`` (evaluation episodes with RC,
IP, DS), ``curve.csv`` (training episodes: return, collision, route completion), ``attention.npz``
(a few evaluation frames and their attention maps), ``summary.json`` and ``provenance.json``
(inputs with checksums, the reward model's included, parameters, package versions, seed).

A run is written into a temporary folder tagged with its process id and renamed when complete,
so a killed benchmark leaves no half run: rerunning it reuses the finished runs whose
``config.json`` equals the new one, removes the dead runs' leftovers and redoes the rest; a
finished run made with another configuration is refused (``--overwrite`` redoes it). The grid
runs through joblib (``--n-jobs``) or a Dask cluster (``--scheduler``). Then ``OUT/`` gets
``table2.csv`` and ``table2.md`` (mean +- std over seeds of RC, IP, DS per scenario and
method), ``references.csv`` and ``references.md`` (the scripted driver, full throttle and
standing still on the same evaluation episodes: the bounds to read Table 2 against),
``runs.csv``, ``curves.png``, ``attention.png`` and its ``provenance.json``.

Methods: a registry ``name -> Method`` (:data:`METHODS`). A builder is
``build(env, config, seed, **context) -> SB3 model`` with ``config = {"policy", "policy_kwargs",
"td3"}`` and ``context = {"td3_class", "dataset"}`` (the convention of
:mod:`rl_demo.algos._build`); methods of other modules (``bc``, ``phil``, ``rlhf``) are listed
by import path and are available when their module imports.
"""

from __future__ import annotations

import importlib
import json
import logging
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from cogdata import io
from cogdata.provenance import package_versions, provenance
from cogdata.safety import (
    OutputError,
    check_output,
    check_writable,
    make_temp_dir,
    output_lock,
    previous_tool,
    remove_stale,
    temp_prefix,
)

from .metrics import (
    Episode,
    episode_table,
    markdown_table,
    mean_std_table,
    reference_markdown,
    summarize,
)
from .presets import PRESETS, Preset

logger = logging.getLogger("rl_demo.bench")

TOOL = "cogreward bench-rl"

#: Scenarios: name -> Gymnasium id (available when registered by :mod:`rl_demo.envs`).
SCENARIOS: dict[str, str] = {
    "braking": "cogreward/EmergencyBraking-v0",
    "leftturn": "cogreward/LeftTurn-v0",
}

#: Scenarios whose training route length a preset may set (``route_length_m``); the left
#: turn's route is its intersection's geometry (approach, bend, exit).
ROUTE_LENGTH_SCENARIOS = ("braking",)

#: The dataset task whose active sessions are a scenario's human demonstrations (BC, PHIL).
#: The dataset's left-turn task is a road of bends without crossing traffic, not the
#: intersection of ``LeftTurn-v0``: the nearest human driving there is (docs/rl-benchmark.md).
DEMO_TASKS: dict[str, str] = {"braking": "emergencybraking", "leftturn": "leftturn"}


@dataclass(frozen=True)
class Method:
    """A benchmark method.

    Parameters
    ----------
    build : callable or str
        ``build(env, config, seed, **context) -> model``, or ``"module:function"`` imported
        when the method is used.
    uses_cog : bool
        Whether the training reward adds ``beta * r_cog`` (needs ``--reward-model``).
    needs_dataset : bool
        Whether the builder reads human demonstrations (needs ``--dataset``).
    description : str
        One line for ``--help`` and the docs.
    """

    build: Callable | str
    uses_cog: bool = False
    needs_dataset: bool = False
    description: str = ""

    def builder(self) -> Callable:
        if callable(self.build):
            return self.build
        module, name = self.build.split(":")
        return getattr(importlib.import_module(module), name)

    def available(self) -> bool:
        if callable(self.build):
            return True
        try:
            self.builder()
        except (ImportError, AttributeError):
            return False
        return True


def _td3_kwargs(config: dict) -> dict:
    """SB3 keyword arguments from a method's ``td3`` config (noise sigma -> action noise)."""
    from stable_baselines3.common.noise import NormalActionNoise

    kwargs = dict(config.get("td3", {}))
    sigma = kwargs.pop("action_noise_sigma", None)
    if sigma:
        kwargs["action_noise"] = NormalActionNoise(np.zeros(1), np.full(1, float(sigma)))
    return kwargs


def _policy(config: dict):
    from .policy import TTCTD3Policy

    policy = config.get("policy", TTCTD3Policy)
    return TTCTD3Policy if policy == "TTCTD3Policy" else policy


def build_td3(env, config: dict, seed: int, td3_class=None, **context):
    """TD3 with the attention policy and the TTC loss (``vanilla``; ``ours`` adds r_cog)."""
    import torch

    from .algos.td3 import CogTD3

    torch.set_num_threads(1)
    cls = td3_class or CogTD3
    kwargs = _td3_kwargs(config)
    if config.get("policy_kwargs"):
        kwargs["policy_kwargs"] = dict(config["policy_kwargs"])
    return cls(_policy(config), env, seed=seed, **kwargs)


def build_lagrangian(env, config: dict, seed: int, td3_class=None, **context):
    """TD3-Lagrangian: collision cost critic, learned multiplier in the actor's loss."""
    from .algos.lagrangian import TD3Lagrangian

    lag = dict(config.get("lagrangian", {}))
    cls = td3_class if td3_class is not None and issubclass(td3_class, TD3Lagrangian) else None
    model = build_td3(env, {**config, "td3": {**config.get("td3", {}), **lag}}, seed,
                      td3_class=cls or TD3Lagrangian)  # fmt: skip
    return model


#: The methods, in the order of Table 2.
METHODS: dict[str, Method] = {
    "vanilla": Method(build_td3, description="TD3 (attention policy + TTC head), env reward"),
    "ours": Method(build_td3, uses_cog=True, description="TD3 + beta * r_cog (reward model)"),
    "bc": Method(
        "rl_demo.algos.bc:build_bc",
        needs_dataset=True,
        description="actor initialised by behaviour cloning, then TD3",
    ),  # fmt: skip
    "phil": Method(
        "rl_demo.algos.phil:build_phil",
        needs_dataset=True,
        description="human demonstrations in a prioritised replay buffer",
    ),  # fmt: skip
    "rlhf": Method(
        "rl_demo.algos.rlhf:build_rlhf", description="Bradley-Terry reward from clip preferences"
    ),  # fmt: skip
    "lagrangian": Method(build_lagrangian, description="TD3-Lagrangian (collision cost)"),
}


def register_method(name: str, method: Method) -> None:
    """Add (or replace) a method of the registry."""
    METHODS[name] = method


def available_scenarios() -> list[str]:
    """Scenarios whose environment is registered."""
    import gymnasium as gym

    import rl_demo.envs  # noqa: F401  (registers the environments)

    return [name for name, env_id in SCENARIOS.items() if env_id in gym.registry]


def available_methods() -> list[str]:
    return [name for name, m in METHODS.items() if m.available()]


# -- one run ---------------------------------------------------------------------------------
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

    @property
    def name(self) -> str:
        return f"{self.scenario}-{self.method}-seed{self.seed}"

    def config(self) -> dict:
        method = METHODS[self.method]
        return {
            "scenario": self.scenario,
            "env_id": SCENARIOS[self.scenario],
            "method": self.method,
            "seed": self.seed,
            "preset": asdict(self.preset),
            "policy": "TTCTD3Policy",
            "beta": self.beta if method.uses_cog else 0.0,
            "reward_model": self.reward_model if method.uses_cog else None,
            "reward_model_sha256": self.reward_model_sha256 if method.uses_cog else None,
            "dataset": self.dataset if method.needs_dataset else None,
            "demo_task": DEMO_TASKS[self.scenario] if method.needs_dataset else None,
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


def _add_terms(sums: dict[str, float], info: dict) -> None:
    """Add a step's weighted reward terms (``info["rewards"]``) to an episode's sums."""
    for term, value in info.get("rewards", {}).items():
        sums[term] = sums.get(term, 0.0) + float(value)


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
                        })  # fmt: skip
                        returns[i], lengths[i], sums[i] = 0.0, 0, {}
                bar.update(len(dones))
                return True

            def _on_training_end(self) -> None:
                bar.close()

        self.callback = Callback()


def _rollout(env, seed: int, act: Callable, observe: Callable | None = None) -> tuple:
    """One episode of ``act(obs, info) -> action``; ``observe(step, obs)`` sees each observation.

    Returns its :class:`~rl_demo.metrics.Episode` and the sums of its weighted reward terms.
    """
    obs, info = env.reset(seed=seed)
    done, ep_return, length, collisions, sums = False, 0.0, 0, 0, {}
    while not done:
        if observe is not None:
            observe(length, obs)
        obs, reward, terminated, truncated, info = env.step(act(obs, info))
        ep_return += float(reward)
        length += 1
        collisions += int(bool(info.get("crashed", False)))
        _add_terms(sums, info)
        done = terminated or truncated
    success = info.get("success")
    success = None if success is None else bool(success)
    rc = float(info.get("route_completion", 0.0))
    return Episode(rc, collisions, success, length, ep_return), sums


def evaluate(model, env_id: str, episodes: int, *, seed0: int = 10_000, attention_at=()) -> tuple:
    """Deterministic episodes on the evaluation map; the attention maps of the first one.

    Returns the :class:`~rl_demo.metrics.Episode` list, ``(frames, maps)`` (may be empty) and
    per episode the sums of its weighted reward terms (``{"r_<term>": sum}``, the env's own:
    the evaluation env has no ``r_cog``).
    """
    import gymnasium as gym

    import rl_demo.envs  # noqa: F401

    def act(obs, info):
        return model.predict(obs[None], deterministic=True)[0][0]

    def observe(step, obs):
        if step in attention_at:
            frames.append(obs)

    env = gym.make(env_id, map="eval")
    out, frames, term_sums = [], [], []
    for k in range(episodes):
        episode, sums = _rollout(env, seed0 + k, act, observe if k == 0 else None)
        out.append(episode)
        term_sums.append({f"r_{t}": v for t, v in sums.items()})
    env.close()
    maps = np.zeros((0,))
    if frames and hasattr(model.policy, "attention_map"):
        maps = model.policy.attention_map(np.stack(frames))
    return out, (np.stack(frames) if frames else np.zeros((0,), np.uint8), maps), term_sums


def _constant_driver(action: float) -> Callable[[dict], np.ndarray]:
    def drive(info: dict) -> np.ndarray:
        return np.array([action], np.float32)

    return drive


def reference_drivers(scenario: str) -> dict[str, Callable[[dict], np.ndarray]]:
    """Drivers that read ``info``, not the frames, as bounds for Table 2: the scenario's
    scripted driver (ACC for braking, gap acceptance for the left turn; what a good policy
    can reach), constant full throttle and standing still (full brake)."""
    from .envs.scripted import acc_action, gap_accepting_action

    scripted = {"braking": ("scripted ACC", acc_action),
                "leftturn": ("scripted gap acceptance", gap_accepting_action)}  # fmt: skip
    drivers = {}
    if scenario in scripted:
        name, driver = scripted[scenario]
        drivers[name] = driver
    drivers["full throttle"] = _constant_driver(1.0)
    drivers["stand still"] = _constant_driver(-1.0)
    return drivers


def reference_table(
    scenarios: Sequence[str], episodes: int, *, seed0: int = 10_000
) -> pd.DataFrame:
    """RC, IP, DS and the collision rate of :func:`reference_drivers` on the evaluation
    episodes every run is scored on (the evaluation map, seeds ``seed0, seed0 + 1, ...``)."""
    import gymnasium as gym

    import rl_demo.envs  # noqa: F401

    rows = []
    for scenario in scenarios:
        env = gym.make(SCENARIOS[scenario], map="eval")
        for name, driver in reference_drivers(scenario).items():
            act = lambda obs, info, driver=driver: driver(info)  # noqa: E731
            eps = [_rollout(env, seed0 + k, act)[0] for k in range(episodes)]
            success = [e.success for e in eps if e.success is not None]
            rows.append({"scenario": scenario, "driver": name, **summarize(eps),
                         "success_rate": float(np.mean(success)) if success else None})  # fmt: skip
        env.close()
    return pd.DataFrame(rows)


def build_run(spec: RunSpec):
    """A run's untrained model on its training env, as :func:`run_one` trains it (also for the
    benches): the training map (with the preset's route length where the scenario has one),
    ``beta * r_cog`` added by :class:`~rl_demo.cog.CognitiveRewardVecEnv` for the methods that
    use it, and the method's builder with the shared network, ``CogTD3``, the preset's TD3
    arguments and per-method options, and the scenario's demonstration task.

    Returns the model and the r_cog wrapper (None for methods without r_cog).
    """
    from .algos.td3 import CogTD3
    from .cog import CognitiveRewardVecEnv
    from .policy import TTCTD3Policy

    config = spec.config()
    preset, method = spec.preset, METHODS[spec.method]
    train_kwargs = {"map": "train"}
    if preset.route_length_m is not None and spec.scenario in ROUTE_LENGTH_SCENARIOS:
        train_kwargs["route_length_m"] = preset.route_length_m
    venv = _make_vec_env(config["env_id"], preset.n_envs, spec.seed, **train_kwargs)
    wrapper = None
    if method.uses_cog:
        from rewardmodel import CognitiveReward

        reward = CognitiveReward.load(spec.reward_model, device="cpu")
        venv = wrapper = CognitiveRewardVecEnv(venv, reward, beta=spec.beta)
    # Every method gets the same network and TD3 class (the builders of rl_demo.algos take
    # them as config["policy"] and context["td3_class"]) and SB3-ready TD3 arguments.
    context = {"td3_class": CogTD3, **({"dataset": spec.dataset} if spec.dataset else {})}
    build_config = {"policy": TTCTD3Policy, "td3": _td3_kwargs({"td3": preset.td3})}
    build_config.update({k: dict(v) for k, v in preset.method_options.items()})
    if config["demo_task"]:
        build_config["demos"] = {**build_config.get("demos", {}), "task": config["demo_task"]}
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
    t_train = time.perf_counter()
    build_s = t_train - t0
    model.learn(preset.total_timesteps, callback=log.callback)
    t_eval = time.perf_counter()
    train_s = t_eval - t_train
    episodes, (frames, maps), eval_terms = evaluate(
        model, env_id, preset.eval_episodes, attention_at=preset.attention_frames
    )
    eval_s = time.perf_counter() - t_eval
    warmup_s = (log.t_learning_starts or t_eval) - t_train
    model.get_env().close()
    summary = {
        "scenario": spec.scenario, "method": spec.method, "seed": spec.seed,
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

    remove_stale(runs_dir, temp_prefix(spec.name))
    tmp = make_temp_dir(runs_dir, spec.name)
    try:
        io.write_json(tmp / "config.json", config)
        table = episode_table(episodes)
        table = table.join(pd.DataFrame(eval_terms, index=table.index,
                                        columns=_term_columns(eval_terms)))  # fmt: skip
        io.write_text(tmp / "episodes.csv", table.to_csv(index=False))
        curve = pd.DataFrame(log.rows, columns=[*CURVE_COLUMNS, *_term_columns(log.rows)])
        io.write_text(tmp / "curve.csv", curve.to_csv(index=False))
        with io.atomic_path(tmp / "attention.npz") as path:
            with open(path, "wb") as fh:
                np.savez_compressed(fh, frames=frames, maps=maps,
                                    steps=np.asarray(preset.attention_frames))  # fmt: skip
        io.write_json(tmp / "summary.json", summary)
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


def finished_run(run_dir: Path, config: dict, *, overwrite: bool) -> dict | None:
    """The summary of a finished run with this ``config``; None when it must be (re)done."""
    if not (run_dir / "provenance.json").is_file():
        return None
    try:
        old = json.loads((run_dir / "config.json").read_text())
        summary = json.loads((run_dir / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if json.loads(json.dumps(config)) == old:
        return summary
    if overwrite:
        return None
    raise OutputError(
        run_dir, "was made with another configuration (preset, reward model, ...): choose "
        "another --out, or pass --overwrite to redo it",
    )  # fmt: skip


# -- the grid --------------------------------------------------------------------------------
def _run_grid(todo: list[RunSpec], runs_dir: Path, n_jobs: int, scheduler: str | None,
              progress: bool) -> list[dict]:  # fmt: skip
    from tqdm.auto import tqdm

    bar = tqdm(total=len(todo), desc="bench-rl runs", unit="run", disable=not progress)
    out = []
    if not todo:
        bar.close()
        return out
    if scheduler:
        from dask.distributed import Client, as_completed

        with Client(scheduler) as client:
            futures = [client.submit(run_one, s, str(runs_dir), pure=False) for s in todo]
            for future in as_completed(futures):
                out.append(future.result())
                bar.update()
    elif n_jobs == 1:
        for spec in todo:
            out.append(run_one(spec, runs_dir, progress))
            bar.update()
    else:
        from joblib import Parallel, delayed

        jobs = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
            delayed(run_one)(spec, str(runs_dir)) for spec in todo
        )
        for summary in jobs:
            out.append(summary)
            bar.update()
    bar.close()
    return out


def check_demonstrations(dataset: str | Path, scenarios: Sequence[str],
                         methods: Sequence[str]) -> None:  # fmt: skip
    """Refuse, before any work, a dataset without the active sessions a scenario's
    demonstrations come from (:data:`DEMO_TASKS`)."""
    from cogdata.dataset import Dataset

    ds = Dataset(dataset)
    for scenario in scenarios:
        task = DEMO_TASKS[scenario]
        recs = [r for r in ds.recordings(task=task, control="active")
                if r.has("frames") and r.has("vehicle")]  # fmt: skip
        if not recs:
            raise ValueError(
                f"{dataset}: has no active {task} session with scene frames and a vehicle "
                f"stream, which {', '.join(methods)} need on {scenario}: use a dataset with "
                f"them (cogreward simulate --sessions all) or leave {scenario} out (--scenarios)"
            )


def run_benchmark(
    out: str | Path,
    *,
    preset: str | Preset = "smoke",
    methods: Sequence[str] | None = None,
    scenarios: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    reward_model: str | Path | None = None,
    dataset: str | Path | None = None,
    n_jobs: int = 1,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> pd.DataFrame:
    """Run the grid into ``out`` (reusing finished runs) and write Table 2 and the figures.

    Returns Table 2 (one row per scenario and method: RC, IP, DS mean and std over seeds).
    """
    t0 = time.perf_counter()
    preset = PRESETS[preset] if isinstance(preset, str) else preset
    scenarios = list(scenarios or available_scenarios())
    missing = [s for s in scenarios if s not in available_scenarios()]
    if missing:
        raise ValueError(f"scenario {missing[0]!r} is not available here (have: "
                         f"{', '.join(available_scenarios())})")  # fmt: skip
    methods = list(methods or available_methods())
    for name in methods:
        if name not in METHODS:
            raise ValueError(f"unknown method {name!r}: choose from {', '.join(METHODS)}")
        if not METHODS[name].available():
            raise ValueError(f"method {name!r} is not built in this version (available: "
                             f"{', '.join(available_methods())})")  # fmt: skip
        if METHODS[name].uses_cog and reward_model is None:
            raise ValueError(f"method {name!r} needs --reward-model DIR (a model folder "
                             "written by `cogreward train-reward`)")  # fmt: skip
        if METHODS[name].needs_dataset and dataset is None:
            raise ValueError(f"method {name!r} needs --dataset ROOT (a dataset with active "
                             "sessions, for the human demonstrations)")  # fmt: skip
    seeds = list(preset.seeds if seeds is None else seeds)
    out = Path(out)
    inputs = [p for p in (reward_model, dataset) if p is not None]
    for p in inputs:
        if not Path(p).is_dir():
            raise FileNotFoundError(f"{p}: not a folder")
    demo_methods = [m for m in methods if METHODS[m].needs_dataset]
    if demo_methods:
        check_demonstrations(dataset, scenarios, demo_methods)
    check_output(out, inputs)
    check_writable(out)
    found = previous_tool(out)
    if out.exists() and any(out.iterdir()) and found != TOOL and not (out / "runs").is_dir():
        raise OutputError(out, f"exists and is not an output of `{TOOL}`: choose another --out")
    sha = model_checksum(reward_model) if reward_model is not None else None
    specs = [
        RunSpec(
            sc,
            m,
            int(s),
            preset,
            str(Path(reward_model).absolute()) if reward_model else None,
            sha,
            str(Path(dataset).absolute()) if dataset else None,
        )  # fmt: skip
        for sc in scenarios
        for m in methods
        for s in seeds
    ]
    with output_lock(out, what=f"`{TOOL}`"):
        runs_dir = out / "runs"
        runs_dir.mkdir(parents=True, exist_ok=True)
        for spec in specs:
            remove_stale(runs_dir, temp_prefix(spec.name))
        done, todo = {}, []
        for spec in specs:
            summary = finished_run(runs_dir / spec.name, spec.config(), overwrite=overwrite)
            if summary is None:
                todo.append(spec)
            else:
                done[spec.name] = summary
        if done:
            logger.warning("reusing %d finished run(s) in %s", len(done), runs_dir)
        for summary in _run_grid(todo, runs_dir, n_jobs, scheduler, progress):
            done[f"{summary['scenario']}-{summary['method']}-seed{summary['seed']}"] = summary
        runs = pd.DataFrame([done[s.name] for s in specs])
        table = mean_std_table(runs)
        io.write_text(out / "runs.csv", runs.to_csv(index=False))
        io.write_text(out / "table2.csv", table.to_csv(index=False, float_format="%.4g"))
        io.write_text(out / "table2.md", markdown_table(table))
        references = reference_table(scenarios, preset.eval_episodes)
        io.write_text(out / "references.csv", references.to_csv(index=False, float_format="%.4g"))
        io.write_text(out / "references.md", reference_markdown(references))
        plot_curves(out / "curves.png", runs_dir, specs)
        plot_attention(out / "attention.png", runs_dir, specs)
        parameters = {
            "preset": asdict(preset), "scenarios": scenarios, "methods": methods,
            "seeds": seeds, "reward_model_sha256": sha, "n_jobs": n_jobs,
            "scheduler": scheduler, "runs": [s.name for s in specs],
        }  # fmt: skip
        record = provenance(tool=TOOL, inputs=[runs_dir / s.name / "provenance.json"
                                               for s in specs],
                            parameters=parameters, seed=None, root=out,
                            duration_s=time.perf_counter() - t0)  # fmt: skip
        io.write_json(out / "provenance.json", record)
    return table


# -- figures ---------------------------------------------------------------------------------
def plot_curves(path: Path, runs_dir: Path, specs: Sequence[RunSpec]) -> None:
    """Training episodes' return and collision rate (rolling mean) per scenario and method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(s.scenario for s in specs))
    fig, axes = plt.subplots(2, len(scenarios), figsize=(5 * len(scenarios), 6), squeeze=False)
    colours = {m: f"C{i}" for i, m in enumerate(dict.fromkeys(s.method for s in specs))}
    for col, scenario in enumerate(scenarios):
        for spec in (s for s in specs if s.scenario == scenario):
            curve = pd.read_csv(runs_dir / spec.name / "curve.csv")
            if curve.empty:
                continue
            window = max(1, len(curve) // 10)
            label = spec.method if spec.seed == min(s.seed for s in specs) else None
            kw = {"color": colours[spec.method], "label": label, "lw": 1.2}
            axes[0, col].plot(curve["timestep"], curve["return"].rolling(window, 1).mean(), **kw)
            rate = curve["crashed"].astype(float).rolling(window, 1).mean()
            axes[1, col].plot(curve["timestep"], rate, **kw)
        axes[0, col].set_title(scenario)
        axes[0, col].set_ylabel("episode return")
        axes[1, col].set_ylabel("collision rate (rolling)")
        axes[1, col].set_xlabel("training steps")
        if axes[0, col].get_legend_handles_labels()[0]:
            axes[0, col].legend(fontsize=8)
    fig.tight_layout()
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def plot_attention(path: Path, runs_dir: Path, specs: Sequence[RunSpec]) -> None:
    """Evaluation frames (newest of the stack) with the attention map, a row per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    for spec in specs:
        if spec.seed != min(s.seed for s in specs):
            continue
        with np.load(runs_dir / spec.name / "attention.npz", allow_pickle=False) as data:
            if data["maps"].ndim == 3 and len(data["maps"]):
                rows.append((f"{spec.scenario}/{spec.method}", data["frames"], data["maps"]))
    n_cols = max((len(f) for _, f, _ in rows), default=1)
    n_rows = max(len(rows), 1)
    size = (2.6 * n_cols, 1.7 * n_rows)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=size, squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for r, (label, frames, maps) in enumerate(rows):
        for c in range(len(frames)):
            ax = axes[r, c]
            ax.imshow(frames[c][-1], cmap="gray", vmin=0, vmax=255)
            ax.imshow(maps[c], cmap="inferno", alpha=0.5)
            if c == 0:
                ax.set_title(label, fontsize=8, loc="left")
    fig.tight_layout()
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


def describe(preset: Preset) -> str:
    """One line about a preset for ``--help``."""
    return (f"{preset.name}: {preset.total_timesteps} steps, seeds {list(preset.seeds)}, "
            f"{preset.eval_episodes} eval episodes")  # fmt: skip


__all__ = [
    "METHODS", "PRESETS", "SCENARIOS", "Method", "RunSpec", "available_methods",
    "available_scenarios", "evaluate", "package_versions", "register_method", "run_benchmark",
    "run_one",
]  # fmt: skip
