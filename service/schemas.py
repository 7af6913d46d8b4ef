"""Typed request and response bodies of the REST API."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Generic, Self, TypeVar

from pydantic import BaseModel, ConfigDict, Field, StrictFloat, StrictInt

from beaconlib import JobState


class _Body(BaseModel):
    # no NaN or Infinity, not even as the strings "NaN" or "1e400" (lax floats take those)
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


# a map's name: not all digits, which would read as an id in /maps/{name or id} and spec.map
# (a letter first, or digits and then at least one non-digit)
MAP_NAME_PATTERN = r"^(?:[A-Za-z][A-Za-z0-9._-]*|[0-9][A-Za-z0-9._-]*[A-Za-z._-][A-Za-z0-9._-]*)$"


class MapIn(_Body):
    # strict numbers: ``true`` is no coordinate and "3" no count (lax pydantic would store 1.0, 3)
    name: Annotated[str, Field(min_length=1, max_length=200, pattern=MAP_NAME_PATTERN)]
    width: StrictFloat
    height: StrictFloat
    walls: list[list[StrictFloat]]
    sites: dict[str, StrictInt] | list[list[StrictFloat]]


class MapSummary(BaseModel):
    id: int
    name: str
    width: float
    height: float
    num_walls: int
    num_sites: int
    builtin: bool
    created_at: datetime


class MapOut(MapSummary):
    walls: list[list[float]]
    sites: list[list[float]]


class ExperimentIn(_Body):
    spec: dict[str, Any]
    sweep: dict[str, Annotated[list[Any], Field(min_length=1, max_length=1000)]] | None = None
    priority: Annotated[int, Field(ge=-1000, le=1000)] = 0


class RunSummary(BaseModel):
    id: int
    experiment_id: int
    map: str
    kind: str
    method: str
    propagation: str
    channels: int
    state: JobState
    attempts: int
    progress: float
    rmse: float | None
    max_error: float | None
    num_beacons: int | None
    sweep_point: dict[str, Any]
    created_at: datetime


class RunOut(RunSummary):
    spec: dict[str, Any]
    metrics: dict[str, Any] | None
    worker: str | None
    error: str | None
    cancel_requested: bool
    started_at: datetime | None
    finished_at: datetime | None
    lease_expires_at: datetime | None


class ExperimentOut(BaseModel):
    id: int
    name: str
    priority: int
    spec: dict[str, Any]
    sweep: dict[str, Any] | None
    created_at: datetime
    runs: list[RunSummary]


class ExperimentSummary(BaseModel):
    id: int
    name: str
    priority: int
    created_at: datetime
    runs: int  # how many


Item = TypeVar("Item", bound=BaseModel)


class Page(BaseModel, Generic[Item]):
    """One page of a listing: ``Page[RunSummary]``."""

    items: list[Item]
    total: int
    offset: int
    limit: int
    next_offset: int | None  # the next page's offset; None on the last page

    @classmethod
    def of(cls, items: list[Item], *, total: int, offset: int, limit: int) -> Self:
        return cls(items=items, total=total, offset=offset, limit=limit,
                   next_offset=offset + limit if offset + limit < total else None)


# the worker protocol's bodies are beaconlib's (beaconlib.protocol): one model for both ends


class ArtifactOut(BaseModel):
    name: str
    size: int
    sha256: str
    content_type: str
    created_at: datetime
    attempt: int | None = None  # the job attempt that uploaded it


class LeaderboardRow(BaseModel):
    """One method under one set-up: its runs over seeds, and its best single run."""

    map: str
    propagation: str
    channels: int
    training_preset: str
    protocol: str = Field(description="the evaluation protocol (ExperimentSpec.evaluation_protocol)")
    method: str
    runs: int
    seeds: int = Field(description="distinct seeds among the runs")
    rmse_mean: float
    rmse_std: float | None = Field(description="sample standard deviation over the runs (null for one run)")
    num_beacons_mean: float | None
    best_run_id: int
    best_rmse: float
    best_max_error: float | None
    best_num_beacons: int | None
    config_key: str = Field(description="the row's one configuration (beaconlib.config_key: the whole spec but "
                            "the seed); runs of different configurations are never one row")
    settings: dict[str, Any] = Field(description="the configuration's settings that differ from its preset's "
                                     "defaults, beyond the row's columns (dotted names)")
    chance_rmse: float | None = Field(None, description="always answering the centre of the evaluated area "
                                      "(the best run's chance_rmse): how far the row is from chance")


class DatasetFile(BaseModel):
    name: str = Field(description="points or transmitters: GET /datasets/{ref}/files/{name}")
    sha256: str
    size: int


class DatasetSummary(BaseModel):
    """A survey dataset as stored: the generic CSV pair, whatever format was uploaded."""

    id: int
    name: str
    format: str = Field(description="what was uploaded: csv (the generic pair) or tetam (an archive)")
    transmitters: int
    points: int
    num_groups: int
    dropped_readings: int = Field(description="readings the reader left out (tetam: RSSI outside [-130, 0] dBm)")
    heard_fraction: float = Field(description="the share of (point, transmitter) pairs with a reading")
    has_floors: bool
    bounding_box: list[float] = Field(description="[x_min, y_min, x_max, y_max] of the measurement points")
    created_at: datetime


class DatasetOut(DatasetSummary):
    groups: list[str]
    files: list[DatasetFile]
