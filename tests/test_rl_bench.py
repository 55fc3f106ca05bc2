"""``cogreward bench-rl``: table, figures, provenance, resume and refusals; a slow learning test."""

from __future__ import annotations

import json
import os

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("highway_env")
pytest.importorskip("stable_baselines3")

from rl_tiny import tiny_preset  # noqa: E402

from cogdata import io  # noqa: E402
from cogdata.safety import OutputError, temp_prefix  # noqa: E402
from cogreward.cli import main  # noqa: E402
from rl_demo import bench  # noqa: E402
from rl_demo.bench import grid  # noqa: E402  (the grid looks run_one up there)
from rl_demo.presets import PRESETS  # noqa: E402

#: Smaller than ``smoke``: 150 training steps (50 gradient steps), one evaluation episode.
TINY = tiny_preset()


@pytest.fixture(scope="module")
def bench_out(trained, tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "out"
    table = bench.run_benchmark(
        out, preset=TINY, methods=["vanilla", "ours"], scenarios=["braking"],
        reward_model=trained, progress=False,
    )  # fmt: skip
    return out, table


def test_bench_writes_table_figures_and_provenance(bench_out, trained):
    out, table = bench_out
    assert list(table["method"]) == ["vanilla", "ours"]
    assert set(table.columns) >= {"RC_mean", "RC_std", "IP_mean", "DS_mean", "n_seeds"}
    for name in ("table2.csv", "table2.md", "runs.csv", "curves.png", "attention.png"):
        assert (out / name).stat().st_size > 0, name
    assert "| braking | ours |" in (out / "table2.md").read_text()
    runs = pd.read_csv(out / "runs.csv")
    # DS = RC x IP per episode; with one episode per run the run's figures obey it exactly.
    np.testing.assert_allclose(runs["DS"], runs["RC"] * runs["IP"])
    ours = out / "runs" / "braking-ours-seed0"
    record = json.loads((ours / "provenance.json").read_text())
    assert record["seed"] == 0 and "stable-baselines3" in record["versions"]
    assert record["parameters"]["reward_model_sha256"] == bench.model_checksum(trained)
    names = {os.path.basename(e["path"]) for e in record["inputs"]}
    assert "model.safetensors" in names
    summary = json.loads((ours / "summary.json").read_text())
    assert summary["r_cog_s"] > 0 and 0 < summary["r_cog_share"] < 1
    vanilla = json.loads((out / "runs" / "braking-vanilla-seed0" / "config.json").read_text())
    assert vanilla["reward_model"] is None and vanilla["beta"] == 0.0
    with np.load(ours / "attention.npz") as data:
        assert data["maps"].shape == (2, 45, 80) and data["frames"].shape == (2, 3, 45, 80)
    # every weighted reward term per evaluation episode, summing to its return
    episodes = pd.read_csv(ours / "episodes.csv")
    terms = [c for c in episodes.columns if c.startswith("r_")]
    assert {"r_collide", "r_idle", "r_gap"} <= set(terms)
    np.testing.assert_allclose(episodes[terms].sum(axis=1), episodes["ep_return"], rtol=1e-4,
                               atol=1e-3)  # fmt: skip
    # the reference drivers on the same evaluation episode, beside Table 2
    refs = pd.read_csv(out / "references.csv").set_index("driver")
    assert list(refs.index) == ["scripted ACC", "full throttle", "stand still"]
    assert "| braking | scripted ACC |" in (out / "references.md").read_text()
    assert "| braking | scripted ACC |" in (out / "table2.md").read_text()  # printed beside it
    # the statistics (rl_demo.stats): learned seeds, IQM with its CI, probability of improvement
    assert set(table.columns) >= {"learned", "learned_frac", "DS_iqm", "DS_iqm_lo", "DS_iqm_hi"}
    improvement = pd.read_csv(out / "improvement.csv")
    assert list(zip(improvement["method"], improvement["baseline"], strict=True)) == [
        ("ours", "vanilla")
    ]
    assert "| braking | ours | vanilla | 1 |" in (out / "improvement.md").read_text()


def test_reference_drivers_bound_the_table_on_both_scenarios():
    """The scripted drivers solve the evaluation map (ACC: whole route, no collision; gap
    acceptance: no collision), full throttle collides on braking, standing still never
    collides and goes nowhere: on the evaluation episodes every run is scored on."""
    refs = bench.reference_table(["braking", "leftturn"], episodes=3)
    refs = refs.set_index(["scenario", "driver"])
    acc = refs.loc[("braking", "scripted ACC")]
    assert acc["collision_rate"] == 0 and acc["RC"] == pytest.approx(100.0)
    assert refs.loc[("braking", "full throttle"), "collision_rate"] == 1.0
    gap = refs.loc[("leftturn", "scripted gap acceptance")]
    assert gap["collision_rate"] == 0 and gap["success_rate"] >= 2 / 3
    for scenario in ("braking", "leftturn"):
        still = refs.loc[(scenario, "stand still")]
        assert still["collision_rate"] == 0 and still["RC"] < 5
        assert still["DS"] < refs.loc[(scenario, "full throttle"), "DS"]
    assert refs.loc[("leftturn", "stand still"), "success_rate"] == 0
    assert np.isnan(refs.loc[("braking", "full throttle"), "success_rate"])


def test_training_log_sums_every_reward_term_per_episode():
    """The training curve's ``r_<term>`` columns (r_cog of "ours" included) are the episode
    sums of ``info["rewards"]`` and add up to the episode's return; episodes interleave across
    two envs."""
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rl_demo.cog import CognitiveRewardVecEnv

    def make():
        return gym.make("rl_demo.envs:cogreward/EmergencyBraking-v0", route_length_m=30.0)

    venv = DummyVecEnv([make, make])
    venv.seed(0)
    venv = CognitiveRewardVecEnv(venv, lambda obs: obs.mean(axis=(1, 2, 3)) / 255.0, beta=-1.0)
    log = bench._EpisodeLog(2, 200, False, "test")
    venv.reset()
    actions = np.array([[1.0], [0.6]], dtype=np.float32)  # the two episodes end apart
    for t in range(120):
        _, rewards, dones, infos = venv.step(actions)
        log.callback.locals = {"rewards": rewards, "dones": dones, "infos": infos}
        log.callback.num_timesteps = 2 * (t + 1)
        log.callback._on_step()
    venv.close()
    curve = pd.DataFrame(log.rows)
    assert len(curve) >= 3 and curve["length"].nunique() >= 2
    terms = [c for c in curve.columns if c.startswith("r_")]
    assert set(terms) == {"r_cog", "r_collide", "r_idle", "r_gap"}
    np.testing.assert_allclose(curve[terms].sum(axis=1), curve["return"], rtol=1e-4, atol=1e-3)
    assert (curve["r_cog"] < 0).all()  # beta * a positive r_cog, every step


def test_a_dataset_without_the_scenarios_sessions_is_refused_before_any_work(tmp_path, tiny_root):
    out = tmp_path / "out"
    with pytest.raises(ValueError, match="no active leftturn session.*--scenarios"):
        bench.run_benchmark(out, preset=TINY, methods=["vanilla", "bc"],
                            scenarios=["braking", "leftturn"], dataset=tiny_root,
                            progress=False)  # fmt: skip
    assert not out.exists()
    bench.check_demonstrations(tiny_root, ["braking"], ["bc"])  # the braking sessions are there


def test_left_turn_demonstrations_come_from_the_left_turn_task(tmp_path, monkeypatch):
    """BC and PHIL clone a scenario's own dataset task: ``leftturn`` sessions for the left turn
    (in the run's config, so runs made from another task are never mixed in)."""
    seen = {}

    class Built(Exception):
        pass

    def spy(env, config, seed, **context):
        seen.update(config=config, context=context)
        raise Built

    monkeypatch.setitem(bench.METHODS, "bc", bench.Method(spy, needs_dataset=True))
    for scenario, task in (("leftturn", "leftturn"), ("braking", "emergencybraking")):
        spec = bench.RunSpec(scenario, "bc", 0, TINY, dataset=str(tmp_path))
        assert spec.config()["demo_task"] == task
        with pytest.raises(Built):
            bench.run_one(spec, tmp_path / "runs")
        assert seen["config"]["demos"] == {"task": task, "observation": "frames"}
        assert seen["context"]["dataset"] == str(tmp_path)
    assert bench.RunSpec("leftturn", "vanilla", 0, TINY).config()["demo_task"] is None


def test_preset_method_options_reach_the_builder_and_the_config(tmp_path, monkeypatch):
    """A preset's per-method settings (the demo's smaller RLHF budget) are what the builder
    gets, on top of the method's defaults, and part of the run's config."""
    seen = {}

    class Built(Exception):
        pass

    def spy(env, config, seed, **context):
        seen.update(config=config)
        raise Built

    monkeypatch.setitem(bench.METHODS, "rlhf", bench.Method(spy))
    preset = TINY.replace(method_options={"rlhf": {"n_clips": 12, "epochs": 2}})
    spec = bench.RunSpec("braking", "rlhf", 0, preset)
    assert spec.config()["preset"]["method_options"] == {"rlhf": {"n_clips": 12, "epochs": 2}}
    with pytest.raises(Built):
        bench.run_one(spec, tmp_path / "runs")
    assert seen["config"]["rlhf"] == {"n_clips": 12, "epochs": 2}
    assert PRESETS["demo"].method_options["rlhf"]["n_clips"] < 200  # RLHF_DEFAULTS' budget


def test_the_presets_methods_are_the_grids_default_and_not_part_of_a_run():
    """laptop and paper run the study's six methods and ours-pbrs (phil-demos only when
    named); smoke and demo every built method; a run's config holds no grid-level method list,
    so changing it never invalidates finished runs."""
    study = ["vanilla", "ours", "ours-pbrs", "bc", "phil", "rlhf", "lagrangian"]
    for name in ("laptop", "paper"):
        assert grid.default_methods(PRESETS[name]) == study
    assert grid.default_methods(PRESETS["demo"]) == bench.available_methods()
    assert "phil-demos" in bench.available_methods()
    one = TINY.replace(methods=("vanilla",))
    assert grid.default_methods(one) == ["vanilla"]
    config = bench.RunSpec("braking", "vanilla", 0, one).config()
    assert "methods" not in config["preset"]
    assert config == bench.RunSpec("braking", "vanilla", 0, TINY).config()


def test_bench_resumes_reuses_and_never_mixes(bench_out, trained, monkeypatch):
    out, _ = bench_out
    runs_dir = out / "runs"
    # A killed run's leftover (its owner, a dead process) and nothing else to do: the finished
    # runs are reused without training anything, the leftover removed.
    stale = runs_dir / f"{temp_prefix('braking-ours-seed0')}999999999-abc"
    stale.mkdir()
    (stale / "config.json").write_text("{}")

    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was redone")

    monkeypatch.setattr(grid, "run_one", no_training)
    before = (out / "table2.csv").read_text()
    bench.run_benchmark(out, preset=TINY, methods=["vanilla", "ours"], scenarios=["braking"],
                        reward_model=trained, progress=False)  # fmt: skip
    assert not stale.exists()
    assert (out / "table2.csv").read_text() == before
    # Another configuration for a finished run is refused, not mixed in.
    other = TINY.replace(total_timesteps=160)
    with pytest.raises(OutputError, match="another configuration"):
        bench.run_benchmark(out, preset=other, methods=["vanilla"], scenarios=["braking"],
                            progress=False)  # fmt: skip


def test_finished_run_is_recognised_by_its_provenance(tmp_path):
    config = {"a": 1}
    run = tmp_path / "run"
    run.mkdir()
    io.write_json(run / "config.json", config)
    io.write_json(run / "summary.json", {"DS": 1.0})
    # no run provenance: not the benchmark's (runs appear whole), refused rather than replaced
    with pytest.raises(OutputError, match="not a run written by"):
        bench.finished_run(run, config, overwrite=True)
    io.write_json(run / "provenance.json", {"tool": "x"})
    with pytest.raises(OutputError, match="names 'x'"):
        bench.finished_run(run, config, overwrite=True)
    io.write_json(run / "provenance.json", {"tool": bench.RUN_TOOL})
    assert bench.finished_run(run, config, overwrite=False) == {"DS": 1.0}
    assert bench.finished_run(run, {"a": 2}, overwrite=True) is None
    assert bench.finished_run(tmp_path / "absent", config, overwrite=False) is None


def test_cli_refusals(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["bench-rl", "--out", str(out), "--methods", "ours", "-q"]) == 2
    assert "needs --reward-model" in capsys.readouterr().err
    assert main(["bench-rl", "--out", str(out), "--methods", "nope", "-q"]) == 2
    assert "unknown method 'nope'" in capsys.readouterr().err
    assert main(["bench-rl", "--out", str(out), "--scenarios", "mars", "-q"]) == 2
    assert "not available" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["bench-rl", "--out", str(out), "--seeds", "1,x"])
    assert exc.value.code == 2
    assert not out.exists()
    (tmp_path / "notmine").mkdir()
    (tmp_path / "notmine" / "data.txt").write_text("x")
    assert main(["bench-rl", "--out", str(tmp_path / "notmine"), "--methods", "vanilla"]) == 2
    assert "not an output of" in capsys.readouterr().err


@pytest.mark.slow
def test_td3_lowers_collision_rate_on_low_dimensional_braking():
    """A few thousand steps of TD3 (MLP) on braking with [gap, v, v_lead, ttc] observations."""
    import gymnasium as gym
    import torch
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv

    import rl_demo.envs  # noqa: F401
    from rl_demo.algos import CogTD3
    from rl_demo.lowdim import LowDimBraking

    torch.set_num_threads(1)

    def make(map_name="train"):
        return LowDimBraking(gym.make("cogreward/EmergencyBraking-v0", map=map_name,
                                      route_length_m=120.0, oncoming_traffic=False))  # fmt: skip

    def collision_rate(model, episodes=10):
        """Share of evaluation episodes with a collision, and the mean route completion."""
        env, crashes, completion = make("eval"), 0, 0.0
        for k in range(episodes):
            obs, info = env.reset(seed=500 + k)
            done = False
            while not done:
                action = model(obs)
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            crashes += info["crashed"]
            completion += info["route_completion"] / episodes
        return crashes / episodes, completion

    venv = DummyVecEnv([make])
    venv.seed(0)
    # The presets' pre-tanh penalty (docs/rl-benchmark.md): without it this run, SB3's default
    # actor (400-300 units), ended at 10/10 evaluation collisions (measured at 5e333b2).
    model = CogTD3("MlpPolicy", venv, seed=0, learning_starts=500, batch_size=128,
                   pre_tanh_weight=PRESETS["laptop"].td3["pre_tanh_weight"],
                   action_noise=NormalActionNoise(np.zeros(1), np.full(1, 0.2)))  # fmt: skip
    full_throttle, _ = collision_rate(lambda o: np.ones(1, dtype=np.float32))
    model.learn(6000)
    trained, completion = collision_rate(lambda o: model.predict(o, deterministic=True)[0])
    assert full_throttle >= 0.5  # the task is not trivial
    # It learned to follow: few collisions, and not by standing still (route mostly driven).
    assert trained <= 0.2 and completion >= 0.5


def test_grid_runs_on_a_dask_cluster(tmp_path, monkeypatch):
    """``--scheduler``: the runs go to the cluster's workers and their summaries come back."""
    distributed = pytest.importorskip("dask.distributed")

    def fake_run(spec, runs_dir, progress=False):
        return {"scenario": spec.scenario, "method": spec.method, "seed": spec.seed,
                "runs_dir": str(runs_dir), "worker": distributed.get_worker().address}  # fmt: skip

    monkeypatch.setattr(grid, "run_one", fake_run)
    specs = [bench.RunSpec("braking", "vanilla", seed, TINY) for seed in (0, 1)]
    with distributed.LocalCluster(n_workers=1, processes=False, dashboard_address=None) as cluster:
        out = bench._run_grid(specs, tmp_path, 1, cluster.scheduler_address, progress=False)
        workers = {w.address for w in cluster.workers.values()}
    assert sorted(r["seed"] for r in out) == [0, 1]
    assert {r["worker"] for r in out} <= workers
    assert all(r["runs_dir"] == str(tmp_path) for r in out)
