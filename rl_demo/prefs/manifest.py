"""An exported clip set's ``manifest.json``: read and checked (:func:`load_manifest`), and held
against the clip set's own frames (:func:`check_export_frames`).

The folder ``bench-rl --export-clips`` writes (:func:`rl_demo.prefs.export.write_export`)::

    manifest.json    what the page shows and the checks read (below)
    clips/<id>.png   each clip's frames side by side, left to right (grayscale, W px each)
    clips.tsv, frames.npy, actions.npy, frame_stack.txt, env_id.txt
                     the clip set itself (``ClipSet.save``; ``bench-rl --rlhf-clips`` reads it)
    provenance.json  the command, its parameters and the versions

``manifest.json``: ``format`` (:data:`FORMAT`), ``version`` (1), ``question``, ``scenario``,
``env_id``, ``seed``, ``frame_rate_hz``, ``clip_steps``, ``frame_stack``, ``frame_shape``
(``[frames, height, width]`` of every clip), ``clips`` (one entry per clip: ``clip``, its id;
``frames``, the frame count; ``sha256`` of its frames, ``frames[i]`` as uint8 bytes in C order,
:meth:`~rl_demo.algos.rlhf.ClipSet.checksums`; ``file``, its PNG relative to the folder;
``file_sha256``) and ``pairs`` (``pair``, ``left``, ``right``: the pairs to ask, in order).

Nothing here imports torch: the preference page reads the manifest and the PNGs only.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from cogdata.errors import DatasetError
from cogdata.io import regular_file
from cogdata.safety import check_confined

#: The ``format`` of an export's manifest.
FORMAT = "cogreward clips for preferences"
VERSION = 1
#: The question the page asks about each pair: the rule the study's annotators followed and
#: the simulated annotator encodes (``SimulatedAnnotator``: the safer clip, fewer collisions
#: first, then the larger smallest time to collision; "cannot tell" when they are alike).
QUESTION = "Which clip shows the safer driving?"
#: What the page says under the question.
QUESTION_HINT = (
    "Safer: no collision, or fewer; else keeping a larger time to collision with the other "
    "vehicles. Choose 'cannot tell' when they look equally safe."
)
#: Clip and pair ids: letters, digits, '_', '-' and '.', not starting with '.' (URL- and
#: file-name-safe).
ID_PATTERN = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class ClipEntry:
    clip: str
    frames: int
    sha256: str
    file: Path
    file_sha256: str


@dataclass(frozen=True)
class Pair:
    pair: str
    left: str
    right: str


@dataclass
class Manifest:
    """An export's manifest, checked; ``images`` holds each clip's PNG bytes as checked."""

    folder: Path
    question: str
    scenario: str
    env_id: str
    seed: int
    frame_rate_hz: float
    frame_shape: tuple[int, int, int]
    clips: dict[str, ClipEntry]
    pairs: list[Pair]
    images: dict[str, bytes] = field(default_factory=dict, repr=False)

    @property
    def pair_index(self) -> dict[str, Pair]:
        return {p.pair: p for p in self.pairs}


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _need(cond: bool, path: Path, problem: str) -> None:
    if not cond:
        raise DatasetError(path, f"{problem}: export the clips again (bench-rl --export-clips)")


def load_manifest(folder: str | Path, *, read_images: bool = True) -> Manifest:
    """Read and check ``folder/manifest.json``; with ``read_images`` also every clip's PNG
    (inside the folder, a regular file, its checksum the manifest's), kept in ``images``.

    Raises :class:`~cogdata.errors.DatasetError` (one line naming the file and the fix).
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(folder, "is not a folder: pass the folder `cogreward bench-rl "
                           "--export-clips DIR` wrote")  # fmt: skip
    path = folder / "manifest.json"
    if not path.exists():
        raise DatasetError(folder, "has no manifest.json: pass the folder `cogreward bench-rl "
                           "--export-clips DIR` wrote")  # fmt: skip
    regular_file(path, fix="pass the folder `cogreward bench-rl --export-clips DIR` wrote")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(path, f"is not JSON ({exc}): export the clips again") from None
    _need(isinstance(data, dict) and data.get("format") == FORMAT, path,
          f"is not a manifest of exported clips (format {FORMAT!r})")  # fmt: skip
    _need(data.get("version") == VERSION, path, f"has version {data.get('version')!r}, not "
          f"{VERSION}")  # fmt: skip
    try:
        shape = tuple(int(v) for v in data["frame_shape"])
        clips_in, pairs_in = list(data["clips"]), list(data["pairs"])
        head = (str(data["question"]), str(data["scenario"]), str(data["env_id"]),
                int(data["seed"]), float(data["frame_rate_hz"]))  # fmt: skip
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(path, f"lacks or garbles {exc}: export the clips again") from None
    _need(len(shape) == 3 and min(shape) > 0, path, f"frame_shape {list(shape)} is not "
          "[frames, height, width]")  # fmt: skip
    _need(0 < head[4] <= 100, path, f"frame_rate_hz {head[4]} is not in (0, 100]")
    clips: dict[str, ClipEntry] = {}
    for i, entry in enumerate(clips_in):
        try:
            clip = ClipEntry(str(entry["clip"]), int(entry["frames"]), str(entry["sha256"]),
                             folder / str(entry["file"]), str(entry["file_sha256"]))  # fmt: skip
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(path, f"clips[{i}] lacks or garbles {exc}: export the clips "
                               "again") from None  # fmt: skip
        _need(bool(ID_PATTERN.match(clip.clip)), path, f"clip id {clip.clip!r} is not letters, "
              "digits, '_', '-', '.'")  # fmt: skip
        _need(clip.clip not in clips, path, f"clip {clip.clip!r} is listed twice")
        _need(clip.frames == shape[0], path, f"clip {clip.clip!r} has {clip.frames} frames, not "
              f"frame_shape's {shape[0]}")  # fmt: skip
        clips[clip.clip] = clip
    _need(len(clips) >= 2, path, "lists fewer than two clips")
    pairs, seen = [], set()
    for i, entry in enumerate(pairs_in):
        try:
            pair = Pair(str(entry["pair"]), str(entry["left"]), str(entry["right"]))
        except (KeyError, TypeError) as exc:
            raise DatasetError(path, f"pairs[{i}] lacks {exc}: export the clips again") from None
        _need(bool(ID_PATTERN.match(pair.pair)) and pair.pair not in seen, path,
              f"pair id {pair.pair!r} is not a new id of letters and digits")  # fmt: skip
        _need(pair.left in clips and pair.right in clips and pair.left != pair.right, path,
              f"pair {pair.pair!r} is not two different listed clips")  # fmt: skip
        seen.add(pair.pair)
        pairs.append(pair)
    _need(len(pairs) > 0, path, "lists no pair to ask")
    manifest = Manifest(folder, *head, shape, clips, pairs)  # type: ignore[arg-type]
    if read_images:
        for clip in clips.values():
            check_confined(clip.file, folder, named_in=path, what="clip file",
                           container="the clips folder", owner="an export")  # fmt: skip
            regular_file(clip.file, fix="export the clips again (bench-rl --export-clips)")
            data_bytes = clip.file.read_bytes()
            _need(_sha256(data_bytes) == clip.file_sha256, clip.file,
                  "is not the file the manifest lists (checksum)")  # fmt: skip
            manifest.images[clip.clip] = data_bytes
    return manifest


def check_export_frames(folder: str | Path, clip_set) -> Manifest:
    """Refuse an export whose clip set (``frames.npy``, ``clips.tsv``) is not the one its
    manifest lists: other ids, or frames whose checksum changed since the export."""
    manifest = load_manifest(folder, read_images=False)
    path = Path(folder) / "manifest.json"
    if list(manifest.clips) != list(clip_set.ids):
        raise DatasetError(path, "lists other clips than clips.tsv: the folder was changed "
                           "after the export; export the clips again")  # fmt: skip
    for clip, sha in clip_set.checksums().items():
        if manifest.clips[clip].sha256 != sha:
            raise DatasetError(Path(folder) / "frames.npy", f"clip {clip!r} is not the clip "
                               "exported (checksum): export the clips again")  # fmt: skip
    return manifest
