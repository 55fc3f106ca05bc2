"""Constants of the dataset layout: tasks, conditions, channels, stream rates and scene classes.

Everything that names a part of the dataset lives here, so that the writer, the loader, the
validator and the simulator agree. Values are the study's unless stated otherwise.
"""

from __future__ import annotations

#: BIDS version the written datasets declare.
BIDS_VERSION = "1.10.0"

#: Key of ``dataset_description.json`` by which a dataset declares the study's layout (events
#: with trials and reaction times, gaze and vehicle physio, scene frames); value
#: :data:`STUDY_LAYOUT`. Without it a dataset is validated as plain BIDS EEG.
LAYOUT_KEY = "CognitiveRewardLayout"
STUDY_LAYOUT = "study"
LAYOUTS = ("bids", "study")

#: Tasks of the study (BIDS ``task`` entity).
TASKS = ("emergencybraking", "leftturn")
#: Lighting conditions (BIDS ``acq`` entity).
LIGHTING = ("day", "night")
#: Control modes (a column of ``scans.tsv`` and a field of the EEG sidecar).
CONTROL_MODES = ("active", "passive")

#: The sessions every simulated participant records, as (task, control, lighting), in order.
STUDY_SESSIONS = (
    ("emergencybraking", "active", "day"),
    ("emergencybraking", "active", "night"),
    ("emergencybraking", "passive", "day"),
    ("emergencybraking", "passive", "night"),
    ("leftturn", "active", "day"),
)

#: Event types of ``events.tsv`` (``trial_type`` column).
EVENT_BRAKE_ONSET = "brake_onset"
EVENT_RESPONSE = "response"
EVENT_TURN_ONSET = "turn_onset"
EVENT_TYPES = (EVENT_BRAKE_ONSET, EVENT_RESPONSE, EVENT_TURN_ONSET)

#: 64 EEG channels of the 10-10 system (actiCAP-64 layout); positions from MNE's 10-05 template.
EEG_CHANNELS = (
    "Fp1", "Fp2",
    "AF7", "AF3", "AFz", "AF4", "AF8",
    "F7", "F5", "F3", "F1", "Fz", "F2", "F4", "F6", "F8",
    "FT9", "FT7", "FC5", "FC3", "FC1", "FCz", "FC2", "FC4", "FC6", "FT8", "FT10",
    "T7", "C5", "C3", "C1", "Cz", "C2", "C4", "C6", "T8",
    "TP9", "TP7", "CP5", "CP3", "CP1", "CPz", "CP2", "CP4", "CP6", "TP8", "TP10",
    "P7", "P5", "P3", "P1", "Pz", "P2", "P4", "P6", "P8",
    "PO7", "PO3", "POz", "PO4", "PO8",
    "O1", "Oz", "O2",
)  # fmt: skip
MONTAGE_NAME = "colin27_1005"  # MNE >= 1.13 name of the standard 10-05 positions

#: Sampling rates (Hz) of the streams the study recorded.
EEG_SFREQ = 1000.0
GAZE_SFREQ = 120.0
VEHICLE_SFREQ = 100.0
FRAME_RATE = 10.0
LINE_FREQ = 50.0

#: Scene frames: single-channel semantic segmentation, (height, width) in pixels.
FRAME_SHAPE = (45, 80)
#: Stimulus display on which gaze coordinates are given (pixels); frames map onto it by scaling.
DISPLAY_SIZE = (1920, 1080)  # (width, height)

#: Semantic classes of the scene frames and the gray level each is stored as.
SEMANTIC_CLASSES = {
    "sky": 0,
    "terrain": 40,
    "road": 90,
    "lane_marking": 140,
    "other_vehicle": 190,
    "lead_vehicle": 240,
}

#: Recording names used in file names.
EYE_RECORDING = "eye1"
VEHICLE_RECORDING = "vehicle"
FRAMES_DESC = "semantic"

#: Ground-truth derivative folder written by the simulator.
SIMULATION_DERIVATIVE = "simulation"
