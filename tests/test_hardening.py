"""Issue 19's findings, one test each (numbered as the issue numbers them): nothing of the user's is
lost, overwritten or written outside; nonsense is refused with one line and exit status 2; a damaged
journal is read past its damage. Real files, real subprocesses where a process must die or a disk
must fill."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from filetree import tree
from impress.atomic import temp_name
from impress.sample_data import PACKAGE_DATA, bvh_file

BANDAI = PACKAGE_DATA / "bvh" / "bandai"
WALK = BANDAI / "dataset-1_walk_normal_001.bvh"
SAD = BANDAI / "dataset-1_walk_sad_001.bvh"
HAPPY = BANDAI / "dataset-1_walk_happy_001.bvh"


def one_error_line(rc: int, err: str, command: str) -> str:
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"impress {command}: error: "), err
    assert "Traceback" not in err
    return lines[0]


def spec(folder: Path, weights=(0.5,), extra: str = "", impressions: dict | None = None) -> Path:
    impressions = impressions or {"sad": SAD}
    text = (f'name = "walker"\nstandard = "{WALK}"\nweights = {list(weights)}\n{extra}\n[impressions]\n'
            + "".join(f'{k} = "{v}"\n' for k, v in impressions.items()))
    path = folder / "spec.toml"
    path.write_text(text)
    return path


def library(run_cli, spec_path: Path, out: Path, *more: str):
    return run_cli("library", spec_path, "-o", out, "--scheduler", "serial", "--quiet", "--no-features", *more)


# ---- 1. a library build deletes only what it made ---------------------------------------------------------
def test_1_library_keeps_what_it_did_not_make(tmp_path, run_cli):
    lib = tmp_path / "L"
    for rel, text in {".git/HEAD": "ref: refs/heads/main\n", ".notes": "mine\n", "variants/.keep/a": "a\n",
                      "variants/mine.usdc": "not impress's\n", "licenses/.hidden": "h\n"}.items():
        (lib / rel).parent.mkdir(parents=True, exist_ok=True)
        (lib / rel).write_text(text)
    stale = lib / "variants" / temp_name("sad_p050.usdc")  # a temporary of a killed run elsewhere...
    stale.write_text("half")
    ours_dead = lib / "variants" / ".impress-tmp-00000000-1-ab.sad_p050.usdc"  # ...and of another host
    ours_dead.write_text("half")
    mine = {k: v for k, v in tree(lib).items() if "impress-tmp" not in k}
    rc, out, err = library(run_cli, spec(tmp_path, (0.5, 1.0)), lib)
    assert rc == 0, err
    assert not ours_dead.exists()
    assert stale.exists()  # this process is alive: its temporary is not swept under it
    stale.unlink()
    after = tree(lib)
    assert {k: after.get(k) for k in mine} == mine
    assert (lib / "variants" / "sad_p100.usdc").is_file()
    # a spec that loses a weight prunes that variant's layer, and nothing else
    rc, out, err = library(run_cli, spec(tmp_path, (0.5,)), lib)
    assert rc == 0, err
    assert not (lib / "variants" / "sad_p100.usdc").exists() and (lib / "variants" / "sad_p050.usdc").is_file()
    after = tree(lib)
    assert {k: after.get(k) for k in mine} == mine


def test_1_library_refuses_files_it_did_not_make_where_it_writes(tmp_path, run_cli):
    lib = tmp_path / "L"
    (lib / "variants").mkdir(parents=True)
    (lib / "variants" / "sad_p050.usdc").write_text("the user's own layer\n")
    before = tree(lib)
    line = one_error_line(*library(run_cli, spec(tmp_path), lib)[::2], "library")
    assert "sad_p050.usdc" in line and "was not made by an impress library build" in line
    assert tree(lib) == before


def test_1_review_records_only_the_files_it_wrote(tmp_path):
    """The review task records what the page wrote (so only that is ever pruned): a user's file in
    review/ is not in the record, and survives the pruning of every record."""
    from impress.batch.library import build_library
    from impress.batch.store import TaskStore

    lib = tmp_path / "L"
    (lib / "review").mkdir(parents=True)
    (lib / "review" / "notes.txt").write_text("reviewer's notes\n")
    s = spec(tmp_path, extra="[render]\nturntable = 2\nsize = [32, 32]\n")
    build_library(s, lib, scheduler="serial", features=False, progress=False)
    store = TaskStore(lib)
    records = [store.record(p.stem) for p in store.dir.glob("*.json")]
    review = next(r for r in records if r and r.get("stage") == "review")
    assert "review/index.html" in review["files"] and "review/notes.txt" not in review["files"]
    removed = store.prune([])  # every record stale: everything the builds made goes, and only that
    assert "review/index.html" in removed and "variants/sad_p050.usdc" in removed
    assert (lib / "review" / "notes.txt").read_text() == "reviewer's notes\n"
    assert not (lib / "review" / "index.html").exists()


# ---- 2. inputs are never overwritten ------------------------------------------------------------------------
def test_2_analyze_onto_its_input_is_refused(tmp_path, run_cli):
    walk = shutil.copy(WALK, tmp_path / "walk.bvh")
    before = tree(tmp_path)
    line = one_error_line(*run_cli("analyze", walk, "-o", walk)[::2], "analyze")
    assert "walk.bvh" in line
    same = tmp_path / "walk.csv"
    os.link(walk, same)  # another name of the same file
    one_error_line(*run_cli("analyze", walk, "-o", same)[::2], "analyze")
    same.unlink()
    assert tree(tmp_path) == before


def test_2_calibrate_writes_nothing_into_a_take(tmp_path, run_cli):
    from impress.capture.simulate import write_demo_takes

    calib, _ = write_demo_takes(tmp_path / "takes", WALK, calibration_seconds=2.0, gloves=False)
    before = tree(calib)
    for target in (calib / "take.json", calib / "cal.json", calib / "journal" / "cal.json"):
        line = one_error_line(*run_cli("calibrate", calib, "-o", target)[::2], "calibrate")
        assert "take" in line
    assert tree(calib) == before


def test_2_beside_outputs_replace_only_their_own_and_are_listed(tmp_path, run_cli):
    walk = shutil.copy(WALK, tmp_path / "walk.bvh")
    mine = tmp_path / "X.json"
    mine.write_text('{"the": "user\'s own"}\n')
    line = one_error_line(*run_cli("analyze", walk, "-o", tmp_path / "X.csv")[::2], "analyze")
    assert "X.json" in line and "move that file" in line
    assert mine.read_text() == '{"the": "user\'s own"}\n' and not (tmp_path / "X.csv").exists()
    mine.unlink()
    rc, _, err = run_cli("analyze", walk, "-o", tmp_path / "X.csv")
    assert rc == 0, err
    rc, _, err = run_cli("analyze", walk, "-o", tmp_path / "X.csv")  # its own JSON: replaced
    assert rc == 0, err
    assert json.loads((tmp_path / "X.json").read_text())["format"] == "impress-features/1"
    rc, out, _ = run_cli("analyze", "--help")
    out = " ".join(out.split())
    assert "FEATURES.json beside it" in out and "TRENDS.json beside it" in out


CESIUM = PACKAGE_DATA / "characters" / "CesiumMan" / "CesiumMan.gltf"


def test_2_a_character_replaces_only_its_own_textures_and_animation_layers(tmp_path, run_cli):
    gltf = shutil.copy(CESIUM, tmp_path / "CesiumMan.gltf")
    out = tmp_path / "C.usda"
    rc, _, err = run_cli("character", "import", gltf, "-o", out)
    assert rc == 0, err
    made = tree(tmp_path)
    anim, [texture] = tmp_path / "C.animation_0.usdc", list((tmp_path / "textures").iterdir())
    assert anim.is_file()
    rc, _, err = run_cli("character", "import", gltf, "-o", out)  # its own files: replaced (the same)
    assert rc == 0, err
    assert tree(tmp_path) == made
    for theirs in (anim, texture):  # a file of the user's at one of those names: refused, nothing written
        saved = theirs.read_bytes()
        theirs.write_bytes(b"the user's own\n")
        out.unlink(missing_ok=True)  # (no asset there that records them as its own)
        line = one_error_line(*run_cli("character", "import", gltf, "-o", out)[::2], "character")
        assert theirs.name in line and "not written by impress" in line
        assert theirs.read_bytes() == b"the user's own\n" and not out.exists()
        theirs.write_bytes(saved)
    rc, _, err = run_cli("character", "import", gltf, "-o", out)
    assert rc == 0, err
    mannequin_anim = tmp_path / "M.walk.usdc"  # the mannequin's motion layer: the same rule
    mannequin_anim.write_text("mine\n")
    walk = shutil.copy(WALK, tmp_path / "walk.bvh")
    line = one_error_line(*run_cli("character", "mannequin", walk, "-o", tmp_path / "M.usda")[::2], "character")
    assert "M.walk.usdc" in line and mannequin_anim.read_text() == "mine\n"
    rc, out_text, _ = run_cli("character", "import", "--help")
    assert "animation>.usdc beside it" in " ".join(out_text.split())


def test_2_retarget_keeps_the_map_it_was_given_and_a_users_file_beside(tmp_path, run_cli):
    walk, sad = shutil.copy(WALK, tmp_path / "walk.bvh"), shutil.copy(SAD, tmp_path / "sad.bvh")
    out = tmp_path / "R.usdc"
    rc, _, err = run_cli("retarget", walk, "--to", sad, "-o", out)
    assert rc == 0, err
    edited = out.with_name("R.map.toml")
    edited.write_text(edited.read_text() + "# the user's note\n")
    before = edited.read_bytes()
    rc, _, err = run_cli("retarget", walk, "--to", sad, "--map", edited, "-o", out)  # edited, passed back
    assert rc == 0, err
    assert edited.read_bytes() == before
    edited.write_text("[joints]\n")  # a map of the user's that impress did not write, at OUT.map.toml
    line = one_error_line(*run_cli("retarget", walk, "--to", sad, "-o", out)[::2], "retarget")
    assert "R.map.toml" in line and edited.read_text() == "[joints]\n"
    rc, out_text, _ = run_cli("retarget", "--help")
    assert "OUT.map.toml beside it" in " ".join(out_text.split())


def test_2_outputs_must_have_their_documented_extension(tmp_path, run_cli):
    walk = shutil.copy(WALK, tmp_path / "walk.bvh")
    for argv, word in ((("analyze", walk, "-o", tmp_path / "f.txt"), ".csv"),
                       (("analyze", walk, "-o", tmp_path / "f.csv", "--plot", tmp_path / "p.jpg"), ".png"),
                       (("calibrate", tmp_path, "-o", tmp_path / "cal.usda"), ".json"),
                       (("ingest", walk, "-o", tmp_path / "w.bvh"), ".usdc")):
        assert word in one_error_line(*run_cli(*argv)[::2], argv[0])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.bvh"]


_KILL_AT_FIRST_COMMIT = """
import os, signal, sys
from impress.batch import store
commit = store.TaskStore.commit
def killed(self, key, record, files):  # the variant's layer is in place; its record is not yet
    if record.get("stage") == "variant":
        os.kill(os.getpid(), signal.SIGKILL)
    return commit(self, key, record, files)
store.TaskStore.commit = killed
from impress.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_1_a_build_killed_before_its_record_knows_its_layer_as_its_own(tmp_path, run_cli):
    """SIGKILL between a layer's rename into place and its record's commit: the layer is the build's
    (its intent, recorded before any write, says so), so the next build replaces it and finishes."""
    lib, s = tmp_path / "L", spec(tmp_path)
    r = subprocess.run([sys.executable, "-c", _KILL_AT_FIRST_COMMIT, "library", str(s), "-o", str(lib),
                        "--scheduler", "serial", "--quiet", "--no-features"], capture_output=True, text=True)
    assert r.returncode == -signal.SIGKILL, r.stderr
    made = [p.name for p in (lib / "variants").glob("*.usdc")]
    assert made and not list((lib / ".impress" / "done").glob("*.json"))  # on disk, unrecorded
    assert set(json.loads((lib / ".impress" / "intent.json").read_text())["paths"]) >= {f"variants/{m}" for m in made}
    rc, _, err = library(run_cli, s, lib)
    assert rc == 0, err
    assert not (lib / ".impress" / "intent.json").exists()  # everything it listed is recorded now
    mine = lib / "variants" / "sad_p100.usdc"
    mine.write_text("the user's\n")  # where no build intended to write: still refused
    line = one_error_line(*library(run_cli, spec(tmp_path, weights=(0.5, 1.0)), lib)[::2], "library")
    assert "sad_p100.usdc" in line and mine.read_text() == "the user's\n"


# ---- 3. owned files are never opened through links ---------------------------------------------------------
def test_3_a_lock_that_is_a_link_is_refused(tmp_path, run_cli):
    outside = tmp_path / "outside.txt"
    outside.write_text("precious\n")
    lib = tmp_path / "L"
    (lib / ".impress").mkdir(parents=True)
    (lib / ".impress" / "lock").symlink_to(outside)
    line = one_error_line(*library(run_cli, spec(tmp_path), lib)[::2], "library")
    assert "lock" in line and "symbolic link" in line
    assert outside.read_text() == "precious\n"
    assert not (lib / "variants").exists()


def test_3_create_owned_does_not_follow_links_and_takes_what_is_there(tmp_path):
    from impress.atomic import create_owned
    from impress.errors import InputError

    target = tmp_path / "target"
    target.write_text("x")
    (tmp_path / "link").symlink_to(target)
    with pytest.raises(InputError, match="symbolic link"):
        create_owned(tmp_path / "link")
    fd = create_owned(tmp_path / "new")
    os.close(fd)
    assert (tmp_path / "new").is_file() and not (tmp_path / "new").is_symlink()
    assert target.read_text() == "x"


def test_3_folders_the_library_makes_are_not_links(tmp_path, run_cli):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    lib = tmp_path / "L"
    lib.mkdir()
    (lib / "variants").symlink_to(elsewhere)
    line = one_error_line(*library(run_cli, spec(tmp_path), lib)[::2], "library")
    assert "variants" in line
    assert list(elsewhere.iterdir()) == []


# ---- 4. names that become paths are checked where library.json is read ---------------------------------------
def test_4_review_of_a_library_json_naming_outside_is_refused(tmp_path, run_cli):
    """(Fixed by issue 14's manifest checks; kept here as the issue's reproduction.)"""
    lib = tmp_path / "deep" / "a" / "b" / "L"
    rc, _, err = library(run_cli, spec(tmp_path), lib)
    assert rc == 0, err
    doc = json.loads((lib / "library.json").read_text())
    doc["variants"][1]["name"] = "../../../../PWNED_rv"
    (lib / "library.json").write_text(json.dumps(doc))
    before = tree(tmp_path)
    line = one_error_line(*run_cli("review", lib)[::2], "review")
    assert "library.json" in line and "variants[1].name" in line
    assert tree(tmp_path) == before


# ---- 5. nonsense is refused; outputs are finite -------------------------------------------------------------
def test_5_weights_outside_the_documented_range_are_refused(tmp_path, run_cli):
    """(-w=-1e6 was fixed by issue 14's WEIGHT_LIMIT; kept here as the issue's reproduction.)"""
    for w in ("-w=-1e6", "-w=1e6", "-w=10.5"):
        line = one_error_line(*run_cli("blend", WALK, SAD, w, "-o", tmp_path / "x.usdc")[::2], "blend")
        assert "outside the range -10 .. 10" in line
    assert list(tmp_path.iterdir()) == []


def test_5_huge_bvh_values_are_refused_naming_the_line(tmp_path, run_cli):
    text = WALK.read_text()
    head, _, body = text.partition("Frame Time")
    ft, _, frames = body.partition("\n")
    rows = frames.split("\n")
    rows[3] = " ".join(["1e300", *rows[3].split()[1:]])
    bad = tmp_path / "big.bvh"
    bad.write_text(head + "Frame Time" + ft + "\n" + "\n".join(rows))
    line = one_error_line(*run_cli("ingest", bad, "-o", tmp_path / "big.usdc")[::2], "ingest")
    frame_time_line = (head + "Frame Time").count("\n") + 1
    assert f"big.bvh:line {frame_time_line + 4}:" in line and "'1e300' is out of range" in line
    rows[3] = " ".join(["0", "0", "0", "1e7", *rows[3].split()[4:]])  # an angle of 10^7 degrees
    bad.write_text(head + "Frame Time" + ft + "\n" + "\n".join(rows))
    assert "for an angle" in one_error_line(*run_cli("inspect", bad)[::2], "inspect")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.bvh"]


def test_5_extreme_blends_are_finite(tmp_path, run_cli):
    from impress.usd.skel import read_capture_layer

    for w in ("-10", "10"):
        out = tmp_path / f"b{w}.usdc"
        rc, _, err = run_cli("blend", WALK, HAPPY, f"-w={w}", "-o", out)
        assert rc == 0, err
        m = read_capture_layer(out)
        assert np.isfinite(m.translations).all() and np.isfinite(m.rotations).all()


# ---- 6. tracebacks become one line ---------------------------------------------------------------------------
def test_6_a_blend_too_long_to_make_is_refused(tmp_path, run_cli):
    for opt in (("--frames", "100000000000"), ("--out-cycles", "1000000000"), ("--fps", "1e300")):
        one_error_line(*run_cli("blend", WALK, SAD, "-w", "0.5", *opt, "-o", tmp_path / "y.usdc")[::2], "blend")
    assert list(tmp_path.iterdir()) == []


def test_6_render_into_an_existing_file_is_one_line(tmp_path, run_cli):
    existing = tmp_path / "EXISTING"
    existing.write_text("mine\n")
    line = one_error_line(*run_cli("render", WALK, "-o", existing, "--turntable", "1")[::2], "render")
    assert "EXISTING" in line and "not a folder" in line
    assert existing.read_text() == "mine\n"


def test_6_calibrate_on_a_truncated_sensors_npz_is_one_line(tmp_path, run_cli):
    from impress.capture.simulate import write_demo_takes

    calib, _ = write_demo_takes(tmp_path / "takes", WALK, calibration_seconds=2.0, gloves=False)
    npz = calib / "sensors.npz"
    npz.write_bytes(npz.read_bytes()[:5000])
    line = one_error_line(*run_cli("calibrate", calib, "-o", tmp_path / "cal.json")[::2], "calibrate")
    assert "sensors.npz" in line and "truncated" in line
    assert not (tmp_path / "cal.json").exists()


def test_6_a_layer_holding_inf_is_one_line_for_every_reader(tmp_path, run_cli):
    layer = tmp_path / "w.usda"
    rc, _, err = run_cli("ingest", WALK, "-o", layer)
    assert rc == 0, err
    text = layer.read_text()
    at = text.index("(", text.index("0:", text.index("float3[] translations.timeSamples"))) + 1
    bad = tmp_path / "winf.usda"
    bad.write_text(text[:at] + "inf, " + text[at:].split(",", 1)[1])
    for argv in (("render", bad, "-o", tmp_path / "R", "--turntable", "1", "--size", "16x16"),
                 ("inspect", bad), ("analyze", bad), ("ingest", bad, "-o", tmp_path / "x.usdc")):
        line = one_error_line(*run_cli(*argv)[::2], argv[0])
        assert "winf.usda" in line and "not finite" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.usda", "winf.usda"]


def test_6_a_crate_whose_table_of_contents_is_damaged_is_one_line(tmp_path, run_cli):
    """One byte of a .usdc's section count: USD would claim memory for the count (22 GB for this one)
    before failing; the table of contents is checked against the file's size first."""
    layer = tmp_path / "w.usdc"
    rc, _, err = run_cli("ingest", WALK, "-o", layer)
    assert rc == 0, err
    data = bytearray(layer.read_bytes())
    toc = struct.unpack("<q", data[16:24])[0]
    data[toc + 3] = 0x2C  # the count's fourth byte: 738 million sections
    layer.write_bytes(bytes(data))
    for cmd in ("inspect", "analyze"):
        args = (cmd, layer) if cmd == "inspect" else (cmd, layer, "-o", tmp_path / "f.csv")
        assert "table of contents" in one_error_line(*run_cli(*args)[::2], cmd)


def _run(args, **kw):
    return subprocess.run([sys.executable, "-m", "impress.cli", *map(str, args)], capture_output=True, text=True,
                          **kw)


def _limit_file_size(limit: int):
    def apply():
        import resource

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # the write fails with EFBIG instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return apply


def test_6_a_write_that_fails_is_one_line_naming_the_destination(tmp_path):
    """A file-size limit (RLIMIT_FSIZE) makes the layer's write fail midway, as a full disk does: one
    line naming the output (not its temporary), exit 2, nothing left behind."""
    out = tmp_path / "out" / "w.usdc"
    out.parent.mkdir()
    r = _run(["ingest", WALK, "-o", out], preexec_fn=_limit_file_size(32 * 1024))
    line = one_error_line(r.returncode, r.stderr, "ingest")
    assert f"{out}: " in line and "impress-tmp" not in line and "too large" in line.lower()
    assert list(out.parent.iterdir()) == []


def test_6_ingest_onto_a_full_disk_is_one_line(tmp_path):
    """ENOSPC itself, on a 64 KB tmpfs mounted in a private mount namespace (skipped where the machine
    allows no namespace)."""
    mnt = tmp_path / "tiny"
    mnt.mkdir()
    probe = subprocess.run(["unshare", "-rm", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("no user and mount namespaces here (unshare -rm)")
    script = (f"mount -t tmpfs -o size=64k tmpfs {mnt} && {sys.executable} -m impress.cli ingest {WALK} "
              f"-o {mnt}/w.usdc; echo rc=$?; ls -a {mnt}")
    r = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True)
    assert "rc=2" in r.stdout, (r.stdout, r.stderr)
    line = one_error_line(2, r.stderr, "ingest")
    assert f"{mnt}/w.usdc: " in line and "No space left on device" in line
    assert r.stdout.split("rc=2", 1)[1].split() == [".", ".."]  # nothing left on the full disk


# ---- 7. a damaged journal is read past its damage --------------------------------------------------------------
@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A real take recorded from the Flock emulator through the recorder (4 sensors, about 400 frames)."""
    from impress.capture.emulators.flock import FlockEmulator
    from impress.capture.recorder import BodyOptions, record_take
    from impress.capture.records import INCH
    from impress.capture.session import stage_poses
    from impress.formats.bvh import read_bvh

    motion = read_bvh(bvh_file("bandai/dataset-1_walk_happy_001.bvh"))
    names, pos, rot, _ = stage_poses(motion, 100.0, 4, seed=2, gloves=(), transmitter="centre")
    keep = np.all(np.abs(pos) < 140 * INCH, axis=(1, 2))
    out = tmp_path_factory.mktemp("take") / "take"
    em = FlockEmulator(pos[keep][:400], rot[keep][:400], rate=100.0, ert=True, clock_scale=5.0).start()
    try:
        take = record_take(out, BodyOptions(em.address, sensors=4, pos_scale_in=144.0, settle_s=0.0), duration=0.8,
                           progress=False)
    finally:
        em.stop()
    return out, take.num_frames


def _blocks(path: Path) -> list[tuple[int, int]]:
    from impress.capture.journal import _HEAD, MAGIC

    raw, pos, out = path.read_bytes(), len(MAGIC), []
    while pos + _HEAD.size <= len(raw):
        _, _, length = _HEAD.unpack_from(raw, pos)
        out.append((pos, length))
        pos += _HEAD.size + length
    return out


@pytest.mark.parametrize("damage", ["length", "kind", "time"])
def test_7_replay_resynchronises_past_a_damaged_block_and_says_so(recorded, tmp_path, run_cli, damage):
    src, frames = recorded
    take = tmp_path / "take"
    shutil.copytree(src, take)
    journal = take / "journal" / "body.bin"
    blocks = _blocks(journal)
    at, length = blocks[len(blocks) // 2]
    raw = bytearray(journal.read_bytes())
    if damage == "length":
        struct.pack_into("<I", raw, at + 9, 0x7FFFFFFF)
    elif damage == "kind":
        raw[at] = ord("X")
    else:
        struct.pack_into("<d", raw, at + 1, float("nan"))
    journal.write_bytes(bytes(raw))
    rc, out, err = run_cli("capture", "--replay", take)
    assert rc == 0, err
    got = json.loads((take / "take.json").read_text())
    assert got["frames"] >= frames - 2  # the damaged block's record(s) at most, not half the take
    body = got["capture"]["body"]
    assert body["journal_damaged_at"] == [at] and body["journal_damaged_bytes"] >= 13
    assert f"journal damage skipped: body {body['journal_damaged_bytes']} bytes at byte {at}" in out


def test_7_a_torn_last_block_is_not_damage(recorded, tmp_path, run_cli):
    src, frames = recorded
    take = tmp_path / "take"
    shutil.copytree(src, take)
    journal = take / "journal" / "body.bin"
    journal.write_bytes(journal.read_bytes()[:-7])  # power lost in the middle of the last write
    rc, out, err = run_cli("capture", "--replay", take)
    assert rc == 0, err
    assert "journal damage" not in out
    assert "journal_damaged_bytes" not in json.loads((take / "take.json").read_text())["capture"]["body"]


# ---- 8. smaller ---------------------------------------------------------------------------------------------------
def test_8_bad_input_files_in_a_spec_are_one_line_up_front_naming_the_key(tmp_path, run_cli):
    """(Fixed by issue 14's check_inputs; kept here as the issue's reproduction.)"""
    bad = tmp_path / "bad.bvh"
    bad.write_text("garbage\n")
    s = spec(tmp_path, impressions={"sad": bad})
    line = one_error_line(*library(run_cli, s, tmp_path / "L")[::2], "library")
    assert "spec.toml:impressions.sad:" in line
    assert not (tmp_path / "L").exists()


def test_8_a_library_input_where_the_library_writes_is_refused(tmp_path, run_cli):
    lib = tmp_path / "L"
    (lib / "variants").mkdir(parents=True)
    inside = shutil.copy(SAD, lib / "variants" / "sad.bvh")
    line = one_error_line(*library(run_cli, spec(tmp_path, impressions={"sad": inside}), lib)[::2], "library")
    assert "impressions.sad" in line and "where the library writes" in line


def test_8_fps_zero_and_argparse_errors_are_one_line(tmp_path, run_cli):
    """(--fps 0 and argparse's several lines were fixed by issue 14's options and Parser.error.)"""
    for argv in (("blend", WALK, SAD, "-w", "0.5", "--fps", "0", "-o", tmp_path / "x.usdc"),
                 ("blend", WALK, SAD, "-w", "0.5", "--fps", "1e9", "-o", tmp_path / "x.usdc"),
                 ("blend", WALK, "--no-such-option"), ("render",), ("analyze", WALK, "--units", "furlong")):
        one_error_line(*run_cli(*argv)[::2], argv[0])
    layer = tmp_path / "w.usda"
    assert run_cli("ingest", WALK, "-o", layer)[0] == 0
    zero = tmp_path / "zero.usda"
    zero.write_text(layer.read_text().replace("timeCodesPerSecond = 30", "timeCodesPerSecond = 0"))
    assert "timeCodesPerSecond" in one_error_line(*run_cli("inspect", zero)[::2], "inspect")


def test_8_a_failed_capture_leaves_no_folder_behind(tmp_path, run_cli):
    out = tmp_path / "take"
    for _ in range(2):  # the second attempt is not blocked by the first
        line = one_error_line(*run_cli("capture", "--body", "socket://127.0.0.1:1", "--timeout", "0.2", "-o",
                                       out)[::2], "capture")
        assert "cannot open port" in line
        assert not out.exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("n\n")
    one_error_line(*run_cli("capture", "--body", "socket://127.0.0.1:1", "--timeout", "0.2", "-o", mine)[::2],
                   "capture")
    assert tree(mine) == {"notes.txt": hashlib.sha256(b"n\n").hexdigest()}


def test_8_a_missing_payload_is_one_line(tmp_path, run_cli):
    lib = tmp_path / "L"
    rc, _, err = library(run_cli, spec(tmp_path), lib)
    assert rc == 0, err
    (lib / "variants" / "sad_p050.usdc").unlink()
    for argv in (("render", lib / "walker.usda", "--variant", "impression=sad_p050", "-o", tmp_path / "R",
                  "--turntable", "1", "--size", "16x16"), ("analyze", lib / "walker.usda")):
        line = one_error_line(*run_cli(*argv)[::2], argv[0])
        assert "sad_p050.usdc" in line and "payload" in line
    assert not (tmp_path / "R").exists()


def test_8_a_sigkilled_ingest_leaves_a_temporary_that_the_next_run_sweeps(tmp_path):
    from impress.atomic import temp_owner

    long = tmp_path / "long.bvh"
    text = WALK.read_bytes()
    head, _, body = text.partition(b"MOTION")
    rows = [r for r in body.split(b"\n")[3:] if r.strip()]
    long.write_bytes(head + b"MOTION\nFrames: %d\nFrame Time: 0.0333333\n" % (len(rows) * 60) + b"\n".join(rows * 60))
    out = tmp_path / "out"
    out.mkdir()
    (out / ".mine").write_text("a dot-file of the user's\n")
    proc = subprocess.Popen([sys.executable, "-m", "impress.cli", "ingest", str(long), "-o", str(out / "w.usdc")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(temp_owner(p.name) for p in out.iterdir()):
        assert proc.poll() is None, "ingest finished before it could be killed"
        time.sleep(0.005)
    proc.kill()
    proc.wait()
    left = [p for p in out.iterdir() if temp_owner(p.name)]
    assert len(left) == 1 and not (out / "w.usdc").exists()
    r = _run(["ingest", WALK, "-o", out / "w.usdc"])
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == [".mine", "w.usdc"]
