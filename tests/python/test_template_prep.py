"""Template preparation (core/template_prep.py): holes closed and faired, density evened, landmarks kept."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core.mesh_io import read_mesh
from bodymodel.core.template_prep import boundary_loops, fill_holes, prepare_template_mesh
from bodymodel.core.mesh_io import Mesh

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins" / "scans"


def uv_sphere(n_lat=30, n_lon=40, r=1.0):
    v = [(0, 0, r)]
    for i in range(1, n_lat):
        th = np.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * np.pi * j / n_lon
            v.append((r * np.sin(th) * np.cos(ph), r * np.sin(th) * np.sin(ph), r * np.cos(th)))
    v.append((0, 0, -r))
    f = []
    for j in range(n_lon):
        f.append((0, 1 + j, 1 + (j + 1) % n_lon))
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a, b = 1 + i * n_lon + j, 1 + i * n_lon + (j + 1) % n_lon
            c, d = a + n_lon, b + n_lon
            f += [(a, c, d), (a, d, b)]
    last = len(v) - 1
    base = 1 + (n_lat - 2) * n_lon
    for j in range(n_lon):
        f.append((base + j, last, base + (j + 1) % n_lon))
    return np.array(v, float), np.array(f, np.int32)


def test_a_cap_hole_is_closed_and_faired_onto_the_sphere():
    v, f = uv_sphere()
    keep = v[f].mean(axis=1)[:, 2] < 0.8          # cut the north cap off
    fo = f[keep]
    assert len(boundary_loops(fo)) == 1
    V2, F2, n = fill_holes(v, fo)
    assert n == 1 and boundary_loops(F2) == []
    new = V2[len(v):]
    # bi-Laplacian fairing follows the curvature: the patch bulges up towards the pole, not flat
    assert new[:, 2].max() > 0.9
    assert np.all(np.abs(np.linalg.norm(new, axis=1) - 1.0) < 0.12)
    # consistent orientation: every edge used once in each direction
    he = np.concatenate([F2[:, [0, 1]], F2[:, [1, 2]], F2[:, [2, 0]]])
    assert len({tuple(e) for e in he.tolist()}) == len(he)


def test_prepare_template_decimates_and_keeps_landmarks():
    v, f = uv_sphere(40, 60)
    keep = v[f].mean(axis=1)[:, 2] < 0.85
    lms = {"a": np.array([1.0, 0, 0]), "b": np.array([0, 1.0, 0]), "c": np.array([0, 0, -1.0])}
    mesh, new_lms, rep = prepare_template_mesh(Mesh(vertices=v, faces=f[keep]), lms, target_vertices=600)
    assert rep["vertices"] <= 600 and rep["holes_filled"] == 1 and rep["open_loops_left"] == 0
    assert boundary_loops(mesh.faces) == []
    for k in lms:
        assert np.linalg.norm(new_lms[k] - lms[k]) < 0.05
    assert np.all(np.abs(np.linalg.norm(mesh.vertices, axis=1) - 1.0) < 0.15)


def test_register_with_a_prepared_template_writes_it_as_used(tmp_path):
    scans = sorted(SAMPLES.glob("*.ply"))[:3]
    d = tmp_path / "scans"
    d.mkdir()
    for s in scans:
        (d / s.name).write_bytes(s.read_bytes())
        (d / (s.stem + ".landmarks.json")).write_bytes(s.with_name(s.stem + ".landmarks.json").read_bytes())
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "bodymodel.core.cli", "register", "--template", str(d / scans[0].name),
                        "--scans", str(d), "--out", str(out), "--prepare-template", "--template-vertices", "2000",
                        "--refine", "nicp"], capture_output=True, text=True, env=dict(os.environ), timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    t = read_mesh(out / "template.ply")
    assert len(t.vertices) <= 2000
    for s in scans:
        r = read_mesh(out / "registered" / f"{s.stem}.ply")
        assert r.vertices.shape == t.vertices.shape and np.array_equal(r.faces, t.faces)
    lm = json.loads((out / "template.landmarks.json").read_text())
    assert len(lm["landmarks"]) == 25


def test_face_components_without_scipy_label_each_piece():
    """Blender's Python has no scipy: the pieces are found by numpy alone, faces sharing a vertex
    (not only an edge) belong together, and the largest piece is kept."""
    from bodymodel.core.template_prep import face_components, largest_component
    faces = np.array([[0, 1, 2], [2, 3, 4],            # two triangles touching at vertex 2
                      [5, 6, 7],                       # an island
                      [8, 9, 10], [9, 11, 10], [11, 12, 10]])  # a fan of three
    label = face_components(faces)
    assert label[0] == label[1] and label[3] == label[4] == label[5]
    assert len({label[0], label[2], label[3]}) == 3
    V = np.arange(13 * 3, dtype=np.float64).reshape(13, 3)
    V2, F2 = largest_component(V, faces)
    assert len(F2) == 3 and len(V2) == 5 and np.array_equal(V2, V[8:13])


def test_preparation_problem_names_landmarks_on_the_dropped_pieces():
    """prepare_template keeps the largest piece: a template whose landmarks lie on a smaller one
    cannot be stood in for by it (pipeline.preparation_problem names them); a hole closed on one
    piece can (None)."""
    from bodymodel.core.pipeline import Template, prepare_template, preparation_problem
    v, f = uv_sphere(40, 60)
    small_v, small_f = uv_sphere(10, 12, r=0.3)
    small_v = small_v + [0.0, 0.0, 3.0]   # a second, smaller piece above the big one
    V = np.concatenate([v, small_v])
    F = np.concatenate([f[v[f].mean(axis=1)[:, 2] < 0.85], small_f + len(v)])
    lms = {"big_a": np.array([1.0, 0, 0]), "big_b": np.array([0, 1.0, 0]), "top": np.array([0, 0, 3.3])}
    t = Template(mesh=Mesh(vertices=V, faces=F), landmarks=lms)
    prepared = prepare_template(t)
    height = float(np.ptp(V[:, 2]))
    why = preparation_problem(t, prepared, height)
    assert why is not None and "top" in why and "big_a" not in why and "in pieces" in why
    one = Template(mesh=Mesh(vertices=v, faces=f[v[f].mean(axis=1)[:, 2] < 0.85]),
                   landmarks={k: p for k, p in lms.items() if k != "top"})
    assert preparation_problem(one, prepare_template(one), 2.0) is None


def test_load_template_in_pieces_is_used_as_it_is_or_refused_when_asked(tmp_path):
    """The command line's default prepares a triangle template, but not one whose landmarks the
    preparation would drop (a body in pieces): load_template keeps it as it is and says why (the
    CLI prints it); --prepare-template asked for by name is an error naming the file."""
    from bodymodel.core import landmarks as core_lm
    from bodymodel.core.mesh_io import write_mesh
    from bodymodel.core.pipeline import load_template
    v, f = uv_sphere(40, 60, r=400.0)
    small_v, small_f = uv_sphere(10, 12, r=120.0)
    small_v = small_v + [0.0, 0.0, 1200.0]            # a second piece, a head above the body
    V = np.concatenate([v, small_v])
    F = np.concatenate([f[v[f].mean(axis=1)[:, 2] < 340.0], small_f + len(v)])   # and a hole
    write_mesh(tmp_path / "t.ply", V, F)
    lms = {"a": [400.0, 0, 0], "b": [0, 400.0, 0], "c": [-400.0, 0, 0], "d": [0, 0, -400.0],
           "top": [0, 0, 1320.0]}
    core_lm.write_landmarks(tmp_path / "t.landmarks.json", {k: np.array(p) for k, p in lms.items()})
    t = load_template(tmp_path / "t.ply")
    assert t.vertex_count == len(V) and "in pieces" in t.preparation["not_prepared"]
    assert "top" in t.preparation["not_prepared"]
    with pytest.raises(core_lm.LandmarkError, match=r"t\.ply: --prepare-template cannot prepare it: it is in pieces"):
        load_template(tmp_path / "t.ply", prepare=True)
    # one piece with a hole: prepared (the hole closed)
    write_mesh(tmp_path / "one.ply", v, f[v[f].mean(axis=1)[:, 2] < 340.0])
    core_lm.write_landmarks(tmp_path / "one.landmarks.json",
                            {k: np.array(p) for k, p in lms.items() if k != "top"} | {"e": np.array([0, -400.0, 0])})
    assert load_template(tmp_path / "one.ply").preparation.get("holes_filled", 0) >= 1


def test_an_unwelded_template_is_welded_by_the_preparation_and_refused_as_it_is(tmp_path):
    """A template file that repeats its vertices (a triangle soup, split texture seams: every face
    its own corners) is one piece per face to the preparation's largest-piece step and to the fit's
    smoothness. The preparation welds it first (the same prepared template as the welded file's);
    used as it is (--no-prepare-template) it is refused with a sentence saying what to do."""
    from bodymodel.core import landmarks as core_lm
    from bodymodel.core.mesh_io import merge_coincident_vertices, write_mesh
    from bodymodel.core.pipeline import load_template
    from bodymodel.core.validate import InputError, check_welded
    v, f = uv_sphere(40, 60, r=400.0)
    f = f[v[f].mean(axis=1)[:, 2] < 340.0]           # with a hole, so the preparation changes it
    soup_v, soup_f = v[f.reshape(-1)], np.arange(f.size, dtype=np.int32).reshape(-1, 3)
    wv, wf, merged = merge_coincident_vertices(soup_v, soup_f)
    used = np.unique(f)
    assert merged == f.size - used.size and len(wv) == used.size
    np.testing.assert_array_equal(wv[wf], soup_v[soup_f])          # the same corners where they were
    check_welded(wv, wf, label="welded")                          # no repeated vertex: no error
    same_v, same_f, none = merge_coincident_vertices(v, f)           # a welded mesh comes back as it is
    assert none == 0 and np.array_equal(same_v, v)
    np.testing.assert_array_equal(same_f, f)
    lms = {"a": [400.0, 0, 0], "b": [0, 400.0, 0], "c": [-400.0, 0, 0], "d": [0, 0, -400.0], "e": [0, -400.0, 0]}
    for name, (V, F) in {"soup": (soup_v, soup_f), "welded": (v, f)}.items():
        write_mesh(tmp_path / f"{name}.ply", V, F)
        core_lm.write_landmarks(tmp_path / f"{name}.landmarks.json", {k: np.array(p) for k, p in lms.items()})
    soup, welded = load_template(tmp_path / "soup.ply"), load_template(tmp_path / "welded.ply")
    assert soup.preparation["coincident_vertices_merged"] == merged
    assert welded.preparation["coincident_vertices_merged"] == 0
    # the same prepared surface (its vertices numbered in another order): as many vertices, closed,
    # every vertex of one on the other
    assert soup.vertex_count == welded.vertex_count and boundary_loops(soup.mesh.faces) == []
    from bodymodel.core.correspondence import RayScene
    gap = RayScene(welded.mesh.vertices, welded.mesh.faces).closest_points(soup.mesh.vertices)["distance"]
    assert np.max(gap) < 2.0                                      # mm, on a 400 mm sphere
    with pytest.raises(InputError, match=r"soup\.ply: \d+ of the template's \d+ vertices lie exactly on another "
                                         r"one .*unwelded.*Merge by Distance"):
        load_template(tmp_path / "soup.ply", prepare=False)
    assert load_template(tmp_path / "soup.ply", prepare=False, mode="paper").vertex_count == len(soup_v)


def test_an_inside_out_template_is_turned_outward_prepared_or_as_it_is(tmp_path):
    """A template exported inside out (every face wound the other way) has normals facing in, and
    every normal test of the matching would refuse the scans: the preparation winds it outward
    first, and a template used as it is (--no-prepare-template) is wound outward as well."""
    from bodymodel.core import landmarks as core_lm
    from bodymodel.core.mesh_geometry import face_cross
    from bodymodel.core.mesh_io import write_mesh
    from bodymodel.core.pipeline import load_template

    def signed_volume(V, F):
        return float(np.einsum("ij,ij->", V[F[:, 0]], face_cross(V, F)) / 6.0)

    v, f = uv_sphere(40, 60, r=400.0)
    f = f[v[f].mean(axis=1)[:, 2] < 340.0]           # with a hole
    assert signed_volume(v, f) > 0
    write_mesh(tmp_path / "inside_out.ply", v, f[:, ::-1].copy())
    lms = {"a": [400.0, 0, 0], "b": [0, 400.0, 0], "c": [-400.0, 0, 0], "d": [0, 0, -400.0], "e": [0, -400.0, 0]}
    core_lm.write_landmarks(tmp_path / "inside_out.landmarks.json", {k: np.array(p) for k, p in lms.items()})
    prepared = load_template(tmp_path / "inside_out.ply")
    assert prepared.preparation["faces_turned_outward"] == len(f)
    assert signed_volume(prepared.mesh.vertices, prepared.mesh.faces) > 0
    as_it_is = load_template(tmp_path / "inside_out.ply", prepare=False)
    assert as_it_is.preparation == {"faces_turned_outward": len(f)}
    assert as_it_is.vertex_count == len(v) and signed_volume(as_it_is.mesh.vertices, as_it_is.mesh.faces) > 0
    assert load_template(tmp_path / "inside_out.ply", prepare=False, mode="paper").preparation is None
