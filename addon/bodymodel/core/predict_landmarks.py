"""Landmarks predicted on a new scan from a body model, so that an artist confirms instead of clicking.

    model = load_model("model.npz")
    pred = predict_landmarks(model, read_mesh("scan.ply"))           # no clicks
    pred = predict_landmarks(model, scan, given={"vertex": p, ...})  # a few clicks (>= 3)
    pred.landmarks, pred.confidence, pred.units, pred.up_axis, pred.report()

Steps (bpy-free; the closest points and the surface fit are the native core's):
  1. Units: the scan's extent along its longest principal axis against the model's stature picks
     the scale of the scan's units to the model's (mm, cm or m); the work is done in model units
     and the landmarks are returned in the scan's own frame and units.
  2. Coarse alignment from the scan's own shape: the longest principal axis (area-weighted) is the
     body's vertical, the second the shoulder-to-shoulder axis. That leaves the signs (head or feet
     up; facing one way or the other) and, for a stocky body (horizontal spreads within 1.25x),
     which horizontal axis is the lateral one: each of these placements (4 or 8) is tried with a
     quick model fit (4 rounds) on an 800-vertex copy of the model against 1000 scan samples, and
     the one nearest the scan wins; the head/feet asymmetry (the area-weighted centroid lies nearer
     the head's end) is reported beside it. The chosen placement is then fitted for 40 rounds on a
     3000-vertex copy: rigid pose and the model's shape (shape_fit.fit_shape, one pose/shape
     alternation a round, continuing the last) to closest points both ways (scan -> model pins the
     hands, feet and head, where model -> scan matches only slide along a limb), matches with
     incompatible normals rejected, the distance bound shrinking 200 -> 20 mm and the shape prior
     annealed from stiff.
  2b. The limbs' posture (PredictOptions.pose_limbs, "auto"; tried when the rigid fit leaves more
     than 3 % of the scan samples beyond 20 mm, a forearm and hand's share): on the 800-vertex copy, the
     add-on's rig (core/articulate.py) with both upper arms lowered by the best of 0..40 deg
     towards hanging down, then 15 rounds that turn each upper arm, forearm, thigh and shin about
     its joint to its matches and fit the shape to the matches unposed, the shape starting again
     from the model's mean with the prior annealed (the rigid fit's shape has taken up what it
     could of the posture: an arm shortened by 40 % on arms at the sides); kept when it is 10 %
     nearer the scan than the rigid fit, and carried to the full model (CoarseLevel.prolong).
     With given landmarks (>= 3) the alignment is instead the rigid fit of the model's landmarks
     onto them, and they stay in every fit as targets.
  3. The model's shape and pose on the full model, the same way (bounds 40 -> 10 mm; skipped when
     the limbs were posed, the rigid fit would undo them); or, with
     PredictOptions(model_fit="fit_scan"), person_fit.fit_scan from the coarse fit's landmarks (rigid or
     the limbs posed like the scan, core/articulate.py).
  4. A non-rigid refinement without landmark terms (with the given ones, if any): the
     registration's smooth surface fit (refine.fit_surface), coarse to fine.
  5. The landmarks read off the fitted template at the model's anchors, snapped to the scan.
Each landmark gets a confidence in [0, 1]: the share of the template's vertices around it that
found the scan in the refinement, times a term for how far the refinement had to move it from the
model fit (a landmark the model alone could not place), times a term for its distance to the scan
surface (a landmark over a hole). A scan that cannot be aligned raises PredictionError with one
sentence naming the scan.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .correspondence import RayScene
from .mesh_geometry import face_areas
from .person_fit import fit_scan, model_anchors
from .pca import rigid_transform
from .shape_fit import ModelFit, fit_shape
from .refine import PRIOR_SMOOTHING, LandmarkAnchors, fit_surface, surface_fit_options, snap_to_surface
from .tps import vertex_normals

__all__ = ["Prediction", "PredictionError", "PredictOptions", "predict_landmarks", "detect_units",
           "principal_axes", "UNIT_SCALES"]

#: scan units -> model units (mm) factors tried by the units detection
UNIT_SCALES = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
AXIS_NAMES = ("X", "Y", "Z")


class PredictionError(ValueError):
    """A scan whose landmarks cannot be predicted (one sentence naming the scan)."""


@dataclass
class PredictOptions:
    scan_samples: int = 3000             # scan vertices matched back to the model in the coarse fits
    align_vertices: int = 3000           # vertices of the model's decimated copy the coarse fit runs on
    search_vertices: int = 800           # ... and the quick fits that score the placements
    search_samples: int = 1000           # scan samples of those quick fits (the first of scan_samples)
    ambiguous_lateral: float = 1.25      # 2nd/3rd principal spread below this: try both as the lateral axis
    quick_iterations: int = 4            # closest-point rounds of the fit that scores each placement
    coarse_iterations: int = 40          # closest-point rounds of the chosen placement's coarse fit
    pose_limbs: str = "auto"             # after the rigid coarse fit: "auto" the limbs posed when that fits
                                         # limb_gain closer, "limbs" always, "rigid" never
    limb_rounds: int = 15                # rounds of the articulated fit
    limb_bound_mm: float = 150.0         # its first rounds' match distance (shrinking to 20 mm)
    limb_gain: float = 0.1               # "auto": posed limbs kept when the fit is this much closer
    limb_far_share: float = 0.03         # "auto": tried only when the rigid fit leaves more of the scan than
                                         # this (a forearm and hand's share of the surface) beyond FAR_MM
    max_alignment_mm: float = 25.0       # a best coarse fit farther from the scan than this: not aligned
    refine: bool = True                  # the non-rigid refinement (step 4)
    refine_steps_per_stage: int = 2      # match -> solve steps per stage of the refinement
    refine_schedule: str = "full"        # "full": the registration's smooth fit schedule; "prior": its last 4 stages
    articulation: str = "auto"           # with model_fit="fit_scan": its auto | rigid | limbs
    model_fit: str = "symmetric"         # "symmetric": closest points both ways; "fit_scan": fit.fit_scan's
    shape_iterations: int = 1            # pose/shape alternations of each round's fit (shape_fit.fit_shape)
    model_iterations: int = 4            # closest-point rounds of step 3 (from the coarse fit: close already)
    regularization: float = 1.0          # weight of the model's shape prior in the fits (shape_fit.fit_shape)
    anneal: float = 1e4                  # the coarse fits start with the prior this many times stiffer
    given_weight: float = 20.0           # weight of a given landmark against one vertex's match
    confidence_shift_mm: float = 15.0    # refinement shift at which that term falls to exp(-1/2)
    confidence_snap_mm: float = 8.0      # distance to the scan at which that term falls to exp(-1/2)
    confidence_radius_mm: float = 40.0   # template neighbourhood of a landmark for the matched share


@dataclass
class Prediction:
    landmarks: dict                      # name -> (3,) in the scan's frame and units
    confidence: dict                     # name -> float in [0, 1]
    given: list                          # names taken from the given landmarks (confidence 1)
    units: str                           # the scan's detected units ("mm", "cm", "m")
    up_axis: str                         # the scan's detected up axis, e.g. "+Z" or "+Y"
    tilt_deg: float                      # angle between the body's vertical and that axis
    alignment: str                       # how the coarse alignment was found (one sentence)
    fit_distance_mm: float               # mean distance of the final fitted surface to the scan
    vertices: np.ndarray                 # (k,3) the fitted template in the scan's frame and units
    model_landmarks: dict = field(default_factory=dict)   # name -> (3,) off the model fit alone (before step 4)
    articulation: str = "rigid"          # the model fit's pose: rigid, or limbs posed like the scan
    seconds: dict = field(default_factory=dict)

    def report(self) -> str:
        conf = np.array(list(self.confidence.values()))
        low = [n for n, c in self.confidence.items() if c < 0.5 and n not in self.given]
        return (f"{len(self.landmarks)} landmarks predicted ({len(self.given)} given), units {self.units}, "
                f"{self.up_axis} up (tilt {self.tilt_deg:.1f} deg), {self.alignment}; fitted surface "
                f"{self.fit_distance_mm:.1f} mm from the scan; confidence median {np.median(conf):.2f}"
                + (f", low: {', '.join(low)}" if low else ""))


# ----------------------------------------------------------------------------------- geometry

def _face_areas_centroids(vertices, faces):
    return face_areas(vertices, faces), vertices[faces].mean(axis=1)


def principal_axes(vertices, faces):
    """Area-weighted centroid (3,) and principal axes (3,3) (rows, by decreasing extent) of a
    surface, with the spread (3,) (standard deviation) along each."""
    area, c = _face_areas_centroids(np.asarray(vertices, np.float64), np.asarray(faces))
    w = area / max(area.sum(), 1e-300)
    centre = w @ c
    d = c - centre
    cov = (d * w[:, None]).T @ d
    val, vec = np.linalg.eigh(cov)
    order = np.argsort(val)[::-1]
    return centre, vec[:, order].T, np.sqrt(np.maximum(val[order], 0.0))


def detect_units(extent: float, model_height: float) -> tuple:
    """(name, scale to model units) of the UNIT_SCALES entry that brings a body `extent` (along its
    vertical, in scan units) nearest the model's height (log ratio)."""
    if not extent > 0:
        raise ValueError("the scan has no extent")
    name = min(UNIT_SCALES, key=lambda u: abs(np.log(extent * UNIT_SCALES[u] / model_height)))
    return name, UNIT_SCALES[name]


def _frame(lateral, up):
    """Proper rotation whose rows are (lateral, depth, up), depth = up x lateral."""
    up = up / np.linalg.norm(up)
    lateral = lateral - up * (lateral @ up)
    lateral = lateral / np.linalg.norm(lateral)
    return np.stack([lateral, np.cross(up, lateral), up])


def _model_frame(model, anchors_all: LandmarkAnchors):
    """The model mean's (lateral, depth, up) frame from its landmarks, or its principal axes."""
    lms = dict(zip(anchors_all.names, anchors_all.positions(model.mean, model.faces)))
    need = ("vertex", "acromion_l", "acromion_r")
    if all(n in lms for n in need):
        feet = [lms[n] for n in ("lateral_malleolus_l", "lateral_malleolus_r", "calcaneus_posterior_l",
                                 "calcaneus_posterior_r") if n in lms]
        bottom = np.mean(feet, axis=0) if feet else model.mean[np.argmin(model.mean[:, 2])]
        return _frame(lms["acromion_l"] - lms["acromion_r"], lms["vertex"] - bottom)
    _, axes, _ = principal_axes(model.mean, model.faces)
    up = axes[0] if axes[0][2] >= 0 else -axes[0]
    return _frame(axes[1], up)


# ----------------------------------------------------------------------------------- coarse fits

@dataclass
class _CoarseModel:
    """The model on a decimated copy of its template (refine.CoarseLevel), for the quick fits."""
    mean: np.ndarray        # (c,3)
    components: np.ndarray  # (t,c,3)
    variances: np.ndarray
    faces: np.ndarray


_COARSE_CACHE: dict = {}


def _coarse_model(model, n_vertices: int) -> _CoarseModel:
    """The model on a decimated copy of its template with about n_vertices vertices (the model
    itself when its template has no more), built once per model and size."""
    from .refine import CoarseLevel
    key = (id(model), int(n_vertices))
    hit = _COARSE_CACHE.get(key)
    if hit is not None and hit[0] is model:
        return hit[1]
    level = CoarseLevel.of_template(model.mean, model.faces, n_vertices)
    if level is None:       # a small template: the model itself
        cm = _CoarseModel(model.mean, model.components, model.variances, model.faces)
    else:
        comps = np.stack([level.restrict(c) for c in model.components]) if model.n_components else \
            np.zeros((0, len(level.vertices), 3))
        cm = _CoarseModel(level.restrict(model.mean), comps, model.variances, level.faces)
    if any(k[0] != key[0] for k in _COARSE_CACHE):     # another model: forget the old one's copies
        _COARSE_CACHE.clear()
    _COARSE_CACHE[key] = (model, cm)
    return cm


MIN_NORMAL_COS = float(np.cos(np.radians(60.0)))   # matches whose normals differ more are rejected


def _reverse_targets(scan_pts, scan_normals, vertices, faces, bound):
    """For each vertex: the sum of the scan points whose closest point on the mesh (vertices,
    faces) lies in a face of it, nearest that corner, with compatible normals, and how many."""
    cp = RayScene(vertices, faces).closest_points(scan_pts, float(bound))
    ok = np.asarray(cp["found"], bool)
    ok &= np.einsum("ij,ij->i", np.nan_to_num(cp["normals"]), scan_normals) > MIN_NORMAL_COS
    tri = np.asarray(faces)[np.asarray(cp["face"])[ok]]
    p = np.nan_to_num(cp["points"])[ok]
    corner = tri[np.arange(len(tri)), np.argmin(((vertices[tri] - p[:, None]) ** 2).sum(2), axis=1)]
    pos = np.zeros((len(vertices), 3))
    cnt = np.zeros(len(vertices))
    np.add.at(pos, corner, scan_pts[ok])
    np.add.at(cnt, corner, 1.0)
    return pos, cnt


def _two_way_targets(faces, v, scene, scan_pts, scan_normals, bound, extra=None):
    """Per vertex of the mesh (v, faces): the blended target (k,3) of its closest scan point (within
    `bound`, compatible normals) and of the scan samples whose closest point on the mesh is
    nearest it, and the number of matches (k,) (its own position and 0 where none). extra: (vertex
    indices, targets, weight) fixed targets."""
    cp = scene.closest_points(np.ascontiguousarray(v), float(bound))
    ok = np.asarray(cp["found"], bool)
    # no match where the normals disagree (the model's soles and crown over the scan's holes)
    ok &= np.einsum("ij,ij->i", np.nan_to_num(cp["normals"]), vertex_normals(v, faces)) > MIN_NORMAL_COS
    target = np.where(ok[:, None], np.nan_to_num(cp["points"]), 0.0)
    weight = ok.astype(np.float64)
    rpos, rcnt = _reverse_targets(scan_pts, scan_normals, v, faces, bound)
    target += rpos
    weight += rcnt
    if extra is not None:
        np.add.at(target, extra[0], extra[2] * extra[1])
        np.add.at(weight, extra[0], extra[2])
    has = weight > 0
    target[has] /= weight[has, None]
    target[~has] = v[~has]
    return target, weight


def _fixed_targets(mean, extra):
    """extra (points on the model's mean (L,3), their targets (L,3), weight) as _two_way_targets'
    fixed targets: (the mean's vertex nearest each point, targets, weight); None for None."""
    if extra is None:
        return None
    near = np.argmin(((mean[None] - extra[0][:, None]) ** 2).sum(2), axis=1)
    return near, extra[1], extra[2]


def _schedule(rounds, bounds=(200.0, 20.0), regularization=1.0, anneal=1.0):
    """[(distance bound mm, prior weight)] of an ICP fit's rounds: the bound shrinking over `bounds`
    and the shape prior annealed from `anneal` times stiffer (nearly rigid: early matches are poor
    and would bend the shape into a wrong minimum) to `regularization`."""
    n = max(2, int(rounds))
    regs = np.geomspace(max(regularization, 1e-12) * anneal, regularization, n) if anneal > 1 else [regularization] * n
    return list(zip(np.geomspace(bounds[0], bounds[1], n), regs))


def _coarse_fit(cm: _CoarseModel, scene, scan_pts, R, t, schedule, extra=None, b0=None, shape_iterations=1,
                score=True):
    """Model fit (rigid pose + shape) on the model `cm` from the placement x -> x R^T + t (and the
    shape b0), to closest scan points both ways with compatible normals (scan_pts = (points,
    normals), a sample of the scan), one round per (distance bound mm, prior weight) of `schedule`
    (_schedule), each round one pose/shape alternation continuing the last. extra: (points on the
    model's mean (L,3), their targets (L,3), weight): fixed targets (given landmarks) for the vertex
    nearest each point. Returns (mean symmetric distance mm, or None without `score`; ModelFit on `cm`)."""
    scan_pts, scan_normals = scan_pts
    start = cm.mean if b0 is None else cm.mean + np.einsum("i,ikd->kd", b0, cm.components[:len(b0)])
    v = start @ R.T + t
    fit = None
    warm = b0
    fixed = _fixed_targets(cm.mean, extra)
    for bound, reg in schedule:
        target, weight = _two_way_targets(cm.faces, v, scene, scan_pts, scan_normals, bound, fixed)
        fit = fit_shape(cm.mean, cm.components, cm.variances, target, np.minimum(weight, 5.0),
                        iterations=shape_iterations, regularization=float(reg), b0=warm)
        warm = fit.b
        v = fit.vertices
    return (_fit_distance(scene, v, cm.faces, scan_pts) if score else None), fit


def _fit_distance(scene, v, faces, scan_pts):
    """Mean symmetric distance (mm, each side's distances capped at 100) of the mesh (v, faces) and
    the scan (scene; scan_pts (n,3) a sample of its points)."""
    d_fwd = scene.closest_points(np.ascontiguousarray(v))["distance"]
    d_rev = RayScene(v, faces).closest_points(scan_pts)["distance"]
    return 0.5 * (float(np.mean(np.minimum(d_fwd, 100.0))) + float(np.mean(np.minimum(d_rev, 100.0))))


# the limb bones the articulated fit turns (each carries its children), parents first
POSED_LIMBS = ("upper_arm_l", "lower_arm_l", "upper_arm_r", "lower_arm_r",
               "thigh_l", "shin_l", "thigh_r", "shin_r")
MAX_TURN_PER_ROUND_DEG = 15.0
FAR_MM = 20.0     # the coarse fit's last distance bound (_schedule's default)


@dataclass
class LimbPose:
    """The limbs' posture found by the articulated fit: the rig on the model copy and its per-bone
    transforms (model frame, articulate.LimbRig.pose), with the turn of each posed limb (degrees)."""
    rig: object
    rotations: np.ndarray
    translations: np.ndarray
    turn_deg: dict


def _limb_rig(model, cm, anchors):
    """articulate.LimbRig on the model copy `cm` (skeleton from the model's landmarks on its mean),
    or None when the model lacks the landmarks the rig needs."""
    from .articulate import LimbRig
    lms = dict(zip(anchors.names, anchors.positions(model.mean, model.faces)))
    try:
        return LimbRig.from_template(cm.mean, cm.faces, lms)
    except ValueError:
        return None


ARM_DROPS_DEG = (0.0, 10.0, 20.0, 30.0, 40.0)


def _arms_lowered(cm, rig, scene, scan_pts, start, up):
    """(Rb, tb): the rig's transforms with both upper arms lowered towards hanging straight down
    (about the axis across the arm and the vertical) by the one of ARM_DROPS_DEG (at most to 5 deg
    short of vertical) that brings the model's mean shape at the rigid fit's placement `start`
    nearest the scan: the usual standing postures, from the model's own (A-pose to arms at the
    sides), where closest points alone would pull a far-off arm onto the flank instead. The mean
    shape, not the rigid fit's: that one has absorbed the posture (see _articulated_fit)."""
    from .articulate import rotation_angle_deg, rotation_between, axis_rotation
    index = {b.name: i for i, b in enumerate(rig.bones)}
    x = cm.mean
    best = None
    for drop in ARM_DROPS_DEG:
        local = {}
        for side in ("l", "r"):
            bone = rig.bones[index[f"upper_arm_{side}"]]
            d = bone.tail - bone.head
            room = rotation_angle_deg(rotation_between(d, -up)) - 5.0
            axis = np.cross(d, -up)
            if np.linalg.norm(axis) > 1e-9 and room > 0:
                local[bone.name] = axis_rotation(axis, min(drop, room))
        Rb, tb = rig.transforms_from_local(local)
        v = rig.pose(Rb, tb, vertices=x) @ start.rotation.T + start.translation
        d = _fit_distance(scene, v, cm.faces, scan_pts[0])
        if best is None or d < best[0]:
            best = (d, Rb, tb)
    return best[1], best[2]


def _articulated_fit(cm, rig, scene, scan_pts, start, schedule, extra=None, shape_iterations=1, pose=None):
    """The coarse fit continued with the limbs free (POSED_LIMBS): each round matches both ways
    (as _coarse_fit), turns each limb about its joint to its matches (weighted Kabsch about the
    joint, its children carried along, at most MAX_TURN_PER_ROUND_DEG a round), then fits pose and
    shape to the matches unposed (the rig's inverse skinning). start: the rigid fit's ModelFit on
    `cm`: its placement is kept, its shape is not -- the shape starts again from the model's mean
    (schedule: the prior annealed from stiff again), because a rigid fit against a scan in another
    posture bends the shape space to take up the posture (on a scan with the arms at the sides:
    PC scores up to 8.6 sigma, the upper arm shortened from 293 to 180 mm, which no turn of the
    limbs undoes; the arm landmarks stayed 180-260 mm off with the arms turned right). Returns (mean symmetric distance mm, ModelFit (trunk pose, shape, posed vertices), LimbPose)."""
    from .articulate import ScanPose, rotation_angle_deg, axis_rotation
    pts, normals = scan_pts
    index = {b.name: i for i, b in enumerate(rig.bones)}
    children = {i: [] for i in range(len(rig.bones))}
    for i, b in enumerate(rig.bones):
        if b.parent is not None:
            children[index[b.parent]].append(i)

    def subtree(i):
        out = [i]
        for c in children[i]:
            out += subtree(c)
        return out

    limbs = [(index[n], np.array(subtree(index[n]))) for n in POSED_LIMBS if n in index]
    dominant = np.argmax(rig.weights, axis=1)
    carried = [np.isin(dominant, sub) for _, sub in limbs]
    B = len(rig.bones)
    Rb, tb = (np.repeat(np.eye(3)[None], B, axis=0), np.zeros((B, 3))) if pose is None else pose
    R0, t0, b = start.rotation, start.translation, np.zeros_like(start.b)
    fixed = _fixed_targets(cm.mean, extra)
    shape = lambda coeffs: cm.mean + np.einsum("i,ikd->kd", coeffs, cm.components[:len(coeffs)])  # noqa: E731
    for bound, reg in schedule:
        xp = rig.pose(Rb, tb, vertices=shape(b))            # posed, model frame
        v = xp @ R0.T + t0
        target, weight = _two_way_targets(cm.faces, v, scene, pts, normals, bound, fixed)
        y = (target - t0) @ R0                              # the matches in the model frame
        for (i, sub), sel in zip(limbs, carried):
            m = sel & (weight > 0)
            if m.sum() < 10:
                continue
            h = Rb[i] @ rig.bones[i].head + tb[i]
            A, Y, w = xp[m] - h, y[m] - h, np.minimum(weight[m], 5.0)
            U, _, Vt = np.linalg.svd((A * w[:, None]).T @ Y)
            dR = Vt.T @ np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))]) @ U.T
            ang = rotation_angle_deg(dR)
            if ang > MAX_TURN_PER_ROUND_DEG:        # the same axis, a shorter turn
                axis = np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
                if np.linalg.norm(axis) < 1e-9:
                    continue
                dR = axis_rotation(axis, MAX_TURN_PER_ROUND_DEG)
            Rb[sub] = np.einsum("ij,bjk->bik", dR, Rb[sub])
            tb[sub] = tb[sub] @ dR.T + (h - dR @ h)
            xp[sel] = (xp[sel] - h) @ dR.T + h
        pose = ScanPose(R0=np.eye(3), t0=np.zeros(3), rotations=Rb, translations=tb, swing_deg={}, skipped=[])
        fit = fit_shape(cm.mean, cm.components, cm.variances, rig.unpose(y, pose), np.minimum(weight, 5.0),
                        iterations=shape_iterations, regularization=float(reg), b0=b)
        R0, t0, b = R0 @ fit.rotation, fit.translation @ R0.T + t0, fit.b
    v = rig.pose(Rb, tb, vertices=shape(b)) @ R0.T + t0
    turn = {rig.bones[i].name: rotation_angle_deg(Rb[i] @ (np.eye(3) if rig.bones[i].parent is None else
                                                   Rb[index[rig.bones[i].parent]].T)) for i, _ in limbs}
    return (_fit_distance(scene, v, cm.faces, pts),
            ModelFit(b=b, rotation=R0, translation=t0, vertices=v, residual_rms=float("nan")),
            LimbPose(rig=rig, rotations=Rb, translations=tb, turn_deg=turn))


def _placements(scan_axes, model_frame, lateral_axes=(1, 2)):
    """The rotations model -> scan that put the model's vertical on the scan's longest axis: head
    either way, facing either way, the lateral axis on the scan's 2nd (or 3rd) axis."""
    out = []
    for up_sign in (1.0, -1.0):
        for lat_axis in lateral_axes:
            for lat_sign in (1.0, -1.0):
                S = _frame(lat_sign * scan_axes[lat_axis], up_sign * scan_axes[0])
                out.append(((up_sign, lat_axis, lat_sign), S.T @ model_frame))
    return out


def _up_axis_name(up):
    i = int(np.argmax(np.abs(up)))
    tilt = float(np.degrees(np.arccos(min(1.0, abs(up[i])))))
    return ("+" if up[i] > 0 else "-") + AXIS_NAMES[i], tilt


# ----------------------------------------------------------------------------------- confidence

def _neighbourhoods(model, anchors: LandmarkAnchors, radius):
    pts = anchors.positions(model.mean, model.faces)
    return [np.flatnonzero(np.sum((model.mean - p) ** 2, axis=1) < radius * radius) for p in pts]


# ----------------------------------------------------------------------------------- main

class _StageClock:
    """Wall and CPU seconds (process time: every thread of the process, native ones included) of
    each stage of a prediction, in order: {stage}_s, {stage}_cpu_s, total_s, cpu_s."""

    def __init__(self):
        self._t = [(None, time.perf_counter(), time.process_time())]

    def stage(self, name):
        self._t.append((name, time.perf_counter(), time.process_time()))

    def seconds(self) -> dict:
        out = {}
        for (_, w0, c0), (name, w1, c1) in zip(self._t, self._t[1:]):
            out[f"{name}_s"] = out.get(f"{name}_s", 0.0) + w1 - w0
            out[f"{name}_cpu_s"] = out.get(f"{name}_cpu_s", 0.0) + c1 - c0
        out["total_s"] = self._t[-1][1] - self._t[0][1]
        out["cpu_s"] = self._t[-1][2] - self._t[0][2]
        return out


def predict_for_job(model, options: PredictOptions | None, name: str, scan, confirmed: dict) -> Prediction:
    """One scan of the add-on's Predict Landmarks job (run in its worker process): the scan's
    confirmed landmarks (3 or more) guide the alignment and are kept."""
    return predict_landmarks(model, scan, given=confirmed if len(confirmed) >= 3 else None, options=options,
                             scan_label=name)


def predict_landmarks(model, scan, *, given: dict | None = None, options: PredictOptions | None = None,
                      scan_label: str = "scan", names=None) -> Prediction:
    """Predicts the model's landmarks (or `names` of them) on `scan` (a Mesh in any placement, units
    and up axis); see the module docstring. given: {name: (3,)} landmarks placed by hand, in the
    scan's frame and units (>= 3 of the model's, not all on a line), used for the alignment and kept."""
    o = options or PredictOptions()
    clock = _StageClock()
    if not model.landmark_names:
        raise PredictionError("the model has no landmarks to predict; rebuild it from a register output "
                              "whose template has landmarks")
    names = list(model.landmark_names if names is None else names)
    unknown = [n for n in names if n not in model.landmark_names]
    if unknown:
        raise PredictionError(f"the model has no landmark {', '.join(unknown)}")
    V0 = np.asarray(scan.vertices, np.float64)
    F = np.asarray(scan.faces, np.int32)
    if len(F) < 10:
        raise PredictionError(f"{scan_label}: has {len(F)} triangles; a body scan is needed")
    all_anchors = model_anchors(model, model.landmark_names)
    model_frame = _model_frame(model, all_anchors)
    model_height = float(np.ptp(model.mean @ model_frame[2]))

    centre0, axes, spread = principal_axes(V0, F)
    # extent along the body's vertical: full range of the vertices along the longest axis
    extent = float(np.ptp((V0 - centre0) @ axes[0]))
    units, scale = detect_units(extent, model_height)
    V = np.ascontiguousarray(V0 * scale)
    centre = centre0 * scale
    if spread[0] < 1.5 * spread[1]:
        raise PredictionError(f"{scan_label}: its shape is not that of a standing body (its longest axis is "
                              f"only {spread[0] / max(spread[1], 1e-12):.2f}x its second); it cannot be aligned")
    scene = RayScene(V, F)
    rng = np.random.default_rng(0)
    pick = rng.choice(len(V), size=min(len(V), o.scan_samples), replace=False)
    scan_pts = (np.ascontiguousarray(V[pick]), np.ascontiguousarray(vertex_normals(V, F)[pick]))
    cm = _coarse_model(model, o.align_vertices)
    sm = _coarse_model(model, o.search_vertices)
    coarse_schedule = _schedule(o.coarse_iterations, regularization=o.regularization, anneal=o.anneal)
    model_centre, _, _ = principal_axes(cm.mean, cm.faces)
    clock.stage("read_axes")

    given = {n: np.asarray(p, np.float64) * scale for n, p in (given or {}).items() if n in model.landmark_names}
    extra = None
    if given:
        gnames = list(given)
        if len(gnames) < 3:
            raise PredictionError(f"{scan_label}: {len(gnames)} given landmark(s) of the model's set; at least 3 "
                                  f"are needed to align the model from them (or give none)")
        src = all_anchors.subset(gnames).positions(model.mean, model.faces)
        dst = np.array([given[n] for n in gnames])
        sv = np.linalg.svd(src - src.mean(0), compute_uv=False)
        if sv[1] < 0.05 * sv[0]:
            raise PredictionError(f"{scan_label}: the given landmarks ({', '.join(gnames)}) lie on a line; "
                                  f"they cannot fix the model's rotation")
        R, t, _ = rigid_transform(src, dst)
        extra = (src, dst, o.given_weight)     # each pulls the vertex nearest its anchor on the mean
        score, cfit = _coarse_fit(cm, scene, scan_pts, R, t, coarse_schedule, extra,
                                  shape_iterations=o.shape_iterations)
        alignment = f"aligned from {len(gnames)} given landmarks"
        chosen = None
    else:
        best = None
        lateral_axes = (1, 2) if spread[1] < o.ambiguous_lateral * spread[2] else (1,)
        placements = _placements(axes, model_frame, lateral_axes)
        search_pts = (scan_pts[0][:o.search_samples], scan_pts[1][:o.search_samples])
        quick = _schedule(o.quick_iterations, regularization=o.regularization, anneal=o.anneal)
        for key, R in placements:
            t = centre - model_centre @ R.T
            score, _ = _coarse_fit(sm, scene, search_pts, R, t, quick, shape_iterations=o.shape_iterations)
            if best is None or score < best[0]:
                best = (score, key, R)
        clock.stage("placements")
        score, chosen, R = best
        t = centre - model_centre @ R.T
        score, cfit = _coarse_fit(cm, scene, scan_pts, R, t, coarse_schedule, shape_iterations=o.shape_iterations)
        # the head/feet asymmetry of the scan's own shape, reported beside the fitted choice
        area, c = _face_areas_centroids(V, F)
        h = (c - centre) @ axes[0]
        lo, hi = float(h.min()), float(h.max())
        head_by_shape = 1.0 if (-lo) > hi else -1.0       # the centroid lies nearer the head's end
        agree = "agrees" if head_by_shape == chosen[0] else "disagrees"
        alignment = (f"aligned from the scan's shape (best of {len(placements)} placements, {score:.1f} mm; the head/feet "
                     f"asymmetry {agree})")
    clock.stage("coarse_fit")
    limb_pose = None
    if o.pose_limbs != "rigid":
        # on the placements' small copy of the model (the posture is a coarse thing; the refinement
        # fits the detail), scored against the rigid fit on the same copy and scan samples
        rig = _limb_rig(model, sm, all_anchors)
        if rig is not None:
            search_pts = (scan_pts[0][:o.search_samples], scan_pts[1][:o.search_samples])
            v_rigid = (sm.mean + np.einsum("i,ikd->kd", cfit.b, sm.components[:len(cfit.b)])) @ cfit.rotation.T \
                + cfit.translation
            rigid_score = _fit_distance(scene, v_rigid, sm.faces, search_pts[0])
            # the share of the scan the rigid fit leaves farther than its last round's bound: on the
            # A-pose population <= 0.3 %, on scans in other postures 11-21 % (their arms and legs)
            far = float(np.mean(RayScene(v_rigid, sm.faces).closest_points(search_pts[0])["distance"] > FAR_MM))
        if rig is not None and (o.pose_limbs == "limbs" or far > o.limb_far_share):
            sched = _schedule(o.limb_rounds, bounds=(o.limb_bound_mm, FAR_MM), regularization=o.regularization,
                              anneal=o.anneal)
            arms = _arms_lowered(sm, rig, scene, search_pts, cfit, model_frame[2])
            a_score, afit, lp = _articulated_fit(sm, rig, scene, search_pts, cfit, sched, extra, o.shape_iterations,
                                                 pose=arms)
            if o.pose_limbs == "limbs" or a_score < (1.0 - o.limb_gain) * rigid_score:
                alignment += (f"; the limbs posed ({a_score:.1f} mm against {rigid_score:.1f} rigid; turned "
                              + ", ".join(f"{n} {d:.0f}" for n, d in lp.turn_deg.items() if d >= 5.0) + " deg)")
                score, cfit, limb_pose = a_score, afit, lp
    clock.stage("limbs")
    if not score <= o.max_alignment_mm:
        raise PredictionError(f"{scan_label}: cannot be aligned to the model: the best placement leaves the model "
                              f"{score:.0f} mm from the scan on average (at most {o.max_alignment_mm:.0f} mm); "
                              f"is it one whole standing body?")

    v_coarse = model.reconstruct(cfit.b) @ cfit.rotation.T + cfit.translation
    # 3. the model's shape and pose, from the coarse fit's landmarks (and the given ones)
    coarse_lms = dict(zip(all_anchors.names, all_anchors.positions(v_coarse, model.faces)))
    coarse_lms.update(given)
    from .mesh_io import Mesh
    work_scan = Mesh(V, F)
    if limb_pose is not None:
        # the limbs' posture carried to the full model: the coarse copy's skinning displacement,
        # read at every template vertex (refine.CoarseLevel.prolong); the refinement fits on from it
        from .person_fit import FitResult
        from .refine import CoarseLevel
        xc = sm.mean + np.einsum("i,ikd->kd", cfit.b, sm.components[:len(cfit.b)])
        disp = limb_pose.rig.pose(limb_pose.rotations, limb_pose.translations, vertices=xc) - xc
        level = CoarseLevel.of_template(model.mean, model.faces, o.search_vertices)
        x_full = model.reconstruct(cfit.b) + (disp if level is None else level.prolong(disp))
        ffit = ModelFit(b=cfit.b, rotation=cfit.rotation, translation=cfit.translation,
                        vertices=x_full @ cfit.rotation.T + cfit.translation, residual_rms=float("nan"))
        res = FitResult(fit=ffit, refined=None, residual={"articulation": "limbs"})
    elif o.model_fit == "symmetric":
        full = _CoarseModel(model.mean, model.components, model.variances, model.faces)
        fine = _schedule(o.model_iterations, bounds=(40.0, 10.0), regularization=o.regularization)
        _, ffit = _coarse_fit(full, scene, scan_pts, cfit.rotation, cfit.translation, fine,
                              (src, dst, o.given_weight) if given else None, b0=cfit.b,
                              shape_iterations=o.shape_iterations, score=False)
        from .person_fit import FitResult
        res = FitResult(fit=ffit, refined=None, residual={"articulation": "rigid"})
    else:
        res = fit_scan(model, work_scan, coarse_lms, articulation=o.articulation, iterations=o.model_iterations)
    v_model = res.fit.vertices
    clock.stage("model_fit")

    # 4. non-rigid refinement without landmark terms (the given ones kept)
    v_final = v_model
    weights = None
    if o.refine:
        if given:
            ga = all_anchors.subset(list(given))
            gt = snap_to_surface(scene, np.array([given[n] for n in ga.names]))
        else:
            ga = LandmarkAnchors(np.zeros(0, np.int64), np.zeros((0, 3)))
            gt = np.zeros((0, 3))
        sched = {} if o.refine_schedule == "full" else PRIOR_SMOOTHING
        sf = fit_surface(scene, v_model, model.faces, ga, gt,
                         surface_fit_options(iterations_per_stage=o.refine_steps_per_stage, **sched),
                         template_vertices=model.mean)
        v_final, weights = sf.vertices, sf.weights
    clock.stage("refine")

    # 5. landmarks off the fitted template, snapped to the scan; confidences
    anchors = all_anchors.subset(names)
    on_model = anchors.positions(v_model, model.faces)
    on_final = anchors.positions(v_final, model.faces)
    snapped = snap_to_surface(scene, on_final)
    snap_d = np.linalg.norm(snapped - on_final, axis=1)
    shift = np.linalg.norm(on_final - on_model, axis=1)
    hoods = _neighbourhoods(model, anchors, o.confidence_radius_mm)
    lms, conf = {}, {}
    for i, n in enumerate(names):
        if n in given:
            lms[n] = given[n] / scale
            conf[n] = 1.0
            continue
        matched = float(np.mean(weights[hoods[i]] > 0)) if weights is not None and len(hoods[i]) else 1.0
        c = matched * np.exp(-0.5 * (shift[i] / o.confidence_shift_mm) ** 2) \
            * np.exp(-0.5 * (snap_d[i] / o.confidence_snap_mm) ** 2)
        lms[n] = snapped[i] / scale
        conf[n] = float(np.clip(c, 0.0, 1.0))
    d = scene.closest_points(np.ascontiguousarray(v_final))["distance"]
    # the body's vertical in the scan frame: the model's up carried by the fitted (trunk) rotation
    up_scan = model_frame[2] @ np.asarray(res.fit.rotation).T
    up_scan = up_scan / np.linalg.norm(up_scan)
    up_name, tilt = _up_axis_name(up_scan)
    clock.stage("landmarks")
    return Prediction(landmarks=lms, confidence=conf, given=[n for n in names if n in given], units=units,
                      up_axis=up_name, tilt_deg=tilt, alignment=alignment,
                      fit_distance_mm=float(np.mean(d[np.isfinite(d)])), vertices=v_final / scale,
                      model_landmarks={n: snap_to_surface(scene, on_model[i:i + 1])[0] / scale
                                       for i, n in enumerate(names)},
                      articulation=res.residual.get("articulation", "rigid"),
                      seconds=clock.seconds())


# ----------------------------------------------------------------------------------- default model

def default_model_path(*, build_dir=None, samples=None, log=None):
    """The bundled default model: the project's own mannequin population (blend-samples/mannequins,
    made by blend-samples/make_mannequins.py) registered and built by the project's pipeline, the
    same way `./bodymodel demo` does, into BUILD/default-model/model.npz on first use (~10 s on 2
    cores) and reused after. BUILD: $BODYMODEL_BUILD_DIR and the samples $BODYMODEL_SAMPLES, both
    named by the launcher (the package knows no source tree)."""
    import os
    import shutil
    from pathlib import Path

    from .model_building import build_model
    from .pipeline import RegistrationOptions, find_scans, load_template, register_directory

    build_dir = build_dir or os.environ.get("BODYMODEL_BUILD_DIR")
    samples = samples or os.environ.get("BODYMODEL_SAMPLES")
    if not build_dir or not samples:
        raise FileNotFoundError("there is no default model here (it is built from the bundled sample "
                                "population when run through ./bodymodel); give a model file (--model "
                                "MODEL.npz, or the Model field beside Predict Landmarks in Blender)")
    build, samples = Path(build_dir), Path(samples)
    target = build / "default-model" / "model.npz"
    if target.is_file():
        return target
    if not (samples / "scans").is_dir():
        raise FileNotFoundError(f"no default model at {target} and no bundled mannequins at {samples} to build it "
                                f"from; give a model file (--model MODEL.npz, or the Model field beside Predict Landmarks in Blender)")
    scans = find_scans(samples / "scans")
    if log:
        log(f"building the default model from the {len(scans)} bundled mannequins into {target} (once)")
    work = target.parent / "register.tmp"
    shutil.rmtree(work, ignore_errors=True)
    summary = register_directory(load_template(scans[0]), scans, work, RegistrationOptions(), jobs=2)
    if summary.failed:
        raise RuntimeError(f"the default model could not be built: {summary.failed[0].error}")
    # with the mannequins' own limb postures in its components: the landmarks of a scan are
    # predicted from its surface alone, and the postures of the population are what that search
    # starts from (on the held-out mannequin with its arms lowered to the sides: arm landmarks
    # 5.5 mm mean with them, 16.8 with the limbs turned back to the template's posture)
    build_model(work, target, components=10, align="rigid", posture="registered")   # atomic write
    shutil.rmtree(work, ignore_errors=True)
    return target
