"""Pure-Python reference of the paper's registration, the way an add-on without a native core does it.

Runs inside Blender (headless):
    blender -b --factory-startup --python-exit-code 1 --python bench/reference_paper_blender.py -- \
        --template MESH --template-landmarks FILE --scans DIR --out DIR [--limit N] [--names a,b,..]

Per scan: read the mesh (bodymodel.core.mesh_io) and its landmarks; a textbook thin-plate spline in
numpy (kernel U(r) = r^2 log r^2, affine part, solved once per scan) warps the template; the warped
template's normals are the paper's (normalised mean of the adjacent unit face normals); a
mathutils.bvhtree.BVHTree is built from the scan's triangles; then for every template vertex one
Python ``ray_cast`` call along +n and one along -n, the nearer hit wins; a miss keeps the warped
position. The registered template is written to OUT/registered/<stem>.ply and the per-stage times to
OUT/reference_timings.json. Nothing here uses the native core.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.append(str(HERE.parent / "addon"))  # append, so an installed add-on copy is not shadowed

from bodymodel.core import mesh_io  # noqa: E402

try:
    from mathutils import Vector
    from mathutils.bvhtree import BVHTree
except ImportError:  # pragma: no cover
    sys.exit("reference_paper_blender.py runs inside Blender: blender -b --python-exit-code 1 --python ...")


def read_landmarks(path):
    with open(path) as f:
        data = json.load(f)
    lms = data.get("landmarks", data)
    return {k: np.asarray(v, float) for k, v in lms.items()}


def tps_fit(src, dst):
    """Textbook 3D TPS, U(r) = r^2 log r^2: returns (weights (n,3), affine (4,3))."""
    n = src.shape[0]
    d2 = np.sum((src[:, None, :] - src[None, :, :]) ** 2, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        K = np.where(d2 > 0, d2 * np.log(d2), 0.0)
    P = np.hstack([np.ones((n, 1)), src])
    A = np.zeros((n + 4, n + 4))
    A[:n, :n] = K
    A[:n, n:] = P
    A[n:, :n] = P.T
    b = np.zeros((n + 4, 3))
    b[:n] = dst
    sol = np.linalg.solve(A, b)
    return sol[:n], sol[n:]


def tps_apply(src, w, a, X):
    d2 = np.sum((X[:, None, :] - src[None, :, :]) ** 2, axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        U = np.where(d2 > 0, d2 * np.log(d2), 0.0)
    return U @ w + a[0] + X @ a[1:]


def mean_normals(V, F):
    """The paper's vertex normals: normalised mean of the unit normals of the adjacent faces."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    ln = np.linalg.norm(fn, axis=1)
    ok = ln > 0
    fn[ok] /= ln[ok, None]
    fn[~ok] = 0.0
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], fn)
    ln = np.linalg.norm(N, axis=1)
    N[ln > 0] /= ln[ln > 0, None]
    return N


def register(template_V, template_F, template_lms, scan_path, scan_lm_path):
    t = {}
    t0 = time.perf_counter()
    scan = mesh_io.read_mesh(scan_path)
    slms = read_landmarks(scan_lm_path)
    names = [n for n in template_lms if n in slms]
    src = np.array([template_lms[n] for n in names])
    dst = np.array([slms[n] for n in names])
    t["read"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    w, a = tps_fit(src, dst)
    W = tps_apply(src, w, a, template_V)
    t["tps"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    N = mean_normals(W, template_F)
    t["normals"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    bvh = BVHTree.FromPolygons(scan.vertices.tolist(), scan.faces.tolist(), all_triangles=True)
    t["bvh"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    out = W.copy()
    ray_cast = bvh.ray_cast
    hits = 0
    for i, (o, n) in enumerate(zip(W.tolist(), N.tolist())):
        if n[0] == 0.0 and n[1] == 0.0 and n[2] == 0.0:
            continue
        origin = Vector(o)
        d = Vector(n)
        loc_f, _, _, dist_f = ray_cast(origin, d)
        loc_b, _, _, dist_b = ray_cast(origin, -d)
        if loc_f is None and loc_b is None:
            continue
        if loc_b is None or (loc_f is not None and dist_f <= dist_b):
            out[i] = loc_f
        else:
            out[i] = loc_b
        hits += 1
    t["rays"] = time.perf_counter() - t0
    return out, hits / max(1, len(out)), t


def main(argv):
    ap = argparse.ArgumentParser(prog="reference_paper_blender.py")
    ap.add_argument("--template", required=True)
    ap.add_argument("--template-landmarks", required=True)
    ap.add_argument("--scans", required=True, help="folder of <stem>.ply + <stem>.landmarks.json")
    ap.add_argument("--out", required=True)
    ap.add_argument("--names", default="", help="comma-separated stems (default: all, sorted)")
    ap.add_argument("--limit", type=int, default=0, help="only the first N scans")
    args = ap.parse_args(argv)

    wall0 = time.perf_counter()
    tm = mesh_io.read_mesh(args.template)
    tV, tF = tm.vertices, tm.faces
    tl = read_landmarks(args.template_landmarks)
    scans = Path(args.scans)
    stems = args.names.split(",") if args.names else sorted(p.stem for p in scans.glob("*.ply"))
    if args.limit:
        stems = stems[:args.limit]
    out = Path(args.out) / "registered"
    out.mkdir(parents=True, exist_ok=True)
    per = {}
    for stem in stems:
        s0 = time.perf_counter()
        reg, hit_frac, t = register(tV, tF, tl, scans / f"{stem}.ply", scans / f"{stem}.landmarks.json")
        w0 = time.perf_counter()
        mesh_io.write_mesh(out / f"{stem}.ply", reg, tF)
        t["write"] = time.perf_counter() - w0
        t["total"] = time.perf_counter() - s0
        t["hit_fraction"] = hit_frac
        per[stem] = t
        print(f"reference {stem}: {t['total']:.2f} s (bvh {t['bvh']:.2f}, rays {t['rays']:.2f}), "
              f"hit {hit_frac:.3f}", flush=True)
    res = {"template_vertices": int(tV.shape[0]), "scans": per,
           "wall_s": time.perf_counter() - wall0, "blender": None}
    try:
        import bpy
        res["blender"] = bpy.app.version_string
    except ImportError:
        pass
    with open(Path(args.out) / "reference_timings.json", "w") as f:
        json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    sys.exit(main(argv))
