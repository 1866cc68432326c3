"""The second half of the spec check: every input of a library loaded and analysed, once, before any
work, and refused when it cannot be blended (no stable period, too short, a skeleton that differs from
the standard's, a different root joint), with one line naming the spec's key and the file. The
analyses are then the build's: the blends use them as they are, so each input is still parsed and
analysed exactly once per build.

    inputs = check_inputs(spec)          # InputError before any work
    inputs.spectra["sad"], inputs.motions["standard"]

An impression on another skeleton is retargeted onto the standard's first (its `map`, or the automatic
match; refused naming the standard's joints it cannot match). A spec's [character] is read here too
(a character asset, or a glTF file to import), its joint map checked or matched, and the retargeting
from the standard's skeleton onto it planned once for every variant (`inputs.character`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from impress.batch.spec import STANDARD, LibrarySpec
from impress.errors import InputError


@dataclass(frozen=True)
class CharacterInput:
    """The library's character: its rest pose, the joint map from the standard (character joint ->
    standard joint), the retargeting plan, and the Character read from a glTF file (to write into the
    library; None for a character asset, which the library references where it is)."""

    rest: Any
    mapping: dict[str, str]
    plan: Any
    imported: Any = None


@dataclass(frozen=True)
class Inputs:
    """The spec's inputs by name ('standard' and each impression): their Motions and Spectra; the
    character, when the spec has one."""

    motions: dict[str, Any]
    spectra: dict[str, Any]
    character: CharacterInput | None = None


def check_inputs(spec: LibrarySpec) -> Inputs:
    """Load and analyse every input of `spec` (with its [blend] cycles), and check that each impression
    can be blended with the standard. InputError naming the spec file, the input's key and the input
    file for the first input that cannot (the message counts the others that cannot either)."""
    from impress.spectral import analyze
    from impress.spectral.synthesis import check_comparisons
    from impress.usd.load import load_motion

    cycles = spec.blend.get("cycles")
    feet = {"feet_joints": spec.blend["foot_joints"]} if "foot_joints" in spec.blend else {}
    motions: dict[str, Any] = {}
    spectra: dict[str, Any] = {}
    problems: list[tuple[str, str]] = []  # (spec key, reason)
    for name in (STANDARD, *spec.impressions):
        key = STANDARD if name == STANDARD else f"impressions.{name}"
        try:
            motions[name] = load_motion(spec.input_path(name), units=spec.units)
            if name != STANDARD and STANDARD in motions:
                from impress.usd.retargets import onto_standard

                motions[name] = onto_standard(motions[name], motions[STANDARD], str(spec.input_path(name)),
                                              str(spec.standard), spec.maps.get(name),
                                              source_path=spec.input_path(name), standard_path=spec.standard)
            spectra[name] = analyze(motions[name], **({"cycles": cycles} if cycles else {}), **feet)
            if name != STANDARD and STANDARD in spectra:
                check_comparisons(spectra[STANDARD], [(spectra[name], 1.0)])
        except InputError as exc:
            problems.append((key, _reason(spec, name, exc)))
    if problems:
        (key, reason), more = problems[0], [k for k, _ in problems[1:]]
        also = f" (and {len(more)} more input(s) cannot be blended: {', '.join(more)})" if more else ""
        raise InputError(reason + also, spec.path, key)
    character = check_character(spec, motions[STANDARD]) if spec.character is not None else None
    return Inputs(motions, spectra, character)


def check_character(spec: LibrarySpec, standard: Any) -> CharacterInput:
    """Read the spec's character, check or make its joint map, plan the retargeting of the standard's
    skeleton onto it; InputError naming the spec's character key."""
    from impress.characters.maps import read_map
    from impress.characters.matching import match_joints
    from impress.characters.retarget import plan

    c = spec.character
    imported = None
    try:
        if c.asset.suffix.lower() in (".gltf", ".glb"):
            from impress.characters.from_gltf import read_character

            imported = read_character(c.asset, name=spec.name)
            rest = imported.rest_motion()
        else:
            from impress.usd.character import is_character, read_rest

            if not is_character(c.asset):
                raise InputError("not a character asset (no Mesh bound to a Skeleton); `impress character "
                                 "mannequin` makes one for any skeleton", c.asset)
            rest = read_rest(c.asset)[0]
    except InputError as exc:
        raise InputError(f"{exc}", spec.path, "character.asset") from None
    if c.map is not None:
        try:
            mapping = read_map(c.map, rest.skeleton, standard.skeleton, str(c.asset), str(spec.standard))
        except InputError as exc:
            raise InputError(f"{exc}", spec.path, "character.map") from None
    else:
        mapping = match_joints(rest.skeleton, standard.skeleton, rest.world_positions()[0],
                               standard.world_positions()[0])
        if len(mapping) < 2:
            raise InputError("the character's joints could not be matched to the standard's automatically; "
                             "give [character] map = \"MAP.toml\" (character joint = standard joint lines)",
                             spec.path, "character")
    return CharacterInput(rest, mapping, plan(standard, rest, mapping), imported)


def _reason(spec: LibrarySpec, name: str, exc: InputError) -> str:
    """The input file (as the spec names it, relative to the spec's folder when inside it) and why."""
    path = spec.input_path(name)
    shown = os.path.relpath(path, spec.path.parent) if path.is_relative_to(spec.path.parent) else str(path)
    detail = exc.detail if exc.path in (None, str(path)) else str(exc)
    return f"{shown} cannot be blended: {detail}"
