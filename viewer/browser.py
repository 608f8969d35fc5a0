"""A headless Chromium session on a served viewer folder, through Playwright: what the tests and the README's
screenshot use to drive the page (``window.ndaeView``) and read its pixels back.

Chromium comes from the system (Debian's ``chromium`` package, or ``NDAE_CHROMIUM``); WebGL2 runs on its software
rasteriser (SwiftShader), so no GPU is needed.
"""

from __future__ import annotations

import base64
import contextlib
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

# WebGL through SwiftShader in headless mode; --no-sandbox because CI runs as root
CHROMIUM_ARGS = ("--headless=new", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox")


def find_chromium() -> str | None:
    """The Chromium executable: ``NDAE_CHROMIUM``, else ``chromium`` / ``chromium-browser`` on PATH."""
    named = os.environ.get("NDAE_CHROMIUM")
    if named:
        return named if Path(named).is_file() else None
    return shutil.which("chromium") or shutil.which("chromium-browser")


def unavailable() -> str | None:
    """Why a browser session cannot start here (None: it can)."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright is not installed (pip install -e '.[test]')"
    if find_chromium() is None:
        return "no Chromium found (apt-get install chromium, or set NDAE_CHROMIUM to its executable)"
    return None


class Page:
    """One page of a viewer folder, with the console messages and page errors it produced."""

    def __init__(self, page, url: str):
        self.page, self.url = page, url
        self.messages: list[tuple[str, str]] = []
        page.on("console", lambda m: self.messages.append((m.type, m.text)))
        page.on("pageerror", lambda e: self.messages.append(("pageerror", str(e))))

    def open(self, ready: bool = True) -> Page:
        self.page.goto(self.url)
        if ready:
            self.page.evaluate("window.ndaeView.ready")
        return self

    def render(self, **state) -> dict:
        """Set the viewer's state (frame, time, light, exposure, map, tiles) and draw; returns the new state."""
        return self.page.evaluate("(s) => window.ndaeView.render(s)", state)

    def pixels(self, which: str = "flat") -> np.ndarray:
        """The canvas as (H, W, 3) floats in [0, 1] (8-bit values / 255), row 0 at the top."""
        px = self.page.evaluate("(w) => window.ndaeView.pixels(w)", which)
        rgba = np.frombuffer(base64.b64decode(px["rgba"]), np.uint8).reshape(px["height"], px["width"], 4)
        return rgba[..., :3].astype(np.float32) / 255.0

    def error_text(self, timeout_ms: float = 10_000) -> str:
        """The page's error box, once it is shown."""
        box = self.page.locator("#error")
        box.wait_for(state="visible", timeout=timeout_ms)
        return box.inner_text()

    def problems(self) -> list[tuple[str, str]]:
        """Console errors and warnings, and uncaught page errors; not the GL driver's own performance notes
        (Chromium's software rasteriser reports e.g. "GPU stall due to ReadPixels" when reading pixels back)."""
        driver_note = lambda m: "GL Driver Message" in m and "Performance" in m
        return [(t, m) for t, m in self.messages if t in ("error", "warning", "pageerror") and not driver_note(m)]


@contextlib.contextmanager
def session(width: int = 1280, height: int = 760) -> Iterator[object]:
    """A headless Chromium; yields ``open(folder) -> Page`` that serves the folder and opens a page on it."""
    from playwright.sync_api import sync_playwright

    from .serve import serve_in_thread, url

    servers = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=find_chromium(), args=list(CHROMIUM_ARGS))
        try:

            def open_folder(folder: str | Path, ready: bool = True) -> Page:
                httpd = serve_in_thread(folder)
                servers.append(httpd)
                page = browser.new_page(viewport={"width": width, "height": height})
                return Page(page, url(httpd)).open(ready)

            yield open_folder
        finally:
            browser.close()
            for httpd in servers:
                httpd.shutdown()
                httpd.server_close()
