"""Build an impression-variant library: spec -> task graph on Dask -> variant layers, asset root, renders,
library.json (its layout: impress.batch.manifest).

    build_library("walker.toml", "lib/")                       # LocalCluster, one worker per CPU
    build_library("walker.toml", "lib/", scheduler="tcp://farm:8786", render=False)

The spec is checked in full first, its inputs loaded and analysed (impress.batch.inputs: InputError
naming the key, before any work), then the folder is locked, temporaries of an interrupted run are
swept, and only the tasks without a valid record run. A failing variant is reported once, with its
name and a one-line reason (its traceback goes to LIB/.impress/build.log), and the others go on; the
root and library.json then list what was made, and LibraryIncomplete says what was not
(`report_failures` prints that for the console).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any, TextIO

from impress.atomic import write_bytes_atomic, write_text_atomic
from impress.batch import graph, manifest
from impress.batch.graph import Ref, RenderJob, Task, VariantJob
from impress.batch.inputs import Inputs, check_inputs
from impress.batch.progress import Progress
from impress.batch.spec import STANDARD, LibrarySpec, load_spec
from impress.batch.store import (
    FEATURES_CODE,
    RENDER_CODE,
    REVIEW_CODE,
    STATE_DIR,
    TaskStore,
    library_lock,
    publish,
    sha256_file,
    sweep_temporaries,
    task_key,
)
from impress.errors import InputError

FORMAT = manifest.FORMAT
SERIAL = "serial"  # scheduler name for an in-process run without Dask (debugging, benchmark baseline)
BUILD_LOG = f"{STATE_DIR}/build.log"  # the tracebacks of a build's failures, relative to the library
# library.json's record of a variant's renders: its frames and preview, and for a review sequence at the
# motion's time its fps, frame count, duration, whole cycles, whether it loops, and its camera
RENDER_FACTS = ("frames", "gif", "fps", "duration_s", "cycles", "loop", "camera", "follow")
INTENT = f"{STATE_DIR}/intent.json"  # the paths a build writes, recorded before it writes them


class LibraryIncomplete(Exception):
    """Some tasks failed; the library holds the others. `failures` maps variant name -> one-line reason;
    `made` and `total` count the variants; `log` is the build log with the failures' tracebacks;
    `reported`: each failure was already printed once, on the build's progress stream."""

    def __init__(self, root: Path, failures: dict[str, str], made: int = 0, total: int = 0,
                 log: Path | None = None, reported: bool = False) -> None:
        self.root, self.failures, self.made, self.total = root, failures, made, total
        self.log, self.reported = log, reported
        super().__init__(f"{len(failures)} variant(s) failed: " + "; ".join(f"{k}: {v}" for k, v in failures.items()))


def report_failures(exc: LibraryIncomplete, stream: TextIO, prog: str = "impress library") -> None:
    """What `impress library` prints when a build is incomplete: each failure once (unless the build's
    progress already showed it), then one line counting what was made and naming the build log."""
    if not exc.reported:
        for name, msg in exc.failures.items():
            print(f"{prog}: {name}: failed: {msg}", file=stream)
    where = f", in {exc.root.parent}" if exc.made else ""
    log = f"; tracebacks in {exc.log}" if exc.log is not None else ""
    print(f"{prog}: {len(exc.failures)} failed; {exc.made} of {exc.total} variant(s) made{where}{log}",
          file=stream)


def build_library(
    spec_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    render: bool = True,
    features: bool = True,
    clip_frames: int | None = None,
    progress: bool | TextIO = True,
    client: Any = None,
    chunk: int | None = None,
    lean_cluster: bool = False,
) -> Path:
    """Build the library of `spec_path` into `out_dir`; returns the asset root's path.

    scheduler: None for a LocalCluster of `workers` processes (default one per CPU), "tcp://host:port"
    for a running cluster (waiting for `workers` workers when given), or "serial" for no Dask at all;
    `client`: an existing distributed Client to use instead. chunk: blends per Dask task (default:
    about 16 tasks for the library's blends, of falling sizes; 1: a task per blend).
    render: turntables, contact sheet and review page when the spec has a [render] table.
    features: the kinematic features table (features.csv / .json, impress.analysis) of every variant.
    clip_frames: variants longer than this are value clips of this many frames (default: the spec's
    clip_frames, else never). progress: the progress line and each failure as it happens, on stderr
    or the given stream (False: nothing printed; the failures are in LibraryIncomplete).
    lean_cluster: opt-in, for the LocalCluster this starts: Dask's worker profiler off and its
    housekeeping calmer (graph.LEAN_CLUSTER_CONFIG: about 12% less CPU for a library of quick blends)."""
    spec = load_spec(spec_path)
    if clip_frames is not None and clip_frames < 2:
        raise InputError(f"--clip-frames {clip_frames}: must be at least 2")
    clip_frames = clip_frames if clip_frames is not None else spec.clip_frames
    out = Path(out_dir).resolve()
    if out.exists() and not out.is_dir():
        raise InputError("LIBRARY_DIR exists and is not a folder", out)
    if workers is not None and workers < 1:
        raise InputError(f"--workers {workers}: must be at least 1")
    writes = check_folder(spec, out, render=render and spec.render is not None, features=features)
    inputs = check_inputs(spec)  # every input loaded and analysed: refused here, before any work
    stream = progress if not isinstance(progress, bool) else sys.stderr
    show = progress is not False
    t0 = time.perf_counter()
    with Runner(scheduler, workers, client, out, lean=lean_cluster) as runner, library_lock(out):
        swept = sweep_temporaries(out)
        record_intent(out, writes)
        character = _character_asset(spec, out, inputs)
        plan = plan_library(spec, out, clip_frames=clip_frames, render=render and spec.render is not None,
                            chunk=chunk, inputs=inputs, character=character)
        review = render and spec.render is not None and spec.render.review
        bar = Progress(len(plan.work) + int(features) + int(review), label=f"library {spec.name}", stream=stream,
                       enabled=show)
        if swept:
            bar.message(f"removed {swept} temporary file(s) left by an interrupted run")
        bar.skip(len(plan.cached))
        bar.draw()
        records = dict(plan.cached)
        failures: dict[str, str] = {}
        traces: dict[str, str] = {}

        def failed(name: str, msg: str, trace: str | None) -> None:
            if name not in failures:  # (a render of a variant that was not made: said once, for the variant)
                failures[name] = msg
                traces[name] = trace or msg
                bar.message(f"{name}: failed: {msg}")
            bar.update(False)

        for task, result, exc in runner.run(plan.tasks, plan.data):
            if task.stage == "render":
                if exc is None:
                    records[task.key] = result
                    bar.update(True)
                else:
                    failed(task.label, "render: " + graph.describe_error(exc), graph.format_trace(exc))
            elif task.stage == "variant":
                if exc is not None:
                    for name in task.members:
                        failed(name, graph.describe_error(exc), graph.format_trace(exc))
                    continue
                for name, record, error, trace in result:
                    if error is None:
                        records[plan.variant_keys[name]] = record
                        bar.update(True)
                    else:
                        failed(name, error, trace)
        root = out / f"{spec.name}.usda"
        made = 0
        if plan.variant_keys[STANDARD] in records:  # a root needs the standard's skeleton
            made = sum(plan.variant_keys[v.name] in records for v in spec.variants)
            lib = _finish(spec, out, plan, records, failures, scheduler, workers, time.perf_counter() - t0,
                          character=character, inputs=inputs)
            features_key = _library_task(lib, runner, bar, failures, traces, "features", FEATURES_CODE,
                                         graph.library_features) if features else None
            review_key = _library_task(lib, runner, bar, failures, traces, "review", REVIEW_CODE,
                                       graph.review_library) if review else None
            removed = TaskStore(out).prune([k for _, _, k in plan.work] + [features_key, review_key])
            if removed:
                bar.message(f"removed {len(removed)} file(s) of variants or options no longer in the spec")
        else:
            failures.setdefault(STANDARD, "the standard could not be made")
        log = _write_log(out, spec, traces)
        sweep_temporaries(out)  # (those of an earlier run's processes that were still dying when it began)
        record_intent(out, set())  # (what is still unrecorded and there stays listed)
        bar.draw(final=True)
    if failures:
        raise LibraryIncomplete(root, failures, made=made, total=len(spec.variants), log=log, reported=show)
    return root


# ---- the library folder: what the build may write, and what it may remove ------------------------------
OWN_FOLDERS = ("variants", "renders", "licenses", "review", STATE_DIR)  # the build's subfolders of LIB
FEATURES_FILES = ("features.csv", "features.json")


def check_folder(spec: LibrarySpec, out: Path, *, render: bool, features: bool) -> set[str]:
    """Refuse (InputError, before any work) a LIBRARY_DIR the build would damage: a file, a take folder,
    a symbolic link or a file where the build makes a folder of its own, an input of the spec lying where
    the build writes, or a file at one of the build's output paths that an earlier build did not make
    and record (a user's own walker.usda or variants/sad_p050.usdc). Anything else in the folder is the
    user's, and the build leaves it alone (a .git, notes, other files). Returns the build's output
    paths (relative, posix), which it records as intended before writing any (`record_intent`)."""
    from impress.outputs import OutputPlan

    OutputPlan(inputs=[spec.path]).folder(out, "-o")
    for sub in (*OWN_FOLDERS, f"{STATE_DIR}/done"):
        p = out / sub
        if p.is_symlink() or (p.exists() and not p.is_dir()):
            raise InputError("is a symbolic link or a file where the library keeps a folder of its own; move it",
                             p)
    if (out / STATE_DIR / "lock").is_symlink():
        raise InputError("is a symbolic link where impress keeps a file of its own; remove it",
                         out / STATE_DIR / "lock")
    lib = _own_manifest(out)
    root = f"{spec.name}.usda"
    writes = {root, manifest.FILE, *(f"variants/{v.name}.usdc" for v in spec.variants),
              *(f"licenses/{lic.name}" for lic in spec.licenses)}
    writes.update(f"variants/{v.name}.inplace.usdc" for v in spec.variants)  # (impress.usd.loops.inplace_path)
    if spec.character is not None:
        writes.update(f"variants/{v.name}.character.usdc" for v in spec.variants)
        writes.update(f"variants/{v.name}.character.inplace.usdc" for v in spec.variants)
        if spec.character.asset.suffix.lower() in (".gltf", ".glb"):  # imported into LIB/character/
            writes.add(f"character/{spec.character.asset.stem}.usda")  # (its textures: write_character checks)
    if features:
        writes.update(FEATURES_FILES)
    if render:
        writes.update(f"renders/{v.name}.gif" for v in spec.variants)
        if spec.render.review:
            writes.add("review/index.html")
    inputs = {"standard": spec.standard, **{f"impressions.{k}": p for k, p in spec.impressions.items()},
              **{f"licenses[{i}]": p for i, p in enumerate(spec.licenses)},
              **{f"impressions.{k}.map": p for k, p in spec.maps.items()}}
    if spec.character is not None:
        inputs["character.asset"] = spec.character.asset
        if spec.character.map is not None:
            inputs["character.map"] = spec.character.map
    for key, path in inputs.items():
        rel = _inside(path, out)
        if rel is not None and (rel in writes or rel.split("/")[0] in OWN_FOLDERS):
            raise InputError(f"{path} lies where the library writes ({out / rel}); keep the inputs outside "
                             "LIBRARY_DIR's own files and folders", spec.path, key)
    owned = owned_files(out, lib) | intended_files(out)
    for rel in sorted(writes):
        p = out / rel
        if p.is_symlink():
            raise InputError("is a symbolic link where the library writes a file of its own; remove it", p)
        if p.exists() and rel not in owned and not _same_license(p, spec):
            raise InputError("exists and was not made by an impress library build; the build would replace it: "
                             "move it, or build the library into another folder", p)
    return writes


def owned_files(out: Path, lib: manifest.Library | None = None) -> set[str]:
    """The files of LIBRARY_DIR (relative, posix) that earlier builds made and recorded: the task records'
    files, and library.json's own (the root, the licenses, a character imported into the library)."""
    owned = TaskStore(out).owned_files()
    lib = lib if lib is not None else _own_manifest(out)
    if lib is not None:
        owned.update({lib.root, manifest.FILE, *(x.get("path") for x in lib.doc.get("licenses") or [])})
        char = lib.doc.get("character")
        if isinstance(char, dict) and isinstance(char.get("asset"), str):
            owned.add(char["asset"])  # (a character imported into the library; a studio's own is outside)
    return owned


def intended_files(out: Path) -> set[str]:
    """The output paths a build recorded before writing them (`record_intent`), which it may not have
    recorded as made: a build killed between renaming a layer into place and committing its record."""
    try:
        doc = json.loads((out / INTENT).read_text())
    except (OSError, ValueError):
        return set()
    paths = doc.get("paths") if isinstance(doc, dict) else None
    return {p for p in paths if isinstance(p, str)} if isinstance(paths, list) else set()


def record_intent(out: Path, writes: set[str]) -> None:
    """LIBRARY_DIR/.impress/intent.json: the paths this build will write (and an earlier interrupted
    build's that are still there, unrecorded), written before any of them, so that a file renamed into
    place just before a SIGKILL is still known as the build's own when the next build checks the folder.
    With nothing left to list (every path recorded as made, or absent), the file is removed."""
    owned = owned_files(out)
    keep = sorted(p for p in intended_files(out) if (out / p).exists() and p not in owned)
    paths = sorted(set(keep) | set(writes))
    if paths:
        write_text_atomic(out / INTENT, json.dumps({"paths": paths}, indent=1) + "\n")
    else:
        with contextlib.suppress(FileNotFoundError):
            (out / INTENT).unlink()


def _own_manifest(out: Path) -> manifest.Library | None:
    """LIB/library.json when it is one (an earlier build's), None when there is none; InputError when
    something else has that name."""
    if not (out / manifest.FILE).exists():
        return None
    try:
        return manifest.read_library(out)
    except InputError:
        raise InputError("exists and is not a library.json an impress build wrote; the build would replace it: "
                         "move it, or build the library into another folder", out / manifest.FILE) from None


def _same_license(path: Path, spec: LibrarySpec) -> bool:
    """A licenses/ file identical to the spec's (the build leaves it as it is)."""
    src = next((lic for lic in spec.licenses if lic.name == path.name and path.parent.name == "licenses"), None)
    try:
        return src is not None and path.is_file() and path.read_bytes() == src.read_bytes()
    except OSError:
        return False


def _inside(path: Path, folder: Path) -> str | None:
    """`path` relative to `folder` (posix), when it lies inside it (links resolved), else None."""
    try:
        return Path(os.path.realpath(path)).relative_to(os.path.realpath(folder)).as_posix()
    except ValueError:
        return None


def _write_log(out: Path, spec: LibrarySpec, traces: dict[str, str]) -> Path | None:
    """LIB/.impress/build.log: the tracebacks of this build's failures (removed when it has none)."""
    path = out / BUILD_LOG
    if not traces:
        path.unlink(missing_ok=True)
        return None
    parts = [f"impress library {spec.name} from {spec.path}: {len(traces)} failure(s)\n"]
    parts += [f"\n---- {name}\n{trace.rstrip()}\n" for name, trace in traces.items()]
    write_text_atomic(path, "".join(parts))
    return path


# ---- planning -----------------------------------------------------------------------------------------
class Plan:
    """The tasks to run (parents first), the data they take (Ref keys -> the inputs' analyses), and the
    records of finished ones found in the store."""

    def __init__(self) -> None:
        self.tasks: list[Task] = []
        self.data: dict[str, Any] = {}  # Ref key -> an input's Spectrum, or the standard's Motion
        self.work: list[tuple[str, str, str]] = []  # (stage, variant, key) of every output, cached or not
        self.chunk_of: dict[str, str] = {}  # variant name -> key of the chunk task that makes it
        self.cached: dict[str, dict] = {}
        self.variant_keys: dict[str, str] = {}  # variant name -> key
        self.render_keys: dict[str, str] = {}
        self.input_hashes: dict[str, str] = {}


def _character_asset(spec: LibrarySpec, out: Path, inputs: Inputs) -> Path | None:
    """The library's character asset: the spec's, where it is; a glTF character imported into
    LIB/character/ (rewritten byte for byte the same when unchanged)."""
    if spec.character is None:
        return None
    if inputs.character.imported is None:
        return spec.character.asset
    from impress.usd.character import write_character

    path, _ = write_character(inputs.character.imported, out / "character" / f"{spec.character.asset.stem}.usda",
                              animations=False)
    for p in (path, *(path.parent / "textures").glob("*")):
        publish(p)
    return path


def plan_library(spec: LibrarySpec, out: Path, *, clip_frames: int | None, render: bool,
                 chunk: int | None = None, inputs: Inputs | None = None, character: Path | None = None) -> Plan:
    """The tasks that make what the store does not hold yet: the standard, blends in chunks of `chunk`
    variants of the same impressions (default: about 16 chunks of falling sizes, the first at most 8
    blends, largest first), and renders, taking the inputs' analyses (`inputs`, from check_inputs;
    made here when not given) as data."""
    plan = Plan()
    store = TaskStore(out)
    hashes = {STANDARD: sha256_file(spec.standard)}
    hashes.update({k: sha256_file(p) for k, p in spec.impressions.items()})
    plan.input_hashes = hashes
    cycles = spec.blend.get("cycles")
    # the analyses' feet, when the spec gives them (a fact of the inputs' analyses and of every variant)
    feet = {"foot_joints": sorted(spec.blend["foot_joints"].items())} if "foot_joints" in spec.blend else {}
    # [blend] keys -> synthesize() keywords (cycles is the analysis window, output_cycles the loop's)
    rename = {"output_cycles": "cycles", "frames": "frames", "harmonics": "harmonics", "feet": "feet"}
    synth = tuple(sorted((rename[k], v) for k, v in spec.blend.items() if k in rename))

    def data(name: str, what: str) -> Ref:
        """A Ref to an input's spectrum or motion (content-addressed: the same input, the same key)."""
        nonlocal inputs
        key = task_key(stage=what, sha=hashes[name], units=spec.units, cycles=cycles, **feet)
        if key not in plan.data:
            inputs = inputs if inputs is not None else check_inputs(spec)
            plan.data[key] = (inputs.spectra if what == "spectrum" else inputs.motions)[name]
        return Ref(key)

    char_job, char_facts = None, None
    if character is not None:
        inputs = inputs if inputs is not None else check_inputs(spec)
        c = inputs.character
        char_job = graph.CharacterJob(str(character), c.rest, c.plan)
        char_facts = {"asset": sha256_file(character), "map": sorted(c.mapping.items())}
    hashes.update({f"map:{k}": sha256_file(p) for k, p in spec.maps.items()})
    variant_tasks: list[Task] = []
    pending: dict[tuple[str, ...], list[VariantJob]] = {}  # impressions -> blends still to make
    try:  # the variants with clip bundles, listed once (not once per variant, by each variant's task)
        bundled = {n.partition(".clips-")[0] for n in os.listdir(out / "variants") if ".clips-" in n}
    except FileNotFoundError:
        bundled = set()
    for v in spec.variants:
        facts = dict(stage="variant", asset=spec.name, name=v.name, kind=v.kind, units=spec.units,
                     standard=hashes[STANDARD], impressions=[(i, hashes[i]) for i in v.impressions],
                     weights=list(v.weights), cycles=cycles, synth=synth, clip_frames=clip_frames,
                     maps=[hashes.get(f"map:{i}") for i in v.impressions], character=char_facts, **feet)
        key = task_key(**facts)
        plan.variant_keys[v.name] = key
        plan.work.append(("variant", v.name, key))
        record = store.lookup(key)
        if record is not None:
            plan.cached[key] = record
            continue
        store.forget(key)
        job = VariantJob(
            library=str(out), asset=spec.name, variant=v, key=key, standard=str(spec.standard),
            comparisons=tuple(str(spec.impressions[i]) for i in v.impressions), synth=synth,
            clip_frames=clip_frames, stale_bundles=v.name in bundled, character=char_job,
        )
        if v.kind == "standard":
            variant_tasks.append(Task(key, "variant", v.name, graph.make_standard_variant,
                                      (job, data(STANDARD, "spectrum")),
                                      members=(v.name,), read_back=_records_of(out, [job])))
        else:
            pending.setdefault(v.impressions, []).append(job)
    size = chunk or _auto_chunk(sum(len(j) for j in pending.values()))
    parts = []
    for imps, jobs in pending.items():
        n_chunks = -(-len(jobs) // size)
        bounds = _guided_bounds(len(jobs), n_chunks) if chunk is None else \
            [c * len(jobs) // n_chunks for c in range(n_chunks + 1)]
        parts += [(imps, tuple(jobs[a:b])) for a, b in zip(bounds[:-1], bounds[1:], strict=True) if b > a]
    # Largest chunks first, of every impression (the order they are submitted in): when the scheduler
    # runs them about in that order, the workers finish on small ones, together.
    parts.sort(key=lambda p: -len(p[1]))
    for imps, part in parts:
        key = task_key(stage="chunk", members=[j.key for j in part])
        names = tuple(j.variant.name for j in part)
        label = names[0] if len(names) == 1 else f"{names[0]}..{names[-1]}"
        args = (part, data(STANDARD, "spectrum"), *(data(i, "spectrum") for i in imps))
        variant_tasks.append(Task(key, "variant", label, graph.make_variants, args, members=names,
                                  read_back=_records_of(out, part)))
        for j in part:
            plan.chunk_of[j.variant.name] = key

    render_tasks: list[Task] = []
    if render and spec.render is not None:
        r = spec.render
        for v in spec.variants:
            vkey = plan.variant_keys[v.name]
            how = dict(tempo=r.tempo, fps=r.fps, camera=r.camera, follow=r.follow) if r.tempo else dict(tempo=False)
            key = task_key(RENDER_CODE, stage="render", variant=vkey, turntable=r.turntable, size=list(r.size), **how)
            plan.render_keys[v.name] = key
            job = RenderJob(str(out), v.name, key, r.turntable, tuple(r.size), **how)
            plan.work.append(("render", v.name, key))
            record = store.lookup(key)
            if record is not None:
                plan.cached[key] = record
                continue
            dep = plan.cached[vkey] if vkey in plan.cached else Ref(plan.chunk_of.get(v.name, vkey))
            render_tasks.append(Task(key, "render", v.name, graph.render_variant, (job, dep),
                                     members=(v.name,)))
    plan.tasks = variant_tasks + render_tasks
    return plan


def _records_of(out: Path, jobs: Iterable[VariantJob]) -> tuple:
    """Task.read_back of a task making these variants: their records, from the store."""
    return graph.stored_outcomes, (str(out), tuple((j.variant.name, j.key) for j in jobs))


def _guided_bounds(n: int, k: int) -> list[int]:
    """Bounds of k chunks of n jobs whose sizes fall linearly (k, k-1, ..., 1 parts of the whole, the
    remainder to the first): the same number of tasks as equal chunks, the last ones small."""
    total = k * (k + 1) // 2
    sizes = [n * (k - c) // total for c in range(k)]
    for c in range(n - sum(sizes)):
        sizes[c] += 1
    bounds = [0]
    for size in sizes:
        bounds.append(bounds[-1] + size)
    return bounds


def _auto_chunk(blends: int) -> int:
    return max(1, min(8, blends // 16))


class Runner:
    """Runs task lists on one executor for the whole build: the in-process serial runner, a given
    Client, or a Dask cluster connected (or a LocalCluster started) on first use only, so a rerun with
    nothing left to do starts no cluster."""

    def __init__(self, scheduler: str | None, workers: int | None, client: Any, out: Path,
                 lean: bool = False) -> None:
        self.scheduler, self.workers, self.client, self.out, self.lean = scheduler, workers, client, out, lean
        self._ctx: Any = None
        self._held: list = []  # the futures of every run, released when the build is done

    def __enter__(self) -> Runner:
        if self.scheduler not in (None, SERIAL) and self.client is None:
            self._connect()  # a cluster given by address: refuse an unreachable one before any work
        return self

    def _connect(self) -> None:
        self._ctx = graph.dask_client(self.scheduler, self.workers, lean=self.lean)
        self.client = self._ctx.__enter__()
        if self.scheduler:  # workers elsewhere: they must see and write LIBRARY_DIR
            try:
                self.out.mkdir(parents=True, exist_ok=True)
                graph.probe_workers(self.client, str(self.out))
            except BaseException:
                self.__exit__(None, None, None)
                raise

    def __exit__(self, *exc: Any) -> None:
        for fut in self._held:
            fut.release()
        self._held.clear()
        if self._ctx is not None:
            self._ctx.__exit__(*exc)
            self._ctx = None

    def run(self, tasks: list[Task], data: dict[str, Any] | None = None
            ) -> Iterable[tuple[Task, Any, BaseException | None]]:
        if not tasks:
            return []
        if self.scheduler == SERIAL:
            return graph.run_serial(tasks, data)
        if self.client is None:
            self._connect()
        return graph.run_dask(self.client, tasks, data, held=self._held)


# ---- finishing: root, library.json, features, review ----------------------------------------------------
def _finish(spec: LibrarySpec, out: Path, plan: Plan, records: dict[str, dict], failures: dict[str, str],
            scheduler: str | None, workers: int | None, elapsed: float, character: Path | None = None,
            inputs: Inputs | None = None) -> manifest.Library:
    """The asset root of the variants made (the standard among them) and library.json. With a character,
    the root references it and its variants payload the variants' layers on it."""
    from impress.usd.variants import write_asset_root

    made = [(v, records[plan.variant_keys[v.name]]) for v in spec.variants if plan.variant_keys[v.name] in records]
    root = out / f"{spec.name}.usda"
    std = next(r for v, r in made if v.name == STANDARD)
    layer_of = "character_layer" if character is not None else "layer"
    write_asset_root(root, spec.name, out / std["layer"], [(v.name, r[layer_of]) for v, r in made],
                     fps=std["fps"], doc=f"impress library {spec.name!r} from {spec.path.name}", character=character)
    variants = []
    for v, r in made:
        entry = {k: r.get(k) for k in ("name", "kind", "impressions", "weights", "layer", "sha256",
                                       "fundamental_hz", "fundamental_hz_standard", "frames", "fps",
                                       "clamped", "clipped", "clip_files", "inplace_layer", "velocity_mps")}
        entry["sha256"] = r["files"][r["layer"]]
        if character is not None:
            entry["character_layer"] = r["character_layer"]
            entry["character_inplace_layer"] = r["character_inplace_layer"]
        rk = plan.render_keys.get(v.name)
        if rk and rk in records:
            entry["renders"] = {k: records[rk][k] for k in RENDER_FACTS if k in records[rk]}
        variants.append(entry)
    licenses = []
    for lic in spec.licenses:  # the inputs' terms travel with what was made from them
        dest = out / "licenses" / lic.name
        data = lic.read_bytes()
        if not dest.is_file() or dest.read_bytes() != data:
            write_bytes_atomic(dest, data)
        licenses.append({"path": dest.relative_to(out).as_posix(), "source": str(lic)})
    doc = {
        "name": spec.name,
        "root": root.name,
        "spec": str(spec.path),
        "units": spec.units,
        "inputs": {k: {"path": str(spec.input_path(k)), "sha256": h} for k, h in plan.input_hashes.items()},
        "blend": spec.blend,
        "render": None if spec.render is None else {"turntable": spec.render.turntable,
                                                    "size": list(spec.render.size), "tempo": spec.render.tempo,
                                                    "fps": spec.render.fps, "camera": spec.render.camera,
                                                    "follow": spec.render.follow},
        "variants": variants,
        "licenses": licenses,
        **({"character": _character_entry(spec, out, character, inputs)} if character is not None else {}),
        "failed": [{"name": k, "error": m} for k, m in failures.items()],
        "run": {"scheduler": scheduler or "LocalCluster", "workers": workers,
                "elapsed_s": round(elapsed, 3), "reused": sum(1 for _, _, k in plan.work if k in plan.cached)},
    }
    path = manifest.write_library(out, doc)
    for p in (root, path, *(out / x["path"] for x in licenses)):
        publish(p)
    return manifest.read_library(out)


def _character_entry(spec: LibrarySpec, out: Path, character: Path, inputs: Inputs) -> dict[str, Any]:
    """library.json's "character": the asset (inside the library, or the path of the studio's own),
    what it was made from, the joint map (character joint -> standard joint) and the leg ratio."""
    c = inputs.character
    asset = character.relative_to(out).as_posix() if character.is_relative_to(out) else str(character)
    return {"asset": asset, "source": str(spec.character.asset), "sha256": sha256_file(character),
            "map": dict(c.mapping), "leg_ratio": round(float(c.plan.leg_ratio), 6)}


def _library_task(lib: manifest.Library, runner: Runner, bar: Progress, failures: dict[str, str],
                  traces: dict[str, str], stage: str, code: tuple[str, ...], fn: Any) -> str:
    """One more task over the whole library (the features table, the review page), redone only when
    library.json's content (inputs, variants, renders) or the code it runs changed."""
    key = task_key(code, stage=stage, library=manifest.content(lib))
    store = TaskStore(lib.dir)
    if store.lookup(key) is not None:
        bar.skip()
        return key
    task = Task(key, stage, stage, fn, (str(lib.dir), key))
    for _, _, exc in runner.run([task]):
        if exc is None:
            bar.update(True)
        else:
            failures[stage] = graph.describe_error(exc)
            traces[stage] = graph.format_trace(exc)
            bar.message(f"{stage}: failed: {failures[stage]}")
            bar.update(False)
    return key
