"""r_cog on the environment's own frames: the reward model's P(high ERP) against the TTC and the
gap, per scenario (docs/rl-benchmark.md, "The cognitive reward on the environment's frames").

Rolls out the scripted driver and full throttle (``--episodes`` seeded episodes each, training
map) through each scenario with :func:`rl_demo.cog_probe.probe_rcog`, scores every observation
with the reward model and writes the figure (default ``docs/figures/rcog_vs_ttc.png``): per
scenario P(high) against the TTC and against the gap (braking; the left turn has no lead), each
point one observation, the dataset simulator's own P(high) of a brake onset in that state as
gray crosses (braking). Prints the Spearman correlations (:func:`rl_demo.cog_probe.spearman_table`)
and, with ``--csv``, writes the table.

Usage::

    OMP_NUM_THREADS=1 python bench/bench_rl_cog_probe.py --reward-model demo_output/model/light \\
        [--episodes 3] [--out docs/figures/rcog_vs_ttc.png] [--csv rcog_probe.csv]
    # the tests' small reward model (tests/conftest.py, fixture ``trained``), built into DIR
    # first when DIR has no model (about 2 minutes on 2 cores):
    OMP_NUM_THREADS=1 python bench/bench_rl_cog_probe.py --test-model /tmp/rcog-test-model
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def make_test_model(folder: Path) -> Path:
    """The tests' ``trained`` reward model (same simulation, labels and training) in ``folder``."""
    model = folder / "light"
    if (model / "model.json").exists():
        return model
    sys.path.insert(0, str(ROOT / "tests"))
    from reward_export import REWARD_SIMULATION, make_export

    from cogdata.simulate import SimulationConfig, simulate_dataset
    from cogreward.cli import main

    root, export = folder / "dataset", folder / "export"
    if not root.exists():
        simulate_dataset(root, SimulationConfig(**REWARD_SIMULATION), n_jobs=1)
    if not export.exists():
        make_export(root, export)
    rc = main(["train-reward", str(export), "--out", str(model), "--shuffled-control", "-q"])
    if rc != 0:
        raise SystemExit(f"train-reward failed ({rc})")
    return model


def plot(table, path: Path, title: str) -> None:
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(table["scenario"]))
    fig, axes = plt.subplots(len(scenarios), 2, figsize=(10, 3.4 * len(scenarios)), squeeze=False)
    colours = {}
    for row, scenario in zip(axes, scenarios, strict=True):
        sub = table[table["scenario"] == scenario]
        for ax, x, label in (
            (row[0], "ttc", "TTC (s, clipped at 5)"),
            (row[1], "gap_m", "gap (m)"),
        ):
            if sub[x].isna().all():
                ax.text(0.5, 0.5, f"{scenario}: no lead vehicle, no gap", ha="center",
                        va="center", transform=ax.transAxes)  # fmt: skip
                ax.set_axis_off()
                continue
            if sub["p_high_sim"].notna().any():
                ax.scatter(sub[x], sub["p_high_sim"], s=8, marker="x", color="0.6", lw=0.6,
                           label="simulator's P(high) (truth of the labels)")  # fmt: skip
            for driver, group in sub.groupby("driver", sort=False):
                c = colours.setdefault(driver.split(" ")[0], f"C{len(colours)}")
                ax.scatter(group[x], group["p_high"], s=6, alpha=0.5, color=c,
                           label=f"reward model, {driver}")  # fmt: skip
            ax.set_xlabel(label)
            ax.set_ylabel("P(high ERP)")
            ax.set_ylim(-0.03, 1.03)
            ax.set_title(scenario)
            ax.legend(fontsize=7, loc="best", markerscale=2)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--reward-model", type=Path, help="a model folder of train-reward")
    src.add_argument(
        "--test-model",
        type=Path,
        metavar="DIR",
        help="use (building it first if missing) the tests' small model in DIR",
    )
    p.add_argument("--episodes", type=int, default=3, help="seeded episodes per driver")
    p.add_argument("--scenarios", default="braking,leftturn")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "rcog_vs_ttc.png")
    p.add_argument("--csv", type=Path, default=None, help="also write the table here")
    p.add_argument("--realism", choices=("easy", "study"), default=None,
                   help="the simulator's realism level for p_high_sim: that of the reward "
                   "model's dataset (default: easy with --test-model, else the simulator's "
                   "default)")  # fmt: skip
    args = p.parse_args(argv)

    import pandas as pd

    from rewardmodel import CognitiveReward
    from rl_demo.cog_probe import probe_rcog, spearman_table

    folder = args.reward_model or make_test_model(args.test_model)
    reward = CognitiveReward.load(folder, device="cpu")
    scenarios = [s for s in args.scenarios.split(",") if s]
    realism = args.realism or ("easy" if args.test_model else None)
    table = probe_rcog(reward, scenarios, episodes=args.episodes, realism=realism)
    if args.csv:
        table.to_csv(args.csv, index=False)
    with pd.option_context("display.width", 160, "display.max_columns", 20):
        print(spearman_table(table).round(3).to_string(index=False))
        print(spearman_table(table, by=("scenario", "driver")).round(3).to_string(index=False))
    name = "the tests' small model" if args.test_model else str(folder)
    rho = spearman_table(table).set_index("scenario")["spearman_ttc"]
    text = ", ".join(f"{s} {r:+.2f}" for s, r in rho.items() if np.isfinite(r))
    plot(table, args.out, f"reward model: {name}; {args.episodes} episodes per driver, training "
                          f"map; Spearman(P(high), TTC): {text}")  # fmt: skip
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
