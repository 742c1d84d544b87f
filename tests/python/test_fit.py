"""`fit` of a model to a new person (core/person_fit.py): a scan, landmarks alone, stature (bundled sample)."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core.person_fit import fit_stature
from bodymodel.core.mesh_io import read_mesh
from bodymodel.core.model_file import load_model

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins" / "scans"


def run(*a):
    return subprocess.run([sys.executable, "-m", "bodymodel.core.cli", *map(str, a)], capture_output=True,
                          text=True, env=dict(os.environ), timeout=600)


@pytest.fixture(scope="module")
def held_out_model(tmp_path_factory):
    """A model of the bundled mannequins without the last one (held out for the fit)."""
    root = tmp_path_factory.mktemp("fit")
    scans = sorted(SAMPLES.glob("*.ply"))
    train = root / "train"
    train.mkdir()
    for s in scans[:-1]:
        shutil.copy(s, train / s.name)
        shutil.copy(s.with_name(s.stem + ".landmarks.json"), train / (s.stem + ".landmarks.json"))
    p = run("register", "--template", scans[0], "--scans", train, "--out", root / "out", "--jobs", "2")
    assert p.returncode == 0, p.stderr
    p = run("build-model", "--registered", root / "out", "--out", root / "m.npz", "--components", "8")
    assert p.returncode == 0, p.stderr
    return root / "m.npz", scans[-1], root


def test_fit_a_held_out_scan(held_out_model):
    model, scan, root = held_out_model
    out = root / "fit_scan.ply"
    p = run("fit", "--model", model, "--scan", scan, "--out", out)
    assert p.returncode == 0, p.stdout + p.stderr
    rep = json.loads(out.with_suffix(".json").read_text())
    assert rep["from"] == "scan" and rep["residual"]["mean"] < 5.0
    m = load_model(model)
    fitted = read_mesh(out)
    assert fitted.vertices.shape == m.mean.shape and np.array_equal(fitted.faces, m.faces)


def test_fit_from_landmarks_and_from_stature(held_out_model):
    model, scan, root = held_out_model
    p = run("fit", "--model", model, "--landmarks", scan.with_name(scan.stem + ".landmarks.json"),
            "--out", root / "fit_lm.ply")
    assert p.returncode == 0, p.stderr
    residual = json.loads((root / "fit_lm.json").read_text())["residual"]
    assert residual["landmark_rms"] < 20.0
    assert residual["landmark_rms"] == min(residual["candidates"].values())   # "auto": the nearer kept
    m = load_model(model)
    res = fit_stature(m, 1750.0)
    assert res.residual["stature_mm"] == pytest.approx(1750.0, rel=0.02)
    p = run("fit", "--model", model, "--out", root / "x.ply")
    assert p.returncode != 0 and "--stature" in p.stderr and "Traceback" not in p.stderr


def test_a_scan_in_another_posture_is_fitted_with_the_limbs_posed(held_out_model):
    """The held-out mannequin re-posed (arms raised, a knee bent) by the rig: the articulated fit
    follows the posture, the rigid one cannot, and "auto" keeps the articulated one."""
    from bodymodel.core.articulate import LimbRig
    from bodymodel.core.person_fit import fit_scan
    from bodymodel.core.landmarks import read_landmarks
    from bodymodel.core.mesh_io import Mesh
    from test_articulate import posed_copy
    model_path, scan_path, _ = held_out_model
    model = load_model(model_path)
    scan = read_mesh(scan_path)
    lms = read_landmarks(scan_path.with_name(scan_path.stem + ".landmarks.json"))
    rig = LimbRig.from_template(scan.vertices, scan.faces, lms)
    R, t = posed_copy(rig, {"upper_arm_l": ((0, 1, 0), 22.0), "upper_arm_r": ((0, 1, 0), -18.0),
                            "lower_arm_l": ((1, 0, 0), -25.0), "shin_r": ((1, 0, 0), 15.0)})
    names = list(lms)
    posed_scan = Mesh(vertices=rig.pose(R, t), faces=scan.faces)
    posed_lms = dict(zip(names, rig.pose_points(np.array([lms[n] for n in names]), R, t)))
    rigid = fit_scan(model, posed_scan, posed_lms, articulation="rigid")
    limbs = fit_scan(model, posed_scan, posed_lms, articulation="limbs")
    auto = fit_scan(model, posed_scan, posed_lms)
    assert limbs.residual["mean"] < 0.6 * rigid.residual["mean"], (limbs.residual, rigid.residual)
    assert auto.residual["articulation"] == "limbs"
    assert auto.residual["mean"] == pytest.approx(limbs.residual["mean"])
    with pytest.raises(ValueError, match="articulation"):
        fit_scan(model, posed_scan, posed_lms, articulation="bones")


def test_landmarks_of_another_arm_posture_are_met_by_the_rig(held_out_model):
    """The model holds shape, not posture (build-model turns the limbs back to the template's):
    the held-out mannequin's landmarks with both upper arms lowered 25 deg are met by posing the
    model's rig ("limbs"), far nearer than by the shape and a rigid pose alone."""
    from conftest import upper_arms_turned
    from bodymodel.core.person_fit import fit_landmarks_only
    model_path, scan_path, _ = held_out_model
    model = load_model(model_path)
    assert model.metadata["posture"] == "template"
    _, lowered, _ = upper_arms_turned(scan_path, lambda *_: 25.0)
    rigid = fit_landmarks_only(model, lowered, articulation="rigid").residual["landmark_rms"]
    res = fit_landmarks_only(model, lowered)
    assert res.residual["articulation"] == "limbs"
    assert res.residual["landmark_rms"] < 0.5 * rigid, (res.residual, rigid)
