"""Capture sessions: the `impress capture` command, and an emulated stage (body tracker and gloves on
ptys or a loopback socket, driven by a Motion) recorded through the real recorder path.
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from impress.capture.emulators.base import Faults
from impress.capture.emulators.birdnet import BirdnetEmulator
from impress.capture.emulators.flock import FlockEmulator
from impress.capture.emulators.glove import GloveEmulator
from impress.capture.recorder import BodyOptions, GloveOptions, record_take
from impress.capture.records import INCH
from impress.formats.take import Take
from impress.motion import Motion


def summary(take: Take, folder: str | Path) -> str:
    """One line for the terminal: frames, rate, sensors, drops, gloves."""
    valid = take.valid.mean() * 100 if take.valid.size else 0.0
    gl = ", ".join(f"glove {s} {g.time.shape[0]} records" for s, g in take.gloves.items())
    drops = take.info.get("dropped", {})
    damage = [f"{port} {c['journal_damaged_bytes']} bytes at byte {', '.join(map(str, c['journal_damaged_at']))}"
              for port, c in (take.info.get("capture") or {}).items() if c.get("journal_damaged_bytes")]
    return (f"{folder}: {take.num_frames} frames at {take.fps:g} Hz x {len(take.sensors)} sensors "
            f"({valid:.2f}% valid), dropped {drops}" + (f"; {gl}" if gl else "")
            + (f"; journal damage skipped: {'; '.join(damage)}" if damage else ""))


def stage_poses(motion: Motion, rate: float, sensors: int = 16, seed: int = 0, noise: bool = True,
                gloves: Sequence[str] = ("left", "right"), attachments: Mapping | None = None,
                transmitter: tuple[np.ndarray, np.ndarray] | str | None = None):
    """What the emulators are driven by: the default rig's sensors (strapped on the paper's 15-joint rigid
    model of a Bandai skeleton where the rig TOML places them, then its room sensor), sampled at the
    device rate, with the tracker noise, and synthetic finger motion for the gloves.

    motion: a Bandai BVH motion (folded with simulate.rigid_model) or a rigid-model motion already
    (e.g. simulate.range_of_motion). attachments: from simulate.strap_sensors (default: strapped on this
    motion's first frame; pass the same ones for a calibration take and the takes it calibrates).
    transmitter: (position, rotation) in the world, None for the world origin (as simulate.py does),
    or "centre" for the floor under the middle of the motion's path.
    Returns (names, position [F,S,3], rotation [F,S,3,3], {side: angles [F,18]})."""
    from impress.capture.simulate import BANDAI_15, rigid_model, simulate_body_take

    model = motion if set(BANDAI_15) <= set(motion.skeleton.names) else rigid_model(motion)
    model = model.resample(rate)
    room = {}
    if isinstance(transmitter, str):
        if transmitter != "centre":
            raise ValueError(f"transmitter {transmitter!r}: (position, rotation), None or 'centre'")
        root = model.root_translation
        centre = np.array([(root[:, 0].min() + root[:, 0].max()) / 2, 0.0, (root[:, 2].min() + root[:, 2].max()) / 2])
        transmitter = (centre, np.eye(3))
        room = {"room_position": tuple(centre + [0.0, 1.0, 1.0])}
    take = simulate_body_take(model, attachments, noise=noise, seed=seed, gloves={s: True for s in gloves},
                              transmitter=transmitter, **room)
    if not 1 <= sensors <= len(take.sensors):
        raise ValueError(f"the default rig has {len(take.sensors)} sensors, asked for {sensors}")
    keep = slice(0, sensors)
    return (take.sensors[keep], take.position[:, keep], take.rotation[:, keep],
            {s: g.angles for s, g in take.gloves.items()})


def emulated_capture(motion: Motion, out_dir: str | Path, duration: float = 3.0, sensors: int = 16, *,
                     protocol: str = "birdnet", rate: float = 100.0, gloves: Sequence[str] = ("left", "right"),
                     seed: int = 0, noise: bool = True, faults: Faults | None = None, clock_scale: float = 1.0,
                     attachments: Mapping | None = None, transmitter=None, progress: bool = False) -> Take:
    """Start a body tracker emulator (BIRDNET on a loopback socket, or a Flock on a pty) and CyberGlove
    emulators on ptys, all driven by `motion` through the default rig, record `duration` seconds into
    `out_dir` with the real recorder (journal, decode, take folder) and stop them. Returns the take.

    The motion loops if `duration` (device seconds) is longer than it. clock_scale > 1 runs the devices'
    clocks that much faster (a take of `duration` device seconds in duration / clock_scale wall
    seconds). See stage_poses for motion, attachments and transmitter. The Flock can only carry a body
    that stays within 144 inches of the transmitter; BIRDNET's full scale is set to cover the motion."""
    names, pos, rot, angles = stage_poses(motion, rate, sensors, seed, noise, gloves, attachments, transmitter)
    ems = []
    try:
        if protocol == "birdnet":
            full = max(144, int(np.ceil(np.nanmax(np.abs(pos)) / INCH * 1.05)))
            body_em = BirdnetEmulator(pos, rot, rate=rate, full_scale_in=full, clock_scale=clock_scale, faults=faults)
            body_em.listen()
        elif protocol == "flock":
            if np.nanmax(np.abs(pos)) >= 144 * INCH:
                raise ValueError("the motion leaves the Flock's 144-inch range; use protocol='birdnet'")
            body_em = FlockEmulator(pos, rot, rate=rate, ert=True, clock_scale=clock_scale, faults=faults)
            body_em.open_pty()
        else:
            raise ValueError(f"protocol {protocol!r}: flock or birdnet")
        ems.append(body_em.start())
        glove_opts = []
        for side in gloves:
            g = GloveEmulator(angles[side], rate=rate, clock_scale=clock_scale)
            ems.append(g.start())
            glove_opts.append(GloveOptions(side, g.address))
        body = BodyOptions(body_em.address, protocol, sensors, 115200, "POSITION/MATRIX",
                           pos_scale_in=144.0 if protocol == "flock" else None, names=names, settle_s=0.0)
        return record_take(out_dir, body, glove_opts, duration / clock_scale, progress=progress)
    finally:
        for em in ems:
            with contextlib.suppress(Exception):
                em.stop()


def emulated_demo_takes(folder: str | Path, motion: Motion, *, calibration_seconds: float = 30.0,
                        take_seconds: float | None = None, gloves: bool = True, seed: int = 0,
                        clock_scale: float = 10.0, protocol: str = "birdnet") -> tuple[Path, Path]:
    """A calibration take and a performance of the person in `motion` (a Bandai BVH motion), recorded
    through the emulated stage like `simulate.write_demo_takes` simulates them: `folder/calib` (range of
    motion starting in the reference pose, no gloves) and `folder/take` (the motion itself, gloves on),
    the same strapped sensors and transmitter in both. Device clocks run `clock_scale` times fast
    (the performance at 1x). Then: `impress calibrate folder/calib -o cal.json` and
    `impress ingest folder/take --calibration cal.json -o take.usdc`."""
    from impress.capture.simulate import neutral_pose, range_of_motion, rigid_model, strap_sensors

    folder = Path(folder)
    body = rigid_model(motion).resample(100.0)
    rom = range_of_motion(body.skeleton, calibration_seconds, 100.0, seed=seed + 1, rest=neutral_pose(body),
                          at=(0.0, 0.95, 1.0),
                          amplitude_deg={"elbow_l": (70, 40, 3), "elbow_r": (70, 40, 3), "knee_l": (70, 3, 3),
                                         "knee_r": (70, 3, 3)})
    att = strap_sensors(body)
    emulated_capture(rom, folder / "calib", duration=calibration_seconds - 0.5, attachments=att, gloves=(),
                     seed=seed + 2, clock_scale=clock_scale, protocol=protocol)
    emulated_capture(body, folder / "take", duration=take_seconds or body.duration, attachments=att,
                     gloves=("left", "right") if gloves else (), seed=seed + 3, protocol=protocol)
    return folder / "calib", folder / "take"
