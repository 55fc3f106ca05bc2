"""The ``erp`` command: epochs, statistics and figures of a dataset in ``derivatives/erp``.

:func:`run_erp` writes ``stats.json``, ``trials.tsv``, the figures and ``provenance.json``.
Every file is written to a temporary name and renamed; a failed run leaves what was there.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from cogdata import io as cio
from cogdata.provenance import provenance

from . import epochs as ep_mod
from .outputs import TRIAL_KEYS, epoch_inputs, out_dir, trial_counts, write_description


def run_erp(
    root: str | Path,
    *,
    epoch_params: Mapping | None = None,
    channels: Sequence[str] = ("Cz", "Pz"),
    condition_column: str = "control",
    conditions: Sequence[str] = ("active", "passive"),
    n_permutations: int = 10000,
    seed: int = 0,
    n_jobs: int = 1,
    latency_window: Sequence[float] = (0.25, 0.6),
    rt_bins: int = 5,
    subjects: Sequence[str] | None = None,
    task: str | None = None,
    spatial: bool = True,
    progress: bool = False,
) -> dict:
    """Epoch, test and plot; write ``derivatives/erp/`` (stats.json, trials.tsv, figures/,
    provenance.json). Returns the stats dict (plus ``_summary_lines`` for the console).
    """
    import matplotlib.pyplot as plt

    from .figures import erp_figures, save_figures
    from .stats import erp_statistics, write_stats

    started = time.perf_counter()
    root = Path(root)
    params = {**ep_mod.DEFAULTS, **dict(epoch_params or {})}
    if len(latency_window) != 2 or latency_window[0] >= latency_window[1]:
        raise ValueError(
            f"--latency-window {list(latency_window)}: give start,stop with start<stop"
        )
    if len(conditions) != 2:
        raise ValueError(f"--conditions {list(conditions)}: give exactly two conditions")
    epochs, trials = ep_mod.dataset_epochs(
        root, subjects=subjects, task=task, progress=progress, **params
    )
    if epochs is None:
        raise ValueError(
            f"{root}: no trial is kept after the gaze and artifact checks ({len(trials)} "
            "trials): nothing to analyse"
        )
    missing = [c for c in channels if c not in epochs.ch_names]
    if missing:
        raise ValueError(f"--channels: {missing} not in the recordings; pick from "
                         f"{', '.join(epochs.ch_names[:8])}, ...")  # fmt: skip
    md = epochs.metadata
    if condition_column not in md.columns:
        raise ValueError(f"--condition-column {condition_column!r} is not a trial column; "
                         f"columns: {', '.join(md.columns)}")  # fmt: skip
    present = set(md[condition_column].astype(str))
    absent = [c for c in conditions if c not in present]
    if absent:
        raise ValueError(f"--conditions: {absent} not found in column {condition_column!r} "
                         f"(levels: {', '.join(sorted(present))})")  # fmt: skip
    n_trials = trial_counts(trials)
    extra = [c for c in ("lighting",) if c in md.columns and c != condition_column]
    stats, table = erp_statistics(
        epochs, condition_column=condition_column, conditions=tuple(conditions),
        channels=tuple(channels), n_permutations=n_permutations, seed=seed, spatial=spatial,
        p3_window=tuple(latency_window), n_trials=n_trials, n_jobs=n_jobs,
        extra_columns=tuple(extra), n_rt_bins=rt_bins,
    )  # fmt: skip
    # the per-trial table: every trial (kept or dropped, with the reason), with the latencies
    lat_cols = [c for c in table.columns if c == "p3_latency_s" or c.startswith("mean_uv_")]
    full = trials.merge(table[[*TRIAL_KEYS, *lat_cols]], on=list(TRIAL_KEYS), how="left")
    full = full.rename(columns={"onset": "onset_s"}).drop(
        columns=["sample", "value", "duration", "trial_type"], errors="ignore"
    )
    figures = erp_figures(
        epochs, stats, table, condition_column=condition_column, conditions=tuple(conditions),
        channels=tuple(channels), extra_columns=tuple(extra),
    )  # fmt: skip
    dest = out_dir(root)
    write_description(root)
    fig_paths = save_figures(figures, dest / "figures")
    for fig in figures.values():
        plt.close(fig)
    stats["figures"] = {k: str(Path(v).relative_to(dest)) for k, v in fig_paths.items()}
    stats["epochs"] = params
    write_stats(stats, dest / "stats.json")
    cio.write_tsv(dest / "trials.tsv", full)
    record = provenance(
        tool="cogreward erp",
        inputs=epoch_inputs(root, trials, params["source"]),
        parameters={
            "epochs": params, "channels": list(channels), "condition_column": condition_column,
            "conditions": list(conditions), "n_permutations": n_permutations,
            "latency_window": list(latency_window), "rt_bins": rt_bins, "spatial": spatial,
            "n_jobs": n_jobs,
        },
        seed=seed,
        root=root,
        duration_s=time.perf_counter() - started,
    )  # fmt: skip
    record["outputs"] = {"stats": "stats.json", "trials": "trials.tsv", **stats["figures"]}
    cio.write_json(dest / "provenance.json", record)
    stats["_summary_lines"] = _summary_lines(stats, dest)
    return stats


def _summary_lines(stats: Mapping, dest: Path) -> list[str]:
    lines = []
    n = stats.get("n_trials", {})
    for subject in n.get("subjects_without_kept_trials", []):
        row = n.get("per_subject", {}).get(subject, {})
        lines.append(
            f"warning: sub-{subject} has no kept trial ({row.get('gaze', 0)} dropped for gaze, "
            f"{row.get('artifact', 0)} for artifacts): left out of the statistics"
        )
    lines.append(
        f"trials: {n.get('kept')} kept, {n.get('dropped_gaze')} dropped (gaze), "
        f"{n.get('dropped_artifact')} dropped (artifact), {n.get('dropped_edge', 0)} (edge)"
    )
    ct = stats.get("cluster_test", {})
    sig = [c for c in ct.get("clusters", []) if c.get("p") is not None and c["p"] < 0.05]
    lines.append(
        f"cluster test ({ct.get('n_permutations')} permutations): {len(sig)} significant "
        "cluster(s)"
        + "".join(
            f"; {c['channel_or_space']} {c['tmin_s']:.3f}-{c['tmax_s']:.3f} s p={c['p']:.4f}"
            for c in sig
        )
    )
    lat = stats.get("latency_rt", {})
    if lat.get("r") is not None:
        lines.append(
            f"P3 latency vs RT ({lat.get('level')}): r={lat['r']:.3f}, p={lat['p']:.2g}, "
            f"n={lat['n']}"
        )
    binned = stats.get("latency_rt_binned", {})
    if binned.get("slope") is not None:
        lines.append(
            f"P3 latency vs RT, {binned['n_bins']} RT bins per subject: slope "
            f"{binned['slope']:.3f} s/s, r={binned['r']:.3f}, n={binned['n']} bins"
        )
    figs = stats.get("figures", {})
    if figs:
        lines.append(f"figures: {dest / 'figures'} ({', '.join(sorted(figs))})")
    return lines
