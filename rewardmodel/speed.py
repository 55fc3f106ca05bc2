"""Inference speed of the registry's models: frames per second at a given batch size."""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

from .data import GRAY_LEVELS, normalise


def random_stacks(
    n: int, n_frames: int = 3, frame_shape: tuple[int, int] = (45, 80), seed: int = 0
) -> torch.Tensor:
    """``n`` uint8 stacks of random segmentation gray levels (for timing and parity checks)."""
    rng = np.random.default_rng(seed)
    levels = np.asarray(GRAY_LEVELS, dtype=np.uint8)
    return torch.from_numpy(levels[rng.integers(0, len(levels), (n, n_frames, *frame_shape))])


@torch.inference_mode()
def frames_per_second(
    model: nn.Module,
    *,
    batch_size: int,
    n_frames: int = 3,
    frame_shape: tuple[int, int] = (45, 80),
    min_time_s: float = 1.0,
    warmup: int = 3,
    max_batches: int = 10_000,
) -> float:
    """Stacks per second of ``model`` in eval mode, uint8 input to probability.

    Times whole calls (normalisation, forward pass and sigmoid, as the reward does), repeated
    until ``min_time_s`` has passed; run it with ``torch.set_num_threads`` set as you want it
    measured.

    Parameters
    ----------
    model : torch.nn.Module
        A registry model (``float32 [B, K, H, W]`` -> logits ``[B]``).
    batch_size : int
        Stacks per call.
    n_frames, frame_shape : int, tuple of int
        Input size ``K`` and ``(H, W)``.
    min_time_s : float
        Seconds to time for (s).
    warmup : int
        Untimed calls first.
    max_batches : int
        Stop after this many timed calls even if ``min_time_s`` has not passed.

    Returns
    -------
    float
        Frame stacks per second.
    """
    model.eval()
    batch = random_stacks(batch_size, n_frames, frame_shape)
    for _ in range(warmup):
        torch.sigmoid(model(normalise(batch)))
    n = 0
    start = time.perf_counter()
    while True:
        torch.sigmoid(model(normalise(batch)))
        n += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_time_s or n >= max_batches:
            return n * batch_size / elapsed
