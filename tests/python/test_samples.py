"""The committed mannequin sample (blend-samples/mannequins) is complete, closed and consistent.

Runs everywhere: it needs only numpy and the committed files (no ../shared, no Blender).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins"

LANDMARK_NAMES = [
    "vertex", "pronasale", "sellion", "cervicale", "suprasternale", "acromion_l", "acromion_r",
    "olecranon_l", "olecranon_r", "radial_styloid_l", "radial_styloid_r", "dactylion_l", "dactylion_r",
    "asis_l", "asis_r", "trochanterion_l", "trochanterion_r", "femoral_lateral_epicondyle_l",
    "femoral_lateral_epicondyle_r", "lateral_malleolus_l", "lateral_malleolus_r", "digit_ii_l",
    "digit_ii_r", "calcaneus_posterior_l", "calcaneus_posterior_r",
]


def parse_ply(path: Path):
    """Strict reader of the sample layout: binary LE, float32 xyz, `list uchar int` triangles."""
    data = path.read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = [l.strip() for l in data[:end].decode("ascii").splitlines()]
    assert header[0] == "ply" and header[1] == "format binary_little_endian 1.0", f"{path}: {header[:2]}"
    body = [l for l in header if not l.startswith("comment")]
    nv = int(body[2].split()[2])
    nf = int(body[6].split()[2])
    assert body[2:9] == [f"element vertex {nv}", "property float x", "property float y", "property float z",
                         f"element face {nf}", "property list uchar int vertex_indices", "end_header"], body
    V = np.frombuffer(data, "<f4", nv * 3, end).reshape(nv, 3).astype(np.float64)
    rec = np.frombuffer(data, dtype=[("n", "u1"), ("v", "<i4", (3,))], count=nf, offset=end + nv * 12)
    assert len(data) == end + nv * 12 + nf * 13, f"{path}: trailing or missing bytes"
    assert np.all(rec["n"] == 3), f"{path}: not all faces are triangles"
    return V, rec["v"].astype(np.int64)


def closest_distance(V, F, p):
    """Distance from point p to the triangle mesh (exact, all triangles; Ericson's regions)."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    ab, ac = b - a, c - a
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
    ap, bp, cp = p - a, p - b, p - c
    d1, d2, d3, d4, d5, d6 = dot(ab, ap), dot(ac, ap), dot(ab, bp), dot(ac, bp), dot(ab, cp), dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        q = a + ab * (vb / den)[:, None] + ac * (vc / den)[:, None]
        for m, s, e, t in (((vc <= 0) & (d1 >= 0) & (d3 <= 0), a, b, d1 / (d1 - d3)),
                           ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a, c, d2 / (d2 - d6)),
                           ((va <= 0) & (d4 >= d3) & (d5 >= d6), b, c, (d4 - d3) / ((d4 - d3) + (d5 - d6)))):
            q[m] = (s + (e - s) * t[:, None])[m]
    for m, s in (((d1 <= 0) & (d2 <= 0), a), ((d3 >= 0) & (d4 <= d3), b), ((d6 >= 0) & (d5 <= d6), c)):
        q[m] = s[m]
    return float(np.nanmin(np.linalg.norm(q - p, axis=1)))


def subjects():
    with open(SAMPLES / "subjects.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def loaded():
    if not (SAMPLES / "subjects.csv").is_file():
        pytest.fail(f"the committed sample population is missing at {SAMPLES}")
    try:  # the project's reader where it exists; the strict local parser checks the layout anyway
        from bodymodel.core.mesh_io import read_mesh
    except ImportError:
        read_mesh = None
    out = {}
    for row in subjects():
        ply = SAMPLES / "scans" / f"{row['id']}.ply"
        V, F = parse_ply(ply)
        if read_mesh is not None:
            m = read_mesh(ply)
            np.testing.assert_array_equal(m.vertices, V)
            np.testing.assert_array_equal(m.faces, F)
            V, F = m.vertices, m.faces.astype(np.int64)
        lms = json.loads((SAMPLES / "scans" / f"{row['id']}.landmarks.json").read_text())
        out[row["id"]] = (row, V, F, lms)
    return out


def test_sample_has_twelve_subjects_and_stays_small(loaded):
    assert len(loaded) == 12
    total = sum(f.stat().st_size for f in SAMPLES.rglob("*") if f.is_file())
    assert total < 4 * 1024 * 1024, f"committed sample is {total / 2**20:.1f} MiB, keep it under 4 MiB"
    for row, V, F, _ in loaded.values():
        assert 4000 <= len(V) <= 8000, f"{row['id']}: {len(V)} vertices"
        assert int(row["scan_vertices"]) == len(V) and int(row["scan_faces"]) == len(F)


def test_landmark_definitions_are_the_population_set():
    defs = json.loads((SAMPLES / "landmarks.json").read_text())
    assert [d["name"] for d in defs] == LANDMARK_NAMES
    by_name = {d["name"]: d for d in defs}
    for d in defs:
        assert d["description"]
        if d["mirror"] is not None:
            assert by_name[d["mirror"]]["mirror"] == d["name"]


def test_landmark_names_match_the_core_defaults_if_present():
    landmarks = pytest.importorskip("bodymodel.core.landmarks")
    assert [d.name for d in landmarks.DEFAULT_LANDMARKS] == LANDMARK_NAMES


def test_meshes_are_closed_oriented_single_surfaces(loaded):
    for sid, (_, V, F, _) in loaded.items():
        assert np.isfinite(V).all()
        assert len(np.unique(F)) == len(V), f"{sid}: unreferenced vertices"
        assert np.all((F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])), sid
        und = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        _, counts = np.unique(und, axis=0, return_counts=True)
        assert np.all(counts == 2), f"{sid}: {int(np.sum(counts != 2))} edges not shared by exactly two faces"
        directed = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
        assert len(np.unique(directed, axis=0)) == len(directed), f"{sid}: inconsistent face orientation"
        a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
        assert volume > 0.03e9, f"{sid}: volume {volume / 1e6:.1f} L (normals inward or shape broken)"
        area = np.linalg.norm(np.cross(b - a, c - a), axis=1)
        assert area.min() > 1e-6, f"{sid}: degenerate triangles"


def test_single_connected_component(loaded):
    for sid, (_, V, F, _) in loaded.items():
        lab = np.arange(len(V))
        E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]]])
        for _ in range(10_000):
            m = np.minimum(lab[E[:, 0]], lab[E[:, 1]])
            new = lab.copy()
            np.minimum.at(new, E[:, 0], m)
            np.minimum.at(new, E[:, 1], m)
            new = new[new]
            if np.array_equal(new, lab):
                break
            lab = new
        assert len(np.unique(lab)) == 1, f"{sid}: {len(np.unique(lab))} separate pieces"


def test_every_scan_has_all_landmarks_on_its_surface(loaded):
    for sid, (_, V, F, lms) in loaded.items():
        assert lms["units"] == "mm"
        assert list(lms["landmarks"]) == LANDMARK_NAMES, sid
        for name, p in lms["landmarks"].items():
            d = closest_distance(V, F, np.asarray(p, float))
            assert d < 1e-3, f"{sid}: landmark {name} is {d:.2e} mm off the surface"


def test_landmarks_are_anatomically_ordered(loaded):
    for sid, (_, V, F, lms) in loaded.items():
        L = {k: np.asarray(v) for k, v in lms["landmarks"].items()}
        z = {k: v[2] for k, v in L.items()}
        assert z["vertex"] > z["sellion"] > z["pronasale"] > z["suprasternale"] > z["asis_l"], sid
        for s in "lr":
            assert (z[f"acromion_{s}"] > z[f"olecranon_{s}"] > z[f"radial_styloid_{s}"] > z[f"dactylion_{s}"]), sid
            assert (z[f"trochanterion_{s}"] > z[f"femoral_lateral_epicondyle_{s}"]
                    > z[f"lateral_malleolus_{s}"] > z[f"digit_ii_{s}"]), sid
        # subject's left towards +X (yaw is at most 10 degrees)
        for a in ("acromion", "trochanterion", "lateral_malleolus", "dactylion"):
            assert L[f"{a}_l"][0] > L[f"{a}_r"][0], f"{sid}: {a}_l not to the +X side"
        # facing -Y: nose in front of the back of the neck, toes in front of heels
        assert L["pronasale"][1] < L["cervicale"][1], sid
        assert L["digit_ii_l"][1] < L["calcaneus_posterior_l"][1], sid


def test_statures_match_the_vertex_landmark(loaded):
    statures = []
    for sid, (row, V, F, lms) in loaded.items():
        assert abs(V[:, 2].min()) < 1e-3, f"{sid}: feet not on z = 0"
        measured = lms["landmarks"]["vertex"][2] - V[:, 2].min()
        assert abs(float(row["stature_mm"]) - measured) < 3.0, f"{sid}: {row['stature_mm']} vs {measured:.1f}"
        assert abs(float(row["target_stature_mm"]) - measured) < 15.0, sid
        statures.append(measured)
    assert min(statures) < 1600 and max(statures) > 1850, f"statures span only {min(statures)}-{max(statures)}"


def test_core_landmark_reader_reads_the_samples_if_present(loaded):
    landmarks = pytest.importorskip("bodymodel.core.landmarks")
    for sid, (_, _, _, lms) in loaded.items():
        got = landmarks.read_landmarks(SAMPLES / "scans" / f"{sid}.landmarks.json")
        assert list(got) == LANDMARK_NAMES
        for name, p in lms["landmarks"].items():
            np.testing.assert_allclose(got[name], p, rtol=0, atol=1e-9)
