"""Loads `_bodymodel_native` and exercises each library it bundles (Embree, OpenSubdiv, BLAS, OpenMP)
and its array conversions with this NumPy.

  python tests/python/native_smoke.py [SITE_DIR]
With SITE_DIR (an unpacked wheel) the module must come from there: test_native_wheels.py runs it
in a fresh process with the system's Embree/OpenSubdiv/TBB/OpenBLAS hidden. Without, it tests the
installed module (cibuildwheel's test-command, pyproject.toml). Prints one line per check and
"OK <module path>"; exits 1 on the first failure.
"""
import sys

site = sys.argv[1] if len(sys.argv) > 1 else None
if site:
    sys.path.insert(0, site)
import numpy as np  # noqa: E402  (pip's numpy: bundles its own BLAS)

import _bodymodel_native as m  # noqa: E402

assert site is None or m.__file__.startswith(site), f"imported {m.__file__}, not the wheel's module under {site}"
# Embree: a ray straight down onto a unit square at z = 0
V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float64)
F = np.array([[0, 1, 2], [0, 2, 3]], np.int32)
hits = m.RayScene(V, F).intersect_lines(np.array([[0.3, 0.6, 1.0]]), np.array([[0.0, 0.0, -1.0]]), 10.0, 1)
assert bool(hits["hit"][0]) and abs(hits["t"][0] - 1.0) < 1e-6, hits
print("embree: ray hit at t =", float(hits["t"][0]))
# OpenSubdiv: one Catmull-Clark level of a quad gives 9 vertices, the centre the quad's mean
s = m.SubdivisionSurface(np.array([0, 1, 2, 3], np.int32), np.array([4], np.int32), 4, 1, "edge_only", False)
R = s.refine(V)
assert R.shape == (9, 3) and np.isclose(R, V.mean(axis=0)).all(axis=1).any(), R
print("opensubdiv: refined to", R.shape[0], "vertices")
# BLAS (Eigen's products) + OpenMP: PCA through the Gram matrix reconstructs its data exactly
X = np.random.default_rng(0).normal(size=(40, 3000))
d = m.pca_fit(X, 39, "gram")
B = m.pca_project(d["mean"], d["components"], X)
err = float(np.abs(m.pca_reconstruct(d["mean"], d["components"], B) - X).max())
assert err < 1e-9, err
print("pca: reconstruction error", err)
# pybind11's Eigen casters with a converting argument (a module compiled with pybind11 < 2.12 and
# run with NumPy 2 crashed here): the surface fit of an octahedron onto a larger one
OV = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float64)
OF = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]], np.int32)
fit = m.fit_surface(m.RayScene(1.1 * OV, OF), OV, OF, np.array([0], np.int64), np.full((1, 3), 1 / 3),
                    np.array([[0.37, 0.37, 0.37]]), m.SurfaceFitOptions())
radius = np.linalg.norm(np.asarray(fit.vertices), axis=1)
assert fit.steps > 0 and radius.shape == (6,) and np.all(np.abs(radius - 1.05) < 0.1), radius
print("surface fit: radii", float(radius.min()), "to", float(radius.max()), "pybind11", m.pybind11_version)
maps = open("/proc/self/maps").read() if sys.platform.startswith("linux") else ""
paths = {line.split()[-1] for line in maps.splitlines() if line.split()[-1].startswith(("/usr/lib/", "/lib/"))}
system = [p for p in paths if any(n in p for n in ("/libembree3", "/libosdCPU", "/libtbb", "/libopenblas",
                                                     "/libgfortran", "/libgomp"))]
assert not system, f"system libraries mapped into the process: {system}"
print("OK", m.__file__)
