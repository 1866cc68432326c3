"""The second half of the spec check: every input of a library loaded and analysed, once, before any
work, and refused when it cannot be blended (no stable period, too short, a skeleton that differs from
the standard's, a different root joint), with one line naming the spec's key and the file. The
analyses are then the build's: the blends use them as they are, so each input is still parsed and
analysed exactly once per build.

    inputs = check_inputs(spec)          # InputError before any work
    inputs.spectra["sad"], inputs.motions["standard"]
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from impress.batch.spec import STANDARD, LibrarySpec
from impress.errors import InputError


@dataclass(frozen=True)
class Inputs:
    """The spec's inputs by name ('standard' and each impression): their Motions and Spectra."""

    motions: dict[str, Any]
    spectra: dict[str, Any]


def check_inputs(spec: LibrarySpec) -> Inputs:
    """Load and analyse every input of `spec` (with its [blend] cycles), and check that each impression
    can be blended with the standard. InputError naming the spec file, the input's key and the input
    file for the first input that cannot (the message counts the others that cannot either)."""
    from impress.spectral import analyze
    from impress.spectral.synthesis import check_comparisons
    from impress.usd.load import load_motion

    cycles = spec.blend.get("cycles")
    motions: dict[str, Any] = {}
    spectra: dict[str, Any] = {}
    problems: list[tuple[str, str]] = []  # (spec key, reason)
    for name in (STANDARD, *spec.impressions):
        key = STANDARD if name == STANDARD else f"impressions.{name}"
        try:
            motions[name] = load_motion(spec.input_path(name), units=spec.units)
            spectra[name] = analyze(motions[name], cycles=cycles) if cycles else analyze(motions[name])
            if name != STANDARD and STANDARD in spectra:
                check_comparisons(spectra[STANDARD], [(spectra[name], 1.0)])
        except InputError as exc:
            problems.append((key, _reason(spec, name, exc)))
    if problems:
        (key, reason), more = problems[0], [k for k, _ in problems[1:]]
        also = f" (and {len(more)} more input(s) cannot be blended: {', '.join(more)})" if more else ""
        raise InputError(reason + also, spec.path, key)
    return Inputs(motions, spectra)


def _reason(spec: LibrarySpec, name: str, exc: InputError) -> str:
    """The input file (as the spec names it, relative to the spec's folder when inside it) and why."""
    path = spec.input_path(name)
    shown = os.path.relpath(path, spec.path.parent) if path.is_relative_to(spec.path.parent) else str(path)
    detail = exc.detail if exc.path in (None, str(path)) else str(exc)
    return f"{shown} cannot be blended: {detail}"
