"""Frame stacks as model input: checks, tensor conversion and the one normalisation.

A frame stack is ``K`` single-channel semantic segmentation frames (``K = 3`` by default: the
frames at offsets ``-2, -1, 0`` from the one on display at brake onset), stored as uint8 gray
levels, one level per semantic class (:data:`cogdata.layout.SEMANTIC_CLASSES`). Models see them
as ``float32 [B, K, H, W]`` (channels = time, oldest first).

Normalisation (the same in training and at reward time, recorded in every checkpoint)::

    x = (frames_uint8 - 127.5) / 127.5        # gray levels 0..255 -> [-1, 1]

It is a fixed affine map, not statistics of a training set, so a reward model applies unchanged
to RL observations drawn by the same renderer.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from cogdata.layout import SEMANTIC_CLASSES

#: The normalisation of :func:`normalise`, as written to checkpoint metadata.
NORMALISATION = {
    "method": "affine",
    "formula": "(uint8 - 127.5) / 127.5",
    "mean": 127.5,
    "scale": 127.5,
}
#: Gray levels a segmentation frame may hold.
GRAY_LEVELS = tuple(sorted(SEMANTIC_CLASSES.values()))


def normalise(frames: torch.Tensor) -> torch.Tensor:
    """uint8 frame stacks ``[..., K, H, W]`` -> float32 in [-1, 1] (see module docstring).

    Parameters
    ----------
    frames : torch.Tensor
        uint8 gray levels.

    Returns
    -------
    torch.Tensor
        float32, same shape and device.
    """
    if frames.dtype != torch.uint8:
        raise TypeError(f"normalise expects uint8 frames, got {frames.dtype}")
    return (frames.to(torch.float32) - NORMALISATION["mean"]) / NORMALISATION["scale"]


def gray_level_table(levels: Sequence[int] = GRAY_LEVELS) -> np.ndarray:
    """A 256-entry boolean lookup table, True at the allowed gray levels."""
    table = np.zeros(256, dtype=bool)
    table[np.asarray(list(levels), dtype=np.int64)] = True
    return table


def check_stacks(
    batch,
    *,
    n_frames: int,
    frame_shape: Sequence[int],
    levels: Sequence[int] | None = GRAY_LEVELS,
    what: str = "input",
) -> tuple[torch.Tensor, bool]:
    """Check a batch of frame stacks and return it as a uint8 tensor ``[B, K, H, W]``.

    Parameters
    ----------
    batch : numpy.ndarray | torch.Tensor
        uint8 frame stacks ``[B, K, H, W]``, or one stack ``[K, H, W]``.
    n_frames : int
        Frames per stack ``K`` the model was trained on.
    frame_shape : sequence of int
        ``(H, W)`` in pixels.
    levels : sequence of int | None
        Allowed gray levels (the semantic classes); ``None`` accepts any uint8 value.
    what : str
        How to name the input in error messages.

    Returns
    -------
    frames : torch.Tensor
        uint8 ``[B, K, H, W]`` (on the input's device; numpy input shares memory).
    single : bool
        True when one stack ``[K, H, W]`` was given.

    Raises
    ------
    TypeError
        Not a numpy array or torch tensor, or not uint8.
    ValueError
        Wrong shape, or values that are not segmentation gray levels.
    """
    expected = (int(n_frames), *(int(s) for s in frame_shape))
    if isinstance(batch, np.ndarray):
        if batch.dtype != np.uint8:
            raise TypeError(_dtype_message(what, batch.dtype, expected))
        array = np.ascontiguousarray(batch)
        if not array.flags.writeable:  # e.g. a read-only memmap: torch wants writable memory
            array = array.copy()
        tensor = torch.from_numpy(array)
    elif isinstance(batch, torch.Tensor):
        if batch.dtype != torch.uint8:
            raise TypeError(_dtype_message(what, batch.dtype, expected))
        tensor = batch
    else:
        raise TypeError(
            f"{what} is a {type(batch).__name__}: pass a numpy array or torch tensor of uint8 "
            f"frame stacks [B, {', '.join(map(str, expected))}]"
        )
    single = tensor.ndim == 3
    if single:
        tensor = tensor.unsqueeze(0)
    if tensor.ndim != 4 or tuple(tensor.shape[1:]) != expected:
        hint = ""
        if tensor.ndim == 4 and tuple(tensor.shape[1:]) == (expected[0], expected[2], expected[1]):
            hint = " (it looks transposed: frames are [H, W], not [W, H])"
        elif tensor.ndim == 4 and tuple(tensor.shape[1:]) == (*expected[1:], expected[0]):
            hint = " (it looks channels-last: move the frame axis to dim 1)"
        raise ValueError(
            f"{what} has shape {tuple(batch.shape)}, the model takes [B, "
            f"{', '.join(map(str, expected))}] or one stack [{', '.join(map(str, expected))}] "
            f"(K={expected[0]} frames of {expected[1]}x{expected[2]}){hint}"
        )
    if tensor.shape[0] == 0:
        raise ValueError(f"{what} holds no frame stack (batch size 0)")
    if levels is not None:
        bad = _off_levels(tensor, levels)
        if bad is not None:
            raise ValueError(
                f"{what} holds value {bad}, not a segmentation gray level {list(levels)}: pass the "
                "uint8 semantic frames of the renderer, not RGB, normalised or rescaled images"
            )
    return tensor, single


def _dtype_message(what: str, dtype, expected: tuple[int, ...]) -> str:
    return (
        f"{what} is {dtype}, the model takes uint8 segmentation gray levels "
        f"[B, {', '.join(map(str, expected))}]: pass the frames as rendered (it normalises them "
        "itself)"
    )


def _off_levels(tensor: torch.Tensor, levels: Sequence[int]) -> int | None:
    """The first value of ``tensor`` outside ``levels``, or None."""
    table = torch.from_numpy(gray_level_table(levels)).to(tensor.device)
    ok = table[tensor.to(torch.int64)] if tensor.device.type != "cpu" else None
    if ok is None:  # CPU: a numpy lookup avoids an int64 copy of the batch
        flat = tensor.numpy().reshape(-1)
        mask = gray_level_table(levels)[flat]
        if mask.all():
            return None
        return int(flat[np.argmin(mask)])
    if bool(ok.all()):
        return None
    return int(tensor.reshape(-1)[torch.argmin(ok.reshape(-1).to(torch.uint8))])


def frames_to_tensor(frames: np.ndarray) -> torch.Tensor:
    """uint8 stacks ``(N, K, H, W)`` (e.g. a memmap) -> an in-memory uint8 tensor (a copy)."""
    return torch.from_numpy(np.array(frames, dtype=np.uint8, copy=True))
