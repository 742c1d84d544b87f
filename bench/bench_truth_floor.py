"""The floor of landmark-driven registration on the shared population: registrations with perfect data.

    ./bodymodel bench-truth_floor [--population DIR] [--n N] [--json OUT.json]

Every registration in bodymodel interpolates what the 25 landmarks say and matches the surface in
between. This benchmark removes everything else that can go wrong -- noise, holes, voxel
remeshing, landmark placement noise, wrong ray hits -- and asks how close such a registration can
come to the population's dense truth at all:

  template  = the first subject's **truth** surface (MakeHuman topology, closed, exact),
  scan      = each other subject's **truth** surface,
  landmarks = the exact truth vertices named in truth/landmark_vertices.json, on both;

  tps_closest : TPS from the 25 exact landmarks, then each point to its exact closest point on the
                subject's surface (on the surface, no sliding beyond what the TPS does);
  nicp        : optimal-step non-rigid ICP (core/refine.py, default schedule) of the template's
                truth mesh onto the subject's truth mesh from that TPS, with the exact landmarks.

Errors are taken exactly as the accuracy benchmark takes them (bench/ACCURACY.md): at the vertices
of the first subject's **scan** (its template in `register`), carried to the truth as barycentric
points, so the figures weigh the body surface as the accuracy tables do (the MakeHuman topology
itself is dense on the head and hands). Reported per sex and per body region, plus the signed
offset along the body's long axis of the true points from the registered ones on the legs: the
part of the truth no surface signal carries (MakeHuman's sex and muscle targets move the leg
vertices along the leg).

Needs ../shared/bodies/population (or --population / $BODYMODEL_SHARED_BODIES); 40 subjects take
about a minute on 2 cores.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

from bodymodel.core import correspondence_error as ev  # noqa: E402
from bodymodel.core.correspondence import RayScene  # noqa: E402
from bodymodel.core.landmarks import read_landmarks  # noqa: E402
from bodymodel.core.mesh_io import read_mesh  # noqa: E402
from bodymodel.core.refine import LandmarkAnchors, nicp_options, refine_nicp  # noqa: E402
from bodymodel.core.tps import ThinPlateSpline  # noqa: E402

METHODS = ("tps_closest", "nicp")


def default_population() -> Path:
    env = os.environ.get("BODYMODEL_SHARED_BODIES")
    if env:
        p = Path(env)
        return p / "population" if (p / "population").is_dir() else p
    for base in (HERE.parent, *HERE.parents):
        p = base.parent / "shared" / "bodies" / "population"
        if p.is_dir():
            return p
    return Path("../shared/bodies/population")


def leg_axis_offset(true_points, registered, landmarks, leg_mask) -> float:
    """Mean signed offset (mm) of the true points from the registered ones along the body's up
    axis (malleoli midpoint -> vertex landmark), over the leg points."""
    up = landmarks["vertex"] - 0.5 * (landmarks["lateral_malleolus_l"] + landmarks["lateral_malleolus_r"])
    up = up / np.linalg.norm(up)
    return float(((true_points - registered)[leg_mask] @ up).mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=Path, default=None)
    ap.add_argument("--n", type=int, default=0, help="subjects after the template subject (0 = all)")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    pop = a.population or default_population()
    if not (pop / "truth" / "faces.npy").is_file():
        print(f"bench_truth_floor: no population with truth at {pop} (give --population)", file=sys.stderr)
        return 2
    faces = np.load(pop / "truth" / "faces.npy").astype(np.int32)
    lmv = json.loads((pop / "truth" / "landmark_vertices.json").read_text())
    names = list(lmv)
    lm_idx = np.array([lmv[n] for n in names])
    subjects = {r["id"]: r for r in csv.DictReader(open(pop / "subjects.csv"))}
    ids = sorted(subjects)
    tid, others = ids[0], ids[1:]
    if a.n > 0:
        others = others[:a.n]
    truth0 = np.load(pop / "truth" / f"{tid}.npy").astype(np.float64)
    scan0 = read_mesh(pop / "scans" / f"{tid}.ply")
    face, bary = ev.carry_template_to_truth(scan0.vertices, truth0, faces)[:2]
    labels = ev.region_labels(scan0.vertices, read_landmarks(pop / "scans" / f"{tid}.landmarks.json"))
    legs = labels == ev.REGION_NAMES.index("legs")
    points0 = ev.carried_positions(truth0, faces, face, bary)   # the benchmark's template points, on the truth
    anchors = LandmarkAnchors.on_mesh(truth0, faces, truth0[lm_idx], names)
    threads = a.threads or (os.cpu_count() or 1)

    errors = {m: {"female": [], "male": []} for m in METHODS}
    offsets = {m: {"female": [], "male": []} for m in METHODS}
    for sid in others:
        truth = np.load(pop / "truth" / f"{sid}.npy").astype(np.float64)
        sex = subjects[sid]["sex"]
        scene = RayScene(truth, faces)
        tps = ThinPlateSpline().fit(truth0[lm_idx], truth[lm_idx])
        closest = scene._native.closest_points(tps.apply(points0), float("inf"), 0)["points"]
        nicp = refine_nicp(scene, tps.apply(truth0), faces, anchors, truth[lm_idx], nicp_options(threads=threads))
        registered = {"tps_closest": closest, "nicp": ev.carried_positions(nicp.vertices, faces, face, bary)}
        true_points = ev.carried_positions(truth, faces, face, bary)
        lms = {n: truth[i] for n, i in lmv.items()}
        line = []
        for m in METHODS:
            e = ev.correspondence_errors(registered[m], truth, faces, face, bary)
            errors[m][sex].append(e)
            offsets[m][sex].append(leg_axis_offset(true_points, registered[m], lms, legs))
            line.append(f"{m} {e.mean():5.2f} mm (legs: truth {offsets[m][sex][-1]:+5.1f} mm along the body axis)")
        print(f"{sid} {sex:6s} " + " | ".join(line), flush=True)

    report = {"population": str(pop), "template_subject": tid, "n_subjects": len(others),
              "template_points": int(scan0.vertices.shape[0]), "results": {}}
    print(f"\nfloor with perfect data ({len(others)} subjects, template {tid}'s truth surface, errors at "
          f"its {scan0.vertices.shape[0]} scan-vertex points), mm:")
    for m in METHODS:
        report["results"][m] = {}
        for group in ("female", "male", "all"):
            es = errors[m]["female"] + errors[m]["male"] if group == "all" else errors[m][group]
            if not es:
                continue
            E = np.stack(es)
            s = ev.summary(E)
            reg = ev.per_region_summary(E, labels)
            offs = offsets[m]["female"] + offsets[m]["male"] if group == "all" else offsets[m][group]
            report["results"][m][group] = {"all": s, "regions": {n: reg[n] for n in ev.REGION_NAMES},
                                           "legs_axis_offset_mm": float(np.mean(offs)), "n": len(es)}
            print(f"  {m:11s} {group:6s} (n={len(es):2d}) mean {s['mean']:5.2f}  median {s['median']:5.2f}  "
                  f"p95 {s['p95']:5.1f}  max {s['max']:5.1f} | "
                  + " ".join(f"{n} {reg[n]['mean']:.1f}" for n in ev.REGION_NAMES)
                  + f" | legs axis offset {np.mean(offs):+.1f}")
    if a.json:
        a.json.write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
