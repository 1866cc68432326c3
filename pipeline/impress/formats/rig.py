"""The rig description (TOML): which sensor is on which body segment, the joints between segments, and
the device facts the capture stage needs. It is the one home of these facts: the recorder names the
sensors from it (`impress capture --names default-rig`), the simulator and the emulators strap their
virtual sensors where it says, the CyberGlove decoder takes its default calibration from it, and the
solve stage fits its joints. It sits in formats/ (the first stage on the data flow) so that capture and
solve both read it through this one loader.

    name = "body16"
    root = "pelvis"                      # the root joint (its child segment is the root segment)
    root_at = ["hip_l", "hip_r"]         # the root joint sits at the midpoint of these joint centres
    room_sensors = ["reference"]         # sensors fixed in the room, not on the body
    [world]                              # the output world from the body in the reference pose:
    up = ["pelvis", "neck"]              #   +Y from the first joint to the second,
    left = ["hip_r", "hip_l"]            #   +X likewise (made square to +Y), +Z forward
    [segments]                           # in address order (then room_sensors): see Rig.address_order
    thigh_l = { sensor = "thigh_l", strap = 0.44, inward = "-z", along = "x" }   # or radius = 0.07
    # optional per segment, where the sensor is strapped (the simulator straps its virtual ones there):
    #   on = "left"            the side of the segment it sits on in the reference pose
    #                          (left, right, front, back, up, down)
    #   toward = "knee_l"      a joint: `at` is the fraction of the way from the segment's joint to it;
    #   at = 0.5               or a direction (up, down, front, back, left, right, or "bone", on along
    #                          the parent bone): `at` is metres from the joint that way
    [joints]
    knee_l = { parent = "thigh_l", child = "shank_l", dof = "XZY", limits = [[-5, 150], [-15, 15], [-30, 30]] }
    # optional per joint: prior = ["parent", "child"] (sides taking the bone-radius prior; default: see
    # Rig.prior_sides)
    [gloves.left]
    wrist = "wrist_l"
    [glove_calibration]                  # CyberGlove angle = (raw - offset) x gain, for a glove recorded
    offset = 52                          #   without a calibration file of its own (counts)
    gain = 0.38                          #   (degrees per count)

`dof` is the joint's rotation order (intrinsic axis letters); its length is the joint's degrees of
freedom. `limits` are degrees per DOF, in `dof` order. The default rig is `rigs/body16.toml` (the paper's
16 sensors and 15-joint model with two CyberGloves, in impress/solve/rigs/): `default_rig()`.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from impress.errors import InputError, read_toml

AXES = {"x": 0, "y": 1, "z": 2}
SIDES = ("left", "right", "front", "back", "up", "down")  # body directions in the reference pose


@dataclass(frozen=True)
class Placement:
    """Where a sensor is strapped on its segment: on the side `on` (a body direction in the reference
    pose), `at` of the way from the segment's joint to the joint `toward`, or `at` metres from it in
    the direction `toward` (a body direction, or "bone": on along the parent bone)."""

    on: str
    toward: str
    at: float


@dataclass(frozen=True)
class Segment:
    """A rigid body part carrying one sensor. radius: bone-axis depth under the sensor (m) or None;
    inward / along: the sensor-frame unit vectors pointing into the limb and along the bone."""

    name: str
    sensor: str
    radius: float | None
    inward: np.ndarray
    along: np.ndarray
    placement: Placement | None = None


@dataclass(frozen=True)
class Joint:
    """A joint between a parent and a child segment (parent None for the root), with its rotation order
    (`dof`, e.g. 'XZY'; its length is the degrees of freedom) and limits [len(dof),2] radians or None."""

    name: str
    parent: str | None
    child: str
    dof: str
    limits: np.ndarray | None = None
    prior: tuple[str, ...] | None = None  # sides taking the bone-radius prior; None: the rig decides


@dataclass(frozen=True)
class Rig:
    name: str
    segments: dict[str, Segment]
    joints: list[Joint]  # parents first, root first
    root_at: tuple[str, ...] = ()
    room_sensors: tuple[str, ...] = ()
    gloves: dict[str, dict] = field(default_factory=dict)  # side -> {"wrist": joint name, ...}
    device: str | None = None
    source: str | None = None
    world: dict[str, tuple[str, str]] | None = None  # {"up": (from, to), "left": (from, to)} joint names
    glove_calibration: dict[str, float] | None = None  # {"offset": counts, "gain": degrees per count}

    @property
    def root(self) -> Joint:
        return self.joints[0]

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"rig {self.name!r} has no joint {name!r}")

    def prior_sides(self, joint: Joint) -> tuple[str, ...]:
        """Which sides of `joint` take the bone-radius prior: the joint's own `prior` list, else the child
        side always (a segment's proximal joint lies on its bone axis) and the parent side when the
        parent segment is a limb (exactly one distal joint: the thigh to the knee, not the pelvis to a
        hip, whose centre is far off any axis under the pelvis sensor)."""
        if joint.prior is not None:
            return joint.prior
        distal = [j for j in self.joints if j.parent == joint.parent]
        return ("parent", "child") if len(distal) == 1 else ("child",)

    def joint_moving(self, segment: str) -> Joint:
        """The joint whose child is `segment`."""
        for j in self.joints:
            if j.child == segment:
                return j
        raise KeyError(segment)

    @property
    def sensors(self) -> list[str]:
        """Body sensors in segment order (room sensors excluded)."""
        return [s.sensor for s in self.segments.values()]

    @property
    def address_order(self) -> list[str]:
        """Every sensor in the order the body tracker addresses them: the body sensors in segment order,
        then the room sensors (sensor index = FBB address - 1, device-protocols.md section 4)."""
        return self.sensors + list(self.room_sensors)


def _axis(text: str, where: str, source: str) -> np.ndarray:
    t = str(text).strip().lower()
    sign = -1.0 if t.startswith("-") else 1.0
    t = t.lstrip("+-")
    if t not in AXES:
        raise InputError(f"axis must be one of x, y, z, -x, -y, -z, not {text!r}", source, where)
    v = np.zeros(3)
    v[AXES[t]] = sign
    return v


def _names(value: object, source: str, key: str, default: tuple = ()) -> tuple[str, ...]:
    """An optional list of names (absent: `default`)."""
    if value is None:
        return default
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
        raise InputError(f"must be a list of names, not {value!r}"[:200], source, key)
    return tuple(value)


def _number(value: object, source: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"must be a number, not {value!r}"[:200], source, key)
    return float(value)


def parse_rig(data: dict, source: str = "<rig>") -> Rig:
    """A Rig from the TOML's parsed tables (or the same tables inside CAL.json); InputError naming the
    file and key for anything wrong."""
    if not isinstance(data, dict):
        raise InputError("a rig is a table", source)
    segs_in = data.get("segments")
    joints_in = data.get("joints")
    if not isinstance(segs_in, dict) or not segs_in:
        raise InputError("needs a [segments] table", source, "segments")
    if not isinstance(joints_in, dict) or not joints_in:
        raise InputError("needs a [joints] table", source, "joints")
    segments: dict[str, Segment] = {}
    used: dict[str, str] = {}
    for name, s in segs_in.items():
        where = f"segments.{name}"
        if not isinstance(s, dict) or not isinstance(s.get("sensor"), str):
            raise InputError("needs a sensor name", source, where)
        sensor = str(s["sensor"])
        if sensor in used:
            raise InputError(f"sensor {sensor!r} is already on segment {used[sensor]!r}", source, where)
        used[sensor] = name
        radius = None if s.get("radius") is None else _number(s["radius"], source, f"{where}.radius")
        if radius is None and "strap" in s:
            radius = _number(s["strap"], source, f"{where}.strap") / (2 * math.pi)
        if radius is not None and not (0 <= float(radius) < 1):
            raise InputError(f"radius {radius} m is not plausible", source, where)
        inward, along = _axis(s.get("inward", "-z"), where + ".inward", source), _axis(
            s.get("along", "x"), where + ".along", source)
        if abs(inward @ along) > 0.5:
            raise InputError("inward and along must be different axes", source, where)
        segments[name] = Segment(name, sensor, None if radius is None else float(radius), inward, along,
                                 _placement(s, where, source))
    joints: list[Joint] = []
    for name, j in joints_in.items():
        where = f"joints.{name}"
        if not isinstance(j, dict) or not isinstance(j.get("child"), str):
            raise InputError("needs a child segment", source, where)
        parent, child = j.get("parent"), str(j["child"])
        for seg in (parent, child):
            if seg is not None and (not isinstance(seg, str) or seg not in segments):
                raise InputError(f"no segment named {seg!r}", source, where)
        dof = j.get("dof", "ZXY")
        dof = dof.upper() if isinstance(dof, str) else ""
        if not dof or len(set(dof)) != len(dof) or set(dof) - set("XYZ"):
            raise InputError(f"dof must be distinct axis letters from XYZ, not {dof!r}", source, where)
        limits = j.get("limits")
        if limits is not None:
            try:
                lim = np.asarray(limits, dtype=np.float64)
            except (TypeError, ValueError):
                lim = np.zeros(0)
            if lim.shape != (len(dof), 2) or not np.isfinite(lim).all() or np.any(lim[:, 0] > lim[:, 1]):
                raise InputError(f"limits must be {len(dof)} [low, high] pairs in degrees", source, where)
            limits = np.deg2rad(lim)
        prior = j.get("prior")
        if prior is not None:
            prior = _names(prior, source, f"{where}.prior")
            if set(prior) - {"parent", "child"}:
                raise InputError(f"prior lists sides 'parent' and/or 'child', not {list(prior)}", source,
                                 f"{where}.prior")
        joints.append(Joint(str(name), None if parent is None else str(parent), child, dof, limits, prior))
    roots = [j for j in joints if j.parent is None]
    if len(roots) != 1:
        raise InputError(f"needs exactly one root joint (no parent), found {len(roots)}", source, "joints")
    want = data.get("root", roots[0].name)
    if want != roots[0].name:
        raise InputError(f"root {want!r} is not the joint without a parent ({roots[0].name!r})", source, "root")
    children = {j.child: j for j in joints}
    if len(children) != len(joints):
        raise InputError("a segment is the child of two joints", source, "joints")
    # Depth first from the root, children in file order: BVH declaration order (parents first).
    kids: dict[str, list[Joint]] = {}
    for j in joints:
        if j.parent is not None:
            kids.setdefault(j.parent, []).append(j)
    ordered: list[Joint] = []
    stack = [roots[0]]
    while stack:
        j = stack.pop()
        ordered.append(j)
        stack.extend(reversed(kids.get(j.child, [])))
    if len(ordered) != len(joints):
        lost = next(j for j in joints if j not in ordered)
        raise InputError(f"joint {lost.name!r} is not connected to the root", source, f"joints.{lost.name}")
    names = {j.name: j for j in joints}
    root_at = _names(data.get("root_at"), source, "root_at")
    for n in root_at:
        if n not in names or names[n].parent != roots[0].child:
            raise InputError(f"root_at joint {n!r} must be a joint on the root segment", source, "root_at")
    gloves = {}
    gloves_in = data.get("gloves") or {}
    if not isinstance(gloves_in, dict):
        raise InputError("must be tables [gloves.left] / [gloves.right]", source, "gloves")
    for side, g in gloves_in.items():
        if side not in ("left", "right") or not isinstance(g, dict) or g.get("wrist") not in names:
            raise InputError("a glove is [gloves.left] or [gloves.right] with wrist = a joint name", source,
                             f"gloves.{side}")
        gloves[side] = dict(g)
    room = _names(data.get("room_sensors"), source, "room_sensors")
    for s in room:
        if s in used:
            raise InputError(f"room sensor {s!r} is also on segment {used[s]!r}", source, "room_sensors")
    for seg in segments.values():
        if seg.placement is not None and seg.placement.toward not in names and seg.placement.toward not in (
                *SIDES, "bone"):
            raise InputError(f"toward {seg.placement.toward!r} is neither a joint nor one of {', '.join(SIDES)}, "
                             "bone", source, f"segments.{seg.name}.toward")
    world = None
    if data.get("world") is not None:
        w = data["world"]
        world = {}
        for key in ("up", "left"):
            pair = w.get(key) if isinstance(w, dict) else None
            if not isinstance(pair, list | tuple) or len(pair) != 2 or any(n not in names for n in pair):
                raise InputError("must be two joint names [from, to]", source, f"world.{key}")
            world[key] = (str(pair[0]), str(pair[1]))
    if data.get("device") is not None and not isinstance(data["device"], str):
        raise InputError(f"device must be a name, not {data['device']!r}"[:200], source, "device")
    return Rig(str(data.get("name", Path(source).stem)), segments, ordered, root_at, room, gloves,
               data.get("device"), source, world, _glove_calibration(data.get("glove_calibration"), source))


def _placement(s: dict, where: str, source: str) -> Placement | None:
    keys = [k for k in ("on", "toward", "at") if k in s]
    if not keys:
        return None
    if len(keys) != 3:
        raise InputError("a sensor's placement needs on, toward and at together", source, where)
    if not isinstance(s["on"], str) or s["on"] not in SIDES:
        raise InputError(f"on must be one of {', '.join(SIDES)}, not {s['on']!r}", source, f"{where}.on")
    at = s["at"]
    if isinstance(at, bool) or not isinstance(at, int | float) or not 0 <= at < 10:
        raise InputError(f"at must be a fraction of the bone or metres (a number >= 0), not {at!r}", source,
                         f"{where}.at")
    if not isinstance(s["toward"], str):
        raise InputError(f"toward must be a joint name or a side, not {s['toward']!r}", source, f"{where}.toward")
    return Placement(str(s["on"]), str(s["toward"]), float(at))


def _glove_calibration(g: object, source: str) -> dict[str, float] | None:
    if g is None:
        return None
    out = {}
    for key in ("offset", "gain"):
        v = g.get(key) if isinstance(g, dict) else None
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or (key == "gain" and v == 0):
            raise InputError(f"needs {key} = a number{' (not 0)' if key == 'gain' else ''}", source,
                             f"glove_calibration.{key}")
        out[key] = float(v)
    return out


def rig_to_dict(rig: Rig) -> dict:
    """The rig as TOML-shaped data (parse_rig reads it back): kept inside CAL.json, so that ingest needs
    no rig file."""
    segs = {}
    for s in rig.segments.values():
        d: dict = {"sensor": s.sensor, **({"radius": s.radius} if s.radius is not None else {}),
                   "inward": _axis_name(s.inward), "along": _axis_name(s.along)}
        if s.placement is not None:
            d.update(on=s.placement.on, toward=s.placement.toward, at=s.placement.at)
        segs[s.name] = d
    joints = {}
    for j in rig.joints:
        d = {"child": j.child, "dof": j.dof}
        if j.parent is not None:
            d["parent"] = j.parent
        if j.limits is not None:
            d["limits"] = np.rad2deg(j.limits).tolist()
        if j.prior is not None:
            d["prior"] = list(j.prior)
        joints[j.name] = d
    out = {"name": rig.name, "root": rig.root.name, "root_at": list(rig.root_at),
           "room_sensors": list(rig.room_sensors), "segments": segs, "joints": joints, "gloves": rig.gloves}
    if rig.world:
        out["world"] = dict(rig.world)
    if rig.device:
        out["device"] = rig.device
    if rig.glove_calibration:
        out["glove_calibration"] = dict(rig.glove_calibration)
    return out


def _axis_name(v: np.ndarray) -> str:
    k = int(np.argmax(np.abs(v)))
    return ("-" if v[k] < 0 else "") + "xyz"[k]


def load_rig(path: str | os.PathLike) -> Rig:
    """Read a rig TOML file."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such rig file", path)
    data = read_toml(path)
    return parse_rig(data, str(path))


def default_rig_path() -> Path:
    """The bundled default rig (the paper's 16 sensors, 15 joints, two gloves): impress/solve/rigs/body16.toml
    (found without importing the solve stage)."""
    return Path(str(resources.files("impress") / "solve" / "rigs" / "body16.toml"))


def default_rig() -> Rig:
    """The bundled default rig, read afresh (a Rig holds mutable tables)."""
    return load_rig(default_rig_path())


@functools.cache
def default_glove_calibration() -> tuple[float, float]:
    """(offset counts, gain degrees per count) of the default rig's [glove_calibration]: the CyberGlove
    calibration of a glove recorded without a file of its own."""
    g = default_rig().glove_calibration
    if g is None:
        raise InputError("the default rig has no [glove_calibration] table", default_rig_path())
    return g["offset"], g["gain"]
