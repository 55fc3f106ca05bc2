"""Presets of ``cogreward bench-rl``: how long each run trains and how it is evaluated.

``smoke`` is for CI (minutes), ``demo`` the smallest grid ``make demo`` runs (about two minutes
with ``--n-jobs 2``: it shows that every method trains and is evaluated, not how they compare),
``laptop`` for two cores (hours), ``paper`` for a GPU
or a cluster (the study's scale). A preset is data: every field lands in each run's
``config.json`` (the run's track's, :meth:`Preset.for_track`).

Tracks: ``image`` (the study's attention CNN on three semantic frames) and ``state`` (the same
TD3, heads and losses on the scenario's state vector, :mod:`rl_demo.envs.state`). A preset
names the tracks its grid runs (``tracks``) and, per track, what differs from its own fields
(``track_overrides``: seeds, steps, TD3 settings, ...).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

#: The benchmark's tracks: what the policy observes.
TRACKS = ("image", "state")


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
        share of ``total_timesteps``, spread over its rounds).
    tracks : tuple of str
        The tracks the grid runs by default (:data:`TRACKS`; ``--tracks``).
    methods : tuple of str | None
        The methods the grid runs by default (``--methods``); None: every method built in
        this version (:data:`rl_demo.bench.methods.METHODS`).
    track_overrides : dict
        Per track, the fields that differ for its runs: ``{"state": {"seeds": ..., "td3":
        {...}}}``; ``td3`` and ``method_options`` are merged into the preset's, the other
        fields replace its own (see :meth:`for_track`). A track's overrides may hold its own
        ``scenario_overrides``.
    scenario_overrides : dict
        Per scenario, the fields that differ for its runs (``{"leftturn": {"total_timesteps":
        20_000}}``; merged like ``track_overrides``, applied after them: :meth:`for_run`).
        Seeds are the track's for every scenario (paired by seed across methods), so a
        scenario may not set them.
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
    tracks: tuple[str, ...] = ("image",)
    methods: tuple[str, ...] | None = None
    track_overrides: dict = field(default_factory=dict)
    scenario_overrides: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        unknown = [t for t in (*self.tracks, *self.track_overrides) if t not in TRACKS]
        if unknown or not self.tracks:
            raise ValueError(f"preset {self.name!r}: tracks must be among {TRACKS}, got "
                             f"{unknown or list(self.tracks)}")  # fmt: skip
        fields = {f.name for f in dataclasses.fields(self)} - {"name", "tracks", "methods",
                                                                "track_overrides"}  # fmt: skip
        for track, changes in self.track_overrides.items():
            bad = sorted(set(changes) - fields)
            if bad:
                raise ValueError(f"preset {self.name!r}: track_overrides[{track!r}] sets "
                                 f"{bad}, not fields of a preset")  # fmt: skip
        scenario_fields = fields - {"seeds", "scenario_overrides"}
        nested = [("", self.scenario_overrides)] + [
            (f"track_overrides[{t!r}].", c.get("scenario_overrides", {}))
            for t, c in self.track_overrides.items()
        ]  # fmt: skip
        for where, overrides in nested:
            for scenario, changes in overrides.items():
                bad = sorted(set(changes) - scenario_fields)
                if bad:
                    raise ValueError(f"preset {self.name!r}: {where}scenario_overrides"
                                     f"[{scenario!r}] sets {bad}: a scenario may set "
                                     f"{sorted(scenario_fields)}")  # fmt: skip

    def replace(self, **changes) -> Preset:
        return dataclasses.replace(self, **changes)

    def with_timesteps(self, total_timesteps: int) -> Preset:
        """The preset with every track training ``total_timesteps`` steps (a pilot of a long
        preset: ``bench-rl --preset paper --timesteps 20000``); the rest unchanged."""
        if int(total_timesteps) < 1:
            raise ValueError(f"total_timesteps must be >= 1, got {total_timesteps}")

        def without_steps(changes: dict) -> dict:
            out = {k: v for k, v in changes.items() if k != "total_timesteps"}
            nested = out.get("scenario_overrides")
            if nested:
                out["scenario_overrides"] = {sc: without_steps(c) for sc, c in nested.items()}
            return out

        return dataclasses.replace(
            self, total_timesteps=int(total_timesteps),
            track_overrides={t: without_steps(c) for t, c in self.track_overrides.items()},
            scenario_overrides={sc: without_steps(c) for sc, c in self.scenario_overrides.items()},
        )  # fmt: skip

    def for_track(self, track: str) -> Preset:
        """The preset of one track's runs: its overrides applied (``td3`` and
        ``method_options`` merged, other fields replaced), ``tracks=(track,)`` and no
        overrides left, so that a run's configuration holds only what applies to it."""
        if track not in TRACKS:
            raise ValueError(f"track must be one of {TRACKS}, got {track!r}")
        changes = dict(self.track_overrides.get(track, {}))
        for merged in ("td3", "method_options", "scenario_overrides"):
            if merged in changes:
                changes[merged] = {**getattr(self, merged), **changes[merged]}
        if "seeds" in changes:
            changes["seeds"] = tuple(changes["seeds"])
        return dataclasses.replace(self, **changes, tracks=(track,), track_overrides={})

    def steps_text(self, track: str) -> str:
        """A track's training steps for ``--help`` and logs: ``"10000 (leftturn 20000)"``."""
        preset = self.for_track(track)
        return f"{preset.total_timesteps}" + "".join(
            f" ({sc} {c['total_timesteps']})"
            for sc, c in preset.scenario_overrides.items() if "total_timesteps" in c
        )  # fmt: skip

    def for_run(self, track: str, scenario: str) -> Preset:
        """The preset of one run: the track's (:meth:`for_track`), then the scenario's
        overrides (``td3`` and ``method_options`` merged, other fields replaced), with no
        overrides left."""
        preset = self.for_track(track)
        changes = dict(preset.scenario_overrides.get(scenario, {}))
        for merged in ("td3", "method_options"):
            if merged in changes:
                changes[merged] = {**getattr(preset, merged), **changes[merged]}
        return dataclasses.replace(preset, **changes, scenario_overrides={})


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

#: RLHF for ``smoke`` and ``demo``: a tenth of its clip and preference budget (20 scripted
#: clips, 60 preferences, 2 agent clips a round; ``rl_demo.algos.rlhf.RLHF_DEFAULTS``) and
#: fewer epochs, to check the plumbing in minutes.
_RLHF_TENTH = {"n_clips": 20, "n_pairs": 60, "round_clips": 2, "epochs": 5, "refit_epochs": 2}

#: The laptop's TD3 settings (also the paper preset's, with a larger buffer).
_LAPTOP_TD3 = {
    **_TD3,
    "learning_rate": 1e-3,
    "action_noise_sigma": 0.2,
    "buffer_size": 20_000,
    "learning_starts": 500,
    "batch_size": 64,
    "train_freq": 1,
    "gradient_steps": 1,
}

#: The methods of the laptop and paper grids: the study's six and ``ours-pbrs``
#: (``phil-demos``, the demonstrations-in-the-buffer variant, runs when named in ``--methods``).
_STUDY_METHODS = ("vanilla", "ours", "ours-pbrs", "bc", "phil", "rlhf", "lagrangian")

PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke",
        total_timesteps=1000,
        seeds=(0,),
        eval_episodes=3,
        td3={**_TD3, "buffer_size": 5_000, "learning_starts": 200, "batch_size": 32},
        attention_frames=(5, 20, 40),
        method_options={"rlhf": _RLHF_TENTH},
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
        method_options={
            "rlhf": _RLHF_TENTH,
            "bc": {"epochs": 5, "critic_warmup_steps": 50, "actor_delay_steps": 50},
        },  # fmt: skip
    ),
    # laptop: 7,000 steps with the settings under which vanilla TD3 learned braking from
    # pixels in the pilots (docs/design-notes.md, "Why the image TD3 settings are what they are"):
    # one gradient step per env step, learning rate 1e-3, exploration noise 0.2, 120-m
    # training routes, the pre-tanh penalty; batch 64. The whole grid (both tracks, seven
    # methods) is ~7 h of two cores, not the ~3 h it was sized for (docs/rl-benchmark.md,
    # "The laptop table": measured per run).
    "laptop": Preset(
        name="laptop",
        total_timesteps=7_000,
        seeds=(0, 1, 2, 3, 4),  # the image track; the state track's ten below
        eval_episodes=20,
        td3=_LAPTOP_TD3,
        route_length_m=120.0,
        tracks=("image", "state"),
        methods=_STUDY_METHODS,
        # the state track: TD3 on the state vector, ten seeds (docs/rl-benchmark.md,
        # "The state track"); 10,000 steps, batch 128: vanilla learned braking on both pilot
        # seeds and the left turn on one of two (batch 256 cost 3.7x per gradient step)
        # the left turn 20,000: at 10,000 vanilla waited for gaps in 3 of 10 seeds, at 20,000
        # in 7 of 10 (docs/design-notes.md, "The state track's budget")
        track_overrides={
            "state": {
                "total_timesteps": 10_000,
                "seeds": tuple(range(10)),
                "td3": {"buffer_size": 100_000, "learning_starts": 1_000, "batch_size": 128},
                "scenario_overrides": {"leftturn": {"total_timesteps": 20_000}},
            }
        },
    ),
    # paper: the laptop's learning settings (its td3, route length and state-track settings)
    # at the study's 1M steps, five seeds, 50 evaluation episodes; meant for a GPU
    # (--device cuda) and a Dask cluster (--scheduler). The buffer holds 200k transitions:
    # 1M image transitions would take ~22 GB (obs and next obs, uint8 3x45x80 each).
    "paper": Preset(
        name="paper",
        total_timesteps=1_000_000,
        seeds=(0, 1, 2, 3, 4),
        eval_episodes=50,
        td3={**_LAPTOP_TD3, "buffer_size": 200_000},
        route_length_m=120.0,
        tracks=("image", "state"),
        methods=_STUDY_METHODS,
        track_overrides={
            "state": {
                "td3": {"buffer_size": 1_000_000, "learning_starts": 1_000, "batch_size": 128}
            }
        },  # fmt: skip
    ),
}
