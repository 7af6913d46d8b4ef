"""Render a run's error map with walls and beacons to PNG: render_error_map.py RESULT.json OUT.png"""

import json
import sys
from pathlib import Path

from beaconlib.sim.maps import load_map
from service.render import error_map_png

result = json.loads(Path(sys.argv[1]).read_text())
plan = load_map(result["spec"]["map"])
png = error_map_png(result["error_map"], plan.width, plan.height, plan.walls.tolist(), result["placement"])
Path(sys.argv[2]).write_bytes(png)
print(f"wrote {sys.argv[2]}")
