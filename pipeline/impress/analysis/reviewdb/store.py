"""ReviewDB: notes, approval statuses and impression ratings of a library's variants, in SQLite or
PostgreSQL (impress.analysis.reviewdb.backend), one transaction per write.

    db = ReviewDB.open(None, library_dir="walker/")           # walker/review.sqlite, made and migrated
    db.add_note("walker", "sad_p100", sha, "ana", "heavier on the left foot", frame=42)
    db.set_status("walker", "sad_p100", sha, "ana", "approved")
    db.set_ratings("walker", "sad_p100", sha, "observer-07", {"brightness": 2, "weight": 6})
    db.rating_summary("walker")      # {variant: {scale: {"mean", "sd", "n"}}}

Every write is checked here (check_* raise ReviewError, a ValueError the server answers with a 4xx)
before anything is written; a write either commits whole or leaves nothing.
"""

from __future__ import annotations

import math
import os
import re
import uuid
from collections.abc import Mapping, Sequence
from typing import Any

from impress.analysis.reviewdb.backend import Connection, Pool, Target, connect, parse_target
from impress.analysis.reviewdb.scales import POINTS, SCALE_KEYS
from impress.analysis.reviewdb.schema import MIGRATIONS, migrate, now

STATUSES = ("approved", "rejected", "pending")
NOTE_MAX = 4000  # characters of a note
NAME_MAX = 80  # characters of an author's or rater's name
_ID = re.compile(r"^[A-Za-z0-9_-]{8,64}$")


class ReviewError(ValueError):
    """A write the database refuses (unknown scale, value out of range, empty or oversized text...).
    `too_large`: the refusal is about size (the server answers 413 rather than 400)."""

    def __init__(self, message: str, too_large: bool = False) -> None:
        super().__init__(message)
        self.too_large = too_large


class ConflictError(ReviewError):
    """A client-chosen id already names a different note or status."""


def check_name(value: Any, what: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ReviewError(f"{what} must be a non-empty name")
    value = value.strip()
    if len(value) > NAME_MAX:
        raise ReviewError(f"{what} is longer than {NAME_MAX} characters", too_large=True)
    if any(ord(c) < 32 or ord(c) == 127 for c in value):
        raise ReviewError(f"{what} must not hold control characters")
    return value


def check_note(body: Any) -> str:
    if not isinstance(body, str) or not body.strip():
        raise ReviewError("a note must be non-empty text")
    if len(body) > NOTE_MAX:
        raise ReviewError(f"a note is at most {NOTE_MAX} characters (this one has {len(body)})", too_large=True)
    return body.strip()


def check_id(value: Any) -> str:
    if value is None:
        return uuid.uuid4().hex
    if not isinstance(value, str) or not _ID.match(value):
        raise ReviewError("id must be 8 to 64 letters, digits, '-' or '_' (a UUID)")
    return value


def check_frame(value: Any) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 10**7:
        raise ReviewError("frame must be a frame number (a whole number from 0)")
    return value


def check_ratings(values: Any) -> dict[str, int | None]:
    """{scale: 1..7, or None to withdraw that rating}; ReviewError naming the first bad entry."""
    if not isinstance(values, Mapping) or not values:
        raise ReviewError("ratings must be an object of scale -> 1..7 (or null)")
    out: dict[str, int | None] = {}
    for k, v in values.items():
        if k not in SCALE_KEYS:
            raise ReviewError(f"no impression scale {k!r} (scales: {', '.join(SCALE_KEYS)})")
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= POINTS):
            raise ReviewError(f"rating {k} = {v!r}: must be a whole number from 1 to {POINTS} (or null)")
        out[k] = v
    return out


def check_status(value: Any) -> str:
    if value not in STATUSES:
        raise ReviewError(f"status must be one of {', '.join(STATUSES)}")
    return value


class ReviewDB:
    """The review database of one or more libraries (rows name their library), shared by threads."""

    def __init__(self, target: Target, pool_size: int = 8, migrations=MIGRATIONS) -> None:
        self.target = target
        first = connect(target)
        try:
            self.migrated_from = migrate(first, migrations, target.display)
        except BaseException:
            first.close()
            raise
        self.pool = Pool(lambda: connect(target), pool_size)
        self.pool.adopt(first)

    @classmethod
    def open(cls, db: str | os.PathLike | None, library_dir: str | os.PathLike | None = None,
             pool_size: int = 8) -> ReviewDB:
        """The database `--db` names (default LIBRARY_DIR/review.sqlite), made and migrated as needed."""
        return cls(parse_target(db, library_dir), pool_size)

    def close(self) -> None:
        self.pool.close()

    def __enter__(self) -> ReviewDB:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _read(self, sql: str, params=()) -> list[tuple]:
        with self.pool.connection() as c, c.transaction(write=False):
            return c.execute(sql, params)

    # ---- writes ----------------------------------------------------------------------------------------
    def add_note(self, library: str, variant: str, sha: str, author: str, body: str, frame: int | None = None,
                 id: str | None = None) -> dict[str, Any]:
        """A note on a variant (at `frame` of its review sequence, or on the whole of it). Returns the
        note as stored; the same id again with the same content returns the stored note unchanged."""
        row = {"id": check_id(id), "library": library, "variant": variant, "layer_sha256": sha,
               "author": check_name(author, "author"), "body": check_note(body), "frame": check_frame(frame),
               "created_at": now()}
        return self._insert_once("notes", row, ("library", "variant", "author", "body", "frame"))

    def set_status(self, library: str, variant: str, sha: str, author: str, status: str,
                   id: str | None = None) -> dict[str, Any]:
        """Approve, reject or reset (pending) a variant; the history is kept, the latest one counts."""
        row = {"id": check_id(id), "library": library, "variant": variant, "layer_sha256": sha,
               "author": check_name(author, "author"), "status": check_status(status), "created_at": now()}
        return self._insert_once("statuses", row, ("library", "variant", "author", "status"))

    def _insert_once(self, table: str, row: dict[str, Any], same: tuple[str, ...]) -> dict[str, Any]:
        cols = list(row)
        with self.pool.connection() as c, c.transaction():
            c.execute(f"INSERT INTO {table} ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))}) "
                      "ON CONFLICT (id) DO NOTHING", [row[k] for k in cols])
            got = c.execute(f"SELECT {', '.join(cols)} FROM {table} WHERE id = ?", (row["id"],))
        stored = dict(zip(cols, got[0], strict=True))
        if any(stored[k] != row[k] for k in same):
            raise ConflictError(f"id {row['id']} already names another {table[:-1]}")
        return stored

    def set_ratings(self, library: str, variant: str, sha: str, rater: str,
                    values: Mapping[str, int | None]) -> dict[str, int]:
        """One rater's ratings of a variant on some of the scales (None withdraws one), all in one
        transaction; returns that rater's ratings of the variant after it."""
        rater = check_name(rater, "rater")
        values = check_ratings(values)
        stamp = now()
        with self.pool.connection() as c, c.transaction():
            for scale, value in values.items():
                if value is None:
                    c.execute("DELETE FROM ratings WHERE library = ? AND variant = ? AND rater = ? AND scale = ?",
                              (library, variant, rater, scale))
                else:
                    c.execute("INSERT INTO ratings (library, variant, rater, scale, value, layer_sha256, updated_at) "
                              "VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (library, variant, rater, scale) DO UPDATE "
                              "SET value = excluded.value, layer_sha256 = excluded.layer_sha256, "
                              "updated_at = excluded.updated_at",
                              (library, variant, rater, scale, value, sha, stamp))
            rows = c.execute("SELECT scale, value FROM ratings WHERE library = ? AND variant = ? AND rater = ?",
                             (library, variant, rater))
        return {s: int(v) for s, v in rows}

    def blind_codes(self, library: str, variants: Sequence[str]) -> dict[str, str]:
        """{variant: its code in blind rating sessions} (S01, S02, ...): drawn in a random order the first
        time a variant is served blind and kept, so a study's codes stay the same across restarts and
        across servers on one database. One transaction holding the database (two servers starting at
        once draw once)."""
        import random

        with self.pool.connection() as c, c.transaction():
            c.lock_for_migration()
            have = dict(c.execute("SELECT variant, code FROM blind_codes WHERE library = ?", (library,)))
            new = [v for v in dict.fromkeys(variants) if v not in have]
            random.SystemRandom().shuffle(new)
            first = max((int(code[1:]) for code in have.values() if code[1:].isdigit()), default=0) + 1
            width = max(2, len(str(first + len(new) - 1)))
            for k, v in enumerate(new):
                code = f"S{first + k:0{width}d}"
                c.execute("INSERT INTO blind_codes (library, variant, code) VALUES (?, ?, ?)", (library, v, code))
                have[v] = code
        return {v: have[v] for v in variants}

    # ---- reads -----------------------------------------------------------------------------------------
    def notes(self, library: str, variant: str | None = None) -> list[dict[str, Any]]:
        cols = ("id", "variant", "layer_sha256", "author", "body", "frame", "created_at")
        return self._rows("notes", cols, library, variant)

    def statuses(self, library: str, variant: str | None = None) -> list[dict[str, Any]]:
        """Every status set, oldest first (the last one of a variant is its status)."""
        cols = ("id", "variant", "layer_sha256", "status", "author", "created_at")
        return self._rows("statuses", cols, library, variant)

    def _rows(self, table: str, cols: tuple[str, ...], library: str, variant: str | None,
              order: str = "created_at, id") -> list[dict[str, Any]]:
        """The `cols` of the library's rows of `table` (of one `variant`, or all), as dicts, in `order`."""
        sql = f"SELECT {', '.join(cols)} FROM {table} WHERE library = ?"
        params: list[Any] = [library]
        if variant is not None:
            sql += " AND variant = ?"
            params.append(variant)
        rows = self._read(f"{sql} ORDER BY {order}", params)
        return [dict(zip(cols, r, strict=True)) for r in rows]

    def latest_statuses(self, library: str) -> dict[str, dict[str, Any]]:
        """{variant: its latest status record}."""
        out: dict[str, dict[str, Any]] = {}
        for s in self.statuses(library):
            out[s["variant"]] = s
        return out

    def ratings(self, library: str, variant: str | None = None) -> list[dict[str, Any]]:
        cols = ("variant", "rater", "scale", "value", "layer_sha256", "updated_at")
        return self._rows("ratings", cols, library, variant, order="variant, scale, rater")

    def rating_summary(self, library: str, shas: Mapping[str, str] | None = None, variant: str | None = None
                       ) -> dict[str, dict[str, dict[str, float]]]:
        """{variant: {scale: {"mean", "sd", "n"}}} over raters (of one `variant`, or all). `shas`
        ({variant: layer sha256}): count only ratings of the variant as it is now (ratings of an
        earlier build of it are left out)."""
        return summarize(self.ratings(library, variant), shas)


def summarize(ratings: list[dict[str, Any]], shas: Mapping[str, str] | None = None
              ) -> dict[str, dict[str, dict[str, float]]]:
    """Rating rows (ReviewDB.ratings) as {variant: {scale: {"mean", "sd" (sample; NaN for one), "n"}}},
    leaving out those made about another layer than `shas` names for their variant."""
    values: dict[tuple[str, str], list[int]] = {}
    for r in ratings:
        if shas is not None and shas.get(r["variant"], r["layer_sha256"]) != r["layer_sha256"]:
            continue
        values.setdefault((r["variant"], r["scale"]), []).append(int(r["value"]))
    out: dict[str, dict[str, dict[str, float]]] = {}
    for (variant, scale), vs in values.items():
        n = len(vs)
        mean = sum(vs) / n
        sd = math.sqrt(sum((v - mean) ** 2 for v in vs) / (n - 1)) if n > 1 else math.nan
        out.setdefault(variant, {})[scale] = {"mean": mean, "sd": sd, "n": n}
    return out


def open_existing(db: str | os.PathLike | None, library_dir: str | os.PathLike) -> ReviewDB | None:
    """The library's review database for reading (the analysis): None when it is the default SQLite file
    and that does not exist (nothing was reviewed; nothing is made)."""
    target = parse_target(db, library_dir)
    if target.kind == "sqlite" and not os.path.exists(target.location):
        if db is None:
            return None
        from impress.errors import InputError

        raise InputError("no such review database", target.location)
    return ReviewDB(target, pool_size=2)


__all__ = ["ConflictError", "Connection", "ReviewDB", "ReviewError", "STATUSES", "open_existing"]
