"""The review database (impress.analysis.reviewdb) on SQLite and on a real PostgreSQL server (a throwaway
one on 127.0.0.1, conftest.postgres): one schema, versioned and migrated, one code path; writes from
many threads and two connections at once all land; bad writes are refused whole."""

from __future__ import annotations

import threading

import pytest
from impress.analysis.reviewdb import LATEST, MIGRATIONS, ConflictError, ReviewDB, ReviewError, parse_target
from impress.analysis.reviewdb.schema import version
from impress.errors import InputError

SHA = "a" * 64


@pytest.fixture(params=["sqlite", "postgresql"])
def target(request, tmp_path):
    if request.param == "sqlite":
        return parse_target(tmp_path / "review.sqlite")
    return parse_target(request.getfixturevalue("postgres_url"))


def test_the_schema_is_made_once_and_reopening_changes_nothing(target):
    with ReviewDB(target) as db:
        assert db.migrated_from == 0
        db.add_note("walker", "sad_p100", SHA, "ana", "heavier", frame=12)
        with db.pool.connection() as c:
            assert version(c) == LATEST
            assert c.has_table("notes") and c.has_table("ratings") and c.has_table("statuses")
    with ReviewDB(target) as db:
        assert db.migrated_from == LATEST
        (note,) = db.notes("walker")
        assert (note["author"], note["body"], note["frame"], note["variant"]) == ("ana", "heavier", 12, "sad_p100")


def test_an_older_database_is_migrated_keeping_its_rows_and_a_newer_one_is_refused(target):
    v2 = (LATEST + 1, "test: a table of reviewers", ("CREATE TABLE reviewers (name TEXT PRIMARY KEY)",
                                                      "INSERT INTO reviewers (name) VALUES ('ana')"))
    with ReviewDB(target) as db:  # the schema as this impress makes it
        db.set_ratings("walker", "sad_p100", SHA, "ana", {"brightness": 2})
    with ReviewDB(target, migrations=(*MIGRATIONS, v2)) as db:  # a later impress opens it
        assert db.migrated_from == LATEST
        assert db.ratings("walker")[0]["value"] == 2
        with db.pool.connection() as c, c.transaction(write=False):
            assert c.execute("SELECT name FROM reviewers") == [("ana",)]
            assert [r[0] for r in c.execute("SELECT version FROM review_schema ORDER BY version")] == \
                list(range(1, LATEST + 2))
    with pytest.raises(InputError, match=f"schema version {LATEST + 1}, newer than this impress knows"):
        ReviewDB(target)  # and this one, older, will not write to it


def test_a_version_1_database_gains_blind_codes_keeping_its_rows(target):
    with ReviewDB(target, migrations=MIGRATIONS[:1]) as db:
        db.set_ratings("walker", "sad_p100", SHA, "ana", {"brightness": 2})
    with ReviewDB(target) as db:
        assert db.migrated_from == 1 and db.ratings("walker")[0]["value"] == 2
        names = [f"v{k}" for k in range(12)]
        codes = db.blind_codes("walker", names[:10])
        assert sorted(codes.values()) == [f"S{k:02d}" for k in range(1, 11)] and list(codes) == names[:10]
        more = db.blind_codes("walker", names)  # a variant added later gets the next code; the others keep theirs
        assert {n: more[n] for n in names[:10]} == codes and sorted(more[n] for n in names[10:]) == ["S11", "S12"]
        assert db.blind_codes("other", ["v0"]) == {"v0": "S01"}  # per library


def test_writers_in_many_threads_and_two_connections_lose_nothing(target):
    """Two ReviewDBs (two servers on one database) with four threads each, all writing at once."""
    dbs = [ReviewDB(target, pool_size=4), ReviewDB(target, pool_size=4)]
    errors: list[BaseException] = []
    start = threading.Barrier(8)

    def work(db: ReviewDB, who: str) -> None:
        try:
            start.wait()
            for k in range(15):
                db.add_note("walker", "sad_p100", SHA, who, f"note {k} of {who}")
                db.set_ratings("walker", "sad_p100", SHA, who, {"brightness": 1 + k % 7, "weight": 7 - k % 7})
                db.set_status("walker", "sad_p100", SHA, who, ("approved", "rejected")[k % 2])
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(dbs[i % 2], f"r{i}")) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    try:
        assert errors == []
        notes = dbs[0].notes("walker", "sad_p100")
        assert len(notes) == 8 * 15 and len({n["id"] for n in notes}) == 120
        assert {n["body"] for n in notes} == {f"note {k} of r{i}" for i in range(8) for k in range(15)}
        assert len(dbs[1].statuses("walker")) == 120
        final = {(r["rater"], r["scale"]): r["value"] for r in dbs[1].ratings("walker")}
        assert final == {(f"r{i}", s): v for i in range(8) for s, v in (("brightness", 1), ("weight", 7))}  # k = 14
        assert dbs[0].rating_summary("walker")["sad_p100"]["brightness"] == {"mean": 1.0, "sd": 0.0, "n": 8}
    finally:
        for db in dbs:
            db.close()


def test_bad_writes_are_refused_whole(target):
    with ReviewDB(target) as db:
        bad = [
            (lambda: db.set_ratings("walker", "v", SHA, "ana", {"brightness": 3, "weight": 8}), "weight = 8"),
            (lambda: db.set_ratings("walker", "v", SHA, "ana", {"brightness": 3, "gloom": 2}), "no impression scale"),
            (lambda: db.set_ratings("walker", "v", SHA, "ana", {"brightness": True}), "whole number from 1 to 7"),
            (lambda: db.set_ratings("walker", "v", SHA, "ana", {}), "ratings must be"),
            (lambda: db.set_ratings("walker", "v", SHA, " ", {"brightness": 3}), "rater must be"),
            (lambda: db.add_note("walker", "v", SHA, "ana", "   "), "non-empty"),
            (lambda: db.add_note("walker", "v", SHA, "a\x07b", "hi"), "control characters"),
            (lambda: db.add_note("walker", "v", SHA, "ana", "hi", frame=-1), "frame must be"),
            (lambda: db.add_note("walker", "v", SHA, "ana", "hi", id="x/../y"), "id must be"),
            (lambda: db.set_status("walker", "v", SHA, "ana", "maybe"), "status must be one of"),
        ]
        for call, message in bad:
            with pytest.raises(ReviewError, match=message):
                call()
        with pytest.raises(ReviewError, match="at most 4000 characters") as big:
            db.add_note("walker", "v", SHA, "ana", "x" * 4001)
        assert big.value.too_large
        assert db.ratings("walker") == [] and db.notes("walker") == [] and db.statuses("walker") == []
        # the same id twice: the same note once; another note under that id: a conflict
        first = db.add_note("walker", "v", SHA, "ana", "once", id="note-0001")
        assert db.add_note("walker", "v", SHA, "ana", "once", id="note-0001") == first
        with pytest.raises(ConflictError):
            db.add_note("walker", "v", SHA, "ana", "other", id="note-0001")
        assert [n["body"] for n in db.notes("walker")] == ["once"]
        # withdrawing a rating
        db.set_ratings("walker", "v", SHA, "ana", {"brightness": 3, "weight": 5})
        assert db.set_ratings("walker", "v", SHA, "ana", {"weight": None}) == {"brightness": 3}


def test_ratings_of_an_earlier_build_of_a_variant_are_left_out_of_the_summary(target):
    with ReviewDB(target) as db:
        db.set_ratings("walker", "sad_p100", "old" * 16, "ana", {"weight": 7})
        db.set_ratings("walker", "sad_p100", SHA, "ben", {"weight": 5})
        db.set_ratings("walker", "sad_p100", SHA, "cy", {"weight": 6})
        assert db.rating_summary("walker")["sad_p100"]["weight"]["n"] == 3
        now = db.rating_summary("walker", {"sad_p100": SHA})["sad_p100"]["weight"]
        assert now["n"] == 2 and now["mean"] == 5.5 and now["sd"] == pytest.approx(0.5**0.5)


def test_database_targets(tmp_path):
    assert parse_target(None, tmp_path) == parse_target(tmp_path / "review.sqlite")
    assert parse_target("sqlite:///tmp/x.sqlite").location == "/tmp/x.sqlite"
    pg = parse_target("postgresql://ana:secret@db.studio:5433/dailies")
    assert pg.kind == "postgresql" and pg.display == "postgresql://ana:***@db.studio:5433/dailies"
    with pytest.raises(InputError, match="give a file path, sqlite:///PATH or postgresql://"):
        parse_target("mysql://db/x")
    with pytest.raises(InputError, match="no such folder"):
        ReviewDB(parse_target(tmp_path / "missing" / "r.sqlite"))
