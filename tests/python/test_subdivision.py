"""Catmull-Clark cage templates: the checked wrapper, cage I/O, and `register --template-subdiv L`
end to end on the bundled mannequin cage (blend-samples/cages, made by blend-samples/make_cage.py)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core.mesh_io import read_mesh
from bodymodel.core.model_file import load_model
from bodymodel.core.subdivision import (Cage, CageFit, SubdivisionSurface, SubdivisionTemplate,
                                        cage_laplacian, fit_cage_to_mesh, read_cage, write_cage)

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins"
CAGE = REPO / "blend-samples" / "cages" / "mq000_cage.obj"


def cube() -> Cage:
    V = np.array([[(1 if i & 1 else -1), (1 if i & 2 else -1), (1 if i & 4 else -1)] for i in range(8)], float)
    return Cage.from_polygons(V, [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2],
                                  [1, 3, 7, 5]])


def test_cube_limit_points_and_operators():
    c = cube()
    sd = SubdivisionSurface(c, level=2)
    assert sd.n_refined_vertices == 98 and sd.refined_quads.shape == (96, 4)
    assert sd.refined_triangles.shape == (192, 3)
    np.testing.assert_allclose(sd.limit_positions(c.vertices)[:8], 0.5 * c.vertices, atol=1e-14)
    np.testing.assert_allclose(sd.limit_normals(c.vertices)[:8], c.vertices / np.sqrt(3), atol=1e-12)
    S = sd.S
    np.testing.assert_allclose(np.asarray(S.sum(axis=1)).ravel(), 1.0, atol=1e-13)
    np.testing.assert_allclose(S @ c.vertices, sd.refine(c.vertices), atol=1e-14)
    np.testing.assert_allclose(np.asarray(sd.limit_du_operator.sum(axis=1)).ravel(), 0.0, atol=1e-12)
    L = cage_laplacian(c)
    np.testing.assert_allclose(L @ np.ones(8), 0.0, atol=1e-15)


def test_fit_is_exact_on_refined_cages_and_reused():
    cage = read_cage(CAGE)
    tmpl = SubdivisionTemplate(cage, 2, mu=1e-2)
    rng = np.random.default_rng(1)
    for _ in range(3):  # one factorisation, many targets
        C = cage.vertices + rng.normal(0, 5.0, cage.vertices.shape)
        np.testing.assert_allclose(tmpl.fit.solve(tmpl.surface.refine(C), C), C, atol=1e-7)
    exact = CageFit(tmpl.surface, mu=0.0)
    C = cage.vertices + rng.normal(0, 5.0, cage.vertices.shape)
    np.testing.assert_allclose(exact.solve(tmpl.surface.refine(C)), C, atol=1e-6)


def test_cage_files_round_trip(tmp_path):
    cage = read_cage(CAGE)
    assert cage.n_vertices == 648 and set(np.unique(cage.face_counts)) == {4}
    for name in ("c.ply", "c.obj"):
        write_cage(tmp_path / name, cage)
        back = read_cage(tmp_path / name)
        np.testing.assert_array_equal(back.face_vertices, cage.face_vertices)
        np.testing.assert_array_equal(back.face_counts, cage.face_counts)
        np.testing.assert_allclose(back.vertices, cage.vertices, atol=0)
    # mesh_io reads the same file fan-triangulated, exactly as Cage.triangles() does
    np.testing.assert_array_equal(read_mesh(tmp_path / "c.ply").faces, cage.triangles())
    mixed = Cage.from_polygons(np.eye(3).tolist() + [[1, 1, 1], [2, 0, 0]], [[0, 1, 2], [0, 3, 4, 1]])
    write_cage(tmp_path / "m.ply", mixed)
    np.testing.assert_array_equal(read_cage(tmp_path / "m.ply").face_counts, [3, 4])


def test_fit_cage_to_mesh_reduces_the_distance():
    cage = read_cage(CAGE)
    mesh = read_mesh(SAMPLES / "scans" / "mq000.ply")
    tmpl = SubdivisionTemplate(cage, 1, mu=1e-2)
    C, stats = fit_cage_to_mesh(tmpl, mesh.vertices, mesh.faces, iterations=2)
    assert stats["final_mean_distance"] < 1.5
    assert C.shape == cage.vertices.shape


@pytest.mark.parametrize("bad, message", [
    (lambda: Cage(np.zeros((4, 3)), [0, 1], [2]), "at least 3"),
    (lambda: Cage(np.zeros((4, 3)), [0, 1, 7], [3]), "refers to vertex 7"),
    (lambda: Cage(np.zeros((4, 3)), [0, 1, 2, 3], [3]), "add up to 3"),
    (lambda: Cage(np.zeros((4, 2)), [0, 1, 2], [3]), "shape (n, 3)"),
    (lambda: SubdivisionSurface(cube(), level=4), "level must be 1, 2 or 3"),
    (lambda: SubdivisionSurface(cube(), boundary="sharp"), "boundary must be one of"),
    (lambda: SubdivisionSurface(cube()).refine(np.zeros((7, 3))), "7 rows but the cage has 8"),
    (lambda: CageFit(SubdivisionSurface(cube()), mu=-1), "finite number >= 0"),
    (lambda: CageFit(SubdivisionSurface(cube()), mu=0.1).solve(np.zeros((5, 3))), "one per refined vertex"),
    (lambda: read_cage(REPO / "no-such-cage.obj"), "does not exist"),
])
def test_bad_input_is_a_sentence(bad, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        bad()


def test_singular_fit_is_a_native_error():
    from bodymodel.core.native import NativeError
    with pytest.raises(NativeError, match="singular"):
        CageFit(SubdivisionSurface(cube()), mu=0.0)  # the cube's checkerboard mode refines to 0


def run_cli(*args):
    proc = subprocess.run([sys.executable, "-m", "bodymodel.core.cli", *map(str, args)],
                          capture_output=True, text=True, env=dict(os.environ), timeout=600)
    assert proc.returncode == 0, f"CLI {args} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return proc


def test_register_template_subdiv_end_to_end(tmp_path):
    scans = tmp_path / "scans"
    scans.mkdir()
    for s in sorted((SAMPLES / "scans").glob("*.ply"))[:4]:
        shutil.copy(s, scans / s.name)
        shutil.copy(s.with_name(s.stem + ".landmarks.json"), scans / (s.stem + ".landmarks.json"))
    out = tmp_path / "out"
    run_cli("register", "--template", CAGE, "--scans", scans, "--out", out, "--template-subdiv", 2,
            "--jobs", 2)
    cage = read_cage(CAGE)
    template = read_cage(out / "template.ply")
    np.testing.assert_array_equal(template.face_vertices, cage.face_vertices)
    meta = json.loads((out / "template.subdivision.json").read_text())
    assert meta["level"] == 2 and meta["refined_vertices"] == SubdivisionSurface(cage, 2).n_refined_vertices
    tmpl = SubdivisionTemplate(cage, 2)
    for p in sorted((out / "registered").glob("*.ply")):
        reg = read_cage(p)  # the cage, quads kept
        np.testing.assert_array_equal(reg.face_counts, cage.face_counts)
        np.testing.assert_array_equal(reg.face_vertices, cage.face_vertices)
        report = json.loads(p.with_suffix(".json").read_text())
        assert report["fractions"]["hit"] > 0.8
        assert report["subdivision"]["fit_residual_rms"] < 3.0  # mm, against the matched points
        assert report["seconds"]["cage_fit_s"] < 0.5
        # the refined fitted cage lies on the scan
        from bodymodel.core.correspondence import RayScene
        scan = read_mesh(scans / f"{p.stem}.ply")
        d = RayScene(scan.vertices, scan.faces).closest_points(tmpl.surface.refine(reg.vertices))["distance"]
        assert np.median(d) < 1.5, (p.stem, np.median(d))
    run_cli("build-model", "--registered", out, "--out", out / "model.npz", "--components", 3)
    model = load_model(out / "model.npz")
    assert model.mean.shape == (cage.n_vertices, 3)
    assert int(model.extras["subdivision_level"]) == 2
    np.testing.assert_array_equal(model.extras["cage_face_vertices"], cage.face_vertices)
    np.testing.assert_array_equal(model.extras["cage_face_counts"], cage.face_counts)
    assert model.metadata["subdivision"]["level"] == 2
    from bodymodel.core.subdivision import model_cage
    mc, level, settings = model_cage(model)
    assert level == 2 and settings["levels"] == 2 and settings["use_limit_surface"] is False
    np.testing.assert_array_equal(mc.face_vertices, cage.face_vertices)
    np.testing.assert_allclose(mc.vertices, model.mean)
