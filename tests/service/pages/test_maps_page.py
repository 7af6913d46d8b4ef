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
