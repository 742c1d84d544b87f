"""Model quality figures (core/model_quality.py) on planted shape spaces, and `evaluate` end to end."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from bodymodel.core.model_quality import generalization, model_quality, pc_stature_correlation, specificity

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
    p = run("evaluate", "--model", tmp_path / "nope.npz")
    assert p.returncode != 0 and "Traceback" not in p.stderr
