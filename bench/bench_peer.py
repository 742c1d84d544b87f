"""Our registration against the peer (trimesh's non-rigid ICP) on the same scans, in one run.

    ./bodymodel bench-peer [--n N] [--out DIR] [--stride 4] [--skip-amberg] [--ours-args "..."]
                           [--peer-jobs 2] [--population DIR] [--reuse]

Scans: the population's first subject (mh000) is the template subject; the scans are every
--stride-th subject after it (mh001, mh005, ...; --n limits how many, 0 = all of them).
Methods, each on the same scans and landmarks:
  ours default  `python -m bodymodel.core.cli register --template <mh000 scan> --scans DIR --out
                OUT/ours-default --jobs 2 [--ours-args]`: the shipped command line, default options;
  ours paper    the same with --mode paper;
  sumner        trimesh.registration.nricp_sumner, default steps, landmarks as (face, barycentric)
                on the template, after a landmark similarity pre-alignment (Umeyama with scale);
  amberg        trimesh.registration.nricp_amberg, the same set-up (--skip-amberg leaves it out).
The peer's template is OUT/ours-default/template.ply (the template as our default used it) with
its landmarks; when that has more than 20k vertices (the raw scan, not prepared), the peer gets it
prepared instead (holes closed, decimated to 12.5k vertices: core/template_prep.py), as a user
of trimesh would have to (nricp on 51k vertices takes minutes per scan); the output says which.
trimesh runs in a benchmark-only venv (.venv-peer: `python3 -m venv --system-site-packages`, then
pip install "trimesh==5.*" rtree; created on first use) as a subprocess (peer_trimesh_worker.py);
the product never imports it.

Figures per method: the dense-correspondence error against the population's truth exactly as in
bench_accuracy_refine.py (bodymodel.core.correspondence_error: the method's template carried onto mh000's
truth, then per-vertex error against each subject's truth; regions from correspondence_error.region_labels on
the method's template), seconds per scan, and the shape-key artifacts
(model_quality.shape_key_artifacts) of a rigidly aligned 5-component PCA model of the method's
registrations (model_building.model_from_shapes, the build-model path). Everything goes to OUT/peer.json.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shlex
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bodymodel.core import correspondence_error as ev
from bodymodel.core.landmarks import read_landmarks
from bodymodel.core.mesh_io import read_mesh, write_mesh
from bodymodel.core.model_quality import shape_key_artifacts
from bodymodel.core.registration_folder import RegistrationFolder
from bodymodel.core.surface_points import closest_surface_points

from population import default_population  # noqa: E402  (bench/ is the script's folder)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PREPARE_ABOVE = 20000
PEER_TEMPLATE_VERTICES = 12500
PEER_PACKAGES = ["trimesh==5.*", "rtree"]
METHODS = ("ours default", "ours paper", "sumner", "amberg")


def children_cpu() -> float:
    """CPU seconds (user + system) of all waited-for child processes so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def log(msg: str) -> None:
    print(msg, flush=True)


# ---------------------------------------------------------------------------------- the venv
def peer_python(venv: Path) -> Path:
    """The venv's interpreter, creating the venv and installing trimesh when it is missing."""
    py = venv / "bin" / "python"
    probe = [str(py), "-c", "import trimesh, rtree; print(trimesh.__version__)"]
    if py.is_file() and subprocess.run(probe, capture_output=True).returncode == 0:
        return py
    log(f"creating the benchmark-only venv {venv} (trimesh for the peer; the product does not use it)")
    subprocess.run(["/usr/bin/python3", "-m", "venv", "--system-site-packages", str(venv)], check=True)
    subprocess.run([str(py), "-m", "pip", "install", "-q", *PEER_PACKAGES], check=True)
    subprocess.run(probe, check=True, capture_output=True)
    return py


# ---------------------------------------------------------------------------------- ours
def run_ours(name: str, template: Path, scans_dir: Path, out: Path, extra: list[str], jobs: int,
             stems: list[str], reuse: bool) -> dict:
    timing_path = out / "bench_timing.json"
    run = RegistrationFolder.at(out)
    if reuse and timing_path.is_file() and all(run.shape(s).is_file() for s in stems):
        log(f"{name}: reusing {out}")
        return json.loads(timing_path.read_text())
    cmd = [sys.executable, "-m", "bodymodel.core.cli", "register", "--template", str(template),
           "--scans", str(scans_dir), "--out", str(out), "--jobs", str(jobs), *extra]
    log(f"{name}: {' '.join(shlex.quote(c) for c in cmd[1:])}")
    c0, t0 = children_cpu(), time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    wall, cpu = time.perf_counter() - t0, children_cpu() - c0
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_cli.log").write_text(p.stdout + p.stderr)
    if p.returncode != 0:
        log(f"{name}: register exited {p.returncode}; last lines:\n" + "\n".join((p.stdout + p.stderr).splitlines()[-8:]))
    per_scan = {}
    for s in stems:
        rep = run.read_report(s)
        if rep is not None:
            per_scan[s] = float(rep.get("seconds", {}).get("total_s", float("nan")))
    timing = {"command": cmd[1:], "returncode": p.returncode, "wall_s": wall, "cpu_s": cpu,
              "per_scan_total_s": per_scan}
    timing_path.write_text(json.dumps(timing, indent=1) + "\n")
    return timing


# ---------------------------------------------------------------------------------- the peer
def run_peer(method: str, py: Path, template_npz: Path, pop: Path, stems: list[str], tnames: list[str],
             work: Path, jobs: int, reuse: bool) -> dict:
    work.mkdir(parents=True, exist_ok=True)
    timing_path = work / "bench_timing.json"
    if reuse and timing_path.is_file() and all((work / f"{s}.npy").is_file() for s in stems):
        log(f"{method}: reusing {work}")
        return json.loads(timing_path.read_text())
    items = []
    for s in stems:
        inp = work.parent / "peer-inputs" / f"{s}.npz"
        if not inp.is_file():
            scan = read_mesh(pop / "scans" / f"{s}.ply")
            sl = read_landmarks(pop / "scans" / f"{s}.landmarks.json")
            idx = [i for i, n in enumerate(tnames) if n in sl]
            inp.parent.mkdir(parents=True, exist_ok=True)
            np.savez(inp, vertices=scan.vertices, faces=scan.faces, lm_index=np.array(idx, np.int64),
                     lm_positions=np.array([sl[tnames[i]] for i in idx], np.float64))
        items.append({"input": str(inp), "output": str(work / f"{s}.npy"), "report": str(work / f"{s}.json")})
    jobs = max(1, min(jobs, len(items)))
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)          # the worker sees trimesh, numpy, scipy; not bodymodel
    if jobs > 1:                         # one process per core, as `register --jobs` does
        env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    procs = []
    c0, t0 = children_cpu(), time.perf_counter()
    for j in range(jobs):
        job = work / f"job{j}.json"
        job.write_text(json.dumps({"template": str(template_npz), "method": method, "scans": items[j::jobs]}))
        lf = open(work / f"job{j}.log", "w")
        procs.append((subprocess.Popen([str(py), str(HERE / "peer_trimesh_worker.py"), str(job)],
                                       stdout=lf, stderr=subprocess.STDOUT, env=env), lf))
    rcs = []
    for pr, lf in procs:
        rcs.append(pr.wait())
        lf.close()
    wall, cpu = time.perf_counter() - t0, children_cpu() - c0
    per_scan = {}
    for s in stems:
        rp = work / f"{s}.json"
        if rp.is_file():
            per_scan[s] = float(json.loads(rp.read_text())["seconds"])
    if any(rcs):
        log(f"{method}: a worker failed (exit codes {rcs}); see {work}/job*.log")
    timing = {"returncodes": rcs, "jobs": jobs, "wall_s": wall, "cpu_s": cpu, "per_scan_total_s": per_scan}
    timing_path.write_text(json.dumps(timing, indent=1) + "\n")
    return timing


def peer_template_with_landmarks(V, F, lms: dict, tnames: list[str]):
    """The worker's template archive: vertices, faces, landmarks as (face, barycentric)."""
    pts = np.array([lms[n] for n in tnames], np.float64)
    where, dist = closest_surface_points(pts, V, F)
    return {"vertices": V, "faces": F, "lm_faces": where.face, "lm_barys": where.bary}, float(dist.max())


def template_for_peer(ours_out: Path, out: Path):
    """(vertices, faces, landmarks, note): OUT/ours-default/template.ply, prepared when it is large."""
    ours = RegistrationFolder.at(ours_out)
    mesh = read_mesh(ours.template_mesh)
    lms = read_landmarks(ours.template_landmarks)
    if mesh.vertices.shape[0] <= PREPARE_ABOVE:
        return mesh.vertices, mesh.faces, lms, (f"the template of ours default ({mesh.vertices.shape[0]} "
                                                "vertices), as used")
    from bodymodel.core.template_prep import prepare_template_mesh

    prep, plms, rep = prepare_template_mesh(mesh, lms, target_vertices=PEER_TEMPLATE_VERTICES)
    write_mesh(out / "peer-template.ply", prep.vertices, prep.faces)
    (out / "peer-template.landmarks.json").write_text(json.dumps(
        {"units": "mm", "landmarks": {k: [float(x) for x in v] for k, v in plms.items()}}, indent=1) + "\n")
    return prep.vertices, prep.faces, plms, (
        f"ours default used the raw {mesh.vertices.shape[0]}-vertex template; the peer gets it prepared "
        f"(holes closed, decimated to {prep.vertices.shape[0]} vertices, core/template_prep.py)")


# ---------------------------------------------------------------------------------- figures
def figures(name: str, template_v, template_f, template_lms, shapes: dict, pop: Path, tid: str,
            timing: dict, n_scans: int) -> dict:
    from bodymodel.core.model_building import model_from_shapes

    tfaces = np.load(pop / "truth" / "faces.npy")
    truth0 = np.load(pop / "truth" / f"{tid}.npy").astype(np.float64)
    face, bary = ev.carry_template_to_truth(template_v, truth0, tfaces)[:2]
    # regions need the whole landmark set: a landmark a run left out (--ours-args --ignore-landmarks)
    # is taken from the template subject's own landmark file, so every method has the same regions
    raw = read_landmarks(pop / "scans" / f"{tid}.landmarks.json")
    labels = ev.region_labels(template_v, {**{k: v for k, v in raw.items() if k not in template_lms}, **template_lms})
    stems = sorted(shapes)
    E = np.stack([ev.correspondence_errors(shapes[s], np.load(pop / "truth" / f"{s}.npy").astype(np.float64),
                                           tfaces, face, bary) for s in stems])
    reg = ev.per_region_summary(E, labels)
    S = np.stack([shapes[s] for s in stems])
    model, _ = model_from_shapes(S, np.asarray(template_f, np.int32), components=5, align="rigid",
                                 template_vertices=template_v, template_landmarks=template_lms)
    art = shape_key_artifacts(model.mean, model.components, model.variances, model.faces)
    per = [v for v in timing["per_scan_total_s"].values() if np.isfinite(v)]
    return {"method": name, "template_vertices": int(template_v.shape[0]), "n_registered": len(stems),
            "n_missing": n_scans - len(stems), "all": ev.summary(E),
            "regions": {n: reg[n] for n in ev.REGION_NAMES if n in reg},
            "per_scan_mean_mm": {s: float(np.nanmean(e)) for s, e in zip(stems, E)},
            "seconds_per_scan_wall": timing["wall_s"] / max(n_scans, 1),
            "seconds_per_scan_each": float(np.mean(per)) if per else float("nan"),
            "cpu_seconds_per_scan": timing.get("cpu_s", float("nan")) / max(n_scans, 1),
            "timing": timing, "shape_key_artifacts": art}


def print_table(res: dict) -> list[str]:
    """The methods side by side, one column each; every column as wide as its widest cell plus two
    spaces, so that wide cells (a model's folded figures in paper mode) never run together."""
    cols = [m for m in METHODS if m in res]
    rows = []

    def row(label, fn):
        cells = []
        for m in cols:
            try:
                cells.append(fn(res[m]))
            except (KeyError, TypeError, ValueError, IndexError):
                cells.append("-")
        rows.append((label, cells))

    row("template vertices", lambda r: f"{r['template_vertices']}")
    row("scans registered", lambda r: f"{r['n_registered']}")
    for k in ("mean", "median", "p95", "max"):
        row(f"error {k} (mm)", lambda r, k=k: f"{r['all'][k]:.2f}")
    for n in ev.REGION_NAMES:
        row(f"  {n} mean (mm)", lambda r, n=n: f"{r['regions'][n]['mean']:.2f}")
    row("s/scan, run wall / N", lambda r: f"{r['seconds_per_scan_wall']:.2f}")
    row("s/scan, each scan", lambda r: f"{r['seconds_per_scan_each']:.2f}")
    row("CPU s/scan, run / N", lambda r: f"{r['cpu_seconds_per_scan']:.2f}")
    for j in range(5):
        row(f"PC{j + 1} folded % +3sd/-3sd", lambda r, j=j: "{:.3f}/{:.3f}".format(
            100 * r["shape_key_artifacts"]["per_pc"][j]["plus"]["folded_fraction"],
            100 * r["shape_key_artifacts"]["per_pc"][j]["minus"]["folded_fraction"]))
    row("folded % PC1-5 +-3sd", lambda r: f"{100 * r['shape_key_artifacts']['folded_fraction']:.3f}")
    row("roughness (deg)", lambda r: f"{r['shape_key_artifacts']['roughness_deg']:.2f}")
    row("worst PC", lambda r: f"PC{r['shape_key_artifacts']['worst_pc']}")
    row("mean-shape roughness (deg)", lambda r: f"{r['shape_key_artifacts']['mean_shape_roughness_deg']:.2f}")
    widths = [2 + max([len(m)] + [len(cells[i]) for _, cells in rows]) for i, m in enumerate(cols)]
    label_w = max(len(label) for label, _ in rows)
    lines = [" " * label_w + "".join(f"{m:>{w}s}" for m, w in zip(cols, widths))]
    lines += [f"{label:<{label_w}s}" + "".join(f"{c:>{w}s}" for c, w in zip(cells, widths)) for label, cells in rows]
    return lines


def ratios(res: dict) -> dict:
    out = {}
    if "sumner" not in res:
        return out
    p = res["sumner"]
    for m in ("ours default", "ours paper"):
        if m not in res:
            continue
        r = res[m]
        out[m] = {k: r["all"][k] / p["all"][k] for k in ("mean", "p95", "max")}
        out[m]["time_wall"] = r["seconds_per_scan_wall"] / p["seconds_per_scan_wall"]
        out[m]["time_each"] = r["seconds_per_scan_each"] / p["seconds_per_scan_each"]
        out[m]["cpu"] = r["cpu_seconds_per_scan"] / p["cpu_seconds_per_scan"]
    return out


# ---------------------------------------------------------------------------------- main
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=Path, default=None)
    ap.add_argument("--n", type=int, default=0, help="at most this many scans (0 = every --stride-th subject)")
    ap.add_argument("--stride", type=int, default=4, help="every stride-th subject after the template (default 4)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench-output" / "peer")
    ap.add_argument("--jobs", type=int, default=2, help="register --jobs, and parallel peer workers")
    ap.add_argument("--peer-jobs", type=int, default=None, help="parallel peer workers (default --jobs)")
    ap.add_argument("--ours-args", default="", help="extra options for both of our register runs (shell words)")
    ap.add_argument("--skip-amberg", action="store_true", help="leave nricp_amberg out (~100 s per scan)")
    ap.add_argument("--venv", type=Path, default=ROOT / ".venv-peer", help="the benchmark-only venv with trimesh")
    ap.add_argument("--reuse", action="store_true", help="reuse registrations already in --out (re-print only)")
    a = ap.parse_args(argv)
    t_start = time.perf_counter()
    pop = (a.population or default_population()).resolve()
    ids = sorted(p.stem for p in (pop / "scans").glob("*.ply"))
    if len(ids) < 2:
        print(f"bench-peer: {pop} holds no population (scans/<id>.ply)", file=sys.stderr)
        return 2
    tid = ids[0]
    stems = ids[1::max(1, a.stride)]
    if a.n > 0:
        stems = stems[:a.n]
    out = a.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    scans_dir = out / "scans"
    scans_dir.mkdir(exist_ok=True)
    for f in scans_dir.iterdir():
        f.unlink()
    for s in stems:
        for suffix in (".ply", ".landmarks.json"):
            (scans_dir / f"{s}{suffix}").symlink_to(pop / "scans" / f"{s}{suffix}")
    log(f"bench-peer: template subject {tid}, {len(stems)} scans ({', '.join(stems)}), out {out}")
    py = peer_python(a.venv.resolve())
    extra = shlex.split(a.ours_args)
    template_scan = pop / "scans" / f"{tid}.ply"
    timings = {
        "ours default": run_ours("ours default", template_scan, scans_dir, out / "ours-default", extra, a.jobs,
                                 stems, a.reuse),
        "ours paper": run_ours("ours paper", template_scan, scans_dir, out / "ours-paper",
                               ["--mode", "paper", *extra], a.jobs, stems, a.reuse),
    }
    PV, PF, plms, template_note = template_for_peer(out / "ours-default", out)
    log(f"peer template: {template_note}")
    tnames = list(plms)
    arch, snap = peer_template_with_landmarks(PV, PF, plms, tnames)
    np.savez(out / "peer-template.npz", **arch)
    peers = ["sumner"] + ([] if a.skip_amberg else ["amberg"])
    for m in peers:
        log(f"{m}: trimesh.registration.nricp_{m} on {len(stems)} scans, {a.peer_jobs or a.jobs} workers")
        timings[m] = run_peer(m, py, out / "peer-template.npz", pop, stems, tnames, out / m,
                              a.peer_jobs or a.jobs, a.reuse)

    res = {}
    for m in ("ours default", "ours paper"):
        d = RegistrationFolder.at(out / m.replace(" ", "-"))
        tm = read_mesh(d.template_mesh)
        tl = read_landmarks(d.template_landmarks)
        shapes = {s: read_mesh(d.shape(s)).vertices for s in stems if d.shape(s).is_file()}
        res[m] = figures(m, tm.vertices, tm.faces, tl, shapes, pop, tid, timings[m], len(stems))
    for m in peers:
        shapes = {}
        for s in stems:
            p = out / m / f"{s}.npy"
            if p.is_file():
                v = np.load(p)
                if np.isfinite(v).all():
                    shapes[s] = v
        res[m] = figures(m, PV, PF, plms, shapes, pop, tid, timings[m], len(stems))

    lines = print_table(res)
    rat = ratios(res)
    for m, r in rat.items():
        lines.append(f"{m} / sumner: mean {r['mean']:.2f}  p95 {r['p95']:.2f}  max {r['max']:.2f}  "
                     f"time {r['time_wall']:.3f} (run wall)  {r['time_each']:.3f} (each scan)  {r['cpu']:.3f} (CPU)")
    total = time.perf_counter() - t_start
    lines.append(f"peer template: {template_note}")
    lines.append(f"{len(stems)} scans, {a.jobs} jobs; bench-peer took {total:.0f} s"
                 + (" (registrations reused from earlier runs)" if a.reuse else "") + f"; figures in {out / 'peer.json'}")
    print("\n".join(lines), flush=True)
    report = {"population": str(pop), "template_subject": tid, "scans": stems, "jobs": a.jobs,
              "ours_args": extra, "peer_template": template_note, "peer_landmark_snap_max_mm": snap,
              "peer_packages": subprocess.run([str(py), "-c", "import trimesh, rtree, scipy, numpy; print("
                                               "'trimesh', trimesh.__version__, 'rtree', rtree.__version__, "
                                               "'scipy', scipy.__version__, 'numpy', numpy.__version__)"],
                                              capture_output=True, text=True).stdout.strip(),
              "results": res, "ratios_to_sumner": rat, "table": lines, "seconds_total": total,
              "reused": bool(a.reuse)}
    (out / "peer.json").write_text(json.dumps(report, indent=1, default=float) + "\n")
    return 0 if all(res[m]["n_missing"] == 0 for m in res) else 1


if __name__ == "__main__":
    sys.exit(main())
