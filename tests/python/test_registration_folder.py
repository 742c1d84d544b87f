"""The output folder of a registration run (core/registration_folder.py): one class knows its layout,
and what `register` writes is what build-model and the rounds read back through it."""
from __future__ import annotations

import json

import numpy as np

from bodymodel.core.mesh_io import Mesh, read_mesh
from bodymodel.core.model_building import load_registered
from bodymodel.core.pipeline import Template
from bodymodel.core.registration_folder import RegistrationFolder


def _template():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], np.int32)
    lms = {n: V[i] for i, n in enumerate(("a", "b", "c", "d"))}
    return Template(mesh=Mesh(vertices=V, faces=F), landmarks=lms)


def test_the_layout_written_is_the_layout_read(tmp_path):
    t = _template()
    run = RegistrationFolder.at(tmp_path / "out")
    run.write_template(t)
    assert run.template_mesh == tmp_path / "out" / "template.ply" and run.template_mesh.is_file()
    assert run.template_landmarks.is_file() and run.registered_dir.is_dir()
    colors = np.full((4, 3), 200, np.uint8)
    for i, stem in enumerate(("s0", "s1")):
        run.write_shape(stem, t, t.mesh.vertices + i, colors)
        run.write_report(stem, {"options": {"kernel": "r"}, "i": i})
    assert (tmp_path / "out" / "registered" / "s1.ply").is_file()
    assert json.loads((tmp_path / "out" / "registered" / "s1.json").read_text())["i"] == 1
    # a reader pointed at OUT or at OUT/registered finds the same run
    for where in (tmp_path / "out", tmp_path / "out" / "registered"):
        found = RegistrationFolder.containing(where)
        assert found == run and [p.stem for p in found.registered_shapes()] == ["s0", "s1"]
    stems, shapes, faces, info = load_registered(tmp_path / "out" / "registered")
    assert stems == ["s0", "s1"] and info["options"] == {"kernel": "r"}
    np.testing.assert_allclose(shapes[1], t.mesh.vertices + 1, atol=1e-6)
    assert sorted(info["template_landmarks"]) == ["a", "b", "c", "d"]


def test_a_rejected_registration_lives_apart_and_remove_clears_a_stem(tmp_path):
    t = _template()
    run = RegistrationFolder.at(tmp_path)
    run.write_template(t)
    run.write_shape("bad", t, t.mesh.vertices, np.zeros((4, 3), np.uint8), rejected=True)
    run.write_report("bad", {"qa": {"passed": False}}, rejected=True)
    assert run.shape("bad", rejected=True) == tmp_path / "rejected" / "bad.ply"
    assert read_mesh(run.shape("bad", rejected=True)).vertices.shape == (4, 3)
    assert run.registered_shapes() == [] and run.read_report("bad") is None
    run.remove("bad", rejected=True)
    run.remove("never-written")          # nothing there: nothing to do
    assert not run.shape("bad", rejected=True).exists() and not run.report("bad", rejected=True).exists()
