"""Body measurements on a mesh, defined from landmarks and the body's own frame (bpy-free, numpy).

    m = measure_body(vertices, faces, landmarks)     # {"stature": mm, "weight": kg, ...}

Every measurement is defined from the landmark set (core/landmarks.py) and the body frame of
core/correspondence_error.body_frame (origin between the lateral malleoli, up towards the vertex landmark,
left from acromion_r to acromion_l), so it works on any template, scan or model body that has
those landmarks, in any placement. Lengths are in the mesh's units (mm); weight in kg.

  stature           extent of the mesh along the body's up axis (floor = its lowest point).
  weight            |volume| x DENSITY_KG_PER_M3 (the volume by the divergence theorem about the
                    mesh's centroid; exact for a closed mesh, an estimate for one with holes).
  chest, waist, hip circumference as a tape measures it: the perimeter of the convex hull of the
                    plane section perpendicular to up at a landmark-defined height, the arms' and
                    hands' pieces of the section left out (a section piece belongs to an arm when
                    its centre is nearer the arm's landmark polyline acromion-olecranon-radial
                    styloid-dactylion than the trunk's axis). With s = suprasternale height and
                    a = the mean anterior superior iliac spine (ASIS) height:
                      chest at s - CHEST_DROP (s - a), or CHEST_BELOW_AXILLA (s - a) below the
                      armpits where they are lower (the highest section in which both arms are
                      pieces apart from the trunk), waist at s - WAIST_DROP (s - a);
                    with t = the mean trochanterion height: hip at t - HIP_DROP (a - t).
  inseam            crotch height above the floor: the lowest point of the mesh above the knees on
                    the vertical line through the middle of the trochanterions.
  arm_length        acromion -> olecranon -> radial styloid (over the elbow, as a tape runs), the
                    mean of both sides.
  shoulder_breadth  biacromial breadth: |acromion_l - acromion_r|.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

__all__ = ["MEASUREMENTS", "UNITS", "DENSITY_KG_PER_M3", "REQUIRED_LANDMARKS", "measure_body",
           "section_girth", "mesh_volume", "boundary_edge_count", "convex_hull_perimeter",
           "crotch_height", "body_heights", "format_measurements", "parse_measurements",
           "landmark_vertex_indices", "model_body_landmarks"]

MEASUREMENTS = ("stature", "weight", "chest", "waist", "hip", "inseam", "arm_length", "shoulder_breadth")
UNITS = {"weight": "kg"}            # every other measurement: the mesh's length unit (mm)
LABELS = {"stature": "Stature", "weight": "Weight", "chest": "Chest", "waist": "Waist", "hip": "Hip",
          "inseam": "Inseam", "arm_length": "Arm length", "shoulder_breadth": "Shoulders"}
DENSITY_KG_PER_M3 = 1010.0          # whole body, lungs at residual volume (~1.01 kg/L)
MM3_PER_M3 = 1e9

# heights of the girths, as fractions between landmark heights (see the module docstring)
CHEST_DROP = 0.30
CHEST_BELOW_AXILLA = 0.05
WAIST_DROP = 0.65
HIP_DROP = 0.40

REQUIRED_LANDMARKS = ("vertex", "sellion", "cervicale", "suprasternale", "acromion_l", "acromion_r",
                      "olecranon_l", "olecranon_r", "radial_styloid_l", "radial_styloid_r",
                      "dactylion_l", "dactylion_r", "asis_l", "asis_r", "trochanterion_l",
                      "trochanterion_r", "femoral_lateral_epicondyle_l", "femoral_lateral_epicondyle_r",
                      "lateral_malleolus_l", "lateral_malleolus_r")


def unit_of(name: str) -> str:
    return UNITS.get(name, "mm")


# ---------------------------------------------------------------------------------------- geometry
def mesh_volume(vertices, faces) -> float:
    """Signed volume of a triangle mesh (divergence theorem, tetrahedra from the centroid)."""
    V = np.asarray(vertices, np.float64)
    F = np.asarray(faces, np.int64)
    c = V.mean(axis=0)
    a, b, d = V[F[:, 0]] - c, V[F[:, 1]] - c, V[F[:, 2]] - c
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


def boundary_edge_count(faces) -> int:
    """Edges used by exactly one face (0 for a closed mesh)."""
    F = np.asarray(faces, np.int64)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(e, axis=0, return_counts=True)
    return int((counts == 1).sum())


def convex_hull_perimeter(points2d) -> float:
    """Perimeter of the convex hull of 2D points (monotone chain); 0 for fewer than 2 points."""
    P = np.unique(np.asarray(points2d, np.float64).reshape(-1, 2), axis=0)   # sorted by x, then y
    if len(P) < 2:
        return 0.0

    def half(pts):
        h = []
        for p in pts:
            while len(h) >= 2 and ((h[-1][0] - h[-2][0]) * (p[1] - h[-2][1])
                                   - (h[-1][1] - h[-2][1]) * (p[0] - h[-2][0])) <= 0:
                h.pop()
            h.append(p)
        return h

    hull = np.array(half(P)[:-1] + half(P[::-1])[:-1])
    return float(np.linalg.norm(hull - np.roll(hull, -1, axis=0), axis=1).sum())


def _plane_section(V, F, heights, h):
    """Segments of the section of the mesh with the plane height == h: (points (2s,3), piece id (2s,)).

    A piece is a connected run of segments (segments that share a mesh edge)."""
    d = heights[F] - h                                     # (m,3)
    pos = d > 0
    cut = pos.any(axis=1) & ~pos.all(axis=1)
    Fc, dc, pc = F[cut], d[cut], pos[cut]
    if not len(Fc):
        return np.zeros((0, 3)), np.zeros(0, np.int64)
    # the two crossing edges of every cut triangle: edges (0,1), (1,2), (2,0) whose ends differ in sign
    ends = np.array([[0, 1], [1, 2], [2, 0]])
    crosses = pc[:, ends[:, 0]] != pc[:, ends[:, 1]]     # (c,3), exactly two True per row
    which = np.argsort(~crosses, axis=1, kind="stable")[:, :2]
    ia = np.take_along_axis(Fc, ends[which, 0], axis=1)   # (c,2) vertex a of each crossing edge
    ib = np.take_along_axis(Fc, ends[which, 1], axis=1)
    da = heights[ia] - h
    db = heights[ib] - h
    t = da / (da - db)
    pts = V[ia] + t[..., None] * (V[ib] - V[ia])          # (c,2,3)
    # pieces: connected components over the crossing edges (an edge = its sorted vertex pair)
    key = np.minimum(ia, ib) * (len(V) + 1) + np.maximum(ia, ib)
    uniq, inv = np.unique(key.ravel(), return_inverse=True)
    inv = inv.reshape(-1, 2)
    roots = _components(len(uniq), inv)
    return pts.reshape(-1, 3), roots[inv.ravel()]


def _components(n, pairs):
    """Connected-component label (n,) of n nodes joined by pairs (p,2): scipy's when present."""
    try:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
    except ImportError:   # e.g. a Blender without scipy: union-find
        parent = np.arange(n)

        def find(x):
            root = x
            while parent[root] != root:
                root = parent[root]
            while parent[x] != root:
                parent[x], x = root, parent[x]
            return root

        for a, b in pairs:
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[ra] = rb
        return np.array([find(i) for i in range(n)])
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]


def _dist_to_polyline(P, pts):
    d = np.full(len(P), np.inf)
    for a, b in zip(pts[:-1], pts[1:]):
        ab = b - a
        t = np.clip(((P - a) @ ab) / max(float(ab @ ab), 1e-30), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(P - (a + t[:, None] * ab), axis=1))
    return d


@dataclass
class BodyGeometry:
    """A mesh with its landmarks in the body frame (built once per measurement set)."""
    V: np.ndarray           # (k,3) vertices
    F: np.ndarray           # (m,3) faces
    L: dict                 # landmarks
    origin: np.ndarray
    R: np.ndarray           # rows: left, front, up
    h: np.ndarray           # (k,) height of every vertex along up

    @classmethod
    def of(cls, vertices, faces, landmarks) -> "BodyGeometry":
        from .correspondence_error import body_frame
        missing = [n for n in REQUIRED_LANDMARKS if n not in landmarks]
        if missing:
            raise ValueError("measurements need the landmarks " + ", ".join(missing)
                             + " (core/landmarks.py has the set)")
        V = np.asarray(vertices, np.float64)
        F = np.asarray(faces, np.int64).reshape(-1, 3)
        L = {k: np.asarray(v, np.float64) for k, v in landmarks.items()}
        origin, R = body_frame(L)
        return cls(V=V, F=F, L=L, origin=origin, R=R, h=(V - origin) @ R[2])

    def height(self, name) -> float:
        return float((self.L[name] - self.origin) @ self.R[2])

    def mean_height(self, stem) -> float:
        return 0.5 * (self.height(stem + "_l") + self.height(stem + "_r"))


def body_heights(geo: BodyGeometry) -> dict:
    """Heights (along up, from the frame's origin) of the chest, waist and hip sections."""
    s, a, t = geo.height("suprasternale"), geo.mean_height("asis"), geo.mean_height("trochanterion")
    waist = s - WAIST_DROP * (s - a)
    axilla = axilla_height(geo, waist)
    chest = s - CHEST_DROP * (s - a)
    if np.isfinite(axilla):   # a low armpit: the tape goes under it
        chest = min(chest, axilla - CHEST_BELOW_AXILLA * (s - a))
    return {"axilla": axilla, "chest": chest, "waist": waist,
            "hip": t - HIP_DROP * (a - t)}


def _trunk_section(geo: BodyGeometry, height: float):
    """The section at `height`: (trunk and legs' points (n,3), sides whose arm is a separate piece)."""
    pts, piece = _plane_section(geo.V, geo.F, geo.h, height)
    if not len(pts):
        return pts, set()
    L = geo.L
    up = geo.R[2]
    # the trunk's axis: mid-acromion to mid-trochanterion
    top = 0.5 * (L["acromion_l"] + L["acromion_r"])
    bottom = 0.5 * (L["trochanterion_l"] + L["trochanterion_r"])
    arms = {s: [L[n + s] for n in ("acromion", "olecranon", "radial_styloid", "dactylion")] for s in ("_l", "_r")}
    labels = np.unique(piece)
    sums = np.zeros((labels.max() + 1, 3))
    np.add.at(sums, piece, pts)
    counts = np.bincount(piece, minlength=labels.max() + 1)
    centres = sums[labels] / counts[labels, None]
    axis_pts = bottom + ((centres - bottom) @ up)[:, None] * up
    d_trunk = np.linalg.norm(centres - axis_pts, axis=1)
    d_arm = {s: _dist_to_polyline(centres, arm) for s, arm in arms.items()}
    is_arm = np.minimum(d_arm["_l"], d_arm["_r"]) < d_trunk
    sides = {s for s in arms if np.any(is_arm & (d_arm[s] <= d_arm["_r" if s == "_l" else "_l"]))}
    keep = ~is_arm[np.searchsorted(labels, piece)]
    return pts[keep], sides


def section_girth(geo: BodyGeometry, height: float) -> float:
    """Convex-hull perimeter of the trunk's (and legs') section at `height` (arms left out)."""
    pts, _ = _trunk_section(geo, height)
    if not len(pts):
        return 0.0
    return convex_hull_perimeter((pts - geo.origin) @ geo.R[:2].T)


def axilla_height(geo: BodyGeometry, low: float, tol: float = 0.5) -> float:
    """The highest height below the acromia at which both arms are pieces of the section apart from
    the trunk (the armpits), by bisection from `low` (where they are apart) up; NaN if they never are."""
    high = min(geo.height("acromion_l"), geo.height("acromion_r"))
    hf = geo.h[geo.F]
    band = (hf.max(axis=1) >= low) & (hf.min(axis=1) <= high)      # only the faces the search can cut
    geo = dataclasses.replace(geo, F=geo.F[band])
    if _trunk_section(geo, low)[1] != {"_l", "_r"}:
        return float("nan")
    while high - low > tol:
        mid = 0.5 * (low + high)
        if _trunk_section(geo, mid)[1] == {"_l", "_r"}:
            low = mid
        else:
            high = mid
    return low


def crotch_height(geo: BodyGeometry) -> float:
    """Height above the floor of the lowest mesh point above the knees on the vertical line
    through the middle of the trochanterions (NaN when the line misses the mesh there)."""
    L = geo.L
    mid = 0.5 * (L["trochanterion_l"] + L["trochanterion_r"])
    q = (geo.V - geo.origin) @ geo.R[:2].T - (mid - geo.origin) @ geo.R[:2].T     # (k,2) about the line
    a, b, c = q[geo.F[:, 0]], q[geo.F[:, 1]], q[geo.F[:, 2]]
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])
    ok = np.abs(det) > 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        u = ((b[:, 0]) * (c[:, 1]) - (c[:, 0]) * (b[:, 1])) / det        # weight of a at the origin
        v = ((c[:, 0]) * (a[:, 1]) - (a[:, 0]) * (c[:, 1])) / det
        w = 1.0 - u - v
        # a little slack: a line through an edge or a vertex (a symmetric body's midline) must not
        # slip between the faces that share it by rounding
        inside = ok & (u >= -1e-9) & (v >= -1e-9) & (w >= -1e-9)
    hh = geo.h[geo.F][inside]
    hit = u[inside] * hh[:, 0] + v[inside] * hh[:, 1] + w[inside] * hh[:, 2]
    knee = geo.mean_height("femoral_lateral_epicondyle")
    hit = hit[hit > knee]
    if not len(hit):
        return float("nan")
    return float(hit.min() - geo.h.min())


def measure_body(vertices, faces, landmarks, *, which=MEASUREMENTS) -> dict:
    """The measurements (module docstring) of a body mesh: {name: value}, mm and kg."""
    geo = BodyGeometry.of(vertices, faces, landmarks)
    L = geo.L
    out = {}
    heights = None
    for name in which:
        if name == "stature":
            out[name] = float(geo.h.max() - geo.h.min())
        elif name == "weight":
            out[name] = abs(mesh_volume(geo.V, geo.F)) / MM3_PER_M3 * DENSITY_KG_PER_M3
        elif name in ("chest", "waist", "hip"):
            heights = heights or body_heights(geo)
            out[name] = section_girth(geo, heights[name])
        elif name == "inseam":
            out[name] = crotch_height(geo)
        elif name == "arm_length":
            out[name] = float(np.mean([np.linalg.norm(L["acromion" + s] - L["olecranon" + s])
                                       + np.linalg.norm(L["olecranon" + s] - L["radial_styloid" + s])
                                       for s in ("_l", "_r")]))
        elif name == "shoulder_breadth":
            out[name] = float(np.linalg.norm(L["acromion_l"] - L["acromion_r"]))
        else:
            raise ValueError(f"unknown measurement {name!r}; the measurements are {', '.join(MEASUREMENTS)}")
    return out


# ------------------------------------------------------------------------------ landmarks of a model
def landmark_vertex_indices(model) -> dict:
    """{landmark name: vertex index} on the model's topology (build-model stores the template's
    vertex nearest each landmark; older files: the mean's vertex nearest the template landmark)."""
    names = list(model.landmark_names or [])
    if not names:
        raise ValueError("the model has no landmarks, so its bodies cannot be measured; rebuild it "
                         "from a register output with template landmarks")
    lv = (model.extras or {}).get("landmark_vertices")
    if lv is not None and len(lv) == len(names):
        idx = np.asarray(lv, np.int64)
    else:
        tl = np.asarray(model.template_landmarks, np.float64)
        mean = np.asarray(model.mean, np.float64)
        idx = np.array([int(np.argmin(np.sum((mean - p) ** 2, axis=1))) for p in tl], np.int64)
    return dict(zip(names, idx.tolist()))


def model_body_landmarks(indices: dict, vertices) -> dict:
    V = np.asarray(vertices)
    return {n: V[i] for n, i in indices.items()}


# ------------------------------------------------------------------------------------- text in/out
def format_measurements(values: dict, digits: int = 0) -> str:
    parts = []
    for n in MEASUREMENTS:
        if n in values and values[n] is not None and np.isfinite(values[n]):
            u = unit_of(n)
            parts.append(f"{n} {values[n]:.{1 if u == 'kg' else digits}f} {u}")
    return ", ".join(parts)


def parse_measurements(text: str) -> dict:
    """'stature=1800,waist=900,weight=80' -> {name: float} (mm, weight in kg); a clear error else."""
    out = {}
    for item in (t.strip() for t in str(text).split(",")):
        if not item:
            continue
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep:
            raise ValueError(f"measurement {item!r} has no value; write name=value, e.g. stature=1800")
        if name not in MEASUREMENTS:
            raise ValueError(f"unknown measurement {name!r}; the measurements are {', '.join(MEASUREMENTS)}")
        try:
            v = float(value)
        except ValueError:
            raise ValueError(f"measurement {name}: {value.strip()!r} is not a number") from None
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"measurement {name}: {v} must be a positive number ({unit_of(name)})")
        if name in out:
            raise ValueError(f"measurement {name} is given twice")
        out[name] = v
    if not out:
        raise ValueError("no measurements given; write e.g. stature=1800,waist=900")
    return out


# ------------------------------------------------------------------- measurements of a model's bodies
class ModelBodyMeasurer:
    """Measures bodies x = mean + P b of a model: measurer(b) -> {name: value}."""

    def __init__(self, model, indices: dict | None = None):
        """indices: {landmark: vertex} (default: landmark_vertex_indices(model))."""
        if "cage_face_vertices" in (model.extras or {}):
            raise ValueError("measurements are defined on triangle models; this model's shape keys "
                             "live on a subdivision cage")
        self.model = model
        self.indices = dict(indices) if indices is not None else landmark_vertex_indices(model)
        missing = [n for n in REQUIRED_LANDMARKS if n not in self.indices]
        if missing:
            raise ValueError("the model lacks the landmarks " + ", ".join(missing)
                             + ", which the measurements are defined by")
        self.faces = np.asarray(model.faces, np.int64)

    def vertices(self, b) -> np.ndarray:
        """mean + sum_j b_j P_j (any model with mean and components: a BodyModelData or alike)."""
        b = np.asarray(b, np.float64).reshape(-1)
        return np.asarray(self.model.mean, np.float64) + np.tensordot(
            b, np.asarray(self.model.components, np.float64)[: b.size], axes=1)

    def measure_vertices(self, vertices, which=MEASUREMENTS) -> dict:
        return measure_body(vertices, self.faces, model_body_landmarks(self.indices, vertices), which=which)

    def __call__(self, b, which=MEASUREMENTS) -> dict:
        return self.measure_vertices(self.vertices(b), which)


# --------------------------------------------------- the population's joint Gaussian of (measurements, b)
_EXTRAS = ("measurement_names", "measurement_mean", "measurement_cov", "measurement_cross_cov",
           "measurement_range", "measurement_density")


@dataclass
class MeasurementModel:
    """Joint Gaussian of the measurements m and the shape coefficients b of a model's population.

    b has mean 0 and covariance diag(variances) (the PCA's), m has mean `mean` and covariance
    `cov`, Cov(m, b) = `cross` (m,t). `low`/`high`: the population's range of each measurement.
    source: "population" (measured on the model's training shapes, stored in the model file) or
    "linearised prior" (older files: m linearised about the mean under b ~ N(0, diag(variances)),
    range = mean +- 2 sd)."""
    names: tuple
    mean: np.ndarray
    cov: np.ndarray
    cross: np.ndarray
    variances: np.ndarray
    low: np.ndarray
    high: np.ndarray
    density: float = DENSITY_KG_PER_M3
    source: str = "population"

    # ---- construction
    @classmethod
    def from_population(cls, measured: np.ndarray, coefficients: np.ndarray, variances, names=MEASUREMENTS):
        """From the measurements (N,m) of N bodies and their coefficients (N,t)."""
        Mv = np.asarray(measured, np.float64)
        B = np.asarray(coefficients, np.float64)
        if Mv.shape[0] != B.shape[0] or Mv.shape[0] < 2:
            raise ValueError(f"a measurement model needs at least 2 bodies with coefficients; got "
                             f"{Mv.shape[0]} measured and {B.shape[0]} coefficient rows")
        if not np.all(np.isfinite(Mv)):
            bad = [names[j] for j in range(Mv.shape[1]) if not np.all(np.isfinite(Mv[:, j]))]
            raise ValueError("the measurements " + ", ".join(bad) + " could not be taken on every "
                             "body of the population (a landmark off the body, or a section missing)")
        mu = Mv.mean(axis=0)
        D = Mv - mu
        n = Mv.shape[0]
        return cls(names=tuple(names), mean=mu, cov=D.T @ D / n, cross=D.T @ B / n,
                   variances=np.asarray(variances, np.float64)[: B.shape[1]].copy(),
                   low=Mv.min(axis=0), high=Mv.max(axis=0))

    @classmethod
    def linearised(cls, measurer: "ModelBodyMeasurer", names=MEASUREMENTS):
        """The model's own prior, measurements linearised about the mean (central differences at
        +-1 sd of each component)."""
        var = np.asarray(measurer.model.variances, np.float64)
        t = len(var)
        m0 = measurer(np.zeros(t), names)
        J = np.zeros((len(names), t))
        for j in range(t):
            sd = np.sqrt(max(var[j], 0.0))
            if sd == 0:
                continue
            e = np.zeros(t)
            e[j] = sd
            mp, mm = measurer(e, names), measurer(-e, names)
            J[:, j] = [(mp[n] - mm[n]) / (2 * sd) for n in names]
        mu = np.array([m0[n] for n in names])
        cov = (J * var) @ J.T
        sd_m = np.sqrt(np.diag(cov))
        return cls(names=tuple(names), mean=mu, cov=cov, cross=J * var, variances=var,
                   low=mu - 2 * sd_m, high=mu + 2 * sd_m, source="linearised prior")

    def to_extras(self) -> dict:
        return {"measurement_names": np.array(self.names, dtype=np.str_),
                "measurement_mean": self.mean, "measurement_cov": self.cov,
                "measurement_cross_cov": self.cross, "measurement_range": np.stack([self.low, self.high]),
                "measurement_density": np.array(float(self.density))}

    @classmethod
    def from_extras(cls, extras: dict, variances, where: str = "the model"):
        """The stored Gaussian, or None when the model file has none (files before measurements)."""
        if "measurement_names" not in extras:
            return None
        missing = [k for k in _EXTRAS if k not in extras]
        if missing:
            raise ValueError(f"{where}: the stored measurement model lacks " + ", ".join(missing))
        names = tuple(str(n) for n in np.asarray(extras["measurement_names"]).reshape(-1))
        m = len(names)
        var = np.asarray(variances, np.float64)
        cross = np.asarray(extras["measurement_cross_cov"], np.float64)
        cov = np.asarray(extras["measurement_cov"], np.float64)
        rng = np.asarray(extras["measurement_range"], np.float64)
        mean = np.asarray(extras["measurement_mean"], np.float64).reshape(-1)
        if cov.shape != (m, m) or mean.shape != (m,) or rng.shape != (2, m) or cross.ndim != 2 \
                or cross.shape[0] != m or cross.shape[1] > len(var):
            raise ValueError(f"{where}: the stored measurement model's arrays do not fit its {m} "
                             f"measurements and {len(var)} components")
        return cls(names=names, mean=mean, cov=cov, cross=cross, variances=var[: cross.shape[1]],
                   low=rng[0], high=rng[1], density=float(extras["measurement_density"]))

    # ---- use
    def index(self, name) -> int:
        if name not in self.names:
            raise ValueError(f"unknown measurement {name!r}; the model has {', '.join(self.names)}")
        return self.names.index(name)

    def conditional(self, given: dict, ridge: float = 1e-4):
        """(b (t,), {free name: expected value}) given some measurements: the conditional mean
        of the joint Gaussian (a small ridge, relative to each variance, keeps it well posed)."""
        g = [self.index(n) for n in given]
        f = [j for j in range(len(self.names)) if j not in g]
        r = np.array([given[n] for n in given], np.float64) - self.mean[g]
        S = self.cov[np.ix_(g, g)]
        S = S + ridge * np.diag(np.diag(S)) + 1e-12 * np.eye(len(g))
        w = np.linalg.solve(S, r)
        b = self.cross[g].T @ w
        free = self.mean[f] + self.cov[np.ix_(f, g)] @ w
        return b, {self.names[j]: float(v) for j, v in zip(f, free)}

    def slopes(self) -> np.ndarray:
        """d m / d b (m,t) of the population's linear regression (b's are uncorrelated)."""
        v = np.where(self.variances > 0, self.variances, np.inf)
        return self.cross / v

    def correlations(self) -> np.ndarray:
        """Pearson r (m,t) of every measurement with every coefficient in the population."""
        sd_m = np.sqrt(np.maximum(np.diag(self.cov), 1e-300))
        sd_b = np.sqrt(np.maximum(self.variances, 1e-300))
        return self.cross / sd_m[:, None] / sd_b[None, :]

    def in_range(self, name, value, slack: float = 0.0) -> bool:
        j = self.index(name)
        span = self.high[j] - self.low[j]
        return bool(self.low[j] - slack * span <= value <= self.high[j] + slack * span)


def population_measurement_model(model, coefficients) -> MeasurementModel:
    """The joint Gaussian of the model's training population: each body as the model gives it
    (mean + P b_i, so measurements and coefficients agree) measured, with its b_i."""
    measurer = ModelBodyMeasurer(model)
    B = np.asarray(coefficients, np.float64)
    rows = []
    for b in B:
        m = measurer(b)
        rows.append([m[n] for n in MEASUREMENTS])
    return MeasurementModel.from_population(np.array(rows), B, model.variances)


def measurement_model(model, where: str = "the model") -> MeasurementModel:
    """The model file's measurement model, or the linearised prior for files without one."""
    stored = MeasurementModel.from_extras(model.extras or {}, model.variances, where)
    if stored is not None:
        return stored
    return MeasurementModel.linearised(ModelBodyMeasurer(model))
