"""The review page: a small library built here from real walks (capture layers + library.json per the
LIBRARY_DIR contract), its contact sheet checked against the library, and the page opened in a real
headless Chromium over the DevTools protocol (on a pipe, no server, no extra package): no console
errors, and every image it references exists and decodes."""

from __future__ import annotations

import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from impress.batch.manifest import read_library
from impress.batch.spec import variant_name
from impress.formats.bvh import read_bvh
from impress.render.images import gif_frame_count, read_image, read_meta, write_gif
from impress.render.review import sheet_grid, weight_label, write_review
from impress.usd.impression import write_blend_layer
from impress.usd.skel import read_capture_layer, write_capture_layer
from scipy.spatial.transform import Rotation

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
BANDAI = "bandai/dataset-1_walk_{}_001.bvh"
WEIGHTS = {"sad": [0.5, 1.0], "happy": [-0.5, 1.0, 1.5]}
STEPS = 4


def _blend(std, other, w):
    """A stand-in for a spectral blend (the page does not care how a variant was made): per-joint
    rotations slerped/extrapolated from the standard toward `other` by w, translations likewise."""
    r0 = Rotation.from_quat(std.rotations.reshape(-1, 4))
    r1 = Rotation.from_quat(other.rotations.reshape(-1, 4))
    q = (r0 * Rotation.from_rotvec((r0.inv() * r1).as_rotvec() * w)).as_quat().reshape(std.rotations.shape)
    return std.with_arrays(std.translations + w * (other.translations - std.translations), q)


def make_library(d: Path, bvh_path) -> Path:
    (d / "variants").mkdir(parents=True)
    std = read_bvh(bvh_path(BANDAI.format("normal")))[:60:3]
    entries = []

    def add(name, motion, kind, imps, ws, hz):
        layer = f"variants/{name}.usdc"
        if kind == "standard":
            write_capture_layer(motion, d / layer, name="walker")
        else:
            write_blend_layer(motion, {"names": imps, "weights": ws, "frequency": hz}, d / layer, name="walker")
        entries.append({"name": name, "kind": kind, "impressions": imps, "weights": ws, "layer": layer,
                        "sha256": "0" * 64, "fundamental_hz": hz, "fundamental_hz_standard": 0.9,
                        "frames": motion.num_frames, "fps": motion.fps, "clamped": 3 if name == "happy_p150" else 0})

    add("standard", std, "standard", [], [], 0.9)
    others = {}
    for imp, weights in WEIGHTS.items():
        others[imp] = read_bvh(bvh_path(BANDAI.format(imp)))[:60:3]
        for w in weights:
            add(variant_name(imp, w), _blend(std, others[imp], w), "impression", [imp], [w], 0.9 + 0.05 * w)
    mix = _blend(_blend(std, others["sad"], 0.5), others["happy"], 0.25)
    add("sad_happy_mix", mix, "mix", ["sad", "happy"], [0.5, 0.5], 0.95)
    doc = {"format": "impress-library/1", "name": "walker", "root": "walker.usda", "spec": "walker.toml",
           "units": "cm", "inputs": {"standard": {"path": "normal.bvh", "sha256": "0"}}, "variants": entries}
    (d / "library.json").write_text(json.dumps(doc, indent=1))
    # the features table a real library writes (impress.batch runs impress.analysis): the page plots it
    from impress.analysis import make_row, write_table

    rows = [make_row(read_capture_layer(d / v["layer"]), input=v["layer"], variant=v["name"], kind=v["kind"],
                     impressions=v["impressions"], weights=v["weights"]) for v in entries]
    write_table(rows, d / "features.csv")
    return d


@pytest.fixture(scope="module")
def review(tmp_path_factory, bvh_path):
    lib = make_library(tmp_path_factory.mktemp("lib") / "walker", bvh_path)
    return lib, write_review(lib, size=96, steps=STEPS)


class _Refs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.images, self.rows = [], []

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.images.append(dict(attrs)["src"])


def test_sheet_grid_and_labels_match_the_library(review):
    """Rows = impressions then the mixes, columns = weights with w = 0 (the standard) among them."""
    lib, page = review
    sheet = page.parent / "sheet.png"
    meta = read_meta(sheet)["sheet"]
    assert meta["row_labels"] == ["sad", "happy", "mixes"]
    assert meta["col_labels"] == ["w = -0.50", "w = +0.00", "w = +0.50", "w = +1.00", "w = +1.50"]
    expect = {("sad", 0.5): "sad_p050", ("sad", 1.0): "sad_p100", ("happy", -0.5): "happy_m050",
              ("happy", 1.0): "happy_p100", ("happy", 1.5): "happy_p150", ("sad", 0.0): "standard",
              ("happy", 0.0): "standard", ("mixes", -0.5): "sad_happy_mix"}  # mixes fill from the left
    cols = [-0.5, 0.0, 0.5, 1.0, 1.5]
    for r, imp in enumerate(meta["row_labels"]):
        for c, w in enumerate(cols):
            cell = meta["cells"][r][c]
            name = expect.get((imp, w))
            if name is None:
                assert cell is None
            else:
                label = "standard" if name == "standard" else name if imp == "mixes" else f"{name}  (w = {w:+.2f})"
                assert cell["label"] == label
                assert Path(cell["image"]) == page.parent / "stills" / f"{name}.png"
                still = read_meta(cell["image"])
                assert still["variant"] == name and still["weights"] == ([w] if imp != "mixes" and w else
                                                                         [0.5, 0.5] if imp == "mixes" else [])
    # the picture is that grid: its size is the layout's, captions hold text exactly where cells are full
    px, _ = read_image(sheet)
    g = meta["geometry"]
    assert px.shape[:2] == (g["height"], g["width"])
    cw, ch = g["cell"]
    for r in range(3):
        for c in range(5):
            x0, y0 = g["left"] + c * g["pitch"][0], g["top"] + r * g["pitch"][1]
            caption = px[y0 + ch:y0 + ch + g["caption"], x0:x0 + cw, :3]
            image = px[y0:y0 + ch, x0:x0 + cw, :3]
            full = meta["cells"][r][c] is not None
            assert (caption.max(axis=-1) > 0.7).any() == full  # light text on the dark caption strip
            assert (image.std() > 0.05) == full  # a rendered still, or a flat empty panel
    rows, weights, grid = sheet_grid(read_library(lib))
    assert rows == meta["row_labels"] and weights == cols
    assert [[v.name if v else None for v in row] for row in grid] == [
        [expect.get((imp, w)) for w in cols] for imp in rows]


def test_page_references_only_images_that_exist_and_decode(review):
    lib, page = review
    assert page == lib / "review" / "index.html"
    refs = _Refs()
    text = page.read_text()
    refs.feed(text)
    names = [v["name"] for v in json.loads((lib / "library.json").read_text())["variants"]]
    assert refs.images[0] == "sheet.png"
    assert [f"turntables/{n}.gif" for n in names] == [s for s in refs.images if s.startswith("turntables/")]
    assert {"plots/sad.png", "plots/happy.png", "plots/features.png", "plots/feet.png"} <= set(refs.images)
    for src in refs.images:
        path = page.parent / src
        assert path.is_file(), src
        px, _ = read_image(path)
        assert px.size and np.isfinite(px).all()
    for n in names:
        assert gif_frame_count(page.parent / "turntables" / f"{n}.gif") == STEPS
        assert f"<td>{n}</td>" in text
    row = next(line for line in text.splitlines() if "<td>happy_p150</td>" in line)
    assert "<td>happy</td>" in row and "+1.50" in row and ">0.975<" in row and ">3</td>" in row  # f0, clamped


def test_page_loads_in_headless_chromium_without_errors(review):
    _, page = review
    images, errors = load_in_chromium(page.as_uri())
    assert errors == []
    refs = _Refs()
    refs.feed(page.read_text())
    # sheet, 7 turntables, 2 joint-angle plots, the features and the feet against weight
    assert [im["src"] for im in images] == refs.images and len(images) == 1 + 7 + 2 + 2
    assert refs.images[-2:] == ["plots/features.png", "plots/feet.png"]
    bad = [im for im in images if not im["ok"]]
    assert bad == []
    assert all(im["width"] > 0 for im in images)


def test_the_browser_check_catches_a_broken_page(tmp_path):
    page = tmp_path / "broken.html"
    page.write_text('<!DOCTYPE html><html><head><link rel="icon" href="data:,"></head><body>'
                    '<img src="missing.png"><script>console.error("boom")</script></body></html>')
    images, errors = load_in_chromium(page.as_uri())
    assert [im["ok"] for im in images] == [False]
    kinds = {e[0] for e in errors}
    assert {"console", "log"} <= kinds, errors


def test_review_reuses_the_library_renders(tmp_path, bvh_path, run_cli):
    lib = make_library(tmp_path / "walker", bvh_path)
    (lib / "renders" / "standard").mkdir(parents=True)
    frames = [np.full((40, 40, 3), v, np.uint8) for v in (30, 200)]
    write_gif(lib / "renders" / "standard.gif", frames, 5)
    from impress.render.images import write_png

    write_png(lib / "renders" / "standard" / "frame_0000.png", frames[0], {"variant": "standard"})
    # fewer variants keep it quick
    doc = json.loads((lib / "library.json").read_text())
    doc["variants"] = [v for v in doc["variants"] if v["name"] in ("standard", "sad_p100")]
    (lib / "library.json").write_text(json.dumps(doc))
    rc, out, err = run_cli("review", lib, "-o", tmp_path / "rev", "--size", "64", "--steps", "2",
                           "--joints", "UpperLeg_L,LowerLeg_L")
    assert rc == 0, err
    rev = tmp_path / "rev"
    assert Path(out.strip()) == rev / "index.html"
    assert (rev / "turntables" / "standard.gif").read_bytes() == (lib / "renders" / "standard.gif").read_bytes()
    assert gif_frame_count(rev / "turntables" / "sad_p100.gif") == 2
    assert "UpperLeg_L, LowerLeg_L" in (rev / "index.html").read_text()
    # a row of one: the standard at w = 0 and sad at w = 1
    assert read_meta(rev / "sheet.png")["sheet"]["col_labels"] == ["w = +0.00", "w = +1.00"]
    # cells as strips of four key poses over one cycle (1 / fundamental_hz = 1 / 0.95 s at 10 fps)
    rc, _, err = run_cli("review", lib, "-o", tmp_path / "rev2", "--size", "60", "--steps", "1", "--strips")
    assert rc == 0, err
    cell = read_meta(tmp_path / "rev2" / "sheet.png")["sheet"]["cells"][0][1]
    assert Path(cell["image"]) == tmp_path / "rev2" / "strips" / "sad_p100.png"
    px, meta = read_image(cell["image"])
    assert px.shape[1] == 4 * (px.shape[1] // 4) and px.shape[1] > 2 * px.shape[0]
    assert meta["frames"] == [round(k / 4 / 0.95 * 10) for k in range(4)] == [0, 3, 5, 8]
    assert meta["variant"] == "sad_p100"


def test_weight_labels_show_every_digit_of_a_weight():
    assert [weight_label(w) for w in (0.5, -1.0, 0.0, 1.5)] == ["w = +0.50", "w = -1.00", "w = +0.00", "w = +1.50"]
    assert [weight_label(w) for w in (0.125, -0.875, 0.0125)] == ["w = +0.125", "w = -0.875", "w = +0.0125"]


def test_review_of_a_bad_library_is_a_one_line_error(tmp_path, run_cli):
    (tmp_path / "lib").mkdir()
    rc, _, err = run_cli("review", tmp_path / "lib")
    assert rc == 2 and "no library.json" in err and err.count("\n") == 1
    rc, _, err = run_cli("review", tmp_path / "lib", "--blind")
    assert rc == 2 and "--blind is an option of the review server" in err and err.count("\n") == 1
    (tmp_path / "lib" / "library.json").write_text('{"format": "impress-library/0"}')
    rc, _, err = run_cli("review", tmp_path / "lib")
    assert rc == 2 and "library.json:format: format must be 'impress-library/1'" in err
    (tmp_path / "lib" / "library.json").write_text(json.dumps(
        {"format": "impress-library/1", "variants": [{"name": "standard", "layer": "variants/standard.usdc"}]}))
    rc, _, err = run_cli("review", tmp_path / "lib")
    assert rc == 2 and "no layer variants/standard.usdc" in err
    assert not (tmp_path / "lib" / "review" / "index.html").exists()


# ---- a small DevTools-protocol client over --remote-debugging-pipe ------------------------------------
def page_errors(events: list[dict], session: str | None = None, canceled: bool = True) -> list[tuple]:
    """The console errors and warnings, exceptions, log errors and failed loads among a page's DevTools
    events (of `session` only, when given; `canceled=False` leaves out loads the page itself cancelled)."""
    out: list[tuple] = []
    for m in events:
        if session is not None and m.get("sessionId") != session:
            continue
        method, p = m.get("method"), m.get("params", {})
        if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert", "warning"):
            out.append(("console", p["type"], [a.get("value") for a in p.get("args", [])]))
        elif method == "Runtime.exceptionThrown":
            out.append(("exception", p["exceptionDetails"].get("text")))
        elif method == "Log.entryAdded" and p["entry"]["level"] in ("error", "warning"):
            out.append(("log", p["entry"]["level"], p["entry"]["text"], p["entry"].get("url")))
        elif method == "Network.loadingFailed" and (canceled or not p.get("canceled")):
            out.append(("network", p.get("errorText")))
    return out


class Chromium:
    """Headless Chromium driven over its DevTools pipe (fd 3 in, fd 4 out, NUL-separated JSON)."""

    FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-dev-shm-usage",
             "--remote-debugging-pipe")

    def __init__(self, binary: str = CHROMIUM) -> None:
        self.profile = tempfile.mkdtemp(prefix="impress-chromium-")
        cmd_r, self._cmd_w = os.pipe()
        self._res_r, res_w = os.pipe()

        def child() -> None:  # move the pipe ends to fds 3 and 4 (via high fds: they may be 3 or 4 already)
            a = fcntl.fcntl(cmd_r, fcntl.F_DUPFD, 10)
            b = fcntl.fcntl(res_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen([binary, *self.FLAGS, f"--user-data-dir={self.profile}", "about:blank"],
                                     pass_fds=(3, 4), preexec_fn=child, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(cmd_r)
        os.close(res_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict] = []

    def send(self, method: str, params: dict | None = None, session: str | None = None, timeout: float = 30):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        while True:
            m = self._recv(end)
            if m.get("id") == self._id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})
            self.events.append(m)

    def wait_event(self, method: str, session: str, timeout: float = 30) -> dict:
        end = time.monotonic() + timeout
        for m in self.events:
            if m.get("method") == method and m.get("sessionId") == session:
                return m
        while True:
            m = self._recv(end)
            self.events.append(m)
            if m.get("method") == method and m.get("sessionId") == session:
                return m

    def _recv(self, end: float) -> dict:
        while b"\0" not in self._buf:
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError("chromium did not answer in time")
            ready, _, _ = select.select([self._res_r], [], [], left)
            if ready:
                chunk = os.read(self._res_r, 1 << 16)
                if not chunk:
                    raise RuntimeError(f"chromium closed its DevTools pipe (exit status {self.proc.poll()})")
                self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def close(self) -> None:
        try:
            self.send("Browser.close", timeout=5)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._cmd_w)
        os.close(self._res_r)
        shutil.rmtree(self.profile, ignore_errors=True)


DECODE_ALL = """Promise.all(Array.from(document.images).map(im => im.decode().then(
    () => ({src: im.getAttribute('src'), ok: im.complete && im.naturalWidth > 0, width: im.naturalWidth}),
    e => ({src: im.getAttribute('src'), ok: false, width: 0, error: String(e)}))))"""


def load_in_chromium(url: str) -> tuple[list[dict], list[tuple]]:
    """Open url in a fresh headless Chromium; return every <img>'s decode result and every console
    error/warning, uncaught exception, error log entry (failed resource loads) and failed request."""
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium at {CHROMIUM}: run tools/system_deps.sh as root (make test does)")
    browser = Chromium()
    try:
        target = browser.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        s = browser.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log", "Network"):
            browser.send(f"{domain}.enable", session=s)
        browser.send("Page.navigate", {"url": url}, session=s)
        browser.wait_event("Page.loadEventFired", s)
        result = browser.send("Runtime.evaluate", {"expression": DECODE_ALL, "awaitPromise": True,
                                                   "returnByValue": True}, session=s)
        images = result["result"]["value"]
        return images, page_errors(browser.events)
    finally:
        browser.close()


def test_joint_angle_plot_over_one_cycle(tmp_path, bvh_path):
    from impress.render.plots import busiest_joints, joint_angles, plot_joint_angles

    std = read_bvh(bvh_path(BANDAI.format("normal")))[:90]
    sad = read_bvh(bvh_path(BANDAI.format("sad")))[:90]
    joints = busiest_joints(std, 3)
    assert len(joints) == 3 and "joint_Root" not in joints
    ang, names = joint_angles(std, "LowerLeg_L")
    assert ang.shape == (90, 3) and names == ("Zrotation", "Xrotation", "Yrotation")
    out = plot_joint_angles([("standard", std), ("sad", sad), ("sad_p050", _blend(std, sad, 0.5))], joints,
                            tmp_path / "fig6.png", cycles={"standard": 1.1, "sad": 1.3, "sad_p050": 1.2},
                            title="walk")
    px, _ = read_image(out)
    assert px.shape[0] > 300 and px.shape[1] > 600 and px[..., :3].std() > 0.05
    with pytest.raises(Exception, match="no joint named 'Tail'"):
        plot_joint_angles([("standard", std)], ["Tail"], tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_review_without_gl_is_one_line_and_writes_nothing(tmp_path, bvh_path):
    import sys

    lib = make_library(tmp_path / "walker", bvh_path)
    env = dict(os.environ, __EGL_VENDOR_LIBRARY_FILENAMES=str(tmp_path / "none.json"), PYOPENGL_PLATFORM="egl")
    proc = subprocess.run([sys.executable, "-m", "impress.cli", "review", str(lib), "--size", "32"],
                          cwd=Path(__file__).resolve().parent.parent, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and "no GL context" in proc.stderr and proc.stderr.count("\n") == 1, proc.stderr
    assert not (lib / "review").exists()
