"""Driving scenes: road geometry, the semantic renderer, the study's drives and eye tracking.

Pure numpy / pandas: importing it pulls in no deep learning or RL package.
"""

from .gaze import (
    GazeParams,
    GazeResult,
    display_px_per_deg,
    distance_outside_box,
    lead_display_bboxes,
    simulate_gaze,
)
from .geometry import Lane, PolylineLane, Road, SceneState, StraightLane, VehicleState
from .render import Camera, SemanticRenderer, frame_to_display
from .scenario import (
    BrakeEvent,
    CarFollowingDriver,
    Drive,
    DriveParams,
    DriverObservation,
    DrivingWorld,
    EmergencyBrakingWorld,
    IntersectionParams,
    LeftTurnIntersection,
    LeftTurnWorld,
    accel_from_pedals,
    criticality,
    pedals_from_accel,
    render_frames,
    simulate_drive,
)

__all__ = [
    "BrakeEvent",
    "Camera",
    "CarFollowingDriver",
    "Drive",
    "DriveParams",
    "DriverObservation",
    "DrivingWorld",
    "EmergencyBrakingWorld",
    "GazeParams",
    "GazeResult",
    "IntersectionParams",
    "Lane",
    "LeftTurnIntersection",
    "LeftTurnWorld",
    "PolylineLane",
    "Road",
    "SceneState",
    "SemanticRenderer",
    "StraightLane",
    "VehicleState",
    "accel_from_pedals",
    "criticality",
    "display_px_per_deg",
    "distance_outside_box",
    "frame_to_display",
    "lead_display_bboxes",
    "pedals_from_accel",
    "render_frames",
    "simulate_drive",
    "simulate_gaze",
]
