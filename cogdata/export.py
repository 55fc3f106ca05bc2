"""Labelled scene-frame export: the training data of the cognitive reward model.

An export is a folder::

    <out>/manifest.parquet   one row per frame stack (schemas/export_manifest.schema.json)
    <out>/frames.npy         uint8 (N, K, H, W): K frames per stack, memory-mappable, no pickle
    <out>/export.json        what the export holds (schemas/export.schema.json)
    <out>/provenance.json    inputs with checksums, parameters, versions, seed

Row ``i`` of the manifest (its ``index`` column) is stack ``frames[i]``. ``kind`` is
``"labelled"`` for the stack at a kept brake trial (``label`` 1 = high ERP, 0 = low) and
``"unlabelled"`` for stacks sampled away from every brake onset of the same recordings
(``label`` -1), for negatives or pre-training. A stack holds the frames on display at
``onset + offset / frame_rate`` for each offset in ``frame_offsets`` (default ``-2, -1, 0``:
the three consecutive frames ending with the one on display at onset).

:func:`export_frames` writes an export from a dataset and a labels table (the output of
``cogreward labels``); :class:`FrameExport` opens one and :class:`FrameStackDataset` yields
``(frames uint8 [K, H, W], label)`` for a torch ``DataLoader``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from . import io as cio
from .ceilings import bayes_ceiling, footprint_ceiling
from .errors import DatasetError
from .labels_table import (  # noqa: F401 - re-exported: cogdata.export.read_labels
    LABEL_COLUMNS,
    _check_onsets,
    _check_runs,
    check_labels,
    onset_tolerance_s,
    read_labels,
)
from .safety import check_output, check_replace, check_writable, confined_file, safe_output
from .schemas_io import check_json, check_table

TOOL = "cogreward export"
#: Ranges of the export's numeric parameters (checked before any work).
UNLABELLED_EVERY_RANGE = (0.0, 3600.0)
MIN_UNLABELLED_EVERY_S = 0.1
CLEARANCE_RANGE = (0.0, 600.0)
MAX_OFFSETS = 16
MAX_OFFSET = 100
EXPORT_FORMAT = "cogreward-frames"
EXPORT_VERSION = "1.0"
MANIFEST = "manifest.parquet"
FRAMES = "frames.npy"
META = "export.json"
PROVENANCE = "provenance.json"
#: Manifest columns and their pandas dtypes.
MANIFEST_DTYPES: dict[str, str] = {
    "index": "int64",
    "kind": "string",
    "label": "int8",
    "subject": "string",
    "task": "string",
    "acq": "string",
    "run": "string",
    "control": "string",
    "lighting": "string",
    "trial": "int64",
    "trial_id": "string",
    "onset_s": "float64",
    "measure_uv": "float64",
    "true_class": "int8",
    "p_high": "float64",
}
KINDS = ("labelled", "unlabelled")


def trial_id(subject: str, task: str, acq: str | None, run: str | int | None, trial: int) -> str:
    """``sub-01_task-emergencybraking_acq-day_run-1_trial-3`` (``trial--1`` when unlabelled)."""
    parts = [f"sub-{subject}", f"task-{task}"]
    if acq not in (None, "", "n/a"):
        parts.append(f"acq-{acq}")
    if run not in (None, "", "n/a"):
        parts.append(f"run-{run}")
    parts.append(f"trial-{trial}")
    return "_".join(parts)


def frame_stack_indices(
    frame_times: np.ndarray, onsets: np.ndarray, offsets: Sequence[int]
) -> np.ndarray:
    """Frame indices (n, K) of the stacks at ``onsets``: the frame on display at each onset
    (the last frame whose onset is <= t) plus each offset. Raises ValueError where a stack
    would leave the recording.
    """
    from .dataset import frame_on_display

    onsets = np.atleast_1d(np.asarray(onsets, dtype=float))
    on_display = frame_on_display(frame_times, onsets)
    idx = on_display[:, None] + np.asarray(offsets, dtype=int)[None, :]
    outside = (idx < 0).any(axis=1) | (idx >= len(frame_times)).any(axis=1) | (on_display < 0)
    if outside.any():
        first = float(onsets[np.argmax(outside)])
        raise ValueError(
            f"the frame stack at {first:.3f} s (offsets {list(offsets)}) leaves the recording's "
            f"{len(frame_times)} frames"
        )
    return idx


def _unlabelled_onsets(
    frame_times: np.ndarray,
    brake_onsets: np.ndarray,
    *,
    every_s: float,
    clearance_s: float,
    offsets: Sequence[int],
    frame_rate: float,
) -> np.ndarray:
    """Regularly spaced times at least ``clearance_s`` from every brake onset, whose stacks fit."""
    if every_s <= 0 or frame_times.size == 0:
        return np.empty(0)
    lead = -min(min(offsets), 0) / frame_rate
    tail = max(max(offsets), 0) / frame_rate
    start = frame_times[0] + lead + 1.0 / frame_rate
    stop = frame_times[-1] - tail
    times = np.arange(start, stop, every_s)
    if brake_onsets.size:
        dist = np.abs(times[:, None] - np.asarray(brake_onsets)[None, :]).min(axis=1)
        times = times[dist >= clearance_s]
    return np.round(times, 6)


def _with_simulation_truth(manifest: pd.DataFrame, root: Path) -> pd.DataFrame:
    """Add ``true_class`` (1 high, 0 low, -1 unknown) and ``p_high`` (nan where unknown) from the
    simulator's ``derivatives/simulation/trials.tsv`` of the dataset, when it has one."""
    from .layout import SIMULATION_DERIVATIVE

    manifest = manifest.copy()
    manifest["true_class"] = -1
    manifest["p_high"] = np.nan
    path = root / "derivatives" / SIMULATION_DERIVATIVE / "trials.tsv"
    if not path.exists():
        return manifest
    confined_file(path, root, container="the dataset root", owner="a dataset",
                  fix="restore it or remove derivatives/simulation")  # fmt: skip
    truth = pd.read_csv(
        path, sep="\t", na_values=["n/a"], keep_default_na=False,
        dtype={"subject": str, "task": str, "acq": str, "run": str},
    )  # fmt: skip
    if not {"erp_class", "trial"} <= set(truth.columns):
        return manifest
    truth = truth.assign(
        acq=truth["acq"].fillna("n/a"), run=truth["run"].fillna("n/a"),
        true_class=truth["erp_class"].map({"high": 1, "low": 0}).fillna(-1).astype(int),
        p_high=truth["p_high"] if "p_high" in truth else np.nan,
    )[["subject", "task", "acq", "run", "trial", "true_class", "p_high"]]  # fmt: skip
    keys = ["subject", "task", "acq", "run", "trial"]
    merged = manifest.drop(columns=["true_class", "p_high"]).merge(
        truth.astype({"trial": "int64"}), on=keys, how="left", validate="many_to_one"
    )
    unlabelled = merged["kind"] != "labelled"
    merged.loc[unlabelled, "true_class"] = -1
    merged.loc[unlabelled, "p_high"] = np.nan
    merged["true_class"] = merged["true_class"].fillna(-1).astype(int)
    return merged


def export_frames(
    root: str | Path,
    labels: pd.DataFrame,
    out: str | Path,
    *,
    frame_offsets: Sequence[int] = (-2, -1, 0),
    unlabelled_every_s: float = 2.0,
    unlabelled_clearance_s: float = 1.5,
    overwrite: bool = False,
    labels_path: str | Path | None = None,
    progress: bool = False,
) -> Path:
    """Write the labelled (and unlabelled) frame stacks of the trials in ``labels``.

    Parameters
    ----------
    root : path
        The BIDS dataset the labels were computed on.
    labels : DataFrame
        One row per trial: :data:`LABEL_COLUMNS` (``label`` "high"/"low"; rows with a missing
        label are left out), optionally ``control``, ``lighting``, ``measure_uv``.
    out : path
        The export folder (written atomically; refused if it exists unless ``overwrite``).
    frame_offsets : sequence of int
        Frames per stack, relative to the frame on display at onset.
    unlabelled_every_s, unlabelled_clearance_s : float
        Unlabelled stacks every ``unlabelled_every_s`` seconds of each recording, at least
        ``unlabelled_clearance_s`` from every brake onset; ``unlabelled_every_s=0`` disables them.
    labels_path : path | None
        Where ``labels`` was read from (recorded in the provenance with its checksum).
    """
    from .dataset import Dataset
    from .layout import FRAME_RATE
    from .provenance import provenance

    started = time.perf_counter()
    root = Path(root)
    offsets = [int(o) for o in frame_offsets]
    if not 1 <= len(offsets) <= MAX_OFFSETS or len(set(offsets)) != len(offsets):
        raise ValueError(f"--offsets {offsets}: give 1-{MAX_OFFSETS} distinct frame offsets")
    if any(abs(o) > MAX_OFFSET for o in offsets):
        raise ValueError(f"--offsets {offsets}: each offset must lie in [-{MAX_OFFSET}, "
                         f"{MAX_OFFSET}] frames")  # fmt: skip
    for name, value, (lo, hi) in (
        ("--unlabelled-every-s", unlabelled_every_s, UNLABELLED_EVERY_RANGE),
        ("unlabelled_clearance_s", unlabelled_clearance_s, CLEARANCE_RANGE),
    ):
        if not (np.isfinite(value) and lo <= value <= hi):
            raise ValueError(f"{name} {value}: must be a number in [{lo:g}, {hi:g}] s")
    if 0 < unlabelled_every_s < MIN_UNLABELLED_EVERY_S:
        raise ValueError(f"--unlabelled-every-s {unlabelled_every_s}: use 0 (none) or at least "
                         f"{MIN_UNLABELLED_EVERY_S:g} s (one frame)")  # fmt: skip
    check_labels(labels, labels_path)
    check_output(out, [root, *([labels_path] if labels_path is not None else [])],
                 allowed=[root / "derivatives"])  # fmt: skip
    check_writable(out)
    check_replace(out, tool=TOOL, overwrite=overwrite)
    labels = labels.copy()
    labels = labels[labels["label"].notna() & (labels["label"].astype(str) != "n/a")]
    if labels.empty:
        raise DatasetError(labels_path, "the labels table has no labelled trial: nothing to "
                                        "export; relabel or give another --labels")  # fmt: skip
    labels["label_int"] = labels["label"].astype(str).map({"high": 1, "low": 0, "1": 1, "0": 0})
    labels["run"] = labels["run"].astype(str)
    _check_runs(labels, labels_path)
    ds = Dataset(root)
    groups = labels.groupby(["subject", "task", "acq", "run"], sort=True)
    rows: list[dict] = []
    stacks: list[np.ndarray] = []
    inputs: list[Path] = []
    shape: tuple[int, int] | None = None
    iterator = groups
    if progress:
        from tqdm.auto import tqdm

        iterator = tqdm(groups, total=groups.ngroups, desc="export", unit="recording")
    for (subject, task, acq, run), trials in iterator:
        try:
            rec = ds.recording(
                subject=subject,
                task=task,
                acq=None if acq in ("", "n/a") else acq,
                run=None if run in ("", "n/a") else int(run),
            )
        except (KeyError, ValueError):
            raise DatasetError(
                labels_path, f"row {trials.index[0] + 1}: {root} does not hold the recording "
                f"sub-{subject} task-{task} acq-{acq} run-{run} the row names: the labels "
                "belong to another dataset or the row is wrong; relabel this dataset "
                "(`cogreward labels ROOT`)",
            ) from None  # fmt: skip
        events = rec.events()
        _check_onsets(trials, events, rec, labels_path)
        frames = rec.frames()
        times = rec.frame_times()
        if shape is None:
            shape = tuple(frames.shape[1:])
        elif tuple(frames.shape[1:]) != shape:
            raise DatasetError(
                rec.key.frames_path(rec.root),
                f"frames of {rec.key.label} are {frames.shape[1:]}, others {shape}: "
                "one export holds one frame size",
            )
        trials = trials.sort_values("onset_s", kind="stable")
        onsets = trials["onset_s"].astype(float).to_numpy()
        end = rec.duration_s if rec.duration_s is not None else float(times[-1]) + 1 / FRAME_RATE
        if onsets.size and onsets.max() > end:
            raise DatasetError(
                labels_path, f"the trial of {rec.key.label} at onset_s {onsets.max():g} lies "
                f"after the end of the recording ({end:g} s): the labels belong to another "
                "dataset or the row is wrong; relabel",
            )  # fmt: skip
        try:
            idx = frame_stack_indices(times, onsets, offsets)
        except ValueError as exc:
            raise DatasetError(
                labels_path, f"{rec.key.label}: {exc}: choose --offsets that fit, or drop the "
                "trial from the labels table",
            ) from None  # fmt: skip
        stacks.append(np.asarray(frames[idx.ravel()]).reshape(len(onsets), len(offsets), *shape))
        for (_, trow), onset in zip(trials.iterrows(), onsets, strict=True):
            rows.append(
                {
                    "kind": "labelled",
                    "label": int(trow["label_int"]),
                    "subject": subject, "task": task, "acq": acq, "run": run,
                    "control": str(trow.get("control", rec.control or "n/a")),
                    "lighting": str(trow.get("lighting", rec.lighting or "n/a")),
                    "trial": int(trow["trial"]),
                    "trial_id": trial_id(subject, task, acq, run, int(trow["trial"])),
                    "onset_s": float(onset),
                    "measure_uv": float(trow.get("measure_uv", np.nan)),
                }
            )  # fmt: skip
        brakes = events.loc[events["trial_type"] == "brake_onset", "onset"].astype(float)
        free = _unlabelled_onsets(
            times, brakes.to_numpy(), every_s=unlabelled_every_s,
            clearance_s=unlabelled_clearance_s, offsets=offsets, frame_rate=FRAME_RATE,
        )  # fmt: skip
        if free.size:
            idx = frame_stack_indices(times, free, offsets)
            stacks.append(np.asarray(frames[idx.ravel()]).reshape(len(free), len(offsets), *shape))
            for t in free:
                rows.append(
                    {
                        "kind": "unlabelled", "label": -1,
                        "subject": subject, "task": task, "acq": acq, "run": run,
                        "control": rec.control or "n/a", "lighting": rec.lighting or "n/a",
                        "trial": -1, "trial_id": trial_id(subject, task, acq, run, -1),
                        "onset_s": float(t), "measure_uv": float("nan"),
                    }
                )  # fmt: skip
        inputs += [
            rec.key.frames_path(rec.root),
            rec.key.frames_index_path(rec.root),
            rec.key.sidecar_path(rec.root, "events", ".tsv"),
            rec.key.sidecar_path(rec.root, "eeg", ".json"),
        ]  # every file read
    manifest = pd.DataFrame(rows)
    manifest.insert(0, "index", np.arange(len(manifest), dtype=np.int64))
    manifest = _with_simulation_truth(manifest, root)
    manifest = manifest.astype(MANIFEST_DTYPES)
    array = np.concatenate(stacks, axis=0).astype(np.uint8, copy=False)
    labelled = manifest[manifest["kind"] == "labelled"]
    n_high = int((labelled["label"] == 1).sum())
    meta = {
        "format": EXPORT_FORMAT,
        "version": EXPORT_VERSION,
        "n_stacks": int(len(manifest)),
        "n_labelled": int(len(labelled)),
        "n_unlabelled": int(len(manifest) - len(labelled)),
        "class_balance": {"high": n_high, "low": int(len(labelled) - n_high)},
        "frame_offsets": offsets,
        "frame_rate_hz": float(FRAME_RATE),
        "frame_shape": [int(s) for s in shape],
        "dtype": "uint8",
        "subjects": sorted(manifest["subject"].unique().tolist()),
        "unlabelled_every_s": float(unlabelled_every_s),
        "unlabelled_clearance_s": float(unlabelled_clearance_s),
        "dataset": str(root),
    }
    simulated = manifest["true_class"] >= 0
    if simulated.any():
        p = manifest.loc[simulated, "p_high"].to_numpy(dtype=float)
        visible = footprint_ceiling(array[manifest.loc[simulated, "index"].to_numpy()], p)
        meta["simulation"] = {
            "n_labelled_with_truth": int(simulated.sum()),
            "label_agreement_with_true_class": round(
                float(
                    (
                        manifest.loc[simulated, "label"] == manifest.loc[simulated, "true_class"]
                    ).mean()
                ),
                4,
            ),  # fmt: skip
            "true_high_fraction": round(float(manifest.loc[simulated, "true_class"].mean()), 4),
            "bayes_ceiling": round(bayes_ceiling(p), 4),
            "bayes_ceiling_definition": "mean(max(p_high, 1 - p_high)) over the labelled stacks: "
            "the expected accuracy against the true class of the best classifier that knows each "
            "trial's p_high (the scene's gap and TTC, and the control mode)",
            "footprint_ceiling": round(visible["footprint_ceiling"], 4),
            "n_footprints": visible["n_footprints"],
            "footprint_shared_fraction": round(visible["shared_fraction"], 4),
            "footprint_ceiling_definition": "sum over groups of labelled stacks with identical "
            "vehicle pixels (lead and other vehicles, every frame) of max(sum p_high, "
            "sum (1 - p_high)), over the stacks: the ceiling of a classifier that sees only the "
            "vehicles' footprints in the frames (cogdata.ceilings)",
        }
    label_meta = labels.attrs.get("label_rule")
    if label_meta is not None:
        meta["label_rule"] = label_meta
    errors = check_json(meta, "export")
    if errors:  # a bug, not bad input
        raise RuntimeError(f"export.json does not match its schema: {errors[0]}")
    errors = check_table(manifest, "export_manifest")
    if errors:
        raise RuntimeError(f"manifest does not match its schema: {errors[0]}")
    inputs_all = [root, *([labels_path] if labels_path is not None else [])]
    with safe_output(out, tool=TOOL, inputs=inputs_all, overwrite=overwrite,
                     allowed=[root / "derivatives"]) as tmp:  # fmt: skip
        cio.save_npy(tmp / FRAMES, array)
        manifest.to_parquet(tmp / MANIFEST, index=False)
        meta["frames_sha256"] = cio.sha256sum(tmp / FRAMES)
        meta["manifest_sha256"] = cio.sha256sum(tmp / MANIFEST)
        cio.write_json(tmp / META, meta)
        prov_inputs = [p for p in inputs if Path(p).exists()]
        if labels_path is not None:
            prov_inputs.insert(0, Path(labels_path))
        record = provenance(
            tool=TOOL,
            inputs=prov_inputs,
            parameters={
                "frame_offsets": offsets,
                "unlabelled_every_s": unlabelled_every_s,
                "unlabelled_clearance_s": unlabelled_clearance_s,
            },
            seed=None,
            root=root,
            duration_s=time.perf_counter() - started,
        )
        record["outputs"] = {"frames": FRAMES, "manifest": MANIFEST, "meta": META}
        cio.write_json(tmp / PROVENANCE, record)
    return Path(out)


class FrameExport:
    """An export folder opened for reading: ``manifest`` (DataFrame), ``frames`` (memmap,
    uint8 (N, K, H, W)) and ``meta`` (export.json).

    Refuses, with a one-line :class:`DatasetError`, a folder that is not an export, a manifest
    whose rows do not match the frames, frames of another dtype or shape than declared, and
    (``verify=True``) files whose checksums differ from ``export.json``.
    """

    def __init__(self, path: str | Path, *, verify: bool = False) -> None:
        self.path = Path(path)
        meta_path = self.path / META
        if not meta_path.exists() and not meta_path.is_symlink():
            raise DatasetError(
                self.path,
                "is not a frame export (no export.json): run `cogreward export ROOT --out DIR`",
            )
        self._check_file(META)
        self.meta = cio.read_json(meta_path)
        if self.meta.get("format") != EXPORT_FORMAT:
            raise DatasetError(
                meta_path,
                f"format is {self.meta.get('format')!r}, not {EXPORT_FORMAT!r}: not a frame export",
            )
        errors = check_json(self.meta, "export")
        if errors:
            raise DatasetError(meta_path, f"{errors[0]}; regenerate the export")
        manifest_path = self.path / MANIFEST
        if not manifest_path.exists() and not manifest_path.is_symlink():
            raise DatasetError(manifest_path, "missing: regenerate the export")
        for name in (MANIFEST, FRAMES, PROVENANCE):  # every file read: before reading any
            if (self.path / name).exists() or (self.path / name).is_symlink():
                self._check_file(name)
        if verify:
            for name, key in ((FRAMES, "frames_sha256"), (MANIFEST, "manifest_sha256")):
                if key in self.meta and cio.sha256sum(self.path / name) != self.meta[key]:
                    raise DatasetError(
                        self.path / name,
                        "checksum differs from export.json: "
                        "the file changed or is corrupt; regenerate the export",
                    )
        try:
            self.manifest = pd.read_parquet(manifest_path)
        except Exception as exc:  # noqa: BLE001 - pyarrow raises several types
            raise DatasetError(manifest_path, f"cannot be read ({exc}); regenerate it") from None
        missing = [c for c in MANIFEST_DTYPES if c not in self.manifest.columns]
        if missing:
            raise DatasetError(manifest_path, f"lacks column(s) {missing}; regenerate it")
        self._check_manifest(manifest_path)
        self.frames = cio.open_npy(self.path / FRAMES)
        expected = (int(self.meta["n_stacks"]), len(self.meta["frame_offsets"]),
                    *self.meta["frame_shape"])  # fmt: skip
        if self.frames.dtype != np.uint8 or tuple(self.frames.shape) != expected:
            raise DatasetError(
                self.path / FRAMES,
                f"holds {self.frames.dtype} {self.frames.shape}"
                f", export.json declares uint8 {expected}; regenerate the export",
            )
        if len(self.manifest) != expected[0] or not np.array_equal(
            self.manifest["index"].to_numpy(), np.arange(expected[0])
        ):
            raise DatasetError(manifest_path, "rows do not match frames.npy; regenerate it")
        self._check_meta(meta_path)

    def _check_file(self, name: str) -> None:
        """Refuse a file of the export that is a link out of its folder, a folder, a FIFO or
        a device (a link to ``/dev/zero`` would be read forever)."""
        confined_file(self.path / name, self.path, container="the export folder",
                      owner="an export", fix="regenerate the export")  # fmt: skip

    def _check_manifest(self, manifest_path: Path) -> None:
        """The manifest's columns against their schema, and every label against its kind."""
        errors = check_table(self.manifest, "export_manifest")
        if errors:
            raise DatasetError(
                manifest_path, f"{errors[0]}: the manifest was edited or is corrupt; "
                "regenerate the export",
            )  # fmt: skip
        kind = self.manifest["kind"].astype(str).to_numpy()
        label = self.manifest["label"].to_numpy()
        wrong = ((kind == "labelled") & ~np.isin(label, (0, 1))) | (
            (kind == "unlabelled") & (label != -1)
        )
        if wrong.any():
            i = int(np.flatnonzero(wrong)[0])
            raise DatasetError(
                manifest_path, f"stack {i} is {kind[i]} with label {label[i]}: labelled "
                "stacks are 1 (high) or 0 (low), unlabelled ones -1; the manifest was edited; "
                "regenerate the export",
            )  # fmt: skip

    def _check_meta(self, meta_path: Path) -> None:
        """export.json's counts, classes and subjects against the manifest, and its
        parameters against the export's provenance (export.json carries no checksum)."""
        labelled = self.manifest[self.manifest["kind"] == "labelled"]
        n_high = int((labelled["label"] == 1).sum())
        found = {
            "n_labelled": len(labelled),
            "n_unlabelled": len(self.manifest) - len(labelled),
            "class_balance": {"high": n_high, "low": len(labelled) - n_high},
            "subjects": sorted(self.manifest["subject"].astype(str).unique().tolist()),
        }
        for key, value in found.items():
            if self.meta.get(key) != value:
                raise DatasetError(
                    meta_path, f"{key} is {json.dumps(self.meta.get(key))} but "
                    f"{MANIFEST} holds {json.dumps(value)}: export.json was edited; "
                    "regenerate the export",
                )  # fmt: skip
        prov_path = self.path / PROVENANCE
        if not prov_path.exists():
            return
        record = cio.read_json(prov_path)
        parameters = record.get("parameters")
        if record.get("tool") != TOOL or not isinstance(parameters, dict):
            return
        for key in ("frame_offsets", "unlabelled_every_s", "unlabelled_clearance_s"):
            if key in parameters and self.meta.get(key) != parameters[key]:
                raise DatasetError(
                    meta_path, f"{key} is {json.dumps(self.meta.get(key))} but {PROVENANCE} "
                    f"records {json.dumps(parameters[key])}, the value the stacks were made "
                    "with: export.json was edited; regenerate the export",
                )  # fmt: skip

    def __repr__(self) -> str:
        m = self.meta
        return (
            f"<FrameExport {self.path.name}: {m['n_labelled']} labelled + {m['n_unlabelled']} "
            f"unlabelled stacks of {len(m['frame_offsets'])}x{m['frame_shape'][0]}x"
            f"{m['frame_shape'][1]}, {len(m['subjects'])} subjects>"
        )

    def __len__(self) -> int:
        return len(self.manifest)

    def labelled(self) -> pd.DataFrame:
        """The manifest rows of the labelled stacks."""
        return self.manifest[self.manifest["kind"] == "labelled"]

    def dataset(self, kind: str = "labelled", *, as_tensors: bool = False, rows=None):
        """A :class:`FrameStackDataset` over the stacks of ``kind`` (or the given manifest rows)."""
        return FrameStackDataset(self, kind=kind, as_tensors=as_tensors, rows=rows)


class FrameStackDataset:
    """Map-style dataset of ``(frames uint8 [K, H, W], label)``; works with a torch DataLoader.

    Parameters
    ----------
    export : FrameExport | path
        The export.
    kind : {"labelled", "unlabelled", "all"}
        Which stacks.
    as_tensors : bool
        Return ``torch.Tensor`` (uint8 frames, int64 label) instead of numpy.
    rows : array of int | None
        Manifest ``index`` values to use (e.g. one cross-validation fold), instead of ``kind``.
    """

    def __init__(self, export, *, kind: str = "labelled", as_tensors: bool = False, rows=None):
        self.export = export if isinstance(export, FrameExport) else FrameExport(export)
        if kind not in (*KINDS, "all"):
            raise ValueError(f"kind={kind!r}: use 'labelled', 'unlabelled' or 'all'")
        manifest = self.export.manifest
        if rows is not None:
            self.indices = np.asarray(rows, dtype=np.int64)
        elif kind == "all":
            self.indices = manifest["index"].to_numpy()
        else:
            self.indices = manifest.loc[manifest["kind"] == kind, "index"].to_numpy()
        self.labels = manifest["label"].to_numpy()[self.indices].astype(np.int64)
        self.as_tensors = as_tensors

    def __len__(self) -> int:
        return int(self.indices.size)

    def __getitem__(self, i: int):
        if not -len(self) <= i < len(self):
            raise IndexError(f"stack {i} out of range ({len(self)} stacks)")
        row = int(self.indices[i])
        frames = np.array(self.export.frames[row])  # a copy: memmaps are read-only
        label = int(self.labels[i])
        if self.as_tensors:
            import torch

            return torch.from_numpy(frames), torch.tensor(label, dtype=torch.int64)
        return frames, label
