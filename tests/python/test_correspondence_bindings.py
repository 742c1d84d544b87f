"""The checked Python wrapper of the ray scene and the correspondence (shapes, errors, fractions)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bodymodel.core import correspondence as corr
from bodymodel.core.native import lib


def grid(n, z=0.0, lo=0.0, hi=1.0, flip=False, keep=None):
    xs = np.linspace(lo, hi, n + 1)
    X, Y = np.meshgrid(xs, xs)
    V = np.c_[X.ravel(), Y.ravel(), np.full(X.size, z)]
    F = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            b, c = a + 1, a + n + 1
            d = c + 1
            for t in ((a, b, d), (a, d, c)):
                cen = V[list(t)].mean(axis=0)
                if keep is None or keep(cen):
                    F.append(t[::-1] if flip else t)
    return V, np.array(F, dtype=np.int32)


def box(h=1.0):
    V = np.array([[(h if i & 1 else -h), (h if i & 2 else -h), (h if i & 4 else -h)] for i in range(8)], float)
    F = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                  [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]], np.int32)
    return V, F


def test_intersect_lines_shapes_dtypes_and_signs():
    V, F = box()
    scene = corr.RayScene(V, F)
    assert (scene.n_vertices, scene.n_faces) == (8, 12)
    assert "n_faces=12" in repr(scene)
    O = np.array([[0.1, 0.2, 0.4], [3.0, 0.3, 0.1], [3.0, 3.0, 0.1]])
    D = np.array([[1, 0, 0], [2, 0, 0], [0, 0, 1]])  # ints and non-unit are fine in the wrapper
    r = scene.intersect_lines(O, D)
    assert r["hit"].dtype == np.bool_ and r["hit"].shape == (3,)
    assert r["face"].dtype == np.int32 and r["points"].shape == (3, 3) and r["normals"].shape == (3, 3)
    np.testing.assert_allclose(r["t"][:2], [0.9, -2.0], atol=1e-12)
    assert list(r["hit"]) == [True, True, False] and r["face"][2] == -1 and math.isnan(r["t"][2])
    np.testing.assert_allclose(r["normals"][1], [1, 0, 0], atol=1e-12)
    assert not scene.intersect_lines(O[1:2], D[1:2], max_distance=1.5)["hit"][0]
    # float32 / Fortran-ordered input is converted by the wrapper
    r32 = scene.intersect_lines(np.asfortranarray(O.astype(np.float32)), D)
    np.testing.assert_allclose(r32["t"][:2], r["t"][:2], atol=1e-6)


def test_cast_rays_first_hit_in_front_only():
    V, F = box()
    scene = corr.RayScene(V, F)
    # from outside, looking at the box; from outside, looking away (the line hits behind: no hit);
    # from inside (the whole line's nearest hit is behind at -0.4, the front hit is at +1.6)
    O = np.array([[0.1, 0.2, 5.0], [0.1, 0.2, 5.0], [0.1, 0.2, -0.6]])
    D = np.array([[0, 0, -2.0], [0, 0, 1.0], [0, 0, 1.0]])
    r = scene.cast_rays(O, D)
    assert r["hit"].dtype == np.bool_ and r["face"].dtype == np.int32 and r["points"].shape == (3, 3)
    assert list(r["hit"]) == [True, False, True] and r["face"][1] == -1 and math.isnan(r["t"][1])
    np.testing.assert_allclose(r["t"][[0, 2]], [4.0, 1.6], atol=1e-6)
    np.testing.assert_allclose(r["points"][[0, 2]], [[0.1, 0.2, 1.0], [0.1, 0.2, 1.0]], atol=1e-6)
    assert scene.intersect_lines(O[2:], D[2:])["t"][0] == pytest.approx(-0.4, abs=1e-6)  # the line's nearest is behind
    assert not scene.cast_rays(O[:1], D[:1], max_distance=3.0)["hit"][0]
    with pytest.raises(ValueError, match="direction"):
        scene.cast_rays(O[:1], np.zeros((1, 3)))


def test_closest_points_against_brute_force():
    V, F = box(0.5)
    scene = corr.RayScene(V, F)
    rng = np.random.default_rng(0)
    P = rng.uniform(-1, 1, (200, 3))
    r = scene.closest_points(P)
    assert r["found"].all()
    # Exact distance to a box surface: outside -> Euclidean to the box, inside -> min gap to a face.
    q = np.abs(P) - 0.5
    outside = np.linalg.norm(np.maximum(q, 0), axis=1)
    inside = -np.max(q, axis=1)
    expect = np.where(np.any(q > 0, axis=1), outside, inside)
    np.testing.assert_allclose(r["distance"], expect, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(r["points"] - P, axis=1), expect, atol=1e-12)
    rb = scene.closest_points(P, max_distance=0.1)
    assert np.all(rb["found"] == (expect <= 0.1))


def test_scene_errors_are_sentences():
    V, F = box()
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        corr.RayScene(V[:, :2], F)
    with pytest.raises(ValueError, match="refers to vertex"):
        corr.RayScene(V, F + 1)
    bad = V.copy()
    bad[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"non-finite coordinates .* at row\(s\) 4"):
        corr.RayScene(bad, F)
    with pytest.raises(ValueError, match="integer vertex indices"):
        corr.RayScene(V, F + 0.5)
    with pytest.raises(ValueError, match="empty"):
        corr.RayScene(V, np.zeros((0, 3), np.int32))
    scene = corr.RayScene(V, F)
    with pytest.raises(ValueError, match="rows"):
        scene.intersect_lines(np.zeros((2, 3)), np.ones((3, 3)))
    with pytest.raises(ValueError, match="zero"):
        scene.intersect_lines(np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="max_distance"):
        scene.closest_points(np.zeros((1, 3)), max_distance=-1)
    # The native module itself is strict and also raises ValueError with a sentence.
    with pytest.raises(ValueError, match="Face 0 refers to vertex 9"):
        lib.RayScene(V, np.array([[0, 1, 9]], np.int32))
    with pytest.raises(TypeError):
        lib.RayScene(V.astype(np.float32), F)  # noconvert: no silent copies


def test_correspond_robust_vs_paper_and_fractions():
    Vt, Ft = grid(8)
    Va, Fa = grid(6, z=0.05, lo=-0.5, hi=1.5, flip=True)   # wrong-facing plate in front
    Vb, Fb = grid(7, z=-0.1, lo=-0.5, hi=1.5)              # the true surface behind
    scan_V = np.vstack([Va, Vb])
    scan_F = np.vstack([Fa, Fb + len(Va)]).astype(np.int32)
    scene = corr.RayScene(scan_V, scan_F)
    paper = corr.correspond(scene, Vt, Ft, mode="paper")
    robust = corr.correspond(scene, Vt, Ft, max_distance=0.2)
    assert isinstance(robust, corr.CorrespondenceResult)
    assert robust.positions.shape == (len(Vt), 3) and robust.status.dtype == np.uint8
    np.testing.assert_allclose(paper.positions[:, 2], 0.05, atol=1e-12)
    np.testing.assert_allclose(robust.positions[:, 2], -0.1, atol=1e-12)
    assert robust.fractions() == {"hit": 1.0, "fallback": 0.0, "filled": 0.0, "kept": 0.0}
    assert np.all((robust.confidence >= 0) & (robust.confidence <= 1))
    np.testing.assert_allclose(robust.normals, np.tile([0, 0, 1.0], (len(Vt), 1)), atol=1e-12)
    auto = corr.correspond(scene, Vt, Ft)  # auto bound: 0.01 x diag ~ 0.014 -> nothing compatible
    assert auto.max_distance == pytest.approx(0.01 * math.sqrt(2))
    assert auto.fractions()["kept"] == 1.0


def test_correspond_hole_is_filled():
    h = lambda p: 0.1 + 0.05 * p[..., 0] - 0.03 * p[..., 1]
    Vs, Fs = grid(40, lo=-0.2, hi=1.2, keep=lambda c: np.hypot(c[0] - 0.5, c[1] - 0.5) > 0.22)
    Vs[:, 2] = h(Vs)
    scene = corr.RayScene(Vs, Fs)
    Vt, Ft = grid(20)
    r = corr.correspond(scene, Vt, Ft, max_distance=0.25, fallback_closest=False)
    fr = r.fractions()
    assert fr["filled"] > 0 and fr["hit"] > 0.8 and fr["kept"] == 0
    assert sum(fr.values()) == pytest.approx(1.0)
    np.testing.assert_allclose(r.positions[:, 2], h(Vt), atol=1e-9)
    filled = r.status == corr.STATUS_FILLED
    assert np.all(r.confidence[filled] == 0) and np.all(np.isnan(r.distance[filled]))
    off = corr.correspond(scene, Vt, Ft, max_distance=0.25, fallback_closest=False, fill=False)
    assert off.fractions()["kept"] == pytest.approx(fr["filled"])


def test_correspond_errors():
    V, F = box()
    scene = corr.RayScene(V * 2, F)
    with pytest.raises(ValueError, match="mode"):
        corr.correspond(scene, V, F, mode="closest")
    with pytest.raises(ValueError, match="normal_weighting"):
        corr.correspond(scene, V, F, normal_weighting="area")
    with pytest.raises(ValueError, match="max_normal_angle_deg"):
        corr.correspond(scene, V, F, max_normal_angle_deg=270)
    with pytest.raises(ValueError, match="max_distance"):
        corr.correspond(scene, V, F, max_distance=math.inf)
    with pytest.raises(ValueError, match="template_faces"):
        corr.correspond(scene, V[:5], F)
    with pytest.raises(ValueError, match="fallback_cone_deg"):
        corr.correspond(scene, V, F, fallback_cone_deg=120)
    with pytest.raises(ValueError, match="scene must be"):
        corr.correspond(object(), V, F)
    r = corr.correspond(scene, V, F, normal_weighting="angle", max_distance=2.0, threads=1)
    assert r.fractions()["hit"] == 1.0
