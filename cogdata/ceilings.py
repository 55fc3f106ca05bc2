"""Ceilings of a frame classifier of the simulator's true ERP class.

Two bounds on the accuracy, against the true class, of any classifier that sees only frames:

* :func:`bayes_ceiling`, ``mean(max(p_high, 1 - p_high))``: the best classifier that knows each
  trial's ``p_high``, i.e. everything the simulator's scene variables (gap, TTC, control mode)
  say about the class. A frame classifier reaches it only if the frames show those variables
  exactly.
* :func:`footprint_ceiling`: the best classifier that knows only the pixels the vehicles cover
  in the stack (the ``lead_vehicle`` and ``other_vehicle`` classes of every frame). Stacks with
  the same footprints are the same to it, so within each group of identical footprints it can
  do no better than the group's majority: ``sum_g max(sum p, sum (1 - p)) / N``. It is below the
  Bayes ceiling (Jensen) wherever the renderer draws different scenes alike, e.g. a lead of the
  same few pixels over a range of gaps, and it also does not know the control mode. It leaves out
  the road and lane markings (whose phase encodes where the ego is, not how critical the scene
  is), so a network that reads the ego's speed from the dashes' motion could in principle
  exceed it by what speed adds to the vehicles' footprints; on the simulated drives the class
  depends on the gap and the closing speed, both carried by the lead's footprint.

Both are in-sample: computed on the stacks at hand, the footprint groups from those stacks (a
group of one stack contributes ``max(p, 1 - p)``, so few stacks per footprint push the bound up,
towards the Bayes ceiling).
"""

from __future__ import annotations

import hashlib

import numpy as np

from .layout import SEMANTIC_CLASSES

#: The classes whose pixels make a stack's footprint (:func:`footprint_ceiling`).
FOOTPRINT_CLASSES = ("lead_vehicle", "other_vehicle")


def bayes_ceiling(p_high: np.ndarray) -> float:
    """Expected accuracy of the best classifier that knows ``p_high``: mean(max(p, 1 - p))."""
    p = np.asarray(p_high, dtype=float)
    return float(np.mean(np.maximum(p, 1.0 - p))) if p.size else float("nan")


def footprints(stacks: np.ndarray) -> list[bytes]:
    """One key per stack (``stacks``: uint8 ``(N, K, H, W)`` semantic frames): a digest of which
    pixels of each frame are each of :data:`FOOTPRINT_CLASSES`."""
    stacks = np.asarray(stacks)
    codes = np.zeros(stacks.shape, dtype=np.uint8)
    for code, name in enumerate(FOOTPRINT_CLASSES, start=1):
        codes[stacks == SEMANTIC_CLASSES[name]] = code
    return [hashlib.blake2b(row.tobytes(), digest_size=16).digest()
            for row in codes.reshape(len(codes), -1)]  # fmt: skip


def footprint_ceiling(stacks: np.ndarray, p_high: np.ndarray) -> dict:
    """Accuracy ceiling of a classifier that sees only the vehicles' footprints (module
    docstring), with the number of distinct footprints and the share of stacks whose footprint
    another stack shares."""
    p = np.asarray(p_high, dtype=float)
    if len(p) != len(stacks):
        raise ValueError(f"{len(stacks)} stacks but {len(p)} p_high values")
    if not len(p):
        return {"footprint_ceiling": float("nan"), "n_footprints": 0, "shared_fraction": 0.0}
    index: dict[bytes, int] = {}
    group = np.array([index.setdefault(k, len(index)) for k in footprints(stacks)])
    counts = np.bincount(group)
    high = np.bincount(group, weights=p)
    accuracy = float(np.maximum(high, counts - high).sum() / len(p))
    return {
        "footprint_ceiling": accuracy,
        "n_footprints": int(len(counts)),
        "shared_fraction": float(counts[counts > 1].sum() / len(p)),
    }
