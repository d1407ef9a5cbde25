"""``walker-postprocess report``: self-contained HTML pages, checked in a real browser (headless Chromium from
Debian's packages, driven by playwright-python; tools/setup_browser.sh installs it for `make test`)."""

from __future__ import annotations

import csv
import os
import re
from pathlib import Path

import pytest

from walker_analysis.postprocess import cli
from walker_analysis.testing.synthetic import Segment, make_messy_trial

pytestmark = pytest.mark.slow  # one validate run per trial (~25 s) and a browser
CHROMIUM = os.environ.get("WALKER_CHROMIUM", "/usr/bin/chromium")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    root = tmp_path_factory.mktemp("report")
    truth = make_messy_trial(
        root / "trial_L4", "trial_L4", seed=3, segments=[Segment("stand", 1.5), Segment("walk", 9.0)]
    )
    (root / "broken").mkdir()  # not a bag: listed in the index with the reason
    out = root / "out"
    rc = cli.main(["report", str(truth.path), str(root / "broken"), "--out", str(out), "--stability", "-q"])
    return rc, out, truth


def test_pages_are_self_contained(report):
    rc, out, _ = report
    assert rc == 1, "one of the two bags is not a trial"
    page = out / "trial_L4.html"
    text = page.read_text(encoding="utf-8")
    # no external assets: every src/href is a data: URI or a page of the report itself
    for ref in re.findall(r'(?:src|href)="([^"]+)"', text):
        assert ref.startswith("data:image/png;base64,") or ref == "index.html", ref
    assert "<link" not in text and "<script" not in text
    for heading in (
        "Metadata",
        "Figure 3.5",
        "Selection",
        "Step table",
        "Figure 5.5",
        "Steps Stdv",
        "Trial Stdv",
        "Stability",
    ):
        assert heading in text
    index = (out / "index.html").read_text(encoding="utf-8")
    assert 'href="trial_L4.html"' in index and "broken" in index
    # a lab member reads the stability section without the source: one verdict per study, units, no raw keys
    stability = text.split("<h2>Stability</h2>", 1)[1]
    assert stability.count("<p class=verdict>") == 2 and "margin" in stability
    assert "return_map" not in stability and "parities" not in stability and "residual_std" not in stability
    assert "Steps Stdv: the sample standard deviation over those used steps" in text
    assert "A thesis case (trial L#4" in text
    assert "uncalibrated" not in text  # a simulated trial: no calibration warning


def test_report_in_a_browser(report, tmp_path):
    playwright = pytest.importorskip("playwright.sync_api")
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} missing: run tools/setup_browser.sh (apt-get install chromium)")
    rc, out, truth = report
    with open(out / "data" / "trial_L4" / "L4" / "steps.csv", newline="", encoding="utf-8") as f:
        steps = list(csv.DictReader(f))
    # the simulator walked truth.walk_steps steps; the page lists each one the analysis found
    assert abs(len(steps) - sum(truth.walk_steps)) <= 1
    shot = tmp_path / "report.png"
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            requests = []
            page.on("request", lambda r: requests.append(r.url))
            page.goto((out / "trial_L4.html").as_uri())
            page.wait_for_load_state("load")
            images = page.evaluate("Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth])")
            assert {alt for alt, _, _ in images} == {
                "figure 3.5",
                "selection figure",
                "figure 5.5",
                "cycle multipliers",
            }
            assert all(done and width > 0 for _, done, width in images), images
            assert page.locator("#steps tbody tr").count() == len(steps)
            assert page.locator("#steps tbody tr.dropped").count() == sum(1 for s in steps if s["used"] == "0")
            assert page.locator("#summary tbody tr").count() == 3
            assert page.locator("#multipliers tbody tr").count() == 10  # the heel-strike map of the 10 states
            assert all(u.startswith(("file:", "data:")) for u in requests), requests
            page.screenshot(path=str(shot))
            page.goto((out / "index.html").as_uri())
            assert page.locator("#trials tbody tr").count() == 2
        finally:
            browser.close()
    assert shot.stat().st_size > 10_000
