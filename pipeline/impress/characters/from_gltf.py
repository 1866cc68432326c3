"""A glTF 2.0 file as a Character: the skins' joints as one skeleton, every skinned mesh (and every mesh
parented under a joint, bound rigidly to it), their base-colour materials, and the file's animations
sampled into Motions.

How glTF maps onto the character (skeleton space = the glTF scene's world: Y up, metres):

* Joints: the union of the skins' joints, parents first; a joint's parent is its nearest ancestor that
  is a joint. Rest transforms are the nodes' own (their local TRS, with any non-joint nodes in between
  multiplied in); the root joints' rest transforms carry every node above them (a Z-up node, an
  armature's rotation and scale), so the skeleton stands Y up in the scene's world without any
  transform above it. Uniform scales are factored out of the joint frames (translations in metres,
  rotations pure); a joint whose world scale is not uniform is refused.
* Bind transforms: from the inverse bind matrices, B_j = M_mesh @ IBM_j^-1 (scale factored out), the
  joint's world transform at bind time when the IBMs were made in the mesh node's frame, as glTF
  exporters make them. Mesh points are baked into skeleton space (M_mesh applied; geomBindTransform is
  identity), so B_j^-1 @ p equals glTF's IBM_j @ p_mesh: UsdSkel's skinning is glTF's, at every pose.
* UVs: glTF's origin is top left, USD's bottom left: st = (u, 1 - v).
* Animations: every channel on a joint (or on a node above or between joints) is sampled at a uniform
  frame rate (the keys' own rate, e.g. 24 fps for CesiumMan, unless `fps` is given) from the first key
  to the last, by its interpolation (LINEAR with slerp, STEP, CUBICSPLINE); time code 0 is the first
  key (its glTF time kept in the Motion's metadata). Joint scale animation is not carried (a Motion has
  rotations and translations); its largest deviation is reported in the metadata.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from impress.characters.model import Character, CharacterMesh, Material, Texture, file_part, vertex_normals
from impress.errors import InputError
from impress.formats.gltf import Gltf, read_gltf
from impress.motion import Motion, Skeleton, unique_names
from impress.rotations import qslerp, quat_from_matrix

_WRAP = {33071: "clamp", 33648: "mirror", 10497: "repeat"}
_TRIANGLES, _STRIP, _FAN = 4, 5, 6


def read_character(path: str | os.PathLike, fps: float | None = None, name: str | None = None) -> Character:
    """The character in a .gltf/.glb file (see the module docstring); GltfError (an InputError) naming the
    file and JSON place when it is not a readable glTF with a skin."""
    path = Path(path)
    doc = read_gltf(path)
    return character_from_gltf(doc, fps=fps, name=name or path.stem)


def character_from_gltf(doc: Gltf, fps: float | None = None, name: str = "Character") -> Character:
    skins = doc.items("skins")
    if not skins:
        raise doc.error("no skin: a character needs a skinned mesh bound to a skeleton", "skins")
    parents_n = doc.parents
    local = doc.node_matrices()
    world = doc.world_matrices(local)

    # ---- joints: the union of the skins' joints, parents first --------------------------------------
    order: list[int] = []
    for k in range(len(skins)):
        skin = doc.item("skins", k, "skins")
        joints = skin.get("joints")
        if not isinstance(joints, list) or not joints:
            raise doc.error("a skin needs a non-empty joints array", f"skins[{k}].joints")
        for i, node in enumerate(joints):
            doc.item("nodes", node, f"skins[{k}].joints[{i}]")
            if node not in order:
                order.append(node)
    in_set = set(order)

    def joint_parent(node: int) -> int:
        p = int(parents_n[node])
        while p >= 0 and p not in in_set:
            p = int(parents_n[p])
        return p

    jparent = {n: joint_parent(n) for n in order}
    children: dict[int, list[int]] = {}
    for n in order:
        children.setdefault(jparent[n], []).append(n)
    nodes: list[int] = []
    stack = list(reversed(children.get(-1, [])))
    while stack:  # depth first, children in the skins' order
        n = stack.pop()
        nodes.append(n)
        stack.extend(reversed(children.get(n, [])))
    index = {n: i for i, n in enumerate(nodes)}
    parents = np.array([index[jparent[n]] if jparent[n] >= 0 else -1 for n in nodes], dtype=np.int64)
    names = unique_names([doc.node_name(n) for n in nodes])

    rot, pos, scale = _split_scale(world[nodes], doc, nodes)
    rest_rot, rest_t = _locals(rot, pos, parents)
    skeleton = Skeleton(names=names, parents=parents, offsets=rest_t)

    # ---- bind transforms, meshes, materials ------------------------------------------------------------
    bind = np.full((len(nodes), 4, 4), np.nan)
    meshes: list[CharacterMesh] = []
    materials: list[Material] = []
    mat_index: dict[int, int] = {}
    skipped: list[str] = []
    ibms = [_inverse_binds(doc, k) for k in range(len(skins))]
    for node_i, node in enumerate(doc.items("nodes")):
        if "mesh" not in node:
            continue
        where = f"nodes[{node_i}]"
        mesh_spec = doc.item("meshes", node["mesh"], f"{where}.mesh")
        m_mesh = world[node_i]
        if "skin" in node:
            k = node["skin"]
            doc.item("skins", k, f"{where}.skin")
            skin_joints = [index[n] for n in skins[k]["joints"]]
            for jj, j in enumerate(skin_joints):  # B_j = M_mesh @ IBM_j^-1, scale factored out
                b = m_mesh @ _inverse(ibms[k][jj], doc, f"skins[{k}].inverseBindMatrices[{jj}]")
                b[:3, :3] /= scale[j]
                if np.isnan(bind[j, 0, 0]):
                    bind[j] = b
            # Points go into skeleton space so that B_j^-1 @ p = s_j IBM_j @ p_mesh for every joint j
            # of the skin: p = G @ p_mesh with G = B_j s_j IBM_j, the same for all of them.
            g_all = np.stack([bind[j] @ np.diag([scale[j]] * 3 + [1.0]) @ ibms[k][jj]
                              for jj, j in enumerate(skin_joints)])
            g = g_all[0]
            if np.abs(g_all - g).max() > 1e-3 * max(1.0, np.abs(g).max()):
                raise doc.error("the inverse bind matrices of this skin disagree with another skin's about a "
                                "shared joint's bind pose", f"skins[{k}].inverseBindMatrices")
            rigid = None
        else:
            anchor = joint_parent(node_i) if node_i not in in_set else node_i
            if anchor < 0:
                skipped.append(doc.node_name(node_i))
                continue
            skin_joints, g, rigid = None, world[node_i], index[anchor]
            b = np.eye(4)
            b[:3, :3], b[:3, 3] = rot[rigid], pos[rigid]
            if np.isnan(bind[rigid, 0, 0]):
                bind[rigid] = b
            g = bind[rigid] @ np.linalg.inv(b) @ g  # bound where the joint is at rest
        for pi, prim in enumerate(mesh_spec.get("primitives") or []):
            pw = f"meshes[{node['mesh']}].primitives[{pi}]"
            built = _primitive(doc, prim, pw, g, skin_joints, rigid)
            if built is None:
                continue
            points, normals, faces, uvs, joints, weights = built
            mat = prim.get("material")
            if mat is not None:
                if mat not in mat_index:
                    mat_index[mat] = len(materials)
                    materials.append(_material(doc, mat))
                mat = mat_index[mat]
            label = mesh_spec.get("name") or doc.node_name(node_i)
            n_prims = len(mesh_spec.get("primitives") or [])
            meshes.append(CharacterMesh(label if n_prims == 1 else f"{label}_{pi}", points, normals, faces, joints,
                                        weights, uvs, mat))
    if not meshes:
        raise doc.error("no triangle mesh is bound to the skin's joints", "meshes")
    unbound = np.isnan(bind[:, 0, 0])
    if unbound.any():  # joints no skin binds (helpers): their rest pose is their bind pose
        rest_world = np.zeros((int(unbound.sum()), 4, 4))
        rest_world[:, :3, :3], rest_world[:, :3, 3], rest_world[:, 3, 3] = rot[unbound], pos[unbound], 1.0
        bind[unbound] = rest_world
    from impress.rotations import orthonormalize

    bind[:, :3, :3] = orthonormalize(bind[:, :3, :3])[0]

    animations = [_animation(doc, a, nodes, skeleton, local, parents_n, fps)
                  for a in range(len(doc.items("animations")))]
    meta = {"source": str(doc.path), "format": "gltf", "generator": str(doc.json["asset"].get("generator", ""))}
    if skipped:
        meta["meshes_not_bound"] = ", ".join(skipped)
    return Character(name, skeleton, rest_rot, bind, meshes, materials, [a for a in animations if a], meta)


# ---- joint frames ------------------------------------------------------------------------------------
def _split_scale(world: np.ndarray, doc: Gltf, nodes: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World matrices [J,4,4] -> (rotations [J,3,3], positions [J,3], uniform scales [J]); GltfError on a
    non-uniform scale or a mirroring."""
    from impress.rotations import orthonormalize

    m = world[:, :3, :3]
    col = np.linalg.norm(m, axis=1)  # [J,3] length of each column
    scale = col.mean(axis=1)
    bad = (np.abs(col - scale[:, None]) > 1e-3 * scale[:, None]).any(axis=1) | (np.linalg.det(m) <= 0)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise doc.error("a joint with a non-uniform or mirroring scale cannot be a skeleton joint",
                        f"nodes[{nodes[j]}]")
    rot, _ = orthonormalize(m / scale[:, None, None])
    return rot, world[:, :3, 3].copy(), scale


def _locals(rot: np.ndarray, pos: np.ndarray, parents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World rotations [...,J,3,3] and positions [...,J,3] -> local rotations (quaternions [...,J,4]) and
    translations [...,J,3] in each parent's frame."""
    lrot = rot.copy()
    lpos = pos.copy()
    for j, p in enumerate(parents):
        if p >= 0:
            rp_t = np.swapaxes(rot[..., p, :, :], -1, -2)
            lrot[..., j, :, :] = rp_t @ rot[..., j, :, :]
            lpos[..., j, :] = np.einsum("...ab,...b->...a", rp_t, pos[..., j, :] - pos[..., p, :])
    return quat_from_matrix(lrot), lpos


def _inverse_binds(doc: Gltf, k: int) -> np.ndarray:
    skin = doc.json["skins"][k]
    n = len(skin["joints"])
    if "inverseBindMatrices" not in skin:
        return np.tile(np.eye(4), (n, 1, 1))
    acc = doc.accessor(skin["inverseBindMatrices"], f"skins[{k}].inverseBindMatrices")
    if acc.shape != (n, 16) or acc.dtype.kind != "f":
        raise doc.error(f"needs {n} float MAT4 elements, one per joint, got {acc.shape[0]} of {acc.shape[1]}",
                        f"skins[{k}].inverseBindMatrices")
    return acc.astype(np.float64).reshape(n, 4, 4).transpose(0, 2, 1)  # column-major in the file


def _inverse(m: np.ndarray, doc: Gltf, where: str) -> np.ndarray:
    if abs(np.linalg.det(m[:3, :3])) < 1e-12:
        raise doc.error("is not invertible", where)
    return np.linalg.inv(m)


# ---- meshes -------------------------------------------------------------------------------------------
def _primitive(doc: Gltf, prim: dict, where: str, g: np.ndarray, skin_joints: list[int] | None,
               rigid: int | None):
    """(points, normals, faces, uvs, joints, weights) of one triangle primitive, in skeleton space; None for
    points and lines (not part of a character's skin)."""
    mode = prim.get("mode", _TRIANGLES)
    if mode not in (_TRIANGLES, _STRIP, _FAN):
        return None
    attrs = prim.get("attributes")
    if not isinstance(attrs, dict) or "POSITION" not in attrs:
        raise doc.error("a primitive needs a POSITION attribute", f"{where}.attributes")
    pos = doc.accessor(attrs["POSITION"], f"{where}.attributes.POSITION")
    if pos.shape[1] != 3:
        raise doc.error("POSITION must be VEC3", f"{where}.attributes.POSITION")
    p = len(pos)
    points = pos.astype(np.float64) @ g[:3, :3].T + g[:3, 3]
    if "indices" in prim:
        idx = doc.accessor(prim["indices"], f"{where}.indices")
        if idx.shape[1] != 1 or idx.dtype.kind != "u":
            raise doc.error("indices must be unsigned integer scalars", f"{where}.indices")
        idx = idx[:, 0].astype(np.int64)
    else:
        idx = np.arange(p, dtype=np.int64)
    if len(idx) and idx.max() >= p:
        raise doc.error(f"index {int(idx.max())} beyond the {p} vertices", f"{where}.indices")
    faces = _triangles(idx, mode, doc, where)
    normals = None
    if "NORMAL" in attrs:
        nrm = doc.accessor(attrs["NORMAL"], f"{where}.attributes.NORMAL")
        if nrm.shape != (p, 3):
            raise doc.error(f"NORMAL must be VEC3 of {p} vertices", f"{where}.attributes.NORMAL")
        normals = nrm.astype(np.float64) @ np.linalg.inv(g[:3, :3])  # inverse transpose, row vectors
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-20)
    if normals is None or not np.isfinite(normals).all():
        normals = vertex_normals(points, faces)
    uvs = None
    if "TEXCOORD_0" in attrs:
        uv = doc.accessor(attrs["TEXCOORD_0"], f"{where}.attributes.TEXCOORD_0")
        if uv.shape != (p, 2):
            raise doc.error(f"TEXCOORD_0 must be VEC2 of {p} vertices", f"{where}.attributes.TEXCOORD_0")
        uvs = np.c_[uv[:, 0], 1.0 - uv[:, 1]].astype(np.float64)
    if skin_joints is None:
        joints = np.full((p, 1), rigid, dtype=np.int64)
        weights = np.ones((p, 1))
    else:
        sets = []
        s = 0
        while f"JOINTS_{s}" in attrs:
            if f"WEIGHTS_{s}" not in attrs:
                raise doc.error(f"JOINTS_{s} without WEIGHTS_{s}", f"{where}.attributes")
            jw = f"{where}.attributes.JOINTS_{s}"
            jj = doc.accessor(attrs[f"JOINTS_{s}"], jw)
            ww = doc.accessor(attrs[f"WEIGHTS_{s}"], f"{where}.attributes.WEIGHTS_{s}")
            if jj.shape != (p, 4) or ww.shape != (p, 4) or jj.dtype.kind != "u":
                raise doc.error(f"JOINTS_{s}/WEIGHTS_{s} must be VEC4 of {p} vertices", jw)
            if int(jj.max()) >= len(skin_joints):
                raise doc.error(f"joint {int(jj.max())} beyond the skin's {len(skin_joints)} joints", jw)
            sets.append((jj.astype(np.int64), ww.astype(np.float64)))
            s += 1
        if not sets:
            raise doc.error("a skinned primitive needs JOINTS_0 and WEIGHTS_0", f"{where}.attributes")
        local_j = np.concatenate([a for a, _ in sets], axis=1)
        weights = np.concatenate([b for _, b in sets], axis=1)
        if (weights < -1e-6).any():
            raise doc.error("negative skin weights", f"{where}.attributes.WEIGHTS_0")
        weights = np.maximum(weights, 0.0)
        total = weights.sum(axis=1, keepdims=True)
        if (total <= 1e-9).any():
            raise doc.error(f"{int((total <= 1e-9).sum())} vertices have no skin weight",
                            f"{where}.attributes.WEIGHTS_0")
        weights = weights / total
        joints = np.asarray(skin_joints, dtype=np.int64)[local_j]
        joints = np.where(weights > 0, joints, joints[:, :1])  # unused slots point at a used joint
    return points, normals, faces, uvs, joints, weights


def _triangles(idx: np.ndarray, mode: int, doc: Gltf, where: str) -> np.ndarray:
    if mode == _TRIANGLES:
        if len(idx) % 3:
            raise doc.error(f"{len(idx)} indices are not whole triangles", where)
        return idx.reshape(-1, 3)
    if len(idx) < 3:
        raise doc.error("fewer than 3 indices", where)
    k = np.arange(len(idx) - 2)
    if mode == _STRIP:  # every other triangle flips its winding
        a, b = np.where(k % 2 == 0, idx[k], idx[k + 1]), np.where(k % 2 == 0, idx[k + 1], idx[k])
        return np.stack([a, b, idx[k + 2]], axis=1)
    return np.stack([np.full(len(k), idx[0]), idx[k + 1], idx[k + 2]], axis=1)


def _material(doc: Gltf, index: int) -> Material:
    spec = doc.item("materials", index, "material")
    mw = f"materials[{index}]"
    pbr = spec.get("pbrMetallicRoughness") or {}
    color = tuple(float(c) for c in pbr.get("baseColorFactor", (1.0, 1.0, 1.0, 1.0)))
    if len(color) != 4:
        raise doc.error("baseColorFactor must be 4 numbers", f"{mw}.pbrMetallicRoughness.baseColorFactor")
    texture = None
    tex_ref = pbr.get("baseColorTexture")
    if isinstance(tex_ref, dict):
        tw = f"{mw}.pbrMetallicRoughness.baseColorTexture"
        tex = doc.item("textures", tex_ref.get("index"), f"{tw}.index")
        if "source" in tex:
            img = doc.image(tex["source"], f"textures[{tex_ref.get('index')}].source")
            sampler = doc.item("samplers", tex["sampler"], "sampler") if "sampler" in tex else {}
            texture = Texture(img.data, img.suffix, file_part(img.name),
                              _WRAP.get(sampler.get("wrapS", 10497), "repeat"),
                              _WRAP.get(sampler.get("wrapT", 10497), "repeat"))
    name = str(spec.get("name") or f"material_{index}")
    return Material(name, color, float(pbr.get("metallicFactor", 1.0)), float(pbr.get("roughnessFactor", 1.0)),
                    texture, bool(spec.get("doubleSided", False)))


# ---- animations -----------------------------------------------------------------------------------------
def _animation(doc: Gltf, a: int, nodes: list[int], skeleton: Skeleton, local: np.ndarray, parents_n: np.ndarray,
               fps: float | None) -> tuple[str, Motion] | None:
    """Animation `a` sampled into a Motion of the skeleton; None when it moves none of its joints."""
    spec = doc.item("animations", a, "animations")
    aw = f"animations[{a}]"
    samplers = spec.get("samplers") or []
    # The nodes whose transform reaches a joint: the joints and their ancestors.
    relevant: set[int] = set()
    for n in nodes:
        k = n
        while k >= 0 and k not in relevant:
            relevant.add(k)
            k = int(parents_n[k])
    tracks: dict[tuple[int, str], tuple[np.ndarray, np.ndarray, str]] = {}
    for c, ch in enumerate(spec.get("channels") or []):
        cw = f"{aw}.channels[{c}]"
        target = ch.get("target") or {}
        node, path = target.get("node"), target.get("path")
        if node not in relevant or path not in ("translation", "rotation", "scale"):
            continue  # morph weights, and nodes that move no joint
        if not isinstance(ch.get("sampler"), int) or not 0 <= ch["sampler"] < len(samplers):
            raise doc.error(f"sampler {ch.get('sampler')!r} out of range", f"{cw}.sampler")
        sw = f"{aw}.samplers[{ch['sampler']}]"
        smp = samplers[ch["sampler"]]
        times = doc.accessor(smp.get("input"), f"{sw}.input")
        values = doc.accessor(smp.get("output"), f"{sw}.output")
        interp = smp.get("interpolation", "LINEAR")
        if interp not in ("LINEAR", "STEP", "CUBICSPLINE"):
            raise doc.error(f"unknown interpolation {interp!r}", f"{sw}.interpolation")
        width = 4 if path == "rotation" else 3
        n_keys = len(times)
        if times.shape[1] != 1:
            raise doc.error("input must be scalar times", f"{sw}.input")
        if values.shape != ((3 if interp == "CUBICSPLINE" else 1) * n_keys, width):
            raise doc.error(f"output has {values.shape[0]} x {values.shape[1]} values for {n_keys} keys of "
                            f"{path}", f"{sw}.output")
        t = times[:, 0].astype(np.float64)
        if n_keys > 1 and (np.diff(t) <= 0).any():
            raise doc.error("key times must increase", f"{sw}.input")
        if path == "rotation" and (np.linalg.norm(values[(1 if interp == "CUBICSPLINE" else 0)::(
                3 if interp == "CUBICSPLINE" else 1)], axis=1) < 1e-6).any():
            raise doc.error("a rotation key is a zero quaternion", f"{sw}.output")
        tracks[(node, path)] = (t, values.astype(np.float64), interp)
    if not tracks:
        return None
    all_t = [t for t, _, _ in tracks.values()]
    t0, t1 = min(float(t[0]) for t in all_t), max(float(t[-1]) for t in all_t)
    if fps is None:
        steps = np.concatenate([np.diff(t) for t in all_t if len(t) > 1] or [np.array([1.0 / 30])])
        rate = 1.0 / float(np.sort(steps)[len(steps) // 2])  # the median step (np.median imports numpy.ma)
        fps = float(round(rate)) if abs(rate - round(rate)) < 0.02 * rate else round(rate, 3)
        fps = min(max(fps, 1.0), 240.0)
    frames = int(np.floor((t1 - t0) * fps + 0.5)) + 1
    when = t0 + np.arange(frames) / fps

    # Local TRS of every relevant node per frame (rest where not animated), then world, then joint locals.
    order = sorted(relevant, key=lambda n: _depth(n, parents_n))
    world: dict[int, np.ndarray] = {}
    max_scale_dev = 0.0
    from impress.rotations import matrix_from_quat

    for n in order:
        trs = doc.node_trs(n)
        m = np.broadcast_to(local[n], (frames, 4, 4)).copy()
        if trs is not None and any((n, p) in tracks for p in ("translation", "rotation", "scale")):
            t, q, s = trs
            tt = _sample(*tracks[(n, "translation")], when) if (n, "translation") in tracks else np.tile(t, (frames, 1))
            qq = _sample(*tracks[(n, "rotation")], when, rotation=True) if (n, "rotation") in tracks else np.tile(
                q, (frames, 1))
            ss = _sample(*tracks[(n, "scale")], when) if (n, "scale") in tracks else np.tile(s, (frames, 1))
            if n in nodes:
                max_scale_dev = max(max_scale_dev, float(np.abs(ss / s - 1.0).max()))
            m[:, :3, :3] = matrix_from_quat(qq) * ss[:, None, :]
            m[:, :3, 3] = tt
        p = int(parents_n[n])
        world[n] = m if p < 0 else world[p] @ m
    w = np.stack([world[n] for n in nodes], axis=1)  # [F,J,4,4]
    rot, pos = w[..., :3, :3], w[..., :3, 3]
    scale = np.linalg.norm(rot, axis=-2).mean(axis=-1)  # [F,J] (uniform scale, as at rest)
    from impress.rotations import orthonormalize

    rot, _ = orthonormalize((rot / scale[..., None, None]).reshape(-1, 3, 3))
    rot = rot.reshape(frames, len(nodes), 3, 3)
    q, t = _locals(rot, pos, skeleton.parents)
    name = str(spec.get("name") or f"animation_{a}")
    meta = {"source": str(doc.path), "format": "gltf", "animation": name, "gltf_start_time": t0, "units": "m"}
    if max_scale_dev > 1e-4:
        meta["scale_not_carried"] = round(max_scale_dev, 6)
    return name, Motion(skeleton, fps, t, q, metadata=meta)


def _depth(n: int, parents: np.ndarray) -> int:
    d = 0
    while parents[n] >= 0:
        n, d = int(parents[n]), d + 1
    return d


def _sample(times: np.ndarray, values: np.ndarray, interp: str, at: np.ndarray, rotation: bool = False) -> np.ndarray:
    """Values of one animation channel at times `at` [F] (clamped to its keys), vectorised."""
    n = len(times)
    if interp == "CUBICSPLINE":
        a, v, b = values[0::3], values[1::3], values[2::3]  # in-tangents, values, out-tangents
    else:
        v = values
    if n == 1:
        out = np.repeat(v[:1], len(at), axis=0)
    else:
        k = np.clip(np.searchsorted(times, at, side="right") - 1, 0, n - 2)
        dt = times[k + 1] - times[k]
        s = np.clip((at - times[k]) / dt, 0.0, 1.0)[:, None]
        if interp == "STEP":
            out = np.where(s >= 1.0, v[k + 1], v[k])
        elif interp == "LINEAR":
            out = qslerp(v[k], v[k + 1], s[:, 0]) if rotation else v[k] + s * (v[k + 1] - v[k])
        else:
            s2, s3 = s * s, s * s * s
            out = ((2 * s3 - 3 * s2 + 1) * v[k] + (s3 - 2 * s2 + s) * dt[:, None] * b[k]
                   + (-2 * s3 + 3 * s2) * v[k + 1] + (s3 - s2) * dt[:, None] * a[k + 1])
    if rotation:
        out = out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    return out


__all__ = ["InputError", "character_from_gltf", "read_character"]
