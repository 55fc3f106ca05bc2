"""The reward interface: frame stacks in, probability of a high ERP out, one call per batch."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from .checkpoint import RewardHead, load_model, load_onnx
from .data import check_stacks


class CognitiveReward:
    """A trained cognitive reward model, ready to score RL observations.

    Build it with :meth:`load`. Calling it maps a batch of frame stacks, uint8
    ``[B, K, H, W]`` (numpy or torch; one stack ``[K, H, W]`` gives a batch of one) in the RL
    observation layout (K stacked single-channel segmentation frames, oldest first, gray levels
    of :data:`cogdata.layout.SEMANTIC_CLASSES`) to probabilities of a high ERP, float32 ``[B]``.
    Input of another shape, dtype or value range is refused with a message saying what was
    expected. The RL reward term is ``r_cog = reward(obs)`` (the study: ``beta = -1``).

    Examples
    --------
    >>> reward = CognitiveReward.load("models/light", device="cpu")  # doctest: +SKIP
    >>> p = reward(obs)  # obs: uint8 [n_envs, 3, 45, 80] -> float32 [n_envs]  # doctest: +SKIP
    """

    def __init__(self, model, meta: dict, *, device="cpu", backend="torch",
                 check_values: bool = True, folder: Path | None = None) -> None:  # fmt: skip
        self.meta = meta
        self.backend = backend
        self.device = torch.device(device)
        self.check_values = check_values
        self.folder = folder
        k, h, w = meta["input"]["shape"]
        self.n_frames, self.frame_shape = int(k), (int(h), int(w))
        self.levels = tuple(meta["input"].get("gray_levels") or ()) or None
        self.threshold = float(meta.get("threshold", 0.5))
        if backend == "torch":
            self._head = RewardHead(model).to(self.device).eval()
            self._session = None
        else:
            self._head = None
            self._session = model

    @classmethod
    def load(
        cls,
        folder: str | Path,
        *,
        device: str | torch.device = "cpu",
        backend: str = "torch",
        frame_shape: Sequence[int] | None = None,
        frame_offsets: Sequence[int] | None = None,
        check_values: bool = True,
    ) -> CognitiveReward:
        """Load a model folder written by ``cogreward train-reward``.

        Parameters
        ----------
        folder : path
            The model folder (``model.json``, ``model.safetensors``, ``model.onnx``).
        device : str | torch.device
            ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ... (torch backend).
        backend : {"torch", "onnx"}
            Run the torch model or the ONNX export (ONNX Runtime, CPU).
        frame_shape, frame_offsets : optional
            The observations' ``(H, W)`` and frame offsets: a checkpoint trained on others
            is refused.
        check_values : bool
            Refuse values that are not segmentation gray levels (costs a table lookup).

        Returns
        -------
        CognitiveReward

        Raises
        ------
        CheckpointError
            Missing, corrupt, truncated or unsafe checkpoint, or metadata that does not match.
        ValueError
            Unknown backend, or a device that is not available.
        """
        if backend not in ("torch", "onnx"):
            raise ValueError(f"backend={backend!r}: use 'torch' or 'onnx'")
        device = torch.device(device)
        if device.type == "cuda" and not torch.cuda.is_available():
            raise ValueError(f"device {device} requested but CUDA is not available: use 'cpu'")
        if backend == "onnx" and device.type != "cpu":
            raise ValueError("the onnx backend runs on CPU here: use backend='torch' for a GPU")
        if backend == "torch":
            model, meta = load_model(folder, frame_shape=frame_shape,
                                     frame_offsets=frame_offsets)  # fmt: skip
        else:
            model, meta = load_onnx(folder, frame_shape=frame_shape, frame_offsets=frame_offsets)
        return cls(model, meta, device=device, backend=backend, check_values=check_values,
                   folder=Path(folder))  # fmt: skip

    def __repr__(self) -> str:
        k, (h, w) = self.n_frames, self.frame_shape
        return (f"<CognitiveReward {self.meta['model']} ({self.backend}, {self.device}): "
                f"uint8 [B, {k}, {h}, {w}] -> P(high ERP)>")  # fmt: skip

    def _checked(self, batch) -> torch.Tensor:
        frames, _ = check_stacks(
            batch, n_frames=self.n_frames, frame_shape=self.frame_shape,
            levels=self.levels if self.check_values else None, what="observation batch",
        )  # fmt: skip
        return frames

    @torch.inference_mode()
    def probabilities(self, batch) -> torch.Tensor:
        """Like calling the reward, but returns a float32 tensor ``[B]`` on the model's device
        (no copy to the host: for RL loops that stay on the GPU; torch backend)."""
        if self._head is None:
            return torch.from_numpy(self(batch))
        frames = self._checked(batch).to(self.device, non_blocking=True)
        return self._head(frames)[0]

    def __call__(self, batch) -> np.ndarray:
        """Probabilities of a high ERP, float32 numpy ``[B]`` (``[1]`` for one stack)."""
        if self._session is not None:
            frames = self._checked(batch)
            if frames.device.type != "cpu":
                frames = frames.cpu()
            return self._session.run(
                ["probability"], {"frames": np.ascontiguousarray(frames.numpy())}
            )[0]
        return self.probabilities(batch).float().cpu().numpy()

    def predict(self, batch) -> np.ndarray:
        """Class labels (1 = high ERP) at the checkpoint's threshold, int64 ``[B]``."""
        return (self(batch) >= self.threshold).astype(np.int64)
