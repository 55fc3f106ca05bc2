"""``cogreward bench-rl`` and ``cogreward bench-rl-replay``: their parsers and commands
(registered in :mod:`cogreward.cli` through :func:`add_parsers`).

``bench-rl`` runs the grid (:func:`rl_demo.bench.run_benchmark`), or, with
``--export-clips DIR``, writes the clips and pairs an RLHF run would ask about and trains
nothing (:func:`rl_demo.prefs.export.export_bench_clips`); ``bench-rl-replay`` re-evaluates a
finished run (:func:`rl_demo.bench.replay.replay_run`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cogdata.safety import bounded

#: Most parallel workers ``--n-jobs`` accepts (as every command of ``cogreward``).
MAX_JOBS = 256

#: How ``--preferences`` meets RLHF's online clips (the help text and docs/rl-benchmark.md).
PREFERENCES_RULE = (
    "With --preferences the answers are about the exported clips only: the RLHF reward model "
    "is fitted once, before training, on the human-labelled exported pairs, and no "
    "preferences are asked about the agent's own clips during training (the scripted "
    "annotator's online rounds need an annotator at hand)"
)


def add_parsers(sub) -> None:
    """Add ``bench-rl`` and ``bench-rl-replay`` to ``sub``."""
    _add_bench_rl_parser(sub)
    _add_bench_rl_replay_parser(sub)


def _cmd_bench_rl(args: argparse.Namespace) -> int:
    import time

    from rl_demo.bench import available_scenarios, run_benchmark

    if args.export_clips is not None:
        return _cmd_export_clips(args)
    # an empty list is refused by run_benchmark (naming the option), not read as the default
    scenarios = args.scenarios.split(",") if args.scenarios is not None else None
    if scenarios is None and "leftturn" not in available_scenarios():
        print("note: LeftTurn-v0 is not registered in this version: emergency braking only")
    methods = args.methods.split(",") if args.methods is not None else None
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds is not None else None
    tracks = args.tracks.split(",") if args.tracks is not None else None
    preset = args.preset
    if args.timesteps is not None:  # a pilot of the preset: every track trains this many steps
        from rl_demo.presets import PRESETS

        preset = PRESETS[args.preset].with_timesteps(args.timesteps)
    t0 = time.perf_counter()
    table = run_benchmark(
        args.out, preset=preset, methods=methods, scenarios=scenarios, seeds=seeds,
        tracks=tracks,
        reward_model=args.reward_model, dataset=args.dataset, n_jobs=args.n_jobs,
        scheduler=args.scheduler, overwrite=args.overwrite, progress=not args.quiet,
        device=args.device, rlhf_clips=args.rlhf_clips, rlhf_preferences=args.rlhf_preferences,
    )  # fmt: skip
    print((args.out / "table2.md").read_text(), end="")  # the reference drivers beside it
    print()
    print((args.out / "improvement.md").read_text(), end="")
    print(f"bench-rl ({args.preset}): {len(table)} rows in {time.perf_counter() - t0:.0f} s; "
          f"table2, improvement, references (.csv, .md), curves.png, attention.png in "
          f"{args.out}")  # fmt: skip
    return 0


def _cmd_export_clips(args: argparse.Namespace) -> int:
    """``bench-rl --export-clips DIR``: one scenario, seed and track; nothing trained."""
    from rl_demo.bench import available_scenarios
    from rl_demo.prefs.export import export_bench_clips
    from rl_demo.presets import PRESETS, TRACKS

    if args.rlhf_clips is not None or args.rlhf_preferences is not None:
        raise ValueError("--export-clips writes clips and trains nothing: drop "
                         "--rlhf-clips and --preferences (give them to the run that "
                         "trains)")  # fmt: skip
    have = available_scenarios()
    scenarios = args.scenarios.split(",") if args.scenarios is not None else []
    if len(scenarios) != 1 or scenarios[0] not in have:
        raise ValueError("--export-clips exports the clips of one scenario: pass --scenarios "
                         f"with one of {', '.join(have)}")  # fmt: skip
    preset = PRESETS[args.preset]
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds is not None else None
    if seeds is not None and len(seeds) != 1:
        raise ValueError("--export-clips exports the clips of one RLHF run: pass one seed in "
                         "--seeds (default: the preset's first)")  # fmt: skip
    tracks = args.tracks.split(",") if args.tracks is not None else [preset.tracks[0]]
    if len(tracks) != 1 or tracks[0] not in TRACKS:
        raise ValueError(f"--export-clips: pass one track in --tracks ({', '.join(TRACKS)})")
    seed = seeds[0] if seeds is not None else int(preset.for_track(tracks[0]).seeds[0])
    done = export_bench_clips(args.export_clips, scenario=scenarios[0], preset=preset,
                              seed=seed, track=tracks[0], progress=not args.quiet)  # fmt: skip
    folder = done["folder"]
    print(f"bench-rl --export-clips: {done['n_clips']} clips ({done['collisions']} with a "
          f"collision) and {done['n_pairs']} pairs of {scenarios[0]} ({args.preset}, "
          f"{tracks[0]} track, seed {seed}) in {folder}; ask them with `cogreward prefs "
          f"{folder} --out PREFS.csv`, then train with `cogreward bench-rl --out OUT --methods "
          f"rlhf --scenarios {scenarios[0]} --preset {args.preset} --rlhf-clips {folder} "
          "--preferences PREFS.csv`")  # fmt: skip
    return 0


def _seed_list(text: str) -> str:
    """``--seeds``: whole numbers in 0-2^32-1, each once (a repeated seed is one run)."""
    parse = bounded(int, 0, 2**32 - 1)
    seen = set()
    for part in text.split(","):
        seed = parse(part)
        if seed in seen:
            raise argparse.ArgumentTypeError(
                f"seed {seed} is listed twice: give each seed once (one run per seed)"
            )
        seen.add(seed)
    return text


def _add_bench_rl_parser(sub) -> None:
    from rl_demo.bench.methods import METHODS
    from rl_demo.presets import PRESETS

    presets = "; ".join(
        f"{p.name}: " + ", ".join(
            f"{t} track {p.steps_text(t)} steps, {len(p.for_track(t).seeds)} seed(s)"
            for t in p.tracks
        ) + f", {p.eval_episodes} evaluation episodes, "
        + ("every method" if p.methods is None else "methods " + ",".join(p.methods))
        for p in PRESETS.values()
    )  # fmt: skip
    p = sub.add_parser(
        "bench-rl",
        help="TD3 driving benchmark: train each method, evaluate, write the study's Table 2",
        description="Train every (track, scenario, method, seed) on the training map and "
        "evaluate on "
        "the evaluation map (route completion, infraction penalty x0.6 per collision, driving "
        "score); writes OUT/runs/<run>/ (config, provenance with the reward model's checksum, "
        "episodes, training curve, attention maps), then table2.csv/.md (mean +- std over "
        "seeds, seeds that learned, IQM with bootstrap CIs), improvement.csv/.md (probability "
        "of improvement of ours over each method), references.csv/.md (a scripted driver, "
        "full throttle and standing still on the same evaluation episodes: the bounds to read "
        "Table 2 against; table2.md prints them beside it), curves.png and "
        "attention.png. Finished runs with the same configuration are "
        "reused; a killed run restarts cleanly. OUT must be new, empty or a previous bench-rl "
        "output (recognised by its provenance.json, written when a benchmark starts): any "
        "other folder is refused, with or without --overwrite. Every input (methods, "
        "scenarios, seeds, reward model, dataset, scheduler) is checked before the first "
        "run. With --export-clips DIR it trains nothing and writes the clips an RLHF run "
        "starts from and the pairs to ask people about (cogreward prefs DIR); "
        "--rlhf-clips DIR --preferences CSV then trains RLHF on their answers. "
        f"Presets: {presets}.",
    )
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--out", type=Path, default=None,
                       help="output folder: new, empty, or a previous bench-rl output "
                       "(resumed)")  # fmt: skip
    where.add_argument("--export-clips", type=Path, default=None, metavar="DIR",
                       help="instead of training: write the clips an RLHF run of one "
                       "--scenarios, seed (--seeds, default the preset's first) and track "
                       "starts from, and the pairs to ask people (its whole n_pairs budget), "
                       "to the new folder DIR: manifest.json (clip ids, scenario, frame "
                       "count, SHA-256 of each clip's frames, the pairs), one PNG per clip, the "
                       "clip set (for --rlhf-clips) and provenance.json; ask them with "
                       "`cogreward prefs DIR --out PREFS.csv`")  # fmt: skip
    p.add_argument("--preset", choices=sorted(PRESETS), default="smoke",
                   help="budget of each run (default smoke)")  # fmt: skip
    p.add_argument("--timesteps", type=bounded(int, 1, 10**9), default=None,
                   help="train every run this many steps instead of the preset's (a pilot of "
                   "a long preset, e.g. --preset paper --timesteps 20000); recorded in each "
                   "run's config.json")  # fmt: skip
    p.add_argument("--reward-model", type=Path, default=None,
                   help="model folder (cogreward train-reward), needed by 'ours'")  # fmt: skip
    p.add_argument("--dataset", type=Path, default=None,
                   help="dataset root with active sessions (demonstrations: bc, "
                   "phil-demos)")  # fmt: skip
    p.add_argument("--rlhf-clips", type=Path, default=None,
                   help="rlhf: start from this saved clip set (a folder of --export-clips, or "
                   "of ClipSet.save) instead of scripted clips")  # fmt: skip
    p.add_argument("--preferences", "--rlhf-preferences", dest="rlhf_preferences", type=Path,
                   default=None, metavar="CSV",
                   help="rlhf: people's answers about the --rlhf-clips set (the CSV of "
                   "`cogreward prefs`; any CSV with columns left,right,choice for a plain "
                   "ClipSet.save folder), in place of the simulated annotator. "
                   f"{PREFERENCES_RULE}. Refused before any run when its clip ids, or its "
                   "clip checksums (left_sha256, right_sha256), are not the clip "
                   "set's")  # fmt: skip
    p.add_argument("--methods", default=None,
                   help="comma-separated methods, each once (default: the preset's, see "
                   "Presets above; methods built in this version: "
                   f"{','.join(METHODS)})")  # fmt: skip
    p.add_argument("--scenarios", default=None,
                   help="comma-separated, each once: braking,leftturn (default: the "
                   "registered)")  # fmt: skip
    p.add_argument("--seeds", type=_seed_list, default=None,
                   help="comma-separated seeds, each once, 0-4294967295, for every track "
                   "(default: each track's seeds in the preset)")  # fmt: skip
    p.add_argument("--tracks", default=None,
                   help="comma-separated, each once: image (the attention CNN on three "
                   "semantic frames), state (the same TD3 on the scenario's state vector; no "
                   "attention map) (default: the preset's)")  # fmt: skip
    p.add_argument("--n-jobs", type=bounded(int, 1, MAX_JOBS), default=1,
                   help=f"parallel runs (joblib processes), 1-{MAX_JOBS} (default 1)")  # fmt: skip
    p.add_argument("--scheduler", default=None,
                   help="Dask scheduler address (tcp://host:port): run the grid on a cluster "
                   "(OUT must be on a file system the workers share); refused before any run "
                   "when no scheduler answers there within a few seconds")  # fmt: skip
    p.add_argument("--overwrite", action="store_true",
                   help="redo finished runs made with another configuration (never a folder "
                   "bench-rl did not write)")  # fmt: skip
    p.add_argument("--device", default="cpu",
                   help="where each run's policy and r_cog run: cpu (default), cuda or cuda:N; "
                   "refused before any run where torch sees no such GPU; recorded in each "
                   "run's config.json")  # fmt: skip
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_bench_rl)


def _cmd_bench_rl_replay(args: argparse.Namespace) -> int:
    from rl_demo.bench.replay import replay_run

    steps = None
    if args.attention_steps is not None:
        steps = [bounded(int, 0, 100_000)(s) for s in args.attention_steps.split(",")]
    result = replay_run(
        args.run, episodes=args.episodes, map_name=args.map, seed0=args.seed,
        render_episode=args.render_episode, csv=args.csv, gif=args.gif,
        attention=args.attention, attention_steps=steps, gif_max_frames=args.gif_max_frames,
        device=args.device,
        into_run=args.into_run, overwrite=args.overwrite,
    )  # fmt: skip
    s = result["summary"]
    print(f"{args.run.name}: {s['n_episodes']} episode(s) on the {args.map} map from seed "
          f"{args.seed}: RC {s['RC']:.1f} %, IP {s['IP']:.3f}, DS {s['DS']:.1f}, collision rate "
          f"{s['collision_rate']:.2f}")  # fmt: skip
    if result["matches_run"] is not None:
        said = "equal to" if result["matches_run"] else "DIFFERENT from"
        print(f"episodes {said} the run's episodes.csv")
    for path in result["written"]:
        print(f"wrote {path}")
    return 0 if result["matches_run"] is not False else 1


def _add_bench_rl_replay_parser(sub) -> None:
    from rl_demo.bench.replay import EVAL_SEED0, GIF_MAX_FRAMES

    p = sub.add_parser(
        "bench-rl-replay",
        help="re-evaluate a finished bench-rl run's saved policy; render it as a GIF, plot "
        "its attention",
        description="Load the policy a bench-rl run saved (RUN/policy.safetensors and "
        "policy.json) and drive it, deterministically, on the run's own environment "
        "configuration (config.json), episode i with seed SEED + i. With the defaults (the "
        f"evaluation map, seed {EVAL_SEED0}, the run's number of episodes) these are the "
        "run's evaluation episodes, and the command says whether they equal its "
        "episodes.csv (exit 1 if not). Prints RC, IP, DS; optionally writes the episode table "
        "(--csv), one episode as an animated GIF (--gif: the rendered frames, 4x, real time, "
        "a caption with step, time, speed, action) and the attention maps of the image "
        "policy at a few steps of that episode (--attention, PNG). Each output is written "
        "to a temporary name and renamed, with <name>_provenance.json beside it; nothing is "
        "written into the run folder unless --into-run is given. A run without a saved "
        "policy (made by an older version) is refused: rerun it with bench-rl.",
    )
    p.add_argument("run", type=Path, help="a run folder, OUT/runs/<run>")
    p.add_argument("--episodes", type=bounded(int, 1, 10_000), default=None,
                   help="episodes to drive, 1-10000 (default: the run's "
                   "eval_episodes)")  # fmt: skip
    p.add_argument("--map", choices=("eval", "train"), default="eval",
                   help="which map, as the run configured it (default eval)")  # fmt: skip
    p.add_argument("--seed", type=bounded(int, 0, 2**32 - 1), default=EVAL_SEED0,
                   help=f"seed of the first episode (default {EVAL_SEED0}: the run's "
                   "evaluation)")  # fmt: skip
    p.add_argument("--render-episode", type=bounded(int, 0, 9_999), default=0,
                   help="the episode (0-based) shown by --gif and --attention "
                   "(default 0)")  # fmt: skip
    p.add_argument("--csv", type=Path, default=None,
                   help="write the episode table (episodes.csv's columns) here")  # fmt: skip
    p.add_argument("--gif", type=Path, default=None,
                   help="write the rendered episode as an animated GIF here")  # fmt: skip
    p.add_argument("--gif-max-frames", type=bounded(int, 1, 100_000), default=GIF_MAX_FRAMES,
                   help=f"most frames of the GIF (default {GIF_MAX_FRAMES}: one per step, the "
                   "rest of a longer episode left out)")  # fmt: skip
    p.add_argument("--attention", type=Path, default=None,
                   help="write the image policy's attention maps over the rendered episode's "
                   "frames here (PNG)")  # fmt: skip
    p.add_argument("--attention-steps", default=None,
                   help="comma-separated steps of that episode for --attention (default: the "
                   "run's attention_frames)")  # fmt: skip
    p.add_argument("--device", default="cpu", help="where the policy runs: cpu (default), cuda")
    p.add_argument("--into-run", action="store_true",
                   help="allow outputs inside the run folder (bench-rl then refuses to redo "
                   "that run until they are moved)")  # fmt: skip
    p.add_argument("--overwrite", action="store_true", help="replace existing output files")
    p.set_defaults(func=_cmd_bench_rl_replay)
