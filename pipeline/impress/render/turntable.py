"""Turntables and review sequences: the camera circles the figure (or holds still) while the motion plays.

    with Turntable(motion, size=(512, 512), steps=24) as tt:
        color, depth = tt.render(0)                # one step as arrays
    render_turntable(motion, "out/", steps=24, size=512, exr=True, meta={"variant": "sad_p050"})
    render_sequence(motion, "out/", fundamental_hz=0.6, camera="side", preview="out.gif")  # true time

Step k shows motion frame `frames[k]` from azimuth `angles[k]`. A turntable of N steps samples the
whole motion evenly (a loop: step N would be frame 0 again) or holds one frame, whatever the motion's
tempo. A review sequence (render_sequence, impress.render.tempo) shows the motion at its own time:
frame k is the motion at k / fps seconds, over a whole number of cycles, so it plays for as long as
the motion lasts. The camera follows the figure along its path (or stays put), at a distance that
holds it whole in every frame.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from impress.errors import InputError
from impress.motion import Motion
from impress.render import gl, tempo
from impress.render.images import to_linear, write_exr, write_gif, write_png
from impress.render.scene import SkeletonScene
from impress.render.tempo import Timing

Size = int | tuple[int, int]
MAX_STEPS = 3600  # camera steps of a turntable (a tenth of a degree each)
GIF_BYTES = 1 << 31  # the frames a turntable's GIF holds in memory while it is written


def check_steps(steps: int, size: Size | str, gif: bool) -> None:
    """InputError for a turntable that cannot be made: more than MAX_STEPS steps, or a GIF whose frames
    would not fit in GIF_BYTES of memory."""
    w, h = parse_size(size)
    if not 1 <= steps <= MAX_STEPS:
        raise InputError(f"a turntable has 1 to {MAX_STEPS} steps, not {steps}")
    if gif and steps * w * h * 3 > GIF_BYTES:
        raise InputError(f"a GIF of {steps} steps at {w}x{h} would hold {steps * w * h * 3 / 2**30:.1f} GB of frames; "
                         f"use fewer steps, a smaller size or --no-gif")


def parse_size(size: Size | str) -> tuple[int, int]:
    """512, (640, 360) or '640x360' -> (width, height); InputError when not two positive integers."""
    if isinstance(size, str):
        parts = size.lower().replace("*", "x").split("x")
        try:
            dims = tuple(int(p) for p in parts)
        except ValueError:
            raise InputError(f"size {size!r} is not WxH (e.g. 512x512)") from None
        size = dims[0] if len(dims) == 1 else dims
    w, h = (size, size) if isinstance(size, (int, np.integer)) else tuple(size)
    if not (0 < int(w) <= 8192 and 0 < int(h) <= 8192):
        raise InputError(f"size {w}x{h} must be between 1 and 8192 pixels a side")
    return int(w), int(h)


class Turntable:
    """A Motion's turntable: its scene, the N camera poses, and an offscreen renderer made on demand.

    steps: camera positions around the figure; frame: hold this motion frame (overrides play);
    play: sample the motion along the orbit (else hold frame 0); start_deg: azimuth of step 0
    (0 = looking from +z). renderer: an OffscreenRenderer of the same size to draw with; by default
    the thread's shared one of that size (gl.shared_renderer), made on first use and kept, so the
    next turntable starts without a new GL context or shader compilation. skins: the layer's skinned
    meshes (impress.render.skin.read_skins), drawn deformed instead of the capsule figure.
    frames: the motion frame of each step, explicitly (overrides frame and play; steps = its length);
    orbit=False: every step from start_deg (key poses side by side rather than a turntable);
    azimuths: the camera azimuth of each step, radians, explicitly (overrides start_deg and orbit);
    follow=False: the camera stays put instead of following the figure along its path.
    camera_poses: [steps, 4, 4] camera-to-world poses to draw from instead of the orbit (a shot's
    camera, which frames a whole crowd).
    """

    def __init__(self, motion: Motion, *, size: Size = 512, steps: int = 24, frame: int | None = None,
                 play: bool = True, start_deg: float = 30.0, ground: bool = True, path: bool = True,
                 renderer=None, skins: Sequence = (), frames: Sequence[int] | None = None,
                 orbit: bool = True, azimuths: Sequence[float] | None = None, follow: bool = True,
                 camera_poses: np.ndarray | None = None) -> None:
        if motion.num_frames < 1:
            raise InputError("the motion has no frames to render")
        if not 1 <= steps <= MAX_STEPS:
            raise InputError(f"a turntable needs 1 to {MAX_STEPS} steps, got {steps}")
        self.width, self.height = parse_size(size)
        self.motion = motion
        self.steps = int(steps)
        f = motion.num_frames
        if frames is not None:
            self.steps = len(frames)
            self.frames = np.asarray(frames, dtype=np.int64).reshape(-1)
            if self.steps < 1 or self.frames.min() < 0 or self.frames.max() >= f:
                raise InputError(f"frames must be within the motion's {f} frames (0..{f - 1})")
        elif frame is not None:
            if not -f <= int(frame) < f:
                raise InputError(f"frame {frame} is outside the motion's {f} frames (0..{f - 1})")
            self.frames = np.full(self.steps, int(frame) % f, dtype=np.int64)
        elif play:
            self.frames = (np.arange(self.steps) * f) // self.steps
        else:
            self.frames = np.zeros(self.steps, dtype=np.int64)
        turn = 2.0 * np.pi * np.arange(self.steps) / self.steps if orbit else np.zeros(self.steps)
        self.angles = np.radians(start_deg) + turn
        if azimuths is not None:
            self.angles = np.asarray(azimuths, dtype=np.float64).reshape(-1)
            if len(self.angles) != self.steps:
                raise ValueError(f"{len(self.angles)} azimuths for {self.steps} steps")
        self.scene = SkeletonScene(motion, ground=ground, path=path, aspect=self.width / self.height, skins=skins,
                                   frames=self.frames)
        if camera_poses is None:
            self.camera_poses = self.scene.orbit(self.frames, self.angles, follow=follow)
        else:
            self.camera_poses = np.broadcast_to(np.asarray(camera_poses, dtype=np.float64), (self.steps, 4, 4))
        self._renderer = renderer
        if renderer is not None and (renderer.viewport_width, renderer.viewport_height) != (self.width, self.height):
            raise ValueError("a shared renderer must have the turntable's size")

    # ---- GL lifetime -------------------------------------------------------------------------------
    @property
    def renderer(self):
        if self._renderer is None:
            self._renderer = gl.shared_renderer(self.width, self.height)
        return self._renderer

    def close(self) -> None:
        """Let go of the renderer (the thread's shared one, or the one given, stays alive for reuse)."""
        self._renderer = None

    def __enter__(self) -> Turntable:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- images ------------------------------------------------------------------------------------
    def _set(self, k: int) -> None:
        r = self.renderer
        r._platform.make_current()  # instance buffers are rewritten in the renderer's context
        self.scene.pose(self.frames[k])
        self.scene.aim(self.camera_poses[k])

    def render(self, k: int, *, rgba: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Step k as (colour [H,W,3|4] uint8 display-referred, depth [H,W] float32 metres, 0 = empty)."""
        import pyrender

        self._set(k)
        flags = pyrender.RenderFlags.RGBA if rgba else pyrender.RenderFlags.NONE
        return self.renderer.render(self.scene.scene, flags=flags)

    def figure_mask(self, k: int) -> np.ndarray:
        """[H,W] bool: the pixels the figure (bones and joints, nothing else) covers at step k."""
        import pyrender

        self._set(k)
        seg = {n: (255, 255, 255) for n in self.scene.figure_nodes}
        color, _ = self.renderer.render(self.scene.scene, flags=pyrender.RenderFlags.SEG, seg_node_map=seg)
        return color[..., 0] > 127

    def __iter__(self) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
        for k in range(self.steps):
            color, depth = self.render(k)
            yield k, color, depth

    def project_joints(self, k: int) -> np.ndarray:
        """[J,2] pixel positions (x right, y down) of every joint at step k."""
        pos = self.scene.geo.positions[self.frames[k]]
        return self.scene.project(pos, self.camera_poses[k], self.width, self.height)

    def step_meta(self, k: int) -> dict[str, Any]:
        """The facts of step k that go into its image's metadata."""
        frame = int(self.frames[k])
        return {"frame": frame, "time_s": round(frame / self.motion.fps, 6), "step": k, "steps": self.steps,
                "azimuth_deg": round(float(np.degrees(self.angles[k])) % 360.0, 4), "fps": self.motion.fps}


def render_turntable(motion: Motion, out_dir: str | os.PathLike, *, steps: int = 24, size: Size = 512,
                     frame: int | None = None, play: bool = True, exr: bool = False,
                     meta: Mapping[str, Any] | None = None, gif: str | os.PathLike | None = None,
                     gif_fps: float = 12.0, compression: int = 3, skins: Sequence = (),
                     frames: Sequence[int] | None = None, camera_poses: np.ndarray | None = None,
                     path: bool = True) -> list[Path]:
    """Render a turntable of `motion` into out_dir as frame_0000.png ... (and frame_0000.exr ... when
    `exr`: linear half RGBA + float Z), each with `meta` (source, variant, weight...) plus the step's
    frame, time and azimuth in its metadata; `gif`: also write the steps as an animated GIF there;
    `skins`: skinned meshes to draw instead of the capsules (impress.render.skin.read_skins);
    `frames`, `camera_poses`, `path`: as Turntable takes them (a shot's frames, from its camera).
    Returns the PNG paths in step order. GLContextError when no GL context can be made."""
    check_steps(steps, size, gif is not None)
    out_dir = Path(out_dir)
    base = dict(meta or {})
    with Turntable(motion, size=size, steps=steps, frame=frame, play=play, skins=skins, frames=frames,
                   camera_poses=camera_poses, path=path) as tt:
        pngs, stills = _write_frames(tt, Path(out_dir), base, exr, compression, keep=gif is not None)
    if gif is not None:
        write_gif(gif, stills, gif_fps, meta=base)
    return pngs


@dataclass
class ReviewSequence:
    """A review sequence on disk: its PNG frames in order, its timing, camera and preview."""

    frames: list[Path]
    timing: Timing
    camera: str
    follow: bool
    preview: Path | None

    def facts(self) -> dict[str, Any]:
        return {**self.timing.facts(), "camera": self.camera, "follow": self.follow}


def render_sequence(motion: Motion, out_dir: str | os.PathLike, *, fps: float | None = None,
                    fundamental_hz: float | None = None, camera: str = "orbit", follow: bool = True,
                    size: Size = 512, exr: bool = False, meta: Mapping[str, Any] | None = None,
                    preview: str | os.PathLike | None = None, compression: int = 3,
                    skins: Sequence = ()) -> ReviewSequence:
    """Render `motion` at its own time (impress.render.tempo): frame k of out_dir/frame_NNNN.png is the
    motion at k / fps seconds (fps: default the motion's own), over a whole number of its cycles
    (`fundamental_hz`: its fundamental frequency, when known), from `camera` ('orbit': once around
    over the sequence; 'front', 'side', 'three_quarter': fixed off the way it travels), following
    the figure or not. `preview`: also an animated GIF there whose delays keep the motion's time
    (every preview_step-th frame, scaled down to PREVIEW_SIDE). Each image's metadata holds `meta`,
    its frame's time and the sequence's fps, frame count and cycles. GLContextError without GL."""
    camera = tempo.check_camera(camera)
    timing = tempo.review_timing(motion.num_frames, motion.fps, fundamental_hz, fps)
    shown = tempo.sample_for_review(motion, timing)
    base = {**dict(meta or {}), "review_fps": timing.fps, "review_frames": timing.frames, "cycles": timing.cycles,
            "camera": camera, "follow": follow}
    from impress.render.scene import figure_geometry

    geo = figure_geometry(shown, np.array([0]))  # only its ground path and size: no frame's instances
    azimuths = tempo.camera_azimuths(camera, timing.frames, tempo.travel_heading(geo.root_xz, geo.scale))
    with Turntable(shown, size=size, frames=np.arange(timing.frames), azimuths=azimuths, follow=follow,
                   skins=skins) as tt:
        pngs, stills = _write_frames(tt, Path(out_dir), base, exr, compression, keep=preview is not None,
                                     times=timing.times)
    gif = None
    if preview is not None:
        step = tempo.preview_step(timing.fps)
        gif = write_gif(preview, tempo.preview_frames(stills, step), timing.fps / step,
                        meta={**base, "preview_step": step}, delays_cs=tempo.gif_delays_cs(timing.frames, timing.fps,
                                                                                           step))
    return ReviewSequence(pngs, timing, camera, follow, gif)


def _write_frames(tt: Turntable, out_dir: Path, base: dict[str, Any], exr: bool, compression: int, *,
                  keep: bool, times: np.ndarray | None = None) -> tuple[list[Path], list[np.ndarray]]:
    """Every step of `tt` as out_dir/frame_NNNN.png (and .exr), with `base` and the step's facts in its
    metadata (`times`: the motion time of each step, when it is not the step's own frame's); the
    stills too when `keep`. The GL context is made first: no output folder when there is none."""
    pngs: list[Path] = []
    stills: list[np.ndarray] = []
    tt.renderer  # noqa: B018
    out_dir.mkdir(parents=True, exist_ok=True)
    for k in range(tt.steps):
        color, depth = tt.render(k, rgba=exr)
        m = {**base, **tt.step_meta(k)}
        if times is not None:
            m["time_s"] = round(float(times[k]), 6)
        rgb = color[..., :3]
        pngs.append(write_png(out_dir / f"frame_{k:04d}.png", rgb, m, compression=compression))
        if exr:
            rgba = to_linear(color)
            rgba[..., 3] = (depth > 0).astype(np.float32)  # coverage: the background is transparent
            rgba[..., :3] *= rgba[..., 3:]  # premultiplied, as EXR expects
            write_exr(out_dir / f"frame_{k:04d}.exr", rgba, depth, m,
                      world_to_camera=np.linalg.inv(tt.camera_poses[k]))
        if keep:
            stills.append(np.array(rgb))
    return pngs, stills


def key_pose_strip(motion: Motion, out_path: str | os.PathLike, *, poses: int = 4, size: Size = (128, 160),
                   cycle_s: float | None = None, azimuth_deg: float = 90.0,
                   meta: Mapping[str, Any] | None = None, skins: Sequence = ()) -> Path:
    """One PNG of `poses` key poses side by side, each seen from the same side (azimuth_deg; 90 = from
    +x) with the camera following the figure: phases 0, 1/n, ... of the first cycle (cycle_s seconds,
    1 / fundamental frequency), or of the whole motion when cycle_s is None; `skins` drawn instead of the
    capsules. A contact sheet cell."""
    span = motion.duration if not cycle_s else min(float(cycle_s), motion.duration)
    frames = np.minimum(np.round(np.arange(poses) / poses * span * motion.fps).astype(np.int64),
                        motion.num_frames - 1)
    with Turntable(motion, size=size, frames=frames, start_deg=azimuth_deg, orbit=False, skins=skins) as tt:
        strip = np.concatenate([tt.render(k)[0] for k in range(tt.steps)], axis=1)
    m = {**(meta or {}), "frames": [int(f) for f in frames], "azimuth_deg": azimuth_deg}
    return write_png(out_path, strip, m)
