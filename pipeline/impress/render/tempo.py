"""Review renders at the motion's own time: which instants to render, from where, and how a preview
keeps them.

    timing = review_timing(150, 30.0, fundamental_hz=0.6)     # sad_p100: a loop of 3 cycles
    timing.frames, timing.fps, timing.cycles, timing.duration_s  ->  150, 30.0, 3, 5.0
    shown = sample_for_review(motion, timing)                  # the motion at the review frame times
    camera_azimuths("side", 150, heading)                     # [150] radians, all the same
    gif_delays_cs(150, 30.0, step=2)                           # [7, 6, 7, 7, 6, 7, ...]: 75 delays, 500 cs

Frame k of a review sequence is the motion at time k / fps and is shown for 1 / fps seconds, so N
frames play for exactly N / fps seconds: the motion's own time. The sequence covers a whole number
of the motion's cycles (its fundamental frequency, as the blend recorded it): all of a seamless
loop (a blend's variant), or the most whole cycles a take holds (the standard), so that it loops
from cycle boundary to cycle boundary. The review frame rate is the motion's own unless chosen.

The camera either orbits once over the sequence (the loop closes on itself) or stays fixed in front,
beside or at three-quarters of the figure, the sides taken from the way it travels; either can
follow the root or stay put.

Previews are GIFs, whose delays are whole hundredths of a second: 30 fps (33.3 ms) is not one of
them. Each preview frame's delay is the difference of the rounded times of its first frame and of
the next one's, so every frame appears within 5 ms of its true time and the whole loop lasts
round(100 N / fps) hundredths: N / fps to within 5 ms, never drifting. Previews keep every
`step`-th frame (at most 15 frames a second: small files, and no delay below the 2 hundredths
browsers honour; Chromium plays 1-hundredth delays at 10 per second).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from impress.errors import InputError
from impress.motion import Motion

CAMERAS = ("orbit", "front", "side", "three_quarter")
PREVIEW_FPS = 15.0  # at most this many preview frames a second
PREVIEW_SIDE = 128  # previews are the frames scaled down by a whole factor to at most this many pixels a side
_SIDE_DEG = {"front": 0.0, "three_quarter": 45.0, "side": 90.0, "orbit": 30.0}


@dataclass(frozen=True)
class Timing:
    """The frames of a review sequence. fps: review frame rate; frames: how many (they play for
    frames / fps seconds); times: [frames] motion time of each, s; cycles: whole cycles covered
    (None when the motion's fundamental is unknown: then the whole motion); loop: the motion is a
    seamless loop of whole cycles and the sequence covers all of it."""

    fps: float
    frames: int
    times: np.ndarray
    cycles: int | None
    loop: bool

    @property
    def duration_s(self) -> float:
        return self.frames / self.fps

    def facts(self) -> dict:
        """What a sequence's record says of its timing (library.json, image metadata, OTIO)."""
        return {"fps": self.fps, "frames": self.frames, "duration_s": round(self.duration_s, 6),
                "cycles": self.cycles, "loop": self.loop}


def review_timing(num_frames: int, motion_fps: float, fundamental_hz: float | None = None,
                  fps: float | None = None) -> Timing:
    """The review frames of a motion of num_frames at motion_fps whose fundamental frequency is
    fundamental_hz (None or NaN: unknown), rendered at `fps` (default motion_fps).

    A motion whose frames hold a whole number of cycles to within half a frame (a blend's seamless
    loop) is covered whole: its N frames last N / motion_fps, the loop's period. Otherwise the
    sequence covers the most whole cycles its frames span (the standard's take), or, when even one
    cycle is longer than the motion or the fundamental is unknown, the whole motion."""
    if num_frames < 1:
        raise InputError("the motion has no frames to render")
    fps = float(motion_fps if fps is None else fps)
    if not (math.isfinite(fps) and 0 < fps <= 1000):
        raise InputError(f"--fps {fps:g}: a review frame rate must be above 0 and at most 1000")
    hz = float(fundamental_hz) if fundamental_hz is not None else math.nan
    span = num_frames / motion_fps  # a loop's period, or a take's time with its last frame shown
    cycles: int | None = None
    loop = False
    if math.isfinite(hz) and hz > 0:
        held = num_frames * hz / motion_fps  # cycles in the frames, if they loop
        whole = round(held)
        if whole >= 1 and abs(held - whole) * motion_fps / hz <= 0.5:
            cycles, loop = int(whole), True
        else:
            k = math.floor((num_frames - 1) * hz / motion_fps + 1e-9)  # cycles the frames' times span
            if k >= 1:
                cycles, span = k, k / hz
    n = max(1, int(math.floor(span * fps + 0.5)))
    if loop and fps == motion_fps:
        n = num_frames
    times = np.arange(n) / fps
    return Timing(fps, n, times, cycles, loop)


def sample_for_review(motion: Motion, timing: Timing) -> Motion:
    """The motion at the timing's frame times, at its frame rate: the motion's own frames when they are
    those times, else interpolated (a seamless loop wraps from its last frame to its first)."""
    at = timing.times * motion.fps
    idx = np.rint(at).astype(np.int64)
    if np.allclose(at, idx, atol=1e-6) and idx.max() < motion.num_frames:
        if len(idx) == motion.num_frames and timing.fps == motion.fps:
            return motion
        return motion.with_arrays(motion.translations[idx], motion.rotations[idx], fps=timing.fps)
    src = motion
    if timing.loop and motion.num_frames >= 2:
        # one frame more: the loop's first pose again, the translations carried on as they were going
        t, q = motion.translations, motion.rotations
        src = motion.with_arrays(np.concatenate([t, 2 * t[-1:] - t[-2:-1]]), np.concatenate([q, q[:1]]))
    out = src.sample(timing.times)
    return out.with_arrays(out.translations, out.rotations, fps=timing.fps)


def travel_heading(root_xz: np.ndarray, scale: float = 1.0) -> float:
    """Azimuth (radians; 0 = toward +z, pi/2 = toward +x) of the way the figure travels, from its
    ground path [F,2] (x, z); 0 when it stays within a quarter of its height of where it started."""
    d = np.asarray(root_xz[-1], dtype=np.float64) - np.asarray(root_xz[0], dtype=np.float64)
    if float(np.hypot(*d)) < 0.25 * 1.7 * scale:
        return 0.0
    return float(math.atan2(d[0], d[1]))


def camera_azimuths(camera: str, n: int, heading: float = 0.0) -> np.ndarray:
    """[n] camera azimuths (radians, as Turntable's) for `camera`: 'orbit' turns once around the figure
    over the n frames, starting 30 degrees off its heading; 'front', 'three_quarter' and 'side' stay
    0, 45 and 90 degrees off it (the camera on the side the figure travels toward sees its front)."""
    camera = check_camera(camera)
    start = heading + math.radians(_SIDE_DEG[camera])
    turn = 2.0 * np.pi * np.arange(n) / n if camera == "orbit" else np.zeros(n)
    return start + turn


def check_camera(camera: str) -> str:
    """'three-quarter' -> 'three_quarter'; InputError naming the choices for anything else."""
    name = str(camera).strip().lower().replace("-", "_")
    if name not in CAMERAS:
        raise InputError(f"camera {camera!r}: choose one of {', '.join(c.replace('_', '-') for c in CAMERAS)}")
    return name


def preview_step(fps: float) -> int:
    """Keep every step-th frame in a preview: at most PREVIEW_FPS frames a second."""
    return max(1, math.ceil(fps / PREVIEW_FPS - 1e-9))


def gif_delays_cs(frames: int, fps: float, step: int = 1) -> list[int]:
    """Delays in hundredths of a second of the preview frames 0, step, 2 step, ... of `frames` frames at
    `fps`: each the difference of the rounded times of its frame and of the next preview frame (the
    last: of the end of the sequence), so they add up to round(100 frames / fps)."""
    starts = np.arange(0, frames, step)
    ends = np.minimum(starts + step, frames)
    cs = lambda k: np.floor(100.0 * k / fps + 0.5).astype(np.int64)  # noqa: E731
    return [int(d) for d in cs(ends) - cs(starts)]


def preview_frames(stills: list[np.ndarray], step: int, side: int = PREVIEW_SIDE) -> list[np.ndarray]:
    """Every step-th still, scaled down by the whole factor that brings its longer side to at most `side`
    pixels (a box filter: the mean of each factor x factor block)."""
    kept = stills[::step]
    h, w = kept[0].shape[:2]
    f = max(1, math.ceil(max(h, w) / side))
    if f == 1:
        return [np.asarray(s[..., :3]) for s in kept]
    hh, ww = h // f, w // f
    out = []
    for s in kept:
        block = np.asarray(s[: hh * f, : ww * f, :3], dtype=np.float32).reshape(hh, f, ww, f, 3)
        out.append(np.rint(block.mean(axis=(1, 3))).astype(np.uint8))
    return out
