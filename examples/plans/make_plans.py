"""Write the example floor plans in the formats a planner brings: one generated office floor
(``beaconlib.sim.plans.office_plan(3)``, seeded; 32.7 m x 21.9 m) as an SVG drawing in
millimetres, a DXF in metres and a PNG mask at 10 pixels a metre. Run it again to remake
them: ``python examples/plans/make_plans.py``."""

from __future__ import annotations

from pathlib import Path

import ezdxf
import numpy as np
from PIL import Image, ImageDraw

from beaconlib.sim.plans import office_plan

HERE = Path(__file__).resolve().parent
METRES = 40.0  # the generated plan is 0.82 map units wide: 40 m a unit
PIXELS_PER_METRE = 10


def main() -> None:
    plan = office_plan(3)
    walls = np.asarray(plan.walls, dtype=float) * METRES
    width, height = plan.width * METRES, plan.height * METRES
    # SVG: millimetres, y down (the reader flips it); the default scale 1/1000 gives metres
    lines = "\n".join(f'  <line x1="{x1 * 1000:.0f}" y1="{(height - y1) * 1000:.0f}" x2="{x2 * 1000:.0f}" '
                      f'y2="{(height - y2) * 1000:.0f}" stroke="black" stroke-width="150"/>'
                      for x1, y1, x2, y2 in walls)
    (HERE / "office.svg").write_text(
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width * 1000:.0f}" height="{height * 1000:.0f}" '
        f'viewBox="0 0 {width * 1000:.0f} {height * 1000:.0f}">\n{lines}\n</svg>\n')
    # DXF: metres, the walls on layer WALLS
    doc = ezdxf.new()
    doc.layers.add("WALLS")
    space = doc.modelspace()
    for x1, y1, x2, y2 in walls:
        space.add_line((x1, y1), (x2, y2), dxfattribs={"layer": "WALLS"})
    doc.saveas(HERE / "office.dxf")
    # PNG: walls dark on white, 10 pixels a metre (scale 0.1 metres a pixel), top row y = height
    size = (round(width * PIXELS_PER_METRE) + 1, round(height * PIXELS_PER_METRE) + 1)
    image = Image.new("L", size, 255)
    draw = ImageDraw.Draw(image)
    for x1, y1, x2, y2 in walls:
        draw.line([(x1 * PIXELS_PER_METRE, (height - y1) * PIXELS_PER_METRE),
                   (x2 * PIXELS_PER_METRE, (height - y2) * PIXELS_PER_METRE)], fill=0, width=2)
    image.save(HERE / "office.png", optimize=True)


if __name__ == "__main__":
    main()
