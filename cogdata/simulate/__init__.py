"""The ground-truth simulator: drives, scene frames, gaze and EEG with known answers."""

from .dataset import SimulationConfig, draw_participant, p3_for_trials, simulate_dataset

__all__ = ["SimulationConfig", "draw_participant", "p3_for_trials", "simulate_dataset"]
