"""Read glTF 2.0 files (.gltf with embedded or external buffers, and binary .glb) into numpy arrays.

    doc = read_gltf("CesiumMan.gltf")
    doc.accessor(3)                    # [count, n] array (normalised integers as floats), checked
    doc.node_matrices()                # [N,4,4] local transforms (column vectors), doc.parents [N]
    doc.image_bytes(0)                 # the encoded texture and its file suffix

The JSON is parsed with the standard library and every accessor is one numpy view of its buffer
(strides, normalised integers, sparse substitution), so a whole character reads in milliseconds:
pygltflib, the reference the tests hold this reader to, spends about 0.2 s decoding CesiumMan's JSON
into dataclasses and 0.15 s importing, a third of the whole `impress character import` budget.

Anything malformed (not glTF, a truncated GLB, an accessor outside its buffer, a missing buffer file,
an index out of range, a required extension this reader does not implement) is a GltfError (an
InputError) naming the file and the JSON place (`accessors[3].bufferView`). No USD here: the character
stage turns these arrays into a character, the usd stage writes it.
"""

from __future__ import annotations

import base64
import json
import os
import struct
import urllib.parse
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from impress.errors import InputError

GLB_MAGIC = b"glTF"
_JSON_CHUNK, _BIN_CHUNK = 0x4E4F534A, 0x004E4942
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
# Extensions that change how geometry or buffers are read: a file that requires one cannot be read here.
# Others that a file may require (materials, lights, texture transforms) only change the look.
_UNREADABLE = {"KHR_draco_mesh_compression", "EXT_meshopt_compression"}
_IMAGE_SUFFIX = {"image/jpeg": ".jpg", "image/png": ".png", "image/webp": ".webp", "image/ktx2": ".ktx2"}


class GltfError(InputError):
    """A glTF file that cannot be read; names the file and the JSON place."""


@dataclass(frozen=True)
class Image:
    """An encoded image: its bytes, file suffix ('.jpg', '.png') and a name for the copy beside an asset."""

    data: bytes
    suffix: str
    name: str


class Gltf:
    """A parsed glTF 2.0 document: the JSON (`json`), its binary buffers, and readers of its arrays."""

    def __init__(self, doc: dict, buffers: list[bytes | None], path: Path, base: Path | None = None) -> None:
        self.json = doc
        self.path = path
        self._base = base or path.parent
        self._buffers = buffers
        self._cache: dict[int, np.ndarray] = {}

    # ---- helpers for error messages and lookups ------------------------------------------------
    def error(self, message: str, where: str | None = None) -> GltfError:
        return GltfError(message, self.path, where)

    def items(self, key: str) -> list:
        value = self.json.get(key, [])
        if not isinstance(value, list):
            raise self.error(f"{key} must be an array", key)
        return value

    def item(self, key: str, index: object, where: str) -> dict:
        """json[key][index], checked: GltfError naming `where` when index is not one of them."""
        items = self.items(key)
        if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(items):
            raise self.error(f"{key} index {index!r} out of range (the file has {len(items)})", where)
        value = items[index]
        if not isinstance(value, dict):
            raise self.error("must be an object", f"{key}[{index}]")
        return value

    # ---- buffers and accessors ---------------------------------------------------------------------
    def buffer(self, index: int, where: str) -> bytes:
        spec = self.item("buffers", index, where)
        data = self._buffers[index]
        if data is None:
            data = self._buffers[index] = self._load_uri(spec.get("uri"), f"buffers[{index}].uri")
        if len(data) < int(spec.get("byteLength", 0)):
            raise self.error(f"buffer holds {len(data)} bytes, byteLength says {spec.get('byteLength')}",
                             f"buffers[{index}]")
        return data

    def _load_uri(self, uri: object, where: str) -> bytes:
        if not isinstance(uri, str):
            raise self.error("no uri (and not the binary chunk of a .glb)", where)
        if uri.startswith("data:"):
            head, sep, payload = uri.partition(",")
            if not sep or not head.endswith(";base64"):
                raise self.error("a data URI must be base64", where)
            try:
                return base64.b64decode(payload, validate=False)
            except ValueError as exc:
                raise self.error(f"bad base64 data ({exc})", where) from None
        rel = urllib.parse.unquote(uri)
        if "://" in rel or rel.startswith("/") or os.path.isabs(rel):
            raise self.error(f"only relative file URIs are read, not {uri!r}", where)
        file = self._base / rel
        try:
            return file.read_bytes()
        except OSError as exc:
            raise self.error(f"cannot read {rel!r} ({exc.strerror or exc})", where) from None

    def _view(self, index: int, where: str) -> tuple[bytes, int, int, int | None]:
        """(buffer, start, length, byteStride) of bufferViews[index], checked against its buffer."""
        view = self.item("bufferViews", index, where)
        vw = f"bufferViews[{index}]"
        data = self.buffer(view.get("buffer"), f"{vw}.buffer")
        start, length = _int(view.get("byteOffset", 0), self, f"{vw}.byteOffset"), _int(
            view.get("byteLength"), self, f"{vw}.byteLength")
        if start + length > len(data):
            raise self.error(f"bytes {start}..{start + length} lie outside its buffer of {len(data)}", vw)
        stride = view.get("byteStride")
        if stride is not None:
            stride = _int(stride, self, f"{vw}.byteStride")
            if not 4 <= stride <= 252:
                raise self.error(f"byteStride {stride} must be 4..252", vw)
        return data, start, length, stride

    def accessor(self, index: int, where: str | None = None) -> np.ndarray:
        """Accessor `index` as a [count, n] array (float32 for floats and normalised integers, else the
        component type); sparse values substituted. Cached: do not modify the result in place."""
        if index in self._cache:
            return self._cache[index]
        spec = self.item("accessors", index, where or "accessor")
        aw = f"accessors[{index}]"
        kind = spec.get("type")
        if kind not in _COMPONENTS:
            raise self.error(f"unknown type {kind!r}", f"{aw}.type")
        ctype = spec.get("componentType")
        if ctype not in _DTYPES:
            raise self.error(f"unknown componentType {ctype!r}", f"{aw}.componentType")
        n, dtype = _COMPONENTS[kind], np.dtype(_DTYPES[ctype]).newbyteorder("<")
        count = _int(spec.get("count"), self, f"{aw}.count")
        if count < 1:
            raise self.error("count must be at least 1", f"{aw}.count")
        if kind in ("MAT2", "MAT3") and dtype.itemsize < 4:
            raise self.error(f"{kind} of {dtype.itemsize}-byte components is not supported", aw)
        if "bufferView" in spec:
            data, start, length, stride = self._view(spec["bufferView"], f"{aw}.bufferView")
            offset = _int(spec.get("byteOffset", 0), self, f"{aw}.byteOffset")
            elem = n * dtype.itemsize
            stride = stride or elem
            if offset % dtype.itemsize or stride % dtype.itemsize:
                raise self.error("byteOffset and byteStride must be multiples of the component size", aw)
            need = offset + stride * (count - 1) + elem
            if need > length:
                raise self.error(f"{count} elements need {need} bytes of a bufferView of {length}", aw)
            raw = np.frombuffer(data, dtype=np.uint8, count=need, offset=start + offset)
            rows = np.lib.stride_tricks.as_strided(raw, shape=(count, elem), strides=(stride, 1))
            out = np.ascontiguousarray(rows).view(dtype).reshape(count, n)
        else:
            out = np.zeros((count, n), dtype=dtype)
        if "sparse" in spec:
            out = self._sparse(out.copy(), spec["sparse"], dtype, n, count, aw)
        if spec.get("normalized"):
            if dtype.kind == "f":
                raise self.error("normalized applies to integer components only", aw)
            info = np.iinfo(dtype)
            out = np.maximum(out.astype(np.float32) / np.float32(info.max), np.float32(-1.0))
        out = out.astype(out.dtype.newbyteorder("="), copy=False)
        if out.dtype.kind == "f" and not np.isfinite(out).all():
            raise self.error("holds NaN or infinite values", aw)
        out.setflags(write=False)
        self._cache[index] = out
        return out

    def _sparse(self, out: np.ndarray, sparse: dict, dtype: np.dtype, n: int, count: int, aw: str) -> np.ndarray:
        k = _int(sparse.get("count"), self, f"{aw}.sparse.count")
        ind, val = sparse.get("indices") or {}, sparse.get("values") or {}
        itype = ind.get("componentType")
        if itype not in (5121, 5123, 5125):
            raise self.error(f"sparse indices componentType {itype!r} is not an unsigned integer type",
                             f"{aw}.sparse.indices")
        idt = np.dtype(_DTYPES[itype]).newbyteorder("<")
        idx = self._tight(ind, idt, 1, k, f"{aw}.sparse.indices").reshape(-1).astype(np.int64)
        if (idx >= count).any():
            raise self.error(f"sparse index {int(idx.max())} beyond count {count}", f"{aw}.sparse.indices")
        out[idx] = self._tight(val, dtype, n, k, f"{aw}.sparse.values")
        return out

    def _tight(self, spec: dict, dtype: np.dtype, n: int, count: int, where: str) -> np.ndarray:
        data, start, length, _ = self._view(spec.get("bufferView"), f"{where}.bufferView")
        offset = _int(spec.get("byteOffset", 0), self, f"{where}.byteOffset")
        need = offset + count * n * dtype.itemsize
        if need > length:
            raise self.error(f"{count} elements need {need} bytes of a bufferView of {length}", where)
        return np.frombuffer(data, dtype=dtype, count=count * n, offset=start + offset).reshape(count, n)

    # ---- nodes -----------------------------------------------------------------------------------
    @cached_property
    def parents(self) -> np.ndarray:
        """[N] parent node index of every node, -1 for a root; GltfError on a cycle or a second parent."""
        nodes = self.items("nodes")
        parents = np.full(len(nodes), -1, dtype=np.int64)
        for i, node in enumerate(nodes):
            if not isinstance(node, dict):
                raise self.error("must be an object", f"nodes[{i}]")
            for c in node.get("children", []):
                self.item("nodes", c, f"nodes[{i}].children")
                if parents[c] >= 0 or c == i:
                    raise self.error(f"node {c} has more than one parent", f"nodes[{i}].children")
                parents[c] = i
        for i in range(len(nodes)):  # a cycle never reaches a root
            k, steps = i, 0
            while k >= 0:
                k, steps = int(parents[k]), steps + 1
                if steps > len(nodes):
                    raise self.error("the node hierarchy has a cycle", f"nodes[{i}]")
        return parents

    def node_name(self, i: int) -> str:
        return str(self.json["nodes"][i].get("name") or f"node_{i}")

    def node_trs(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(translation [3], rotation (x, y, z, w) [4], scale [3]) of node i; None when it has a matrix."""
        node = self.json["nodes"][i]
        if "matrix" in node:
            return None
        t = _vector(node.get("translation", (0.0, 0.0, 0.0)), 3, self, f"nodes[{i}].translation")
        q = _vector(node.get("rotation", (0.0, 0.0, 0.0, 1.0)), 4, self, f"nodes[{i}].rotation")
        s = _vector(node.get("scale", (1.0, 1.0, 1.0)), 3, self, f"nodes[{i}].scale")
        norm = np.linalg.norm(q)
        if norm < 1e-6:
            raise self.error("rotation is not a unit quaternion", f"nodes[{i}].rotation")
        return t, q / norm, s

    def node_matrices(self) -> np.ndarray:
        """[N,4,4] every node's local transform (column vectors: p_parent = M @ p)."""
        from impress.rotations import matrix_from_quat

        nodes = self.items("nodes")
        out = np.tile(np.eye(4), (len(nodes), 1, 1))
        for i in range(len(nodes)):
            trs = self.node_trs(i)
            if trs is None:
                m = _vector(nodes[i]["matrix"], 16, self, f"nodes[{i}].matrix")
                out[i] = m.reshape(4, 4).T  # glTF stores matrices column-major
            else:
                t, q, s = trs
                out[i, :3, :3] = matrix_from_quat(q) * s
                out[i, :3, 3] = t
        return out

    def world_matrices(self, local: np.ndarray | None = None) -> np.ndarray:
        """[N,4,4] every node's world transform (its ancestors' transforms applied)."""
        local = self.node_matrices() if local is None else local
        parents = self.parents
        out = np.empty_like(local)
        done = np.zeros(len(local), dtype=bool)

        def visit(i: int) -> np.ndarray:
            if not done[i]:
                p = int(parents[i])
                out[i] = local[i] if p < 0 else visit(p) @ local[i]
                done[i] = True
            return out[i]

        for i in range(len(local)):
            visit(i)
        return out

    # ---- images -----------------------------------------------------------------------------------
    def image(self, index: int, where: str) -> Image:
        """The encoded bytes of images[index] (data URI, file beside the glTF, or a bufferView)."""
        spec = self.item("images", index, where)
        iw = f"images[{index}]"
        mime = spec.get("mimeType")
        if "bufferView" in spec:
            data, start, length, _ = self._view(spec["bufferView"], f"{iw}.bufferView")
            raw = bytes(data[start:start + length])
        else:
            uri = spec.get("uri")
            raw = self._load_uri(uri, f"{iw}.uri")
            if isinstance(uri, str) and uri.startswith("data:"):
                mime = mime or uri[5:].split(";")[0]
            elif isinstance(uri, str):
                suffix = Path(urllib.parse.unquote(uri)).suffix.lower()
                mime = mime or {".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".png": "image/png"}.get(suffix)
        suffix = _IMAGE_SUFFIX.get(str(mime)) or _sniff(raw)
        if suffix is None:
            raise self.error(f"unknown image type {mime!r}", iw)
        name = spec.get("name") or (Path(urllib.parse.unquote(spec["uri"])).stem
                                    if isinstance(spec.get("uri"), str) and not spec["uri"].startswith("data:")
                                    else f"image_{index}")
        return Image(raw, suffix, str(name))


def _sniff(raw: bytes) -> str | None:
    if raw[:3] == b"\xff\xd8\xff":
        return ".jpg"
    if raw[:8] == b"\x89PNG\r\n\x1a\n":
        return ".png"
    return None


def _int(value: object, doc: Gltf, where: str) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        raise doc.error(f"must be a non-negative integer, got {value!r}", where)
    return value


def _vector(value: object, n: int, doc: Gltf, where: str) -> np.ndarray:
    try:
        out = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise doc.error(f"must be {n} numbers", where) from None
    if out.shape != (n,) or not np.isfinite(out).all():
        raise doc.error(f"must be {n} finite numbers", where)
    return out


def read_gltf(path: str | os.PathLike) -> Gltf:
    """Parse a .gltf or .glb file (told apart by content, not by name); GltfError when it is not glTF 2.0."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", path)
    data = path.read_bytes()
    buffers: list[bytes | None]
    if data[:4] == GLB_MAGIC:
        doc, binary = _parse_glb(data, path)
    else:
        try:
            doc = json.loads(data.decode("utf-8-sig"))
        except UnicodeDecodeError:
            raise GltfError("not a glTF file (neither glTF JSON nor a binary .glb)", path) from None
        except json.JSONDecodeError as exc:
            raise GltfError(f"not a glTF file (invalid JSON: {exc.msg})", path, f"line {exc.lineno}") from None
        binary = None
    if not isinstance(doc, dict) or not isinstance(doc.get("asset"), dict):
        raise GltfError("not a glTF file (no asset object)", path)
    version = str(doc["asset"].get("version", ""))
    if not version.startswith("2."):
        raise GltfError(f"glTF {version or '(no version)'} is not supported; glTF 2.0 is", path, "asset.version")
    missing = sorted(set(doc.get("extensionsRequired", [])) & _UNREADABLE)
    if missing:
        raise GltfError(f"requires {', '.join(missing)}, which this reader does not decode (export without "
                        "compression)", path, "extensionsRequired")
    specs = doc.get("buffers", [])
    if not isinstance(specs, list):
        raise GltfError("buffers must be an array", path, "buffers")
    buffers = [None] * len(specs)
    if binary is not None:
        if not specs or not isinstance(specs[0], dict) or "uri" in specs[0]:
            raise GltfError("the .glb has a binary chunk but buffers[0] names a uri", path, "buffers[0]")
        buffers[0] = binary
    return Gltf(doc, buffers, path)


def _parse_glb(data: bytes, path: Path) -> tuple[dict, bytes | None]:
    """The JSON document and the BIN chunk of a .glb container."""
    if len(data) < 20:
        raise GltfError(f"truncated .glb ({len(data)} bytes)", path)
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise GltfError(f"GLB container version {version} is not supported", path, "byte 4")
    if length > len(data):
        raise GltfError(f"truncated .glb: header says {length} bytes, the file has {len(data)}", path, "byte 8")
    pos, doc, binary = 12, None, None
    while pos + 8 <= length:
        size, kind = struct.unpack_from("<II", data, pos)
        if pos + 8 + size > length:
            raise GltfError(f"chunk of {size} bytes runs past the end of the file", path, f"byte {pos}")
        chunk = data[pos + 8:pos + 8 + size]
        if kind == _JSON_CHUNK and doc is None:
            try:
                doc = json.loads(chunk.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise GltfError(f"the JSON chunk is not valid JSON ({exc})", path, f"byte {pos + 8}") from None
        elif kind == _BIN_CHUNK and binary is None:
            binary = chunk
        pos += 8 + size
    if doc is None:
        raise GltfError("the .glb has no JSON chunk", path, "byte 12")
    return doc, binary


__all__ = ["Gltf", "GltfError", "Image", "read_gltf"]
