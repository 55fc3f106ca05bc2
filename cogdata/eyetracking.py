"""Import real eye tracking: an EyeLink ``.asc`` export into the dataset's gaze physio file.

The samples are read with :func:`mne.io.read_raw_eyelink`, put on the EEG clock through the
trigger events both devices recorded, and written as the recording's BIDS eye-tracking physio
(``_recording-eye1_physio.tsv.gz`` + ``.json``: ``timestamp`` in s from the first EEG sample,
``x_coordinate``/``y_coordinate`` in screen pixels, ``pupil_size``).

Alignment: each EyeLink message (``MSG`` line) whose text, or its last word, equals an EEG
event's ``trial_type`` or ``value`` is a shared event; the k-th occurrence on one device is
paired with the k-th on the other. A straight line ``t_eeg = offset + rate * t_eye`` is fitted
through at least two pairs (the rate absorbs clock drift), and every pair must lie within
``tolerance_s`` of it; otherwise the file is refused with one line saying why. A gaze file
with no shared trigger is refused: its clock cannot be placed on the EEG's.

Marked samples: lost samples (EyeLink writes ``.`` for them) and blinks (``SBLINK``/``EBLINK``,
MNE's ``BAD_blink`` annotations) have NaN coordinates and pupil, which the loader and the gaze
check treat as invalid; samples before the first or after the last EEG sample are dropped.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np
import pandas as pd

from .dataset import Recording
from .errors import DatasetError

logger = logging.getLogger("cogdata")


def _eeg_event_keys(rec: Recording) -> pd.DataFrame:
    events = rec.events()
    keys = []
    for _, row in events.iterrows():
        names = {str(row.get(c)) for c in ("trial_type", "value") if pd.notna(row.get(c))}
        names |= {n.removesuffix(".0") for n in names}
        keys.append((float(row["onset"]), names))
    return pd.DataFrame(keys, columns=["onset", "names"])


def _message_times(raw) -> list[tuple[float, str]]:
    """(time on the tracker's recording clock in s, message text) of every EyeLink message."""
    ann = raw.annotations
    offset = raw.first_time if ann.orig_time is not None else 0.0
    skip = ("BAD_", "fixation", "saccade", "blink")
    return [
        (float(onset - offset), str(desc).strip())
        for onset, desc in zip(ann.onset, ann.description, strict=True)
        if not str(desc).startswith(skip)
    ]


def shared_events(rec: Recording, raw, *, message_regex: str | None = None) -> pd.DataFrame:
    """Pairs of (eye-tracker time, EEG onset) of the trigger events both devices recorded.

    ``message_regex`` (one group) extracts the code from a message (e.g. ``r"TRIGGER (\\d+)"``);
    by default the whole message text or its last word is compared with the EEG events'
    ``trial_type`` and ``value``.
    """
    eeg = _eeg_event_keys(rec)
    pattern = re.compile(message_regex) if message_regex else None
    by_key_eye: dict[str, list[float]] = {}
    for t, text in _message_times(raw):
        if pattern is not None:
            m = pattern.search(text)
            candidates = [m.group(1)] if m else []
        else:
            candidates = [text, text.split()[-1]] if text else []
        for key in candidates:
            if any(key in names for names in eeg["names"]):
                by_key_eye.setdefault(key, []).append(t)
                break
    rows = []
    for key, eye_times in by_key_eye.items():
        eeg_times = [o for o, names in zip(eeg["onset"], eeg["names"], strict=True)
                     if key in names]  # fmt: skip
        for t_eye, t_eeg in zip(eye_times, eeg_times, strict=False):
            rows.append((key, t_eye, t_eeg))
    return pd.DataFrame(rows, columns=["event", "eye_time", "eeg_onset"]).sort_values("eye_time")


def read_eyelink_gaze(
    asc_path: str | Path,
    rec: Recording,
    *,
    message_regex: str | None = None,
    tolerance_s: float = 0.005,
) -> tuple[pd.DataFrame, dict, dict]:
    """The gaze samples of an EyeLink ``.asc`` file on ``rec``'s EEG clock.

    Returns
    -------
    gaze : DataFrame
        ``timestamp`` (s, EEG clock), ``x_coordinate``, ``y_coordinate`` (screen pixels),
        ``pupil_size`` (tracker units); NaN during blinks and lost samples.
    meta : dict
        The physio sidecar fields (``SamplingFrequency``, ``RecordedEye`` ...).
    findings : dict
        ``n_shared_events``, ``offset_s``, ``rate``, ``max_residual_ms``, ``n_samples``,
        ``lost_samples``, ``blink_samples``, ``dropped_outside_eeg``.

    Raises
    ------
    DatasetError
        Naming the file: unreadable, no gaze channels, no shared triggers, or triggers that do
        not line up.
    """
    import mne

    asc_path = Path(asc_path)
    if not asc_path.is_file():
        raise DatasetError(asc_path, "not found: pass the EyeLink .asc export (edf2asc)")
    try:
        raw = mne.io.read_raw_eyelink(asc_path, create_annotations=True, verbose="error")
    except Exception as exc:  # noqa: BLE001 - the reader raises many types for broken files
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DatasetError(asc_path, f"cannot be read as an EyeLink .asc file ({msg})") from None
    names = raw.ch_names
    eye = next((e for e in ("right", "left") if f"xpos_{e}" in names), None)
    if eye is None:
        raise DatasetError(asc_path, "has no gaze position channels (xpos_left/right)")
    pairs = shared_events(rec, raw, message_regex=message_regex)
    if len(pairs) == 0:
        raise DatasetError(
            asc_path,
            "no trigger message matches an EEG event of "
            f"{rec.key.label} (trial_type or value): the gaze cannot be put on the EEG "
            "clock; record the same triggers on both devices (or pass --message-regex)",
        )
    if len(pairs) < 2:
        raise DatasetError(
            asc_path, f"only one shared trigger ({pairs['event'].iloc[0]!r}) with the EEG: "
            "at least two are needed to fit the clock offset and drift"
        )  # fmt: skip
    t_eye = pairs["eye_time"].to_numpy(float)
    t_eeg = pairs["eeg_onset"].to_numpy(float)
    rate, offset = np.polyfit(t_eye, t_eeg, 1)
    residual = t_eeg - (offset + rate * t_eye)
    worst = float(np.max(np.abs(residual)))
    if worst > tolerance_s or not 0.99 < rate < 1.01:
        raise DatasetError(
            asc_path, f"the {len(pairs)} shared triggers do not line up with the EEG events "
            f"(largest misfit {1000 * worst:.1f} ms, clock rate {rate:.4f}): the messages and "
            "events are not the same triggers; check the pairing (--message-regex)"
        )  # fmt: skip
    data = raw.get_data(picks=[f"xpos_{eye}", f"ypos_{eye}", f"pupil_{eye}"])
    times = offset + rate * raw.times
    lost = ~np.isfinite(data[0]) | ~np.isfinite(data[1])
    blink = np.zeros(raw.n_times, dtype=bool)
    ann = raw.annotations
    ann_offset = raw.first_time if ann.orig_time is not None else 0.0
    for onset, duration, desc in zip(ann.onset, ann.duration, ann.description, strict=True):
        if str(desc).startswith("BAD_blink"):
            start = onset - ann_offset
            blink |= (raw.times >= start) & (raw.times <= start + duration)
    data[:, blink | lost] = np.nan
    duration_eeg = rec.eeg().times[-1]
    inside = (times >= 0.0) & (times <= duration_eeg)
    gaze = pd.DataFrame(
        {
            "timestamp": times[inside],
            "x_coordinate": data[0, inside],
            "y_coordinate": data[1, inside],
            "pupil_size": data[2, inside],
        }
    )
    meta = {
        "SamplingFrequency": float(raw.info["sfreq"]) / rate,
        "PhysioType": "eyetrack",
        "RecordedEye": eye,
        "SampleCoordinateSystem": "gaze-on-screen",
        "SampleCoordinateUnits": "pixel",
        "EnvironmentCoordinates": "top-left",
        "Manufacturer": "SR Research",
        "SoftwareFilters": "n/a",
    }
    findings = {
        "source": asc_path.name,
        "n_shared_events": int(len(pairs)),
        "offset_s": round(float(offset), 6),
        "rate": round(float(rate), 8),
        "max_residual_ms": round(1000 * worst, 3),
        "n_samples": int(inside.sum()),
        "lost_samples": int((lost & ~blink & inside).sum()),
        "blink_samples": int((blink & inside).sum()),
        "dropped_outside_eeg": int((~inside).sum()),
    }
    return gaze, meta, findings


def import_eyelink(
    asc_path: str | Path,
    rec: Recording,
    *,
    message_regex: str | None = None,
    tolerance_s: float = 0.005,
    overwrite: bool = False,
) -> tuple[Path, dict]:
    """Write the EyeLink gaze of ``rec`` as its gaze physio file; return its path and findings.

    Refuses (DatasetError) to replace an existing gaze file unless ``overwrite``. A dataset
    that declares a BIDS version before 1.10 (which has no eye-tracking physio) is raised to
    1.10.0 in ``dataset_description.json`` (``findings["bids_version_raised"]``).
    """
    from . import io
    from .layout import BIDS_VERSION
    from .writer import GAZE_COLUMNS, _write_physio_stream

    tsv = rec.key.gaze_path(rec.root)
    if tsv.exists() and not overwrite:
        raise DatasetError(tsv, "exists: pass --overwrite to replace it")
    gaze, meta, findings = read_eyelink_gaze(
        asc_path, rec, message_regex=message_regex, tolerance_s=tolerance_s
    )
    meta["Description"] = (
        f"Imported from {Path(asc_path).name} with mne.io.read_raw_eyelink; on the EEG clock "
        f"through {findings['n_shared_events']} shared triggers (largest misfit "
        f"{findings['max_residual_ms']:.2f} ms); NaN during blinks and lost samples."
    )
    tsv.parent.mkdir(parents=True, exist_ok=True)
    _write_physio_stream(tsv, gaze, GAZE_COLUMNS, "physio_eyetrack_samples", meta, "%.3f")
    desc_path = rec.root / "dataset_description.json"
    description = io.read_json(desc_path)
    version = str(description.get("BIDSVersion", ""))
    if re.match(r"^1\.[0-9]\.", version):
        description["BIDSVersion"] = BIDS_VERSION
        io.write_json(desc_path, description)
        findings["bids_version_raised"] = f"{version} -> {BIDS_VERSION}"
    _write_provenance(rec, Path(asc_path), tsv, findings, message_regex, tolerance_s)
    logger.info("eyelink: %s", findings)
    return tsv, findings


#: Derivative folder of the import's provenance records.
IMPORT_PIPELINE = "eyelinkimport"


def _write_provenance(rec, asc_path: Path, tsv: Path, findings: dict, message_regex,
                      tolerance_s: float) -> Path:  # fmt: skip
    """``derivatives/eyelinkimport/sub-XX/eeg/..._desc-import_provenance.json``: the .asc
    and the EEG events with their checksums, the parameters and the alignment."""
    from . import io
    from .provenance import package_versions, provenance

    base = rec.root / "derivatives" / IMPORT_PIPELINE
    desc = base / "dataset_description.json"
    if not desc.exists():
        io.write_json(desc, {
            "Name": "EyeLink imports (cognitive-reward)", "BIDSVersion": "1.10.0",
            "DatasetType": "derivative",
            "GeneratedBy": [{"Name": "cogreward import-eyelink",
                             "Version": package_versions().get("cognitive-reward", "unknown")}],
        })  # fmt: skip
    record = provenance(
        tool="cogreward import-eyelink",
        inputs=[asc_path, rec.key.sidecar_path(rec.root, "events", ".tsv")],
        parameters={"message_regex": message_regex, "tolerance_s": tolerance_s},
        seed=None,
        root=rec.root,
    )
    record["outputs"] = {"gaze": str(tsv.relative_to(rec.root))}
    record["alignment"] = findings
    path = rec.key.derivative_path(rec.root, IMPORT_PIPELINE, suffix="provenance",
                                   extension=".json", description="import")  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    return io.write_json(path, record)
