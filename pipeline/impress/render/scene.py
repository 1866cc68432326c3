"""A Motion as a cheap pyrender scene: the skeleton as shaded capsules, a ground grid with the root's
path, soft three-point lighting and an orbiting camera.

Cheap on purpose, so llvmpipe can turn it around at hundreds of pixels a side: every bone is one
instance of a single unit cylinder and every joint one instance of a single unit sphere (a capsule is a
cylinder capped by the spheres at its two joints), so the figure is two instanced draw calls whatever
the skeleton. All instance transforms of all frames are computed up front in a few vectorised numpy
passes (`FigureGeometry`) and uploaded once; posing a frame points the two instanced draws at that
frame's slice (`InstanceFrames`), no upload and no Python loop over joints. Lights ride with the
camera, as on a turntable stage.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from impress.errors import InputError
from impress.motion import Motion
from impress.render import gl  # noqa: F401  (PYOPENGL_PLATFORM=egl and np.infty before pyrender)
from impress.rotations import matrix_from_euler

FIGURE_RGB = (0.86, 0.62, 0.42)
JOINT_RGB = (0.93, 0.80, 0.62)
GROUND_RGB = ((0.36, 0.37, 0.40), (0.29, 0.30, 0.33))
PATH_RGB = (0.20, 0.45, 0.85)
BACKGROUND_RGB = (0.16, 0.17, 0.20)


@dataclass(frozen=True)
class FigureGeometry:
    """Instance transforms of a Motion's figure, per frame, and the facts the camera needs.

    bones: [S,B,4,4] unit-cylinder transforms (axis z scaled to the bone, x/y to its radius), for the
    S frames `shown` (all F when None); joints: [S,K,4,4] unit-sphere transforms.
    bone_pairs: [B,2] joint indices (parent, child) of each drawn bone; joint_ids: [K] drawn joints.
    root_xz: [F,2] ground position of the figure (its pelvis projected on the floor).
    floor: ground height (the lowest point the figure reaches), metres.
    height: the figure's standing height (rest pose), metres; reach: radius of a sphere about
    (root_xz, mid-height) that holds the figure in every frame; scale: height / 1.7 m, which sizes
    the capsules, the floor tiles and the path marks (a figure read in the wrong units still looks
    like a figure on a floor).
    """

    bones: np.ndarray
    joints: np.ndarray
    bone_pairs: np.ndarray
    joint_ids: np.ndarray
    root_xz: np.ndarray
    floor: float
    height: float
    mid_height: float
    reach: float
    positions: np.ndarray
    scale: float = 1.0
    shown: np.ndarray | None = None

    def slot(self, frame: int) -> int:
        """Index into bones/joints of motion frame `frame` (they hold the `shown` frames only)."""
        if self.shown is None:
            return int(frame)
        i = int(np.searchsorted(self.shown, frame))
        if i >= len(self.shown) or self.shown[i] != frame:
            raise ValueError(f"frame {frame} was not among the frames this scene was built to show")
        return i


def figure_geometry(motion: Motion, frames: np.ndarray | None = None) -> FigureGeometry:
    """Capsules and spheres sized to the bones of `motion` (vectorised), posed for `frames` (default
    all; a turntable of a long take needs only its N steps), sized and framed over all frames."""
    sk = motion.skeleton
    rot, pos = motion.world_transforms()
    f, j = pos.shape[:2]
    shown = None if frames is None else np.unique(np.asarray(frames, dtype=np.int64))
    sel = slice(None) if shown is None else shown
    # Drawn bones: parent -> child segments of constant, non-trivial length. A segment whose length
    # changes over time is a translation channel, not a bone (e.g. Bandai's joint_Root at the origin ->
    # the walking Hips), and is not drawn.
    pairs = [(int(p), c) for c, p in enumerate(sk.parents) if p >= 0]
    pairs = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    seg = pos[:, pairs[:, 1]] - pos[:, pairs[:, 0]]
    length = np.linalg.norm(seg, axis=-1)  # [F,B]
    mean = length.mean(axis=0)
    rigid = (length.max(axis=0) - length.min(axis=0)) <= np.maximum(0.02, 0.1 * mean)
    pairs = pairs[rigid & (mean > 0.01)]
    if len(pairs) == 0:
        raise InputError("the skeleton has no bones to draw (no two joints a steady distance apart)")
    joint_ids = np.unique(pairs)

    # Size by the figure: its standing height and the bone lengths.
    height = float(np.ptp(pos[0, joint_ids, 1])) or 1.0
    s = max(height, 0.01) / 1.7
    seg = pos[:, pairs[:, 1]] - pos[:, pairs[:, 0]]
    length = np.linalg.norm(seg, axis=-1)
    mean = length.mean(axis=0)
    radius = np.clip(0.11 * mean, 0.018 * s, 0.042 * s)
    core = _core_joints(sk.parents, sk.names, joint_ids)
    radius = np.where(np.isin(pairs[:, 1], core) & np.isin(pairs[:, 0], core), radius * 1.5, radius)
    joint_r = np.full(j, 0.0)
    np.maximum.at(joint_r, pairs[:, 0], radius * 1.12)
    np.maximum.at(joint_r, pairs[:, 1], radius * 1.12)
    centres = pos.copy()
    head = _head_joint(sk.names, joint_ids)
    if head is not None:  # a head: a ball above the neck, sized to the figure
        joint_r[head] = 0.095 * s
        parent = sk.parents[head]
        up = pos[:, head] - pos[:, parent]
        up /= np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-9)
        centres[:, head] = pos[:, head] + 0.55 * joint_r[head] * up

    bones = _cylinders(pos[sel][:, pairs[:, 0]], pos[sel][:, pairs[:, 1]], radius)
    r = joint_r[joint_ids]
    joints = np.zeros((len(bones), len(joint_ids), 4, 4))
    joints[..., 0, 0] = joints[..., 1, 1] = joints[..., 2, 2] = r
    joints[..., :3, 3] = centres[sel][:, joint_ids]
    joints[..., 3, 3] = 1.0

    drawn = pos[:, joint_ids]
    floor = float(drawn[..., 1].min() - (r.min() if len(r) else 0.0))
    pelvis = int(joint_ids[0])  # parents come first: the topmost drawn joint (the pelvis)
    root_xz = pos[:, pelvis][:, [0, 2]]
    mid = 0.5 * (floor + float(drawn[..., 1].max()) + 0.1 * s)
    centre = np.stack([root_xz[:, 0], np.full(f, mid), root_xz[:, 1]], axis=-1)
    reach = float(np.linalg.norm(drawn - centre[:, None], axis=-1).max() + r.max())
    return FigureGeometry(bones, joints, pairs, joint_ids, root_xz, floor, height, mid, reach, pos, s, shown)


def _core_joints(parents: np.ndarray, names: tuple[str, ...], joint_ids: np.ndarray) -> np.ndarray:
    """Joints of the spine: the chain from the head (or the deepest chain) down to the first drawn root."""
    head = _head_joint(names, joint_ids)
    if head is None:
        return np.array([], dtype=np.int64)
    chain = []
    k = head
    while k >= 0:
        chain.append(k)
        k = int(parents[k])
    return np.array(chain, dtype=np.int64)


def _head_joint(names: tuple[str, ...], joint_ids: np.ndarray) -> int | None:
    drawn = set(int(i) for i in joint_ids)
    for i, n in enumerate(names):
        if i in drawn and n.lower().split(":")[-1] == "head":
            return i
    heads = [i for i, n in enumerate(names) if i in drawn and "head" in n.lower()]
    return heads[0] if heads else None


def _cylinders(a: np.ndarray, b: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """[...,4,4] transforms taking a unit cylinder (radius 1, height 1, axis z, centred) onto a->b."""
    d = b - a
    length = np.linalg.norm(d, axis=-1, keepdims=True)
    z = d / np.maximum(length, 1e-9)
    helper = np.where(np.abs(z[..., 1:2]) < 0.9, [0.0, 1.0, 0.0], [1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    out = np.zeros(d.shape[:-1] + (4, 4))
    out[..., :3, 0] = x * radius[..., None]
    out[..., :3, 1] = y * radius[..., None]
    out[..., :3, 2] = z * length
    out[..., :3, 3] = 0.5 * (a + b)
    out[..., 3, 3] = 1.0
    return out


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """[N,4,4] camera-to-world poses (OpenGL: the camera looks down its -z) from eyes [N,3] to targets."""
    eye = np.atleast_2d(np.asarray(eye, dtype=np.float64))
    target = np.broadcast_to(np.asarray(target, dtype=np.float64), eye.shape)
    back = eye - target
    back /= np.linalg.norm(back, axis=-1, keepdims=True)
    right = np.cross(np.asarray(up, dtype=np.float64), back)
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    upv = np.cross(back, right)
    out = np.zeros((len(eye), 4, 4))
    out[:, :3, 0], out[:, :3, 1], out[:, :3, 2], out[:, :3, 3] = right, upv, back, eye
    out[:, 3, 3] = 1.0
    return out


def _material(rgb, roughness=0.6, alpha=1.0):
    import pyrender

    return pyrender.MetallicRoughnessMaterial(
        baseColorFactor=(*rgb, alpha), metallicFactor=0.0, roughnessFactor=roughness,
        alphaMode="BLEND" if alpha < 1.0 else "OPAQUE",
    )


class SkeletonScene:
    """The pyrender Scene of a Motion; `pose(frame)` and `aim(camera_pose)` set it for one image.

    yfov: the camera's vertical field of view (radians). ground/path: draw the floor grid and the
    root's path on it (tests switch them off to measure the figure alone).
    """

    def __init__(self, motion: Motion, *, yfov: float = np.radians(35.0), ground: bool = True,
                 path: bool = True, aspect: float = 1.0, skins: Sequence = (),
                 frames: np.ndarray | None = None) -> None:
        import pyrender
        import trimesh

        self.motion = motion
        self.geo = geo = figure_geometry(motion, frames)
        self.yfov = float(yfov)
        self.scene = scene = pyrender.Scene(bg_color=(*BACKGROUND_RGB, 1.0), ambient_light=(0.22, 0.22, 0.25))
        if skins:  # the layer's skinned meshes, deformed by the motion, instead of the capsules
            from impress.render.skin import SkinFrames, skin_material

            shown = motion if geo.shown is None else motion.with_arrays(motion.translations[geo.shown],
                                                                       motion.rotations[geo.shown])
            self._instances = tuple(SkinFrames(sk, shown, skin_material(sk, FIGURE_RGB)) for sk in skins)
            self.figure_nodes = tuple(scene.add(f.mesh, name="skin") for f in self._instances)
            self.geo = geo = _fit_to_points(geo, [f.points for f in self._instances])
        else:
            cyl = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=14)
            ball = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
            bones = pyrender.Mesh.from_trimesh(cyl, material=_material(FIGURE_RGB, 0.55), poses=geo.bones[0])
            joints = pyrender.Mesh.from_trimesh(ball, material=_material(JOINT_RGB, 0.5), poses=geo.joints[0])
            self.bones, self.joints = bones, joints
            self.figure_nodes = (scene.add(bones, name="bones"), scene.add(joints, name="joints"))
            self._instances = (InstanceFrames(bones.primitives[0], geo.bones),
                               InstanceFrames(joints.primitives[0], geo.joints))

        # The stage is sized to the whole motion's ground footprint plus a margin.
        lo = geo.root_xz.min(axis=0) - geo.reach - geo.scale
        hi = geo.root_xz.max(axis=0) + geo.reach + geo.scale
        if ground:
            tile = max(0.5 * geo.scale, float(np.max(hi - lo)) / 160.0)  # at most 160 x 160 tiles
            self._add_ground(scene, lo, hi, geo.floor, tile, trimesh, pyrender)
        if path and len(geo.root_xz) > 1:
            self._add_path(scene, geo, trimesh, pyrender)

        span = float(np.linalg.norm(hi - lo)) + 4.0 * geo.reach
        self.camera = pyrender.PerspectiveCamera(yfov=self.yfov, znear=0.03 * geo.scale,
                                                 zfar=max(span * 2.0, 12.0 * geo.scale),
                                                 aspectRatio=aspect)
        self.camera_node = scene.add(self.camera, pose=np.eye(4))
        # Three-point lighting in the camera's frame: key (upper left front), fill (right, dimmer),
        # rim (behind, above); soft because nothing casts a hard shadow.
        self.lights = []
        for yaw, pitch, intensity in ((-40.0, 35.0, 2.6), (50.0, 10.0, 1.1), (170.0, 45.0, 1.8)):
            light = pyrender.DirectionalLight(color=(1.0, 0.98, 0.95), intensity=intensity)
            self.lights.append((scene.add(light, pose=np.eye(4)), _light_offset(yaw, pitch)))
        self._frame = 0 if geo.shown is None else int(geo.shown[0])  # the pose the instances start in

    @staticmethod
    def _add_ground(scene, lo, hi, floor, tile, trimesh, pyrender) -> None:
        ix = np.arange(np.floor(lo[0] / tile), np.ceil(hi[0] / tile))
        iz = np.arange(np.floor(lo[1] / tile), np.ceil(hi[1] / tile))
        gx, gz = np.meshgrid(ix, iz, indexing="ij")
        slab = trimesh.creation.box(extents=(tile, 0.02 * tile, tile))
        for parity, rgb in enumerate(GROUND_RGB):
            sel = ((gx + gz) % 2) == parity
            poses = np.tile(np.eye(4), (int(sel.sum()), 1, 1))
            poses[:, 0, 3] = (gx[sel] + 0.5) * tile
            poses[:, 1, 3] = floor - 0.01 * tile
            poses[:, 2, 3] = (gz[sel] + 0.5) * tile
            if len(poses):
                scene.add(pyrender.Mesh.from_trimesh(slab, material=_material(rgb, 0.9), poses=poses), name="ground")

    @staticmethod
    def _add_path(scene, geo: FigureGeometry, trimesh, pyrender) -> None:
        xz = geo.root_xz
        step = max(1, len(xz) // 120)
        xz = xz[::step]
        disc = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=10)
        poses = np.zeros((len(xz), 4, 4))
        r = 0.026 * geo.scale
        # the cylinder's axis is z: lay it flat (z -> y) and squash it to a disc on the floor
        poses[:, 0, 0] = r
        poses[:, 2, 1] = -r
        poses[:, 1, 2] = 0.004 * geo.scale
        poses[:, 0, 3], poses[:, 1, 3], poses[:, 2, 3] = xz[:, 0], geo.floor + 0.003 * geo.scale, xz[:, 1]
        poses[:, 3, 3] = 1.0
        scene.add(pyrender.Mesh.from_trimesh(disc, material=_material(PATH_RGB, 0.7), poses=poses), name="path")

    # ---- per image -----------------------------------------------------------------------------------
    def pose(self, frame: int) -> None:
        """Pose the figure at motion frame `frame` (the renderer's context must be current)."""
        frame = int(frame)
        if frame == self._frame:
            return
        slot = self.geo.slot(frame)
        for inst in self._instances:
            inst.show(slot)
        self._frame = frame

    def aim(self, camera_pose: np.ndarray) -> None:
        """Put the camera (and the lights riding with it) at camera_pose (camera-to-world 4x4)."""
        self.scene.set_pose(self.camera_node, camera_pose)
        for node, offset in self.lights:
            self.scene.set_pose(node, camera_pose @ offset)

    def orbit(self, frames: np.ndarray, angles: np.ndarray, *, elevation: float = np.radians(14.0),
              margin: float = 1.08, follow: bool = True) -> np.ndarray:
        """[N,4,4] camera poses circling the figure: step k looks at the figure in motion frame frames[k]
        from azimuth angles[k] (radians; 0 = in front, on +z), close enough to hold it whole.
        follow=False: the camera stays put, aimed at the middle of the figure's ground path from far
        enough to hold the figure anywhere on it."""
        geo = self.geo
        frames = np.asarray(frames, dtype=np.int64)
        angles = np.asarray(angles, dtype=np.float64)
        dist = margin * geo.reach / np.sin(0.5 * self.yfov)
        if follow:  # the figure's ground path, smoothed so a step does not jolt the camera
            xz = _smooth(geo.root_xz, max(1, int(round(self.motion.fps * 0.5))))[frames]
        else:
            lo, hi = geo.root_xz.min(axis=0), geo.root_xz.max(axis=0)
            xz = np.broadcast_to(0.5 * (lo + hi), (len(frames), 2))
            dist = margin * (geo.reach + 0.5 * float(np.linalg.norm(hi - lo))) / np.sin(0.5 * self.yfov)
        target = np.stack([xz[:, 0], np.full(len(frames), geo.mid_height), xz[:, 1]], axis=-1)
        eye = target + dist * np.stack(
            [np.sin(angles) * np.cos(elevation), np.full(len(angles), np.sin(elevation)),
             np.cos(angles) * np.cos(elevation)], axis=-1)
        return look_at(eye, target)

    def projection(self, width: int, height: int) -> np.ndarray:
        """The camera's 4x4 projection matrix for a width x height image."""
        return self.camera.get_projection_matrix(width, height)

    def project(self, points: np.ndarray, camera_pose: np.ndarray, width: int, height: int) -> np.ndarray:
        """[N,2] pixel coordinates (x right, y down) of world points [N,3] seen from camera_pose."""
        p = np.c_[np.asarray(points, dtype=np.float64), np.ones(len(points))]
        clip = (self.projection(width, height) @ np.linalg.inv(camera_pose) @ p.T).T
        ndc = clip[:, :3] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1) * 0.5 * width, (1 - ndc[:, 1]) * 0.5 * height]


def _fit_to_points(geo: FigureGeometry, points: Sequence[np.ndarray]) -> FigureGeometry:
    """The figure's floor and reach widened to hold skinned mesh points [F,P,3] too."""
    from dataclasses import replace

    pts = np.concatenate(points, axis=1)
    f = pts.shape[0]
    xz = geo.root_xz if geo.shown is None else geo.root_xz[geo.shown]
    floor = min(geo.floor, float(pts[..., 1].min()))
    mid = 0.5 * (floor + float(pts[..., 1].max()))  # a mesh reaches above its top joint (a head over a neck)
    centre = np.stack([xz[:, 0], np.full(f, mid), xz[:, 1]], axis=-1)
    reach = float(np.linalg.norm(pts - centre[:, None], axis=-1).max())
    return replace(geo, floor=floor, reach=reach, mid_height=mid)


def _light_offset(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """A directional light's pose in the camera frame: it shines along its -z, from yaw/pitch."""
    out = np.eye(4)
    out[:3, :3] = matrix_from_euler([yaw_deg, -pitch_deg], "YX")
    return out


def _smooth(xz: np.ndarray, half: int) -> np.ndarray:
    """Moving average over 2*half+1 frames with edge padding."""
    if half < 1 or len(xz) < 3:
        return xz
    k = np.ones(2 * half + 1) / (2 * half + 1)
    padded = np.pad(xz, ((half, half), (0, 0)), mode="edge")
    return np.stack([np.convolve(padded[:, i], k, mode="valid") for i in range(xz.shape[1])], axis=-1)


class InstanceFrames:
    """Every frame's instance transforms of one instanced primitive, uploaded to the GPU once; showing
    frame f only moves the primitive's instance attribute pointers to that frame's slice.

    Measured on llvmpipe it is as fast as rewriting the instance buffer every frame (glBufferSubData);
    on a GPU it spares the per-frame upload and its synchronisation. (Commit 9f5ac0e blamed buffer
    writes for a slowdown; the cause was the figure being in view, not the upload.) Relies on pyrender
    0.1.45's primitive layout (its second buffer holds the instance matrices, column major, at the
    attribute locations right after the vertex attributes) and needs the primitive's context current.
    """

    def __init__(self, primitive, frames: np.ndarray) -> None:
        self.primitive = primitive
        self.frames = np.ascontiguousarray(frames, dtype=np.float32)  # [F,N,4,4]
        self.count = self.frames.shape[1]
        self.location = 1 + sum(a is not None for a in (primitive.normals, primitive.tangents,
                                                       primitive.texcoord_0, primitive.texcoord_1,
                                                       primitive.color_0))

    def show(self, frame: int) -> None:
        from OpenGL import GL

        p = self.primitive
        p.poses = self.frames[frame]  # bounds and instance count, for pyrender's own bookkeeping
        if not p._in_context():
            return  # not uploaded yet: pyrender uploads p.poses (this frame) on its first render
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, p._buffers[1])
        # pyrender (re)creates the buffer holding one frame whenever it (re)adds the primitive to a
        # context (first render, or after rendering another scene): then it needs all frames again.
        if int(GL.glGetBufferParameteriv(GL.GL_ARRAY_BUFFER, GL.GL_BUFFER_SIZE)) != self.frames.nbytes:
            data = np.ascontiguousarray(np.transpose(self.frames, (0, 1, 3, 2)))
            GL.glBufferData(GL.GL_ARRAY_BUFFER, data.nbytes, data, GL.GL_STATIC_DRAW)
        GL.glBindVertexArray(p._vaid)
        base = int(frame) * self.count * 64
        for i in range(4):
            GL.glVertexAttribPointer(self.location + i, 4, GL.GL_FLOAT, GL.GL_FALSE, 64,
                                     ctypes.c_void_p(base + 16 * i))
        GL.glBindVertexArray(0)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
