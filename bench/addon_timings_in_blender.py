"""Add-on timings, run INSIDE Blender (bench/bench_addon.py starts it in Blender 3.4 and bpy 4.5).

  1. BodyModel with 50 PC keys on a 50k-vertex mesh (no rig): create_body_model, best of 3;
  2. importing N population scans with their landmarks (Import Folder operator);
  3. registering them as the modal operator does: the worker process registers, the main thread
     ticks (poll + store finished results); the longest tick is what the UI would freeze for;
     then the same jobs registered in Blender's own process (the synchronous path of blender -b),
     the baseline of the worker process's cost (its start, the pickles, the result files).
Prints one JSON line 'ADDON_TIMINGS {...}'.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
build = Path(os.environ.get("BODYMODEL_BUILD_DIR", ROOT / "build")) / "python"
for p in (ROOT / "addon", build):
    if str(p) not in sys.path:
        sys.path.append(str(p))

import bpy  # noqa: E402
import numpy as np  # noqa: E402


def keys_on_50k() -> float:
    from types import SimpleNamespace
    from bodymodel.blender import model_object
    rng = np.random.default_rng(1)
    k, t = 50000, 50
    m = SimpleNamespace(mean=rng.standard_normal((k, 3)), components=rng.standard_normal((t, k, 3)) * 1e-3,
                        variances=np.linspace(2, 1, t), explained_ratio=np.full(t, 1 / t),
                        faces=np.arange(3 * (k // 3), dtype=np.int32).reshape(-1, 3),
                        landmark_names=[], template_landmarks=np.zeros((0, 3)), metadata={})
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        model_object.create_body_model(m, rig=False)
        best = min(best, time.perf_counter() - t0)
    return best


def import_and_register(scans_dir: Path, n: int) -> dict:
    from bodymodel.blender import ops_register, scans as scan_objects
    tmp = Path(bpy.app.tempdir or "/tmp") / "bodymodel-bench-scans"
    tmp.mkdir(parents=True, exist_ok=True)
    for f in tmp.iterdir():
        f.unlink()
    for ply in sorted(scans_dir.glob("*.ply"))[:n]:
        (tmp / ply.name).symlink_to(ply)
        lm = ply.with_name(ply.stem + ".landmarks.json")
        (tmp / lm.name).symlink_to(lm)
    t0 = time.perf_counter()
    bpy.ops.bodymodel.import_scans(directory=str(tmp), folder=True)
    t_import = time.perf_counter() - t0
    scene = bpy.context.scene
    scene.bodymodel.template = sorted(scan_objects.scan_objects(scene), key=lambda o: o.name)[0]
    template, core_t, faces, jobs, options = ops_register.prepare(bpy.context, False)
    t0 = time.perf_counter()
    job = ops_register.RegistrationJob(core_t, jobs, options).start()
    running = ops_register.RunningJob(job, template.name, faces, core_t)
    ticks = []
    while True:  # what the modal operator does on each timer event
        tick0 = time.perf_counter()
        finished = running.tick(bpy.context)
        ticks.append(time.perf_counter() - tick0)
        if finished:
            break
        time.sleep(0.1)  # the modal operator's timer interval
    t_register = time.perf_counter() - t0
    assert running.failed == [], running.failed
    t0 = time.perf_counter()   # the baseline: the same jobs in this process, stored as they come
    here = ops_register.RunningJob(ops_register.RegistrationJob(core_t, jobs, options), template.name, faces, core_t)
    here.job.run_here(lambda item: here.store(bpy.context, [item]))
    t_here = time.perf_counter() - t0
    assert here.failed == [] and here.done == len(jobs), here.failed
    return {"scans": len(jobs), "import_s": t_import, "register_s": t_register,
            "register_in_process_s": t_here, "worker_over_in_process": t_register / t_here,
            "ticks": len(ticks), "longest_tick_s": max(ticks), "median_tick_s": float(np.median(ticks))}


def main() -> None:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    scans = Path(argv[0]) if argv else None
    n = int(argv[1]) if len(argv) > 1 else 40
    import bodymodel
    registered_here = not hasattr(bpy.types.Scene, "bodymodel")
    if registered_here:
        bodymodel.register()
    try:
        out = {"blender": bpy.app.version_string, "keys_50x50k_s": keys_on_50k()}
        if scans is not None and scans.is_dir():
            out.update(import_and_register(scans, n))
        print("ADDON_TIMINGS " + json.dumps(out), flush=True)
    finally:
        if registered_here:
            bodymodel.unregister()  # bpy 4.5 as a module hangs at exit with classes registered


main()
