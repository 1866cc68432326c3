"""A throwaway PostgreSQL server on 127.0.0.1, for the review database's tests and benchmark.

    with ThrowawayPostgres() as pg:               # initdb into a temporary folder, pg_ctl start
        url = pg.create_database("review_1")      # postgresql://impress@127.0.0.1:PORT/review_1
    # stopped (pg_ctl stop -m immediate) and its folder removed

    python tools/throwaway_postgres.py            # start one, print its URL, stop on Ctrl-C

It uses Debian's `postgresql` package (/usr/lib/postgresql/<version>/bin: initdb, pg_ctl, postgres;
tools/system_deps.sh installs it). PostgreSQL refuses to run as root, so as root the server runs as
the `postgres` system user the package makes (or `nobody`), owning its temporary folder (made in the
system's temporary folder, which that user can reach; pytest's own are private to root). It listens
on 127.0.0.1 only, on a free port, with trust authentication for the local user `impress`, and its
socket in its own folder; its settings are PostgreSQL's defaults (fsync and synchronous commit on).
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

USER = "impress"


def server_bin() -> Path | None:
    """The newest /usr/lib/postgresql/<version>/bin that has initdb and pg_ctl (None when absent)."""
    found = []
    for d in glob.glob("/usr/lib/postgresql/*/bin"):
        if os.access(os.path.join(d, "initdb"), os.X_OK) and os.access(os.path.join(d, "pg_ctl"), os.X_OK):
            try:
                found.append((int(Path(d).parent.name), Path(d)))
            except ValueError:
                continue
    return max(found)[1] if found else None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ThrowawayPostgres:
    def __init__(self, bindir: Path | None = None) -> None:
        self.bindir = bindir or server_bin()
        if self.bindir is None:
            raise FileNotFoundError("no PostgreSQL server binaries under /usr/lib/postgresql/*/bin (Debian's "
                                    "postgresql package; tools/system_deps.sh installs it as root)")
        self.dir: Path | None = None
        self.port = 0
        self._as: pwd.struct_passwd | None = None

    # ---- lifetime -----------------------------------------------------------------------------------
    def start(self) -> ThrowawayPostgres:
        if os.geteuid() == 0:
            for name in ("postgres", "nobody"):
                try:
                    self._as = pwd.getpwnam(name)
                    break
                except KeyError:
                    continue
            if self._as is None:
                raise RuntimeError("running as root and there is no postgres or nobody user to run PostgreSQL as")
        self.dir = Path(tempfile.mkdtemp(prefix="impress-pg-"))
        if self._as is not None:
            os.chown(self.dir, self._as.pw_uid, self._as.pw_gid)
        os.chmod(self.dir, 0o700)
        self.port = _free_port()
        data = self.dir / "data"
        try:
            self._run("initdb", "-D", str(data), "-U", USER, "-A", "trust", "-E", "UTF8", "--locale=C", "--no-sync")
            opts = f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1"
            self._run("pg_ctl", "-D", str(data), "-l", str(self.dir / "server.log"), "-o", opts, "-w", "-t", "60",
                      "start")
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        if self.dir is None:
            return
        if (self.dir / "data" / "postmaster.pid").exists():
            try:
                # immediate: no shutdown checkpoint (its data is about to be removed)
                self._run("pg_ctl", "-D", str(self.dir / "data"), "-m", "immediate", "-w", "-t", "60", "stop")
            except subprocess.CalledProcessError:
                pass
        shutil.rmtree(self.dir, ignore_errors=True)
        self.dir = None

    def __enter__(self) -> ThrowawayPostgres:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- use ----------------------------------------------------------------------------------------
    def url(self, database: str = "postgres") -> str:
        return f"postgresql://{USER}@127.0.0.1:{self.port}/{database}"

    def create_database(self, name: str) -> str:
        """A new, empty database on the server; its URL."""
        import psycopg

        with psycopg.connect(self.url(), autocommit=True) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def log(self) -> str:
        p = self.dir / "server.log" if self.dir else None
        return p.read_text(errors="replace") if p and p.exists() else ""

    def _run(self, tool: str, *args: str) -> None:
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "LC_ALL": "C", "TZ": "UTC"}
        who = self._as

        def drop() -> None:  # PostgreSQL will not run as root
            if who is not None:
                os.setgid(who.pw_gid)
                os.setuid(who.pw_uid)

        subprocess.run([str(self.bindir / tool), *args], check=True, cwd=str(self.dir), env=env,
                       preexec_fn=drop if who is not None else None, stdin=subprocess.DEVNULL,
                       stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, timeout=120)


if __name__ == "__main__":
    with ThrowawayPostgres() as pg:
        print(pg.url(), flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
