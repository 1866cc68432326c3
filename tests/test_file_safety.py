"""Every command with its outputs aimed where a careless user aims them: at one of its inputs (the same
path, a hard link to it), at a symbolic link to a file outside, inside a take folder, and into a folder
holding the user's own files. The hashes of everything in the sandbox and outside it are the same
before and after, except the outputs the command declares; a refusal is one line with exit status 2.

A command is a row of COMMANDS (its inputs, its command line, whether its output is a file or a
folder); a new command (`impress character import`, `impress retarget`, `impress shot`) is one more row.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
from filetree import tree
from impress.sample_data import PACKAGE_DATA

BANDAI = PACKAGE_DATA / "bvh" / "bandai"
WALK = BANDAI / "dataset-1_walk_normal_001.bvh"
SAD = BANDAI / "dataset-1_walk_sad_001.bvh"


@pytest.fixture(scope="module")
def material(tmp_path_factory):
    """The inputs every row draws on, made once: BVH files, a capture layer, a calibration take and its
    calibration, a small library (built serially, no renders) and its spec."""
    from impress.batch.library import build_library
    from impress.capture.simulate import write_demo_takes
    from impress.ingest import ingest
    from impress.solve import calibrate, write_calibration

    base = tmp_path_factory.mktemp("material")
    shutil.copy(WALK, base / "walk.bvh")
    shutil.copy(SAD, base / "sad.bvh")
    ingest(base / "walk.bvh", base / "walk.usda")
    shutil.copy(PACKAGE_DATA / "characters" / "CesiumMan" / "CesiumMan.gltf", base / "char.gltf")
    (base / "map.toml").write_text('[joints]\n"Hips" = "Hips"\n')
    calib, take = write_demo_takes(base / "takes", WALK, calibration_seconds=4.0, gloves=False)
    write_calibration(calibrate(calib), base / "cal.json")
    (base / "spec.toml").write_text(f'name = "walker"\nstandard = "{base / "walk.bvh"}"\nweights = [0.5]\n'
                                    f'[impressions]\nsad = "{base / "sad.bvh"}"\n')
    build_library(base / "spec.toml", base / "lib", scheduler="serial", render=False, features=False,
                  progress=False)
    return base


@dataclass(frozen=True)
class Command:
    """A command under test: argv(inputs folder, output) -> its arguments; `inputs`: the paths (relative
    to the inputs folder) an output may be aimed at; `folder`: its output is a folder; `ok`: the exit
    status when it writes into a folder of the user's (2 for a capture with no device)."""

    name: str
    argv: Callable[[Path, Path], list]
    inputs: tuple[str, ...]
    suffix: str = ""
    folder: bool = False
    ok: int = 0
    beside: Callable[[Path], tuple[Path, ...]] = lambda out: ()  # what it writes beside its output


COMMANDS = [
    Command("ingest", lambda m, o: ["ingest", m / "walk.bvh", "-o", o], ("walk.bvh",), ".usdc"),
    Command("ingest-usd", lambda m, o: ["ingest", m / "walk.usda", "-o", o], ("walk.usda",), ".usdc"),
    Command("ingest-take", lambda m, o: ["ingest", m / "takes" / "take", "--calibration", m / "cal.json", "-o", o],
            ("cal.json", "takes/take/take.json"), ".usdc"),
    Command("blend", lambda m, o: ["blend", m / "walk.bvh", m / "sad.bvh", "-w", "0.5", "-o", o],
            ("walk.bvh", "sad.bvh"), ".usda"),
    Command("calibrate", lambda m, o: ["calibrate", m / "takes" / "calib", "-o", o],
            ("takes/calib/take.json", "takes/calib/sensors.npz"), ".json"),
    Command("analyze", lambda m, o: ["analyze", m / "walk.usda", "-o", o], ("walk.usda",), ".csv"),
    Command("analyze-plot", lambda m, o: ["analyze", m / "lib", "--plot", o], ("lib/library.json",), ".png"),
    Command("analyze-trends", lambda m, o: ["analyze", m / "lib", "--trends", o],
            ("lib/features.csv", "lib/walker.usda"), ".csv"),
    Command("render", lambda m, o: ["render", m / "walk.bvh", "-o", o, "--turntable", "1", "--size", "16x16"],
            ("walk.bvh",), folder=True),
    Command("review", lambda m, o: ["review", m / "lib", "-o", o, "--size", "16x16", "--steps", "1"],
            ("lib/library.json", "lib/variants/sad_p050.usdc"), folder=True),
    Command("library", lambda m, o: ["library", m / "spec.toml", "-o", o, "--scheduler", "serial", "--quiet",
                                     "--no-features"], ("spec.toml", "walk.bvh"), folder=True),
    Command("character-import", lambda m, o: ["character", "import", m / "char.gltf", "-o", o], ("char.gltf",),
            ".usda", beside=lambda o: (o.with_name(o.stem + ".animation_0.usdc"), o.parent / "textures")),
    Command("character-mannequin", lambda m, o: ["character", "mannequin", m / "walk.usda", "-o", o], ("walk.usda",),
            ".usda", beside=lambda o: (o.with_name(o.stem + ".walk.usdc"),)),
    Command("retarget", lambda m, o: ["retarget", m / "walk.bvh", "--to", m / "walk.usda", "--map", m / "map.toml",
                                      "-o", o], ("walk.bvh", "walk.usda", "map.toml"), ".usdc",
            beside=lambda o: (o.with_name(o.stem + ".map.toml"),)),
    Command("shot", lambda m, o: ["shot", m / "lib", "-o", o, "--agents", "2", "--frames", "1:10"],
            ("lib/library.json", "lib/walker.usda", "lib/variants/sad_p050.inplace.usdc"), ".usda",
            beside=lambda o: (o.with_name(o.stem + ".manifest.usda"),)),
    Command("capture", lambda m, o: ["capture", "--body", "socket://127.0.0.1:1", "--timeout", "0.2", "-o", o],
            ("cal.json",), folder=True, ok=2),
]


def run_case(run_cli, sandbox: Path, outside: Path, cmd: Command, out: Path, expect: int,
             outputs: tuple[Path, ...] = ()):
    """Run `cmd` with output `out`; its exit status must be `expect` (a refusal: one line), and nothing
    in the sandbox or outside may change but `outputs`."""
    before, before_out = tree(sandbox), tree(outside)
    rc, _, err = run_cli(*cmd.argv(sandbox / "in", out))
    assert rc == expect, err
    assert "Traceback" not in err
    if expect == 2:
        assert len(err.strip().splitlines()) == 1, err
    after = tree(sandbox)
    made = {os.path.relpath(p, sandbox) for p in outputs}
    changed = {k for k in before.keys() | after.keys() if before.get(k) != after.get(k)}
    assert {k for k in changed if not any(k == m or k.startswith(m + "/") for m in made)} == set(), changed
    assert tree(outside) == before_out
    return err


@pytest.fixture
def sandbox(material, tmp_path):
    box = tmp_path / "box"
    shutil.copytree(material, box / "in", symlinks=True)
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.txt").write_text("the user's, outside the sandbox\n")
    return box, outside


@pytest.mark.parametrize("cmd", COMMANDS, ids=[c.name for c in COMMANDS])
def test_an_output_aimed_at_an_input_is_refused(cmd, sandbox, run_cli):
    box, outside = sandbox
    for rel in cmd.inputs:
        target = box / "in" / rel
        err = run_case(run_cli, box, outside, cmd, target, 2)
        assert target.name in err or str(target) in err
        if not cmd.folder and target.is_file():
            link = target.with_name(f"hard{cmd.suffix}")
            os.link(target, link)
            run_case(run_cli, box, outside, cmd, link, 2)
            link.unlink()


@pytest.mark.parametrize("cmd", COMMANDS, ids=[c.name for c in COMMANDS])
def test_an_output_aimed_at_a_link_to_a_file_outside_is_refused(cmd, sandbox, run_cli):
    box, outside = sandbox
    link = box / f"link{cmd.suffix}"
    link.symlink_to(outside / "precious.txt")
    run_case(run_cli, box, outside, cmd, link, 2)


@pytest.mark.parametrize("cmd", COMMANDS, ids=[c.name for c in COMMANDS])
def test_an_output_inside_a_take_folder_is_refused(cmd, sandbox, run_cli):
    box, outside = sandbox
    err = run_case(run_cli, box, outside, cmd, box / "in" / "takes" / "take" / f"out{cmd.suffix}", 2)
    assert "take" in err


@pytest.mark.parametrize("cmd", COMMANDS, ids=[c.name for c in COMMANDS])
def test_a_folder_of_the_users_keeps_its_files(cmd, sandbox, run_cli):
    box, outside = sandbox
    mine = box / "mine"
    for rel, text in {".git/HEAD": "ref\n", ".hidden": "h\n", "notes.txt": "n\n", "sub/deep.txt": "d\n",
                      "frame_notes.png": "not an image\n"}.items():
        (mine / rel).parent.mkdir(parents=True, exist_ok=True)
        (mine / rel).write_text(text)
    (mine / "elsewhere").symlink_to(outside / "precious.txt")
    if cmd.folder:
        out, outputs = mine, ()
        made = {"render": ["frame_0000.png", "turntable.gif"], "review": ["index.html", "sheet.png", "turntables",
                                                                          "stills", "plots"],
                "library": ["walker.usda", "library.json", "variants", ".impress"]}.get(cmd.name, [])
        outputs = tuple(mine / m for m in made)
    else:
        out = mine / f"out{cmd.suffix}"
        outputs = (out, out.with_suffix(".json")) if cmd.name in ("analyze", "analyze-trends") else (out,)
        outputs += cmd.beside(out)
    run_case(run_cli, box, outside, cmd, out, cmd.ok, outputs)
    for p in outputs:
        assert cmd.ok != 0 or p.exists(), p
