"""The benchmark of issue 2: accuracy against ground truth, speed against a pure-Python reference,
scaling, and model building. Run by `./bodymodel bench [--quick] [--out bench-output/]`.

    a. accuracy  dense-correspondence error (bodymodel.core.correspondence_error) on ../shared/bodies/population,
                 template = the first subject's scan, for paper/r2logr2, paper/r and robust; per region
    b. speed     `register --jobs 2` (the CLI, a subprocess, wall time) against
                 bench/reference_paper_blender.py in headless Blender (numpy TPS + mathutils BVHTree,
                 one Python ray_cast per ray and direction), and against the floor (read each scan +
                 build its Embree BVH, nothing else, also in 2 processes)
    c. scaling   time against template vertices (5k, 20k, 80k) and scan triangles; log-log exponent
    d. model     build-model on 1000 synthetic shapes x 13380 vertices
    e. peer      bench_peer.py: trimesh's nricp_sumner and nricp_amberg beside our default register
                 on every 4th population scan (--quick: 2 scans, sumner only), OUT/peer/peer.json

Every figure is printed and written to OUT/bench.json; all ratios use baselines measured in this run.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

import meshgen  # noqa: E402
from bodymodel.core.registration_folder import RegistrationFolder  # noqa: E402

# the three of issue 2, then robust with the biharmonic kernel for comparison
CONFIGS = (("paper", "r2logr2"), ("paper", "r"), ("robust", "r2logr2"), ("robust", "r"))
TIMED = ("robust_r2logr2", "paper_r2logr2")  # the configurations timed against the reference
REGION_FOCUS = ("hands", "feet", "armpits", "crotch", "head")


def log(msg):
    print(msg, flush=True)


def env_with_paths():
    env = dict(os.environ)
    build = Path(env.get("BODYMODEL_BUILD_DIR", REPO / "build"))
    parts = [str(REPO / "addon"), str(build / "python")]
    if env.get("PYTHONPATH"):
        parts.append(env["PYTHONPATH"])
    env["PYTHONPATH"] = os.pathsep.join(parts)
    return env


LAST_CPU = {"s": 0.0}  # CPU seconds (user + sys) of the last run_timed child


def run_timed(cmd, env=None, label=""):
    import resource
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=env or env_with_paths(), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    LAST_CPU["s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if p.returncode != 0:
        raise RuntimeError(f"{label or cmd[0]} failed (exit {p.returncode}):\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    return wall, p.stdout


def cli(*args):
    return [sys.executable, "-m", "bodymodel.core.cli", *map(str, args)]


def subset_dir(scans: Path, stems, dest: Path) -> Path:
    """A folder of symlinks to the chosen scans and their landmark files."""
    dest.mkdir(parents=True, exist_ok=True)
    for s in stems:
        for name in (f"{s}.ply", f"{s}.landmarks.json"):
            link = dest / name
            if not link.exists():
                link.symlink_to((scans / name).resolve())
    return dest


def loglog_exponent(n, t):
    n, t = np.asarray(n, float), np.asarray(t, float)
    return float(np.polyfit(np.log(n), np.log(t), 1)[0])


def growth_fit(n, t):
    """Exponent over all sizes, exponent between the two largest, and the affine fit t = a + b n
    (a = fixed cost, b = cost per element) with its worst relative residual."""
    n, t = np.asarray(n, float), np.asarray(t, float)
    b, a = np.polyfit(n, t, 1)
    resid = float(np.max(np.abs(a + b * n - t) / t))
    top = float(np.log(t[-1] / t[-2]) / np.log(n[-1] / n[-2]))
    return {"exponent": loglog_exponent(n, t), "exponent_top": top, "fixed_s": float(a),
            "per_element_s": float(b), "affine_max_rel_residual": resid}


# ------------------------------------------------------------------------------------------ floor
def floor_worker(paths):
    """Read each scan and build its Embree BVH; nothing else. Prints the seconds per scan as JSON."""
    from bodymodel.core.correspondence import RayScene
    from bodymodel.core.mesh_io import read_mesh
    out = {}
    for p in paths:
        t0 = time.perf_counter()
        m = read_mesh(p)
        scene = RayScene(m.vertices, m.faces)
        out[Path(p).stem] = time.perf_counter() - t0
        del scene
    print(json.dumps(out))


def measure_floor(scan_paths, jobs):
    """Wall time of the floor in `jobs` processes (interpreter start included, as for the CLI),
    and the per-scan seconds."""
    import resource
    chunks = [scan_paths[i::jobs] for i in range(jobs)]
    env = env_with_paths()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    procs = [subprocess.Popen([sys.executable, str(HERE / "run_bench.py"), "--floor-worker", *map(str, c)],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for c in chunks if c]
    per = {}
    for p in procs:
        out, err = p.communicate()
        if p.returncode != 0:
            raise RuntimeError(f"floor worker failed: {err[-2000:]}")
        per.update(json.loads(out.strip().splitlines()[-1]))
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    LAST_CPU["s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return wall, per


# --------------------------------------------------------------------------------------- accuracy
class Truth:
    def __init__(self, pop: Path, template_id: str, template_vertices):
        from bodymodel.core import correspondence_error as ev
        self.ev = ev
        self.dir = pop / "truth"
        self.faces = np.load(self.dir / "faces.npy")
        T0 = np.load(self.dir / f"{template_id}.npy").astype(np.float64)
        lv = json.loads((self.dir / "landmark_vertices.json").read_text())
        self.landmarks = {k: T0[v] for k, v in lv.items()}
        t0 = time.perf_counter()
        self.face, self.bary, self.carry_dist = ev.carry_template_to_truth(template_vertices, T0, self.faces)
        self.carry_s = time.perf_counter() - t0
        self.labels = ev.region_labels(template_vertices, self.landmarks)

    def errors(self, stem, registered):
        """(error, normal part, tangential part), each (k,)."""
        T = np.load(self.dir / f"{stem}.npy").astype(np.float64)
        e = self.ev.correspondence_errors(registered, T, self.faces, self.face, self.bary)
        n, t = self.ev.correspondence_error_components(registered, T, self.faces, self.face, self.bary)
        return e, n, t


def accuracy_of(out_dir: Path, stems, truth: Truth):
    from bodymodel.core.mesh_io import read_mesh
    ev = truth.ev
    run = RegistrationFolder.at(out_dir)
    parts = [truth.errors(s, read_mesh(run.shape(s)).vertices) for s in stems]
    E = np.stack([p[0] for p in parts])
    En = np.stack([p[1] for p in parts])
    Et = np.stack([p[2] for p in parts])
    overall = ev.summary(E)
    overall["normal_part_mean"] = float(En.mean())
    overall["tangential_part_mean"] = float(Et.mean())
    regions = ev.per_region_summary(E, truth.labels)
    # where the error concentrates: each region's share of the worst 5% vertex errors vs its share of vertices
    thr = np.percentile(E, 95)
    worst = E >= thr
    conc = {}
    for i, name in enumerate(ev.REGION_NAMES):
        m = truth.labels == i
        conc[name] = {"share_of_vertices": float(m.mean()),
                      "share_of_worst5pct": float(worst[:, m].sum() / max(1, worst.sum()))}
        conc[name]["normal_part_mean"] = float(En[:, m].mean()) if m.any() else float("nan")
        conc[name]["tangential_part_mean"] = float(Et[:, m].mean()) if m.any() else float("nan")
    per_scan = {s: float(E[i].mean()) for i, s in enumerate(stems)}
    return {"overall": overall, "regions": regions, "concentration": conc, "per_scan_mean": per_scan}, E


def reports_of(out_dir: Path, stems):
    """Mean hit/fallback/filled/kept fractions and mean seconds per stage from the per-scan reports."""
    fr = {"hit": [], "fallback": [], "filled": [], "kept": []}
    sec: dict[str, list] = {}
    run = RegistrationFolder.at(out_dir)
    for s in stems:
        rep = run.read_report(s)
        if rep is not None:
            f = rep.get("fractions", {})
            for k in fr:
                if k in f:
                    fr[k].append(f[k])
            for k, v in rep.get("seconds", {}).items():
                sec.setdefault(k, []).append(v)
    return ({k: float(np.mean(v)) for k, v in fr.items() if v},
            {k: float(np.mean(v)) for k, v in sec.items()})


# ---------------------------------------------------------------------------------------- scaling
def scaling(template_mesh, template_lms, scans: Path, stems, quick):
    from bodymodel.core.landmarks import read_landmarks
    from bodymodel.core.mesh_io import Mesh, read_mesh
    from bodymodel.core.pipeline import RegistrationOptions, Template, register_scan
    from bodymodel.core.correspondence import RayScene

    # one native thread and CPU time (process_time): the work itself, unaffected by other load
    opts = RegistrationOptions(threads=1)
    scan_data = [(read_mesh(scans / f"{s}.ply"), read_landmarks(scans / f"{s}.landmarks.json")) for s in stems]
    reps = 1 if quick else 3
    res = {"template_vertices": [], "scan_triangles": []}

    def timed(template, mesh, lms, scene=None):
        """CPU seconds (best of reps) of one register_scan."""
        best = np.inf
        for _ in range(reps):
            t0 = time.process_time()
            register_scan(template, mesh, lms, opts, scene=scene)
            best = min(best, time.process_time() - t0)
        return best

    scenes = [RayScene(m.vertices, m.faces) for m, _ in scan_data]
    for target in (5000, 20000, 80000):
        V, F = meshgen.resize(template_mesh.vertices, template_mesh.faces, target)
        tpl = Template(mesh=Mesh(np.ascontiguousarray(V), np.ascontiguousarray(F, dtype=np.int32)),
                       landmarks=template_lms)
        full = [timed(tpl, m, l) for m, l in scan_data]
        no_scene = [timed(tpl, m, l, scene=sc) for (m, l), sc in zip(scan_data, scenes)]
        row = {"target": target, "vertices": int(V.shape[0]), "faces": int(F.shape[0]),
               "register_s": float(np.median(full)), "tps_and_correspond_s": float(np.median(no_scene))}
        res["template_vertices"].append(row)
        log(f"  template {V.shape[0]:>6} vertices: register {row['register_s'] * 1e3:7.1f} ms/scan "
            f"(scene prebuilt: {row['tps_and_correspond_s'] * 1e3:7.1f} ms)")
    rows = res["template_vertices"]
    res["template_fit_register"] = growth_fit([r["vertices"] for r in rows], [r["register_s"] for r in rows])
    res["template_fit_no_scene"] = growth_fit([r["vertices"] for r in rows], [r["tps_and_correspond_s"] for r in rows])

    # scan triangles: one scan at ~1/4, 1x and 4x its triangles; default template
    tpl = Template(mesh=template_mesh, landmarks=template_lms)
    m0, l0 = scan_data[0]
    sizes = [("quarter", meshgen.resize_faces(m0.vertices, m0.faces, m0.faces.shape[0] // 4)),
             ("original", (m0.vertices, m0.faces)),
             ("4x", meshgen.subdivide_midpoint(m0.vertices, m0.faces))]
    for name, (V, F) in sizes:
        mesh = Mesh(np.ascontiguousarray(V, dtype=np.float64), np.ascontiguousarray(F, dtype=np.int32))
        t = timed(tpl, mesh, l0)
        ts = np.inf
        for _ in range(reps):
            t0 = time.process_time()
            RayScene(mesh.vertices, mesh.faces)
            ts = min(ts, time.process_time() - t0)
        res["scan_triangles"].append({"size": name, "triangles": int(F.shape[0]), "register_s": t, "scene_s": ts})
        log(f"  scan {F.shape[0]:>7} triangles: register {t * 1e3:7.1f} ms (scene build {ts * 1e3:6.1f} ms)")
    rows = res["scan_triangles"]
    res["scan_fit_register"] = growth_fit([r["triangles"] for r in rows], [r["register_s"] for r in rows])
    res["scan_fit_scene"] = growth_fit([r["triangles"] for r in rows], [r["scene_s"] for r in rows])
    return res


# ------------------------------------------------------------------------------------ build-model
def synthetic_shapes(n, base_V, rng, n_modes=12):
    """n shapes: base + smooth random modes (low-frequency in space) + 0.2 mm noise."""
    k = base_V.shape[0]
    c = base_V - base_V.mean(0)
    scale = np.abs(c).max()
    basis = []
    for j in range(n_modes):
        w = rng.normal(size=(3, 3))
        f = rng.uniform(0.5, 2.0, 3)
        basis.append(np.sin(c @ w * (f / scale)) * 10.0)
    basis = np.stack(basis)  # (modes, k, 3)
    sd = np.linspace(3.0, 0.3, n_modes)
    B = rng.normal(size=(n, n_modes)) * sd
    X = base_V[None] + np.einsum("nm,mkd->nkd", B, basis) + rng.normal(scale=0.2, size=(n, k, 3))
    return X


def build_model_bench(pop: Path, template_id: str, work: Path, n_shapes: int):
    from bodymodel.core.mesh_io import write_mesh
    from bodymodel.core.pca import fit_pca
    rng = np.random.default_rng(7)
    base = np.load(pop / "truth" / f"{template_id}.npy").astype(np.float64)
    faces = np.load(pop / "truth" / "faces.npy").astype(np.int32)
    X = synthetic_shapes(n_shapes, base, rng)
    res = {"shapes": n_shapes, "vertices": int(base.shape[0])}
    for align in ("none", "rigid"):
        t0, c0 = time.perf_counter(), time.process_time()
        fit_pca(X, 20, align=align)
        res[f"fit_pca_{align}_s"] = time.perf_counter() - t0
        res[f"fit_pca_{align}_cpu_s"] = time.process_time() - c0
    folder = RegistrationFolder.at(work / "synthetic")
    folder.registered_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    write_mesh(folder.template_mesh, base, faces)
    for i in range(n_shapes):
        write_mesh(folder.shape(f"s{i:04d}"), X[i], faces)
    res["write_inputs_s"] = time.perf_counter() - t0
    wall, _ = run_timed(cli("build-model", "--registered", folder.root, "--out", work / "synthetic_model.npz",
                            "--components", 20, "--align", "rigid"), label="build-model")
    res["cli_build_model_s"] = wall
    res["cli_build_model_cpu_s"] = LAST_CPU["s"]
    shutil.rmtree(folder, ignore_errors=True)
    return res


# ------------------------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(prog="bodymodel bench", description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="a small subset (a few scans, fewer shapes)")
    ap.add_argument("--out", default="bench-output", help="output folder (bench.json)")
    ap.add_argument("--population", default=None,
                    help="population folder (default ../shared/bodies/population beside the repository)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--blender", default=os.environ.get("BLENDER", "blender"))
    ap.add_argument("--reference-scans", type=int, default=0,
                    help="scans the Blender reference registers (default: all; --quick: 3)")
    ap.add_argument("--skip", default="", help="comma-separated sections to skip: accuracy,speed,scaling,model,peer")
    ap.add_argument("--keep", action="store_true", help="keep the registered outputs under OUT/work")
    ap.add_argument("--floor-worker", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.floor_worker:
        floor_worker(args.floor_worker)
        return 0

    skip = set(filter(None, args.skip.split(",")))
    if os.environ.get("BODYMODEL_SHARED_BODIES"):
        shared = Path(os.environ["BODYMODEL_SHARED_BODIES"])
    else:  # ../shared beside the clone, or one level up (developer worktrees)
        cands = [REPO.parent / "shared" / "bodies", REPO.parent.parent / "shared" / "bodies"]
        shared = next((c for c in cands if c.is_dir()), cands[0])
    pop = Path(args.population) if args.population else shared / "population"
    if not (pop / "scans").is_dir() or not (pop / "truth").is_dir():
        print(f"bodymodel bench: the population is not at {pop} (pass --population DIR)", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = out / "work"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    t_start = time.perf_counter()

    scans = pop / "scans"
    all_stems = sorted(p.stem for p in scans.glob("*.ply"))
    stems = all_stems[:6] if args.quick else all_stems
    template_id = all_stems[0]
    scan_dir = subset_dir(scans, stems, work / "scans") if args.quick else scans
    scan_paths = [scans / f"{s}.ply" for s in stems]
    tpl_mesh_path, tpl_lm_path = scans / f"{template_id}.ply", scans / f"{template_id}.landmarks.json"

    result = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "platform": platform.platform(),
                          "loadavg_start": list(os.getloadavg())},
              "quick": bool(args.quick), "population": str(pop), "template": template_id,
              "scans": len(stems), "jobs": args.jobs}

    # --- floor first (it also warms the page cache for everything after it)
    if "speed" not in skip:
        log(f"floor: read + Embree BVH of {len(stems)} scans ...")
        floor_serial_wall, floor_per = measure_floor(scan_paths, 1)
        floor_cpu = LAST_CPU["s"]
        floor_wall = min(measure_floor(scan_paths, args.jobs)[0] for _ in range(2))
        result["floor"] = {"serial_wall_s": floor_serial_wall, f"jobs{args.jobs}_wall_s": floor_wall,
                           "cpu_s": floor_cpu,
                           "per_scan_mean_s": float(np.mean(list(floor_per.values())))}

    # --- our register, each configuration (wall time of the CLI subprocess)
    runs = {}
    if not ({"accuracy", "speed"} <= skip):
        for mode, kernel in CONFIGS:
            name = f"{mode}_{kernel}"
            d = work / name
            # the two timed configurations run twice (the faster run counts; the machine is shared)
            reps = 2 if name in TIMED else 1
            walls, cpus = [], []
            for _ in range(reps):
                log(f"register {name} --jobs {args.jobs} on {len(stems)} scans ...")
                wall, _ = run_timed(cli("register", "--template", tpl_mesh_path, "--template-landmarks", tpl_lm_path,
                                        "--scans", scan_dir, "--out", d, "--mode", mode, "--kernel", kernel,
                                        "--jobs", args.jobs), label=f"register {name}")
                walls.append(wall)
                cpus.append(LAST_CPU["s"])
            runs[name] = {"dir": d, "wall_s": min(walls), "walls_s": walls, "cpu_s": min(cpus),
                          "stage_mean_s": reports_of(d, stems)[1]}
        result["register_wall_s"] = {k: v["wall_s"] for k, v in runs.items()}
        result["register_walls_s"] = {k: v["walls_s"] for k, v in runs.items()}
        result["register_cpu_s"] = {k: v["cpu_s"] for k, v in runs.items()}
        result["register_stage_mean_s"] = {k: v["stage_mean_s"] for k, v in runs.items()}

    # --- accuracy
    if "accuracy" not in skip:
        from bodymodel.core.mesh_io import read_mesh
        tpl_used = read_mesh(RegistrationFolder.at(runs["robust_r2logr2"]["dir"]).template_mesh).vertices
        log("accuracy: carrying the template to the template subject's truth ...")
        truth = Truth(pop, template_id, tpl_used)
        acc = {"template_vertices": int(tpl_used.shape[0]), "carry_s": truth.carry_s,
               "template_to_truth_distance": truth.ev.summary(truth.carry_dist),
               "region_vertices": {n: int((truth.labels == i).sum()) for i, n in enumerate(truth.ev.REGION_NAMES)},
               "configs": {}}
        errs = {}
        for name, r in runs.items():
            a, E = accuracy_of(r["dir"], stems, truth)
            a["fractions"], _ = reports_of(r["dir"], stems)
            acc["configs"][name] = a
            errs[name] = E
        # does the error grow with the stature difference to the template subject?
        csv_path = pop / "subjects.csv"
        if csv_path.is_file():
            import csv
            with open(csv_path, newline="") as fh:
                rows = {r["id"]: r for r in csv.DictReader(fh)}
            if template_id in rows and all(s in rows for s in stems):
                h0 = float(rows[template_id]["height_mm"])
                dh = np.array([abs(float(rows[s]["height_mm"]) - h0) for s in stems])
                for name, c in acc["configs"].items():
                    e = np.array([c["per_scan_mean"][s] for s in stems])
                    slope = float(np.polyfit(dh, e, 1)[0]) if len(stems) > 2 else float("nan")
                    c["stature_difference"] = {"corr": float(np.corrcoef(dh, e)[0, 1]) if len(stems) > 2 else float("nan"),
                                               "mm_per_100mm": 100 * slope}
        result["accuracy"] = acc

    # --- speed against the Blender reference
    if "speed" not in skip:
        n_ref = args.reference_scans or (3 if args.quick else len(stems))
        ref_stems = stems[:n_ref]
        ref_out = work / "reference"
        log(f"reference (headless Blender, pure Python) on {n_ref} scans ...")
        ref_cmd = [args.blender, "-b", "--factory-startup", "--python-exit-code", "1", "--python",
                   str(HERE / "reference_paper_blender.py"), "--", "--template", str(tpl_mesh_path),
                   "--template-landmarks", str(tpl_lm_path), "--scans", str(scans), "--out", str(ref_out),
                   "--names", ",".join(ref_stems)]
        ref_wall, _ = run_timed(ref_cmd, label="Blender reference")
        ref_cpu = LAST_CPU["s"]
        ref_t = json.loads((ref_out / "reference_timings.json").read_text())
        per_scan_ref = float(np.mean([v["total"] for v in ref_t["scans"].values()]))
        ref_startup = ref_wall - sum(v["total"] for v in ref_t["scans"].values())
        ref_40 = ref_wall if n_ref == len(stems) else ref_startup + per_scan_ref * len(stems)
        speed = {"reference_scans_run": n_ref, "reference_wall_s": ref_wall,
                 "reference_per_scan_s": per_scan_ref,
                 "reference_stage_mean_s": {k: float(np.mean([v[k] for v in ref_t["scans"].values()]))
                                            for k in ("read", "tps", "normals", "bvh", "rays", "write")},
                 "reference_all_scans_s": ref_40,
                 "reference_cpu_s": ref_cpu,
                 "reference_all_scans_cpu_s": ref_cpu * len(stems) / n_ref,
                 "reference_scaled": n_ref != len(stems)}
        speed["ratio_reference_over_floor"] = ref_40 / result["floor"][f"jobs{args.jobs}_wall_s"]
        speed["cpu_ratio_reference_over_floor"] = speed["reference_all_scans_cpu_s"] / result["floor"]["cpu_s"]
        for name in TIMED:
            if name in runs:
                speed[f"ratio_reference_over_{name}"] = ref_40 / runs[name]["wall_s"]
                speed[f"cpu_ratio_reference_over_{name}"] = speed["reference_all_scans_cpu_s"] / runs[name]["cpu_s"]
                speed[f"cpu_ratio_{name}_over_floor"] = runs[name]["cpu_s"] / result["floor"]["cpu_s"]
                speed[f"ratio_{name}_over_floor"] = runs[name]["wall_s"] / result["floor"][f"jobs{args.jobs}_wall_s"]
        # agreement of the reference with our paper mode (same kernel)
        if "paper_r2logr2" in runs:
            from bodymodel.core.mesh_io import read_mesh
            diffs = []
            for s in ref_stems:
                a = read_mesh(RegistrationFolder.at(ref_out).shape(s)).vertices
                b = read_mesh(RegistrationFolder.at(runs["paper_r2logr2"]["dir"]).shape(s)).vertices
                diffs.append(np.linalg.norm(a - b, axis=1))
            d = np.concatenate(diffs)
            speed["reference_vs_paper_mm"] = {"mean": float(d.mean()), "median": float(np.median(d)),
                                              "p99": float(np.percentile(d, 99)), "max": float(d.max()),
                                              "frac_over_1mm": float((d > 1.0).mean())}
            if "accuracy" in result:
                ref_acc, _ = accuracy_of(ref_out, ref_stems, truth)
                speed["reference_accuracy"] = ref_acc["overall"]
        result["speed"] = speed

    # --- scaling
    if "scaling" not in skip:
        from bodymodel.core.landmarks import read_landmarks
        from bodymodel.core.mesh_io import read_mesh
        log("scaling: CPU time vs template vertices and scan triangles (in-process register_scan) ...")
        sc_stems = stems[1:3] if args.quick else stems[1:5]
        result["scaling"] = scaling(read_mesh(tpl_mesh_path), read_landmarks(tpl_lm_path), scans, sc_stems, args.quick)

    # --- build-model
    if "model" not in skip:
        n_shapes = 200 if args.quick else 1000
        log(f"build-model on {n_shapes} synthetic shapes ...")
        result["build_model"] = build_model_bench(pop, template_id, work, n_shapes)

    # --- the peer: trimesh's nricp_sumner / nricp_amberg beside our default on the same scans
    if "peer" not in skip:
        import bench_peer
        peer_args = ["--population", str(pop), "--out", str(out / "peer"), "--jobs", str(args.jobs)]
        if args.quick:
            peer_args += ["--n", "2", "--skip-amberg"]
        log("peer: bench_peer.py " + " ".join(peer_args))
        result["peer_exit"] = bench_peer.main(peer_args)
        result["peer_json"] = str(out / "peer" / "peer.json")

    result["bench_wall_s"] = time.perf_counter() - t_start
    result["machine"]["loadavg_end"] = list(os.getloadavg())
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)
    (out / "bench.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    print_tables(result)
    log(f"\nwritten {out / 'bench.json'} ({result['bench_wall_s']:.0f} s)")
    return 0


def print_tables(r):
    log("\n" + "=" * 96)
    log(f"bodymodel bench — {r['scans']} scans, template {r['template']}, --jobs {r['jobs']}, "
        f"{r['machine']['cpus']} CPUs{' (quick)' if r['quick'] else ''}; load average at start "
        f"{r['machine']['loadavg_start'][0]:.2f}, at end {r['machine']['loadavg_end'][0]:.2f} (other work on the "
        "machine slows every figure)")
    if "accuracy" in r:
        a = r["accuracy"]
        d = a["template_to_truth_distance"]
        log(f"\nA. dense-correspondence error (mm), {a['template_vertices']} template vertices x {r['scans']} scans; "
            f"template-to-truth distance mean {d['mean']:.2f}, p95 {d['p95']:.2f}")
        log(f"{'config':<16}{'mean':>7}{'median':>8}{'p95':>7}{'max':>8}   " +
            "".join(f"{n:>9}" for n in ("torso", "arms", "legs") + REGION_FOCUS) + "   (region means)  hit/fb/fill")
        for name, c in a["configs"].items():
            o = c["overall"]
            f = c.get("fractions", {})
            fr = "/".join(f"{f.get(k, 0):.2f}" for k in ("hit", "fallback", "filled"))
            log(f"{name:<16}{o['mean']:7.2f}{o['median']:8.2f}{o['p95']:7.2f}{o['max']:8.1f}   " +
                "".join(f"{c['regions'][n]['mean']:9.2f}" for n in ("torso", "arms", "legs") + REGION_FOCUS) +
                f"   {fr}")
        log("region p95 (mm):")
        for name, c in a["configs"].items():
            log(f"{name:<16}" + "".join(f"{n}={c['regions'][n]['p95']:.1f} " for n in
                                        ("torso", "arms", "legs") + REGION_FOCUS))
        log("mean error split (mm): along the truth normal / tangential (sliding along the surface):")
        for name, c in a["configs"].items():
            o = c["overall"]
            log(f"{name:<16}all {o['normal_part_mean']:.2f}/{o['tangential_part_mean']:.2f}  " + "".join(
                f"{n} {c['concentration'][n]['normal_part_mean']:.1f}/{c['concentration'][n]['tangential_part_mean']:.1f}  "
                for n in ("torso", "arms", "legs") + REGION_FOCUS))
        for name, c in a["configs"].items():
            if "stature_difference" in c:
                sd = c["stature_difference"]
                log(f"{name:<16}per-scan mean error vs |stature - template's|: r = {sd['corr']:+.2f}, "
                    f"{sd['mm_per_100mm']:.1f} mm more per 100 mm")
        log("share of the worst 5% errors / share of vertices:")
        for name, c in a["configs"].items():
            log(f"{name:<16}" + "".join(
                f"{n} {c['concentration'][n]['share_of_worst5pct']:.0%}/{c['concentration'][n]['share_of_vertices']:.0%}  "
                for n in ("torso", "arms", "legs") + REGION_FOCUS))
    if "speed" in r:
        s, fl = r["speed"], r["floor"]
        j = r["jobs"]
        log(f"\nB. speed on {r['scans']} scans (wall, s)")
        for name, w in r.get("register_wall_s", {}).items():
            st = r.get("register_stage_mean_s", {}).get(name, {})
            log(f"  ours register {name:<16} --jobs {j}: {w:8.2f}   (CPU {r.get('register_cpu_s', {}).get(name, 0):.1f} s; per scan, s: " +
                ", ".join(f"{k.removesuffix('_s')} {v:.3f}" for k, v in st.items()) + ")")
        log(f"  floor (read + Embree BVH), {j} processes:   {fl[f'jobs{j}_wall_s']:8.2f}   "
            f"(1 process {fl['serial_wall_s']:.2f}; {fl['per_scan_mean_s'] * 1e3:.0f} ms/scan)")
        log(f"  reference (Blender, pure Python):        {s['reference_all_scans_s']:8.2f}   "
            f"({s['reference_per_scan_s']:.2f} s/scan"
            f"{', measured on %d scans and scaled' % s['reference_scans_run'] if s['reference_scaled'] else ''}; "
            + ", ".join(f"{k} {v:.2f}" for k, v in s["reference_stage_mean_s"].items()) + ")")
        log(f"  the floor alone is {s['ratio_reference_over_floor']:.1f}x faster than the reference in wall time, "
            f"{s['cpu_ratio_reference_over_floor']:.1f}x in CPU seconds ({fl['cpu_s']:.1f} s): the most any registration could reach")
        for name in TIMED:
            if f"ratio_reference_over_{name}" in s:
                log(f"  {name}: {s[f'ratio_reference_over_{name}']:.1f}x faster than the reference (target >= 30x); "
                    f"{s[f'ratio_{name}_over_floor']:.2f}x the floor (target <= 2x); CPU seconds: reference "
                    f"{s['reference_all_scans_cpu_s']:.1f} / ours {r['register_cpu_s'][name]:.1f} = "
                    f"{s[f'cpu_ratio_reference_over_{name}']:.1f}x, {s[f'cpu_ratio_{name}_over_floor']:.2f}x the floor's")
        if "reference_vs_paper_mm" in s:
            d = s["reference_vs_paper_mm"]
            log(f"  reference vs our paper mode: mean {d['mean']:.4f} mm, median {d['median']:.4f}, p99 {d['p99']:.3f}, "
                f"max {d['max']:.2f}, {d['frac_over_1mm']:.2%} over 1 mm")
        if "reference_accuracy" in s:
            o = s["reference_accuracy"]
            log(f"  reference accuracy: mean {o['mean']:.2f} mm, median {o['median']:.2f}, p95 {o['p95']:.2f}")
    if "scaling" in r:
        sc = r["scaling"]
        log("\nC. scaling (in-process register_scan, robust, 1 native thread, CPU ms per scan)")
        for row in sc["template_vertices"]:
            log(f"  template {row['vertices']:>7} vertices: {row['register_s'] * 1e3:8.1f}  "
                f"(scene prebuilt {row['tps_and_correspond_s'] * 1e3:8.1f})")
        for key, what in (("template_fit_register", "end to end"), ("template_fit_no_scene", "scene prebuilt")):
            g = sc[key]
            log(f"  vs template vertices, {what}: exponent {g['exponent']:.2f} (between the two largest "
                f"{g['exponent_top']:.2f}); affine fit {g['fixed_s'] * 1e3:.1f} ms + {g['per_element_s'] * 1e9:.0f} ns/vertex "
                f"(worst residual {g['affine_max_rel_residual']:.0%})")
        for row in sc["scan_triangles"]:
            log(f"  scan {row['triangles']:>9} triangles: {row['register_s'] * 1e3:8.1f}  (BVH build {row['scene_s'] * 1e3:6.1f})")
        for key, what in (("scan_fit_register", "end to end"), ("scan_fit_scene", "BVH build")):
            g = sc[key]
            log(f"  vs scan triangles, {what}: exponent {g['exponent']:.2f} (between the two largest "
                f"{g['exponent_top']:.2f}); affine fit {g['fixed_s'] * 1e3:.1f} ms + {g['per_element_s'] * 1e9:.0f} ns/triangle "
                f"(worst residual {g['affine_max_rel_residual']:.0%})")
    if "build_model" in r:
        b = r["build_model"]
        log(f"\nD. build-model on {b['shapes']} synthetic shapes x {b['vertices']} vertices: CLI end to end "
            f"{b['cli_build_model_s']:.2f} s wall, {b['cli_build_model_cpu_s']:.2f} s CPU (target < 10 s); "
            f"fit_pca alone {b['fit_pca_none_s']:.2f} s wall / {b['fit_pca_none_cpu_s']:.2f} s CPU (align none), "
            f"{b['fit_pca_rigid_s']:.2f} / {b['fit_pca_rigid_cpu_s']:.2f} s (rigid)")


if __name__ == "__main__":
    sys.exit(main())
