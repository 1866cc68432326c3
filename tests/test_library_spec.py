"""Library specs: good ones parse into the expected variants; bad ones are refused before any work,
with a message naming the key (and nothing is written)."""

from __future__ import annotations

from decimal import Decimal
from pathlib import Path

import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from impress.batch.spec import load_spec, variant_name
from impress.errors import InputError
from impress.sample_data import PACKAGE_DATA
from impress.spectral import WEIGHT_LIMIT

DATA = PACKAGE_DATA  # the bundled copies (impress/data)
BANDAI = (DATA / "bvh" / "bandai").resolve()


def write_spec(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "lib.toml"
    p.write_text(body.replace("@BANDAI@", str(BANDAI)))
    return p


GOOD = """
name = "walker"
standard = "@BANDAI@/dataset-1_walk_normal_001.bvh"
weights = [-0.5, 0.0, 0.5, 1.0, 1.5]
[impressions]
sad = "@BANDAI@/dataset-1_walk_sad_001.bvh"
happy = "@BANDAI@/dataset-1_walk_happy_001.bvh"
[[mix]]
name = "bittersweet"
weights = { sad = 0.5, happy = 0.3 }
"""


def test_variant_names():
    assert variant_name("sad", 0.5) == "sad_p050"
    assert variant_name("sad", -0.5) == "sad_m050"
    assert variant_name("sad", 1.5) == "sad_p150"
    assert variant_name("sad", 0.0) == "sad_p000"
    assert variant_name("sad", 1.0) == "sad_p100"
    assert variant_name("sad", 0.07) == "sad_p007"
    assert variant_name("sad", -2.25) == "sad_m225"
    assert variant_name("sad", 10.0) == "sad_p1000" and variant_name("sad", -0.0) == "sad_p000"
    # finer weights: their further digits, after the hundredths
    assert variant_name("sad", 0.125) == "sad_p0125"
    assert variant_name("sad", -0.875) == "sad_m0875"
    assert variant_name("sad", 1.25) == "sad_p125"
    assert variant_name("sad", 0.0125) == "sad_p00125"
    assert variant_name("sad", 1 / 3) == "sad_p03333333333333333"


def test_multiples_of_a_hundredth_keep_their_names():
    """Every weight k / 100 in the range is named as before finer weights were allowed."""
    for k in range(-1000, 1001):
        w = k / 100
        assert variant_name("sad", w) == f"sad_{'m' if k < 0 else 'p'}{abs(k):03d}", w


weights = st.floats(min_value=-WEIGHT_LIMIT, max_value=WEIGHT_LIMIT, allow_nan=False)


def _weight_of(name: str) -> float:
    """The weight a name says (the rule of variant_name read backwards): the first three digits are the
    hundredths' whole part (four for 10), the rest further decimals."""
    sign, digits = name[4], name[5:]
    whole, fraction = (digits, "") if digits == "1000" else (digits[:3], digits[3:])
    return float(("-" if sign == "m" else "") + str(Decimal(f"{whole}.{fraction or 0}").scaleb(-2)))


@given(weights, weights)
@example(0.125, 1.25)
@example(0.12, 0.125)
@example(10.0, 1.0)
@example(1.0005, 10.0)
@example(5e-324, 0.0)
@example(-10.0, -2.0)
def test_names_are_unique_readable_and_in_weight_order(a, b):
    na, nb = variant_name("sad", a), variant_name("sad", b)
    assert na.startswith("sad_") and na[4:].replace("m", "p", 1)[1:].isdigit()
    assert _weight_of(na) == a  # readable: the name gives the weight back, exactly
    assert (na == nb) == (a == b)  # unique (0.0 and -0.0 are one weight)
    if 0 <= a < b < 10:
        assert na < nb  # sorted as text, the weights of an impression are in order
    if a < 0 <= b:
        assert na < nb  # negative weights first
    if -10 < a < b < 0:
        assert na > nb  # among them, in order of magnitude (m050 before m100)


def test_good_spec_lists_variants(tmp_path):
    spec = load_spec(write_spec(tmp_path, GOOD))
    names = [v.name for v in spec.variants]
    assert names == ["standard", "sad_m050", "sad_p000", "sad_p050", "sad_p100", "sad_p150",
                     "happy_m050", "happy_p000", "happy_p050", "happy_p100", "happy_p150", "bittersweet"]
    mix = spec.variant("bittersweet")
    assert mix.kind == "mix" and mix.impressions == ("sad", "happy") and mix.weights == (0.5, 0.3)
    assert spec.variant("sad_m050").weights == (-0.5,)
    assert spec.impressions["sad"] == BANDAI / "dataset-1_walk_sad_001.bvh"
    assert spec.render is None and spec.units == "cm"


def test_bundled_specs_parse():
    walker = load_spec(DATA / "library" / "walker.toml")
    assert sorted(walker.impressions) == ["angry", "happy", "sad", "tired"]
    assert len(walker.variants) == 1 + 4 * 4 + 2 and walker.render.turntable == 12
    assert all(p.is_file() for p in walker.impressions.values())
    assert [p.name for p in walker.licenses] == ["LICENSE-dataset-1-CC-BY-NC-4.0.txt", "LICENSE.md"]
    assert walker.character.asset == DATA.resolve() / "characters" / "CesiumMan" / "CesiumMan.gltf"
    from impress.batch import demo_spec

    assert demo_spec() == DATA.resolve() / "library" / "walker.toml"


def test_demo_spec_copy_works_from_anywhere(tmp_path):
    from impress.batch import demo_spec

    copy = demo_spec(tmp_path / "demo")
    assert copy == tmp_path / "demo" / "walker.toml"
    a, b = load_spec(demo_spec()), load_spec(copy)
    assert a.standard == b.standard and a.impressions == b.impressions and a.licenses == b.licenses
    assert a.character == b.character
    assert [v.name for v in a.variants] == [v.name for v in b.variants]
    assert len(load_spec(DATA / "library" / "small.toml").variants) == 8
    quick = load_spec(demo_spec(tmp_path / "quick", fps=3, size=64))  # `impress demo --fps 3 --size 64`
    assert (quick.render.fps, quick.render.size) == (3, (64, 64)) and a.render.size == (256, 256)
    assert [v.name for v in quick.variants] == [v.name for v in a.variants]


def test_relative_paths_and_per_impression_weights(tmp_path):
    (tmp_path / "in").mkdir()
    for style in ("normal", "sad"):
        (tmp_path / "in" / f"{style}.bvh").write_bytes((BANDAI / f"dataset-1_walk_{style}_001.bvh").read_bytes())
    spec = load_spec(write_spec(tmp_path, """
name = "w"
standard = "in/normal.bvh"
weights = [0.5]
[impressions]
sad = { path = "in/sad.bvh", weights = [0.25, 2.0] }
"""))
    assert spec.standard == (tmp_path / "in" / "normal.bvh").resolve()
    assert [v.name for v in spec.variants] == ["standard", "sad_p025", "sad_p200"]


def test_any_weight_in_the_range(tmp_path):
    spec = load_spec(write_spec(tmp_path, GOOD.replace("weights = [-0.5, 0.0, 0.5, 1.0, 1.5]",
                                                       "weights = [0.125, -0.875, 0.0125, 10, -10, 2.5e-7]")))
    sad = [v for v in spec.variants if v.impressions == ("sad",)]
    assert [(v.name, v.weights) for v in sad] == [
        ("sad_p0125", (0.125,)), ("sad_m0875", (-0.875,)), ("sad_p00125", (0.0125,)), ("sad_p1000", (10.0,)),
        ("sad_m1000", (-10.0,)), ("sad_p000000025", (2.5e-7,))]


BAD = [
    # (what, TOML edit applied to GOOD, key named in the message, words in the message)
    ("missing standard file", ('dataset-1_walk_normal_001.bvh', 'nope.bvh'), "standard", "no such file"),
    ("missing impression file", ('dataset-1_walk_sad_001.bvh', 'gone.bvh'), "impressions.sad", "no such file"),
    ("unknown impression in a mix", ("happy = 0.3 }", "angry = 0.3 }"), "mix[0].weights.angry",
     "no impression named 'angry'"),
    ("weight not a number", ("[-0.5, 0.0,", '[-0.5, "lots",'), "weights[1]", "not a number"),
    ("boolean weight", ("[-0.5, 0.0,", "[-0.5, true,"), "weights[1]", "not a number"),
    ("mix weight not a number", ("sad = 0.5,", 'sad = "half",'), "mix[0].weights.sad", "not a number"),
    ("asset name escapes", ('name = "walker"', 'name = "../../etc/walker"'), "name", "escape LIBRARY_DIR"),
    ("mix name escapes", ('name = "bittersweet"', 'name = "../bitter"'), "mix[0].name", "escape LIBRARY_DIR"),
    ("impression name escapes", ('sad = "@', '"../sad" = "@'), "impressions.../sad", "escape LIBRARY_DIR"),
    ("absolute mix name", ('name = "bittersweet"', 'name = "/tmp/x"'), "mix[0].name", "escape LIBRARY_DIR"),
    ("name not an identifier", ('name = "walker"', 'name = "2 walkers"'), "name", "not a valid name"),
    ("unknown key", ('name = "walker"', 'rendr = 3\nname = "walker"'), "rendr", "unknown key"),
    ("repeated weight", ("0.0, 0.5,", "0.5, 0.5,"), "weights[2]", "repeats"),
    ("weight outside the range", ("0.0, 0.5,", "10.5, 0.5,"), "weights[1]", "outside the weights' range -10 .. 10"),
    ("infinite weight", ("0.0, 0.5,", "-inf, 0.5,"), "weights[1]", "not a finite number"),
    ("mix weight outside the range", ("sad = 0.5,", "sad = -12,"), "mix[0].weights.sad", "outside the weights'"),
    ("repeated fine weight", ("0.0, 0.5,", "0.125, 0.1250,"), "weights[2]", "repeats weights[1]"),
    ("name too long for a file", ("0.0, 0.5,", "1e-250, 0.5,"), "weights", "characters long"),
    ("mix named like a variant", ('name = "bittersweet"', 'name = "sad_p050"'), "mix", "both be named"),
    ("mix named standard", ('name = "bittersweet"', 'name = "standard"'), "mix", "both be named"),
    ("not a motion file", ('dataset-1_walk_sad_001.bvh', 'dataset-1_walk_sad_001.json'), "impressions.sad",
     "not a BVH file"),
    ("bad units", ('name = "walker"', 'name = "walker"\nunits = "furlong"'), "units", "unknown unit"),
    ("missing license file", ('name = "walker"', 'name = "walker"\nlicenses = ["LICENSE.txt"]'), "licenses[0]",
     "no such file"),
]


@pytest.mark.parametrize("what,edit,key,words", BAD, ids=[b[0] for b in BAD])
def test_bad_spec_names_the_key(tmp_path, what, edit, key, words):
    old, new = edit
    assert old in GOOD
    path = write_spec(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(InputError) as info:
        load_spec(path)
    msg = str(info.value)
    assert msg.startswith(f"{path.resolve()}:{key}: "), msg
    assert words in msg
    assert "\n" not in msg


def test_bad_render_table(tmp_path):
    path = write_spec(tmp_path, GOOD + "[render]\nturntable = 0\nsize = [256, 256]\n")
    with pytest.raises(InputError, match=r":render\.turntable: 0 is not a positive integer"):
        load_spec(path)
    path = write_spec(tmp_path, GOOD + "[render]\nsize = [256]\n")
    with pytest.raises(InputError, match=r":render\.size: must be \[width, height\]"):
        load_spec(path)
    path = write_spec(tmp_path, GOOD + "[render]\nturntable = 4\nfps = 10\n")
    with pytest.raises(InputError, match=r":render\.fps: is for renders at the motion's time"):
        load_spec(path)


def test_a_spec_asking_for_turntables_keeps_them(tmp_path):
    """[render] alone renders at the motion's time; `turntable = N` (as specs wrote before) N-step turntables."""
    for extra, tempo in (("", True), ("turntable = 4\n", False), ("turntable = 4\ntempo = true\n", True),
                         ("tempo = false\n", False)):
        r = load_spec(write_spec(tmp_path, GOOD + "[render]\n" + extra)).render
        assert (r.tempo, r.turntable) == (tempo, 4 if "turntable" in extra else 12), extra


def test_toml_syntax_error_names_the_line(tmp_path):
    path = write_spec(tmp_path, 'name = "walker\n')
    with pytest.raises(InputError, match=r"not valid TOML: .*line 1"):
        load_spec(path)


def test_cli_refuses_bad_spec_before_any_work(tmp_path, run_cli):
    path = write_spec(tmp_path, GOOD.replace("happy = 0.3 }", "angry = 0.3 }"))
    out = tmp_path / "lib"
    rc, stdout, stderr = run_cli("library", path, "-o", out, "--no-render")
    assert rc == 2
    assert "mix[0].weights.angry" in stderr and "Traceback" not in stderr
    assert len(stderr.strip().splitlines()) == 1
    assert not out.exists()


@pytest.mark.parametrize(("n", "k"), [(25, 5), (3, 3), (1, 1), (7, 2), (100, 16)])
def test_guided_chunks_cover_every_blend_once_largest_first(n, k):
    from impress.batch.library import _guided_bounds

    bounds = _guided_bounds(n, k)
    sizes = [b - a for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]
    assert bounds[0] == 0 and bounds[-1] == n and sum(sizes) == n
    assert sizes == sorted(sizes, reverse=True) and len(sizes) <= k
