"""The one threads policy: how many threads the native libraries (torch, OpenCV, the BLAS
pools numpy and OpenCV carry) may use for a block of work.

Training, streaming, voice activity, corpus workers and the benchmarks all set threads
through ``compute_threads``; nothing else calls ``torch.set_num_threads`` or
``cv2.setNumThreads``. torch and OpenCV are touched only where they are already loaded,
so the policy itself imports neither.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

# Environment variables that native libraries imported later read for their pools.
ONE_THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

_BLAS: list = []  # threadpoolctl's controller, made once the native libraries are loaded


def _blas():
    from threadpoolctl import ThreadpoolController

    if not _BLAS:
        _BLAS.append(ThreadpoolController())
    return _BLAS[0]


@contextmanager
def compute_threads(n: int) -> Iterator[None]:
    """torch's intra-op thread count, OpenCV's and the BLAS libraries' (numpy's OpenBLAS,
    the one OpenCV bundles) set to ``n`` for the block, and restored after it. OpenCV's
    own pool would otherwise split each frame's decoding and resizing over the cores,
    which at these sizes costs more than it saves; and the folded step's small numpy
    products would wake a second BLAS thread that only spins (in a pool of two workers
    on two cores, it halved the sessions a second). torch and OpenCV only where they are
    already loaded: the folded step runs without torch."""
    torch, cv2 = sys.modules.get("torch"), sys.modules.get("cv2")
    before = torch.get_num_threads() if torch else 0
    before_cv = cv2.getNumThreads() if cv2 else 0
    if torch:
        torch.set_num_threads(n)
    if cv2:
        cv2.setNumThreads(n)
    try:
        with _blas().limit(limits=n, user_api="blas"):
            yield
    finally:
        if torch:
            torch.set_num_threads(before)
        if cv2:
            cv2.setNumThreads(before_cv)


def one_thread_for_good() -> None:
    """A worker process's native libraries on one thread each, for the rest of its life:
    the workers are the parallelism. A second thread a worker (torch's, for one) only
    competes with the other workers for the cores; Ray starts its workers so
    (OMP_NUM_THREADS=1)."""
    from threadpoolctl import threadpool_limits

    os.environ.update(dict.fromkeys(ONE_THREAD_ENV, "1"))  # for libraries imported later
    torch = sys.modules.get("torch")  # already imported by the pool's forkserver
    if torch is not None:
        torch.set_num_threads(1)
    # The BLAS pools numpy and OpenCV started in the forkserver, before the variables
    # above were set: a second BLAS thread a worker cost a pool of two half its speed.
    threadpool_limits(1)
