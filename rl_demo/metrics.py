"""CARLA-style driving metrics: route completion, infraction penalty, driving score.

Per episode: route completion ``RC`` (% of the route driven), infraction penalty
``IP = penalty ** n_collisions`` (starts at 1.0, x0.6 per collision) and driving score
``DS = RC x IP`` (%). A run's figures are the means over its episodes (CARLA's leaderboard
averages the per-route driving scores, not RC x IP of the means).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

import pandas as pd

#: Multiplier of the infraction penalty per collision (CARLA leaderboard).
COLLISION_PENALTY = 0.6


@dataclass(frozen=True)
class Episode:
    """What one evaluation episode gives the metrics.

    Parameters
    ----------
    route_completion : float
        Fraction of the route driven, in [0, 1].
    n_collisions : int
        Collisions during the episode.
    """

    route_completion: float
    n_collisions: int = 0
    success: bool | None = None
    length: int = 0
    ep_return: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.route_completion <= 1.0:
            raise ValueError(f"route_completion must be in [0, 1], got {self.route_completion}")
        if self.n_collisions < 0:
            raise ValueError(f"n_collisions must be >= 0, got {self.n_collisions}")


def route_completion_pct(episode: Episode) -> float:
    """Route completion (%)."""
    return 100.0 * float(episode.route_completion)


def infraction_penalty(n_collisions: int, penalty: float = COLLISION_PENALTY) -> float:
    """``penalty ** n_collisions``: 1.0 without infraction."""
    if n_collisions < 0:
        raise ValueError(f"n_collisions must be >= 0, got {n_collisions}")
    return float(penalty) ** int(n_collisions)


def driving_score(episode: Episode, penalty: float = COLLISION_PENALTY) -> float:
    """Route completion (%) times the infraction penalty."""
    return route_completion_pct(episode) * infraction_penalty(episode.n_collisions, penalty)


def episode_table(episodes: Iterable[Episode], penalty: float = COLLISION_PENALTY) -> pd.DataFrame:
    """One row per episode: the episode's fields plus ``RC``, ``IP``, ``DS``."""
    rows = []
    for ep in episodes:
        rows.append(
            {
                **asdict(ep),
                "RC": route_completion_pct(ep),
                "IP": infraction_penalty(ep.n_collisions, penalty),
                "DS": driving_score(ep, penalty),
            }
        )
    return pd.DataFrame(rows, columns=[*Episode.__dataclass_fields__, "RC", "IP", "DS"])


def summarize(episodes: Sequence[Episode], penalty: float = COLLISION_PENALTY) -> dict[str, float]:
    """Means over episodes of RC, IP and DS, and the collision rate (episodes with one)."""
    table = episode_table(episodes, penalty)
    if table.empty:
        raise ValueError("no episodes to summarize")
    return {
        "RC": float(table["RC"].mean()),
        "IP": float(table["IP"].mean()),
        "DS": float(table["DS"].mean()),
        "collision_rate": float((table["n_collisions"] > 0).mean()),
        "n_episodes": int(len(table)),
    }


def mean_std_table(runs: pd.DataFrame, by: Sequence[str] = ("scenario", "method")) -> pd.DataFrame:
    """Mean and standard deviation (over seeds, ddof=1; 0 for one seed) of RC, IP, DS per group.

    ``runs``: one row per run with the columns ``by`` and ``RC``, ``IP``, ``DS``.
    """
    grouped = runs.groupby(list(by), sort=False)[["RC", "IP", "DS"]]
    mean = grouped.mean().add_suffix("_mean")
    std = grouped.std(ddof=1).fillna(0.0).add_suffix("_std")
    out = mean.join(std).join(grouped.size().rename("n_seeds"))
    return out.reset_index()[
        [*by, "RC_mean", "RC_std", "IP_mean", "IP_std", "DS_mean", "DS_std", "n_seeds"]
    ]


def markdown_table(table: pd.DataFrame) -> str:
    """The Table 2 layout: ``mean +- std`` per metric, a row per scenario and method."""
    lines = ["| scenario | method | RC (%) | IP | DS (%) | seeds |", "|---|---|---|---|---|---|"]
    for row in table.itertuples(index=False):
        lines.append(
            f"| {row.scenario} | {row.method} | {row.RC_mean:.1f} +- {row.RC_std:.1f} | "
            f"{row.IP_mean:.2f} +- {row.IP_std:.2f} | {row.DS_mean:.1f} +- {row.DS_std:.1f} | "
            f"{row.n_seeds} |"
        )
    return "\n".join(lines) + "\n"


def reference_markdown(table: pd.DataFrame) -> str:
    """The reference drivers' rows (:func:`rl_demo.bench.reference_table`) as Markdown."""
    lines = ["| scenario | reference driver | RC (%) | IP | DS (%) | collisions | success | "
             "episodes |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for row in table.itertuples(index=False):
        success = "-" if pd.isna(row.success_rate) else f"{row.success_rate * 100:.0f} %"
        lines.append(
            f"| {row.scenario} | {row.driver} | {row.RC:.1f} | {row.IP:.2f} | {row.DS:.1f} | "
            f"{row.collision_rate * 100:.0f} % | {success} | {row.n_episodes} |"
        )
    return "\n".join(lines) + "\n"
