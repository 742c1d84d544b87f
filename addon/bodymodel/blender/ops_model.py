"""Operators: build the model from the registered meshes, load/save .npz, random body, reset."""
from __future__ import annotations

from pathlib import Path

import bpy
from bpy_extras.io_utils import ExportHelper, ImportHelper
import numpy as np
from bpy.props import BoolProperty, EnumProperty, StringProperty

from . import landmark_data, measure, model_object, prepared_template, scans
from .common import BodyModelOperator, UserError, find_model


def models_scans(context, *, skip_outliers: bool = True):
    """(registered meshes for the model, [(name, why left out)]): a mesh registered to another
    template (another topology) is always left out; a flagged one (failed QA or outlier) unless
    the artist ticked "Include anyway" on it (or skip_outliers is off). The topology is the
    registration's: the template's prepared object when the registration prepares it."""
    template = prepared_template.model_template(context.scene.bodymodel)
    key = scans.template_key(template)
    k = len(template.data.vertices)
    kept, left_out = [], []
    for o in scans.registered_objects():
        pg = o.bodymodel
        other = pg.template_key.split("|")[0] if pg.template_key else "another template"
        if len(o.data.vertices) != k or (pg.template_key and not scans.same_template(pg.template_key, key)):
            left_out.append((o.name, f"registered to '{other}', not to the template '{template.name}'"))
        elif skip_outliers and (pg.outlier or pg.qa_failed) and not scans.include_flagged(o):
            left_out.append((o.name, scans.flagged_reason(o)))
        else:
            kept.append(o)
    return kept, left_out


def left_out_sentence(left_out) -> str:
    """The scans Build Model left out and why, for its report ('' when none)."""
    if not left_out:
        return ""
    shown = "; ".join(f"{n}: {why}" for n, why in left_out[:6]) + ("; ..." if len(left_out) > 6 else "")
    return (f"left out {len(left_out)} scan(s) ({shown}); tick 'Include anyway' on a flagged scan to take "
            "it in, or register the others to this template")


def build_model_data(context, *, skip_outliers: bool = True, left_out: list | None = None,
                     keep_postures: bool = False):
    """PCA over the registered meshes -> BodyModelData (template topology). `left_out`, when
    given, receives [(name, why)] of the registered meshes that were not used. The meshes' limbs
    are turned back to the template's posture first (core model_building.posture_free_shapes)
    unless keep_postures."""
    sp = context.scene.bodymodel
    if sp.template is None or sp.template.type != "MESH":
        raise UserError("Choose a template mesh first; the model is built in its topology")
    template = prepared_template.model_template(sp)   # the registrations' topology
    regs, skipped = models_scans(context, skip_outliers=skip_outliers)
    if left_out is not None:
        left_out.extend(skipped)
    if len(regs) < 2:
        extra = f"; {left_out_sentence(skipped)}" if skipped else " (register the scans first)"
        raise UserError(f"Building a model needs at least 2 registered scans in the template's topology; "
                        f"there are {len(regs)}{extra}")
    from ..core.model_building import model_from_shapes
    shapes = np.stack([scans.object_mesh_arrays(o)[0] for o in regs])
    template_vertices, faces = scans.object_mesh_arrays(template)
    order = landmark_data.landmark_order(context.scene)
    t_lms = landmark_data.get_landmarks(template)
    names = [n for n in order if n in t_lms] + [n for n in t_lms if n not in order]
    model, _ = model_from_shapes(
        shapes, faces, components=sp.n_components, align=sp.align,
        template_vertices=template_vertices, template_landmarks={n: t_lms[n] for n in names},
        metadata={"scans": [o.name for o in regs], "template": template.name,
                  "left_out": [f"{n} ({why})" for n, why in skipped],
                  "created_by": "bodymodel Blender add-on"},
        posture="registered" if keep_postures else "template")
    return model


class BODYMODEL_OT_build_model(BodyModelOperator, bpy.types.Operator):
    """PCA over the registered meshes: BodyModel with shape keys PC01..PCnn (+1 sigma each) on a rig"""
    bl_idname = "bodymodel.build_model"
    bl_label = "Build Model"
    bl_options = {"REGISTER", "UNDO"}
    needs_native = True

    skip_outliers: BoolProperty(name="Skip outliers", default=True)
    keep_postures: BoolProperty(
        name="Keep scan postures", default=False,
        description="Build the model from the registered meshes as they are, each with its scan's arm and leg "
                    "posture (off: the limbs are turned back to the template's posture first, so the shape keys "
                    "change the body, not the posture, which the rig's bones take)")
    weights: EnumProperty(name="Weights", default="core", items=[
        ("core", "Body Model", "The add-on's own surface-aware bone weights"),
        ("auto", "Automatic", "Blender's bone heat (falls back when it fails)")])

    def run(self, context):
        left_out = []
        model = build_model_data(context, skip_outliers=self.skip_outliers, left_out=left_out,
                                 keep_postures=self.keep_postures)
        template = prepared_template.model_template(context.scene.bodymodel)
        obj = model_object.create_body_model(model, template_obj=template, weights=self.weights)
        measure.store_measurement_model(obj, model)
        _select(context, obj)
        text = (f"BodyModel: {model.n_components} components from {model.metadata['n_scans']} scans, "
                f"{100 * float(np.sum(model.explained_ratio)):.1f} % of the variance")
        if left_out:
            self.report({"WARNING"}, f"{text}; {left_out_sentence(left_out)}")
        else:
            self.report({"INFO"}, text)
        return {"FINISHED"}


def _select(context, obj):
    for o in context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj


def load_model_file(context, path, *, template_obj=None, weights="core", scale=None, notes=None):
    """The model file as BodyModel, rigged from template_obj when given. A template whose vertex
    count is not the model's cannot lend its rig: the model then gets its own (a sentence saying
    so goes into `notes`, a list, when given)."""
    from ..core.model_file import load_model
    model = load_model(path)
    if template_obj is not None and len(template_obj.data.vertices) != model.mean.shape[0]:
        if notes is not None:
            notes.append(f"{Path(path).name} has {model.mean.shape[0]} vertices but the rigged template "
                         f"'{template_obj.name}' has {len(template_obj.data.vertices)}, so the model got its own "
                         "rig instead of the template's")
        template_obj = None
    mw = None
    if template_obj is None:
        units = str((model.metadata or {}).get("units", "mm")).lower()
        s = scale if scale is not None else (0.001 if units == "mm" else 1.0)
        from mathutils import Matrix
        mw = Matrix.Diagonal((s, s, s, 1.0))
    obj = model_object.create_body_model(model, template_obj=template_obj, matrix_world=mw,
                                         weights=weights)
    measure.store_measurement_model(obj, model)
    obj.bodymodel.source_path = str(path)
    return obj


class BODYMODEL_OT_load_model(BodyModelOperator, ImportHelper, bpy.types.Operator):
    """Load a model (.npz) as BodyModel (rig and weights from the template when it is rigged)"""
    bl_idname = "bodymodel.load_model"
    bl_label = "Load Model"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".npz"
    filter_glob: StringProperty(default="*.npz", options={"HIDDEN"})

    def run(self, context):
        if not self.filepath:
            raise UserError("Choose a model file (.npz)")
        template = context.scene.bodymodel.template
        notes = []
        obj = load_model_file(context, bpy.path.abspath(self.filepath),
                              template_obj=template if model_object.is_rigged(template) else None, notes=notes)
        _select(context, obj)
        self.report({"WARNING"} if notes else {"INFO"},
                    f"Loaded {Path(self.filepath).name} as {obj.name}" + "".join(f"; {n}" for n in notes))
        return {"FINISHED"}


class BODYMODEL_OT_save_model(BodyModelOperator, ExportHelper, bpy.types.Operator):
    """Save BodyModel as the core's model file (.npz)"""
    bl_idname = "bodymodel.save_model"
    bl_label = "Save Model"

    filename_ext = ".npz"
    filter_glob: StringProperty(default="*.npz", options={"HIDDEN"})

    def invoke(self, context, event):
        if not self.filepath and not bpy.data.filepath:
            self.filepath = "body_model.npz"
        return ExportHelper.invoke(self, context, event)

    def run(self, context):
        from ..core.model_file import save_model
        if not self.filepath:
            raise UserError("Choose where to save the model (.npz)")
        obj = find_model(context)
        path = bpy.path.abspath(self.filepath)
        if not path.lower().endswith(".npz"):
            path += ".npz"
        model = model_object.model_from_object(obj)
        model.extras.update(measure.stored_extras(obj, model.landmark_names))
        save_model(path, model)
        self.report({"INFO"}, f"Saved {obj.name} to {path}")
        return {"FINISHED"}


class BODYMODEL_OT_random_body(BodyModelOperator, bpy.types.Operator):
    """Set every PC key to a random value (normal, scaled by Spread, clipped to +-3 sigma)"""
    bl_idname = "bodymodel.random_body"
    bl_label = "Random Body"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context):
        obj = find_model(context)
        sp = context.scene.bodymodel
        model_object.random_body(obj, sp.random_sigma, None if sp.random_seed == 0 else sp.random_seed)
        if sp.random_seed:
            sp.random_seed += 1
        return {"FINISHED"}


class BODYMODEL_OT_reset_body(BodyModelOperator, bpy.types.Operator):
    """Set every PC key to 0 (the mean body)"""
    bl_idname = "bodymodel.reset_body"
    bl_label = "Reset"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context):
        model_object.reset_body(find_model(context))
        return {"FINISHED"}


CLASSES = (BODYMODEL_OT_build_model, BODYMODEL_OT_load_model, BODYMODEL_OT_save_model,
           BODYMODEL_OT_random_body, BODYMODEL_OT_reset_body)
