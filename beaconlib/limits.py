"""What one input file may make a reader do: the cost model of every reader, counted from
the data before (or while, for streams) the work that costs is done, each count with a bound
here. A reader that finds a count past its bound raises ``LimitExceeded`` naming the bound.

The defaults (the service's) keep the worst input each reader accepts under about 5 s and
200 MB on a 2-core machine (``benchmarks/upload_cost.py`` measures them, docs/benchmarks.md has the
figures); the service takes them from its settings (``BEACON_LIMITS__<NAME>``), so an
operator who must accept larger files raises one there. The costs are linear in each count
(sets, not lists; windows by their distinct slots, not by the time span). A reader called
without limits (a local run) is bounded by ``LOCAL_LIMITS``: only the plan's ceilings."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

# the ceilings a plan itself has (beaconlib.sim.maps): a limit may only be lower
MAX_WALLS = 10_000
MAX_CELLS = 4_000_000


class ReadLimits(BaseModel):
    """Bounds on one input's cost, per reader (see the module)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    walls: int = Field(MAX_WALLS, ge=1, le=MAX_WALLS, description="walls of one map (every format)")
    # SVG (svgelements): ~70 us an element, ~40 us a path vertex
    svg_elements: int = Field(5_000, ge=1, description="SVG elements, every <use> expanded")
    svg_depth: int = Field(64, ge=1, le=500, description="SVG nesting depth, <use> expansions included")
    svg_vertices: int = Field(30_000, ge=1, description="SVG path / polyline points, every <use> expanded")
    # DXF (ezdxf): ~100 us an entity or a polyline vertex
    dxf_entities: int = Field(30_000, ge=1, description="DXF entities (every '0' group), all sections")
    dxf_vertices: int = Field(30_000, ge=1, description="DXF points (every '10' group): line ends, vertices")
    grid_cells: int = Field(1_000_000, ge=1, le=MAX_CELLS, description="cells of an occupancy grid or PNG mask")
    # surveys (CSV pair, tetam archive)
    survey_points: int = Field(100_000, ge=1, description="measurement points (rows, or tetam windows)")
    survey_transmitters: int = Field(2_000, ge=1, description="transmitters (or tetam receivers)")
    survey_cells: int = Field(1_000_000, ge=1, description="points x columns (transmitters, or the CSV's columns)")
    survey_columns: int = Field(2_100, ge=1, description="columns of a survey CSV")
    survey_line_chars: int = Field(1_000_000, ge=1, description="characters of one line of a survey CSV")
    survey_bytes: int = Field(64 * 1024 * 1024, ge=1, description="bytes of one survey CSV, or of one archive")
    archive_members: int = Field(5_000, ge=1, description="files and folders of an archive")
    archive_bytes: int = Field(256 * 1024 * 1024, ge=1, description="an archive's files, unpacked, together")
    tetam_readings: int = Field(500_000, ge=1, description="readings (lines) of a tetam archive's files")
    tetam_span_seconds: float = Field(30 * 86_400.0, gt=0, description=(
        "time from a point's (or a track's) first reading to its last"))


DEFAULT_LIMITS = ReadLimits()
# what a reader is bounded by when no limits are given (a local run reading the user's own
# files, the published tetam set among them): the plan's own ceilings and a nesting depth the
# parsers survive, nothing else; the service passes its settings' limits (the defaults above)
_NO_BOUND = 10**15
LOCAL_LIMITS = ReadLimits(
    walls=MAX_WALLS, grid_cells=MAX_CELLS, svg_depth=500, svg_elements=_NO_BOUND, svg_vertices=_NO_BOUND,
    dxf_entities=_NO_BOUND, dxf_vertices=_NO_BOUND, survey_points=_NO_BOUND, survey_transmitters=_NO_BOUND,
    survey_cells=_NO_BOUND, survey_columns=_NO_BOUND, survey_line_chars=_NO_BOUND, survey_bytes=_NO_BOUND,
    archive_members=_NO_BOUND, archive_bytes=_NO_BOUND, tetam_readings=_NO_BOUND, tetam_span_seconds=float(_NO_BOUND))
