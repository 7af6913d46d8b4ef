"""Render a run's error map to PNG, as ``GET /api/v1/runs/{id}/error-map?format=png`` draws it
(walls, beacons, colour bar, channel legend, scale bar): render_error_map.py RESULT.json OUT.png

docs/error_map_learned_map1.png: this script on the file ``benchmarks/reproduce.py`` writes for
learned/learned on map1 at seed 2 (``runs/reproduce/map1-learned_learned-seed2.json``: the
quick preset, 40,000 iterations); ``python -m worker run SPEC --out OUT`` gives OUT/result.json,
which it reads the same way."""

import json
import sys
from pathlib import Path

from beaconlib import load_map
from service.render import error_map_png

result = json.loads(Path(sys.argv[1]).read_text())
plan = load_map(result["spec"]["map"])
png = error_map_png(result["error_map"], plan.width, plan.height, plan.walls.tolist(), result["placement"])
Path(sys.argv[2]).write_bytes(png)
print(f"wrote {sys.argv[2]}")
