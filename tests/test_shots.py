"""Shots from a real library (built on a real Dask LocalCluster from the Bandai walks): every agent of
a 600-frame shot poses, through UsdSkel in usd-core alone, exactly one of its variant's own frames at
its phase, walks with the travel on its transform at its variant's speed along its heading or its
path, without a jump at a loop seam; variants are seamless loops with in-place forms, the roots
author their time ranges; the same seed writes the same bytes; bad input writes nothing."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from impress.batch.graph import dask_client
from impress.batch.library import build_library
from impress.rotations import qangle
from impress.sample_data import PACKAGE_DATA
from impress.usd import shots, skel
from impress.usd.loops import read_loop
from pxr import Sdf, Usd, UsdGeom, UsdSkel

BVH = PACKAGE_DATA / "bvh" / "bandai"
SPEC = f"""
name = "walker"
standard = "{BVH / 'dataset-1_walk_normal_001.bvh'}"
weights = [0.5]
[impressions]
sad = "{BVH / 'dataset-1_walk_sad_001.bvh'}"
"""
FRAMES = (1, 600)


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    base = tmp_path_factory.mktemp("shotlib")
    spec = base / "spec.toml"
    spec.write_text(SPEC)
    with dask_client(None, 2) as client:
        build_library(spec, base / "walker", client=client, render=False, progress=False)
    return base / "walker"


@pytest.fixture(scope="module")
def shot(library, tmp_path_factory):
    out = tmp_path_factory.mktemp("shot") / "crowd.usda"
    layout = out.with_name("layout.toml")
    layout.write_text(textwrap.dedent("""
        [[group]]
        name = "walkers"
        count = 4
        variants = { standard = 1, sad_p050 = 1 }
        heading = 30
        [[agent]]
        name = "turner"
        variant = "sad_p050"
        offset = 7
        path = [[0, 10], [3, 12], [3, 20], [-4, 22]]
    """))
    path, agents = shots.make_shot(library, out, agents=5, frames=f"{FRAMES[0]}:{FRAMES[1]}", seed=11, layout=layout)
    return path, agents


def inplace_motion(library: Path, variant: str):
    layer = library / "variants" / f"{variant}.inplace.usdc"
    facts = read_loop(layer)
    stage = Usd.Stage.Open(str(layer))
    stage.GetSessionLayer().endTimeCode = facts["frames"]  # its range is the loop; one sample more closes it
    return skel.read_capture_layer(stage), facts


def usd_pose(path: Path, frames: np.ndarray):
    """{agent: (local [F, J, 4, 4], world joint positions [F, J, 3])} by UsdSkel, in a fresh stage."""
    stage = Usd.Stage.Open(str(path))
    cache = UsdSkel.Cache()
    out = {}
    for prim in stage.GetPrimAtPath("/shot").GetChildren():
        root = UsdSkel.Root(prim)
        cache.Populate(root, Usd.PrimDefaultPredicate)
        query = cache.GetSkelQuery(UsdSkel.Skeleton(prim.GetChild("Skeleton")))
        locs, worlds = [], []
        for t in frames:
            tc = Usd.TimeCode(float(t))
            locs.append(np.array(query.ComputeJointLocalTransforms(tc)))
            xf = np.array(UsdGeom.Xformable(query.GetPrim()).ComputeLocalToWorldTransform(tc))
            sk = np.array(query.ComputeJointSkelTransforms(tc))
            worlds.append((sk @ xf)[:, 3, :3])  # row vectors, as USD
        out[prim.GetName()] = (np.stack(locs), np.stack(worlds))
    return out


def local_matrices(motion) -> np.ndarray:
    """[F, J, 4, 4] local transforms (USD row-vector layout) of a Motion."""
    from impress.rotations import matrix_from_quat

    m = np.zeros((*motion.rotations.shape[:2], 4, 4))
    m[..., :3, :3] = np.swapaxes(matrix_from_quat(motion.rotations), -1, -2)
    m[..., 3, :3] = motion.translations
    m[..., 3, 3] = 1.0
    return m


def test_variants_are_loops_with_in_place_forms_and_ranges(library):
    doc = json.loads((library / "library.json").read_text())
    root = Sdf.Layer.FindOrOpen(str(library / "walker.usda"))
    std = Sdf.Layer.FindOrOpen(str(library / "variants" / "standard.usdc"))
    assert (root.startTimeCode, root.endTimeCode) == (std.startTimeCode, std.endTimeCode) == (0, std.endTimeCode)
    assert std.endTimeCode > 0
    for v in doc["variants"]:
        layer = Sdf.Layer.FindOrOpen(str(library / v["layer"]))
        assert (layer.startTimeCode, layer.endTimeCode) == (0, v["frames"] - 1)
        travelling = skel.read_capture_layer(library / v["layer"])
        moved, facts = inplace_motion(library, v["name"])
        n = facts["frames"]
        assert n == v["frames"] and moved.num_frames == n + 1  # the closing sample
        assert facts["velocity"] == pytest.approx(v["velocity_mps"])
        # seamless: the loop's last frame goes on into its first as its frames go on into each other
        steps = qangle(moved.rotations[1:], moved.rotations[:-1]).max(axis=1)  # radians, q and -q alike
        assert steps[-1] <= 1.5 * np.median(steps)
        np.testing.assert_allclose(moved.rotations[-1], moved.rotations[0], atol=1e-6)
        # in place: the root's travel is out; the other joints are the variant's own
        j = moved.skeleton.index(facts["root"])
        travel = travelling.translations[:n, j] - moved.translations[:n, j]
        np.testing.assert_allclose(travel[:, 1], 0, atol=1e-5)
        np.testing.assert_allclose(np.diff(travel[:, [0, 2]], axis=0),
                                   np.broadcast_to(np.array(facts["velocity"])[[0, 2]] / facts["fps"], (n - 1, 2)),
                                   atol=1e-5)
        np.testing.assert_allclose(moved.rotations[:n], travelling.rotations, atol=1e-6)
    # the standard is a loop too: at w = 0 through the same synthesis, tempo and all
    assert doc["variants"][0]["kind"] == "standard" and doc["variants"][0]["frames"] < 200


def test_every_agent_poses_its_variant_at_its_phase_with_the_travel(library, shot):
    path, agents = shot
    frames = np.arange(FRAMES[0], FRAMES[1] + 1)
    posed = usd_pose(path, frames)
    assert sorted(posed) == sorted(a.name for a in agents) and len(agents) == 5
    for agent in agents:
        motion, facts = inplace_motion(library, agent.variant)
        n, fps = facts["frames"], facts["fps"]
        phase = (frames - FRAMES[0] + agent.offset) % n
        local, world = posed[agent.name]
        want = local_matrices(motion)[phase]
        j = motion.skeleton.index(facts["root"])
        others = [k for k in range(motion.skeleton.num_joints) if k != j]
        np.testing.assert_allclose(local[:, others], want[:, others], atol=1e-5, err_msg=agent.name)
        np.testing.assert_allclose(local[:, j, :3, :3], want[:, j, :3, :3], atol=1e-5, err_msg=agent.name)
        # world positions: the in-place pose at the phase, turned to the heading, plus the travel
        speed = math.hypot(facts["velocity"][0], facts["velocity"][2])
        pts = shots.polyline(agent)
        seg = np.diff(pts, axis=0)
        lengths = np.linalg.norm(seg, axis=1)
        arc = np.concatenate([[0], np.cumsum(lengths)])
        s = (frames - FRAMES[0]) * speed / fps
        k = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(seg) - 1)
        ground = pts[k] + seg[k] / lengths[k, None] * (s - arc[k])[:, None]
        heading = np.arctan2(seg[k, 0], seg[k, 1]) - math.atan2(facts["velocity"][0], facts["velocity"][2])
        c, si = np.cos(heading), np.sin(heading)
        pose = motion.world_positions()[phase]  # [F, J, 3] skeleton space
        turned = np.stack([c[:, None] * pose[..., 0] + si[:, None] * pose[..., 2], pose[..., 1],
                           -si[:, None] * pose[..., 0] + c[:, None] * pose[..., 2]], axis=-1)
        expect = turned + np.stack([ground[:, 0], np.zeros(len(frames)), ground[:, 1]], axis=-1)[:, None]
        # away from the turns of a path (where the heading turns over one frame) the positions are exact
        corners = arc[1:-1] * fps / speed + FRAMES[0]
        away = np.all(np.abs(frames[:, None] - corners[None, :]) > 1, axis=1)
        np.testing.assert_allclose(world[away], expect[away], atol=1e-4, err_msg=agent.name)
        # no jump at a seam: frame-to-frame joint motion at a seam is like anywhere else
        step = np.linalg.norm(np.diff(world, axis=0), axis=-1).max(axis=1)
        seams = np.flatnonzero(phase[1:] == 0)
        assert len(seams) >= 4
        assert step[seams].max() <= 1.5 * np.percentile(step, 99), agent.name


def test_agents_travel_at_their_variants_speed_along_their_paths(library, shot):
    path, agents = shot
    stage = Usd.Stage.Open(str(path))
    cache = UsdGeom.XformCache()
    for agent in agents:
        facts = read_loop(library / "variants" / f"{agent.variant}.inplace.usdc")
        speed = math.hypot(facts["velocity"][0], facts["velocity"][2])
        prim = stage.GetPrimAtPath(f"/shot/{agent.name}")
        pos = []
        for t in range(FRAMES[0], FRAMES[1] + 1):
            cache.SetTime(Usd.TimeCode(t))
            pos.append(np.array(cache.GetLocalToWorldTransform(prim))[3, [0, 2]])
        pos = np.array(pos)
        walked = np.linalg.norm(np.diff(pos, axis=0), axis=1).sum()
        assert walked / ((FRAMES[1] - FRAMES[0]) / facts["fps"]) == pytest.approx(speed, rel=0.02)
        # and on their paths: every position lies on the polyline
        pts = shots.polyline(agent)
        a, b = pts[:-1], pts[1:]
        d = b - a
        tt = np.clip(np.einsum("fkd,kd->fk", pos[:, None] - a, d) / np.einsum("kd,kd->k", d, d), 0, None)
        tt[:, :-1] = np.minimum(tt[:, :-1], 1)  # past the last point: on along the last segment
        dist = np.linalg.norm(pos[:, None] - (a + tt[..., None] * d), axis=-1).min(axis=1)
        assert dist.max() < 1e-6, agent.name
    turner = next(a for a in agents if a.name == "turner")
    assert turner.offset == 7 and turner.variant == "sad_p050" and len(turner.path) == 4


def test_the_shot_plays_in_usd_core_alone(shot):
    """A fresh interpreter with impress unimportable poses every agent through UsdSkel."""
    path, agents = shot
    code = textwrap.dedent(f"""
        import sys
        sys.modules["impress"] = None  # no impress: any import of it fails
        from pxr import Usd, UsdSkel
        stage = Usd.Stage.Open({str(path)!r})
        cache = UsdSkel.Cache()
        moved = 0
        for prim in stage.GetPrimAtPath("/shot").GetChildren():
            root = UsdSkel.Root(prim)
            cache.Populate(root, Usd.PrimDefaultPredicate)
            q = cache.GetSkelQuery(UsdSkel.Skeleton(prim.GetChild("Skeleton")))
            a, b = q.ComputeJointLocalTransforms(100), q.ComputeJointLocalTransforms(101)
            moved += a != b and len(a) == 22
        print(moved)
    """)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == str(len(agents))


def test_agents_feet_plant_with_their_loop(library, shot):
    """The variant's foot contacts (ContactsAPI contacts:planted) loop with the pose: each agent's plants
    at a shot frame are its in-place layer's at its phase, seams included."""
    path, agents = shot
    stage = Usd.Stage.Open(str(path))
    checked = 0
    for agent in agents:
        layer = Usd.Stage.Open(str(library / "variants" / f"{agent.variant}.inplace.usdc"))
        own = layer.GetPrimAtPath("/walker/Skeleton/Animation").GetAttribute("contacts:planted")
        n = read_loop(library / "variants" / f"{agent.variant}.inplace.usdc")["frames"]
        assert own.GetNumTimeSamples() == n + 1
        planted = stage.GetPrimAtPath(f"/shot/{agent.name}/Skeleton/Animation").GetAttribute("contacts:planted")
        for t in range(FRAMES[0], FRAMES[0] + 2 * n + 3):
            phase = (t - FRAMES[0] + agent.offset) % n
            assert list(planted.Get(t)) == list(own.Get(phase)), (agent.name, t)
            checked += 1
    assert checked > 5 * 200


def test_agents_pose_without_the_library_payloads(shot):
    """Opened with LoadNone (no variant payload: the trap of value clips), every agent still poses its
    cycle: joints and scales come from the shot, the samples from the clips."""
    path, agents = shot
    loaded = usd_pose(path, np.arange(95, 105))
    stage = Usd.Stage.Open(str(path), Usd.Stage.LoadNone)
    cache = UsdSkel.Cache()
    for agent in agents:
        prim = stage.GetPrimAtPath(f"/shot/{agent.name}")
        cache.Populate(UsdSkel.Root(prim), Usd.PrimDefaultPredicate)
        query = cache.GetSkelQuery(UsdSkel.Skeleton(prim.GetChild("Skeleton")))
        local = np.stack([np.array(query.ComputeJointLocalTransforms(Usd.TimeCode(t))) for t in range(95, 105)])
        np.testing.assert_allclose(local, loaded[agent.name][0], atol=1e-6)


def test_same_seed_same_bytes_and_a_grid_without_layout(library, tmp_path, run_cli):
    outs = []
    for i, seed in enumerate((5, 5, 6)):
        out = tmp_path / f"s{i}" / "shot.usda"
        out.parent.mkdir()
        rc, stdout, err = run_cli("shot", library, "-o", out, "--agents", 9, "--frames", "1001:1240", "--seed", seed)
        assert rc == 0, err
        outs.append(out.read_bytes())
    assert outs[0] == outs[1] and outs[0] != outs[2]
    stage = Usd.Stage.Open(str(tmp_path / "s0" / "shot.usda"))
    agents = stage.GetPrimAtPath("/shot").GetChildren()
    assert len(agents) == 9 and all(p.IsA(UsdSkel.Root) for p in agents)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1001, 1240)
    assert stage.GetDefaultPrim().GetPath() == "/shot"
    xz = np.array([np.array(UsdGeom.Xformable(p).ComputeLocalToWorldTransform(1001))[3, [0, 2]] for p in agents])
    gaps = np.linalg.norm(xz[:, None] - xz[None], axis=-1) + np.eye(9) * 99
    assert gaps.min() == pytest.approx(2.0)  # a 3 x 3 grid, 2 m apart


def test_bad_input_is_one_line_and_writes_nothing(library, tmp_path, run_cli):
    def refused(*args, layout=None):
        out = tmp_path / "bad" / "shot.usda"
        out.parent.mkdir(exist_ok=True)
        extra = []
        if layout is not None:
            (tmp_path / "layout.toml").write_text(textwrap.dedent(layout))
            extra = ["--layout", tmp_path / "layout.toml"]
        rc, _, err = run_cli("shot", *args, "-o", out, *extra)
        assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err, err
        assert not list(out.parent.iterdir())
        return err

    nolib = tmp_path / "nolib"
    nolib.mkdir()
    assert "library.json" in refused(nolib, "--agents", 2, "--frames", "1:10")
    (tmp_path / "noroot").mkdir()
    (tmp_path / "noroot" / "library.json").write_text((library / "library.json").read_text())
    assert "asset root" in refused(tmp_path / "noroot", "--agents", 2, "--frames", "1:10")
    assert "empty frame range" in refused(library, "--agents", 2, "--frames", "10:1")
    assert "START:END" in refused(library, "--agents", 2, "--frames", "ten")
    rc, _, err = run_cli("shot", library, "-o", tmp_path / "bad" / "shot.txt", "--agents", 2, "--frames", "1:10")
    assert rc == 2 and ".usda" in err and not list((tmp_path / "bad").iterdir())
    err = refused(library, "--frames", "1:10", layout='[[group]]\ncount = 2\nvariant = "cheerful"\n')
    assert "unknown variant 'cheerful'" in err and "group[0].variants" in err
    err = refused(library, "--agents", 3, "--frames", "1:10", layout="[[group]]\ncount = 5\n")
    assert "3 agents do not fit the layout" in err
    err = refused(library, "--agents", 9, "--frames", "1:10", layout="[[group]]\ncount = 5\n")
    assert "places 5 agents, not 9" in err
    err = refused(library, "--frames", "1:10", layout="[[group]]\ncount = 2\npath = [[0, 0]]\n")
    assert "group[0].path" in err


def test_render_draws_every_agent_at_the_shots_rate(library, shot, tmp_path, run_cli):
    from impress.render.crowd import crowd_camera
    from impress.render.images import gif_frame_count, read_image

    path, agents = shot
    w, h = 320, 200
    rc, out, err = run_cli("render", path, "-o", tmp_path / "one", "--frame", 300, "--size", f"{w}x{h}")
    assert rc == 0, err
    rgb, meta = read_image(tmp_path / "one" / "frame_0000.png")
    assert meta["agents"] == len(agents) and meta["shot_start"] == 300
    warm = (rgb[..., 0] - rgb[..., 2]) > 0.05  # the capsules' colour, not the grey floor or the sky
    # every agent's joints, where the camera sees them: inside the image, on capsule-coloured pixels
    crowd, facts = shots.crowd_motion(path, [300])
    pos = crowd.world_positions()[0]
    cam = np.linalg.inv(crowd_camera(pos, np.radians(35.0), w / h))
    p = pos @ cam[:3, :3].T + cam[:3, 3]
    f = 1 / np.tan(np.radians(35.0) / 2)
    px = np.c_[(f * p[:, 0] / -p[:, 2] / (w / h) + 1) * w / 2, (1 - f * p[:, 1] / -p[:, 2]) * h / 2]
    assert np.all((px > 0) & (px < [w, h]))
    owner = np.array([n.split("/")[0] for n in crowd.skeleton.names])
    for agent in agents:
        cols, rows = px[owner == agent.name].astype(int).T
        drawn = np.zeros(len(cols), bool)  # a capsule pixel within a pixel of the joint
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                drawn |= warm[np.clip(rows + dy, 0, h - 1), np.clip(cols + dx, 0, w - 1)]
        assert drawn.mean() > 0.8, agent.name
    short = tmp_path / "short.usda"
    shots.make_shot(library, short, agents=3, frames="1:12", seed=1)
    rc, out, err = run_cli("render", short, "-o", tmp_path / "all", "--size", "64x48")
    assert rc == 0, err
    assert len(list((tmp_path / "all").glob("frame_*.png"))) == 12
    gif = tmp_path / "all" / "shot.gif"
    assert gif_frame_count(gif) == 12
    data = gif.read_bytes()
    at = data.find(b"\x21\xf9\x04")  # the first frame's graphic control extension: its delay, 1/100 s
    assert int.from_bytes(data[at + 4:at + 6], "little") in (3, 4)  # 30 fps, as the shot


def test_a_shot_writes_over_nothing_of_the_users(library, tmp_path, run_cli):
    """The output rules (impress.outputs): never onto the library it reads, a user's file where the clip
    manifest goes is refused and kept, and a shot of the same name replaces only its own manifest."""
    root = json.loads((library / "library.json").read_text())["root"]
    before = (library / root).read_bytes()
    rc, _, err = run_cli("shot", library, "-o", library / root, "--agents", 2, "--frames", "1:10")
    assert rc == 2 and "input" in err and err.count("\n") == 1 and (library / root).read_bytes() == before
    out = tmp_path / "crowd.usda"
    (tmp_path / "crowd.manifest.usda").write_text("#usda 1.0\n(\n    doc = \"the user's\"\n)\n")
    rc, _, err = run_cli("shot", library, "-o", out, "--agents", 2, "--frames", "1:10")
    assert rc == 2 and "clip manifest" in err and not out.exists()
    assert "the user's" in (tmp_path / "crowd.manifest.usda").read_text()
    (tmp_path / "crowd.manifest.usda").unlink()
    for _ in range(2):  # the second run replaces the first's shot and manifest
        rc, _, err = run_cli("shot", library, "-o", out, "--agents", 2, "--frames", "1:10")
        assert rc == 0, err
    rc, out_text, _ = run_cli("shot", "--help")
    assert "SHOT.manifest.usda beside it" in out_text
