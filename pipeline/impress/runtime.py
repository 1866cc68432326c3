"""Process settings for the pipeline's own processes: the `impress` command and its Dask workers.

Allocator: glibc's malloc, by default, adjusts its mmap threshold as memory is freed and returns the
top of the heap to the system whenever more than twice that threshold lies free there. A blend
allocates and frees a few hundred arrays of 10 KiB to 1 MiB; depending on how the heap is laid out, in
about one process in four the same ~1.7 MB is returned and page-faulted back in on every blend
(measured here: 430 minor faults and +0.6 ms on a 4.8 ms blend from scratch), and Dask's own worker
setting (MALLOC_TRIM_THRESHOLD_ = 64 KiB, for memory reporting) makes that the rule. Fixed thresholds
well above a blend's working set keep freed memory for reuse instead: no faults, in every process.
The cost is memory held after a peak (at most the trim threshold), which a batch tool can afford.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

MMAP_THRESHOLD = 32 << 20  # bytes: allocations below come from the heap (glibc's maximum for it)
TRIM_THRESHOLD = 256 << 20  # bytes: free memory kept at the top of the heap before it is returned

_M_TRIM_THRESHOLD = -1  # mallopt parameters (malloc.h)
_M_MMAP_THRESHOLD = -3
_tuned = False


def tune_allocator() -> bool:
    """Set glibc malloc's mmap and trim thresholds for this process (see the module docstring); True
    when they are set (now or before), False where there is no glibc mallopt (other C libraries,
    other systems), which changes nothing else."""
    global _tuned
    if _tuned:
        return True
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    _tuned = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _tuned


# USD's work dispatcher on one thread, for a process that is one worker of several on its machine (a
# Dask worker has one task thread, as its BLAS has one thread): set in the environment of a process
# before it starts, since Work.SetConcurrencyLimit(1) called later leaves one of the dispatcher's
# threads spinning (measured: CPU time twice the wall time, in every stage). Writing a blend's layer
# is small work that USD would otherwise spread over every core: 100 layers took 0.30 s wall and
# 0.42 s CPU with its default pool here, 0.33 s and 0.33 s with one thread. (The second variable
# silences USD's note that the first is set.)
ONE_USD_THREAD_ENV = {"PXR_WORK_THREAD_LIMIT": "1", "TF_ENV_SETTING_ALERTS_ENABLED": "0"}


def usable_cpus() -> list[int]:
    """The CPUs this process may run on (its affinity mask: a container's or taskset's limit), in
    order; every CPU of the machine where the system has no affinity calls."""
    import os

    getaffinity = getattr(os, "sched_getaffinity", None)
    return sorted(getaffinity(0)) if getaffinity else list(range(os.cpu_count() or 1))


def pin_to_cpu(cpu: int) -> bool:
    """Bind every thread of this process to one CPU (threads started later inherit it from the thread
    that starts them); False where the system has no affinity calls."""
    import os

    if not hasattr(os, "sched_setaffinity") or not os.path.isdir("/proc/self/task"):
        return False
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), {cpu})
        except ProcessLookupError:  # a thread that has just ended
            pass
    return True
