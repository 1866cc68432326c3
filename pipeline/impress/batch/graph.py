"""The library's task graph, and the functions its tasks run on Dask workers.

    variant:<a..b>    a chunk of blends of the same impressions (or the standard: the capture itself),
                      each written as its layer (value clips when long) and committed on its own
                                                                        -> [(name, record, error, trace)]
    render:<name>     review frames (at the motion's time) and preview GIF of one variant layer -> record
    features, review  the features table and the review page of the finished library -> record dict

The inputs are loaded and analysed once, in the client, by the spec check (impress.batch.inputs), and
reach the tasks as data: scattered to the cluster once, so that each worker fetches a spectrum at most
once. Every task is an ordinary module-level function (picklable by reference), and every output is
written by the worker straight into LIBRARY_DIR (shared storage, as on any render farm) atomically,
then committed to the TaskStore; the client reads the records back from there (or, failing that, gets
them from the task). `run_dask` submits a plan to a distributed Client and leaves scheduling,
placement and balancing to Dask; `run_serial` runs the same plan in-process (no Dask).
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from impress.batch import manifest
from impress.batch.spec import VariantSpec
from impress.batch.store import TaskStore
from impress.errors import InputError
from impress.runtime import WORKER_ENV

# variant name, record (None when it failed), error (one line), trace (the failure's traceback, for the log)
Outcome = tuple[str, "dict[str, Any] | None", "str | None", "str | None"]


@dataclass(frozen=True)
class Ref:
    """A task argument standing for the result of the task with this key, or for one of the plan's
    data (an input's Motion or Spectrum, `Plan.data`)."""

    key: str


@dataclass
class Task:
    key: str
    stage: str  # "variant" | "render" | "features" | "review"
    label: str  # the input or variant it is about (what a failure report names)
    func: Callable[..., Any]
    args: tuple = ()
    deps: tuple[str, ...] = field(default=())
    members: tuple[str, ...] = ()  # the variants a chunk task makes
    # Its result read back from what the task stored (a function and its arguments, run by the
    # client), None from it when it cannot say: then the result is fetched from the worker.
    read_back: tuple[Callable[..., Any], tuple] | None = None

    def __post_init__(self) -> None:
        self.deps = tuple(a.key for a in self.args if isinstance(a, Ref))


@dataclass(frozen=True)
class VariantJob:
    """Everything a variant task needs besides the inputs' spectra (small; travels with the task)."""

    library: str  # LIBRARY_DIR, absolute
    asset: str  # SkelRoot prim name in every layer
    variant: VariantSpec
    key: str
    standard: str  # input paths, absolute (recorded relative to the layer in ImpressionAPI)
    comparisons: tuple[str, ...] = ()
    synth: tuple[tuple[str, Any], ...] = ()  # keyword arguments of impress.spectral.synthesize
    clip_frames: int | None = None
    stale_bundles: bool = False  # variants/ holds clip bundles of this variant (made when it was clipped)
    character: CharacterJob | None = None  # the library's character: each variant also retargeted onto it

    @property
    def layer(self) -> Path:
        return Path(self.library) / "variants" / f"{self.variant.name}.usdc"

    @property
    def character_layer(self) -> Path:
        return Path(self.library) / "variants" / f"{self.variant.name}.character.usdc"


@dataclass(frozen=True)
class CharacterJob:
    """The library's character for a variant task: its asset (absolute path), rest pose and the plan
    retargeting the standard's skeleton onto it (impress.characters.retarget; made once per build)."""

    asset: str
    rest: Any
    plan: Any


@dataclass(frozen=True)
class RenderJob:
    library: str
    variant: str
    key: str
    turntable: int
    size: tuple[int, int]
    tempo: bool = True  # at the motion's own time (impress.render.tempo); False: `turntable` steps
    fps: float | None = None
    camera: str = "orbit"
    follow: bool = True


# ---- task functions (run on workers) ----------------------------------------------------------------
def make_variant(job: VariantJob, std_spectrum: Any, *spectra: Any) -> dict[str, Any]:
    """Blend the standard with the impressions at the variant's weights and write its layer."""
    from impress.spectral import synthesize

    result = synthesize(std_spectrum, list(zip(spectra, job.variant.weights, strict=True)), **dict(job.synth))
    info = dict(result.info)
    info.update(names=list(job.variant.impressions), weights=list(job.variant.weights))
    return _write_variant(job, result.motion, info, result.contacts)


def make_variants(jobs: tuple[VariantJob, ...], std_spectrum: Any, *spectra: Any) -> list[Outcome]:
    """A chunk of variants of the same impressions, one after the other on one worker (a blend takes a
    few milliseconds: chunks keep the scheduler's per-task cost small against the work). Each variant
    succeeds or fails on its own: [(variant name, record or None, error message or None, traceback or
    None)]."""
    out: list[Outcome] = []
    for job in jobs:
        try:
            out.append((job.variant.name, make_variant(job, std_spectrum, *spectra), None, None))
        except Exception as exc:  # noqa: BLE001 - reported with the variant's name; the others go on
            out.append((job.variant.name, None, describe_error(exc), format_trace(exc)))
    return out


def stored_outcomes(library: str, members: tuple[tuple[str, str], ...]) -> list[Outcome] | None:
    """A chunk's outcomes as its task returned them, read from the records its variants committed to
    the TaskStore ((name, key) of each); None when one is missing (that variant failed, and its error
    is in the task's result only) or not visible yet on this machine's view of shared storage. The
    records the plan runs were cleared when it was made (`TaskStore.forget`), so a record is this run's."""
    store = TaskStore(Path(library))
    out: list[Outcome] = []
    for name, key in members:
        record = store.record(key)
        if record is None:
            return None
        out.append((name, record, None, None))
    return out


def describe_error(exc: BaseException) -> str:
    """One line for a failure report: an InputError's own message, else the exception's type too."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text if isinstance(exc, InputError) else f"{type(exc).__name__}: {text}"


def format_trace(exc: BaseException) -> str:
    """The failure's traceback as text, for the library's build log (never the console)."""
    return "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))


def make_standard_variant(job: VariantJob, std_spectrum: Any) -> list[Outcome]:
    return [(job.variant.name, make_standard(job, std_spectrum), None, None)]


def make_standard(job: VariantJob, std_spectrum: Any) -> dict[str, Any]:
    """The standard variant: the standard through the same synthesis as every blend at w = 0 (its
    analysed cycles as a seamless loop, ready to loop like the blends), its analysis in ImpressionAPI,
    its foot contacts those of the feet it was analysed with (given in the spec or found), as a blend's."""
    from impress.spectral import synthesize

    result = synthesize(std_spectrum, [], **dict(job.synth))
    info = dict(result.info)
    info.update(names=[], weights=[])
    return _write_variant(job, result.motion, info, result.contacts)


def _write_variant(job: VariantJob, motion: Any, info: dict[str, Any], contacts: Any = None) -> dict[str, Any]:
    from impress.usd import clips
    from impress.usd.impression import write_blend_layer

    layer = job.layer
    rel = lambda p: os.path.relpath(p, layer.parent)  # noqa: E731
    info["standard"] = rel(job.standard)
    if job.comparisons:
        info["comparisons"] = [rel(p) for p in job.comparisons]
    anim = f"/{job.asset}/Skeleton/Animation"
    clipped = bool(job.clip_frames and motion.num_frames > job.clip_frames)
    if clipped:
        from impress.atomic import temp_name

        mono = layer.parent / temp_name(f"{layer.stem}.mono-{job.key[:12]}{layer.suffix}")
        try:
            write_blend_layer(motion, info, mono, name=job.asset, contacts=contacts)
            files = clips.write_clipped(mono, layer, anim, job.clip_frames, tag=job.key[:12])
        finally:
            with contextlib.suppress(FileNotFoundError):
                mono.unlink()
    else:
        write_blend_layer(motion, info, layer, name=job.asset, contacts=contacts)
        if job.stale_bundles:
            clips.remove_stale_bundles(layer)
        files = [layer]
    character_layer = _write_character_layer(job, motion, info) if job.character is not None else None
    loops = _write_in_place(job, motion, info, contacts)
    v = job.variant
    lib = Path(job.library)
    record = {
        "stage": "variant",
        "name": v.name, "kind": v.kind, "impressions": list(v.impressions), "weights": list(v.weights),
        "layer": layer.relative_to(lib).as_posix(),
        "frames": int(motion.num_frames), "fps": float(motion.fps),
        "fundamental_hz": _float(info.get("frequency")),
        "fundamental_hz_standard": _float(info.get("standard_frequency")),
        "clamped": int(info.get("clamped_samples") or 0),
        "clipped": clipped,
        "clip_files": [Path(f).relative_to(lib).as_posix() for f in files[:-1]] if clipped else [],
    }
    record["inplace_layer"] = loops[0][0].relative_to(lib).as_posix()
    record["velocity_mps"] = list(loops[0][1]["velocity"])
    if character_layer is not None:
        record["character_layer"] = character_layer.relative_to(lib).as_posix()
        record["character_inplace_layer"] = loops[1][0].relative_to(lib).as_posix()
        files = [character_layer, *files]  # the variant's layer stays last (clip bundles before it)
    files = [*(p for p, _ in loops), *files]
    return TaskStore(lib).commit(job.key, record, files)


def _write_character_layer(job: VariantJob, motion: Any, info: dict[str, Any]) -> Path:
    """The variant retargeted onto the library's character, as a layer that plays the character (its
    SkelAnimation at the path the asset root payloads, ImpressionAPI on it as on the variant's layer)."""
    from impress.characters.retarget import retarget
    from impress.usd.character import write_animated
    from impress.usd.impression import apply_impression, impression_fields

    c = job.character
    moved = retarget(motion, c.rest, c.plan.mapping, prepared=c.plan)
    fields = impression_fields(info)
    return write_animated(c.asset, moved, job.character_layer, name=job.asset,
                          doc=f"{job.variant.name} on the library's character",
                          annotate=lambda stage, skel, anim: apply_impression(anim, **fields))


def _write_in_place(job: VariantJob, motion: Any, info: dict[str, Any],
                    contacts: Any = None) -> list[tuple[Path, dict[str, Any]]]:
    """The variant's in-place form, with its foot contacts (and, on a character, its character layer's),
    impress.usd.loops."""
    from impress.usd.loops import write_in_place

    c = job.character
    return write_in_place(motion, info, job.layer, name=job.asset,
                          character=None if c is None else (c.asset, c.rest, c.plan),
                          character_layer=job.character_layer, contacts=contacts)


def _float(v: Any) -> float | None:
    return None if v is None else float(v)


def render_variant(job: RenderJob, variant_record: dict[str, Any]) -> dict[str, Any]:
    """The review frames (PNG) of one variant layer under renders/<variant>/ and its preview
    renders/<variant>.gif: at the motion's own time over whole cycles (job.tempo), or a turntable of
    job.turntable steps. Rendered into a temporary folder, then each file renamed into place (the GIF
    last); the record, committed after, is what makes the render count as done. Nothing else in
    renders/<variant>/ is touched (frames of an earlier render that this one has not are pruned through
    their record)."""
    import shutil

    from impress.atomic import make_folders, make_temp_folder, replace_into
    from impress.render.source import load_render_scene
    from impress.render.turntable import render_sequence, render_turntable

    if isinstance(variant_record, list):  # the outcomes of the variant's chunk
        variant_record = next((r for n, r, *_ in variant_record if n == job.variant), None)
        if variant_record is None:
            raise RuntimeError(f"variant {job.variant} was not made, nothing to render")
    lib = Path(job.library)
    renders = make_folders(lib / "renders", lib)
    layer = variant_record.get("character_layer") or variant_record["layer"]  # on the character, skinned
    motion, meta, skins = load_render_scene(lib / layer)
    meta.update(variant=job.variant, source=layer)
    tmp = make_temp_folder(renders, job.variant)
    try:
        timing: dict[str, Any] = {}
        if job.tempo:
            seq = render_sequence(motion, tmp / "frames", fps=job.fps, camera=job.camera, follow=job.follow,
                                  fundamental_hz=variant_record.get("fundamental_hz"), size=job.size, meta=meta,
                                  preview=tmp / "turntable.gif", skins=skins)
            pngs, timing = seq.frames, seq.facts()
        else:
            pngs = render_turntable(motion, tmp / "frames", steps=job.turntable, size=job.size, meta=meta,
                                    gif=tmp / "turntable.gif", skins=skins)
        final = make_folders(renders / job.variant, lib)
        for p in pngs:
            replace_into(p, final / p.name)
        replace_into(tmp / "turntable.gif", renders / f"{job.variant}.gif")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    frames = [(final / p.name).relative_to(lib).as_posix() for p in pngs]
    record = {"stage": "render", "name": job.variant, **{k: x for k, x in timing.items() if k != "frames"},
              "frames": frames, "gif": f"renders/{job.variant}.gif"}
    return TaskStore(lib).commit(job.key, record, [*frames, record["gif"]])


def library_features(library: str, key: str) -> dict[str, Any]:
    """The kinematic features of every variant and original (impress.analysis) as LIBRARY_DIR/features.csv
    and features.json, the table the review page plots against weight."""
    from impress.analysis import write_library_features

    lib = Path(library)
    csv_path, json_path = write_library_features(lib)
    return TaskStore(lib).commit(key, {"stage": "features", "table": csv_path.relative_to(lib).as_posix()},
                                 [csv_path, json_path])


def review_library(library: str, key: str) -> dict[str, Any]:
    """The library's review page (contact sheet, turntables, plots, table) under LIBRARY_DIR/review/."""
    from impress.render.review import write_review

    lib = Path(library)
    render = manifest.read_library(lib).doc.get("render") or {}
    steps = None if render.get("tempo", True) else int(render.get("turntable") or 12)  # as the renders are
    before = _inodes(lib / "review")
    page = write_review(lib, lib / "review", steps=steps)
    # What the page wrote (every write is a rename of a new file, so a new inode), and nothing else
    # there: a user's own file in review/ is not recorded, so never pruned.
    files = sorted(p for p, ino in _inodes(lib / "review").items() if before.get(p) != ino)
    return TaskStore(lib).commit(key, {"stage": "review", "page": page.relative_to(lib).as_posix()}, files)


def _inodes(folder: Path) -> dict[Path, tuple[int, int]]:
    """Regular files under `folder` (no temporaries) -> (device, inode)."""
    from impress.atomic import temp_owner

    out = {}
    for p in folder.rglob("*") if folder.is_dir() else []:
        if temp_owner(p.name) is None and p.is_file() and not p.is_symlink():
            st = p.stat()
            out[p] = (st.st_dev, st.st_ino)
    return out


# ---- running a plan ---------------------------------------------------------------------------------
TaskOutcome = tuple[Task, Any, BaseException | None]


def run_serial(tasks: Sequence[Task], data: Mapping[str, Any] | None = None) -> Iterator[TaskOutcome]:
    """Run the plan in this process, in order (tasks come parents first); a failure fails its dependents.
    `data`: the objects a Ref may stand for besides task results (Plan.data)."""
    results: dict[str, Any] = dict(data or {})
    failed: dict[str, BaseException] = {}
    for t in tasks:
        bad = next((failed[d] for d in t.deps if d in failed), None)
        if bad is not None:
            failed[t.key] = bad
            yield t, None, bad
            continue
        try:
            args = tuple(results[a.key] if isinstance(a, Ref) else a for a in t.args)
            results[t.key] = t.func(*args)
        except Exception as exc:  # noqa: BLE001 - reported per task, the others go on
            failed[t.key] = exc
            yield t, None, exc
            continue
        yield t, results[t.key], None


def run_dask(client: Any, tasks: Sequence[Task], data: Mapping[str, Any] | None = None,
             held: list | None = None) -> Iterator[TaskOutcome]:
    """Submit the plan to a distributed Client and yield each task's outcome as it completes. `data`
    (an input's Spectrum, the standard's Motion) is scattered once and passed to the tasks as futures,
    so each worker fetches it at most once; where tasks run is Dask's choice. The futures are released
    at the end, or handed to `held` for the caller to release once its own work is done (the
    scheduler's and workers' release work would otherwise run beside the library's root and
    library.json being written in this process)."""
    from distributed import as_completed

    token = secrets.token_hex(4)
    futures: dict[str, Any] = {}
    by_dask_key: dict[str, Task] = {}
    if data:
        names = {k: f"input-{k[:12]}-{token}" for k in data}
        scattered = client.scatter({names[k]: v for k, v in data.items()}, hash=False)
        futures.update({k: scattered[names[k]] for k in data})
    # Runs of tasks alike (same function, arity and priority: a library's blend chunks) go to the
    # scheduler in one client.map, one graph update for all of them instead of one per task.
    batch: list[Task] = []
    keys_of = {t.key: f"{t.stage}-{t.label}-{t.key[:12]}-{token}" for t in tasks}

    def flush() -> None:
        if not batch:
            return
        t0 = batch[0]
        keys = [keys_of[t.key] for t in batch]
        columns = zip(*[[futures[a.key] if isinstance(a, Ref) else a for a in t.args] for t in batch], strict=True)
        futs = client.map(t0.func, *columns, key=keys, pure=False, retries=0, priority=_priority(t0))
        for t, k, fut in zip(batch, keys, futs, strict=True):
            futures[t.key] = fut
            by_dask_key[k] = t
        batch.clear()

    for t in tasks:
        if batch and (t.func, len(t.args), _priority(t)) != (batch[0].func, len(batch[0].args), _priority(batch[0])):
            flush()
        if any(isinstance(a, Ref) and a.key not in futures for a in t.args):
            flush()  # its parents are in the batch
        batch.append(t)
    flush()
    try:
        # A blend chunk's records are read from the library's store, where the workers committed them
        # (Task.read_back): no round trip to a worker. What is fetched (a render's record, a failed
        # chunk's errors) is fetched in one gather per batch of completions.
        pending = len(by_dask_key)
        ac = as_completed([futures[t.key] for t in by_dask_key.values()])
        while pending:
            done = ac.next_batch(block=True)
            pending -= len(done)
            results: dict[str, Any] = {}
            for fut in done:
                t = by_dask_key[fut.key]
                if fut.status != "finished":
                    exc = fut.exception()
                    yield t, None, exc.with_traceback(fut.traceback())
                elif t.read_back is not None and (r := t.read_back[0](*t.read_back[1])) is not None:
                    yield t, r, None
                else:
                    results[fut.key] = fut
            for key, result in zip(results, client.gather(list(results.values())) if results else [], strict=True):
                yield by_dask_key[key], result, None
    finally:
        if held is not None:
            held.extend(futures.values())
        else:
            for fut in futures.values():
                fut.release()


def _priority(task: Task) -> int:
    """Its Dask priority (higher first), by stage."""
    return _PRIORITY.get(task.stage, 0)


CONNECT_TIMEOUT = "10s"  # to a scheduler given by address

# Blends before renders: a library is usable (root written) before its renders.
_PRIORITY = {"variant": 10, "render": 0}


# Opt-in only (build_library(lean_cluster=True)), for the LocalCluster impress starts: Dask's worker
# diagnostics off and its housekeeping at a calmer pace. Its statistical profiler samples every task's
# stack every 10 ms, and every server ticks every 20 ms; with libraries of blends of a few milliseconds
# on a machine whose every core runs a worker, that is CPU the blends lose (tools/bench/library.py,
# 100 variants on 2 workers of 2 shared cores: about 12% less CPU, 1.16 -> 1.03 x session5-base).
LEAN_CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, library: str | None = None,
                lean: bool = False) -> Iterator[Any]:
    """A distributed Client: to the cluster at `scheduler` (waiting for `workers` workers when given),
    or to a LocalCluster of `workers` single-threaded worker processes (default: Dask's, one per CPU),
    each started with one USD and one BLAS thread (impress.runtime.WORKER_ENV). Everything else is
    Dask's own: scheduling, placement, configuration, unless `lean` (LocalCluster only) asks for
    LEAN_CLUSTER_CONFIG. On a cluster given by address nothing about the workers is changed."""
    from distributed import Client

    if scheduler and lean:
        raise InputError("--lean-cluster is for the LocalCluster impress starts, not a cluster given by address")
    if scheduler:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot connect to the Dask scheduler {scheduler} ({exc})") from None
        try:
            if workers:
                client.wait_for_workers(workers, timeout=60)
            elif not client.scheduler_info().get("workers"):
                client.wait_for_workers(1, timeout=60)
            if library:
                probe_workers(client, library)
            yield client
        finally:
            client.close()
        return
    cluster = local_cluster(workers, lean=lean)
    try:
        with Client(cluster) as client:
            yield client
    finally:
        cluster.close()


def local_cluster(workers: int | None = None, lean: bool = False) -> Any:
    """A LocalCluster of `workers` (default: Dask's choice) single-threaded worker processes whose
    environment holds WORKER_ENV from the start: it goes through Dask's own setting for variables a
    process reads as it starts (distributed.nanny.pre-spawn-environ, added to Dask's defaults there),
    since a worker process imports USD and numpy before the Nanny's `env` reaches it whenever the
    program that starts it imports them at its top (the `impress` command does). Like Dask's defaults,
    the variables are also left in this process's environment, where nothing already loaded reads them.
    Worker log lines below CRITICAL are silenced: a task's failure is reported by the library, once,
    with its traceback in the library's build log. `lean`: with LEAN_CLUSTER_CONFIG (opt-in)."""
    import dask
    from distributed import LocalCluster

    environ = {**dask.config.get("distributed.nanny.pre-spawn-environ", default={}), **WORKER_ENV}
    settings = {"distributed.nanny.pre-spawn-environ": environ, **(LEAN_CLUSTER_CONFIG if lean else {})}
    with dask.config.set(settings):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                            silence_logs=logging.CRITICAL)


def _worker_sees(library: str) -> str:
    import impress  # noqa: F401

    return "ok" if os.path.isdir(library) and os.access(library, os.W_OK) else "no access"


def probe_workers(client: Any, library: str) -> None:
    """Fail fast when a worker cannot import impress or write LIBRARY_DIR (no shared storage)."""
    try:
        answers = client.run(_worker_sees, library)
    except Exception as exc:  # noqa: BLE001 - a worker without impress installed
        raise InputError(f"a Dask worker cannot run impress tasks ({type(exc).__name__}: {exc})") from None
    bad = [w for w, a in answers.items() if a != "ok"]
    if bad:
        raise InputError(f"Dask worker(s) {', '.join(bad)} cannot write {library} (workers need the same "
                         "storage as this machine)")
