"""Command-line interface (bpy-free): `python -m bodymodel.core.cli COMMAND ...`.

The launcher `./bodymodel` builds the native module and calls this with Debian's CPython 3.11.
It also names the files of the source tree the CLI uses (the package knows no repository layout):
$BODYMODEL_TO_BLEND (addon/to_blend.py, run in headless Blender) and $BODYMODEL_SAMPLES (the
bundled sample population of `demo`).
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

def _launcher_path(variable: str, what: str) -> Path:
    """A source-tree file the launcher names in $variable (one sentence if it is not set or gone)."""
    value = os.environ.get(variable)
    if not value:
        raise ValueError(f"{what} is not known to the CLI: run it through ./bodymodel, which sets "
                         f"${variable}, or set ${variable} yourself")
    path = Path(value)
    if not path.exists():
        raise ValueError(f"{what} {path} (from ${variable}) does not exist")
    return path


def _eprint(*args) -> None:
    print(*args, file=sys.stderr, flush=True)


def _registration_options(args):
    from .pipeline import RegistrationOptions
    return RegistrationOptions(kernel=args.kernel, mode=args.mode, smoothing=args.smoothing,
                               max_distance=args.max_distance,
                               max_normal_angle_deg=args.max_normal_angle,
                               refine=getattr(args, "refine", None) or "auto",
                               nicp_stiffness=tuple(getattr(args, "nicp_stiffness", None) or ()),
                               rounds=max(1, int(getattr(args, "rounds", 1) or 1)),
                               prealign=_prealign_choice(args),
                               floor=getattr(args, "floor", None) or "auto").validate()


def _prealign_choice(args) -> str:
    """--prealign as given, else "auto" (RegistrationOptions decides: limbs in robust mode)."""
    return getattr(args, "prealign", None) or "auto"


def _stiffness_arg(text: str) -> tuple:
    from .refine import parse_stiffness
    try:
        return parse_stiffness(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _run_registration(template_path, template_landmarks, scans, out, options, jobs, quiet=False,
                      subdiv_level=0, cage_mu=1e-2, prepare=None, template_vertices=None, ignore_landmarks=()):
    from .pipeline import load_template, register_directory

    template = load_template(template_path, template_landmarks, subdiv_level=subdiv_level,
                             cage_mu=cage_mu, prepare=prepare, target_vertices=template_vertices,
                             ignore_landmarks=ignore_landmarks, mode=options.mode)
    rep = template.preparation
    if rep and "input_vertices" not in rep and rep.get("faces_turned_outward") and not quiet:
        print(f"template used as it is, {rep['faces_turned_outward']} of its faces turned to face outward", flush=True)
    if rep and rep.get("not_prepared") and not quiet:
        print(f"template used as it is, not prepared: {rep['not_prepared']}", flush=True)
    elif rep and "input_vertices" in rep and not quiet:
        merged = rep.get("coincident_vertices_merged", 0)
        turned = rep.get("faces_turned_outward", 0)
        print(f"template prepared: {rep['input_vertices']} -> {rep['vertices']} vertices, "
              + (f"{merged} repeated vertices welded, " if merged else "")
              + (f"{turned} faces turned to face outward, " if turned else "")
              + f"{rep.get('holes_filled', 0)} holes closed, landmarks re-snapped "
              f"(max {rep['landmark_snap_max']:.2f}); --no-prepare-template uses it as it is", flush=True)
    t0 = time.perf_counter()

    def progress(done, total, outcome):
        if quiet:
            return
        if outcome.ok:
            f = outcome.stats["fractions"]
            pre = outcome.stats.get("prealign") or {}
            note = "" if pre.get("applied", True) else f" (limbs not pre-aligned: {pre.get('reason')})"
            turned = outcome.stats.get("orientation")
            if turned:
                note += f" ({turned['faces_turned']} of its {turned['faces']} faces turned to face outward)"
            floors = outcome.stats.get("floor")
            if floors:
                note += (f" ({len(floors)} floor/wall plane(s) taken out: "
                         f"{sum(f['removed_faces'] for f in floors)} faces, "
                         f"{sum(f['removed_area'] for f in floors):.4g} square units)")
            print(f"[{done}/{total}] {Path(outcome.scan).name}: hit {f['hit']:.1%}, "
                  f"fallback {f['fallback']:.1%}, filled {f['filled']:.1%}, "
                  f"{outcome.timings.get('total_s', 0):.2f} s{note}", flush=True)
        elif outcome.qa_failed:
            _eprint(f"[{done}/{total}] failed QA: {outcome.error}")
        else:
            _eprint(f"[{done}/{total}] error: {outcome.error}")

    summary = register_directory(template, scans, out, options, jobs=jobs, progress=progress)
    elapsed = time.perf_counter() - t0
    n_ok, n_bad = len(summary.succeeded), len(summary.failed)
    if not quiet:
        print(f"registered {n_ok} of {n_ok + n_bad} scans into {summary.folder.registered_dir} "
              f"in {elapsed:.1f} s ({template.vertex_count} template vertices)")
    if n_bad:
        _eprint(f"{n_bad} scan(s) failed:")
        for o in summary.failed:
            _eprint(f"  - {o.error}")
    return summary


def cmd_register(args) -> int:
    rounds = getattr(args, "rounds", 1)
    if rounds < 1:
        _eprint(f"error: --rounds must be at least 1, got {rounds}")
        return 2
    if rounds > 1 and getattr(args, "template_subdiv", 0):
        _eprint("error: model-prior rounds (--rounds > 1) work on triangle templates, not a --template-subdiv cage")
        return 2
    if rounds > 1 and getattr(args, "refine", None) == "none":
        _eprint("error: model-prior rounds (--rounds > 1) refine every scan again; they cannot go with --refine none")
        return 2
    summary = _run_registration(args.template, args.template_landmarks, args.scans, args.out,
                                _registration_options(args), args.jobs,
                                subdiv_level=args.template_subdiv, cage_mu=args.cage_mu,
                                prepare=getattr(args, "prepare_template", None),
                                template_vertices=getattr(args, "template_vertices", None),
                                ignore_landmarks=getattr(args, "ignore_landmarks", None) or ())
    failed = bool(summary.failed)
    if rounds > 1:
        failed = _run_prior_rounds(args.out, rounds, args.prior_components, args.jobs,
                                   getattr(args, "prior_stiffness", None),
                                   refine=getattr(args, "refine", None) or "smooth",
                                   template=summary.template,
                                   remove_floor=getattr(args, "floor", None) != "keep") or failed
    return 1 if failed else 0


def _run_prior_rounds(out, rounds, components, jobs, stiffness=None, refine="smooth", template=None,
                      remove_floor=True) -> bool:
    """Model-prior rounds 2..rounds over a register output (core/prior_rounds.py, in memory, the files
    written once at the end); True if a scan failed."""
    from .prior_rounds import PriorOptions, prior_rounds
    from .refine import PRIOR_STIFFNESS

    clock = {"t0": time.perf_counter()}

    def progress(r, done, total, outcome):
        if not outcome.ok:
            _eprint(f"[round {r} {done}/{total}] error: {outcome.error}")
        if done == total:
            print(f"round {r}: {total} scans refitted with the model prior ({components} components, "
                  f"leave-one-out) in {time.perf_counter() - clock['t0']:.1f} s", flush=True)
            clock["t0"] = time.perf_counter()

    opts = PriorOptions(components=components, refine=refine, stiffness=stiffness or PRIOR_STIFFNESS,
                        remove_floor=remove_floor)
    outcomes = prior_rounds(out, range(2, rounds + 1), opts, jobs=jobs, progress=progress, template=template)
    failed = False
    for r, done in outcomes.items():
        bad = [o for o in done if not o.ok]
        failed = failed or bool(bad)
        if bad:
            print(f"round {r}: {len(bad)} of {len(done)} scans kept their previous registration", flush=True)
    return failed


def cmd_evaluate(args) -> int:
    from .evaluation_report import evaluate_model
    from .model_quality import format_shape_key_artifacts

    rep = evaluate_model(args.model, args.registered, args.truth, args.out, max_components=args.components,
                         template_truth=args.template_truth)
    if "generalization_mm" in rep:
        g = rep["generalization_mm"]
        print(f"{rep['n_shapes']} shapes: compactness " + " ".join(f"{x:.3f}" for x in rep["compactness"][:5])
              + " ...; generalization (mm) " + " ".join(f"{x:.2f}" for x in g[:10])
              + f"; PC1-stature r = {rep['pc_stature_correlation'][0]:+.3f}")
    if "correspondence" in rep:
        a = rep["correspondence"]["all"]
        print(f"correspondence vs truth: mean {a['mean']:.2f}  median {a['median']:.2f}  p95 {a['p95']:.2f}  "
              f"max {a['max']:.1f} mm")
    print("\n".join(format_shape_key_artifacts(rep["shape_key_artifacts"])))
    if "measurements" in rep:
        from .evaluation_report import format_measurement_table
        print("\n".join(format_measurement_table(rep["measurements"])))
    elif "measurements_unavailable" in rep:
        print(f"measurements: not taken ({rep['measurements_unavailable']})")
    if "pictures_unavailable" in rep:
        print(f"pictures: not drawn ({rep['pictures_unavailable']})")
    print(f"figures in {rep['out_dir']}/evaluation.json")
    return 0


def cmd_fit(args) -> int:
    from .person_fit import fit_landmarks_only, fit_measurements, fit_scan
    from .landmarks import find_landmark_file, read_landmarks
    from .mesh_io import read_mesh, write_json, write_mesh
    from .model_file import load_model

    model = load_model(args.model)
    lm_path = args.landmarks
    if args.scan is not None and lm_path is None:
        lm_path = find_landmark_file(Path(args.scan))
        if lm_path is None:
            raise ValueError(f"scan {args.scan}: no landmark file beside it; pass --landmarks")
    if args.scan is not None:
        res = fit_scan(model, read_mesh(args.scan), read_landmarks(lm_path), n_components=args.components,
                       refine=args.refine, articulation=args.articulation)
        kind = "scan"
    elif lm_path is not None:
        res = fit_landmarks_only(model, read_landmarks(lm_path), n_components=args.components,
                                 articulation=args.articulation)
        kind = "landmarks"
    elif args.stature is not None or args.measurements is not None:
        asked = _asked_measurements(args)
        res = fit_measurements(model, asked)
        kind = "stature" if list(asked) == ["stature"] else "measurements"
        _print_measurement_fit(res.residual)
    else:
        raise ValueError("give --scan (with landmarks), --landmarks, --measurements or --stature")
    out = Path(args.out)
    vertices = res.refined if res.refined is not None else res.fit.vertices
    write_mesh(out, vertices, model.faces)
    report = {"model": str(args.model), "from": kind, "b": [float(x) for x in res.fit.b],
              "rotation": res.fit.rotation.tolist(), "translation": res.fit.translation.tolist(),
              "residual": res.residual, "mesh": str(out), "refined": res.refined is not None}
    write_json(out.with_suffix(".json"), report)
    shown = "" if kind in ("stature", "measurements") else (   # the measurements were listed above
        f"; residual {json.dumps({k: (round(v, 2) if isinstance(v, float) else v) for k, v in res.residual.items()})}")
    print(f"fitted from {kind}: b[:5] = " + " ".join(f"{x:+.1f}" for x in res.fit.b[:5])
          + shown + f"; wrote {out} and {out.with_suffix('.json')}")
    return 0


def _asked_measurements(args) -> dict:
    """--measurements name=value,... with --stature MM as its shorthand (stature=MM)."""
    from .measurements import parse_measurements
    asked = parse_measurements(args.measurements) if args.measurements is not None else {}
    if args.stature is not None:
        if "stature" in asked:
            raise ValueError("the stature is given twice (--stature and in --measurements); give it once")
        asked = {"stature": float(args.stature), **asked}
    return asked


def _print_measurement_fit(res: dict) -> None:
    from .measurements import MEASUREMENTS, unit_of
    print(f"measurements (asked / measured on the fitted mesh; free ones: population conditional / "
          f"measured), {res['iterations']} correction step(s), Gaussian from the {res['source']}:")
    for n in MEASUREMENTS:
        if n not in res["measured"]:
            continue
        u, got = unit_of(n), res["measured"][n]
        nd = 1 if u == "kg" else 0
        if n in res["asked"]:
            print(f"  {n:17s} asked {res['asked'][n]:8.{nd}f} {u:2s}  measured {got:8.{nd}f}  "
                  f"({100 * res['relative_error'][n]:+.2f} %)" + ("  outside the population's range"
                                                                  if n in res["out_of_range"] else ""))
        else:
            print(f"  {n:17s} free  {res['conditional'].get(n, float('nan')):8.{nd}f} {u:2s}  measured {got:8.{nd}f}"
                  + ("  outside the population's range" if n in res["free_out_of_range"] else ""))
    if not res["converged"]:
        _eprint("the asked measurements were not all met within 0.2 %; they may not go together in this model")


def cmd_predict_landmarks(args) -> int:
    """Landmarks predicted on new scans from a model (core/predict_landmarks.py)."""
    from .landmarks import read_landmarks, write_predicted_landmarks
    from .mesh_io import read_mesh
    from .model_file import load_model
    from .pipeline import find_scans
    from .predict_landmarks import PredictOptions, PredictionError, default_model_path, predict_landmarks

    if (args.scan is None) == (args.scans is None):
        raise ValueError("give --scan FILE (with --out FILE.landmarks.json) or --scans DIR (with --out DIR)")
    if args.given is not None and args.scan is None:
        raise ValueError("--given goes with one --scan (its landmarks placed by hand)")
    model_path = Path(args.model) if args.model else default_model_path(log=print)
    model = load_model(model_path)
    if args.scan is not None:
        jobs = [(Path(args.scan), Path(args.out))]
    else:
        out_dir = Path(args.out)
        jobs = [(p, out_dir / f"{p.stem}.landmarks.json") for p in find_scans(args.scans)]
        out_dir.mkdir(parents=True, exist_ok=True)
    given = read_landmarks(args.given) if args.given else None
    options = PredictOptions(refine=not args.no_refine)
    failed = 0
    for i, (scan_path, out) in enumerate(jobs):
        if out.resolve() == (scan_path.parent / f"{scan_path.stem}.landmarks.json").resolve() and out.exists():
            _eprint(f"[{i + 1}/{len(jobs)}] error: {out} holds the scan's own landmarks; write the prediction elsewhere")
            failed += 1
            continue
        try:
            pred = predict_landmarks(model, read_mesh(scan_path), given=given, options=options,
                                     scan_label=str(scan_path))
        except PredictionError as exc:
            _eprint(f"[{i + 1}/{len(jobs)}] error: {exc}")
            failed += 1
            continue
        write_predicted_landmarks(out, pred.landmarks, pred.confidence, units=pred.units, given=pred.given,
                                  info={"model": str(model_path), "up_axis": pred.up_axis,
                                        "tilt_deg": round(pred.tilt_deg, 2), "alignment": pred.alignment,
                                        "fit_distance_mm": round(pred.fit_distance_mm, 2)})
        print(f"[{i + 1}/{len(jobs)}] {scan_path.name}: {pred.report()}; {pred.seconds['total_s']:.1f} s -> {out}",
              flush=True)
    if failed:
        _eprint(f"{failed} of {len(jobs)} scan(s) failed")
    return 1 if failed else 0


def cmd_build_model(args) -> int:
    from .model_building import build_model

    t0 = time.perf_counter()
    model, _, stems = build_model(args.registered, args.out, components=args.components,
                                  align=args.align, posture="registered" if args.keep_posture else "template")
    print(f"model of {len(stems)} shapes, {model.components.shape[0]} components, "
          f"{model.mean.shape[0]} vertices -> {args.out} ({time.perf_counter() - t0:.1f} s)")
    print(f"  posture: {model.metadata['posture_note']}")
    _print_explained(model.explained_ratio)
    return 0


def _print_explained(ratio, n=5) -> None:
    cumulative = np.cumsum(ratio)
    for j in range(min(n, len(ratio))):
        print(f"  PC{j + 1}: {ratio[j]:6.1%} of the variance (cumulative {cumulative[j]:6.1%})")


def read_statures(subjects_csv: Path) -> dict[str, float]:
    with open(subjects_csv, newline="") as fh:
        rows = list(csv.DictReader(fh))
    key = "stature_mm" if rows and "stature_mm" in rows[0] else "height_mm"
    return {row["id"]: float(row[key]) for row in rows}


def cmd_demo(args) -> int:
    """The main job on the bundled mannequins: register, build the model, report, picture."""
    from .model_file import load_model
    from .model_building import build_model
    from .pipeline import RegistrationOptions, find_scans
    from .render import render_mesh_grid

    samples = Path(args.samples) if args.samples else _launcher_path("BODYMODEL_SAMPLES", "the sample population")
    scans = find_scans(samples / "scans")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    template = scans[0]
    print(f"demo: {len(scans)} bundled mannequin scans from {samples}; template = {template.name}")
    summary = _run_registration(template, None, scans, out, RegistrationOptions(), args.jobs,
                                quiet=False)
    if summary.failed:
        return 1
    model, coeffs, stems = build_model(out, out / "model.npz", components=args.components, align="rigid")
    model = load_model(out / "model.npz")
    print(f"model: {len(stems)} shapes, {model.components.shape[0]} components -> {out / 'model.npz'}")
    _print_explained(model.explained_ratio)
    statures = read_statures(samples / "subjects.csv")
    s = np.array([statures[stem] for stem in stems])
    corr = float(np.corrcoef(coeffs[:, 0], s)[0, 1])
    print(f"  PC1 vs stature: correlation {corr:+.3f} (|r| = {abs(corr):.3f}; the sign of a "
          "component is arbitrary)")
    rows = []
    sigma = np.sqrt(model.variances)
    for j in range(min(3, model.components.shape[0])):
        cols = [(f"{k:+d}σ" if k else "mean", model.mean + k * sigma[j] * model.components[j])
                for k in (-3, 0, 3)]
        rows.append((f"PC{j + 1} ({model.explained_ratio[j]:.0%})", cols))
    picture = out / "pc1-3.png"
    render_mesh_grid(picture, rows, model.faces, title="bodymodel demo: mean ±3σ along PC1-PC3")
    figures = {"explained_ratio": model.explained_ratio[:5].tolist(), "pc1_stature_corr": corr,
               "scans": stems, "seconds": time.perf_counter() - t0}
    figures["measurements"] = demo_measurements(model, out / "by_measurements.png")
    from .mesh_io import write_json
    write_json(out / "demo.json", figures)
    print(f"picture: {picture}")
    if not args.no_blender:
        blend, render = out / "body_model.blend", out / "body_model.png"
        joints_png, glb = out / "body_model_joints.png", out / "body_model.glb"
        print("building the rigged, shape-keyed BodyModel in headless Blender and rendering it "
              "(Cycles on the CPU)...", flush=True)
        if run_to_blend(["--model", str(out / "model.npz"), "--out", str(blend), "--pose",
                         "--render", str(render), "--render-joints", str(joints_png),
                         "--gltf", str(glb)]) != 0:
            _eprint("demo: the Blender step failed (see above); the model and picture are still written")
            return 1
        print(f"Blender scene: {blend}; render: {render}; joints following the shape "
              f"(PC1 -3/0/+3, one pose): {joints_png}; glTF: {glb} (+ {glb.with_suffix('.joints.json').name})")
    print(f"demo finished in {time.perf_counter() - t0:.1f} s; outputs in {out}/")
    return 0


DEMO_BODIES = ({"stature": 1600.0, "waist": 650.0}, {"stature": 1750.0, "waist": 800.0},
               {"stature": 1900.0, "waist": 1000.0})


def demo_measurements(model, picture) -> dict:
    """The demo model's measurements (its mean, the population's range) and three bodies made by
    measurement (DEMO_BODIES, fit_measurements), drawn side by side into `picture`."""
    from .person_fit import fit_measurements
    from .measurements import MEASUREMENTS, ModelBodyMeasurer, format_measurements, measurement_model
    from .render import render_mesh_grid

    mm = measurement_model(model)
    mean = ModelBodyMeasurer(model)(np.zeros(model.n_components))
    print(f"  measurements of the mean body: {format_measurements(mean)} (weight at {mm.density:g} kg/m³)")
    print("  the population's range: " + ", ".join(
        f"{n} {lo:.{1 if n == 'weight' else 0}f}-{hi:.{1 if n == 'weight' else 0}f}"
        for n, lo, hi in zip(mm.names, mm.low, mm.high)))
    panels, bodies = [], []
    for asked in DEMO_BODIES:
        res = fit_measurements(model, asked, mmodel=mm)
        got = res.residual["measured"]
        print("  by measurement " + ", ".join(f"{n}={v:g}" for n, v in asked.items()) + ": "
              + format_measurements(got))
        panels.append((", ".join(f"{n} {v:g}" for n, v in asked.items()), res.fit.vertices))
        bodies.append({"asked": asked, "measured": got})
    render_mesh_grid(picture, [("asked (mm)", panels)], model.faces, panel_px=(400, 230),
                     title="bodies made by measurement (the rest from the population)")
    print(f"  picture: {picture}")
    return {"mean": mean, "range": {n: [float(lo), float(hi)] for n, lo, hi in zip(mm.names, mm.low, mm.high)},
            "density_kg_m3": mm.density, "bodies": bodies, "order": list(MEASUREMENTS)}


def run_to_blend(to_blend_args: list[str]) -> int:
    """Runs addon/to_blend.py in headless Blender (the CLI itself never imports bpy)."""
    import os
    import shutil
    import subprocess

    blender = os.environ.get("BLENDER") or shutil.which("blender")
    if not blender:
        _eprint("Blender was not found (install Debian's 'blender' or set $BLENDER)")
        return 1
    cmd = [blender, "-b", "--factory-startup", "--python-exit-code", "1",
           "--python", str(_launcher_path("BODYMODEL_TO_BLEND", "the Blender script to_blend.py")), "--",
           *to_blend_args]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        _eprint(proc.stdout[-3000:] + proc.stderr[-3000:])
    return proc.returncode


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bodymodel", description=(
        "Person-adaptive statistical body model from 3D scans (Tarumi et al.): TPS registration "
        "from landmarks, dense correspondence by normal rays, PCA."))
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("register", help="register a template onto every scan of a folder")
    r.add_argument("--template", required=True, help="template mesh (.ply/.obj/.stl)")
    r.add_argument("--template-landmarks", default=None,
                   help="template landmarks (.landmarks.json or .pp); default: beside the mesh")
    r.add_argument("--scans", required=True, help="folder of scans, each with <stem>.landmarks.json")
    r.add_argument("--out", required=True, help="output folder (registered/ and template.ply)")
    r.add_argument("--kernel", choices=["r2logr2", "r"], default="r2logr2",
                   help="TPS kernel: r2logr2 (the paper's) or r (3D biharmonic)")
    r.add_argument("--mode", choices=["paper", "robust"], default="robust",
                   help="paper: plain normal rays; robust: bounded, normal-checked, fallback and fill")
    r.add_argument("--smoothing", type=float, default=0.0, help="TPS smoothing lambda (>= 0)")
    r.add_argument("--max-distance", type=float, default=0.0,
                   help="robust mode: largest accepted hit distance in scan units (0 = automatic)")
    r.add_argument("--max-normal-angle", type=float, default=60.0,
                   help="robust mode: largest angle between template and scan normals, degrees")
    r.add_argument("--jobs", type=int, default=1, help="scans registered at once")
    r.add_argument("--refine", choices=["smooth", "nicp", "none"], default=None,
                   help="after the rays (robust mode): smooth = the smooth surface fit (default: "
                        "thin-plate regularised, matches both ways); nicp = optimal-step non-rigid ICP; "
                        "none = the rays' correspondence as the paper has it")
    r.add_argument("--prealign", choices=["none", "limbs"], default=None,
                   help="before the TPS: limbs = pose the template like each scan, limb by limb, from "
                        "the landmarks, the posture part of each swing (the few degrees shape gives are "
                        "left to the TPS; default in robust mode; none in paper mode and for a cage)")
    r.add_argument("--floor", choices=["remove", "keep"], default=None,
                   help="robust mode: remove (default) = a flat surface the person stands on or leans "
                        "against (floor, platform, wall: large, reaching far beyond the body, touching it) "
                        "is taken out of each scan before the matching; keep = the scan as it is")
    r.add_argument("--rounds", type=int, default=1,
                   help="registration rounds; rounds 2.. re-register every scan with a leave-one-out "
                        "PCA of the others as prior (needs --refine nicp)")
    r.add_argument("--prepare-template", action=argparse.BooleanOptionalAction, default=None,
                   help="prepare the template (default, except in --mode paper): keep its largest piece, close its holes (crown, "
                        "armpits, soles), decimate it to --template-vertices, re-snap its landmarks; "
                        "OUT/template.ply is the prepared template. --no-prepare-template uses it as it is")
    r.add_argument("--ignore-landmarks", type=lambda t: tuple(x.strip() for x in t.split(",") if x.strip()),
                   default=(), metavar="NAME,..",
                   help="leave these landmarks out of the registration (the template's set without them), "
                        "e.g. ones placed inconsistently; a limb landmark left out turns the limb "
                        "pre-alignment off (each scan's report says so)")
    r.add_argument("--template-vertices", type=int, default=None,
                   help="vertices of the prepared template (default 12500; a smaller template is kept)")
    r.add_argument("--prior-components", type=int, default=10,
                   help="components of the model prior in rounds 2..")
    r.add_argument("--nicp-stiffness", type=_stiffness_arg, default=None, metavar="A,B,..",
                   help="--refine nicp: stiffness per stage, stiff to soft (default 30,10,5,3,2; "
                        "30,10,5,2 with --rounds > 1, where the rounds make up for the stage left out)")
    r.add_argument("--prior-stiffness", type=_stiffness_arg, default=None, metavar="A,B,..",
                   help="rounds 2..: stiffness per stage of the bounded refinement (default 5,2; "
                        "10,5,3,2 with --nicp-stiffness 30,10,5,3,2 is ~0.3 mm more accurate and "
                        "~0.6 s per scan slower with 3 rounds)")
    r.add_argument("--template-subdiv", type=int, choices=[0, 1, 2, 3], default=0, metavar="L",
                   help="the template is a polygon cage shown through Catmull-Clark subdivision at "
                        "level L (1-3, Blender's Subsurf rules): rays from the refined surface, "
                        "registered outputs are cages (0 = off)")
    r.add_argument("--cage-mu", type=float, default=1e-2,
                   help="with --template-subdiv: weight of the cage smoothness term pulling the fitted "
                        "cage towards the TPS-warped one (>= 0)")
    r.set_defaults(func=cmd_register)

    ev = sub.add_parser("evaluate", help="model figures: compactness, generalization, specificity, "
                                          "PC-stature correlation; correspondence error against truth")
    ev.add_argument("--model", required=True, help="model file (.npz) of build-model")
    ev.add_argument("--registered", default=None, help="output folder of 'register' (the training shapes)")
    ev.add_argument("--truth", default=None, help="folder of <stem>.npy ground truth + faces.npy")
    ev.add_argument("--template-truth", default=None, help="stem of the template's subject (default: detected)")
    ev.add_argument("--components", type=int, default=15, help="curves up to this many components")
    ev.add_argument("--out", default=None, help="folder for evaluation.json and the PNGs (default: beside the model)")
    ev.set_defaults(func=cmd_evaluate)

    ft = sub.add_parser("fit", help="fit a model to a new person: scan + landmarks, landmarks alone, or stature")
    ft.add_argument("--model", required=True, help="model file (.npz)")
    ft.add_argument("--scan", default=None, help="scan mesh (with --landmarks, or its <stem>.landmarks.json)")
    ft.add_argument("--landmarks", default=None, help="landmark file (.landmarks.json or .pp)")
    ft.add_argument("--measurements", default=None, metavar="NAME=VALUE,..",
                    help="shape from measurements (mm, weight in kg): stature, weight, chest, waist, hip, "
                         "inseam, arm_length, shoulder_breadth, e.g. stature=1800,waist=900; the others "
                         "follow the population (core/measurements.py defines them)")
    ft.add_argument("--stature", type=float, default=None, help="stature (mm): the same as --measurements stature=MM")
    ft.add_argument("--components", type=int, default=None, help="use only the first N components")
    ft.add_argument("--refine", action="store_true", help="also a bounded non-rigid refinement onto the scan")
    ft.add_argument("--articulation", choices=["auto", "rigid", "limbs"], default="auto",
                    help="--scan or --landmarks: the pose is rigid, or includes the limbs' posture from the landmarks; "
                         "auto tries both and keeps the one nearer the scan")
    ft.add_argument("--out", default="fit.ply", help="fitted mesh to write (.ply/.obj/.stl); a .json beside it")
    ft.set_defaults(func=cmd_fit)

    pl = sub.add_parser("predict-landmarks", help="predict the model's landmarks on new scans (no clicks, "
                                                  "or a few given by hand)")
    pl.add_argument("--model", default=None, help="model file (.npz); default: the bundled mannequins' model "
                                                  "(built once into build/default-model/)")
    pl.add_argument("--scan", default=None, help="one scan mesh (.ply/.obj/.stl), in any placement, +Z or +Y up, mm or m")
    pl.add_argument("--scans", default=None, help="a folder of scans")
    pl.add_argument("--out", required=True, help="with --scan: the .landmarks.json to write; with --scans: a folder")
    pl.add_argument("--given", default=None, help="landmarks placed by hand on the scan (>= 3 of the model's), "
                                                  "used for the alignment and kept")
    pl.add_argument("--no-refine", action="store_true", help="read the landmarks off the model fit, "
                                                            "without the non-rigid refinement")
    pl.set_defaults(func=cmd_predict_landmarks)

    b = sub.add_parser("build-model", help="PCA of registered shapes into a model file (.npz)")
    b.add_argument("--registered", required=True, help="output folder of 'register'")
    b.add_argument("--out", required=True, help="model file to write (.npz)")
    b.add_argument("--components", type=int, default=20, help="number of principal components")
    b.add_argument("--align", choices=["none", "rigid", "similarity"], default="rigid",
                   help="Procrustes alignment before PCA (rigid keeps stature in the model)")
    b.add_argument("--keep-posture", action="store_true",
                   help="build from the shapes as registered, each with its scan's arm and leg posture "
                        "(default: the limbs turned back to the template's posture first, so that the "
                        "components hold body shape, not posture)")
    b.set_defaults(func=cmd_build_model)

    d = sub.add_parser("demo", help="the main job on the bundled mannequin sample")
    d.add_argument("--samples", default=None,
                   help="sample population folder (default: the bundled one, $BODYMODEL_SAMPLES)")
    d.add_argument("--out", default="demo-output", help="output folder")
    d.add_argument("--components", type=int, default=10)
    d.add_argument("--jobs", type=int, default=2)
    d.add_argument("--no-blender", action="store_true",
                   help="skip the Blender step (BodyModel .blend and its Cycles render)")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, OSError) as exc:  # bad input: one sentence, no traceback
        _eprint(f"bodymodel {args.command}: error: {exc}")
        return 2
    except (ImportError, RuntimeError) as exc:  # native module missing, or a native failure
        _eprint(f"bodymodel {args.command}: failed: {exc}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
