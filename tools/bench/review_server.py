"""Requests a second of the review server's ratings API with several reviewers at once, on SQLite and on
PostgreSQL, in one run.

    .venv/bin/python tools/bench/review_server.py [--clients 8] [--seconds 5] [--rounds 3]

The package's small library (pipeline/impress/data/library/small.toml: 8 variants of the bundled walks)
is built once without renders; the first server start renders its review frames at 16x16 and 2 frames
a second (the server only points at them) and the others reuse them. Each round starts `impress review
LIB --serve` as its own process on a fresh database, once on a SQLite file (the default:
LIBRARY_DIR/review.sqlite, WAL, synchronous=FULL) and once on a throwaway PostgreSQL server on
127.0.0.1 (Debian's postgresql, its default settings: fsync and synchronous commit on), the order
alternating round by round. Against each, `--clients` threads in this process, each with its own
keep-alive connection, for `--seconds` each of:

* write:  PUT /api/variants/V/ratings (one rater's rating of one scale; a committed transaction each)
* read:   GET /api/variants/V?rater=R (notes, statuses, the rating summary and R's own ratings)
* mixed:  one write to four reads

Prints one JSON object: per backend and load, the median over rounds of requests a second and of the
median and 95th-percentile latency (ms). The clients share the machine's cores with the server (and
PostgreSQL), so the figures are what one machine does, server and reviewers together.
"""

from __future__ import annotations

import argparse
import http.client
import json
import select
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "pipeline"))
sys.path.insert(0, str(ROOT / "tools"))

VARIANTS = ("standard", "sad_p100", "happy_m050", "bittersweet")
SCALES = ("beauty", "brightness", "vigor", "firmness", "harmony", "weight", "complexity", "size", "originality")


def start_server(lib: Path, db: str) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen([sys.executable, "-m", "impress.cli", "review", str(lib), "--serve", "--port", "0",
                             "--db", db, "--size", "16x16", "--fps", "2"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)
    ready, _, _ = select.select([proc.stdout], [], [], 120)
    line = proc.stdout.readline() if ready else ""
    if "serving" not in line:
        proc.kill()
        raise RuntimeError(f"the server did not start: {line!r}")
    return proc, int(line.split(" at ", 1)[1].split()[0].rstrip("/").rsplit(":", 1)[1])


def load(port: int, clients: int, seconds: float, kind: str) -> dict[str, float]:
    lat: list[list[float]] = [[] for _ in range(clients)]
    errors = [0] * clients
    stop = time.monotonic() + seconds
    start = threading.Barrier(clients)

    def client(i: int) -> None:
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        k = 0
        start.wait()
        while time.monotonic() < stop:
            v = VARIANTS[(i + k) % len(VARIANTS)]
            write = kind == "write" or (kind == "mixed" and k % 5 == 0)
            t0 = time.perf_counter()
            if write:
                body = json.dumps({"rater": f"observer-{i}", "values": {SCALES[k % 9]: 1 + k % 7}})
                conn.request("PUT", f"/api/variants/{v}/ratings", body=body,
                             headers={"Content-Type": "application/json"})
            else:
                conn.request("GET", f"/api/variants/{v}?rater=observer-{i}")
            r = conn.getresponse()
            r.read()
            lat[i].append(time.perf_counter() - t0)
            errors[i] += r.status >= 400
            k += 1
        conn.close()

    threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.perf_counter() - t0
    all_lat = sorted(x for xs in lat for x in xs)
    return {"requests_per_s": len(all_lat) / elapsed, "median_ms": 1000 * statistics.median(all_lat),
            "p95_ms": 1000 * all_lat[int(0.95 * (len(all_lat) - 1))], "errors": sum(errors)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args(argv)

    from impress.batch.library import build_library
    from throwaway_postgres import ThrowawayPostgres

    work = Path(tempfile.mkdtemp(prefix="impress-bench-review-"))
    pg = ThrowawayPostgres().start()
    try:
        lib = work / "walker"
        build_library(ROOT / "pipeline" / "impress" / "data" / "library" / "small.toml", lib, scheduler="serial",
                      render=False, features=False, progress=False)
        runs: dict[str, dict[str, list[dict]]] = {"sqlite": {}, "postgresql": {}}
        for r in range(a.rounds):
            order = ("sqlite", "postgresql") if r % 2 == 0 else ("postgresql", "sqlite")
            for backend in order:
                db = str(work / f"review-{r}.sqlite") if backend == "sqlite" else pg.create_database(f"bench_{r}")
                proc, port = start_server(lib, db)
                try:
                    for kind in ("write", "read", "mixed"):
                        runs[backend].setdefault(kind, []).append(load(port, a.clients, a.seconds, kind))
                finally:
                    proc.terminate()
                    proc.wait(30)
        out: dict = {"clients": a.clients, "seconds": a.seconds, "rounds": a.rounds}
        for backend, kinds in runs.items():
            out[backend] = {kind: {k: round(statistics.median(x[k] for x in xs), 2) for k in xs[0]}
                            for kind, xs in kinds.items()}
        out["postgresql_over_sqlite_requests_per_s"] = {
            kind: round(out["postgresql"][kind]["requests_per_s"] / out["sqlite"][kind]["requests_per_s"], 2)
            for kind in ("write", "read", "mixed")}
        print(json.dumps(out, indent=1))
    finally:
        pg.stop()
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
