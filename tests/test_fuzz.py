"""Fuzzing every command's inputs: BVH text, USD layers (.usda text, corrupted .usdc bytes), library spec
TOML, rig TOML, joint map TOML, glTF characters, take folders (take.json, sensors.npz), calibrations,
journals and library.json, each
mutated by hypothesis (bytes flipped, cut, spliced; numbers replaced by nan, inf, 1e300...; lines
dropped or doubled) and given to the real command, run in-process through impress.cli.main. Every run
must hold what the pipeline promises a user:

* exit status 0 or 2; on 2, exactly one line on stderr (fd 2 as well as sys.stderr), `impress CMD: error:`;
* no traceback;
* no file written outside the command's outputs (the sandbox around the inputs is hashed before and after);
* no input changed (the same hashes);
* no non-finite value in any output (USD attribute values and time samples, CSV cells, JSON numbers,
  .npz arrays), but the NaN the formats define as "none": a take's samples marked invalid, and a
  Skeleton's `impress:limits` where a joint has no limit.

The table: a Row per (command, fuzzed input). A new command is a new row (`impress character import`
with glTF bytes, `impress retarget` with a map TOML, `impress shot` with a layout TOML, `impress review
--serve`): its argv, the material file it fuzzes, a strategy for that file's bytes, and what it may
write. What the long run (tools/fuzz.py --minutes N) finds goes into the row's `examples`, which every
run replays first.

The short profile here runs a few examples per row (the whole module well under a minute); every run of
the suite replays the same ones (the 'replay' profile is derandomized, tests/conftest.py;
HYPOTHESIS_PROFILE=explore draws new ones).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from filetree import tree
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from impress.sample_data import PACKAGE_DATA

BANDAI = PACKAGE_DATA / "bvh" / "bandai"
SHORT_EXAMPLES = 4  # per row in `make test`; tools/fuzz.py runs as many as its minutes allow


# ---- the material every row starts from -----------------------------------------------------------------
def short_bvh(path: Path, frames: int) -> bytes:
    """A real Bandai walk cut to its first `frames` frames (about 4 cycles at 120)."""
    text = path.read_bytes()
    head, _, body = text.partition(b"MOTION")
    rows = [r for r in body.split(b"\n")[3:] if r.strip()][:frames]
    return head + b"MOTION\nFrames: %d\nFrame Time: 0.0333333\n" % len(rows) + b"\n".join(rows) + b"\n"


def make_material(folder: Path) -> Path:
    """Valid inputs of every kind, in `folder`: walk.bvh, sad.bvh, walk.usda, walk.usdc, spec.toml,
    rig.toml, the calibration take calib/ and the performance take/ (a journal of a real recorder run
    under take/journal/), cal.json, a small library lib/ (serial build, no renders), the bundled glTF
    character char.gltf, its asset char.usda and the joint map ret.map.toml of walk.bvh onto it."""
    from impress.batch.library import build_library
    from impress.capture.simulate import write_demo_takes
    from impress.formats.rig import default_rig_path
    from impress.ingest import ingest
    from impress.solve import calibrate, write_calibration

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "walk.bvh").write_bytes(short_bvh(BANDAI / "dataset-1_walk_normal_001.bvh", 120))
    (folder / "sad.bvh").write_bytes(short_bvh(BANDAI / "dataset-1_walk_sad_001.bvh", 120))
    ingest(folder / "walk.bvh", folder / "walk.usda")
    ingest(folder / "walk.bvh", folder / "walk.usdc")
    shutil.copy(default_rig_path(), folder / "rig.toml")
    calib, take = write_demo_takes(folder / "takes", BANDAI / "dataset-1_walk_normal_001.bvh",
                                   calibration_seconds=3.0, gloves=True)
    write_calibration(calibrate(calib), folder / "cal.json")
    _record_journal(folder / "recorded")
    (folder / "spec.toml").write_text(
        'name = "walker"\nstandard = "walk.bvh"\nweights = [0.5, -1.0]\n[impressions]\nsad = "sad.bvh"\n'
        '[blend]\ncycles = 1\n')
    build_library(folder / "spec.toml", folder / "lib", scheduler="serial", render=False, progress=False)
    from impress.usd.character import import_character
    from impress.usd.retargets import retarget_files

    shutil.copy(PACKAGE_DATA / "characters" / "CesiumMan" / "CesiumMan.gltf", folder / "char.gltf")
    import_character(folder / "char.gltf", folder / "char.usda", animations=False)
    retarget_files(folder / "walk.bvh", folder / "char.usda", folder / "ret.usdc")
    (folder / "ret.usdc").unlink()  # (its map stays: ret.map.toml)
    return folder


def _record_journal(out: Path) -> None:
    """A take recorded through the real recorder from the Flock emulator (4 sensors, 0.3 s)."""
    from impress.capture.emulators.flock import FlockEmulator
    from impress.capture.recorder import BodyOptions, record_take
    from impress.capture.records import INCH
    from impress.capture.session import stage_poses
    from impress.formats.bvh import read_bvh

    motion = read_bvh(BANDAI / "dataset-1_walk_happy_001.bvh")
    names, pos, rot, _ = stage_poses(motion, 100.0, 4, seed=2, gloves=(), transmitter="centre")
    keep = np.all(np.abs(pos) < 140 * INCH, axis=(1, 2))
    em = FlockEmulator(pos[keep][:200], rot[keep][:200], rate=100.0, ert=True, clock_scale=5.0).start()
    try:
        record_take(out, BodyOptions(em.address, sensors=4, pos_scale_in=144.0, settle_s=0.0), duration=0.3,
                    progress=False)
    finally:
        em.stop()


# ---- mutations -------------------------------------------------------------------------------------------
# A strategy draws a Mutation (small, with a readable repr: what the long run reports becomes a row's
# example as written), applied to the row's material file when the case runs.
SPECIAL_NUMBERS = ["nan", "inf", "-inf", "1e300", "-1e300", "1e309", "1e-320", "0", "-0", "-1", "1e19",
                   "99999999999999999999999", "", "x", "NaN", "0x10", "1_0", "+", ".", "1e", "--1"]
_NUMBER = re.compile(rb"-?\d+(\.\d*)?([eE][-+]?\d+)?")
_JSON_VALUES = [None, True, 0, -1, 2**63, 1e308, -1e-320, "", "nan", "../../../../x", "/etc/passwd", [], {}, "x" * 300]


@dataclass(frozen=True)
class Mutation:
    """kind: bytes | numbers | lines | json | npz; ops: what to do (see apply)."""

    kind: str
    ops: tuple

    def apply(self, base: bytes) -> bytes:
        return getattr(self, f"_{self.kind}")(base)

    def _bytes(self, base: bytes) -> bytes:  # (flip|truncate|delete|insert|repeat, offset, amount)
        data = bytearray(base)
        for kind, a, b in self.ops:
            n = len(data)
            a = a % (n + 1)
            if kind == "flip" and n:
                data[a % n] = b % 256
            elif kind == "truncate":
                del data[a:]
            elif kind == "delete":
                del data[a:a + b]
            elif kind == "insert":
                data[a:a] = bytes([b % 256]) * (1 + b % 7)
            elif kind == "repeat":
                data[a:a] = data[a:a + b]
        return bytes(data)

    def _numbers(self, base: bytes) -> bytes:  # (index of a number in the text, its replacement)
        spans = [m.span() for m in _NUMBER.finditer(base)]
        if not spans:
            return base
        chosen = {i % len(spans): text for i, text in self.ops}
        out, last = [], 0
        for i, (a, b) in enumerate(spans):
            if i in chosen:
                out += [base[last:a], chosen[i].encode()]
                last = b
        return b"".join(out) + base[last:]

    def _lines(self, base: bytes) -> bytes:  # (drop|double|swap, line, other line)
        out = base.split(b"\n")
        for kind, i, j in self.ops:
            i, j = i % len(out), j % len(out)
            if kind == "drop" and len(out) > 1:
                del out[i]
            elif kind == "double":
                out.insert(i, out[i])
            else:
                out[i], out[j] = out[j], out[i]
        return b"\n".join(out)

    def _json(self, base: bytes) -> bytes:  # (index of a value in document order, replacement or "DELETE")
        doc = json.loads(base)
        paths = _json_paths(doc)
        for i, value in self.ops:
            path = paths[i % len(paths)]
            node = doc
            try:
                for k in path[:-1]:
                    node = node[k]
                if value == "DELETE" and isinstance(node, dict):
                    node.pop(path[-1], None)
                else:
                    node[path[-1]] = value
            except (KeyError, IndexError, TypeError):
                continue
        return json.dumps(doc).encode()

    def _npz(self, base: bytes) -> bytes:  # (array, nan|inf|huge|flip|drop|shape|dtype, index)
        with np.load(io.BytesIO(base)) as z:
            a = {k: z[k].copy() for k in z.files}
        for name, how, where in self.ops:
            if name not in a:
                continue
            flat = a[name].reshape(-1)
            if how == "drop":
                del a[name]
            elif how == "shape":
                a[name] = flat[: max(1, flat.size // 2)]
            elif how == "dtype":
                a[name] = a[name].astype(np.int8)
            elif flat.size and a[name].dtype.kind == "f":
                k = where % flat.size
                flat[k] = {"nan": np.nan, "inf": np.inf, "huge": 1e300}.get(how, -flat[k])
            elif flat.size and a[name].dtype.kind == "b":
                flat[where % flat.size] = not flat[where % flat.size]
        buf = io.BytesIO()
        np.savez(buf, **a)
        return buf.getvalue()


def _json_paths(doc) -> list[tuple]:
    paths: list[tuple] = []

    def walk(node, path):
        if path:
            paths.append(path)
        if isinstance(node, dict):
            for k, v in node.items():
                walk(v, (*path, k))
        elif isinstance(node, list):
            for i, v in enumerate(node[:8]):
                walk(v, (*path, i))

    walk(doc, ())
    return paths or [("format",)]


def byte_mutations(base: bytes) -> st.SearchStrategy[Mutation]:
    """Bytes flipped, cut, deleted, inserted or repeated anywhere (for binary inputs and for text)."""
    op = st.tuples(st.sampled_from(["flip", "truncate", "delete", "insert", "repeat"]),
                   st.integers(0, max(len(base), 1)), st.integers(0, 300))
    return st.lists(op, min_size=1, max_size=4).map(lambda ops: Mutation("bytes", tuple(ops)))


def number_mutations(base: bytes) -> st.SearchStrategy[Mutation]:
    """Numbers of a text replaced by special values (nan, inf, 1e300, empty, garbage) or other numbers."""
    n = max(1, len(_NUMBER.findall(base)))
    value = st.sampled_from(SPECIAL_NUMBERS) | st.floats(allow_nan=True, allow_infinity=True).map(repr) | \
        st.integers(-10**12, 10**12).map(str)
    ops = st.lists(st.tuples(st.integers(0, n - 1), value), min_size=1, max_size=6)
    return ops.map(lambda o: Mutation("numbers", tuple(o)))


def line_mutations(base: bytes) -> st.SearchStrategy[Mutation]:
    """Lines dropped, doubled or swapped."""
    n = base.count(b"\n") + 1
    op = st.tuples(st.sampled_from(["drop", "double", "swap"]), st.integers(0, n - 1), st.integers(0, n - 1))
    return st.lists(op, min_size=1, max_size=3).map(lambda o: Mutation("lines", tuple(o)))


def text_mutations(base: bytes) -> st.SearchStrategy[Mutation]:
    return st.one_of(number_mutations(base), line_mutations(base), byte_mutations(base))


def json_mutations(base: bytes) -> st.SearchStrategy[Mutation]:
    """A JSON document with values replaced somewhere by another kind of value (or removed), or its
    text mutated."""
    n = len(_json_paths(json.loads(base)))
    value = st.sampled_from([*_JSON_VALUES, "DELETE"]) | st.floats() | st.integers() | st.text(max_size=8)
    ops = st.lists(st.tuples(st.integers(0, n - 1), value), min_size=1, max_size=3)
    return st.one_of(ops.map(lambda o: Mutation("json", tuple(o))), text_mutations(base))


def npz_mutations(base: bytes) -> st.SearchStrategy[Mutation]:
    """An .npz with an array changed (NaN, inf, huge values, another shape or dtype, dropped), or its
    bytes corrupted."""
    with np.load(io.BytesIO(base)) as z:
        names = sorted(z.files)
    op = st.tuples(st.sampled_from(names), st.sampled_from(["nan", "inf", "huge", "flip", "drop", "shape", "dtype"]),
                   st.integers(0, 10**6))
    return st.one_of(st.lists(op, min_size=1, max_size=2).map(lambda o: Mutation("npz", tuple(o))),
                     byte_mutations(base))


# ---- running a command and checking what it promises --------------------------------------------------------
@dataclass(frozen=True)
class Row:
    """One command on one fuzzed input. `target`: the material file the drawn Mutation changes;
    `strategy(base bytes)`: how it is drawn; `argv(inputs, out)`; `writes(inputs, out)`: the paths it
    may create or change (default: anything under `out`); `examples`: findings to replay first."""

    name: str
    target: str
    strategy: Callable[[bytes], st.SearchStrategy[Mutation]]
    argv: Callable[[Path, Path], list]
    writes: Callable[[Path, Path], list[Path]] = lambda inp, out: [out]
    examples: tuple[Mutation, ...] = ()
    slow: bool = False  # only in the long run (tools/fuzz.py): renders, review pages


def _take_outputs(inp: Path, out: Path) -> list[Path]:
    take = inp / "recorded"
    return [take / "take.json", take / "sensors.npz", take / "glove_left.npz", take / "glove_right.npz"]


ROWS: list[Row] = [
    Row("inspect-bvh", "walk.bvh", text_mutations, lambda i, o: ["inspect", i / "walk.bvh", "--json"]),
    Row("ingest-bvh", "walk.bvh", text_mutations, lambda i, o: ["ingest", i / "walk.bvh", "-o", o / "w.usdc"]),
    Row("analyze-bvh", "walk.bvh", text_mutations, lambda i, o: ["analyze", i / "walk.bvh", "-o", o / "f.csv"]),
    Row("blend-bvh", "walk.bvh", text_mutations,
        lambda i, o: ["blend", i / "walk.bvh", i / "sad.bvh", "-w", "0.5", "--cycles", "1", "-o", o / "b.usda"]),
    Row("render-bvh", "walk.bvh", text_mutations,
        lambda i, o: ["render", i / "walk.bvh", "-o", o / "r", "--turntable", "1", "--size", "16x16"], slow=True),
    Row("inspect-usda", "walk.usda", text_mutations, lambda i, o: ["inspect", i / "walk.usda"]),
    Row("ingest-usda", "walk.usda", text_mutations, lambda i, o: ["ingest", i / "walk.usda", "-o", o / "w.usdc"]),
    Row("analyze-usda", "walk.usda", text_mutations, lambda i, o: ["analyze", i / "walk.usda", "-o", o / "f.csv"]),
    Row("inspect-usdc", "walk.usdc", byte_mutations, lambda i, o: ["inspect", i / "walk.usdc"],
        examples=(Mutation("bytes", (("insert", 5824, 180), ("flip", 255, 46), ("delete", 242, 259),
                                     ("repeat", 1210, 192))),)),  # a table of contents USD allocated 22 GB for
    Row("blend-usdc", "walk.usdc", byte_mutations,
        lambda i, o: ["blend", i / "walk.usdc", i / "sad.bvh", "-w", "-0.5", "--cycles", "1", "-o", o / "b.usdc"],
        examples=(Mutation("bytes", (("flip", 212, 0),)),)),  # a value USD unpacks late, and prints about
    Row("render-usdc", "walk.usdc", byte_mutations,
        lambda i, o: ["render", i / "walk.usdc", "-o", o / "r", "--turntable", "1", "--size", "16x16"], slow=True),
    Row("library-spec", "spec.toml", text_mutations,
        lambda i, o: ["library", i / "spec.toml", "-o", o / "L", "--scheduler", "serial", "--quiet",
                      "--no-render", "--no-features"]),
    Row("calibrate-rig", "rig.toml", text_mutations,
        lambda i, o: ["calibrate", i / "takes" / "calib", "--rig", i / "rig.toml", "-o", o / "cal.json"]),
    Row("calibrate-take-json", "takes/calib/take.json", json_mutations,
        lambda i, o: ["calibrate", i / "takes" / "calib", "-o", o / "cal.json"]),
    Row("calibrate-sensors-npz", "takes/calib/sensors.npz", npz_mutations,
        lambda i, o: ["calibrate", i / "takes" / "calib", "-o", o / "cal.json"],
        examples=(Mutation("npz", (("rotation", "huge", 0),)), Mutation("npz", (("position", "huge", 237),)),
                  Mutation("npz", (("position", "huge", 0),)))),  # finite, but no tracker's sample
    Row("ingest-take-cal", "cal.json", json_mutations,
        lambda i, o: ["ingest", i / "takes" / "take", "--calibration", i / "cal.json", "-o", o / "t.usdc"],
        examples=(Mutation("lines", (("drop", 325, 0),)), Mutation("json", ((209, None),)),  # a rig's limits
                  Mutation("json", ((13, None),)))),  # the calibration's rig with null where a list goes
    Row("ingest-take-gloves", "takes/take/glove_left.npz", npz_mutations,
        lambda i, o: ["ingest", i / "takes" / "take", "--calibration", i / "cal.json", "-o", o / "t.usdc"]),
    Row("replay-journal", "recorded/journal/body.bin", byte_mutations,
        lambda i, o: ["capture", "--replay", i / "recorded"], writes=_take_outputs),
    Row("replay-journal-settings", "recorded/journal/body.json", json_mutations,
        lambda i, o: ["capture", "--replay", i / "recorded"], writes=_take_outputs),
    Row("character-import-gltf", "char.gltf", json_mutations,
        lambda i, o: ["character", "import", i / "char.gltf", "-o", o / "c.usda"]),
    Row("retarget-map", "ret.map.toml", text_mutations,
        lambda i, o: ["retarget", i / "walk.bvh", "--to", i / "char.usda", "--map", i / "ret.map.toml",
                      "-o", o / "r.usdc"]),
    Row("analyze-library-json", "lib/library.json", json_mutations,
        lambda i, o: ["analyze", i / "lib", "-o", o / "f.csv"]),
    Row("review-library-json", "lib/library.json", json_mutations,
        lambda i, o: ["review", i / "lib", "-o", o / "review", "--size", "16x16", "--steps", "1"], slow=True),
]


@dataclass
class Outcome:
    rc: int
    out: str
    err: str
    files: dict[str, str] = field(default_factory=dict)


@contextlib.contextmanager
def captured() -> Iterator[Outcome]:
    """stdout and stderr of the block, from Python (sys.stdout/err) and from C (fds 1 and 2: USD's own
    messages) alike."""
    result = Outcome(-1, "", "")
    with tempfile.TemporaryFile() as f_out, tempfile.TemporaryFile() as f_err:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
        os.dup2(f_out.fileno(), 1)
        os.dup2(f_err.fileno(), 2)
        py_out, py_err = io.StringIO(), io.StringIO()
        try:
            with contextlib.redirect_stdout(py_out), contextlib.redirect_stderr(py_err):
                yield result
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            f_out.seek(0)
            f_err.seek(0)
            result.out = py_out.getvalue() + f_out.read().decode(errors="replace")
            result.err = py_err.getvalue() + f_err.read().decode(errors="replace")


def run_cli(argv: list) -> Outcome:
    from impress.cli import main

    with captured() as res:
        try:
            res.rc = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse
            res.rc = exc.code if isinstance(exc.code, int) else 2
    return res


def nonfinite(path: Path) -> str | None:
    """Where an output holds a value that is not finite, or None."""
    suffix = path.suffix.lower()
    if suffix in (".usda", ".usdc", ".usd"):
        return _nonfinite_usd(path)
    if suffix == ".csv":
        with open(path, newline="", encoding="utf-8") as fh:
            for r, row in enumerate(csv.reader(fh)):
                for cell in row:
                    if cell.strip().lower().lstrip("+-") in ("nan", "inf", "infinity"):
                        return f"row {r}: {cell}"
        return None
    if suffix == ".json":
        def bad(c: str):
            raise ValueError(c)

        try:
            json.loads(path.read_text(encoding="utf-8"), parse_constant=bad)
        except ValueError as exc:
            return f"JSON constant {exc}"
        return None
    if suffix == ".npz":
        with np.load(path) as z:
            valid = z["valid"] if "valid" in z.files else None
            for k in z.files:
                a = z[k]
                if a.dtype.kind != "f":
                    continue
                ok = np.isfinite(a)
                if valid is not None and k in ("position", "rotation"):  # a take's invalid samples are NaN
                    ok |= ~valid.reshape(valid.shape + (1,) * (a.ndim - valid.ndim))
                if not ok.all():
                    return f"array {k}"
    return None


def _nonfinite_usd(path: Path) -> str | None:
    from pxr import Sdf

    layer = Sdf.Layer.OpenAsAnonymous(str(path))
    if layer is None:
        return "the output layer does not open"
    found: list[str] = []

    def visit(p: Sdf.Path) -> None:
        if found or not p.IsPropertyPath() or p.name == "impress:limits":  # (NaN: that joint has no limit)
            return
        spec = layer.GetAttributeAtPath(p)
        if spec is None:
            return
        values = [spec.default] if spec.HasDefaultValue() else []
        values += [layer.QueryTimeSample(p, t) for t in layer.ListTimeSamplesForPath(p)]
        for v in values:
            try:
                a = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError):
                continue
            if not np.isfinite(a).all():
                found.append(str(p))
                return

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)
    for key in ("timeCodesPerSecond", "framesPerSecond", "startTimeCode", "endTimeCode"):
        if layer.pseudoRoot.HasInfo(key) and not math.isfinite(layer.pseudoRoot.GetInfo(key)):
            found.append(key)
    return found[0] if found else None


def check_row(row: Row, mutation: Mutation | None, material: Path) -> Outcome:
    """Run `row` on its material with its target file mutated (None: as it is); assert every promise."""
    root = Path(tempfile.mkdtemp(prefix="impress-fuzz-"))
    try:
        box = root / "a" / "b" / "c" / "box"  # deep, so a path that climbs out still lands in `root`
        shutil.copytree(material, box / "in", symlinks=True)
        if mutation is not None:
            target = box / "in" / row.target
            target.write_bytes(mutation.apply(target.read_bytes()))
        out = box / "out"
        out.mkdir()
        before = tree(root)
        res = run_cli(row.argv(box / "in", out))
        err_lines = res.err.strip().splitlines()
        assert res.rc in (0, 2), f"exit status {res.rc}\n{res.err}"
        assert "Traceback" not in res.err, res.err
        if res.rc == 2:
            assert len(err_lines) == 1, f"{len(err_lines)} lines on stderr:\n{res.err}"
            assert err_lines[0].startswith(f"impress {row.argv(box, out)[0]}: error: "), res.err
        after = tree(root)
        allowed = [os.path.relpath(p, root) for p in row.writes(box / "in", out)]
        changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
        stray = [k for k in changed if not any(k == a or k.startswith(a + "/") for a in allowed)]
        assert not stray, f"written outside the outputs, or an input changed: {stray}"
        for k in changed:
            if k in after:
                where = nonfinite(root / k)
                assert where is None, f"{k}: a value that is not finite ({where})"
        res.files = {k: after[k] for k in changed if k in after}
        return res
    finally:
        shutil.rmtree(root, ignore_errors=True)


def row_test(row: Row, material: Path, max_examples: int, **settings_kw) -> Callable[[], None]:
    """The hypothesis test of one row (its examples first), ready to call; `failures` records every
    failing input, the last one the shrunk minimal one."""
    base = (material / row.target).read_bytes()

    @settings(max_examples=max_examples, deadline=None, suppress_health_check=list(HealthCheck), **settings_kw)
    @given(row.strategy(base))
    def test(mutation: Mutation) -> None:
        try:
            check_row(row, mutation, material)
        except BaseException:
            test.failures.append(mutation)
            raise

    for ex in row.examples:
        test = example(ex)(test)
    test.failures = []
    test.__name__ = f"fuzz_{row.name}"
    return test


# ---- the short profile ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def material(tmp_path_factory):
    return make_material(tmp_path_factory.mktemp("fuzz") / "material")


FAST = [r for r in ROWS if not r.slow]


def test_material_is_valid_for_every_row(material):
    """Unmutated, every row's command succeeds (so a mutation's refusal is the mutation's doing)."""
    for row in ROWS:
        if row.slow:
            continue
        res = check_row(row, None, material)
        assert res.rc == 0, (row.name, res.err)


@pytest.mark.parametrize("row", FAST, ids=[r.name for r in FAST])
def test_fuzzed_input_is_refused_in_one_line_or_made_whole(row, material):
    row_test(row, material, SHORT_EXAMPLES)()
