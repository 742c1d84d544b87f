"""The defaults users run: one place decides them (RegistrationOptions.resolve), the CLI reports
what ran, a scan template is prepared, and options that cannot work are refused, not ignored."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from bodymodel.core.mesh_io import Mesh, read_mesh, write_mesh
from bodymodel.core.pipeline import RegistrationOptions, Template
from bodymodel.core.template_prep import boundary_loops

from test_cli import SAMPLES, run_cli


def _template(cage=False):
    t = Template(mesh=Mesh(np.eye(3), np.array([[0, 1, 2]], np.int32)), landmarks={})
    if cage:
        t.subdivision = object()   # only its presence matters to resolve()
    return t


def test_resolve_decides_every_auto_and_refuses_what_cannot_work():
    o = RegistrationOptions().resolve(_template())
    assert (o.refine, o.prealign, o.mode) == ("smooth", "limbs", "robust")
    assert RegistrationOptions().refine == "auto"                  # resolve() returns a copy
    p = RegistrationOptions(mode="paper").resolve(_template())
    assert (p.refine, p.prealign) == ("none", "none")              # the paper's chain, exactly
    c = RegistrationOptions().resolve(_template(cage=True))
    assert (c.refine, c.prealign) == ("none", "none")              # a cage has its own cage fit
    with pytest.raises(ValueError, match="cage"):
        RegistrationOptions(refine="nicp").resolve(_template(cage=True))
    with pytest.raises(ValueError, match="cage"):
        RegistrationOptions(prealign="limbs").resolve(_template(cage=True))
    with pytest.raises(ValueError, match="--refine nicp"):
        RegistrationOptions(nicp_stiffness=(10.0, 2.0)).resolve(_template())
    with pytest.raises(ValueError, match="paper"):
        RegistrationOptions(mode="paper", refine="smooth").resolve(_template())
    # the add-on's panel: Pose and Refine are the robust mode's settings, dropped in paper mode
    d = RegistrationOptions(mode="paper", refine="nicp", prealign="limbs").resolve(
        _template(), robust_steps_in_paper="drop")
    assert (d.mode, d.refine, d.prealign) == ("paper", "none", "none")
    r = RegistrationOptions(refine="nicp", prealign="none").resolve(_template(), robust_steps_in_paper="drop")
    assert (r.refine, r.prealign) == ("nicp", "none")             # robust mode keeps what was asked
    with pytest.raises(ValueError, match="robust_steps_in_paper"):
        RegistrationOptions().resolve(_template(), robust_steps_in_paper="ignore")


@pytest.fixture(scope="module")
def holed_sample(tmp_path_factory):
    """Three mannequin scans; the template (the first) has a hole cut into its chest."""
    scans = sorted((SAMPLES / "scans").glob("*.ply"))[:3]
    d = tmp_path_factory.mktemp("holed") / "scans"
    d.mkdir()
    for s in scans:
        shutil.copy(s, d / s.name)
        shutil.copy(s.with_name(s.stem + ".landmarks.json"), d / (s.stem + ".landmarks.json"))
    t = read_mesh(d / scans[0].name)
    lms = json.loads((d / (scans[0].stem + ".landmarks.json")).read_text())["landmarks"]
    below = np.array(lms["suprasternale"]) - np.array([0.0, 150.0, 120.0])  # in front of the chest
    centre = t.vertices[np.argmin(np.linalg.norm(t.vertices - below, axis=1))]   # the chest's surface there
    keep = ~np.any((np.linalg.norm(t.vertices - centre, axis=1) < 40.0)[t.faces], axis=1)
    write_mesh(d / scans[0].name, t.vertices, t.faces[keep])
    assert boundary_loops(t.faces[keep]), "the test's template should have a hole"
    return d, scans[0].name


def test_default_register_prepares_the_template_and_runs_the_smooth_fit(holed_sample, tmp_path):
    d, template = holed_sample
    out = tmp_path / "out"
    proc = run_cli("register", "--template", d / template, "--scans", d, "--out", out, "--jobs", "2")
    assert "template prepared" in proc.stdout and "1 holes closed" in proc.stdout
    used = read_mesh(out / "template.ply")
    assert not boundary_loops(used.faces)                            # no hole reaches the model
    for p in sorted((out / "registered").glob("*.json")):
        rep = json.loads(p.read_text())
        assert rep["options"]["refine"] == "smooth" and rep["options"]["prealign"] == "limbs"  # resolved
        assert rep["refine"]["method"] == "smooth" and rep["refine"]["matched_fraction"] > 0.85
        assert rep["refine"]["reverse_matched_fraction"] > 0.85
        assert read_mesh(p.with_suffix(".ply")).vertices.shape == used.vertices.shape
    # as it is: the hole stays, and --template-vertices cannot go with it
    run_cli("register", "--template", d / template, "--scans", d, "--out", tmp_path / "raw",
            "--no-prepare-template")
    assert boundary_loops(read_mesh(tmp_path / "raw" / "template.ply").faces)
    bad = run_cli("register", "--template", d / template, "--scans", d, "--out", tmp_path / "x",
                  "--no-prepare-template", "--template-vertices", "3000", check=False)
    assert bad.returncode != 0 and "--no-prepare-template" in bad.stderr and "Traceback" not in bad.stderr


def test_paper_mode_keeps_the_template_as_it_is(holed_sample, tmp_path):
    d, template = holed_sample
    from bodymodel.core.pipeline import load_template
    assert load_template(d / template, mode="paper").preparation is None          # decided in load_template
    assert load_template(d / template).preparation["holes_filled"] == 1
    assert load_template(d / template, mode="paper", prepare=True).preparation["holes_filled"] == 1
    run_cli("register", "--template", d / template, "--scans", d, "--out", tmp_path / "p", "--mode", "paper")
    assert boundary_loops(read_mesh(tmp_path / "p" / "template.ply").faces)
    rep = json.loads(next((tmp_path / "p" / "registered").glob("*.json")).read_text())
    assert rep["options"]["refine"] == "none" and "refine" not in rep


def test_ignored_landmarks_are_left_out_and_a_wrong_name_is_one_sentence(holed_sample, tmp_path):
    d, template = holed_sample
    out = tmp_path / "ign"
    run_cli("register", "--template", d / template, "--scans", d, "--out", out,
            "--ignore-landmarks", "pronasale,femoral_lateral_epicondyle_l")
    used = json.loads((out / "template.landmarks.json").read_text())["landmarks"]
    assert "pronasale" not in used and "femoral_lateral_epicondyle_l" not in used and "sellion" in used
    rep = json.loads(next((out / "registered").glob("*.json")).read_text())
    assert "pronasale" not in rep["landmarks_used"]
    assert rep["prealign"]["applied"] is False and "femoral_lateral_epicondyle_l" in rep["prealign"]["reason"]
    bad = run_cli("register", "--template", d / template, "--scans", d, "--out", tmp_path / "x",
                  "--ignore-landmarks", "kneecap", check=False)
    assert bad.returncode != 0 and "no landmark named kneecap" in bad.stderr and "Traceback" not in bad.stderr


def test_an_option_the_template_cannot_run_is_refused_once_before_any_scan(tmp_path):
    cage = SAMPLES.parent / "cages" / "mq000_cage.obj"
    out = tmp_path / "never"
    bad = run_cli("register", "--template", cage, "--template-subdiv", "2", "--refine", "nicp",
                  "--scans", SAMPLES / "scans", "--out", out, check=False)
    assert bad.returncode == 2 and bad.stderr.count("--refine nicp works on a triangle template") == 1
    assert "Traceback" not in bad.stderr and not out.exists()   # nothing written, no scan tried
