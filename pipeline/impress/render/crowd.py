"""A shot's crowd on screen: every agent as instanced capsules, from one camera that frames them all.

impress.usd.shots.crowd_motion poses every agent with UsdSkel (as any USD application would play the
shot) into one world-space Motion; the turntable's scene draws it as two instanced draws whatever the
number of agents. The camera stands still, above and to the front-left of the crowd, far enough to
hold every joint of every rendered frame; the frames play at the shot's own rate (the GIF's too).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from impress.errors import InputError

AZIMUTH_DEG = 30.0  # from the crowd's front-left, as the turntable's first step
ELEVATION_DEG = 28.0


def crowd_camera(points: np.ndarray, yfov: float, aspect: float) -> np.ndarray:
    """A camera-to-world pose [4, 4] looking at the centre of `points` [N, 3] from AZIMUTH_DEG,
    ELEVATION_DEG, at a distance that holds their bounding sphere in both fields of view."""
    from impress.render.scene import look_at

    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    radius = float(np.linalg.norm(points - centre, axis=1).max()) or 1.0
    half = min(0.5 * yfov, np.arctan(np.tan(0.5 * yfov) * aspect))
    dist = 1.05 * radius / np.sin(half)
    az, el = np.radians(AZIMUTH_DEG), np.radians(ELEVATION_DEG)
    eye = centre + dist * np.array([np.sin(az) * np.cos(el), np.sin(el), np.cos(az) * np.cos(el)])
    return look_at(eye, centre)[0]


def render_shot(path: str | os.PathLike, out_dir: str | os.PathLike, *, size: int | tuple[int, int] | str = 512,
                frame: int | None = None, exr: bool = False, gif: bool = True) -> list[Path]:
    """`impress render SHOT.usda`: frame_NNNN.png (and .exr) of every frame of the shot (or shot frame
    `frame` alone), and shot.gif at the shot's frame rate. Returns the PNG paths."""
    from impress.render.turntable import parse_size, render_turntable
    from impress.usd.shots import crowd_motion

    w, h = parse_size(size)
    motion, facts = crowd_motion(path, None if frame is None else [frame])
    if motion.skeleton.num_joints == 0:
        raise InputError("the shot's agents have no joints to draw", path)
    pts = motion.world_positions().reshape(-1, 3)
    camera = crowd_camera(pts, np.radians(35.0), w / h)  # SkeletonScene's field of view
    out_dir = Path(out_dir)
    # an image's "frame" counts from the first rendered shot frame, shot_start
    meta = {"source": str(path), "agents": len(facts["agents"]), "shot_start": facts["frames"][0]}
    return render_turntable(motion, out_dir, size=(w, h), exr=exr, meta=meta, frames=range(motion.num_frames),
                            camera_poses=camera, path=False, gif=out_dir / "shot.gif" if gif else None,
                            gif_fps=facts["fps"])


__all__ = ["crowd_camera", "render_shot"]
