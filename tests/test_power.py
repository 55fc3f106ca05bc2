"""``cogreward power``: the aggregation against hand-computed values, resuming, refusals, and
(slow) a tiny end-to-end run through the real simulate -> clean -> test -> label chain."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from hostile import error_lines, run_cli, tree_digest
from scipy import stats

from analysis import power
from analysis.power import PowerSettings, parse_effects, run_power, task_seed
from analysis.power_summary import aggregate, clopper_pearson, mean_ci

UNREACHABLE = "tcp://127.0.0.1:1"  # nothing listens on port 1
PNG = b"\x89PNG\r\n\x1a\n"


def _row(n, i, *, cluster_p=0.5, paired_p=float("nan"), latency_r=0.3, latency_p=0.5,
         labels=0.7, ceiling=0.8, error=None) -> dict:  # fmt: skip
    return {"n_subjects": n, "simulation": i, "seed": task_seed(0, n, i), "error": error,
            "cluster_p": cluster_p, "paired_p": paired_p, "latency_r": latency_r,
            "latency_p": latency_p, "labels_accuracy": labels, "bayes_ceiling": ceiling,
            "task_s": 1.0}  # fmt: skip


# -- (2) aggregation truth ------------------------------------------------------------------
def test_clopper_pearson_matches_its_closed_forms():
    """k = 0 and k = n have closed forms: [0, 1 - (a/2)^(1/n)] and [(a/2)^(1/n), 1]; in
    between, the beta quantiles B(a/2; k, n-k+1) and B(1-a/2; k+1, n-k)."""
    for n in (1, 2, 4, 50):
        assert clopper_pearson(0, n) == pytest.approx((0.0, 1 - 0.025 ** (1 / n)), abs=1e-9)
        assert clopper_pearson(n, n) == pytest.approx((0.025 ** (1 / n), 1.0), abs=1e-9)
    lo, hi = clopper_pearson(3, 5)
    assert lo == pytest.approx(stats.beta.ppf(0.025, 3, 3), abs=1e-9)
    assert hi == pytest.approx(stats.beta.ppf(0.975, 4, 2), abs=1e-9)
    assert (lo, hi) == pytest.approx((0.146632, 0.947255), abs=1e-6)  # published tables
    assert all(math.isnan(v) for v in clopper_pearson(0, 0))


def test_aggregation_of_known_rows():
    """Power = detections / studies where the test ran, failed studies left out (counted),
    a latency-RT p < 0.05 with r < 0 not a detection, the accuracy's 95 % t interval."""
    rows = [  # 10 subjects: 5 studies and one failed
        _row(10, 0, cluster_p=0.01, latency_r=0.4, latency_p=0.001, labels=0.6),
        _row(10, 1, cluster_p=0.20, latency_r=-0.4, latency_p=0.001, labels=0.7),
        _row(10, 2, cluster_p=0.04, latency_r=0.1, latency_p=0.30, labels=0.8),
        _row(10, 3, cluster_p=0.50, latency_r=0.5, latency_p=0.049, labels=float("nan")),
        _row(10, 4, cluster_p=0.049, latency_r=0.5, latency_p=0.05, labels=float("nan")),
        _row(10, 5, error="preprocessing failed", cluster_p=0.0, latency_p=0.0, labels=1.0),
        # 20 subjects: 4 studies, every test detects, the paired test ran in 2 of them
        *[_row(20, i, cluster_p=0.001, paired_p=0.03 if i < 2 else float("nan"),
               latency_p=1e-4, labels=0.75, ceiling=0.9) for i in range(4)],
    ]  # fmt: skip
    table = aggregate(pd.DataFrame(rows)).set_index("n_subjects")
    ten, twenty = table.loc[10], table.loc[20]
    assert (ten["n_runs"], ten["n_failed"]) == (5, 1)
    assert (ten["cluster_detected"], ten["cluster_runs"], ten["cluster_power"]) == (3, 5, 0.6)
    assert ten["cluster_lo"] == pytest.approx(stats.beta.ppf(0.025, 3, 3), abs=1e-9)
    assert ten["cluster_hi"] == pytest.approx(stats.beta.ppf(0.975, 4, 2), abs=1e-9)
    # latency: study 0 (p 0.001, r > 0) and 3 (p 0.049); not 1 (r < 0), 2 (p 0.3), 4 (p 0.05)
    assert (ten["latency_detected"], ten["latency_power"]) == (2, 0.4)
    assert ten["paired_runs"] == 0 and math.isnan(ten["paired_power"])
    # labels 0.6, 0.7, 0.8: mean 0.7, sd 0.1, t(0.975, 2) = 4.302653
    assert ten["labels_accuracy"] == pytest.approx(0.7)
    half = 4.302652729911275 * 0.1 / math.sqrt(3)
    assert (ten["labels_lo"], ten["labels_hi"]) == pytest.approx((0.7 - half, 0.7 + half))
    assert twenty["cluster_power"] == 1.0 and twenty["paired_runs"] == 2
    assert twenty["cluster_lo"] == pytest.approx(0.025**0.25, abs=1e-9)
    assert twenty["paired_lo"] == pytest.approx(0.025**0.5, abs=1e-9)
    assert twenty["labels_accuracy"] == pytest.approx(0.75) and twenty["bayes_ceiling"] == 0.9
    wide = aggregate(pd.DataFrame([_row(5, 0, labels=0.1), _row(5, 1, labels=0.9)]))
    assert (wide.loc[0, "labels_lo"], wide.loc[0, "labels_hi"]) == (0.0, 1.0)  # clipped
    mean, lo, hi = mean_ci([0.5, float("nan")])  # one study: a mean, no interval
    assert mean == 0.5 and math.isnan(lo) and math.isnan(hi)


# -- seeds, settings, effects ------------------------------------------------------------------
def test_task_seeds_are_distinct_and_reproducible():
    seeds = {task_seed(0, n, i) for n in (10, 20, 40) for i in range(50)}
    assert len(seeds) == 150
    assert task_seed(0, 10, 3) == task_seed(0, 10, 3) != task_seed(1, 10, 3)
    assert task_seed(0, 10, 3) == int(np.random.SeedSequence([0, 10, 3]).generate_state(1)[0])


def test_effects_and_realism_reach_the_simulation_config():
    config = PowerSettings(duration_s=30, effects={"p3_induced_uv": 12.0}).simulation_config(3, 7)
    assert (config.n_subjects, config.seed, config.duration_s) == (3, 7, 30.0)
    assert config.sessions == "braking" and config.p3_induced_uv == 12.0
    assert parse_effects(["p3_induced_uv=12,rt_mean_s=0.6"]) == {"p3_induced_uv": 12.0,
                                                                   "rt_mean_s": 0.6}  # fmt: skip
    refused = {
        "not a simulator knob": ["n_subjects=3"], "name=value": ["p3_induced_uv"],
        "not a number": ["p3_induced_uv=big"], "twice": ["rt_mean_s=1", "rt_mean_s=2"],
    }  # fmt: skip
    for said, bad in refused.items():
        with pytest.raises(ValueError, match=said):
            parse_effects(bad)
    if power.realism_levels() is None:
        with pytest.raises(ValueError, match="no realism levels"):
            PowerSettings(realism="study").check()
        return
    easy = PowerSettings(realism="easy").simulation_config(2, 0)
    assert easy.realism_level().name == "easy"
    knob = next(k for k, where in power.effect_knobs().items() if where == "realism")
    tuned = PowerSettings(effects={knob: 0.123}).simulation_config(2, 0)
    assert getattr(tuned.realism_level(), knob) == 0.123


def test_a_simulator_without_realism_levels_refuses_realism(monkeypatch):
    monkeypatch.setattr(power, "realism_levels", lambda: None)
    with pytest.raises(ValueError, match="--realism study: this version's simulator has no "):
        PowerSettings(realism="study").check()
    PowerSettings().check()


# -- (3) resume, through run_power with the task replaced -------------------------------------
@pytest.fixture()
def fake_task(monkeypatch):
    """run_task replaced by a fast one whose p-values follow from the task's seed; it counts
    its calls and can be told to stop the run (as a kill would) at a given call."""
    calls: list[tuple[int, int]] = []
    stop_at = {"call": None}

    def fake(settings, n, i, out):
        if stop_at["call"] is not None and len(calls) == stop_at["call"]:
            raise KeyboardInterrupt
        calls.append((n, i))
        rng = np.random.default_rng(task_seed(settings.seed, n, i))
        return _row(n, i, cluster_p=float(rng.uniform(0, 1.0 / n)), latency_p=float(rng.uniform()),
                    labels=float(rng.uniform(0.6, 0.8)))  # fmt: skip

    monkeypatch.setattr(power, "run_task", fake)
    return calls, stop_at


def test_run_writes_the_summary_and_resumes(tmp_path, fake_task):
    calls, stop_at = fake_task
    out = tmp_path / "power"
    stop_at["call"] = 3  # killed during its fourth study
    with pytest.raises(KeyboardInterrupt):
        run_power(out, [2, 3], n_sim=2, settings=PowerSettings(duration_s=20))
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["n2-sim0.json", "n2-sim1.json",
                                                                 "n3-sim0.json"]  # fmt: skip
    assert len(pd.read_csv(out / "power_runs.csv")) == 3
    stop_at["call"] = None
    calls.clear()
    table = run_power(out, [2, 3], n_sim=2, settings=PowerSettings(duration_s=20))
    assert calls == [(3, 1)]  # only the study the kill left out
    assert table.attrs["tasks_reused"] == 3 and table.attrs["tasks_run"] == 1
    runs = pd.read_csv(out / "power_runs.csv")
    assert list(zip(runs["n_subjects"], runs["simulation"], strict=True)) == [
        (2, 0), (2, 1), (3, 0), (3, 1)]  # fmt: skip
    written = pd.read_csv(out / "power.csv")
    pd.testing.assert_frame_equal(written, aggregate(runs).round(4), check_dtype=False,
                                  atol=1e-4)  # fmt: skip
    md = (out / "power.md").read_text()
    assert "| 2 | 2 (0) |" in md and "| 3 | 2 (0) |" in md
    assert (out / "power.png").read_bytes()[:8] == PNG
    record = json.loads((out / "provenance.json").read_text())
    assert record["tool"] == "cogreward power" and record["configuration"]["duration_s"] == 20
    # again: nothing to do, the same table; one more simulation per size: only those
    calls.clear()
    run_power(out, [2, 3], n_sim=2, settings=PowerSettings(duration_s=20))
    assert calls == [] and pd.read_csv(out / "power.csv").equals(written)
    run_power(out, [2, 3], n_sim=3, settings=PowerSettings(duration_s=20))
    assert sorted(calls) == [(2, 2), (3, 2)]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no scratch, no lock


def test_a_dask_cluster_gives_the_rows_of_joblib(tmp_path, fake_task):
    """The tasks as Dask tasks (an in-process LocalCluster, so that the replaced task is the
    one that runs; Dask runs a copy of it, whose calls are not counted here): the same rows and
    the same power.csv as local processes."""
    distributed = pytest.importorskip("dask.distributed")
    calls, _ = fake_task
    settings = PowerSettings(duration_s=20)
    run_power(tmp_path / "local", [2, 4], n_sim=3, settings=settings)
    assert len(calls) == 6
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:  # fmt: skip
        run_power(tmp_path / "dask", [2, 4], n_sim=3, settings=settings,
                  scheduler=cluster.scheduler_address)  # fmt: skip
    for name in ("power_runs.csv", "power.csv"):
        assert (tmp_path / "local" / name).read_text() == (tmp_path / "dask" / name).read_text()


def test_another_configuration_is_refused_in_one_line(tmp_path, fake_task, capsys):
    calls, _ = fake_task
    out = tmp_path / "power"
    base = ["power", "--subjects", "2", "--n-sim", "2", "--duration-s", "20", "-q"]
    code, stdout, err = run_cli([*base, "--out", out], capsys)
    assert code == 0, err
    assert len(calls) == 2
    assert "power.csv" in stdout and "| 2 | 2 (0) |" in stdout
    before = tree_digest(tmp_path)
    calls.clear()
    code, stdout, err = run_cli([*base, "--effect", "rt_mean_s=0.6", "--out", out], capsys)
    lines = error_lines(err)
    assert code == 2 and len(lines) == 1 and "another configuration" in lines[0], err
    assert "effects" in lines[0] and "--overwrite" in lines[0]
    assert calls == [] and tree_digest(tmp_path) == before
    code, _, err = run_cli([*base, "--effect", "rt_mean_s=0.6", "--out", out, "--overwrite"],
                           capsys)  # fmt: skip
    assert code == 0, err
    assert len(calls) == 2  # every study again
    record = json.loads((out / "provenance.json").read_text())
    assert record["configuration"]["effects"] == {"rt_mean_s": 0.6}


# -- (4) bad input: one line, exit 2, nothing written --------------------------------------------
@pytest.mark.parametrize(
    ("extra", "said"),
    [
        (["--subjects", "0"], "--subjects"),
        (["--subjects", "10,10"], "--subjects"),
        (["--subjects", "2", "--effect", "p3_bogus_uv=3"], "--effect p3_bogus_uv"),
        (["--subjects", "2", "--effect", "p3_induced_uv=inf"], "--effect"),
        (["--subjects", "2", "--realism", "hard"], "--realism hard"),
        (["--subjects", "2", "--scheduler", UNREACHABLE], f"--scheduler {UNREACHABLE}"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys, fake_task, extra, said):
    if "--scheduler" in extra:
        pytest.importorskip("dask.distributed")
    calls, _ = fake_task
    before = tree_digest(tmp_path)
    code, stdout, err = run_cli(["power", *extra, "--out", tmp_path / "new" / "out", "-q"],
                                capsys)  # fmt: skip
    lines = error_lines(err)
    assert code == 2 and len(lines) == 1 and said in lines[0], err
    assert "Traceback" not in stdout + err and calls == []
    assert tree_digest(tmp_path) == before and not (tmp_path / "new").exists()


def test_an_out_that_is_not_a_power_output_is_refused(tmp_path, capsys, fake_task):
    calls, _ = fake_task
    (tmp_path / "mine.txt").write_text("keep me")
    before = tree_digest(tmp_path)
    for flags in ([], ["--overwrite"]):
        code, _, err = run_cli(["power", "--subjects", "2", "--out", tmp_path, "-q", *flags],
                               capsys)  # fmt: skip
        lines = error_lines(err)
        assert code == 2 and len(lines) == 1 and "not an output of `cogreward power`" in lines[0]
    assert calls == [] and tree_digest(tmp_path) == before


# -- the model step ------------------------------------------------------------------------------
def test_model_accuracy_step_on_a_small_export(pair_root, pair_labels, tmp_path):
    """--model-accuracy's step on 2 subjects x 4 braking sessions of 30 s (truth labels), 2
    epochs: every labelled stack is predicted once out of fold (2 folds, one subject each),
    and the accuracy against the true class stays at most the frame-visible ceiling plus 3
    standard errors (more would mean the model sees the truth some other way)."""
    pytest.importorskip("torch")
    from cogdata.export import FrameExport

    got = power._model_accuracy(pair_root, tmp_path, pair_labels, 2, seed=0, epochs=2)
    export = FrameExport(tmp_path / "export")
    n = int((export.labelled()["true_class"] >= 0).sum())
    assert got["model_folds"] == 2 and got["model_n"] == n > 0
    ceiling = got["footprint_ceiling"]
    assert 0.5 <= ceiling <= export.meta["simulation"]["bayes_ceiling"] + 1e-9
    se = math.sqrt(ceiling * (1 - ceiling) / n)
    assert 0.0 <= got["model_accuracy"] <= ceiling + 3 * se + 1e-9, got
    assert power._model_accuracy(pair_root, tmp_path, pair_labels, 1, seed=0, epochs=2) == {
        "model_skipped": "the cross-validation needs 2 subjects or more"}  # fmt: skip


# -- (1) end to end, tiny ----------------------------------------------------------------------
@pytest.mark.slow
def test_tiny_power_run_end_to_end(tmp_path, capsys):
    """1 and 2 subjects, 2 studies each, 4 braking sessions of 20 s, 200 permutations, through
    the real chain (about 4 minutes on two busy cores): power.csv has a row per size with
    every power in [0, 1] inside its interval, the paired test did not run with 1 subject and
    cannot detect with 2 (smallest p 0.5), each study's seed is the stated one, and the labels'
    agreement with the truth is a proportion no task failed to give."""
    out = tmp_path / "power"
    args = ["power", "--subjects", "1,2", "--n-sim", "2", "--duration-s", "20",
            "--n-permutations", "200", "--out", out, "-q"]  # fmt: skip
    code, stdout, err = run_cli(args, capsys)
    assert code == 0, err
    table = pd.read_csv(out / "power.csv")
    assert table["n_subjects"].tolist() == [1, 2] and table["n_runs"].tolist() == [2, 2]
    assert table["n_failed"].tolist() == [0, 0]
    for test in ("cluster", "latency"):
        p, lo, hi = table[f"{test}_power"], table[f"{test}_lo"], table[f"{test}_hi"]
        assert ((0 <= lo) & (lo <= p) & (p <= hi) & (hi <= 1)).all(), table
        assert (table[f"{test}_runs"] == 2).all()
    assert table["paired_runs"].tolist() == [0, 2] and table.loc[1, "paired_power"] == 0.0
    assert ((table["labels_accuracy"] >= 0) & (table["labels_accuracy"] <= 1)).all()
    assert ((table["bayes_ceiling"] >= 0.5) & (table["bayes_ceiling"] <= 1)).all()
    runs = pd.read_csv(out / "power_runs.csv")
    assert [task_seed(0, n, i) for n, i in zip(runs["n_subjects"], runs["simulation"],
                                               strict=True)] == runs["seed"].tolist()  # fmt: skip
    assert (runs["n_recordings"] == 4 * runs["n_subjects"]).all()
    assert (runs["paired_min_p"].dropna() == 0.5).all()
    assert (out / "power.png").read_bytes()[:8] == PNG
    assert "| 1 | 2 (0) |" in (out / "power.md").read_text() and "Ran 4 simulated" in stdout
    written = ["power.csv", "power.md", "power.png", "power_runs.csv", "provenance.json", "runs"]
    assert sorted(p.name for p in out.iterdir()) == written
