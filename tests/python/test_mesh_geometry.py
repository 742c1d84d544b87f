"""Per-face geometry (core/mesh_geometry.py): the cross products every area and normal comes from."""
import numpy as np

from bodymodel.core.mesh_geometry import face_areas, face_cross, unit_face_normals


def test_face_cross_is_the_cross_product_bit_for_bit():
    rng = np.random.default_rng(4)
    V = rng.normal(size=(500, 3)) * 300.0
    F = rng.integers(0, 500, size=(2000, 3))
    ref = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    assert np.array_equal(face_cross(V, F), ref)
    assert np.array_equal(face_cross(V, F.astype(np.int32)), ref)


def test_areas_and_normals_of_known_triangles():
    V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 3, 0], [1, 1, 0], [5, 5, 5]])
    F = np.array([[0, 1, 2], [0, 2, 1], [0, 1, 1], [0, 1, 3]])
    assert np.allclose(face_areas(V, F), [3.0, 3.0, 0.0, 1.0])
    n = unit_face_normals(V, F)
    assert np.allclose(n, [[0, 0, 1], [0, 0, -1], [0, 0, 0], [0, 0, 1]])   # winding sets the side; degenerate -> 0
    assert face_cross(V, F[:0]).shape == (0, 3)
