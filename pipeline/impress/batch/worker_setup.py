"""The setup every Dask worker that runs impress tasks gets, on a LocalCluster or an existing cluster:
registered by impress.batch.graph.dask_client (imported only where Dask is used)."""

from __future__ import annotations

from typing import Any

from distributed import WorkerPlugin


class ImpressWorker(WorkerPlugin):
    """USD schemas registered and the allocator as the impress command runs it (pipeline/impress/runtime.py).
    Dask starts workers with a 64 KiB trim threshold, and a worker's blends ran 40-60% slower than the
    same blends in the client's process until it was set (1.5 -> 1.06 ms a synthesis, 3.2 -> 2.4 ms a
    layer write). (USD's threads can only be limited before a worker starts: dask_client does that for
    its LocalCluster.)"""

    name = "impress-worker"

    def setup(self, worker: Any) -> None:
        import impress  # noqa: F401 - registers the schemas
        from impress.runtime import tune_allocator

        tune_allocator()


class PinnedWorker(WorkerPlugin):
    """Binds a LocalCluster worker to a CPU of its own: the worker named i (LocalCluster names them
    0..n-1) to cpus[i]. For a cluster of one single-threaded worker per CPU only (dask_client), where
    each worker owns a core anyway: unbound, the kernel moves a worker's task and event-loop threads
    between the cores and wakes the client's scheduler on a worker's core while another sits idle
    (tools/bench/library.py: 2 workers on 2 cores 7% faster bound). Re-applied to a worker its nanny
    restarts."""

    name = "impress-pinned-worker"

    def __init__(self, cpus: list[int]) -> None:
        self.cpus = list(cpus)

    def setup(self, worker: Any) -> None:
        from impress.runtime import pin_to_cpu

        if isinstance(worker.name, int) and 0 <= worker.name < len(self.cpus):
            pin_to_cpu(self.cpus[worker.name])
