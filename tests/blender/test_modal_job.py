"""The add-on's one way of running per-scan work (blender/modal_job.py): the core's runner in a
worker process, results stored on the main thread, ESC, a worker that crashes, the synchronous
path, the job slots. The work functions are in job_work.py (the worker process imports them)."""
from __future__ import annotations

import os
import time

import bpy
import pytest


def _drain(store, context, seconds=20.0):
    t_end = time.time() + seconds
    while not store.tick(context) and time.time() < t_end:
        time.sleep(0.005)


def _poll_all(job, seconds=20.0):
    got, t_end = [], time.time() + seconds
    while not job.finished and time.time() < t_end:
        got += job.poll(float("inf"))
        time.sleep(0.01)
    return got


def _wait_for(path, seconds=20.0):
    t_end = time.time() + seconds
    while not os.path.exists(path) and time.time() < t_end:
        time.sleep(0.01)
    return os.path.exists(path)


def test_the_worker_process_returns_each_result_in_order(addon):
    from bodymodel.blender.modal_job import WorkerJob
    job = WorkerJob([("a", 1), ("b", 2)], "job_work:tag", verb="doubling").start()
    folder = job._run.dir
    got = _poll_all(job)
    assert [(g[0], g[1], g[2]) for g in got] == [("a", "a1", None), ("b", "b2", None)] and job.finished
    assert job.count == 2 and not os.path.exists(folder)   # its folder is removed at the end


def test_the_work_runs_in_another_process_not_on_a_thread_of_blenders(addon):
    """Blender does not support Python threads (one running Python during an undo crashed Blender
    3.4 in 3 UI runs of 4): the job's work runs in a process of its own."""
    import threading
    from bodymodel.blender.modal_job import WorkerJob
    threads = threading.active_count()
    job = WorkerJob([("a",)], "job_work:pid", verb="checking").start()
    assert threading.active_count() == threads   # the job started no thread here
    got = _poll_all(job)
    assert got[0][2] is None and got[0][1] != os.getpid() and got[0][1] == job._run.proc.pid


def test_a_failing_scan_is_an_item_and_the_others_still_run(addon):
    from bodymodel.blender.modal_job import WorkerJob
    job = WorkerJob([("a",), ("b",), ("c",)], "job_work:upper_or_fail", verb="checking").start()
    got = _poll_all(job)
    assert [g[1] for g in got] == ["A", None, "C"]
    assert isinstance(got[1][2], ValueError) and "no faces" in str(got[1][2])


def test_a_worker_process_that_dies_is_a_failure_sentence_not_a_crash(addon):
    """Blender keeps running when the worker process ends mid-job (a crash in native code): the scan
    in flight and the ones after it are failures that say so; the finished one is kept."""
    from bodymodel.blender.modal_job import WorkerJob
    job = WorkerJob([("a",), ("b",), ("c",)], "job_work:exits_on_b", verb="checking").start()
    got = _poll_all(job)
    assert [g[0] for g in got] == ["a", "b", "c"] and got[0][1:3] == ("a", None) and job.finished
    assert "stopped (exit code 7) while working on it" in str(got[1][2])
    assert "not worked on" in str(got[2][2])



@pytest.mark.skipif(os.name == "nt", reason="a signal is how POSIX ends a crashed process")
def test_a_worker_process_that_crashes_is_named_a_crash(addon):
    from bodymodel.blender.modal_job import WorkerJob
    job = WorkerJob([("a",), ("b",)], "job_work:segfaults_on_b", verb="checking").start()
    got = _poll_all(job)
    assert got[0][1] == "a" and got[1][1] is None
    assert "the worker process was killed by signal 11 (a crash) while working on it" in str(got[1][2])


def test_esc_drops_the_scan_in_flight_and_keeps_the_finished_ones(scene, tmp_path):
    from bodymodel.blender.modal_job import ResultStore, WorkerJob
    stored = []
    job = WorkerJob([("a",), ("b",), ("c",)], "job_work:gated", common=(str(tmp_path), ("b",)),
                    verb="working on").start()
    store = ResultStore(job, lambda _c, name, result: stored.append(result))
    assert _wait_for(tmp_path / "started-b")
    store.cancel_and_drain(bpy.context)   # "a" waited to be stored: stored; "b" is in flight: dropped
    (tmp_path / "open").touch()
    store.store(bpy.context, job.poll(float("inf")))
    assert stored == ["a"] and store.done == 1 and store.failed == [] and job.finished
    assert job.worked == 1   # neither the dropped scan nor the one after it counts as worked
    assert job._run.proc.poll() is not None   # the worker process was stopped


@pytest.mark.parametrize("scans_left", [True, False])
def test_esc_says_cancelled_only_when_scans_were_left(scene, tmp_path, scans_left):
    """The operator's ESC: with a scan still in flight the job ends cancelled; when the worker
    had finished every scan before the key came, nothing was cancelled and the status says done
    (the UI test's ESC read "cancelled: 4 of 4 registered")."""
    from types import SimpleNamespace
    from bodymodel.blender import modal_job
    from bodymodel.blender.modal_job import ModalJobOperator, ResultStore, WorkerJob
    ended = []

    class Op(ModalJobOperator):
        job_kind = "esc-test"
        bl_label = "ESC test"

        def finish(self, context, done, total, failed, cancelled):
            ended.append((done, total, cancelled))
            return {"CANCELLED" if cancelled else "FINISHED"}

    held = ("b",) if scans_left else ()
    job = WorkerJob([("a",), ("b",)], "job_work:gated", common=(str(tmp_path), held),
                    verb="working on").start()
    assert _wait_for(tmp_path / "started-b") if scans_left else _wait_for_finished(job)
    modal_job._RUNNING[Op.job_kind] = ResultStore(job, lambda *_: None)
    try:
        out = Op().modal(bpy.context, SimpleNamespace(type="ESC", value="PRESS"))
    finally:
        modal_job._RUNNING.pop(Op.job_kind, None)
        (tmp_path / "open").touch()
    assert ended == [(1, 2, True)] if scans_left else ended == [(2, 2, False)]
    assert out == ({"CANCELLED"} if scans_left else {"FINISHED"})


def _wait_for_finished(job, seconds=20.0):
    t_end = time.time() + seconds
    while job._run.finished_count() < job.total and time.time() < t_end:
        time.sleep(0.01)
    return job._run.finished_count() == job.total


def test_the_synchronous_path_stores_each_result_as_it_comes(scene):
    """Background Blender: the same runner on the main thread, each result stored before the next
    scan starts; a result that cannot be stored is a failure sentence naming the scan."""
    import job_work
    from bodymodel.blender.modal_job import ResultStore, WorkerJob
    job_work.CALLS.clear()

    def store_one(_c, name, _result):
        job_work.CALLS.append(("store", name))
        return "the scan was deleted while the job ran." if name == "b" else None

    failed_names = []
    job = WorkerJob([("a",), ("b",)], "job_work:recorded", verb="working on")
    store = ResultStore(job, store_one, on_failure=failed_names.append)
    job.run_here(lambda item: store.store(bpy.context, [item]))
    assert job_work.CALLS == [("work", "a"), ("store", "a"), ("work", "b"), ("store", "b")]
    assert store.done == 1 and store.failed == ["b: the scan was deleted while the job ran."]
    assert failed_names == ["b"] and job.finished and job.count == 2
    assert scene.bodymodel.job_progress == 1.0


def test_predict_landmarks_runs_on_the_same_job_and_says_what_it_does(scene, tmp_path):
    """Predict Landmarks' modal job is a WorkerJob + ResultStore as Register's is: its status line
    names the scan being predicted, and a scan deleted meanwhile is one failure sentence."""
    from bodymodel.blender import modal_job, ops_landmarks
    me = bpy.data.meshes.new("p0")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("p0", me)
    scene.collection.objects.link(obj)
    job = modal_job.WorkerJob([("p0", None, {}), ("p1", None, {})], "job_work:gated_prediction",
                              common=(str(tmp_path), ("p1",)), verb="predicting landmarks of")
    assert job.progress() == (0.0, "predicting landmarks of p0 (1/2)")
    store = modal_job.ResultStore(job.start(), ops_landmarks._store_one_prediction)
    t_end = time.time() + 20
    while store.done == 0 and time.time() < t_end:
        store.tick(bpy.context)
        time.sleep(0.005)
    assert store.done == 1 and obj.bodymodel.status == "predicted"
    assert scene.bodymodel.job_status == "predicting landmarks of p1 (2/2)"
    (tmp_path / "open").touch()
    _drain(store, bpy.context)
    assert store.failed == ["p1: the scan was deleted while the job ran."]   # no object p1


def test_one_job_of_each_kind_and_a_file_load_drops_them(scene):
    from bodymodel.blender import modal_job, ops_register
    from bodymodel.blender.modal_job import ResultStore, WorkerJob
    job = WorkerJob([("a",)], "job_work:tag", verb="working on")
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
