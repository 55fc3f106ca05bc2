"""Run the preprocessing pipeline over a dataset: cache, provenance, atomic outputs, parallel.

For each recording the pipeline writes, under ``derivatives/cogpipe/`` (BIDS-derivatives
naming):

* ``..._desc-clean_eeg.fif``: the cleaned recording;
* ``..._desc-clean_log.json``: what each stage found (bad channels, rejected time, removed ICA
  components with their ICLabel class and dipole residual variance, line-noise reduction) and
  per-stage ``{name, seconds, peak_mb}``;
* ``..._desc-clean_provenance.json``: input files with checksums, the full config, package
  versions, seed, duration and the cache key;
* ``..._desc-clean_config.toml``: the config the recording was cleaned with;
* ``..._desc-clean_report.html``: an :class:`mne.Report`.

Caching: the cache key is the SHA-256 of the input files' checksums and the config. A
recording whose provenance holds the same key (and whose outputs all exist) is skipped. Any
change of a parameter reruns the whole recording: stages depend on each other's output (ICA on
the bad channels, bad channels on the filter), so a partial rerun would save little and risk
stale intermediate results.

Crash safety: outputs are written into a temporary folder beside them and moved into place one
by one, the provenance last. The provenance is the commit marker: after a crash (even SIGKILL)
at any point, the next run finds no matching provenance, recomputes and writes the same outputs.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from cogdata import Dataset, DatasetError, RecordingKey
from cogdata import io as cio
from cogdata.provenance import package_versions
from cogdata.safety import check_writable, make_temp_dir, output_lock, remove_stale, temp_prefix

from ..checks import one_line
from .config import config_hash, dump_config

logger = logging.getLogger("analysis")

PIPELINE = "cogpipe"
OUTPUT_SUFFIXES = {
    "clean": ("eeg", ".fif"),
    "log": ("log", ".json"),
    "config": ("config", ".toml"),
    "report": ("report", ".html"),
    "provenance": ("provenance", ".json"),  # written last: the commit marker
}


@dataclass
class Outcome:
    """What happened to one recording."""

    recording: str
    status: str  # "done", "cached" or "failed"
    error: str | None = None
    seconds: float = 0.0
    outputs: dict = field(default_factory=dict)


def output_paths(root: Path, key: RecordingKey, *, report: bool = True) -> dict[str, Path]:
    """The derivative files of one recording (provenance last)."""
    paths = {}
    for name, (suffix, ext) in OUTPUT_SUFFIXES.items():
        if name == "report" and not report:
            continue
        paths[name] = key.derivative_path(
            root, PIPELINE, suffix=suffix, extension=ext, description="clean"
        )
    return paths


def input_files(rec) -> list[Path]:
    """Every file a recording's cleaning reads: the EEG header and the data and marker files
    it names, the sidecars mne-bids reads with it (eeg.json, channels, electrodes,
    coordsystem, events, scans). Each resolves inside the dataset root (the loader refuses a
    header or link pointing outside it), and each is in the cache key and the provenance.
    """
    return rec.eeg_files()


def cache_key(inputs: list[tuple[str, str]], config: dict) -> str:
    """SHA-256 over (input name, checksum) pairs and the config hash."""
    h = hashlib.sha256()
    for name, digest in sorted(inputs):
        h.update(f"{name}:{digest}\n".encode())
    h.update(config_hash(config).encode())
    return h.hexdigest()


def is_up_to_date(paths: dict[str, Path], key: str) -> bool:
    """Whether every output exists and the provenance records this cache key."""
    if not all(p.exists() for p in paths.values()):
        return False
    try:
        return json.loads(paths["provenance"].read_text()).get("cache_key") == key
    except (OSError, json.JSONDecodeError):
        return False


def _canonical_annotations(raw) -> None:
    """Sort the keys of each annotation's ``extras`` (the events.tsv columns mne-bids reads).

    Their order comes from set iteration inside the reader, which changes with Python's hash
    seed, i.e. between processes; FIF stores them as JSON, so without sorting a recording
    cleaned on a Dask worker would differ in bytes (not in data) from a serial run.
    """
    import mne

    ann = raw.annotations
    extras = getattr(ann, "extras", None)
    if not extras or not any(extras):
        return
    raw.set_annotations(
        mne.Annotations(
            ann.onset, ann.duration, ann.description, orig_time=ann.orig_time,
            ch_names=ann.ch_names, extras=[dict(sorted((e or {}).items())) for e in extras],
        )
    )  # fmt: skip


def _commit(tmp_dir: Path, paths: dict[str, Path]) -> None:
    """Move finished outputs from ``tmp_dir`` into place, the provenance last."""
    for final in paths.values():  # dicts keep insertion order: provenance is last
        os.replace(tmp_dir / final.name, final)


def preprocess_recording(
    root: str, entities: dict, config: dict, *, report: bool = True, force: bool = False
) -> Outcome:
    """Clean one recording (picklable arguments, for joblib and Dask workers).

    Never raises for a bad recording: the failure comes back as an :class:`Outcome` with a
    one-line ``error`` naming the recording and what to fix.
    """
    import mne

    mne.set_log_level("ERROR")
    started = time.perf_counter()
    root_path = Path(root)
    key = RecordingKey(**entities)
    label = key.label
    try:
        rec = Dataset(root_path).recording(
            subject=key.subject, task=key.task, acq=key.acq, run=key.run
        )
        paths = output_paths(root_path, key, report=report)
        inputs = input_files(rec)
        digests = [(str(p.relative_to(root_path)), cio.sha256sum(p)) for p in inputs]
        ckey = cache_key(digests, config)
        if not force and is_up_to_date(paths, ckey):
            return Outcome(label, "cached", outputs={k: str(v) for k, v in paths.items()})
        out_dir = paths["clean"].parent
        out_dir.mkdir(parents=True, exist_ok=True)
        # one run at a time per recording: a second run on the same recording is refused
        # (it fails with a one-line reason) instead of racing the first
        with output_lock(paths["clean"], what="`cogreward preprocess`"):
            if not force and is_up_to_date(paths, ckey):  # finished while we waited
                return Outcome(label, "cached", outputs={k: str(v) for k, v in paths.items()})
            _clean_and_write(rec, paths, config, digests, ckey, report, started)
        return Outcome(
            label,
            "done",
            seconds=time.perf_counter() - started,
            outputs={k: str(v) for k, v in paths.items()},
        )
    except (DatasetError, ValueError, RuntimeError, KeyError) as exc:
        msg = one_line(exc)
        return Outcome(
            label,
            "failed",
            error=msg if msg.startswith(label) else f"{label}: {msg}",
            seconds=time.perf_counter() - started,
        )
    except Exception as exc:  # noqa: BLE001 - one bad recording must not stop the others
        logger.debug("%s failed:\n%s", label, traceback.format_exc())
        return Outcome(
            label,
            "failed",
            error=f"{label}: {type(exc).__name__}: {one_line(exc)}",
            seconds=time.perf_counter() - started,
        )


def _clean_and_write(rec, paths, config, digests, ckey, report, started) -> None:
    """Clean one recording and move its outputs into place (the caller holds its lock)."""
    from threadpoolctl import threadpool_limits

    from .clean import clean_raw

    label = rec.key.label
    out_dir = paths["clean"].parent
    # temporary folders are named after the recording and their owner's pid: one left by a
    # killed run is removed, one of a live run (another process) never is
    stem = paths["clean"].name.removesuffix("_desc-clean_eeg.fif")
    remove_stale(out_dir, temp_prefix(stem))
    raw = rec.eeg(preload=True)
    # One BLAS/OpenMP thread per recording: results are then bit-identical whether a
    # recording runs serially, in a joblib worker or on a Dask worker (multi-threaded BLAS
    # sums in a different order). Parallelism comes from running recordings side by side.
    with threadpool_limits(limits=1):
        clean, log, extras = clean_raw(raw, config, recording=label)
    _canonical_annotations(clean)
    tmp_dir = make_temp_dir(out_dir, stem)
    try:
        clean.save(tmp_dir / paths["clean"].name, overwrite=True, verbose=False)
        cio.write_json(tmp_dir / paths["log"].name, log)
        cio.write_text(tmp_dir / paths["config"].name, dump_config(config))
        if report:
            from .report import make_report

            make_report(
                raw_before=extras["raw_before"],
                raw_after=clean,
                log=log,
                extras=extras,
                title=label,
                path=tmp_dir / paths["report"].name,
            )
        provenance = {
            "tool": "cogreward preprocess",
            "tool_version": package_versions().get("cognitive-reward", "unknown"),
            "command": "preprocess",
            "inputs": [{"path": p, "sha256": d} for p, d in digests],
            "parameters": config,
            "versions": package_versions(),
            "seed": config.get("ica", {}).get("random_state"),
            "duration_s": round(time.perf_counter() - started, 3),
            "cache_key": ckey,
            "config_sha256": config_hash(config),
            "stages": log.get("stages", []),
            "outputs": {k: v.name for k, v in paths.items() if k != "provenance"},
        }
        cio.write_json(tmp_dir / paths["provenance"].name, provenance)
        _commit(tmp_dir, paths)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)


def _write_derivative_description(root: Path) -> None:
    path = root / "derivatives" / PIPELINE / "dataset_description.json"
    if path.exists():
        return
    cio.write_json(
        path,
        {
            "Name": "Cleaned EEG (cogpipe: the study's EEGLAB pipeline in MNE)",
            "BIDSVersion": "1.10.0",
            "DatasetType": "derivative",
            "GeneratedBy": [
                {
                    "Name": "cognitive-reward cogpipe",
                    "Version": package_versions().get("cognitive-reward", "unknown"),
                }
            ],
            "SourceDatasets": [{"URL": "../../"}],
        },
    )


def preprocess_dataset(
    root: str | Path,
    config: dict,
    *,
    subjects: list[str] | None = None,
    tasks: list[str] | None = None,
    n_jobs: int = 1,
    scheduler: str | None = None,
    report: bool = True,
    force: bool = False,
    progress: bool = False,
) -> list[Outcome]:
    """Clean every (selected) recording of a dataset, in parallel.

    Parameters
    ----------
    root : path-like
        Dataset root.
    config : dict
        Full, validated config (:func:`analysis.preprocess.config.load_config`).
    subjects, tasks : list of str | None
        Restrict to these.
    n_jobs : int
        Local worker processes (joblib).
    scheduler : str | None
        Address of a Dask scheduler (``tcp://host:8786``); when given, recordings run on that
        cluster instead of local processes.
    report : bool
        Write an HTML report per recording.
    force : bool
        Ignore the cache.
    progress : bool
        Show a progress bar.
    """
    root = Path(root)
    ds = Dataset(root)
    recs = ds.recordings(subject=subjects)
    if tasks:
        recs = [r for r in recs if r.task in tasks]
    if not recs:
        raise ValueError(f"{root}: no recordings match subjects={subjects} tasks={tasks}")
    _check_ica_samples(recs, config)
    check_writable(root / "derivatives" / PIPELINE, option="derivatives/" + PIPELINE)
    if scheduler is not None:
        from cogdata.scheduler import check_scheduler

        check_scheduler(scheduler)  # before anything is written
    _write_derivative_description(root)
    jobs = [asdict(r.key) for r in recs]
    if scheduler is not None:
        results = _run_dask(str(root), jobs, config, scheduler, report, force, progress)
    else:
        results = _run_joblib(str(root), jobs, config, n_jobs, report, force, progress)
    order = {RecordingKey(**j).label: i for i, j in enumerate(jobs)}
    return sorted(results, key=lambda o: order[o.recording])


def _check_ica_samples(recs, config: dict) -> None:
    """Refuse, before any work, settings that leave a recording's ICA fewer samples than its
    size needs (:func:`.stages.check_ica_samples`), from the sidecar's duration and rate at
    the resampled rate; a recording without them is left to its own run."""
    from .stages import MIN_SPATIAL_CHANNELS, check_ica_samples

    target = float(config["resample"]["sfreq"])
    for rec in recs:
        try:
            sidecar = rec.sidecar
            sfreq = float(sidecar["SamplingFrequency"])
            duration = float(sidecar["RecordingDuration"])
            n_channels = int(sidecar.get("EEGChannelCount") or 0)
        except (DatasetError, KeyError, TypeError, ValueError):
            continue
        if not (sfreq > 0 and duration > 0) or n_channels < MIN_SPATIAL_CHANNELS:
            continue  # reported by the recording's run, or no ICA (spatial stages skipped)
        n_samples = int(round((round(duration * sfreq) + 1) * min(target, sfreq) / sfreq))
        check_ica_samples(n_samples, n_channels, config["ica"], recording=rec.key.label)


def _bar(iterable, total: int, progress: bool):
    if not progress:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc="preprocess", unit="rec")


def _run_joblib(root, jobs, config, n_jobs, report, force, progress) -> list[Outcome]:
    from joblib import Parallel, delayed

    calls = (
        delayed(preprocess_recording)(root, j, config, report=report, force=force) for j in jobs
    )
    runner = Parallel(n_jobs=n_jobs, return_as="generator_unordered")
    return list(_bar(runner(calls), len(jobs), progress))


def _run_dask(root, jobs, config, scheduler, report, force, progress) -> list[Outcome]:
    import uuid

    from dask.distributed import Client, as_completed

    from cogdata.scheduler import warn_malloc_trim

    token = uuid.uuid4().hex[:8]  # this run's keys: two runs on one scheduler never share results
    with Client(scheduler) as client:
        warn_malloc_trim(client)
        futures = [
            client.submit(
                preprocess_recording,
                root,
                j,
                config,
                report=report,
                force=force,
                pure=False,
                key=f"cogpipe-{RecordingKey(**j).label.replace(' ', '_')}-{token}",
            )
            for j in jobs
        ]
        return [f.result() for f in _bar(as_completed(futures), len(jobs), progress)]
