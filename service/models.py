"""SQLAlchemy models. Invariants live in the database: unique keys, foreign keys and
check constraints on states and counters."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    CheckConstraint,
    DateTime,
    Enum,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from beaconlib import JobState

# a job's state: VARCHAR(20) holding the enum's value (not a native PostgreSQL enum, so the
# migrations' column is unchanged), read back as a JobState; ck_jobs_state below is what
# the database enforces
JOB_STATE = Enum(JobState, native_enum=False, create_constraint=False, length=20,
                 values_callable=lambda states: [s.value for s in states], validate_strings=True)


def sql_states(*states: JobState) -> str:
    """States as SQL string literals for the CHECK constraints: ``'queued', 'running'``."""
    return ", ".join(f"'{state}'" for state in states)


# ids are INTEGER keys: they fit a 32-bit signed integer on every database
MAX_ID = 2**31 - 1
# ids are never given twice: a saved link to run 68 never shows another run (PostgreSQL's
# sequences never reuse one; SQLite needs AUTOINCREMENT, migration 0008)
NEVER_REUSED = {"sqlite_autoincrement": True}


class Base(DeclarativeBase):
    pass


class MapRecord(Base):
    __tablename__ = "maps"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    width: Mapped[float] = mapped_column(Float)
    height: Mapped[float] = mapped_column(Float)
    walls: Mapped[list] = mapped_column(JSON)
    sites: Mapped[list] = mapped_column(JSON)
    site_grid: Mapped[list | None] = mapped_column(JSON, nullable=True)
    builtin: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    __table_args__ = (CheckConstraint("width > 0 AND height > 0", name="ck_maps_positive_size"), NEVER_REUSED)


class Experiment(Base):
    __tablename__ = "experiments"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    submitted: Mapped[dict] = mapped_column(JSON)  # body as submitted (spec, sweep, priority)
    spec: Mapped[dict] = mapped_column(JSON)  # normalised base spec
    sweep: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    priority: Mapped[int] = mapped_column(Integer, default=0)
    idempotency_key: Mapped[str | None] = mapped_column(String(200), unique=True, nullable=True)
    body_sha256: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    runs: Mapped[list[Run]] = relationship(back_populates="experiment", order_by="Run.id")
    __table_args__ = (NEVER_REUSED,)


class Run(Base):
    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    experiment_id: Mapped[int] = mapped_column(ForeignKey("experiments.id", ondelete="CASCADE"))
    map_id: Mapped[int] = mapped_column(ForeignKey("maps.id"))
    sweep_point: Mapped[dict] = mapped_column(JSON)
    spec: Mapped[dict] = mapped_column(JSON)
    kind: Mapped[str] = mapped_column(String(40))
    method: Mapped[str] = mapped_column(String(200))
    propagation: Mapped[str] = mapped_column(String(40))
    channels: Mapped[int] = mapped_column(Integer)
    # set at submit; nullable only as migration 0004 left them (a NOT NULL would copy the table)
    seed: Mapped[int | None] = mapped_column(Integer, nullable=True)
    training_preset: Mapped[str | None] = mapped_column(String(20), nullable=True)
    protocol: Mapped[str | None] = mapped_column(String(200), nullable=True)  # ExperimentSpec.evaluation_protocol
    # beaconlib.config_key of the spec: the leaderboard never averages two configurations (0009)
    config_key: Mapped[str | None] = mapped_column(String(32), nullable=True)
    rmse: Mapped[float | None] = mapped_column(Float, nullable=True)
    max_error: Mapped[float | None] = mapped_column(Float, nullable=True)
    num_beacons: Mapped[int | None] = mapped_column(Integer, nullable=True)
    metrics: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    placement: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    error_map: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    experiment: Mapped[Experiment] = relationship(back_populates="runs")
    job: Mapped[Job] = relationship(back_populates="run", uselist=False)
    __table_args__ = (
        CheckConstraint("channels >= 1", name="ck_runs_channels"),
        # listings ordered by a metric walk these in order (the id breaks ties), so a first
        # page reads 50 index entries, not every matching run
        Index("ix_runs_map_rmse", "map_id", "rmse", "id"),
        Index("ix_runs_rmse", "rmse", "id"),
        # an experiment's runs; with map and kind, whether one matches the experiments page's
        # filters, read in the index alone (migration 0007)
        Index("ix_runs_experiment", "experiment_id", "map_id", "kind", "id"),
        # every column the leaderboard reads, in its order (kind, group, seed): it groups off
        # the index alone; and each group's best run, in (rmse, id) order (migration 0007)
        Index("ix_runs_leaderboard", "kind", "map_id", "propagation", "channels", "training_preset", "protocol",
              "method", "config_key", "seed", "rmse", "num_beacons", "id"),
        Index("ix_runs_leaderboard_best", "kind", "map_id", "propagation", "channels", "training_preset", "protocol",
              "method", "config_key", "rmse", "id"),
        # the runs of a map or kind, for the experiments page's filters
        Index("ix_runs_map_kind_experiment", "map_id", "kind", "experiment_id"),
        Index("ix_runs_kind_experiment", "kind", "experiment_id"),
        Index("ix_runs_experiment_rmse", "experiment_id", "rmse"),  # an experiment's best RMSE (0009)
        NEVER_REUSED,
    )


class Job(Base):
    __tablename__ = "jobs"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), unique=True)
    state: Mapped[JobState] = mapped_column(JOB_STATE, default=JobState.QUEUED)
    priority: Mapped[int] = mapped_column(Integer, default=0)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    requires: Mapped[str | None] = mapped_column(String(40), nullable=True)  # e.g. "cuda"
    # "<experiment id>:<beaconlib.group_key(spec)>": the jobs of one sweep that can train as one
    # model (NULL: claimed alone)
    group_key: Mapped[str | None] = mapped_column(String(80), nullable=True)
    lease_owner: Mapped[str | None] = mapped_column(String(200), nullable=True)  # a label, not a proof
    # the proof: SHA-256 of the random lease token the claim handed out (new for each attempt)
    lease_token_sha256: Mapped[str | None] = mapped_column(String(64), nullable=True)
    lease_expires_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    started_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime(timezone=True), nullable=True)
    run: Mapped[Run] = relationship(back_populates="job")
    __table_args__ = (
        CheckConstraint(f"state IN ({sql_states(*JobState)})", name="ck_jobs_state"),
        CheckConstraint("attempts >= 0 AND max_attempts >= 1", name="ck_jobs_attempts"),
        CheckConstraint("progress >= 0 AND progress <= 1", name="ck_jobs_progress"),
        CheckConstraint(
            f"(state = {sql_states(JobState.RUNNING)}) = (lease_owner IS NOT NULL AND lease_expires_at IS NOT NULL)",
            name="ck_jobs_lease_iff_running",
        ),
        CheckConstraint(
            f"(state = {sql_states(JobState.RUNNING)}) = (lease_token_sha256 IS NOT NULL)",
            name="ck_jobs_token_iff_running",
        ),
        Index("ix_jobs_lease", "state", "lease_expires_at"),
        Index("ix_jobs_run_state", "run_id", "state"),  # covers the state filter of run listings
        Index("ix_jobs_state_run", "state", "run_id"),  # the runs in a state, from the index alone
        Index("ix_jobs_group", "group_key", "state", "priority", "id"),  # a group claim's second statement
        NEVER_REUSED,
    )


class MetricPoint(Base):
    __tablename__ = "metric_points"
    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"), primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(100))
    iteration: Mapped[int] = mapped_column(BigInteger)
    value: Mapped[float] = mapped_column(Float)
    __table_args__ = (UniqueConstraint("run_id", "name", "iteration", name="uq_metric_point"),)


class Artifact(Base):
    __tablename__ = "artifacts"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(200))
    size: Mapped[int] = mapped_column(BigInteger)
    sha256: Mapped[str] = mapped_column(String(64))
    content_type: Mapped[str] = mapped_column(String(100))
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    attempt: Mapped[int | None] = mapped_column(Integer, nullable=True)  # the job attempt that uploaded it
    # the digest of the lease token it was uploaded under (a released attempt's number is
    # reused by the next claim; its lease token never is)
    lease_sha256: Mapped[str | None] = mapped_column(String(64), nullable=True)
    __table_args__ = (
        UniqueConstraint("run_id", "name", name="uq_artifact_name"),
        CheckConstraint("size >= 0", name="ck_artifacts_size"),
        NEVER_REUSED,
    )



DATASET_FORMATS = ("csv", "tetam")  # what was uploaded; the stored files are the generic CSV pair either way


class DatasetRecord(Base):
    """A survey dataset: its summary, and the digests of its two files in the artifact store
    (``points.csv``, ``transmitters.csv``: the generic CSV pair, written by
    ``beaconlib.write_survey`` from the validated upload)."""

    __tablename__ = "datasets"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    format: Mapped[str] = mapped_column(String(20))
    transmitters: Mapped[int] = mapped_column(Integer)
    points: Mapped[int] = mapped_column(Integer)
    groups: Mapped[list] = mapped_column(JSON)
    dropped_readings: Mapped[int] = mapped_column(Integer)  # left out by a lenient reader (tetam)
    heard_fraction: Mapped[float] = mapped_column(Float)
    has_floors: Mapped[bool] = mapped_column(Boolean)
    # the measurement points' bounding box
    x_min: Mapped[float] = mapped_column(Float)
    y_min: Mapped[float] = mapped_column(Float)
    x_max: Mapped[float] = mapped_column(Float)
    y_max: Mapped[float] = mapped_column(Float)
    points_sha256: Mapped[str] = mapped_column(String(64))
    points_size: Mapped[int] = mapped_column(BigInteger)
    transmitters_sha256: Mapped[str] = mapped_column(String(64))
    transmitters_size: Mapped[int] = mapped_column(BigInteger)
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    __table_args__ = (
        CheckConstraint(f"format IN ({', '.join(repr(f) for f in DATASET_FORMATS)})", name="ck_datasets_format"),
        CheckConstraint("transmitters >= 1 AND points >= 1 AND dropped_readings >= 0", name="ck_datasets_counts"),
        CheckConstraint("heard_fraction >= 0 AND heard_fraction <= 1", name="ck_datasets_heard_fraction"),
        CheckConstraint("x_min <= x_max AND y_min <= y_max", name="ck_datasets_bounding_box"),
        CheckConstraint("points_size >= 0 AND transmitters_size >= 0", name="ck_datasets_sizes"),
        CheckConstraint("length(points_sha256) = 64 AND length(transmitters_sha256) = 64", name="ck_datasets_digests"),
        NEVER_REUSED,
    )

class WebSession(Base):
    """A signed-in browser (``service.pages.session``): the cookie holds a random id, this row
    its SHA-256; the session reads with the scopes its token has now (a token taken out of
    the service's settings ends every session it began)."""

    __tablename__ = "web_sessions"
    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    id_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    token_sha256: Mapped[str] = mapped_column(String(64), index=False)
    csrf: Mapped[str] = mapped_column(String(64))  # this session's form token, new at each sign-in
    created_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    last_seen_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    expires_at: Mapped[datetime] = mapped_column(DateTime(timezone=True))
    __table_args__ = (Index("ix_web_sessions_token", "token_sha256"), Index("ix_web_sessions_expires", "expires_at"))


class Counter(Base):
    """A named count bumped in the transaction that changes what it counts: ``results`` (a
    job succeeded, a run or an experiment deleted) versions the caches of what results show."""

    __tablename__ = "counters"
    name: Mapped[str] = mapped_column(String(40), primary_key=True)
    value: Mapped[int] = mapped_column(BigInteger)


# A claim takes the first queued job by (priority DESC, id): the index holds that order, so
# the claim reads one entry instead of sorting every queued job (benchmarks/queue_claims.py).
Index("ix_jobs_claim", Job.state, Job.priority.desc(), Job.id)
