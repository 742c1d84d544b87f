"""The add-on's per-scan jobs (Register Scans, Predict Landmarks): one way of running them.

The scans are worked on by the core's runner (core/jobs.run_per_scan: progress count, cancel
between scans) on a worker thread that touches no Blender data (it gets arrays and returns
arrays; the native calls release the GIL). The main thread stores each result into Blender data
from a 0.1 s timer, one per tick, so the UI stays live; ESC stops after the scan in flight (its
result is dropped) and stores every result already finished. With bpy.app.background (no window)
the same runner works on the main thread and each result is stored as it comes.

    job = WorkerJob(jobs, work, verb="registering")    # jobs [(name, ...)], work(name, ...) -> result
    store = ResultStore(job, store_one)                # store_one(context, name, result) -> None | problem
    ModalJobOperator.start_job(context, store)         # in an operator's run(): modal or synchronous
"""
from __future__ import annotations

import queue
import threading
import time
from typing import Callable

import bpy

from .common import redraw_ui, sentence

# The jobs in progress, by kind (ModalJobOperator.job_kind), at most one each per Blender session. Module
# state, not scene properties: a .blend saved (or Blender crashing) during a job must not carry
# "already running" with it.
_RUNNING: dict = {}


def running(kind: str | None = None) -> "ResultStore | None":
    """The running job of that kind ("register", "predict"), or of any kind when kind is None."""
    if kind is not None:
        return _RUNNING.get(kind)
    return next(iter(_RUNNING.values()), None)


class WorkerJob:
    """Runs work(name, *rest) for every job (name, *rest) through core.jobs.run_per_scan on a worker
    thread; the main thread polls the finished items (name, result, exception, seconds).

    cancel() stops after the scan in flight (its result is dropped); everything already polled or
    still waiting in the queue is kept."""

    def __init__(self, jobs, work: Callable, *, verb: str):
        self.total = len(jobs)
        self.names = [j[0] for j in jobs]
        self.verb = verb               # the status line's word: "registering X (2/5)"
        self._jobs = jobs
        self._work = work
        self._results: queue.Queue = queue.Queue()
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"bodymodel-{verb.split()[0]}", daemon=True)
        self.received = 0
        self.worked = 0        # scans the worker has finished (ahead of `received` while results wait to be stored)
        self.finished = False

    def _one(self, i: int):
        name, *rest = self._jobs[i]
        t0 = time.perf_counter()
        try:
            return (name, self._work(name, *rest), None, time.perf_counter() - t0)
        except Exception as exc:  # reported on the main thread
            return (name, None, exc, time.perf_counter() - t0)

    def _run(self, deliver: Callable | None = None):
        from ..core.jobs import run_per_scan

        def progress(done, _n, item):
            if self._cancel.is_set():   # ESC came while this scan ran: its result is dropped
                return
            self.worked = done
            if deliver is not None:
                self.received += 1
                deliver(item)
            else:
                self._results.put(item)
        try:
            run_per_scan(self._one, self.total, progress=progress, cancel=self._cancel)
        finally:
            self._results.put(None)

    def start(self):
        self._thread.start()
        return self

    def run_here(self, deliver: Callable) -> None:
        """The same runner on this thread (background Blender): deliver(item) as each scan ends."""
        self._run(deliver)
        self.finished = True

    def cancel(self):
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    def poll(self, budget_s: float = 0.05, max_items: int | None = None):
        """Finished items [(name, result, exception, seconds)] that arrived, within budget_s and
        at most max_items (None: no limit)."""
        out = []
        t_end = time.perf_counter() + budget_s
        while not self.finished and (max_items is None or len(out) < max_items):
            try:
                item = self._results.get_nowait()
            except queue.Empty:
                break
            if item is None:
                self.finished = True
                break
            self.received += 1
            out.append(item)
            if time.perf_counter() > t_end:
                break
        return out

    def join(self, timeout=None):
        self._thread.join(timeout)

    @property
    def count(self) -> int:
        """Scans done: the worker's count (ahead of the results stored so far)."""
        return max(self.worked, self.received)

    def progress(self) -> tuple[float, str]:
        """(fraction, status line) from the worker's count, not from the results stored so far."""
        n = self.count
        nxt = self.names[n] if n < self.total else ""
        stored = f", {self.received} stored" if self.received < n else ""
        return n / self.total, (f"{self.verb} {nxt} ({n + 1}/{self.total}{stored})" if nxt
                                else f"storing the results ({self.received}/{self.total})")


class ResultStore:
    """The main thread's side of a WorkerJob: stores finished results into Blender data.

    store_one(context, name, result) stores one result and returns None, or a sentence saying why
    it could not be stored (the scan was deleted while the job ran, ...); on_failure(name) is
    called for a scan whose work failed or could not be stored."""

    def __init__(self, job: WorkerJob, store_one: Callable | None = None, on_failure: Callable | None = None):
        self.job = job
        if store_one is not None:
            self.store_one = store_one
        self._on_failure = on_failure
        self.done = 0
        self.failed: list[str] = []

    def store_one(self, context, name, result) -> str | None:   # noqa: D401 - overridden or given
        raise NotImplementedError

    def store(self, context, items) -> None:
        sp = context.scene.bodymodel
        for name, result, exc, _secs in items:
            if exc is None:
                try:
                    problem = self.store_one(context, name, result)
                except (ValueError, RuntimeError, TypeError, KeyError) as e:
                    problem = sentence(e)
            else:
                problem = sentence(exc)
            if problem is None:
                self.done += 1
            else:
                self.failed.append(f"{name}: {problem}")
                if self._on_failure is not None:
                    self._on_failure(name)
            sp.job_progress, sp.job_status = self.job.progress()

    def tick(self, context) -> bool:
        """One timer tick: at most one finished result stored. True when the job has ended."""
        self.store(context, self.job.poll(0.05, max_items=1))
        return self.job.finished

    def cancel_and_drain(self, context):
        """ESC: stop the worker after the scan in flight, then store every result already finished."""
        self.job.cancel()
        self.store(context, self.job.poll(float("inf")))


class ModalJobOperator:
    """Mixin of an operator that runs a WorkerJob: start_job() from run(), then the modal timer
    loop (one stored result per 0.1 s tick, progress from the worker's count), ESC, the end and
    cancel. The operator sets job_kind (its slot in running()) and implements
    finish(context, done, total, failed, cancelled) -> the operator's result set."""

    job_kind = ""
    _timer = None

    def invoke(self, context, event):   # no dialog: the panel's settings are the job's
        return self.execute(context)

    def start_job(self, context, store: ResultStore):
        if bpy.app.background or not context.window_manager.windows:
            store.job.run_here(lambda item: store.store(context, [item]))
            return self.finish(context, store.done, store.job.total, store.failed, cancelled=False)
        job = store.job
        _RUNNING[self.job_kind] = store
        sp = context.scene.bodymodel
        sp.job_progress, sp.job_status = job.progress()
        wm = context.window_manager
        wm.progress_begin(0, job.total)
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.modal_handler_add(self)
        job.start()
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        store = _RUNNING.get(self.job_kind)
        if store is None:  # the job was dropped (file loaded)
            return self._end(context, cancelled=True)
        stored = store.done
        if event.type == "ESC" and event.value == "PRESS":
            store.cancel_and_drain(context)
            self._push_undo_if_stored(store, stored)
            return self._end(context, cancelled=True)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        finished = store.tick(context)
        self._push_undo_if_stored(store, stored)
        context.window_manager.progress_update(store.job.count)
        context.scene.bodymodel.job_progress, context.scene.bodymodel.job_status = store.job.progress()
        redraw_ui(context)
        if finished:
            return self._end(context, cancelled=False)
        return {"PASS_THROUGH"}

    def _push_undo_if_stored(self, store: ResultStore, stored_before: int) -> None:
        """Each result the modal job stores is an undo step of its own: an undo while the job runs
        (or after it) then takes back the last result, not everything stored since the artist's
        last step plus that step (Blender's undo restores the last step pushed)."""
        if store.done != stored_before:
            bpy.ops.ed.undo_push(message=self.bl_label)

    def _remove_timer(self, context):
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None

    def _end(self, context, cancelled):
        store = _RUNNING.pop(self.job_kind, None)
        self._remove_timer(context)
        context.window_manager.progress_end()
        if store is None:
            return {"CANCELLED"}
        out = self.finish(context, store.done, store.job.total, store.failed, cancelled)
        redraw_ui(context)
        return out   # FINISHED with the UNDO option: the whole job is one undo step

    def cancel(self, context):
        store = _RUNNING.pop(self.job_kind, None)
        if store is not None:
            store.job.cancel()
        self._remove_timer(context)


@bpy.app.handlers.persistent
def _drop_jobs_on_load(*_args):
    """A file load ends the jobs' modal operators: stop the workers and forget the jobs."""
    for kind in list(_RUNNING):
        store = _RUNNING.pop(kind, None)
        if store is not None:
            store.job.cancel()


def register_handlers():
    if _drop_jobs_on_load not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_drop_jobs_on_load)


def unregister_handlers():
    _drop_jobs_on_load()
    if _drop_jobs_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_drop_jobs_on_load)
