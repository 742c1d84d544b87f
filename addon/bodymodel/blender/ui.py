"""Panels in the 3D Viewport sidebar, tab "Body Model", and the lists they show."""
from __future__ import annotations

import bpy

from . import compat, landmark_data
from .common import native_problem

CATEGORY = "Body Model"


class BODYMODEL_UL_scans(bpy.types.UIList):
    """Scans: landmark count, missing landmarks, status and QA figures."""

    def filter_items(self, context, data, propname):
        items = getattr(data, propname)
        flags = [self.bitflag_filter_item if (o.type == "MESH" and o.bodymodel.role == "SCAN") else 0
                 for o in items]
        return flags, []

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        pg = item.bodymodel
        n_defs = len(context.scene.bodymodel.landmark_defs) or 25
        have = len(pg.landmarks)
        missing = len(landmark_data.missing_landmarks(context.scene, item))
        split = layout.split(factor=0.4)
        split.label(text=item.name, icon="ERROR" if pg.outlier else "MESH_DATA")
        split = split.split(factor=0.45)
        n_predicted = sum(1 for lm in pg.landmarks if lm.predicted)
        split.label(text=f"{have}/{n_defs}" + (f" -{missing}" if missing else "")
                    + (f" ({n_predicted} predicted)" if n_predicted else ""))
        status = pg.status
        if pg.status in {"registered", "outlier"}:
            status = f"{100 * pg.qa_hit:.0f}% hit" + (" !" if pg.outlier else "")
        split.label(text=status)


class BODYMODEL_UL_landmark_defs(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        obj = context.active_object
        placed = obj is not None and obj.type == "MESH" and obj.bodymodel.landmarks.get(item.name) is not None
        current = context.scene.bodymodel.current_landmark == item.name
        row = layout.row(align=True)
        op = row.operator("bodymodel.landmark_set_current", text="", emboss=False,
                          icon="RADIOBUT_ON" if current else "RADIOBUT_OFF")
        op.landmark = item.name
        lm = obj.bodymodel.landmarks.get(item.name) if placed else None
        if lm is not None and lm.predicted:
            row.label(text=f"{item.name} ({lm.confidence:.0%})", icon="QUESTION")
        else:
            row.label(text=item.name, icon="CHECKMARK" if placed else "BLANK1")
        if item.mirror:
            row.label(text=f"<-> {item.mirror}")


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY


class BODYMODEL_PT_main(_Panel, bpy.types.Panel):
    bl_label = "Body Model"

    def draw(self, context):
        layout = self.layout
        problem = native_problem()
        if problem:
            box = layout.box()
            box.alert = True
            for i in range(0, len(problem), 60):
                box.label(text=problem[i:i + 60], icon="ERROR" if i == 0 else "BLANK1")
        sp = context.scene.bodymodel
        from .ops_register import job_running
        if job_running() or sp.job_status:
            compat.draw_progress(layout, sp.job_progress, sp.job_status or "", sp, "job_progress")


class BODYMODEL_PT_scans(_Panel, bpy.types.Panel):
    bl_label = "Scans"
    bl_parent_id = "BODYMODEL_PT_main"

    def draw(self, context):
        layout = self.layout
        sp = context.scene.bodymodel
        row = layout.row(align=True)
        op = row.operator("bodymodel.import_scans", text="Import Files", icon="IMPORT")
        op = row.operator("bodymodel.import_scans", text="Import Folder", icon="FILE_FOLDER")
        op.folder = True
        layout.prop(sp, "import_scale")
        layout.template_list("BODYMODEL_UL_scans", "", bpy.data, "objects", sp, "scans_index", rows=4)


class BODYMODEL_PT_landmarks(_Panel, bpy.types.Panel):
    bl_label = "Landmarks"
    bl_parent_id = "BODYMODEL_PT_main"

    def draw(self, context):
        layout = self.layout
        sp = context.scene.bodymodel
        if not len(sp.landmark_defs):
            layout.operator("bodymodel.landmark_defs_reset", text="Load the 25 Default Landmarks")
            return
        row = layout.row()
        row.template_list("BODYMODEL_UL_landmark_defs", "", sp, "landmark_defs", sp,
                          "landmark_defs_index", rows=6)
        col = row.column(align=True)
        col.operator("bodymodel.landmark_def_add", text="", icon="ADD")
        col.operator("bodymodel.landmark_def_remove", text="", icon="REMOVE")
        col.operator("bodymodel.landmark_def_rename", text="", icon="GREASEPENCIL")
        col.operator("bodymodel.landmark_defs_reset", text="", icon="FILE_REFRESH")
        row = layout.row(align=True)
        row.operator("bodymodel.predict_landmarks", icon="SHADERFX")
        row.prop(sp, "predict_model", text="")
        obj = context.active_object
        current = obj.bodymodel.landmarks.get(sp.current_landmark) if obj is not None and obj.type == "MESH" else None
        if current is not None and current.predicted:
            row = layout.row(align=True)
            row.label(text=f"Current: {sp.current_landmark} (predicted, {current.confidence:.0%})")
            row.operator("bodymodel.landmark_confirm", text="Confirm", icon="CHECKMARK")
        else:
            layout.label(text=f"Current: {sp.current_landmark or '-'}")
        layout.operator("bodymodel.landmark_tool", icon="RESTRICT_SELECT_OFF")
        row = layout.row(align=True)
        row.operator("bodymodel.landmark_mirror", icon="MOD_MIRROR")
        row.operator("bodymodel.landmark_delete", icon="X")
        row = layout.row(align=True)
        row.operator("bodymodel.landmarks_import", text="Import", icon="IMPORT")
        row.operator("bodymodel.landmarks_export", text="Export", icon="EXPORT")


class BODYMODEL_PT_register(_Panel, bpy.types.Panel):
    bl_label = "Template and Registration"
    bl_parent_id = "BODYMODEL_PT_main"

    def draw(self, context):
        layout = self.layout
        sp = context.scene.bodymodel
        row = layout.row(align=True)
        row.prop(sp, "template", text="")
        row.operator("bodymodel.set_template", text="", icon="EYEDROPPER")
        layout.prop(sp, "kernel")
        layout.prop(sp, "mode")
        layout.prop(sp, "smoothing")
        col = layout.column()
        col.enabled = sp.mode == "robust"
        col.prop(sp, "prealign")
        col.prop(sp, "refine")
        layout.prop(sp, "outlier_threshold")
        layout.operator("bodymodel.register_scans", icon="PLAY")
        row = layout.row(align=True)
        row.prop(sp, "prior_rounds")
        row.operator("bodymodel.prior_rounds", text="Model-Prior Rounds", icon="FILE_REFRESH")


class BODYMODEL_PT_model(_Panel, bpy.types.Panel):
    bl_label = "Model"
    bl_parent_id = "BODYMODEL_PT_main"

    def draw(self, context):
        layout = self.layout
        sp = context.scene.bodymodel
        row = layout.row(align=True)
        row.prop(sp, "n_components")
        row.prop(sp, "align", text="")
        layout.operator("bodymodel.build_model", icon="MOD_MESHDEFORM")
        row = layout.row(align=True)
        row.operator("bodymodel.load_model", icon="FILE_FOLDER")
        row.operator("bodymodel.save_model", icon="FILE_TICK")
        model = bpy.data.objects.get("BodyModel")
        obj = context.active_object
        if obj is not None and obj.type == "MESH" and obj.bodymodel.role == "MODEL":
            model = obj
        if model is None or model.data.shape_keys is None:
            return
        row = layout.row(align=True)
        row.operator("bodymodel.random_body", icon="MOD_NOISE")
        row.operator("bodymodel.reset_body", icon="LOOP_BACK")
        row = layout.row(align=True)
        row.prop(sp, "random_sigma", text="Spread")
        row.prop(sp, "random_seed", text="Seed")
        if model.bodymodel.total_variance > 0:
            layout.label(text=f"{len(model.bodymodel.components)} components, "
                         f"{100 * sum(c.explained for c in model.bodymodel.components):.1f}% of the variance")
        keys = model.data.shape_keys.key_blocks
        col = layout.column(align=True)
        for comp in model.bodymodel.components:
            kb = keys.get(comp.name)
            if kb is None:
                continue
            split = col.split(factor=0.74, align=True)
            split.prop(kb, "value", text=comp.name, slider=True)
            split.label(text=f"{100 * comp.explained:.1f}%")


CLASSES = (BODYMODEL_UL_scans, BODYMODEL_UL_landmark_defs, BODYMODEL_PT_main, BODYMODEL_PT_scans,
           BODYMODEL_PT_landmarks, BODYMODEL_PT_register, BODYMODEL_PT_model)
