"""The library's task graph, and the functions its tasks run on Dask workers.

    load:<input>      parse a BVH / USD input once                     -> Motion
    analyze:<input>   cycles and spectrum of it, once (shared by every blend that needs it) -> Spectrum
    variant:<a..b>    a chunk of blends of the same impressions (or the standard: the capture itself),
                      each written as its layer (value clips when long) and committed on its own
                                                                        -> [(name, record, error)]
    render:<name>     turntable frames and GIF of one variant layer     -> record dict
    review            the review page of the finished library           -> record dict

Every task is an ordinary module-level function (picklable by reference), and every output is written
by the worker straight into LIBRARY_DIR (shared storage, as on any render farm) atomically, then
committed to the TaskStore; the client reads the records back from there (or, failing that, gets
them from the task). `run_dask` submits a plan to a distributed Client, whose scheduler queues the blend
chunks where it can and otherwise gets them dealt over the workers; `run_serial` runs the same plan
in-process (the benchmark's baseline).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import secrets
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from impress.batch.spec import VariantSpec
from impress.batch.store import TaskStore
from impress.errors import InputError
from impress.runtime import ONE_USD_THREAD_ENV, usable_cpus

Outcome = tuple[str, "dict[str, Any] | None", "str | None"]  # variant name, record, error


@dataclass(frozen=True)
class Ref:
    """A task argument standing for the result of the task with this key."""

    key: str


@dataclass
class Task:
    key: str
    stage: str  # "load" | "analyze" | "variant" | "render"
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

    @property
    def layer(self) -> Path:
        return Path(self.library) / "variants" / f"{self.variant.name}.usdc"


@dataclass(frozen=True)
class RenderJob:
    library: str
    variant: str
    key: str
    turntable: int
    size: tuple[int, int]


# ---- task functions (run on workers) ----------------------------------------------------------------
def load_input(path: str, units: str) -> Any:
    """Parse one input (BVH or USD capture layer) into a Motion."""
    from impress.usd.load import load_motion

    return load_motion(path, units=units)


def analyze_input(motion: Any, cycles: int | None) -> Any:
    """The input's cycles and spectrum (impress.spectral.analyze), computed once per input."""
    from impress.spectral import analyze

    return analyze(motion, cycles=cycles) if cycles else analyze(motion)


def make_variant(job: VariantJob, std_spectrum: Any, *spectra: Any) -> dict[str, Any]:
    """Blend the standard with the impressions at the variant's weights and write its layer."""
    from impress.spectral import synthesize

    result = synthesize(std_spectrum, list(zip(spectra, job.variant.weights, strict=True)), **dict(job.synth))
    info = dict(result.info)
    info.update(names=list(job.variant.impressions), weights=list(job.variant.weights))
    return _write_variant(job, result.motion, info)


def make_variants(jobs: tuple[VariantJob, ...], std_spectrum: Any, *spectra: Any) -> list[Outcome]:
    """A chunk of variants of the same impressions, one after the other on one worker (a blend takes a
    few milliseconds: chunks keep the scheduler's per-task cost small against the work). Each variant
    succeeds or fails on its own: [(variant name, record or None, error message or None)]."""
    out: list[Outcome] = []
    for job in jobs:
        try:
            out.append((job.variant.name, make_variant(job, std_spectrum, *spectra), None))
        except Exception as exc:  # noqa: BLE001 - reported with the variant's name; the others go on
            out.append((job.variant.name, None, describe_error(exc)))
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
        out.append((name, record, None))
    return out


def describe_error(exc: BaseException) -> str:
    """One line for a failure report: an InputError's own message, else the exception's type too."""
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text if isinstance(exc, InputError) else f"{type(exc).__name__}: {text}"


def make_standard_variant(job: VariantJob, motion: Any, std_spectrum: Any = None) -> list[Outcome]:
    return [(job.variant.name, make_standard(job, motion, std_spectrum), None)]


def make_standard(job: VariantJob, motion: Any, std_spectrum: Any = None) -> dict[str, Any]:
    """The standard variant: the standard performance itself (the whole take), with its analysis (the
    selected cycles, their frequency and periodicity) in ImpressionAPI."""
    info: dict[str, Any] = {"names": [], "weights": []}
    if std_spectrum is not None:
        freq = float(std_spectrum.frequency)
        info.update(standard_frequency=freq, frequency=freq, cycles=int(std_spectrum.cycles),
                    standard_range=list(std_spectrum.frame_range))
        selection = getattr(std_spectrum, "selection", None)
        if selection is not None and getattr(selection, "periodicity_deg", None) is not None:
            info["periodicity"] = [float(selection.periodicity_deg)]
    return _write_variant(job, motion, info)


def _write_variant(job: VariantJob, motion: Any, info: dict[str, Any]) -> dict[str, Any]:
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
        mono = layer.parent / f".{layer.stem}.mono-{job.key[:12]}{layer.suffix}"
        try:
            write_blend_layer(motion, info, mono, name=job.asset)
            files = clips.write_clipped(mono, layer, anim, job.clip_frames, tag=job.key[:12])
        finally:
            with contextlib.suppress(FileNotFoundError):
                mono.unlink()
    else:
        write_blend_layer(motion, info, layer, name=job.asset)
        clips.remove_stale_bundles(layer)
        files = [layer]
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
    return TaskStore(lib).commit(job.key, record, files)


def _float(v: Any) -> float | None:
    return None if v is None else float(v)


def render_variant(job: RenderJob, variant_record: dict[str, Any]) -> dict[str, Any]:
    """Turntable frames (PNG) of one variant layer under renders/<variant>/ and renders/<variant>.gif.
    Rendered into a temporary folder, then renamed into place (the GIF last)."""
    import shutil
    import tempfile

    from impress.render.source import load_render_input
    from impress.render.turntable import render_turntable

    if isinstance(variant_record, list):  # the outcomes of the variant's chunk
        variant_record = next((r for n, r, _ in variant_record if n == job.variant), None)
        if variant_record is None:
            raise RuntimeError(f"variant {job.variant} was not made, nothing to render")
    lib = Path(job.library)
    renders = lib / "renders"
    renders.mkdir(parents=True, exist_ok=True)
    motion, meta = load_render_input(lib / variant_record["layer"])
    meta.update(variant=job.variant, source=variant_record["layer"])
    tmp = Path(tempfile.mkdtemp(prefix=f".{job.variant}.", dir=renders))
    try:
        pngs = render_turntable(motion, tmp / "frames", steps=job.turntable, size=job.size, meta=meta,
                                gif=tmp / "turntable.gif")
        final = renders / job.variant
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp / "frames", final)
        os.replace(tmp / "turntable.gif", renders / f"{job.variant}.gif")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    frames = [(final / p.name).relative_to(lib).as_posix() for p in pngs]
    record = {"stage": "render", "name": job.variant, "frames": frames, "gif": f"renders/{job.variant}.gif"}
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
    page = write_review(lib, lib / "review")
    files = sorted(p for p in (lib / "review").rglob("*") if p.is_file() and not p.name.startswith("."))
    return TaskStore(lib).commit(key, {"stage": "review", "page": page.relative_to(lib).as_posix()}, files)


# ---- running a plan ---------------------------------------------------------------------------------
TaskOutcome = tuple[Task, Any, BaseException | None]


def run_serial(tasks: Sequence[Task]) -> Iterator[TaskOutcome]:
    """Run the plan in this process, in order (tasks come parents first); a failure fails its dependents."""
    results: dict[str, Any] = {}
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


def run_dask(client: Any, tasks: Sequence[Task], held: list | None = None) -> Iterator[TaskOutcome]:
    """Submit the plan to a distributed Client and yield each task's outcome as it completes. Inputs
    are submitted once and passed to their dependents as futures, so each worker fetches a parsed input
    at most once; the results of loads and analyses stay on the workers (their outcome's result is
    None). The futures are released at the end, or handed to `held` for the caller to release once
    its own work is done: releasing keeps the scheduler and workers busy for a few milliseconds, which
    then does not slow what the caller does next in this process (the library's root and library.json)."""
    from distributed import as_completed

    token = secrets.token_hex(4)
    futures: dict[str, Any] = {}
    by_dask_key: dict[str, Task] = {}
    # Runs of tasks alike (same function, arity and priority: a library's blend chunks) go to the
    # scheduler in one client.map, one graph update for all of them instead of one per task (each
    # update costs the scheduler ~1 ms of CPU, which a worker on the same machine loses).
    batch: list[Task] = []
    keys_of = {t.key: f"{t.stage}-{t.label}-{t.key[:12]}-{token}" for t in tasks}
    facts = cluster_facts(client)
    deal = _dealer(facts["threads"], queued=_queued_tasks(facts, tasks, keys_of))

    def flush() -> None:
        if not batch:
            return
        t0 = batch[0]
        for worker, tasks_ in deal(t0.stage, list(batch)):
            keys = [keys_of[t.key] for t in tasks_]
            columns = zip(*[[futures[a.key] if isinstance(a, Ref) else a for a in t.args] for t in tasks_],
                          strict=True)
            where = {"workers": [worker], "allow_other_workers": True} if worker else {}
            futs = client.map(t0.func, *columns, key=keys, pure=False, retries=0, priority=_priority(t0), **where)
            for t, k, fut in zip(tasks_, keys, futs, strict=True):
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
        # A parsed input or a spectrum stays on the workers (its dependents' business only): it is
        # not fetched at all. A blend chunk's records are read from the library's store, where the
        # workers committed them (Task.read_back): no round trip to a worker, whose event loop would
        # take the CPU from its blends (this process's loop: 0.070 -> 0.052 CPU-s a library on 2
        # workers, tools/bench/library.py). What is fetched (a render's record, a failed chunk's
        # errors) is fetched in one gather per batch of completions.
        pending = len(futures)
        ac = as_completed(list(futures.values()))
        while pending:
            batch = ac.next_batch(block=True)
            pending -= len(batch)
            results: dict[str, Any] = {}
            for fut in batch:
                t = by_dask_key[fut.key]
                if fut.status != "finished":
                    yield t, None, fut.exception()
                elif t.stage in _KEPT_ON_WORKERS:
                    yield t, None, None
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


def cluster_facts(client: Any) -> dict[str, Any]:
    """What placement needs to know of the cluster, in one round trip: each worker's threads, and how
    its scheduler queues root-ish tasks (`_scheduler_facts`). A scheduler that does not run client
    code (distributed.scheduler.pickle off) is taken as one that does not queue."""
    try:
        return client.run_on_scheduler(_scheduler_facts)
    except Exception:  # noqa: BLE001 - any refusal: the workers from scheduler_info, no queuing
        info = client.scheduler_info().get("workers", {})
        return {"threads": {w: int(i.get("nthreads") or 1) for w, i in info.items()}, "saturation": math.inf,
                "rootish": (0, 0)}


def _scheduler_facts(dask_scheduler: Any) -> dict[str, Any]:
    return {"threads": {w: ws.nthreads for w, ws in dask_scheduler.workers.items()},
            "saturation": float(getattr(dask_scheduler, "WORKER_SATURATION", math.inf)),
            "rootish": (getattr(dask_scheduler, "rootish_tg_threshold", 0),
                        getattr(dask_scheduler, "rootish_tg_dependencies_threshold", 0))}


def _queued_tasks(facts: dict[str, Any], tasks: Sequence[Task], keys_of: dict[str, str]) -> set[str]:
    """The tasks (keys) the scheduler will queue and hand to whichever worker has a free slot (dynamic
    balance, inputs fetched where needed): its queuing is on, and the task's group is root-ish there:
    more tasks than twice the cluster's threads, depending on few task groups (distributed's
    `Scheduler.is_rootish`; a group is the key's prefix, `dask.utils.key_split`). Tasks with placement
    hints are never root-ish, so only those not queued get any."""
    from dask.utils import key_split

    if not math.isfinite(facts["saturation"]) or not facts["threads"]:
        return set()
    group_of = {t.key: key_split(keys_of[t.key]) for t in tasks}
    members: dict[str, list[Task]] = {}
    for t in tasks:
        members.setdefault(group_of[t.key], []).append(t)
    groups_max, tasks_max = facts["rootish"]
    threads = sum(facts["threads"].values())
    queued: set[str] = set()
    for group in members.values():
        deps = {group_of[d] for t in group for d in t.deps if d in group_of}
        if len(group) > 2 * threads and len(deps) < groups_max and sum(len(members[g]) for g in deps) < tasks_max:
            queued.update(t.key for t in group)
    return queued


def _dealer(threads: dict[str, int], queued: set[str] = frozenset()
            ) -> Callable[[str, list[Task]], list[tuple[str | None, list[Task]]]]:
    """Placement hints: loads, and blend chunks the scheduler does not queue (`_queued_tasks`), dealt
    round-robin over the workers in plan order (loose: any worker may still take or steal a task).
    Left to itself the scheduler puts a task it does not queue only where its inputs already are, so
    whichever worker happened to analyse the standard and an impression got every blend of that
    impression (measured: 114 ms of one worker's idle tail in a 0.4 s library on two), and its work
    stealing does not move tasks of a few milliseconds. Dealt, each worker fetches each spectrum at
    most once and the blends split evenly. A worker gets one turn per thread it has. Analyses follow
    their loads; renders are left to the scheduler."""
    seats = [w for level in range(max(threads.values(), default=0)) for w in sorted(threads) if threads[w] > level]
    turn = {"load": 0, "variant": 0}

    def deal(stage: str, tasks: list[Task]) -> list[tuple[str | None, list[Task]]]:
        free = [t for t in tasks if t.key in queued]
        if len(threads) < 2 or stage not in turn or len(free) == len(tasks):
            return [(None, tasks)]
        hands: dict[str | None, list[Task]] = {None: free} if free else {}
        for t in tasks:
            if t.key not in queued:
                hands.setdefault(seats[turn[stage] % len(seats)], []).append(t)
                turn[stage] += 1
        return list(hands.items())

    return deal


_KEPT_ON_WORKERS = ("load", "analyze")  # results only other tasks use


def _priority(task: Task) -> int:
    """Its Dask priority (higher first), by stage."""
    return _PRIORITY.get(task.stage, 0)


CONNECT_TIMEOUT = "10s"  # to a scheduler given by address

# The LocalCluster impress starts, set for many tasks of a few milliseconds on a machine whose every
# core runs a worker (tools/bench/library.py, 2 workers on 2 cores):
LOCAL_CLUSTER_CONFIG = {
    # Queuing: each single-threaded worker holds one task running and one ready (ceil(1.1) slots), and
    # takes the next from the scheduler's queue as it frees one: the workers finish together (the
    # last one done 35 -> 8 ms after the first, median of 12 builds) where a static deal of the
    # blends left one idle while the other finished its share.
    "distributed.scheduler.worker-saturation": 1.1,
    # ... for every blend chunk: they depend on one spectrum per input, which every worker fetches
    # once, so they are root-ish whatever the number of inputs (the default 5 stops at 4 inputs).
    "distributed.scheduler.rootish-taskgroup": 1000,
    "distributed.scheduler.rootish-taskgroup-dependencies": 1000,
    # No statistical profiler in the workers: its sampling thread takes CPU from the blends (0.50 ->
    # 0.45 s a library).
    "distributed.worker.profile.enabled": False,
    # Housekeeping at a calmer pace. An idle 2-worker cluster used 84 ms of CPU a second (44 in this
    # process: scheduler and nannies; 40 in the workers), mostly the 20 ms event-loop tick of every
    # server, the nannies' 100 ms memory polls and the 0.5 s system monitors; with these, 15 ms.
    "distributed.admin.tick.interval": "1s",  # (blocked-loop warnings still at distributed.admin.tick.limit)
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
}

# Inputs first, then blends, then renders: a library is usable (root written) before its renders.
# (plan_library orders the inputs: the standard first, its loads before their analyses.)
_PRIORITY = {"load": 1000, "analyze": 1000, "variant": 10, "render": 0}


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, library: str | None = None
                ) -> Iterator[Any]:
    """A distributed Client: to the cluster at `scheduler` (waiting for `workers` workers when given),
    or to a LocalCluster of `workers` single-threaded worker processes (default: one per CPU this
    process may use), each bound to a CPU of its own when there is one per CPU (PinnedWorker). A
    smaller cluster is left unbound: two runs of it at once would otherwise share the same CPUs."""
    from distributed import Client, LocalCluster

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
            _set_up_workers(client)
            yield client
        finally:
            client.close()
        return
    import dask

    n = workers or len(usable_cpus())
    bind = bound_cpus(n)
    # The LocalCluster's settings (LOCAL_CLUSTER_CONFIG); USD on one thread per worker
    # (pipeline/impress/runtime.py); the workers' allocator is set by the ImpressWorker plugin, on any cluster.
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=logging.ERROR, env=dict(ONE_USD_THREAD_ENV))
    try:
        with Client(cluster) as client:
            _set_up_workers(client)
            if bind:
                from impress.batch.worker_setup import PinnedWorker

                client.register_plugin(PinnedWorker(bind))
            yield client
    finally:
        cluster.close()


def bound_cpus(workers: int) -> list[int] | None:
    """The CPUs dask_client binds a LocalCluster of this many workers to (worker i to the i-th), or
    None when it leaves them unbound: only a cluster of one worker per usable CPU is bound (each
    worker owns a core anyway; a smaller cluster bound would share its CPUs with a second run)."""
    cpus = usable_cpus()
    return cpus if workers == len(cpus) > 1 else None


def _set_up_workers(client: Any) -> None:
    from impress.batch.worker_setup import ImpressWorker

    client.register_plugin(ImpressWorker())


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
