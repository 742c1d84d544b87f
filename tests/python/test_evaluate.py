"""Closed-form checks of bodymodel.core.correspondence_error (carrying template points to truth, the error)."""
from __future__ import annotations

import numpy as np
import pytest

from bodymodel.core import correspondence_error as ev


def _grid_mesh(n=12, size=100.0):
    """A wavy height-field surface over an n x n grid (vertices (n*n,3), faces (2(n-1)^2,3))."""
    u, v = np.meshgrid(np.linspace(0, size, n), np.linspace(0, size, n), indexing="ij")
    z = 8.0 * np.sin(u / 17.0) * np.cos(v / 23.0)
    V = np.stack([u.ravel(), v.ravel(), z.ravel()], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.int32)
    return V, F


def _samples(V, F, k=300, seed=0, offset=0.0):
    """Random points on the surface, pushed off it by up to `offset` along z."""
    rng = np.random.default_rng(seed)
    f = rng.integers(0, F.shape[0], k)
    b = rng.dirichlet(np.ones(3), k)
    P = np.einsum("ij,ijk->ik", b, V[F[f]])
    P[:, 2] += rng.uniform(-offset, offset, k)
    return P


def test_identical_meshes_give_zero_error():
    V, F = _grid_mesh()
    P = _samples(V, F)
    face, bary, dist = ev.carry_template_to_truth(P, V, F)
    assert dist.max() < 1e-9
    err = ev.correspondence_errors(P, V, F, face, bary)
    assert err.max() < 1e-9
    # template vertices that ARE truth vertices carry exactly onto them
    face, bary, dist = ev.carry_template_to_truth(V, V, F)
    assert np.abs(ev.carried_positions(V, F, face, bary) - V).max() < 1e-9


def test_barycentrics_sum_to_one_and_are_inside():
    V, F = _grid_mesh()
    P = _samples(V, F, k=500, seed=1, offset=5.0)
    P = np.vstack([P, [[-20.0, -20.0, 3.0], [130.0, 50.0, -9.0], [50.0, 50.0, 40.0]]])  # off the edge
    face, bary, dist = ev.carry_template_to_truth(P, V, F)
    assert np.abs(bary.sum(axis=1) - 1.0).max() < 1e-12
    assert bary.min() >= -1e-12 and bary.max() <= 1 + 1e-12
    # no point of the surface is nearer: dense samples of every triangle are at least that far
    w = np.array([(i, j, 20 - i - j) for i in range(21) for j in range(21 - i)], float) / 20.0
    S = np.einsum("sc,fcd->fsd", w, V[F]).reshape(-1, 3)
    for i in range(0, P.shape[0], 37):
        assert np.linalg.norm(S - P[i], axis=1).min() >= dist[i] - 1e-9
    # the carried point is at that distance
    Q = ev.carried_positions(V, F, face, bary)
    assert np.allclose(np.linalg.norm(P - Q, axis=1), dist, atol=1e-9)


def test_translated_subject_gives_exactly_the_translation():
    V, F = _grid_mesh()
    P = _samples(V, F, seed=2)
    face, bary, _ = ev.carry_template_to_truth(P, V, F)
    shift = np.array([3.0, -4.0, 12.0])  # |shift| = 13
    # registration that did nothing: the subject moved by `shift`, the registered points did not
    err = ev.correspondence_errors(P, V + shift, F, face, bary)
    assert np.allclose(err, 13.0, atol=1e-9)
    # a registration that followed the subject exactly
    assert ev.correspondence_errors(P + shift, V + shift, F, face, bary).max() < 1e-9


def test_error_components_split_normal_and_tangential():
    # a flat square: normal is z; a shift (3, 4, 12) is 12 along the normal and 5 tangential
    V = np.array([[0, 0, 0], [100, 0, 0], [100, 100, 0], [0, 100, 0]], float)
    F = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
    P = np.array([[20.0, 30.0, 0.0], [70.0, 10.0, 0.0]])
    face, bary, _ = ev.carry_template_to_truth(P, V, F)
    n, t = ev.correspondence_error_components(P + [3.0, 4.0, 12.0], V, F, face, bary)
    assert np.allclose(n, 12.0) and np.allclose(t, 5.0)


def test_affine_subject_carries_affinely():
    V, F = _grid_mesh()
    P = _samples(V, F, seed=3)
    face, bary, _ = ev.carry_template_to_truth(P, V, F)
    M = np.array([[1.1, 0.2, 0.0], [0.0, 0.9, 0.1], [0.05, 0.0, 1.3]])
    t = np.array([10.0, 0.0, -5.0])
    # barycentric points commute with affine maps
    assert ev.correspondence_errors(P @ M.T + t, V @ M.T + t, F, face, bary).max() < 1e-9


def test_summary_and_regions_summary():
    e = np.arange(101, dtype=float)
    s = ev.summary(e)
    assert s["mean"] == 50 and s["median"] == 50 and s["p95"] == pytest.approx(95) and s["max"] == 100
    labels = np.array([0] * 50 + [4] * 51)
    r = ev.per_region_summary(e, labels)
    assert r["torso"]["max"] == 49 and r["hands"]["mean"] == 75 and r["feet"]["n"] == 0
    assert r["all"]["n"] == 101


def test_bad_input_is_a_clear_error():
    V, F = _grid_mesh()
    with pytest.raises(ValueError, match=r"\(k, 3\)"):
        ev.carry_template_to_truth(np.zeros((4, 2)), V, F)
    with pytest.raises(ValueError, match="faces index"):
        ev.carry_template_to_truth(V, V, F + 1000)
    face, bary, _ = ev.carry_template_to_truth(V, V, F)
    with pytest.raises(ValueError, match="template the registration used"):
        ev.correspondence_errors(V[:-1], V, F, face, bary)
    with pytest.raises(ValueError, match="region labels need"):
        ev.region_labels(V, {"vertex": np.zeros(3)})


def _stick_figure_landmarks():
    """Landmarks of a simple upright figure (mm, +z up, left = +x, facing -y)."""
    L = {
        "vertex": [0, 0, 1700], "pronasale": [0, -110, 1580], "sellion": [0, -95, 1600],
        "cervicale": [0, 60, 1450], "suprasternale": [0, -60, 1400],
    }
    for s, sx in (("_l", 1), ("_r", -1)):
        L.update({
            "acromion" + s: [sx * 180, 0, 1400], "olecranon" + s: [sx * 300, 20, 1100],
            "radial_styloid" + s: [sx * 380, 0, 850], "dactylion" + s: [sx * 430, 0, 680],
            "asis" + s: [sx * 120, -90, 950], "trochanterion" + s: [sx * 170, 0, 850],
            "femoral_lateral_epicondyle" + s: [sx * 120, 0, 480], "lateral_malleolus" + s: [sx * 110, 20, 70],
            "digit_ii" + s: [sx * 100, -180, 10], "calcaneus_posterior" + s: [sx * 100, 60, 20],
        })
    return {k: np.asarray(v, float) for k, v in L.items()}


def test_region_labels_from_landmark_geometry():
    L = _stick_figure_landmarks()
    pts = {
        "head": [0, 0, 1600], "hands": [405, 0, 760], "feet": [100, -80, 20], "torso": [0, -100, 1150],
        "legs": [130, 0, 500], "arms": [300, 20, 1120], "armpits": [157, 0, 1250], "crotch": [0, 0, 790],
    }
    P = np.array(list(pts.values()), float)
    lab = ev.region_labels(P, L)
    got = [ev.REGION_NAMES[i] for i in lab]
    assert got == list(pts.keys())
    # the labels move with the body: a rigid motion of points and landmarks changes nothing
    c, s = np.cos(0.4), np.sin(0.4)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    t = np.array([50.0, -30.0, 200.0])
    lab2 = ev.region_labels(P @ Rz.T + t, {k: v @ Rz.T + t for k, v in L.items()})
    assert np.array_equal(lab, lab2)


def test_surface_points_refuse_what_they_cannot_mean():
    from bodymodel.core.surface_points import SurfacePoints, closest_surface_points

    V, F = _grid_mesh(n=4)
    with pytest.raises(ValueError, match="one of each"):
        SurfacePoints(np.zeros(3, int), np.zeros((2, 3)))
    where, _ = closest_surface_points(V[:5], V, F)
    with pytest.raises(ValueError, match="topology they were made on"):
        where.positions(V, F[:1])
    flat = np.zeros((3, 3))  # one zero-area triangle: nowhere to put a point
    with pytest.raises(ValueError, match="non-zero area"):
        closest_surface_points(V[:2], flat, np.array([[0, 1, 2]]))
