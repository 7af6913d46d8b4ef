"""Maps data access (service.queries.maps) on both databases: a name is created once, a
reference resolves by name or by an id in ASCII digits (anything else that looks like a
number finds nothing, without a crash), a map is deleted only when no run uses it and it is
not built in, and the listing's counts are the stored map's."""

from __future__ import annotations

import pytest

from beaconlib import BUILTIN_MAPS, from_dict
from service import queries, submission
from service.db import Database
from service.errors import Conflict, NotFound
from service.models import MAX_ID, MapRecord, Run
from service.queries.maps import MapRow


def plan(name: str = "lab", walls=((0, 0.5, 1.5, 0.5),), nx: int = 4, ny: int = 2):
    return from_dict({"name": name, "width": 2.0, "height": 1.0, "walls": [list(w) for w in walls],
                      "sites": {"nx": nx, "ny": ny}})


def create(db: Database, **kwargs) -> int:
    with db.session() as session:
        return queries.maps.create(session, plan=plan(**kwargs)).id


def test_create_stores_the_plan_and_a_second_map_of_the_same_name_is_a_conflict(db):
    map_id = create(db, walls=((0, 0.5, 1.5, 0.5), (1.0, 0.0, 1.0, 0.4)), nx=3, ny=2)
    with db.session() as session:
        record = queries.maps.get(session, map_id=map_id)
        assert (record.name, record.width, record.height, record.builtin) == ("lab", 2.0, 1.0, False)
        assert record.walls == [[0, 0.5, 1.5, 0.5], [1.0, 0.0, 1.0, 0.4]]
        assert len(record.sites) == 6 and record.site_grid == [3, 2]
        assert record.created_at is not None
    with db.session() as session, pytest.raises(Conflict, match="lab"):
        queries.maps.create(session, plan=plan(walls=()))  # other walls, the same name
    with db.session() as session:
        assert queries.maps.names(session).count("lab") == 1
        assert len(queries.maps.get(session, map_id=map_id).walls) == 2  # the first one is unchanged


def test_resolve_by_name_and_by_id_in_ascii_digits(db):
    map_id = create(db)
    with db.session() as session:
        assert queries.maps.resolve(session, ref="lab").id == map_id
        assert queries.maps.resolve(session, ref=str(map_id)).name == "lab"
        builtin = queries.maps.resolve(session, ref="map1")
        assert builtin.builtin and queries.maps.resolve(session, ref=str(builtin.id)).name == "map1"


NO_MAP = [
    "²",  # str.isdigit() is True, int() refuses it
    "\uff11",  # a fullwidth 1: int() would read it as 1
    "9" * 5000,  # past int()'s digit limit (a ValueError, not a NotFound)
    str(MAX_ID + 1),  # digits, past any id
    "12345678901",  # 11 digits
    "0",
    "nowhere",
    "",
]


def test_a_reference_to_no_map_is_not_found(db):
    create(db)
    with db.session() as session:
        for ref in NO_MAP:
            with pytest.raises(NotFound):
                queries.maps.resolve(session, ref=ref)


def test_get_and_exists(db):
    map_id = create(db)
    with db.session() as session:
        assert queries.maps.get(session, map_id=map_id).name == "lab"
        assert queries.maps.exists(session, map_id=map_id)
        assert not queries.maps.exists(session, map_id=map_id + 1000)
        with pytest.raises(NotFound):
            queries.maps.get(session, map_id=map_id + 1000)


def test_names_are_in_order_and_limited(db):
    for name in ("zeta", "alpha", "mid"):
        create(db, name=name)
    with db.session() as session:
        everything = queries.maps.names(session)
        assert everything == sorted(["zeta", "alpha", "mid", *BUILTIN_MAPS])
        assert queries.maps.names(session, limit=2) == everything[:2]


def test_an_unused_map_is_deleted_by_name_or_id(db):
    first, second = create(db, name="one"), create(db, name="two")
    with db.session() as session:
        queries.maps.delete(session, ref="one")
        queries.maps.delete(session, ref=str(second))
    with db.session() as session:
        assert not queries.maps.exists(session, map_id=first) and not queries.maps.exists(session, map_id=second)
        with pytest.raises(NotFound):
            queries.maps.delete(session, ref="one")


def test_a_builtin_map_is_never_deleted(db):
    for name in BUILTIN_MAPS:
        with db.session() as session, pytest.raises(Conflict, match="built-in"):
            queries.maps.delete(session, ref=name)
    with db.session() as session:
        assert [queries.maps.resolve(session, ref=name).builtin for name in BUILTIN_MAPS] == [True] * 3


def test_a_map_used_by_a_run_is_not_deleted(db):
    map_id = create(db)
    with db.session() as session:
        experiment, _ = submission.submit_experiment(session, body={"spec": {"preset": "smoke", "map": "lab"}},
                                                     idempotency_key=None, max_attempts=3)
        assert [run.map_id for run in experiment.runs] == [map_id]
    with db.session() as session, pytest.raises(Conflict, match="used by runs"):
        queries.maps.delete(session, ref="lab")
    with db.session() as session:
        assert queries.maps.exists(session, map_id=map_id)
        session.query(Run).filter_by(map_id=map_id).delete()  # once its runs are gone, it may go
    with db.session() as session:
        queries.maps.delete(session, ref="lab")
    with db.session() as session:
        assert not queries.maps.exists(session, map_id=map_id)


def test_page_counts_walls_and_sites_as_the_stored_map_does(db):
    create(db, name="empty", walls=(), nx=1, ny=1)
    create(db, name="three", walls=((0, 0, 1, 0), (0, 0.5, 1, 0.5), (1.5, 0, 1.5, 1)), nx=5, ny=3)
    with db.session() as session:
        rows, total = queries.maps.page(session, limit=100, offset=0)
        records = session.query(MapRecord).order_by(MapRecord.id).all()
        assert total == len(records) == len(BUILTIN_MAPS) + 2
        assert rows == [MapRow.of(record) for record in records]  # ids, names, sizes, counts, dates
        by_name = {row.name: row for row in rows}
        assert (by_name["empty"].walls, by_name["empty"].sites) == (0, 1)
        assert (by_name["three"].walls, by_name["three"].sites) == (3, 15)
        assert all(row.walls > 0 and row.sites > 0 for row in rows if row.builtin)


def test_page_pages_by_id_with_the_total_on_every_page(db):
    for name in ("a", "b", "c"):
        create(db, name=name)
    with db.session() as session:
        everything, total = queries.maps.page(session, limit=100, offset=0)
        ids = [row.id for row in everything]
        assert ids == sorted(ids) and total == len(ids) == len(BUILTIN_MAPS) + 3
        pages = [queries.maps.page(session, limit=2, offset=offset) for offset in range(0, total + 2, 2)]
        assert [row for rows, _ in pages for row in rows] == everything
        assert {t for _, t in pages} == {total}
        assert pages[-1][0] == []  # past the last map: no rows, the same total
