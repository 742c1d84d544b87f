"""Model quality figures (core/model_quality.py) on planted shape spaces, and `evaluate` end to end."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

import pytest

from bodymodel.core.model_quality import (format_shape_key_artifacts, generalization, model_quality,
                                          pc_stature_correlation, shape_key_artifacts, specificity)
from bodymodel.core.pca import fit_pca

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins" / "scans"


def planted_shapes(n=12, k=150, rank=3, seed=1):
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(k, 3)) * [100.0, 50.0, 500.0]
    modes = rng.normal(size=(rank, k, 3))
    modes[0] = base / 10.0            # mode 1 scales the body: stature
    b = rng.normal(size=(n, rank)) * [3.0, 1.0, 0.5][:rank]
    return base[None] + np.einsum("nr,rkd->nkd", b, modes)


def test_generalization_reaches_zero_at_the_planted_rank():
    S = planted_shapes()
    g = generalization(S, 5, align="none")
    assert g[0] > g[1] > g[2]
    assert g[2] < 1e-6 * g[0] and np.all(g[2:] < 1e-6 * g[0])


def test_specificity_and_stature_correlation():
    S = planted_shapes()
    sp = specificity(S, 3, samples=50, align="none")
    assert np.all(sp > 0) and np.all(np.isfinite(sp))
    r = pc_stature_correlation(S, 3, align="none")
    assert abs(r[0]) > 0.95
    q = model_quality(S, 4, specificity_samples=20)
    assert len(q["generalization_mm"]) == 4 and q["compactness"][-1] <= 1.0 + 1e-9


def test_evaluate_command_on_the_bundled_sample(tmp_path):
    env = dict(os.environ)
    run = lambda *a: subprocess.run([sys.executable, "-m", "bodymodel.core.cli", *map(str, a)],  # noqa: E731
                                    capture_output=True, text=True, env=env, timeout=600)
    out = tmp_path / "out"
    p = run("register", "--template", SAMPLES / "mq000.ply", "--scans", SAMPLES, "--out", out, "--jobs", "2")
    assert p.returncode == 0, p.stderr
    p = run("build-model", "--registered", out, "--out", tmp_path / "m.npz", "--components", "6")
    assert p.returncode == 0, p.stderr
    p = run("evaluate", "--model", tmp_path / "m.npz", "--registered", out, "--components", "5",
            "--out", tmp_path / "ev")
    assert p.returncode == 0, p.stdout + p.stderr
    rep = json.loads((tmp_path / "ev" / "evaluation.json").read_text())
    assert len(rep["generalization_mm"]) == 5 and (tmp_path / "ev" / "model_curves.png").stat().st_size > 1000
    assert abs(rep["pc_stature_correlation"][0]) > 0.9   # the mannequins vary mostly in stature
    art = rep["shape_key_artifacts"]
    assert art["n_components"] == 5 and len(art["per_pc"]) == 5 and 0.0 <= art["folded_fraction"] <= 1.0
    assert "shape-key artifacts at +-3 sd" in p.stdout and "PC5" in p.stdout
    assert "pictures_unavailable" not in rep
    # a Python without matplotlib (a researcher's own venv): the figures all the same, no PNG, the reason
    blocked = ("import sys; sys.modules['matplotlib'] = None; from bodymodel.core.cli import main; "
               f"sys.exit(main(['evaluate', '--model', {str(tmp_path / 'm.npz')!r}, '--registered', {str(out)!r}, "
               f"'--components', '5', '--out', {str(tmp_path / 'ev2')!r}]))")
    p = subprocess.run([sys.executable, "-c", blocked], capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    rep2 = json.loads((tmp_path / "ev2" / "evaluation.json").read_text())
    assert np.allclose(rep2["generalization_mm"], rep["generalization_mm"], rtol=1e-9)
    assert "matplotlib" in rep2["pictures_unavailable"] and not (tmp_path / "ev2" / "model_curves.png").exists()
    assert "pictures: not drawn (matplotlib" in p.stdout
    p = run("evaluate", "--model", tmp_path / "nope.npz")
    assert p.returncode != 0 and "Traceback" not in p.stderr


# ---------------------------------------------------------------- shape-key artifacts
def icosphere(level):
    t = (1 + 5 ** 0.5) / 2
    V = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t), (0, -1, -t), (0, 1, -t),
         (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    F = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2),
         (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11),
         (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    V = [np.array(v, float) / np.linalg.norm(v) for v in V]
    for _ in range(level):
        mid = {}

        def m(a, b):
            k = (min(a, b), max(a, b))
            if k not in mid:
                q = V[a] + V[b]
                V.append(q / np.linalg.norm(q))
                mid[k] = len(V) - 1
            return mid[k]
        F = [f for a, b, c in F for f in ((a, m(a, b), m(c, a)), (b, m(b, c), m(a, b)), (c, m(c, a), m(b, c)),
                                          (m(a, b), m(b, c), m(c, a)))]
    return np.array(V), np.array(F, np.int32)


def smooth_bodies(n=12, seed=0):
    """Ellipsoids of random radii with a smooth random bulge: a smooth shape family."""
    U, F = icosphere(3)
    rng = np.random.default_rng(seed)
    S = []
    for _ in range(n):
        r = np.array([100.0, 80.0, 300.0]) * (1 + 0.08 * rng.standard_normal(3))
        bulge = 1 + 0.05 * rng.standard_normal() * U[:, 0] * U[:, 2]
        S.append(U * r * bulge[:, None])
    return np.array(S), F


def test_noisy_registrations_give_a_model_with_more_artifacts_than_smooth_ones():
    S, F = smooth_bodies()
    edge = np.linalg.norm(S[0][F[:, 0]] - S[0][F[:, 1]], axis=1).mean()
    noisy = S + np.random.default_rng(5).standard_normal(S.shape) * 0.2 * edge   # per-vertex jitter
    arts = []
    for shapes in (S, noisy):
        pca = fit_pca(shapes, 5, align="rigid")
        arts.append(shape_key_artifacts(pca.mean, pca.components, pca.variances, F))
    smooth, rough = arts
    assert smooth["n_components"] == rough["n_components"] == 5
    assert smooth["folded_fraction"] == 0.0 and smooth["roughness_deg"] < 2.0
    assert rough["folded_fraction"] > 0.02 and rough["roughness_deg"] > 10 * smooth["roughness_deg"]
    for a, b in zip(smooth["per_pc"], rough["per_pc"]):   # every PC of the noisy model is worse
        for side in ("plus", "minus"):
            assert b[side]["roughness_deg"] > a[side]["roughness_deg"]
    lines = format_shape_key_artifacts(rough)
    assert len(lines) == 7 and "PC5" in lines[5]


def test_rigid_motion_and_scaling_are_not_artifacts():
    U, F = icosphere(2)
    M = U * [100.0, 80.0, 300.0]
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    comps = np.stack([M @ R.T * 1.3 + [5.0, -3.0, 20.0] - M])     # x(+1) = a similarity of the mean
    comps /= np.linalg.norm(comps)
    var = np.array([(np.linalg.norm(M @ R.T * 1.3 + [5.0, -3.0, 20.0] - M) / 3.0) ** 2])
    art = shape_key_artifacts(M, comps, var, F, n_components=5)
    assert art["n_components"] == 1
    assert art["per_pc"][0]["plus"]["folded_faces"] == 0 and art["per_pc"][0]["plus"]["roughness_deg"] < 1e-9


def _tri_soup(m):
    """m disjoint unit right triangles in z = 0 (normals +z), vertex 3i+2 at (0, 1, 0) of its own."""
    base = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    V = np.concatenate([base + [3.0 * i, 0.0, 0.0] for i in range(m)])
    return V, np.arange(3 * m, dtype=np.int32).reshape(m, 3)


def test_folded_fraction_closed_form():
    """PC1 at +3 sd flips faces 0-2 (180 deg) and tilts face 3 by 61 deg, face 4 by 59 deg; at -3 sd
    the same displacement reversed turns nothing by more than 31 deg. PC2 flips face 9 at -3 sd only."""
    m = 10
    M, F = _tri_soup(m)
    d1 = np.zeros_like(M)
    d1[3 * np.arange(3) + 2] = [0.0, -2.0, 0.0]                       # (0,1,0) -> (0,-1,0): flipped
    for f, deg in ((3, 61.0), (4, 59.0)):                              # rotate the apex about the x axis
        t = np.radians(deg)
        d1[3 * f + 2] = [0.0, np.cos(t) - 1.0, np.sin(t)]
    d2 = np.zeros_like(M)
    d2[3 * 9 + 2] = [0.0, 2.0, 0.0]                                    # -3 sd: (0,1,0) -> (0,-1,0)
    comps, sd = [], []
    for d in (d1, d2):
        nrm = np.linalg.norm(d)
        comps.append(d / nrm)
        sd.append(nrm / 3.0)                                           # 3 sd = exactly d
    comps, var = np.stack(comps), np.array(sd) ** 2
    assert abs(np.tensordot(comps[0], comps[1], 2)) < 1e-15           # orthonormal
    art = shape_key_artifacts(M, comps, var, F, n_components=5, sigma=3.0, fold_deg=60.0)
    assert art["n_components"] == 2 and art["n_faces"] == m and art["degenerate_mean_faces"] == 0
    pc1, pc2 = art["per_pc"]
    assert pc1["plus"]["folded_faces"] == 4 and pc1["plus"]["folded_fraction"] == pytest.approx(0.4)
    assert pc1["minus"]["folded_faces"] == 0
    assert pc2["plus"]["folded_faces"] == 0 and pc2["minus"]["folded_faces"] == 1
    assert art["folded_faces"] == 5 and art["folded_fraction"] == pytest.approx(5 / (4 * m))
    assert art["worst_pc"] == 1 and art["worst_folded_fraction"] == pytest.approx(0.4)
    # a stricter threshold also counts the 59 deg face; sigma = 1.5 tilts nothing past 60 deg except flips
    assert shape_key_artifacts(M, comps, var, F, fold_deg=58.0)["per_pc"][0]["plus"]["folded_faces"] == 5
    half = shape_key_artifacts(M, comps, var, F, sigma=1.5)
    assert half["per_pc"][0]["plus"]["folded_faces"] == 3      # the apex at (0,0,0): collapsed = folded


def test_roughness_closed_form_on_a_hinge():
    """Two triangles sharing an edge, folded about it by 30 deg at +3 sd: roughness = 30 deg."""
    M = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    F = np.array([[0, 2, 1], [0, 1, 3]], np.int32)                      # both normals +z, shared edge 0-1
    t = np.radians(30.0)
    d = np.zeros_like(M)
    d[3] = [-np.cos(t) + 1.0, 0.0, np.sin(t)]                          # rotate vertex 3 about the y axis
    comp = d / np.linalg.norm(d)
    art = shape_key_artifacts(M, comp[None], np.array([(np.linalg.norm(d) / 3.0) ** 2]), F)
    assert art["interior_edges"] == 1 and art["mean_shape_roughness_deg"] == pytest.approx(0.0, abs=1e-12)
    assert art["per_pc"][0]["plus"]["roughness_deg"] == pytest.approx(30.0, abs=1e-9)
    assert art["per_pc"][0]["plus"]["folded_faces"] == 0


def test_shape_key_artifacts_rejects_mismatched_input():
    M, F = _tri_soup(2)
    with pytest.raises(ValueError):
        shape_key_artifacts(M, np.zeros((1, 5, 3)), np.ones(1), F)
    with pytest.raises(ValueError):
        shape_key_artifacts(M, np.zeros((1, 6, 3)), np.ones(1), F + 10)
