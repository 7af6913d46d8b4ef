"""The maps page lists maps by their counts and a picture drawn apart (``plan.png``, one per
map, cached), so its size does not grow with the walls: 25 maps of 10,000 walls each once
made 20 MB of HTML."""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from service.render import THUMBNAIL_PIXELS
from tests.service.conftest import make_client
from tests.service.helpers import SUBMIT, sign_in_form


def _walls(seed: int, count: int) -> list[list[float]]:
    rng = np.random.default_rng(seed)
    box = np.array([20.0, 10.0])
    start = rng.uniform(0, 1, (count, 2)) * box
    end = np.clip(start + rng.uniform(-0.3, 0.3, (count, 2)), 0, box)
    return np.hstack([start, end]).round(4).tolist()


def test_a_page_of_maps_with_many_walls_stays_small_and_each_plan_is_a_picture(migrated_url, tmp_path):
    with make_client(migrated_url, tmp_path) as client:
        maps = {}
        for i in range(3):
            body = {"name": f"dense-{i}", "width": 20.0, "height": 10.0 + i, "walls": _walls(i, 10_000),
                    "sites": [[1.0, 1.0], [2.0, 2.0]]}
            made = client.post("/api/v1/maps", json=body, headers=SUBMIT)
            assert made.status_code == 201, made.text
            maps[body["name"]] = made.json()["id"]
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        page = client.get("/ui/maps")
        assert page.status_code == 200 and len(page.content) < 40_000  # 30,000 walls: 3 MB inline
        assert "10000 walls" in page.text.replace(",", "")
        for i in range(3):
            ident = maps[f"dense-{i}"]
            assert f'src="/ui/maps/{ident}/plan.png"' in page.text
            picture = client.get(f"/ui/maps/{ident}/plan.png")
            assert picture.status_code == 200 and picture.headers["content-type"] == "image/png"
            image = Image.open(io.BytesIO(picture.content))
            assert max(image.size) <= THUMBNAIL_PIXELS + 2
            ink = np.asarray(image.convert("L")) < 128
            assert ink.mean() > 0.05  # the walls are drawn
        assert client.get("/ui/maps/999999/plan.png").status_code == 404
        assert client.get(f"/ui/maps/{maps['dense-0']}/plan.png?size=huge").status_code == 422  # two sizes only
        large = Image.open(io.BytesIO(client.get(f"/ui/maps/{maps['dense-0']}/plan.png?size=large").content))
        assert max(large.size) == 802
        # a run on a map of 10,000 walls: its page draws the plan as that picture, not 10,000 lines
        from tests.service.helpers import submit  # noqa: PLC0415

        run_id = submit(client, {"spec": {"preset": "smoke", "name": "t", "map": "dense-1", "channels": 2,
                                          "placement": {"kind": "fixed", "layout": "grid", "count": 4}}}
                        ).json()["runs"][0]["id"]
        run_page = client.get(f"/ui/runs/{run_id}")
        assert run_page.status_code == 200 and len(run_page.content) < 100_000
        assert f'href="/ui/maps/{maps["dense-1"]}/plan.png?size=large"' in run_page.text
        # a deleted map's picture is gone at once (the cache is never asked first)
        assert client.delete(f"/api/v1/maps/{maps['dense-2']}", headers=SUBMIT).status_code == 204
        assert client.get(f"/ui/maps/{maps['dense-2']}/plan.png").status_code == 404


def test_the_upload_form_reads_the_format_from_the_files_name_and_refuses_a_picture(migrated_url, tmp_path):
    """The form's default format is the file's ending's (as the CLI's); the examples' SVG,
    DXF and PNG plans load; an error map's PNG is refused as a picture, not stored."""
    import re
    from pathlib import Path

    from service.render import error_map_png

    plans = Path(__file__).resolve().parents[3] / "examples" / "plans"
    grid = np.linspace(0, 1, 20)
    picture = error_map_png({"x": grid.tolist(), "y": grid.tolist(), "values": (np.add.outer(grid, grid) / 2).tolist(),
                             "metric": "rmse"}, 1.0, 1.0, [[0, 0, 1, 0]], {"channels": 1, "beacons": []})
    with make_client(migrated_url, tmp_path) as client:
        assert sign_in_form(client, follow_redirects=False).status_code == 303
        token = re.search(r'name="csrf" value="([0-9a-f]+)"', client.get("/ui/maps").text).group(1)

        def upload(name, filename, data, **form):
            return client.post("/ui/maps", data={"csrf": token, "name": name, **form},
                               files={"file": (filename, data, "application/octet-stream")})

        assert upload("office-svg", "office.svg", (plans / "office.svg").read_bytes()).status_code == 201
        assert upload("office-png", "office.png", (plans / "office.png").read_bytes(), scale="0.1").status_code == 201
        assert upload("office-dxf", "office.dxf", (plans / "office.dxf").read_bytes()).status_code == 201
        unknown = upload("what", "plan.xyz", b"1 1\n")
        assert unknown.status_code == 422 and 'id="error-format"' in unknown.text and "plan.xyz" in unknown.text
        refused = upload("error-map", "error-map.png", picture, scale="0.01")
        assert refused.status_code == 422 and "looks like a picture" in refused.text
        names = [m["name"] for m in client.get("/api/v1/maps?limit=500", headers=SUBMIT).json()["items"]]
        assert {"office-svg", "office-png", "office-dxf"} <= set(names) and "error-map" not in names
