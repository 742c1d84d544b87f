"""The add-on's per-scan jobs (Register Scans, Predict Landmarks): one way of running them.

The scans are worked on by the core's runner (core/jobs.run_per_scan: progress count, cancel
between scans) in a worker *process* (core/worker_process.py): Blender does not support Python
threads, and one running Python while Blender undoes crashed it. The worker gets arrays and
returns arrays; the main thread stores each result into Blender data from a 0.1 s timer, one per
tick, so the UI stays live; ESC stops the worker (the scan in flight is dropped) and stores every
result already finished. With bpy.app.background (no window) the same runner works in this process
on the main thread and each result is stored as it comes.

    job = WorkerJob(jobs, ".core.pipeline:register_for_job", common=(template, options),
                    verb="registering")                # work(*common, name, *rest) for (name, *rest)
    store = ResultStore(job, store_one)                # store_one(context, name, result) -> None | problem
    ModalJobOperator.start_job(context, store)         # in an operator's run(): modal or synchronous
"""
from __future__ import annotations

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
    """Runs work(*common, name, *rest) for every job (name, *rest) through core.jobs.run_per_scan in
    a worker process (start(), then poll() from the main thread's timer) or here (run_here()).
    work is "module:function", a module starting with "." being in this add-on's package, so the
    worker process can import it; common and the jobs go to it pickled.

    cancel() stops the worker: the scan in flight is dropped; every result already finished is kept."""

    def __init__(self, jobs, work: str, *, common: tuple = (), verb: str):
        self.total = len(jobs)
        self.names = [j[0] for j in jobs]
        self.verb = verb               # the status line's word: "registering X (2/5)"
        self._jobs = list(jobs)
        self._work = work
        self._common = tuple(common)
        self._run = None               # core.worker_process.ProcessRun once started
        self._cancelled = False
        self.received = 0
        self._worked = 0
        self.finished = False

    @property
    def worked(self) -> int:
        """Scans the worker has finished (ahead of `received` while results wait to be stored)."""
        if self._run is not None and not self.finished:
            self._worked = max(self._worked, self._run.finished_count())
        return self._worked

    def run_here(self, deliver: Callable) -> None:
        """The same runner in this process (background Blender): deliver(item) as each scan ends."""
        from ..core.jobs import run_per_scan
        from ..core.worker_process import resolve_work, work_one
        work = resolve_work(self._work)

        def progress(done, _n, item):
            self._worked = done
            self.received += 1
            deliver(item)
        run_per_scan(lambda i: work_one(work, self._common, self._jobs[i]), self.total, progress=progress)
        self.finished = True

    def start(self):
        from ..core.worker_process import ProcessRun
        self._run = ProcessRun(self._work, self._common, self._jobs)
        self._run.start()
        return self

    def cancel(self):
        self._cancelled = True
        if self._run is not None:
            self._run.kill()

    @property
    def cancelled(self) -> bool:
        return self._cancelled

    def poll(self, budget_s: float = 0.05, max_items: int | None = None):
        """Finished items [(name, result, exception, seconds)] that arrived, within budget_s and
        at most max_items (None: no limit). A worker that stopped without finishing (it crashed)
        gives its scan in flight and the ones after it as failures naming that."""
        run = self._run
        if self.finished or run is None:
            return []
        out = []
        t_end = time.perf_counter() + budget_s
        while max_items is None or len(out) < max_items:
            got = run.poll_files(1)
            if not got:
                break
            out += got
            if time.perf_counter() > t_end:
                break
        self.received += len(out)
        if max_items is not None and len(out) >= max_items and run.read < self.total:
            return out   # (with the last scan's result the job ends in this poll, below)
        if self._cancelled:
            run.wait(5)
            out += run.poll_files(None if max_items is None else max_items - len(out))
            self.received = run.read
            if run.finished_count() == run.read:
                self._end()
        elif run.read == self.total or run.completed() and run.finished_count() == run.read:
            self._end()
        elif run.ended() and run.finished_count() == run.read:   # it stopped without finishing
            how = run.stop_reason()
            for k, (name, *_rest) in enumerate(self._jobs[run.read:]):
                why = (f"the worker process {how} while working on it" if k == 0 else
                       f"it was not worked on: the worker process had {how.split(' after ')[0]}")
                out.append((name, None, RuntimeError(why), 0.0))
            self.received = self.total
            self._end()
        return out

    def _end(self):
        self._worked = max(self.worked, self.received)
        self.finished = True
        if self._run is not None:
            self._run.cleanup()

    def join(self, timeout=None):
        if self._run is not None:
            self._run.wait(timeout)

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
            # an ESC that comes after the worker finished every scan cancelled nothing
            return self._end_and_push(context, store, stored,
                                      cancelled=store.done + len(store.failed) < store.job.total)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        finished = store.tick(context)
        if finished:
            return self._end_and_push(context, store, stored, cancelled=False)
        self._push_undo_if_stored(store, stored)
        context.window_manager.progress_update(store.job.count)
        context.scene.bodymodel.job_progress, context.scene.bodymodel.job_status = store.job.progress()
        redraw_ui(context)
        return {"PASS_THROUGH"}

    def _push_undo_if_stored(self, store: ResultStore, stored_before: int) -> None:
        """Each result the modal job stores is an undo step of its own: an undo while the job runs
        (or after it) then takes back the last result, not everything stored since the artist's
        last step plus that step (Blender's undo restores the last step pushed)."""
        if store.done != stored_before:
            bpy.ops.ed.undo_push(message=self.bl_label)

    def _end_and_push(self, context, store: ResultStore, stored_before: int, cancelled: bool):
        """The job's end: finish() (the outlier flags judged again, the status line), then one
        undo step with the results of this tick, so a redo after an undo brings the flags back
        with the last result (they were set after the last step was pushed, and were lost)."""
        out = self._end(context, cancelled)
        if store.done != stored_before or (store.done and not cancelled):
            bpy.ops.ed.undo_push(message=self.bl_label)
        return out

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
