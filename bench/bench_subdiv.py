"""Benchmark of Catmull-Clark cage templates (issue 6) against the dense template, on the shared
simulated population (../shared/bodies/population):

  A. dense-correspondence error (mm, core/correspondence_error.py: template point -> its closest point on the
     template subject's truth, carried barycentrically to each subject's truth) of
       dense      the template subject's scan as the template (issue 2's benchmark set-up)
       cage L     a QuadriFlow quad cage of the same scan (blend-samples/make_cage.py, holes
                  filled, refinement fitted to the scan), subdivided to level L: the error of the
                  refined fitted cage S C_i, and of the matched points before the fit
  B. speed: one-time operator (S, limit operators) + factorisation per cage, then the per-scan cage
     fit (S^T x, two triangular solves) timed on every scan's matched points.

    PYTHONPATH=addon:build/python /usr/bin/python3 bench/bench_subdiv.py [--quick] [--out DIR]
        [--cage-faces 5200 6500] [--level 2] [--population ../shared/bodies/population]

Cages are made once by headless Blender (QuadriFlow) and cached in OUT/cages/. Results: OUT/subdiv.json
and a table on stdout.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

from bodymodel.core import correspondence_error as ev  # noqa: E402
from bodymodel.core.landmarks import read_landmarks  # noqa: E402
from bodymodel.core.mesh_io import read_mesh  # noqa: E402
from bodymodel.core.pipeline import RegistrationOptions, load_template, register_scan  # noqa: E402
from bodymodel.core.subdivision import CageFit, SubdivisionSurface, read_cage  # noqa: E402


def log(msg):
    print(msg, flush=True)


def default_population() -> Path:
    for c in (REPO.parent / "shared" / "bodies" / "population", REPO.parent.parent / "shared" / "bodies" / "population"):
        if c.is_dir():
            return c
    return REPO.parent / "shared" / "bodies" / "population"


def make_cage(scan: Path, faces: int, level: int, out: Path) -> Path:
    if out.is_file():
        return out
    cmd = ["blender", "-b", "--factory-startup", "--python-exit-code", "1", "--python",
           str(REPO / "blend-samples" / "make_cage.py"), "--", "--mesh", str(scan), "--faces", str(faces),
           "--fill-holes", "--level", str(level), "--iterations", "10", "--mu", "1e-3",
           "--max-distance", "10", "--out", str(out)]
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if p.returncode != 0 or not out.is_file():
        raise RuntimeError(f"making the cage failed:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    log("  " + " | ".join(l for l in p.stdout.splitlines() if l.startswith(("QuadriFlow:", "fit to"))))
    return out


class Truth:
    def __init__(self, pop: Path, template_id: str, template_points: np.ndarray):
        self.dir = pop / "truth"
        self.faces = np.load(self.dir / "faces.npy")
        T0 = np.load(self.dir / f"{template_id}.npy").astype(np.float64)
        lv = json.loads((self.dir / "landmark_vertices.json").read_text())
        self.landmarks = {k: T0[v] for k, v in lv.items()}
        self.face, self.bary, self.carry_dist = ev.carry_template_to_truth(template_points, T0, self.faces)
        self.labels = ev.region_labels(template_points, self.landmarks)

    def errors(self, stem: str, points: np.ndarray) -> np.ndarray:
        T = np.load(self.dir / f"{stem}.npy").astype(np.float64)
        return ev.correspondence_errors(points, T, self.faces, self.face, self.bary)


def summarise(E: np.ndarray, truth: Truth) -> dict:
    out = ev.summary(E)
    out["regions"] = {k: v.get("mean") if isinstance(v, dict) else v
                      for k, v in ev.per_region_summary(E, truth.labels).items()}
    out["template_to_truth_mean"] = float(np.mean(truth.carry_dist))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", default=str(default_population()))
    ap.add_argument("--out", default=str(REPO / "bench-output" / "subdiv"))
    ap.add_argument("--cage-faces", type=int, nargs="+", default=[4000, 5200, 6500],
                    help="QuadriFlow target faces per cage (its output count varies)")
    ap.add_argument("--level", type=int, default=2)
    ap.add_argument("--mu", type=float, default=1e-2)
    ap.add_argument("--quick", action="store_true", help="8 scans instead of all")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    pop = Path(args.population)
    if not (pop / "scans").is_dir():
        log(f"bench_subdiv: population {pop} not found; skipped")
        return 77
    out = Path(args.out)
    (out / "cages").mkdir(parents=True, exist_ok=True)
    scans = sorted((pop / "scans").glob("*.ply"))
    template_id = scans[0].stem
    if args.quick:
        scans = scans[:8]
    stems = [s.stem for s in scans]
    opts = RegistrationOptions(threads=args.threads)
    result = {"population": str(pop), "template": template_id, "scans": len(stems), "level": args.level,
              "mu": args.mu, "runs": {}}

    log(f"bench_subdiv: {len(stems)} scans, template subject {template_id}, level {args.level}")
    data = []
    for s in scans:
        data.append((s.stem, read_mesh(s), read_landmarks(s.with_name(s.stem + ".landmarks.json"))))

    # ---- dense template (the template subject's scan)
    dense = load_template(scans[0], scans[0].with_name(template_id + ".landmarks.json"))
    truth = Truth(pop, template_id, dense.mesh.vertices)
    E, secs = [], []
    for stem, mesh, lms in data:
        t0 = time.perf_counter()
        r = register_scan(dense, mesh, lms, opts)
        secs.append(time.perf_counter() - t0)
        E.append(truth.errors(stem, r.vertices))
    dense_sum = summarise(np.stack(E), truth)
    dense_sum.update(template_vertices=dense.vertex_count, register_s_median=float(np.median(secs)))
    result["runs"]["dense"] = dense_sum
    log(f"  dense {dense.vertex_count} vertices: mean {dense_sum['mean']:.2f} mm, median "
        f"{dense_sum['median']:.2f}, p95 {dense_sum['p95']:.2f}; register {np.median(secs) * 1e3:.0f} ms/scan")

    # ---- cage templates
    for faces in args.cage_faces:
        cage_path = make_cage(scans[0] if not args.quick else sorted((pop / "scans").glob("*.ply"))[0],
                              faces, args.level, out / "cages" / f"{template_id}_cage{faces}.obj")
        cage = read_cage(cage_path)
        t0 = time.perf_counter()
        sd = SubdivisionSurface(cage, args.level)
        t1 = time.perf_counter()
        fit = CageFit(sd, args.mu)
        t2 = time.perf_counter()
        tmpl = load_template(cage_path, scans[0].with_name(template_id + ".landmarks.json"),
                             subdiv_level=args.level, cage_mu=args.mu)
        refined0 = tmpl.subdivision.surface.refine(cage.vertices)
        truth_c = Truth(pop, template_id, refined0)
        E_fit, E_match, secs, targets = [], [], [], []
        for stem, mesh, lms in data:
            t3 = time.perf_counter()
            r = register_scan(tmpl, mesh, lms, opts)
            secs.append(time.perf_counter() - t3)
            E_fit.append(truth_c.errors(stem, tmpl.subdivision.surface.refine(r.vertices)))
            E_match.append(truth_c.errors(stem, r.correspondence.positions))
            targets.append((np.ascontiguousarray(r.correspondence.positions), r.vertices))
        # per-scan fit timing, after the one-time work: S^T x + the two triangular solves
        fit_t = []
        for X, prior in targets:
            best = np.inf
            for _ in range(5):
                t4 = time.perf_counter()
                fit.solve(X, prior)
                best = min(best, time.perf_counter() - t4)
            fit_t.append(best)
        s_fit = summarise(np.stack(E_fit), truth_c)
        s_match = summarise(np.stack(E_match), truth_c)
        name = f"cage{cage.n_vertices}_L{args.level}"
        result["runs"][name] = {
            "cage_vertices": cage.n_vertices, "cage_faces": cage.n_faces,
            "refined_vertices": sd.n_refined_vertices, "quadriflow_target_faces": faces,
            "operators_s": t1 - t0, "factorisation_s": t2 - t1,
            "cage_fit_ms_median": 1e3 * float(np.median(fit_t)), "cage_fit_ms_max": 1e3 * float(np.max(fit_t)),
            "register_s_median": float(np.median(secs)),
            "error_refined_fitted_cage": s_fit, "error_matched_points_before_fit": s_match,
            "difference_to_dense_mean_mm": s_fit["mean"] - dense_sum["mean"],
        }
        log(f"  {name}: {cage.n_vertices} cage -> {sd.n_refined_vertices} refined vertices; operators "
            f"{(t1 - t0) * 1e3:.0f} ms + factorisation {(t2 - t1) * 1e3:.0f} ms once; cage fit "
            f"{np.median(fit_t) * 1e3:.2f} ms/scan (max {np.max(fit_t) * 1e3:.2f}); register "
            f"{np.median(secs) * 1e3:.0f} ms/scan")
        log(f"     error of S C_i: mean {s_fit['mean']:.2f} mm, median {s_fit['median']:.2f}, p95 "
            f"{s_fit['p95']:.2f} (dense {dense_sum['mean']:.2f}: {s_fit['mean'] - dense_sum['mean']:+.2f}); "
            f"matched points before the fit: mean {s_match['mean']:.2f}")

    log("\nregion means (mm): " + ", ".join(
        f"{k}: dense {v:.1f}" + "".join(
            f" / {n} {r['error_refined_fitted_cage']['regions'].get(k, float('nan')):.1f}"
            for n, r in result["runs"].items() if n != "dense")
        for k, v in dense_sum["regions"].items() if isinstance(v, float)))
    (out / "subdiv.json").write_text(json.dumps(result, indent=1) + "\n")
    log(f"wrote {out / 'subdiv.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
