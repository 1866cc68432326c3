"""The environment of the worker processes impress starts itself (a LocalCluster's): one USD thread and
one BLAS thread per worker, so that N single-threaded workers on N cores do not each spread their work
over every core (ordinary protection against oversubscription). Nothing else about a process is changed.

Both must be in a process's environment before it starts: USD reads PXR_WORK_THREAD_LIMIT when its
libraries load, and `Work.SetConcurrencyLimit(1)` called later leaves one of the dispatcher's threads
spinning (measured: CPU time twice the wall time, in every stage); OpenBLAS and OpenMP read theirs when
numpy loads. (TF_ENV_SETTING_ALERTS_ENABLED=0 silences USD's note that a setting is overridden.)
"""

from __future__ import annotations

ONE_USD_THREAD_ENV = {"PXR_WORK_THREAD_LIMIT": "1", "TF_ENV_SETTING_ALERTS_ENABLED": "0"}
ONE_BLAS_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
WORKER_ENV = {**ONE_USD_THREAD_ENV, **ONE_BLAS_THREAD_ENV}  # every LocalCluster worker impress starts
