"""Landmarks predicted on new scans (core/predict_landmarks.py, `predict-landmarks`): the bundled
mannequins, a model built from 11 of them by the default-model builder, the 12th held out and placed
anew (rotated about the vertical, tilted, moved, +Y up, in metres)."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core.articulate import axis_rotation
from bodymodel.core.landmarks import read_landmarks, read_prediction_info, write_predicted_landmarks
from bodymodel.core.mesh_io import Mesh, read_mesh, write_mesh
from bodymodel.core.model_file import load_model
from bodymodel.core.predict_landmarks import (PredictionError, detect_units, predict_landmarks,
                                              default_model_path)

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins" / "scans"
Y_UP = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])     # +Z up -> +Y up


def run(*a):
    return subprocess.run([sys.executable, "-m", "bodymodel.core.cli", *map(str, a)], capture_output=True,
                          text=True, env=dict(os.environ), timeout=600)


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    root = tmp_path_factory.mktemp("predict")
    scans = sorted(SAMPLES.glob("*.ply"))
    (root / "samples" / "scans").mkdir(parents=True)
    for s in scans[:-1]:
        shutil.copy(s, root / "samples" / "scans" / s.name)
        shutil.copy(s.with_name(s.stem + ".landmarks.json"), root / "samples" / "scans" / (s.stem + ".landmarks.json"))
    path = default_model_path(build_dir=root / "build", samples=root / "samples")
    assert path == root / "build" / "default-model" / "model.npz" and path.is_file()
    assert default_model_path(build_dir=root / "build", samples=root / "nowhere") == path   # built once, reused
    return load_model(path), scans[-1], root


def _placed(scan, yaw, tilt, t, scale, up_y):
    A = axis_rotation([1.0, 0.3, 0.0], tilt) @ axis_rotation([0, 0, 1], yaw)
    if up_y:
        A = Y_UP @ A
    return Mesh(scale * (scan.vertices @ A.T + t), scan.faces), A


def _mean_error(pred, given, A, t, scale):
    back = {n: (np.asarray(p) / scale - t) @ A for n, p in pred.landmarks.items()}
    return float(np.mean([np.linalg.norm(back[n] - given[n]) for n in back if n in given]))


@pytest.mark.parametrize("yaw,tilt,up_y,scale", [(0.0, 0.0, False, 1.0), (137.0, 4.0, True, 0.001),
                                                  (250.0, -5.0, False, 0.001), (300.0, 3.0, True, 1.0)])
def test_held_out_mannequin_in_any_placement(held_out, yaw, tilt, up_y, scale):
    model, scan_path, _ = held_out
    scan = read_mesh(scan_path)
    given = read_landmarks(scan_path.with_name(scan_path.stem + ".landmarks.json"))
    t = np.array([812.0, -1400.0, 355.0])
    moved, A = _placed(scan, yaw, tilt, t, scale, up_y)
    pred = predict_landmarks(model, moved, scan_label=scan_path.name)
    assert pred.units == ("m" if scale < 1 else "mm")
    assert pred.up_axis == ("+Y" if up_y else "+Z")
    assert set(pred.landmarks) == set(model.landmark_names) and not pred.given
    assert all(0.0 <= c <= 1.0 for c in pred.confidence.values())
    err = _mean_error(pred, given, A, t, scale)
    assert err < 15.0, f"mean landmark error {err:.1f} mm ({pred.report()})"
    # the fitted template comes back in the scan's frame and units
    assert pred.vertices.shape == model.mean.shape
    assert np.ptp(pred.vertices, axis=0).max() == pytest.approx(np.ptp(moved.vertices, axis=0).max(), rel=0.1)


def test_a_few_given_landmarks_align_and_stay(held_out):
    model, scan_path, _ = held_out
    scan = read_mesh(scan_path)
    given = read_landmarks(scan_path.with_name(scan_path.stem + ".landmarks.json"))
    t = np.array([-50.0, 90.0, 1000.0])
    moved, A = _placed(scan, 75.0, 2.0, t, 1.0, True)
    few = {n: given[n] @ A.T + t for n in ("vertex", "acromion_l", "acromion_r", "lateral_malleolus_r")}
    pred = predict_landmarks(model, moved, given=few)
    assert sorted(pred.given) == sorted(few)
    for n, p in few.items():
        assert np.allclose(pred.landmarks[n], p) and pred.confidence[n] == 1.0
    assert _mean_error(pred, given, A, t, 1.0) < 15.0
    with pytest.raises(PredictionError, match="at least 3"):
        predict_landmarks(model, moved, given={"vertex": few["vertex"], "acromion_l": few["acromion_l"]})


def test_what_is_not_a_body_is_reported_in_one_sentence(held_out):
    model, _, _ = held_out
    # a cube: no longest axis, not a standing body
    v = np.array([[x, y, z] for x in (0, 500) for y in (0, 500) for z in (0, 500)], float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                  [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int32)
    with pytest.raises(PredictionError, match="cube.ply: .*cannot be aligned"):
        predict_landmarks(model, Mesh(v, f), scan_label="cube.ply")
    # a long thin box: body-like proportions, but no body to fit
    with pytest.raises(PredictionError, match="box.ply: cannot be aligned to the model"):
        predict_landmarks(model, Mesh(v * [0.6, 0.3, 3.4], f), scan_label="box.ply")


def test_units_detection():
    assert detect_units(1.72, 1650.0) == ("m", 1000.0)
    assert detect_units(1720.0, 1650.0) == ("mm", 1.0)
    assert detect_units(172.0, 1650.0) == ("cm", 10.0)


def test_predicted_landmark_file_round_trip(tmp_path):
    p = tmp_path / "s.landmarks.json"
    write_predicted_landmarks(p, {"vertex": [1, 2, 3], "sellion": [4, 5, 6]}, {"vertex": 0.9, "sellion": 1.0},
                              units="m", given=["sellion"], info={"up_axis": "+Y"})
    assert set(read_landmarks(p)) == {"vertex", "sellion"}            # any reader reads the points
    info = read_prediction_info(p)
    assert info["confidence"] == {"vertex": 0.9, "sellion": 1.0} and info["given"] == ["sellion"]
    assert info["up_axis"] == "+Y" and json.loads(p.read_text())["units"] == "m"
    write_predicted_landmarks(tmp_path / "plain.landmarks.json", {"vertex": [0, 0, 0]}, {"vertex": 1.0})
    assert read_prediction_info(SAMPLES / "mq000.landmarks.json") is None
    with pytest.raises(ValueError, match="no confidence for landmark 'vertex'"):
        write_predicted_landmarks(p, {"vertex": [1, 2, 3]}, {})


def test_cli_predicts_a_scan_and_a_folder(held_out, tmp_path):
    model, scan_path, root = held_out
    model_file = root / "build" / "default-model" / "model.npz"
    scan = read_mesh(scan_path)
    moved, A = _placed(scan, 200.0, 0.0, np.zeros(3), 0.001, True)
    folder = tmp_path / "scans"
    folder.mkdir()
    write_mesh(folder / "a.ply", moved.vertices, moved.faces)
    out = tmp_path / "a.predicted.landmarks.json"
    p = run("predict-landmarks", "--model", model_file, "--scan", folder / "a.ply", "--out", out)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "units m" in p.stdout and "+Y up" in p.stdout
    info = read_prediction_info(out)
    assert set(info["confidence"]) == set(model.landmark_names) and info["up_axis"] == "+Y"
    assert json.loads(out.read_text())["units"] == "m"
    # a folder, with one scan that is no body: the other is still done, the exit code says it
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    f = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                  [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]], np.int32)
    write_mesh(folder / "cube.ply", v, f)
    p = run("predict-landmarks", "--model", model_file, "--scans", folder, "--out", tmp_path / "pred")
    assert p.returncode == 1
    assert (tmp_path / "pred" / "a.landmarks.json").is_file() and not (tmp_path / "pred" / "cube.landmarks.json").exists()
    assert "cube.ply" in p.stderr and "cannot be aligned" in p.stderr
    p = run("predict-landmarks", "--model", model_file, "--scans", folder, "--given", out, "--out", tmp_path / "x")
    assert p.returncode == 2 and "--given goes with one --scan" in p.stderr


def test_caesar_landmark_set():
    from bodymodel.core.landmarks import (CAESAR_LANDMARKS, DEFAULT_LANDMARKS, landmark_set,
                                          validate_landmark_definitions)
    assert len(CAESAR_LANDMARKS) == 73 and landmark_set("caesar") is CAESAR_LANDMARKS
    assert landmark_set("standard") is DEFAULT_LANDMARKS
    validate_landmark_definitions(CAESAR_LANDMARKS)       # unique names, mirrors pair up
    names = {d.name for d in CAESAR_LANDMARKS}
    # the standard set's points that CAESAR has carry the same names (all but vertex and pronasale)
    assert {d.name for d in DEFAULT_LANDMARKS} - names == {"vertex", "pronasale"}
    assert sum(d.mirror is None for d in CAESAR_LANDMARKS) == 9 and all(d.description for d in CAESAR_LANDMARKS)
    with pytest.raises(ValueError, match="no landmark set named 'smpl'"):
        landmark_set("smpl")


def _held_out_with_upper_arms_turned(held_out, degrees):
    """(model, posed scan, its posed landmarks, the arm landmarks' names): the held-out mannequin
    with both upper arms turned (conftest.upper_arms_turned)."""
    from conftest import upper_arms_turned
    model, scan_path, _ = held_out
    return (model, *upper_arms_turned(scan_path, degrees))


def test_other_arm_postures_are_fitted_with_the_limbs_posed(held_out):
    """The held-out mannequin re-posed with the add-on's own rig (left arm lowered 20 deg towards the
    side, right arm raised 15 deg): the rigid model fit leaves the arms where the model has them; the
    articulated fit (pose_limbs="auto", the default) turns them and the arm landmarks follow."""
    from bodymodel.core.predict_landmarks import PredictOptions
    turns = {"upper_arm_l": 20.0, "upper_arm_r": -15.0}
    model, posed, posed_lms, arms = _held_out_with_upper_arms_turned(held_out, lambda name, _d, _down: turns[name])

    def arm_error(pose_limbs):
        pred = predict_landmarks(model, posed, options=PredictOptions(pose_limbs=pose_limbs))
        return float(np.mean([np.linalg.norm(pred.landmarks[n] - posed_lms[n]) for n in arms])), pred

    rigid, _ = arm_error("rigid")
    limbs, pred = arm_error("auto")
    assert "the limbs posed" in pred.alignment and pred.articulation == "limbs"
    assert limbs < 0.7 * rigid, f"arm landmarks {limbs:.1f} mm with the limbs posed, {rigid:.1f} mm rigid"


def test_arms_at_the_sides_are_fitted_with_the_limbs_posed(held_out):
    """The held-out mannequin with both arms lowered to the sides (3 deg short of hanging straight
    down, with the add-on's own rig). The model fit alone (no refinement, which on a smooth
    mannequin slides a misplaced arm part of the way): the rigid fit leaves the model's arms out and
    bends its shape space towards the posture; the posture step, starting again from the model's
    mean shape, puts every arm landmark within 15 mm (it was 26 mm when it started from the rigid
    fit's shape) and their mean under half the rigid fit's."""
    from bodymodel.core.articulate import rotation_angle_deg, rotation_between
    from bodymodel.core.predict_landmarks import PredictOptions
    model, posed, posed_lms, arms = _held_out_with_upper_arms_turned(
        held_out, lambda _name, d, down: rotation_angle_deg(rotation_between(d, down)) - 3.0)

    def arm_errors(pose_limbs):
        pred = predict_landmarks(model, posed, options=PredictOptions(pose_limbs=pose_limbs, refine=False))
        return np.array([np.linalg.norm(pred.model_landmarks[n] - posed_lms[n]) for n in arms]), pred

    rigid, _ = arm_errors("rigid")
    limbs, pred = arm_errors("auto")
    assert pred.articulation == "limbs", pred.alignment
    assert limbs.mean() < 0.5 * rigid.mean() and limbs.max() < 15.0, \
        f"arm landmarks {np.round(limbs)} mm with the limbs posed, {np.round(rigid)} mm rigid"
