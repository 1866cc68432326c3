"""Characters: retargeting a long take, importing CesiumMan as a whole process, a skinned turntable frame.

    .venv/bin/python tools/bench/character.py [--frames 30000] [--rounds 5] [--size 512] [--steps 24]

* retarget: CMU subject 131 (994 frames at 120 fps) tiled to --frames, retargeted onto the Bandai rig
  (a BVH skeleton with a performance: reference poses among its frames) and onto CesiumMan (a character,
  its rest pose): plan (joint map, reference poses, alignment) and the per-frame pass apart, medians of
  --rounds; the same pass over a single-frame loop's worth of frames shows what vectorising buys.
* import: `impress character import CesiumMan.gltf -o X.usda` as a whole process (python start, imports,
  read, write, textures, the walk's layer), median wall and CPU seconds of --rounds, with byte-code
  cached as an installed wheel has it; beside it, a process that only loads the same file with
  pygltflib (the reader DESIGN names), one that only imports numpy and USD (the floor of any USD
  command), and `impress --version`.
* render: turntable frames of the same walk on CesiumMan at --size, skinned and textured, against the
  capsule figure of the same motion, interleaved round by round in one process (ms per frame, render
  only: pose, aim, draw, read back). The GL renderer string says llvmpipe or a GPU.

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "pipeline"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import timed  # noqa: E402


def bench_retarget(frames: int, rounds: int) -> dict:
    import numpy as np
    from impress import sample_data
    from impress.characters.from_gltf import read_character
    from impress.characters.matching import match_joints
    from impress.characters.model import rest_pose
    from impress.characters.retarget import plan, retarget
    from impress.formats.bvh import read_bvh
    from impress.motion import Motion

    cmu = read_bvh(sample_data.bvh_file("cmu/131_01.bvh"), units="0.056444")
    reps = -(-frames // cmu.num_frames)
    take = Motion(cmu.skeleton, cmu.fps, np.tile(cmu.translations, (reps, 1, 1))[:frames],
                  np.tile(cmu.rotations, (reps, 1, 1))[:frames])
    bandai = read_bvh(sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh"))
    cesium = read_character(sample_data.character_file())
    out = {"frames": frames, "source_joints": cmu.skeleton.num_joints}
    for label, rest, target_motion in (("bandai", rest_pose(bandai.skeleton), bandai),
                                       ("cesium", cesium.rest_motion(), None)):
        natural = target_motion if target_motion is not None else rest
        mapping = match_joints(rest.skeleton, take.skeleton, natural.world_positions()[0], take.world_positions()[0])
        t_plan, pl = timed(lambda: plan(take, rest, mapping, target_motion=target_motion), rounds)  # noqa: B023
        t_pass, moved = timed(lambda: retarget(take, rest, mapping, prepared=pl), rounds)  # noqa: B023
        one = take[:1]
        t_one, _ = timed(lambda: retarget(one, rest, mapping, prepared=pl), max(rounds, 20))  # noqa: B023
        # (what calling it frame by frame would cost: one call's fixed cost times the frames)
        out[label] = {"target_joints": rest.skeleton.num_joints, "mapped": len(mapping),
                      "plan_s": round(t_plan, 4), "retarget_s": round(t_pass, 4),
                      "total_s": round(t_plan + t_pass, 4), "frames_per_s": round(frames / t_pass),
                      "one_frame_ms": round(1e3 * t_one, 3),
                      "per_frame_loop_estimate_s": round(t_one * frames, 2),
                      "output_frames": moved.num_frames}
    return out


def _process(args: list[str], rounds: int, cwd: Path) -> dict:
    """Median wall and CPU (user + system, of the child) seconds of a whole process: on a shared
    machine the CPU time is the steadier figure (waiting for a core is not in it)."""
    import resource

    wall, cpu = [], []
    for _ in range(rounds):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        subprocess.run(args, cwd=cwd, check=True, capture_output=True)
        wall.append(time.perf_counter() - t)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return {"wall_s": round(statistics.median(wall), 3), "cpu_s": round(statistics.median(cpu), 3)}


def bench_import(rounds: int) -> dict:
    from impress import sample_data

    gltf = sample_data.character_file()
    exe = Path(sys.executable).parent / "impress"
    with tempfile.TemporaryDirectory(prefix="bench-character-") as tmp:
        tmp = Path(tmp)
        subprocess.run([str(exe), "--version"], check=True, capture_output=True)  # byte-code cached
        subprocess.run([str(exe), "character", "import", str(gltf), "-o", "warm.usda"], cwd=tmp, check=True,
                       capture_output=True)
        version = _process([str(exe), "--version"], rounds, tmp)
        whole = _process([str(exe), "character", "import", str(gltf), "-o", "CesiumMan.usda"], rounds, tmp)
        pygltflib = _process([sys.executable, "-c", f"import pygltflib; pygltflib.GLTF2().load({str(gltf)!r})"],
                             rounds, tmp)
        numpy_usd = _process([sys.executable, "-c", "import numpy; from pxr import Usd, UsdSkel, UsdShade"], rounds,
                             tmp)
    return {"impress_character_import": whole, "impress_version": version, "numpy_and_usd_import_only": numpy_usd,
            "pygltflib_load_only": pygltflib}


def bench_render(size: int, steps: int, rounds: int) -> dict:
    from impress import sample_data
    from impress.render import gl
    from impress.render.source import load_render_scene
    from impress.render.turntable import Turntable
    from impress.usd.retargets import retarget_files

    with tempfile.TemporaryDirectory(prefix="bench-character-") as tmp:
        tmp = Path(tmp)
        from impress.usd.character import import_character

        import_character(sample_data.character_file(), tmp / "CesiumMan.usda", animations=False)
        retarget_files(sample_data.bvh_file("bandai/dataset-1_walk_normal_001.bvh"), tmp / "CesiumMan.usda",
                       tmp / "walk.usdc")
        motion, _, skins = load_render_scene(tmp / "walk.usdc")
        renderer = gl.offscreen_renderer(size, size)
        info = gl.renderer_info(renderer)
        t0 = time.perf_counter()
        skinned = Turntable(motion, size=size, steps=steps, skins=skins, renderer=renderer)
        setup_skinned = time.perf_counter() - t0
        t0 = time.perf_counter()
        capsules = Turntable(motion, size=size, steps=steps, renderer=renderer)
        setup_capsules = time.perf_counter() - t0
        for tt in (skinned, capsules):  # warm-up: shaders, buffers, the texture
            tt.render(0)
        per = {"skinned": [], "capsules": []}
        for r in range(rounds):
            order = (("skinned", skinned), ("capsules", capsules)) if r % 2 == 0 else (
                ("capsules", capsules), ("skinned", skinned))
            for label, tt in order:
                t = time.perf_counter()
                for k in range(tt.steps):
                    tt.render(k)
                per[label].append((time.perf_counter() - t) / tt.steps)
        ms = {k: round(1e3 * statistics.median(v), 2) for k, v in per.items()}
        ratios = [s / c for s, c in zip(per["skinned"], per["capsules"], strict=True)]
    return {"size": size, "steps": steps, "renderer": info, "points": sum(len(s.points) for s in skins),
            "triangles": sum(len(s.faces) for s in skins), "ms_per_frame": ms,
            "skinned_over_capsules": round(statistics.median(ratios), 3),
            "setup_s": {"skinned": round(setup_skinned, 3), "capsules": round(setup_capsules, 3)}}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30000, help="frames of the tiled take (30000)")
    ap.add_argument("--rounds", type=int, default=5, help="repeats of each measurement (5)")
    ap.add_argument("--size", type=int, default=512, help="turntable image side (512)")
    ap.add_argument("--steps", type=int, default=24, help="turntable steps per round (24)")
    ap.add_argument("--skip", action="append", default=[], choices=("retarget", "import", "render"))
    a = ap.parse_args(argv)
    out = {}
    if "retarget" not in a.skip:
        out["retarget"] = bench_retarget(a.frames, a.rounds)
    if "import" not in a.skip:
        out["import"] = bench_import(a.rounds)
    if "render" not in a.skip:
        out["render"] = bench_render(a.size, a.steps, a.rounds)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
