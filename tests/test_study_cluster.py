"""A study on a Dask cluster (issue 23): ``simulate --scheduler`` checks its address before
writing anything and gives the bytes of a local run; ``bench/bench_study.py``'s model."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import time
from pathlib import Path

import pytest
from hostile import error_lines, run_cli, tree_digest

from cogdata.simulate import SimulationConfig, simulate_dataset

UNREACHABLE = "tcp://127.0.0.1:1"  # nothing listens on port 1
BENCH = Path(__file__).resolve().parents[1] / "bench" / "bench_study.py"


def _bench():
    spec = importlib.util.spec_from_file_location("bench_study", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _tree(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.mark.parametrize("address", [UNREACHABLE, "my-cluster"])
def test_simulate_refuses_a_bad_scheduler_before_writing_anything(tmp_path, capsys, address):
    """One line naming ``--scheduler`` and the address, within seconds; nothing written."""
    pytest.importorskip("dask.distributed")
    before = tree_digest(tmp_path)
    out = tmp_path / "new" / "dataset"
    started = time.perf_counter()
    code, stdout, err = run_cli(
        ["simulate", "--out", out, "--subjects", "1", "--duration-s", "20", "--scheduler",
         address, "-q"], capsys,
    )  # fmt: skip
    assert time.perf_counter() - started < 10.0
    assert code == 2, stdout + err
    lines = error_lines(err)
    assert len(lines) == 1 and f"--scheduler {address}" in lines[0], err
    assert "Traceback" not in stdout + err
    assert tree_digest(tmp_path) == before and not (tmp_path / "new").exists()


def test_a_participant_folder_the_workers_kept_is_one_line(tmp_path, monkeypatch):
    """A worker that wrote to a disk of its own (no shared file system): one line saying so,
    and nothing at ``out``."""
    import cogdata.simulate.dataset as sim

    def on_a_worker_disk(config, work, n_jobs, scheduler, progress):
        return [{"subject_dir": str(tmp_path / "elsewhere" / "sub-01")}]

    monkeypatch.setattr(sim, "_run_subjects", on_a_worker_disk)
    import cogdata.scheduler

    monkeypatch.setattr(cogdata.scheduler, "check_scheduler", lambda address: None)
    config = SimulationConfig(n_subjects=1, duration_s=20.0, sessions="braking")
    with pytest.raises(ValueError, match="shared with the workers") as info:
        simulate_dataset(tmp_path / "out", config, scheduler="tcp://cluster:8786")
    assert "\n" not in str(info.value) and "--scheduler tcp://cluster:8786" in str(info.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_dask_cluster_gives_the_bytes_of_n_jobs_1(tmp_path):
    """1 participant x 4 sessions x 20 s on a worker process of a LocalCluster: the same bytes
    as ``n_jobs=1`` in this process, the participant ran as a task on the cluster, and no
    scratch or temporary folder is left beside the dataset."""
    distributed = pytest.importorskip("dask.distributed")
    config = SimulationConfig(n_subjects=1, seed=5, duration_s=20.0, sessions="braking")
    local = simulate_dataset(tmp_path / "local", config, n_jobs=1)
    with (
        distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                 dashboard_address=None) as cluster,
        distributed.Client(cluster) as client,
        distributed.get_task_stream(client=client) as stream,
    ):  # fmt: skip
        on_cluster = simulate_dataset(
            tmp_path / "cluster", config, scheduler=cluster.scheduler_address
        )
    keys = [str(r["key"]) for r in stream.data]
    assert len(keys) == 1 and keys[0].startswith("simulate-sub-01-"), keys
    assert _tree(on_cluster) == _tree(local)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cluster", "local"]


def test_list_schedule_and_its_floor():
    """Greedy list schedule in submission order; the longest task is the floor."""
    bench = _bench()
    assert bench.list_schedule([4.0, 3.0, 3.0, 2.0], 1) == pytest.approx(12.0)
    # 2 workers: 4 | 3, then 3 on the second (free at 3) -> 6, 2 on the first (free at 4) -> 6
    assert bench.list_schedule([4.0, 3.0, 3.0, 2.0], 2) == pytest.approx(6.0)
    assert bench.list_schedule([4.0, 3.0, 3.0, 2.0], 128) == pytest.approx(4.0)
    assert bench.list_schedule([], 8) == 0.0
    # a cold start of 1 s on each worker's first task: 5 | 4, then 3 -> 7, 2 -> 7
    assert bench.list_schedule([4.0, 3.0, 3.0, 2.0], 2, 1.0) == pytest.approx(7.0)
    assert bench.list_schedule([4.0, 3.0, 3.0, 2.0], 128, 1.0) == pytest.approx(5.0)


def test_phase_stats_split_the_overhead():
    """Two workers, three tasks, phase from t=0 to t=10: each part of the overhead as
    defined in the bench's docstring, and the parts add up to wall x workers - sum."""
    bench = _bench()
    rows = [
        {"key": "simulate-a", "worker": "w1", "start": 1.0, "stop": 4.0, "seconds": 3.0},
        {"key": "simulate-b", "worker": "w2", "start": 1.5, "stop": 5.5, "seconds": 4.0},
        {"key": "simulate-c", "worker": "w1", "start": 4.5, "stop": 8.0, "seconds": 3.5},
    ]
    s = bench.phase_stats(rows, 0.0, 10.0, workers=2)
    assert s["n_tasks"] == 3 and s["wall_s"] == pytest.approx(10.0)
    assert s["task_max_s"] == pytest.approx(4.0) and s["task_median_s"] == pytest.approx(3.5)
    assert s["overhead_worker_s"] == pytest.approx(20.0 - 10.5)
    assert s["pre_s"] == pytest.approx(1.0) and s["post_s"] == pytest.approx(2.0)
    assert s["dispatch_per_task_s"] == pytest.approx((0.5 + 0.5) / 3)  # w2's start, w1's gap
    assert s["tail_worker_s"] == pytest.approx(2.5)  # w2 idle from 5.5 to 8
    parts = 2 * (s["pre_s"] + s["post_s"]) + 3 * s["dispatch_per_task_s"] + s["tail_worker_s"]
    assert parts == pytest.approx(s["overhead_worker_s"])
    # first tasks (a, b) took 3.5 s on average, the later one (c) 3.5 s: no cold start
    assert [r["first_on_worker"] for r in rows] == [True, True, False]
    assert s["cold_start_s"] == pytest.approx(0.0) and s["idle_workers_s"] == 0.0
    proj = bench.project(rows, s, (2, 128))
    assert proj["128"] == pytest.approx(1.0 + 4.0 + 1 / 3 + 2.0)  # pre + longest + d + post
    assert proj["2"] >= proj["128"]
    rows[0]["seconds"] = 5.0  # a worker's first task 1 s longer: cold start (5 + 4) / 2 - 3.5
    s = bench.phase_stats(rows, 0.0, 10.0, workers=3)
    assert s["cold_start_s"] == pytest.approx(1.0)
    assert s["idle_workers_s"] == pytest.approx(10.0)  # the third worker never got a task
    # 128 workers: every task is a first; warm times 4, 3, 3.5 (+ d) and each + 1 s cold
    assert bench.project(rows, s, (128,))["128"] == pytest.approx(1.0 + 4.0 + 1.0 + 1 / 3 + 2.0)


def test_bench_refuses_a_non_empty_out(tmp_path, capsys):
    """A non-empty ``--out``: one line naming it, before any cluster starts."""
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(SystemExit) as info:
        _bench().main(["--out", str(tmp_path), "--subjects", "1"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"--out {tmp_path}" in err and "not an empty folder" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.txt"]


@pytest.mark.slow
def test_bench_study_smoke(tmp_path, capsys):
    """1 participant x 4 sessions x 30 s on 2 workers (~1 minute): the table and the JSON, a
    task per participant and per recording, and projections that never beat the floor."""
    pytest.importorskip("dask.distributed")
    out = tmp_path / "out"
    bench = _bench()
    code = bench.main(["--out", str(out), "--subjects", "1", "--duration-s", "30",
                       "--no-report", "-q"])  # fmt: skip
    assert code == 0
    printed = capsys.readouterr().out
    assert "projected wall on 128 workers" in printed and "model:" in printed
    res = json.loads((out / "bench_study.json").read_text())
    assert res["simulate"]["stats"]["n_tasks"] == 1
    assert res["preprocess"]["stats"]["n_tasks"] == 4
    for phase in ("simulate", "preprocess"):
        s = res[phase]["stats"]
        floor = s["pre_s"] + s["task_max_s"] + s["post_s"]
        walls = [s["projected_wall_s"][w] for w in ("2", "8", "32", "128")]
        assert walls == sorted(walls, reverse=True) and walls[-1] >= floor - 1e-6
        assert len(s["peak_rss_mb"]) == 2 and min(s["peak_rss_mb"].values()) > 0
        assert 0 < s["task_sum_s"] <= s["wall_s"] * 2
    assert res["versions"]["distributed"] and res["seed"] == 0


@pytest.mark.parametrize("trim", ["65536", None])
def test_workers_with_dasks_malloc_trim_are_named_in_one_warning(trim, caplog, monkeypatch):
    """Dask's default MALLOC_TRIM_THRESHOLD_ on the workers (1.7x the cleaning CPU, measured in
    bench_study.py) gets one warning naming the setting to change; without it, none."""
    import logging

    import dask
    from dask.distributed import Client, LocalCluster

    from cogdata.scheduler import MALLOC_TRIM_CONFIG as key
    from cogdata.scheduler import warn_malloc_trim

    # the nanny sets the variable in this process too (distributed's documented caveat), and
    # a variable already in the environment wins over the config: start and end without it
    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    with (
        dask.config.set({key: trim}),
        LocalCluster(
            n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,  # fmt: skip
        Client(cluster) as client,
        caplog.at_level(logging.WARNING, logger="cogdata"),
    ):
        warn_malloc_trim(client)
    os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    warnings = [r.getMessage() for r in caplog.records if "MALLOC_TRIM" in r.getMessage()]
    if trim is None:
        assert warnings == []
    else:
        assert len(warnings) == 1
        assert "MALLOC_TRIM_THRESHOLD_=65536" in warnings[0]
        assert "pre-spawn-environ.MALLOC_TRIM_THRESHOLD_ set to null" in warnings[0]
