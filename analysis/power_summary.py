"""The summary of ``cogreward power``: ``power.csv``, ``power.md`` and ``power.png``.

Per number of subjects, from the rows of the finished tasks (``power_runs.csv``):

* the **power** of each test, the fraction of studies in which it detected the effect, with its
  95 % Clopper-Pearson interval (:meth:`scipy.stats.binomtest` ``proportion_ci``, exact):

  - ``cluster``: the trial-level cluster permutation test of active vs passive, a positive
    (active > passive) cluster at Pz overlapping 300-500 ms with p < alpha;
  - ``paired``: the same read of the group-level (paired, sign-flip over subjects) test;
    with ``n`` subjects its p is at least ``2 / 2**n`` (all sign flips), so it cannot reach
    p < 0.05 below 6 subjects;
  - ``latency``: the pooled trial-level latency-RT correlation, r > 0 with Pearson p < alpha;

  each over the studies where that test ran (``<test>_runs``; a study whose task failed counts
  in ``n_failed``, in no test);
* the mean **accuracy** of the labels (and, with ``--model-accuracy``, of the light model's
  out-of-fold predictions) against the simulator's true class, with a 95 % t interval over the
  studies (``mean +- t(0.975, m - 1) * sd / sqrt(m)``, clipped to [0, 1]), beside the mean
  Bayes ceiling of the same studies (``simulation.json``, active trials with the gaze on the
  lead) and, with the model, the mean frame-visible (footprint) ceiling of its export.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from cogdata import io as cio

#: The tests of the table (column prefix, title) and the accuracies.
TESTS = (
    ("cluster", "Cluster test, trial level (Pz, 300-500 ms)"),
    ("paired", "Cluster test, paired over subjects"),
    ("latency", "Latency-RT correlation (r > 0)"),
)
ACCURACIES = (
    ("labels", "Labels vs true class"),
    ("model", "Light model vs true class"),
)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact (Clopper-Pearson) interval of a proportion ``k / n``; (nan, nan) for ``n == 0``."""
    if n == 0:
        return float("nan"), float("nan")
    ci = stats.binomtest(int(k), int(n)).proportion_ci(confidence, method="exact")
    return float(ci.low), float(ci.high)


def mean_ci(values, confidence: float = 0.95) -> tuple[float, float, float]:
    """Mean and its t interval; the bounds are nan with fewer than two finite values."""
    v = pd.to_numeric(pd.Series(values), errors="coerce").dropna().to_numpy(dtype=float)
    if not len(v):
        return float("nan"), float("nan"), float("nan")
    mean = float(v.mean())
    if len(v) < 2:
        return mean, float("nan"), float("nan")
    half = stats.t.ppf(0.5 + confidence / 2, len(v) - 1) * v.std(ddof=1) / np.sqrt(len(v))
    return mean, float(mean - half), float(mean + half)


def _num(runs: pd.DataFrame, column: str) -> pd.Series:
    if column not in runs:
        return pd.Series(np.nan, index=runs.index)
    return pd.to_numeric(runs[column], errors="coerce")


def detections(runs: pd.DataFrame, alpha: float = 0.05) -> dict[str, pd.Series]:
    """Per test, a float Series over ``runs``: 1.0 detected, 0.0 not, nan where it did not run."""
    lat_p, lat_r = _num(runs, "latency_p"), _num(runs, "latency_r")
    out = {}
    for test in ("cluster", "paired"):
        p = _num(runs, f"{test}_p")
        out[test] = (p < alpha).astype(float).where(p.notna())
    ran = lat_p.notna() & lat_r.notna()
    out["latency"] = ((lat_p < alpha) & (lat_r > 0)).astype(float).where(ran)
    return out


def aggregate(runs: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """``power.csv``: one row per number of subjects (module docstring)."""
    rows = []
    if runs.empty:
        return pd.DataFrame(rows)
    failed = runs["error"].notna() if "error" in runs else pd.Series(False, index=runs.index)
    ok = runs[~failed]
    found = detections(ok, alpha)
    for n in sorted(runs["n_subjects"].astype(int).unique()):
        sel = ok["n_subjects"].astype(int) == n
        of_n = runs["n_subjects"].astype(int) == n
        row: dict = {"n_subjects": int(n), "n_runs": int(sel.sum()),
                     "n_failed": int((failed & of_n).sum())}  # fmt: skip
        for test, _ in TESTS:
            hit = found[test][sel].dropna()
            k, m = int(hit.sum()), int(len(hit))
            lo, hi = clopper_pearson(k, m)
            row.update({f"{test}_runs": m, f"{test}_detected": k,
                        f"{test}_power": k / m if m else float("nan"),
                        f"{test}_lo": lo, f"{test}_hi": hi})  # fmt: skip
        for name, _ in ACCURACIES:
            mean, lo, hi = mean_ci(_num(ok, f"{name}_accuracy")[sel])
            lo, hi = max(lo, 0.0), min(hi, 1.0)  # a proportion: the t interval clipped to [0, 1]
            row.update({f"{name}_accuracy": mean, f"{name}_lo": lo, f"{name}_hi": hi})
        row["bayes_ceiling"] = float(_num(ok, "bayes_ceiling")[sel].mean())
        row["footprint_ceiling"] = float(_num(ok, "footprint_ceiling")[sel].mean())
        row["task_s"] = float(_num(runs, "task_s")[of_n].mean())
        rows.append(row)
    return pd.DataFrame(rows)


def _pct(value: float, lo: float | None = None, hi: float | None = None) -> str:
    if not np.isfinite(value):
        return "n/a"
    text = f"{100 * value:.0f} %"
    if lo is not None and np.isfinite(lo) and np.isfinite(hi):
        text += f" [{100 * lo:.0f}, {100 * hi:.0f}]"
    return text


def power_markdown(table: pd.DataFrame, configuration: Mapping, alpha: float = 0.05) -> str:
    """``power.md``: the table and what its columns mean."""
    model = "model_accuracy" in table and table["model_accuracy"].notna().any()
    head = ["Subjects", "Studies (failed)", *(t for _, t in TESTS), "Labels vs true class",
            "Bayes ceiling", *(["Light model vs true class", "Footprint ceiling"] if model
                               else []), "s per study"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in table.iterrows():
        cells = [str(int(r["n_subjects"])), f"{int(r['n_runs'])} ({int(r['n_failed'])})"]
        cells += [_pct(r[f"{t}_power"], r[f"{t}_lo"], r[f"{t}_hi"]) for t, _ in TESTS]
        cells += [_pct(r["labels_accuracy"], r["labels_lo"], r["labels_hi"]),
                  _pct(r["bayes_ceiling"])]  # fmt: skip
        if model:
            cells += [_pct(r["model_accuracy"], r["model_lo"], r["model_hi"]),
                      _pct(r["footprint_ceiling"])]  # fmt: skip
        cells.append(f"{r['task_s']:.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    effects = configuration.get("effects") or {}
    knobs = ", ".join(f"{k}={v:g}" for k, v in effects.items()) or "the simulator's defaults"
    return "\n".join([
        "# Power of the study's tests against the number of subjects",
        "",
        f"Simulated braking studies (4 sessions of {configuration.get('duration_s', 0):g} s per "
        f"subject, realism {configuration.get('realism') or 'n/a'}, effects: {knobs}), cleaned "
        f"with the default preprocessing; {configuration.get('n_permutations')} permutations "
        f"per test, alpha {alpha:g}, master seed {configuration.get('seed')}.",
        "",
        *lines,
        "",
        "Power: the percentage of studies in which the test detected the effect, with its 95 % "
        "Clopper-Pearson interval. Cluster tests: a positive (active > passive) cluster at Pz "
        f"overlapping 300-500 ms with p < {alpha:g}; the paired (sign-flip) test's p with n "
        "subjects is at least 2 / 2^n, so below 6 subjects it cannot detect anything. "
        f"Latency-RT: the pooled trial-level correlation with r > 0 and p < {alpha:g}. "
        "Accuracy: the mean over studies of the agreement with the simulator's true class, "
        "with a 95 % t interval (clipped to [0, 100] %); the Bayes ceiling is the best a "
        "classifier of the scene alone can expect on the labelled (active, gaze on lead) "
        "trials.",
        "",
    ])  # fmt: skip


def power_figure(table: pd.DataFrame, path: str | Path) -> Path:
    """``power.png``: power vs subjects of each test (Clopper-Pearson bars) and the accuracy
    panel (t-interval bars, the Bayes ceiling dashed)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4), layout="constrained")
    FigureCanvasAgg(fig)
    left, right = fig.subplots(1, 2)
    n = table["n_subjects"].to_numpy(dtype=float)
    for k, ((test, title), marker) in enumerate(zip(TESTS, "osD", strict=True)):
        p = table[f"{test}_power"].to_numpy(dtype=float)
        err = np.vstack([p - table[f"{test}_lo"], table[f"{test}_hi"] - p])
        left.errorbar(
            n * 1.04 ** (k - 1), p, yerr=np.nan_to_num(err), marker=marker, capsize=3, label=title
        )  # dodged sideways so that the bars do not hide each other
    left.axhline(0.8, color="grey", lw=0.8, ls=":")
    left.set(xlabel="subjects", ylabel="power (95 % Clopper-Pearson)", ylim=(-0.03, 1.03),
             title="P(p < 0.05) per study")  # fmt: skip
    left.legend(fontsize=7, loc="lower right")
    for k, ((name, title), marker) in enumerate(zip(ACCURACIES, "o^", strict=True)):
        acc = table[f"{name}_accuracy"].to_numpy(dtype=float)
        if not np.isfinite(acc).any():
            continue
        err = np.vstack([acc - table[f"{name}_lo"], table[f"{name}_hi"] - acc])
        right.errorbar(n * 1.04 ** (2 * k - 1), acc, yerr=np.nan_to_num(err), marker=marker,
                       capsize=3, label=title)  # fmt: skip
    right.plot(n, table["bayes_ceiling"], "k--", marker="_", ms=14, lw=1, label="Bayes ceiling")
    if np.isfinite(table["footprint_ceiling"].to_numpy(dtype=float)).any():
        right.plot(n, table["footprint_ceiling"], "k:", marker="_", ms=14, lw=1,
                   label="footprint ceiling")  # fmt: skip
    right.axhline(0.5, color="grey", lw=0.8, ls=":")
    right.set(xlabel="subjects", ylabel="accuracy vs true class (95 % t)", ylim=(0.4, 1.0),
              title="labels (and model) against the truth")  # fmt: skip
    right.legend(fontsize=7, loc="lower right")
    for ax in (left, right):
        ax.set_xscale("log")
        ax.set_xticks(n, [str(int(v)) for v in n])
        ax.minorticks_off()
        ax.set_xlim(n.min() / 1.3, n.max() * 1.3)
    path = Path(path)
    with cio.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    return path


def write_summary(out: str | Path, runs: pd.DataFrame, configuration: Mapping, *,
                  alpha: float = 0.05) -> pd.DataFrame:  # fmt: skip
    """Write ``power.csv``, ``power.md`` and ``power.png`` into ``out``; return the table."""
    out = Path(out)
    table = aggregate(runs, alpha)
    if table.empty:
        return table
    cio.write_text(out / "power.csv", table.to_csv(index=False, float_format="%.4f"))
    cio.write_text(out / "power.md", power_markdown(table, configuration, alpha))
    power_figure(table, out / "power.png")
    return table


def summary_paragraph(table: pd.DataFrame, out: str | Path) -> str:
    """One paragraph: what was run and written, and the powers at the largest size."""
    if table.empty:
        return f"no study finished; nothing summarised in {out}"
    last = table.iloc[-1]
    cluster = _pct(last["cluster_power"], last["cluster_lo"], last["cluster_hi"])
    run = table.attrs.get("tasks_run", 0)
    reused = table.attrs.get("tasks_reused", 0)
    wall = table.attrs.get("wall_s", float("nan"))
    failed = int(table["n_failed"].sum())
    return (
        f"Ran {run} simulated studies ({reused} reused from a previous run, {failed} failed) "
        f"in {wall:.0f} s over {', '.join(str(int(n)) for n in table['n_subjects'])} subjects. "
        f"At {int(last['n_subjects'])} subjects the trial-level cluster test detected the "
        f"active > passive P3 in {cluster} of {int(last['cluster_runs'])} studies, the paired "
        f"test in "
        f"{_pct(last['paired_power'], last['paired_lo'], last['paired_hi'])}, the latency-RT "
        f"correlation in {_pct(last['latency_power'], last['latency_lo'], last['latency_hi'])};"
        f" the labels agreed with the true class in "
        f"{_pct(last['labels_accuracy'], last['labels_lo'], last['labels_hi'])} of trials "
        f"(Bayes ceiling {_pct(last['bayes_ceiling'])}). Wrote {Path(out) / 'power.csv'}, "
        "power.md, power.png, power_runs.csv (one row per study), runs/ and provenance.json."
    )  # fmt: skip
