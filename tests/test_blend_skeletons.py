"""Blends across skeletons: a comparison on another rig is retargeted onto the standard's skeleton
(automatically, or through --map) before the frequency-domain blend; what cannot be matched is refused."""

from __future__ import annotations

import numpy as np
import pytest
from impress import sample_data
from impress.formats.bvh import read_bvh
from impress.motion import Motion, Skeleton
from impress.usd.skel import read_capture_layer, write_capture_layer


def walk(style: str):
    return sample_data.bvh_file(f"bandai/dataset-1_walk_{style}_001.bvh")


@pytest.fixture(scope="module")
def sad_on_cmu(tmp_path_factory):
    """The Bandai sad walk retargeted onto the CMU skeleton (a capture layer of 31 joints)."""
    from impress.usd.retargets import retarget_files

    out = tmp_path_factory.mktemp("sad_on_cmu") / "sad_on_cmu.usdc"
    retarget_files(walk("sad"), sample_data.bvh_file("cmu/131_01.bvh"), out, target_units="0.056444")
    return out


def test_a_comparison_on_the_cmu_rig_blends_like_the_original(run_cli, tmp_path, sad_on_cmu):
    assert read_capture_layer(sad_on_cmu).skeleton.num_joints == 31
    a, b = tmp_path / "via_cmu.usdc", tmp_path / "direct.usdc"
    rc, _, err = run_cli("blend", walk("normal"), sad_on_cmu, "-w", "0.5", "-o", a)
    assert rc == 0, err
    rc, _, err = run_cli("blend", walk("normal"), walk("sad"), "-w", "0.5", "-o", b)
    assert rc == 0, err
    via, direct = read_capture_layer(a), read_capture_layer(b)
    assert via.skeleton.names == direct.skeleton.names  # the standard's skeleton
    assert via.num_frames == pytest.approx(direct.num_frames, rel=0.03)
    n = min(via.num_frames, direct.num_frames)
    err = np.linalg.norm(via.world_positions()[:n] - direct.world_positions()[:n], axis=-1)
    # The round trip through CMU's rig (other spine, no Bandai toes' twist) keeps the figure's motion:
    # joints within a few centimetres of the direct blend's on average.
    assert np.sqrt((err ** 2).mean()) < 0.05, np.sqrt((err ** 2).mean())


def test_a_renamed_rig_blends_through_a_map(run_cli, tmp_path):
    """The sad walk with every joint renamed (j00 ...): through MAP.toml the blend is the original's."""
    sad = read_bvh(walk("sad"))
    names = [f"j{i:02d}" for i in range(sad.skeleton.num_joints)]
    renamed = Skeleton(names, sad.skeleton.parents, sad.skeleton.offsets, sad.skeleton.channels)
    path = tmp_path / "renamed.usdc"
    write_capture_layer(Motion(renamed, sad.fps, sad.translations, sad.rotations), path)
    map_file = tmp_path / "map.toml"
    map_file.write_text("[joints]\n" + "".join(f'"{n}" = "{r}"\n' for n, r in zip(sad.skeleton.names, names,
                                                                                   strict=True)))
    a, b = tmp_path / "mapped.usdc", tmp_path / "direct.usdc"
    rc, _, err = run_cli("blend", walk("normal"), path, "-w", "0.5", "--map", map_file, "-o", a)
    assert rc == 0, err
    rc, _, err = run_cli("blend", walk("normal"), walk("sad"), "-w", "0.5", "-o", b)
    assert rc == 0, err
    np.testing.assert_allclose(read_capture_layer(a).world_positions(), read_capture_layer(b).world_positions(),
                               atol=1e-4)
