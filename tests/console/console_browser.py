"""Headless Chromium for the browser tests: Debian's ``chromium`` driven by Playwright.

Never ``playwright install``: the browser is the system's (``make sysdeps``
installs it; CI's ``.ci/run`` does the same). A missing browser fails the test
with that instruction, it is not skipped.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile

CHROMIUM = os.environ.get("MROBOT_CHROMIUM", "/usr/bin/chromium")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def require_chromium() -> str:
    if not (os.path.isfile(CHROMIUM) and os.access(CHROMIUM, os.X_OK)):
        raise AssertionError(f"{CHROMIUM} not found: install the browser tests' Debian packages "
                             f"with `make sysdeps` (apt-get install chromium)")
    return CHROMIUM


@contextlib.contextmanager
def chromium(viewport=(1280, 900)):
    """A fresh browser context (its own --user-data-dir, removed afterwards)."""
    from playwright.sync_api import sync_playwright
    exe = require_chromium()
    profile = tempfile.mkdtemp(prefix="mrobot-chromium-")
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=exe, headless=True, args=FLAGS,
                viewport={"width": viewport[0], "height": viewport[1]})
            try:
                yield ctx
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
