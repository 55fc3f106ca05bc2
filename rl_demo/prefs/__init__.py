"""People's preferences for RLHF: ``bench-rl --export-clips`` writes the clips and the pairs to
ask (:mod:`.export`, the layout in :mod:`.manifest`), ``cogreward prefs`` serves a local page
that asks them (:mod:`.server`, :mod:`.page`) and appends the answers to a CSV
(:mod:`.answers`), and ``bench-rl --rlhf-clips DIR --preferences CSV`` trains RLHF on it.

Importing this package imports no torch (the page needs none).
"""

from .answers import CHOICES, COLUMNS, AnswerLog
from .manifest import QUESTION, Manifest, check_export_frames, load_manifest
from .server import PrefsServer, check_host

__all__ = [
    "CHOICES", "COLUMNS", "QUESTION", "AnswerLog", "Manifest", "PrefsServer", "check_export_frames",
    "check_host", "load_manifest",
]  # fmt: skip
