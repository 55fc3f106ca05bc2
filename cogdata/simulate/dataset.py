"""Simulate a whole dataset with known ground truth (``cogreward simulate``).

For each participant and session of the study this drives the scenario
(:mod:`cogdata.scene.simulation`), renders the driver's semantic view
(:mod:`cogdata.scene.render`), simulates gaze (:mod:`cogdata.scene.gaze`) and EEG
(:mod:`cogdata.simulate.eeg`), and writes everything in the dataset layout through
:mod:`cogdata.writer`. What was injected is written to ``derivatives/simulation/``:
``recordings.tsv`` (bad channels), ``artifacts.tsv`` (artifact intervals), ``trials.tsv``
(P3 amplitude and latency, reaction time, gaze, ERP class per trial) and ``simulation.json``
(seed and every parameter).

The P3 model is in :mod:`.p3` (its parameters in :class:`SimulationConfig` and the realism
level, :mod:`.realism`). The Bayes ceiling of a frame-only classifier of the true class on the
active trials, ``mean(max(p_high, 1 - p_high))``, is written to ``simulation.json``.

Determinism: every recording draws from its own ``numpy`` generator seeded by
``(seed, subject index, session index)``, so the bytes written do not depend on ``n_jobs``.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import logging
import os
import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import mne
import numpy as np
import pandas as pd

from .. import io
from ..entities import RecordingKey
from ..layout import (
    EVENT_BRAKE_ONSET,
    EVENT_RESPONSE,
    FRAME_RATE,
    LINE_FREQ,
    SIMULATION_DERIVATIVE,
    STUDY_SESSIONS,
    VEHICLE_SFREQ,
)
from ..provenance import package_versions
from ..schemas_io import column_descriptions
from ..writer import RecordingData, update_scans, write_dataset_files, write_recording
from .overwrite import _refuse_to_discard, check_disk_space, lost_on_overwrite
from .p3 import (  # noqa: F401 (bayes_ceiling, graded_mean_uv, p_high_for_trials re-exported)
    bayes_ceiling,
    graded_mean_uv,
    p3_for_trials,
    p_high_for_trials,
)
from .realism import DEFAULT_REALISM, Realism, get_realism

logger = logging.getLogger("cogdata")

TASK_DESCRIPTIONS = {
    "emergencybraking": "Follow the lead vehicle; it brakes without warning every 4-7 s and the "
    "participant (active) or an automated system (passive) brakes in response.",
    "leftturn": "Turn left at an intersection across an oncoming lane whose traffic does not "
    "yield: wait for a gap, then turn; one turn after another.",
}


@dataclass
class SimulationConfig:
    """Every parameter of a simulated dataset (defaults follow the study's design).

    Parameters
    ----------
    n_subjects : int
        Participants.
    seed : int
        Master seed.
    duration_s : float
        Seconds per recording (the study: ~6 minutes).
    sessions : {"all", "braking"}
        ``all``: the study's five sessions (emergency braking active/passive x day/night, left
        turn active day); ``braking``: the four emergency-braking sessions only.
    realism : {"study", "easy"} or Realism
        The realism level (:data:`~cogdata.simulate.realism.REALISM_LEVELS`): the P3 model,
        the EEG's background and bad channels and the gaze's drift, partial glances and blinks
        in the trial windows. ``easy`` is the simulator the fast tests were built against;
        ``study`` (default) is study-like. The P3 fields below left at None take the level's
        values; a value given overrides it.
    p_high_criticality_mid, p_high_criticality_scale : float
        Criticality at which an active trial induces a P3 with probability 0.5, and the scale of
        the logistic (criticality units; 0.04 is about 1 m of gap). The mid point is the median
        criticality of the drives, so that about half of the active trials induce a P3.
    p_high_passive_factor : float
        ``p_high`` of a passive trial relative to an active one in the same scene (passive
        drivers respond less often).
    p3_induced_uv, p3_induced_sd_uv : float
        Mean and trial-to-trial SD of an induced P3 at Pz (uV, average reference), active.
    p3_passive_amplitude_factor : float
        Induced P3 of a passive trial relative to an active one (passive drivers respond less
        strongly).
    p3_baseline_uv, p3_baseline_sd_uv : float
        Mean and SD of the small P3 of a trial that induces none (uV at Pz).
    p3_latency_base_s, p3_latency_rt_slope, p3_latency_sd_s : float
        Peak latency at the subject's mean RT; extra latency per s of RT; jitter.
    p3_latency_range_s : tuple of float
        Latencies are clipped to this window.
    rt_mean_s, rt_subject_sd_s : float
        Population mean of the subjects' mean reaction times, and its spread.

    The ``p_high_*`` and ``p3_*`` fields are those of the level (None takes them); the graded
    model's own knobs (``p3_graded_*``, ``p3_subject_sd_uv``, ``p3_trial_sd_uv``) are read from
    the :class:`~cogdata.simulate.realism.Realism` (pass a modified one to change them).
    """

    n_subjects: int = 2
    seed: int = 0
    duration_s: float = 360.0
    sessions: str = "all"
    realism: str | Realism = DEFAULT_REALISM
    p_high_criticality_mid: float | None = None
    p_high_criticality_scale: float | None = None
    p_high_passive_factor: float | None = None
    p3_induced_uv: float | None = None
    p3_induced_sd_uv: float | None = None
    p3_passive_amplitude_factor: float | None = None
    p3_baseline_uv: float | None = None
    p3_baseline_sd_uv: float | None = None
    p3_latency_base_s: float | None = None
    p3_latency_rt_slope: float | None = None
    p3_latency_sd_s: float | None = None
    p3_latency_range_s: tuple[float, float] | None = None
    rt_mean_s: float = 0.55
    rt_subject_sd_s: float = 0.06
    first_date: str = "2025-03-03T09:00:00+00:00"
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        level = get_realism(self.realism)
        for name, value in level.config_fields().items():
            if getattr(self, name) is None:
                setattr(self, name, value)
        if int(self.n_subjects) < 1:
            raise ValueError(f"--subjects must be >= 1, got {self.n_subjects}")
        if not float(self.duration_s) >= 20:
            raise ValueError(
                f"--duration-s must be >= 20 s (a few braking trials), got {self.duration_s}"
            )
        if not float(self.p_high_criticality_scale) > 0:
            raise ValueError(
                f"p_high_criticality_scale must be > 0, got {self.p_high_criticality_scale}"
            )
        if not 0 <= float(self.p_high_passive_factor) <= 1:
            raise ValueError(
                f"p_high_passive_factor must be in [0, 1], got {self.p_high_passive_factor}"
            )
        if self.sessions not in ("all", "braking"):
            raise ValueError(f"--sessions must be 'all' or 'braking', got {self.sessions!r}")

    def session_list(self) -> list[tuple[str, str, str]]:
        if self.sessions == "braking":
            return [s for s in STUDY_SESSIONS if s[0] == "emergencybraking"]
        return list(STUDY_SESSIONS)

    def realism_level(self) -> Realism:
        """The :class:`~cogdata.simulate.realism.Realism` of this configuration (``easy`` for
        a configuration pickled before the field existed, which is what it simulated)."""
        return get_realism(getattr(self, "realism", "easy"))

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["realism"] = self.realism_level().name
        d["p3_latency_range_s"] = list(self.p3_latency_range_s)
        return d


def _rng(seed: int, *keys: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), *map(int, keys)]))


def _subject_label(index: int) -> str:
    return f"{index + 1:02d}"


def draw_participant(config: SimulationConfig, index: int) -> dict:
    """Demographics and traits of participant ``index`` (deterministic in the seed)."""
    from ..scene import GapAcceptanceParams

    rng = _rng(config.seed, index)
    age = int(rng.integers(19, 46))
    participant = {
        "participant_id": f"sub-{_subject_label(index)}",
        "age": age,
        "sex": str(rng.choice(["F", "M"])),
        "license_years": int(min(age - 18, max(1, round(rng.gamma(2.0, 3.0))))),
        "dsi_perceptual_motor": round(float(np.clip(rng.normal(3.4, 0.5), 1, 5)), 2),
        "dsi_safety": round(float(np.clip(rng.normal(3.8, 0.5), 1, 5)), 2),
        "excluded": False,
        "exclusion_reason": None,
        "_rt_mean_s": float(
            np.clip(rng.normal(config.rt_mean_s, config.rt_subject_sd_s), 0.35, 0.85)
        ),
    }
    gap = GapAcceptanceParams()  # drawn last: the traits above keep their values
    participant["_critical_gap_s"] = gap.draw_critical_gap_s(rng)
    participant["_start_accel_mps2"] = float(rng.uniform(*gap.start_accel_range_mps2))
    level = config.realism_level()
    if level.p3_model == "graded":  # drawn after all else: the easy level's draws are unchanged
        participant["_p3_offset_uv"] = float(rng.normal(0.0, level.p3_subject_sd_uv))
    return participant


def _events_table(trials: pd.DataFrame, event_type: str) -> pd.DataFrame:
    base = pd.DataFrame(
        {
            "onset": trials["onset_s"].to_numpy(dtype=float),
            "duration": 0.0,
            "trial_type": event_type,
            "trial": trials["trial"].astype(int).to_numpy(),
            "reaction_time": trials["reaction_time_s"].to_numpy(dtype=float),
            "lead_speed": trials["lead_speed_mps"].to_numpy(dtype=float),
            "gap_m": trials["gap_m"].to_numpy(dtype=float),
        }
    )
    responded = trials["response_s"].notna().to_numpy()
    resp = base[responded].copy()
    resp["onset"] = trials.loc[responded, "response_s"].to_numpy(dtype=float)
    resp["trial_type"] = EVENT_RESPONSE
    out = pd.concat([base, resp], ignore_index=True)
    out = out.sort_values(["onset", "trial"], kind="stable").reset_index(drop=True)
    for col in ("reaction_time", "lead_speed", "gap_m"):
        out[col] = out[col].round(4)
    return out


_VEHICLE_RENAME = {
    "time_s": "timestamp", "ego_speed_mps": "ego_speed", "lead_speed_mps": "lead_speed",
    "gap_m": "gap", "ttc_s": "ttc", "ego_x_m": "ego_x", "ego_y_m": "ego_y",
    "ego_heading_rad": "ego_heading", "lead_x_m": "lead_x", "lead_y_m": "lead_y",
    "lead_heading_rad": "lead_heading",
}  # fmt: skip


def simulate_recording(
    config: SimulationConfig, participant: dict, subject_index: int, session_index: int,
    subject_eeg,
) -> tuple[RecordingData, dict]:  # fmt: skip
    """Simulate one recording; return it (ready to write) and its ground truth."""
    from ..scene import SemanticRenderer, render_frames, simulate_drive, simulate_gaze
    from .eeg import make_info, simulate_eeg

    task, control, lighting = config.session_list()[session_index]
    rng = _rng(config.seed, subject_index, session_index + 1)
    subject = _subject_label(subject_index)
    # control is not a BIDS entity: sessions of the same task and lighting differ by run
    # (active run-1, passive run-2 in the study's order)
    run = 1 + sum(
        1 for t, _, lt in config.session_list()[:session_index] if (t, lt) == (task, lighting)
    )
    key = RecordingKey(subject, task, lighting, run)
    rt_mean = participant["_rt_mean_s"]

    turn = {}
    if task == "leftturn":
        turn = {"critical_gap_s": participant.get("_critical_gap_s"),
                "start_accel_mps2": participant.get("_start_accel_mps2")}  # fmt: skip
    drive = simulate_drive(task, control, lighting, config.duration_s, rng, rt_mean_s=rt_mean,
                           **turn)  # fmt: skip
    level = config.realism_level()
    renderer = SemanticRenderer()
    frames, frame_times = render_frames(drive, renderer, frame_rate=FRAME_RATE)
    gaze = simulate_gaze(drive, renderer, rng, level.gaze_params())
    trials = drive.trials.reset_index(drop=True)
    braking = drive.event_type == EVENT_BRAKE_ONSET
    if braking:
        p3 = p3_for_trials(trials, control, rt_mean, config, rng,
                           participant.get("_p3_offset_uv", 0.0))  # fmt: skip
        erp_events = p3[["onset_s", "p3_amplitude_uv", "p3_latency_s"]]
    else:
        p3 = None
        erp_events = pd.DataFrame(columns=["onset_s", "p3_amplitude_uv", "p3_latency_s"])
    eeg = simulate_eeg(
        duration_s=config.duration_s, erp_events=erp_events, blinks=gaze.blinks,
        saccades=gaze.saccades, rng=rng, subject=subject_eeg, params=level.eeg_params(),
    )  # fmt: skip
    info = make_info()
    raw = mne.io.RawArray(eeg.data, info, verbose=False)
    date = dt.datetime.fromisoformat(config.first_date) + dt.timedelta(
        days=subject_index, hours=session_index
    )
    raw.set_meas_date(date)
    raw.info["line_freq"] = LINE_FREQ

    vehicle = drive.vehicle.rename(columns=_VEHICLE_RENAME)
    rec = RecordingData(
        key=key,
        control=control,
        lighting=lighting,
        raw=raw,
        events=_events_table(trials, drive.event_type),
        gaze=gaze.samples,
        vehicle=vehicle,
        vehicle_sfreq=VEHICLE_SFREQ,
        frames=frames,
        frame_times=frame_times,
        frame_rate=FRAME_RATE,
        camera=dataclasses.asdict(renderer.camera),
        other_vehicles=drive.poses(frame_times),
        task_description=TASK_DESCRIPTIONS[task],
        eeg_sidecar_extra={"Manufacturer": "simulated (cognitive-reward simulator)"},
    )
    ents = {"subject": subject, "task": task, "acq": lighting, "run": run}
    bad = eeg.bad_channels
    truth_rec = {
        **ents,
        "control": control,
        "bad_channels": ",".join(bad) if bad else None,
        "bad_channel_kinds": ",".join(bad.values()) if bad else None,
        "n_trials": len(trials),
        "n_gaze_away": int((~np.asarray(gaze.gaze_on_lead, bool)).sum()) if braking else 0,
        "duration_s": float(config.duration_s),
    }
    artifacts = eeg.artifacts.copy()
    for k, v in reversed(ents.items()):
        artifacts.insert(0, k, v)
    truth_trials = None
    if braking:
        truth_trials = pd.DataFrame(
            {
                **{k: [v] * len(trials) for k, v in ents.items()},
                "control": control,
                "trial": trials["trial"].astype(int).to_numpy(),
                "onset_s": trials["onset_s"].round(4).to_numpy(),
                "p_high": p3["p_high"].to_numpy(),
                "p3_amplitude_uv": p3["p3_amplitude_uv"].to_numpy(),
                "p3_latency_s": p3["p3_latency_s"].to_numpy(),
                "reaction_time_s": trials["reaction_time_s"].round(4).to_numpy(),
                "criticality": trials["criticality"].round(4).to_numpy(),
                "gap_m": trials["gap_m"].round(4).to_numpy(),
                "ttc_s": trials["ttc_s"].round(4).to_numpy(),
                "gaze_on_lead": np.asarray(gaze.gaze_on_lead, bool),
                "erp_class": p3["erp_class"].to_numpy(),
            }
        )
    return rec, {"recording": truth_rec, "artifacts": artifacts, "trials": truth_trials}


def _simulate_subject(config: SimulationConfig, subject_index: int, work: Path) -> dict:
    """Simulate and write every session of one participant into its own scratch BIDS root."""
    from .eeg import draw_subject

    mne.set_log_level("WARNING")
    participant = draw_participant(config, subject_index)
    subject_eeg = draw_subject(_rng(config.seed, subject_index, 0),
                               params=config.realism_level().eeg_params())  # fmt: skip
    # a scratch root of this attempt's own (a task rerun by Dask never writes into an earlier
    # attempt's files); the caller renames the finished subject folder into place
    scratch = work / f"sub-{_subject_label(subject_index)}.{os.getpid()}-{uuid.uuid4().hex[:8]}"
    truths = {"recording": [], "artifacts": [], "trials": []}
    conditions = {}
    for session_index in range(len(config.session_list())):
        rec, truth = simulate_recording(config, participant, subject_index, session_index,
                                        subject_eeg)  # fmt: skip
        paths = write_recording(scratch, rec)
        conditions[f"eeg/{paths[0].name}"] = (rec.control, rec.lighting)
        for k in truths:
            if truth[k] is not None:
                truths[k].append(truth[k])
    update_scans(scratch, _subject_label(subject_index), conditions)
    return {
        "subject_dir": str(scratch / f"sub-{_subject_label(subject_index)}"),
        "participant": {k: v for k, v in participant.items() if not k.startswith("_")},
        "recordings": pd.DataFrame(truths["recording"]),
        "artifacts": pd.concat(truths["artifacts"], ignore_index=True),
        "trials": pd.concat(truths["trials"], ignore_index=True) if truths["trials"] else None,
    }


def _dataset_readme(config: SimulationConfig) -> str:
    return (
        "Simulated multimodal driving EEG dataset (cognitive-reward toolkit)\n"
        "====================================================================\n\n"
        f"{config.n_subjects} simulated participants; sessions: "
        + ", ".join(f"{t} {c} {lt}" for t, c, lt in config.session_list())
        + f"; {config.duration_s:g} s each.\n\n"
        "Streams per recording, all on one clock (seconds from the first EEG sample):\n"
        "- eeg/: 64-channel EEG, 1000 Hz, BrainVision, average reference; events.tsv with\n"
        "  brake_onset and response rows (trial, reaction_time, lead_speed, gap_m);\n"
        "- eeg/*_recording-eye1_physio.tsv.gz: gaze on the display (pixels), pupil (mm),\n"
        "  120 Hz;\n"
        "- beh/*_recording-vehicle_physio.tsv.gz: steering, pedals and vehicle state, 100 Hz;\n"
        "- beh/*_beh.tsv: the other vehicles' poses (lead, oncoming) on each scene frame;\n"
        "- scene/ (not BIDS, see .bidsignore): semantic segmentation frames of the driver's view,\n"
        "  uint8 (N, H, W) .npy with a frames.tsv index of onsets.\n\n"
        "Control mode (active/passive) is a column of sub-*_scans.tsv and the ControlMode field\n"
        "of each _eeg.json. The injected ground truth (bad channels, artifacts, P3 amplitude and\n"
        "latency, reaction times, gaze, ERP class) is in derivatives/simulation/.\n"
    )


TOOL = "cogreward simulate"
#: The simulator's record in a dataset (the key to ``--overwrite``).
SIMULATION_RECORD = f"derivatives/{SIMULATION_DERIVATIVE}/simulation.json"


def simulate_dataset(
    out: str | Path,
    config: SimulationConfig | None = None,
    *,
    n_jobs: int = 1,
    scheduler: str | None = None,
    overwrite: bool = False,
    discard_derivatives: bool = False,
    progress: bool = False,
) -> Path:
    """Simulate a dataset into ``out`` (created atomically: nothing appears if it fails).

    Parameters
    ----------
    out : path-like
        The dataset root to create.
    config : SimulationConfig
        Parameters (defaults: 2 subjects, seed 0, 360 s recordings, all sessions).
    n_jobs : int
        Participants simulated in parallel (joblib processes).
    scheduler : str | None
        Address of a Dask scheduler (``tcp://host:8786``): participants run as tasks on that
        cluster's workers instead of local processes (``n_jobs`` is then unused), with the
        same bytes. The workers write into a folder beside ``out``, which must be on a file
        system they share with this machine. An address where no scheduler answers is refused
        (:func:`cogdata.scheduler.check_scheduler`) before anything is written.
    overwrite : bool
        Replace ``out`` if it exists (only once the new dataset is complete).
    discard_derivatives : bool
        With ``overwrite``: replace a dataset that holds what other tools wrote
        (:func:`lost_on_overwrite`: cleaned EEG, ERP statistics, labels, files of your own),
        which is otherwise refused.
    progress : bool
        Show a progress bar over participants.

    Returns
    -------
    pathlib.Path
        The dataset root.
    """
    config = config or SimulationConfig()
    out = Path(out)
    started = time.perf_counter()
    from ..safety import previous_tool, safe_output

    def check_lost() -> None:
        if overwrite and previous_tool(out, SIMULATION_RECORD) == TOOL:
            lost = lost_on_overwrite(out)
            if lost and not discard_derivatives:
                _refuse_to_discard(out, lost)

    check_lost()
    check_disk_space(out, config)
    if scheduler is not None:
        from ..scheduler import check_scheduler

        check_scheduler(scheduler)  # before anything is written
    with safe_output(
        out, tool=TOOL, inputs=[], overwrite=overwrite, provenance=SIMULATION_RECORD,
    ) as tmp:  # fmt: skip
        work = tmp / ".work"
        work.mkdir()
        results = _run_subjects(config, work, n_jobs, scheduler, progress)
        for res in results:
            subject_dir = Path(res["subject_dir"])
            if not subject_dir.is_dir():  # written on a worker's own disk
                raise ValueError(
                    f"--scheduler {scheduler}: {subject_dir} was written by a worker but is "
                    f"not visible here: put --out on a file system shared with the workers"
                )
            shutil.move(subject_dir, tmp / subject_dir.name)
        shutil.rmtree(work)
        participants = pd.DataFrame([r["participant"] for r in results])
        write_dataset_files(
            tmp,
            name="Simulated driving EEG: emergency braking and left turns",
            participants=participants,
            readme=_dataset_readme(config),
            generated_by=[
                {
                    "Name": "cognitive-reward simulator",
                    "Version": package_versions()["cognitive-reward"],
                }
            ],  # fmt: skip
        )
        _write_truth(tmp, config, results)
        check_lost()  # again, last: another tool may have written into it meanwhile
    logger.info("simulated %s in %.1f s", out, time.perf_counter() - started)
    return out


def _run_subjects(config: SimulationConfig, work: Path, n_jobs: int, scheduler: str | None,
                  progress: bool) -> list[dict]:  # fmt: skip
    """:func:`_simulate_subject` for every participant (joblib processes, or tasks on the Dask
    cluster at ``scheduler``); the results in participant order."""
    from tqdm.auto import tqdm

    n = config.n_subjects
    with tqdm(total=n, desc="simulate", unit="subject", disable=not progress) as bar:
        if scheduler is None:
            from joblib import Parallel, delayed

            jobs = (delayed(_simulate_subject)(config, i, work) for i in range(n))
            results = []
            for res in Parallel(n_jobs=n_jobs, return_as="generator")(jobs):
                results.append(res)
                bar.update()
            return results
        from dask.distributed import Client, as_completed

        from ..scheduler import SCHEDULER_TIMEOUT_S, warn_malloc_trim

        token = uuid.uuid4().hex[:8]  # this run's keys: another run's tasks are other tasks
        with Client(scheduler, timeout=SCHEDULER_TIMEOUT_S) as client:
            warn_malloc_trim(client)
            futures = [client.submit(_simulate_subject, config, i, work, pure=False,
                                     key=f"simulate-sub-{_subject_label(i)}-{token}")
                       for i in range(n)]  # fmt: skip
            for future in as_completed(futures):
                future.result()  # a failed participant raises here, at once
                bar.update()
            return [f.result() for f in futures]


def _ceilings(trials: pd.DataFrame) -> dict:
    """Bayes ceilings of a frame-only classifier of the true class (see :func:`bayes_ceiling`)."""
    out: dict = {
        "definition": "mean(max(p_high, 1 - p_high)): the expected accuracy of the best "
        "classifier of erp_class that sees only the scene (p_high is a function of the frames "
        "at onset and the control mode)"
    }
    if trials.empty:
        return out
    for name, sel in (
        ("active", trials["control"] == "active"),
        ("active_gaze_on_lead", (trials["control"] == "active") & trials["gaze_on_lead"]),
        ("all", np.ones(len(trials), dtype=bool)),
    ):
        out[name] = round(bayes_ceiling(trials.loc[sel, "p_high"]), 4)
        out[f"n_{name}"] = int(np.sum(sel))
        out[f"high_fraction_{name}"] = round(
            float((trials.loc[sel, "erp_class"] == "high").mean()), 4
        )
    return out


def _write_truth(root: Path, config: SimulationConfig, results: list[dict]) -> None:
    deriv = root / "derivatives" / SIMULATION_DERIVATIVE
    recordings = pd.concat([r["recordings"] for r in results], ignore_index=True)
    artifacts = pd.concat([r["artifacts"] for r in results], ignore_index=True)
    trials = [r["trials"] for r in results if r["trials"] is not None]
    trials = pd.concat(trials, ignore_index=True) if trials else pd.DataFrame()
    io.write_json(
        deriv / "dataset_description.json",
        {
            "Name": "Ground truth of the simulated dataset",
            "BIDSVersion": "1.10.0",
            "DatasetType": "derivative",
            "GeneratedBy": [
                {
                    "Name": "cognitive-reward simulator",
                    "Version": package_versions()["cognitive-reward"],
                }
            ],  # fmt: skip
        },
    )
    for name, table, schema in (
        ("recordings", recordings, "sim_recordings"),
        ("artifacts", artifacts, "sim_artifacts"),
        ("trials", trials, "sim_trials"),
    ):
        io.write_tsv(deriv / f"{name}.tsv", table, float_format="%.6g")
        io.write_json(deriv / f"{name}.json", column_descriptions(schema))
    io.write_json(
        deriv / "simulation.json",
        {
            "tool": "cogreward simulate",
            "tool_version": package_versions()["cognitive-reward"],
            "seed": config.seed,
            "parameters": config.to_dict(),
            "realism": config.realism_level().to_dict(),
            "bayes_ceiling": _ceilings(trials),
            "versions": package_versions(),
            "inputs": [],
            "note": "Run time is not recorded here so that the same seed gives the same bytes.",
        },
    )
