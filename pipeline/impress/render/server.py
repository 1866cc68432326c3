"""The review server: a library's variants played in step side by side, with notes, approve/reject
statuses and ratings on the paper's nine impression scales, kept in the review database.

    impress review LIBRARY_DIR --serve [--port 8765] [--db LIB/review.sqlite | postgresql://...]

The standard library's ThreadingHTTPServer (one thread per connection, HTTP/1.1 keep-alive) serves:

    GET  /                              the review app (impress/render/app/: one page, plain JavaScript)
    GET  /api/library                   the variants, their review sequences, the scales, the limits
    GET  /api/reviews                   per variant: its status, note count and rating summary
    GET  /api/variants/NAME[?rater=R]   its notes, status history, rating summary (and R's own ratings)
    GET  /api/ratings.csv               every rating (rater x variant x scale: `impress analyze --ratings`)
    POST /api/variants/NAME/notes       {"author", "body", "frame"?, "id"?}          -> 201 the note
    POST /api/variants/NAME/status      {"author", "status", "id"?}                  -> 201 the status
    PUT  /api/variants/NAME/ratings     {"rater", "values": {scale: 1..7 | null}}    -> 200 R's ratings
    GET  /renders/PATH, /review/PATH    the library's renders and the review folder (images, the page)

With --blind (a rating study), observers rate without knowing what they see: every variant is a code
(S01, S02, ... in an order drawn the first time, then kept in the review database; the API takes and
answers codes, the database keeps the real names), its impressions, weights and fundamental are left
out, its frames are served under /blind/CODE/ with their PNG text metadata removed (it names the
variant), the renders, review folder, gallery and /api/ratings.csv are not served, and each rater
sees only their own ratings, notes and statuses (`?rater=R` on /api/reviews and /api/variants/CODE).

It listens on 127.0.0.1 unless told otherwise, and answers only requests addressed to the name it
listens on (a page elsewhere cannot reach it through DNS rebinding) and writes whose Origin, when
sent, is its own. A bad request gets a 4xx with {"error": "..."} and changes nothing: unknown
variant 404, malformed JSON or a bad field 400, a body over 64 KiB or a note over NOTE_MAX
characters 413, not JSON 415. A write is answered only after it committed (impress.analysis.reviewdb),
so whatever was acknowledged survives the server being killed; ids chosen by the client make a
retried write land once.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, unquote, urlsplit

from impress.analysis.reviewdb import (
    NAME_MAX,
    NOTE_MAX,
    SCALES,
    STATUSES,
    ConflictError,
    ReviewDB,
    ReviewError,
)
from impress.analysis.reviewdb.backend import db_errors
from impress.analysis.reviewdb.store import summarize
from impress.batch.manifest import Library, read_library
from impress.errors import InputError
from impress.render.sequences import VariantSequence, review_sequences

APP_DIR = Path(__file__).resolve().parent / "app"
MAX_BODY = 64 * 1024
DEFAULT_PORT = 8765
LOOPBACK = ("127.0.0.1", "localhost", "::1")
_MEDIA_TYPES = {".png": "image/png", ".gif": "image/gif", ".html": "text/html; charset=utf-8",
                ".css": "text/css; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                ".json": "application/json", ".csv": "text/csv; charset=utf-8", ".svg": "image/svg+xml"}


class HttpError(Exception):
    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


@dataclass(frozen=True)
class CsvBody:
    """An API answer that is a CSV download, not JSON."""

    text: str
    filename: str


class ReviewServer(ThreadingHTTPServer):
    """The HTTP server of one library's review: its library, sequences and database."""

    daemon_threads = True
    allow_reuse_address = True

    def __init__(self, address: tuple[str, int], lib: Library, review_dir: Path,
                 sequences: Mapping[str, VariantSequence], db: ReviewDB, blind: bool = False) -> None:
        self.lib, self.review_dir, self.sequences, self.db = lib, review_dir, dict(sequences), db
        self.shas = {v.name: str(v.info.get("sha256") or "") for v in lib.variants}
        self.blind = blind
        # blind: variant name -> its code, kept in the database
        self.codes: dict[str, str] = db.blind_codes(lib.name, [v.name for v in lib.variants]) if blind else {}
        self.names = {c: n for n, c in self.codes.items()}  # blind: code -> variant name
        super().__init__(address, Handler)
        self.library_doc = self._library_doc()

    def handle_error(self, request: Any, client_address: Any) -> None:
        """A browser that closes its connection mid-answer (a scrub, a reload) is not a server error:
        only other exceptions get socketserver's report."""
        if isinstance(sys.exc_info()[1], (ConnectionError, TimeoutError)):
            return
        super().handle_error(request, client_address)

    @property
    def url(self) -> str:
        host, port = self.server_address[:2]
        host = f"[{host}]" if ":" in host else host
        return f"http://{host}:{port}/"

    def shown(self, name: str) -> str:
        """What the API calls a variant: its name, or its code in a blind session."""
        return self.codes.get(name, name)

    def _library_doc(self) -> dict[str, Any]:
        """What /api/library answers: the variants and what the page needs. In a blind session the
        variants are their codes, in code order, with nothing that tells what they are."""
        variants = []
        order = sorted(self.lib.variants, key=lambda v: self.codes[v.name]) if self.blind else self.lib.variants
        for v in order:
            seq = self.sequences.get(v.name)
            if self.blind:
                code = self.codes[v.name]
                entry = {"name": code, "kind": "", "impressions": [], "weights": [],
                         **dict.fromkeys(("fundamental_hz", "fundamental_hz_standard", "motion_frames",
                                          "motion_fps", "clamped"))}
                media = {"url": f"/blind/{code}/", "preview": None}
            else:
                entry = {"name": v.name, "kind": v.kind, "impressions": v.impressions, "weights": v.weights,
                         "fundamental_hz": v.info.get("fundamental_hz"),
                         "fundamental_hz_standard": v.info.get("fundamental_hz_standard"),
                         "motion_frames": v.info.get("frames"), "motion_fps": v.info.get("fps"),
                         "clamped": v.info.get("clamped")}
                media = None if seq is None else {"url": self.media_url(seq.dir) + "/",
                                                  "preview": self.media_url(seq.preview) if seq.preview else None}
            entry["sequence"] = None if seq is None else {**seq.facts(), **media}
            variants.append(entry)
        gallery = self.review_dir / "index.html"
        return {"name": self.lib.name, "blind": self.blind,
                "database": {"kind": self.db.target.kind, "where": self.db.target.display},
                "scales": [s.as_dict() for s in SCALES], "statuses": list(STATUSES),
                "limits": {"note": NOTE_MAX, "name": NAME_MAX, "body": MAX_BODY},
                "gallery": self.media_url(gallery) if gallery.is_file() and not self.blind else None,
                "variants": variants}

    def media_url(self, path: Path) -> str:
        """The URL this server serves `path` at (under /renders/ or /review/)."""
        path = Path(path).resolve()
        for prefix, root in (("/renders", self.lib.dir.resolve() / "renders"), ("/review", self.review_dir.resolve())):
            if path == root or root in path.parents:
                rel = path.relative_to(root).as_posix()
                return prefix + ("/" + rel if rel != "." else "")
        raise ValueError(f"{path} is not under the library's renders or the review folder")

    def media_roots(self) -> dict[str, Path]:
        if self.blind:
            return {}  # their paths name the variants
        return {"renders": self.lib.dir / "renders", "review": self.review_dir}

    def allowed_hosts(self) -> set[str] | None:
        """The names a request may address this server by when it listens on loopback (None: any, when it
        was told to listen elsewhere and reviewers reach it by the machine's name)."""
        host = self.server_address[0]
        if host not in LOOPBACK:
            return None
        return {"127.0.0.1", "localhost", "[::1]"}


class Handler(BaseHTTPRequestHandler):
    server: ReviewServer
    protocol_version = "HTTP/1.1"
    server_version = "impress-review"
    # Headers and body go out as two writes: with Nagle's algorithm on, a keep-alive client's delayed
    # ACK holds the second for 40 ms (measured here: a read took 47 ms a request, 1.7 ms without)
    disable_nagle_algorithm = True

    def log_message(self, format: str, *args: Any) -> None:  # quiet: no line per request
        pass

    # ---- dispatch ----------------------------------------------------------------------------------
    def do_GET(self) -> None:
        self._handle("GET")

    def do_HEAD(self) -> None:
        self._handle("HEAD")

    def do_POST(self) -> None:
        self._handle("POST")

    def do_PUT(self) -> None:
        self._handle("PUT")

    def do_DELETE(self) -> None:
        self._handle("DELETE")

    def _handle(self, method: str) -> None:
        try:
            self._check_host()
            url = urlsplit(self.path)
            path = unquote(url.path)
            self._raw = b""
            if method in ("POST", "PUT", "DELETE"):
                self._raw = self._read_body()  # first: an error answered before it would leave it in the stream
                self._check_origin()
            if path.startswith("/api/"):
                status, body = self._api(method, path, parse_qs(url.query))
                if isinstance(body, CsvBody):
                    self._send_bytes(status, body.text.encode("utf-8"), "text/csv; charset=utf-8", method == "HEAD",
                                     disposition=f'attachment; filename="{body.filename}"')
                else:
                    self._send_json(status, body)
            elif method not in ("GET", "HEAD"):
                raise HttpError(405, f"{method} is not allowed on {path}")
            else:
                self._static(path, head=method == "HEAD")
        except HttpError as exc:
            self._send_json(exc.status, {"error": str(exc)})
        except db_errors() as exc:
            detail = " ".join(str(exc).split())[:200]
            self._send_json(503, {"error": f"the review database is unavailable ({detail}); nothing was written"})
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True

    def _check_host(self) -> None:
        allowed = self.server.allowed_hosts()
        if allowed is None:
            return
        host = (self.headers.get("Host") or "").strip().lower()
        name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
        if name not in allowed:
            raise HttpError(403, f"this review server answers requests for {self.server.url} only")

    def _check_origin(self) -> None:
        origin = self.headers.get("Origin")
        if origin is None:
            return
        if urlsplit(origin).netloc.lower() != (self.headers.get("Host") or "").lower():
            raise HttpError(403, "writes from another site's page are refused")

    # ---- the API ------------------------------------------------------------------------------------
    def _api(self, method: str, path: str, query: Mapping[str, list[str]]) -> tuple[int, Any]:
        parts = [p for p in path.split("/") if p][1:]  # after "api"
        srv = self.server
        lib = srv.lib.name
        if parts == ["library"] and method == "GET":
            return 200, srv.library_doc
        if parts == ["reviews"] and method == "GET":
            return 200, self._reviews((query.get("rater") or [None])[0])
        if parts == ["ratings.csv"] and method in ("GET", "HEAD"):
            if srv.blind:
                raise HttpError(403, "a blind session does not show the ratings (serve the library without "
                                "--blind, or impress analyze --ratings)")
            return 200, self._ratings_csv()
        if len(parts) >= 2 and parts[0] == "variants":
            shown = parts[1]
            name = srv.names.get(shown) if srv.blind else shown
            if name is None or srv.lib.variant(name) is None:
                raise HttpError(404, f"no variant {shown!r} in library {lib!r}")
            sha = srv.shas[name]
            if len(parts) == 2 and method == "GET":
                rater = (query.get("rater") or [None])[0]
                return 200, self._variant(name, rater)
            action = parts[2] if len(parts) == 3 else None
            if action == "notes" and method == "POST":
                body = self._body()
                return 201, self._coded(self._write(lambda: srv.db.add_note(
                    lib, name, sha, body.get("author"), body.get("body"), body.get("frame"), body.get("id"))))
            if action == "status" and method == "POST":
                body = self._body()
                return 201, self._coded(self._write(lambda: srv.db.set_status(
                    lib, name, sha, body.get("author"), body.get("status"), body.get("id"))))
            if action == "ratings" and method == "PUT":
                body = self._body()
                mine = self._write(lambda: srv.db.set_ratings(lib, name, sha, body.get("rater"), body.get("values")))
                others = {} if srv.blind else srv.db.rating_summary(lib, srv.shas, name).get(name, {})
                return 200, {"variant": srv.shown(name), "mine": mine, "ratings": _clean(others)}
            if action in ("notes", "status", "ratings"):
                raise HttpError(405, f"{method} is not allowed on {path}")
        raise HttpError(404, f"no such API route: {method} {path}")

    def _coded(self, rec: dict[str, Any]) -> dict[str, Any]:
        """A stored record as the API shows it (its variant's code in a blind session)."""
        if "variant" in rec:
            rec["variant"] = self.server.shown(rec["variant"])
        return rec

    def _write(self, fn: Callable[[], Any]) -> Any:
        try:
            return fn()
        except ConflictError as exc:
            raise HttpError(409, str(exc)) from None
        except ReviewError as exc:
            raise HttpError(413 if exc.too_large else 400, str(exc)) from None

    def _own(self, records: list[dict[str, Any]], rater: str | None) -> list[dict[str, Any]]:
        """Records as this page may see them: all, or in a blind session only the rater's own."""
        return [r for r in records if r["author"] == rater] if self.server.blind else records

    def _reviews(self, rater: str | None) -> dict[str, Any]:
        srv = self.server
        lib = srv.lib.name
        statuses: dict[str, dict[str, Any]] = {}
        for st in self._own(srv.db.statuses(lib), rater):  # oldest first: the last one stays
            statuses[st["variant"]] = self._coded(dict(st))
        summary = {} if srv.blind else srv.db.rating_summary(lib, srv.shas)
        counts: dict[str, int] = {}
        for n in self._own(srv.db.notes(lib), rater):
            counts[n["variant"]] = counts.get(n["variant"], 0) + 1
        return {srv.shown(v.name): {"status": statuses.get(v.name), "notes": counts.get(v.name, 0),
                                    "ratings": _clean(summary.get(v.name, {}))} for v in srv.lib.variants}

    def _ratings_csv(self) -> CsvBody:
        from impress.analysis.ratings import RECORD_DOCS, records_of
        from impress.analysis.table import format_csv, table_columns

        srv = self.server
        rows = records_of(srv.lib, srv.db.ratings(srv.lib.name), srv.lib.name)
        return CsvBody(format_csv(rows, table_columns(rows) if rows else list(RECORD_DOCS)),
                       f"{srv.lib.name}-ratings.csv")

    def _variant(self, name: str, rater: str | None) -> dict[str, Any]:
        srv = self.server
        lib = srv.lib.name
        statuses = self._own(srv.db.statuses(lib, name), rater)
        ratings = srv.db.ratings(lib, name)
        mine = {r["scale"]: r["value"] for r in ratings if r["rater"] == rater} if rater else {}
        sha = srv.shas[name]
        notes = self._own(srv.db.notes(lib, name), rater)
        for rec in (*notes, *statuses):
            made = rec.pop("layer_sha256")
            rec["current"] = not sha or made == sha  # made about the variant as it is now
            self._coded(rec)
        others = {} if srv.blind else summarize(ratings, srv.shas).get(name, {})
        return {"variant": srv.shown(name), "notes": notes, "statuses": statuses,
                "status": statuses[-1] if statuses else None, "ratings": _clean(others), "mine": mine}

    def _read_body(self) -> bytes:
        length = self.headers.get("Content-Length")
        if length is None:
            self.close_connection = True
            raise HttpError(411, "a request body needs a Content-Length")
        try:
            n = int(length)
        except ValueError:
            self.close_connection = True
            raise HttpError(400, "Content-Length is not a number") from None
        if n > MAX_BODY or n < 0:
            self.close_connection = True  # not read: the connection cannot carry another request
            raise HttpError(413, f"a request body is at most {MAX_BODY} bytes (this one has {n})")
        return self.rfile.read(n) if n > 0 else b""

    def _body(self) -> dict[str, Any]:
        ctype = (self.headers.get("Content-Type") or "").split(";")[0].strip().lower()
        if ctype != "application/json":
            raise HttpError(415, "send the body as application/json")
        try:
            doc = json.loads(self._raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise HttpError(400, f"the body is not JSON ({exc})") from None
        if not isinstance(doc, dict):
            raise HttpError(400, "the body must be a JSON object")
        return doc

    # ---- files --------------------------------------------------------------------------------------
    def _static(self, path: str, head: bool) -> None:
        if path in ("/", "/index.html"):
            return self._send_file(APP_DIR / "index.html", head)
        if path == "/favicon.ico":
            return self._send_bytes(204, b"", "image/x-icon", head)
        parts = [p for p in path.split("/") if p]
        if self.server.blind and len(parts) == 3 and parts[0] == "blind":
            return self._blind_frame(parts[1], parts[2], head)
        if len(parts) >= 2 and parts[0] == "app":
            root = APP_DIR
        elif len(parts) >= 2 and parts[0] in self.server.media_roots():
            root = self.server.media_roots()[parts[0]]
        else:
            raise HttpError(404, f"nothing at {path}")
        if any(p in ("..", ".") or p.startswith(".") or "\\" in p or "\0" in p for p in parts[1:]):
            raise HttpError(404, f"nothing at {path}")
        base = root.resolve()
        target = (base / "/".join(parts[1:])).resolve()
        if base not in target.parents or not target.is_file() or target.suffix.lower() not in _MEDIA_TYPES:
            raise HttpError(404, f"nothing at {path}")
        self._send_file(target, head)

    def _blind_frame(self, code: str, file: str, head: bool) -> None:
        name = self.server.names.get(code)
        seq = self.server.sequences.get(name) if name else None
        k = file[len("frame_"):-len(".png")] if file.startswith("frame_") and file.endswith(".png") else ""
        if seq is None or not (k.isdigit() and len(k) == 4 and int(k) < seq.frames):
            raise HttpError(404, f"nothing at /blind/{code}/{file}")
        data = strip_png_text(seq.frame_path(int(k)).read_bytes())
        self._send_bytes(200, b"" if head else data, "image/png", head, length=len(data), cache="no-cache")

    def _send_file(self, path: Path, head: bool) -> None:
        ctype = _MEDIA_TYPES.get(path.suffix.lower()) or "application/octet-stream"
        self._send_bytes(200, b"" if head else path.read_bytes(), ctype, head, length=path.stat().st_size,
                         cache="no-cache")

    def _send_json(self, status: int, body: Any) -> None:
        data = json.dumps(body, allow_nan=False).encode("utf-8")
        self._send_bytes(status, data, "application/json", False, cache="no-store")

    def _send_bytes(self, status: int, data: bytes, ctype: str, head: bool, length: int | None = None,
                    cache: str = "no-store", disposition: str | None = None) -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        if disposition:
            self.send_header("Content-Disposition", disposition)
        self.send_header("Content-Length", str(len(data) if length is None else length))
        self.send_header("Cache-Control", cache)
        self.send_header("X-Content-Type-Options", "nosniff")
        if self.close_connection:
            self.send_header("Connection", "close")
        self.end_headers()
        if not head and data:
            self.wfile.write(data)


def strip_png_text(data: bytes) -> bytes:
    """A PNG without its text chunks (tEXt, zTXt, iTXt: where impress writes a frame's variant, weights
    and source), every other chunk as it was."""
    import struct

    sig = b"\x89PNG\r\n\x1a\n"
    if not data.startswith(sig):
        raise ValueError("not a PNG")
    out, at = [sig], len(sig)
    while at + 8 <= len(data):
        (n,) = struct.unpack(">I", data[at:at + 4])
        kind, end = data[at + 4:at + 8], at + 12 + n
        if kind not in (b"tEXt", b"zTXt", b"iTXt"):
            out.append(data[at:end])
        at = end
    return b"".join(out)


def _clean(summary: Mapping[str, Mapping[str, float]]) -> dict[str, dict[str, float | None]]:
    """A rating summary as JSON can carry it (NaN -> null)."""
    import math

    return {s: {k: (None if isinstance(x, float) and not math.isfinite(x) else x) for k, x in d.items()}
            for s, d in summary.items()}


def make_server(library_dir: str | os.PathLike, *, review_dir: str | os.PathLike | None = None,
                db: str | os.PathLike | None = None, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                size: tuple[int, int] = (256, 256), fps: float | None = None, camera: str | None = None,
                follow: bool | None = None, blind: bool = False) -> ReviewServer:
    """The review server of the library (not yet serving: call serve_forever), its sequences rendered
    where missing (impress.render.sequences), its database opened and migrated; `blind`: a rating
    study's session (the module's docstring). InputError for a bad library, database or address."""
    lib = read_library(library_dir)
    out = Path(review_dir) if review_dir is not None else lib.dir / "review"
    sequences = review_sequences(lib, out, size=size, fps=fps, camera=camera, follow=follow)
    database = ReviewDB.open(db, lib.dir)
    try:
        return ReviewServer((host, int(port)), lib, out, sequences, database, blind=blind)
    except OSError as exc:
        database.close()
        hint = " (choose another with --port, or --port 0 for any free one)" if exc.errno in (98, 48) else ""
        raise InputError(f"cannot listen on {host}:{port}: {exc.strerror or exc}{hint}") from None


def serve(library_dir: str | os.PathLike, *, ready: Callable[[ReviewServer], None] | None = None, **options: Any
          ) -> None:
    """Serve the library's review until interrupted (Ctrl-C or SIGTERM); `ready` is called once it
    listens (the console prints the URL). The database is closed on the way out."""
    server = make_server(library_dir, **options)
    stop = threading.Event()

    def on_term(signum, frame):  # noqa: ARG001
        if not stop.is_set():
            stop.set()
            threading.Thread(target=server.shutdown, daemon=True).start()

    previous = signal.signal(signal.SIGTERM, on_term) if threading.current_thread() is threading.main_thread() else None
    try:
        if ready is not None:
            ready(server)
        server.serve_forever(poll_interval=0.2)
    except KeyboardInterrupt:
        print("", file=sys.stderr)
    finally:
        server.server_close()
        server.db.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
