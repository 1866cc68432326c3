"""`impress blend`: real walks in, a capture layer with ImpressionAPI out; user mistakes exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from impress.formats.bvh import read_bvh
from impress.spectral import analyze, synthesize
from impress.usd.impression import read_impression
from impress.usd.skel import read_capture_layer, write_capture_layer
from pxr import Usd, UsdSkel, UsdValidation


def _walk(bvh_path, style: str):
    return bvh_path(f"bandai/dataset-1_walk_{style}_001.bvh")


@pytest.fixture(scope="module")
def legless(tmp_path_factory, bvh_path):
    """The sad walk on a skeleton without legs: the standard's legs have no match in it."""
    from impress.motion import Motion, Skeleton

    sad = read_bvh(_walk(bvh_path, "sad"))
    sk = sad.skeleton
    keep = [j for j, n in enumerate(sk.names) if "Leg" not in n and "Foot" not in n and "Toes" not in n]
    index = {j: i for i, j in enumerate(keep)}
    sub = Skeleton([sk.names[j] for j in keep], [index.get(int(sk.parents[j]), -1) for j in keep], sk.offsets[keep],
                   [sk.channels[j] for j in keep])
    path = tmp_path_factory.mktemp("legless") / "legless.usdc"
    write_capture_layer(Motion(sub, sad.fps, sad.translations[:, keep], sad.rotations[:, keep]), path)
    return path


def test_blend_writes_a_capture_layer_with_impression(run_cli, bvh_path, tmp_path):
    out = tmp_path / "half_sad.usdc"
    rc, stdout, err = run_cli("blend", _walk(bvh_path, "normal"), _walk(bvh_path, "sad"), "-w", "0.5",
                              "-o", out, "--names", "sad")
    assert rc == 0, err
    assert "sad +0.5" in stdout and "3 cycles" in stdout
    motion = read_capture_layer(out)
    normal, sad = (read_bvh(_walk(bvh_path, s)) for s in ("normal", "sad"))
    ref = synthesize(analyze(normal), [(analyze(sad), 0.5)]).motion
    assert motion.num_frames == ref.num_frames and motion.fps == 30.0
    assert np.allclose(motion.translations, ref.translations, atol=1e-5)
    stage = Usd.Stage.Open(str(out))
    anim = next(p for p in stage.Traverse() if p.IsA(UsdSkel.Animation))
    assert anim.HasAPI("ImpressionAPI")
    info = read_impression(anim)
    assert info["names"] == ["sad"] and info["weights"] == [0.5] and info["cycles"] == 3
    assert info["standard"].endswith("dataset-1_walk_normal_001.bvh")
    assert (out.parent / info["comparisons"][0]).resolve() == _walk(bvh_path, "sad").resolve()
    assert info["standard_frequency"] == pytest.approx(0.93, abs=0.02)
    assert info["comparison_frequencies"][0] == pytest.approx(0.60, abs=0.02)
    assert 0.6 < info["frequency"] < 0.93 and info["clamped_samples"] == 0
    assert len(info["periodicity"]) == 2 and info["harmonics"] >= 10
    a, b = info["standard_range"]
    assert b - a > 90
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = [e.GetMessage() for e in UsdValidation.ValidationContext(validators).Validate(stage)
              if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert errors == []


def test_mix_with_usd_input_ranges_and_json(run_cli, bvh_path, tmp_path):
    happy_usd = tmp_path / "happy.usdc"
    write_capture_layer(read_bvh(_walk(bvh_path, "happy")), happy_usd)
    out = tmp_path / "mix.usda"
    rc, stdout, err = run_cli("blend", _walk(bvh_path, "normal"), "--mix", f"{_walk(bvh_path, 'sad')}=0.5",
                              "--mix", f"{happy_usd}=0.3", "--mix", f"{_walk(bvh_path, 'angry')}=-0.2@10:140",
                              "--frames", "200", "--harmonics", "12", "-o", out, "--json")
    assert rc == 0, err
    info = json.loads(stdout)
    assert info["weights"] == [0.5, 0.3, -0.2] and info["frames"] == 200 and info["harmonics"] == 12
    assert info["names"][1] == "happy"
    lo, hi = info["comparison_ranges"][2]
    assert 10 <= lo and hi <= 140
    assert read_capture_layer(out).num_frames == 200


@pytest.mark.parametrize(
    "args, message",
    [
        (["{legless}", "-w", "0.5"], "no match in it: UpperLeg_L, LowerLeg_L"),
        (["{sad}"], "needs its weight"),
        (["--mix", "{sad}=half"], "not a number"),
        (["{sad}", "-w", "0.5", "--range", "0:75"], "too few cycles"),
        (["{sad}", "-w", "4"], "extrapolate too far"),
        ([], "nothing to blend"),
    ],
)
def test_user_mistakes_exit_2_and_write_nothing(run_cli, bvh_path, tmp_path, legless, args, message):
    paths = {"legless": str(legless), "sad": str(_walk(bvh_path, "sad"))}
    out = tmp_path / "out.usdc"
    rc, _, err = run_cli("blend", _walk(bvh_path, "normal"), *[a.format(**paths) for a in args], "-o", out)
    assert rc == 2 and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


def test_non_periodic_input_is_refused_by_the_cli(run_cli, bvh_path, tmp_path):
    normal = read_bvh(_walk(bvh_path, "normal"))
    still = normal.with_arrays(np.repeat(normal.translations[:1], 150, axis=0),
                               np.repeat(normal.rotations[:1], 150, axis=0))
    path = tmp_path / "still.usdc"
    write_capture_layer(still, path)
    rc, _, err = run_cli("blend", path, _walk(bvh_path, "sad"), "-w", "0.5", "-o", tmp_path / "o.usdc")
    assert rc == 2 and "no stable period" in err
    assert not (tmp_path / "o.usdc").exists()
