"""Operators: build the model from the registered meshes, load/save .npz, random body, reset."""
from __future__ import annotations

from pathlib import Path

import bpy
from bpy_extras.io_utils import ExportHelper, ImportHelper
import numpy as np
from bpy.props import BoolProperty, EnumProperty, StringProperty

from . import landmark_data, measure, model_object, scans
from .common import BodyModelOperator, UserError, find_model


def build_model_data(context, *, skip_outliers: bool = True):
    """PCA over the registered meshes -> BodyModelData (template topology)."""
    sp = context.scene.bodymodel
    template = sp.template
    if template is None or template.type != "MESH":
        raise UserError("Choose a template mesh first; the model is built in its topology")
    k = len(template.data.vertices)
    regs, left_out, other = [], [], []
    for o in scans.registered_objects():
        if len(o.data.vertices) != k:
            other.append(o)
        elif skip_outliers and o.bodymodel.outlier:
            left_out.append(f"{o.name} (outlier: {100 * o.bodymodel.qa_hit:.0f}% hit)")
        else:
            regs.append(o)
    if len(regs) < 2:
        why = []
        if other:
            why.append(f"{len(other)} registered to another template ({', '.join(o.name for o in other[:4])}"
                       f"{', ...' if len(other) > 4 else ''}: {len(other[0].data.vertices)} vertices, the template "
                       f"'{template.name}' has {k}), so register them again with this one")
        if left_out:
            why.append(f"{len(left_out)} left out as outliers ({', '.join(left_out[:4])})")
        raise UserError(f"Building a model needs at least 2 registered scans in the template's topology; "
                        f"there are {len(regs)}" + ("; " + "; ".join(why) if why else " (register the scans first)"))
    left_out += [f"{o.name} (another template's topology)" for o in other]
    from ..core.model_building import model_from_shapes
    shapes = np.stack([scans.object_mesh_arrays(o)[0] for o in regs])
    template_vertices, faces = scans.object_mesh_arrays(template)
    order = landmark_data.landmark_order(context.scene)
    t_lms = landmark_data.get_landmarks(template)
    names = [n for n in order if n in t_lms] + [n for n in t_lms if n not in order]
    model, _ = model_from_shapes(
        shapes, faces, components=sp.n_components, align=sp.align,
        template_vertices=template_vertices, template_landmarks={n: t_lms[n] for n in names},
        metadata={"scans": [o.name for o in regs], "template": template.name, "left_out": left_out,
                  "created_by": "bodymodel Blender add-on"})
    return model


class BODYMODEL_OT_build_model(BodyModelOperator, bpy.types.Operator):
    """PCA over the registered meshes: BodyModel with shape keys PC01..PCnn (+1 sigma each) on a rig"""
    bl_idname = "bodymodel.build_model"
    bl_label = "Build Model"
    bl_options = {"REGISTER", "UNDO"}
    needs_native = True

    skip_outliers: BoolProperty(name="Skip outliers", default=True)
    weights: EnumProperty(name="Weights", default="core", items=[
        ("core", "Body Model", "The add-on's own surface-aware bone weights"),
        ("auto", "Automatic", "Blender's bone heat (falls back when it fails)")])

    def run(self, context):
        model = build_model_data(context, skip_outliers=self.skip_outliers)
        template = context.scene.bodymodel.template
        obj = model_object.create_body_model(model, template_obj=template, weights=self.weights)
        measure.store_measurement_model(obj, model)
        _select(context, obj)
        left = model.metadata.get("left_out") or []
        self.report({"WARNING"} if left else {"INFO"}, f"BodyModel: {model.n_components} components from "
                    f"{model.metadata['n_scans']} scans, {100 * float(np.sum(model.explained_ratio)):.1f} % "
                    "of the variance" + (f"; left out: {', '.join(left)}" if left else ""))
        return {"FINISHED"}


def _select(context, obj):
    for o in context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj


def load_model_file(context, path, *, template_obj=None, weights="core", scale=None):
    from ..core.model_file import load_model
    model = load_model(path)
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
        obj = load_model_file(context, bpy.path.abspath(self.filepath),
                              template_obj=template if model_object.is_rigged(template) else None)
        _select(context, obj)
        self.report({"INFO"}, f"Loaded {Path(self.filepath).name} as {obj.name}")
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
