"""A corpus of bad inputs, made by code from the bundled mannequins (nothing committed): each is
refused up front (core/validate.py) with one sentence that names the file and, where there is
one, the landmark; a registration whose own figures say it is garbage fails the QA gate
(core/registration_qa.py) and is not written as registered; the CLI reports each on one line, still does the
other scans, and exits non-zero."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core import registration_qa, validate
from bodymodel.core.landmarks import read_landmarks, write_landmarks
from bodymodel.core.mesh_io import Mesh, read_mesh, write_mesh

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins" / "scans"
LABEL = "scans/bad.ply"
LM_LABEL = "scans/bad.landmarks.json"


@pytest.fixture(scope="module")
def body():
    """(Mesh, landmarks) of one bundled mannequin (mm)."""
    p = sorted(SAMPLES.glob("*.ply"))[1]
    return read_mesh(p), read_landmarks(p.with_name(p.stem + ".landmarks.json"))


def _mesh_error(vertices, faces, units="mm") -> str:
    with pytest.raises(validate.InputError) as e:
        validate.check_mesh(vertices, faces, label=LABEL, role="scan", units=units)
    msg = str(e.value)
    assert msg.startswith(LABEL + ":") and "\n" not in msg
    return msg


def _landmark_error(body_mesh, lms, *, closest=True) -> str:
    facts = validate.check_mesh(body_mesh.vertices, body_mesh.faces, label=LABEL, units="mm")
    fn = None
    if closest:
        from bodymodel.core.correspondence import RayScene
        fn = RayScene(body_mesh.vertices, body_mesh.faces).closest_points
    with pytest.raises(validate.InputError) as e:
        validate.check_landmarks(lms, facts, label=LM_LABEL, closest=fn)
    msg = str(e.value)
    assert msg.startswith(LM_LABEL + ":") and "\n" not in msg
    return msg


# --------------------------------------------------------------------------- meshes

def test_good_bodies_pass_every_check(body):
    mesh, lms = body
    facts = validate.check_mesh(mesh.vertices, mesh.faces, label=LABEL, units="mm")
    assert 1400 < facts.height < 2000 and facts.n_degenerate < facts.n_faces
    from bodymodel.core.correspondence import RayScene
    validate.check_landmarks(lms, facts, label=LM_LABEL, closest=RayScene(mesh.vertices, mesh.faces).closest_points)
    for p in sorted(SAMPLES.glob("*.ply")):   # the whole bundled demo, without surface distance (fast)
        m, l = read_mesh(p), read_landmarks(p.with_name(p.stem + ".landmarks.json"))
        validate.check_landmarks(l, validate.check_mesh(m.vertices, m.faces, label=str(p), units="mm"),
                                 label=str(p))


def test_point_cloud_says_so_and_what_to_do(body):
    msg = _mesh_error(body[0].vertices, np.zeros((0, 3), np.int32))
    assert "point cloud" in msg and "mesh it first" in msg


def test_all_degenerate_faces(body):
    mesh = body[0]
    F = np.repeat(np.arange(len(mesh.faces))[:, None] % len(mesh.vertices), 3, axis=1)   # (i, i, i)
    assert "all" in _mesh_error(mesh.vertices, F) and "zero area" in _mesh_error(mesh.vertices, F)
    # collinear corners: every face on one line
    V = np.zeros((30, 3)); V[:, 2] = np.linspace(0, 1700, 30)
    F = np.array([[i, i + 1, i + 2] for i in range(28)])
    assert "zero area" in _mesh_error(V, F)


def test_no_vertices_and_non_finite_vertices(body):
    assert "no vertices" in _mesh_error(np.zeros((0, 3)), np.zeros((0, 3), np.int32))
    V = body[0].vertices.copy()
    V[[5, 17]] = np.nan
    msg = _mesh_error(V, body[0].faces)
    assert "non-finite" in msg and "vertex 5" in msg
    V[5] = [np.inf, 0, 0]
    assert "non-finite" in _mesh_error(V, body[0].faces)


def test_face_index_out_of_range(body):
    F = body[0].faces.copy()
    F[3, 1] = len(body[0].vertices) + 10
    assert "face 3" in _mesh_error(body[0].vertices, F)


@pytest.mark.parametrize("height, hint", [(2.0, "look like metres"), (2e6, "not a person's size"),
                                          (170.0, "look like centimetres"), (0.02, "not a person's size")])
def test_absurd_units(body, height, hint):
    """Coordinates for a body 2 mm (or 2 km, ...) tall while the landmark file says "mm"."""
    V = body[0].vertices
    msg = _mesh_error(V * (height / np.ptp(V, axis=0).max()), body[0].faces)
    assert f"is {height:.4g} mm tall" in msg and hint in msg


def test_absurd_size_without_declared_units(body):
    V = body[0].vertices
    msg = _mesh_error(V * 1e-5, body[0].faces, units=None)
    assert "tall" in msg and "millimetres" in msg
    validate.check_mesh(V * 1e-3, body[0].faces, label=LABEL, units=None)    # metres: fine
    assert "look like millimetres" in _mesh_error(V, body[0].faces, units="m")   # mm coordinates, "m" declared


# --------------------------------------------------------------------------- landmarks

def test_all_landmarks_at_one_point(body):
    lms = {n: np.array([100.0, 20.0, 900.0]) for n in body[1]}
    msg = _landmark_error(body[0], lms)
    assert "at one point" in msg and "place each" in msg


def test_coplanar_landmarks(body):
    lms = {n: p * np.array([1.0, 0.0, 1.0]) + np.array([0, 5.0, 0]) for n, p in body[1].items()}   # y flattened
    msg = _landmark_error(body[0], lms, closest=False)
    assert "one plane" in msg


def test_collinear_landmarks(body):
    lms = {n: np.array([0.0, 0.0, p[2]]) for n, p in body[1].items()}
    assert "one line" in _landmark_error(body[0], lms, closest=False)


def test_two_landmarks_at_the_same_point(body):
    lms = dict(body[1])
    lms["olecranon_l"] = lms["acromion_l"].copy()
    msg = _landmark_error(body[0], lms)
    assert "'acromion_l' and 'olecranon_l' are at the same point" in msg


def test_one_left_right_pair_swapped(body):
    lms = dict(body[1])
    lms["olecranon_l"], lms["olecranon_r"] = lms["olecranon_r"], lms["olecranon_l"]
    msg = _landmark_error(body[0], lms)
    assert "'olecranon_l' and 'olecranon_r' are swapped" in msg


def test_every_pair_swapped_is_the_viewers_left(body):
    lms = {}
    for n, p in body[1].items():
        m = n[:-2] + ("_r" if n.endswith("_l") else "_l") if n.endswith(("_l", "_r")) else n
        lms[m] = p
    msg = _landmark_error(body[0], lms)
    assert "every left landmark lies on the body's right" in msg and "viewer" in msg


def test_swapped_pair_without_the_frame_landmarks(body):
    """Without head, feet, nose and neck landmarks the pairs are judged against each other."""
    keep = [n for n in body[1] if n.endswith(("_l", "_r")) and not n.startswith(("lateral", "calcaneus", "digit"))]
    lms = {n: body[1][n] for n in keep}
    assert validate.body_left_axis(lms) is None
    lms["asis_l"], lms["asis_r"] = lms["asis_r"], lms["asis_l"]
    assert "'asis_l' and 'asis_r' are swapped" in _landmark_error(body[0], lms)


def test_one_landmark_off_the_surface(body):
    lms = dict(body[1])
    lms["pronasale"] = lms["pronasale"] + np.array([0.0, -300.0, 0.0])
    msg = _landmark_error(body[0], lms)
    assert "'pronasale'" in msg and "surface" in msg and "%" in msg


def test_landmarks_of_another_frame(body):
    lms = {n: p + np.array([900.0, 0.0, 0.0]) for n, p in body[1].items()}
    msg = _landmark_error(body[0], lms)
    assert "of the 25 landmarks are off" in msg and "another mesh" in msg


def test_non_finite_or_malformed_landmark(body):
    lms = dict(body[1])
    lms["vertex"] = np.array([np.nan, 0.0, 0.0])
    assert "'vertex'" in _landmark_error(body[0], lms, closest=False)
    lms["vertex"] = np.array([1.0, 2.0])
    assert "'vertex'" in _landmark_error(body[0], lms, closest=False)
    assert "no landmarks" in _landmark_error(body[0], {}, closest=False)


def test_tolerances_scale_with_the_body(body):
    """The same body in metres (and a body 10x smaller in unknown units) passes and fails alike."""
    from bodymodel.core.correspondence import RayScene
    mesh, lms = body
    for s in (1e-3, 1e-1):
        V = mesh.vertices * s
        facts = validate.check_mesh(V, mesh.faces, label=LABEL, units=None)
        scaled = {n: p * s for n, p in lms.items()}
        closest = RayScene(V, mesh.faces).closest_points
        validate.check_landmarks(scaled, facts, label=LM_LABEL, closest=closest)
        scaled["pronasale"] = scaled["pronasale"] + np.array([0.0, -300.0 * s, 0.0])
        with pytest.raises(validate.InputError, match="'pronasale'"):
            validate.check_landmarks(scaled, facts, label=LM_LABEL, closest=closest)


# --------------------------------------------------------------------------- the QA gate

def test_qa_verdict_passes_a_good_registration_and_fails_garbage():
    good = {"fractions": {"hit": 0.93}, "body_height": 1700.0, "hit_distance_median": 2.0,
            "hit_distance_p95": 9.0, "landmark_error_median": 3.0, "landmark_error_max": 12.0}
    assert registration_qa.registration_verdict(good).passed
    for key, value, word in (("fractions", {"hit": 0.0}, "rays hit"),
                             ("hit_distance_median", 60.0, "median ray distance"),
                             ("hit_distance_p95", 400.0, "95th-percentile"),
                             ("landmark_error_median", 100.0, "median landmark error")):
        v = registration_qa.registration_verdict({**good, key: value})
        assert not v.passed and len(v.reasons) == 1 and word in v.reasons[0]
    # scale-relative: the same registration in metres passes, the same garbage fails
    metres = {**good, "body_height": 1.7, "hit_distance_median": 0.002, "hit_distance_p95": 0.009,
              "landmark_error_median": 0.003, "landmark_error_max": 0.012}
    assert registration_qa.registration_verdict(metres).passed
    assert not registration_qa.registration_verdict({**metres, "landmark_error_median": 0.1}).passed
    assert registration_qa.registration_verdict({**good, "landmark_error_max": 900.0}).passed   # one landmark is not judged
    assert not registration_qa.registration_verdict({**good, "hit_distance_median": float("nan")}).passed
    assert registration_qa.registration_verdict({}).passed    # no figures, nothing judged
    stored = registration_qa.registration_verdict({**good, "fractions": {"hit": 0.1}}).to_dict()
    assert registration_qa.QaVerdict.from_stats({"qa": stored}).reasons == stored["reasons"]


# --------------------------------------------------------------------------- the CLI, end to end

def _run_cli(*args):
    return subprocess.run([sys.executable, "-m", "bodymodel.core.cli", *map(str, args)], capture_output=True,
                          text=True, env=dict(os.environ), timeout=900)


def _bad_scans(folder: Path, body_mesh, lms) -> dict:
    """The issue's four bad inputs (and a few more) beside good scans: stem -> what its line must say."""
    def put(stem, V, F, L):
        write_mesh(folder / f"{stem}.ply", V, F)
        write_landmarks(folder / f"{stem}.landmarks.json", L)
    V, F = body_mesh.vertices, body_mesh.faces
    put("bad_degenerate", V, np.repeat(np.arange(len(F))[:, None] % len(V), 3, axis=1), lms)
    put("bad_coplanar", V, F, {n: p * np.array([1.0, 0.0, 1.0]) for n, p in lms.items()})
    put("bad_one_point", V, F, {n: np.array([1.0, 2.0, 3.0]) for n in lms})
    (folder / "bad_cloud.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex %d\nproperty float x\nproperty float y\nproperty float z\n"
        "element face 0\nproperty list uchar int vertex_indices\nend_header\n" % len(V)
        + "".join(f"{x} {y} {z}\n" for x, y, z in V))
    write_landmarks(folder / "bad_cloud.landmarks.json", lms)
    put("bad_metres", V * 1e-3, F, {n: p * 1e-3 for n, p in lms.items()})   # metres, file says mm
    swapped = dict(lms)
    swapped["acromion_l"], swapped["acromion_r"] = lms["acromion_r"], lms["acromion_l"]
    put("bad_swapped", V, F, swapped)
    return {"bad_degenerate": "zero area", "bad_coplanar": "one plane", "bad_one_point": "at one point",
            "bad_cloud": "point cloud", "bad_metres": "look like metres",
            "bad_swapped": "'acromion_l' and 'acromion_r' are swapped"}


def test_cli_refuses_each_bad_scan_on_one_line_and_registers_the_rest(tmp_path, body):
    scans = tmp_path / "scans"
    scans.mkdir()
    good = sorted(SAMPLES.glob("*.ply"))[:3]
    for p in good:
        shutil.copy(p, scans / p.name)
        shutil.copy(p.with_name(p.stem + ".landmarks.json"), scans / (p.stem + ".landmarks.json"))
    expected = _bad_scans(scans, *body)
    out = tmp_path / "out"
    # a stale registration of one bad scan, from an earlier run, must not survive
    (out / "registered").mkdir(parents=True)
    shutil.copy(good[1], out / "registered" / "bad_coplanar.ply")
    proc = _run_cli("register", "--template", good[0], "--scans", scans, "--out", out, "--jobs", "2")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"registered {len(good)} of {len(good) + len(expected)} scans" in proc.stdout
    listed = [line for line in proc.stderr.splitlines() if line.startswith("  - ")]
    assert len(listed) == len(expected)
    for stem, words in expected.items():
        line = next((ln for ln in listed if f"{stem}." in ln), None)
        assert line is not None, f"{stem} not reported:\n{proc.stderr}"
        assert words in line, line
    assert sorted(p.stem for p in (out / "registered").glob("*.ply")) == sorted(p.stem for p in good)


def test_template_problems_are_refused_up_front_naming_the_file(tmp_path, body):
    mesh, lms = body
    write_mesh(tmp_path / "t.ply", mesh.vertices, mesh.faces)
    write_landmarks(tmp_path / "t.landmarks.json", {n: np.array([5.0, 5.0, 5.0]) for n in lms})
    (tmp_path / "scans").mkdir()
    shutil.copy(tmp_path / "t.ply", tmp_path / "scans" / "s.ply")
    shutil.copy(tmp_path / "t.landmarks.json", tmp_path / "scans" / "s.landmarks.json")
    proc = _run_cli("register", "--template", tmp_path / "t.ply", "--scans", tmp_path / "scans", "--out", tmp_path / "o")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "t.landmarks.json" in proc.stderr and "at one point" in proc.stderr
    write_mesh(tmp_path / "t.ply", mesh.vertices, np.zeros((0, 3), np.int32))
    proc = _run_cli("register", "--template", tmp_path / "t.ply", "--scans", tmp_path / "scans", "--out", tmp_path / "o")
    assert proc.returncode == 2 and "t.ply" in proc.stderr and "point cloud" in proc.stderr


def test_a_garbage_registration_fails_qa_and_is_not_written_as_registered(tmp_path):
    """Wrists and knees exchanged: every check up front passes (each landmark is on the surface, on
    its side, the set is 3D), but the warp folds the arms onto the legs: the QA gate rejects it."""
    scans = tmp_path / "scans"
    scans.mkdir()
    src = sorted(SAMPLES.glob("*.ply"))
    for p in (src[0], src[3]):
        shutil.copy(p, scans / p.name)
        shutil.copy(p.with_name(p.stem + ".landmarks.json"), scans / (p.stem + ".landmarks.json"))
    lms = read_landmarks(src[3].with_name(src[3].stem + ".landmarks.json"))
    for side in "lr":
        a, b = f"radial_styloid_{side}", f"femoral_lateral_epicondyle_{side}"
        lms[a], lms[b] = lms[b], lms[a]
    shutil.copy(src[3], scans / "folded.ply")
    write_landmarks(scans / "folded.landmarks.json", lms)
    out = tmp_path / "out"
    proc = _run_cli("register", "--template", src[0], "--scans", scans, "--out", out)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    qa_lines = [ln for ln in proc.stderr.splitlines() if "failed QA" in ln and "folded.ply" in ln]
    assert qa_lines and "rays hit the scan" in qa_lines[0], proc.stderr
    assert "registered 2 of 3 scans" in proc.stdout
    assert not (out / "registered" / "folded.ply").exists() and not (out / "registered" / "folded.json").exists()
    report = json.loads((out / "rejected" / "folded.json").read_text())
    assert report["qa"]["passed"] is False and report["qa"]["figures"]["hit_fraction"] < registration_qa.MIN_HIT_FRACTION
    assert read_mesh(out / "rejected" / "folded.ply").vertices.shape == read_mesh(out / "template.ply").vertices.shape
    # build-model takes only the registered ones
    proc = _run_cli("build-model", "--registered", out, "--out", tmp_path / "m.npz", "--components", "1")
    assert proc.returncode == 0, proc.stderr
    from bodymodel.core.model_file import load_model
    assert load_model(tmp_path / "m.npz").metadata["n_scans"] == 2


def test_hand_and_foot_landmarks_exchanged(body):
    """Up front, before a registration that would still hit more than half of its rays."""
    lms = dict(body[1])
    for side in "lr":
        for hand, foot in (("dactylion", "digit_ii"), ("radial_styloid", "lateral_malleolus")):
            lms[f"{hand}_{side}"], lms[f"{foot}_{side}"] = lms[f"{foot}_{side}"], lms[f"{hand}_{side}"]
    msg = _landmark_error(body[0], lms)
    assert "hand and foot landmarks were exchanged" in msg and "'digit_ii_l'" in msg
    # wrists exchanged with knees is not this (the feet stay below): the QA gate's case below
    lms = dict(body[1])
    for side in "lr":
        lms[f"radial_styloid_{side}"], lms[f"femoral_lateral_epicondyle_{side}"] = \
            lms[f"femoral_lateral_epicondyle_{side}"], lms[f"radial_styloid_{side}"]
    facts = validate.check_mesh(body[0].vertices, body[0].faces, label=LABEL, units="mm")
    validate.check_landmarks(lms, facts, label=LM_LABEL)
