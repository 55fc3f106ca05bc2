"""Presets of ``cogreward bench-rl``: how long each run trains and how it is evaluated.

``smoke`` is for CI (minutes), ``demo`` the smallest grid ``make demo`` runs (about two minutes
with ``--n-jobs 2``: it shows that every method trains and is evaluated, not how they compare),
``laptop`` for two cores (hours), ``paper`` for a GPU
or a cluster (the study's scale). A preset is data: every field lands in each run's
``config.json``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Preset:
    """Training and evaluation budget of every run of a benchmark.

    Parameters
    ----------
    total_timesteps : int
        Environment steps of training per run.
    seeds : tuple of int
        Seeds of the grid (one run per seed, method and scenario).
    eval_episodes : int
        Episodes on the evaluation map per run (seeds ``10_000 + i``, the same for every method).
    n_envs : int
        Environments stepped together (one ``DummyVecEnv``; ``r_cog`` scores them in one call).
    td3 : dict
        Keyword arguments of the TD3 class (SB3 names).
    attention_frames : tuple of int
        Steps of the first evaluation episode whose attention map is saved.
    route_length_m : float | None
        Route length of the training map (None: the scenario's default); evaluation uses the
        scenario's default route.
    method_options : dict
        Per-method settings on top of each method's defaults, by config key (``"bc"``,
        ``"phil"``, ``"rlhf"``; e.g. RLHF's clip and preference budget, which is fixed, not a
        share of ``total_timesteps``).
    """

    name: str
    total_timesteps: int
    seeds: tuple[int, ...]
    eval_episodes: int
    n_envs: int = 1
    td3: dict = field(default_factory=dict)
    attention_frames: tuple[int, ...] = (10, 40, 80)
    route_length_m: float | None = None
    method_options: dict = field(default_factory=dict)

    def replace(self, **changes) -> Preset:
        return dataclasses.replace(self, **changes)


#: TD3 settings shared by the presets (SB3 defaults where not named; the study's values for
#: the rest: gamma 0.99, tau 0.005, policy delay 2, Gaussian exploration noise 0.1), and the
#: pre-tanh penalty of ``CogTD3`` (without it the image actor's tanh saturated at full throttle
#: within ~500 updates and never left it: docs/rl-benchmark.md).
_TD3 = {
    "learning_rate": 3e-4,
    "gamma": 0.99,
    "tau": 0.005,
    "policy_delay": 2,
    "action_noise_sigma": 0.1,
    "pre_tanh_weight": 0.1,
}

PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke",
        total_timesteps=1000,
        seeds=(0,),
        eval_episodes=3,
        td3={**_TD3, "buffer_size": 5_000, "learning_starts": 200, "batch_size": 32},
        attention_frames=(5, 20, 40),
    ),
    # make demo: both scenarios, the six methods, one seed; 300 steps of which the first 100
    # fill the buffer (200 gradient steps), one evaluation episode per run.
    "demo": Preset(
        name="demo",
        total_timesteps=300,
        seeds=(0,),
        eval_episodes=1,
        td3={**_TD3, "buffer_size": 5_000, "learning_starts": 100, "batch_size": 32},
        attention_frames=(5, 20, 40),
        # RLHF's defaults (200 clips, 600 preferences, 20 epochs) cost ~20 min before its first
        # step on a loaded 2-core machine: the demo checks the plumbing with a tenth of it
        method_options={
            "rlhf": {"n_clips": 20, "n_pairs": 60, "epochs": 5},
            "bc": {"epochs": 5},
        },  # fmt: skip
    ),
    # laptop: 7,000 steps with the settings under which vanilla TD3 learned braking from
    # pixels in the pilots (docs/rl-benchmark.md, "Making the image policy learn braking"):
    # one gradient step per env step, learning rate 1e-3, exploration noise 0.2, 120-m
    # training routes, the pre-tanh penalty; batch 64 to fit ~3 h on two cores.
    "laptop": Preset(
        name="laptop",
        total_timesteps=7_000,
        seeds=(0, 1, 2),
        eval_episodes=20,
        td3={
            **_TD3,
            "learning_rate": 1e-3,
            "action_noise_sigma": 0.2,
            "buffer_size": 20_000,
            "learning_starts": 500,
            "batch_size": 64,
            "train_freq": 1,
            "gradient_steps": 1,
        },  # fmt: skip
        route_length_m=120.0,
    ),
    "paper": Preset(
        name="paper",
        total_timesteps=300_000,
        seeds=(0, 1, 2, 3, 4),
        eval_episodes=50,
        n_envs=4,
        td3={**_TD3, "buffer_size": 200_000, "learning_starts": 10_000, "batch_size": 256},
    ),
}
