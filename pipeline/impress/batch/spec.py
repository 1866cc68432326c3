"""Library specs: a TOML file that names a standard performance, impression performances, the weights
to apply and the mixes to make. Parsed and checked in full before any work starts, so a typo costs a
one-line message naming the key, not a half-built library.

    name = "walker"                        # asset name: the SkelRoot prim and the root layer's stem
    units = "cm"                           # length unit of BVH inputs
    standard = "walk_normal.bvh"           # BVH or USD capture layer, relative to the spec
    weights = [-0.5, 0.0, 0.5, 1.0, 1.5]   # applied to each impression: finite, |w| <= 10
    clip_frames = 600                      # optional: longer variants are authored as value clips
    licenses = ["LICENSE-data.txt"]        # optional: the inputs' license texts, copied into the library
    [impressions]
    sad = "walk_sad.bvh"                   # or { path = "walk_sad.bvh", weights = [0.5, 1.0] }
    [[mix]]
    name = "bittersweet"
    weights = { sad = 0.5, happy = 0.3 }
    [blend]                                # optional
    cycles = 3                             # cycles analysed in each input (default 3)
    output_cycles = 3                      # cycles in each synthesised loop (or frames = N)
    harmonics = 8                          # keep harmonics 1..8 (default all)
    feet = "keep"                          # the blends' feet as synthesised (default "clean": no footskate)
    foot_joints = { L = ["Foot_L", "Toes_L"], R = ["Foot_R", "Toes_R"] }   # default: found by name
    [render]                               # optional: review renders and the review page
    size = [256, 256]
    fps = 30                               # review frame rate (default: the motion's own)
    camera = "orbit"                       # orbit | front | side | three-quarter
    follow = true                          # the camera follows the root (default)
    # turntable = 12                       # instead: N-step turntables over the whole variant (the old
                                           #   renders; tempo = false is implied; no fps, camera, follow)
    [character]                            # optional: the library on a character (retargeted)
    asset = "CesiumMan.usda"               # a character asset, or a .gltf/.glb imported into the library
    map = "cesium_from_bandai.toml"        # optional: MAP.toml, character joint = standard joint

An impression on another skeleton than the standard's is retargeted onto it (automatically matched, or
through `{ path = "...", map = "MAP.toml" }`, standard joint = its joint).
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from impress.errors import InputError

UNITS = ("cm", "m", "in", "mm")
INPUT_SUFFIXES = (".bvh", ".usd", ".usda", ".usdc")
STANDARD = "standard"

_TOP_KEYS = ("name", "units", "standard", "weights", "impressions", "mix", "blend", "render", "clip_frames",
             "licenses", "character")
CHARACTER_SUFFIXES = (".usd", ".usda", ".usdc", ".gltf", ".glb")
_MIX_KEYS = ("name", "weights")
_BLEND_KEYS = ("cycles", "frames", "output_cycles", "harmonics", "feet", "foot_joints")
_RENDER_KEYS = ("turntable", "size", "contact_sheet", "review", "tempo", "fps", "camera", "follow")
# A name becomes a USD prim or variant name and a file name inside LIBRARY_DIR: an identifier only, and
# short enough for the longest file name made of it (a clipped layer's temporary adds 24 characters).
_IDENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
NAME_MAX = 200


@dataclass(frozen=True)
class VariantSpec:
    """One variant of the library: the standard, one impression at one weight, or a mix."""

    name: str
    kind: str  # "standard" | "impression" | "mix"
    impressions: tuple[str, ...] = ()
    weights: tuple[float, ...] = ()


@dataclass(frozen=True)
class RenderSpec:
    """What to render per variant at `size` (width, height): its review sequence at the motion's own
    time (`tempo`; at `fps`, default the motion's; from `camera`, following the root or not), or a
    turntable of `turntable` steps over the whole variant (tempo = false)."""

    turntable: int = 12
    size: tuple[int, int] = (256, 256)
    contact_sheet: bool = True
    review: bool = True
    tempo: bool = True
    fps: float | None = None
    camera: str = "orbit"
    follow: bool = True


@dataclass(frozen=True)
class CharacterSpec:
    """The character a library plays on: a character asset (or a glTF file to import) and an optional
    joint map (character joint = standard joint; default: matched automatically)."""

    asset: Path
    map: Path | None = None


@dataclass(frozen=True)
class LibrarySpec:
    """A checked library spec. Paths are absolute; `variants` lists the standard first."""

    path: Path
    name: str
    units: str
    standard: Path
    impressions: dict[str, Path]
    variants: tuple[VariantSpec, ...]
    blend: dict[str, Any] = field(default_factory=dict)
    render: RenderSpec | None = None
    clip_frames: int | None = None
    licenses: tuple[Path, ...] = ()
    character: CharacterSpec | None = None
    maps: dict[str, Path] = field(default_factory=dict)  # impression -> MAP.toml onto the standard's skeleton

    def variant(self, name: str) -> VariantSpec:
        for v in self.variants:
            if v.name == name:
                return v
        raise KeyError(name)

    def input_path(self, impression: str) -> Path:
        """Path of an input by its key: 'standard' or an impression name."""
        return self.standard if impression == STANDARD else self.impressions[impression]


def variant_name(impression: str, weight: float) -> str:
    """The variant of one impression at one weight: `<impression>_<sign><digits>`, the sign `p` (0 and
    above) or `m`, the digits |weight| x 100 written out in full: its whole part in at least 3 digits,
    then, for a weight finer than 0.01, its further decimal digits (those of the float's shortest
    repr; no trailing zeros). So multiples of 0.01 are named as they always were, and finer weights
    get more digits:

        0.5 -> sad_p050    -0.5 -> sad_m050    1.5 -> sad_p150    0 -> sad_p000    10 -> sad_p1000
        0.125 -> sad_p0125    -0.875 -> sad_m0875    1.25 -> sad_p125    0.0125 -> sad_p00125

    Unique for every weight in the documented range (|w| <= WEIGHT_LIMIT = 10: below 10, the first
    three digits are the whole part, and a fraction never ends in 0, so no two weights share a name).
    Sorted as text, the names of the weights 0 <= w < 10 of an impression are in weight order, every
    negative weight comes before them (in order of magnitude, as `m050` before `m100`), and +-10
    (`p1000`, `m1000`) sort just after +-1 (`p100`, `m100`)."""
    from decimal import Decimal

    hundredths = abs(Decimal(repr(float(weight)))).scaleb(2)  # exact: the decimal digits the float prints
    whole, _, fraction = f"{hundredths:f}".partition(".")
    sign = "m" if weight < 0 else "p"
    return f"{impression}_{sign}{int(whole):03d}{fraction.rstrip('0')}"


def load_spec(path: str | os.PathLike) -> LibrarySpec:
    """Read and check a library spec; InputError naming the file and the key on any fault."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"not UTF-8 text (byte {exc.start})", path) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"not valid TOML: {exc}", path) from None
    return parse_spec(data, path)


def parse_spec(data: dict[str, Any], path: str | os.PathLike) -> LibrarySpec:
    """Check a spec's parsed TOML (`path` locates relative inputs and names the file in messages)."""
    path = Path(path).resolve()
    base = path.parent

    def fail(key: str, message: str) -> InputError:
        return InputError(message, path, key)

    _known_keys(data, _TOP_KEYS, "", fail)

    name = _identifier(data, "name", fail, required=True)
    units = data.get("units", "cm")
    if units not in UNITS:
        raise fail("units", f"unknown unit {units!r}; choose one of {', '.join(UNITS)}")

    if "standard" not in data:
        raise fail("standard", "missing: the standard performance (a BVH file or USD capture layer)")
    standard = _input_file(data["standard"], "standard", base, fail)

    weights = _weights(data.get("weights", []), "weights", fail)

    imps = data.get("impressions")
    if not isinstance(imps, dict) or not imps:
        raise fail("impressions", "missing: a table of impression = file, e.g. [impressions] sad = \"walk_sad.bvh\"")
    impressions: dict[str, Path] = {}
    maps: dict[str, Path] = {}
    variants: list[VariantSpec] = [VariantSpec(STANDARD, "standard")]
    for imp, value in imps.items():
        key = f"impressions.{imp}"
        _check_identifier(imp, key, fail)
        own_weights = weights
        if isinstance(value, dict):
            _known_keys(value, ("path", "weights", "map"), key + ".", fail)
            if "path" not in value:
                raise fail(key + ".path", "missing: the impression's file")
            file_value = value["path"]
            key_path = key + ".path"
            if "weights" in value:
                own_weights = _weights(value["weights"], key + ".weights", fail)
            if "map" in value:
                maps[imp] = _file(value["map"], key + ".map", base, fail, (".toml",), "a joint map (MAP.toml)")
        else:
            file_value, key_path = value, key
        impressions[imp] = _input_file(file_value, key_path, base, fail)
        for w in own_weights:
            variants.append(VariantSpec(variant_name(imp, w), "impression", (imp,), (w,)))

    mixes = data.get("mix", [])
    if not isinstance(mixes, list):
        raise fail("mix", "must be an array of tables: [[mix]] name = ..., weights = { sad = 0.5 }")
    for i, mix in enumerate(mixes):
        key = f"mix[{i}]"
        if not isinstance(mix, dict):
            raise fail(key, "must be a table with name and weights")
        _known_keys(mix, _MIX_KEYS, key + ".", fail)
        mix_name = _identifier(mix, "name", fail, required=True, prefix=key + ".")
        mw = mix.get("weights")
        if not isinstance(mw, dict) or not mw:
            raise fail(key + ".weights", "missing: a table of impression = weight, e.g. { sad = 0.5, happy = 0.3 }")
        names, values = [], []
        for imp, w in mw.items():
            wkey = f"{key}.weights.{imp}"
            if imp not in impressions:
                raise fail(wkey, f"no impression named {imp!r} (have: {', '.join(impressions)})")
            names.append(imp)
            values.append(_weight(w, wkey, fail))
        variants.append(VariantSpec(mix_name, "mix", tuple(names), tuple(values)))

    seen: dict[str, int] = {}
    for i, v in enumerate(variants):
        if len(v.name) > NAME_MAX:
            where = "mix" if v.kind == "mix" else "weights"
            raise fail(where, f"variant name {v.name[:24]}... is {len(v.name)} characters long; a variant's files "
                       f"need names of at most {NAME_MAX} (a weight with fewer decimal places, a shorter name)")
        if v.name in seen:
            where = "mix" if v.kind == "mix" else "weights"
            raise fail(where, f"two variants would both be named {v.name!r}")
        seen[v.name] = i
    if len(variants) == 1:
        raise fail("weights", "the library has no variant besides the standard: give weights or a [[mix]]")

    blend = data.get("blend", {})
    if not isinstance(blend, dict):
        raise fail("blend", "must be a table")
    _known_keys(blend, _BLEND_KEYS, "blend.", fail)
    for k in _BLEND_KEYS:
        if k in blend and k not in ("feet", "foot_joints"):
            _positive_int(blend[k], f"blend.{k}", fail)
    if "foot_joints" in blend:
        _foot_joints(blend["foot_joints"], fail)
    if blend.get("feet", "clean") not in ("clean", "keep"):
        raise fail("blend.feet", f"must be \"clean\" (footskate cleanup, the default) or \"keep\", "
                   f"not {blend['feet']!r}")
    if "frames" in blend and "output_cycles" in blend:
        raise fail("blend.frames", "give frames or output_cycles, not both")

    render = None
    if "render" in data:
        r = data["render"]
        if not isinstance(r, dict):
            raise fail("render", "must be a table: [render] turntable = 12, size = [256, 256]")
        _known_keys(r, _RENDER_KEYS, "render.", fail)
        turntable = _positive_int(r.get("turntable", 12), "render.turntable", fail)
        size = r.get("size", [256, 256])
        if not isinstance(size, list) or len(size) != 2:
            raise fail("render.size", "must be [width, height]")
        w, h = (_positive_int(s, f"render.size[{j}]", fail) for j, s in enumerate(size))
        flags = {}
        for k in ("contact_sheet", "review", "tempo", "follow"):
            # a spec that asks for N-step turntables (turntable = N) keeps them, as before tempo renders
            flags[k] = r.get(k, "turntable" not in r if k == "tempo" else True)
            if not isinstance(flags[k], bool):
                raise fail(f"render.{k}", "must be true or false")
        if not flags["tempo"]:
            for k in ("fps", "camera", "follow"):
                if k in r:
                    raise fail(f"render.{k}", "is for renders at the motion's time (tempo = true); N-step "
                               "turntables (turntable = N, tempo = false) orbit over the whole variant")
        fps = None
        if "fps" in r:
            fps = _number(r["fps"], "render.fps", fail)
            if not 0 < fps <= 1000:
                raise fail("render.fps", f"{fps:g} is not a frame rate (above 0, at most 1000)")
        from impress.render.tempo import check_camera

        try:
            camera = check_camera(r.get("camera", "orbit"))
        except InputError as exc:
            raise fail("render.camera", exc.detail) from None
        render = RenderSpec(turntable, (w, h), fps=fps, camera=camera, **flags)

    clip_frames = None
    if "clip_frames" in data:
        clip_frames = _positive_int(data["clip_frames"], "clip_frames", fail)
        if clip_frames < 2:
            raise fail("clip_frames", "must be at least 2")

    licenses = data.get("licenses", [])
    if not isinstance(licenses, list):
        raise fail("licenses", "must be an array of file paths")
    license_paths = []
    for i, lic in enumerate(licenses):
        key = f"licenses[{i}]"
        if not isinstance(lic, str) or not lic:
            raise fail(key, "must be a file path (a string, relative to the spec)")
        p = (base / lic).resolve()
        if not p.is_file():
            raise fail(key, f"no such file {lic} (looked in {base})")
        license_paths.append(p)
    if len({p.name for p in license_paths}) != len(license_paths):
        raise fail("licenses", "two license files have the same name")

    character = None
    if "character" in data:
        c = data["character"]
        if not isinstance(c, dict):
            raise fail("character", 'must be a table: [character] asset = "CHAR.usda", map = "MAP.toml"')
        _known_keys(c, ("asset", "map"), "character.", fail)
        if "asset" not in c:
            raise fail("character.asset", "missing: the character asset (.usda/.usdc, or a .gltf/.glb to import)")
        asset = _file(c["asset"], "character.asset", base, fail, CHARACTER_SUFFIXES,
                      "a character asset (.usda/.usdc) or a glTF character (.gltf/.glb)")
        cmap = _file(c["map"], "character.map", base, fail, (".toml",), "a joint map (MAP.toml)") if "map" in c \
            else None
        character = CharacterSpec(asset, cmap)

    return LibrarySpec(
        path=path, name=name, units=units, standard=standard, impressions=impressions,
        variants=tuple(variants), blend=dict(blend), render=render, clip_frames=clip_frames,
        licenses=tuple(license_paths), character=character, maps=maps,
    )


# ---- checks -------------------------------------------------------------------------------------------
def _known_keys(table: dict, known: tuple[str, ...], prefix: str, fail) -> None:
    for k in table:
        if k not in known:
            raise fail(prefix + k, f"unknown key (known: {', '.join(known)})")


def _check_identifier(value: Any, key: str, fail) -> str:
    if not isinstance(value, str) or not value:
        raise fail(key, "must be a non-empty string")
    if "/" in value or "\\" in value or ".." in value or os.path.isabs(value):
        raise fail(key, f"{value!r} would escape LIBRARY_DIR: use letters, digits and _ only")
    if not _IDENT.match(value):
        raise fail(key, f"{value!r} is not a valid name: letters, digits and _, not starting with a digit")
    return value


def _identifier(table: dict, key: str, fail, required: bool = False, prefix: str = "") -> str:
    if key not in table:
        raise fail(prefix + key, "missing")
    return _check_identifier(table[key], prefix + key, fail)


def _number(value: Any, key: str, fail) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise fail(key, f"{value!r} is not a number")
    if not math.isfinite(value):
        raise fail(key, f"{value!r} is not a finite number")
    return float(value)


def _weight(value: Any, key: str, fail) -> float:
    """A weight: a finite number within the documented range (impress.spectral.WEIGHT_LIMIT)."""
    from impress.spectral.synthesis import WEIGHT_LIMIT

    w = _number(value, key, fail)
    if abs(w) > WEIGHT_LIMIT:
        raise fail(key, f"{value!r} is outside the weights' range -{WEIGHT_LIMIT:g} .. {WEIGHT_LIMIT:g}")
    return w


def _weights(value: Any, key: str, fail) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise fail(key, "must be an array of numbers, e.g. [-0.5, 0.5, 1.0]")
    out: list[float] = []
    names: dict[str, int] = {}
    for i, w in enumerate(value):
        k = f"{key}[{i}]"
        w = _weight(w, k, fail)
        tag = variant_name("x", w)
        if tag in names:
            raise fail(k, f"{w!r} repeats {key}[{names[tag]}]")
        names[tag] = i
        out.append(w)
    return tuple(out)


def _foot_joints(value: Any, fail) -> None:
    """[blend] foot_joints: two feet, each a side's name and its heel (ankle) joint, then optionally its toe
    joint (whether the standard has them is checked when it is analysed)."""
    shape = 'a table of two feet: { L = ["Foot_L", "Toes_L"], R = ["Foot_R", "Toes_R"] } (the toe optional)'
    if not isinstance(value, dict) or len(value) != 2:
        raise fail("blend.foot_joints", f"must be {shape}")
    for side, joints in value.items():
        if (not isinstance(joints, list) or not 1 <= len(joints) <= 2
                or not all(isinstance(j, str) and j for j in joints)):
            raise fail(f"blend.foot_joints.{side}", f"must be [heel] or [heel, toe], joint names; the whole: {shape}")


def _positive_int(value: Any, key: str, fail) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise fail(key, f"{value!r} is not a positive integer")
    return value


def _input_file(value: Any, key: str, base: Path, fail) -> Path:
    return _file(value, key, base, fail, INPUT_SUFFIXES, "a BVH file or USD capture layer")


def _file(value: Any, key: str, base: Path, fail, suffixes: tuple[str, ...], what: str) -> Path:
    if not isinstance(value, str) or not value:
        raise fail(key, "must be a file path (a string, relative to the spec)")
    p = (base / value).resolve()
    if p.suffix.lower() not in suffixes:
        raise fail(key, f"{value}: not {what} ({', '.join(suffixes)})")
    if not p.is_file():
        raise fail(key, f"no such file {value} (looked in {base})")
    return p
