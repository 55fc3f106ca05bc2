"""``cogreward bench-rl``: the grid of (scenario, method, seed) runs and the study's Table 2.

Each run trains one method on a scenario's training map, on one track (``image``: the frames
and the attention CNN; ``state``: the scenario's state vector, :mod:`rl_demo.envs.state`),
evaluates it on the evaluation map (:mod:`rl_demo.metrics`) and writes, into
``OUT/runs/<scenario>-<method>-seed<k>/`` (image track) or
``OUT/runs/<scenario>-state-<method>-seed<k>/`` (state track): ``config.json`` (everything the
run depends on), ``episodes.csv`` (evaluation episodes with RC, IP, DS), ``curve.csv``
(training episodes: return, collision, route completion), ``attention.npz`` (image track only:
a few evaluation frames and their attention maps; the state track's policy has none),
``summary.json`` and ``provenance.json`` (inputs with checksums, the reward model's included,
parameters, package versions, seed). Both tracks' runs live in one ``OUT``; every table has a
``track`` column and is computed per track and scenario.

A run is written into a temporary folder tagged with its process id and renamed when complete,
so a killed benchmark leaves no half run: rerunning it reuses the finished runs whose
``config.json`` equals the new one, removes the dead runs' leftovers and redoes the rest; a
finished run made with another configuration is refused (``--overwrite`` redoes it). The grid
runs through joblib (``--n-jobs``) or a Dask cluster (``--scheduler``). Then ``OUT/`` gets
``table2.csv`` and ``table2.md`` (per scenario and method, over the seeds every method ran:
mean +- std over seeds of RC, IP, DS, the seeds that learned, the IQM of DS and RC with
bootstrap CIs; :mod:`rl_demo.stats`; the Markdown prints the reference drivers beside it),
``improvement.csv`` and ``improvement.md`` (probability of improvement of ``ours`` and
``ours-pbrs`` over each other method), ``references.csv`` and ``references.md`` (the scripted
driver, full throttle and standing still on the same evaluation episodes: the bounds to read
Table 2 against), ``runs.csv``, ``curves.png``, ``attention.png`` and its ``provenance.json``.

Which folders it writes (docs/data-safety.md, "bench-rl: resumed, never taken over"). ``OUT``
must be new, empty, or a previous output of this command, recognised by its
``provenance.json`` naming ``cogreward bench-rl``
(:func:`~rl_demo.bench.checks.check_bench_output`); anything else is refused, with or without
``--overwrite``. So that a benchmark killed before its end is still recognised, a new ``OUT``
gets its ``provenance.json`` when the benchmark starts, before the first run, with
``parameters.complete = false``; the record is replaced at the end by the complete one
(``complete = true``, the runs' provenance as inputs). (A folder holding nothing but a
``runs/`` of this command's runs, each with its provenance naming
``cogreward bench-rl (run)``, is recognised too: what a version before this record left when
killed.) Inside a recognised output, a run folder is replaced only when it is this command's
run (its own provenance) holding nothing but the files a run writes
(:data:`~rl_demo.bench.run.RUN_FILES`); a folder of someone else's in ``runs/``, or a file of
theirs in a run that would be redone, is refused (:func:`~rl_demo.bench.checks.finished_run`),
never deleted. Every input of the grid (the method, scenario and seed lists, the reward model
through ``rewardmodel``'s loader, the demonstrations' dataset, the scheduler) is checked
before the first run, and a new ``OUT`` whose grid fails before any run finished is removed
again.

The steps, a module each: the scenarios and methods (:mod:`rl_demo.bench.scenarios`,
:mod:`rl_demo.bench.methods`), one run (:mod:`rl_demo.bench.run`), its evaluation rollouts
(:mod:`rl_demo.bench.rollouts`), the checks of the inputs and of ``OUT``
(:mod:`rl_demo.bench.checks`), the reference drivers (:mod:`rl_demo.bench.references`) and the
figures (:mod:`rl_demo.bench.figures`); this module runs the grid and writes Table 2.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import pandas as pd

from cogdata import io
from cogdata.provenance import provenance
from cogdata.safety import (
    PROVENANCE,
    check_output,
    check_writable,
    output_lock,
    previous_tool,
    remove_stale,
    resolved,
    temp_prefix,
)
from cogdata.scheduler import SCHEDULER_TIMEOUT_S, check_scheduler

from ..checkpoint import check_device
from ..metrics import reference_markdown
from ..presets import PRESETS, TRACKS, Preset
from ..stats import (
    BOOTSTRAP,
    Bootstrap,
    improvement_markdown,
    improvement_table,
    method_table,
    table2_markdown,
)
from .checks import (
    _grid_axis,
    _grid_seeds,
    _input_folder,
    check_bench_output,
    check_demonstrations,
    check_reward_model,
    finished_run,
)
from .figures import plot_attention, plot_curves
from .methods import METHODS, available_methods
from .references import reference_table
from .run import TOOL, RunSpec, model_checksum, run_name, run_one
from .scenarios import SCENARIOS, available_scenarios

logger = logging.getLogger("rl_demo.bench")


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

        with Client(scheduler, timeout=SCHEDULER_TIMEOUT_S) as client:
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


def default_methods(preset: Preset) -> list[str]:
    """The methods a grid of ``preset`` runs when ``--methods`` is not given: the preset's
    ``methods`` that this version builds, or every built method where it names none."""
    built = available_methods()
    return built if preset.methods is None else [m for m in preset.methods if m in built]


def run_benchmark(
    out: str | Path,
    *,
    preset: str | Preset = "smoke",
    methods: Sequence[str] | None = None,
    scenarios: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    tracks: Sequence[str] | None = None,
    reward_model: str | Path | None = None,
    dataset: str | Path | None = None,
    n_jobs: int = 1,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
    bootstrap: Bootstrap = BOOTSTRAP,
    device: str = "cpu",
    rlhf_clips: str | Path | None = None,
    rlhf_preferences: str | Path | None = None,
) -> pd.DataFrame:
    """Run the grid into ``out`` (reusing finished runs) and write Table 2 and the figures.

    Every input is checked before the first run (the module docstring says which folders it
    writes and how a killed benchmark is resumed). ``tracks`` default to the preset's; ``seeds``
    (default: each track's seeds in the preset, :meth:`~rl_demo.presets.Preset.for_track`)
    apply to every track. Returns Table 2 (one row per track, scenario and method: RC, IP, DS
    mean and std over seeds, the seeds that learned, the IQM of DS and RC with their CIs:
    :func:`rl_demo.stats.method_table`); ``bootstrap`` sets its confidence intervals'
    resamples and seed. ``device`` (``"cpu"``, ``"cuda"``) is where every run's
    policy and r_cog run (refused up front where torch has no such device; in each run's
    ``config.json``). ``rlhf_clips`` (a folder of ``ClipSet.save``) and ``rlhf_preferences``
    (people's answers about it, a CSV): RLHF starts from those clips, and with a CSV learns from
    its answers instead of the simulated annotator's (docs/rl-benchmark.md, "RLHF").
    """
    t0 = time.perf_counter()
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"--preset: unknown preset {preset!r}: choose from "
                             f"{', '.join(PRESETS)}")  # fmt: skip
        preset = PRESETS[preset]
    have = available_scenarios()
    scenarios = _grid_axis(
        have if scenarios is None else scenarios,
        "--scenarios",
        "scenario",
        known=have,
        unknown="{what} {value!r} is not available here",
    )
    methods = _grid_axis(default_methods(preset) if methods is None else methods, "--methods",
                         "method", known=list(METHODS))  # fmt: skip
    for name in methods:
        if not METHODS[name].available():
            raise ValueError(f"--methods: method {name!r} is not built in this version "
                             f"(available: {', '.join(available_methods())})")  # fmt: skip
        if METHODS[name].uses_cog and reward_model is None:
            raise ValueError(f"method {name!r} needs --reward-model DIR (a model folder "
                             "written by `cogreward train-reward`)")  # fmt: skip
        if METHODS[name].needs_dataset and dataset is None:
            raise ValueError(f"method {name!r} needs --dataset ROOT (a dataset with active "
                             "sessions, for the human demonstrations)")  # fmt: skip
    tracks = _grid_axis(preset.tracks if tracks is None else tracks, "--tracks", "track",
                        known=list(TRACKS))  # fmt: skip
    track_seeds = {t: _grid_seeds(preset.for_track(t).seeds if seeds is None else seeds)
                   for t in tracks}  # fmt: skip
    _input_folder(reward_model, "--reward-model",
                  "a model folder written by `cogreward train-reward`")  # fmt: skip
    _input_folder(dataset, "--dataset", "a dataset root (cogreward simulate, or BIDS recordings)")
    out = Path(out)
    rlhf_sha = None
    if rlhf_clips is not None or rlhf_preferences is not None:
        from ..algos.rlhf.preferences import check_rlhf_inputs

        _input_folder(rlhf_clips, "--rlhf-clips", "a clip set written by ClipSet.save")
        env_ids = [SCENARIOS[sc] for sc in scenarios] if "rlhf" in methods else []
        check_rlhf_inputs(rlhf_clips, rlhf_preferences, env_ids)
        rlhf_sha = model_checksum(rlhf_clips)
        if rlhf_preferences is not None:
            rlhf_sha += ":" + io.sha256sum(rlhf_preferences)
    inputs = [p for p in (reward_model, dataset, rlhf_clips, rlhf_preferences) if p is not None]
    check_output(out, inputs)
    check_writable(out)
    check_bench_output(out)
    if reward_model is not None:
        check_reward_model(reward_model, scenarios)
    demo_methods = [m for m in methods if METHODS[m].needs_dataset]
    if demo_methods:
        check_demonstrations(dataset, scenarios, demo_methods)
    elif dataset is not None:
        from cogdata.dataset import Dataset

        Dataset(dataset)  # a dataset root, though no method of this grid reads it
    if scheduler:
        check_scheduler(scheduler)
    device = check_device(device)  # the policy's and r_cog's (--device)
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
            track=tr,
            device=device,
            rlhf_clips=str(Path(rlhf_clips).absolute()) if rlhf_clips else None,
            rlhf_preferences=str(Path(rlhf_preferences).absolute()) if rlhf_preferences else None,
            rlhf_sha256=rlhf_sha,
        )  # fmt: skip
        for tr in tracks
        for sc in scenarios
        for m in methods
        for s in track_seeds[tr]
    ]
    parameters = {
        "preset": asdict(preset), "scenarios": scenarios, "methods": methods,
        "tracks": tracks, "seeds": {t: track_seeds[t] for t in tracks},
        "reward_model_sha256": sha, "n_jobs": n_jobs,
        "scheduler": scheduler, "device": device, "runs": [s.name for s in specs],
    }  # fmt: skip
    with output_lock(resolved(out), what=f"`{TOOL}`"):
        fresh = check_bench_output(out)  # again under the lock: another run may have started
        runs_dir = out / "runs"
        done, todo = {}, []
        for spec in specs:  # every run folder checked before anything is written
            summary = finished_run(runs_dir / spec.name, spec.config(), overwrite=overwrite)
            if summary is None:
                todo.append(spec)
            else:
                done[spec.name] = summary
        made_out = not out.exists()
        try:
            runs_dir.mkdir(parents=True, exist_ok=True)
            if previous_tool(out) != TOOL:  # recognisable from now on, even if killed
                record = provenance(tool=TOOL, inputs=[], seed=None,
                                    parameters={**parameters, "complete": False})  # fmt: skip
                io.write_json(out / PROVENANCE, record)
            for spec in specs:
                remove_stale(runs_dir, temp_prefix(spec.name))
            if done:
                logger.warning("reusing %d finished run(s) in %s", len(done), runs_dir)
            for summary in _run_grid(todo, runs_dir, n_jobs, scheduler, progress):
                name = run_name(summary["scenario"], summary["method"], summary["seed"],
                                summary.get("track", "image"))  # fmt: skip
                done[name] = summary
        except BaseException:
            if fresh and not any(not p.name.startswith(".") for p in _entries(runs_dir)):
                _remove_new_output(out, runs_dir, made_out)  # nothing finished: nothing left
            raise
        runs = pd.DataFrame([done[s.name] for s in specs])
        io.write_text(out / "runs.csv", runs.to_csv(index=False))
        table, references = write_tables(out, runs, scenarios, preset.eval_episodes, bootstrap)
        plot_curves(out / "curves.png", runs_dir, specs)
        plot_attention(out / "attention.png", runs_dir, specs)
        record = provenance(tool=TOOL, inputs=[runs_dir / s.name / "provenance.json"
                                               for s in specs],
                            parameters={**parameters, "complete": True}, seed=None, root=out,
                            duration_s=time.perf_counter() - t0)  # fmt: skip
        io.write_json(out / PROVENANCE, record)
    return table


def write_tables(
    out: Path,
    runs: pd.DataFrame,
    scenarios: Sequence[str],
    eval_episodes: int,
    bootstrap: Bootstrap = BOOTSTRAP,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Write Table 2, the reference drivers and the probability of improvement into ``out``
    from the runs table (:mod:`rl_demo.stats`); returns Table 2 and the references."""
    table = method_table(runs, bootstrap=bootstrap)
    improvement = improvement_table(runs, bootstrap=bootstrap)
    references = reference_table(scenarios, eval_episodes)
    io.write_text(out / "table2.csv", table.to_csv(index=False, float_format="%.4g"))
    io.write_text(out / "table2.md", table2_markdown(table, references, bootstrap=bootstrap))
    io.write_text(out / "improvement.csv",
                  improvement.to_csv(index=False, float_format="%.4g"))  # fmt: skip
    io.write_text(out / "improvement.md", improvement_markdown(improvement, bootstrap))
    io.write_text(out / "references.csv", references.to_csv(index=False, float_format="%.4g"))
    io.write_text(out / "references.md", reference_markdown(references))
    return table, references


def _entries(folder: Path) -> list[Path]:
    return list(folder.iterdir()) if folder.is_dir() else []


def _remove_new_output(out: Path, runs_dir: Path, made_out: bool) -> None:
    """Undo a new output whose grid failed before any run finished (leftovers included)."""
    if made_out:
        shutil.rmtree(out, ignore_errors=True)
        return
    shutil.rmtree(runs_dir, ignore_errors=True)
    (out / PROVENANCE).unlink(missing_ok=True)


def describe(preset: Preset) -> str:
    """One line about a preset for ``--help``: per track, its steps and seeds."""
    parts = []
    for track in preset.tracks:
        seeds = list(preset.for_track(track).seeds)
        parts.append(f"{track} {preset.steps_text(track)} steps, seeds {seeds}")
    return f"{preset.name}: {'; '.join(parts)}, {preset.eval_episodes} eval episodes"
