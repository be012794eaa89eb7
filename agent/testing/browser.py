"""A real browser for the page's tests: Debian's Chromium, headless, driven by Playwright (its sync API).

Playwright drives the Chromium on this machine (``chromium_path``: ``$DOORSTEP_CHROMIUM``, else ``chromium`` on the
PATH); it never downloads one of its own. ``browser_missing`` says what is not there. ``.ci/run`` installs
Debian's ``chromium`` and sets ``DOORSTEP_BROWSER=required``, under which a missing browser fails the page's tests
rather than skipping them.
"""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path

CHROMIUM_FLAGS = ("--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync")
"""Headless on a machine with no network but loopback, possibly as root: no sandbox (root), no GPU, and none of
Chromium's own connections (updates, sync, Google's hosts), which a closed network refuses by the hundred."""


def chromium_path() -> str | None:
    """The Chromium to drive: ``$DOORSTEP_CHROMIUM``, else ``chromium`` (or ``chromium-browser``) on the PATH."""
    given = os.environ.get("DOORSTEP_CHROMIUM")
    if given:
        return given if Path(given).exists() else None
    return shutil.which("chromium") or shutil.which("chromium-browser")


def browser_required() -> bool:
    """Whether a missing browser is a failure (CI: ``DOORSTEP_BROWSER=required``) rather than a skip."""
    return os.environ.get("DOORSTEP_BROWSER") == "required"


def browser_missing() -> str | None:
    """What the page's tests lack (no Chromium, no Playwright), or None."""
    if chromium_path() is None:
        return "no Chromium (Debian: apt-get install chromium; or set DOORSTEP_CHROMIUM to one)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "no Playwright (pip install -e '.[test]')"
    return None


@contextmanager
def chromium_page(width: int = 1400, height: int = 900):
    """A new page of a fresh headless Chromium (its own empty profile), closed after."""
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), headless=True, args=list(CHROMIUM_FLAGS))
        try:
            page = browser.new_page(viewport={"width": width, "height": height})
            yield page
        finally:
            browser.close()


def artifacts_dir(default: Path) -> Path:
    """Where a test keeps what a person looks at afterwards (screenshots): ``$DOORSTEP_ARTIFACTS`` (CI's run record)
    if set, else ``default``."""
    out = Path(os.environ.get("DOORSTEP_ARTIFACTS") or default)
    out.mkdir(parents=True, exist_ok=True)
    return out
