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
        missing = len(landmark_data.missing_landmarks(context.scene, item))
        row = layout.row()
        split = row.split(factor=SCAN_COLUMNS[0])
        split.label(text=item.name, icon="ERROR" if pg.outlier else "MESH_DATA")
        split = split.split(factor=SCAN_COLUMNS[1])
        split.label(text=landmark_cell(n_defs, missing, sum(1 for lm in pg.landmarks if lm.predicted)))
        split.label(text=status_cell(pg))


SCAN_COLUMNS = (0.36, 0.42)   # split factors: name | landmarks | registration (the header uses the same)


def landmark_cell(n_defs: int, missing: int, predicted: int = 0) -> str:
    """'all 25', or '24 of 25' when some of the set are not placed; ', 6 predicted' when some are
    predicted and not yet confirmed."""
    text = f"all {n_defs}" if not missing else f"{n_defs - missing} of {n_defs}"
    return text + (f", {predicted} predicted" if predicted else "")


def status_cell(pg) -> str:
    """'imported', or the registration's hit fraction ('93% hit'), 'outlier' when flagged, 'failed QA'
    (', included' when the artist took it into the model anyway)."""
    if getattr(pg, "qa_failed", False):
        return "failed QA" + (", included" if pg.include_in_model else "")
    if pg.status in {"registered", "outlier"}:
        return f"{100 * pg.qa_hit:.0f}% hit" + (", outlier" if pg.outlier else "")
    return pg.status


def draw_scan_list_header(layout):
    row = layout.row()
    split = row.split(factor=SCAN_COLUMNS[0])
    split.label(text="Scan")
    split = split.split(factor=SCAN_COLUMNS[1])
    split.label(text="Marks")
    split.label(text="Result")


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
        partner = mirror_cell(item.name, item.mirror) if item.mirror else ""
        cells = row.split(factor=0.6) if partner else row   # the name gets the room
        if lm is not None and lm.predicted:
            cells.label(text=f"{item.name} ({lm.confidence:.0%})", icon="QUESTION")
        else:
            cells.label(text=item.name, icon="CHECKMARK" if placed else "BLANK1")
        if partner:
            cells.label(text=partner, icon="MOD_MIRROR")


def mirror_cell(name: str, mirror: str) -> str:
    """The mirror partner as the list shows it (beside a mirror icon): nothing for the usual _l/_r
    pair, whose names already say it (so the names get the sidebar's width); the partner's name
    otherwise."""
    for own, other in (("_l", "_r"), ("_r", "_l")):
        if name.endswith(own) and mirror == name[: -len(own)] + other:
            return ""
    return mirror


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
        op = row.operator("bodymodel.import_scans", text="Files", icon="IMPORT")
        op.folder = False
        op = row.operator("bodymodel.import_scans", text="Folder", icon="FILE_FOLDER")
        op.folder = True
        layout.prop(sp, "import_scale")
        draw_scan_list_header(layout)
        layout.template_list("BODYMODEL_UL_scans", "", bpy.data, "objects", sp, "scans_index", rows=4)
        objs = bpy.data.objects
        item = objs[sp.scans_index] if 0 <= sp.scans_index < len(objs) else None
        if item is not None and item.bodymodel.role == "SCAN" and (item.bodymodel.outlier or item.bodymodel.qa_failed):
            box = layout.box()   # why the selected scan is flagged, and the artist's say
            box.alert = not item.bodymodel.include_in_model
            reason = item.bodymodel.qa_reason or "an outlier of its population"
            for i in range(0, len(reason), 60):
                box.label(text=reason[i:i + 60], icon="ERROR" if i == 0 else "BLANK1")
            box.prop(item.bodymodel, "include_in_model")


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
        row.operator("bodymodel.predict_landmarks", text="Predict", icon="SHADERFX")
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
        row.operator("bodymodel.landmark_mirror", text="Mirror", icon="MOD_MIRROR")
        row.operator("bodymodel.landmark_delete", text="Delete", icon="X")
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
        row.operator("bodymodel.set_template", text="Use Active", icon="RESTRICT_SELECT_OFF")
        # short labels: they read whole at Blender's default sidebar width (the tooltips say more)
        layout.prop(sp, "kernel", text="Kernel")
        layout.prop(sp, "mode", text="Rays")
        layout.prop(sp, "smoothing", text="Smoothing")
        col = layout.column()
        col.enabled = sp.mode == "robust"
        col.prop(sp, "prealign", text="Pose")
        col.prop(sp, "refine", text="Refine")
        col.prop(sp, "remove_floor")
        col.prop(sp, "prepare_template")
        prepared = sp.template.bodymodel.prepared if sp.template is not None and col.enabled else None
        if prepared is not None and sp.prepare_template:
            col.label(text=f"{prepared.name}: {len(prepared.data.vertices):,} vertices", icon="MESH_DATA")
        layout.prop(sp, "outlier_threshold", text="Outlier < hit")
        layout.operator("bodymodel.register_scans", icon="PLAY")
        row = layout.row(align=True)
        row.prop(sp, "prior_rounds")
        row.operator("bodymodel.prior_rounds", text="Prior", icon="FILE_REFRESH")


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
        row.operator("bodymodel.random_body", text="Random", icon="MOD_NOISE")
        row.operator("bodymodel.reset_body", text="Reset", icon="LOOP_BACK")
        col = layout.column(align=True)
        col.prop(sp, "random_sigma", text="Spread")
        col.prop(sp, "random_seed", text="Seed")
        if model.bodymodel.total_variance > 0:
            layout.label(text=f"{len(model.bodymodel.components)} PCs: "
                         f"{100 * sum(c.explained for c in model.bodymodel.components):.1f}% of the variance")
        keys = model.data.shape_keys.key_blocks
        from . import measure
        top = measure.component_labels(model)
        wide = context.region is not None and context.region.width > 330 * context.preferences.system.ui_scale
        col = layout.column(align=True)
        for comp in model.bodymodel.components:
            kb = keys.get(comp.name)
            if kb is None:
                continue
            split = col.split(factor=0.64, align=True)
            split.prop(kb, "value", text=comp.name, slider=True)
            what = top.get(comp.name, "")
            if not wide:           # the default width: the measurement's name, its r where there is room
                what = what.rsplit(" ", 1)[0]
            split.label(text=f"{100 * comp.explained:.0f}% {what}".rstrip())
        draw_measurements(layout, context, model)


_LENGTH_UNITS = {"KILOMETERS": (1e-3, "km"), "METERS": (1.0, "m"), "CENTIMETERS": (100.0, "cm"),
                 "MILLIMETERS": (1000.0, "mm"), "MICROMETERS": (1e6, "µm")}


def _format_value(context, name, value_mm_or_kg, obj):
    """A measurement as the fields show it: the scene's length unit (or Blender's adaptive choice)."""
    from ..core.measurements import unit_of
    from . import measure
    if unit_of(name) == "kg":
        return f"{value_mm_or_kg:.1f} kg"
    us = context.scene.unit_settings
    v = measure.to_display(obj, name, value_mm_or_kg) * (us.scale_length or 1.0)
    if us.system == "METRIC" and us.length_unit in _LENGTH_UNITS:
        f, abbr = _LENGTH_UNITS[us.length_unit]
        return f"{v * f:.4g} {abbr}"
    try:
        return bpy.utils.units.to_string(us.system, "LENGTH", v, precision=3,
                                         split_unit=False, compatible_unit=False)
    except Exception:   # a unit system the call does not take: model units
        return f"{value_mm_or_kg:.0f} mm"


def draw_measurements(layout, context, model):
    """Measurement fields (set one: the body follows, the held ones kept) and what the current body measures."""
    from ..core.measurements import LABELS, unit_of
    from . import measure
    if not measure.has_measurements(model):
        note = model.get(measure.NOTE, "")
        if note:
            layout.label(text="No measurements: " + note[:60], icon="INFO")
        return
    box = layout.box()
    box.label(text="Measurements", icon="DRIVER_DISTANCE")
    try:
        now = measure.current_measurements(model)
    except ValueError as exc:
        box.label(text=str(exc)[:60], icon="ERROR")
        return
    col = box.column(align=True)
    for item in model.bodymodel.measurements:
        row = col.row(align=True)
        row.prop(item, "locked", text="", icon="LOCKED" if item.locked else "UNLOCKED", emboss=False)
        kg = unit_of(item.name) == "kg"
        row.prop(item, "mass" if kg else "length", text=LABELS.get(item.name, item.name))
        shown = item.mass if kg else measure.from_display(model, item.name, item.length)
        v = now.get(item.name)
        if v is not None and shown > 0 and abs(v / shown - 1) > 0.005:   # the keys moved since: say what it is now
            sub = col.row()
            sub.alignment = "RIGHT"
            sub.label(text="now " + _format_value(context, item.name, v, model))
    note = model.get(measure.NOTE, "")
    if note:
        box.label(text=note[:70], icon="ERROR")


CLASSES = (BODYMODEL_UL_scans, BODYMODEL_UL_landmark_defs, BODYMODEL_PT_main, BODYMODEL_PT_scans,
           BODYMODEL_PT_landmarks, BODYMODEL_PT_register, BODYMODEL_PT_model)
