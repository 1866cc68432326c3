"""Impression libraries built on a real Dask LocalCluster (one cluster shared by this module) from real
Bandai walks with the real blend: the root lists exactly the spec's variants, each selection gives its
layer's animation, ImpressionAPI carries the spec's weights, library.json says what was made from
what, a rerun redoes nothing, a failing variant is reported by name while the others finish, and
value-clipped variants read back exactly the monolithic ones."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from impress.batch.graph import dask_client
from impress.batch.library import LibraryIncomplete, build_library
from impress.batch.spec import load_spec
from impress.batch.store import sha256_file
from impress.sample_data import PACKAGE_DATA
from impress.usd import skel, variants
from impress.usd.impression import read_impression
from pxr import Sdf, Usd

DATA = PACKAGE_DATA  # the bundled copies (impress/data)
SMALL = DATA / "library" / "small.toml"
ANIM = "/walker/Skeleton/Animation"


@pytest.fixture(scope="module")
def client():
    with dask_client(None, 2) as c:
        yield c


@pytest.fixture(scope="module")
def library(client, tmp_path_factory):
    out = tmp_path_factory.mktemp("lib") / "walker"
    root = build_library(SMALL, out, client=client, render=False, progress=False)
    return out, root


def files_state(folder: Path) -> dict[str, tuple[int, int]]:
    return {p.relative_to(folder).as_posix(): (p.stat().st_ino, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file() and ".impress" not in p.parts}


def test_root_lists_exactly_the_spec_variants(library):
    out, root = library
    spec = load_spec(SMALL)
    assert root == out / "walker.usda"
    stage = Usd.Stage.Open(str(root), Usd.Stage.LoadNone)
    assert sorted(variants.list_variants(stage)) == sorted(v.name for v in spec.variants)
    assert sorted(variants.list_variants(stage)) == sorted(
        ["standard", "sad_m050", "sad_p050", "sad_p100", "happy_m050", "happy_p050", "happy_p100", "bittersweet"])
    assert variants.selected_variant(stage) == "standard"
    # LoadNone: the root alone, no variant layer opened, no animation data
    assert [lyr.identifier for lyr in stage.GetUsedLayers() if not lyr.anonymous] == [str(root)]
    assert not stage.GetPrimAtPath(ANIM).GetAttribute("rotations").HasValue()


def test_each_selection_gives_its_layer_and_weights(library):
    out, root = library
    spec = load_spec(SMALL)
    frames = set()
    for v in spec.variants:
        stage = variants.open_root(root, v.name)
        composed = skel.read_capture_layer(stage)
        layer = skel.read_capture_layer(out / "variants" / f"{v.name}.usdc")
        np.testing.assert_array_equal(composed.rotations, layer.rotations)
        np.testing.assert_array_equal(composed.translations, layer.translations)
        frames.add(composed.num_frames)
        info = read_impression(stage.GetPrimAtPath(ANIM))
        assert info["names"] == list(v.impressions) and info["weights"] == list(v.weights), v.name
        if v.kind != "standard":
            assert info["standard_frequency"] > 0 and info["frequency"] > 0
            assert (out / "variants" / info["standard"]).resolve() == spec.standard
    assert len(frames) > 2  # the blends really differ (tempo follows the weights)
    # extrapolating sad (a slower walk) the other way speeds the walk up; further towards sad slows it
    f = {}
    for v in ("sad_m050", "sad_p050", "sad_p100"):
        stage = variants.open_root(root, v)  # kept alive while its prims are read
        f[v] = read_impression(stage.GetPrimAtPath(ANIM))["frequency"]
    assert f["sad_m050"] > f["sad_p050"] > f["sad_p100"]


def test_library_json_says_what_was_made_from_what(library):
    out, root = library
    doc = json.loads((out / "library.json").read_text())
    spec = load_spec(SMALL)
    assert doc["format"] == "impress-library/1" and doc["name"] == "walker" and doc["root"] == "walker.usda"
    assert set(doc["inputs"]) == {"standard", "sad", "happy"}
    for key, entry in doc["inputs"].items():
        assert entry["sha256"] == sha256_file(entry["path"]) and Path(entry["path"]) == spec.input_path(key)
    assert [v["name"] for v in doc["variants"]] == [v.name for v in spec.variants]
    for entry in doc["variants"]:
        layer = out / entry["layer"]
        assert entry["layer"] == f"variants/{entry['name']}.usdc"
        assert entry["sha256"] == sha256_file(layer)
        motion = skel.read_capture_layer(layer)
        assert entry["frames"] == motion.num_frames and entry["fps"] == motion.fps == 30.0
        assert entry["fundamental_hz"] > 0 and entry["fundamental_hz_standard"] > 0
        assert isinstance(entry["clamped"], int) and entry["clipped"] is False
    mix = next(v for v in doc["variants"] if v["name"] == "bittersweet")
    assert mix["kind"] == "mix" and mix["impressions"] == ["sad", "happy"] and mix["weights"] == [0.5, 0.3]
    assert doc["failed"] == []
    lic = DATA / "bvh" / "bandai" / "LICENSE-dataset-1-CC-BY-NC-4.0.txt"
    assert [x["path"] for x in doc["licenses"]] == [f"licenses/{lic.name}"]
    assert (out / "licenses" / lic.name).read_bytes() == lic.read_bytes()


def test_library_writes_the_features_of_every_variant_and_original(library):
    out, _ = library
    from impress.analysis import read_table

    rows = {r["variant"]: r for r in read_table(out / "features.json")}
    spec = load_spec(SMALL)
    assert set(rows) == {v.name for v in spec.variants} | {f"original:{k}" for k in ("standard", "sad", "happy")}
    recorded = {v["name"]: v for v in json.loads((out / "library.json").read_text())["variants"]}
    for name, v in recorded.items():  # the analysis measures what the blend recorded
        assert rows[name]["input"] == "walker.usda"  # library files named relative to the library
        assert rows[name]["fundamental_hz"] == pytest.approx(v["fundamental_hz"], rel=0.01)
    assert (out / "features.csv").read_text().startswith("input,")


def test_rerun_redoes_nothing(library, client, capsys):
    out, root = library
    before = files_state(out)
    build_library(SMALL, out, client=client, render=False)
    after = files_state(out)
    assert {k: v for k, v in after.items() if k != "library.json" and k != "walker.usda"} == \
        {k: v for k, v in before.items() if k != "library.json" and k != "walker.usda"}
    assert "9/9 done (9 already done)" in capsys.readouterr().err  # 8 layers and the features table
    assert json.loads((out / "library.json").read_text())["run"]["reused"] == 8


def test_a_new_weight_makes_only_the_new_variant(library, client, tmp_path):
    out, _ = library
    copy = tmp_path / "walker"
    shutil.copytree(out, copy)
    spec = tmp_path / "spec.toml"
    spec.write_text(SMALL.read_text().replace("weights = [-0.5, 0.5, 1.0]", "weights = [-0.5, 0.5, 1.0, 1.5]")
                    .replace('"../bvh/', f'"{(DATA / "bvh").resolve()}/'))
    before = files_state(copy)
    build_library(spec, copy, client=client, render=False, progress=False)
    after = files_state(copy)
    new = sorted(k for k in after if k not in before)
    assert new == ["variants/happy_p150.usdc", "variants/sad_p150.usdc"]
    assert all(after[k] == before[k] for k in before if k.startswith("variants/"))
    assert "sad_p150" in variants.list_variants(variants.open_root(copy / "walker.usda", load=False))
    # and back: the variants the spec no longer has are removed, nothing else is touched
    spec.write_text(SMALL.read_text().replace('"../bvh/', f'"{(DATA / "bvh").resolve()}/'))
    build_library(spec, copy, client=client, render=False, progress=False)
    again = files_state(copy)
    assert sorted(k for k in after if k not in again) == new
    assert all(again[k] == before[k] for k in before if k.startswith("variants/"))
    assert "sad_p150" not in variants.list_variants(variants.open_root(copy / "walker.usda", load=False))


def test_failing_variant_is_reported_by_name_and_the_others_finish(client, tmp_path):
    """An impression whose skeleton does not match the standard's (a CMU take against Bandai walks)
    fails its blends, reported by variant name; every other variant is made and in the root."""
    spec = tmp_path / "spec.toml"
    spec.write_text(f"""
name = "walker"
standard = "{DATA / 'bvh/bandai/dataset-1_walk_normal_001.bvh'}"
weights = [0.5, 1.0]
[impressions]
sad = "{DATA / 'bvh/bandai/dataset-1_walk_sad_001.bvh'}"
odd = "{DATA / 'bvh/cmu/131_01.bvh'}"
[[mix]]
name = "oddmix"
weights = {{ sad = 0.5, odd = 0.5 }}
""")
    out = tmp_path / "lib"
    with pytest.raises(LibraryIncomplete) as info:
        build_library(spec, out, client=client, render=False, progress=False)
    assert set(info.value.failures) == {"odd_p050", "odd_p100", "oddmix"}
    assert all(msg for msg in info.value.failures.values())
    root = out / "walker.usda"
    assert sorted(variants.list_variants(variants.open_root(root, load=False))) == ["sad_p050", "sad_p100",
                                                                                    "standard"]
    doc = json.loads((out / "library.json").read_text())
    assert sorted(f["name"] for f in doc["failed"]) == ["odd_p050", "odd_p100", "oddmix"]
    assert not (out / "variants" / "odd_p050.usdc").exists()


def test_cli_reports_failures_with_status_1(client, tmp_path, run_cli):
    spec = tmp_path / "spec.toml"
    spec.write_text(f"""
name = "walker"
standard = "{DATA / 'bvh/bandai/dataset-1_walk_normal_001.bvh'}"
weights = [0.5]
[impressions]
odd = "{DATA / 'bvh/cmu/131_01.bvh'}"
""")
    rc, out, err = run_cli("library", spec, "-o", tmp_path / "lib", "--scheduler", "serial", "--quiet")
    assert rc == 1
    assert "odd_p050: failed:" in err and "Traceback" not in err


def test_clipped_library_reads_back_the_monolithic_values(library, client, tmp_path):
    out, _ = library
    clipped = tmp_path / "clipped"
    root = build_library(SMALL, clipped, client=client, render=False, progress=False, clip_frames=40)
    doc = json.loads((clipped / "library.json").read_text())
    assert all(v["clipped"] == (v["frames"] > 40) for v in doc["variants"])
    assert sum(v["clipped"] for v in doc["variants"]) >= 6
    for v in doc["variants"]:
        a = skel.read_capture_layer(variants.open_root(root, v["name"]))
        b = skel.read_capture_layer(out / "variants" / f"{v['name']}.usdc")
        np.testing.assert_array_equal(a.rotations, b.rotations, err_msg=v["name"])
        np.testing.assert_array_equal(a.translations, b.translations, err_msg=v["name"])
        if v["clipped"]:
            for f in v["clip_files"]:
                assert Sdf.Layer.FindOrOpen(str(clipped / f)) is not None
    assert_published(clipped)
    # nothing left over: every file in variants/ belongs to a listed variant
    listed = {v["layer"] for v in doc["variants"]} | {f for v in doc["variants"] for f in v["clip_files"]}
    on_disk = {p.relative_to(clipped).as_posix() for p in (clipped / "variants").rglob("*") if p.is_file()}
    assert on_disk == listed


def test_root_and_variants_pass_usd_validation(library):
    from pxr import UsdValidation

    out, root = library
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    stages = [Usd.Stage.Open(str(root), Usd.Stage.LoadNone)] + [variants.open_root(root, v)
                                                               for v in ("standard", "sad_m050", "bittersweet")]
    for stage in stages:
        errors = [e.GetMessage() for e in UsdValidation.ValidationContext(validators).Validate(stage)
                  if e.GetType() == UsdValidation.ValidationErrorType.Error]
        assert errors == []


def assert_published(out: Path) -> None:
    """Temporaries are private (mkstemp's 0600, mkdtemp's 0700); published outputs are ordinary files."""
    import os

    mask = os.umask(0o022)
    os.umask(mask)
    for p in out.rglob("*"):
        if ".impress" in p.parts:
            continue
        want = (0o777 if p.is_dir() else 0o666) & ~mask
        assert p.stat().st_mode & 0o777 == want, p


def test_outputs_are_readable_by_others(library):
    assert_published(library[0])


def test_a_second_run_on_the_same_folder_is_refused(tmp_path):
    from impress.batch.store import library_lock
    from impress.errors import InputError

    out = tmp_path / "lib"
    with library_lock(out), pytest.raises(InputError, match=r"another impress library run \(pid \d+\)"):
        build_library(SMALL, out, scheduler="serial", render=False, progress=False)
    assert not (out / "variants").exists()


def test_demo_library(client, tmp_path):
    """The demo's library (impress.batch.build_demo_library): the bundled Bandai walks, normal as the
    standard, four impressions at four weights and two mixes, with the data's license (renders are
    exercised by the crash test; here the layers only)."""
    from impress.batch import build_demo_library

    out = tmp_path / "demo"
    root = build_demo_library(out, client=client, render=False, progress=False)
    names = variants.list_variants(variants.open_root(root, load=False))
    assert len(names) == 1 + 4 * 4 + 2 and {"bittersweet", "weary_temper", "tired_p150", "angry_m050"} <= set(names)
    doc = json.loads((out / "library.json").read_text())
    assert sorted(doc["inputs"]) == ["angry", "happy", "sad", "standard", "tired"]
    assert (out / "licenses" / "LICENSE-dataset-1-CC-BY-NC-4.0.txt").is_file()
    tired = skel.read_capture_layer(variants.open_root(root, "tired_p100"))
    assert tired.num_frames > 30 and tired.skeleton.num_joints == 22


def _worker_settings(layer_dir: str) -> dict:
    """Inside a worker: its USD thread limit, and blend_figures over a few blends (layers in a folder
    of its own)."""
    import os

    from pxr import Work
    from test_runtime import blend_figures

    own = os.path.join(layer_dir, str(os.getpid()))
    os.makedirs(own)
    return {"usd_threads": Work.GetConcurrencyLimit(), **blend_figures(own, warm=10, timed=30)}


def test_workers_run_blends_on_one_thread_without_refaulting(client, tmp_path):
    # Dask starts workers with a 64 KiB trim threshold: untuned, every blend re-faulted its arrays.
    for worker, got in client.run(_worker_settings, str(tmp_path)).items():
        assert got["usd_threads"] == 1, worker
        assert got["faults"] < 50, worker
        assert got["cpu_per_wall"] < 1.3, worker  # no other thread of the worker busy beside the task


def _thread_cpus() -> list[list[int]]:
    """Inside a worker: the CPUs each of its threads may run on."""
    import os

    return sorted(sorted(os.sched_getaffinity(int(t))) for t in os.listdir("/proc/self/task"))


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="no CPU affinity calls on this system")
def test_a_local_cluster_of_one_worker_per_cpu_binds_each_to_a_cpu_of_its_own(monkeypatch):
    """One single-threaded worker per usable CPU: every thread of worker i on cpus[i] (also the task
    thread, started after the binding). Fewer workers than CPUs: unbound, free to use any."""
    from impress.batch import graph
    from impress.runtime import usable_cpus

    cpus = usable_cpus()
    if len(cpus) < 2:
        pytest.skip("one CPU: nothing to bind")
    monkeypatch.setattr(graph, "usable_cpus", lambda: cpus[:2])  # the machine as if it had its first 2 CPUs
    with dask_client(None, 2) as c:
        for w in c.scheduler_info()["workers"]:  # a task on each: its task thread exists
            c.submit(len, "started", workers=[w], allow_other_workers=False, pure=False).result()
        names = c.run(lambda dask_worker: dask_worker.name)
        got = {names[w]: threads for w, threads in c.run(_thread_cpus).items()}
    assert got == {i: [[cpus[i]]] * len(got[i]) for i in (0, 1)}
    assert all(len(t) >= 2 for t in got.values())  # event loop and task thread at least
    with dask_client(None, 1) as c:
        (threads,) = c.run(_thread_cpus).values()
    assert threads == [cpus] * len(threads)  # as this process may


def test_blend_chunks_not_queued_are_dealt_over_the_workers_by_thread(client):
    from impress.batch.graph import Task, _dealer, cluster_facts

    threads = cluster_facts(client)["threads"]
    workers = sorted(threads)
    assert list(threads.values()) == [1, 1]
    tasks = [Task(f"k{i}", "variant", f"v{i}", len) for i in range(5)]
    hands = dict(_dealer(threads)("variant", tasks))
    assert sorted(hands) == workers  # 2 single-threaded workers: alternate, in plan order
    assert [t.key for t in hands[workers[0]]] == ["k0", "k2", "k4"]
    assert [t.key for t in hands[workers[1]]] == ["k1", "k3"]
    assert _dealer(threads)("render", tasks) == [(None, tasks)]  # renders: the scheduler's choice
    # Those the scheduler queues get no hint (a hint would make them not root-ish, so not queued).
    hands = dict(_dealer(threads, queued={"k1", "k2"})("variant", tasks))
    assert [t.key for t in hands[None]] == ["k1", "k2"]
    assert [t.key for t in hands[workers[0]]] == ["k0", "k4"] and [t.key for t in hands[workers[1]]] == ["k3"]


def _rootish(prefix: str, dask_scheduler=None) -> dict:
    return {k: dask_scheduler.is_rootish(ts) for k, ts in dask_scheduler.tasks.items() if k.startswith(prefix)}


def test_the_scheduler_queues_the_chunks_the_runner_leaves_unhinted(client, tmp_path):
    """The runner's prediction of which tasks the scheduler queues (and so leaves without placement
    hints) is the scheduler's own: the blend chunks when there are more than twice the cluster's
    threads of them, whatever the number of inputs, but not the standard (one task, placed where its
    inputs are) nor a mix of one variant (a group of its own); in the small library (4 chunks on 2
    threads), none. Without queuing (worker-saturation inf), nothing is predicted queued."""
    from impress.batch.graph import _queued_tasks, cluster_facts, run_dask
    from impress.batch.library import plan_library

    facts = cluster_facts(client)
    assert facts["saturation"] < float("inf")
    spec = tmp_path / "more.toml"
    spec.write_text(SMALL.read_text().replace("weights = [-0.5, 0.5, 1.0]", "weights = [-0.5, 0.5, 1.0, 1.5, 2.0]")
                    .replace('"../', f'"{DATA}/'))
    for path, n_queued in ((SMALL, 0), (spec, 6)):
        plan = plan_library(load_spec(path), tmp_path / path.stem, clip_frames=None, render=False)
        keys_of = {t.key: f"{t.stage}-{t.label}-{t.key[:12]}-x" for t in plan.tasks}
        predicted = _queued_tasks(facts, plan.tasks, keys_of)
        assert len(predicted) == n_queued, path.name
        assert _queued_tasks({**facts, "saturation": float("inf")}, plan.tasks, keys_of) == set()
        seen: dict = {}
        for _task, _result, exc in run_dask(client, plan.tasks):  # ask the scheduler while tasks are alive
            assert exc is None  # (the client holds them all to the end; later graph updates arrive later)
            seen.update(client.run_on_scheduler(_rootish, "variant-"))
        assert len(seen) == sum(1 for t in plan.tasks if t.stage == "variant")
        assert {k for k, rootish in seen.items() if rootish} == {k for k in seen if k.split("-")[-2] in
                                                                 {p[:12] for p in predicted}}, path.name


def test_a_stale_record_is_not_taken_for_this_runs_outcome(library, client, tmp_path):
    """Records are read back from the store instead of fetched from the workers, so one left by an
    earlier run must not pass for this run's: a variant whose layer was damaged is redone, and when
    that fails it is reported failed, not made."""
    out = tmp_path / "walker"
    shutil.copytree(library[0], out)
    layer = out / "variants" / "sad_p050.usdc"
    layer.unlink()
    layer.mkdir()  # the layer cannot be written back under its name now
    (layer / "keep").write_text("")
    with pytest.raises(LibraryIncomplete) as info:
        build_library(SMALL, out, client=client, render=False, progress=False)
    assert list(info.value.failures) == ["sad_p050"]
    assert "sad_p050" not in variants.list_variants(variants.open_root(out / "walker.usda", load=False))
