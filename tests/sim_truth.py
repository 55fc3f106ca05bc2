"""What the simulator's parameters imply for the statistics the tests recover (imported as
``sim_truth``, like ``hostile``): derived from ``simulation.json`` and the trials' observable
quantities, never from the injected values the stage under test should recover."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd


def implied_latency_rt_r(root, rows: pd.DataFrame, subset=None) -> float:
    """The latency-RT correlation the simulator's parameters imply on ``rows[subset]``
    (``rows``: trials with ``subject`` and ``reaction_time_s``), from the RTs alone, never a
    latency.

    The simulator draws latency = base + slope * (RT - subject's mean RT) + N(0, sd) (the
    ``p3_latency_*`` parameters in ``simulation.json``), so with x = RT - subject's mean RT,
    r = slope cov(x, RT) / (sd(RT) sqrt(slope**2 var(x) + sd**2)). The subject's mean RT over
    all ``rows`` stands for the one it drew, and the clipping of latencies to a window is
    ignored (it moves r by < 0.01 here).
    """
    sim = json.loads((root / "derivatives" / "simulation" / "simulation.json").read_text())
    slope = float(sim["parameters"]["p3_latency_rt_slope"])
    jitter = float(sim["parameters"]["p3_latency_sd_s"])
    rt = rows["reaction_time_s"].to_numpy(float)
    x = rt - rows.groupby("subject")["reaction_time_s"].transform("mean").to_numpy(float)
    if subset is not None:
        rt, x = rt[subset], x[subset]
    spread = np.sqrt(slope**2 * np.var(x, ddof=1) + jitter**2)
    return float(slope * np.cov(x, rt)[0, 1] / (np.std(rt, ddof=1) * spread))
