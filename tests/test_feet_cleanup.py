"""Footskate cleanup on the real Bandai walks, for every variant of the demo library (each impression at
each of its weights, and the mixes): the cleaned blends skate no more than the better of their inputs
(by both published measures) and their plants do not slide; the style is kept (hips' travel, the upper
body, the fundamental); the loop stays seamless; joint limits hold; and feet="keep" is the blend as the
spectral stage gives it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from impress.analysis import features_of
from impress.batch.spec import load_spec
from impress.formats.bvh import read_bvh
from impress.rotations import qangle
from impress.sample_data import PACKAGE_DATA
from impress.spectral import analyze, blend, synthesize
from impress.spectral.feet import contact_positions, find_feet, runs

DEMO = load_spec(PACKAGE_DATA / "library" / "walker.toml")
VARIANTS = [v for v in DEMO.variants if v.kind != "standard"]
UPPER = ("Spine", "Chest", "Neck", "Head", "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L", "Shoulder_R",
         "UpperArm_R", "LowerArm_R", "Hand_R")
LEGS = ("UpperLeg_L", "LowerLeg_L", "Foot_L", "UpperLeg_R", "LowerLeg_R", "Foot_R")


@pytest.fixture(scope="module")
def inputs():
    paths = {"standard": DEMO.standard, **DEMO.impressions}
    motions = {k: read_bvh(p) for k, p in paths.items()}
    return motions, {k: analyze(m) for k, m in motions.items()}, {k: features_of(m) for k, m in motions.items()}


@pytest.fixture(scope="module")
def blends(inputs):
    _, spectra, _ = inputs
    out = {}
    for v in VARIANTS:
        comps = [(spectra[i], w) for i, w in zip(v.impressions, v.weights, strict=True)]
        clean = synthesize(spectra["standard"], comps)
        keep = synthesize(spectra["standard"], comps, feet="keep")
        out[v.name] = (v, clean, keep, features_of(clean.motion, contacts=clean.contacts),
                       features_of(keep.motion, contacts=keep.contacts))
    return out


@pytest.mark.parametrize("name", [v.name for v in VARIANTS])
def test_cleaned_blends_skate_no_more_than_their_better_input(inputs, blends, name):
    _, _, captured = inputs
    v, clean, _, feats, before = blends[name]
    assert clean.info["feet"] == "clean" and clean.info["contacts"] == "blended"
    for measure in ("skate_gmd", "skate_humos"):
        best = min(captured[k][measure] for k in ("standard", *v.impressions))
        assert feats[measure] <= best, (measure, feats[measure], best)
    assert feats["plant_slide_max_cm"] < 1.0
    assert feats["floor_penetration_cm"] < 0.25  # the soft floor lets a foot in by 2 mm at most
    assert before["plant_slide_max_cm"] > 1.0  # what the blend does without the cleanup


def test_extrapolations_skated_before_and_do_not_now(blends):
    """The issue's figures: uncleaned blends skate most beyond the originals (w = 1.5)."""
    gmd = {n: (b[4]["skate_gmd"], b[3]["skate_gmd"]) for n, b in blends.items()}
    assert max(gmd[f"{i}_p150"][0] for i in ("happy", "tired", "angry")) > 0.5
    assert all(after < 0.1 for _, after in gmd.values()), gmd


def _hips_travel_per_second(m) -> float:
    hips = m.world_positions()[:, m.skeleton.index("Hips")]
    return float(np.linalg.norm(np.diff(hips, axis=0), axis=-1).sum() / m.duration)


def _bone_directions(m, names) -> np.ndarray:
    pos = m.world_positions()
    idx = [m.skeleton.index(n) for n in names]
    par = m.skeleton.parents[idx]
    d = pos[:, idx] - pos[:, par]
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


@pytest.mark.parametrize("name", [v.name for v in VARIANTS])
def test_cleanup_changes_the_style_little(blends, name):
    _, clean, keep, feats, before = blends[name]
    a, b = keep.motion, clean.motion
    assert _hips_travel_per_second(b) == pytest.approx(_hips_travel_per_second(a), rel=0.05)
    cos = np.clip((_bone_directions(a, UPPER) * _bone_directions(b, UPPER)).sum(-1), -1, 1)
    assert np.degrees(np.arccos(cos)).mean() < 2.0
    assert feats["fundamental_hz"] == pytest.approx(before["fundamental_hz"], rel=0.01)
    assert clean.info["frequency"] == keep.info["frequency"] and clean.info["frames"] == keep.info["frames"]


def _unrolled(m, travel: np.ndarray) -> np.ndarray:
    """World positions of the travelling body (joint_Root stays at the origin) with two frames of the
    next and previous loop around, shifted by the loop's travel."""
    p = m.world_positions()[:, 1:]
    t = np.array([travel[0], 0.0, travel[1]])
    return np.concatenate([p[-2:] - t, p, p[:2] + t])


@pytest.mark.parametrize("name", [v.name for v in VARIANTS])
def test_the_loop_stays_seamless_and_velocities_continuous(blends, name):
    _, clean, keep, _, _ = blends[name]
    assert clean.info["seamless"]
    travel = np.array(clean.info["loop_travel"])
    acc, seam = {}, {}
    for label, res in (("keep", keep), ("clean", clean)):
        e = _unrolled(res.motion, travel)
        step = np.linalg.norm(np.diff(e, axis=0), axis=-1)  # [L+3, J]: step 1 crosses the seam
        a = np.linalg.norm(e[2:] - 2 * e[1:-1] + e[:-2], axis=-1)  # a[0], a[1] involve the seam step
        # per joint: the seam's step and change of velocity against the largest within the loop
        seam[label] = (step[1] / step[2:-2].max(axis=0), a[:2].max(axis=0) / a[2:-2].max(axis=0))
        acc[label] = a.max()
    for clean_ratio, keep_ratio in zip(seam["clean"], seam["keep"], strict=True):
        # the seam is like any other frame: within a quarter of the loop's largest, as in the blend
        assert (clean_ratio <= np.maximum(1.25, keep_ratio + 0.05)).all(), (clean_ratio.max(), keep_ratio.max())
    # no pop anywhere: a jump in velocity would be a one-frame spike far above the motion's own
    assert acc["clean"] < 3.0 * acc["keep"], acc


@pytest.mark.parametrize("name", ["sad_p150", "happy_m050", "bittersweet"])
def test_held_feet_stay_put_and_come_to_rest(blends, name):
    _, clean, _, _, _ = blends[name]
    feet = find_feet(clean.motion.skeleton)
    pos = contact_positions(clean.motion, feet)
    planted = clean.contacts.planted
    n = len(planted)
    travel = np.array([clean.info["loop_travel"][0], 0.0, clean.info["loop_travel"][1]])
    ext = np.concatenate([pos - travel, pos, pos + travel])  # the loop and its neighbours, for plants over the seam
    for k in range(planted.shape[1]):
        for s, e in zip(*runs(planted[:, k], cyclic=True), strict=True):
            held = ext[n + np.arange(s, e), k]  # (a plant over the seam continues into the next loop)
            assert np.ptp(held, axis=0).max() < 1e-6  # held: the joint does not move at all
            assert held[:, 1].min() == pytest.approx(clean.contacts.ground[k], abs=1e-9)  # on the floor
            step = [np.linalg.norm(ext[n + i + 1, k] - ext[n + i, k]) for i in (s - 3, s - 2, s - 1, e - 1, e, e + 1)]
            assert step[2] <= 0.5 * max(step[:2]), step  # it arrives slowing down ...
            assert step[3] <= 0.5 * max(step[4:]), step  # ... and leaves speeding up


def test_joint_limits_hold_and_knees_bend_forwards(inputs):
    motions, spectra, _ = inputs
    normal, sad = motions["standard"], motions["sad"]
    # the blend itself overextends a knee at w = 1.5; the cleaned knee bends no further backwards
    res = synthesize(spectra["standard"], [(spectra["sad"], 1.5)])
    keep = synthesize(spectra["standard"], [(spectra["sad"], 1.5)], feet="keep")
    feet = find_feet(normal.skeleton)
    for m, label in ((keep.motion, "keep"), (res.motion, "clean")):
        pos = m.world_positions()
        rot, _ = m.world_transforms()
        for h, k, a in zip(feet.hip, feet.knee, feet.heel, strict=True):
            n = np.cross(pos[:, k] - pos[:, h], pos[:, a] - pos[:, k])
            hinge = np.einsum("fba,fb->fa", rot[:, h], n).sum(axis=0)  # the knee's axis seen from the thigh
            bend = np.einsum("fab,b,fa->f", rot[:, h], hinge / np.linalg.norm(hinge), n)
            backwards = np.degrees(np.arcsin(np.clip(-bend / (0.4 * 0.4), 0, 1)))
            if label == "keep":
                worst = backwards.max()
            else:
                assert backwards.max() <= max(worst, 0.5) + 1e-6, label
    # limits in the skeleton hold after the cleanup as after the blend
    limits = np.full((normal.skeleton.num_joints, 3, 2), np.nan)
    knees = [normal.skeleton.index(n) for n in ("LowerLeg_L", "LowerLeg_R")]
    limits[knees] = np.radians([-40.0, 40.0])
    skel = replace(normal.skeleton, limits=limits)
    limited = blend(replace(normal, skeleton=skel), [(replace(sad, skeleton=skel), 1.5)])
    assert limited.info["feet"] == "clean"
    from scipy.spatial.transform import Rotation

    rv = Rotation.from_quat(limited.motion.rotations[:, knees].reshape(-1, 4)).as_rotvec()
    assert np.abs(rv).max() <= np.radians(40.0) + 1e-6


def test_keep_is_the_blend_the_spectral_stage_gives(blends):
    """feet="keep" leaves every figure of the blend as it was before the feet stage existed (figures of
    commit cdb5ba8's synthesize, recorded here), and the cleanup changes only the legs and the root."""
    _, clean, keep, _, _ = blends["sad_p050"]
    q, t = keep.motion.rotations, keep.motion.translations
    assert q.shape == (118, 22, 4)
    assert float(np.abs(q).sum()) == pytest.approx(3431.190534249012, rel=1e-12)
    assert float(t.sum()) == pytest.approx(-8.543013338275728, rel=1e-10)
    assert float(np.abs(blends["happy_p150"][2].motion.rotations).sum()) == pytest.approx(2686.415818494701,
                                                                                          rel=1e-12)
    sk = keep.motion.skeleton
    legs = [sk.index(n) for n in LEGS]
    others = [j for j in range(sk.num_joints) if j not in legs]
    np.testing.assert_array_equal(clean.motion.rotations[:, others], q[:, others])
    root = sk.index("Hips")
    moved = clean.motion.translations - t
    assert np.abs(np.delete(moved, root, axis=1)).max() == 0.0
    assert np.abs(moved[:, root, [0, 2]]).max() == 0.0 and (moved[:, root, 1] <= 0).all()  # lowered only
    assert any(not np.allclose(qangle(clean.motion.rotations[:, j], q[:, j]), 0) for j in legs)
    same = {k: v for k, v in keep.info.items() if not k.startswith("feet") and k != "contacts"}
    assert {k: clean.info[k] for k in same} == same
    assert keep.info["feet"] == "keep" and "feet_cleanup" not in keep.info
    np.testing.assert_array_equal(keep.contacts.planted, clean.contacts.planted)  # the same plants either way


def test_feet_without_toes_are_held_by_their_heels(walks, spectra):
    """A skeleton whose feet end at the ankle (the solve stage's 15-joint model): plants of the heels
    alone, held as firmly."""
    keep = synthesize(spectra["normal"], [(spectra["sad"], 1.5)], feet="keep")
    heels = find_feet(walks["normal"].skeleton, {"L": ["Foot_L"], "R": ["Foot_R"]})
    from impress.spectral.feet import clean_feet, detect_contacts

    contacts = detect_contacts(keep.motion, heels, cyclic=True)
    cleaned, report = clean_feet(keep.motion, contacts, heels, spectra["normal"].root,
                                 loop_travel=np.array(keep.info["loop_travel"]))
    pos = contact_positions(cleaned, heels)
    assert report.plants >= 6 and report.unreachable_frames == 0
    # a foot held by its heel alone keeps the blend's own orientation in the world (its toes are not
    # turned with it): the foot joint's new local rotation is the blend's world one under the new shin
    before, _ = keep.motion.world_transforms()
    after, _ = cleaned.world_transforms()
    np.testing.assert_allclose(after[:, list(heels.heel)], before[:, list(heels.heel)], atol=1e-9)
    for k in range(2):
        for s, e in zip(*runs(contacts.planted[:, k]), strict=True):
            assert np.ptp(pos[s:e, k], axis=0).max() < 1e-6
