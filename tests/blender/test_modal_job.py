"""The add-on's one way of running per-scan work (blender/modal_job.py): the core's runner on a
worker thread, results stored on the main thread, ESC, the synchronous path, the job slots."""
from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import bpy
import pytest


def _drain(store, context, seconds=10.0):
    t_end = time.time() + seconds
    while not store.tick(context) and time.time() < t_end:
        time.sleep(0.005)


def test_the_worker_goes_through_the_cores_runner(addon, monkeypatch):
    """A WorkerJob works its scans through core.jobs.run_per_scan (one runner for the CLI, the
    rounds and the add-on): replacing that runner changes what the job does."""
    from bodymodel.blender.modal_job import WorkerJob
    from bodymodel.core import jobs as core_jobs
    seen = []
    real = core_jobs.run_per_scan

    def spy(work, n, **kw):
        seen.append(n)
        return real(work, n, **kw)

    monkeypatch.setattr(core_jobs, "run_per_scan", spy)
    job = WorkerJob([("a", 1), ("b", 2)], lambda name, x: f"{name}{x}", verb="doubling").start()
    job.join(10)
    assert seen == [2]
    got = job.poll(float("inf"))
    assert [(g[0], g[1], g[2]) for g in got] == [("a", "a1", None), ("b", "b2", None)] and job.finished


def test_a_failing_scan_is_an_item_and_the_others_still_run(addon):
    from bodymodel.blender.modal_job import WorkerJob

    def work(name):
        if name == "b":
            raise ValueError("scan b has no faces")
        return name.upper()

    job = WorkerJob([("a",), ("b",), ("c",)], work, verb="checking").start()
    job.join(10)
    got = job.poll(float("inf"))
    assert [g[1] for g in got] == ["A", None, "C"]
    assert isinstance(got[1][2], ValueError) and "no faces" in str(got[1][2])


def test_esc_drops_the_scan_in_flight_and_keeps_the_finished_ones(scene):
    from bodymodel.blender.modal_job import ResultStore, WorkerJob
    gate, started = threading.Event(), threading.Event()

    def work(name):
        if name == "b":
            started.set()
            gate.wait(5)
        return name

    stored = []
    job = WorkerJob([("a",), ("b",), ("c",)], work, verb="working on").start()
    store = ResultStore(job, lambda _c, name, result: stored.append(result))
    assert started.wait(5)
    store.cancel_and_drain(bpy.context)   # "a" waited in the queue: stored; "b" is in flight
    gate.set()
    job.join(5)
    store.store(bpy.context, job.poll(float("inf")))
    assert stored == ["a"] and store.done == 1 and store.failed == [] and job.finished
    assert job.worked == 1   # neither the dropped scan nor the one after it counts as worked


def test_the_synchronous_path_stores_each_result_as_it_comes(scene):
    """Background Blender: the same runner on the main thread, each result stored before the next
    scan starts; a result that cannot be stored is a failure sentence naming the scan."""
    from bodymodel.blender.modal_job import ResultStore, WorkerJob
    order = []

    def work(name):
        order.append(("work", name))
        return name

    def store_one(_c, name, _result):
        order.append(("store", name))
        return "the scan was deleted while the job ran." if name == "b" else None

    failed_names = []
    job = WorkerJob([("a",), ("b",)], work, verb="working on")
    store = ResultStore(job, store_one, on_failure=failed_names.append)
    job.run_here(lambda item: store.store(bpy.context, [item]))
    assert order == [("work", "a"), ("store", "a"), ("work", "b"), ("store", "b")]
    assert store.done == 1 and store.failed == ["b: the scan was deleted while the job ran."]
    assert failed_names == ["b"] and job.finished and job.count == 2
    assert scene.bodymodel.job_progress == 1.0


def test_predict_landmarks_runs_on_the_same_job_and_says_what_it_does(scene):
    """Predict Landmarks' modal job is a WorkerJob + ResultStore as Register's is: its status line
    names the scan being predicted, and a scan deleted meanwhile is one failure sentence."""
    from bodymodel.blender import modal_job, ops_landmarks
    me = bpy.data.meshes.new("p0")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("p0", me)
    scene.collection.objects.link(obj)
    gate = threading.Event()

    def work(name, *_):
        if name == "p1":
            gate.wait(5)
        return SimpleNamespace(landmarks={}, confidence={})

    job = modal_job.WorkerJob([("p0", None, {}), ("p1", None, {})], work, verb="predicting landmarks of")
    assert job.progress() == (0.0, "predicting landmarks of p0 (1/2)")
    store = modal_job.ResultStore(job.start(), ops_landmarks._store_one_prediction)
    t_end = time.time() + 5
    while store.done == 0 and time.time() < t_end:
        store.tick(bpy.context)
        time.sleep(0.005)
    assert store.done == 1 and obj.bodymodel.status == "predicted"
    assert scene.bodymodel.job_status == "predicting landmarks of p1 (2/2)"
    gate.set()
    _drain(store, bpy.context)
    assert store.failed == ["p1: the scan was deleted while the job ran."]   # no object p1


def test_one_job_of_each_kind_and_a_file_load_drops_them(scene):
    from bodymodel.blender import modal_job, ops_register
    from bodymodel.blender.modal_job import ResultStore, WorkerJob
    job = WorkerJob([("a",)], lambda name: name, verb="working on")
    modal_job._RUNNING["register"] = ResultStore(job, lambda *_: None)
    try:
        assert ops_register.job_running() and modal_job.running() is not None
        assert modal_job.running("predict") is None
        with pytest.raises(RuntimeError, match="already running"):   # Register refuses a second one
            bpy.ops.bodymodel.register_scans()
        assert bpy.ops.bodymodel.predict_landmarks.poll()   # the operator is there, but refuses:
        with pytest.raises(RuntimeError, match="already running"):
            bpy.ops.bodymodel.predict_landmarks()
        modal_job._drop_jobs_on_load()
        assert not ops_register.job_running() and modal_job.running() is None and job.cancelled
    finally:
        modal_job._RUNNING.clear()
