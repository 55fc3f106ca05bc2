"""The two objects every section uses: :class:`Context` (what the report reads) and
:class:`Section` (what a section puts on the page)."""

from __future__ import annotations

import os
import shlex
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import quote

import pandas as pd

from cogdata.dataset import Dataset

from . import markup
from .inputs import Inputs

#: A section's state, as the overview shows it.
FILLED, PARTIAL, NOT_RUN = "filled", "partial", "not run"


@dataclass
class Context:
    """The report's inputs: the dataset, the optional model and benchmark folders, the output.

    Paths are kept as the user gave them, so that the commands a "not run" shows can be
    pasted as they stand.
    """

    root: Path
    dataset: Dataset
    out: Path
    model: Path | None = None
    bench: Path | None = None
    inputs: Inputs = field(default_factory=Inputs)
    #: ``cogdata.info.summarize``'s per-recording table, set by the dataset section.
    recordings: pd.DataFrame | None = None

    @property
    def derivatives(self) -> Path:
        return self.root / "derivatives"

    @property
    def simulated(self) -> bool:
        return (self.derivatives / "simulation" / "trials.tsv").is_file()

    def command(self, *args: object) -> str:
        """A ``cogreward`` command line, quoted for a POSIX shell."""
        return shlex.join(["cogreward", *(str(a) for a in args)])

    def link(self, path: Path) -> str:
        """A relative URL from the report to ``path`` (a local file beside the dataset)."""
        rel = os.path.relpath(Path(path).absolute(), Path(self.out).absolute().parent)
        return quote(Path(rel).as_posix())

    def shown(self, path: Path) -> str:
        """``path`` relative to the dataset root when inside it (provenance tables)."""
        path = Path(path)
        try:
            return str(path.absolute().relative_to(self.root.absolute()))
        except ValueError:
            return str(path)

    def provenance(self, paths: list[Path], *, command: str, shown_as: str) -> str:
        """The provenance block of the records at ``paths`` (those that exist)."""
        records = [
            (self.shown(p), self.inputs.json(p, command=command)) for p in paths if p.exists()
        ]
        return markup.provenance_block(records, shown_as=shown_as)


@dataclass
class Section:
    """One numbered section of the report: its items, in page order, and its state."""

    key: str
    title: str
    status: str = FILLED
    items: list[dict] = field(default_factory=list)
    inputs: list[str] = field(default_factory=list)
    note: str = ""
    #: One sentence of what the section found, for the overview.
    finding: str = ""

    def html(self, title: str, body: str, *, tags: tuple[str, ...] = ()) -> None:
        self.items.append({"kind": "html", "title": title, "html": body, "tags": tags})

    def image(self, title: str, path: Path, caption: str | None = None) -> None:
        self.items.append({"kind": "image", "title": title, "path": Path(path),
                           "caption": caption, "tags": ()})  # fmt: skip

    def figure(self, title: str, fig, caption: str | None = None) -> None:
        self.items.append({"kind": "figure", "title": title, "figure": fig,
                           "caption": caption, "tags": ()})  # fmt: skip

    def not_run(self, what: str, commands: list[str], *, why: str = "") -> None:
        """Mark the section not run: what is missing and the commands that make it."""
        self.status = NOT_RUN
        self.note = what
        self.html(f"{self.title}: not run",
                  markup.not_run(what, commands, step=self.key, why=why),
                  tags=("not-run",))  # fmt: skip
