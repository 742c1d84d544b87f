"""The add-on's worker process (core/worker_process.py): the modal jobs' work runs in a child of
the same Python, not on a thread (Blender crashes when a Python thread runs during an undo)."""
from __future__ import annotations

import importlib
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "blender"))   # humanoid.py: bodies made here

from humanoid import humanoid  # noqa: E402

from bodymodel.core import mesh_io, pipeline, worker_process  # noqa: E402


def _template_and_scans(n=2):
    V, F, L = humanoid()
    t = pipeline.Template(mesh=mesh_io.Mesh(vertices=V, faces=F), landmarks=L)
    items = []
    for i in range(n):
        v, f, lm = humanoid(height=1650 + 100 * i, girth=0.95 + 0.1 * i, segments=17 + i)
        items.append((f"u{i}", mesh_io.Mesh(vertices=v, faces=f), lm))
    return t, pipeline.RegistrationOptions().resolve(t), items


def _collect(run, n, seconds=60.0):
    got, t_end = [], time.time() + seconds
    while len(got) < n and time.time() < t_end:
        got += run.poll_files()
        if run.ended() and run.finished_count() == run.read:
            break
        time.sleep(0.02)
    return got


def test_the_interpreter_is_this_python():
    out = subprocess.run([worker_process.python_executable(), "-c", "import sys; print(sys.version_info[:2])"],
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == str(tuple(sys.version_info[:2]))


def test_a_registration_in_the_worker_is_the_one_made_here_and_errors_come_back_as_sentences():
    t, options, items = _template_and_scans()
    bad = ("flat", mesh_io.Mesh(vertices=np.zeros((3, 3)), faces=np.array([[0, 1, 2]])), {})
    run = worker_process.ProcessRun(".core.pipeline:register_for_job", (t, options), items + [bad])
    run.start()
    folder = run.dir
    try:
        got = _collect(run, 3)
        assert [g[0] for g in got] == ["u0", "u1", "flat"] and run.completed()
        for (name, mesh, lms), (_, result, exc, secs) in zip(items, got):
            here = pipeline.register_for_job(t, options, name, mesh, lms)
            assert exc is None and secs > 0
            assert np.array_equal(result.vertices, here.vertices)
            assert result.stats["qa"] == here.stats["qa"]
        assert got[2][1] is None and "flat" in str(got[2][2]) and "zero area" in str(got[2][2])
    finally:
        run.cleanup()
    assert not Path(folder).exists()


def test_the_worker_imports_the_package_under_blenders_extension_name():
    """Blender 4.2+ imports the extension as bl_ext.<repo>.bodymodel (bl_ext is not importable
    outside Blender): the worker makes the same names, so pickles mean the same classes."""
    name = "bl_ext.user_default.bodymodel"
    saved = {k: v for k, v in sys.modules.items() if k == "bl_ext" or k.startswith("bl_ext.")}
    try:
        worker_process._import_package(name, str(REPO / "addon" / "bodymodel"))
        ext_wp = importlib.import_module(name + ".core.worker_process")
        ext_pipeline = importlib.import_module(name + ".core.pipeline")
        ext_mesh = importlib.import_module(name + ".core.mesh_io")
        V, F, L = humanoid()
        t = ext_pipeline.Template(mesh=ext_mesh.Mesh(vertices=V, faces=F), landmarks=L)
        v, f, lm = humanoid(height=1800, segments=18)
        run = ext_wp.ProcessRun(".core.pipeline:register_for_job", (t, ext_pipeline.RegistrationOptions().resolve(t)),
                                [("tall", ext_mesh.Mesh(vertices=v, faces=f), lm)])
        run.start()
        try:
            got = _collect(run, 1)
        finally:
            run.cleanup()
        assert len(got) == 1 and got[0][2] is None, got
        assert type(got[0][1]) is ext_pipeline.RegistrationResult
    finally:
        for k in [k for k in sys.modules if k == "bl_ext" or k.startswith("bl_ext.")]:
            del sys.modules[k]
        sys.modules.update(saved)


def test_a_killed_worker_leaves_no_result_and_no_folder():
    t, options, items = _template_and_scans(1)
    run = worker_process.ProcessRun(".core.pipeline:register_for_job", (t, options), items * 20)
    run.start()
    folder = run.dir
    run.kill()
    run.wait(10)
    assert run.ended() and not run.completed() and run.finished_count() < 20
    run.cleanup()
    assert not Path(folder).exists()


def test_a_template_pickles_without_its_lock_and_builds_its_rig_again():
    import pickle
    t, _, _ = _template_and_scans(0)
    rig = t.limb_rig()
    t2 = pickle.loads(pickle.dumps(t))
    assert t2._rig is None and np.array_equal(t2.mesh.vertices, t.mesh.vertices)
    assert type(t2.limb_rig()) is type(rig)


def test_an_unknown_work_function_is_named():
    with pytest.raises(AttributeError, match="no_such_function"):
        worker_process.resolve_work(".core.pipeline:no_such_function")


def test_a_worker_that_fails_to_start_says_why():
    """A child that cannot begin (here: a work function that is not there) ends with exit code 2
    and its error's last line, which the add-on's failure sentence quotes."""
    run = worker_process.ProcessRun(".core.pipeline:no_such_function", (), [("a",)])
    run.start()
    try:
        run.wait(60)
        assert run.ended() and run.exit_code == 2 and run.finished_count() == 0
        why = run.stop_reason()
        assert why.startswith("stopped (exit code 2) after AttributeError") and "no_such_function" in why, why
    finally:
        run.cleanup()
