"""rl_demo.stats: the learned criterion, IQM with bootstrap CIs, probability of improvement,
pairing by seed; and a two-seed mini grid that writes them."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rl_demo import stats

#: Fewer resamples than the benchmark's, for speed; seeded as every bootstrap is.
FAST = stats.Bootstrap(reps=1000, seed=3)


def _runs(scores: dict[tuple[str, str], list[float]], seeds=None) -> pd.DataFrame:
    """A runs table: DS = RC (IP 1), no collision, from ``{(scenario, method): [DS by seed]}``."""
    rows = []
    for (scenario, method), values in scores.items():
        for i, ds in enumerate(values):
            seed = seeds[(scenario, method)][i] if seeds else i
            rows.append(
                {
                    "scenario": scenario,
                    "method": method,
                    "seed": seed,
                    "RC": ds,
                    "IP": 1.0,
                    "DS": ds,
                    "collision_rate": 0.0,
                    "n_episodes": 20,
                }
            )
    return pd.DataFrame(rows)


def test_rliable_imports_and_its_metrics_match_the_vectorised_ones():
    library, metrics = stats._rliable()
    rng = np.random.default_rng(0)
    for n_x, n_y in ((5, 5), (3, 7), (1, 1)):
        x = rng.integers(0, 4, size=(n_x, 1)).astype(float)  # ties included
        y = rng.integers(0, 4, size=(n_y, 1)).astype(float)
        assert stats.poi_columns(x, y)[0] == pytest.approx(metrics.probability_of_improvement(x, y))
    scores = rng.normal(size=(9, 1))
    assert stats.iqm_columns(scores)[0] == pytest.approx(metrics.aggregate_iqm(scores))
    # one seed: the shortcut gives what rliable's bootstrap gives (every resample the same)
    one, other = np.array([[42.0]]), np.array([[40.0]])
    _, ci = library.get_interval_estimates({"x": one}, stats.iqm_columns, reps=50)
    np.testing.assert_array_equal(stats.interval_estimates(one, FAST)[1], ci["x"])
    _, ci = library.get_interval_estimates({"x": [one, other]}, stats.poi_columns, reps=50)
    np.testing.assert_array_equal(stats.improvement_estimates(one, other, FAST)[1], ci["x"])


def test_iqm_is_the_mean_of_the_middle_half():
    values = np.array([100.0, 1.0, 7.0, 3.0, 5.0, 2.0, -50.0, 4.0])  # sorted: -50 1 2 3 4 5 7 100
    iqm, ci = stats.interval_estimates(values[:, None], FAST)
    assert iqm[0] == pytest.approx(np.mean([2.0, 3.0, 4.0, 5.0]))
    assert ci[0, 0] <= iqm[0] <= ci[1, 0]


def test_dominating_method_has_probability_of_improvement_one():
    ours = [60.0, 70.0, 80.0, 90.0, 95.0]
    base = [10.0, 20.0, 30.0, 40.0, 50.0]  # below ours on every seed, and below all of ours
    imp = stats.improvement_table(_runs({("braking", "vanilla"): base,
                                         ("braking", "ours"): ours}), bootstrap=FAST)  # fmt: skip
    row = imp.iloc[0]
    assert (row.method, row.baseline, row.n_seeds) == ("ours", "vanilla", 5)
    assert row.poi == 1.0 and row.poi_lo == 1.0 and row.poi_hi == 1.0
    assert (row.wins, row.ties, row.losses) == (5, 0, 0)


def test_identical_methods_give_one_half():
    same = [10.0, 35.0, 50.0, 80.0]
    imp = stats.improvement_table(_runs({("braking", "ours"): same,
                                         ("braking", "bc"): same}), bootstrap=FAST)  # fmt: skip
    row = imp.iloc[0]
    assert row.poi == 0.5 and row.poi_lo <= 0.5 <= row.poi_hi
    assert (row.wins, row.ties, row.losses) == (0, 4, 0)


def test_ours_pbrs_is_compared_and_each_pair_of_ours_reported_once():
    runs = _runs({("braking", m): [1.0, 2.0] for m in ("vanilla", "ours", "ours-pbrs", "bc")})
    imp = stats.improvement_table(runs, bootstrap=FAST)
    pairs = list(zip(imp["method"], imp["baseline"], strict=True))
    assert pairs == [("ours", "vanilla"), ("ours", "ours-pbrs"), ("ours", "bc"),
                     ("ours-pbrs", "vanilla"), ("ours-pbrs", "bc")]  # fmt: skip
    no_ours = stats.improvement_table(runs[runs["method"].isin(["vanilla", "bc"])])
    assert no_ours.empty and "poi" in no_ours.columns


def test_learned_fraction_counts_the_criterion():
    runs = pd.DataFrame({
        "scenario": "braking", "method": "ours", "seed": [0, 1, 2, 3],
        "RC": [90.0, 95.0, 89.9, 100.0], "IP": 1.0, "DS": [90.0, 95.0, 89.9, 60.0],
        # 1 collision in 20 episodes, 2 in 20, none, none
        "collision_rate": [0.05, 0.10, 0.0, 0.0], "n_episodes": 20,
    })  # fmt: skip
    assert list(stats.LEARNED(runs)) == [True, False, False, True]
    table = stats.method_table(runs, bootstrap=FAST)
    assert table.loc[0, "learned"] == 2 and table.loc[0, "learned_frac"] == 0.5
    strict = stats.LearnedCriterion(max_collision_rate=0.0, min_rc=95.0)
    assert stats.method_table(runs, criterion=strict, bootstrap=FAST).loc[0, "learned"] == 1
    assert "RC >= 90 %" in stats.LEARNED.describe()


def test_cis_contain_the_estimate_and_shrink_with_more_seeds():
    rng = np.random.default_rng(1)
    widths = []
    for n in (5, 40):
        ds = np.clip(rng.normal(60.0, 15.0, size=n), 0, 100)
        row = stats.method_table(_runs({("braking", "ours"): list(ds)}), bootstrap=FAST).iloc[0]
        assert row.DS_iqm_lo <= row.DS_iqm <= row.DS_iqm_hi
        assert row.RC_iqm_lo <= row.RC_iqm <= row.RC_iqm_hi
        assert row.DS_iqm == pytest.approx(stats.iqm_columns(ds[:, None])[0])
        widths.append(row.DS_iqm_hi - row.DS_iqm_lo)
    assert widths[1] < widths[0] / 1.5


def test_tables_are_reproducible_and_leave_numpy_global_state_alone():
    rng = np.random.default_rng(2)
    runs = _runs({("braking", m): list(rng.uniform(0, 100, size=8)) for m in ("vanilla", "ours")})
    np.random.seed(123)
    expected_next = np.random.random()
    np.random.seed(123)
    first = stats.method_table(runs, bootstrap=FAST)
    assert np.random.random() == expected_next  # the global generator is restored
    pd.testing.assert_frame_equal(first, stats.method_table(runs, bootstrap=FAST))
    pd.testing.assert_frame_equal(stats.improvement_table(runs, bootstrap=FAST),
                                  stats.improvement_table(runs, bootstrap=FAST))  # fmt: skip
    other = stats.method_table(runs, bootstrap=stats.Bootstrap(reps=1000, seed=4))
    assert not other[["DS_iqm_lo", "DS_iqm_hi"]].equals(first[["DS_iqm_lo", "DS_iqm_hi"]])


def test_the_table_pairs_methods_by_seed_and_reports_unpaired_seeds():
    runs = _runs(
        {("braking", "vanilla"): [10.0, 20.0, 30.0], ("braking", "ours"): [40.0, 50.0, 60.0, 5.0]},
        seeds={("braking", "vanilla"): [0, 1, 2], ("braking", "ours"): [0, 1, 2, 7]},
    )
    table = stats.method_table(runs, bootstrap=FAST).set_index("method")
    assert table.loc["ours", "n_seeds"] == 3 and table.loc["ours", "seeds"] == "0;1;2"
    assert table.loc["ours", "unpaired_seeds"] == "7"
    assert table.loc["vanilla", "unpaired_seeds"] == ""
    assert table.loc["ours", "DS_mean"] == pytest.approx(50.0)  # seed 7 left out
    imp = stats.improvement_table(runs, bootstrap=FAST).iloc[0]
    assert imp.n_seeds == 3 and imp.unpaired_seeds == "7" and imp.poi == 1.0
    md = stats.table2_markdown(stats.method_table(runs, bootstrap=FAST))
    assert "left out: 7" in md
    lonely = _runs({("braking", "vanilla"): [1.0], ("braking", "ours"): [2.0]},
                   seeds={("braking", "vanilla"): [0], ("braking", "ours"): [1]})  # fmt: skip
    with pytest.raises(ValueError, match="no seed is common"):
        stats.method_table(lonely, bootstrap=FAST)
    with pytest.raises(ValueError, match="two runs"):
        stats.method_table(pd.concat([runs, runs.iloc[:1]]), bootstrap=FAST)


def test_markdown_prints_the_reference_drivers_beside_table2():
    runs = _runs({("braking", "vanilla"): [10.0, 20.0], ("braking", "ours"): [40.0, 50.0]})
    table = stats.method_table(runs, bootstrap=FAST)
    refs = pd.DataFrame([{"scenario": "braking", "driver": "scripted ACC", "RC": 100.0,
                          "IP": 1.0, "DS": 100.0, "collision_rate": 0.0, "success_rate": 1.0,
                          "n_episodes": 2}])  # fmt: skip
    md = stats.table2_markdown(table, refs, bootstrap=FAST)
    assert md.index("| braking | ours |") < md.index("| braking | scripted ACC |")
    assert "1000 resamples, seed 3" in md and "| 0/2 | 2 |" in md
    imp = stats.improvement_markdown(stats.improvement_table(runs, bootstrap=FAST), FAST)
    assert "| braking | ours | vanilla | 2 | 1.00 [1.00, 1.00] | 2 / 0 / 0 |" in imp


@pytest.mark.slow
@pytest.mark.truth
def test_two_seed_mini_grid_writes_the_rliable_tables(tmp_path):
    """The cheapest grid (one scenario, two methods without a reward model, two seeds)."""
    pytest.importorskip("gymnasium")
    pytest.importorskip("highway_env")
    pytest.importorskip("stable_baselines3")
    from rl_demo import bench
    from rl_demo.presets import PRESETS

    tiny = PRESETS["smoke"].replace(
        name="tiny", total_timesteps=120, eval_episodes=1, route_length_m=40.0,
        attention_frames=(2,), td3={**PRESETS["smoke"].td3, "learning_starts": 100,
                                    "batch_size": 8},
    )  # fmt: skip
    out = tmp_path / "out"
    table = bench.run_benchmark(out, preset=tiny, methods=["vanilla", "lagrangian"],
                                scenarios=["braking"], seeds=[0, 1], bootstrap=FAST,
                                progress=False)  # fmt: skip
    written = pd.read_csv(out / "table2.csv", keep_default_na=False)
    new = {"learned", "learned_frac", "DS_iqm", "DS_iqm_lo", "DS_iqm_hi", "RC_iqm", "seeds",
           "unpaired_seeds", "collision_rate_mean"}  # fmt: skip
    old = {"scenario", "method", "RC_mean", "RC_std", "IP_mean", "IP_std", "DS_mean", "DS_std",
           "n_seeds"}  # fmt: skip
    assert old | new <= set(written.columns) and list(written["n_seeds"]) == [2, 2]
    assert list(written["seeds"]) == ["0;1", "0;1"] and list(table["method"]) == [
        "vanilla",
        "lagrangian",
    ]
    assert (written["DS_iqm_lo"] <= written["DS_iqm_hi"]).all()
    md = (out / "table2.md").read_text()
    assert "| braking | lagrangian |" in md and "| braking | scripted ACC |" in md
    improvement = pd.read_csv(out / "improvement.csv")
    assert "poi" in improvement.columns and improvement.empty  # no `ours` in this grid
    # the same runs table gives the improvement of any method named as ours
    runs = pd.read_csv(out / "runs.csv")
    imp = stats.improvement_table(runs, ours=("lagrangian",), bootstrap=FAST)
    assert list(imp["baseline"]) == ["vanilla"] and imp.loc[0, "n_seeds"] == 2
