"""Parameter checks and one-line errors shared by :mod:`analysis.preprocess` and
:mod:`analysis.erp`.

Every problem with a parameter is a :class:`ValueError` whose message is one line naming the
setting and its allowed range (``"asr.cutoff=0 is out of range: must be > 0"``), so that the
command line can print it as it is.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np


def fail(message: str) -> ValueError:
    """A one-line ValueError (newlines folded), raised by the caller."""
    return ValueError(" ".join(str(message).split()))


def check_number(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
    hint: str = "",
) -> float:
    """Return ``value`` as a float (or int) after checking its type and range."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise fail(f"{name}={value!r} must be a number{hint}")
    if not math.isfinite(float(value)):
        raise fail(f"{name}={value!r} must be finite{hint}")
    if integer and float(value) != int(value):
        raise fail(f"{name}={value!r} must be an integer{hint}")
    if low is not None and (value < low or (low_open and value == low)):
        raise fail(
            f"{name}={value!r} is out of range: must be {'>' if low_open else '>='} {low}{hint}"
        )
    if high is not None and (value > high or (high_open and value == high)):
        raise fail(
            f"{name}={value!r} is out of range: must be {'<' if high_open else '<='} {high}{hint}"
        )
    return int(value) if integer else float(value)


def check_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    choices = tuple(choices)
    if value not in choices:
        raise fail(f"{name}={value!r} must be one of {', '.join(map(repr, choices))}")
    return str(value)


def one_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type name when the message is empty)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
