"""Variants ready for loops: each variant's in-place form, the layer a shot's value clips loop.

A variant is a seamless loop of L frames that travels: its travelling root (the first joint whose
translation moves: Bandai's Hips) is `loop_travel` further on at frame L than at frame 0. Its in-place
form takes that travel out, linearly over the loop, and the loop's mean ground position with it, so
the cycle walks on the spot about the origin of its SkelRoot (its heading is kept):

    in_place(f) = variant(f) - loop_travel * f / L - origin          (the travelling root's x and z)

and in_place(L) = in_place(0) exactly: the layer holds L + 1 samples, 0 .. L, the last one closing the
seam, so that a value clip looping it interpolates between frame L - 1 and the next loop's frame 0
as it does between any two frames; its authored time range is the loop's own, 0 .. L - 1.

The travel lives in the layer's metadata, `customLayerData["impress"]["loop"]`:

    inPlace = 1, frames = L, fps, velocity = (vx, 0, vz) m/s and loopTravel = (dx, 0, dz) m in
    SkelRoot space, origin = the (x, 0, z) taken out, root = the travelling joint's name,
    travelling = the variant's own layer (relative to this one)

Layer metadata rather than a schema attribute because the velocity is a fact about the layer as a
whole, next to its time codes: a shot reads it with Sdf from the clip asset it is about to loop,
without composing anything, and a value clip brings only time samples into a stage, so an attribute
authored in the in-place layer would not reach the agent that plays it anyway.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from impress.errors import InputError
from impress.motion import Motion

LOOP_KEY = "loop"  # under customLayerData["impress"]


def root_index(motion: Motion, name: str | None = None) -> int:
    """The joint that carries the travel: `name` (a blend's info["root"]) when the skeleton has it, else
    the first joint whose local translation moves (impress.characters.retarget.travelling_root)."""
    if name is not None and name in motion.skeleton.names:
        return motion.skeleton.index(name)
    from impress.characters.retarget import travelling_root

    return travelling_root(motion)


def in_place(motion: Motion, loop_travel: Any, root: int) -> tuple[Motion, dict[str, Any]]:
    """The in-place form of a seamless loop (L frames) travelling `loop_travel` (x, z) metres per loop
    in the root's parent frame: L + 1 frames (the last closes the seam), and its loop facts (the
    customLayerData of the module docstring, velocity in SkelRoot space)."""
    n = motion.num_frames
    travel = np.asarray(loop_travel, dtype=np.float64).reshape(2)
    trans = motion.translations.copy()
    xz = trans[:, root][:, [0, 2]] - np.outer(np.arange(n) / n, travel)
    origin = xz.mean(axis=0)
    trans[:, root, 0], trans[:, root, 2] = (xz - origin).T
    trans = np.concatenate([trans, trans[:1]])
    rots = np.concatenate([motion.rotations, motion.rotations[:1]])
    out = motion.with_arrays(trans, rots, metadata={**motion.metadata, "in_place": True})
    parent = int(motion.skeleton.parents[root])
    turn = np.eye(3) if parent < 0 else motion[0:1].world_transforms()[0][0, parent]
    step = turn @ np.array([travel[0], 0.0, travel[1]])  # the loop's travel in SkelRoot space
    facts = {
        "inPlace": 1, "frames": n, "fps": float(motion.fps), "root": motion.skeleton.names[root],
        "loopTravel": tuple(float(v) for v in step),
        "velocity": tuple(float(v) for v in step * motion.fps / n),
        "origin": tuple(float(v) for v in turn @ np.array([origin[0], 0.0, origin[1]])),
    }
    return out, facts


def scaled_facts(facts: Mapping[str, Any], ratio: float) -> dict[str, Any]:
    """The loop facts of the in-place form retargeted onto a character whose travelling root goes
    `ratio` (its leg ratio) as far as the source's (impress.characters.retarget)."""
    out = dict(facts)
    for key in ("loopTravel", "velocity", "origin"):
        out[key] = tuple(float(v) * ratio for v in facts[key])
    return out


def annotate_loop(stage: Any, facts: Mapping[str, Any], travelling: str) -> None:
    """Author the loop facts as the stage's root layer metadata and its range as the loop's own
    (0 .. L-1; the closing sample L lies past it). Called before the layer's one save."""
    from pxr import Gf

    layer = stage.GetRootLayer()
    loop = {k: (Gf.Vec3d(*v) if isinstance(v, tuple) else v) for k, v in facts.items()}
    loop["travelling"] = travelling
    data = dict(layer.customLayerData)
    data["impress"] = {**dict(data.get("impress") or {}), LOOP_KEY: loop}
    layer.customLayerData = data
    stage.SetEndTimeCode(max(int(facts["frames"]) - 1, 0))


def read_loop(path: str | os.PathLike) -> dict[str, Any]:
    """The loop facts of an in-place layer (read with Sdf; nothing composed): frames, fps, velocity,
    loopTravel, origin (tuples of floats), root, travelling. InputError when it has none."""
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(os.fspath(path))
    if layer is None:
        raise InputError("not a readable USD layer", path)
    loop = (layer.customLayerData.get("impress") or {}).get(LOOP_KEY)
    if not loop or not loop.get("inPlace"):
        raise InputError("not an in-place loop layer (no customLayerData impress.loop)", path)
    out = {k: (tuple(float(x) for x in v) if hasattr(v, "__len__") and not isinstance(v, str) else v)
           for k, v in dict(loop).items()}
    out["frames"], out["fps"] = int(out["frames"]), float(out["fps"])
    return out


def write_in_place(motion: Motion, info: Mapping[str, Any], layer: str | os.PathLike, *, name: str,
                   character: tuple[Any, Any, Any] | None = None,
                   character_layer: str | os.PathLike | None = None,
                   contacts: Any = None) -> list[tuple[Path, dict[str, Any]]]:
    """Write the in-place form of the variant `motion` (a blend's seamless loop, with its `info`:
    loop_travel, root, the ImpressionAPI fields) beside its layer `layer` (in_place_path), and, with
    `character` (asset path, rest Motion, retargeting plan), its retargeted in-place form beside
    `character_layer`. ImpressionAPI on each as on the variant; the variant's foot `contacts`
    (impress.spectral.feet.Contacts, L frames) as ContactsAPI on the in-place form, the closing sample
    repeating the first, so a shot's clips loop the plants with the pose. Returns [(path, loop facts)]."""
    from impress.usd.impression import apply_impression, impression_fields
    from impress.usd.skel import write_capture_layer

    if info.get("loop_travel") is None:
        raise ValueError("the variant is not a seamless loop (no loop_travel): no in-place form")
    fields = impression_fields(info)
    moved, facts = in_place(motion, info["loop_travel"], root_index(motion, info.get("root")))
    layer = Path(layer)
    out = [(in_place_path(layer), facts)]

    closed = None
    if contacts is not None and contacts.num_frames == motion.num_frames:
        from dataclasses import replace

        closed = replace(contacts, planted=np.concatenate([contacts.planted, contacts.planted[:1]]))

    def annotate(travelling: Path, loop: Mapping[str, Any], plants: Any = None):
        def run(stage: Any, skel_prim: Any, anim_prim: Any) -> None:
            apply_impression(anim_prim, **fields)
            if plants is not None:
                from impress.usd.contacts import author_contacts

                author_contacts(stage, anim_prim, plants, str(info.get("feet") or "capture"))
            annotate_loop(stage, loop, "./" + travelling.name)
        return run

    write_capture_layer(moved, out[0][0], name=name, annotate=annotate(layer, facts, closed))
    if character is not None:
        from impress.characters.retarget import retarget
        from impress.usd.character import write_animated

        asset, rest, plan = character
        travelling = Path(character_layer)
        facts_c = scaled_facts(facts, float(plan.leg_ratio))
        out.append((in_place_path(travelling), facts_c))
        write_animated(asset, retarget(moved, rest, plan.mapping, prepared=plan), out[1][0], name=name,
                       doc=f"{travelling.stem}: in place", annotate=annotate(travelling, facts_c))
    return out


def in_place_path(layer: str | os.PathLike) -> Path:
    """Where a variant layer's in-place form lives: variants/sad_p050.usdc -> variants/sad_p050.inplace.usdc."""
    layer = Path(layer)
    return layer.with_name(f"{layer.stem}.inplace{layer.suffix}")


__all__ = ["LOOP_KEY", "annotate_loop", "in_place", "in_place_path", "read_loop", "root_index", "scaled_facts",
           "write_in_place"]
