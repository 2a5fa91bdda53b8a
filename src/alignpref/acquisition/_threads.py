"""Worker threads for the float32 passes: numpy releases the GIL in its loops and in BLAS calls.

A pass splits its candidates into blocks and each worker thread takes every ``n``-th block with
its own buffers, so ``n`` threads keep ``n`` cores busy with both the elementwise work and the
matrix products. The number of threads follows the BLAS thread limit in effect (what
``threadpoolctl.threadpool_limits`` sets, as the experiment sweeps do with one thread per
process), and while the workers run each BLAS call is limited to one thread.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from threadpoolctl import ThreadpoolController

_CONTROLLER: list[ThreadpoolController] = []


def _controller() -> ThreadpoolController:
    """numpy's BLAS, found once (threadpoolctl scans the loaded libraries: about a millisecond)."""
    if not _CONTROLLER:
        _CONTROLLER.append(ThreadpoolController())
    return _CONTROLLER[0]


def default_threads(requested: int | None) -> int:
    """``requested``, or (``None``) the BLAS thread limit in effect, at most the number of cores."""
    if requested is not None:
        return max(1, int(requested))
    blas = _controller().select(user_api="blas")
    limit = max((library.num_threads for library in blas.lib_controllers), default=1)
    return max(1, min(limit, os.cpu_count() or 1))


def run_workers(work: Callable[[int, int], None], n_workers: int) -> None:
    """``work(worker, n_workers)`` for every worker, on ``n_workers`` threads (inline for one)."""
    if n_workers <= 1:
        work(0, 1)
        return
    with _controller().limit(limits=1, user_api="blas"), ThreadPoolExecutor(n_workers) as pool:
        for future in [pool.submit(work, worker, n_workers) for worker in range(n_workers)]:
            future.result()
