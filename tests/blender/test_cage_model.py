"""A cage model in Blender (issue 6): BodyModel gets the quad cage with the PC keys, the armature,
and a Subdivision Surface modifier last, whose evaluated surface is the native refinement."""
from __future__ import annotations

import shutil
from pathlib import Path

import bpy
import numpy as np
import pytest

from test_subdivision_consistency import match

REPO = Path(__file__).resolve().parents[2]
CAGE = REPO / "blend-samples" / "cages" / "mq000_cage.obj"
SCANS = REPO / "blend-samples" / "mannequins" / "scans"


@pytest.fixture(scope="module")
def cage_model(tmp_path_factory):
    from bodymodel.core import cli
    from bodymodel.core.model_file import load_model
    scans = tmp_path_factory.mktemp("cage-scans")
    for ply in sorted(SCANS.glob("*.ply"))[:4]:
        shutil.copy(ply, scans / ply.name)
        shutil.copy(ply.with_name(ply.stem + ".landmarks.json"), scans / (ply.stem + ".landmarks.json"))
    out = tmp_path_factory.mktemp("cage-out")
    assert cli.main(["register", "--template", str(CAGE), "--template-subdiv", "2",
                     "--scans", str(scans), "--out", str(out)]) == 0
    assert cli.main(["build-model", "--registered", str(out), "--out", str(out / "model.npz"),
                     "--components", "3"]) == 0
    return load_model(out / "model.npz")


def evaluated_vertices(obj) -> np.ndarray:
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(3 * len(me.vertices), np.float32)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    return co.reshape(-1, 3).astype(np.float64)


def test_cage_model_is_the_cage_with_keys_armature_and_subsurf_last(scene, cage_model):
    from bodymodel.blender import model_object
    from bodymodel.core.subdivision import SubdivisionSurface, model_cage
    cage, level, _settings = model_cage(cage_model)
    obj = model_object.create_body_model(cage_model)
    assert len(obj.data.polygons) == cage.face_counts.size
    assert sorted({len(p.vertices) for p in obj.data.polygons}) == sorted(set(cage.face_counts.tolist()))
    kinds = [m.type for m in obj.modifiers]
    assert kinds[-1] == "SUBSURF" and "ARMATURE" in kinds[:-1]
    sub = obj.modifiers[-1]
    assert sub.levels == sub.render_levels == level == 2 and not sub.use_limit_surface
    keys = model_object.model_keys(obj)
    assert len(keys) == cage_model.components.shape[0]

    # PC01 at +1: Blender's subdivided surface equals the native refinement of mean + sigma_1 p_1.
    for kb in keys:
        kb.value = 0.0
    keys[0].value = 1.0
    obj.matrix_world = obj.matrix_world.Identity(4)
    arm = obj.parent
    if arm is not None:
        arm.matrix_world = arm.matrix_world.Identity(4)
    bpy.context.view_layer.update()
    blender = evaluated_vertices(obj)
    key_cage = np.asarray(cage_model.mean + np.sqrt(cage_model.variances[0]) * cage_model.components[0],
                          np.float32).astype(np.float64)
    native = SubdivisionSurface(cage.with_vertices(key_cage), level).refine(key_cage)
    assert blender.shape == native.shape
    # through the Armature modifier (float32 bone matrices) before Subsurf: within 1e-2 mm each
    # (6 of ~10k vertices were 1.0-1.6e-3 mm off once the rig's wrist joints sat inside the cage)
    d = match(native, blender, eps=1e-2)
    assert d.mean() < 1e-3 and d.max() < 1e-2, (d.mean(), d.max())
