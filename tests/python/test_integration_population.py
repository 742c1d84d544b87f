"""Integration: a few scans of the shared population registered onto the first subject's scan,
scored against the ground-truth dense correspondence (bodymodel.core.correspondence_error).

Skips with a reason where ../shared/bodies is absent (fixture `shared_bodies`).
Thresholds: measured values (see the comments) with ~1.3x margin.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from bodymodel.core import correspondence_error as ev

SUBJECTS = ("mh001", "mh002", "mh003")
# Measured 2026-12-13 on these 3 scans, kernel r2logr2, 51290 template vertices (mm):
#   robust: mean 7.85, median 6.71, p95 17.27, max 27.9
#   paper:  mean 9.32, median 6.80, p95 17.92, max 1640 (a ray that hit a far surface)
# The error is dominated by tangential sliding (legs, torso) that neither mode corrects; robust
# wins clearly at the extremes (bounded hits) and a little at p95. Thresholds ~1.3x measured.
ROBUST_MEAN_MAX_MM = 10.0
ROBUST_P95_MAX_MM = 22.0
ROBUST_MAX_MM = 40.0
PAPER_MEAN_MAX_MM = 12.0


@pytest.fixture(scope="module")
def population(shared_bodies):
    from bodymodel.core.pipeline import load_template
    pop = shared_bodies / "population"
    scans = pop / "scans"
    template = load_template(scans / "mh000.ply", scans / "mh000.landmarks.json")
    T0 = np.load(pop / "truth" / "mh000.npy").astype(np.float64)
    faces = np.load(pop / "truth" / "faces.npy")
    face, bary, dist = ev.carry_template_to_truth(template.mesh.vertices, T0, faces)
    lv = json.loads((pop / "truth" / "landmark_vertices.json").read_text())
    labels = ev.region_labels(template.mesh.vertices, {k: T0[v] for k, v in lv.items()})
    return {"pop": pop, "template": template, "faces": faces, "face": face, "bary": bary,
            "carry_distance": dist, "labels": labels}


def _errors(population, mode):
    from bodymodel.core.landmarks import read_landmarks
    from bodymodel.core.mesh_io import read_mesh
    from bodymodel.core.pipeline import RegistrationOptions, register_scan
    pop = population["pop"]
    out = []
    for s in SUBJECTS:
        scan = read_mesh(pop / "scans" / f"{s}.ply")
        lms = read_landmarks(pop / "scans" / f"{s}.landmarks.json")
        res = register_scan(population["template"], scan, lms, RegistrationOptions(mode=mode), scan_label=s)
        assert res.vertices.shape == population["template"].mesh.vertices.shape
        T = np.load(pop / "truth" / f"{s}.npy").astype(np.float64)
        out.append(ev.correspondence_errors(res.vertices, T, population["faces"], population["face"],
                                            population["bary"]))
    return np.stack(out)


@pytest.fixture(scope="module")
def errors(population):
    return {mode: _errors(population, mode) for mode in ("paper", "robust")}


def test_template_lies_on_its_truth(population):
    # the template scan is the template subject's truth plus scan noise / remeshing (mm)
    d = ev.summary(population["carry_distance"])
    assert d["median"] < 1.5 and d["p95"] < 4.0, d


def test_robust_registration_error_below_threshold(errors):
    s = ev.summary(errors["robust"])
    assert s["mean"] < ROBUST_MEAN_MAX_MM, s
    assert s["p95"] < ROBUST_P95_MAX_MM, s
    assert s["max"] < ROBUST_MAX_MM, s


def test_paper_registration_error_below_threshold(errors):
    s = ev.summary(errors["paper"])
    assert s["mean"] < PAPER_MEAN_MAX_MM, s


def test_robust_beats_paper(errors):
    p, r = ev.summary(errors["paper"]), ev.summary(errors["robust"])
    assert r["p95"] < p["p95"], (r, p)
    assert r["mean"] < p["mean"], (r, p)
    assert r["max"] < 0.5 * p["max"], (r, p)


def test_regions_cover_the_template(population):
    lab = population["labels"]
    assert lab.min() >= 0
    counts = np.bincount(lab, minlength=len(ev.REGION_NAMES))
    assert np.all(counts > 0), dict(zip(ev.REGION_NAMES, counts.tolist()))


# ------------------------------------------------------------------ scans in other postures
# Measured 2026-12-13 (3 subjects of bench_posed_population --seed 11 --pose-scale 1.5, robust rays,
# template = the shared mh000 scan in the A-pose): prealign none mean 20.34 / p95 57.0 mm, limbs
# 14.38 / 36.6 mm. The assertions ask for a 10 % gain in both.
def test_posed_scans_register_better_with_the_limbs_prealigned(population, tmp_path):
    import importlib.util
    import shutil

    from bodymodel.core.landmarks import read_landmarks
    from bodymodel.core.mesh_io import read_mesh
    from bodymodel.core.pipeline import RegistrationOptions, register_scan
    from conftest import REPO
    if not (shutil.which("blender") or __import__("os").environ.get("BLENDER")):
        pytest.skip("Blender is needed to simulate the posed scans (Debian package 'blender')")
    spec = importlib.util.spec_from_file_location("bench_posed_population", REPO / "bench" / "bench_posed_population.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    out = tmp_path / "posed"
    assert gen.main(["--out", str(out), "--n", "3", "--seed", "11", "--pose-scale", "1.5"]) == 0
    errors = {"none": [], "limbs": []}
    for s in ("mp000", "mp001", "mp002"):
        scan = read_mesh(out / "scans" / f"{s}.ply")
        lms = read_landmarks(out / "scans" / f"{s}.landmarks.json")
        truth = np.load(out / "truth" / f"{s}.npy").astype(np.float64)
        for prealign in errors:
            res = register_scan(population["template"], scan, lms, RegistrationOptions(prealign=prealign),
                                scan_label=s)
            errors[prealign].append(ev.correspondence_errors(res.vertices, truth, population["faces"],
                                                             population["face"], population["bary"]))
    none, limbs = (np.concatenate(errors[k]) for k in ("none", "limbs"))
    msg = (f"posed scans, mean/p95 mm: prealign none {none.mean():.2f}/{np.percentile(none, 95):.1f}, "
           f"limbs {limbs.mean():.2f}/{np.percentile(limbs, 95):.1f}")
    print(msg)
    assert limbs.mean() < 0.9 * none.mean(), msg
    assert np.percentile(limbs, 95) < 0.9 * np.percentile(none, 95), msg


# ------------------------------------------------------------------ a floor left in the scan
# Measured 2026-12-25 on mh021 (a man; the feet: the template vertices below the malleoli), mean
# error on the feet: the clean scan 9.43 mm; the same scan with a 1.2 m floor square 1 mm under the
# soles 9.49 mm with the floor taken out (the default), 11.44 mm with floor="keep".
def test_a_floor_under_the_feet_is_taken_out_and_costs_the_feet_nothing(population):
    from bodymodel.core.landmarks import read_landmarks
    from bodymodel.core.mesh_io import Mesh, read_mesh
    from bodymodel.core.pipeline import RegistrationOptions, register_scan
    pop = population["pop"]
    s = "mh021"
    scan = read_mesh(pop / "scans" / f"{s}.ply")
    lms = read_landmarks(pop / "scans" / f"{s}.landmarks.json")
    truth = np.load(pop / "truth" / f"{s}.npy").astype(np.float64)
    from test_scan_floor import floor_under   # a 1.2 m square, 1 mm under the lowest point, facing up
    P, G = floor_under(scan.vertices, lms)
    floored = Mesh(np.concatenate([scan.vertices, P]),
                   np.concatenate([scan.faces, G + len(scan.vertices)]).astype(np.int32))
    feet_vertices = population["labels"] == ev.REGION_NAMES.index("feet")

    def feet_error(mesh, floor):
        res = register_scan(population["template"], mesh, lms, RegistrationOptions(floor=floor), scan_label=s)
        e = ev.correspondence_errors(res.vertices, truth, population["faces"], population["face"], population["bary"])
        return float(e[feet_vertices].mean()), res.stats["floor"]

    clean, clean_floor = feet_error(scan, "auto")
    removed, found = feet_error(floored, "auto")
    kept, kept_floor = feet_error(floored, "keep")
    msg = f"feet mean error, mm: clean {clean:.2f}, floor taken out {removed:.2f}, floor kept {kept:.2f}"
    print(msg)
    assert clean_floor is None and kept_floor is None, msg
    assert found is not None and len(found) == 1 and found[0]["removed_faces"] == len(G), (msg, found)
    assert removed < clean + 0.3, msg
    assert kept > clean + 1.0, msg   # the floor does cost the feet when it stays
