"""Import real eye tracking: an EyeLink ``.edf`` recording or its ``.asc`` export into the
dataset's gaze physio file.

The samples are read, by the file's suffix, from the ``.edf`` with eyelinkio (SR Research's
EDF API; :mod:`cogdata.eyelink_edf`) or from the ``.asc`` with
:func:`mne.io.read_raw_eyelink`, put on the EEG clock through the trigger events both devices
recorded, and written as the recording's BIDS eye-tracking physio
(``_recording-eye1_physio.tsv.gz`` + ``.json``: ``timestamp`` in s from the first EEG sample,
``x_coordinate``/``y_coordinate`` in screen pixels, ``pupil_size``).

Alignment: each EyeLink message (``MSG`` line) whose text, or its last word, equals an EEG
event's ``trial_type`` or ``value`` is a shared event; the k-th occurrence on one device is
paired with the k-th on the other. A straight line ``t_eeg = offset + rate * t_eye`` is fitted
through at least :data:`MIN_SHARED_TRIGGERS` pairs (two fix the offset and the drift, the
others check the pairing: a line through two points always fits), and every pair must lie
within ``tolerance_s`` of it; otherwise the file is refused with one line saying why.

Sample times are the file's own timestamps, not the sample count: a sample missing inside a
recording block (or the time between blocks) is NaN at its own time instead of pulling every
later sample earlier. Lost samples (EyeLink writes ``.`` for them) and blinks
(``SBLINK``/``EBLINK``, MNE's ``BAD_blink`` annotations) have NaN coordinates and pupil too;
samples before the first or after the last EEG sample are dropped.

Checks, all made before anything in the dataset is touched (:func:`scan_asc` reads the text
before MNE does; :func:`~cogdata.eyelink_edf.scan_edf` makes the same checks of an ``.edf``,
and refuses an EEG file in the European Data Format, which shares the suffix): the ``.asc`` is
a regular text file (not a FIFO, a device, a folder or the
binary EDF), every recording block ends with ``END`` (a truncated copy does not), it has
samples, their timestamps only go forward, and the ``RATE`` its ``SAMPLES`` line declares
agrees with them within :data:`RATE_TOLERANCE`; a binocular file needs the eye to import.

Writing (:func:`import_eyelink`): the gaze physio file, its JSON sidecar, the provenance record
(and ``dataset_description.json`` when its BIDS version is raised) are written into temporary
folders beside their targets while the gaze file is locked, and moved onto them together at
the very end; a failure at any point leaves the dataset as it was.
"""

from __future__ import annotations

import contextlib
import logging
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .dataset import Recording
from .errors import DatasetError
from .eyelink_asc import (
    EYES,
    AscLayout,
    choose_eye,
    per_sample_line,
    sample_slots,
    scan_asc,
)
from .staging import StagedFiles

logger = logging.getLogger("cogdata")

#: Range of ``--tolerance-ms``, the largest misfit of a shared trigger, in ms: (0, 100].
#: EyeLink stamps messages to the millisecond and a trigger reaches both devices within a few;
#: a misfit near 100 ms is already 25-100 samples of gaze. Beyond it the check would accept a
#: pairing that is off by one trigger in paradigms with triggers a few hundred ms apart.
TOLERANCE_MS = (0.0, 100.0)
#: Fewest shared triggers: two fix the clock offset and drift, the others check the fit.
MIN_SHARED_TRIGGERS = 3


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

    ``raw`` is MNE's reading of an ``.asc`` (its message annotations) or a list of
    (time in s, message text); ``message_regex`` (one group) extracts the code from a message
    (e.g. ``r"TRIGGER (\\d+)"``); by default the whole message text or its last word is
    compared with the EEG events' ``trial_type`` and ``value``.
    """
    messages = raw if isinstance(raw, list) else _message_times(raw)
    eeg = _eeg_event_keys(rec)
    pattern = re.compile(message_regex) if message_regex else None
    by_key_eye: dict[str, list[float]] = {}
    for t, text in messages:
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


# -- parameters ------------------------------------------------------------------------------
def message_regex_problem(text: str) -> str | None:
    """Why ``text`` cannot be a ``--message-regex`` (None when it can)."""
    try:
        pattern = re.compile(text)
    except re.error as exc:
        return f"{text!r} is not a regular expression ({exc}): fix it, e.g. 'TRIGGER (\\d+)'"
    if pattern.groups < 1:
        return (
            f"{text!r} has no group: put the part that is the trigger code in parentheses, "
            "e.g. 'TRIGGER (\\d+)'"
        )
    return None


def _check_parameters(message_regex: str | None, tolerance_s: float, eye: str | None) -> None:
    from .safety import describe_range

    if message_regex is not None and (problem := message_regex_problem(message_regex)):
        raise ValueError(f"--message-regex: {problem}")
    lo, hi = TOLERANCE_MS
    ms = float(tolerance_s) * 1000.0
    if not (math.isfinite(ms) and lo < ms <= hi):
        raise ValueError(
            f"--tolerance-ms: {ms:g} is outside {describe_range(lo, hi, lo_open=True)} ms"
        )
    if eye is not None and eye not in EYES:
        raise ValueError(f"--eye: {eye!r} is not one of {', '.join(EYES)}")


# -- reading ---------------------------------------------------------------------------------
@dataclass
class _EyeSamples:
    """One eye's samples of a file as its reader gives them, before the alignment."""

    layout: AscLayout
    eye: str
    #: x, y, pupil of each sample, in file order.
    values: np.ndarray
    #: (time in s from ``layout.start_ms``, text) of every message.
    messages: list[tuple[float, str]]
    #: (onset in s from ``layout.start_ms``, duration in s) of every blink.
    blinks: list[tuple[float, float]]
    reader: str


def _asc_samples(path: Path, eye: str | None) -> _EyeSamples:
    """An ``.asc`` export, checked by :func:`scan_asc` and read by MNE."""
    import mne

    layout = scan_asc(path)
    eye = choose_eye(layout, eye)
    try:
        raw = mne.io.read_raw_eyelink(path, create_annotations=True, verbose="error")
    except Exception as exc:  # noqa: BLE001 - the reader raises many types for broken files
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DatasetError(
            path, f"cannot be read as an EyeLink .asc file ({msg[:200]}): export the "
            "recording again with edf2asc",
        ) from None  # fmt: skip
    picks = [f"xpos_{eye}", f"ypos_{eye}", f"pupil_{eye}"]
    if any(p not in raw.ch_names for p in picks):
        raise DatasetError(path, f"has no gaze position channels of the {eye} eye "
                           f"({', '.join(picks)}): export them with edf2asc")  # fmt: skip
    ann = raw.annotations
    ann_offset = raw.first_time if ann.orig_time is not None else 0.0
    blinks = [(float(onset - ann_offset), float(duration))
              for onset, duration, desc in zip(ann.onset, ann.duration, ann.description,
                                               strict=True)
              if str(desc).startswith("BAD_blink")]  # fmt: skip
    return _EyeSamples(layout, eye, per_sample_line(raw, layout, picks), _message_times(raw),
                       blinks, "mne.io.read_raw_eyelink")  # fmt: skip


def _edf_samples(path: Path, eye: str | None) -> _EyeSamples:
    """An EyeLink ``.edf``, checked and read by :func:`cogdata.eyelink_edf.scan_edf`."""
    from .eyelink_edf import scan_edf

    edf = scan_edf(path)
    eye = choose_eye(edf.layout, eye)
    blinks = [(onset, duration) for onset, duration, _ in edf.blinks]  # both eyes, as MNE's
    return _EyeSamples(edf.layout, eye, edf.gaze(eye), edf.messages, blinks,
                       "eyelinkio (SR Research's EDF API)")  # fmt: skip


def _eye_samples(path: Path, eye: str | None) -> _EyeSamples:
    """The file's samples, by its suffix: ``.asc`` (edf2asc's text) or ``.edf`` (EyeLink's)."""
    suffix = path.suffix.lower()
    if suffix == ".edf":
        return _edf_samples(path, eye)
    if suffix == ".asc":
        return _asc_samples(path, eye)
    raise DatasetError(
        path, f"has the suffix {path.suffix or '(none)'!r}, neither .edf nor .asc: pass the "
        "EyeLink recording (.edf) or its edf2asc export (.asc), named with its suffix",
    )  # fmt: skip


def read_eyelink_gaze(
    asc_path: str | Path,
    rec: Recording,
    *,
    message_regex: str | None = None,
    tolerance_s: float = 0.005,
    eye: str | None = None,
) -> tuple[pd.DataFrame, dict, dict]:
    """The gaze samples of an EyeLink ``.edf`` or ``.asc`` file on ``rec``'s EEG clock.

    The suffix (case-insensitive) chooses the reader: ``.edf`` is read with eyelinkio
    (:func:`cogdata.eyelink_edf.scan_edf`), ``.asc`` with :func:`mne.io.read_raw_eyelink`
    after :func:`scan_asc`. ``eye`` (``"left"``/``"right"``) is needed for a binocular file; a
    monocular file's eye is taken by default.

    Returns
    -------
    gaze : DataFrame
        ``timestamp`` (s, EEG clock), ``x_coordinate``, ``y_coordinate`` (screen pixels),
        ``pupil_size`` (tracker units); NaN during blinks, lost and missing samples.
    meta : dict
        The physio sidecar fields (``SamplingFrequency``, ``RecordedEye`` ...).
    findings : dict
        ``source``, ``reader``, ``n_shared_events``, ``offset_s``, ``rate``,
        ``max_residual_ms``, ``n_samples``, ``lost_samples``, ``blink_samples``,
        ``missing_samples``, ``dropped_outside_eeg``.

    Raises
    ------
    DatasetError
        Naming the file: see :func:`scan_asc` and :func:`cogdata.eyelink_edf.scan_edf`; a
        suffix other than ``.edf``/``.asc``, unreadable, no gaze channels, fewer than
        :data:`MIN_SHARED_TRIGGERS` shared triggers, or triggers that do not line up.
    ValueError
        A parameter outside its range (``tolerance_s`` in (0, 0.1] s, ``message_regex`` with
        one group, ``eye``).
    """
    import mne

    _check_parameters(message_regex, tolerance_s, eye)
    asc_path = Path(asc_path)
    source = _eye_samples(asc_path, eye)
    layout, eye = source.layout, source.eye
    pairs = shared_events(rec, source.messages, message_regex=message_regex)
    if len(pairs) == 0:
        raise DatasetError(
            asc_path,
            "no trigger message matches an EEG event of "
            f"{rec.key.label} (trial_type or value): the gaze cannot be put on the EEG "
            "clock; record the same triggers on both devices (or pass --message-regex)",
        )
    if len(pairs) < MIN_SHARED_TRIGGERS:
        raise DatasetError(
            asc_path, f"only {len(pairs)} shared trigger(s) with the EEG "
            f"({', '.join(map(repr, pairs['event']))}): at least {MIN_SHARED_TRIGGERS} are "
            "needed (two fix the clock offset and drift, the others check the pairing); "
            "record more triggers on both devices or pass --message-regex",
        )  # fmt: skip
    t_eye = pairs["eye_time"].to_numpy(float)
    t_eeg = pairs["eeg_onset"].to_numpy(float)
    rate, offset = np.polyfit(t_eye, t_eeg, 1)
    residual = t_eeg - (offset + rate * t_eye)
    worst = float(np.max(np.abs(residual)))
    if not (worst <= tolerance_s and 0.99 < rate < 1.01):
        raise DatasetError(
            asc_path, f"the {len(pairs)} shared triggers do not line up with the EEG events "
            f"(largest misfit {1000 * worst:.1f} ms, clock rate {rate:.4f}): the messages and "
            "events are not the same triggers; check the pairing (--message-regex)"
        )  # fmt: skip
    slot, slot_ms = sample_slots(layout)
    data = np.full((3, len(slot_ms)), np.nan)
    data[:, slot] = source.values
    missing = np.ones(len(slot_ms), dtype=bool)
    missing[slot] = False
    t_eye_s = (slot_ms - layout.start_ms) / 1000.0  # the messages' clock: the first START
    times = offset + rate * t_eye_s
    lost = ~np.isfinite(data[0]) | ~np.isfinite(data[1])
    blink = np.zeros(len(slot_ms), dtype=bool)
    for start, duration in source.blinks:
        blink |= (t_eye_s >= start) & (t_eye_s <= start + duration)
    data[:, blink | lost] = np.nan
    with warnings.catch_warnings(), mne.utils.use_log_level("error"):
        warnings.simplefilter("ignore")  # the EEG is read for its duration only
        duration_eeg = float(rec.eeg().times[-1])
    inside = (times >= 0.0) & (times <= duration_eeg)
    if not inside.any():
        raise DatasetError(
            asc_path, f"none of its samples lies within the EEG of {rec.key.label} (0 to "
            f"{duration_eeg:.1f} s on the aligned clock): is it the right recording?",
        )  # fmt: skip
    gaze = pd.DataFrame(
        {
            "timestamp": times[inside],
            "x_coordinate": data[0, inside],
            "y_coordinate": data[1, inside],
            "pupil_size": data[2, inside],
        }
    )
    meta = {
        "SamplingFrequency": layout.rate / rate,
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
        "reader": source.reader,
        "n_shared_events": int(len(pairs)),
        "offset_s": round(float(offset), 6),
        "rate": round(float(rate), 8),
        "max_residual_ms": round(1000 * worst, 3),
        "n_samples": int(inside.sum()),
        "lost_samples": int((lost & ~blink & ~missing & inside).sum()),
        "blink_samples": int((blink & inside).sum()),
        "missing_samples": int((missing & ~blink & inside).sum()),
        "dropped_outside_eeg": int((~inside).sum()),
    }
    return gaze, meta, findings


# -- writing ---------------------------------------------------------------------------------
#: Derivative folder of the import's provenance records.
IMPORT_PIPELINE = "eyelinkimport"

TOOL = "cogreward import-eyelink"


def import_eyelink(
    asc_path: str | Path,
    rec: Recording,
    *,
    message_regex: str | None = None,
    tolerance_s: float = 0.005,
    overwrite: bool = False,
    eye: str | None = None,
) -> tuple[Path, dict]:
    """Write the EyeLink gaze of ``rec`` as its gaze physio file; return its path and findings.

    Refuses (DatasetError) to replace an existing gaze file unless ``overwrite``. A dataset
    that declares a BIDS version before 1.10 (which has no eye-tracking physio) is raised to
    1.10.0 in ``dataset_description.json`` (``findings["bids_version_raised"]``).

    Every check runs before anything is written; the gaze file, its sidecar, the provenance
    record and the raised ``dataset_description.json`` are then replaced together, under a
    lock on the gaze file (a second run is refused), and a failure leaves all as they were.
    """
    from . import io
    from .layout import BIDS_VERSION
    from .safety import OutputError, output_lock
    from .writer import GAZE_COLUMNS, _write_physio_stream

    asc_path = Path(asc_path)
    _check_parameters(message_regex, tolerance_s, eye)
    tsv = rec.key.gaze_path(rec.root)
    sidecar = rec.key.gaze_path(rec.root, ".json")
    _refuse_existing(tsv, sidecar, overwrite)
    desc_path = rec.root / "dataset_description.json"
    description = io.read_json(desc_path)
    version = str(description.get("BIDSVersion", ""))
    raise_version = re.match(r"^1\.[0-9]\.", version) is not None
    prov_path = rec.key.derivative_path(rec.root, IMPORT_PIPELINE, suffix="provenance",
                                        extension=".json", description="import")  # fmt: skip
    base_desc = rec.root / "derivatives" / IMPORT_PIPELINE / "dataset_description.json"
    _check_writable(tsv, "the gaze physio file")
    _check_writable(prov_path, "the import's provenance record")
    if raise_version:
        _check_writable(desc_path, "the raised BIDS version")
    with contextlib.ExitStack() as stack:
        try:
            stack.enter_context(output_lock(tsv, what=f"`{TOOL}`"))
        except OutputError:
            raise DatasetError(
                tsv, f"is being written by another run of `{TOOL}`: wait for it to finish"
            ) from None
        _refuse_existing(tsv, sidecar, overwrite)  # again: another run may have finished
        gaze, meta, findings = read_eyelink_gaze(
            asc_path, rec, message_regex=message_regex, tolerance_s=tolerance_s, eye=eye
        )
        meta["Description"] = (
            f"Imported from {asc_path.name} with {findings['reader']}; on the EEG clock "
            f"through {findings['n_shared_events']} shared triggers (largest misfit "
            f"{findings['max_residual_ms']:.2f} ms); NaN during blinks and lost or missing "
            "samples."
        )
        if raise_version:
            description["BIDSVersion"] = BIDS_VERSION
            findings["bids_version_raised"] = f"{version} -> {BIDS_VERSION}"
        record = _provenance(rec, asc_path, tsv, sidecar, findings, message_regex,
                             tolerance_s, eye)  # fmt: skip
        staged = StagedFiles()
        try:
            folder = staged.beside(tsv)
            _write_physio_stream(folder / tsv.name, gaze, GAZE_COLUMNS,
                                 "physio_eyetrack_samples", meta, "%.3f")  # fmt: skip
            staged.move(folder / tsv.name, tsv)
            staged.move(folder / sidecar.name, sidecar)
            if raise_version:
                staged.write_json(desc_path, description)
            if not base_desc.exists():
                staged.write_json(base_desc, _derivative_description())
            staged.write_json(prov_path, record)
            staged.commit()
        except OSError as exc:
            where = staged.target or tsv
            raise DatasetError(
                where.parent, f"{where.name} could not be written ({exc.strerror or exc}): "
                "nothing in the dataset was changed",
            ) from None  # fmt: skip
        finally:
            staged.cleanup()
    logger.info("eyelink: %s", findings)
    return tsv, findings


def _refuse_existing(tsv: Path, sidecar: Path, overwrite: bool) -> None:
    if overwrite:
        return
    for path in (tsv, sidecar):
        if path.exists() or path.is_symlink():
            raise DatasetError(path, "exists: pass --overwrite to replace it")


def _check_writable(target: Path, what: str) -> None:
    """Refuse, in one line naming the folder, a target whose folder cannot be written."""
    from .safety import OutputError, check_writable

    try:
        check_writable(target)
    except OutputError:
        folder = target.parent
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        raise DatasetError(
            folder, f"is not writable: `{TOOL}` writes {what} there; make it writable, or "
            "import into a copy of the dataset (nothing was changed)",
        ) from None  # fmt: skip


def _derivative_description() -> dict:
    from .provenance import package_versions

    return {
        "Name": "EyeLink imports (cognitive-reward)", "BIDSVersion": "1.10.0",
        "DatasetType": "derivative",
        "GeneratedBy": [{"Name": TOOL,
                         "Version": package_versions().get("cognitive-reward", "unknown")}],
    }  # fmt: skip


def _provenance(rec, asc_path: Path, tsv: Path, sidecar: Path, findings: dict, message_regex,
                tolerance_s: float, eye: str | None) -> dict:  # fmt: skip
    """The record of ``derivatives/eyelinkimport/sub-XX/eeg/..._desc-import_provenance.json``:
    the .edf or .asc and the EEG events with their checksums, the parameters and the
    alignment."""
    from .provenance import provenance

    record = provenance(
        tool=TOOL,
        inputs=[asc_path, rec.key.sidecar_path(rec.root, "events", ".tsv")],
        parameters={"message_regex": message_regex, "tolerance_s": tolerance_s, "eye": eye},
        seed=None,
        root=rec.root,
    )
    record["outputs"] = {"gaze": str(tsv.relative_to(rec.root)),
                         "sidecar": str(sidecar.relative_to(rec.root))}  # fmt: skip
    record["alignment"] = findings
    return record
