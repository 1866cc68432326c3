"""Character assets as UsdSkel, and animation layers that play them.

A character asset written here (`write_character`):

    /<name>                         SkelRoot (defaultPrim, kind component), customData impress = {source,
                                    format, animations: the layers of its own motions, textures: the
                                    texture files written for it}
    /<name>/Skeleton                Skeleton: joints (valid path tokens), jointNames (the originals),
                                    bindTransforms (world, at bind), restTransforms (local rest)
    /<name>/Geom/<mesh>             Mesh + SkelBindingAPI: points at bind in skeleton space, triangles,
                                    normals and primvars:st per vertex, skel:jointIndices/jointWeights,
                                    geomBindTransform (identity), skel:skeleton, material:binding
    /<name>/Materials/<material>    Material: UsdPreviewSurface (diffuseColor from a UsdUVTexture reading
                                    primvars:st, scaled by the base colour factor; metallic, roughness)

with each texture copied to `textures/<asset stem>_<image>.<ext>` beside it (a relative asset path).
Metres, Y up, a time range of one frame (the rest pose).

An animation layer (`write_animated`; what `impress retarget` writes, and each of a glTF's own
animations beside its asset): SkelRoot `/<name>` referencing the character's default prim, an over
of its Skeleton binding a SkelAnimation defined in this layer. Opening it plays the character;
impress.usd.load reads it back as the Motion. Writes are atomic, one file at a time, inputs checked first.

The files written beside an asset (its textures and animation layers) replace only what is the tool's
own: a file the asset already at that path records, an animation layer of this asset, a texture holding
the same bytes (then left as it is). Any other file at one of those names is the user's: the write is
refused before anything is written (InputError naming it).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Gf, Kind, Sdf, Usd, UsdGeom, UsdShade, UsdSkel, Vt

from impress.atomic import atomic_path, check_destination, make_folders, write_bytes_atomic
from impress.characters.model import Character, CharacterMesh, Material, file_part, rest_pose
from impress.errors import InputError
from impress.motion import Motion, unique_names
from impress.usd.skel import (
    SKELETON,
    _skeleton_from_usd,
    author_animation,
    author_skeleton,
    open_stage,
    prim_name,
    rest_rotations,
    set_stage_metadata,
)

ANIMATION = "Animation"
GEOM = "Geom"
MATERIALS = "Materials"
USD_OUT = (".usda", ".usdc", ".usd")


def _check_output(path: Path) -> None:
    if path.suffix not in USD_OUT:
        raise InputError(f"output must end in .usda or .usdc, not {path.suffix or 'nothing'!r}", path)


def _relative(target: Path, folder: Path) -> str:
    rel = Path(os.path.relpath(target.resolve(), folder.resolve())).as_posix()
    return rel if rel.startswith("../") else "./" + rel


# ---- writing a character asset ------------------------------------------------------------------------
def write_character(character: Character, path: str | os.PathLike, animations: bool = True) -> tuple[Path, list[Path]]:
    """Write `character` as a UsdSkel asset at `path` (.usda/.usdc), its textures beside it, and (with
    `animations`) each of its own motions as an animation layer `<stem>.<animation>.usdc` beside it.
    Returns (asset path, animation layer paths)."""
    path = Path(path)
    _check_output(path)
    folder = path.parent
    name = prim_name(character.name)
    anim_paths = [folder / f"{path.stem}.{file_part(a)}.usdc" for a, _ in character.animations] if animations else []
    if len(set(anim_paths)) != len(anim_paths):
        raise InputError("two animations have the same name once made a file name; rename one",
                         character.metadata.get("source"))
    textures = _texture_files(character, folder, path.stem)
    texture_data = {dest: character.materials[mat].texture.data for mat, (dest, _) in textures.items()}
    keep = _check_beside(path, texture_data, anim_paths)
    if texture_data:
        make_folders(folder / "textures", folder)
    for dest, data in texture_data.items():
        if dest not in keep:
            write_bytes_atomic(dest, data)
    fps = character.animations[0][1].fps if character.animations else 24.0
    root_path = "/" + name
    with atomic_path(path) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        set_stage_metadata(stage, fps, 1)
        root = UsdSkel.Root.Define(stage, root_path)
        Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)
        skel = author_skeleton(stage, character.skeleton, f"{root_path}/{SKELETON}",
                               rest_rotations=character.rest_rotations, bind=character.bind)
        facts = {k: v for k, v in character.metadata.items() if isinstance(v, str | int | float | bool)}
        if anim_paths:
            facts["animations"] = Vt.StringArray([_relative(p, folder) for p in anim_paths])
        if texture_data:
            facts["textures"] = Vt.StringArray([_relative(p, folder) for p in texture_data])
        root.GetPrim().SetCustomDataByKey("impress", facts)
        materials = [_author_material(stage, f"{root_path}/{MATERIALS}", m, textures.get(i), folder)
                     for i, m in enumerate(character.materials)]
        UsdGeom.Scope.Define(stage, f"{root_path}/{GEOM}")
        mesh_names = unique_names([prim_name(m.name) for m in character.meshes])
        for mesh, mname in zip(character.meshes, mesh_names, strict=True):
            mat = mesh.material
            _author_mesh(stage, f"{root_path}/{GEOM}/{mname}", mesh, skel, None if mat is None else materials[mat],
                         mat is not None and character.materials[mat].double_sided)
        stage.SetDefaultPrim(root.GetPrim())
        stage.GetRootLayer().Save()
        del stage
    for (anim_name, motion), dest in zip(character.animations, anim_paths, strict=False):
        write_animated(path, motion, dest, name=name, doc=f"{character.name}: its own animation {anim_name!r}")
    return path, anim_paths


def _check_beside(asset: Path, textures: dict[Path, bytes], animations: list[Path]) -> set[Path]:
    """Refuse (InputError, before anything is written) a file at one of the names written beside `asset`
    that is not the tool's own (see the module). Returns the textures already there as they would be
    written (left alone)."""
    recorded = _recorded_beside(asset)
    same: set[Path] = set()
    for dest in [*textures, *animations]:
        check_destination(dest)  # not a link, a folder or an input
        if not dest.exists() or os.path.realpath(dest) in recorded:
            continue
        if dest in textures:
            if dest.stat().st_size == len(textures[dest]) and dest.read_bytes() == textures[dest]:
                same.add(dest)
                continue
        elif _animates(dest, asset):
            continue
        raise InputError(f"exists and was not written by impress for {asset.name}, which writes "
                         f"{'a texture' if dest in textures else 'an animation layer'} of that name beside it: "
                         "move that file or name another -o", dest)
    return same


def _recorded_beside(asset: Path) -> set[str]:
    """The files (real paths) that the character asset already at `asset` records as its own."""
    facts = _default_prim_facts(asset)
    return {os.path.realpath(asset.parent / str(f)) for key in ("animations", "textures")
            for f in (facts.get(key) or ()) if isinstance(f, str)}


def _animates(layer: Path, asset: Path) -> bool:
    """Whether `layer` is an animation layer of the character asset at `asset` (write_animated's)."""
    character = _default_prim_facts(layer).get("character")
    return isinstance(character, str) and os.path.realpath(layer.parent / character) == os.path.realpath(asset)


def _default_prim_facts(path: Path) -> dict:
    """customData impress of a USD file's default prim, read from its root layer alone ({} for anything
    that is not such a file)."""
    if not path.is_file():
        return {}
    from pxr import Tf

    from impress.usd.skel import check_crate, quiet_composition

    try:
        check_crate(path)
        with quiet_composition():
            layer = Sdf.Layer.OpenAsAnonymous(str(path))
    except (Tf.ErrorException, UnicodeDecodeError, InputError):  # not a USD file, so not one of ours
        return {}
    if layer is None or not layer.defaultPrim:
        return {}
    spec = layer.GetPrimAtPath("/" + layer.defaultPrim)
    facts = spec.customData.get("impress") if spec is not None else None
    return dict(facts) if isinstance(facts, dict) else {}


def _texture_files(character: Character, folder: Path, stem: str) -> dict[int, tuple[Path, str]]:
    """material index -> (texture file beside the asset, its name), one file per distinct image."""
    images: dict[bytes, tuple[str, str]] = {}  # one file per distinct image: data -> (name, suffix)
    for m in character.materials:
        if m.texture is not None and m.texture.data not in images:
            images[m.texture.data] = (f"{stem}_{m.texture.name}", m.texture.suffix)
    files = dict(zip(images, unique_names([n for n, _ in images.values()]), strict=True))
    return {i: (folder / "textures" / (files[m.texture.data] + m.texture.suffix), m.texture.name)
            for i, m in enumerate(character.materials) if m.texture is not None}


def _author_material(stage: Usd.Stage, scope: str, m: Material, texture: tuple[Path, str] | None,
                     folder: Path) -> UsdShade.Material:
    if not stage.GetPrimAtPath(scope):
        UsdGeom.Scope.Define(stage, scope)
    mat = UsdShade.Material.Define(stage, f"{scope}/{prim_name(m.name)}")
    surf = UsdShade.Shader.Define(stage, f"{mat.GetPath()}/PreviewSurface")
    surf.CreateIdAttr("UsdPreviewSurface")
    surf.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(float(m.metallic))
    surf.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(m.roughness))
    surf.CreateInput("opacity", Sdf.ValueTypeNames.Float).Set(float(m.base_color[3]))
    diffuse = surf.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f)
    if texture is None:
        diffuse.Set(Gf.Vec3f(*m.base_color[:3]))
    else:
        reader = UsdShade.Shader.Define(stage, f"{mat.GetPath()}/TexCoordReader")
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
        st = reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
        tex = UsdShade.Shader.Define(stage, f"{mat.GetPath()}/BaseColorTexture")
        tex.CreateIdAttr("UsdUVTexture")
        tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(_relative(texture[0], folder)))
        tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
        tex.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set(m.texture.wrap_s)
        tex.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set(m.texture.wrap_t)
        tex.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
        tex.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*m.base_color))
        diffuse.ConnectToSource(tex.CreateOutput("rgb", Sdf.ValueTypeNames.Float3))
    mat.CreateSurfaceOutput().ConnectToSource(surf.CreateOutput("surface", Sdf.ValueTypeNames.Token))
    return mat


def _author_mesh(stage: Usd.Stage, path: str, mesh: CharacterMesh, skel: UsdSkel.Skeleton,
                 material: UsdShade.Material | None, double_sided: bool = False) -> UsdGeom.Mesh:
    geo = UsdGeom.Mesh.Define(stage, path)
    pts = mesh.points.astype(np.float32)
    geo.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(pts))
    geo.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([pts.min(axis=0), pts.max(axis=0)])))
    geo.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(mesh.faces), 3, dtype=np.int32)))
    geo.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh.faces.reshape(-1).astype(np.int32)))
    geo.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)  # a game mesh, not a subdivision cage
    geo.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(mesh.normals.astype(np.float32)))
    geo.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    if double_sided:
        geo.CreateDoubleSidedAttr(True)
    if mesh.uvs is not None:
        st = UsdGeom.PrimvarsAPI(geo).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                    UsdGeom.Tokens.vertex)
        st.Set(Vt.Vec2fArray.FromNumpy(mesh.uvs.astype(np.float32)))
    binding = UsdSkel.BindingAPI.Apply(geo.GetPrim())
    k = mesh.joints.shape[1]
    binding.CreateJointIndicesPrimvar(False, k).Set(Vt.IntArray.FromNumpy(mesh.joints.reshape(-1).astype(np.int32)))
    binding.CreateJointWeightsPrimvar(False, k).Set(
        Vt.FloatArray.FromNumpy(mesh.weights.reshape(-1).astype(np.float32)))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    if material is not None:
        UsdShade.MaterialBindingAPI.Apply(geo.GetPrim()).Bind(material)
    return geo


# ---- animation layers --------------------------------------------------------------------------------
def character_skeleton_path(asset: str | os.PathLike) -> tuple[str, str, list[str]]:
    """(default prim path, Skeleton path, joint tokens) of a character asset, read with Sdf (the asset's
    own layer, no composition)."""
    layer = Sdf.Layer.FindOrOpen(os.fspath(asset))
    if layer is None:
        raise InputError("not a readable USD layer", asset)
    root = layer.defaultPrim or (layer.rootPrims[0].name if layer.rootPrims else "")
    if not root:
        raise InputError("the character asset has no root prim", asset)
    stage = Usd.Stage.Open(layer, Usd.Stage.LoadNone)
    for prim in Usd.PrimRange(stage.GetPrimAtPath("/" + root)):
        if prim.IsA(UsdSkel.Skeleton):
            return "/" + root, str(prim.GetPath()), [str(j) for j in UsdSkel.Skeleton(prim).GetJointsAttr().Get()]
    raise InputError(f"no Skeleton under /{root} (not a character asset)", asset)


def write_animated(character: str | os.PathLike, motion: Motion, path: str | os.PathLike, *, name: str | None = None,
                   doc: str | None = None, annotate=None) -> Path:
    """Write `motion` (on the character's skeleton, joints in its order) as an animation layer at `path`:
    a SkelRoot referencing `character` whose Skeleton binds the SkelAnimation defined here. `annotate
    (stage, skeleton_prim, animation_prim)` runs before the one save."""
    path, character = Path(path), Path(character)
    _check_output(path)
    root_src, skel_src, joints = character_skeleton_path(character)
    if len(joints) != motion.skeleton.num_joints:
        raise InputError(f"the motion has {motion.skeleton.num_joints} joints, the character's Skeleton "
                         f"{len(joints)}", character)
    root_path = "/" + prim_name(name or path.stem)
    skel_path = root_path + skel_src[len(root_src):]
    with atomic_path(path) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        set_stage_metadata(stage, motion.fps, motion.num_frames)
        if doc:
            stage.GetRootLayer().comment = doc
        root = UsdSkel.Root.Define(stage, root_path)
        Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)
        root.GetPrim().GetReferences().AddReference(_relative(character, path.parent))
        skel_prim = stage.OverridePrim(skel_path)
        anim = author_animation(stage, motion, f"{skel_path}/{ANIMATION}", joints=joints)
        UsdSkel.BindingAPI.Apply(skel_prim).CreateAnimationSourceRel().SetTargets([anim.GetPath()])
        facts = {k: v for k, v in motion.metadata.items() if isinstance(v, str | int | float | bool)}
        facts["character"] = _relative(character, path.parent)
        root.GetPrim().SetCustomDataByKey("impress", facts)
        if annotate is not None:
            annotate(stage, skel_prim, anim.GetPrim())
        stage.SetDefaultPrim(root.GetPrim())
        stage.GetRootLayer().Save()
        del stage
    return path


# ---- reading ---------------------------------------------------------------------------------------------
def is_character(path: str | os.PathLike) -> bool:
    """True when `path` is a USD layer whose default prim holds a Mesh bound to a Skeleton."""
    stage = open_stage(path, load_all=False)
    prim = stage.GetDefaultPrim() or stage.GetPseudoRoot()
    return any(p.IsA(UsdGeom.Mesh) and p.HasAPI(UsdSkel.BindingAPI) for p in Usd.PrimRange(prim))


def read_rest(path: str | os.PathLike | Usd.Stage) -> tuple[Motion, list[str]]:
    """The rest pose of the first Skeleton in a USD file (a character asset, a capture layer, an asset
    root) as a one-frame Motion (rest rotations and translations, metres), and its joint tokens."""
    stage = path if isinstance(path, Usd.Stage) else open_stage(path, load_all=False)
    from impress.usd.skel import find_skeleton

    ident = stage.GetRootLayer().identifier
    skel = find_skeleton(stage)
    skeleton, joints = _skeleton_from_usd(skel, ident)
    rest = rest_pose(skeleton, rest_rotations(skel, skeleton.num_joints), fps=stage.GetTimeCodesPerSecond(),
                     metadata={"source": ident, "format": "usd"})
    mpu = UsdGeom.GetStageMetersPerUnit(stage)
    if mpu != 1.0:
        rest = Motion(skeleton.scaled(mpu), rest.fps, rest.translations * mpu, rest.rotations, rest.metadata)
    return rest, joints


# ---- the commands' stages ---------------------------------------------------------------------------------
def import_character(source: str | os.PathLike, output: str | os.PathLike, *, fps: float | None = None,
                     name: str | None = None, animations: bool = True) -> str:
    """`impress character import`: a .gltf/.glb character -> the asset at `output` (+ textures, + an
    animation layer per glTF animation). Returns the summary line."""
    from impress.characters.from_gltf import read_character

    output = Path(output)
    _check_output(output)
    character = read_character(source, fps=fps, name=name or output.stem)
    asset, layers = write_character(character, output, animations=animations)
    return summary(character, asset, layers)


def write_mannequin(source: str | os.PathLike, output: str | os.PathLike, *, units: str = "cm",
                    name: str | None = None, animation: bool = True) -> str:
    """`impress character mannequin`: a skinned body for the skeleton of any motion file (BVH, capture or
    variant layer) -> a character asset at `output`; with `animation`, the file's motion beside it as
    the mannequin's animation layer. Returns the summary line."""
    from impress.characters.mannequin import mannequin
    from impress.usd.load import load_motion
    from impress.usd.skel import is_usd_path

    output = Path(output)
    _check_output(output)
    motion = load_motion(source, units=units)
    rest_q = read_rest(source)[0].rotations[0] if is_usd_path(source) else None
    try:
        character = mannequin(motion, rest_q, name=name or output.stem)
    except ValueError as exc:
        raise InputError(str(exc), source) from None
    if animation:
        from dataclasses import replace

        character = replace(character, animations=[(Path(source).stem, motion)])
    asset, layers = write_character(character, output, animations=animation)
    return summary(character, asset, layers)


def summary(character: Character, asset: Path, layers: list[Path]) -> str:
    """One paragraph about a written character for the terminal."""
    pts = sum(len(m.points) for m in character.meshes)
    tris = sum(len(m.faces) for m in character.meshes)
    textures = sum(1 for m in character.materials if m.texture is not None)
    lines = [f"{asset}: character {prim_name(character.name)!r}, {character.skeleton.num_joints} joints, "
             f"{len(character.meshes)} mesh{'es' if len(character.meshes) != 1 else ''} ({pts} points, {tris} "
             f"triangles), {len(character.materials)} material{'s' if len(character.materials) != 1 else ''}, "
             f"{textures} texture{'s' if textures != 1 else ''}"]
    for (anim, motion), layer in zip(character.animations, layers, strict=False):
        extra = (f"; joint scale animation (up to {motion.metadata['scale_not_carried']:.2%}) not carried"
                 if "scale_not_carried" in motion.metadata else "")
        lines.append(f"  animation {anim!r}: {layer} ({motion.num_frames} frames at {motion.fps:g} fps{extra})")
    if "meshes_not_bound" in character.metadata:
        lines.append(f"  left out (not attached to the skeleton): {character.metadata['meshes_not_bound']}")
    return "\n".join(lines)


__all__ = ["character_skeleton_path", "import_character", "is_character", "read_rest", "summary", "write_animated",
           "write_character", "write_mannequin"]
