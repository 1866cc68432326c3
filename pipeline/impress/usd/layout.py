"""Where a shot's agents stand and what they play: the layout TOML, or a grid from a seed.

LAYOUT.toml (every key optional but the groups' own):

    spacing = 2.0                       # default grid spacing, metres (or [dx, dz])

    [[group]]                           # a formation: `count` agents on a grid about `start`
    name = "marchers"                   # prim names marchers_000, marchers_001, ... (default group_N)
    count = 40                          # one group may leave it out: it takes the agents left over
    variants = { sad_p050 = 2, standard = 1 }   # weights; or ["a", "b"] (equal); or variant = "a"
    start = [0.0, 0.0]                  # x, z metres: the grid's centre
    heading = 0.0                       # degrees about +Y: 0 walks towards +Z, 90 towards +X
    columns = 8                         # across the heading (default: a square)
    spacing = [2.0, 2.0]                # across, along (default: the top-level spacing)
    offset = 12                         # phase in whole frames (default: random per agent)
    path = [[0, 0], [0, 10], [10, 10]]  # a polyline (x, z) each agent walks, shifted by its place
                                        # in the formation; its start is the path's first point

    [[agent]]                           # one agent: a group of one, named `name`
    name = "hero"
    variant = "happy_p100"
    start = [0.0, -3.0]

Without a layout: one group of N on a square grid about the origin, heading +Z, each agent a random
variant and offset. Everything random comes from one numpy Generator seeded with --seed, drawn in a
fixed order, so the same seed gives the same agents (and the same bytes).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from impress.errors import InputError
from impress.usd.shots import Agent

SPACING = 2.0
_GROUP_KEYS = {"name", "count", "variants", "variant", "start", "heading", "columns", "spacing", "offset", "path"}


def _number(value: Any, where: str, src: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"must be a finite number, got {value!r}", src, where)
    return float(value)


def _xz(value: Any, where: str, src: Any) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise InputError(f"must be [x, z] in metres, got {value!r}", src, where)
    return _number(value[0], f"{where}[0]", src), _number(value[1], f"{where}[1]", src)


def _weights(group: Mapping[str, Any], known: Sequence[str], where: str, src: Any) -> dict[str, float]:
    """The group's variant weights: {name: weight > 0}; every name one of the library's."""
    if "variant" in group and "variants" in group:
        raise InputError("give variant or variants, not both", src, where)
    raw = group.get("variants", group.get("variant"))
    if raw is None:
        return {v: 1.0 for v in known}
    if isinstance(raw, str):
        raw = [raw]
    if isinstance(raw, list):
        raw = {v: 1.0 for v in raw}
    if not isinstance(raw, Mapping) or not raw:
        raise InputError(f"must name variants (a name, a list or {{name = weight}}), got {raw!r}", src,
                         f"{where}.variants")
    out = {}
    for name, w in raw.items():
        if name not in known:
            raise InputError(f"unknown variant {name!r} (the library has: {', '.join(known)})", src,
                             f"{where}.variants")
        w = _number(w, f"{where}.variants.{name}", src)
        if w <= 0:
            raise InputError(f"weight of {name!r} must be > 0, got {w}", src, f"{where}.variants.{name}")
        out[name] = w
    return out


def _count(value: Any, where: str, src: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"must be a whole number >= 1, got {value!r}", src, where)
    return value


def read_layout(path: str | os.PathLike) -> dict[str, Any]:
    """The layout TOML's groups, checked for shape (names against the library later, in place_agents):
    {"spacing": (dx, dz), "groups": [dict]} with [[agent]] entries as groups of one."""
    from impress.errors import read_toml

    doc = read_toml(path)
    unknown = set(doc) - {"spacing", "group", "agent"}
    if unknown:
        raise InputError(f"unknown key {sorted(unknown)[0]!r} (have: spacing, [[group]], [[agent]])", path)
    groups = []
    for table in ("group", "agent"):
        entries = doc.get(table, [])
        if not isinstance(entries, list):
            raise InputError(f"must be an array of tables ([[{table}]])", path, table)
        for i, g in enumerate(entries):
            where = f"{table}[{i}]"
            if not isinstance(g, Mapping):
                raise InputError("must be a table", path, where)
            bad = set(g) - _GROUP_KEYS
            if bad:
                raise InputError(f"unknown key {sorted(bad)[0]!r}", path, where)
            if table == "agent":
                if "count" in g:
                    raise InputError("an [[agent]] is one agent: no count", path, where)
                if "name" not in g:
                    raise InputError("an [[agent]] needs a name", path, where)
                g = {**g, "count": 1}
            groups.append((where, dict(g)))
    if not groups:
        raise InputError("no [[group]] or [[agent]]: nothing to place", path)
    spacing = doc.get("spacing", SPACING)
    return {"spacing": _spacing(spacing, "spacing", path), "groups": groups, "source": path}


def _spacing(value: Any, where: str, src: Any) -> tuple[float, float]:
    pair = _xz(value, where, src) if isinstance(value, (list, tuple)) else (_number(value, where, src),) * 2
    if min(pair) <= 0:
        raise InputError(f"must be > 0, got {value!r}", src, where)
    return pair


def _identifier(name: Any, where: str, src: Any) -> str:
    from impress.usd.skel import prim_name

    if not isinstance(name, str) or not name or prim_name(name) != name:
        raise InputError(f"must be a USD identifier (letters, digits, _; not first a digit), got {name!r}",
                         src, where)
    return name


def place_agents(n: int | None, loops: Mapping[str, int], seed: int, layout: Mapping[str, Any] | None = None
                 ) -> list[Any]:
    """The shot's agents (impress.usd.shots.Agent): `n` of them (None: the layout's count), on the
    layout's groups or, without one, on a square grid; `loops` the library's {variant: loop frames}.
    InputError when the agents do not fit the layout or it names a variant the library lacks."""
    rng = np.random.default_rng(seed)
    known = list(loops)
    if layout is None:
        if n is None:
            raise InputError("--agents N is needed without a layout")
        groups = [("grid", {"name": "agent", "count": n})]
        spacing, src = (SPACING, SPACING), None
    else:
        groups, spacing, src = layout["groups"], layout["spacing"], layout["source"]
    counts = []
    open_group = None
    for where, g in groups:
        if "count" in g:
            counts.append(_count(g["count"], f"{where}.count", src))
        elif open_group is not None:
            raise InputError(f"only one group may leave out its count ({open_group} does too)", src, where)
        else:
            open_group = where
            counts.append(0)
    fixed = sum(counts)
    if n is None:
        if open_group is not None:
            raise InputError(f"{open_group} has no count: give --agents N", src)
        n = fixed
    if fixed > n:
        raise InputError(f"{n} agents do not fit the layout: its groups' counts add up to {fixed}", src)
    if fixed < n and open_group is None:
        raise InputError(f"the layout places {fixed} agents, not {n} (leave one group's count out to take "
                         "the rest)", src)
    if open_group is not None:
        counts = [n - fixed if c == 0 else c for c in counts]
    agents: list[Agent] = []
    names: set[str] = set()
    for (where, g), count in zip(groups, counts, strict=True):
        agents += _group(g, count, where, known, loops, spacing, rng, src, len(groups), names)
    return agents


def _group(g: Mapping[str, Any], count: int, where: str, known: Sequence[str], loops: Mapping[str, int],
           spacing: tuple[float, float], rng: np.random.Generator, src: Any, n_groups: int,
           names: set[str]) -> list[Agent]:
    weights = _weights(g, known, where, src)
    is_agent = where.startswith("agent")
    name = _identifier(g.get("name", f"group_{where.split('[')[1][:-1]}" if n_groups > 1 else "agent"),
                       f"{where}.name", src)
    if "path" in g and "start" in g:
        raise InputError("give start or path (whose first point is the start), not both", src, where)
    if "path" in g:
        raw = g["path"]
        if not isinstance(raw, list) or len(raw) < 2:
            raise InputError(f"must be a list of at least two [x, z] points, got {raw!r}", src, f"{where}.path")
        path = np.array([_xz(p, f"{where}.path[{i}]", src) for i, p in enumerate(raw)])
        if np.all(np.linalg.norm(np.diff(path, axis=0), axis=1) < 1e-9):
            raise InputError("the path does not go anywhere (all its points are one)", src, f"{where}.path")
        start = path[0]
        first = path[np.argmax(np.linalg.norm(path - path[0], axis=1) > 1e-9)] - path[0]
        heading = math.degrees(math.atan2(first[0], first[1]))
        if "heading" in g:
            raise InputError("a path sets the heading: give one or the other", src, where)
    else:
        path = None
        start = np.array(_xz(g["start"], f"{where}.start", src) if "start" in g else (0.0, 0.0))
        heading = _number(g.get("heading", 0.0), f"{where}.heading", src)
    columns = g.get("columns", max(1, math.ceil(math.sqrt(count))))
    columns = _count(columns, f"{where}.columns", src)
    across, along = _spacing(g["spacing"], f"{where}.spacing", src) if "spacing" in g else spacing
    rows = math.ceil(count / columns)
    i = np.arange(count)
    col, row = i % columns, i // columns
    # across the heading (+x, the walker's left, at heading 0) and behind it
    u = (col - (min(columns, count) - 1) / 2.0) * across
    v = -(row - (rows - 1) / 2.0) * along
    h = math.radians(heading)
    side, ahead = np.array([math.cos(h), -math.sin(h)]), np.array([math.sin(h), math.cos(h)])
    places = start + u[:, None] * side + v[:, None] * ahead
    variants_ = list(weights)
    p = np.array([weights[v_] for v_ in variants_])
    chosen = rng.choice(len(variants_), size=count, p=p / p.sum())
    if "offset" in g:
        off = g["offset"]
        if isinstance(off, bool) or not isinstance(off, int) or off < 0:
            raise InputError(f"must be a whole number of frames >= 0, got {off!r}", src, f"{where}.offset")
        offsets = np.full(count, off)
    else:
        offsets = None
    draws = rng.random(count)  # drawn whatever the offset, so a fixed offset leaves the others' alone
    out = []
    width = max(3, len(str(count - 1)))
    for k in range(count):
        vname = variants_[chosen[k]]
        frames = loops[vname]
        off = int(offsets[k]) % frames if offsets is not None else int(draws[k] * frames)
        agent_name = name if is_agent else f"{name}_{k:0{width}d}"
        if agent_name in names:
            raise InputError(f"agent name {agent_name!r} is used twice", src, f"{where}.name")
        names.add(agent_name)
        shift = places[k] - start
        out.append(Agent(agent_name, vname, off, (float(places[k][0]), float(places[k][1])), heading,
                         None if path is None else tuple((float(x), float(z)) for x, z in path + shift)))
    return out


__all__ = ["SPACING", "place_agents", "read_layout"]
