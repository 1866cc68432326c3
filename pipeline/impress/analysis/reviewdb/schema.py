"""The review database's schema, as numbered migrations: the same SQL for SQLite and PostgreSQL.

`review_schema` lists the migrations a database has had (version, description, when). Opening a
database applies the ones it lacks, in order, in one transaction that holds the whole database, so
two servers starting on one database at once migrate it once; a database made by a newer impress
(a version this one does not know) is refused rather than written.

Rows name their library (library.json's name) and variant, and the sha256 of the variant layer they
were made about: a library rebuilt with changed variants keeps its notes, and the analysis can tell
ratings of the variant as it is from ratings of what it was. Ids of notes and statuses are chosen by
the client (a UUID), so a write retried after a lost answer is not made twice. Times are UTC, ISO 8601
text with microseconds (they sort as text).
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime

from impress.errors import InputError

Migration = tuple[int, str, tuple[str, ...]]  # (version, what it does, statements)

MIGRATIONS: tuple[Migration, ...] = (
    (1, "notes, approval statuses and impression ratings of variants", (
        """CREATE TABLE notes (
            id TEXT PRIMARY KEY,
            library TEXT NOT NULL,
            variant TEXT NOT NULL,
            layer_sha256 TEXT NOT NULL,
            author TEXT NOT NULL,
            body TEXT NOT NULL,
            frame INTEGER,
            created_at TEXT NOT NULL
        )""",
        "CREATE INDEX notes_by_variant ON notes (library, variant, created_at)",
        """CREATE TABLE statuses (
            id TEXT PRIMARY KEY,
            library TEXT NOT NULL,
            variant TEXT NOT NULL,
            layer_sha256 TEXT NOT NULL,
            status TEXT NOT NULL CHECK (status IN ('approved', 'rejected', 'pending')),
            author TEXT NOT NULL,
            created_at TEXT NOT NULL
        )""",
        "CREATE INDEX statuses_by_variant ON statuses (library, variant, created_at)",
        """CREATE TABLE ratings (
            library TEXT NOT NULL,
            variant TEXT NOT NULL,
            rater TEXT NOT NULL,
            scale TEXT NOT NULL,
            value INTEGER NOT NULL CHECK (value BETWEEN 1 AND 7),
            layer_sha256 TEXT NOT NULL,
            updated_at TEXT NOT NULL,
            PRIMARY KEY (library, variant, rater, scale)
        )""",
    )),
    (2, "codes of variants in blind rating sessions", (
        """CREATE TABLE blind_codes (
            library TEXT NOT NULL,
            variant TEXT NOT NULL,
            code TEXT NOT NULL,
            PRIMARY KEY (library, variant),
            UNIQUE (library, code)
        )""",
    )),
)
LATEST = MIGRATIONS[-1][0]


def now() -> str:
    """The current UTC time as the database stores it: 2025-01-31T17:04:05.123456Z."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def migrate(conn, migrations: Sequence[Migration] = MIGRATIONS, where: str = "") -> int:
    """Bring the database on `conn` (impress.analysis.reviewdb.backend.Connection) to the last of
    `migrations`; returns the version it was at before (0: new). InputError when it is newer."""
    known = max(v for v, _, _ in migrations)
    with conn.transaction():
        conn.lock_for_migration()
        conn.execute("CREATE TABLE IF NOT EXISTS review_schema (version INTEGER PRIMARY KEY, "
                     "description TEXT NOT NULL, applied_at TEXT NOT NULL)")
        row = conn.execute("SELECT MAX(version) FROM review_schema")
        current = int(row[0][0]) if row and row[0][0] is not None else 0
        if current > known:
            raise InputError(f"the review database is at schema version {current}, newer than this impress "
                             f"knows ({known}): use a newer impress", where or None)
        for version, description, statements in sorted(migrations):
            if version <= current:
                continue
            for sql in statements:
                conn.execute(sql)
            conn.execute("INSERT INTO review_schema (version, description, applied_at) VALUES (?, ?, ?)",
                         (version, description, now()))
    return current


def version(conn) -> int:
    """The schema version of the database on `conn` (0 when it has none)."""
    with conn.transaction(write=False):
        if not conn.has_table("review_schema"):
            return 0
        row = conn.execute("SELECT MAX(version) FROM review_schema")
    return int(row[0][0] or 0)
