"""Fixed costs of a registration (issue 10): `./bodymodel bench-fixed_costs [--reps N] [--quick]`.

1. The limb rig of a ~97k-vertex template (LimbRig: skeleton from the landmarks + skin weights),
   built from scratch (LimbRig.from_template), median of 3; with the numpy fallback of
   the graph steps once beside it (the code before this bench; skipped with --quick). Target <= 0.5 s.
2. The paper-mode ray stage of one scan (~97k template vertices onto a ~200k-triangle scan: the
   Embree scene + the normal lines both ways) against Blender 3.4's Shrinkwrap modifier doing the
   same projection on the same meshes, alternately in one Blender process
   (bench/fixed_costs_in_blender.py). Target: ours >= 4x faster than Shrinkwrap.

The meshes are made here (nothing large is committed): template = the scan of mh000 (or the first
bundled mannequin without ../shared) subdivided and clustered to ~97k vertices by bench/meshgen.py,
scan = mh001 (the second mannequin) resized to ~200k triangles; the template is warped onto the
scan by the TPS of their landmarks, as `register --mode paper` does before the rays.
Writes bench-output/bench_fixed_costs.json.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
import meshgen  # noqa: E402

from bodymodel.core import skinning  # noqa: E402
from bodymodel.core.articulate import LimbRig  # noqa: E402
from bodymodel.core.landmarks import read_landmarks  # noqa: E402
from bodymodel.core.mesh_io import Mesh, read_mesh  # noqa: E402
from bodymodel.core.pipeline import Template  # noqa: E402
from bodymodel.core.tps import ThinPlateSpline  # noqa: E402

BLENDER_SCRIPT = ROOT / "bench" / "fixed_costs_in_blender.py"
TEMPLATE_VERTICES = 97_000
SCAN_TRIANGLES = 200_000
RIG_TARGET_S = 0.5
RATIO_TARGET = 4.0


def sources() -> tuple[Path, Path, str]:
    env = os.environ.get("BODYMODEL_SHARED_BODIES")
    for c in ([Path(env)] if env else []) + [ROOT.parent / "shared" / "bodies", ROOT.parents[1] / "shared" / "bodies"]:
        scans = c / "population" / "scans"
        if (scans / "mh000.ply").is_file() and (scans / "mh001.ply").is_file():
            return scans / "mh000.ply", scans / "mh001.ply", "population mh000 / mh001"
    samples = ROOT / "blend-samples" / "mannequins" / "scans"
    plys = sorted(samples.glob("*.ply"))
    return plys[0], plys[1], f"bundled mannequins {plys[0].stem} / {plys[1].stem}"


def landmarks_of(ply: Path) -> dict:
    return {k: np.asarray(v, np.float64) for k, v in read_landmarks(ply.with_name(ply.stem + ".landmarks.json")).items()}


def timed(fn):
    c, w = time.process_time(), time.perf_counter()
    out = fn()
    return time.perf_counter() - w, time.process_time() - c, out


def rig_figures(V, F, lms, reps: int, reference: bool) -> dict:
    runs = [timed(lambda: LimbRig.from_template(V, F, lms)) for _ in range(reps)]
    rig = runs[-1][2]
    native = getattr(skinning, "_native", None)   # absent before the native steps
    out = {"wall_s": float(np.median([r[0] for r in runs])), "cpu_s": float(np.median([r[1] for r in runs])),
           "native": native is not None and native() is not None}
    # through the template object registration uses: the first call builds, the second is its own rig
    template = Template(mesh=Mesh(vertices=V, faces=F), landmarks=lms)
    first = timed(template.limb_rig)
    again = timed(template.limb_rig)
    out.update(limb_rig_first_wall_s=first[0], limb_rig_kept_wall_s=again[0])
    if reference and out["native"]:
        real = skinning._native
        skinning._native = lambda: None
        try:
            wall, cpu, ref = timed(lambda: LimbRig.from_template(V, F, lms))
        finally:
            skinning._native = real
        d = np.abs(ref.weights - rig.weights)
        out["numpy_fallback"] = {"wall_s": wall, "cpu_s": cpu, "max_abs_weight_difference": float(d.max()),
                                 "rows_over_1e-5": int(np.count_nonzero(d.max(axis=1) > 1e-5))}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=9, help="repetitions of each timed step in Blender (median)")
    ap.add_argument("--quick", action="store_true", help="skip the numpy-fallback rig (8 s) and use 5 reps")
    ap.add_argument("--keep", type=Path, default=None, help="keep the generated meshes (npz) here")
    a = ap.parse_args()
    reps = 5 if a.quick and a.reps == 9 else a.reps

    tpl_path, scan_path, origin = sources()
    t_mesh, s_mesh = read_mesh(tpl_path), read_mesh(scan_path)
    V, F = meshgen.resize(t_mesh.vertices, t_mesh.faces, TEMPLATE_VERTICES)
    Vs, Fs = meshgen.resize_faces(s_mesh.vertices, s_mesh.faces, SCAN_TRIANGLES)
    V, F = np.ascontiguousarray(V, np.float64), np.ascontiguousarray(F, np.int32)
    Vs, Fs = np.ascontiguousarray(Vs, np.float64), np.ascontiguousarray(Fs, np.int32)
    lt, ls = landmarks_of(tpl_path), landmarks_of(scan_path)
    print(f"meshes: {origin}; template {len(V)} vertices / {len(F)} triangles, "
          f"scan {len(Vs)} vertices / {len(Fs)} triangles")

    rig = rig_figures(V, F, lt, 3, reference=not a.quick)
    print(f"\nlimb rig of the template (LimbRig, built from scratch, median of 3): "
          f"{rig['wall_s']:.3f} s wall, {rig['cpu_s']:.3f} s CPU  (target <= {RIG_TARGET_S} s: "
          f"{'met' if rig['wall_s'] <= RIG_TARGET_S else 'NOT met'}; native graph steps: {rig['native']})")
    print(f"  Template.limb_rig: first call {rig['limb_rig_first_wall_s']:.3f} s, "
          f"kept {rig['limb_rig_kept_wall_s'] * 1e3:.2f} ms")
    if "numpy_fallback" in rig:
        r = rig["numpy_fallback"]
        print(f"  numpy fallback (the code before): {r['wall_s']:.2f} s wall, {r['cpu_s']:.2f} s CPU; "
              f"weights differ by <= {r['max_abs_weight_difference']:.1e} "
              f"({r['rows_over_1e-5']} of {len(V)} rows by more than 1e-5)")

    names = [n for n in lt if n in ls]
    tps = ThinPlateSpline().fit(np.array([lt[n] for n in names]), np.array([ls[n] for n in names]))
    W = tps.apply(V)
    result = {"meshes": origin, "template_vertices": int(len(V)), "scan_triangles": int(len(Fs)), "rig": rig}
    blender = os.environ.get("BLENDER") or shutil.which("blender")
    if not blender:
        print("\nBlender not found (PATH or $BLENDER): the Shrinkwrap comparison is skipped")
    else:
        with tempfile.TemporaryDirectory() as tmp:
            npz = Path(a.keep or tmp) / "fixed_costs_meshes.npz"
            npz.parent.mkdir(parents=True, exist_ok=True)
            np.savez(npz, W=W, F=F, Vs=Vs, Fs=Fs)
            cmd = [blender, "-b", "--factory-startup", "--python-exit-code", "1", "--python", str(BLENDER_SCRIPT),
                   "--", str(npz), str(reps)]
            proc = subprocess.run(cmd, capture_output=True, text=True,
                                  env={**os.environ, "PATH": "/usr/bin:" + os.environ.get("PATH", "")})
        bl = None
        for line in proc.stdout.splitlines():
            if line.startswith("FIXED_COSTS_BLENDER "):
                bl = json.loads(line.split(" ", 1)[1])
        if bl is None:
            print(proc.stdout[-3000:], proc.stderr[-3000:], file=sys.stderr)
            print("the Blender run failed (output above)")
            return 1
        result["ray_stage"] = bl
        m = bl["median"]
        print(f"\npaper-mode ray stage, {bl['template_vertices']} template vertices onto "
              f"{bl['scan_triangles']} scan triangles, in Blender {bl['blender']} "
              f"(alternately, median of {bl['reps']}; CPU = all threads of the process):")
        rows = [("ours: Embree scene + rays (register --mode paper)", "ours"),
                ("Shrinkwrap, new scan (scan re-evaluated, BVH built)", "shrinkwrap_new_scan"),
                ("ours: rays alone (scene built before)", "ours_rays"),
                ("Shrinkwrap, target BVH cached (rays alone)", "shrinkwrap"),
                ("Blender re-evaluating the template, modifier off", "evaluate_only"),
                ("Blender re-evaluating the scan, modifier off", "evaluate_scan_only")]
        print(f"  {'':<54} {'wall s':>8} {'CPU s':>8}")
        for label, k in rows:
            print(f"  {label:<54} {m[k]['wall_s']:>8.3f} {m[k]['cpu_s']:>8.3f}")
        ratios = {"same_work_wall": m["shrinkwrap_new_scan"]["wall_s"] / m["ours"]["wall_s"],
                  "same_work_cpu": m["shrinkwrap_new_scan"]["cpu_s"] / m["ours"]["cpu_s"],
                  "rays_alone_wall": m["shrinkwrap"]["wall_s"] / m["ours_rays"]["wall_s"],
                  "rays_alone_cpu": m["shrinkwrap"]["cpu_s"] / m["ours_rays"]["cpu_s"],
                  "cached_shrinkwrap_over_our_whole_stage_wall": m["shrinkwrap"]["wall_s"] / m["ours"]["wall_s"]}
        # each repetition's pair, measured back to back: how much of the ratio of medians is the host
        paired = np.asarray(m["shrinkwrap_new_scan"]["wall_all_s"]) / np.asarray(m["ours"]["wall_all_s"])
        ratios["same_work_wall_per_repetition"] = {"min": float(paired.min()), "median": float(np.median(paired)),
                                                   "max": float(paired.max())}
        result["ratios"] = ratios
        ok = ratios["same_work_wall"] >= RATIO_TARGET
        print(f"\n  Shrinkwrap / ours, the same work (a new scan: its BVH + the rays both ways): "
              f"{ratios['same_work_wall']:.2f}x wall, {ratios['same_work_cpu']:.2f}x CPU  "
              f"(target >= {RATIO_TARGET}x: {'met' if ok else 'NOT met'})")
        print(f"  the same, each repetition's pair (back to back): {paired.min():.2f} / {np.median(paired):.2f} / "
              f"{paired.max():.2f}x wall (min / median / max of {len(paired)}; the spread is the shared host's)")
        print(f"  the rays alone (Shrinkwrap's BVH cached, our scene prebuilt): {ratios['rays_alone_wall']:.2f}x wall, "
              f"{ratios['rays_alone_cpu']:.2f}x CPU; Shrinkwrap with its BVH cached against our whole stage: "
              f"{ratios['cached_shrinkwrap_over_our_whole_stage_wall']:.2f}x")
        print(f"  same work: ours hits {bl['ours_hit_fraction']:.1%} of the vertices, Shrinkwrap moves "
              f"{bl['shrinkwrap_moved_fraction']:.1%}; where both do, {bl['both_within_0.1mm']:.1%} agree "
              f"within 0.1 mm (median {bl['both_median_gap_mm']:.3f} mm: Blender's float32 coordinates)")
    out = ROOT / "bench-output"
    out.mkdir(exist_ok=True)
    (out / "bench_fixed_costs.json").write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
