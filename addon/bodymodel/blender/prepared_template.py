"""The template the registration uses: in robust mode (and with Prepare Template on, the
default) the template object prepared as the command line's default prepares it
(core pipeline.prepare_template: its largest piece, every hole closed by fairing, decimated to an
even ~12.5k vertices, landmarks re-snapped); in paper mode, with Prepare Template off, or when the
template is rigged (its rig and weights carry over to the model on its own topology only), the
template object as it is.

The prepared mesh is a mesh object '<template>.prepared' (role PREPARED, in the collection
"Prepared Template", hidden; its landmarks are the re-snapped ones). The registered meshes and the
model have its topology, so Build Model and Model-Prior Rounds take it (model_template()). It is
the cache too: it keeps the key (a hash of the template's vertices, faces and landmarks) it was
made from, and a Register run on an unchanged template uses it without preparing again. A
template that needs no preparation keeps that key itself. All of it is Blender data (an object
and properties), so undo and save take it back or keep it with everything else.
"""
from __future__ import annotations

import hashlib
import json
import time

import bpy
import numpy as np

from . import landmark_data, meshdata, scans
from .common import UserError, sentence

PREPARED_COLLECTION = "Prepared Template"
_REPORT = "bodymodel_preparation"   # ID property of a prepared object: prepare_template()'s report (JSON)


def prepares(sp) -> bool:
    """Whether the registration prepares the template under the scene's settings (sp: scene.bodymodel):
    robust correspondence with Prepare Template on (paper mode takes the template as it is, as
    core load_template(mode="paper") does)."""
    return sp.mode == "robust" and sp.prepare_template


def preparation_key(vertices, faces, landmarks) -> str:
    """A hash of what the preparation depends on: the template's vertices, faces, landmarks (names
    and positions) and the prepared size."""
    from ..core.pipeline import DEFAULT_TEMPLATE_VERTICES
    h = hashlib.sha1(f"prepare_template {DEFAULT_TEMPLATE_VERTICES}".encode())
    h.update(np.ascontiguousarray(vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(faces, np.int32).tobytes())
    for name in sorted(landmarks):
        h.update(name.encode("utf-8"))
        h.update(np.asarray(landmarks[name], np.float64).tobytes())
    return h.hexdigest()


def cached(template_obj, key: str):
    """The mesh object prepared from the template for key: its prepared object, the template
    itself when it came out of the preparation unchanged, or None when it was not prepared for
    key (never, or the template, its landmarks or the prepared object changed since)."""
    p = template_obj.bodymodel.prepared
    if p is not None and p.type == "MESH" and p.bodymodel.role == "PREPARED" and p.bodymodel.prepared_key == key:
        return p
    if template_obj.bodymodel.prepared_key == key:
        return template_obj
    return None


def model_template(sp):
    """The mesh whose topology the registrations have under the scene's settings, and the model
    gets: the template's prepared object when the registration prepares it and one was made,
    else the template (None without one)."""
    template = sp.template
    if template is None or not prepares(sp):
        return template
    p = template.bodymodel.prepared
    return p if p is not None and p.type == "MESH" else template


def registration_template(template_obj, raw, order, height: float):
    """The core Template the registration uses for the template object in robust mode: raw
    (pipeline.Template of the object as it is, checked) prepared by core pipeline.prepared_or_kept,
    or the cached preparation for the same input. The prepared mesh is stored as (or read back
    from) the template's prepared object, so a first and a cached run register to the same
    arrays; its preparation dict holds the core's report and "key", "cached", "seconds". raw
    itself when the template is fit as it is (preparation None) or cannot be prepared
    (pipeline.preparation_problem: preparation {"not_prepared": why}; height: the template's body
    height). order: the landmark names in the scene's order."""
    from ..core import pipeline
    from .model_object import is_rigged
    if is_rigged(template_obj):
        # an artist's rigged character: its rig and weights carry to the model only on its own
        # topology (model_object.create_body_model), which the preparation would replace; a
        # preparation made before it was rigged no longer stands for it (model_template())
        _forget_prepared(template_obj)
        raw.preparation = {"not_prepared": "it is rigged, and its rig and skin weights carry over to the "
                                           "model only on its own mesh (to have it prepared, choose an "
                                           "unrigged copy as the template)"}
        return raw
    key = preparation_key(raw.mesh.vertices, raw.mesh.faces, raw.landmarks)
    obj = cached(template_obj, key)
    seconds, fresh = 0.0, obj is None
    if fresh:
        t0 = time.perf_counter()
        try:
            prepared, problem = pipeline.prepared_or_kept(raw, height)
        except (ValueError, RuntimeError) as exc:
            raise UserError(f"The template '{template_obj.name}' could not be prepared ({sentence(exc)}); "
                            "untick Prepare Template to register on it as it is") from None
        seconds = time.perf_counter() - t0
        if prepared is raw:   # closed and within the size, or the preparation would lose landmarks (problem)
            _forget_prepared(template_obj)
            template_obj.bodymodel.prepared_key = key
            template_obj[_REPORT] = json.dumps({"not_prepared": problem} if problem else {})
            obj = template_obj
        else:
            obj = store_prepared(template_obj, prepared.mesh.vertices, prepared.mesh.faces, prepared.landmarks,
                                 dict(prepared.preparation), key)
    if obj == template_obj:
        why = json.loads(template_obj.get(_REPORT, "{}")).get("not_prepared")
        raw.preparation = {"not_prepared": why} if why else None
        return raw
    obj.matrix_world = template_obj.matrix_world.copy()
    return _core_template(obj, order, key, cached=not fresh, seconds=seconds)


def _core_template(obj, order, key, *, cached: bool, seconds: float):
    """The core Template of a prepared object's mesh and landmarks."""
    from ..core import mesh_io, pipeline
    V, F = scans.object_mesh_arrays(obj)
    lms = landmark_data.get_landmarks(obj)
    lms = {n: lms[n] for n in order if n in lms} | {n: p for n, p in lms.items() if n not in order}
    report = json.loads(obj.get(_REPORT, "{}"))
    report.update(key=key, cached=cached, seconds=round(seconds, 3))
    return pipeline.Template(mesh=mesh_io.Mesh(vertices=V, faces=F), landmarks=lms, source=obj.name,
                             preparation=report)


def store_prepared(template_obj, vertices, faces, landmarks, report: dict, key: str):
    """The template's prepared object with this mesh and these landmarks (created, or its mesh
    replaced when it exists), hidden, placed where the template stands, keeping key and report."""
    me = meshdata.new_mesh(f"{template_obj.name}.prepared", vertices, faces)
    meshdata.set_smooth(me)
    obj = template_obj.bodymodel.prepared
    if obj is not None and obj.bodymodel.role == "PREPARED" and obj.type == "MESH":
        old = obj.data
        obj.data = me
        if old.users == 0:
            bpy.data.meshes.remove(old)
    else:
        obj = meshdata.new_object(f"{template_obj.name}.prepared",
                                  me, meshdata.ensure_collection(PREPARED_COLLECTION))
        obj.bodymodel.role = "PREPARED"
    pg = obj.bodymodel
    pg.landmarks.clear()
    for name, co in landmarks.items():
        landmark_data.set_landmark(obj, name, co, sync=False)   # no markers: the object is hidden
    pg.prepared_key = key
    pg.source_path = template_obj.bodymodel.source_path
    report = {k: v for k, v in report.items() if k not in ("key", "cached", "seconds")}
    obj[_REPORT] = json.dumps(report)
    pg.status = (f"prepared from '{template_obj.name}': {report.get('input_vertices', 0):,} -> "
                 f"{report.get('vertices', len(vertices)):,} vertices, {report.get('holes_filled', 0)} hole(s) closed")
    obj.matrix_world = template_obj.matrix_world.copy()
    obj.hide_render = True
    try:
        obj.hide_set(True)   # it lies exactly on the template
    except RuntimeError:     # not in this view layer
        pass
    template_obj.bodymodel.prepared = obj
    template_obj.bodymodel.prepared_key = ""
    return obj


def _forget_prepared(template_obj) -> None:
    """The template needs no preparation (any more): its old prepared object goes, unless another
    template (a copy with the same mesh) uses it."""
    old = template_obj.bodymodel.prepared
    template_obj.bodymodel.prepared = None
    if old is None or old.bodymodel.role != "PREPARED":
        return
    if not any(o.bodymodel.prepared == old for o in bpy.data.objects if o != old):
        me = old.data
        bpy.data.objects.remove(old, do_unlink=True)
        if me is not None and me.users == 0:
            bpy.data.meshes.remove(me)


def topology_object(template_obj, core_template):
    """The mesh object the results of a job registered to core_template copy their topology from:
    the template's prepared object for that preparation (stored again from core_template when an
    undo took it away while the job ran), or the template when it was registered as it is."""
    prep = core_template.preparation if core_template is not None else None
    if not prep or "key" not in prep:
        return template_obj
    obj = cached(template_obj, prep["key"])
    if obj is None:
        obj = store_prepared(template_obj, core_template.mesh.vertices, core_template.mesh.faces,
                             core_template.landmarks, prep, prep["key"])
    return obj


def describe(core_template) -> str:
    """What the registration did with the template, for the job's status line ('' as it is)."""
    prep = core_template.preparation if core_template is not None else None
    if prep and prep.get("not_prepared"):
        return f"on the template as it is, not prepared: {prep['not_prepared']}"
    if not prep or "key" not in prep:
        return ""
    size = f"{prep.get('vertices', core_template.vertex_count):,} vertices"
    if prep.get("cached"):
        return f"on the prepared template '{core_template.source}' ({size}, prepared before)"
    return (f"on the prepared template '{core_template.source}' (prepared in {prep.get('seconds', 0.0):.2f} s: "
            f"{prep.get('input_vertices', 0):,} -> {size}, {prep.get('holes_filled', 0)} hole(s) closed)")
