"""library.json through its one module (impress.batch.manifest): a real library's document reads back as
written, and a document whose names would become paths outside the library folder (`../../x`, `/x`) is
refused where it is read, by the manifest itself and so by the review page and the analysis, in one line
naming the file and the key, before anything is read or written on its word."""

from __future__ import annotations

import json
import shutil

import pytest
from impress.batch import manifest
from impress.errors import InputError
from impress.sample_data import PACKAGE_DATA

SMALL = PACKAGE_DATA / "library" / "small.toml"


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from impress.batch.library import build_library

    out = tmp_path_factory.mktemp("lib") / "walker"
    build_library(SMALL, out, scheduler="serial", render=False, features=False, progress=False)
    return out


def test_a_library_reads_back_as_written(built, tmp_path):
    lib = manifest.read_library(built)
    doc = json.loads((built / "library.json").read_text())
    assert doc["format"] == manifest.FORMAT == "impress-library/1"
    assert lib.name == "walker" and lib.root_path == built / "walker.usda" and lib.units == "cm"
    assert [v.name for v in lib.variants] == [v["name"] for v in doc["variants"]]
    mix = lib.variant("bittersweet")
    assert mix.kind == "mix" and mix.impressions == ["sad", "happy"] and mix.weights == [0.5, 0.3]
    assert lib.variant("sad_p050").weight == 0.5 and lib.variant("sad_p050").impression == "sad"
    assert lib.layer_path(mix) == (built / "variants" / "bittersweet.usdc").resolve()
    assert sorted(lib.inputs) == ["happy", "sad", "standard"]
    assert "run" not in manifest.content(lib) and manifest.content(lib)["variants"] == doc["variants"]
    # written again through the module: the same text
    copy = tmp_path / "copy"
    copy.mkdir()
    manifest.write_library(copy, {k: v for k, v in doc.items() if k != "format"})
    assert (copy / "library.json").read_text() == (built / "library.json").read_text()


def _edit(doc: dict, key: str, value) -> None:
    """Set doc[key] for a dotted key with [i] indices (variants[2].renders.gif)."""
    parts = key.replace("[", ".[").split(".")
    node = doc
    for part in parts[:-1]:
        node = node[int(part[1:-1])] if part.startswith("[") else node.setdefault(part, {})
    last = parts[-1]
    if last.startswith("["):
        node[int(last[1:-1])] = value
    else:
        node[last] = value


ESCAPES = [
    ("variants[1].name", "../../x"),
    ("variants[1].layer", "../../x"),
    ("variants[1].layer", "/etc/passwd"),
    ("variants[2].layer", "variants/../../x.usdc"),
    ("variants[1].clip_files", ["variants/ok.usdc", "../x.usdc"]),
    ("variants[1].renders", {"frames": ["renders/a/frame_0000.png"], "gif": "../../x.gif"}),
    ("variants[1].renders", {"frames": ["../renders/frame_0000.png"], "gif": "renders/a.gif"}),
    ("variants[1].impressions", ["../sad"]),
    ("root", "../walker.usda"),
    ("name", "../walker"),
    ("licenses", [{"path": "../../LICENSE", "source": "x"}]),
]


def _named(key: str, value) -> str:
    """The key the refusal names: down to the list item that holds the bad path."""
    if key.endswith("clip_files"):
        return key + "[1]"
    if key.endswith("renders"):
        return key + (".gif" if value["gif"].startswith("..") else ".frames[0]")
    if key.endswith("impressions"):
        return key + "[0]"
    if key == "licenses":
        return "licenses[0].path"
    return key


@pytest.mark.parametrize("key,value", ESCAPES, ids=[f"{k}={v}" for k, v in ESCAPES])
def test_a_name_that_would_escape_the_library_is_refused(built, tmp_path, key, value):
    lib = tmp_path / "lib"
    shutil.copytree(built, lib)
    doc = json.loads((lib / "library.json").read_text())
    _edit(doc, key, value)
    (lib / "library.json").write_text(json.dumps(doc))
    with pytest.raises(InputError) as info:
        manifest.read_library(lib)
    msg = str(info.value)
    assert msg.startswith(f"{lib / 'library.json'}:{_named(key, value)}: "), msg
    assert "\n" not in msg
    with pytest.raises(ValueError, match="would not read back"):  # nor is such a document written
        manifest.write_library(tmp_path, doc)


def test_review_and_analysis_refuse_it_in_one_line_and_write_nothing(built, tmp_path, run_cli):
    lib = tmp_path / "lib"
    shutil.copytree(built, lib)
    doc = json.loads((lib / "library.json").read_text())
    doc["variants"][1]["name"] = "../../x"
    (lib / "library.json").write_text(json.dumps(doc))
    rc, out, err = run_cli("review", lib, "-o", tmp_path / "review")
    assert rc == 2 and out == ""
    assert err == f"impress review: error: {lib / 'library.json'}:variants[1].name: '../../x' is not a name " \
                  "(letters, digits and _, not starting with a digit)\n"
    assert not (tmp_path / "review").exists()
    rc, out, err = run_cli("analyze", lib, "-o", tmp_path / "features.csv")
    assert rc == 2 and err.count("\n") == 1 and f"{lib / 'library.json'}:variants[1].name:" in err
    assert not (tmp_path / "features.csv").exists()
