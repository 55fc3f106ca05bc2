"""RLHF's loop (Christiano et al. 2017): preferences asked on the agent's own clips while TD3
trains, the reward model refitted on them (:class:`PreferenceLearner`, :func:`build_rlhf`).

Before training, scripted clips (:func:`~rl_demo.algos.rlhf.clips.collect_clips`) and
``initial_share`` of the preference budget give the first model. Then, every ``refit_every``
env steps, ``round_clips`` clips are cut from the agent's training transitions since the last
round (:class:`~rl_demo.algos.rlhf.clips.RolloutRecorder`), the annotator answers pairs of a
new clip and any clip of the pool (the rest of the budget spread evenly over the rounds), and
the model is trained on for ``refit_epochs`` epochs (warm start) and standardised again. A share
``holdout`` of every batch of answers is never trained on: the model's accuracy on them is
logged after each fit. With a CSV of people's answers there is no one to ask during training:
the model is fitted once on the CSV's clip set, before training.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pandas as pd
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from .._build import make_td3
from .clips import CLIP_STEPS, ClipSet, RolloutRecorder, collect_clips
from .model import (
    PreferenceReward,
    PreferenceRewardWrapper,
    _base_venv,
    preference_accuracy,
    train_preference_model,
)
from .preferences import SimulatedAnnotator, read_preferences, safer

#: ``config["rlhf"]`` defaults: 200 scripted clips; a budget of 600 preferences, half of them
#: before training and the rest over 6 rounds of 20 of the agent's clips (every
#: ``total_timesteps / 7`` steps unless ``refit_every`` is given); 20 epochs for the first fit,
#: 5 for each refit; a fifth of the answers held out.
RLHF_DEFAULTS = {
    "n_clips": 200, "n_pairs": 600, "initial_share": 0.5, "rounds": 6, "refit_every": None,
    "round_clips": 20, "holdout": 0.2, "error_rate": 0.1, "ttc_margin_s": 0.5, "epochs": 20,
    "refit_epochs": 5, "learning_rate": 3e-3, "weight": 1.0, "clip_steps": CLIP_STEPS,
}  # fmt: skip


class PreferenceLearner:
    """The clip pool, the answers and the reward model of one RLHF run.

    Parameters
    ----------
    clips : ClipSet
        The clips before training (scripted, or the clip set a CSV refers to).
    options : dict
        ``config["rlhf"]`` with its defaults (:data:`RLHF_DEFAULTS`).
    seed : int
        Seeds the pairs, the held-out split, the clips drawn and the model.
    annotator : SimulatedAnnotator or None
        Asked before and during training; None with ``preferences``.
    preferences : pandas.DataFrame or None
        Answers given in advance (``left, right, choice``); no rounds then.

    Attributes
    ----------
    answers : pandas.DataFrame
        ``left, right, choice, heldout, round`` of every answer so far.
    history : list of dict
        One entry per fit (round 0 before training): ``timestep``, ``round``,
        ``n_preferences`` (answers so far), ``n_train``, ``n_heldout``, ``n_clips``,
        ``n_agent_clips``, ``heldout_accuracy`` (decided held-out answers the model orders as
        the annotator did), ``heldout_truth_accuracy`` (as the annotator's rule without its
        errors; simulated annotator only), ``loss`` (last epoch), ``fit_s``.
    """

    def __init__(self, clips: ClipSet, options: dict, seed: int, annotator=None,
                 preferences: pd.DataFrame | None = None) -> None:  # fmt: skip
        self.pool, self.options, self.seed = clips, options, int(seed)
        self.annotator = annotator
        self.answers = pd.DataFrame(columns=["left", "right", "choice", "heldout", "round"])
        self.history: list[dict] = []
        self.net = None
        self.reward: PreferenceReward | None = None
        self.model = None  # the TD3 model: its total timesteps place the rounds
        self.round = 0
        self.due: list[int] | None = None
        self.budget = int(options["n_pairs"])
        if preferences is not None:
            self._add(preferences.reset_index(drop=True), 0)
        else:
            n0 = int(round(self.budget * float(options["initial_share"])))
            self._ask(np.arange(len(clips)), n0, 0)
        self.fit(0, int(options["epochs"]))

    # -- answers and fits

    def _add(self, table: pd.DataFrame, round_: int) -> None:
        rng = np.random.default_rng([self.seed, 3, round_])
        table = table[["left", "right", "choice"]].copy()
        table["heldout"] = rng.random(len(table)) < float(self.options["holdout"])
        if len(table) > 1 and table["heldout"].all():
            table.loc[table.index[0], "heldout"] = False  # something to train on
        table["round"] = round_
        self.answers = table if self.answers.empty else pd.concat([self.answers, table],
                                                                   ignore_index=True)  # fmt: skip

    def _ask(self, new: np.ndarray, n: int, round_: int) -> None:
        """``n`` pairs of a clip of ``new`` (pool indices) and another clip of the pool."""
        if n <= 0 or len(self.pool) < 2 or len(new) == 0:
            return
        rng = np.random.default_rng([self.seed, 1, round_])
        a = new[rng.integers(0, len(new), n)]
        b = (a + rng.integers(1, len(self.pool), n)) % len(self.pool)
        swap = rng.random(n) < 0.5
        left, right = np.where(swap, b, a), np.where(swap, a, b)
        ids = np.asarray(self.pool.ids)
        choice = self.annotator(self.pool, left, right, query=round_)
        self._add(pd.DataFrame({"left": ids[left], "right": ids[right], "choice": choice}), round_)

    def fit(self, timestep: int, epochs: int) -> dict:
        t0 = time.perf_counter()
        train = self.answers[~self.answers["heldout"].astype(bool)]
        held = self.answers[self.answers["heldout"].astype(bool)]
        self.net, hist = train_preference_model(
            self.pool, train, epochs=epochs, learning_rate=float(self.options["learning_rate"]),
            seed=self.seed + self.round, net=self.net,
        )  # fmt: skip
        if self.reward is None:
            self.reward = PreferenceReward(self.net)
        entry = {
            "timestep": int(timestep), "round": self.round, "n_preferences": len(self.answers),
            "n_train": len(train), "n_heldout": len(held), "n_clips": len(self.pool),
            "n_agent_clips": sum(not c.startswith("ep") for c in self.pool.ids),
            "heldout_accuracy": None, "heldout_truth_accuracy": None,
            "loss": round(hist["loss"][-1], 4) if hist["loss"] else None,
        }  # fmt: skip
        if len(held):
            index = self.pool.index()
            hl, hr = held["left"].map(index).to_numpy(), held["right"].map(index).to_numpy()
            acc = preference_accuracy(self.net, self.pool, hl, hr, held["choice"].to_numpy())
            entry["heldout_accuracy"] = None if math.isnan(acc) else round(acc, 4)
            if self.annotator is not None:
                truth = safer(self.pool, hl, hr, self.annotator.ttc_margin_s)
                acc = preference_accuracy(self.net, self.pool, hl, hr, truth)
                entry["heldout_truth_accuracy"] = None if math.isnan(acc) else round(acc, 4)
        entry["fit_s"] = round(time.perf_counter() - t0, 2)
        self.history.append(entry)
        return entry

    # -- the rounds during training

    def _schedule(self, total: int) -> list[int]:
        every = self.options.get("refit_every")
        every = int(every) if every else max(1, total // (int(self.options["rounds"]) + 1))
        return list(range(every, total, every)) if int(self.options["rounds"]) > 0 else []

    def __call__(self, wrapper: PreferenceRewardWrapper) -> None:
        """After each vectorised step: a round when the env steps reach the next one due."""
        if self.annotator is None or self.model is None:
            return
        steps = wrapper.recorder.vstep * wrapper.num_envs
        if self.due is None:
            total = int(getattr(self.model, "_total_timesteps", 0))
            self.due = [s for s in self._schedule(total) if s > steps - wrapper.num_envs]
        if not self.due or steps < self.due[0]:
            return
        while self.due and steps >= self.due[0]:
            self.due.pop(0)
        self.round += 1
        rng = np.random.default_rng([self.seed, 4, self.round])
        new = wrapper.recorder.cut(int(self.options["round_clips"]), rng, f"r{self.round:02d}")
        if new is None:
            return
        start = len(self.pool)
        self.pool = self.pool.extend(new)
        left = self.budget - len(self.answers)
        n = math.ceil(left / (len(self.due) + 1)) if left > 0 else 0
        self._ask(np.arange(start, len(self.pool)), n, self.round)
        self.fit(steps, int(self.options["refit_epochs"]))
        self.model.rlhf_history = self.summary_history()
        self.model.rlhf_summary = self.summary()

    def summary_history(self) -> dict:
        last = self.history[-1]
        return {"n_pairs": last["n_preferences"], "clips": last["n_clips"],
                "budget": self.budget, "rounds": list(self.history)}  # fmt: skip

    def summary(self) -> dict:
        """Scalars for a run's ``summary.json``."""
        last = self.history[-1]
        return {
            "rlhf_preferences": last["n_preferences"],
            "rlhf_rounds": last["round"],
            "rlhf_agent_clips": last["n_agent_clips"],
            "rlhf_heldout_accuracy": last["heldout_accuracy"],
            "rlhf_accuracy_by_step": " ".join(
                f"{h['timestep']}:{h['heldout_accuracy']}" for h in self.history
            ),
        }  # fmt: skip


def build_rlhf(env, config: dict, seed: int, **context):
    """TD3 on the environment reward plus a preference reward model refitted as it trains.

    Clips before training come from ``context["clips"]`` (a :class:`ClipSet`) or are collected
    in ``context["clip_env"]`` (default: ``env`` itself when it is a gymnasium env, or the first
    env of a ``DummyVecEnv``); preferences from ``context["preferences"]`` (a CSV path or a
    table: then ``clips`` must be given, the clip set they answer, and there are no rounds) or
    the :class:`SimulatedAnnotator` (``error_rate``, ``ttc_margin_s``, seeded), asked before
    and during training (:class:`PreferenceLearner`). The model is ``model.preference_reward``,
    its fits ``model.rlhf_history["rounds"]``, the run's scalars ``model.rlhf_summary``, the
    CSV (when given as a path) ``model.input_files``.
    """
    options = {**RLHF_DEFAULTS, **dict(config.get("rlhf", {}))}
    clips = context.get("clips")
    prefs = context.get("preferences")
    if prefs is not None and clips is None:
        raise ValueError("preferences (people's answers) need the clip set they answer: pass "
                         "clips=ClipSet.load(FOLDER)")  # fmt: skip
    if clips is None:
        clip_env = context.get("clip_env")
        if clip_env is None:
            base = _base_venv(env) if isinstance(env, VecEnv) else None
            if isinstance(base, DummyVecEnv):
                clip_env = base.envs[0]
            elif base is not None:
                raise ValueError("pass clip_env= (a gymnasium env) to collect clips for RLHF")
            else:
                clip_env = env
        clips = collect_clips(
            clip_env, int(options["n_clips"]), seed, clip_steps=int(options["clip_steps"]),
            progress=bool(context.get("progress", False)),
        )  # fmt: skip
    annotator = None
    if prefs is None:
        annotator = SimulatedAnnotator(options["error_rate"], options["ttc_margin_s"], seed)
    input_files = []
    if prefs is not None and not isinstance(prefs, pd.DataFrame):
        input_files = [Path(prefs)]  # for the run's provenance
        prefs = read_preferences(prefs, clips.ids, clips.checksums())  # rows' checksums
    learner = PreferenceLearner(clips, options, seed, annotator, prefs)
    venv = env if isinstance(env, VecEnv) else DummyVecEnv([lambda: Monitor(env)])
    recorder = RolloutRecorder(venv.num_envs, clips.steps) if annotator is not None else None
    venv = PreferenceRewardWrapper(venv, learner.reward, float(options["weight"]), recorder,
                                   learner if annotator is not None else None)  # fmt: skip
    model = make_td3(venv, config, seed, context.get("td3_class"))
    learner.model = model
    model.preference_reward = learner.reward
    model.preference_learner = learner
    model.rlhf_history = learner.summary_history()
    model.rlhf_summary = learner.summary()
    model.input_files = input_files
    return model
