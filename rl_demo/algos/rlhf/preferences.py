"""RLHF's preferences: ``left`` / ``right`` / ``cannot_tell`` for a pair of clip ids, from the
:class:`SimulatedAnnotator` (the default) or people's answers in a CSV
(:func:`read_preferences`).

The CSV has a header and one row per answer, columns ``left``, ``right`` (clip ids of the
clip set shown) and ``choice`` (``left``, ``right`` or ``cannot-tell``; also ``cannot_tell``
and ``cannot tell``, case-insensitive); other columns (e.g. ``annotator``) are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .clips import ClipSet, PreferenceError

CHOICES = ("left", "right", "cannot_tell")
#: Spellings of the choices accepted in a CSV (case-insensitive).
CHOICE_ALIASES = {
    "left": "left", "right": "right", "cannot_tell": "cannot_tell", "cannot-tell": "cannot_tell",
    "cannot tell": "cannot_tell",
}  # fmt: skip
#: Target probability that the left clip is preferred, per choice.
TARGETS = {"left": 1.0, "right": 0.0, "cannot_tell": 0.5}


def safer(clips: ClipSet, left: np.ndarray, right: np.ndarray, ttc_margin_s: float) -> np.ndarray:
    """The true preference: ``left``, ``right`` or ``cannot_tell`` for each pair of indices."""
    cl, cr = clips.collisions[left], clips.collisions[right]
    tl, tr = clips.min_ttc[left], clips.min_ttc[right]
    out = np.where(tl > tr, "left", "right").astype(object)
    out[np.abs(tl - tr) < ttc_margin_s] = "cannot_tell"
    out[cl < cr] = "left"
    out[cl > cr] = "right"
    return out.astype(str)


@dataclass
class SimulatedAnnotator:
    """Prefers the safer clip (fewer collisions, then larger smallest TTC), with errors.

    Parameters
    ----------
    error_rate : float
        Probability that a decided answer is flipped (cannot-tell answers are kept).
    ttc_margin_s : float
        With equal collisions, smallest TTCs closer than this are "cannot tell" (s).
    seed : int
        Seeds the errors.
    """

    error_rate: float = 0.1
    ttc_margin_s: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0 <= self.error_rate <= 0.5:
            raise ValueError(f"error_rate must be in [0, 0.5], got {self.error_rate}")

    def __call__(
        self, clips: ClipSet, left: np.ndarray, right: np.ndarray, query: int | None = None
    ) -> np.ndarray:
        """Answers for pairs of clip indices; ``query`` (a batch number) draws other errors."""
        rng = np.random.default_rng(self.seed if query is None else [self.seed, 2, query])
        truth = safer(clips, left, right, self.ttc_margin_s)
        flip = (rng.random(len(truth)) < self.error_rate) & (truth != "cannot_tell")
        out = truth.copy()
        out[flip & (truth == "left")] = "right"
        out[flip & (truth == "right")] = "left"
        return out

    def annotate(self, clips: ClipSet, n_pairs: int) -> pd.DataFrame:
        """``n_pairs`` random pairs of different clips, annotated: ``left, right, choice``."""
        rng = np.random.default_rng([self.seed, 1])
        left = rng.integers(0, len(clips), n_pairs)
        right = (left + rng.integers(1, len(clips), n_pairs)) % len(clips)
        ids = np.asarray(clips.ids)
        return pd.DataFrame(
            {"left": ids[left], "right": ids[right], "choice": self(clips, left, right)}
        )


def read_preferences(path: str | Path, clip_ids, checksums: dict[str, str] | None = None,
                     require_checksums: bool = False) -> pd.DataFrame:  # fmt: skip
    """Read ``left,right,choice`` rows (clip ids; ``left``/``right``/``cannot-tell``).

    ``checksums`` (``clip id -> SHA-256``, :meth:`ClipSet.checksums`): where the CSV has
    ``left_sha256`` and ``right_sha256`` columns (``cogreward prefs`` writes them), every row's
    must be its clips'; with ``require_checksums`` a CSV without them is refused.

    Raises :class:`PreferenceError` (one line naming the file, the row and the fix) for a
    missing file or column, a file that is not a CSV, no rows, an unknown clip id, a clip
    against itself, an unknown choice, or a clip checksum that is not the clip set's.
    """
    path = Path(path)
    if not path.is_file():
        raise PreferenceError(path, "not found: pass the CSV of preferences (left,right,choice)")
    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except (pd.errors.ParserError, UnicodeDecodeError, pd.errors.EmptyDataError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PreferenceError(
            path, f"is not a CSV ({first}): write left,right,choice rows"
        ) from None
    table.columns = [str(c).strip().lower() for c in table.columns]
    missing = [c for c in ("left", "right", "choice") if c not in table.columns]
    if missing:
        raise PreferenceError(
            path, f"has no {', '.join(missing)} column: the header must be left,right,choice"
        )
    if table.empty:
        raise PreferenceError(path, "holds no preference: add left,right,choice rows")
    known = set(clip_ids)
    choices = []
    for i, row in enumerate(table.itertuples(index=False), start=2):
        left, right = str(row.left).strip(), str(row.right).strip()
        for side, clip in (("left", left), ("right", right)):
            if clip not in known:
                raise PreferenceError(
                    path, f"line {i}: {side} clip {clip!r} is not in the clip set: use its ids"
                )
        if left == right:
            raise PreferenceError(path, f"line {i}: clip {left!r} against itself: remove the row")
        choice = CHOICE_ALIASES.get(str(row.choice).strip().lower())
        if choice is None:
            raise PreferenceError(
                path,
                f"line {i}: choice {row.choice!r} is not left, right or cannot-tell: fix the row",
            )
        choices.append(choice)
    if checksums is not None:
        _check_checksums(path, table, checksums, require_checksums)
    return pd.DataFrame(
        {"left": table["left"].str.strip(), "right": table["right"].str.strip(), "choice": choices}
    )


def _check_checksums(path: Path, table: pd.DataFrame, checksums: dict[str, str],
                     required: bool) -> None:  # fmt: skip
    """Each row's ``left_sha256`` / ``right_sha256`` against the clip set's own checksums."""
    columns = ("left_sha256", "right_sha256")
    if not all(c in table.columns for c in columns):
        if required:
            raise PreferenceError(path, "has no left_sha256,right_sha256 columns, so its rows "
                                  "cannot be checked against the exported clips: collect the "
                                  "answers with `cogreward prefs CLIPS --out CSV`")  # fmt: skip
        return
    for i, row in enumerate(table.itertuples(index=False), start=2):
        for side in ("left", "right"):
            clip = str(getattr(row, side)).strip()
            if str(getattr(row, f"{side}_sha256")).strip() != checksums[clip]:
                raise PreferenceError(
                    path, f"line {i}: {side} clip {clip!r} has another checksum than the clip "
                    "set's: these answers are about other clips; pass the clip set they were "
                    "given on (--rlhf-clips)",
                )  # fmt: skip


def check_rlhf_inputs(clips: str | Path | None, preferences: str | Path | None,
                      env_ids: list[str]) -> None:  # fmt: skip
    """Refuse, before any run, a saved clip set or a preferences CSV RLHF cannot use.

    ``clips``: a folder written by :meth:`ClipSet.save` (the clips before training; alone, the
    simulated annotator is asked about them). ``preferences``: people's answers about those
    clips (needs ``clips``). ``env_ids``: the environments of the grid's RLHF runs: the clip
    set's own (``env_id.txt``) must be each of them, and a clip set that names none may serve
    one environment only. A folder written by ``bench-rl --export-clips`` (its
    ``manifest.json``) must still hold the frames it was exported with, and a CSV about it must
    carry each row's clip checksums (``cogreward prefs`` writes them), equal to its clips'.
    """
    if preferences is not None and clips is None:
        raise ValueError("--preferences needs --rlhf-clips DIR (the clip set its rows answer: "
                         "the folder `bench-rl --export-clips` wrote)")  # fmt: skip
    if clips is None:
        return
    clip_set = ClipSet.load(clips)
    wrong = [e for e in env_ids if clip_set.env_id and e != clip_set.env_id]
    if wrong:
        raise PreferenceError(clips, f"holds clips of {clip_set.env_id}, not {wrong[0]}: run "
                              "RLHF on that scenario only (--scenarios)")  # fmt: skip
    if not clip_set.env_id and len(set(env_ids)) > 1:
        raise PreferenceError(clips, "names no environment (env_id.txt) and the grid has "
                              "several: run RLHF on one scenario (--scenarios)")  # fmt: skip
    exported = (Path(clips) / "manifest.json").exists()
    if exported:
        from ...prefs.manifest import check_export_frames

        check_export_frames(clips, clip_set)
    if preferences is not None:
        read_preferences(preferences, clip_set.ids, clip_set.checksums(), exported)
