"""Blends of real Bandai walks (normal vs sad, happy, angry, tired): the paper's Figure 6 check
(weights 0 and 1 give the inputs back: the spectral stage alone, feet="keep"), seamless loops, plausible
bodies, and clear refusals."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from impress.errors import InputError
from impress.formats.bvh import read_bvh
from impress.rotations import qconj, qlog, qmul
from impress.spectral import analyze, blend, synthesize
from scipy.spatial.transform import Rotation

STYLES = ("sad", "happy", "angry", "tired")
FEET = ("Foot_L", "Foot_R", "Toes_L", "Toes_R")


def _angle_rms(a: np.ndarray, b: np.ndarray) -> float:
    """RMS over frames and joints of the angle between two sets of local rotations, degrees."""
    d = Rotation.from_quat(a.reshape(-1, 4)).inv() * Rotation.from_quat(b.reshape(-1, 4))
    return float(np.degrees(np.sqrt(np.mean(d.magnitude() ** 2))))


def test_periods_of_the_walks(spectra):
    periods = {s: 1 / sp.frequency for s, sp in spectra.items()}
    assert periods["normal"] == pytest.approx(1.07, abs=0.02)
    assert periods["sad"] == pytest.approx(1.67, abs=0.02)
    for s, sp in spectra.items():
        a, b = sp.frame_range
        assert sp.cycles == 3 and b - a == pytest.approx(3 / sp.frequency * 30, abs=1.01), s
        assert sp.selection.score > 0.8 and sp.selection.periodicity_deg < 5, s
        assert sp.skeleton.names[sp.root] == "Hips"  # joint_Root sits still: Hips carries the travel


@pytest.mark.parametrize("style", STYLES)
def test_weights_zero_and_one_give_the_inputs_back(walks, spectra, style):
    std, cmp = spectra["normal"], spectra[style]
    for w, name in ((0.0, "normal"), (1.0, style)):
        a, b = spectra[name].frame_range
        res = synthesize(std, [(cmp, w)], frames=b - a, loop=False, feet="keep")
        orig = walks[name][a:b]
        assert _angle_rms(res.motion.rotations, orig.rotations) < 0.05, (style, w)
        assert np.abs(res.motion.translations - orig.translations).max() < 1e-3  # metres
        assert res.info["frequency"] == pytest.approx(spectra[name].frequency)


def _seam_ratios(q: np.ndarray) -> tuple[float, float]:
    """(seam step / largest step inside, seam change of angular velocity / largest inside), the worst
    joint, for a loop of local rotations q [L,J,4] played back to back."""
    n = len(q)
    qq = np.concatenate([q, q[:2]])
    om = qlog(qmul(qconj(qq[:-1]), qq[1:]))  # per-frame rotation steps; step n-1 crosses the seam
    step = np.linalg.norm(om, axis=-1)
    acc = np.linalg.norm(np.diff(om, axis=0), axis=-1)
    moving = step[: n - 1].max(axis=0) > 1e-6
    s = step[n - 1][moving] / step[: n - 1].max(axis=0)[moving]
    a = acc[n - 2 : n].max(axis=0)[moving] / acc[: n - 2].max(axis=0)[moving]
    return float(s.max()), float(a.max())


@pytest.mark.parametrize("style", STYLES)
def test_half_blends_loop_seamlessly_and_keep_feet_below_hips(walks, spectra, style):
    std, cmp = spectra["normal"], spectra[style]
    res = synthesize(std, [(cmp, 0.5)])
    m = res.motion
    assert res.info["seamless"] and res.info["output_cycles"] == 3
    step, acc = _seam_ratios(m.rotations)
    assert step < 1.25 and acc < 1.25, (step, acc)
    # negative control: the standard's own selected cycles, looped as they are, jump at the seam
    a, b = std.frame_range
    assert max(_seam_ratios(walks["normal"].rotations[a:b])) > 1.5
    pos = m.world_positions()
    names = m.skeleton.names
    hips = pos[:, names.index("Hips"), 1]
    feet = pos[:, [names.index(f) for f in FEET], 1]
    assert (feet < hips[:, None] - 0.3).all()
    # it still walks, at a speed between the two walks'
    speeds = []
    for s in ("normal", style):
        lo, hi = spectra[s].frame_range
        z = walks[s].translations[[lo, hi - 1], 1, 2]
        speeds.append((z[1] - z[0]) / ((hi - 1 - lo) / walks[s].fps))
    assert min(speeds) < res.info["speed"] < max(speeds)
    # and a repeat of the loop, offset by its travel, carries on where it ended (one frame's step)
    hips_xz = m.translations[:, 1][:, [0, 2]]
    steps = np.linalg.norm(np.diff(hips_xz, axis=0), axis=1)
    seam = np.linalg.norm(hips_xz[0] + res.info["loop_travel"] - hips_xz[-1])
    assert steps.min() * 0.5 < seam < steps.max() * 1.5


def test_mix_of_three_impressions(spectra):
    std = spectra["normal"]
    mix = [(spectra["sad"], 0.5), (spectra["happy"], 0.3), (spectra["angry"], 0.2)]
    res = synthesize(std, mix, cycles=4)
    f = std.frequency + sum(w * (s.frequency - std.frequency) for s, w in mix)
    assert res.info["blended_frequency"] == pytest.approx(f)
    assert res.info["output_cycles"] == 4 and not res.info["cycle_variation"]
    assert res.motion.num_frames == round(4 * 30 / f)
    assert max(_seam_ratios(res.motion.rotations)) < 1.25


def test_heading_is_blended_like_everything_else(walks, spectra):
    """A comparison that walks along +X (the normal walk turned 90 degrees) is reproduced at w = 1, and
    the half blend walks diagonally: the heading interpolates instead of the walk collapsing."""
    normal = walks["normal"]
    turn = Rotation.from_rotvec([0, np.pi / 2, 0])
    t = normal.translations.copy()
    t[:, 1] = turn.apply(t[:, 1])
    q = normal.rotations.copy()
    q[:, 1] = (turn * Rotation.from_quat(q[:, 1])).as_quat()
    turned = normal.with_arrays(t, q)
    st = analyze(turned)
    assert np.degrees(st.heading) == pytest.approx(90 + np.degrees(spectra["normal"].heading), abs=1e-6)
    a, b = st.frame_range
    back = synthesize(spectra["normal"], [(st, 1.0)], frames=b - a, loop=False, feet="keep").motion
    assert _angle_rms(back.rotations, turned[a:b].rotations) < 0.05
    assert np.abs(back.translations - turned[a:b].translations).max() < 1e-3
    half = synthesize(spectra["normal"], [(st, 0.5)]).motion.translations[:, 1]  # Hips
    d = half[-1] - half[0]
    assert np.degrees(np.arctan2(d[0], d[2])) == pytest.approx(45, abs=5)


def test_extrapolation_is_clamped_to_joint_limits(walks, spectra):
    normal, sad = walks["normal"], walks["sad"]
    limits = np.full((normal.skeleton.num_joints, 3, 2), np.nan)
    knees = [normal.skeleton.index(n) for n in ("LowerLeg_L", "LowerLeg_R")]
    limits[knees] = np.radians([-40.0, 40.0])  # tighter than an extrapolated walk's knees
    skel = replace(normal.skeleton, limits=limits)
    limited = replace(normal, skeleton=skel)
    res = blend(limited, [(replace(sad, skeleton=skel), 1.5)])
    assert res.info["clamped_samples"] > 0
    rv = Rotation.from_quat(res.motion.rotations[:, knees].reshape(-1, 4)).as_rotvec()
    assert np.abs(rv).max() <= np.radians(40.0) + 1e-6
    free = synthesize(spectra["normal"], [(spectra["sad"], 1.5)])
    assert free.info["clamped_samples"] == 0


def test_mismatched_skeletons_and_short_ranges_are_refused(walks, spectra, bvh_path):
    cmu = read_bvh(bvh_path("cmu/131_01.bvh"))
    with pytest.raises(InputError, match="131_01.bvh.*skeleton differs"):
        blend(walks["normal"], [(cmu, 0.5)])
    with pytest.raises(InputError, match="too few cycles"):
        analyze(walks["angry"], cycles=3, frame_range=(0, 60))
    with pytest.raises(InputError, match="too few cycles"):
        analyze(walks["normal"], cycles=7)
    sp = analyze(walks["sad"], cycles=2, frame_range=(100, 250))
    a, b = sp.frame_range
    assert 100 <= a and b <= 250 and sp.cycles == 2


def test_clip_defaults_to_the_selected_frames_and_any_frame_rate(walks, spectra):
    std, sad = spectra["normal"], spectra["sad"]
    a, b = std.frame_range
    clip = synthesize(std, [(sad, 0.0)], loop=False, feet="keep").motion
    assert clip.num_frames == b - a
    assert _angle_rms(clip.rotations, walks["normal"][a:b].rotations) < 0.05
    # at 60 fps, every other frame is the 30 fps frame; the ones between are interpolated by the series
    fast = synthesize(std, [(sad, 0.0)], loop=False, fps=60.0, frames=2 * (b - a) - 1, feet="keep").motion
    assert fast.fps == 60.0
    assert _angle_rms(fast.rotations[::2], walks["normal"][a:b].rotations) < 0.05
    mid = walks["normal"].sample((np.arange(a, b - 1) + 0.5) / 30.0)
    assert _angle_rms(fast.rotations[1::2], mid.rotations) < 0.5


def test_spectrum_evaluates_to_its_selected_frames(walks, spectra):
    """The spectrum plus its drift is the selected range itself: each rotation channel at the phases
    of the range's own frames equals the rotation vector of the frame relative to the joint's mean."""
    from impress.spectral.channels import rotation_channels

    sp = spectra["sad"]
    a, b = sp.frame_range
    phase = (np.arange(a, b) - sp.selection.start) / sp.selection.period
    got = sp.evaluate(phase)[:, : 3 * sp.num_joints].reshape(b - a, -1, 3)
    want = rotation_channels(walks["sad"].rotations[a:b], sp.mean_rotations)
    others = [i for i in range(sp.num_joints) if i != sp.root]  # the root's mean is in its canonical heading
    assert np.degrees(np.abs(got[:, others] - want[:, others]).max()) < 0.2
