"""Per-face geometry of triangle meshes (numpy only, bpy-free): the one place for it.

    n = face_cross(V, F)          # (m,3): (V[b] - V[a]) x (V[c] - V[a]); length = twice the area
    a = face_areas(V, F)          # (m,)
    u = unit_face_normals(V, F)   # (m,3) unit normals (right-hand winding), 0 for a degenerate face

Computed coordinate by coordinate on contiguous columns: the same bits as np.cross on gathered
(m,3) rows, 2-3x faster on a 160k-face scan (np.cross's temporaries and strided gathers cost ~50 ms
there, and the input checks run on every scan).
"""
from __future__ import annotations

import numpy as np


def face_cross(vertices, faces) -> np.ndarray:
    """(V[b] - V[a]) x (V[c] - V[a]) per face (a, b, c) of faces (m,3): (m,3) float64."""
    Vt = np.ascontiguousarray(np.asarray(vertices, np.float64).T)
    Ft = np.ascontiguousarray(np.asarray(faces).T)
    x, y, z = ([Vt[d].take(Ft[k]) for k in range(3)] for d in range(3))
    x1, x2 = x[1] - x[0], x[2] - x[0]
    y1, y2 = y[1] - y[0], y[2] - y[0]
    z1, z2 = z[1] - z[0], z[2] - z[0]
    out = np.empty((Ft.shape[1], 3))
    out[:, 0] = y1 * z2 - z1 * y2
    out[:, 1] = z1 * x2 - x1 * z2
    out[:, 2] = x1 * y2 - y1 * x2
    return out


def face_areas(vertices, faces) -> np.ndarray:
    """The area of each face (m,)."""
    return 0.5 * np.linalg.norm(face_cross(vertices, faces), axis=1)


def unit_face_normals(vertices, faces) -> np.ndarray:
    """Unit face normals (m,3); a face of zero area gets (0, 0, 0)."""
    n = face_cross(vertices, faces)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, ln, out=np.zeros_like(n), where=ln > 0)
