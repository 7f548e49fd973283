"""The HTML report in a real headless browser (Chromium): does the page load, does every image resolve,
is the first-page table there; and a screenshot of the landing section beside the report.

Chromium is run as a command (``--headless --dump-dom`` on a probe copy of the page that records what the
loaded page holds, then ``--screenshot``); no browser library is needed.
"""
from __future__ import annotations

import html
import json
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

#: Browser commands tried in order (Debian's package installs ``chromium``).
BROWSERS: tuple[str, ...] = ("chromium", "chromium-browser", "google-chrome", "chrome")
SCREENSHOT_NAME = "REPORT.landing.png"
#: Landing-section screenshot size (px).
WINDOW = (1280, 1600)
_PROBE_ID = "graspsr-browser-probe"
_PROBE = """<script>window.addEventListener('load', function () {
  var images = Array.prototype.slice.call(document.images);
  var broken = images.filter(function (i) { return !(i.complete && i.naturalWidth > 0); })
                     .map(function (i) { return (i.getAttribute('alt') || '') + ' ' + i.src.slice(0, 60); });
  var claims = Array.prototype.slice.call(document.querySelectorAll('table')).filter(function (t) {
    var head = t.querySelector('thead') ? t.querySelector('thead').textContent : '';
    return head.indexOf('comparable?') >= 0 && head.indexOf('verdict') >= 0; });
  var pre = document.createElement('pre'); pre.id = '%s';
  pre.textContent = JSON.stringify({title: document.title, images: images.length, broken: broken,
                                    claims_rows: claims.length ? claims[0].querySelectorAll('tbody tr').length : 0});
  document.body.appendChild(pre);
});</script>""" % _PROBE_ID


@dataclass(frozen=True)
class PageCheck:
    """What the browser found on the page: its title, image count, broken images, claims-table rows."""

    title: str
    images: int
    broken: tuple[str, ...]
    claims_rows: int
    screenshot: Path

    @property
    def ok(self) -> bool:
        """Loaded, every image resolved, and the claims table has rows."""
        return bool(self.title) and not self.broken and self.claims_rows > 0


def find_browser() -> str | None:
    """The path of the first of :data:`BROWSERS` on ``PATH``, or ``None``."""
    for name in BROWSERS:
        found = shutil.which(name)
        if found:
            return found
    return None


def _run(browser: str, args: list[str], timeout_s: float) -> str:
    with tempfile.TemporaryDirectory(prefix="graspsr-chromium-") as profile:
        command = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                   "--hide-scrollbars", f"--user-data-dir={profile}", *args]
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout_s,
                              env={**os.environ, "HOME": profile})
    if done.returncode != 0:
        raise RuntimeError(f"{browser} exited with {done.returncode}: {done.stderr.strip()[-800:]}")
    return done.stdout


def check_page(page: Path, browser: str | None = None, *, timeout_s: float = 120.0) -> PageCheck:
    """Load ``page`` (an HTML file) in the headless ``browser`` (default :func:`find_browser`), report what
    it holds, and write the landing-section screenshot ``REPORT.landing.png`` beside it.

    Raises FileNotFoundError when there is no page or no browser, RuntimeError when the browser fails or
    the page never finished loading.
    """
    page = Path(page).resolve()
    if not page.is_file():
        raise FileNotFoundError(f"{page}: no such HTML report (build it with graspsr report)")
    browser = browser or find_browser()
    if browser is None:
        raise FileNotFoundError(f"no headless browser: none of {', '.join(BROWSERS)} is on PATH "
                                "(Debian: apt-get install chromium)")
    probe = page.with_name(f".{page.stem}.probe.html")  # beside the page, so relative links resolve alike
    text = page.read_text(encoding="utf-8")
    probe.write_text(text.replace("</body>", _PROBE + "</body>", 1), encoding="utf-8")
    try:
        dom = _run(browser, ["--virtual-time-budget=20000", "--dump-dom", probe.as_uri()], timeout_s)
    finally:
        probe.unlink(missing_ok=True)
    start = dom.find(f'id="{_PROBE_ID}">')
    if start < 0:
        raise RuntimeError(f"{page}: the page did not finish loading in {browser} (no load event)")
    start += len(f'id="{_PROBE_ID}">')
    found = json.loads(html.unescape(dom[start:dom.index("</pre>", start)]))
    screenshot = page.with_name(SCREENSHOT_NAME)
    _run(browser, [f"--screenshot={screenshot}", f"--window-size={WINDOW[0]},{WINDOW[1]}", page.as_uri()],
         timeout_s)
    if not screenshot.is_file():
        raise RuntimeError(f"{browser} wrote no screenshot {screenshot}")
    return PageCheck(str(found["title"]), int(found["images"]), tuple(found["broken"]),
                     int(found["claims_rows"]), screenshot)
