"""Fit a model to a new person: from a scan (+ landmarks), from landmarks alone, or from stature.

    model = load_model("model.npz")
    res = fit_scan(model, scan_mesh, scan_landmarks)          # b, pose, fitted mesh, residual
    res = fit_landmarks_only(model, scan_landmarks)
    res = fit_stature(model, 1750.0)

fit_scan: landmark fit (prior.fit_landmarks) for the pose and a first b, then model ICP: the
closest compatible scan point of every model vertex (normal within 45 deg, within a distance bound
that shrinks from 40 to 10 mm) and a weighted dense fit of b and pose (prior.fit_shape), repeated.
Optionally a bounded non-rigid ICP from the model fit ("refined", the person's own detail).
fit_stature: the expected b given the stature under the model's Gaussian prior, with the stature
linearised as the extent along +Z between the mean's highest and lowest vertices.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .correspondence import RayScene
from .prior import ModelFit, fit_landmarks, fit_shape
from .tps import vertex_normals

__all__ = ["FitResult", "fit_scan", "fit_landmarks_only", "fit_stature", "model_anchors"]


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


def _common(model, landmarks: dict):
    names = [n for n in model.landmark_names if n in landmarks]
    if len(names) < 5:
        raise ValueError(f"only {len(names)} of the model's landmarks are given; at least 5 are needed "
                         f"(the model has {', '.join(model.landmark_names)})")
    return names, np.array([landmarks[n] for n in names], dtype=np.float64)


def fit_landmarks_only(model, landmarks: dict, *, n_components=None, regularization: float = 1.0) -> FitResult:
    names, targets = _common(model, landmarks)
    anchors = model_anchors(model, names)
    fit = fit_landmarks(model.mean, model.components, model.variances, anchors.face, anchors.bary,
                        model.faces, targets, n_components=n_components, regularization=regularization)
    return FitResult(fit=fit, refined=None, residual={"landmark_rms": fit.residual_rms})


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
        # the landmarks unposed (each with the skin weights of its anchor) give the first b and pose
        tri = np.asarray(model.faces)[anchors.face]
        w_lm = np.einsum("lc,lcb->lb", anchors.bary, rig.weights[tri])
        fit = fit_landmarks(model.mean, model.components, model.variances, anchors.face, anchors.bary,
                            model.faces, rig.unpose(targets, pose, weights=w_lm), n_components=n_components,
                            regularization=regularization)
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


ARTICULATIONS = ("auto", "rigid", "limbs")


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
    names, targets = _common(model, landmarks)
    anchors = model_anchors(model, names)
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


def fit_stature(model, stature: float) -> FitResult:
    """Expected shape for a stature (mm) under the model's Gaussian prior (pose = the model's frame)."""
    top, bottom = int(np.argmax(model.mean[:, 2])), int(np.argmin(model.mean[:, 2]))
    h0 = float(model.mean[top, 2] - model.mean[bottom, 2])
    g = model.components[:, top, 2] - model.components[:, bottom, 2]       # d stature / d b
    var = np.asarray(model.variances, dtype=np.float64)
    denom = float(g @ (var * g))
    if not denom > 0:
        raise ValueError("the model's components do not change the stature; it cannot be fitted from stature")
    b = var * g * (float(stature) - h0) / denom
    x = model.mean + np.einsum("i,ikd->kd", b, model.components)
    fit = ModelFit(b=b, rotation=np.eye(3), translation=np.zeros(3), vertices=x, residual_rms=0.0)
    return FitResult(fit=fit, refined=None,
                     residual={"stature_mm": float(x[:, 2].max() - x[:, 2].min())})
