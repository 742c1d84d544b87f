"""Accuracy and speed of the non-rigid refinement against the paper chain and the robust rays.

    PYTHONPATH=addon:build/python /usr/bin/python3 bench/bench_accuracy_refine.py \
        [--population ../shared/bodies/population] [--n 39] [--template truth|scan] [--json OUT.json]

For each scan of the population (the first subject is the template): TPS from the landmarks, then
  paper  : plain normal rays (the paper's chain),
  robust : bounded, checked, filled rays,
  nicp   : robust rays, then optimal-step non-rigid ICP from the TPS warp (core/refine.py),
and the dense-correspondence error against the population's truth (bodymodel.core.correspondence_error), in
total and per body region, with the refinement's seconds per scan. --template truth uses the
template subject's truth mesh (13380 vertices, closed) as template; --template scan its raw scan.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from bodymodel.core.correspondence import RayScene, correspond
from bodymodel.core.landmarks import match_landmarks, read_landmarks
from bodymodel.core.mesh_io import Mesh, read_mesh
from bodymodel.core.refine import NICP_FIELDS, LandmarkAnchors, nicp_options, refine_nicp, snap_to_surface
from bodymodel.core.tps import ThinPlateSpline

try:
    from bodymodel.core import correspondence_error as ev
except ImportError:  # pragma: no cover
    sys.exit("bench_accuracy_refine needs bodymodel.core.correspondence_error (the bench branch); merge main first")

from population import default_population  # noqa: E402  (bench/ is the script's folder)

HERE = Path(__file__).resolve().parent


def parse_floats(text: str) -> tuple:
    return tuple(float(x) for x in text.split(",") if x.strip())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=Path, default=None)
    ap.add_argument("--n", type=int, default=0, help="scans after the template (0 = all)")
    ap.add_argument("--template", choices=["truth", "scan"], default="truth")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--stiffness", type=parse_floats, default=None, help="e.g. 30,10,5,3,2")
    ap.add_argument("--iterations", type=int, default=None, help="NICP steps per stiffness")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    pop = a.population or default_population()
    faces_t = np.load(pop / "truth" / "faces.npy")
    ids = sorted(p.stem for p in (pop / "scans").glob("*.ply"))
    tid = ids[0]
    truth0 = np.load(pop / "truth" / f"{tid}.npy").astype(np.float64)
    if a.template == "truth":
        lmv = json.loads((pop / "truth" / "landmark_vertices.json").read_text())
        tmesh = Mesh(vertices=np.ascontiguousarray(truth0), faces=np.ascontiguousarray(faces_t, np.int32))
        tl = {n: truth0[i] for n, i in lmv.items()}
    else:
        tmesh = read_mesh(pop / "scans" / f"{tid}.ply")
        tl = read_landmarks(pop / "scans" / f"{tid}.landmarks.json")
    face, bary = ev.carry_template_to_truth(tmesh.vertices, truth0, faces_t)[:2]
    labels = ev.region_labels(tmesh.vertices, tl)
    names_all = list(tl)
    anchors = LandmarkAnchors.on_mesh(tmesh.vertices, tmesh.faces, np.array([tl[n] for n in names_all]), names_all)
    opts = nicp_options(threads=a.threads)
    if a.stiffness:
        opts.stiffness = a.stiffness
    if a.iterations:
        opts.iterations_per_stage = a.iterations
    subjects = ids[1:] if a.n <= 0 else ids[1:1 + a.n]
    errs = {"paper": [], "robust": [], "nicp": []}
    secs = {"robust": [], "nicp": []}
    for sid in subjects:
        scan = read_mesh(pop / "scans" / f"{sid}.ply")
        sl = read_landmarks(pop / "scans" / f"{sid}.landmarks.json")
        names, src, dst = match_landmarks(tl, sl, scan_label=sid)
        truth = np.load(pop / "truth" / f"{sid}.npy").astype(np.float64)
        t0 = time.perf_counter()
        warped = ThinPlateSpline().fit(src, dst).apply(tmesh.vertices)
        scene = RayScene(scan.vertices, scan.faces)
        rob = correspond(scene, warped, tmesh.faces, threads=a.threads)
        t1 = time.perf_counter()
        pap = correspond(scene, warped, tmesh.faces, mode="paper", threads=a.threads)
        t2 = time.perf_counter()
        matched = ((rob.status == 0) | (rob.status == 1)).astype(np.float64)
        res = refine_nicp(scene, warped, tmesh.faces, anchors.subset(names), snap_to_surface(scene, dst), opts,
                          initial_targets=rob.positions, initial_weights=matched)
        t3 = time.perf_counter()
        secs["robust"].append(t1 - t0)
        secs["nicp"].append(t3 - t2)
        for key, v in (("paper", pap.positions), ("robust", rob.positions), ("nicp", res.vertices)):
            errs[key].append(ev.correspondence_errors(v, truth, faces_t, face, bary))
        print(f"{sid}: paper {errs['paper'][-1].mean():.2f}  robust {errs['robust'][-1].mean():.2f}  "
              f"nicp {errs['nicp'][-1].mean():.2f} mm   nicp {t3 - t2:.2f} s "
              f"(factorize {res.seconds['factorize_s']:.2f} s)", flush=True)
    report = {"population": str(pop), "template": a.template, "template_vertices": int(tmesh.vertices.shape[0]),
              "n_scans": len(subjects), "threads": a.threads,
              "nicp_options": {k: getattr(opts, k) for k in NICP_FIELDS},
              "results": {}}
    for key, e in errs.items():
        E = np.stack(e)
        s = ev.summary(E)
        reg = ev.per_region_summary(E, labels)
        report["results"][key] = {"all": s, "regions": {n: reg[n] for n in ev.REGION_NAMES if n in reg}}
        print(f"{key:7s} mean {s['mean']:.2f}  median {s['median']:.2f}  p95 {s['p95']:.2f}  max {s['max']:.1f} mm | "
              + "  ".join(f"{n} {reg[n]['mean']:.1f}" for n in ev.REGION_NAMES if n in reg))
    for key, v in secs.items():
        report[f"seconds_per_scan_{key}"] = float(np.mean(v))
    print(f"seconds per scan: rays (TPS + scene + robust) {np.mean(secs['robust']):.2f}, "
          f"nicp refinement {np.mean(secs['nicp']):.2f} ({tmesh.vertices.shape[0]} template vertices, "
          f"{a.threads} threads)")
    if a.json:
        a.json.write_text(json.dumps(report, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
