"""Check a dataset in two levels: plain BIDS EEG, and the study's layout on top.

:func:`validate` returns one :class:`Problem` per problem found (file + what to fix); an empty
list means the dataset is valid. It never raises for a broken dataset.

- ``layout="bids"``: what the official BIDS validator checks for the files the toolkit reads
  (``dataset_description.json``, participants, scans, EEG sidecar and channels, events with
  onset and duration, safe entity labels) plus the loader's own consistency checks (the EEG
  reads, sample count vs. declared duration, no NaN, events and streams inside the recording,
  ``sample`` column vs. onset, frames vs. their index). A valid BIDS EEG dataset passes.
- ``layout="study"``: the study's rules as well: events rows are ``brake_onset`` /
  ``response`` / ``turn_onset`` with a ``trial`` number, ``scans.tsv`` names control mode and
  lighting, the gaze and vehicle physio columns follow their schemas, every recording has gaze,
  vehicle and frames, BIDS 1.10 or newer.
- ``layout=None`` (default): the study layout when ``dataset_description.json`` declares it
  (``"CognitiveRewardLayout": "study"``, written by the simulator), plain BIDS otherwise.

The official validator (``npx bids-validator``) checks the BIDS part independently.
"""

from __future__ import annotations

import logging
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import io
from .dataset import Dataset, Recording
from .errors import DatasetError
from .layout import LAYOUT_KEY, LAYOUTS, STUDY_LAYOUT
from .schemas_io import check_json, check_table

logger = logging.getLogger("cogdata")

_ENTITY_PART = re.compile(r"^(?P<key>[a-z]+)-(?P<value>.*)$")
_SAFE = re.compile(r"^[A-Za-z0-9]+$")


@dataclass(frozen=True)
class Problem:
    """One problem: the file it is in and what to fix."""

    path: Path
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


class _Collector:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.problems: list[Problem] = []

    def add(self, path: Path | str, message: str) -> None:
        path = Path(path)
        try:
            path = path.relative_to(self.root)
        except ValueError:
            pass
        self.problems.append(Problem(path, message))

    def schema_json(self, path: Path, schema: str) -> dict | None:
        try:
            obj = io.read_json(path)
        except DatasetError as exc:
            self.add(path, exc.message)
            return None
        for msg in check_json(obj, schema):
            self.add(path, f"{msg} (schema {schema})")
        return obj

    def schema_tsv(self, path: Path, schema: str, *, required=()) -> pd.DataFrame | None:
        try:
            df = io.read_tsv(path, required=tuple(required))
        except DatasetError as exc:
            self.add(path, exc.message)
            return None
        for msg in check_table(df, schema):
            self.add(path, msg)
        return df


def _check_names(root: Path, col: _Collector) -> None:
    """Entity values in every file and folder name must be alphanumeric and stay inside root."""
    real_root = root.resolve()
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if rel.parts and rel.parts[0] in ("derivatives", "sourcedata", "code", ".git"):
            continue
        if path.is_symlink() and not path.resolve().is_relative_to(real_root):
            col.add(path, "is a link that points outside the dataset root: copy the file in")
        if not path.name.startswith("sub-"):
            continue
        # entities are the "_"-separated parts before the last one (suffix + extension)
        parts = path.name.split("_")[:-1] if path.is_file() else [path.name]
        for part in parts:
            m = _ENTITY_PART.match(part)
            if not m or not _SAFE.match(m["value"]):
                col.add(
                    path,
                    f"entity {part!r} is not <key>-<alphanumeric label>: labels may only use "
                    "[A-Za-z0-9]; rename the file",
                )
                break


def _check_timestamps(col: _Collector, path: Path, df: pd.DataFrame, meta: dict,
                      duration: float | None, what: str) -> None:  # fmt: skip
    ts = pd.to_numeric(df.get("timestamp"), errors="coerce") if "timestamp" in df else None
    if ts is None or ts.isna().any():
        col.add(path, f"{what}: timestamp column missing or not numeric: write seconds")
        return
    t = ts.to_numpy()
    if len(t) == 0:
        col.add(path, f"{what}: no samples: the stream is empty, re-export it")
        return
    diffs = np.diff(t)
    if np.any(diffs <= 0):
        i = int(np.flatnonzero(diffs <= 0)[0])
        col.add(
            path,
            f"{what}: timestamps are not strictly increasing (sample {i + 1}: "
            f"{t[i]:.4f} -> {t[i + 1]:.4f} s): sort the samples or fix the clock",
        )
    sfreq = meta.get("SamplingFrequency")
    if isinstance(sfreq, int | float) and len(t) > 2 and np.all(diffs > 0):
        step = float(np.median(diffs))
        if not np.isclose(step, 1.0 / sfreq, rtol=0.02):
            col.add(
                path,
                f"{what}: median sample interval {step:.5f} s does not match "
                f"SamplingFrequency {sfreq:g} Hz in the JSON sidecar",
            )
    start = meta.get("StartTime")
    if isinstance(start, int | float) and not np.isclose(start, t[0], atol=1e-3):
        col.add(path, f"{what}: StartTime {start:g} s differs from the first timestamp {t[0]:g} s")
    if t[0] < -1e-6:
        col.add(path, f"{what}: starts before the first EEG sample ({t[0]:g} s): one clock only")
    if duration is not None and t[-1] > duration + 0.05:
        col.add(
            path,
            f"{what}: runs to {t[-1]:.3f} s, past the end of the EEG ({duration:.3f} s): "
            "all streams must be on the EEG clock",
        )


def _check_eeg(
    col: _Collector, rec: Recording, *, read_signals: bool
) -> tuple[float | None, float | None]:
    """Check the EEG of one recording; return its duration in s and its sampling rate in Hz
    (None, None when unreadable)."""
    root = rec.root
    sidecar_path = rec.key.sidecar_path(root, "eeg", ".json")
    if sidecar_path.exists():
        col.schema_json(sidecar_path, "eeg_sidecar")
    else:
        col.add(sidecar_path, "missing: every EEG recording needs its _eeg.json sidecar")
    channels_path = rec.key.sidecar_path(root, "channels", ".tsv")
    if channels_path.exists():
        col.schema_tsv(channels_path, "channels")
    try:
        data_file = rec.data_file  # refused when the header points outside the root
        if rec.eeg_file.suffix == ".vhdr":
            if data_file.exists() and data_file.stat().st_size == 0:
                col.add(data_file, "is empty (no samples): re-export the recording")
                return None, None
        raw = rec.eeg()
    except DatasetError as exc:
        col.add(exc.path or rec.eeg_file, exc.message)
        return None, None
    n_ch = len(raw.ch_names)
    if rec.eeg_file.suffix == ".vhdr":
        bytes_per = {"IEEE_FLOAT_32": 4, "INT_16": 2, "INT_32": 4}
        fmt = next((f for f in bytes_per if f in rec.eeg_file.read_text(errors="ignore")), None)
        if fmt and data_file.exists() and data_file.stat().st_size % (n_ch * bytes_per[fmt]):
            col.add(
                data_file,
                f"size {data_file.stat().st_size} B is not a whole number of {n_ch}-channel "
                f"{fmt} samples: the file is truncated; re-export it",
            )
    if raw.n_times < 2:
        col.add(rec.eeg_file, "is empty (no samples): re-export the recording")
        return None, None
    if read_signals:
        chunk = int(raw.info["sfreq"] * 60)
        for start in range(0, raw.n_times, chunk):
            block = raw.get_data(start=start, stop=min(start + chunk, raw.n_times))
            if not np.all(np.isfinite(block)):
                bad = np.flatnonzero(~np.isfinite(block).all(axis=1))
                t = (start + int(np.flatnonzero(~np.isfinite(block[bad[0]]))[0])) / raw.info[
                    "sfreq"
                ]
                col.add(
                    rec.data_file,
                    f"holds NaN/inf samples (channel {raw.ch_names[bad[0]]}, first at {t:.3f} s): "
                    "fill or cut them before writing",
                )
                break
    sfreq = float(raw.info["sfreq"])
    return float(raw.times[-1] + 1.0 / sfreq), sfreq


def _check_event_durations(col: _Collector, path: Path, ev: pd.DataFrame) -> None:
    """BIDS: durations are numbers of seconds or n/a (the study's schema checks its own)."""
    dur = ev["duration"]
    bad = dur.notna() & pd.to_numeric(dur, errors="coerce").isna()
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        col.add(path, f"duration of row {row + 1} is {dur.iloc[row]!r}: write seconds or n/a")


def _check_event_samples(col: _Collector, path: Path, ev: pd.DataFrame,
                         sfreq: float | None) -> None:  # fmt: skip
    """Loader consistency: the ``sample`` column names the sample of ``onset``."""
    if not sfreq or "sample" not in ev:
        return
    onset = pd.to_numeric(ev["onset"], errors="coerce")
    sample = pd.to_numeric(ev["sample"], errors="coerce")
    off = (sample - onset * sfreq).abs() > 1.0
    if off.any():
        row = int(np.flatnonzero(off.to_numpy())[0])
        col.add(
            path,
            f"row {row + 1}: sample {sample.iloc[row]:g} does not match onset "
            f"{onset.iloc[row]:.4f} s x {sfreq:g} Hz: onset and sample must name the same "
            "EEG sample (onset = sample / SamplingFrequency)",
        )


def _check_events(col: _Collector, path: Path, ev: pd.DataFrame, duration: float | None) -> None:
    """Onsets numeric and inside the recording, one event per (onset, type), whole trials."""
    onset = pd.to_numeric(ev["onset"], errors="coerce")
    bad = onset.isna() | ~np.isfinite(onset.fillna(0).to_numpy(dtype=float))
    if bad.any():
        row = int(np.flatnonzero(bad.to_numpy())[0])
        col.add(
            path, f"{int(bad.sum())} event(s) without a numeric onset (first: row {row + 1}, "
            f"{ev['onset'].iloc[row]!r}): every event needs an onset in seconds",
        )  # fmt: skip
    dur = pd.to_numeric(ev["duration"], errors="coerce").fillna(0)
    early = onset < 0
    if early.any():
        col.add(
            path, f"{int(early.sum())} event(s) start before the recording (first at "
            f"{float(onset[early].iloc[0]):.3f} s): onsets are seconds from the first EEG sample",
        )  # fmt: skip
    if duration is not None:
        late = onset + dur > duration
        if late.any():
            col.add(
                path,
                f"{int(late.sum())} event(s) end after the recording ({duration:.3f} s; "
                f"first at {float(onset[late].iloc[0]):.3f} s): fix the onsets",
            )
    kind = ev["trial_type"].astype(str) if "trial_type" in ev else pd.Series("", index=ev.index)
    dup = pd.DataFrame({"onset": onset, "type": kind}).duplicated(keep="first") & ~bad
    if dup.any():
        row = int(np.flatnonzero(dup.to_numpy())[0])
        col.add(
            path, f"{int(dup.sum())} duplicated event(s) (same onset and trial_type; first: "
            f"row {row + 1}, {kind.iloc[row]} at {float(onset.iloc[row]):.3f} s): remove the "
            "copies",
        )  # fmt: skip
    if "trial" in ev:
        trial = pd.to_numeric(ev["trial"], errors="coerce")
        given = ev["trial"].notna()
        not_whole = given & (trial.isna() | (trial.fillna(0) % 1 != 0))
        if not_whole.any():
            row = int(np.flatnonzero(not_whole.to_numpy())[0])
            col.add(
                path, f"{int(not_whole.sum())} trial number(s) are not whole numbers (first: "
                f"row {row + 1}, {ev['trial'].iloc[row]!r}): number trials 1, 2, ...",
            )  # fmt: skip


def _check_recording(col: _Collector, rec: Recording, *, read_signals: bool,
                     study: bool) -> None:  # fmt: skip
    checked = _guarded(col, rec.eeg_file, _check_eeg, col, rec, read_signals=read_signals)
    duration, sfreq = checked if checked is not None else (None, None)
    _guarded(col, rec.eeg_file, _check_streams, col, rec, duration, sfreq, study)


def _guarded(col: _Collector, path: Path, check, *args, **kwargs):
    """Run one check; a problem it raises is reported, and the next check still runs."""
    try:
        return check(*args, **kwargs)
    except DatasetError as exc:
        col.add(exc.path or path, exc.message)
    except Exception as exc:  # noqa: BLE001 - validate reports, it never raises
        logger.debug("validate %s", path, exc_info=True)
        col.add(path, f"could not be checked ({type(exc).__name__}: {_first_line(exc)})")
    return None


def _check_streams(col: _Collector, rec: Recording, duration: float | None,
                   sfreq: float | None, study: bool) -> None:  # fmt: skip
    root = rec.root
    # events
    ev_path = rec.key.sidecar_path(root, "events", ".tsv")
    if ev_path.exists():
        if study:
            ev = col.schema_tsv(ev_path, "events", required=("onset", "duration"))
        else:
            try:
                ev = io.read_tsv(ev_path, required=("onset", "duration"))
            except DatasetError as exc:
                col.add(ev_path, exc.message)
                ev = None
        if ev is not None and len(ev):
            _check_events(col, ev_path, ev, duration)
            if not study:  # the study's events schema checks durations itself
                _check_event_durations(col, ev_path, ev)
            _check_event_samples(col, ev_path, ev, sfreq)
    elif study:
        col.add(ev_path, "missing: the study layout needs the trials' events (brake_onset, "
                "response) of every recording")  # fmt: skip
    if study:
        for stream in ("gaze", "vehicle", "frames"):
            if not rec.has(stream):
                col.add(
                    rec.eeg_file,
                    f"{rec.key.label} has no {stream} stream, which the study layout records "
                    "for every session: add it, or validate with --layout bids",
                )
    # gaze and vehicle physio
    for what, tsv, sidecar_schema, samples_schema in (
        ("gaze", rec.key.gaze_path(root), "physio_eyetrack", "physio_eyetrack_samples"),
        ("vehicle", rec.key.vehicle_path(root), "physio_vehicle", "physio_vehicle_samples"),
    ):
        json_path = tsv.with_name(tsv.name.replace(".tsv.gz", ".json"))
        if not tsv.exists() and not json_path.exists():
            continue
        if not json_path.exists():
            meta = None
        elif study:
            meta = col.schema_json(json_path, sidecar_schema)
        else:
            try:
                meta = io.read_json(json_path)
            except DatasetError as exc:
                col.add(json_path, exc.message)
                continue
        if meta is None:
            if not json_path.exists():
                col.add(json_path, f"missing: the {what} physio file needs its JSON sidecar")
            continue
        try:
            df, meta = io.read_physio(tsv, json_path)
        except DatasetError as exc:
            col.add(exc.path, exc.message)
            continue
        if study:
            for msg in check_table(df, samples_schema):
                col.add(tsv, f"{what}: {msg}")
        _check_timestamps(col, tsv, df, meta, duration, what)
    # frames
    npy = rec.key.frames_path(root)
    index_path = rec.key.frames_index_path(root)
    if npy.exists() or index_path.exists():
        try:
            frames = rec.frames()
        except DatasetError as exc:
            col.add(exc.path, exc.message)
            return
        sidecar = rec.key.frames_path(root, ".json")
        meta = col.schema_json(sidecar, "frames_sidecar") if sidecar.exists() else None
        if meta and list(meta.get("FrameShape", [])) != list(frames.shape[1:]):
            col.add(sidecar, f"FrameShape {meta['FrameShape']} != frames {list(frames.shape[1:])}")
        index = col.schema_tsv(index_path, "frames", required=("frame", "onset"))
        if index is not None:
            if len(index) != len(frames):
                col.add(
                    index_path,
                    f"indexes {len(index)} frames but {npy.name} holds {len(frames)}: "
                    "regenerate the index or the frames",
                )
            onset = pd.to_numeric(index["onset"], errors="coerce").to_numpy()
            if len(onset) > 1 and np.any(np.diff(onset) <= 0):
                col.add(index_path, "frame onsets are not strictly increasing: fix the clock")
            if duration is not None and len(onset) and onset[-1] > duration + 0.05:
                col.add(
                    index_path,
                    f"frames run to {onset[-1]:.3f} s, past the end of the EEG ({duration:.3f} s)",
                )


def declared_layout(description: dict) -> str:
    """The layout a dataset declares in ``dataset_description.json``: ``"study"`` when it has
    ``"CognitiveRewardLayout": "study"``, ``"bids"`` otherwise."""
    if not isinstance(description, dict):
        return "bids"
    return STUDY_LAYOUT if description.get(LAYOUT_KEY) == STUDY_LAYOUT else "bids"


def validate(
    root: str | Path,
    *,
    layout: str | None = None,
    read_signals: bool = True,
    progress: bool = False,
) -> list[Problem]:
    """Validate the dataset at ``root``; return the problems found (empty when valid).

    Parameters
    ----------
    root : path-like
        Dataset root.
    layout : "bids" | "study" | None
        Which rules apply: plain BIDS EEG plus the loader's consistency checks, or the study
        layout on top; None takes the layout the dataset declares (see :func:`declared_layout`).
    read_signals : bool
        Also read every EEG sample (to find NaNs); slower.
    progress : bool
        Show a progress bar over recordings.
    """
    if layout is not None and layout not in LAYOUTS:
        raise ValueError(f"layout {layout!r}: choose one of {', '.join(LAYOUTS)}")
    root = Path(root)
    col = _Collector(root)
    try:
        _validate(root, col, layout=layout, read_signals=read_signals, progress=progress)
    except DatasetError as exc:
        col.add(exc.path or root, exc.message)
    except Exception as exc:  # noqa: BLE001 - validate reports, it never raises
        logger.debug("validate %s", root, exc_info=True)
        col.add(root, f"could not be checked further ({type(exc).__name__}: {_first_line(exc)})")
    return col.problems


def _validate(root: Path, col: _Collector, *, layout: str | None, read_signals: bool,
              progress: bool) -> None:  # fmt: skip
    if not root.is_dir():
        col.add(root, "is not a folder: pass the dataset root")
        return
    desc = root / "dataset_description.json"
    if not desc.exists():
        col.add(desc, "missing: a BIDS dataset root needs dataset_description.json")
        return
    description = col.schema_json(desc, "dataset_description") or {}
    study = (layout or declared_layout(description)) == STUDY_LAYOUT
    _check_names(root, col)
    try:
        ds = Dataset(root)
    except DatasetError as exc:
        col.add(exc.path or root, exc.message)
        return
    if len(ds) == 0:
        col.add(root, "holds no EEG recordings (sub-*/eeg/*_eeg.*): nothing to validate")
    participants = root / "participants.tsv"
    if participants.exists():
        if study:
            table = col.schema_tsv(participants, "participants", required=("participant_id",))
        else:
            try:
                table = io.read_tsv(participants, required=("participant_id",))
            except DatasetError as exc:
                col.add(participants, exc.message)
                table = None
            if table is not None:
                ids = table["participant_id"].astype(str)
                bad = ~ids.str.fullmatch(r"sub-[A-Za-z0-9]+")
                if bad.any():
                    col.add(participants, f"participant_id {ids[bad].iloc[0]!r} is not "
                            "sub-<alphanumeric label>: fix the row")  # fmt: skip
        if table is not None:
            listed = {str(p).removeprefix("sub-") for p in table["participant_id"]}
            for s in sorted(set(ds.subjects) - listed):
                col.add(participants, f"sub-{s} has data but no row: add it")
    has_gaze = any(r.has("gaze") for r in ds)
    version = str(description.get("BIDSVersion", ""))
    if (has_gaze or study) and re.match(r"^1\.[0-9]\.", version):
        col.add(desc, f"BIDSVersion {version}: eye-tracking physio needs BIDS 1.10 or newer")
    for sub in ds.subjects:
        scans = root / f"sub-{sub}" / f"sub-{sub}_scans.tsv"
        if scans.exists():
            if study:
                col.schema_tsv(scans, "scans", required=("filename",))
            else:
                try:
                    io.read_tsv(scans, required=("filename",))
                except DatasetError as exc:
                    col.add(scans, exc.message)
    recordings = list(ds)
    if progress:
        from tqdm import tqdm

        recordings = tqdm(recordings, desc="validate", unit="rec")
    for rec in recordings:
        try:
            _check_recording(col, rec, read_signals=read_signals, study=study)
        except DatasetError as exc:
            col.add(exc.path or rec.eeg_file, exc.message)
        except Exception as exc:  # noqa: BLE001 - validate reports, it never raises
            logger.debug("validate %s", rec.key.label, exc_info=True)
            col.add(rec.eeg_file, f"could not be checked ({type(exc).__name__}: "
                                  f"{_first_line(exc)}): check the recording's files")  # fmt: skip


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:200] if text else type(exc).__name__
