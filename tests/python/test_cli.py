"""The CLI end to end on the project's own bundled sample (runs everywhere, no ../shared)."""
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

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins"


def run_cli(*args, check=True):
    env = dict(os.environ)
    proc = subprocess.run([sys.executable, "-m", "bodymodel.core.cli", *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(f"CLI {args} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def tiny_sample(tmp_path_factory) -> Path:
    """Five bundled mannequin scans with their landmarks, in a scratch folder."""
    scans = sorted((SAMPLES / "scans").glob("*.ply"))
    if len(scans) < 5:
        pytest.fail(f"the bundled sample {SAMPLES} is missing (expected committed scans)")
    d = tmp_path_factory.mktemp("sample") / "scans"
    d.mkdir()
    for s in scans[:5]:
        shutil.copy(s, d / s.name)
        shutil.copy(s.with_name(s.stem + ".landmarks.json"), d / (s.stem + ".landmarks.json"))
    return d


@pytest.fixture(scope="module")
def registered(tiny_sample, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("out")
    template = sorted(tiny_sample.glob("*.ply"))[0]
    run_cli("register", "--template", template, "--scans", tiny_sample, "--out", out, "--jobs", "2")
    return out


def test_register_writes_template_topology_for_every_scan(tiny_sample, registered):
    template = read_mesh(registered / "template.ply")
    source = read_mesh(sorted(tiny_sample.glob("*.ply"))[0])
    np.testing.assert_array_equal(template.faces, source.faces)
    np.testing.assert_array_equal(template.vertices, source.vertices)
    outs = sorted((registered / "registered").glob("*.ply"))
    assert len(outs) == 5
    for p in outs:
        m = read_mesh(p)
        assert m.vertices.shape == template.vertices.shape
        np.testing.assert_array_equal(m.faces, template.faces)
        report = json.loads(p.with_suffix(".json").read_text())
        f = report["fractions"]
        assert abs(sum(f.values()) - 1.0) < 1e-9
        assert f["hit"] > 0.8, f"{p.name}: only {f['hit']:.1%} of the rays hit"
        assert report["hit_distance_p95"] is not None
        assert set(report["seconds"]) >= {"read_s", "tps_s", "scene_s", "correspond_s", "write_s"}


def test_registering_the_template_onto_itself_is_the_identity(tiny_sample, registered):
    template = read_mesh(registered / "template.ply")
    own = read_mesh(registered / "registered" / (sorted(tiny_sample.glob("*.ply"))[0].stem + ".ply"))
    # TPS is the identity at lambda = 0 and every ray hits at distance 0.
    assert np.abs(own.vertices - template.vertices).max() < 1e-3


def test_build_model_writes_a_loadable_orthonormal_model(registered, tmp_path):
    out = tmp_path / "model.npz"
    run_cli("build-model", "--registered", registered, "--out", out, "--components", "3")
    model = load_model(out)
    t, k = model.components.shape[:2]
    assert t == 3 and k == model.mean.shape[0]
    flat = model.components.reshape(t, -1)
    np.testing.assert_allclose(flat @ flat.T, np.eye(t), atol=1e-9)
    assert np.all(np.diff(model.variances) <= 0)
    assert model.metadata["n_scans"] == 5 and model.metadata["mode"] == "robust"
    assert len(model.landmark_names) == model.template_landmarks.shape[0] >= 25
    np.load(out, allow_pickle=False)  # no pickled object inside


def test_a_scan_without_landmarks_fails_alone_with_a_clear_message(tiny_sample, tmp_path):
    scans = tmp_path / "scans"
    shutil.copytree(tiny_sample, scans)
    victim = sorted(scans.glob("*.ply"))[1]
    victim.with_name(victim.stem + ".landmarks.json").unlink()
    out = tmp_path / "out"
    proc = run_cli("register", "--template", sorted(scans.glob("*.ply"))[0], "--scans", scans,
                   "--out", out, check=False)
    assert proc.returncode != 0
    assert "no landmark file" in proc.stderr and victim.name in proc.stderr
    assert "1 scan(s) failed" in proc.stderr
    assert len(list((out / "registered").glob("*.ply"))) == 4
    assert not (out / "registered" / (victim.stem + ".ply")).exists()


def test_bad_arguments_are_one_sentence_not_a_traceback(tmp_path):
    proc = run_cli("register", "--template", tmp_path / "nope.ply", "--scans", tmp_path,
                   "--out", tmp_path / "o", check=False)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "nope.ply" in proc.stderr
    proc = run_cli("build-model", "--registered", tmp_path / "missing", "--out", tmp_path / "m.npz",
                   check=False)
    assert proc.returncode == 2 and "does not exist" in proc.stderr


def test_a_scan_missing_a_limb_landmark_is_registered_without_pre_alignment_and_says_so(tiny_sample, tmp_path):
    scans = tmp_path / "scans"
    shutil.copytree(tiny_sample, scans)
    victim = sorted(scans.glob("*.ply"))[1]
    lm_file = victim.with_name(victim.stem + ".landmarks.json")
    doc = json.loads(lm_file.read_text())
    del doc["landmarks"]["olecranon_l"]
    lm_file.write_text(json.dumps(doc))
    out = tmp_path / "out"
    proc = run_cli("register", "--template", sorted(scans.glob("*.ply"))[0], "--scans", scans, "--out", out)
    assert proc.returncode == 0, proc.stderr
    line = next(ln for ln in proc.stdout.splitlines() if victim.name in ln)
    assert "limbs not pre-aligned" in line and "olecranon_l" in line
    rep = json.loads((out / "registered" / f"{victim.stem}.json").read_text())
    assert rep["prealign"]["applied"] is False
    others = [p for p in (out / "registered").glob("*.json") if p.stem != victim.stem]
    assert all(json.loads(p.read_text())["prealign"]["applied"] is True for p in others)


def test_the_cli_knows_no_source_tree_only_what_the_launcher_names(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "BODYMODEL_SAMPLES"}
    proc = subprocess.run([sys.executable, "-m", "bodymodel.core.cli", "demo", "--out", str(tmp_path / "d"),
                           "--no-blender"], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 2 and "run it through ./bodymodel, which sets $BODYMODEL_SAMPLES" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "d").exists()
