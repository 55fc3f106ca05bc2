"""Hostile and careless input to ``cogreward bench-rl`` (the hostile-input issue, bench-rl part).

Every refused case asserts exit code 2, exactly one stderr line naming the file or the option,
no traceback, no temporary or lock file named, every input byte-identical afterwards and
nothing left beside the output. Each refusal is found before the first run trains. The cases
marked "regression" already passed before this issue; every other one failed on the code
before it (most exited 0 after replacing or deleting something, or trained the grid first).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import pytest
from hostile import error_lines, listing, run_cli, tree_digest

pytest.importorskip("gymnasium")
pytest.importorskip("highway_env")
pytest.importorskip("stable_baselines3")

from test_rl_bench import TINY  # noqa: E402  (150 training steps, one evaluation episode)

from cogdata.safety import output_lock, resolved, temp_prefix  # noqa: E402
from rl_demo import bench  # noqa: E402
from rl_demo.bench import grid  # noqa: E402  (the grid looks run_one up there)
from rl_demo.presets import PRESETS  # noqa: E402

#: The same with another configuration (10 more steps).
OTHER = TINY.replace(name="other", total_timesteps=160)
GRID = {"preset": TINY, "methods": ["vanilla"], "scenarios": ["braking"], "progress": False}


@pytest.fixture(autouse=True)
def tiny_presets(monkeypatch):
    """``--preset tiny`` and ``--preset other`` on the command line."""
    monkeypatch.setitem(PRESETS, "tiny", TINY)
    monkeypatch.setitem(PRESETS, "other", OTHER)


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished benchmark (tiny preset, vanilla on braking, seed 0), copied by the tests."""
    out = tmp_path_factory.mktemp("bench-finished") / "out"
    bench.run_benchmark(out, **GRID)
    return out


# -- refused cases ---------------------------------------------------------------------------
@dataclass
class BenchCase:
    """``setup(ctx)`` prepares the case and returns the arguments after ``bench-rl``; the run
    must exit 2 with one stderr line containing every string of ``names``."""

    setup: Callable[[dict], list]
    names: tuple[str, ...]
    needs_read_only: bool = False
    max_s: float | None = None


def _args(out, *extra, methods: str = "vanilla", scenarios: str = "braking") -> list:
    return ["--out", out, "--preset", "tiny", "--methods", methods, "--scenarios", scenarios,
            "-q", *extra]  # fmt: skip


def _input(ctx: dict, path: Path) -> Path:
    ctx["inputs"].append(path)
    return path


def _user_results(ctx: dict, *, provenance: dict | None = None) -> Path:
    """A folder of the user's with a ``runs/`` subfolder (and their own table and notes)."""
    folder = ctx["tmp"] / "results"
    (folder / "runs" / "braking-vanilla-seed0").mkdir(parents=True)
    (folder / "runs" / "braking-vanilla-seed0" / "thesis.tex").write_text("months of work\n")
    (folder / "table2.csv").write_text("my,own,table\n")
    (folder / "runs.csv").write_text("my runs\n")
    if provenance is not None:
        (folder / "provenance.json").write_text(json.dumps(provenance))
    return _input(ctx, folder)


def _finished_copy(ctx: dict) -> Path:
    out = ctx["tmp"] / "bench"
    shutil.copytree(ctx["finished"], out, symlinks=True)
    return _input(ctx, out)


def _foreign_run_folder(ctx: dict) -> list:
    """A recognised output whose runs/ holds a folder of the user's named like a run."""
    out = _finished_copy(ctx)
    (out / "runs" / "braking-vanilla-seed1").mkdir()
    (out / "runs" / "braking-vanilla-seed1" / "thesis.tex").write_text("months of work\n")
    return _args(out, "--seeds", "0,1")


def _foreign_file_in_redone_run(ctx: dict) -> list:
    """--overwrite redoes a finished run made with another configuration: a file the benchmark
    did not write inside it must not be deleted with it."""
    out = _finished_copy(ctx)
    (out / "runs" / "braking-vanilla-seed0" / "thesis.tex").write_text("months of work\n")
    return [a if a != "tiny" else "other" for a in _args(out, "--overwrite")]


def _runs_link(ctx: dict) -> list:
    out = _finished_copy(ctx)
    shutil.rmtree(out / "runs")
    (out / "runs").symlink_to(_input(ctx, ctx["outside"]))
    return _args(out)


def _runs_file(ctx: dict) -> list:
    out = _finished_copy(ctx)
    shutil.rmtree(out / "runs")
    (out / "runs").write_text("not a folder\n")
    return _args(out)


def _out_file(ctx: dict) -> list:
    path = _input(ctx, ctx["tmp"] / "notes.txt")
    path.write_text("my notes\n")
    return _args(path)


def _model_copy(ctx: dict, edit: Callable[[Path], None] | None = None) -> Path:
    model = ctx["tmp"] / "model"
    shutil.copytree(ctx["model"], model)
    if edit is not None:
        edit(model)
    return _input(ctx, model)


def _with_model(model_edit: Callable[[Path], None] | None):
    def setup(ctx: dict) -> list:
        model = _model_copy(ctx, model_edit)
        return _args(ctx["tmp"] / "out", "--reward-model", model, methods="vanilla,ours")

    return setup


def _broken_json(model: Path) -> None:
    (model / "model.json").write_text("{")


def _threshold_edited(model: Path) -> None:
    meta = json.loads((model / "model.json").read_text())
    meta["threshold"] = 0.05
    (model / "model.json").write_text(json.dumps(meta))


def _not_a_model(ctx: dict) -> list:
    folder = _input(ctx, ctx["tmp"] / "empty-model")
    folder.mkdir()
    return _args(ctx["tmp"] / "out", "--reward-model", folder, methods="vanilla,ours")


def _weights_link_outside(ctx: dict) -> list:
    other = ctx["outside"] / "model"
    shutil.copytree(ctx["model"], other)
    model = _model_copy(ctx)
    (model / "model.safetensors").unlink()
    (model / "model.safetensors").symlink_to(other / "model.safetensors")
    _input(ctx, ctx["outside"])
    return _args(ctx["tmp"] / "out", "--reward-model", model, methods="vanilla,ours")


def _model_is_file(ctx: dict) -> list:
    path = _input(ctx, ctx["tmp"] / "model.json")
    shutil.copy(ctx["model"] / "model.json", path)
    return _args(ctx["tmp"] / "out", "--reward-model", path, methods="vanilla,ours")


def _with_dataset(dataset_of: Callable[[dict], Path], out_of=None):
    def setup(ctx: dict) -> list:
        dataset = dataset_of(ctx)
        out = out_of(ctx) if out_of else ctx["tmp"] / "out"
        return _args(out, "--dataset", dataset, methods="vanilla,bc")

    return setup


def _empty_dataset(ctx: dict) -> Path:
    folder = _input(ctx, ctx["tmp"] / "not-a-dataset")
    folder.mkdir()
    return folder


def _locked(ctx: dict) -> list:
    out = ctx["tmp"] / "out"
    ctx["stack"].enter_context(output_lock(resolved(out)))
    return _args(out)


def _read_only(ctx: dict) -> list:
    return _args(ctx["read_only"](ctx["tmp"] / "ro") / "out")


UNREACHABLE = "tcp://127.0.0.1:1"

BENCH_CASES = {
    # 1. an output is recognised by its provenance, never by having a runs/ folder
    "foreign_folder_with_runs": BenchCase(
        lambda c: _args(_user_results(c)), ("results", "provenance.json", "--out")),
    "foreign_folder_with_runs_overwrite": BenchCase(
        lambda c: _args(_user_results(c), "--overwrite"), ("results", "provenance.json")),
    "other_tool_with_runs": BenchCase(
        lambda c: _args(_user_results(c, provenance={"tool": "cogreward train-reward"})),
        ("results", "cogreward train-reward")),
    "foreign_run_folder": BenchCase(_foreign_run_folder, ("braking-vanilla-seed1",)),
    "foreign_file_in_redone_run": BenchCase(_foreign_file_in_redone_run, ("thesis.tex",)),
    "runs_is_a_link": BenchCase(_runs_link, ("runs", "link")),
    "runs_is_a_file": BenchCase(_runs_file, ("runs", "not a folder")),
    "out_is_a_file": BenchCase(_out_file, ("notes.txt", "--out")),
    # 2. repeated grid entries
    "seeds_repeated": BenchCase(lambda c: _args(c["tmp"] / "out", "--seeds", "0,0"),
                                ("--seeds", "0")),
    "methods_repeated": BenchCase(lambda c: _args(c["tmp"] / "out", methods="vanilla,vanilla"),
                                  ("--methods", "vanilla")),
    "scenarios_repeated": BenchCase(
        lambda c: _args(c["tmp"] / "out", scenarios="braking,braking"),
        ("--scenarios", "braking")),
    # 3. the scheduler is checked first, quickly
    "scheduler_unreachable": BenchCase(
        lambda c: _args(c["tmp"] / "out", "--scheduler", UNREACHABLE),
        ("--scheduler", UNREACHABLE), max_s=15.0),
    "scheduler_not_an_address": BenchCase(
        lambda c: _args(c["tmp"] / "out", "--scheduler", "my-cluster"),
        ("--scheduler", "my-cluster"), max_s=5.0),
    # 4. every input of the grid is checked before the first run
    "reward_model_not_a_model": BenchCase(_not_a_model, ("model.json",)),
    "reward_model_broken_json": BenchCase(_with_model(_broken_json), ("model.json",)),
    "reward_model_edited": BenchCase(_with_model(_threshold_edited), ("threshold",)),
    "reward_model_weights_link_outside": BenchCase(_weights_link_outside, ("weights.file",)),
    "reward_model_is_a_file": BenchCase(_model_is_file, ("--reward-model", "model.json")),
    "reward_model_missing": BenchCase(
        lambda c: _args(c["tmp"] / "out", "--reward-model", c["tmp"] / "nowhere",
                        methods="vanilla,ours"), ("--reward-model", "nowhere")),
    "dataset_missing": BenchCase(_with_dataset(lambda c: c["tmp"] / "nowhere"),
                                 ("--dataset", "nowhere")),
    # 5. more
    "unknown_method": BenchCase(lambda c: _args(c["tmp"] / "out", methods="vanilla,nope"),
                                ("--methods", "nope")),
    "methods_empty": BenchCase(lambda c: _args(c["tmp"] / "out", methods=""), ("--methods",)),
    "methods_trailing_comma": BenchCase(lambda c: _args(c["tmp"] / "out", methods="vanilla,"),
                                        ("--methods",)),
    "unknown_scenario": BenchCase(lambda c: _args(c["tmp"] / "out", scenarios="mars"),
                                  ("--scenarios", "mars")),
    "scenarios_empty": BenchCase(lambda c: _args(c["tmp"] / "out", scenarios=""),
                                 ("--scenarios",)),
    "locked_by_another_run": BenchCase(_locked, ("being written by another run",)),
    # regression: refused before the issue too (the range was shown as [0, 4.29497e+09] until
    # describe_range wrote whole numbers in full, a change made beside this one)
    "seeds_negative": BenchCase(lambda c: _args(c["tmp"] / "out", "--seeds", "-1"),
                                ("--seeds", "[0, 4294967295]")),
    "seeds_empty": BenchCase(lambda c: _args(c["tmp"] / "out", "--seeds", ""), ("--seeds",)),
    "seeds_nan": BenchCase(lambda c: _args(c["tmp"] / "out", "--seeds", "nan"), ("--seeds",)),
    "seeds_huge": BenchCase(lambda c: _args(c["tmp"] / "out", "--seeds", "1e30"), ("--seeds",)),
    "n_jobs_zero": BenchCase(lambda c: _args(c["tmp"] / "out", "--n-jobs", "0"), ("--n-jobs",)),
    "n_jobs_huge": BenchCase(lambda c: _args(c["tmp"] / "out", "--n-jobs", "100000"),
                             ("--n-jobs",)),
    "unknown_preset": BenchCase(
        lambda c: [a if a != "tiny" else "quick" for a in _args(c["tmp"] / "out")],
        ("--preset", "quick")),
    "dataset_not_a_dataset": BenchCase(_with_dataset(_empty_dataset),
                                       ("dataset_description.json",)),
    "out_is_reward_model": BenchCase(
        lambda c: _args(_model_copy(c), "--reward-model", c["tmp"] / "model", "--overwrite",
                        methods="vanilla,ours"), ("is the input",)),
    "out_contains_reward_model": BenchCase(
        lambda c: _args(c["tmp"], "--reward-model", _model_copy(c), methods="vanilla,ours"),
        ("contains the input",)),
    "out_inside_dataset": BenchCase(
        _with_dataset(lambda c: _input(c, c["root"]), lambda c: c["root"] / "bench"),
        ("lies inside the input",)),
    "read_only_location": BenchCase(_read_only, ("not writable",), needs_read_only=True),
}  # fmt: skip


@pytest.mark.parametrize("case", list(BENCH_CASES), ids=list(BENCH_CASES))
def test_bench_rl_refuses(case, finished, pair_model, tiny_root, outside, read_only, tmp_path,
                          capsys):  # fmt: skip
    spec = BENCH_CASES[case]
    work = tmp_path / "work"
    work.mkdir()
    with ExitStack() as stack:
        ctx = {"tmp": work, "finished": finished, "model": pair_model, "root": tiny_root,
               "outside": outside, "read_only": read_only, "stack": stack,
               "inputs": [pair_model, tiny_root]}  # fmt: skip
        args = spec.setup(ctx)
        before = tree_digest(tmp_path, *ctx["inputs"])  # every path and its bytes
        t0 = time.perf_counter()
        code, out, err = run_cli(["bench-rl", *args], capsys)
        took = time.perf_counter() - t0
        after = tree_digest(tmp_path, *ctx["inputs"])  # before a lock of the case is released
    assert code == 2, out + err
    assert "Traceback" not in out + err
    lines = error_lines(err)
    assert len(lines) == 1, err
    assert all(name in lines[0] for name in spec.names), lines[0]
    assert ".lock" not in lines[0] and ".partial-" not in lines[0], lines[0]
    assert after == before
    if spec.max_s is not None:
        assert took < spec.max_s, f"took {took:.1f} s"


# -- handled, not refused ----------------------------------------------------------------------
def test_help_shows_the_seed_range(capsys):
    code, out, _ = run_cli(["bench-rl", "--help"], capsys)
    assert code == 0
    assert "0-4294967295" in " ".join(out.split())


def test_a_recognised_output_is_resumed_and_the_users_files_kept(finished, tmp_path, capsys,
                                                                  monkeypatch):  # fmt: skip
    """A previous output of bench-rl (its provenance.json) is resumed without --overwrite: the
    finished run reused, a file of the user's inside it and beside it kept."""
    out = tmp_path / "bench"
    shutil.copytree(finished, out)
    (out / "runs" / "braking-vanilla-seed0" / "thesis.tex").write_text("months of work\n")
    (out / "notes.md").write_text("mine\n")

    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was redone")

    monkeypatch.setattr(grid, "run_one", no_training)
    code, _, err = run_cli(["bench-rl", *_args(out)], capsys)
    assert code == 0, err
    assert (out / "runs" / "braking-vanilla-seed0" / "thesis.tex").read_text() == "months of work\n"
    assert (out / "notes.md").read_text() == "mine\n"
    assert bench.previous_tool(out) == bench.TOOL


def test_a_failed_fresh_benchmark_leaves_nothing(tmp_path, monkeypatch):
    """A grid that fails before any run finished leaves no OUT, no empty OUT/runs."""

    def broken(*args, **kwargs):
        raise RuntimeError("the first run failed")

    monkeypatch.setattr(grid, "run_one", broken)
    out = tmp_path / "new" / "out"
    with pytest.raises(RuntimeError, match="first run failed"):
        bench.run_benchmark(out, **GRID)
    assert listing(tmp_path) == []


_KILLED = """
import os, sys
from rl_demo import bench
from rl_demo.bench import grid
from rl_demo.presets import PRESETS

real = bench.run_one
calls = []

def run_then_die(spec, runs_dir, progress=False):
    calls.append(spec.name)
    if len(calls) > 1:
        os._exit(9)  # as SIGKILL: no cleanup, no finally blocks
    return real(spec, runs_dir, progress)

grid.run_one = run_then_die  # where the grid looks it up
preset = PRESETS["smoke"].replace(**{kwargs})
bench.run_benchmark(sys.argv[1], preset=preset, methods=["vanilla"], scenarios=["braking"],
                    seeds=[0, 1], progress=False)
"""


def _killed(out: Path, *, after_runs: int) -> None:
    """Run the tiny grid (vanilla, seeds 0 and 1) in a subprocess that dies as if SIGKILLed
    when run ``after_runs + 1`` starts."""
    names = ("name", "total_timesteps", "eval_episodes", "route_length_m", "attention_frames")
    fields = {k: getattr(TINY, k) for k in (*names, "td3")}
    script = textwrap.dedent(_KILLED).replace("{kwargs}", repr(fields))
    script = script.replace("len(calls) > 1", f"len(calls) > {after_runs}")
    proc = subprocess.run([sys.executable, "-c", script, str(out)], capture_output=True,
                          text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 9, proc.stderr


def test_a_benchmark_killed_before_its_first_run_is_recognised(tmp_path):
    """Killed before any run finished: OUT holds the provenance written at the start (not yet
    complete) and an empty runs/, and is recognised as the benchmark's (resumable)."""
    out = tmp_path / "out"
    _killed(out, after_runs=0)
    record = json.loads((out / "provenance.json").read_text())
    assert record["tool"] == bench.TOOL and record["parameters"]["complete"] is False
    assert record["parameters"]["runs"] == ["braking-vanilla-seed0", "braking-vanilla-seed1"]
    assert listing(out) == ["provenance.json", "runs"] and listing(out / "runs") == []
    assert bench.check_bench_output(out) is False  # resumed, not refused, not new


@pytest.mark.slow
def test_a_killed_first_benchmark_is_recognised_and_resumed(tmp_path, monkeypatch):
    """A first benchmark killed after one of its runs: OUT already carries the benchmark's
    provenance (written at the start), so the rerun resumes it (without --overwrite), reuses
    the finished run and does the rest; a foreign folder never gets this far."""
    out = tmp_path / "out"
    _killed(out, after_runs=1)
    record = json.loads((out / "provenance.json").read_text())
    assert record["tool"] == bench.TOOL and record["parameters"]["complete"] is False
    assert "braking-vanilla-seed0" in listing(out / "runs")
    real, redone = bench.run_one, []

    def only_the_rest(spec, runs_dir, progress=False):
        assert spec.name != "braking-vanilla-seed0", "a finished run was redone"
        redone.append(spec.name)
        return real(spec, runs_dir, progress)

    monkeypatch.setattr(grid, "run_one", only_the_rest)
    bench.run_benchmark(out, **{**GRID, "seeds": [0, 1]})
    assert redone == ["braking-vanilla-seed1"]
    assert listing(out / "runs") == ["braking-vanilla-seed0", "braking-vanilla-seed1"]
    record = json.loads((out / "provenance.json").read_text())
    assert record["tool"] == bench.TOOL and record["parameters"]["complete"] is True


def test_the_scheduler_is_checked_before_any_work(tmp_path):
    """An unreachable scheduler is found in seconds (not distributed's 30 s), before OUT is
    made; a live one passes the check."""
    distributed = pytest.importorskip("dask.distributed")

    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="--scheduler"):
        bench.check_scheduler(UNREACHABLE, timeout_s=1.0)
    assert time.perf_counter() - t0 < 5
    with distributed.LocalCluster(n_workers=1, processes=False, protocol="tcp://",
                                  dashboard_address=None) as cluster:  # fmt: skip
        bench.check_scheduler(cluster.scheduler_address, timeout_s=5.0)


def test_untouched_inputs_pass_the_grid_checks(pair_model, tiny_root):
    """The checks refuse broken inputs, not good ones."""
    bench.check_reward_model(pair_model, ["braking"])
    bench.check_demonstrations(tiny_root, ["braking"], ["bc"])


def test_dead_leftovers_are_removed_and_live_ones_kept(finished, tmp_path, monkeypatch):
    """Inside a recognised output only the benchmark's own leftovers of dead runs go."""
    import os

    out = tmp_path / "bench"
    shutil.copytree(finished, out)
    dead = out / "runs" / f"{temp_prefix('braking-vanilla-seed0')}999999999-abc"
    live = out / "runs" / f"{temp_prefix('braking-vanilla-seed0')}{os.getpid()}-def"
    for d in (dead, live):
        d.mkdir()
        (d / "config.json").write_text("{}")
    monkeypatch.setattr(grid, "run_one", lambda *a, **k: pytest.fail("a run was redone"))
    bench.run_benchmark(out, **GRID)
    assert not dead.exists() and live.is_dir()
