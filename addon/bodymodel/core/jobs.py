"""The per-scan job runner (bpy-free) of registration, model-prior rounds and the add-on's jobs
(blender/modal_job.py): one scan per task on a few threads (the native calls release the GIL),
progress from the worker's count, cancel between scans."""
from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

__all__ = ["run_per_scan"]


def run_per_scan(work: Callable[[int], object], n: int, *, jobs: int = 1,
                 progress: Callable[[int, int, object], None] | None = None,
                 cancel: threading.Event | None = None) -> list:
    """Runs work(i) for i in 0..n-1 on `jobs` threads (the native calls release the GIL) and
    returns the outcomes in scan order, None for scans skipped after `cancel` was set.
    progress(done, n, outcome) is called once per finished scan, from one thread at a time."""
    outcomes: list = [None] * n
    done = 0
    lock = threading.Lock()

    def one(i: int) -> None:
        nonlocal done
        if cancel is not None and cancel.is_set():
            return
        outcomes[i] = work(i)
        with lock:
            done += 1
            if progress is not None:
                progress(done, n, outcomes[i])

    if jobs <= 1:
        for i in range(n):
            one(i)
    else:
        with ThreadPoolExecutor(max_workers=jobs) as pool:
            list(pool.map(one, range(n)))
    return outcomes
