"""Open an HTML file in a real headless Chromium (Debian's, driven by playwright) and
report what a person's browser would: console errors, page errors, failed requests,
images that did not load. Tests that need it skip, saying why, where it is absent."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


def chromium_missing() -> str | None:
    """Why no browser test can run here, or None."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install playwright)"
    if not Path(CHROMIUM).exists():
        return "Debian's chromium is not installed (apt-get install -y chromium)"
    return None


needs_chromium = pytest.mark.skipif(chromium_missing() is not None,
                                    reason=chromium_missing() or "")


@dataclass
class PageCheck:
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    failed_requests: list[str] = field(default_factory=list)
    images: int = 0
    broken_images: list[str] = field(default_factory=list)
    svgs: int = 0
    text: str = ""


def open_in_chromium(path: Path, screenshot: Path | None = None) -> PageCheck:
    from playwright.sync_api import sync_playwright

    out = PageCheck()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page()
            page.on("console", lambda m: out.console_errors.append(m.text)
                    if m.type == "error" else None)
            page.on("pageerror", lambda e: out.page_errors.append(str(e)))
            page.on("requestfailed", lambda r: out.failed_requests.append(r.url[:120]))
            page.goto(path.resolve().as_uri(), wait_until="load")
            page.wait_for_load_state("networkidle")
            imgs = page.evaluate("Array.from(document.images).map(i => [i.alt, "
                                 "i.complete && i.naturalWidth > 0])")
            out.images = len(imgs)
            out.broken_images = [alt for alt, ok in imgs if not ok]
            out.svgs = page.evaluate("document.querySelectorAll('svg').length")
            out.text = page.inner_text("body")
            if screenshot is not None:
                page.screenshot(path=str(screenshot), full_page=False)
        finally:
            browser.close()
    return out
