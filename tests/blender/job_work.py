"""Work functions for the modal-job tests (modal_job.WorkerJob runs them in its worker process, so
they are named "job_work:function" and must be importable there: this folder is on sys.path).
A gate is a folder: gated work for a name writes started-NAME there and waits for the file "open"."""
from __future__ import annotations

import os
import time
from types import SimpleNamespace

CALLS: list = []   # what the work did, when it runs in this process (WorkerJob.run_here)


def _wait_for_gate(gate: str, name: str, seconds: float = 10.0) -> None:
    open(os.path.join(gate, f"started-{name}"), "w").close()
    t_end = time.time() + seconds
    while not os.path.exists(os.path.join(gate, "open")) and time.time() < t_end:
        time.sleep(0.01)


def tag(name, x):
    return f"{name}{x}"


def pid(_name):
    return os.getpid()


def ok(*_args):
    return "ok"


def upper_or_fail(name):
    if name == "b":
        raise ValueError("scan b has no faces")
    return name.upper()


def recorded(name):
    CALLS.append(("work", name))
    return name


def gated(gate, held, name, *_rest):
    """name, after the gate opens when name is one of `held`."""
    if name in held:
        _wait_for_gate(gate, name)
    return name


def gated_prediction(gate, held, name, *_rest):
    gated(gate, held, name)
    return SimpleNamespace(landmarks={}, confidence={})


def exits_on_b(name):
    """The worker process ends with exit code 7 on scan b (as a crash would end it)."""
    if name == "b":
        os._exit(7)
    return name


def segfaults_on_b(name):
    """The worker process crashes on scan b (a segmentation fault, as a native bug would)."""
    if name == "b":
        import ctypes
        ctypes.string_at(0)
    return name


def upper_gated(gate, held, name, _mesh, _landmarks):
    """A registration job's fake work (common: the gate and the held names)."""
    return gated(gate, held, name).upper()


def from_done(done, gate, name, _mesh, _landmarks):
    """A registration job's fake work: the registration computed beforehand, after the gate opens
    for a name that has none (gate None: no waiting)."""
    if name not in done and gate is not None:
        _wait_for_gate(gate, name)
    return done.get(name)
