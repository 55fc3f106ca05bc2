"""Headless Chromium for the browser tests: Debian's ``chromium`` driven by Playwright.

Playwright's own browser download is never used (nothing downloads at run time): the tests launch
the system Chromium through ``executable_path``. Without it (or without Playwright) the browser
tests skip with the reason, except under CI (``CI`` set), where they fail: CI installs both
(``.ci/run``: ``apt-get install chromium``, the ``dev`` extra), so a skip there would hide a
broken install.
"""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager

import pytest

#: Where Debian's package puts the browser, in the order tried.
CHROMIUM_NAMES = ("chromium", "chromium-browser")


def chromium_path() -> str | None:
    """The system Chromium's path, or None."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _unavailable(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"browser test cannot run under CI: {reason}")
    pytest.skip(reason)


@contextmanager
def chromium_page(width: int = 1280, height: int = 900):
    """Yield a Playwright page in headless system Chromium; skip the test if there is none."""
    try:
        from playwright import sync_api
    except ImportError:
        _unavailable("Playwright is not installed (pip install -e '.[dev]')")
    path = chromium_path()
    if path is None:
        _unavailable("no system Chromium (Debian: apt-get install chromium)")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=path, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            yield page
        finally:
            browser.close()
