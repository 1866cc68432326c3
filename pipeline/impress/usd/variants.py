"""Asset roots with an "impression" variant set: one thin .usda a pipeline references, whose variants
bring in each variant's animation layer as a payload.

    /<name>                         SkelRoot (defaultPrim), variantSet "impression", selection "standard"
    /<name>/Skeleton                Skeleton copied from the standard's capture layer (joints, bind and
                                    rest transforms, source facts), skel:animationSource -> Animation
    /<name>/Skeleton/Animation      SkelAnimation, empty in the root; each variant adds
                                        over "Animation" (payload = @variants/<v>.usdc@</<name>/Skeleton/Animation>)

The animation lives only behind payloads, so `Usd.Stage.Open(root, Usd.Stage.LoadNone)` opens no
variant layer at all: a browser of the library sees names, skeleton and selection for the price of one
small text layer. The root authors the time code range of its default variant (as that variant's
layer authors it; every variant layer authors its own, and variants can differ in length), and
timeCodesPerSecond is the library's frame rate.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from pxr import Sdf, Usd, UsdSkel

from impress.atomic import atomic_path
from impress.errors import InputError
from impress.usd.skel import quiet_composition, save_layer

VARIANT_SET = "impression"
DEFAULT_VARIANT = "standard"
SKELETON = "Skeleton"
ANIMATION = "Animation"


def write_asset_root(
    path: str | os.PathLike,
    name: str,
    skeleton_layer: str | os.PathLike,
    variants: Sequence[tuple[str, str]],
    *,
    default: str = DEFAULT_VARIANT,
    fps: float | None = None,
    source_root: str | None = None,
    doc: str | None = None,
    character: str | os.PathLike | None = None,
) -> Path:
    """Write the asset root `path` (.usda): SkelRoot `/<name>` with the Skeleton of `skeleton_layer` (a
    capture layer) and a variant set "impression" whose variants (name, layer path relative to the root)
    payload that layer's SkelAnimation. `source_root` is the SkelRoot path inside the variant layers
    (default `/<name>`). With `character` (a character asset), the root references it instead (its
    Skeleton, meshes and materials) and the variants (layers that play that character, impress.usd.
    character.write_animated) payload their SkelAnimation onto its Skeleton. Written atomically."""
    path = Path(path)
    names = [v for v, _ in variants]
    if default not in names:
        raise ValueError(f"default variant {default!r} is not among the variants")
    if len(set(names)) != len(names):
        raise ValueError("variant names must be unique")
    if character is not None:
        return _write_character_root(path, name, Path(character), variants, default=default, fps=fps, doc=doc)
    entry = Sdf.Layer.FindOrOpen(os.fspath(skeleton_layer))
    if entry is None:
        raise InputError("cannot open the skeleton's capture layer", skeleton_layer)
    src_root = Sdf.Path(source_root or _default_root(entry))
    src_skel = src_root.AppendChild(SKELETON)
    src = _layer_defining(entry, src_skel)
    if src is None:
        raise InputError(f"no Skeleton at {src_skel}", skeleton_layer)
    root_path = Sdf.Path.absoluteRootPath.AppendChild(name)
    skel_path = root_path.AppendChild(SKELETON)
    anim_path = skel_path.AppendChild(ANIMATION)

    layer = Sdf.Layer.CreateAnonymous(".usda")
    with Sdf.ChangeBlock():
        root = _root_prim(layer, name, doc or f"impress asset root {name!r}: variant set {VARIANT_SET!r}, one "
                          "payload per variant", entry, fps, path, variants, default)
    # CopySpec needs the destination's parent to exist, and works outside a change block.
    if not Sdf.CopySpec(src, src_skel, layer, skel_path):
        raise RuntimeError(f"cannot copy {src_skel} from {skeleton_layer}")
    with Sdf.ChangeBlock():
        skel = layer.GetPrimAtPath(skel_path)
        for child in list(skel.nameChildren.keys()):
            del skel.nameChildren[child]
        Sdf.PrimSpec(skel, ANIMATION, Sdf.SpecifierDef, "SkelAnimation")
        rel = skel.relationships.get("skel:animationSource")
        if rel is None:
            rel = Sdf.RelationshipSpec(skel, "skel:animationSource", custom=False)
        rel.targetPathList.ClearEditsAndMakeExplicit()
        rel.targetPathList.explicitItems[:] = [anim_path]

        vset = Sdf.VariantSetSpec(root, VARIANT_SET)
        target = src_root.AppendChild(SKELETON).AppendChild(ANIMATION)
        for vname, layer_path in variants:
            v = Sdf.VariantSpec(vset, vname)
            over_skel = Sdf.PrimSpec(v.primSpec, SKELETON, Sdf.SpecifierOver)
            over_anim = Sdf.PrimSpec(over_skel, ANIMATION, Sdf.SpecifierOver)
            over_anim.payloadList.Prepend(Sdf.Payload(_asset(layer_path), target))
        root.variantSetNameList.Prepend(VARIANT_SET)
        root.variantSelections[VARIANT_SET] = default
    with atomic_path(path) as tmp:
        save_layer(layer, path, export_to=tmp)
    return path


def _write_character_root(path: Path, name: str, character: Path, variants: Sequence[tuple[str, str]], *,
                          default: str, fps: float | None, doc: str | None) -> Path:
    """write_asset_root on a character: /<name> references the character's default prim; an over of its
    Skeleton binds Animation, which each variant payloads from its layer (the same prim path there)."""
    from impress.usd.character import character_skeleton_path

    asset = Sdf.Layer.FindOrOpen(os.fspath(character))
    if asset is None:
        raise InputError("cannot open the character asset", character)
    char_root, char_skel, _ = character_skeleton_path(character)
    rel = Sdf.Path(char_skel).MakeRelativePath(Sdf.Path(char_root))  # e.g. Skeleton
    root_path = Sdf.Path.absoluteRootPath.AppendChild(name)
    skel_path = root_path.AppendPath(rel)
    anim_path = skel_path.AppendChild(ANIMATION)
    layer = Sdf.Layer.CreateAnonymous(".usda")
    ref = Path(os.path.relpath(character.resolve(), path.parent.resolve())).as_posix()
    with Sdf.ChangeBlock():
        root = _root_prim(layer, name, doc or f"impress asset root {name!r} on {character.name}: variant set "
                          f"{VARIANT_SET!r}", asset, fps, path, variants, default)
        root.referenceList.Prepend(Sdf.Reference(ref if ref.startswith("../") else "./" + ref))

        def overs(parent: Sdf.PrimSpec, relative: Sdf.Path) -> Sdf.PrimSpec:
            spec = parent
            for part in relative.pathString.split("/"):
                spec = Sdf.PrimSpec(spec, part, Sdf.SpecifierOver)
            return spec

        skel = overs(root, rel)
        skel.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["SkelBindingAPI"]))
        Sdf.PrimSpec(skel, ANIMATION, Sdf.SpecifierDef, "SkelAnimation")
        rel_spec = Sdf.RelationshipSpec(skel, "skel:animationSource", custom=False)
        rel_spec.targetPathList.explicitItems[:] = [anim_path]
        vset = Sdf.VariantSetSpec(root, VARIANT_SET)
        for vname, layer_path in variants:
            v = Sdf.VariantSpec(vset, vname)
            over_anim = Sdf.PrimSpec(overs(v.primSpec, rel), ANIMATION, Sdf.SpecifierOver)
            over_anim.payloadList.Prepend(Sdf.Payload(_asset(layer_path), anim_path))
        root.variantSetNameList.Prepend(VARIANT_SET)
        root.variantSelections[VARIANT_SET] = default
    with atomic_path(path) as tmp:
        if not layer.Export(os.fspath(tmp)):
            raise RuntimeError(f"cannot write {path}")
    return path


def _root_prim(layer: Sdf.Layer, name: str, comment: str, source: Sdf.Layer, fps: float | None, path: Path,
               variants: Sequence[tuple[str, str]], default: str) -> Sdf.PrimSpec:
    """An asset root's layer metadata (default prim, comment, the frame rate, units and up axis of
    `source` unless `fps` is given, its default variant's time range) and its SkelRoot `/<name>`
    (kind component), which it returns."""
    layer.defaultPrim = name
    layer.comment = comment
    layer.timeCodesPerSecond = fps or source.timeCodesPerSecond
    layer.framesPerSecond = fps or source.framesPerSecond
    _author_range(layer, path, variants, default)
    for key, fallback in (("metersPerUnit", 1.0), ("upAxis", "Y")):
        layer.pseudoRoot.SetInfo(key, source.pseudoRoot.GetInfo(key) if source.pseudoRoot.HasInfo(key) else fallback)
    root = Sdf.PrimSpec(layer, name, Sdf.SpecifierDef, "SkelRoot")
    root.kind = "component"
    return root


def _author_range(layer: Sdf.Layer, path: Path, variants: Sequence[tuple[str, str]], default: str) -> None:
    """The root's start and end time codes: those its default variant's layer authors."""
    rel = dict(variants)[default]
    src = Sdf.Layer.FindOrOpen(os.fspath(path.parent / rel))
    if src is not None and src.HasStartTimeCode() and src.HasEndTimeCode():
        layer.startTimeCode, layer.endTimeCode = src.startTimeCode, src.endTimeCode


def _layer_defining(entry: Sdf.Layer, path: Sdf.Path) -> Sdf.Layer | None:
    """The strongest layer of `entry`'s layer stack (itself, then its sublayers: a clipped variant's
    entry sublayers its stitched layer, which sublayers the topology) with a Skeleton spec at `path`."""
    stack = [entry]
    seen = set()
    while stack:
        layer = stack.pop(0)
        if layer.identifier in seen:
            continue
        seen.add(layer.identifier)
        spec = layer.GetPrimAtPath(path)
        if spec and spec.typeName == "Skeleton":
            return layer
        for sub in layer.subLayerPaths:
            child = Sdf.Layer.FindOrOpenRelativeToLayer(layer, sub)
            if child is not None:
                stack.append(child)
    return None


def _asset(layer_path: str) -> str:
    p = Path(layer_path).as_posix()
    return p if p.startswith(("./", "../", "/")) else "./" + p


def _default_root(layer: Sdf.Layer) -> str:
    if layer.defaultPrim:
        return "/" + layer.defaultPrim
    roots = list(layer.rootPrims)
    if not roots:
        raise InputError("layer has no root prim", layer.identifier)
    return str(roots[0].path)


def open_root(path: str | os.PathLike, variant: str | None = None, load: bool = True) -> Usd.Stage:
    """Open an asset root, optionally selecting `variant` (in the session layer, the file is untouched);
    `load=False` opens with LoadNone (no payload, no animation data)."""
    with quiet_composition():
        stage = Usd.Stage.Open(os.fspath(path), Usd.Stage.LoadAll if load else Usd.Stage.LoadNone)
    if stage is None:
        raise InputError("not a readable USD layer", path)
    if variant is not None:
        select_variant(stage, variant)
    return stage


def asset_prim(stage: Usd.Stage) -> Usd.Prim:
    """The prim carrying the impression variant set (the default prim)."""
    prim = stage.GetDefaultPrim()
    if not prim or not prim.GetVariantSets().HasVariantSet(VARIANT_SET):
        for p in stage.GetPseudoRoot().GetChildren():
            if p.GetVariantSets().HasVariantSet(VARIANT_SET):
                return p
        raise InputError(f"no prim with a {VARIANT_SET!r} variant set", stage.GetRootLayer().identifier)
    return prim


def list_variants(stage: Usd.Stage) -> list[str]:
    """Names of the impression variants, in authored order."""
    return list(asset_prim(stage).GetVariantSets().GetVariantSet(VARIANT_SET).GetVariantNames())


def selected_variant(stage: Usd.Stage) -> str:
    return asset_prim(stage).GetVariantSets().GetVariantSet(VARIANT_SET).GetVariantSelection()


def select_variant(stage: Usd.Stage, variant: str) -> None:
    """Select `variant` in the stage's session layer; InputError naming the known ones if absent."""
    names = list_variants(stage)
    if variant not in names:
        raise InputError(f"no variant {variant!r} in set {VARIANT_SET!r} (have: {', '.join(names)})",
                         stage.GetRootLayer().identifier)
    with quiet_composition(), Usd.EditContext(stage, stage.GetSessionLayer()):  # (a missing payload: said by
        asset_prim(stage).GetVariantSets().GetVariantSet(VARIANT_SET).SetVariantSelection(variant)  # the reader)
    use_variant_range(stage)


def use_variant_range(stage: Usd.Stage, prim: Usd.Prim | None = None) -> None:
    """The selected variant's own time range in the session layer (the root authors its default's):
    the range of the strongest layer under the asset's SkelAnimation that authors one. Nothing when the
    payload is not loaded. `prim`: the prim with the variant set (default: asset_prim)."""
    root_layer = stage.GetRootLayer()
    for anim in Usd.PrimRange(prim or asset_prim(stage)):
        if not anim.IsA(UsdSkel.Animation):
            continue
        for spec in anim.GetPrimStack():
            src = spec.layer
            if src != root_layer and src.HasStartTimeCode() and src.HasEndTimeCode():
                session = stage.GetSessionLayer()
                session.startTimeCode, session.endTimeCode = src.startTimeCode, src.endTimeCode
                return
        return


def variant_payloads(root: str | os.PathLike) -> dict[str, str]:
    """variant name -> payload asset path as authored in the root (read with Sdf; opens nothing else)."""
    layer = Sdf.Layer.FindOrOpen(os.fspath(root))
    if layer is None:
        raise InputError("not a readable USD layer", root)
    prim = layer.GetPrimAtPath("/" + _default_root(layer).lstrip("/"))
    out: dict[str, str] = {}
    vset = prim.variantSets.get(VARIANT_SET) if prim else None
    if vset is None:
        return out
    for v in vset.variantList:
        anim = v.primSpec.nameChildren[SKELETON].nameChildren[ANIMATION]
        items = anim.payloadList.prependedItems or anim.payloadList.explicitItems
        out[v.name] = items[0].assetPath if items else ""
    return out
