"""Length units of files that carry none (BVH): the one list of unit names, and plain factors.

`units` is a name (`cm`, `m`, `mm`, `in`) or a plain factor, metres per file unit (`0.0254`), as a
string or a number. Everything that scales a file's lengths into metres asks `metres_per_unit`.
"""

from __future__ import annotations

import math

from impress.errors import InputError

UNIT_SCALE = {"cm": 0.01, "m": 1.0, "mm": 0.001, "in": 0.0254}  # metres per unit, the default first
DEFAULT = "cm"
HELP = f"length unit of BVH files: {', '.join(UNIT_SCALE)}, or metres per file unit (e.g. 0.0254); default {DEFAULT}"


def metres_per_unit(units: str | float) -> float:
    """Metres per file unit for a unit name or a plain positive factor; InputError otherwise."""
    if isinstance(units, str) and units in UNIT_SCALE:
        return UNIT_SCALE[units]
    try:
        factor = float(units)
    except (TypeError, ValueError):
        raise InputError(f"unknown unit {units!r}: choose one of {', '.join(UNIT_SCALE)}, or give metres per "
                         "file unit (e.g. 0.0254)") from None
    if isinstance(units, bool) or not math.isfinite(factor) or factor <= 0:
        raise InputError(f"units {units!r}: a factor must be a positive finite number of metres per file unit")
    return factor


def check_units(units: str | float) -> str:
    """`units` as the string a file's metadata records (a name, or the factor as written); InputError when
    it is neither. For argparse `type=` and spec checks."""
    metres_per_unit(units)
    return units if isinstance(units, str) else repr(float(units))


def describe(units: str | float) -> str:
    """`cm`, or `0.0254 m per unit` for a plain factor (for summaries)."""
    return units if isinstance(units, str) and units in UNIT_SCALE else f"{metres_per_unit(units):g} m per unit"


def suggest(height_m: float, units: str | float, target_m: float = 1.7) -> str:
    """What to pass instead when a figure comes out `height_m` tall in `units`: the factor that makes it
    `target_m`, and the unit name that comes closest to a person's height, if one lands in 1.2-2.2 m."""
    factor = metres_per_unit(units) * target_m / height_m
    named = sorted(UNIT_SCALE, key=lambda u: abs(math.log(UNIT_SCALE[u] / factor)))[0]
    got = height_m * UNIT_SCALE[named] / metres_per_unit(units)
    hint = f" (--units {named} gives {got:.2f} m)" if 1.2 <= got <= 2.2 and named != units else ""
    return f"--units {factor:.4g} would make it {target_m:g} m{hint}"
