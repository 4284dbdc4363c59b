"""Headless Chromium for tests that check what a web page shows, driven by Playwright.

Playwright's own browser download is not used (it cannot be reached from every machine): it drives
Debian's ``chromium``, which ``ensure_chromium`` apt-installs when it is missing (CI starts bare).
"""
from __future__ import annotations

import contextlib
import shutil
import subprocess

INSTALL = ("apt-get install -y -qq --no-install-recommends chromium || "
           "{ apt-get update -qq && apt-get install -y -qq --no-install-recommends chromium; }")


def ensure_chromium() -> str:
    path = shutil.which("chromium")
    if path is None:
        done = subprocess.run(["bash", "-c", INSTALL], capture_output=True, text=True)
        path = shutil.which("chromium")
        assert path is not None, f"could not apt-get chromium: {done.stderr[-2000:]}"
    return path


@contextlib.contextmanager
def chromium_page(width: int = 1600, height: int = 1000):
    """One tab of a fresh headless browser (a Playwright ``Page``), closed on exit."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=ensure_chromium(), args=["--no-sandbox", "--disable-gpu"])
        try:
            yield browser.new_page(viewport={"width": width, "height": height})
        finally:
            browser.close()
