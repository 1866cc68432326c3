"""library.json, the contract of a library folder: written by the library build and read by the review
page, the analysis and the build itself through this module only (its format version and its checks
live here, nowhere else).

    write_library(LIB, doc)          # doc: the fields below but "format"; checked, then written atomically
    lib = read_library(LIB)          # a Library: name, root, variants (Variant), inputs, the whole doc
    lib.layer_path(lib.variant("sad_p050"))

The document (`"format": "impress-library/1"`): name (the asset, an identifier), root (the asset root's
file, in LIB), spec, units, inputs ({name: {path, sha256}}), blend, render, variants (one per variant:
name, kind, impressions, weights, layer, sha256, fundamental_hz, fundamental_hz_standard, frames, fps,
clamped, clipped, clip_files, inplace_layer (its in-place form, impress.usd.loops) and velocity_mps
(the travel it takes out, [x, y, z] m/s), when rendered, renders {frames, gif} (and, for frames at the
motion's own time, their fps, duration_s, cycles, loop, camera and follow) and, on a library with a
character, character_layer: the variant retargeted onto it, which the root plays, and
character_inplace_layer), character (on a library built
on one: asset, source, sha256, map, leg_ratio; the asset may be a studio's, outside LIB: it is a
record, nothing reads or writes on its word), licenses ([{path, source}]),
failed ([{name, error}]) and run (how the build ran: scheduler, workers, elapsed_s, reused; it changes
from one build of the same library to the next, nothing else does).

Every name that becomes a path is checked where the document is read: a variant's name and every
impression name is an identifier; the root, the layers, the clip files, the renders and the licenses
are relative paths inside LIB. A document naming `../../x` (or `/etc/x`) is refused with one line
naming the file and the key, before anything is read or written on its word.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from impress.errors import InputError, read_format_json

FORMAT = "impress-library/1"
FILE = "library.json"
# a variant's further layers beside its own `layer` (keys of its entry; paths relative to the library)
LAYER_FORMS = ("character_layer", "inplace_layer", "character_inplace_layer")
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")  # as impress.batch.spec names variants and impressions


@dataclass
class Variant:
    """One entry of library.json's "variants"; `info` is the whole entry (frames, fps, renders...)."""

    name: str
    kind: str
    impressions: list[str]
    weights: list[float]
    layer: str
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def weight(self) -> float | None:
        return self.weights[0] if len(self.weights) == 1 else None

    @property
    def impression(self) -> str | None:
        return self.impressions[0] if len(self.impressions) == 1 else None


@dataclass
class Library:
    """A checked library.json and the folder it describes."""

    dir: Path
    name: str
    root: str
    variants: list[Variant]
    doc: dict[str, Any]

    @property
    def path(self) -> Path:
        return self.dir / FILE

    @property
    def root_path(self) -> Path:
        return self.dir / self.root

    @property
    def units(self) -> str:
        return str(self.doc.get("units") or "cm")

    @property
    def inputs(self) -> dict[str, Any]:
        return dict(self.doc.get("inputs") or {})

    def layer_path(self, v: Variant) -> Path:
        return (self.dir / v.layer).resolve()

    def variant(self, name: str) -> Variant | None:
        return next((v for v in self.variants if v.name == name), None)

    def files(self) -> list[Path]:
        """Every file of the library that library.json names (itself, the root, the layers and their
        clips, the renders, the licenses, the features table): what a command reading the library
        must never write over."""
        names = [FILE, self.root, "features.csv", "features.json"]
        for v in self.variants:
            names += [v.layer, *(v.info.get("clip_files") or [])]
            names += [v.info[k] for k in LAYER_FORMS if isinstance(v.info.get(k), str)]
            renders = v.info.get("renders") or {}
            names += [*(renders.get("frames") or []), *([renders["gif"]] if renders.get("gif") else [])]
        names += [x["path"] for x in self.doc.get("licenses") or [] if isinstance(x, dict) and x.get("path")]
        paths = [self.dir / n for n in names]
        character = self.doc.get("character")
        if isinstance(character, Mapping) and isinstance(character.get("asset"), str):
            asset = self.dir / character["asset"]  # the library's copy of the character and its textures
            home, lib = asset.parent.resolve(), self.dir.resolve()
            if home.is_relative_to(lib) and home != lib:
                paths += [asset, *(p for p in asset.parent.rglob("*") if p.is_file())]
        return paths


def is_library(folder: str | os.PathLike) -> bool:
    """Whether the folder holds a library.json (read_library then says whether it holds)."""
    return (Path(folder) / FILE).is_file()


def read_library(library_dir: str | os.PathLike) -> Library:
    """Parse and check LIBRARY_DIR/library.json; InputError naming the file and key when it does not hold."""
    library_dir = Path(library_dir)
    path = library_dir / FILE
    doc = read_format_json(path, FORMAT, f"no {FILE} (not a library folder)", library_dir)
    variants = check(doc, path)
    name = doc.get("name") or library_dir.name
    root = doc.get("root") or f"{name}.usda"
    return Library(library_dir, str(name), str(root), variants, doc)


def write_library(library_dir: str | os.PathLike, doc: Mapping[str, Any]) -> Path:
    """Check `doc` as read_library would (a ValueError when it does not hold: the build's own mistake)
    and write it as LIBRARY_DIR/library.json, atomically, with "format" first. Returns its path."""
    from impress.atomic import write_text_atomic

    path = Path(library_dir) / FILE
    full = {"format": FORMAT, **{k: v for k, v in doc.items() if k != "format"}}
    try:
        check(full, path)
    except InputError as exc:
        raise ValueError(f"library.json would not read back: {exc}") from None
    write_text_atomic(path, _text(full))
    return path


def content(lib: Library) -> dict[str, Any]:
    """What the library is (inputs, variants, renders...), without how its last build ran: the same for
    two builds of the same library, whatever their scheduler or time."""
    return {k: v for k, v in lib.doc.items() if k != "run"}


def _text(doc: Mapping[str, Any]) -> str:
    """library.json's text: indented, one line per variant (diffs name the variant that changed, and
    json's C encoder writes the rows: 1.8 -> 0.7 ms for 101 variants; `indent` takes the Python one)."""
    head = json.dumps({**doc, "variants": []}, indent=2)
    rows = ",\n    ".join(json.dumps(v) for v in doc["variants"])
    return (head.replace('"variants": []', '"variants": [\n    ' + rows + "\n  ]", 1) if rows else head) + "\n"


# ---- checks -------------------------------------------------------------------------------------------
def check(doc: Mapping[str, Any], path: Path) -> list[Variant]:
    """The checks of a library document (its "format" already checked); its variants. InputError naming
    `path` and the key at the first fault."""

    def fail(key: str, message: str) -> InputError:
        return InputError(message, path, key)

    if doc.get("name") is not None:
        _identifier(doc["name"], "name", fail)
    if doc.get("root") is not None:
        inside(doc["root"], "root", fail)
    inputs = doc.get("inputs", {})
    if inputs is not None and not isinstance(inputs, Mapping):
        raise fail("inputs", "must be an object of input name -> {path, sha256}")
    for k in inputs or {}:
        _identifier(k, f"inputs.{k}", fail)
    raw = doc.get("variants")
    if not isinstance(raw, list) or not raw:
        raise fail("variants", "no variants")
    variants: list[Variant] = []
    seen: set[str] = set()
    for i, v in enumerate(raw):
        where = f"variants[{i}]"
        if not isinstance(v, Mapping) or not isinstance(v.get("name"), str) or not isinstance(v.get("layer"), str):
            raise fail(where, "each variant needs a string 'name' and 'layer'")
        name = _identifier(v["name"], f"{where}.name", fail)
        if name in seen:
            raise fail(f"{where}.name", f"variant names are not unique: {name!r} again")
        seen.add(name)
        layer = inside(v["layer"], f"{where}.layer", fail)
        impressions = v.get("impressions", [])
        if not isinstance(impressions, list):
            raise fail(f"{where}.impressions", "must be an array of impression names")
        for j, imp in enumerate(impressions):
            _identifier(imp, f"{where}.impressions[{j}]", fail)
        weights = v.get("weights", [])
        if not isinstance(weights, list) or not all(_finite(w) for w in weights):
            raise fail(f"{where}.weights", f"weights of {name!r} are not numbers")
        if len(weights) != len(impressions):
            raise fail(f"{where}.weights", f"{len(weights)} weights for {len(impressions)} impressions")
        for j, f in enumerate(_array(v.get("clip_files"), f"{where}.clip_files", fail)):
            inside(f, f"{where}.clip_files[{j}]", fail)
        for key in LAYER_FORMS:
            if v.get(key) is not None:
                inside(v[key], f"{where}.{key}", fail)
        renders = v.get("renders")
        if renders is not None:
            if not isinstance(renders, Mapping):
                raise fail(f"{where}.renders", "must be an object {frames, gif}")
            for j, f in enumerate(_array(renders.get("frames"), f"{where}.renders.frames", fail)):
                inside(f, f"{where}.renders.frames[{j}]", fail)
            if renders.get("gif") is not None:
                inside(renders["gif"], f"{where}.renders.gif", fail)
            if renders.get("fps") is not None and not (_finite(renders["fps"]) and renders["fps"] > 0):
                raise fail(f"{where}.renders.fps", f"{renders['fps']!r} is not a frame rate")
        variants.append(Variant(name, str(v.get("kind", "impression")), list(impressions),
                                [float(w) for w in weights], layer, dict(v)))
    for i, lic in enumerate(_array(doc.get("licenses"), "licenses", fail)):
        if not isinstance(lic, Mapping):
            raise fail(f"licenses[{i}]", "must be an object {path, source}")
        inside(lic.get("path"), f"licenses[{i}].path", fail)
    return variants


def inside(value: Any, key: str, fail) -> str:
    """A path relative to the library folder that stays inside it (POSIX separators, as written)."""
    if not isinstance(value, str) or not value:
        raise fail(key, f"{value!r} is not a path inside the library folder")
    p = PurePosixPath(value)
    if p.is_absolute() or ".." in p.parts or "\\" in value or "\0" in value:
        raise fail(key, f"{value!r} is not a path inside the library folder")
    return value


def _identifier(value: Any, key: str, fail) -> str:
    if not isinstance(value, str) or not _IDENT.match(value):
        raise fail(key, f"{value!r} is not a name (letters, digits and _, not starting with a digit)")
    return value


def _array(value: Any, key: str, fail) -> list:
    """An optional array (absent or null: empty)."""
    if value is None:
        return []
    if not isinstance(value, list):
        raise fail(key, f"must be an array, not {type(value).__name__}")
    return value


def _finite(w: Any) -> bool:
    return not isinstance(w, bool) and isinstance(w, int | float) and math.isfinite(w)
