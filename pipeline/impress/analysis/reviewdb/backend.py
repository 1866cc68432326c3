"""Connections to the review database: SQLite (the standard library) or PostgreSQL (psycopg 3), behind one
small interface so that the schema, its migrations and every query are the same text for both.

    target = parse_target("postgresql://reviewer@db.studio/dailies")    # or a path, or sqlite:///path
    conn = connect(target)
    with conn.transaction():                                            # BEGIN IMMEDIATE / BEGIN ... COMMIT
        conn.execute("INSERT INTO notes (...) VALUES (?, ?)", (a, b))   # '?' placeholders for both

What differs, and only here: how a connection is made and set up (SQLite: WAL journal, synchronous
FULL, a busy timeout; PostgreSQL: explicit BEGIN ... COMMIT on an autocommit connection), the
placeholder ('?' is rewritten to psycopg's '%s'), where the catalogue lists tables (has_table), and
how a migration holds the whole database (SQLite: BEGIN IMMEDIATE takes the write lock; PostgreSQL:
a transaction-scoped advisory lock).

Durability: a write is acknowledged only after its COMMIT returned. SQLite in WAL mode with
synchronous=FULL has the commit in the write-ahead log, synced, by then; a process killed at any
point leaves the database at its last commit (the log is replayed on the next open). PostgreSQL
commits are durable by its own WAL.
"""

from __future__ import annotations

import contextlib
import os
import queue
import sqlite3
import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from impress.errors import InputError

DEFAULT_FILE = "review.sqlite"  # inside the library folder
BUSY_TIMEOUT_S = 30.0
_LOCK_ID = 0x696D7072  # "impr": the advisory lock a PostgreSQL migration holds


@dataclass(frozen=True)
class Target:
    """Where the review database is: kind 'sqlite' (location: a file path) or 'postgresql' (a URL)."""

    kind: str
    location: str

    @property
    def display(self) -> str:
        """The target as it may be printed: a URL's password left out."""
        if self.kind != "postgresql":
            return self.location
        from urllib.parse import urlsplit, urlunsplit

        u = urlsplit(self.location)
        if u.password is None:
            return self.location
        host = u.hostname or ""
        netloc = f"{u.username}:***@{host}" + (f":{u.port}" if u.port else "")
        return urlunsplit((u.scheme, netloc, u.path, u.query, u.fragment))


def parse_target(db: str | os.PathLike | None, library_dir: str | os.PathLike | None = None) -> Target:
    """`--db` as given: None for LIBRARY_DIR/review.sqlite, a postgresql:// (or postgres://) URL, a
    sqlite:///path URL, or a file path."""
    if db is None:
        if library_dir is None:
            raise ValueError("a default review database needs the library folder")
        return Target("sqlite", str(Path(library_dir) / DEFAULT_FILE))
    text = os.fspath(db)
    low = text.lower()
    if low.startswith(("postgresql://", "postgres://")):
        return Target("postgresql", text)
    if low.startswith("sqlite:"):
        path = text[len("sqlite:"):]
        path = path[2:] if path.startswith("//") else path  # sqlite:///abs (a URL) or sqlite:rel
        if not path:
            raise InputError(f"--db {text!r}: no file after sqlite:")
        return Target("sqlite", path)
    if "://" in text:
        raise InputError(f"--db {text!r}: give a file path, sqlite:///PATH or postgresql://USER@HOST/DB")
    return Target("sqlite", text)


class Connection:
    """One database connection; `execute` takes '?' placeholders and returns the rows (tuples)."""

    def __init__(self, raw: Any, kind: str) -> None:
        self.raw, self.kind = raw, kind
        self.broken = False

    def execute(self, sql: str, params: Sequence[Any] = ()) -> list[tuple]:
        if self.kind == "postgresql":
            cur = self.raw.execute(sql.replace("?", "%s"), tuple(params))
            return list(cur.fetchall()) if cur.description else []
        cur = self.raw.execute(sql, tuple(params))
        return cur.fetchall()

    @contextlib.contextmanager
    def transaction(self, write: bool = True) -> Iterator[Connection]:
        """BEGIN (SQLite: IMMEDIATE when writing, so two writers queue instead of deadlocking) ... COMMIT,
        or ROLLBACK on an exception."""
        self.raw.execute("BEGIN IMMEDIATE" if write and self.kind == "sqlite" else "BEGIN")
        try:
            yield self
        except BaseException:
            with contextlib.suppress(Exception):
                self.raw.execute("ROLLBACK")
            raise
        self.raw.execute("COMMIT")

    def has_table(self, name: str) -> bool:
        if self.kind == "postgresql":
            rows = self.execute("SELECT COUNT(*) FROM information_schema.tables WHERE table_name = ?", (name,))
        else:
            rows = self.execute("SELECT COUNT(*) FROM sqlite_master WHERE type = 'table' AND name = ?", (name,))
        return bool(rows[0][0])

    def lock_for_migration(self) -> None:
        """Hold the database for the rest of the transaction (SQLite's BEGIN IMMEDIATE already does): for
        migrations and for drawing blind codes."""
        if self.kind == "postgresql":
            self.raw.execute("SELECT pg_advisory_xact_lock(%s)", (_LOCK_ID,))

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.raw.close()


def connect(target: Target) -> Connection:
    """A new connection to `target`; InputError naming it when it cannot be opened."""
    if target.kind == "postgresql":
        try:
            import psycopg
        except ImportError:
            raise InputError("a PostgreSQL review database needs psycopg: pip install 'impress[postgres]'",
                             target.display) from None
        try:
            raw = psycopg.connect(target.location, autocommit=True, connect_timeout=10)
        except psycopg.Error as exc:
            detail = " ".join(str(exc).split())[:200]
            raise InputError(f"cannot connect to the review database ({detail})", target.display) from None
        return Connection(raw, "postgresql")
    path = Path(target.location)
    if path.is_dir():
        raise InputError("is a folder, not a review database file", path)
    if not path.parent.is_dir():
        raise InputError("no such folder for the review database", path.parent)
    try:
        raw = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False)
        mode = raw.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        raw.execute("PRAGMA synchronous=FULL")
        raw.execute("PRAGMA foreign_keys=ON")
    except sqlite3.DatabaseError as exc:
        raise InputError(f"cannot open the review database ({exc})", path) from None
    if str(mode).lower() != "wal":
        raw.close()
        raise InputError(f"the review database cannot use a write-ahead log here (journal mode {mode})", path)
    return Connection(raw, "sqlite")


def db_errors() -> tuple[type[BaseException], ...]:
    """The exception types a database call raises for a database-side failure (both drivers')."""
    kinds: list[type[BaseException]] = [sqlite3.Error]
    try:
        import psycopg

        kinds.append(psycopg.Error)
    except ImportError:
        pass
    return tuple(kinds)


class Pool:
    """Up to `size` connections shared by threads (the review server's request threads): one is
    taken for a unit of work and given back after; a connection that failed is closed, not reused."""

    def __init__(self, make: Callable[[], Connection], size: int = 8) -> None:
        self._make, self._idle = make, queue.LifoQueue()
        self._slots = threading.BoundedSemaphore(size)
        self._all: list[Connection] = []
        self._lock = threading.Lock()

    @contextlib.contextmanager
    def connection(self) -> Iterator[Connection]:
        self._slots.acquire()
        try:
            try:
                conn = self._idle.get_nowait()
            except queue.Empty:
                conn = self._make()
                with self._lock:
                    self._all.append(conn)
            try:
                yield conn
            except db_errors():
                conn.broken = True
                raise
            finally:
                if conn.broken:
                    conn.close()
                    with self._lock:
                        self._all.remove(conn)
                else:
                    self._idle.put(conn)
        finally:
            self._slots.release()

    def adopt(self, conn: Connection) -> None:
        """Take an open connection into the pool (as one of its idle ones)."""
        with self._lock:
            self._all.append(conn)
        self._idle.put(conn)

    def close(self) -> None:
        with self._lock:
            for conn in self._all:
                conn.close()
            self._all.clear()
