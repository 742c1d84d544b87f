"""The `evaluate` command's report (bpy-free): a model's figures (core/model_quality.py), the
body measurements of its registered shapes beside their scans' (core/measurements.py), and with
ground truth the dense-correspondence error per body region (core/correspondence_error.py);
written as OUT/evaluation.json with the curves and an error heatmap as PNG (the PNGs need matplotlib;
without it the figures are written all the same and the report says why the pictures are missing).

    report = evaluate_model("model.npz", registered="OUT", truth="truth/", out_dir="eval/")
"""
from __future__ import annotations

import numpy as np

from .model_quality import compactness, model_quality, shape_key_artifacts

__all__ = ["evaluate_model", "correspondence_against_truth", "measurements_of_registered",
           "format_measurement_table"]


# ----------------------------------------------------------------------------------------------
# the model's figures as JSON, curves and an error heatmap as PNG
# ----------------------------------------------------------------------------------------------
def pictures_unavailable() -> str | None:
    """Why this Python cannot draw the report's PNGs (None: it can)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        return f"matplotlib cannot be imported in this Python ({exc}); 'pip install matplotlib' draws them"
    return None


def _plot_curves(path, figures: dict) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .mesh_io import atomic_write

    fig = Figure(figsize=(12, 3.6), dpi=100)
    FigureCanvasAgg(fig)
    curves = [("compactness", "cumulative explained variance"), ("generalization_mm", "generalization (mm, LOO)"),
              ("specificity_mm", "specificity (mm)")]
    for i, (key, label) in enumerate(curves):
        ax = fig.add_subplot(1, 3, i + 1)
        y = figures.get(key) or []
        ax.plot(range(1, len(y) + 1), y, "o-", ms=3)
        ax.set_xlabel("number of components")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png")


def evaluate_model(model_path, registered=None, truth=None, out_dir=None, *, max_components: int = 15,
                   template_truth: str | None = None, specificity_samples: int = 200) -> dict:
    """Figures of a model (and of its registrations against truth when `truth` is given)."""
    from pathlib import Path

    from .mesh_io import write_json
    from .model_file import load_model

    model = load_model(model_path)
    report: dict = {"model": str(model_path), "n_components": int(model.components.shape[0]),
                    "compactness_model": [float(x) for x in compactness(model.explained_ratio)]}
    report["shape_key_artifacts"] = shape_key_artifacts(model.mean, model.components, model.variances, model.faces)
    out = Path(out_dir) if out_dir else Path(model_path).with_suffix("")
    out.mkdir(parents=True, exist_ok=True)
    no_pictures = pictures_unavailable()
    if no_pictures:
        report["pictures_unavailable"] = no_pictures
    if registered is not None:
        from .model_building import load_registered, posture_free_shapes

        stems, shapes, faces, info = load_registered(registered)
        # the model's figures from the shapes its PCA saw: in the template's posture when the model's were
        posture = "template" if model.metadata.get("posture") == "template" else "registered"
        model_shapes = posture_free_shapes(shapes, faces, info.get("template_vertices"),
                                           info.get("template_landmarks"), posture)[0]
        report.update(model_quality(model_shapes, max_components, specificity_samples))
        gen = report["generalization_mm"]
        if len(gen) >= 10:
            report["generalization_mm_at_10"] = gen[9]
        if not no_pictures:
            _plot_curves(out / "model_curves.png", report)
        try:
            report["measurements"] = measurements_of_registered(stems, shapes, faces, info, registered)
        except ValueError as exc:   # e.g. a template without the measurements' landmarks
            report["measurements_unavailable"] = str(exc)
        if truth is not None:
            report["correspondence"] = correspondence_against_truth(
                stems, shapes, faces, info, Path(truth), out, template_truth=template_truth,
                heatmap=not no_pictures)
    write_json(out / "evaluation.json", report)
    report["out_dir"] = str(out)
    return report


def correspondence_against_truth(stems, shapes, faces, info, truth_dir, out, *, template_truth=None,
                                 heatmap: bool = True) -> dict:
    """Dense-correspondence error of each registration against truth_dir/<stem>.npy (+ faces.npy);
    heatmap: also out/correspondence_error.png."""
    from . import correspondence_error as ev

    tfaces = np.load(truth_dir / "faces.npy")
    template_v = info.get("template_vertices")
    if template_v is None:
        raise ValueError("the registered folder has no template.ply; it is needed to carry the truth")
    have = [s for s in stems if (truth_dir / f"{s}.npy").is_file()]
    if not have:
        raise ValueError(f"{truth_dir} holds no <stem>.npy truth for any registered shape")
    if template_truth is None:  # the subject the template came from: its registration is the template
        d = [np.linalg.norm(shapes[stems.index(s)] - template_v, axis=1).mean() for s in have]
        template_truth = have[int(np.argmin(d))]
    t0 = np.load(truth_dir / f"{template_truth}.npy").astype(np.float64)
    face, bary = ev.carry_template_to_truth(template_v, t0, tfaces)[:2]
    lms = info.get("template_landmarks") or {}
    labels, region_note = None, None
    try:
        labels = ev.region_labels(template_v, lms) if lms else None
    except ValueError as exc:  # e.g. the template lacks a landmark the regions are defined by
        region_note = str(exc)
    errs, per_scan = [], {}
    for s in have:
        if s == template_truth:
            continue
        e = ev.correspondence_errors(shapes[stems.index(s)], np.load(truth_dir / f"{s}.npy").astype(np.float64),
                                     tfaces, face, bary)
        errs.append(e)
        per_scan[s] = float(np.nanmean(e))
    E = np.stack(errs)
    res = {"template_subject": template_truth, "n_scans": len(errs), "all": ev.summary(E), "per_scan_mean": per_scan}
    if labels is not None:
        res["regions"] = ev.per_region_summary(E, labels)
    elif region_note:
        res["regions_unavailable"] = region_note
    if heatmap:
        from .render import render_vertex_scalar
        heat = np.nanmean(E, axis=0)
        render_vertex_scalar(out / "correspondence_error.png", template_v, faces, heat,
                             title=f"mean correspondence error over {len(errs)} scans (mm)", vmin=0.0,
                             vmax=float(np.nanpercentile(heat, 99)), label="mm")
    return res


# ----------------------------------------------------------------------------------------------
# body measurements of the registered shapes beside the scans' own
# ----------------------------------------------------------------------------------------------
def _recorded_values(scans_dir) -> dict:
    """{stem: {measurement: value}} from a subjects.csv beside the scans folder (the population's
    record: stature_mm or height_mm; any column named like a measurement with _mm or _kg)."""
    import csv
    from pathlib import Path

    from .measurements import MEASUREMENTS
    if scans_dir is None:
        return {}
    for csv_path in (Path(scans_dir) / "subjects.csv", Path(scans_dir).parent / "subjects.csv"):
        if csv_path.is_file():
            break
    else:
        return {}
    out = {}
    with open(csv_path, newline="") as fh:
        for row in csv.DictReader(fh):
            rec = {}
            for name in MEASUREMENTS:
                for col in (f"{name}_mm", f"{name}_kg") + (("height_mm",) if name == "stature" else ()):
                    try:
                        rec[name] = float(row[col])
                        break
                    except (KeyError, TypeError, ValueError):
                        continue
            if rec and row.get("id"):
                out[row["id"]] = rec
    return out


def measurements_of_registered(stems, shapes, faces, info, registered_dir, *, measure_scans: bool = True) -> dict:
    """Measurements (core/measurements.py) of every registered shape, of its scan (the scan mesh
    with its own landmarks, as the per-scan report names them) and the recorded values of a
    subjects.csv beside the scans. Returns {"per_scan": {stem: {"registered", "scan",
    "scan_closed", "recorded"}}, "difference": {name: mean and max |registered - scan|}}."""
    from pathlib import Path

    from .landmarks import read_landmarks
    from .measurements import MEASUREMENTS, boundary_edge_count, measure_body
    from .mesh_io import read_mesh
    from .registration_folder import RegistrationFolder

    lms = info.get("template_landmarks") or {}
    tv = info.get("template_vertices")
    if not lms or tv is None:
        raise ValueError(f"{registered_dir}: measurements need the template's landmarks and template.ply "
                         "beside the registered shapes")
    names = list(lms)
    pts = np.array([lms[n] for n in names])
    idx = np.argmin(((np.asarray(tv)[None] - pts[:, None]) ** 2).sum(axis=2), axis=1)
    run = RegistrationFolder.containing(registered_dir)
    per_scan, scans_dir = {}, None
    for stem, shape in zip(stems, shapes):
        entry = {"registered": measure_body(shape, faces, dict(zip(names, shape[idx])))}
        rep = run.read_report(stem) or {}
        scan_path, lm_path = rep.get("scan"), rep.get("landmarks")
        if measure_scans and scan_path and lm_path and Path(scan_path).is_file() and Path(lm_path).is_file():
            scans_dir = Path(scan_path).parent
            scan = read_mesh(scan_path)
            try:
                entry["scan"] = measure_body(scan.vertices, scan.faces, read_landmarks(lm_path))
                entry["scan_closed"] = boundary_edge_count(scan.faces) == 0
            except ValueError as exc:
                entry["scan_error"] = str(exc)
        per_scan[stem] = entry
    recorded = _recorded_values(scans_dir)
    for stem, entry in per_scan.items():
        if stem in recorded:
            entry["recorded"] = recorded[stem]
    diff = {}
    for n in MEASUREMENTS:
        d = [abs(e["registered"][n] - e["scan"][n]) for e in per_scan.values()
             if "scan" in e and np.isfinite(e["registered"][n]) and np.isfinite(e["scan"][n])
             and (n != "weight" or e.get("scan_closed"))]
        if d:
            diff[n] = {"mean": float(np.mean(d)), "max": float(np.max(d)), "n": len(d)}
    return {"per_scan": per_scan, "difference_registered_vs_scan": diff}


def format_measurement_table(meas: dict) -> list[str]:
    """Printable rows: per scan, each measurement registered (scan) [recorded]."""
    from .measurements import DENSITY_KG_PER_M3, MEASUREMENTS, unit_of
    short = {"stature": "stature", "weight": "weight", "chest": "chest", "waist": "waist", "hip": "hip",
             "inseam": "inseam", "arm_length": "arm", "shoulder_breadth": "shoulder"}
    head = "  scan      " + " ".join(f"{short[n] + ' (' + unit_of(n) + ')':>22s}" for n in MEASUREMENTS)
    lines = ["measurements: registered (scan) [recorded]; weight at "
             f"{DENSITY_KG_PER_M3:g} kg/m³, "
             "the scan's only where it is closed", head]
    for stem, e in meas["per_scan"].items():
        cells = []
        for n in MEASUREMENTS:
            nd = 1 if unit_of(n) == "kg" else 0
            c = f"{e['registered'][n]:.{nd}f}"
            s = e.get("scan", {}).get(n)
            if s is not None and np.isfinite(s) and (n != "weight" or e.get("scan_closed")):
                c += f" ({s:.{nd}f})"
            r = e.get("recorded", {}).get(n)
            if r is not None:
                c += f" [{r:.{nd}f}]"
            cells.append(f"{c:>22s}")
        lines.append(f"  {stem:9s} " + " ".join(cells))
    d = meas.get("difference_registered_vs_scan") or {}
    if d:
        lines.append("  |registered - scan|: " + ", ".join(
            f"{n} mean {v['mean']:.1f} max {v['max']:.1f} {unit_of(n)}" for n, v in d.items()))
    return lines
