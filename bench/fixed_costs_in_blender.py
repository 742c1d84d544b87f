"""Our paper-mode ray stage against Blender's Shrinkwrap, run INSIDE Blender (bench_fixed_costs.py
starts it: blender -b --factory-startup --python THIS -- MESHES.npz REPS).

MESHES.npz: the warped template (W (k,3), F) and the scan (Vs, Fs). Per repetition, alternately in
this one process:
  ours          RayScene(scan) + correspond(scene, warped, faces, mode="paper"): the Embree scene
                and the normal lines both ways, as `register --mode paper` does per scan
  ours_rays     the same correspond() on a scene built beforehand (the rays alone)
  shrinkwrap    the template object with a Shrinkwrap modifier (wrap_method PROJECT, no axis =
                along the vertex normals, positive and negative direction, no limit, no culling)
                onto the scan object, re-evaluated through the depsgraph after ob.update_tag():
                the target's BVH stays cached in its evaluated mesh (Blender's cheapest case)
  shrinkwrap_new_scan  the same with the scan object re-evaluated too (a new scan: the BVH is rebuilt)
  evaluate_only the template object re-evaluated with the modifier disabled (the depsgraph's own
                cost of an evaluation, in both Shrinkwrap figures)
  evaluate_scan_only  the scan object re-evaluated, the modifier disabled (what a new scan costs
                Blender before its BVH: in shrinkwrap_new_scan)
Wall seconds (time.perf_counter) and process CPU seconds (all threads), medians over REPS; each
step starts 50 ms after the previous one ended (libgomp's idle workers spin ~7 ms after a parallel
region, TBB's briefly too: without the pause they take a core from whichever step comes next).
Prints one JSON line 'FIXED_COSTS_BLENDER {...}'.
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

from bodymodel.core.correspondence import RayScene, correspond  # noqa: E402


def mesh_object(name: str, V: np.ndarray, F: np.ndarray):
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(V))
    me.vertices.foreach_set("co", np.ascontiguousarray(V, np.float32).ravel())
    me.loops.add(F.size)
    me.loops.foreach_set("vertex_index", np.ascontiguousarray(F, np.int32).ravel())
    me.polygons.add(len(F))
    me.polygons.foreach_set("loop_start", np.arange(0, F.size, 3, dtype=np.int32))
    me.polygons.foreach_set("loop_total", np.full(len(F), 3, np.int32))
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def timed(fn):
    c, w = time.process_time(), time.perf_counter()
    out = fn()
    return time.perf_counter() - w, time.process_time() - c, out


def main() -> int:
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    data = np.load(argv[0])
    reps = int(argv[1]) if len(argv) > 1 else 7
    W, F = np.ascontiguousarray(data["W"], np.float64), np.ascontiguousarray(data["F"], np.int32)
    Vs, Fs = np.ascontiguousarray(data["Vs"], np.float64), np.ascontiguousarray(data["Fs"], np.int32)
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob)
    scan = mesh_object("scan", Vs, Fs)
    tmpl = mesh_object("template", W, F)
    sw = tmpl.modifiers.new("shrinkwrap", "SHRINKWRAP")
    sw.wrap_method = "PROJECT"
    sw.use_project_x = sw.use_project_y = sw.use_project_z = False   # along the normals
    sw.use_positive_direction = sw.use_negative_direction = True
    sw.cull_face = "OFF"
    sw.project_limit = 0.0
    sw.target = scan
    view_layer = bpy.context.view_layer
    view_layer.update()

    def evaluated_vertices():
        dg = bpy.context.evaluated_depsgraph_get()
        me = tmpl.evaluated_get(dg).data
        out = np.empty(3 * len(me.vertices), np.float32)
        me.vertices.foreach_get("co", out)
        return out.reshape(-1, 3)

    def shrinkwrap(new_scan: bool):
        def run():
            if new_scan:
                scan.update_tag(refresh={"DATA"})
            tmpl.update_tag(refresh={"DATA"})
            view_layer.update()
        return run

    def evaluate_only():
        sw.show_viewport = False
        try:
            tmpl.update_tag(refresh={"DATA"})
            view_layer.update()
        finally:
            sw.show_viewport = True

    def evaluate_scan_only():
        sw.show_viewport = False
        try:
            scan.update_tag(refresh={"DATA"})
            view_layer.update()
        finally:
            sw.show_viewport = True

    def ours():
        scene = RayScene(Vs, Fs)
        return correspond(scene, W, F, mode="paper")

    prebuilt = RayScene(Vs, Fs)

    def ours_rays():
        return correspond(prebuilt, W, F, mode="paper")

    runs = {"ours": ours, "ours_rays": ours_rays, "shrinkwrap": shrinkwrap(False),
            "shrinkwrap_new_scan": shrinkwrap(True), "evaluate_only": evaluate_only,
            "evaluate_scan_only": evaluate_scan_only}
    for fn in runs.values():   # warm up (first evaluation, Embree's thread pool, page faults)
        fn()
        view_layer.update()
    times = {k: [] for k in runs}
    for _ in range(reps):
        for name, fn in runs.items():
            time.sleep(0.05)   # the previous step's idle OpenMP/TBB workers stop spinning first
            wall, cpu, _ = timed(fn)
            times[name].append((wall, cpu))
    med = {k: {"wall_s": float(np.median([t[0] for t in v])), "cpu_s": float(np.median([t[1] for t in v])),
               "wall_all_s": [round(t[0], 4) for t in v]} for k, v in times.items()}

    # the two do the same work: where both hit, how far apart are the answers?
    res = ours()
    view_layer.update()
    theirs = evaluated_vertices()
    moved = np.linalg.norm(theirs - W.astype(np.float32), axis=1) > 1e-4
    hit = res.status == 0
    both = hit & moved
    gap = np.linalg.norm(theirs[both] - res.positions[both], axis=1)
    out = {"blender": bpy.app.version_string, "threads": bpy.context.scene.render.threads,
           "template_vertices": int(len(W)), "scan_triangles": int(len(Fs)), "reps": reps, "median": med,
           "ours_hit_fraction": float(hit.mean()), "shrinkwrap_moved_fraction": float(moved.mean()),
           "both_within_0.1mm": float((gap < 0.1).mean()) if gap.size else float("nan"),
           "both_median_gap_mm": float(np.median(gap)) if gap.size else float("nan")}
    print("FIXED_COSTS_BLENDER " + json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
