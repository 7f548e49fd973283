"""The HTML report in a real headless browser (Debian's ``chromium``, installed by ``.ci/run``): the page
loads, every image resolves, the first-page table is there, the notebook links lead to their nbconvert
renderings, and a screenshot of the landing section is written beside the report.

Skipped, with the reason, where no browser is installed; under ``CI=true`` a missing browser fails the
test instead, unless ``GRASPSR_NO_BROWSER`` states why the CI machine cannot install one (``.ci/run`` sets
it only when the install command failed).
"""
from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest

from graspsr_lib import paths
from graspsr_lib.report.browser import SCREENSHOT_NAME, check_page, find_browser
from graspsr_lib.runner import cli

DEFAULT = paths.RESULTS_DIR / "default"


def _browser() -> str:
    browser = find_browser()
    if browser:
        return browser
    reason = "no headless browser (chromium) on PATH; Debian: apt-get install chromium"
    if os.environ.get("CI", "").lower() == "true" and not os.environ.get("GRASPSR_NO_BROWSER"):
        pytest.fail(f"CI=true: {reason} (.ci/run installs it; set GRASPSR_NO_BROWSER=<why> to skip)")
    pytest.skip(os.environ.get("GRASPSR_NO_BROWSER") or reason)


def test_the_html_report_loads_in_a_headless_browser(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    browser = _browser()
    if not (DEFAULT / "03_cornell_grasp_detection" / "manifest.json").is_file():
        pytest.skip("results/default has no published results")
    results = tmp_path / "results"
    shutil.copytree(DEFAULT, results / "default",
                    ignore=shutil.ignore_patterns("*.pt", "*.pdf", "embsr_weights", "*.html", SCREENSHOT_NAME))
    assert cli.main(["report", "--profile", "default", "--results-dir", str(results)]) == 0
    printed = capsys.readouterr().out.split()
    page = results / "default" / "REPORT.html"
    assert str(page) in printed, "graspsr report prints the path of the HTML report"

    text = page.read_text(encoding="utf-8")
    assert 'src="data:image/jpeg;base64,' in text and not re.search(r'<img src="(?!data:)', text), \
        "every figure is inlined: the page is self-contained"
    notebook_links = re.findall(r'href="(notebooks/[^"]+)"', text)
    assert notebook_links and all(link.endswith(".html") for link in notebook_links)
    assert all((page.parent / link).is_file() for link in notebook_links)

    check = check_page(page, browser)
    assert check.title == "graspsr results: default"
    assert check.broken == () and check.images >= 10
    assert check.claims_rows >= 10, "the first-page claims table is present"
    assert check.ok
    assert check.screenshot == page.with_name(SCREENSHOT_NAME) and check.screenshot.stat().st_size > 10_000
    assert check.screenshot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_broken_image_is_reported(tmp_path: Path) -> None:
    browser = _browser()
    page = tmp_path / "REPORT.html"
    page.write_text("<!DOCTYPE html><html><head><title>t</title></head><body><table><thead><tr><th>comparable?</th>"
                    "<th>verdict</th></tr></thead><tbody><tr><td>no</td><td>holds</td></tr></tbody></table>"
                    '<img src="missing.png" alt="gone"></body></html>')
    check = check_page(page, browser)
    assert check.claims_rows == 1 and check.images == 1
    assert len(check.broken) == 1 and check.broken[0].startswith("gone") and not check.ok


def test_a_missing_browser_fails_under_ci_and_skips_elsewhere(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("GRASPSR_NO_BROWSER", raising=False)
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI=true: no headless browser"):
        _browser()
    monkeypatch.setenv("GRASPSR_NO_BROWSER", "apt-get install chromium failed on this CI machine")
    with pytest.raises(pytest.skip.Exception, match="apt-get install chromium failed"):
        _browser()
    monkeypatch.delenv("CI")
    monkeypatch.delenv("GRASPSR_NO_BROWSER")
    with pytest.raises(pytest.skip.Exception, match="no headless browser"):
        _browser()
