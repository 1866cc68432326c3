"""The setup every Dask worker that runs impress tasks gets, on a LocalCluster or an existing cluster:
registered by pipeline.batch.graph.dask_client (imported only where Dask is used)."""

from __future__ import annotations

from typing import Any

from distributed import WorkerPlugin


class ImpressWorker(WorkerPlugin):
    """USD schemas registered and the allocator as the impress command runs it (pipeline/runtime.py).
    Dask starts workers with a 64 KiB trim threshold, and a worker's blends ran 40-60% slower than the
    same blends in the client's process until it was set (1.5 -> 1.06 ms a synthesis, 3.2 -> 2.4 ms a
    layer write). (USD's threads can only be limited before a worker starts: dask_client does that for
    its LocalCluster.)"""

    name = "impress-worker"

    def setup(self, worker: Any) -> None:
        import pipeline  # noqa: F401 - registers the schemas
        from pipeline.runtime import tune_allocator

        tune_allocator()
