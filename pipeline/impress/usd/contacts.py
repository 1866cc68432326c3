"""Foot contacts in USD: ContactsAPI on a capture or blend layer's SkelAnimation (schemas/schema.usda).

    author_contacts(stage, anim_prim, contacts, feet="clean")   # contacts:joints, groundHeights, timing, feet,
                                                                # and contacts:planted sampled at 0..F-1
    read_contacts(anim_prim, frames) -> Contacts | None         # back, over the stage's frames

The per-frame plants are time samples of one bool[] attribute (parallel to contacts:joints), authored
through the Sdf layer in one change block as the animation's own samples are, so they travel into
value clips with them; the joints, ground heights and how the plants were found are defaults on the same
prim (the prim that holds the clips, so a clipped variant reads them too).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

import impress  # noqa: F401  (registers the schemas)
from impress.spectral.feet import Contacts

CONTACTS_API = "ContactsAPI"
JOINTS, GROUND, PLANTED, TIMING, FEET = (f"contacts:{n}" for n in ("joints", "groundHeights", "planted",
                                                                    "timing", "feet"))
FEET_VALUES = ("clean", "keep", "capture")


def author_contacts(stage: Any, anim_prim: Any, contacts: Contacts, feet: str = "capture") -> None:
    """Apply ContactsAPI to `anim_prim` and author `contacts` (plants sampled at time codes 0..F-1 of
    the edit target layer); `feet` says what was done with them (clean, keep, capture)."""
    from pxr import Sdf, Vt

    from impress._schemas import require_schema

    if feet not in FEET_VALUES:
        raise ValueError(f"feet must be one of {', '.join(FEET_VALUES)}, not {feet!r}")
    if not anim_prim.ApplyAPI(CONTACTS_API):
        require_schema(CONTACTS_API)
        raise RuntimeError(f"cannot apply {CONTACTS_API} to {anim_prim.GetPath()}")
    anim_prim.CreateAttribute(JOINTS, Sdf.ValueTypeNames.StringArray).Set(Vt.StringArray(list(contacts.joints)))
    anim_prim.CreateAttribute(GROUND, Sdf.ValueTypeNames.DoubleArray).Set(
        Vt.DoubleArray.FromNumpy(np.asarray(contacts.ground, dtype=np.float64)))
    anim_prim.CreateAttribute(TIMING, Sdf.ValueTypeNames.Token).Set(contacts.timing)
    anim_prim.CreateAttribute(FEET, Sdf.ValueTypeNames.Token).Set(feet)
    attr = anim_prim.CreateAttribute(PLANTED, Sdf.ValueTypeNames.BoolArray)
    layer = stage.GetEditTarget().GetLayer()
    path = attr.GetPath()
    planted = np.ascontiguousarray(contacts.planted, dtype=bool)
    with Sdf.ChangeBlock():
        for f in range(planted.shape[0]):
            layer.SetTimeSample(path, float(f), Vt.BoolArray.FromNumpy(planted[f]))


def capture_annotation(motion: Any, then: Callable | None = None) -> Callable:
    """An annotate hook for impress.usd.skel.write_capture_layer that authors the capture's own contacts
    (detected on it; nothing for a skeleton without feet), then runs `then` (another hook) if given."""
    from impress.spectral.feet import detect_contacts

    contacts = detect_contacts(motion)

    def annotate(stage: Any, skel_prim: Any, anim_prim: Any) -> None:
        if contacts is not None:
            author_contacts(stage, anim_prim, contacts, "capture")
        if then is not None:
            then(stage, skel_prim, anim_prim)

    return annotate


class StreamedContacts:
    """capture_annotation for a take authored a block of frames at a time (impress.usd.skel.
    write_capture_blocks): `add` takes each block as it passes and keeps only its contact joints' world
    positions ([k,K,3]); `annotate`, the hook, detects the plants on the whole take from those, the same
    contacts capture_annotation finds on the whole Motion."""

    def __init__(self, skeleton: Any, fps: float) -> None:
        from impress.spectral.feet import find_feet

        self.skeleton, self.fps, self.feet = skeleton, fps, find_feet(skeleton)
        self.parts: list[np.ndarray] = []

    def add(self, translations: np.ndarray, rotations: np.ndarray) -> None:
        if self.feet is not None:
            from impress.motion import Motion
            from impress.spectral.feet.contacts import contact_positions

            self.parts.append(contact_positions(Motion(self.skeleton, self.fps, translations, rotations), self.feet))

    def annotate(self, stage: Any, skel_prim: Any, anim_prim: Any) -> None:
        if self.feet is None or not self.parts:
            return
        from impress.spectral.feet.contacts import contacts_from_positions

        pos, self.parts = np.concatenate(self.parts), []
        author_contacts(stage, anim_prim, contacts_from_positions(self.skeleton.names, self.feet, pos, self.fps),
                        "capture")


def read_contacts(anim_prim: Any, times: np.ndarray, meters_per_unit: float = 1.0) -> tuple[Contacts, str] | None:
    """The contacts authored on `anim_prim` at time codes `times` and what was done with them (clean,
    keep, capture); None where the prim has none (or they do not fit its joints and frames). Ground
    heights in metres (stage units times `meters_per_unit`)."""
    if not anim_prim or not anim_prim.HasAPI(CONTACTS_API):
        return None
    joints_attr, planted_attr = anim_prim.GetAttribute(JOINTS), anim_prim.GetAttribute(PLANTED)
    if not joints_attr or not planted_attr or not planted_attr.HasValue():
        return None
    joints = tuple(str(j) for j in joints_attr.Get() or [])
    ground = np.asarray(anim_prim.GetAttribute(GROUND).Get() or [], dtype=np.float64) * meters_per_unit
    rows = [planted_attr.Get(float(t)) for t in times]
    if not joints or ground.shape != (len(joints),) or any(r is None or len(r) != len(joints) for r in rows):
        return None
    planted = np.array([np.asarray(r, dtype=bool) for r in rows]).reshape(len(times), len(joints))
    timing = str(anim_prim.GetAttribute(TIMING).Get() or "detected")
    feet = str(anim_prim.GetAttribute(FEET).Get() or "capture")
    return Contacts(joints=joints, planted=planted, ground=ground, timing=timing), feet


def stage_contacts(stage: Any, num_frames: int) -> Contacts | None:
    """The contacts of the SkelAnimation bound to the stage's Skeleton (composed: an asset root with a
    variant selected reads its variant's), over its first `num_frames` frames; None where it has none."""
    from pxr import UsdGeom, UsdSkel

    from impress.usd import skel

    anim = UsdSkel.BindingAPI(skel.find_skeleton(stage).GetPrim()).GetInheritedAnimationSource()
    start = stage.GetStartTimeCode() if stage.HasAuthoredTimeCodeRange() else 0.0
    got = read_contacts(anim, start + np.arange(num_frames), UsdGeom.GetStageMetersPerUnit(stage))
    return None if got is None else got[0]
