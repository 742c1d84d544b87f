"""Catmull-Clark subdivision templates: a light polygon cage shown through subdivision (bpy-free).

    cage = read_cage("template_cage.obj")                  # polygons kept (quads, mixed)
    sd = SubdivisionSurface(cage, level=2)                 # OpenSubdiv Far, once per template
    refined = sd.refine(cage.vertices)                     # (R,3) = sd.S @ cage (scipy csr)
    limit, normals = sd.limit_positions(C), sd.limit_normals(C)
    fit = CageFit(sd, mu=1e-3)                             # S^T S + mu Lap^T Lap factorised once
    C = fit.solve(targets, prior=None)                     # argmin |S C - X|^2 + mu |Lap (C - prior)|^2

Rules match Blender's Subdivision Surface modifier defaults (Catmull-Clark, Boundary Smooth
"All" = boundary "edge_only"; "Keep Corners" = "edge_and_corner"). With the modifier's "Use Limit
Surface" off Blender shows `refine()`, with it on `limit_positions()` (native subdivision.hpp).
Refined vertex i < #C is the child of cage vertex i.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._checks import as_points, choice

__all__ = ["Cage", "SubdivisionSurface", "CageFit", "SubdivisionTemplate", "cage_laplacian", "read_cage",
           "write_cage", "fit_cage_to_mesh", "register_cage", "model_cage",
           "BOUNDARY_RULES"]

BOUNDARY_RULES = ("edge_only", "edge_and_corner")


def _lib():
    from .native import lib
    return lib


@dataclass
class Cage:
    """A polygon mesh: vertices (n,3) float64, face f = face_vertices[offsets[f]:offsets[f+1]]."""

    vertices: np.ndarray
    face_vertices: np.ndarray   # (sum of counts,) int32
    face_counts: np.ndarray     # (F,) int32, each >= 3

    def __post_init__(self) -> None:
        self.vertices = as_points("cage vertices", self.vertices, min_rows=3)
        fv = np.asarray(self.face_vertices)
        fc = np.asarray(self.face_counts)
        for name, arr in (("face_vertices", fv), ("face_counts", fc)):
            if arr.ndim != 1:
                raise ValueError(f"cage {name} must be a flat (1-D) integer array; got shape {arr.shape}.")
            if arr.size and not np.issubdtype(arr.dtype, np.integer):
                raise ValueError(f"cage {name} must hold integers; got dtype {arr.dtype}.")
        if fc.size == 0:
            raise ValueError("the cage has no faces; give at least one polygon.")
        if fc.min() < 3:
            f = int(np.argmin(fc))
            raise ValueError(f"cage face {f} has {int(fc[f])} corners; every face needs at least 3.")
        if int(fc.sum()) != fv.size:
            raise ValueError(f"the cage's face corner counts add up to {int(fc.sum())} but {fv.size} face "
                             "vertex indices were given; they must match.")
        n = self.vertices.shape[0]
        if fv.min() < 0 or fv.max() >= n:
            k = int(np.flatnonzero((fv < 0) | (fv >= n))[0])
            f = int(np.searchsorted(np.cumsum(fc), k, side="right"))
            raise ValueError(f"cage face {f} refers to vertex {int(fv[k])}, but the cage has {n} vertices "
                             f"(valid indices are 0..{n - 1}).")
        self.face_vertices = np.ascontiguousarray(fv, dtype=np.int32)
        self.face_counts = np.ascontiguousarray(fc, dtype=np.int32)

    @classmethod
    def from_polygons(cls, vertices, polygons) -> "Cage":
        """From a list of polygons (each a sequence of vertex indices) or an (F,k) array."""
        polys = [list(map(int, p)) for p in polygons]
        flat = np.array([i for p in polys for i in p], dtype=np.int64)
        return cls(vertices, flat, np.array([len(p) for p in polys], dtype=np.int32))

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.face_counts.shape[0])

    @property
    def offsets(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.face_counts)]).astype(np.int64)

    def polygons(self) -> list[list[int]]:
        o = self.offsets
        return [self.face_vertices[o[f]:o[f + 1]].tolist() for f in range(self.n_faces)]

    def triangles(self) -> np.ndarray:
        """(T,3) int32 fan triangulation (a b c d) -> (a b c) (a c d), as mesh_io reads polygons."""
        from .mesh_io import fan_triangulate
        return np.ascontiguousarray(fan_triangulate(self.face_vertices, self.face_counts), dtype=np.int32)

    def with_vertices(self, vertices) -> "Cage":
        return Cage(vertices, self.face_vertices, self.face_counts)


def _csr(parts):
    from scipy.sparse import csr_matrix  # only where a caller wants the operators themselves
    data, indices, indptr, shape = parts
    return csr_matrix((data, indices, indptr), shape=tuple(shape))


def cage_laplacian(cage: Cage):
    """(C,C) scipy.sparse.csr_matrix: (L c)_i = c_i - mean of the edge neighbours of i."""
    return _csr(_lib().cage_laplacian(cage.face_vertices, cage.face_counts, cage.n_vertices))


class SubdivisionSurface:
    """Uniform Catmull-Clark refinement of `cage` to `level` (1-3) as sparse operators."""

    def __init__(self, cage: Cage, level: int = 2, boundary: str = "edge_only", limit: bool = True):
        if not isinstance(cage, Cage):
            raise ValueError(f"cage must be a bodymodel.core.subdivision.Cage; got {type(cage).__name__}.")
        if isinstance(level, bool) or not isinstance(level, (int, np.integer)) or not 1 <= int(level) <= 3:
            raise ValueError(f"the subdivision level must be 1, 2 or 3; got {level!r}.")
        boundary = choice("boundary", boundary, BOUNDARY_RULES)
        self.cage = cage
        self._operators: dict = {}
        self._native = _lib().SubdivisionSurface(cage.face_vertices, cage.face_counts, cage.n_vertices,
                                                 int(level), boundary, bool(limit))

    def _cage_points(self, cage_vertices) -> np.ndarray:
        V = as_points("cage vertices", cage_vertices)
        if V.shape[0] != self.n_cage_vertices:
            raise ValueError(f"cage vertices have {V.shape[0]} rows but the cage has {self.n_cage_vertices} "
                             "vertices; give one row per cage vertex.")
        return V

    def refine(self, cage_vertices) -> np.ndarray:
        """(R,3) refined vertices = S @ cage_vertices (Blender's Subsurf with limit surface off)."""
        return self._native.refine(self._cage_points(cage_vertices))

    def limit_positions(self, cage_vertices) -> np.ndarray:
        self._need_limit()
        return self._native.limit_positions(self._cage_points(cage_vertices))

    def limit_normals(self, cage_vertices) -> np.ndarray:
        """(R,3) unit limit-surface normals at the refined vertices, oriented like the faces."""
        self._need_limit()
        return self._native.limit_normals(self._cage_points(cage_vertices))

    def _need_limit(self) -> None:
        if not self._native.has_limit:
            raise ValueError("this SubdivisionSurface was built with limit=False; build it with limit=True "
                             "for limit positions and normals.")

    def _operator(self, name: str):
        if name not in self._operators:
            self._operators[name] = _csr(getattr(self._native, name + "_csr")())
        return self._operators[name]

    @property
    def S(self):
        """(R,C) scipy.sparse.csr_matrix: refined = S @ cage."""
        return self._operator("refine_operator")

    refine_operator = S

    @property
    def limit_operator(self):
        """(R,C) csr: limit positions of the refined vertices = limit_operator @ cage."""
        self._need_limit()
        return self._operator("limit_operator")

    @property
    def limit_du_operator(self):
        """(R,C) csr: first limit tangent at the refined vertices (rows sum to 0)."""
        self._need_limit()
        return self._operator("limit_du_operator")

    @property
    def limit_dv_operator(self):
        """(R,C) csr: second limit tangent at the refined vertices (rows sum to 0)."""
        self._need_limit()
        return self._operator("limit_dv_operator")

    @property
    def refined_quads(self) -> np.ndarray:
        return self._native.refined_quads

    @property
    def refined_triangles(self) -> np.ndarray:
        return self._native.refined_triangles

    @property
    def level(self) -> int:
        return int(self._native.level)

    @property
    def boundary(self) -> str:
        return self._native.boundary

    @property
    def n_cage_vertices(self) -> int:
        return int(self._native.n_cage_vertices)

    @property
    def n_refined_vertices(self) -> int:
        return int(self._native.n_refined_vertices)

    def __repr__(self) -> str:
        return (f"SubdivisionSurface(level={self.level}, cage_vertices={self.n_cage_vertices}, "
                f"refined_vertices={self.n_refined_vertices}, boundary={self.boundary!r})")


class CageFit:
    """argmin_C |S C - X|^2 + mu |Lap (C - prior)|^2 with S^T S + mu Lap^T Lap factorised once."""

    def __init__(self, surface: SubdivisionSurface, mu: float = 1e-3):
        if not isinstance(surface, SubdivisionSurface):
            raise ValueError(f"CageFit needs a SubdivisionSurface; got {type(surface).__name__}.")
        try:
            mu = float(mu)
        except (TypeError, ValueError):
            raise ValueError(f"mu must be a number >= 0; got {mu!r}.") from None
        if not math.isfinite(mu) or mu < 0.0:
            raise ValueError(f"mu (the cage smoothness weight) must be a finite number >= 0; got {mu}.")
        self.surface = surface
        c = surface.cage
        self._native = _lib().CageFit(surface._native, c.face_vertices, c.face_counts, c.n_vertices, mu)

    @property
    def mu(self) -> float:
        return float(self._native.mu)

    def solve(self, targets, prior=None) -> np.ndarray:
        """targets (R,3): one point per refined vertex -> cage (C,3). `prior` (C,3): the cage the
        smoothness term pulls towards (e.g. the TPS-warped template cage); None = no pull."""
        X = as_points("fit targets", targets)
        if X.shape[0] != self.surface.n_refined_vertices:
            raise ValueError(f"fit targets have {X.shape[0]} rows but the surface has "
                             f"{self.surface.n_refined_vertices} refined vertices; give one per refined vertex.")
        if prior is None:
            return self._native.solve(X)
        return self._native.solve(X, self.surface._cage_points(prior))


# --------------------------------------------------------------------------- cage files

def read_cage(path) -> Cage:
    """Reads a polygon mesh keeping its polygons (.obj, .ply or .stl, through mesh_io)."""
    from .mesh_io import read_polygons

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"cage file {path} does not exist.")
    try:
        poly = read_polygons(path)
        return Cage(poly.vertices, poly.corners, poly.counts)
    except ValueError as exc:
        raise ValueError(f"cage file {path}: {exc}") from None


def write_cage(path, cage: Cage, vertices=None, *, vertex_colors=None) -> None:
    """Writes the cage's polygons (quads stay quads) atomically: .ply (binary, float64) or .obj."""
    from .mesh_io import write_polygons

    V = cage.vertices if vertices is None else cage.with_vertices(vertices).vertices
    write_polygons(path, V, cage.face_vertices, cage.face_counts, vertex_colors=vertex_colors)


# --------------------------------------------------------------------------- templates

class SubdivisionTemplate:
    """What a cage template prepares once: the operators, the refined triangles, the factorised fit.

    Registration (register_cage): TPS warps the cage, the refined warped surface S C_w is matched
    to the scan (normal rays, robust mode), and the scan's cage is the least-squares fit of the
    matched points, pulled towards C_w by the smoothness term where data is thin.
    """

    def __init__(self, cage: Cage, level: int = 2, *, mu: float = 1e-3, boundary: str = "edge_only"):
        self.cage = cage
        self.surface = SubdivisionSurface(cage, level, boundary=boundary, limit=True)
        self.fit = CageFit(self.surface, mu)
        self.refined_faces = np.ascontiguousarray(self.surface.refined_triangles, dtype=np.int32)

    @property
    def level(self) -> int:
        return self.surface.level

    def metadata(self) -> dict:
        return {"level": self.level, "scheme": "catmull-clark", "boundary": self.surface.boundary,
                "mu": self.fit.mu, "cage_vertices": self.cage.n_vertices, "cage_faces": self.cage.n_faces,
                "refined_vertices": self.surface.n_refined_vertices,
                "blender": {"modifier": "SUBSURF", "levels": self.level, "use_limit_surface": False,
                            "boundary_smooth": "ALL" if self.surface.boundary == "edge_only" else "PRESERVE_CORNERS"}}


def fit_cage_to_mesh(template: SubdivisionTemplate, vertices, faces, *, iterations: int = 5,
                     initial=None, max_distance: float = math.inf) -> tuple[np.ndarray, dict]:
    """Moves the cage so that its refined surface lies on a mesh: alternate closest points of the
    refined vertices on the mesh and the cage fit (pulled towards the previous cage). Refined
    vertices with no mesh point within max_distance (over a scan hole) keep their place. Used to
    make a cage template from a dense mesh (e.g. a quad remesh of it). Returns (cage, stats).""" 
    from .correspondence import RayScene

    scene = RayScene(vertices, faces)
    C = template.cage.vertices if initial is None else as_points("initial cage", initial)
    rms = []
    for _ in range(max(1, int(iterations))):
        X = template.surface.refine(C)
        cp = scene.closest_points(X, max_distance=max_distance)
        target = np.where(cp["found"][:, None], cp["points"], X)
        rms.append(float(np.sqrt(np.mean(np.sum((target - X) ** 2, axis=1)))))
        C = template.fit.solve(np.ascontiguousarray(target), C)
    X = template.surface.refine(C)
    d = scene.closest_points(X)["distance"]
    return C, {"rms_before": rms, "final_mean_distance": float(np.nanmean(d)),
               "final_max_distance": float(np.nanmax(d))}


def register_cage(template: SubdivisionTemplate, warped_cage, scene, *, mode: str = "robust",
                  max_distance: float = 0.0, max_normal_angle_deg: float = 60.0,
                  normal_weighting: str = "mean", threads: int = 0, use_limit_normals: bool = True):
    """One scan with a cage template: the refined warped surface S C_w is matched to the scan
    (bodymodel.core.correspondence.correspond on the refined triangles), then the cage is fitted to
    the matched points, pulled towards C_w by the smoothness term. The rays follow the limit
    normals of the warped cage (use_limit_normals; else the refined mesh's vertex normals, within a
    few degrees of them; the stats say how far). Returns (cage (C,3), the
    correspondence of the refined vertices, stats dict, timings dict)."""
    import time

    from .correspondence import correspond

    t0 = time.perf_counter()
    Cw = template.surface._cage_points(warped_cage)
    Xw = template.surface.refine(Cw)
    limit_n = template.surface.limit_normals(Cw)
    t1 = time.perf_counter()
    extra = {}
    if use_limit_normals:
        extra["normals"] = limit_n  # the limit surface's normals drive the rays
    corr = correspond(scene, Xw, template.refined_faces, mode=mode, max_distance=max_distance,
                      max_normal_angle_deg=max_normal_angle_deg, normal_weighting=normal_weighting,
                      threads=threads, **extra)
    t2 = time.perf_counter()
    C = template.fit.solve(corr.positions, Cw)
    t3 = time.perf_counter()
    residual = np.linalg.norm(template.surface.refine(C) - corr.positions, axis=1)
    # How far the rays' normals are from the limit normals (0 when the limit normals drove them;
    # otherwise correspond() used the refined mesh's vertex normals).
    ang = np.degrees(np.arccos(np.clip(np.sum(limit_n * corr.normals, axis=1), -1.0, 1.0)))
    stats = {"level": template.level, "refined_vertices": int(Xw.shape[0]), "mu": template.fit.mu,
             "rays_along": "limit normals" if "normals" in extra else "refined mesh vertex normals",
             "fit_residual_rms": float(np.sqrt(np.mean(residual ** 2))),
             "fit_residual_p95": float(np.percentile(residual, 95)),
             "ray_vs_limit_normal_deg_median": float(np.median(ang)),
             "ray_vs_limit_normal_deg_p95": float(np.percentile(ang, 95))}
    timings = {"refine_s": t1 - t0, "correspond_s": t2 - t1, "cage_fit_s": t3 - t2}
    return C, corr, stats, timings


def model_cage(model):
    """For a model file of a cage template (build-model after register --template-subdiv L):
    (Cage with the model's mean, level L, the Blender Subsurf settings that show what was fitted),
    or None for a dense model. The Blender layer builds the mesh from these polygons (not from
    model.faces, their fan triangulation), adds the PC shape keys and the armature, and puts a
    Subdivision Surface modifier with these settings last (shape keys -> armature -> subsurf)."""
    extras = getattr(model, "extras", {}) or {}
    if "cage_face_vertices" not in extras or "subdivision_level" not in extras:
        return None
    cage = Cage(model.mean, extras["cage_face_vertices"], extras["cage_face_counts"])
    level = int(extras["subdivision_level"])
    settings = {"type": "SUBSURF", "subdivision_type": "CATMULL_CLARK", "levels": level,
                "render_levels": level, "use_limit_surface": False, "boundary_smooth": "ALL",
                "use_creases": True}
    meta = (getattr(model, "metadata", {}) or {}).get("subdivision", {})
    if meta.get("boundary") == "edge_and_corner":
        settings["boundary_smooth"] = "PRESERVE_CORNERS"
    return cage, level, settings
