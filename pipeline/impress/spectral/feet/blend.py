"""The feet of a blend: its plants from the inputs' plant timing, and its footskate cleanup.

`blend_contacts` samples the blended plant timing (timing.blend_timing) at the blend's frames: frame n
is at phase n * step - shift of the aligned inputs' window (the blend's tempo and its weighted time
shift, as synthesis evaluates the spectra). A seamless loop, and a blend that keeps only whole
harmonics (the mean cycle), take the mean cycle's plants: the same in every cycle, so that the cleaned
legs repeat as the loop does (the window's cycles differ by a frame or two in their plants). Where the
inputs' plants cannot be blended, the blend's own plants are detected on it, against the blended ground
heights. `feet_of_blend` then cleans the feet (cleanup.py) unless `feet="keep"`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from impress.errors import InputError
from impress.motion import Motion
from impress.spectral.feet.cleanup import clean_feet
from impress.spectral.feet.contacts import Contacts, contact_positions, contacts_from_positions, tidy_plants
from impress.spectral.feet.timing import blend_timing, mean_cycle

FEET_MODES = ("clean", "keep")


def check_mode(feet: str) -> str:
    """The feet option, checked: 'clean' (hold the plants, the default) or 'keep' (the blend as it is)."""
    if feet not in FEET_MODES:
        raise InputError(f"feet must be one of {', '.join(FEET_MODES)}, not {feet!r}")
    return feet


def blend_contacts(
    standard: Any,
    comparisons: Sequence[tuple[Any, float]],
    shifts: Sequence[float],
    motion: Motion,
    *,
    step: float,
    shift: float,
    whole_cycles: bool,
    cyclic: bool,
) -> Contacts | None:
    """The blend's plants (Contacts over its frames), None when the inputs have no feet. `standard` and
    `comparisons` are Spectra (their `feet` PlantTiming), `shifts` each comparison's time shift
    (cycles), `step` the blend's cycles per frame, `shift` its own time shift, `whole_cycles` False
    for a blend of the mean cycle, `cyclic` for a seamless loop (both take the mean cycle's plants)."""
    timing = standard.feet
    if timing is None or any(s.feet is None for s, _ in comparisons):
        return None
    blended = blend_timing(timing, [(s.feet, w, d) for (s, w), d in zip(comparisons, shifts, strict=True)])
    period = None
    if blended is not None and (not whole_cycles or cyclic):
        blended = mean_cycle(blended)
        period = 1.0
    if blended is None:  # the plants do not match: the blend's own, against the blended ground
        ground = timing.ground.copy()
        for s, w in comparisons:
            ground = ground + w * (s.feet.ground - timing.ground)
        pos = contact_positions(motion, timing.feet)
        found = contacts_from_positions(motion.skeleton.names, timing.feet, pos, motion.fps, ground=ground,
                                        cyclic=cyclic)
        return Contacts(joints=timing.joints, planted=found.planted, ground=ground, timing="detected")
    phase = np.arange(motion.num_frames) * step - shift
    planted = tidy_plants(blended.planted(phase, period), motion.fps, cyclic=cyclic)
    return Contacts(joints=timing.joints, planted=planted, ground=blended.ground, timing="blended")


def feet_of_blend(
    standard: Any,
    motion: Motion,
    contacts: Contacts | None,
    feet: str,
    loop_travel: np.ndarray | None,
) -> tuple[Motion, dict]:
    """The blend's motion with its feet cleaned (feet='clean') or as it is ('keep'), and the facts for
    its info: {'feet': mode, 'contacts': how the plants were found, 'feet_cleanup': what was done}."""
    info: dict = {"feet": feet, "contacts": None if contacts is None else contacts.timing}
    if feet != "clean" or contacts is None:
        return motion, info
    cleaned, report = clean_feet(motion, contacts, standard.feet.feet, standard.root, loop_travel=loop_travel)
    info["feet_cleanup"] = report.as_dict()
    return cleaned, info
