"""``bench-rl --export-clips DIR``: the clips an RLHF run of the benchmark starts from, and the
pairs to ask people about them (:func:`export_bench_clips`, :func:`write_export`).

The clips are the ones an RLHF run with the same scenario, preset, track and seed collects
before training (``collect_clips`` in the first training env, ``n_clips`` and ``clip_steps``
of the preset's ``method_options["rlhf"]``): bit for bit, so that the folder can be passed
back as ``--rlhf-clips``. The pairs are the run's whole preference budget (``n_pairs``),
drawn once, each unordered pair at most once, each on a random side (seeded): with people's
answers (``--preferences``) there are no rounds during training, so the budget the scripted
annotator spreads over the agent's clips is spent on these.
"""

from __future__ import annotations

import hashlib
import io as _io
import os
import time
from pathlib import Path

import numpy as np

from cogdata import io
from cogdata.errors import DatasetError
from cogdata.layout import FRAME_RATE
from cogdata.provenance import provenance
from cogdata.safety import PROVENANCE, check_writable

from .manifest import FORMAT, ID_PATTERN, QUESTION, VERSION

#: The tool an export's provenance names.
TOOL = "cogreward bench-rl --export-clips"


def draw_pairs(n_clips: int, n_pairs: int, seed: int) -> list[tuple[int, int]]:
    """``min(n_pairs, n (n - 1) / 2)`` pairs ``(left, right)`` of different clip indices, each
    unordered pair once, in a seeded random order, each clip on a seeded random side."""
    if n_clips < 2:
        raise ValueError(f"{n_clips} clip(s): pairs need at least two")
    rng = np.random.default_rng([int(seed), 5])
    a, b = np.triu_indices(n_clips, k=1)
    order = rng.permutation(len(a))[: max(0, int(n_pairs))]
    swap = rng.random(len(order)) < 0.5
    return [(int(b[i]), int(a[i])) if s else (int(a[i]), int(b[i]))
            for i, s in zip(order, swap, strict=True)]  # fmt: skip


def _sprite_png(frames: np.ndarray) -> bytes:
    """One clip's frames ``(F, H, W)`` side by side, left to right, as a grayscale PNG."""
    from PIL import Image

    f, h, w = frames.shape
    sheet = np.ascontiguousarray(frames.transpose(1, 0, 2).reshape(h, f * w), dtype=np.uint8)
    buffer = _io.BytesIO()
    Image.fromarray(sheet).save(buffer, format="PNG")
    return buffer.getvalue()


def check_new_folder(folder: str | Path) -> Path:
    """Refuse an export folder that exists, or whose parent cannot be written."""
    folder = Path(folder)
    if folder.exists() or folder.is_symlink():
        raise DatasetError(folder, "exists: choose a new folder for --export-clips")
    check_writable(folder, option="--export-clips")
    return folder


def write_export(folder: str | Path, clips, pairs: list[tuple[int, int]], *, scenario: str,
                 seed: int, parameters: dict) -> Path:  # fmt: skip
    """Write an export (the layout of :mod:`rl_demo.prefs.manifest`) to a new ``folder``,
    atomically: the clip set (``ClipSet.save``), one PNG per clip, ``manifest.json`` and
    ``provenance.json`` (``parameters`` recorded in it)."""
    t0 = time.perf_counter()
    folder = check_new_folder(folder)
    bad = [c for c in clips.ids if not ID_PATTERN.match(c)]
    if bad:
        raise ValueError(f"clip id {bad[0]!r} is not letters, digits, '_', '-', '.'")
    checksums = clips.checksums()
    entries = []
    with io.atomic_dir(folder) as tmp:
        staged = clips.save(tmp / "clipset")  # the clip set's own files, moved up
        for path in staged.iterdir():
            os.replace(path, tmp / path.name)
        staged.rmdir()
        (tmp / "clips").mkdir()
        for i, clip in enumerate(clips.ids):
            png = _sprite_png(clips.frames[i])
            (tmp / "clips" / f"{clip}.png").write_bytes(png)
            entries.append({"clip": clip, "frames": int(clips.frames.shape[1]),
                            "sha256": checksums[clip], "file": f"clips/{clip}.png",
                            "file_sha256": hashlib.sha256(png).hexdigest()})  # fmt: skip
        manifest = {
            "format": FORMAT, "version": VERSION, "question": QUESTION, "scenario": scenario,
            "env_id": clips.env_id, "seed": int(seed), "frame_rate_hz": FRAME_RATE,
            "clip_steps": int(clips.steps), "frame_stack": int(clips.frame_stack),
            "frame_shape": [int(v) for v in clips.frames.shape[1:]], "clips": entries,
            "pairs": [{"pair": f"p{k:04d}", "left": clips.ids[a], "right": clips.ids[b]}
                      for k, (a, b) in enumerate(pairs)],
        }  # fmt: skip
        io.write_json(tmp / "manifest.json", manifest)
        record = provenance(tool=TOOL, inputs=[], seed=int(seed),
                            parameters={**parameters, "n_clips": len(clips),
                                        "n_pairs": len(pairs)},
                            duration_s=time.perf_counter() - t0)  # fmt: skip
        io.write_json(tmp / PROVENANCE, record)
    return folder


def export_bench_clips(folder: str | Path, *, scenario: str, preset, seed: int,
                       track: str = "image", progress: bool = False) -> dict:  # fmt: skip
    """Collect the clips an RLHF run of (``scenario``, ``preset``, ``track``, ``seed``) starts
    from, draw its ``n_pairs`` pairs and write them to ``folder`` (:func:`write_export`).

    Returns ``{"folder", "n_clips", "n_pairs", "collisions"}`` (clips with a collision).
    """
    import gymnasium as gym

    import rl_demo.envs  # noqa: F401  (registers the environments)

    from ..algos.rlhf import RLHF_DEFAULTS, collect_clips
    from ..bench.run import RunSpec, train_env_kwargs
    from ..bench.scenarios import SCENARIOS

    check_new_folder(folder)  # before the clips are collected
    run_preset = RunSpec(scenario, "rlhf", int(seed), preset, track=track).preset
    options = {**RLHF_DEFAULTS, **dict(run_preset.method_options.get("rlhf", {}))}
    kwargs = train_env_kwargs(scenario, run_preset, track, True)
    env = gym.make(SCENARIOS[scenario], **kwargs)
    try:
        clips = collect_clips(env, int(options["n_clips"]), int(seed),
                              clip_steps=int(options["clip_steps"]), progress=progress)  # fmt: skip
    finally:
        env.close()
    pairs = draw_pairs(len(clips), int(options["n_pairs"]), int(seed))
    parameters = {"scenario": scenario, "env_id": SCENARIOS[scenario], "preset": preset.name,
                  "track": track, "env": kwargs, "rlhf": {k: options[k] for k in
                  ("n_clips", "n_pairs", "clip_steps")}}  # fmt: skip
    write_export(folder, clips, pairs, scenario=scenario, seed=int(seed), parameters=parameters)
    return {"folder": Path(folder), "n_clips": len(clips), "n_pairs": len(pairs),
            "collisions": int((clips.collisions > 0).sum())}  # fmt: skip
