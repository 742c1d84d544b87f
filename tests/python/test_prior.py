"""Model prior (core/shape_fit.py) on planted models, and the model-prior rounds end to end (CLI)."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core.mesh_io import read_mesh
from bodymodel.core.shape_fit import coefficients_from_stature, fit_landmarks, fit_shape

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins" / "scans"


def planted(k=200, t=4, seed=0):
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=(k, 3)) * np.array([100.0, 60.0, 300.0])
    q, _ = np.linalg.qr(rng.normal(size=(3 * k, t)))
    comps = q.T.reshape(t, k, 3)
    var = np.array([400.0, 100.0, 25.0, 4.0])[:t]
    return mean, comps, var


def rotation(angle, axis):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def test_fit_shape_recovers_planted_coefficients_and_pose():
    mean, comps, var = planted()
    b = np.array([15.0, -8.0, 4.0, 1.0])
    r, t = rotation(0.3, (0.2, 0.1, 1.0)), np.array([50.0, -20.0, 10.0])
    target = (mean + np.einsum("i,ikd->kd", b, comps)) @ r.T + t
    fit = fit_shape(mean, comps, var, target, regularization=0.0, iterations=10)
    np.testing.assert_allclose(fit.b, b, atol=1e-6)
    np.testing.assert_allclose(fit.rotation, r, atol=1e-8)
    np.testing.assert_allclose(fit.vertices, target, atol=1e-6)
    assert fit.residual_rms < 1e-6
    shrunk = fit_shape(mean, comps, var, target, regularization=100.0)
    assert np.all(np.abs(shrunk.b) <= np.abs(fit.b) + 1e-9)   # the prior shrinks towards the mean


def test_fit_shape_continues_from_b0():
    """One alternation from the right shape (b0) lands on it; from the mean, one does not: each
    round of an ICP loop can continue the last instead of restarting."""
    mean, comps, var = planted()
    b = np.array([15.0, -8.0, 4.0, 1.0])
    r, t = rotation(0.6, (0.2, 0.1, 1.0)), np.array([50.0, -20.0, 10.0])
    target = (mean + np.einsum("i,ikd->kd", b, comps)) @ r.T + t
    warm = fit_shape(mean, comps, var, target, regularization=0.0, iterations=1, b0=b)
    np.testing.assert_allclose(warm.b, b, atol=1e-6)
    np.testing.assert_allclose(warm.vertices, target, atol=1e-6)
    cold = fit_shape(mean, comps, var, target, regularization=0.0, iterations=1)
    assert cold.residual_rms > 100 * max(warm.residual_rms, 1e-9)
    with pytest.raises(ValueError, match="b0 must be finite"):
        fit_shape(mean, comps, var, target, b0=np.array([np.nan, 0, 0, 0]))


def test_fit_landmarks_recovers_a_planted_shape_from_enough_landmarks():
    mean, comps, var = planted(k=60)
    faces = np.array([[i, i + 1, i + 2] for i in range(0, 57, 3)], np.int32)
    b = np.array([10.0, 5.0, -3.0, 2.0])
    target_shape = mean + np.einsum("i,ikd->kd", b, comps) + np.array([5.0, 0, 0])
    af = np.arange(len(faces))
    bary = np.tile([0.2, 0.3, 0.5], (len(faces), 1))
    targets = np.einsum("lc,lcd->ld", bary, target_shape[faces[af]])
    fit = fit_landmarks(mean, comps, var, af, bary, faces, targets, regularization=0.0, iterations=30)
    np.testing.assert_allclose(fit.vertices, target_shape, atol=1e-4)


def test_coefficients_from_stature_follow_a_linear_trend():
    h = np.linspace(1500, 1900, 20)
    B = np.stack([0.1 * (h - 1700), np.sin(h)], axis=1)
    b = coefficients_from_stature(B, h, 1800.0)
    assert b[0] == pytest.approx(10.0, abs=1e-9)
    with pytest.raises(ValueError, match="all equal"):
        coefficients_from_stature(B, np.full(20, 1700.0), 1800.0)


def test_bad_input_is_one_sentence():
    mean, comps, var = planted()
    with pytest.raises(ValueError, match="target must have"):
        fit_shape(mean, comps, var, mean[:-1])
    with pytest.raises(ValueError, match="weights"):
        fit_shape(mean, comps, var, mean, weights=-np.ones(len(mean)))


def run_cli(*args):
    proc = subprocess.run([sys.executable, "-m", "bodymodel.core.cli", *map(str, args)],
                          capture_output=True, text=True, env=dict(os.environ), timeout=600)
    return proc


def test_register_with_model_prior_rounds(tmp_path):
    scans = sorted(SAMPLES.glob("*.ply"))
    if len(scans) < 5:
        pytest.fail(f"the bundled sample {SAMPLES} is missing (expected committed scans)")
    d = tmp_path / "scans"
    d.mkdir()
    for s in scans[:5]:
        shutil.copy(s, d / s.name)
        shutil.copy(s.with_name(s.stem + ".landmarks.json"), d / (s.stem + ".landmarks.json"))
    # one scan stands on a floor: taken out in round 1 and again in the prior round
    from bodymodel.core.landmarks import read_landmarks
    from bodymodel.core.mesh_io import write_mesh
    from test_scan_floor import floor_under
    floored = read_mesh(d / scans[1].name)
    P, G = floor_under(floored.vertices, read_landmarks(d / (scans[1].stem + ".landmarks.json")))
    write_mesh(d / scans[1].name, np.concatenate([floored.vertices, P]),
               np.concatenate([floored.faces, G + len(floored.vertices)]))
    out = tmp_path / "out"
    proc = run_cli("register", "--template", d / scans[0].name, "--scans", d, "--out", out,
                   "--refine", "nicp", "--rounds", "2", "--prior-components", "3", "--jobs", "2",
                   "--nicp-stiffness", "30,10,3", "--prior-stiffness", "4,2")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "round 2: 5 scans refitted with the model prior" in proc.stdout
    template = read_mesh(out / "template.ply")
    for s in scans[:5]:
        reg = read_mesh(out / "registered" / f"{s.stem}.ply")
        assert reg.vertices.shape == template.vertices.shape
        assert np.array_equal(reg.faces, template.faces)
        rep = json.loads((out / "registered" / f"{s.stem}.json").read_text())
        assert rep["round"] == 2 and rep["prior"]["leave_one_out"] is True
        assert rep["prior"]["unposed"] is True       # the model is built in the template's posture
        assert rep["prealign"]["applied"] is True    # round 1 posed the template like the scan
        # the schedules given are the ones used: round 1's recorded in its options, the prior
        # round's one stage in its refinement
        assert rep["options"]["nicp_stiffness"] == [30.0, 10.0, 3.0]
        assert rep["prior_options"]["stiffness"] == [4.0, 2.0] and len(rep["refine"]["iterations"]) == 2
        # still on the scan: the refinement is pulled to the surface
        assert rep["refine"]["matched_fraction"] > 0.8
        assert reg.vertex_colors is not None          # the confidence colours survive the round
        if s == scans[1]:
            assert rep["floor"] and rep["floor"][0]["removed_faces"] == len(G), rep["floor"]
        else:
            assert rep["floor"] is None, rep["floor"]
    # more rounds in memory: every scan file is read once for all of them, the files written once
    # and the template's limb rig is built once for all of them (the template owns it)
    from bodymodel.core import articulate
    from bodymodel.core import prior_rounds as rounds_mod
    reads, builds = [], []
    real_read = rounds_mod.read_mesh
    real_build = articulate.LimbRig.__dict__["from_template"]
    rounds_mod.read_mesh = lambda path: reads.append(str(path)) or real_read(path)
    articulate.LimbRig.from_template = classmethod(
        lambda cls, *a: builds.append(1) or real_build.__func__(cls, *a))
    try:
        outcomes = rounds_mod.prior_rounds(out, [3, 4], rounds_mod.PriorOptions(components=3), jobs=2)
    finally:
        rounds_mod.read_mesh = real_read
        articulate.LimbRig.from_template = real_build
    assert sorted(outcomes) == [3, 4] and all(o.ok for r in outcomes.values() for o in r)
    assert sorted(reads) == sorted(str(d / s.name) for s in scans[:5])
    assert len(builds) == 1
    for s in scans[:5]:
        assert json.loads((out / "registered" / f"{s.stem}.json").read_text())["round"] == 4
    bad = run_cli("register", "--template", d / scans[0].name, "--scans", d, "--out", tmp_path / "o2",
                  "--rounds", "2", "--refine", "none")
    assert bad.returncode == 2 and "--refine none" in bad.stderr
    bad = run_cli("register", "--template", d / scans[0].name, "--scans", d, "--out", tmp_path / "o4",
                  "--refine", "nicp", "--nicp-stiffness", "5,10")
    assert bad.returncode == 2 and "stiff to soft" in bad.stderr and "Traceback" not in bad.stderr
    paper = run_cli("register", "--template", d / scans[0].name, "--scans", d, "--out", tmp_path / "o3",
                    "--mode", "paper")
    assert paper.returncode == 0, paper.stderr
    assert "refine" not in json.loads((tmp_path / "o3" / "registered" / f"{scans[1].stem}.json").read_text())


def test_leave_one_out_models_equal_a_pca_of_the_others():
    from bodymodel.core.prior_rounds import _LeaveOneOut
    from bodymodel.core.pca import fit_pca, generalized_procrustes

    rng = np.random.default_rng(0)
    S = rng.normal(size=(8, 50, 3)) + np.linspace(0, 1, 8)[:, None, None] * rng.normal(size=(50, 3))
    loo = _LeaveOneOut(S, 4).without(3)
    aligned = generalized_procrustes(S, "rigid")["aligned"]
    ref = fit_pca(np.delete(aligned, 3, axis=0), 4, align="none")
    np.testing.assert_allclose(loo.variances, ref.variances, rtol=1e-9)
    np.testing.assert_allclose(loo.mean, ref.mean, atol=1e-12)
    dots = np.einsum("ikd,ikd->i", loo.components, ref.components)
    np.testing.assert_allclose(np.abs(dots), 1.0, atol=1e-9)


def test_register_with_rounds_builds_the_templates_rig_once(tmp_path, monkeypatch):
    """`register --rounds 2` in one process: round 1 and the prior round share the template object
    the run registered with (summary.template), so its limb rig is built once."""
    from bodymodel.core import articulate, cli
    scans = sorted(SAMPLES.glob("*.ply"))[:4]
    d = tmp_path / "scans"
    d.mkdir()
    for s in scans:
        shutil.copy(s, d / s.name)
        shutil.copy(s.with_name(s.stem + ".landmarks.json"), d / (s.stem + ".landmarks.json"))
    builds = []
    real_build = articulate.LimbRig.__dict__["from_template"]
    monkeypatch.setattr(articulate.LimbRig, "from_template",
                        classmethod(lambda cls, *a: builds.append(1) or real_build.__func__(cls, *a)))
    rc = cli.main(["register", "--template", str(d / scans[0].name), "--scans", str(d), "--out",
                   str(tmp_path / "out"), "--rounds", "2", "--prior-components", "2", "--jobs", "2"])
    assert rc == 0
    assert len(builds) == 1
    rep = json.loads((tmp_path / "out" / "registered" / f"{scans[1].stem}.json").read_text())
    assert rep["round"] == 2 and rep["prior"]["unposed"] is True and rep["prealign"]["applied"] is True
