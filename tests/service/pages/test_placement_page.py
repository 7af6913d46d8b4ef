"""An optimized placement on the pages, in Chromium against a real service and worker: the run
page says how far the run is from chance and what the bound predicted, shows the front and
each beacon failed in turn, and hands out the install sheet; compare sets two placements side
by side with their sheets. Every wait is on the page or the service, none on a timer."""

from __future__ import annotations

import csv
import io

import httpx
import pytest

pytestmark = pytest.mark.slow

FAST = {"preset": "smoke", "map": "map1", "channels": 4,
        "inference": {"kind": "knn", "knn": {"fingerprint_step": 0.02}}, "evaluation": {"failure_draws": 1}}


@pytest.fixture(scope="module")
def placed(lab):
    optimized = lab.submit({**FAST, "name": "optimized", "placement": {"kind": "optimized", "count": 6,
                                                                          "front": [3, 6]}})
    grid = lab.submit({**FAST, "name": "grid", "placement": {"kind": "fixed", "layout": "grid", "count": 6}})
    lab.wait_finished(optimized["id"])
    lab.wait_finished(grid["id"])
    return optimized["runs"][0]["id"], grid["runs"][0]["id"]


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1400, "height": 1000}, accept_downloads=True)
    yield context.new_page()
    context.close()


def test_the_run_page_shows_chance_the_bound_the_front_and_each_failure(lab, placed, page):
    run_id, _grid = placed
    run = lab.api(f"/runs/{run_id}")
    assert run["state"] == "succeeded"
    page.goto(f"{lab.url}/ui/runs/{run_id}")
    page.wait_for_selector("#placement-report")
    line = page.inner_text("#bound-line")
    assert "chance, always answering the centre" in line and "information bound predicts" in line
    assert page.locator("#front-table tr").count() == 1 + 6 + 1  # header, the counts 0..6
    assert page.locator("#front-scored tr").count() == 1 + 2  # the kNN localizer at 3 and 6 beacons
    assert page.locator("#front svg polyline, svg.front polyline").count() == 1
    assert page.locator("#failure-table tr").count() == 1 + 6 and page.locator("#failure-table tr.worst").count() >= 1
    with page.expect_download() as download:
        page.click("#install-sheet-csv")
    rows = list(csv.DictReader(download.value.path().read_text().splitlines()[1:]))
    assert len(rows) == 6 and {r["status"] for r in rows} == {"new"}
    page.click("#install-sheet-png")
    page.wait_for_function("() => document.images.length && document.images[0].complete")
    assert page.evaluate("document.images[0].naturalWidth") > 300


def test_compare_sets_the_placements_side_by_side_with_their_sheets(lab, placed, page):
    a, b = placed
    page.goto(f"{lab.url}/ui/compare?run={a}&run={b}")
    page.wait_for_selector("#compare-sheets")
    page.wait_for_function("() => [...document.querySelectorAll('#compare-sheets img')]"
                           ".every(i => i.complete && i.naturalWidth > 300)")
    assert page.locator("#compare-sheets img").count() == 2
    links = page.eval_on_selector_all("#compare-sheets a", "as => as.map(a => a.href)")
    assert len(links) == 2
    sheet = httpx.get(links[1], timeout=30)  # anonymous reading is on in this lab
    assert sheet.status_code == 200 and len(list(csv.reader(io.StringIO(sheet.text)))) == 2 + 6
