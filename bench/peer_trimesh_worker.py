"""The peer of bench_peer.py: trimesh's non-rigid ICP on one or more scans (runs in .venv-peer).

    .venv-peer/bin/python bench/peer_trimesh_worker.py JOB.json

Only numpy, scipy and trimesh (PyPI 5.x, with rtree for its closest-point queries) are imported:
the product does not depend on trimesh, and nothing of bodymodel is imported here. JOB.json:
    {"template": "T.npz",              # vertices (k,3), faces (m,3), lm_faces (n,), lm_barys (n,3)
     "method": "sumner" | "amberg",
     "scans": [{"input": "S.npz",       # vertices, faces, lm_index (j,): the template landmarks the scan
                                        # has, lm_positions (j,3) of those, in that order
                "output": "R.npy",      # registered template vertices (k,3) in the scan's frame
                "report": "R.json"}]}   # {"seconds": registration only, "seconds_align": ..., ...}
Per scan: the landmark similarity pre-alignment (Umeyama with scale, template landmarks onto the
scan's), then trimesh.registration.nricp_<method>(template, scan, source_landmarks=(faces, barys),
target_positions=scan landmarks, steps=None), i.e. trimesh's default schedule.
"""
from __future__ import annotations

import json
import sys
import time

import numpy as np


def umeyama(src: np.ndarray, dst: np.ndarray):
    """(s, R, t) minimising |s R src + t - dst|^2 (Umeyama 1991, no reflection)."""
    ms, md = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - ms, dst - md
    U, S, Vt = np.linalg.svd(xd.T @ xs / len(src))
    d = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        d[2] = -1.0
    R = (U * d) @ Vt
    s = float((S * d).sum() / (xs * xs).sum() * len(src))
    return s, R, md - s * R @ ms


def main(job_path: str) -> int:
    import trimesh
    from trimesh.registration import nricp_amberg, nricp_sumner

    job = json.loads(open(job_path).read())
    fn = {"sumner": nricp_sumner, "amberg": nricp_amberg}[job["method"]]
    t = np.load(job["template"])
    TV, TF = t["vertices"].astype(np.float64), t["faces"].astype(np.int64)
    lf, lb = t["lm_faces"].astype(np.int64), t["lm_barys"].astype(np.float64)
    t_lm = np.einsum("ij,ijk->ik", lb, TV[TF[lf]])
    for item in job["scans"]:
        s = np.load(item["input"])
        c0, t0 = time.process_time(), time.perf_counter()
        # a scan without some of the template's landmarks: the ones it has (as ours uses them)
        idx = s["lm_index"].astype(np.int64) if "lm_index" in s.files else np.arange(len(lf))
        scale, R, tr = umeyama(t_lm[idx], s["lm_positions"].astype(np.float64))
        source = trimesh.Trimesh(TV @ R.T * scale + tr, TF, process=False)
        target = trimesh.Trimesh(s["vertices"].astype(np.float64), s["faces"].astype(np.int64), process=False)
        t1 = time.perf_counter()
        out = fn(source, target, source_landmarks=(lf[idx], lb[idx]),
                 target_positions=s["lm_positions"].astype(np.float64), steps=None)
        t2, c2 = time.perf_counter(), time.process_time()
        out = np.asarray(out, dtype=np.float64)
        np.save(item["output"], out)
        rep = {"method": job["method"], "seconds": t2 - t0, "seconds_align": t1 - t0, "seconds_nricp": t2 - t1,
               "cpu_seconds": c2 - c0,
               "similarity_scale": scale, "trimesh": trimesh.__version__, "finite": bool(np.isfinite(out).all())}
        with open(item["report"], "w") as fh:
            json.dump(rep, fh)
        print(f"{job['method']} {item['input']}: {t2 - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
