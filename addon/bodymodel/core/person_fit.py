"""Fit a model to a new person: from a scan (+ landmarks), from landmarks alone, or from stature.

    model = load_model("model.npz")
    res = fit_scan(model, scan_mesh, scan_landmarks)          # b, pose, fitted mesh, residual
    res = fit_landmarks_only(model, scan_landmarks)
    res = fit_measurements(model, {"stature": 1800.0, "waist": 900.0})
    res = fit_stature(model, 1750.0)

fit_scan: landmark fit (shape_fit.fit_landmarks) for the pose and a first b, then model ICP: the
closest compatible scan point of every model vertex (normal within 45 deg, within a distance bound
that shrinks from 40 to 10 mm) and a weighted dense fit of b and pose (shape_fit.fit_shape), repeated.
Optionally a bounded non-rigid ICP from the model fit ("refined", the person's own detail).
fit_measurements: the body with given measurements (stature, waist, weight, ...: core/measurements.py),
from the population's conditional Gaussian, corrected on the mesh until the asked values are met;
fit_stature is fit_measurements with the stature alone.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .correspondence import RayScene
from .shape_fit import ModelFit, fit_landmarks, fit_shape
from .tps import vertex_normals

__all__ = ["FitResult", "fit_scan", "fit_landmarks_only", "fit_stature", "fit_measurements", "model_anchors"]


@dataclass
class FitResult:
    fit: ModelFit                 # b, rotation, translation, vertices (model fit, scan frame)
    refined: np.ndarray | None    # (k,3) after the bounded non-rigid refinement, or None
    residual: dict                # distances of the fitted surface to the scan (mm): mean, median, p95


def model_anchors(model, names):
    """Barycentric anchors of the model's landmarks (on its mean) for the given names."""
    from .refine import LandmarkAnchors

    if not model.landmark_names:
        raise ValueError("the model has no landmarks; fit it with a scan or rebuild it from a register output")
    idx = [model.landmark_names.index(n) for n in names]
    lv = model.extras.get("landmark_vertices") if model.extras else None
    if lv is not None and len(lv) == len(model.landmark_names):
        # the template's vertex nearest each landmark (build-model stores it): exact on every shape
        # of the topology, whereas the template landmarks themselves lie on the template, not the mean
        faces = np.asarray(model.faces)
        face_of = np.full(len(model.mean), -1, np.int64)
        corner_of = np.zeros(len(model.mean), np.int64)
        for c in range(3):
            free = face_of[faces[:, c]] < 0
            face_of[faces[free, c]] = np.flatnonzero(free)
            corner_of[faces[free, c]] = c
        verts = np.asarray(lv, np.int64)[idx]
        if np.all(face_of[verts] >= 0):
            bary = np.zeros((len(verts), 3))
            bary[np.arange(len(verts)), corner_of[verts]] = 1.0
            return LandmarkAnchors(face_of[verts], bary, tuple(names))
    return LandmarkAnchors.on_mesh(model.mean, model.faces, model.template_landmarks[idx], names)


ARTICULATIONS = ("auto", "rigid", "limbs")


def _common(model, landmarks: dict):
    names = [n for n in model.landmark_names if n in landmarks]
    if len(names) < 5:
        raise ValueError(f"only {len(names)} of the model's landmarks are given; at least 5 are needed "
                         f"(the model has {', '.join(model.landmark_names)})")
    return names, np.array([landmarks[n] for n in names], dtype=np.float64)


def fit_landmarks_only(model, landmarks: dict, *, n_components=None, regularization: float = 1.0,
                       articulation: str = "auto") -> FitResult:
    """b and pose from landmarks alone. articulation as in fit_scan: "rigid" = a rigid pose;
    "limbs" = the model's rig posed like the landmarks' limbs and the shape fitted to the landmarks
    unposed (a model built in the template's posture, model_building.posture_free_shapes, has no
    posture in its components: a person with the arms lowered is met by the rig, not by the shape);
    "auto" = both, keeping the one nearer the landmarks. residual["articulation"] says which."""
    if articulation not in ARTICULATIONS:
        raise ValueError(f"unknown articulation {articulation!r}; use one of {', '.join(ARTICULATIONS)}")
    names, targets = _common(model, landmarks)
    anchors = model_anchors(model, names)
    candidates = {}
    limbs = _limb_pose(model, landmarks) if articulation != "rigid" else None
    if articulation != "limbs" or limbs is None:
        candidates["rigid"] = fit_landmarks(model.mean, model.components, model.variances, anchors.face,
                                            anchors.bary, model.faces, targets, n_components=n_components,
                                            regularization=regularization)
    if limbs is not None:
        rig, pose = limbs
        fit = _landmark_fit_unposed(model, anchors, targets, limbs, n_components, regularization)
        posed = rig.repose(fit.vertices, pose)
        rms = float(np.sqrt(np.mean(np.sum((anchors.positions(posed, model.faces) - targets) ** 2, axis=1))))
        candidates["limbs"] = ModelFit(b=fit.b, rotation=pose.R0 @ fit.rotation,
                                       translation=fit.translation @ pose.R0.T + pose.t0, vertices=posed,
                                       residual_rms=rms)
    kind = min(candidates, key=lambda k: candidates[k].residual_rms)
    residual = {"landmark_rms": candidates[kind].residual_rms, "articulation": kind}
    if len(candidates) > 1:
        residual["candidates"] = {k: f.residual_rms for k, f in candidates.items()}
    return FitResult(fit=candidates[kind], refined=None, residual=residual)


def _surface_distance(scene: RayScene, vertices) -> dict:
    d = scene.closest_points(np.ascontiguousarray(vertices))["distance"]
    d = d[np.isfinite(d)]
    return {"mean": float(d.mean()), "median": float(np.median(d)), "p95": float(np.percentile(d, 95))}


def _limb_pose(model, landmarks: dict):
    """(rig on the model's mean, the scan's ScanPose), or None when the landmarks the rig needs are
    missing on the model or the scan (core/articulate.py)."""
    from .articulate import LimbRig
    names = list(model.landmark_names)
    if not names:
        return None
    mean_lms = dict(zip(names, model_anchors(model, names).positions(model.mean, model.faces)))
    try:
        rig = LimbRig.from_template(model.mean, model.faces, mean_lms)
        return rig, rig.scan_pose(landmarks)
    except ValueError:
        return None


def _landmark_fit_unposed(model, anchors, targets, limbs, n_components, regularization) -> ModelFit:
    """The landmark fit of b and the trunk's pose to the targets unposed by `limbs` = (rig,
    ScanPose), each landmark with the skin weights of its anchor: the shape in the model's posture."""
    rig, pose = limbs
    tri = np.asarray(model.faces)[anchors.face]
    w_lm = np.einsum("lc,lcb->lb", anchors.bary, rig.weights[tri])
    return fit_landmarks(model.mean, model.components, model.variances, anchors.face, anchors.bary,
                         model.faces, rig.unpose(targets, pose, weights=w_lm), n_components=n_components,
                         regularization=regularization)


def _model_icp(model, scene, anchors, targets, limbs, n_components, regularization, iterations) -> ModelFit:
    """Landmark fit, then model ICP (see the module docstring); rigid pose, or with `limbs` =
    (rig, ScanPose) the limbs posed like the scan and the shape fitted unposed."""
    if limbs is None:
        fit = fit_landmarks(model.mean, model.components, model.variances, anchors.face, anchors.bary,
                            model.faces, targets, n_components=n_components, regularization=regularization)
        posed = lambda f: f.vertices      # noqa: E731
        unposed = lambda y: y             # noqa: E731
    else:
        rig, pose = limbs
        fit = _landmark_fit_unposed(model, anchors, targets, limbs, n_components, regularization)
        posed = lambda f: rig.repose(f.vertices, pose)   # noqa: E731
        unposed = lambda y: rig.unpose(y, pose)          # noqa: E731
    for bound in np.geomspace(40.0, 10.0, max(1, iterations)):
        v = np.ascontiguousarray(posed(fit))
        cp = scene.closest_points(v, float(bound))
        n = vertex_normals(v, model.faces)
        ok = np.asarray(cp["found"], bool)
        cos = np.einsum("ij,ij->i", np.nan_to_num(cp["normals"]), n)
        ok &= cos > np.cos(np.radians(45.0))
        target = unposed(np.where(ok[:, None], np.nan_to_num(cp["points"]), v))
        fit = fit_shape(model.mean, model.components, model.variances, target, ok.astype(np.float64),
                        n_components=n_components, regularization=regularization)
    if limbs is None:
        return fit
    return ModelFit(b=fit.b, rotation=pose.R0 @ fit.rotation, translation=fit.translation @ pose.R0.T + pose.t0,
                    vertices=posed(fit), residual_rms=fit.residual_rms)   # the trunk's rigid pose


def fit_scan(model, scan, landmarks: dict, *, n_components=None, regularization: float = 1.0,
             iterations: int = 8, refine: bool = False, articulation: str = "auto") -> FitResult:
    """Fits b and pose to a scan (Mesh) with its landmarks; see the module docstring.

    articulation: "rigid" = a rigid pose; "limbs" = the pose includes the limbs' posture (the
    model's rig posed like the scan from its landmarks, core/articulate.py: closest scan points
    from the posed model, the shape fitted to them unposed); "auto" (default) = both, keeping the
    one nearer the scan (measured: on scans in other postures "limbs" halves the error, 29 -> 11 mm;
    on scans in the model's posture "rigid" is better, 5.6 vs 6.9 mm, its pose noise-free). Without
    the rig's landmarks the pose is rigid. residual["articulation"] says which one was kept.
    """
    if articulation not in ARTICULATIONS:
        raise ValueError(f"unknown articulation {articulation!r}; use one of {', '.join(ARTICULATIONS)}")
    from .pipeline import outward_faces   # its matching's normal test needs the faces wound outward
    names, targets = _common(model, landmarks)
    anchors = model_anchors(model, names)
    scan, _ = outward_faces(scan)
    scene = RayScene(scan.vertices, scan.faces)
    limbs = _limb_pose(model, landmarks) if articulation != "rigid" else None
    candidates = {}
    if articulation != "limbs" or limbs is None:
        candidates["rigid"] = _model_icp(model, scene, anchors, targets, None, n_components, regularization, iterations)
    if limbs is not None:
        candidates["limbs"] = _model_icp(model, scene, anchors, targets, limbs, n_components, regularization, iterations)
    scored = {k: _surface_distance(scene, f.vertices) for k, f in candidates.items()}
    kind = min(scored, key=lambda k: scored[k]["mean"])
    fit = candidates[kind]
    refined = None
    if refine:
        from .refine import nicp_options, refine_nicp

        res = refine_nicp(scene, fit.vertices, model.faces, anchors, targets,
                          nicp_options(stiffness=(10.0, 5.0, 3.0, 2.0)), rest=fit.vertices)
        refined = res.vertices
    residual = dict(scored[kind])
    residual["articulation"] = kind
    if len(scored) > 1:
        residual["candidates"] = {k: v["mean"] for k, v in scored.items()}
    if refined is not None:
        residual["refined"] = _surface_distance(scene, refined)
    return FitResult(fit=fit, refined=refined, residual=residual)


def fit_measurements(model, asked: dict, *, tolerance: float = 0.002, max_iterations: int = 12,
                     mmodel=None) -> FitResult:
    """The body with the asked measurements (core/measurements.py names: mm, weight in kg).

    1. b from the population's conditional Gaussian given the asked values (the free measurements
       filled by their conditional expectation: core/measurements.MeasurementModel.conditional);
    2. corrected on the mesh: measured, and b moved by the smallest step in the prior's metric
       (dB = V J^T (J V J^T)^-1 r, V = diag(variances)) that meets the asked values to first order,
       J = d(asked)/db from the population's slopes, updated by Broyden's rule after each step,
       until every asked value is met within `tolerance` (relative) or max_iterations.
    residual: "asked", "measured" (all measurements on the result), "conditional" (the free ones'
    conditional expectation), "relative_error" (asked), "iterations", "converged", "out_of_range"
    (asked values outside the population's range: extrapolation), "source" of the Gaussian.
    """
    from .measurements import MEASUREMENTS, ModelBodyMeasurer, measurement_model, unit_of

    if not asked:
        raise ValueError("give at least one measurement, e.g. stature=1800")
    unknown = [n for n in asked if n not in MEASUREMENTS]
    if unknown:
        raise ValueError(f"unknown measurement {unknown[0]!r}; the measurements are {', '.join(MEASUREMENTS)}")
    measurer = ModelBodyMeasurer(model)
    mm = mmodel if mmodel is not None else measurement_model(model)
    names = list(asked)
    target = np.array([float(asked[n]) for n in names])
    b, conditional = mm.conditional(asked)
    t = len(mm.variances)
    var = np.asarray(mm.variances, np.float64)
    J = mm.slopes()[[mm.index(n) for n in names]]
    if not np.any(np.abs(J) > 0):
        raise ValueError("the model's components do not change " + ", ".join(names) + "; it cannot be fitted to them")
    got = measurer(b, names)
    lost = [n for n in names if not np.isfinite(got[n])]
    if lost:
        raise ValueError("the model's body has no " + ", ".join(lost) + " to measure (its section or crotch "
                         "line misses the mesh); leave it out of the asked measurements")
    r = target - np.array([got[n] for n in names])
    it, converged = 0, False
    for it in range(1, max_iterations + 1):
        if np.all(np.abs(r) <= tolerance * np.abs(target)):
            converged = True
            it -= 1
            break
        S = (J * var) @ J.T
        step = (var[:, None] * J.T) @ np.linalg.lstsq(S, r, rcond=1e-10)[0]
        b_new = b + step
        got = measurer(b_new, names)
        r_new = target - np.array([got[n] for n in names])
        dm = r - r_new                                            # the change the step made
        J = J + np.outer(dm - J @ step, step) / max(float(step @ step), 1e-300)   # Broyden
        b, r = b_new, r_new
    else:
        converged = bool(np.all(np.abs(r) <= tolerance * np.abs(target)))
    x = measurer.vertices(b)
    measured = measurer.measure_vertices(x)
    fit = ModelFit(b=np.asarray(b[:t]), rotation=np.eye(3), translation=np.zeros(3), vertices=x, residual_rms=0.0)
    residual = {
        "asked": {n: float(asked[n]) for n in names},
        "measured": measured,
        "relative_error": {n: float(measured[n] / asked[n] - 1.0) for n in names},
        "conditional": conditional,
        "iterations": int(it), "converged": bool(converged),
        "out_of_range": [n for n in names if not mm.in_range(n, asked[n])],
        "free_out_of_range": [n for n in measured if n not in asked and np.isfinite(measured[n])
                              and not mm.in_range(n, measured[n])],
        "units": {n: unit_of(n) for n in measured}, "source": mm.source,
    }
    if "stature" in measured:
        residual["stature_mm"] = measured["stature"]
    return FitResult(fit=fit, refined=None, residual=residual)


def fit_stature(model, stature: float) -> FitResult:
    """The body of a stature (mm): fit_measurements(model, {"stature": stature})."""
    return fit_measurements(model, {"stature": float(stature)})
