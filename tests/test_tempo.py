"""Renders at the motion's own time (impress.render.tempo): which frames, how long they play, where the
camera is, and previews whose GIF delays keep the motion's time (read back by Pillow, an independent
GIF reader). One real render of a real blend's loop, through `impress render`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from impress.errors import InputError
from impress.formats.bvh import read_bvh
from impress.render.images import gif_delays, read_meta, write_gif
from impress.render.tempo import (
    camera_azimuths,
    check_camera,
    gif_delays_cs,
    preview_step,
    review_timing,
    sample_for_review,
)

BANDAI = "bandai/dataset-1_walk_{}_001.bvh"


def test_a_loop_of_150_frames_at_30_fps_plays_for_5_seconds():
    """sad_p100 of the demo library: 150 frames at 30 fps, 0.6 Hz: three whole cycles, all of it."""
    t = review_timing(150, 30.0, 0.6)
    assert (t.frames, t.fps, t.cycles, t.loop) == (150, 30.0, 3, True)
    assert t.duration_s == 5.0 and np.allclose(t.times, np.arange(150) / 30)
    slow = review_timing(150, 30.0, 0.6, fps=10)  # --fps 10: fewer frames, the same time
    assert (slow.frames, slow.duration_s, slow.cycles) == (50, 5.0, 3)
    fast = review_timing(150, 30.0, 0.6, fps=48)
    assert fast.frames == 240 and fast.duration_s == 5.0


def test_a_take_is_cut_to_its_whole_cycles_and_an_unknown_tempo_keeps_every_frame():
    t = review_timing(200, 30.0, 0.88)  # 5.87 cycles, not a loop; its 199 frames' time spans 5 whole ones
    assert t.cycles == 5 and not t.loop and t.frames == round(5 / 0.88 * 30) == 170
    assert t.times[-1] * 30 <= 199  # within the take's frames
    assert review_timing(200, 30.0, 0.9).loop  # 200 frames of 0.9 Hz at 30 fps are 6.0 cycles: a loop
    assert review_timing(200, 30.0, None).frames == 200 and review_timing(200, 30.0, math.nan).cycles is None
    short = review_timing(20, 30.0, 0.5)  # one cycle is longer than the motion: all of it
    assert short.frames == 20 and short.cycles is None
    with pytest.raises(InputError, match="--fps 0"):
        review_timing(20, 30.0, 0.5, fps=0)


@given(st.integers(1, 2000), st.sampled_from([10.0, 12.0, 23.976, 24.0, 25.0, 29.97, 30.0, 50.0, 60.0, 120.0]))
def test_gif_delays_add_up_to_the_sequence_time_and_never_drift(frames, fps):
    step = preview_step(fps)
    d = np.array(gif_delays_cs(frames, fps, step))
    assert len(d) == -(-frames // step)
    assert d.sum() == math.floor(100 * frames / fps + 0.5)  # the whole loop: to within 5 ms
    shown = np.concatenate([[0], np.cumsum(d)[:-1]])  # when each preview frame appears, hundredths
    true = 100 * np.arange(0, frames, step) / fps
    assert np.abs(shown - true).max() <= 0.5 + 1e-9  # each frame within 5 ms of its time
    assert len(d) < 2 or d[:-1].min() >= 2  # browsers play 1-hundredth delays at 10 a second
    assert fps / step <= 15 + 1e-9


def test_gif_written_with_delays_plays_for_the_motion_time(tmp_path):
    from PIL import Image

    delays = gif_delays_cs(150, 30.0, 2)
    frames = [np.full((8, 8, 3), 3 * k, np.uint8) for k in range(len(delays))]
    path = write_gif(tmp_path / "p.gif", frames, 15, delays_cs=delays)
    assert gif_delays(path) == delays and sum(delays) == 500
    with Image.open(path) as im:
        ms = []
        for k in range(im.n_frames):
            im.seek(k)
            ms.append(im.info["duration"])
    assert len(ms) == 75 and sum(ms) == 5000


def test_sampling_a_loop_at_another_rate_wraps_from_its_last_frame_to_its_first(bvh_path):
    walk = read_bvh(bvh_path(BANDAI.format("normal")))[:40]
    t = review_timing(40, walk.fps, walk.fps / 40, fps=45)  # call it a loop of one cycle, at 45 fps
    assert t.loop and t.frames == 60
    shown = sample_for_review(walk, t)
    assert shown.fps == 45 and shown.num_frames == 60
    assert np.allclose(shown.rotations[0], walk.rotations[0]) and np.allclose(shown.rotations[::3][:20],
                                                                              walk.rotations[::2], atol=1e-9)
    # the last sample lies between the loop's last frame and its first again
    last = shown.rotations[-1]
    assert np.all(np.abs(np.einsum("jk,jk->j", last, walk.rotations[0])) > 0.9)
    same = sample_for_review(walk, review_timing(40, walk.fps, None))
    assert same is walk  # its own frames: the motion itself, no resampling


def test_camera_azimuths():
    orbit = camera_azimuths("orbit", 8, heading=0.5)
    assert np.isclose(orbit[0], 0.5 + np.radians(30)) and np.allclose(np.diff(orbit), 2 * np.pi / 8)
    for name, deg in (("front", 0), ("three-quarter", 45), ("side", 90)):
        az = camera_azimuths(check_camera(name), 5, heading=0.25)
        assert np.allclose(az, 0.25 + np.radians(deg))
    with pytest.raises(InputError, match="choose one of orbit, front, side, three-quarter"):
        check_camera("top")


def test_render_command_at_the_motion_time_from_a_fixed_side_camera(tmp_path, bvh_path, run_cli):
    """A real blend (sad at w = 1, a seamless loop of three cycles) through `impress render --fps 10
    --camera side --no-follow`: its whole loop at 10 fps, every frame stamped with its time, the camera
    still, and a preview lasting the loop's time."""
    from impress.spectral import analyze, synthesize
    from impress.usd.impression import write_blend_layer

    std = analyze(read_bvh(bvh_path(BANDAI.format("normal"))))
    sad = analyze(read_bvh(bvh_path(BANDAI.format("sad"))))
    blend = synthesize(std, [(sad, 1.0)])
    layer = write_blend_layer(blend.motion, blend.info, tmp_path / "sad_p100.usdc", name="walker")
    hz = blend.info["frequency"]
    expect = review_timing(blend.motion.num_frames, blend.motion.fps, hz, fps=10)
    rc, out, err = run_cli("render", layer, "-o", tmp_path / "r", "--fps", "10", "--camera", "side", "--no-follow",
                           "--size", "32x32")
    assert rc == 0, err
    pngs = sorted((tmp_path / "r").glob("frame_*.png"))
    assert len(pngs) == expect.frames == round(blend.motion.num_frames / blend.motion.fps * 10)
    assert out.strip() == f"{len(pngs)} frames in {tmp_path / 'r'}"
    metas = [read_meta(p) for p in (pngs[0], pngs[len(pngs) // 2], pngs[-1])]
    assert [m["time_s"] for m in metas] == [round(k / 10, 6) for k in (0, len(pngs) // 2, len(pngs) - 1)]
    assert {m["azimuth_deg"] for m in metas} == {metas[0]["azimuth_deg"]}  # a fixed camera
    assert metas[0]["camera"] == "side" and metas[0]["follow"] is False and metas[0]["cycles"] == 3
    assert metas[0]["fundamental_hz"] == pytest.approx(hz)
    assert sum(gif_delays(tmp_path / "r" / "turntable.gif")) == round(100 * len(pngs) / 10)
    rc, _, err = run_cli("render", layer, "-o", tmp_path / "bad", "--fps", "2000", "--size", "32x32")
    assert rc == 2 and "--fps 2000" in err and not (tmp_path / "bad").exists()
