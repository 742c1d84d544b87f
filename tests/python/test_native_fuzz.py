"""Fuzz-style robustness of the native entry points: random and perturbed arrays (empty, NaN,
infinity, huge, duplicated and degenerate, out-of-range and negative face indices, mismatched
rows) go straight into the compiled module (no Python checks in front), and every call must
either return or raise a clean exception (ValueError / the module's NativeError / TypeError);
a crash or abort of the interpreter fails the test. Runs in a child process, so a segfault is a
failure with the last case named, not the end of the test session. Deterministic (fixed seeds)."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

CHILD = textwrap.dedent(r'''
    import sys, warnings, numpy as np
    import _bodymodel_native as m
    warnings.simplefilter("ignore")
    CLEAN = (ValueError, TypeError, m.NativeError)
    rng = np.random.default_rng(int(sys.argv[1]))
    rounds = int(sys.argv[2])

    def points(n):
        kind = rng.integers(7)
        P = rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-8, 9)
        if kind == 1 and n: P[rng.integers(n)] = np.nan
        if kind == 2 and n: P[rng.integers(n)] = np.inf
        if kind == 3: P[:] = P[0] if n else 0.0            # all at one point
        if kind == 4: P[:, 2] = 0.0                         # flat
        if kind == 5: P *= 1e300                            # overflow
        return np.ascontiguousarray(P)

    def faces(n, k):
        kind = rng.integers(6)
        F = rng.integers(0, max(n, 1), size=(k, 3))
        if kind == 1 and k: F[rng.integers(k), rng.integers(3)] = n + int(rng.integers(0, 5))   # out of range
        if kind == 2 and k: F[rng.integers(k), rng.integers(3)] = -1 - int(rng.integers(0, 5))  # negative
        if kind == 3: F[:, 1] = F[:, 0]                     # degenerate
        return np.ascontiguousarray(F, dtype=np.int32)

    def call(name, fn):
        print(name, flush=True)
        try:
            fn()
        except CLEAN:
            pass

    for r in range(rounds):
        n = int(rng.choice([0, 1, 2, 3, 4, 7, 50]))
        k = int(rng.choice([0, 1, 3, 20, 60]))
        V, F, P = points(n), faces(n, k), points(int(rng.integers(0, 6)))
        call(f"{r} RayScene n={n} k={k}", lambda: m.RayScene(V, F))
        try:
            s = m.RayScene(V, F)
        except CLEAN:
            s = None
        if s is not None:
            d, W = points(len(P)), points(n)
            call(f"{r} closest_points", lambda: s.closest_points(P, float("inf"), 1))
            call(f"{r} intersect_lines", lambda: s.intersect_lines(P, d, float("inf"), 1))
            call(f"{r} cast_rays", lambda: s.cast_rays(P, d, float(rng.choice([0.0, 1.0, np.inf]))))
            call(f"{r} correspond", lambda: m.correspond(s, W, F, mode=str(rng.choice(["robust", "paper"])), threads=1))
        call(f"{r} procrustes_align", lambda: m.procrustes_align(V, points(n), None, bool(rng.integers(2))))
        call(f"{r} vertex_normals", lambda: m.vertex_normals(V, F, "mean"))
        call(f"{r} mesh_edges", lambda: m.mesh_edges(F, n))
        call(f"{r} decimate", lambda: m.decimate(V, F, int(rng.integers(0, 10))))
        call(f"{r} TPS", lambda: m.TPS(str(rng.choice(["r2logr2", "r"])), float(rng.choice([0.0, 1.0, -1.0, np.nan]))).fit(V, points(n)).apply(P))
        X = np.ascontiguousarray(rng.normal(size=(int(rng.integers(0, 5)), 3 * max(n, 1))))
        if rng.integers(3) == 0 and X.size: X[0, 0] = np.nan
        call(f"{r} pca_fit", lambda: m.pca_fit(X, int(rng.integers(-1, 5))))
        S = np.ascontiguousarray(rng.normal(size=(int(rng.integers(0, 4)), max(n, 1), 3)))
        call(f"{r} generalized_procrustes", lambda: m.generalized_procrustes(S, str(rng.choice(["rigid", "similarity", "bad"]))))
    print("DONE", flush=True)
''')


@pytest.mark.parametrize("seed", [1, 2])
def test_native_entry_points_never_crash_on_random_and_broken_arrays(seed, tmp_path):
    try:
        from bodymodel.core import native  # noqa: F401  (the compiled module must load)
    except ImportError as exc:
        pytest.skip(f"native module not built: {exc}")
    import _bodymodel_native
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([os.path.dirname(_bodymodel_native.__file__), env.get("PYTHONPATH", "")])
    script = tmp_path / "fuzz_child.py"
    script.write_text(CHILD)
    proc = subprocess.run([sys.executable, str(script), str(seed), "150"], capture_output=True, text=True,
                          env=env, timeout=600)
    last = proc.stdout.strip().splitlines()[-1:] or ["(nothing)"]
    assert proc.returncode == 0 and last == ["DONE"], (
        f"the native module died (exit {proc.returncode}) at case {last[0]!r}:\n{proc.stderr[-3000:]}")
