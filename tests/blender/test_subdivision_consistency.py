"""Blender's Subdivision Surface modifier on a fitted cage == the native Catmull-Clark operators.

Runs inside Blender (Debian's 3.4 via tests/blender/run_in_blender.py, or PyPI's bpy 4.5):
    blender -b --factory-startup --python-exit-code 1 --python tests/blender/run_in_blender.py -- -k subdivision
Standalone (no add-on zip needed; the source tree and build/python are appended to sys.path):
    blender -b --factory-startup --python-exit-code 1 --python tests/blender/test_subdivision_consistency.py

The modifier keeps its defaults (Catmull-Clark, Boundary Smooth "All", Use Creases) except the
level and "Use Limit Surface": off -> the refined vertices S @ cage, on -> their limit positions.
Blender stores and subdivides in float32, so the cage is centred first (subdivision is affine
invariant) and the native side gets the same float32-rounded cage. Bounds: mean difference
<= 1e-4 mm, and every vertex within FLOAT32_ULPS float32 ulps of the largest coordinate (a body
centred at the origin reaches ~900 mm where one ulp is 6.1e-5 mm; measured on the sample cage:
max 1.5e-4 mm at level 1, 2.5e-4 mm at levels 2-3, mean ~1.5e-5 mm, i.e. float32 rounding, not a
rule difference -- a wrong boundary, crease or triangle rule moves vertices by millimetres).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
try:
    import bodymodel.core.subdivision  # noqa: F401  (the installed add-on, when the runner installed it)
except ImportError:
    for p in (REPO / "addon", Path(os.environ.get("BODYMODEL_BUILD_DIR", REPO / "build")) / "python"):
        if str(p) not in sys.path:
            sys.path.append(str(p))

import bpy  # noqa: E402

from bodymodel.core.subdivision import CageFit, SubdivisionSurface, read_cage  # noqa: E402

CAGE = REPO / "blend-samples" / "cages" / "mq000_cage.obj"
TOLERANCE_MM = 1e-4   # mean
FLOAT32_ULPS = 8      # max, in ulps of the largest |coordinate|


def fitted_cage():
    """A cage that came out of the least-squares fit: the sample cage fitted to a displaced copy
    of its own refinement (a smooth bulge), centred at the origin and rounded to float32."""
    cage = read_cage(CAGE)
    sd = SubdivisionSurface(cage, 2)
    X = sd.refine(cage.vertices)
    X = X + 8.0 * np.sin(X[:, [2]] / 150.0) * np.array([1.0, 0.5, 0.0])
    C = CageFit(sd, mu=1e-2).solve(X, cage.vertices)
    C = (C - C.mean(axis=0)).astype(np.float32).astype(np.float64)
    return cage.with_vertices(C)


def blender_subsurf(cage, level: int, use_limit_surface: bool) -> np.ndarray:
    me = bpy.data.meshes.new("cage")
    me.vertices.add(cage.n_vertices)
    me.vertices.foreach_set("co", cage.vertices.astype(np.float32).ravel())
    me.loops.add(cage.face_vertices.size)
    me.loops.foreach_set("vertex_index", cage.face_vertices)
    me.polygons.add(cage.n_faces)
    me.polygons.foreach_set("loop_start", cage.offsets[:-1].astype(np.int32))
    me.polygons.foreach_set("loop_total", cage.face_counts)
    me.update()
    ob = bpy.data.objects.new("cage", me)
    bpy.context.scene.collection.objects.link(ob)
    try:
        mod = ob.modifiers.new("Subdivision", "SUBSURF")
        mod.levels = level
        mod.render_levels = level
        mod.use_limit_surface = use_limit_surface
        assert mod.subdivision_type == "CATMULL_CLARK" and mod.boundary_smooth == "ALL"
        dg = bpy.context.evaluated_depsgraph_get()
        ev = ob.evaluated_get(dg)
        out = ev.to_mesh()
        co = np.empty(len(out.vertices) * 3, dtype=np.float32)
        out.vertices.foreach_get("co", co)
        ev.to_mesh_clear()
        return co.reshape(-1, 3).astype(np.float64)
    finally:
        bpy.data.objects.remove(ob)
        bpy.data.meshes.remove(me)


def check(d: np.ndarray, native: np.ndarray, what: str) -> None:
    ulp = float(np.spacing(np.float32(np.abs(native).max())))
    print(f"{what}: max {d.max():.2e} mm ({d.max() / ulp:.1f} float32 ulps of {np.abs(native).max():.0f} mm), "
          f"mean {d.mean():.2e} mm over {d.size} vertices")
    assert d.mean() <= TOLERANCE_MM
    assert d.max() <= FLOAT32_ULPS * ulp


def nearest_within(native: np.ndarray, blender: np.ndarray, eps: float = 1e-3, cell: float = 0.05):
    """For each native vertex: (distance, index) of a Blender vertex within eps, or (inf, -1).
    numpy only (bpy 4.5's environment has no scipy): Blender vertices hashed into cells smaller
    than any vertex spacing, each native vertex looks in the cells of its eps-box corners."""
    def keys(P):
        q = np.floor(P / cell).astype(np.int64) + (1 << 20)
        return (q[:, 0] << 42) | (q[:, 1] << 21) | q[:, 2]
    kb = keys(blender)
    order = np.argsort(kb)
    kb_sorted = kb[order]
    assert np.unique(kb_sorted).size == kb_sorted.size, "two Blender vertices share a hash cell"
    best_d = np.full(native.shape[0], np.inf)
    best_j = np.full(native.shape[0], -1)
    for corner in np.array(np.meshgrid([-eps, eps], [-eps, eps], [-eps, eps])).T.reshape(-1, 3):
        k = keys(native + corner)
        pos = np.clip(np.searchsorted(kb_sorted, k), 0, kb_sorted.size - 1)
        hit = kb_sorted[pos] == k
        j = order[pos]
        d = np.where(hit, np.linalg.norm(blender[j] - native, axis=1), np.inf)
        better = d < best_d
        best_d[better], best_j[better] = d[better], j[better]
    return best_d, best_j


def match(native: np.ndarray, blender: np.ndarray, eps: float = 1e-3) -> np.ndarray:
    """Distance from each native vertex to its Blender counterpart within eps mm (checked one-to-one)."""
    d, j = nearest_within(native, blender, eps=eps)
    assert np.isfinite(d).all(), f"{np.count_nonzero(~np.isfinite(d))} native vertices have no Blender vertex within {eps:g} mm"
    assert np.unique(j).size == native.shape[0], "the nearest Blender vertices are not one-to-one"
    return d


@pytest.mark.parametrize("level", [1, 2, 3])
def test_subsurf_matches_native_refinement(level):
    cage = fitted_cage()
    sd = SubdivisionSurface(cage, level)
    blender = blender_subsurf(cage, level, use_limit_surface=False)
    assert blender.shape[0] == sd.n_refined_vertices
    native = sd.refine(cage.vertices)
    check(match(native, blender), native, f"level {level}, limit surface off")


@pytest.mark.parametrize("level", [1, 2, 3])
def test_subsurf_limit_surface_matches_native_limit(level):
    cage = fitted_cage()
    sd = SubdivisionSurface(cage, level)
    blender = blender_subsurf(cage, level, use_limit_surface=True)
    assert blender.shape[0] == sd.n_refined_vertices
    native = sd.limit_positions(cage.vertices)
    check(match(native, blender), native, f"level {level}, limit surface on")


if __name__ == "__main__":  # standalone: blender -b ... --python this_file.py [-- pytest args]
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    sys.exit(pytest.main(["-q", "-s", "-p", "no:cacheprovider", str(Path(__file__).resolve())] + args))


def test_a_different_rule_would_be_caught():
    """The check has teeth: a different rule (here limit surface on vs off) differs by > 1 mm."""
    cage = fitted_cage()
    sd = SubdivisionSurface(cage, 2)
    blender = blender_subsurf(cage, 2, use_limit_surface=True)
    d, _ = nearest_within(sd.refine(cage.vertices), blender)  # limit off natively vs on in Blender
    assert np.mean(~np.isfinite(d)) > 0.5  # most vertices have no counterpart within 1e-3 mm
