"""Non-rigid refinement of a registration: optimal-step non-rigid ICP (checked wrapper of the native core).

    scene = RayScene(scan.vertices, scan.faces)
    lm = LandmarkAnchors.on_mesh(template_vertices, template_faces, template_landmark_points)
    res = refine_nicp(scene, start, template_faces, lm, scan_landmark_points)
    res.vertices, res.weights, res.matched_fraction

`start` is the shape the refinement starts from and is regularised against (the TPS-warped
template, or a model fit); the energy, the stiffness schedule and the matching rules (closest
compatible scan point, no matches on a hole's rim, normal-angle and cone rejection) are documented
in the native ``nonrigid_icp.hpp``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .correspondence import RayScene, _faces, _points
from .surface_points import SurfacePoints, closest_surface_points


def _lib():
    from .native import lib
    return lib


# Stiffness schedules (alpha per stage, decreasing, in a frame where the start shape's diagonal is 1).
# Each stage costs one sparse factorisation (~0.21 s on a 13k-vertex template). Measured on the shared
# population (bench/ACCURACY.md; mean correspondence error, s per scan on 2 cores):
#   one pass, (30,10,5,3,2): 11.35 mm; (30,10,5,2): 11.80 mm;
#   with 2 model-prior rounds: (30,10,5,3,2) + prior (10,5,3,2): 10.10 mm, 2.14 s per scan;
#   (30,10,5,2) + prior (5,2): 10.38 mm, 1.50 s per scan; one stage per prior round: 10.6 mm.
# So a single pass keeps the five stages, and when model-prior rounds follow (they make up for
# most of the difference) round 1 and the rounds take the shorter schedules.
DEFAULT_STIFFNESS = tuple(_lib().NonrigidIcpOptions().stiffness)   # (30, 10, 5, 3, 2): nonrigid_icp.hpp
ROUND_ONE_STIFFNESS = (30.0, 10.0, 5.0, 2.0)
PRIOR_STIFFNESS = (5.0, 2.0)


def parse_stiffness(text: str) -> tuple:
    """'30,10,5,2' -> (30.0, 10.0, 5.0, 2.0): a schedule of numbers > 0, each below the one before."""
    try:
        values = tuple(float(x) for x in str(text).split(",") if x.strip())
    except ValueError:
        raise ValueError(f"a stiffness schedule is numbers separated by commas, e.g. 30,10,5,2; got {text!r}") from None
    nicp_options(stiffness=values)
    return values


NICP_FIELDS = ("stiffness", "iterations_per_stage", "tolerance", "gamma", "landmark_weight", "landmark_decay",
               "max_distance", "max_normal_angle_deg", "reject_boundary", "cone_deg", "cone_min_distance",
               "initial_target_stages", "threads")


def nicp_options(**overrides):
    """The native NonrigidIcpOptions with its defaults (nonrigid_icp.hpp), any of NICP_FIELDS
    overridden, checked: a ValueError names the first option that cannot work."""
    o = _lib().NonrigidIcpOptions()
    for key, value in overrides.items():
        if key not in NICP_FIELDS:
            raise ValueError(f"unknown non-rigid ICP option {key!r}; use one of {', '.join(NICP_FIELDS)}")
        if key == "stiffness":
            value = [float(v) for v in value]
        setattr(o, key, value)
    o.check()
    return o


@dataclass(frozen=True)
class LandmarkAnchors(SurfacePoints):
    """Template landmarks as named surface points (face, barycentric) of the template's faces."""
    names: tuple = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        names = tuple(str(n) for n in self.names) if len(self.names) else tuple(str(i) for i in range(len(self)))
        if len(names) != len(self):
            raise ValueError(f"{len(names)} landmark names for {len(self)} anchors; give one name each.")
        object.__setattr__(self, "names", names)

    @classmethod
    def on_mesh(cls, vertices, faces, points, names=None) -> "LandmarkAnchors":
        v = _points("template vertices", vertices)
        f = _faces("template faces", faces, v.shape[0])
        p = _points("template landmarks", points, allow_empty=True)
        where, _ = closest_surface_points(p, v, f)
        return cls(where.face, where.bary, tuple(names) if names is not None else ())

    def subset(self, names) -> "LandmarkAnchors":
        idx = [self.names.index(n) for n in names]
        return LandmarkAnchors(self.face[idx], self.bary[idx], tuple(names))


def snap_to_surface(scene: RayScene, points) -> np.ndarray:
    """Closest scan-surface points of landmark positions (L,3): the template anchors lie on the
    template's surface, so the targets they are pulled to must lie on the scan's (a landmark a
    little off its surface would otherwise bend the template, even onto itself)."""
    p = _points("landmarks", points, allow_empty=True)
    if p.shape[0] == 0:
        return p
    native_scene = getattr(scene, "_native", scene)
    cp = native_scene.closest_points(p, float("inf"), 0)
    found = np.asarray(cp["found"], bool)
    return np.where(found[:, None], np.nan_to_num(cp["points"]), p)


@dataclass
class NicpResult:
    vertices: np.ndarray
    weights: np.ndarray
    distance: np.ndarray
    iterations: list
    matched_fraction: float
    seconds: dict = field(default_factory=dict)


def refine_nicp(scene: RayScene, start, faces, anchors: LandmarkAnchors, landmark_targets,
                options=None, *, rest=None, prior_weights=None, initial_targets=None,
                initial_weights=None) -> NicpResult:
    """Non-rigid ICP of `start` (k,3) (template topology `faces`) onto the scan of `scene`.

    rest: the shape the stiffness is measured against (None: start itself); pass the template's
    own vertices so that the TPS's distortion is not taken as free (Amberg's formulation).
    """
    options = nicp_options() if options is None else options
    s = _points("start shape", start)
    k = s.shape[0]
    f = _faces("template faces", faces, k)
    t = _points("landmark targets", landmark_targets, rows=len(anchors), allow_empty=True)
    r = np.zeros((0, 3)) if rest is None else _points("rest shape", rest, rows=k)
    pw = np.zeros(0) if prior_weights is None else np.ascontiguousarray(prior_weights, dtype=np.float64)
    if pw.size not in (0, k):
        raise ValueError(f"prior weights: {pw.size} values for {k} template vertices")
    if initial_targets is None:
        it, iw = np.zeros((0, 3)), np.zeros(0)
    else:
        it = _points("initial targets", initial_targets, rows=k)
        iw = np.ones(k) if initial_weights is None else np.ascontiguousarray(initial_weights, dtype=np.float64)
        if iw.shape != (k,):
            raise ValueError(f"initial weights: shape {iw.shape}, expected ({k},)")
    native_scene = getattr(scene, "_native", scene)
    d = _lib().nonrigid_icp(native_scene, s, r, f, np.ascontiguousarray(anchors.face, np.int32),
                            np.ascontiguousarray(anchors.bary, np.float64), t, pw, it, iw, options)
    return NicpResult(vertices=d["vertices"], weights=d["weights"], distance=d["distance"],
                      iterations=list(d["iterations"]), matched_fraction=float(d["matched_fraction"]),
                      seconds={"match_s": d["seconds_match"], "factorize_s": d["seconds_factorize"],
                               "solve_s": d["seconds_solve"]})


# ---------------------------------------------------------------------------------------------
# Smooth surface fit (native surface_fit.hpp): the default refinement. Its options are the native
# struct itself (one place for the defaults: the header), built here with keyword overrides.
# ---------------------------------------------------------------------------------------------
SURFACE_FIT_FIELDS = ("smoothing", "max_distance", "normal_scale", "iterations_per_stage", "max_normal_angle_deg", "normal_weight",
                      "reverse_weight", "reverse_samples", "landmark_weight", "landmark_decay",
                      "reject_boundary", "threads")


# Model-prior rounds start from a model fit that is already close: the surface fit's last four
# stages refine it, with a match bound that shrinks with them (normal_scale () = the bound's).
PRIOR_SMOOTHING = {"smoothing": (0.025, 0.018, 0.013, 0.009), "max_distance": (0.008, 0.0063, 0.005, 0.004),
                   "normal_scale": ()}


def surface_fit_options(**overrides):
    """The native SurfaceFitOptions with its defaults, and any of SURFACE_FIT_FIELDS overridden."""
    o = _lib().SurfaceFitOptions()
    for key, value in overrides.items():
        if key not in SURFACE_FIT_FIELDS:
            raise ValueError(f"unknown surface-fit option {key!r}; use one of {', '.join(SURFACE_FIT_FIELDS)}")
        if key in ("smoothing", "max_distance", "normal_scale"):
            value = [float(v) for v in value]
        setattr(o, key, value)
    return o


@dataclass
class SurfaceFitResult:
    vertices: np.ndarray
    weights: np.ndarray
    distance: np.ndarray
    matched_fraction: float
    reverse_matched_fraction: float
    steps: int
    seconds: dict = field(default_factory=dict)


def fit_surface(scene: RayScene, start, faces, anchors: LandmarkAnchors, landmark_targets, options=None, *,
                template_vertices=None) -> SurfaceFitResult:
    """Smooth non-rigid fit of `start` (k,3) (template topology `faces`) onto the scan of `scene`:
    thin-plate regularised displacement, matches in both directions, landmarks annealed
    (native surface_fit.hpp). options: surface_fit_options(...) or None for the defaults.

    template_vertices (the template's own (k,3), whose faces these are): coarse to fine: the
    stages smoother than COARSE_SMOOTHING run on a decimated copy of the template (CoarseLevel,
    built once per template), their displacement is carried to every vertex, and the detailed
    stages run on the template itself: the same schedule at about half the cost."""
    o = options if options is not None else surface_fit_options()
    if template_vertices is not None:
        coarse_stages = sum(1 for v in o.smoothing if v >= COARSE_SMOOTHING)
        if 0 < coarse_stages < len(o.smoothing):
            level = CoarseLevel.of_template(template_vertices, faces)
            if level is not None:
                return _fit_coarse_to_fine(level, scene, start, faces, anchors, landmark_targets, o, coarse_stages)
    return _fit_one_level(scene, start, faces, anchors, landmark_targets, o)


def _stages(o, first: int, last: int):
    """A copy of the options with stages first..last-1 of the schedule."""
    per_stage = ("smoothing", "max_distance", "normal_scale")
    sub = surface_fit_options(**{k: getattr(o, k) for k in SURFACE_FIT_FIELDS if k not in per_stage})
    for k in per_stage:
        v = list(getattr(o, k))
        setattr(sub, k, v if len(v) <= 1 else v[first:last])
    return sub


def _fit_coarse_to_fine(level, scene, start, faces, anchors, landmark_targets, o, coarse_stages) -> SurfaceFitResult:
    s = _points("start shape", start)
    # the scan's side of the fit (its welded faces, rims, normals, areas, sample curve) made once
    # for both levels: ~0.8 s on a 1M-vertex scan
    surface = _lib().scan_surface(getattr(scene, "_native", scene), o.threads)
    coarse_start = level.restrict(s)
    coarse = _fit_one_level(scene, coarse_start, level.faces, level.anchors(anchors), landmark_targets,
                            _stages(o, 0, coarse_stages), surface)
    fine_start = s + level.prolong(coarse.vertices - coarse_start)
    fine = _fit_one_level(scene, fine_start, faces, anchors, landmark_targets,
                          _stages(o, coarse_stages, len(o.smoothing)), surface)
    fine.steps += coarse.steps
    fine.seconds = {k: fine.seconds[k] + coarse.seconds[k] for k in fine.seconds}
    fine.seconds["coarse_vertices"] = int(len(coarse_start))
    return fine


def _fit_one_level(scene: RayScene, start, faces, anchors: LandmarkAnchors, landmark_targets, options,
                   surface=None) -> SurfaceFitResult:
    s = _points("start shape", start)
    f = _faces("template faces", faces, s.shape[0])
    t = _points("landmark targets", landmark_targets, rows=len(anchors), allow_empty=True)
    native_scene = getattr(scene, "_native", scene)
    r = _lib().fit_surface(native_scene, s, f, np.ascontiguousarray(anchors.face, np.int32),
                           np.ascontiguousarray(anchors.bary, np.float64), t, options, surface)
    return SurfaceFitResult(vertices=np.asarray(r.vertices), weights=np.asarray(r.weights),
                            distance=np.asarray(r.distance), matched_fraction=float(r.matched_fraction),
                            reverse_matched_fraction=float(r.reverse_matched_fraction), steps=int(r.steps),
                            seconds={"match_s": r.seconds_match, "factorize_s": r.seconds_factorize,
                                     "solve_s": r.seconds_solve})


# Stages at least this smooth (a fraction of the body's diagonal, ~38 mm on a body) run on the
# coarse level: a template decimated to a quarter of its vertices (edges ~25 mm on a 12.5k-vertex
# body) still holds a displacement that smooth (the fit's floor of two edge lengths, ~0.026, is
# about its finest stage there). Measured on the shared population (bench/ACCURACY.md): one level
# 11.32 mm, stages >= 0.03 coarse 11.23 mm, >= 0.02 11.24 mm at 0.78x the time, >= 0.015 11.37 mm.
COARSE_SMOOTHING = 0.02
COARSE_FRACTION = 0.25
COARSE_MIN_VERTICES = 1500
_LEVELS: dict = {}
_LEVELS_LOCK = __import__("threading").Lock()


@dataclass
class CoarseLevel:
    """A decimated copy of a template and the two barycentric maps between them."""
    vertices: np.ndarray        # (c,3) the coarse template
    faces: np.ndarray           # (m,3)
    coarse_on_fine: SurfacePoints   # each coarse vertex on the template
    fine_on_coarse: SurfacePoints   # each template vertex on the coarse one
    template_vertices: np.ndarray
    template_faces: np.ndarray

    @classmethod
    def of_template(cls, vertices, faces, n_vertices: int | None = None) -> "CoarseLevel | None":
        """The template's coarse level (built once, shared by every scan of a run), or None when
        the template is already too coarse for one. n_vertices: the coarse level's size (default a
        COARSE_FRACTION of the template's, at least COARSE_MIN_VERTICES); None also when the
        template has no more than that."""
        import hashlib
        V = np.ascontiguousarray(vertices, np.float64)
        F = np.ascontiguousarray(faces, np.int32)
        if n_vertices is None:
            target = int(len(V) * COARSE_FRACTION)
            if target < COARSE_MIN_VERTICES:
                return None
        else:
            target = int(n_vertices)
            if target >= len(V):
                return None
        key = hashlib.sha1(V.tobytes() + F.tobytes()).hexdigest() + f":{target}"
        with _LEVELS_LOCK:
            level = _LEVELS.get(key)
            if level is None:
                d = _lib().decimate(V, F, target)
                CV, CF = np.ascontiguousarray(d["vertices"], np.float64), np.ascontiguousarray(d["faces"], np.int32)
                level = _LEVELS[key] = cls(vertices=CV, faces=CF,
                                           coarse_on_fine=closest_surface_points(CV, V, F)[0],
                                           fine_on_coarse=closest_surface_points(V, CV, CF)[0],
                                           template_vertices=V, template_faces=F)
                while len(_LEVELS) > 4:
                    _LEVELS.pop(next(iter(_LEVELS)))
        return level

    def restrict(self, fine_values) -> np.ndarray:
        """Per-vertex values (k,3) of the template read at the coarse vertices (c,3)."""
        return np.ascontiguousarray(self.coarse_on_fine.positions(fine_values, self.template_faces))

    def prolong(self, coarse_values) -> np.ndarray:
        """Per-vertex values (c,3) of the coarse template read at the template's vertices (k,3)."""
        return np.ascontiguousarray(self.fine_on_coarse.positions(coarse_values, self.faces))

    def anchors(self, anchors: LandmarkAnchors) -> LandmarkAnchors:
        """The template's landmark anchors placed on the coarse template."""
        points = anchors.positions(self.template_vertices, self.template_faces)
        return LandmarkAnchors.on_mesh(self.vertices, self.faces, points, anchors.names)
