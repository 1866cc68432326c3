"""The review server (`impress review LIB --serve`) driven as reviewers use it: real headless Chromium
(the DevTools-pipe client of test_review.py) against the real server process, on SQLite and on a real
PostgreSQL server; playback at the motion's own time; bad requests; a server SIGKILLed while it is
being written to; the OTIO dailies timeline read back with opentimelineio.

The library is built once for the module: the bundled Bandai walks, the standard, sad and happy at
w = 1 and one mix, renders at 48x48 and 10 frames a second (--fps: sad_p100, 150 frames at 30 fps,
becomes 50 frames that still last 5 s)."""

from __future__ import annotations

import base64
import csv
import http.client
import io
import json
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from impress import sample_data
from impress.render.images import read_image
from test_review import CHROMIUM, Chromium, page_errors

ROOT = Path(__file__).resolve().parents[1]
SPEC = """name = "walker"
standard = "{d}/dataset-1_walk_normal_001.bvh"
weights = [1.0]
[impressions]
sad = "{d}/dataset-1_walk_sad_001.bvh"
happy = "{d}/dataset-1_walk_happy_001.bvh"
[[mix]]
name = "bittersweet"
weights = {{ sad = 0.5, happy = 0.3 }}
[render]
size = [48, 48]
fps = 10
review = false
"""


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> Path:
    from impress.batch.library import build_library

    base = tmp_path_factory.mktemp("served")
    bandai = Path(sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh")).parent
    spec = base / "walker.toml"
    spec.write_text(SPEC.format(d=bandai.as_posix()))
    build_library(spec, base / "walker", scheduler="serial", features=False, progress=False)
    return base / "walker"


def _fresh_db(library: Path, tmp_path: Path, backend: str, request) -> list[str]:
    """--db arguments for a database of this test's own (a copy of the library would cost a rebuild)."""
    if backend == "sqlite":
        return ["--db", str(tmp_path / "review.sqlite")]
    return ["--db", request.getfixturevalue("postgres_url")]


class Server:
    """`impress review LIB --serve` in its own process; its URL from the line it prints when it listens."""

    def __init__(self, library: Path, *args: str, port: int = 0) -> None:
        self.args = [sys.executable, "-m", "impress.cli", "review", str(library), "--serve", "--port", str(port), *args]
        self.proc = subprocess.Popen(self.args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        ready, _, _ = select.select([self.proc.stdout], [], [], 120)
        line = self.proc.stdout.readline() if ready else ""
        if "serving" not in line:
            self.proc.kill()
            raise AssertionError(f"the server did not start: {line!r} {self.proc.stderr.read()}")
        self.url = line.split(" at ", 1)[1].split()[0]
        self.port = int(self.url.rstrip("/").rsplit(":", 1)[1])

    def stop(self, sig: int = signal.SIGTERM) -> int:
        self.proc.send_signal(sig)
        rc = self.proc.wait(30)
        self.proc.stdout.close()
        self.proc.stderr.close()
        return rc

    def call(self, method: str, path: str, body=None, headers=None) -> tuple[int, dict]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=30)
        data = json.dumps(body).encode() if body is not None and not isinstance(body, bytes) else body
        h = {"Content-Type": "application/json"} if data is not None else {}
        conn.request(method, path, body=data, headers={**h, **(headers or {})})
        r = conn.getresponse()
        raw = r.read()
        conn.close()
        return r.status, json.loads(raw) if raw and r.getheader("Content-Type") == "application/json" else {}


# ---- the browser ----------------------------------------------------------------------------------------
class Page:
    """One page in its own browser context (its own localStorage: another reviewer)."""

    def __init__(self, browser: Chromium, url: str) -> None:
        self.b = browser
        ctx = browser.send("Target.createBrowserContext")["browserContextId"]
        target = browser.send("Target.createTarget", {"url": "about:blank", "browserContextId": ctx})["targetId"]
        self.s = browser.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            browser.send(f"{domain}.enable", session=self.s)
        self.open(url)

    def open(self, url: str) -> None:
        self.b.events = [m for m in self.b.events if not (m.get("sessionId") == self.s
                                                          and m.get("method") == "Page.loadEventFired")]
        self.b.send("Page.navigate", {"url": url}, session=self.s)
        self.b.wait_event("Page.loadEventFired", self.s)
        if url != "about:blank":
            self.wait("document.body.dataset.ready === '1'")

    def js(self, expr: str, wait_promise: bool = True):
        r = self.b.send("Runtime.evaluate", {"expression": expr, "awaitPromise": wait_promise, "returnByValue": True},
                        session=self.s)
        if "exceptionDetails" in r:
            raise AssertionError(f"{expr}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait(self, expr: str, timeout: float = 30.0):
        end = time.monotonic() + timeout
        while True:
            got = self.js(expr)
            if got:
                return got
            if time.monotonic() > end:
                raise AssertionError(f"timed out waiting for {expr}")
            time.sleep(0.05)

    def set_reviewer(self, name: str) -> None:
        self.js(f"const r = document.getElementById('reviewer'); r.value = {json.dumps(name)}; "
                "r.dispatchEvent(new Event('change'))")

    def select(self, *names: str) -> None:
        for n in names:
            self.js(f"document.querySelector('[data-select={n}]').click()")
        self.wait(f"document.querySelectorAll('.player[data-loaded=\"1\"]').length === {len(names)}")

    def focus(self, name: str) -> None:
        self.js(f"document.querySelector('[data-focus={name}]').click()")
        self.wait(f"document.getElementById('panel').dataset.variant === '{name}'")

    def frames(self) -> dict[str, int]:
        return dict(self.js("[...document.querySelectorAll('.player')].map(p => [p.dataset.variant, "
                            "Number(p.dataset.frame)])"))

    def canvas(self, name: str) -> np.ndarray:
        url = self.js(f"document.querySelector('.player[data-variant={name}] canvas').toDataURL('image/png')")
        import tempfile

        with tempfile.NamedTemporaryFile(suffix=".png") as f:
            f.write(base64.b64decode(url.split(",", 1)[1]))
            f.flush()
            return read_image(f.name)[0][..., :3]

    def errors(self) -> list[tuple]:
        return page_errors(self.b.events, self.s, canceled=False)  # a scrubbing player cancels its loads


@pytest.fixture
def browser():
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM}: run tools/system_deps.sh as root (make test does)")
    b = Chromium()
    try:
        yield b
    finally:
        b.close()


WRITES = 8  # notes (and ratings) each of two reviewers writes at once


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_two_reviewers_in_the_browser(library, tmp_path, backend, request, browser):
    """Select two variants, play them in step, scrub, check both players show that frame (the frame
    file's pixels); a note, a status and ratings; two reviewers writing at once; restart the server and
    find everything again; no console error anywhere."""
    db = _fresh_db(library, tmp_path, backend, request)
    server = Server(library, *db)
    try:
        ana = Page(browser, server.url)
        ana.set_reviewer("ana")
        ana.select("sad_p100", "happy_p100")
        ana.js("document.getElementById('play').click()")
        ana.wait("Number(document.getElementById('scrub').value) >= 6")
        moving = ana.js("[...document.querySelectorAll('.player')].map(p => Number(p.dataset.frame))")
        ana.js("document.getElementById('play').click()")  # pause
        assert min(moving) >= 1 and len(set(moving)) == 1, moving  # in step while both are in their first loop
        ana.js("const s = document.getElementById('scrub'); s.value = 17; s.dispatchEvent(new Event('input'))")
        ana.wait("[...document.querySelectorAll('.player')].every(p => p.dataset.frame === '17')")
        assert ana.frames() == {"sad_p100": 17, "happy_p100": 17}
        assert ana.js("document.getElementById('counter').textContent").startswith("frame 17 / 50 · 1.70")
        for name in ("sad_p100", "happy_p100"):
            want, _ = read_image(library / "renders" / name / "frame_0017.png")
            assert np.abs(ana.canvas(name) - want[..., :3]).max() <= 1.5 / 255, name
        # a note at the frame, a status, ratings
        ana.focus("sad_p100")
        ana.js("document.getElementById('note-body').value = 'the sad walk drags its feet'; "
               "document.getElementById('add-note').click()")
        ana.wait("[...document.querySelectorAll('#notes li')].some(li => li.textContent.includes('drags its feet') "
                 "&& li.textContent.includes('at frame 17'))")
        ana.js("document.querySelector('#status-buttons [data-status=approved]').click()")
        ana.wait("document.getElementById('status-now').textContent.startsWith('approved by ana')")
        ana.js("document.querySelector('input[name=rate-brightness][value=\"2\"]').click(); "
               "document.querySelector('input[name=rate-weight][value=\"6\"]').click(); "
               "document.getElementById('save-ratings').click()")
        ana.wait("document.getElementById('ratings-state').textContent === 'saved 2 ratings'")
        # two reviewers writing at once
        ben = Page(browser, server.url)
        ben.set_reviewer("ben")
        ben.focus("sad_p100")
        burst = """(async () => {{
            for (let k = 0; k < {n}; k++) {{
              document.getElementById('note-body').value = `note ${{k}} from {who}`;
              document.getElementById('add-note').click();
              document.querySelector(`input[name=rate-vigor][value="${{1 + k % 7}}"]`).click();
              document.getElementById('save-ratings').click();
              await new Promise(r => setTimeout(r, 0));
            }}
        }})()"""
        for page, who in ((ana, "ana"), (ben, "ben")):
            page.js(burst.format(n=WRITES, who=who), wait_promise=False)
        want = {"the sad walk drags its feet"} | {f"note {k} from {w}" for k in range(WRITES) for w in ("ana", "ben")}
        for page in (ana, ben):
            page.wait(f"document.querySelectorAll('#notes li').length === {len(want)}")
        status, doc = server.call("GET", "/api/variants/sad_p100")
        assert status == 200 and {n["body"] for n in doc["notes"]} == want and len(doc["notes"]) == len(want)
        assert doc["ratings"]["vigor"]["n"] == 2 and doc["ratings"]["brightness"] == {"mean": 2.0, "sd": None, "n": 1}
        errors = ana.errors() + ben.errors()
        # restart: the pages leave, the server stops and starts again on the same port and database
        for page in (ana, ben):
            page.open("about:blank")
        assert server.stop() == 0
        server = Server(library, *db, port=server.port)
        ana.open(server.url)
        ana.focus("sad_p100")
        ana.wait(f"document.querySelectorAll('#notes li').length === {len(want)}")
        assert ana.js("document.getElementById('reviewer').value") == "ana"
        assert ana.js("document.getElementById('status-now').textContent").startswith("approved by ana")
        mine = ana.js("[...document.querySelectorAll('#ratings input:checked')].map(r => [r.name, r.value])")
        vigor = str(1 + (WRITES - 1) % 7)  # the last of ana's quick saves
        assert sorted(mine) == [["rate-brightness", "2"], ["rate-vigor", vigor], ["rate-weight", "6"]]
        notes = ana.js("[...document.querySelectorAll('#notes li .body')].map(b => b.textContent)")
        assert set(notes) == want
        assert ana.js("document.querySelector('[data-status=sad_p100]').textContent") == "approved"
        assert errors + ana.errors() + ben.errors() == []
    finally:
        server.stop()


def test_playback_lasts_the_motion_time(library, tmp_path, browser, request):
    """sad_p100: 150 frames at 30 fps (5 s), rendered at 10 fps, plays one loop in 5 s, within one
    frame of the motion (1/30 s). Measured in the page: every frame the player shows is logged with the
    page's clock; the loop's period is the line through them."""
    doc = json.loads((library / "library.json").read_text())
    sad = next(v for v in doc["variants"] if v["name"] == "sad_p100")
    assert (sad["frames"], sad["fps"]) == (150, 30.0) and len(sad["renders"]["frames"]) == 50
    server = Server(library, *_fresh_db(library, tmp_path, "sqlite", request))
    try:
        page = Page(browser, server.url)
        page.select("sad_p100")
        page.js("window.shown = []; new MutationObserver(() => window.shown.push([performance.now(), "
                "Number(document.querySelector('.player').dataset.frame)])).observe("
                "document.querySelector('.player'), {attributes: true, attributeFilter: ['data-frame']}); "
                "document.getElementById('play').click()")
        time.sleep(6.0)
        page.js("document.getElementById('play').click()")
        shown = np.array(page.js("window.shown"))
        assert page.errors() == []
    finally:
        server.stop()
    t, k = shown[:, 0] / 1000.0, shown[:, 1]
    wraps = np.flatnonzero(np.diff(k) < 0)
    assert len(wraps) == 1, k  # one loop ended within the 6 s
    unwrapped = k + 50 * (np.arange(len(k)) > wraps[0])
    slope = np.polyfit(t, unwrapped, 1)[0]  # frames a second, as played
    assert abs(50 / slope - 150 / 30.0) <= 1 / 30.0
    # and frame 1 came back after the motion's time: within one motion frame, and one display refresh
    ones = t[k == 1]
    assert len(ones) == 2 and abs(ones[1] - ones[0] - 5.0) <= 1 / 30.0 + 1 / 60.0


# ---- requests -----------------------------------------------------------------------------------------
@pytest.fixture
def inproc(library, tmp_path):
    from impress.render.server import make_server

    srv = make_server(library, db=tmp_path / "review.sqlite", port=0)
    th = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    th.start()
    yield srv
    srv.shutdown()
    srv.server_close()
    srv.db.close()


def _call(srv, method, path, body=None, headers=None, raw=None):
    conn = http.client.HTTPConnection("127.0.0.1", srv.server_address[1], timeout=30)
    data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
    h = {"Content-Type": "application/json"} if data is not None else {}
    conn.request(method, path, body=data, headers={**h, **(headers or {})})
    r = conn.getresponse()
    out = r.read()
    conn.close()
    return r.status, (json.loads(out) if r.getheader("Content-Type") == "application/json" and out else out)


def test_bad_requests_get_a_clear_4xx_and_change_nothing(inproc):
    srv = inproc
    assert srv.server_address[0] == "127.0.0.1"
    ok = {"author": "ana", "body": "fine"}
    bad = [
        ("POST", "/api/variants/nope/notes", ok, None, None, 404, "no variant 'nope'"),
        ("PUT", "/api/variants/nope/ratings", {"rater": "ana", "values": {"weight": 3}}, None, None, 404, "no variant"),
        ("PUT", "/api/variants/sad_p100/ratings", {"rater": "ana", "values": {"weight": 3, "vigor": 8}}, None, None,
         400, "vigor = 8"),
        ("PUT", "/api/variants/sad_p100/ratings", {"rater": "ana", "values": {"weight": 0}}, None, None, 400, "1 to 7"),
        ("PUT", "/api/variants/sad_p100/ratings", {"rater": "ana", "values": {"gloom": 3}}, None, None, 400,
         "no impression scale"),
        ("POST", "/api/variants/sad_p100/notes", {"author": "ana", "body": "x" * 4001}, None, None, 413,
         "at most 4000"),
        ("POST", "/api/variants/sad_p100/notes", None, None, b"x" * (65 * 1024), 413, "at most 65536 bytes"),
        ("POST", "/api/variants/sad_p100/notes", None, None, b"{not json", 400, "not JSON"),
        ("POST", "/api/variants/sad_p100/notes", None, {"Content-Type": "text/plain"}, b'{"author": "a"}', 415,
         "application/json"),
        ("POST", "/api/variants/sad_p100/status", {"author": "ana", "status": "great"}, None, None, 400,
         "status must be one of"),
        ("POST", "/api/variants/sad_p100/notes", ok, {"Origin": "http://evil.example"}, None, 403, "another site"),
        ("GET", "/api/library", None, {"Host": "evil.example"}, None, 403, "answers requests for"),
        ("DELETE", "/api/variants/sad_p100/notes", None, None, b"", 405, "not allowed"),
        ("GET", "/renders/../library.json", None, None, None, 404, "nothing at"),
        ("GET", "/renders/%2e%2e/review.sqlite", None, None, None, 404, "nothing at"),
        ("GET", "/review/../../etc/passwd", None, None, None, 404, "nothing at"),
        ("GET", "/api/nothing", None, None, None, 404, "no such API route"),
    ]
    for method, path, body, headers, raw, status, message in bad:
        got, doc = _call(srv, method, path, body, headers, raw)
        assert (got, message in doc.get("error", "")) == (status, True), (method, path, got, doc)
    lib = srv.lib.name
    assert srv.db.notes(lib) == [] and srv.db.ratings(lib) == [] and srv.db.statuses(lib) == []
    # and the good ones go through
    assert _call(srv, "POST", "/api/variants/sad_p100/notes", ok)[0] == 201
    status, doc = _call(srv, "PUT", "/api/variants/sad_p100/ratings", {"rater": "ana", "values": {"weight": 3}})
    assert status == 200 and doc["mine"] == {"weight": 3}
    status, text = _call(srv, "GET", "/api/ratings.csv")  # every rating, for the study's statistics
    rows = list(csv.DictReader(io.StringIO(text.decode("utf-8"))))
    assert status == 200 and [(r["variant"], r["rater"], r["scale"], r["value"], r["current"]) for r in rows] == [
        ("sad_p100", "ana", "weight", "3", "1")]
    assert (rows[0]["weight:sad"], rows[0]["low"], rows[0]["high"]) == ("1", "light", "heavy")
    status, png = _call(srv, "GET", "/renders/sad_p100/frame_0000.png")
    assert status == 200 and png[:8] == b"\x89PNG\r\n\x1a\n"
    status, doc = _call(srv, "GET", "/api/library")
    seq = next(v for v in doc["variants"] if v["name"] == "sad_p100")["sequence"]
    assert (seq["frames"], seq["fps"], seq["duration_s"], seq["cycles"], seq["url"]) == (50, 10.0, 5.0, 3,
                                                                                         "/renders/sad_p100/")
    assert [s["key"] for s in doc["scales"]] == ["beauty", "brightness", "vigor", "firmness", "harmony", "weight",
                                                 "complexity", "size", "originality"]


def _strings(doc) -> list[str]:
    """Every string value in a JSON document (not its keys)."""
    if isinstance(doc, str):
        return [doc]
    items = doc.values() if isinstance(doc, dict) else doc if isinstance(doc, list) else []
    return [s for x in items for s in _strings(x)]


def test_a_blind_rating_session_names_no_variant(library, tmp_path, browser):
    """--blind: the API, the frames and the page show codes only; writes by code land under the real
    name; each rater sees only their own ratings and notes."""
    from impress.render.server import make_server

    srv = make_server(library, db=tmp_path / "review.sqlite", port=0, blind=True)
    th = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    th.start()
    try:
        names = [v.name for v in srv.lib.variants]
        status, doc = _call(srv, "GET", "/api/library")
        assert status == 200 and doc["blind"] and not any(n in text for n in names for text in _strings(doc))
        assert sorted(v["name"] for v in doc["variants"]) == [f"S{k:02d}" for k in range(1, len(names) + 1)]
        code = srv.codes["sad_p100"]
        # its frames under the code: the pixels as rendered, without the metadata that names them
        original = library / "renders" / "sad_p100" / "frame_0017.png"
        assert b"sad_p100" in original.read_bytes()
        status, png = _call(srv, "GET", f"/blind/{code}/frame_0017.png")
        assert status == 200 and b"sad_p100" not in png
        shown = tmp_path / "shown.png"
        shown.write_bytes(png)
        assert np.array_equal(read_image(shown)[0], read_image(original)[0])
        for path in ("/api/variants/sad_p100", "/renders/sad_p100/frame_0017.png", "/api/ratings.csv",
                     f"/blind/{code}/sequence.json", f"/blind/{code}/frame_0050.png", "/blind/S99/frame_0000.png"):
            assert _call(srv, "GET", path)[0] in (403, 404), path
        # writes by code, stored by name; each rater sees their own
        for rater, value in (("ana", 2), ("ben", 6)):
            status, doc = _call(srv, "PUT", f"/api/variants/{code}/ratings",
                                {"rater": rater, "values": {"weight": value}})
            assert status == 200 and doc == {"variant": code, "mine": {"weight": value}, "ratings": {}}
        status, doc = _call(srv, "POST", f"/api/variants/{code}/notes", {"author": "ana", "body": "heavy steps"})
        assert status == 201 and doc["variant"] == code
        assert sorted((r["variant"], r["rater"], r["value"]) for r in srv.db.ratings(srv.lib.name)) == [
            ("sad_p100", "ana", 2), ("sad_p100", "ben", 6)]
        _, ana = _call(srv, "GET", f"/api/variants/{code}?rater=ana")
        _, ben = _call(srv, "GET", f"/api/variants/{code}?rater=ben")
        assert [n["body"] for n in ana["notes"]] == ["heavy steps"] and ana["mine"] == {"weight": 2}
        assert ben["notes"] == [] and ben["mine"] == {"weight": 6} and ana["ratings"] == ben["ratings"] == {}
        _, reviews = _call(srv, "GET", "/api/reviews?rater=ben")
        assert set(reviews) == set(srv.names) and reviews[code]["notes"] == 0
        again = make_server(library, db=tmp_path / "review.sqlite", port=0, blind=True)  # a restart keeps the codes
        again.server_close()
        again.db.close()
        assert again.codes == srv.codes
        # the page: codes only, no console error
        page = Page(browser, srv.url)
        page.set_reviewer("ana")
        page.select(code)
        page.focus(code)
        page.wait("document.querySelectorAll('#notes li').length === 1")
        text = page.js("document.body.innerText")
        assert code in text and not any(n in text for n in names), text
        assert page.js("document.getElementById('ratings-csv').hidden") is True
        assert page.errors() == []
    finally:
        srv.shutdown()
        srv.server_close()
        srv.db.close()


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_a_server_killed_mid_write_keeps_every_acknowledged_write(library, tmp_path, backend, request):
    """Four clients write notes and ratings as fast as the server takes them; the server is SIGKILLed
    among the writes. Every note it acknowledged is in the database afterwards, and every rating is the
    last one acknowledged or the one in flight when it died."""
    from impress.analysis.reviewdb import ReviewDB

    db = _fresh_db(library, tmp_path, backend, request)
    server = Server(library, *db)
    acked: dict[str, list[str]] = {}
    last: dict[str, tuple[int | None, int]] = {}  # rater -> (last acknowledged value, the one in flight)
    stop = threading.Event()

    def client(who: str) -> None:
        conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
        mine = acked.setdefault(who, [])
        k = 0
        try:
            while not stop.is_set() and k < 2000:
                nid = f"{who}-{k:06d}"
                body = json.dumps({"id": nid, "author": who, "body": f"note {k}"})
                conn.request("POST", "/api/variants/sad_p100/notes", body=body,
                             headers={"Content-Type": "application/json"})
                r = conn.getresponse()
                r.read()
                if r.status == 201:
                    mine.append(nid)
                value = 1 + k % 7
                last[who] = (last.get(who, (None, 0))[0], value)
                conn.request("PUT", "/api/variants/sad_p100/ratings", body=json.dumps(
                    {"rater": who, "values": {"weight": value}}), headers={"Content-Type": "application/json"})
                r = conn.getresponse()
                r.read()
                if r.status == 200:
                    last[who] = (value, value)
                k += 1
        except (OSError, http.client.HTTPException):
            pass  # the server died under us

    threads = [threading.Thread(target=client, args=(f"r{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    end = time.monotonic() + 30
    while sum(len(v) for v in acked.values()) < 60 and time.monotonic() < end:
        time.sleep(0.01)
    assert server.stop(signal.SIGKILL) == -signal.SIGKILL
    stop.set()
    for t in threads:
        t.join(30)
    total = sum(len(v) for v in acked.values())
    assert total >= 60
    target = db[1]
    with ReviewDB.open(target) as store:
        if store.target.kind == "sqlite":
            with store.pool.connection() as c:
                assert c.execute("PRAGMA integrity_check") == [("ok",)]
        ids = {n["id"] for n in store.notes("walker", "sad_p100")}
        assert set().union(*map(set, acked.values())) <= ids
        ratings = {r["rater"]: r["value"] for r in store.ratings("walker", "sad_p100")}
    for who, (done, flying) in last.items():
        if done is not None:
            assert ratings[who] in (done, flying), (who, ratings.get(who), done, flying)


def test_otio_timeline_of_the_dailies(library, tmp_path, run_cli):
    from urllib.parse import unquote, urlsplit

    import opentimelineio as otio
    from impress.analysis.reviewdb import ReviewDB

    doc = json.loads((library / "library.json").read_text())
    shas = {v["name"]: v["sha256"] for v in doc["variants"]}
    db = tmp_path / "review.sqlite"
    with ReviewDB.open(db) as store:
        store.set_status("walker", "sad_p100", shas["sad_p100"], "ana", "approved")
        store.add_note("walker", "sad_p100", shas["sad_p100"], "ana", "the left foot drags", frame=12)
        store.set_ratings("walker", "sad_p100", shas["sad_p100"], "ob1", {"brightness": 2})
        store.set_ratings("walker", "sad_p100", shas["sad_p100"], "ob2", {"brightness": 3})
    out = tmp_path / "dailies.otio"
    rc, stdout, err = run_cli("review", library, "--otio", out, "--db", db)
    assert rc == 0, err
    assert stdout.strip() == str(out)
    timeline = otio.adapters.read_from_file(str(out))
    clips = list(timeline.find_clips())
    assert [c.name for c in clips] == [v["name"] for v in doc["variants"]]
    for clip, v in zip(clips, doc["variants"], strict=True):
        ref = clip.media_reference
        assert isinstance(ref, otio.schema.ImageSequenceReference)
        n = len(v["renders"]["frames"])
        assert ref.number_of_images_in_sequence() == n and ref.rate == 10.0
        assert clip.duration().to_seconds() == pytest.approx(n / 10.0)
        for k in range(n):
            path = Path(unquote(urlsplit(ref.target_url_for_image_number(k)).path))
            assert path.is_file() and path == (library / v["renders"]["frames"][k]).resolve()
        meta = clip.metadata["impress"]
        assert list(meta["impressions"]) == v["impressions"] and list(meta["weights"]) == v["weights"]
        assert meta["tempo"]["fundamental_hz"] == pytest.approx(v["fundamental_hz"])
        assert meta["tempo"]["motion_frames"] == v["frames"] and meta["tempo"]["duration_s"] == pytest.approx(n / 10)
    sad = clips[[c.name for c in clips].index("sad_p100")]
    review = sad.metadata["impress"]["review"]
    assert (review["status"], review["status_by"], review["notes"]) == ("approved", "ana", 1)
    assert dict(review["ratings"]["brightness"]) == {"mean": 2.5, "sd": pytest.approx(0.5**0.5), "n": 2}
    (marker,) = sad.markers
    assert marker.marked_range.start_time.to_frames() == 12 and "left foot" in marker.metadata["impress"]["note"]
    assert clips[0].metadata["impress"]["review"]["status"] == "pending"
    rc, _, err = run_cli("review", library, "--otio", tmp_path / "x.json")
    assert rc == 2 and "must end in .otio" in err


def test_the_server_listens_on_localhost_unless_told(library, tmp_path):
    from impress.render.server import make_server

    srv = make_server(library, db=tmp_path / "r.sqlite", port=0)
    try:
        assert srv.server_address[0] == "127.0.0.1" and srv.allowed_hosts() == {"127.0.0.1", "localhost", "[::1]"}
    finally:
        srv.server_close()
        srv.db.close()
    from impress.cli import build_parser

    args = build_parser().parse_args(["review", str(library), "--serve"])
    assert (args.host, args.port) == ("127.0.0.1", 8765)
