"""Power analysis for planning a study (``cogreward power``): repeated simulated studies.

For each number of subjects ``n`` and each simulation ``i`` one task (:func:`run_task`):

1. simulate a braking-only dataset of ``n`` subjects (:func:`cogdata.simulate.simulate_dataset`,
   seed :func:`task_seed`) into a scratch folder of its own inside ``OUT`` (removed when the
   task ends);
2. clean it with the default preprocessing (:func:`analysis.preprocess.preprocess_dataset`,
   ``n_jobs=1``, no reports);
3. run the study's tests through the ERP API that ``cogreward erp`` uses
   (:func:`analysis.erp.dataset_epochs`, :func:`analysis.erp.erp_statistics`, without the
   spatio-temporal test and the figures): the trial-level cluster permutation test of active
   vs passive and its group-level (paired) version, each read as the p of the strongest
   positive cluster at Pz overlapping 300-500 ms (1 when there is none), and the pooled
   trial-level latency-RT correlation (r, Pearson p);
4. label the active trials with ``cogreward labels``' function
   (:func:`analysis.erp.run_labels`, default rule) and compare the labels with the simulator's
   true class (``derivatives/simulation/trials.tsv``); read the Bayes ceiling of
   ``simulation.json``;
5. with ``model_accuracy``, export the labelled frames (:func:`cogdata.export.export_frames`)
   and cross-validate the light reward model (:mod:`rewardmodel.train`, subject-grouped, a few
   epochs), its out-of-fold accuracy against the true class.

Each task's row is written to ``OUT/runs/n{n}-sim{i}.json`` (temporary name, then rename) by
the process that runs the study, and ``OUT/power_runs.csv`` is rebuilt from those files after
every task, so a killed run resumes: finished tasks are skipped. ``OUT/provenance.json``
(written before the first task) records the configuration; a different one is refused unless
``overwrite``. The summary (``power.csv``, ``power.md``, ``power.png``) is
:mod:`analysis.power_summary`'s.

Seeds: task ``(n, i)`` of master seed ``s`` draws its simulation, its permutations and its
model's training from ``SeedSequence([s, n, i]).generate_state(1)[0]`` (:func:`task_seed`), so
a task's result does not depend on which other tasks run, on their order or on ``n_jobs``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from cogdata import io as cio
from cogdata.provenance import provenance
from cogdata.safety import (
    OutputError,
    check_writable,
    make_temp_dir,
    output_lock,
    previous_tool,
    remove_stale,
    temp_prefix,
)

logger = logging.getLogger("analysis")

TOOL = "cogreward power"
#: Significance level of every test.
ALPHA = 0.05
#: The window the P3 cluster must overlap (s) and the channel it is read at.
P3_WINDOW_S = (0.3, 0.5)
P3_CHANNEL = "Pz"
#: Bounds of the options.
MAX_SUBJECTS = 500
MAX_SIMULATIONS = 10_000
MAX_JOBS = 256
#: SimulationConfig fields that the tool sets itself (not effect knobs).
RESERVED = ("n_subjects", "seed", "duration_s", "sessions", "realism", "first_date", "extra")
#: The per-task scratch folders' name (``.power-task.partial-<pid>-...``).
SCRATCH = "power-task"
#: What the tool writes in OUT (``--overwrite`` removes these and nothing else).
OUTPUTS = ("provenance.json", "power_runs.csv", "power.csv", "power.md", "power.png")
RUNS = "runs"


# -- the configuration --------------------------------------------------------------------------
def realism_levels() -> tuple[str, ...] | None:
    """The simulator's realism levels, or None when this version's ``SimulationConfig`` has no
    ``realism`` field."""
    from cogdata.simulate import SimulationConfig

    if "realism" not in {f.name for f in dataclasses.fields(SimulationConfig)}:
        return None
    try:
        from cogdata.simulate.realism import REALISM_LEVELS
    except ImportError:
        return None
    return tuple(REALISM_LEVELS)


def _float_fields(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls) if "float" in str(f.type)
            and "tuple" not in str(f.type) and f.name not in RESERVED]  # fmt: skip


def effect_knobs() -> dict[str, str]:
    """The names ``--effect`` accepts: each scalar ``float`` field of
    :class:`~cogdata.simulate.SimulationConfig` (value ``"config"``) and, where the simulator
    has realism levels, each scalar ``float`` field of its ``Realism`` that the config does not
    hold (value ``"realism"``; applied with :func:`dataclasses.replace` to the level)."""
    from cogdata.simulate import SimulationConfig

    knobs = dict.fromkeys(_float_fields(SimulationConfig), "config")
    if realism_levels() is not None:
        from cogdata.simulate.realism import Realism

        for name in _float_fields(Realism):
            knobs.setdefault(name, "realism")
    return knobs


def parse_effects(pairs: Sequence[str] | None) -> dict[str, float]:
    """``["p3_induced_uv=12", ...]`` -> ``{"p3_induced_uv": 12.0}``, checked against
    :func:`effect_knobs` (ValueError, one line, naming the option)."""
    knobs = effect_knobs()
    out: dict[str, float] = {}
    for pair in pairs or ():
        for item in str(pair).replace(",", " ").split():
            name, sep, value = item.partition("=")
            if not sep:
                raise ValueError(f"--effect {item}: give name=value, e.g. p3_induced_uv=12")
            if name not in knobs:
                near = [k for k in knobs if name.split("_")[0] in k][:6] or list(knobs)[:6]
                raise ValueError(f"--effect {name}: not a simulator knob; known: "
                                 f"{', '.join(near)}, ... (see --help)")  # fmt: skip
            try:
                number = float(value)
            except ValueError:
                raise ValueError(f"--effect {item}: {value!r} is not a number") from None
            if not np.isfinite(number):
                raise ValueError(f"--effect {item}: give a finite number")
            if name in out:
                raise ValueError(f"--effect {name} is given twice: give each knob once")
            out[name] = number
    return out


@dataclass(frozen=True)
class PowerSettings:
    """What decides each task's result (``OUT/provenance.json`` ``configuration``): a run with
    other settings in the same ``OUT`` is refused."""

    duration_s: float = 360.0
    realism: str | None = None
    effects: dict = field(default_factory=dict)
    n_permutations: int = 1000
    seed: int = 0
    model_accuracy: bool = False
    model_epochs: int = 8

    def check(self) -> None:
        """ValueError (one line naming the option) on a setting out of range."""
        if not 20.0 <= float(self.duration_s) <= 3600.0:
            raise ValueError(f"--duration-s {self.duration_s:g}: give 20-3600 s per session")
        if not 100 <= int(self.n_permutations) <= 100_000:
            raise ValueError(f"--n-permutations {self.n_permutations}: give 100-100000")
        if not 0 <= int(self.seed) <= 2**32 - 1:
            raise ValueError(f"--seed {self.seed}: give 0-4294967295")
        if not 1 <= int(self.model_epochs) <= 1000:
            raise ValueError(f"--model-epochs {self.model_epochs}: give 1-1000")
        levels = realism_levels()
        if self.realism is not None and levels is None:
            raise ValueError(f"--realism {self.realism}: this version's simulator has no realism "
                             "levels; leave --realism out")  # fmt: skip
        if self.realism is not None and self.realism not in levels:
            raise ValueError(f"--realism {self.realism}: use one of {', '.join(levels)}")
        parse_effects([f"{k}={v}" for k, v in self.effects.items()])

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["effects"] = dict(sorted(self.effects.items()))
        d["realism"] = self.realism_name()
        return d

    def realism_name(self) -> str | None:
        """The level the simulator uses (the ``SimulationConfig`` default when not given)."""
        if realism_levels() is None:
            return None
        return self.simulation_config(1, 0).realism_level().name

    def simulation_config(self, n_subjects: int, seed: int):
        """The :class:`~cogdata.simulate.SimulationConfig` of a task."""
        from cogdata.simulate import SimulationConfig

        knobs = effect_knobs()
        kwargs = {k: v for k, v in self.effects.items() if knobs.get(k) == "config"}
        on_level = {k: v for k, v in self.effects.items() if knobs.get(k) == "realism"}
        if realism_levels() is not None and (self.realism is not None or on_level):
            from cogdata.simulate.realism import get_realism

            default = next(f.default for f in dataclasses.fields(SimulationConfig)
                           if f.name == "realism")  # fmt: skip
            level = get_realism(self.realism if self.realism is not None else default)
            kwargs["realism"] = dataclasses.replace(level, **on_level) if on_level else level
        return SimulationConfig(n_subjects=int(n_subjects), seed=int(seed),
                                duration_s=float(self.duration_s), sessions="braking",
                                **kwargs)  # fmt: skip


def task_seed(seed: int, n_subjects: int, simulation: int) -> int:
    """The seed of task ``(n_subjects, simulation)``: ``SeedSequence([seed, n, i])``'s first
    32-bit word (simulation, permutations and training all use it)."""
    words = np.random.SeedSequence([int(seed), int(n_subjects), int(simulation)])
    return int(words.generate_state(1, dtype=np.uint32)[0])


def task_name(n_subjects: int, simulation: int) -> str:
    return f"n{int(n_subjects)}-sim{int(simulation)}"


# -- one task --------------------------------------------------------------------------------------
def _p3_cluster_p(clusters: Sequence[Mapping]) -> float:
    """p of the strongest positive (active > passive) cluster at Pz that overlaps 300-500 ms;
    1.0 when no such cluster formed."""
    hits = [c["p"] for c in clusters
            if c.get("channel_or_space") == P3_CHANNEL and c.get("sign") == "positive"
            and c["tmin_s"] <= P3_WINDOW_S[1] and c["tmax_s"] >= P3_WINDOW_S[0]]  # fmt: skip
    return float(min(hits)) if hits else 1.0


def _model_accuracy(root: Path, scratch: Path, labels_tsv: Path, n_subjects: int, seed: int,
                    epochs: int) -> dict:  # fmt: skip
    """Export the labelled frames and cross-validate the light model (subject-grouped, ``epochs``
    at most, one thread): its pooled out-of-fold accuracy against the true class."""
    if n_subjects < 2:
        return {"model_skipped": "the cross-validation needs 2 subjects or more"}
    import torch  # rewardmodel needs torch; imported only here, with --model-accuracy

    from cogdata.export import FrameExport, export_frames
    from rewardmodel import train

    from .erp.run_labels import labels_for_export

    torch.set_num_threads(1)
    out = export_frames(root, labels_for_export(labels_tsv), scratch / "export",
                        unlabelled_every_s=0.0, labels_path=labels_tsv)  # fmt: skip
    export = FrameExport(out)
    folds = min(5, int(n_subjects))
    data = train.load_labelled(export, n_folds=folds)
    config = train.TrainConfig(max_epochs=int(epochs), seed=int(seed), threads=1)
    cv = train.cross_validate(data, "light", n_folds=folds, config=config)
    pred = train.with_manifest(cv.predictions.assign(shuffled=False), export.labelled())
    pred = pred[pred["true_class"] >= 0]
    correct = (pred["probability"] >= 0.5).astype(int) == pred["true_class"].astype(int)
    sim = export.meta.get("simulation") or {}
    return {"model_accuracy": float(correct.mean()) if len(pred) else float("nan"),
            "model_n": int(len(pred)), "model_folds": folds,
            "footprint_ceiling": sim.get("footprint_ceiling")}  # fmt: skip


def run_task(settings: PowerSettings, n_subjects: int, simulation: int, out: str | Path) -> dict:
    """One simulated study (module docstring): its row of ``power_runs.csv``.

    Works in a scratch folder inside ``out`` that it removes, whatever happens. A study that
    fails (no kept trial, a stage that cannot run) gives a row with ``error`` set (one line)
    instead of raising, so that one bad draw does not stop the others; it counts as failed,
    not as a non-detection.
    """
    import mne

    from analysis.erp import dataset_epochs, erp_statistics, run_labels
    from analysis.preprocess import load_config, preprocess_dataset
    from cogdata.simulate import simulate_dataset

    from .checks import one_line

    seed = task_seed(settings.seed, n_subjects, simulation)
    row: dict = {"n_subjects": int(n_subjects), "simulation": int(simulation), "seed": seed,
                 "error": None}  # fmt: skip
    started = time.perf_counter()
    Path(out).mkdir(parents=True, exist_ok=True)  # on a Dask worker without the shared folder
    scratch = make_temp_dir(out, SCRATCH)
    quiet = logging.getLogger("analysis")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # the stages' notes (e.g. no paired test with 1 subject)
    try:
        with mne.utils.use_log_level("error"), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # thousands of transient datasets: their notes
            root = simulate_dataset(scratch / "dataset",
                                    settings.simulation_config(n_subjects, seed))  # fmt: skip
            row["simulate_s"] = round(time.perf_counter() - started, 2)
            t = time.perf_counter()
            outcomes = preprocess_dataset(root, load_config(), n_jobs=1, report=False)
            row["n_recordings"] = len(outcomes)
            failed = [o for o in outcomes if o.status != "done"]
            row["preprocess_s"] = round(time.perf_counter() - t, 2)
            if failed:
                raise ValueError(f"preprocessing failed for {failed[0].recording}: "
                                 f"{failed[0].error}")  # fmt: skip
            t = time.perf_counter()
            row.update(_erp_outcomes(root, settings, seed, dataset_epochs, erp_statistics))
            summary = run_labels(root)
            agree = summary.get("agreement_with_simulation") or {}
            row["labels_accuracy"] = agree.get("accuracy", float("nan"))
            row["labels_n"] = int(agree.get("n", 0))
            ceiling = cio.read_json(root / "derivatives" / "simulation" / "simulation.json")
            ceiling = ceiling.get("bayes_ceiling", {})
            row["bayes_ceiling"] = ceiling.get("active_gaze_on_lead", float("nan"))
            row["bayes_ceiling_active"] = ceiling.get("active", float("nan"))
            row["analysis_s"] = round(time.perf_counter() - t, 2)
            if settings.model_accuracy:
                t = time.perf_counter()
                labels_tsv = root / "derivatives" / "erp" / "labels.tsv"
                row.update(_model_accuracy(root, scratch, labels_tsv, n_subjects, seed,
                                           settings.model_epochs))  # fmt: skip
                row["model_s"] = round(time.perf_counter() - t, 2)
    except Exception as exc:  # noqa: BLE001 - one failed draw is a row, not the end of the run
        row["error"] = one_line(exc)[:300]
    finally:
        quiet.setLevel(level)
        shutil.rmtree(scratch, ignore_errors=True)
    if row["error"]:
        logger.warning("%s failed: %s", task_name(n_subjects, simulation), row["error"])
    row["task_s"] = round(time.perf_counter() - started, 2)
    return row


def _erp_outcomes(root, settings, seed, dataset_epochs, erp_statistics) -> dict:
    epochs, trials = dataset_epochs(root)
    if epochs is None:
        raise ValueError(f"no trial is kept after the gaze and artifact checks ({len(trials)} "
                         "trials)")  # fmt: skip
    stats, _ = erp_statistics(epochs, n_permutations=int(settings.n_permutations), seed=seed,
                              spatial=False, verbose="error")  # fmt: skip
    lat = stats["latency_rt"]
    paired = stats["paired_cluster_test"]
    return {
        "n_trials": int(len(trials)), "n_trials_kept": int(len(epochs)),
        "cluster_p": _p3_cluster_p(stats["cluster_test"]["clusters"]),
        "paired_p": float("nan") if paired.get("skipped") else _p3_cluster_p(paired["clusters"]),
        "paired_min_p": paired.get("min_p", float("nan")),
        "latency_r": lat.get("r") if lat.get("r") is not None else float("nan"),
        "latency_p": lat.get("p") if lat.get("p") is not None else float("nan"),
        "latency_n": int(lat.get("n") or 0),
    }  # fmt: skip


# -- OUT: provenance, resume, rows ----------------------------------------------------------------
def _differences(old: Mapping, new: Mapping) -> list[str]:
    keys = sorted(set(old) | set(new))
    return [f"{k} {json.dumps(old.get(k))} -> {json.dumps(new.get(k))}"
            for k in keys if old.get(k) != new.get(k)]  # fmt: skip


def check_out(out: Path, configuration: Mapping, *, overwrite: bool) -> bool:
    """Refuse an ``OUT`` this tool may not use; True when it resumes a previous run.

    Allowed: a new or empty folder, or a previous ``cogreward power`` output (its
    ``provenance.json`` names the tool) of the same configuration (resumed), or of another
    one with ``overwrite`` (its outputs are removed by :func:`_clear`, before the first task).
    """
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise OutputError(out, "--out exists and is not a folder: choose another --out")
    if not out.exists() or not any(out.iterdir()):
        return False
    found = previous_tool(out)
    if found != TOOL:
        said = f"its provenance.json names {found!r}" if found else "it has no provenance.json"
        raise OutputError(out, f"is not an output of `{TOOL}` ({said}): give a new or empty "
                          "--out, or a previous power output to resume")  # fmt: skip
    old = cio.read_json(out / "provenance.json").get("configuration", {})
    new = json.loads(json.dumps(dict(configuration)))
    if old == new:
        return True
    if not overwrite:
        raise OutputError(out, "was made with another configuration ("
                          + "; ".join(_differences(old, new)) + "): choose another --out, or "
                          "pass --overwrite to discard its runs and start again")  # fmt: skip
    return False


def _clear(out: Path) -> None:
    """Remove what this tool wrote in ``out`` (nothing else)."""
    runs = out / RUNS
    if runs.is_dir() and not runs.is_symlink():
        for path in runs.glob("n*-sim*.json"):
            path.unlink()
        for path in runs.glob(".n*-sim*.json.*.tmp"):
            path.unlink()
        if not any(runs.iterdir()):
            runs.rmdir()
    for name in OUTPUTS:
        (out / name).unlink(missing_ok=True)


def read_runs(out: str | Path) -> pd.DataFrame:
    """Every finished task's row in ``out/runs/``, sorted by subjects and simulation."""
    rows = []
    for path in sorted((Path(out) / RUNS).glob("n*-sim*.json")):
        try:
            rows.append(cio.read_json(path))
        except Exception:  # noqa: BLE001 - an unreadable row is redone
            logger.warning("%s is unreadable: the task is run again", path)
            path.unlink(missing_ok=True)
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    return table.sort_values(["n_subjects", "simulation"], ignore_index=True)


def _finished(runs: pd.DataFrame) -> set[tuple[int, int]]:
    if runs.empty:
        return set()
    pairs = zip(runs["n_subjects"].astype(int), runs["simulation"].astype(int), strict=True)
    return set(pairs)


def _write_row(out: Path, row: Mapping) -> None:
    cio.write_json(out / RUNS / f"{task_name(row['n_subjects'], row['simulation'])}.json", row)
    cio.write_text(out / "power_runs.csv", read_runs(out).to_csv(index=False))


# -- the whole analysis ---------------------------------------------------------------------------
def _results(tasks, settings, out, n_jobs, scheduler) -> Iterator[dict]:
    """Each task's row as it finishes (joblib processes, or tasks on the Dask cluster)."""
    if scheduler is None:
        from joblib import Parallel, delayed

        jobs = (delayed(run_task)(settings, n, i, str(out)) for n, i in tasks)
        yield from Parallel(n_jobs=min(int(n_jobs), max(len(tasks), 1)),
                            return_as="generator_unordered")(jobs)  # fmt: skip
        return
    import uuid

    from dask.distributed import Client, as_completed

    from cogdata.scheduler import SCHEDULER_TIMEOUT_S

    token = uuid.uuid4().hex[:8]
    with Client(scheduler, timeout=SCHEDULER_TIMEOUT_S) as client:
        futures = [client.submit(run_task, settings, n, i, str(out), pure=False,
                                 key=f"power-{task_name(n, i)}-{token}")
                   for n, i in tasks]  # fmt: skip
        for future in as_completed(futures):
            yield future.result()


def run_power(
    out: str | Path,
    subjects: Sequence[int],
    *,
    n_sim: int = 50,
    settings: PowerSettings | None = None,
    n_jobs: int = 1,
    scheduler: str | None = None,
    overwrite: bool = False,
    progress: bool = False,
    on_row: Callable[[dict], None] | None = None,
) -> pd.DataFrame:
    """Run every missing task of ``subjects`` x ``n_sim`` into ``out`` and write the summary.

    Parameters
    ----------
    out : path
        The output folder: new, empty, or a previous output of this tool to resume.
    subjects : sequence of int
        Numbers of subjects, each 1-:data:`MAX_SUBJECTS`, each once.
    n_sim : int
        Simulated studies per number of subjects.
    settings : PowerSettings
        What decides a task's result (checked; recorded in ``provenance.json``).
    n_jobs, scheduler : int, str | None
        Tasks at once in local processes (joblib), or the Dask scheduler that runs them
        (checked before anything is written).
    overwrite : bool
        Discard a previous output of another configuration in ``out``.

    Returns
    -------
    pandas.DataFrame
        ``power.csv``: one row per number of subjects (:func:`analysis.power_summary.aggregate`).
    """
    from tqdm.auto import tqdm

    from .power_summary import write_summary

    started = time.perf_counter()
    settings = settings or PowerSettings()
    settings.check()
    subjects = [int(n) for n in subjects]
    if not subjects or any(not 1 <= n <= MAX_SUBJECTS for n in subjects):
        raise ValueError(f"--subjects {','.join(map(str, subjects))}: give numbers of subjects "
                         f"in 1-{MAX_SUBJECTS}, e.g. 10,20,40")  # fmt: skip
    if len(set(subjects)) != len(subjects):
        raise ValueError(f"--subjects {','.join(map(str, subjects))}: give each number once")
    if not 1 <= int(n_sim) <= MAX_SIMULATIONS:
        raise ValueError(f"--n-sim {n_sim}: give 1-{MAX_SIMULATIONS}")
    if not 1 <= int(n_jobs) <= MAX_JOBS:
        raise ValueError(f"--n-jobs {n_jobs}: give 1-{MAX_JOBS}")
    if scheduler is not None:
        from cogdata.scheduler import check_scheduler

        check_scheduler(scheduler)  # before anything is written
    out = Path(out).absolute()
    configuration = settings.to_dict()
    check_writable(out)
    resumed = check_out(out, configuration, overwrite=overwrite)
    with output_lock(out, what=f"`{TOOL}`"):  # the lock file is beside OUT
        resumed = check_out(out, configuration, overwrite=overwrite)  # again, under the lock
        if not resumed:
            _clear(out)
        out.mkdir(exist_ok=True)
        remove_stale(out, temp_prefix(SCRATCH))
        record = provenance(tool=TOOL, inputs=[], parameters={
            "subjects": subjects, "n_sim": int(n_sim), "n_jobs": int(n_jobs),
            "scheduler": scheduler, "alpha": ALPHA, "p3_window_s": list(P3_WINDOW_S),
            "p3_channel": P3_CHANNEL, "task_seed": "SeedSequence([seed, n, i]).generate_state(1)",
        }, seed=settings.seed)  # fmt: skip
        record["configuration"] = configuration
        cio.write_json(out / "provenance.json", record)
        done = read_runs(out)
        finished = _finished(done)
        tasks = [(n, i) for n in subjects for i in range(int(n_sim)) if (n, i) not in finished]
        total = len(subjects) * int(n_sim)
        with tqdm(total=total, initial=total - len(tasks), desc="power", unit="study",
                  disable=not progress) as bar:  # fmt: skip
            for row in _results(tasks, settings, out, n_jobs, scheduler):
                _write_row(out, row)
                if on_row is not None:
                    on_row(row)
                bar.update()
        runs = read_runs(out)
        if not runs.empty:
            cio.write_text(out / "power_runs.csv", runs.to_csv(index=False))
        table = write_summary(out, runs, configuration, alpha=ALPHA)
        record["duration_s"] = round(time.perf_counter() - started, 3)
        record["tasks_run"] = len(tasks)
        record["tasks_reused"] = total - len(tasks)
        cio.write_json(out / "provenance.json", record)
    table.attrs.update(tasks_run=len(tasks), tasks_reused=total - len(tasks),
                       wall_s=time.perf_counter() - started)  # fmt: skip
    return table
