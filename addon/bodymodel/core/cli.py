"""Command-line interface (bpy-free): `python -m bodymodel.core.cli COMMAND ...`.

The launcher `./bodymodel` builds the native module and calls this with Debian's CPython 3.11.
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
SAMPLES = REPO / "blend-samples" / "mannequins"


def _eprint(*args) -> None:
    print(*args, file=sys.stderr, flush=True)


def _registration_options(args):
    from .pipeline import RegistrationOptions
    return RegistrationOptions(kernel=args.kernel, mode=args.mode, smoothing=args.smoothing,
                               max_distance=args.max_distance,
                               max_normal_angle_deg=args.max_normal_angle).validate()


def _run_registration(template_path, template_landmarks, scans, out, options, jobs, quiet=False,
                      subdiv_level=0, cage_mu=1e-2):
    from .pipeline import load_template, register_directory

    template = load_template(template_path, template_landmarks, subdiv_level=subdiv_level,
                             cage_mu=cage_mu)
    t0 = time.perf_counter()

    def progress(done, total, outcome):
        if quiet:
            return
        if outcome.ok:
            f = outcome.stats["fractions"]
            print(f"[{done}/{total}] {Path(outcome.scan).name}: hit {f['hit']:.1%}, "
                  f"fallback {f['fallback']:.1%}, filled {f['filled']:.1%}, "
                  f"{outcome.timings.get('total_s', 0):.2f} s", flush=True)
        else:
            _eprint(f"[{done}/{total}] error: {outcome.error}")

    summary = register_directory(template, scans, out, options, jobs=jobs, progress=progress)
    elapsed = time.perf_counter() - t0
    n_ok, n_bad = len(summary.succeeded), len(summary.failed)
    if not quiet:
        print(f"registered {n_ok} of {n_ok + n_bad} scans into {Path(out) / 'registered'} "
              f"in {elapsed:.1f} s ({template.vertex_count} template vertices)")
    if n_bad:
        _eprint(f"{n_bad} scan(s) failed:")
        for o in summary.failed:
            _eprint(f"  - {o.error}")
    return summary


def cmd_register(args) -> int:
    summary = _run_registration(args.template, args.template_landmarks, args.scans, args.out,
                                _registration_options(args), args.jobs,
                                subdiv_level=args.template_subdiv, cage_mu=args.cage_mu)
    return 1 if summary.failed else 0


def cmd_build_model(args) -> int:
    from .pipeline import build_model

    t0 = time.perf_counter()
    model, _, stems = build_model(args.registered, args.out, components=args.components,
                                  align=args.align)
    print(f"model of {len(stems)} shapes, {model.components.shape[0]} components, "
          f"{model.mean.shape[0]} vertices -> {args.out} ({time.perf_counter() - t0:.1f} s)")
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
    from .pipeline import RegistrationOptions, build_model, find_scans
    from .render import render_mesh_grid

    samples = Path(args.samples)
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
    (out / "demo.json").write_text(json.dumps(figures, indent=1) + "\n")
    print(f"picture: {picture}")
    if not args.no_blender:
        blend, render = out / "body_model.blend", out / "body_model.png"
        print("building the rigged, shape-keyed BodyModel in headless Blender and rendering it "
              "(Cycles on the CPU)...", flush=True)
        if run_to_blend(["--model", str(out / "model.npz"), "--out", str(blend), "--pose",
                         "--render", str(render)]) != 0:
            _eprint("demo: the Blender step failed (see above); the model and picture are still written")
            return 1
        print(f"Blender scene: {blend}; render: {render}")
    print(f"demo finished in {time.perf_counter() - t0:.1f} s; outputs in {out}/")
    return 0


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
           "--python", str(REPO / "addon" / "to_blend.py"), "--", *to_blend_args]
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
    r.add_argument("--template-subdiv", type=int, choices=[0, 1, 2, 3], default=0, metavar="L",
                   help="the template is a polygon cage shown through Catmull-Clark subdivision at "
                        "level L (1-3, Blender's Subsurf rules): rays from the refined surface, "
                        "registered outputs are cages (0 = off)")
    r.add_argument("--cage-mu", type=float, default=1e-2,
                   help="with --template-subdiv: weight of the cage smoothness term pulling the fitted "
                        "cage towards the TPS-warped one (>= 0)")
    r.set_defaults(func=cmd_register)

    b = sub.add_parser("build-model", help="PCA of registered shapes into a model file (.npz)")
    b.add_argument("--registered", required=True, help="output folder of 'register'")
    b.add_argument("--out", required=True, help="model file to write (.npz)")
    b.add_argument("--components", type=int, default=20, help="number of principal components")
    b.add_argument("--align", choices=["none", "rigid", "similarity"], default="rigid",
                   help="Procrustes alignment before PCA (rigid keeps stature in the model)")
    b.set_defaults(func=cmd_build_model)

    d = sub.add_parser("demo", help="the main job on the bundled mannequin sample")
    d.add_argument("--samples", default=str(SAMPLES), help="sample population folder")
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
