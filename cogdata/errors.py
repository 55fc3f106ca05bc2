"""Errors raised for bad datasets: each names the file and says how to fix it."""

from __future__ import annotations

from pathlib import Path


class DatasetError(ValueError):
    """A problem with one file of a dataset.

    Parameters
    ----------
    path : path-like | None
        The file (or folder) the problem is in.
    message : str
        What is wrong, and how to mend it, in one line.
    """

    def __init__(self, path: str | Path | None, message: str) -> None:
        self.path = None if path is None else Path(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class StreamNotAvailable(DatasetError):
    """A recording has no such stream (e.g. no gaze in a plain BIDS EEG dataset)."""
