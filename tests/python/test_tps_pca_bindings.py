"""Bindings and checked wrappers for TPS, vertex normals, PCA and Procrustes (no Blender, no shared data)."""
from __future__ import annotations

import numpy as np
import pytest

from bodymodel.core import pca as pca_mod
from bodymodel.core import tps as tps_mod
from bodymodel.core._checks import as_points
from bodymodel.core.native import NativeError, lib
from bodymodel.core.pca import PcaResult, fit_pca, generalized_procrustes
from bodymodel.core.tps import ThinPlateSpline, vertex_normals

RNG = np.random.default_rng(12)


def _random_affine():
    L = np.eye(3) + 0.3 * RNG.normal(size=(3, 3))
    t = RNG.normal(size=3) * 50
    return L, t


def _rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def test_native_error_type_exists():
    assert issubclass(lib.NativeError, RuntimeError)
    assert NativeError is lib.NativeError
    assert tps_mod.NativeError is lib.NativeError and pca_mod.NativeError is lib.NativeError


@pytest.mark.parametrize("kernel", ["r2logr2", "r"])
def test_tps_affine_and_interpolation(kernel):
    src = RNG.normal(size=(25, 3)) * 300 + 1000
    L, t = _random_affine()
    tps = ThinPlateSpline(kernel).fit(src, src @ L.T + t)
    P = RNG.normal(size=(2000, 3)) * 300 + 1000
    np.testing.assert_allclose(tps.apply(P), P @ L.T + t, rtol=0, atol=1e-8)
    dst = src + RNG.normal(size=src.shape) * 10
    tps = ThinPlateSpline(kernel).fit(src, dst)
    np.testing.assert_allclose(tps.apply(src), dst, rtol=0, atol=1e-8)
    assert tps.kernel == kernel and tps.smoothing == 0.0 and tps.fitted
    assert tps.control_points.shape == (25, 3) and tps.weights.shape == (25, 3) and tps.affine.shape == (4, 3)
    # Data-unit coefficients reproduce the warp.
    r = np.linalg.norm(P[:100, None] - src[None], axis=2)
    U = r if kernel == "r" else np.where(r > 0, r * r * np.log(np.where(r > 0, r * r, 1.0)), 0.0)
    f = np.c_[np.ones(100), P[:100]] @ tps.affine + U @ tps.weights
    np.testing.assert_allclose(f, tps.apply(P[:100]), rtol=0, atol=1e-7)
    # float32 / list input is converted by the wrapper.
    np.testing.assert_allclose(tps.apply(P[:5].astype(np.float32)), tps.apply(P[:5].astype(np.float32).astype(float)))
    assert tps.apply(P[:5].tolist()).shape == (5, 3)


def test_tps_smoothing_stops_interpolating():
    src = RNG.normal(size=(30, 3)) * 100
    dst = src + RNG.normal(size=src.shape) * 5
    exact = np.linalg.norm(ThinPlateSpline("r2logr2").fit(src, dst).apply(src) - dst)
    smooth = np.linalg.norm(ThinPlateSpline("r2logr2", smoothing=1e5).fit(src, dst).apply(src) - dst)
    assert exact < 1e-8 < smooth < np.linalg.norm(dst - src)


def test_zero_copy_path():
    a = np.ascontiguousarray(RNG.normal(size=(10, 3)))
    assert as_points("a", a) is a  # the wrapper hands the caller's buffer through
    src = RNG.normal(size=(10, 3))
    t = lib.TPS("r2logr2", 0.0).fit(src, src)
    t.apply(a)  # float64 C-contiguous: accepted as is
    with pytest.raises(TypeError):
        t.apply(a.astype(np.float32))  # noconvert: the native side never copies silently
    with pytest.raises(TypeError):
        t.apply(np.asfortranarray(a))
    with pytest.raises(TypeError):
        lib.vertex_normals(a, np.zeros((1, 3), dtype=np.int64), "mean")


def test_tps_value_errors_name_the_problem():
    src = RNG.normal(size=(8, 3))
    with pytest.raises(ValueError, match="kernel"):
        ThinPlateSpline("gaussian")
    with pytest.raises(ValueError, match="smoothing"):
        ThinPlateSpline(smoothing=-1)
    with pytest.raises(ValueError, match="at least 5"):
        ThinPlateSpline().fit(src[:4], src[:4])
    with pytest.raises(ValueError, match=r"shape \(n, 3\)"):
        ThinPlateSpline().fit(src[:, :2], src[:, :2])
    with pytest.raises(ValueError, match="same number"):
        ThinPlateSpline().fit(src, src[:7])
    bad = src.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="row.* 3"):
        ThinPlateSpline().fit(bad, src)
    dup = src.copy()
    dup[6] = dup[1]
    with pytest.raises(ValueError, match="control points 1 and 6 are identical"):
        ThinPlateSpline().fit(dup, src)
    flat = src.copy()
    flat[:, 2] = 1.0
    with pytest.raises(ValueError, match="coplanar"):
        ThinPlateSpline().fit(flat, src)
    tilted = flat @ _rotation(np.random.default_rng(0)).T + 0.1  # a plane in general position
    with pytest.raises(ValueError, match="coplanar"):
        ThinPlateSpline().fit(tilted, src)
    with pytest.raises(ValueError, match="fit"):
        ThinPlateSpline().apply(src)
    with pytest.raises(ValueError, match="fit"):  # native side too
        lib.TPS("r", 0.0).apply(src)


def test_vertex_normals_tetrahedron_and_errors():
    V = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1], [9, 9, 9]], dtype=float)
    F = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    for w in ("mean", "angle"):
        N = vertex_normals(V, F, w)
        np.testing.assert_allclose(N[:4], V[:4] / np.sqrt(3), atol=1e-14)
        np.testing.assert_array_equal(N[4], 0.0)  # isolated vertex
    with pytest.raises(ValueError, match="face 1 refers to vertex"):
        vertex_normals(V, np.array([[0, 1, 2], [0, 5, 1]]))
    with pytest.raises(ValueError, match="weighting"):
        vertex_normals(V, F, "area")
    with pytest.raises(ValueError, match=r"\(m, 3\)"):
        vertex_normals(V, F[:, :2])
    with pytest.raises(ValueError, match="face 0 refers"):  # native check, reached without the wrapper
        lib.vertex_normals(V, np.array([[0, 1, 7]], dtype=np.int32), "mean")


def _planted(N=30, k=200, r=3):
    B, _ = np.linalg.qr(RNG.normal(size=(3 * k, r)))
    sig = np.array([20.0, 8.0, 3.0])[:r]
    G = np.c_[np.ones(N), RNG.normal(size=(N, r))]
    Q, _ = np.linalg.qr(G)
    C = Q[:, 1:] * (np.sqrt(N) * sig)
    mean = RNG.normal(size=3 * k) * 100
    X = mean + C @ B.T
    return X.reshape(N, k, 3), B.T, sig ** 2


@pytest.mark.parametrize("method", ["gram", "svd"])
def test_fit_pca_recovers_planted_basis(method):
    shapes, B, var = _planted()
    res = fit_pca(shapes, n_components=10, method=method)
    assert isinstance(res, PcaResult)
    assert res.components.shape == (3, 200, 3) and res.mean.shape == (200, 3)
    np.testing.assert_allclose(res.variances, var, rtol=1e-10)
    np.testing.assert_allclose(res.explained_ratio, var / var.sum(), rtol=1e-10)
    assert res.total_variance == pytest.approx(var.sum(), rel=1e-10)
    flat = res.components.reshape(3, -1)
    np.testing.assert_allclose(np.abs(np.sum(flat * B, axis=1)), 1.0, atol=1e-12)
    b = res.project(shapes[4])
    assert b.shape == (3,)
    np.testing.assert_allclose(res.reconstruct(b), shapes[4], atol=1e-8)
    assert res.project(shapes).shape == (30, 3)
    np.testing.assert_allclose(res.reconstruct([0.0]), res.mean)  # short b: the rest are 0
    assert res.alignment is None


def test_fit_pca_gram_and_svd_agree():
    shapes = RNG.normal(size=(12, 50, 3))
    a = fit_pca(shapes, 6, method="gram")
    b = fit_pca(shapes, 6, method="svd")
    np.testing.assert_allclose(a.variances, b.variances, rtol=1e-10)
    np.testing.assert_allclose(a.components, b.components, atol=1e-8)


def test_native_pca_dict():
    X = RNG.normal(size=(8, 30))
    d = lib.pca_fit(X, 20, "gram")
    assert set(d) >= {"mean", "components", "variances", "total_variance"}
    assert d["components"].shape == (7, 30) and d["mean"].shape == (30,)
    B = lib.pca_project(d["mean"], d["components"], X)
    np.testing.assert_allclose(lib.pca_reconstruct(d["mean"], d["components"], B), X, atol=1e-12)


@pytest.mark.parametrize("mode", ["rigid", "similarity"])
def test_procrustes_and_aligned_pca(mode):
    rng = np.random.default_rng(3)
    base = rng.normal(size=(40, 3)) * [300, 100, 900]
    shapes = []
    for i in range(6):
        s = 1.0 + 0.1 * i if mode == "similarity" else 1.0
        shapes.append(s * (base + rng.normal(size=base.shape)) @ _rotation(rng).T + rng.normal(size=3) * 100)
    shapes = np.array(shapes)
    g = generalized_procrustes(shapes, mode)
    assert g["aligned"].shape == (6, 40, 3) and g["rotations"].shape == (6, 3, 3)
    assert g["translations"].shape == (6, 3) and g["scales"].shape == (6,) and g["reference"].shape == (40, 3)
    for i in range(6):
        np.testing.assert_allclose(g["scales"][i] * shapes[i] @ g["rotations"][i].T + g["translations"][i],
                                   g["aligned"][i], atol=1e-9)
        assert np.linalg.norm(g["aligned"][i] - g["reference"]) < 0.01 * np.linalg.norm(g["reference"])
    if mode == "similarity":  # the reference keeps the mean centroid size of the inputs: mm stay mm
        sizes = [np.linalg.norm(s - s.mean(axis=0)) for s in shapes]
        assert np.linalg.norm(g["reference"]) == pytest.approx(np.mean(sizes), rel=1e-9)
    res = fit_pca(shapes, 3, align=mode)
    assert res.alignment is not None and res.align_mode == mode
    np.testing.assert_allclose(res.align(shapes[2]), res.alignment["aligned"][2], atol=1e-8)


def test_pca_value_errors():
    shapes = RNG.normal(size=(5, 10, 3))
    with pytest.raises(ValueError, match=r"\(N, k, 3\)"):
        fit_pca(shapes.reshape(5, 30), 2)
    with pytest.raises(ValueError, match="at least 2 shapes"):
        fit_pca(shapes[:1], 2)
    with pytest.raises(ValueError, match="n_components"):
        fit_pca(shapes, 0)
    with pytest.raises(ValueError, match="align"):
        fit_pca(shapes, 2, align="affine")
    with pytest.raises(ValueError, match="method"):
        fit_pca(shapes, 2, method="eig")
    bad = shapes.copy()
    bad[3, 2, 1] = np.inf
    with pytest.raises(ValueError, match="shape.* 3"):
        fit_pca(bad, 2)
    res = fit_pca(shapes, 2)
    with pytest.raises(ValueError, match=r"\(10, 3\)"):
        res.project(np.zeros((9, 3)))
    with pytest.raises(ValueError, match="at most 2"):
        res.reconstruct(np.zeros(3))
    with pytest.raises(ValueError, match="mode"):
        generalized_procrustes(shapes, "affine")
    with pytest.raises(ValueError, match="degenerate"):
        line = shapes.copy()
        line[1] = np.arange(30.0).reshape(10, 3) * 0 + np.arange(10.0)[:, None]
        generalized_procrustes(line)
