"""Turntable frames per second: the pipeline against bare pyrender on the same scene, in one process.

    .venv/bin/python tools/bench/render.py [--size 512] [--frames 48] [--rounds 5] [--bvh PATH]

The scene is the real Bandai walk's SkeletonScene (instanced capsules and spheres, ground grid, path,
three lights). Four loops over the same N camera poses, interleaved round by round so drift hits all
alike, after a warm-up that compiles the shaders:

* bare:          pyrender only: set the camera node's pose, OffscreenRenderer.render (figure held still)
* pipeline:      Turntable.render(k): poses the figure at its frame (instance buffer upload), aims
                 camera and lights, renders and reads back: what every turntable frame costs
* bare+png:      bare, then write each frame as PNG with OpenImageIO (same compression)
* pipeline+png:  render_turntable(..., steps=N): the whole thing, metadata and atomic PNG writes

Prints one JSON object: medians of frames/s and ms/frame per loop (wall and process CPU time, which
counts llvmpipe's raster threads), and the overhead = median over rounds of pipeline time / bare
time - 1 (each round's pair ran back to back, so load from other processes largely cancels), render
only and with PNG writing; and, steadiest on a shared machine, overhead_per_frame_interleaved: the
median over every frame of pipeline / bare, the two timed milliseconds apart, alternating order.
The GL renderer string says whether it ran on llvmpipe or a GPU.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "pipeline"))

from impress.render import gl  # noqa: E402  (before pyrender: EGL platform, np.infty)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512, help="square image side in pixels (512)")
    ap.add_argument("--frames", type=int, default=48, help="turntable steps per loop (48)")
    ap.add_argument("--rounds", type=int, default=5, help="rounds of the four loops (5)")
    ap.add_argument("--bvh", help="a BVH to render (default: the bundled Bandai normal walk)")
    ap.add_argument("--compression", type=int, default=3, help="PNG zlib level for both PNG loops (3)")
    a = ap.parse_args(argv)

    import numpy as np
    import pyrender
    from impress import sample_data
    from impress.formats.bvh import read_bvh
    from impress.render.images import write_png
    from impress.render.turntable import Turntable, render_turntable

    motion = read_bvh(a.bvh or sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh"))
    size, n = a.size, a.frames
    renderer = gl.offscreen_renderer(size, size)
    info = gl.renderer_info(renderer)
    held_frame = motion.num_frames // 2
    play = Turntable(motion, size=size, steps=n, renderer=renderer)
    held = Turntable(motion, size=size, steps=n, frame=held_frame, renderer=renderer)
    tmp = Path(tempfile.mkdtemp(prefix="bench-render-"))

    # Bare pyrender on the same scene: its own Scene object with the same meshes, lights and camera
    # poses; animation the way pyrender's public API allows (a new instanced Mesh per figure part per
    # frame, since a Primitive's poses are uploaded once).
    def bare_scene(tt):
        sc = pyrender.Scene(bg_color=tt.scene.scene.bg_color, ambient_light=tt.scene.scene.ambient_light)
        for node in tt.scene.scene.mesh_nodes:
            if node not in tt.scene.figure_nodes:
                sc.add(node.mesh)
        cam = sc.add(tt.scene.camera, pose=np.eye(4))
        lights = [(sc.add(node.light, pose=np.eye(4)), off) for node, off in tt.scene.lights]
        return sc, cam, lights

    def bare_figure(tt, sc):
        """The figure's parts (primitive, instance transforms of the frames tt shows, looked up by
        geo.slot(frame)) and its nodes in the bare scene, at tt's first frame."""
        geo = tt.scene.geo
        parts = [(tt.scene.bones.primitives[0], geo.bones), (tt.scene.joints.primitives[0], geo.joints)]
        return parts, [sc.add(pyrender.Mesh([_prim(p, f[geo.slot(tt.frames[0])])])) for p, f in parts]

    def bare_frame(tt, sc_cam_lights, parts, figure, k: int, swap: bool):
        """Frame k in the bare scene: the figure's meshes replaced when `swap`, camera and lights posed."""
        sc, cam, lights = sc_cam_lights
        if swap:
            for i, (p, f) in enumerate(parts):
                sc.remove_node(figure[i])
                figure[i] = sc.add(pyrender.Mesh([_prim(p, f[tt.scene.geo.slot(tt.frames[k])])]))
        sc.set_pose(cam, tt.camera_poses[k])
        for node, off in lights:
            sc.set_pose(node, tt.camera_poses[k] @ off)
        return renderer.render(sc)[0]

    def bare(tt, animate: bool, write: bool, sc_cam_lights) -> list:
        sc = sc_cam_lights[0]
        parts, figure = bare_figure(tt, sc)
        images = []
        for k in range(n):
            color = bare_frame(tt, sc_cam_lights, parts, figure, k, animate and k > 0)
            if write:
                write_png(tmp / f"bare_{k:04d}.png", color, compression=a.compression)
            if k < 2:
                images.append(color)
        for node in figure:
            sc.remove_node(node)
        return images

    def pipe(tt, write: bool) -> list:
        if write:
            render_turntable(motion, tmp / "tt", steps=n, size=size, compression=a.compression,
                             meta={"source": "bench"})
            return []
        return [tt.render(k)[0] if k < 2 else tt.render(k) and None for k in range(n)][:2]

    def interleaved(tt, animate: bool, sc_cam_lights) -> tuple[list[float], list[float], list[float], list[float]]:
        """Frame by frame, bare then pipeline (then the other way round on the next frame): each pair of
        timings is milliseconds apart, so load from other processes hits both alike."""
        sc = sc_cam_lights[0]
        parts, figure = bare_figure(tt, sc)
        wb, wp, cb, cp = [], [], [], []
        for k in range(n):
            def b(k=k):
                bare_frame(tt, sc_cam_lights, parts, figure, k, animate)

            def p(k=k):
                tt.render(k)

            for fn, wall_t, cpu_t in ((b, wb, cb), (p, wp, cp))[:: 1 if k % 2 == 0 else -1]:
                w0, c0 = time.perf_counter(), time.process_time()
                fn()
                wall_t.append(time.perf_counter() - w0)
                cpu_t.append(time.process_time() - c0)
        for node in figure:
            sc.remove_node(node)
        return wb, wp, cb, cp

    held_scene, play_scene = bare_scene(held), bare_scene(play)
    # warm-up (shader compilation, uploads, the shared renderer), and proof that both draw the same
    same = []
    for tt, sc in ((held, held_scene), (play, play_scene)):
        b = bare(tt, tt is play, False, sc)
        p = pipe(tt, False)
        same.append(max(float((np.abs(x.astype(int) - y).max(axis=-1) > 2).mean()) for x, y in zip(b, p, strict=True)))
    render_turntable(motion, tmp / "warm", steps=2, size=size)

    loops = {
        "bare_held": lambda: bare(held, False, False, held_scene), "pipeline_held": lambda: pipe(held, False),
        "bare_play": lambda: bare(play, True, False, play_scene), "pipeline_play": lambda: pipe(play, False),
        "bare_play+png": lambda: bare(play, True, True, play_scene), "render_turntable": lambda: pipe(play, True),
    }
    wall: dict[str, list[float]] = {k: [] for k in loops}
    cpu: dict[str, list[float]] = {k: [] for k in loops}
    frame_ratios: dict[str, dict[str, list[float]]] = {"held": {"wall": [], "cpu": []},
                                                       "play": {"wall": [], "cpu": []}}
    for _ in range(a.rounds):  # each round runs all loops back to back: pairs see the same machine load
        for name, fn in loops.items():
            w0, c0 = time.perf_counter(), time.process_time()
            fn()
            wall[name].append(time.perf_counter() - w0)
            cpu[name].append(time.process_time() - c0)
        for key, tt, sc in (("held", held, held_scene), ("play", play, play_scene)):
            wb, wp, cb, cp = interleaved(tt, key == "play", sc)
            frame_ratios[key]["wall"] += [x / y for x, y in zip(wp, wb, strict=True)]
            frame_ratios[key]["cpu"] += [x / y for x, y in zip(cp, cb, strict=True)]
    renderer.delete()
    shutil.rmtree(tmp, ignore_errors=True)

    def paired(x: str, base: str, t: dict[str, list[float]]) -> float:
        """Median over rounds of t[x] / t[base] - 1: the overhead, robust to load that drifts between rounds."""
        return round(statistics.median(p / b for p, b in zip(t[x], t[base], strict=True)) - 1.0, 4)

    pairs = {"held": ("pipeline_held", "bare_held"), "play": ("pipeline_play", "bare_play"),
             "with_png": ("render_turntable", "bare_play+png")}
    med = {k: statistics.median(v) for k, v in wall.items()}
    out = {
        "gl_renderer": info["renderer"], "gl_version": info["version"], "size": f"{size}x{size}", "frames": n,
        "rounds": a.rounds, "motion_frames": motion.num_frames, "joints": motion.skeleton.num_joints,
        "share_of_pixels_differing_by_more_than_2_levels": {"held": same[0], "play": same[1]},
        "fps_median": {k: round(n / v, 2) for k, v in med.items()},
        "ms_per_frame_median": {k: round(1000.0 * v / n, 2) for k, v in med.items()},
        "cpu_ms_per_frame_median": {k: round(1000.0 * statistics.median(v) / n, 2) for k, v in cpu.items()},
        "overhead_per_frame_interleaved": {k: {t: round(statistics.median(v[t]) - 1.0, 4) for t in v}
                                           for k, v in frame_ratios.items()},
        "overhead_wall": {k: paired(x, b, wall) for k, (x, b) in pairs.items()},
        "overhead_cpu": {k: paired(x, b, cpu) for k, (x, b) in pairs.items()},
        "fps_rounds": {k: [round(n / x, 2) for x in v] for k, v in wall.items()},
    }
    print(json.dumps(out, indent=2))
    return 0


def _prim(p, poses):
    """A new instanced Primitive with p's geometry and material at `poses` (pyrender's public API)."""
    import pyrender

    return pyrender.Primitive(positions=p.positions, normals=p.normals, indices=p.indices, material=p.material,
                              poses=poses)


if __name__ == "__main__":
    sys.exit(main())
