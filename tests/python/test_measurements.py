"""Body measurements (core/measurements.py) on analytic shapes, and measurements -> shape on the
bundled mannequins' model (fit --measurements, the Gaussian stored by build-model, evaluate)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core import measurements as M
from bodymodel.core.model_file import load_model, save_model

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins"


# ---------------------------------------------------------------------------------- analytic shapes
def cylinder(x, y, z0, z1, r, n=96, rings=40):
    """A closed z-aligned cylinder (n-gon section) as (vertices, faces), outward normals."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    zs = np.linspace(z0, z1, rings)
    V = [np.c_[x + r * np.cos(a), y + r * np.sin(a), np.full(n, z)] for z in zs]
    V = np.vstack(V + [[[x, y, z0]], [[x, y, z1]]])
    F = []
    for k in range(rings - 1):
        for i in range(n):
            j = (i + 1) % n
            a0, a1, b0, b1 = k * n + i, k * n + j, (k + 1) * n + i, (k + 1) * n + j
            F += [[a0, a1, b1], [a0, b1, b0]]
    bot, top = rings * n, rings * n + 1
    for i in range(n):
        j = (i + 1) % n
        F.append([bot, j, i])
        F.append([top, (rings - 1) * n + i, (rings - 1) * n + j])
    return V, np.array(F)


def union(*parts):
    V, F, off = [], [], 0
    for v, f in parts:
        V.append(v)
        F.append(f + off)
        off += len(v)
    return np.vstack(V), np.vstack(F)


def polygon_perimeter(r, n=96):
    return 2 * n * r * np.sin(np.pi / n)


def polygon_area(r, n=96):
    return 0.5 * n * r * r * np.sin(2 * np.pi / n)


R_TRUNK, R_LEG, R_ARM = 150.0, 60.0, 40.0


def stick_body():
    """A trunk cylinder (z 800..1700), two legs apart from it (z 0..790) and two arms hanging apart
    (x = +-400, z 800..1400), with the landmarks where such a body would have them."""
    parts = [cylinder(0, 0, 800, 1700, R_TRUNK), cylinder(80, 0, 0, 790, R_LEG), cylinder(-80, 0, 0, 790, R_LEG),
             cylinder(400, 0, 800, 1400, R_ARM), cylinder(-400, 0, 800, 1400, R_ARM)]
    V, F = union(*parts)
    L = {"vertex": [0, 0, 1700], "sellion": [0, -140, 1600], "cervicale": [0, 140, 1500],
         "suprasternale": [0, -150, 1350]}
    for s, sx in (("_l", 1), ("_r", -1)):
        L.update({"acromion" + s: [sx * 400, 0, 1400], "olecranon" + s: [sx * 400, 0, 1100],
                  "radial_styloid" + s: [sx * 400, 0, 850], "dactylion" + s: [sx * 400, 0, 800],
                  "asis" + s: [sx * 100, -140, 950], "trochanterion" + s: [sx * 140, 0, 850],
                  "femoral_lateral_epicondyle" + s: [sx * 80, 0, 450], "lateral_malleolus" + s: [sx * 80, 0, 0]})
    return V, F, {k: np.asarray(v, float) for k, v in L.items()}


def test_convex_hull_perimeter_of_a_square_with_points_inside():
    rng = np.random.default_rng(1)
    pts = np.vstack([[[0, 0], [3, 0], [3, 3], [0, 3]], rng.uniform(0.1, 2.9, (200, 2))])
    assert M.convex_hull_perimeter(pts) == pytest.approx(12.0, rel=1e-12)


def test_volume_of_a_box_and_of_a_cylinder():
    # a unit box (12 triangles) scaled to 100 x 200 x 300
    V = np.array([[x, y, z] for x in (0, 100) for y in (0, 200) for z in (0, 300)], float)
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                  [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    assert abs(M.mesh_volume(V, F)) == pytest.approx(100 * 200 * 300, rel=1e-12)
    assert M.boundary_edge_count(F) == 0
    Vc, Fc = cylinder(5, -3, 10, 510, 50)
    assert M.mesh_volume(Vc, Fc) == pytest.approx(polygon_area(50) * 500, rel=1e-9)
    assert M.boundary_edge_count(Fc[:-5]) > 0


def test_the_measurements_of_a_stick_body_are_its_analytic_ones():
    V, F, L = stick_body()
    m = M.measure_body(V, F, L)
    assert m["stature"] == pytest.approx(1700.0, abs=1e-9)
    # every girth: the trunk's circle alone; the arms hanging apart are left out of the tape
    for g in ("chest", "waist", "hip"):
        assert m[g] == pytest.approx(polygon_perimeter(R_TRUNK), rel=1e-6), g
    volume = polygon_area(R_TRUNK) * 900 + 2 * polygon_area(R_LEG) * 790 + 2 * polygon_area(R_ARM) * 600
    assert m["weight"] == pytest.approx(volume * 1e-9 * M.DENSITY_KG_PER_M3, rel=1e-9)
    assert m["inseam"] == pytest.approx(800.0, abs=1e-6)                  # the trunk's bottom
    assert m["arm_length"] == pytest.approx(300.0 + 250.0)
    assert m["shoulder_breadth"] == pytest.approx(800.0)
    heights = M.body_heights(M.BodyGeometry.of(V, F, L))
    assert heights["chest"] == pytest.approx(1350 - M.CHEST_DROP * 400)
    assert heights["hip"] == pytest.approx(850 - M.HIP_DROP * 100)


def test_measurements_do_not_depend_on_where_the_body_stands():
    V, F, L = stick_body()
    a = np.radians(25.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    tilt = np.radians(4.0)
    R = R @ np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    t = np.array([300.0, -120.0, 55.0])
    m0 = M.measure_body(V, F, L)
    m1 = M.measure_body(V @ R.T + t, F, {k: v @ R.T + t for k, v in L.items()})
    for n in M.MEASUREMENTS:
        assert m1[n] == pytest.approx(m0[n], rel=1e-6), n


def test_a_piece_nearer_the_trunk_axis_than_any_arm_counts_in_the_girth():
    """Without the arms' landmarks far from it, a piece at the trunk's side counts: the convex hull
    then spans it (what a tape around both would read)."""
    V, F, L = stick_body()
    geo = M.BodyGeometry.of(V, F, L)
    assert M.section_girth(geo, 1100.0) == pytest.approx(polygon_perimeter(R_TRUNK), rel=1e-6)
    L2 = dict(L)
    for s in ("_l", "_r"):    # arms' landmarks put far away: the arm pieces are nearer the trunk's axis
        for n in ("acromion", "olecranon", "radial_styloid", "dactylion"):
            L2[n + s] = L[n + s] * np.array([3.0, 1.0, 1.0])
    g2 = M.section_girth(M.BodyGeometry.of(V, F, L2), 1100.0)
    assert g2 > polygon_perimeter(R_TRUNK) + 2 * (400 - R_TRUNK)


def test_missing_landmarks_and_bad_measurement_text_are_refused_with_a_sentence():
    V, F, L = stick_body()
    del L["asis_l"]
    with pytest.raises(ValueError, match="asis_l"):
        M.measure_body(V, F, L)
    assert M.parse_measurements("stature=1800, waist=900,weight=80.5") == {
        "stature": 1800.0, "waist": 900.0, "weight": 80.5}
    for bad, msg in (("height=1800", "unknown measurement 'height'"), ("stature", "no value"),
                     ("waist=abc", "not a number"), ("stature=1800,stature=1700", "twice"),
                     ("waist=-3", "positive")):
        with pytest.raises(ValueError, match=msg):
            M.parse_measurements(bad)


# ------------------------------------------------------------------------------- the demo model
def run(*a):
    return subprocess.run([sys.executable, "-m", "bodymodel.core.cli", *map(str, a)], capture_output=True,
                          text=True, env=dict(os.environ), timeout=900)


@pytest.fixture(scope="module")
def demo_model(tmp_path_factory):
    """The demo's model: the 12 bundled mannequins registered and built (10 components)."""
    root = tmp_path_factory.mktemp("measure")
    scans = sorted((SAMPLES / "scans").glob("*.ply"))
    p = run("register", "--template", scans[0], "--scans", SAMPLES / "scans", "--out", root / "out", "--jobs", "2")
    assert p.returncode == 0, p.stderr
    p = run("build-model", "--registered", root / "out", "--out", root / "m.npz", "--components", "10")
    assert p.returncode == 0, p.stderr
    return root


def test_build_model_stores_the_population_gaussian_and_old_files_still_fit(demo_model):
    model = load_model(demo_model / "m.npz")
    mm = M.measurement_model(model)
    assert mm.source == "population" and mm.names == M.MEASUREMENTS
    # the stored statistics are those of the model's own bodies at the training coefficients
    st = [r["stature"] for r in [M.ModelBodyMeasurer(model)(np.zeros(model.n_components))]]
    assert mm.low[0] < st[0] < mm.high[0]
    assert 1450 < mm.low[0] < 1560 and 1880 < mm.high[0] < 1990          # the mannequins: 152-193 cm
    corr = mm.correlations()
    assert abs(corr[0, 0]) > 0.9                                            # PC1 is stature
    # a file without the measurement model (written before it) loads and fits from the prior
    old = load_model(demo_model / "m.npz")
    old.extras = {k: v for k, v in old.extras.items() if not k.startswith("measurement_")}
    save_model(demo_model / "old.npz", old)
    from bodymodel.core.person_fit import fit_measurements
    res = fit_measurements(load_model(demo_model / "old.npz"), {"stature": 1750.0})
    assert res.residual["source"] == "linearised prior"
    assert res.residual["measured"]["stature"] == pytest.approx(1750.0, rel=0.01)


@pytest.mark.parametrize("asked_at", [
    {"stature": 0.5},
    {"stature": 0.8, "waist": 0.3},
    {"stature": 0.3, "weight": 0.6, "hip": 0.5},
    {"chest": 0.4, "waist": 0.6, "hip": 0.3, "inseam": 0.5},
    {"stature": 0.6, "arm_length": 0.5, "shoulder_breadth": 0.4, "weight": 0.5},
])
def test_asked_measurements_in_the_population_range_are_met_within_1_percent(demo_model, asked_at):
    """Asked values placed within the population's range (a fraction of the way from its lowest to
    its highest): each is met within 1 % measured on the fitted mesh, and every free measurement
    stays within the population's range."""
    from bodymodel.core.person_fit import fit_measurements
    model = load_model(demo_model / "m.npz")
    mm = M.measurement_model(model)
    # values of a real member of the population for the asked ones, nudged inside the range
    asked = {n: float(mm.low[mm.index(n)] + f * (mm.high[mm.index(n)] - mm.low[mm.index(n)]))
             for n, f in asked_at.items()}
    # a combination only makes sense when the population has it: take the conditional of the first,
    # then ask the others near their conditional expectation given it (a plausible body)
    first = next(iter(asked))
    _, cond = mm.conditional({first: asked[first]})
    for n in list(asked)[1:]:
        j = mm.index(n)
        asked[n] = float(np.clip(0.5 * (asked[n] + cond[n]), mm.low[j], mm.high[j]))
    res = fit_measurements(model, asked)
    r = res.residual
    for n, v in asked.items():
        assert abs(r["measured"][n] / v - 1) < 0.01, (n, v, r["measured"][n])
    # The range is the extremes of 12 mannequins: a body asked near one edge may carry a free
    # measurement to the other extreme by a hair (inseam 0.1 mm past the tallest's with stature at
    # 0.8 of the range). Within 2 % of the range's width counts as in it; a free measurement gone
    # astray (a fit that ignores the population) is off by far more.
    for n in M.MEASUREMENTS:
        if n not in asked:
            j = mm.index(n)
            slack = 0.02 * (mm.high[j] - mm.low[j])
            assert mm.low[j] - slack <= r["measured"][n] <= mm.high[j] + slack, (n, r["measured"][n], mm.low[j], mm.high[j])


def test_cli_fit_measurements_and_evaluate_report_them(demo_model):
    out = demo_model / "fit_m.ply"
    p = run("fit", "--model", demo_model / "m.npz", "--measurements", "stature=1750,waist=800", "--out", out)
    assert p.returncode == 0, p.stderr
    rep = json.loads(out.with_suffix(".json").read_text())
    assert rep["from"] == "measurements"
    assert abs(rep["residual"]["measured"]["waist"] / 800 - 1) < 0.01
    assert "waist" in p.stdout and "asked" in p.stdout
    p = run("fit", "--model", demo_model / "m.npz", "--measurements", "stature=1750", "--stature", "1700",
            "--out", out)
    assert p.returncode == 2 and "twice" in p.stderr and "Traceback" not in p.stderr
    p = run("evaluate", "--model", demo_model / "m.npz", "--registered", demo_model / "out", "--components", "3",
            "--out", demo_model / "ev")
    assert p.returncode == 0, p.stderr
    ev = json.loads((demo_model / "ev" / "evaluation.json").read_text())
    per = ev["measurements"]["per_scan"]
    assert len(per) == 12
    for stem, e in per.items():
        # the registered body against the scan's own stature (measured, and the generator's record)
        assert e["registered"]["stature"] == pytest.approx(e["recorded"]["stature"], rel=0.005), stem
        assert e["scan"]["stature"] == pytest.approx(e["recorded"]["stature"], rel=0.005), stem
        assert e["registered"]["waist"] == pytest.approx(e["scan"]["waist"], rel=0.05), stem
        assert e["registered"]["hip"] == pytest.approx(e["scan"]["hip"], rel=0.02), stem
    assert "measurements: registered (scan) [recorded]" in p.stdout
