"""The pages in Debian's Chromium against a real service and a real worker: a smoke sweep
watched live, a run's curve holding the run's points, two runs compared, the Rerun viewer
drawing, signing in and out, and a reader's cancel refused. Every wait is on the page (a
selector or a condition), none on a timer."""

from __future__ import annotations

import io
import time

import httpx
import pytest
from PIL import Image, ImageStat

from tests.service.helpers import SUBMIT, sign_in_form
from tests.service.pages.conftest import SWEEP_SPEC, sign_in

pytestmark = pytest.mark.slow
FINISHED = "succeeded"


@pytest.fixture(scope="module")
def sweep(lab):
    """Two seeds of a smoke sweep, submitted before any worker runs."""
    return lab.submit(SWEEP_SPEC, {"seed": [0, 1]})


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    page.urls = []
    page.on("request", lambda r: page.urls.append(r.url))
    page.dialogs = []
    page.on("dialog", lambda d: (page.dialogs.append(d.message), d.dismiss()))
    yield page
    context.close()


def test_sign_in_keeps_the_token_in_an_httponly_strict_cookie_and_sign_out_drops_it(lab, page):
    page.goto(lab.url + "/ui/experiments")
    assert page.inner_text("#who") == "reading anonymously"
    page.click("#sign-in")
    page.fill("#token", "not-a-token")
    page.click("#sign-in-submit")
    assert "not known" in page.inner_text("#sign-in-error")
    page.fill("#token", "sub-token")
    page.click("#sign-in-submit")
    page.wait_for_selector("#sign-out")
    assert page.inner_text("#who") == "signed in (submit)"
    (cookie,) = page.context.cookies()
    assert cookie["httpOnly"] and cookie["sameSite"] == "Strict" and "sub-token" not in cookie["value"]
    assert page.evaluate("document.cookie") == ""  # no script can read it
    session_id = cookie["value"]  # a session's id, not the token: the API does not take it
    assert httpx.get(lab.url + "/api/v1/runs", headers={"Authorization": f"Bearer {session_id}"}).status_code == 401
    page.click("#sign-out")
    page.wait_for_selector("#sign-in")
    assert not [c for c in page.context.cookies() if c["name"] == "beacon_session"]
    # what is left is the sign-in page's own pre-session token: HttpOnly, strict, that page only
    for c in page.context.cookies():
        assert (c["name"], c["path"], c["httpOnly"], c["sameSite"]) == ("beacon_presign", "/ui/sign-in", True, "Strict")
    assert not [u for u in page.urls if "sub-token" in u]  # the token never travelled in a URL
    # the ended session's cookie put back (a copy an attacker kept) opens nothing
    page.context.add_cookies([{"name": "beacon_session", "value": session_id, "url": lab.url}])
    page.goto(lab.url + "/ui/experiments")
    assert page.inner_text("#who") == "reading anonymously"


EVIL_PAGE = """<!doctype html><html><body>
<form id="f" method="post" action="{url}/ui/sign-in">
<input name="token" value="sub-token"><input name="presign" value="guessed"><input name="next" value="/ui/experiments">
</form><script>document.getElementById("f").submit()</script></body></html>"""


def test_another_sites_page_cannot_sign_a_visitor_in(lab, page):
    """Login CSRF in the browser: a page of another site submits the sign-in form with the
    attacker's token; the visitor is signed in as nobody (no session cookie), whether or not
    they opened the sign-in page before (its pre-session cookie is theirs, not the attacker's)."""
    page.route("http://evil.example/**", lambda route: route.fulfill(
        status=200, content_type="text/html", body=EVIL_PAGE.format(url=lab.url)))
    for visited_sign_in_first in (False, True):
        if visited_sign_in_first:
            page.goto(lab.url + "/ui/sign-in")
        with page.expect_response(lambda r: r.url.endswith("/ui/sign-in") and r.request.method == "POST") as answer:
            page.goto("http://evil.example/attack")
        assert answer.value.status == 403
        assert not [c for c in page.context.cookies() if c["name"] == "beacon_session"]
        page.goto(lab.url + "/ui/experiments")
        assert page.inner_text("#who") == "reading anonymously"


def test_a_reader_sees_no_cancel_and_a_forged_cancel_is_refused(lab, page):
    lab.stop_worker()  # whatever ran before: with no worker the run stays queued
    queued = lab.submit({**SWEEP_SPEC, "name": "reader cannot cancel"})
    run_id = queued["runs"][0]["id"]
    page.goto(f"{lab.url}/ui/experiments/{queued['id']}")
    page.wait_for_selector(f'tr[data-run="{run_id}"][data-state="queued"]')
    assert page.locator("#cancel-experiment").count() == 0 and page.locator(".danger").count() == 0
    # the form a submitter would send, posted from the reader's page
    status = page.evaluate(
        """async (url) => (await fetch(url, {method: "POST", body: new URLSearchParams({csrf: "x"})})).status""",
        f"{lab.url}/ui/runs/{run_id}/cancel",
    )
    assert status == 401
    assert lab.api(f"/runs/{run_id}")["state"] == "queued"
    # signed in, the button is there and works
    sign_in(page, lab.url)
    page.goto(f"{lab.url}/ui/runs/{run_id}")
    page.click("#cancel-run")
    page.wait_for_selector(".state.cancelled")
    assert lab.api(f"/runs/{run_id}")["state"] == "cancelled"


def test_a_sweeps_progress_changes_on_the_page_as_the_worker_runs_it(lab, sweep, page):
    sign_in(page, lab.url)
    page.goto(f"{lab.url}/ui/experiments/{sweep['id']}")
    ids = [r["id"] for r in sweep["runs"]]
    for run_id in ids:
        page.wait_for_selector(f'tr[data-run="{run_id}"][data-state="queued"]')
    assert page.locator(f'tr[data-run="{ids[0]}"] .progress-cell').get_attribute("data-progress") == "0.0"
    page.evaluate("window.marker = 'not reloaded'")
    lab.start_worker()
    for run_id in ids:  # the table is swapped in by htmx: no reload
        page.wait_for_selector(f'tr[data-run="{run_id}"][data-state="{FINISHED}"]', timeout=600_000)
    assert page.evaluate("window.marker") == "not reloaded"
    for run_id in ids:
        cell = page.locator(f'tr[data-run="{run_id}"] .progress-cell')
        assert float(cell.get_attribute("data-progress")) == 1.0
        api = lab.api(f"/runs/{run_id}")
        assert page.inner_text(f'tr[data-run="{run_id}"] .rmse') == f"{api['rmse']:.4g}"


def test_a_runs_curve_has_the_runs_points(lab, sweep, page):
    lab.wait_finished(sweep["id"])
    run_id = sweep["runs"][0]["id"]
    page.goto(f"{lab.url}/ui/runs/{run_id}")
    page.wait_for_selector('#charts[data-loaded]')
    history = lab.api(f"/runs/{run_id}/history", name=["loss", "mse"], max_points=2000)
    data = page.evaluate("document.querySelector('#chart-loss')._uplot.data")
    labels = page.evaluate("document.querySelector('#chart-loss')._uplot.series.map(s => s.label)")
    assert labels == ["iteration", "loss", "mse"]
    assert len(history["loss"]["iteration"]) > 10
    assert data[0] == history["loss"]["iteration"]  # the same iterations, one x each
    assert data[1] == pytest.approx(history["loss"]["value"], rel=1e-12)
    assert data[2] == pytest.approx(history["mse"]["value"], rel=1e-12)
    # the canvas is drawn (not blank), and the error map is a picture that loaded
    shot = Image.open(io.BytesIO(page.locator("#chart-loss canvas").screenshot())).convert("L")
    assert ImageStat.Stat(shot).stddev[0] > 5
    assert page.evaluate("document.querySelector('#error-map').naturalWidth") > 100
    # the placement's snapshots, from the file the worker uploaded: the slider steps through them
    shots = httpx.get(f"{lab.url}/api/v1/runs/{run_id}/artifacts/placements.json", headers=SUBMIT,
                      timeout=60).json()["snapshots"]
    final = lab.api(f"/runs/{run_id}/placement")["beacons"]
    assert len(shots) >= 2 and shots[0]["beacons"]
    page.wait_for_selector(f'#snapshots[data-shown="{len(shots)}"]')
    assert page.locator("#placement circle").count() == len(final)
    page.fill("#snapshot-slider", "0")  # a range input takes fill() and fires "input"
    page.wait_for_selector('#snapshots[data-shown="0"]')
    assert page.locator("#placement circle").count() == len(shots[0]["beacons"])
    assert page.inner_text("#snapshot-label").startswith(f"iteration {shots[0]['iteration']}:")


def test_two_runs_compared_overlay_their_curves_on_one_error_scale(lab, sweep, page):
    lab.wait_finished(sweep["id"])
    a, b = (r["id"] for r in sweep["runs"])
    page.goto(f"{lab.url}/ui/experiments/{sweep['id']}")
    page.check(f"#pick-{a}")
    page.check(f"#pick-{b}")
    page.click("#compare-selected")
    page.wait_for_selector('#charts[data-loaded]')
    # two seeds of one configuration: one mean with its mean ± std band, then each run's own
    labels = page.evaluate("document.querySelector('#chart-loss')._uplot.series.map(s => s.label)")
    assert labels[1] == "same configuration (2 runs): mean ± std" and len(labels) == 4
    page.check("#each-run")
    labels = page.evaluate("document.querySelector('#chart-loss')._uplot.series.map(s => s.label)")
    assert labels == ["iteration", f"run {a}", f"run {b}"]
    rmse = page.inner_text('tr[data-metric="rmse"]')
    runs = [lab.api(f"/runs/{i}") for i in (a, b)]
    assert f"{runs[0]['rmse']:.4g}" in rmse and f"{runs[1]['rmse']:.4g}" in rmse
    sources = page.eval_on_selector_all("img.map", "imgs => imgs.map(i => [i.getAttribute('src'), i.naturalWidth])")
    assert len(sources) == 2 and all(w > 100 for _, w in sources)
    scales = {s.split("?hi=")[1] for s, _ in sources}
    assert len(scales) == 1  # one colour scale for both


def colourful(png: bytes) -> float:
    """The share of pixels with a colour (not grey, black or white): the viewer's own chrome is grey."""
    image = Image.open(io.BytesIO(png)).convert("RGB")
    pixels = list(image.getdata())
    return sum(max(p) - min(p) > 60 for p in pixels) / len(pixels)


def test_the_rerun_viewer_draws_the_runs_recording(lab, sweep, page):
    lab.wait_finished(sweep["id"])
    run_id = sweep["runs"][0]["id"]
    (recording,) = [a for a in lab.api(f"/runs/{run_id}/artifacts") if a["name"] == "recording.rrd"]
    page.goto(f"{lab.url}/ui/runs/{run_id}")
    page.click("#open-rerun")
    page.wait_for_selector("#rerun[data-started] canvas")
    # the viewer says "ready" once its Wasm runs; the page then hands it the run's recording,
    # fetched from the run's file route with the sign-in cookie
    page.wait_for_selector("#rerun[data-loaded], #rerun[data-error]", timeout=300_000)
    assert page.get_attribute("#rerun", "data-error") is None
    assert int(page.get_attribute("#rerun", "data-loaded")) == recording["size"]
    canvas = page.locator("#rerun canvas")
    # drawn: the plan's beacons (channel colours), the error map and the curves are in colour,
    # the viewer's empty panels grey. Each screenshot waits for a new frame (SwiftShader is
    # slow): the condition is polled on frames, for at most 5 minutes
    deadline = time.monotonic() + 300
    shares = [colourful(canvas.screenshot())]
    while shares[-1] < 0.02 and time.monotonic() < deadline:
        shares.append(colourful(canvas.screenshot()))
    assert shares[-1] >= 0.02, shares
    assert not [u for u in page.urls if not u.startswith(lab.url) and not u.startswith(("data:", "blob:"))]


def test_names_and_spec_strings_are_shown_as_text_not_markup(lab, page):
    evil = '<img src=x onerror="alert(1)"><script>alert(2)</script>'
    submitted = lab.submit({**SWEEP_SPEC, "name": evil})
    page.goto(f"{lab.url}/ui/experiments")
    assert page.inner_text(f'tr[data-experiment="{submitted["id"]}"] .experiment-name') == evil
    page.goto(f"{lab.url}/ui/experiments/{submitted['id']}")
    assert page.inner_text("#experiment-title") == evil
    page.goto(f"{lab.url}/ui/runs/{submitted['runs'][0]['id']}")
    assert evil.replace('"', '\\"') in page.text_content("#spec")  # as the spec's JSON text
    assert page.dialogs == [] and page.locator("img[src=x]").count() == 0


def test_the_experiment_recording_holds_every_run_under_its_own_path(lab, sweep, tmp_path):
    import rerun.chunk as rrc  # noqa: PLC0415

    lab.wait_finished(sweep["id"])
    with httpx.Client(base_url=lab.url, timeout=120) as c:
        assert sign_in_form(c, "sub-token").status_code == 303
        res = c.get(f"/ui/experiments/{sweep['id']}/recording.rrd")
    assert res.status_code == 200
    path = tmp_path / "experiment.rrd"
    path.write_bytes(res.content)
    reader = rrc.RrdReader(str(path))
    rows: dict[str, int] = {}
    for chunk in reader.store().stream():
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    for run in sweep["runs"]:
        history = lab.api(f"/runs/{run['id']}/history", name=["loss"], max_points=1000)
        # the style row and one row per point of the run's own history
        assert rows[f"/runs/{run['id']}/metrics/log10_loss"] == 1 + len(history["loss"]["iteration"])
        placement = lab.api(f"/runs/{run['id']}/placement")
        assert rows[f"/runs/{run['id']}/map/beacons"] == 1 and placement["beacons"]
        assert f"/runs/{run['id']}/map/error_map" in rows
    (blueprint,) = reader.blueprints()
    origins = set()
    for chunk in reader.store(store=blueprint).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith(":space_origin"):
                origins.update(batch.column(name).to_pylist()[0])
    assert {f"/runs/{r['id']}/map" for r in sweep["runs"]} <= origins


# every form of the pages, as a user would first submit it: untouched (its defaults), the
# browser's own checks bypassed (``form.submit()``, as a script or an old browser would)
FORMS = [
    ("/ui/experiments", "#filters", 200),
    ("/ui/leaderboard", "form.filters", 200),
    ("/ui/compare", "form.filters", 422),
    ("/ui/maps", "#upload-map", 422),
    ("/ui/experiments/{id}", "#compare-form", 200),
    ("/ui/sign-in", "form.card", 401),
]


def test_every_pages_form_submitted_with_its_defaults_answers_a_page(lab, sweep, page):
    """A form sent as it stands answers an HTML page (a 422 names its field), never raw JSON
    nor a 5xx; the experiments filter with its defaults filters nothing, and with each of
    its fields set answers a page too."""
    sign_in(page, lab.url)
    for path, form, status in FORMS:
        url = lab.url + path.format(id=sweep["id"])
        if path == "/ui/sign-in":  # signed out first: the sign-in page of a stranger
            page.context.clear_cookies()
        page.goto(url)
        with page.expect_navigation() as answer:
            page.eval_on_selector(form, "f => f.submit()")
        response = answer.value
        assert response.status == status, (path, response.status, page.content()[:300])
        assert response.headers["content-type"].startswith("text/html"), path
        assert page.query_selector("main") is not None and not page.content().lstrip().startswith("{"), path
    sign_in(page, lab.url)
    page.goto(lab.url + "/ui/experiments")
    shown = page.locator("tr[data-experiment]").count()
    page.click("#filters button[type=submit]")
    page.wait_for_load_state()
    assert page.locator("tr[data-experiment]").count() == shown >= 1  # defaults: nothing filtered out
    for field, value in (("#filter-state", "queued"), ("#filter-map", "map1"), ("#filter-kind", "localization")):
        page.goto(lab.url + "/ui/experiments")
        page.select_option(field, value)
        with page.expect_navigation() as answer:
            page.click("#filters button[type=submit]")
        assert answer.value.status == 200, field
    page.goto(lab.url + "/ui/experiments")
    page.fill("#filter-q", "ui sweep")
    with page.expect_navigation() as answer:
        page.click("#filters button[type=submit]")
    assert answer.value.status == 200 and page.locator("tr[data-experiment]").count() >= 1
    response = page.goto(lab.url + "/ui/experiments?state=nonsense&map=&kind=&q=")
    assert response.status == 200 and "no state 'nonsense'" in page.inner_text("main")


WALK_SPEC = {"name": "walk-through", "preset": "smoke", "map": "map1", "channels": 4,
             "placement": {"kind": "learned"}, "training": {"iterations": 60}}


def test_a_walk_through_submits_from_the_pages_and_compares_a_sweep_as_a_band(lab, page):
    """As a new user: queue a 3-seed sweep from the New page, watch it finish, see its curves
    as one configuration's mean ± std band (on the experiment page and on compare, with a
    toggle to each run), filter the experiments with the form's defaults, and read a
    leaderboard whose row for it holds that one configuration."""
    import json  # noqa: PLC0415

    sign_in(page, lab.url)
    page.click("#nav-new")
    page.fill("#spec", json.dumps(WALK_SPEC))
    page.fill("#sweep", '{"seed": [0, 1, 2]}')
    with page.expect_navigation():
        page.click("#new-submit")
    experiment_id = int(page.url.rstrip("/").rsplit("/", 1)[1])
    runs = lab.wait_finished(experiment_id)
    assert [r["state"] for r in runs] == [FINISHED] * 3
    page.goto(f"{lab.url}/ui/experiments/{experiment_id}")
    page.wait_for_selector('#charts[data-loaded="1"]', state="attached")
    assert page.get_attribute("#charts", "data-view") == "bands"
    assert page.get_attribute("#chart-loss", "data-bands") == "1"
    for r in runs:
        page.check(f"#pick-{r['id']}")
    with page.expect_navigation():
        page.click("#compare-selected")
    page.wait_for_selector('#charts[data-loaded="1"]', state="attached")
    assert page.get_attribute("#charts", "data-view") == "bands"
    assert page.get_attribute("#chart-loss", "data-bands") == "1"
    assert "seed" in page.inner_text("#compare-differences")
    page.check("#each-run")
    assert page.get_attribute("#charts", "data-view") == "runs"
    assert page.get_attribute("#chart-loss", "data-bands") == "0"
    page.goto(lab.url + "/ui/experiments")
    with page.expect_navigation():
        page.click("#filters button[type=submit]")
    assert page.locator(f'tr[data-experiment="{experiment_id}"]').count() == 1
    page.goto(lab.url + "/ui/leaderboard")
    rows = [row for row in page.locator("#leaderboard tbody tr").all() if "training.iterations=60" in row.inner_text()]
    assert len(rows) == 1
    cells = rows[0].locator("td").all_inner_texts()
    assert cells[7:9] == ["3", "3"]  # runs and seeds: the one configuration's three seeds, nothing else
