"""The model's posture step (model_building.posture_free_shapes): registrations in other limb
postures are turned back to the template's, so the components hold shape, not posture."""
from pathlib import Path

import numpy as np
import pytest

from bodymodel.core.articulate import LimbRig, axis_rotation
from bodymodel.core.landmarks import read_landmarks
from bodymodel.core.mesh_io import read_mesh
from bodymodel.core.model_building import model_from_shapes, posture_free_shapes
from bodymodel.core.pca import rigid_transform

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "blend-samples" / "mannequins" / "scans"


@pytest.fixture(scope="module")
def population():
    """Six bodies of one shape family (the mannequin scaled by 0.94-1.06: the only shape change)
    in six postures (arms raised or lowered up to 20 deg, elbows, hips and knees bent up to 15 deg),
    with the unposed bodies as the truth."""
    scans = sorted(SAMPLES.glob("*.ply"))
    if not scans:
        pytest.fail(f"the bundled sample {SAMPLES} is missing (expected committed scans)")
    mesh = read_mesh(scans[0])
    lms = read_landmarks(scans[0].with_name(scans[0].stem + ".landmarks.json"))
    rig = LimbRig.from_template(mesh.vertices, mesh.faces, lms)
    rng = np.random.default_rng(5)
    centre = mesh.vertices.mean(axis=0)
    unposed, posed = [], []
    for s in np.linspace(0.94, 1.06, 6):
        body = centre + s * (mesh.vertices - centre)
        # the same rig on the scaled body: its bones scaled with it
        scaled = LimbRig.from_template(body, mesh.faces, {n: centre + s * (p - centre) for n, p in lms.items()})
        turns = {"upper_arm_l": ((0, 1, 0), rng.uniform(-20, 20)), "upper_arm_r": ((0, 1, 0), rng.uniform(-20, 20)),
                 "lower_arm_l": ((1, 0, 0), rng.uniform(-15, 0)), "lower_arm_r": ((1, 0, 0), rng.uniform(-15, 0)),
                 "thigh_l": ((1, 0, 0), rng.uniform(-10, 10)), "shin_r": ((1, 0, 0), rng.uniform(0, 15))}
        R, t = scaled.transforms_from_local({b: axis_rotation(*turn) for b, turn in turns.items()})
        unposed.append(body)
        posed.append(scaled.pose(R, t))
    return mesh, lms, rig, np.stack(unposed), np.stack(posed)


def test_postures_are_turned_back_to_the_templates(population):
    mesh, lms, _, unposed, posed = population
    out, applied, note = posture_free_shapes(posed, mesh.faces, mesh.vertices, lms)
    assert applied == "template" and "turned back" in note
    height = np.ptp(mesh.vertices[:, 2])

    def off(shapes):   # per body, after the best rigid placement (the step returns the template's frame)
        errs = []
        for x, y in zip(shapes, unposed):
            r, t, _ = rigid_transform(x, y)
            errs.append(np.linalg.norm(x @ r.T + t - y, axis=1))
        return np.stack(errs)
    before, after = off(posed), off(out)
    # the raised arms had moved the hands by centimetres; turned back the bodies are within a few mm
    # (the linear blend at the joints is not undone exactly by posing back)
    assert np.percentile(before, 95) > 0.03 * height
    assert np.median(after) < 0.2 * np.median(before) and np.median(after) < 0.002 * height
    assert np.percentile(after, 95) < 0.15 * np.percentile(before, 95)


def test_the_models_components_hold_shape_not_posture(population):
    mesh, lms, _, _, posed = population
    turned, _ = model_from_shapes(posed, mesh.faces, components=4, template_vertices=mesh.vertices,
                                  template_landmarks=lms)
    kept, _ = model_from_shapes(posed, mesh.faces, components=4, template_vertices=mesh.vertices,
                                template_landmarks=lms, posture="registered")
    assert turned.metadata["posture"] == "template" and kept.metadata["posture"] == "registered"
    # one shape change (the scale): with the postures undone it is (nearly) the whole variance
    assert turned.explained_ratio[0] > 0.97
    assert kept.explained_ratio[0] < 0.9


def test_a_template_without_the_rigs_landmarks_keeps_the_shapes_and_says_why(population):
    mesh, lms, _, _, posed = population
    partial = {n: p for n, p in lms.items() if n != "olecranon_l"}
    out, applied, note = posture_free_shapes(posed, mesh.faces, mesh.vertices, partial)
    assert applied == "registered" and "olecranon_l" in note
    np.testing.assert_array_equal(out, posed)
    with pytest.raises(ValueError, match="unknown posture"):
        posture_free_shapes(posed, mesh.faces, mesh.vertices, lms, posture="A-pose")
