"""What the report reads: each file checked as it is read, with the command that remakes it.

A broken input (JSON that does not parse, a table without its columns, an image that does
not decode, a link to a device) stops the report with one line naming the file and the fix:
regenerate it with the command that wrote it. Every file read is recorded for the report's own
provenance.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from cogdata import io as cio
from cogdata.errors import DatasetError


@dataclass
class Inputs:
    """The files the report has read (for its provenance), in reading order."""

    paths: list[Path] = field(default_factory=list)

    def _note(self, path: Path) -> Path:
        path = Path(path)
        if path not in self.paths:
            self.paths.append(path)
        return path

    def json(self, path: Path, *, command: str) -> dict:
        """A JSON object; broken or not an object: one line naming the file and ``command``."""
        path = Path(path)
        cio.regular_file(path, fix=f"regenerate it with `{command}`")
        try:
            obj = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DatasetError(
                path, f"is not valid JSON ({exc}): regenerate it with `{command}`"
            ) from None
        if not isinstance(obj, dict):
            raise DatasetError(path, f"holds no JSON object: regenerate it with `{command}`")
        self._note(path)
        return obj

    def table(
        self, path: Path, *, command: str, required: tuple[str, ...] = (), sep: str | None = None
    ) -> pd.DataFrame:
        """A TSV (``.tsv``) or CSV table with the ``required`` columns; keys read as text."""
        path = Path(path)
        cio.regular_file(path, fix=f"regenerate it with `{command}`")
        sep = sep or ("\t" if path.suffix == ".tsv" else ",")
        keys = {c: str for c in ("subject", "task", "acq", "run", "session")}
        try:
            frame = pd.read_csv(path, sep=sep, dtype=keys, na_values=["n/a"], keep_default_na=True)
        except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
            raise DatasetError(
                path, f"is not a readable table ({str(exc).splitlines()[0]}): regenerate it "
                f"with `{command}`",
            ) from None  # fmt: skip
        missing = [c for c in required if c not in frame.columns]
        if missing:
            raise DatasetError(
                path, f"has no column(s) {', '.join(missing)}: regenerate it with `{command}`"
            )
        self._note(path)
        return frame

    def text(self, path: Path, *, command: str) -> str:
        path = Path(path)
        cio.regular_file(path, fix=f"regenerate it with `{command}`")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise DatasetError(path, f"is not UTF-8 text: regenerate it with `{command}`") from None
        self._note(path)
        return text

    def image(self, path: Path, *, command: str) -> Path:
        """A PNG that decodes (Pillow reads it whole), so that the page shows it."""
        from PIL import Image, UnidentifiedImageError

        path = Path(path)
        cio.regular_file(path, fix=f"regenerate it with `{command}`")
        try:
            with Image.open(path) as img:
                fmt = img.format
                img.load()
        except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
            raise DatasetError(
                path, f"is not a readable image ({exc}): regenerate it with `{command}`"
            ) from None
        if fmt != "PNG" or path.suffix.lower() != ".png":
            raise DatasetError(path, f"is not a PNG file: regenerate it with `{command}`")
        self._note(path)
        return path
