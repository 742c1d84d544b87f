"""Register all scans onto the template: a modal job (blender/modal_job.py).

The registrations (TPS, rays, refinement) run in the job's worker process through the core's
runner; Blender data is read before the job starts and written only on the main thread, from a
0.1 s timer. ESC cancels and keeps what is finished. With bpy.app.background the job runs
synchronously in Blender's own process.
"""
from __future__ import annotations

import bpy
import numpy as np
from bpy.props import BoolProperty

from . import landmark_data, modal_job, prepared_template, scans
from .common import BodyModelOperator, UserError, sentence
from .modal_job import ModalJobOperator, ResultStore, WorkerJob

MIN_LANDMARKS = 8


def job_running() -> bool:
    """Whether a registration job is running (modal_job.running() says whether any job is)."""
    return modal_job.running(BODYMODEL_OT_register_scans.job_kind) is not None


def prepare(context, only_selected: bool):
    """Checks and arrays for the job (main thread): (template_obj, core_template, faces, jobs,
    options). In robust mode with Prepare Template on, core_template is the template prepared
    (blender/prepared_template.py: made once, kept as the object '<template>.prepared') and faces
    are its faces, the registered meshes' topology."""
    sp = context.scene.bodymodel
    template = sp.template
    if template is None:
        raise UserError("Choose a template first (a scan or a mesh with the same landmarks)")
    if template.type != "MESH":
        raise UserError(f"The template '{template.name}' is not a mesh")
    t_lms = landmark_data.get_landmarks(template)
    order = landmark_data.landmark_order(context.scene)
    t_lms = {n: t_lms[n] for n in order if n in t_lms} | {n: p for n, p in t_lms.items() if n not in order}
    if len(t_lms) < MIN_LANDMARKS:
        raise UserError(f"The template '{template.name}' has {len(t_lms)} landmarks; at least "
                        f"{MIN_LANDMARKS} are needed (place them or import a landmark file)")
    objs = scans.scan_objects(context.scene)
    if only_selected:
        objs = [o for o in objs if o.select_get()]
    if not objs:
        raise UserError("There are no scans to register; import scans into the 'Scans' collection")
    bad = []
    for o in objs:
        common = [n for n in t_lms if o.bodymodel.landmarks.get(n) is not None]
        if len(common) < MIN_LANDMARKS:
            bad.append(f"{o.name} ({len(common)})")
    if bad:
        raise UserError(f"These scans share fewer than {MIN_LANDMARKS} landmarks with the template: "
                        + ", ".join(bad) + "; place their landmarks first")
    from ..core import mesh_io, pipeline
    check_template_object(context, template)
    V, F = scans.object_mesh_arrays(template)
    try:   # the core's checks (core/validate.py): degenerate, point cloud, landmarks flat, swapped, off it
        facts = pipeline.check_template(mesh_io.Mesh(vertices=V, faces=F), t_lms,
                                        mesh_label=f"The template '{template.name}'")
    except ValueError as exc:
        raise UserError(sentence(exc)) from None
    core_template = pipeline.Template(mesh=mesh_io.Mesh(vertices=V, faces=F), landmarks=t_lms,
                                      source=template.name)
    try:   # the panel's Pose, Refine and Remove Floor are the robust mode's (greyed out in paper mode): dropped there
        options = pipeline.RegistrationOptions(kernel=sp.kernel, mode=sp.mode, smoothing=sp.smoothing,
                                               refine=sp.refine, prealign=sp.prealign,
                                               floor="remove" if sp.remove_floor else "keep").resolve(
            core_template, robust_steps_in_paper="drop")
    except ValueError as exc:
        raise UserError(sentence(exc)) from None
    if prepared_template.prepares(sp):   # as the command line's default: fit for a model (cached)
        core_template = prepared_template.registration_template(template, core_template, order, facts.height)
        F = core_template.mesh.faces
    prep = core_template.preparation
    if options.mode == "robust" and (prep is None or "not_prepared" in prep):   # the fit deforms the object's mesh
        try:   # welded, and wound outward for the registration (the results keep the object's own faces)
            pipeline.template_used_as_it_is(core_template, label=f"The template '{template.name}'")
        except ValueError as exc:
            raise UserError(sentence(exc)) from None
    jobs = []
    for o in objs:
        sv, sf = scans.object_mesh_arrays(o)
        jobs.append((o.name, mesh_io.Mesh(vertices=sv, faces=sf), landmark_data.get_landmarks(o)))
        _JOB_IDS[o.name] = _object_id(o)
    return template, core_template, F, jobs, options


def check_template_object(context, template) -> None:
    """Blender-side checks of the template object: its modifiers must not change its mesh (the
    registration uses the mesh without them), and it must have polygons (not only vertices)."""
    me = template.data
    if len(me.polygons) == 0:
        raise UserError(f"The template '{template.name}' has no faces ({len(me.vertices)} vertices): it is a "
                        "point cloud; mesh it first or choose another template")
    active = [m for m in template.modifiers if m.show_viewport and m.type != "ARMATURE"]
    if active:
        deps = context.evaluated_depsgraph_get()
        ev = template.evaluated_get(deps)
        n = len(ev.data.vertices) if ev.type == "MESH" else -1
        if n != len(me.vertices):
            names = ", ".join(f"{m.name} ({m.type.title()})" for m in active)
            raise UserError(f"The template '{template.name}' has modifiers that change its mesh ({names}); the "
                            "registration uses the mesh without them: apply them (Ctrl+A) or remove them")


# Scan name -> the tag its object got when the job was prepared, so a scan renamed while the job
# runs still gets its result (and a deleted one is reported as deleted). The tag is an ID property
# (it survives renaming and undo; Blender 3.4 has no session_uid in Python).
_JOB_IDS: dict = {}
_TAG = "bodymodel_job_tag"


def _object_id(obj):
    """The object's job tag, given once (a fresh one for an object copied with its properties)."""
    tag = obj.get(_TAG)
    if tag is None or sum(1 for o in bpy.data.objects if o.get(_TAG) == tag) > 1:
        import uuid
        tag = obj[_TAG] = uuid.uuid4().hex
    return tag


def _by_tag(tag):
    return next((o for o in bpy.data.objects if o.get(_TAG) == tag), None)


def find_scan(name: str):
    """The scan object a job was prepared for: by its tag (it may have been renamed since), else
    by name (an undo while the job runs can take the fresh tag away again); None when it was deleted."""
    tag = _JOB_IDS.get(name)
    obj = _by_tag(tag) if tag is not None else None
    return obj if obj is not None else bpy.data.objects.get(name)


def store_result(context, template, faces, scan_name, result):
    """The registered object of one core RegistrationResult (its QA from result.stats). template:
    the mesh object of the registration's topology (the template, or its prepared object)."""
    scan_obj = find_scan(scan_name)
    if scan_obj is None or scan_obj.bodymodel.role != "SCAN":  # deleted while the job ran
        return None
    return scans.create_registered(scan_obj, template, result.vertices, faces,
                                   result.correspondence.confidence, result.stats,
                                   context.scene.bodymodel.outlier_threshold)


class RegistrationJob(WorkerJob):
    """Registers (name, mesh, landmarks) jobs in the worker process (modal_job.WorkerJob); the main
    thread polls. work: the core function, work(core_template, options, name, mesh, landmarks) ->
    RegistrationResult, as "module:function" (tests give their own)."""

    def __init__(self, core_template, jobs, options, work=".core.pipeline:register_for_job"):
        super().__init__(jobs, work, common=(core_template, options), verb="registering")


class RunningJob(ResultStore):
    """The main thread's side of a RegistrationJob: stores each registered object (its template
    found again by its tag, should it have been renamed meanwhile); a scan whose registration
    failed is marked so in the scan list. core_template: the job's template when it was prepared
    (prepare()'s), whose prepared object the results take their topology from."""

    def __init__(self, job: RegistrationJob, template_name: str, faces, core_template=None):
        super().__init__(job, on_failure=_mark_failed)
        self.template_name = template_name
        t = bpy.data.objects.get(template_name)
        self._template_id = _object_id(t) if t is not None else None
        self.faces = faces
        self.core_template = core_template

    def store_one(self, context, name, result):
        template = _by_tag(self._template_id) if self._template_id is not None else None
        if template is None:  # an undo while the job runs may have taken the tag away: by name
            template = bpy.data.objects.get(self.template_name)
        if template is None:
            return (f"the template '{self.template_name}' was deleted while the job ran, so its "
                    "registration was not stored.")
        topology = prepared_template.topology_object(template, self.core_template)
        if store_result(context, topology, self.faces, name, result) is None:
            return "the scan was deleted while the job ran."
        return None


def _mark_failed(name: str) -> None:
    scan_obj = find_scan(name)
    if scan_obj is not None:
        scan_obj.bodymodel.status = "failed"


def summary(done: int, total: int, failed: list, cancelled: bool, flagged: list = ()) -> tuple[str, str]:
    """(report level, sentence) at the end of a job. flagged: [(scan, reason)] of the registrations
    kept but flagged (failed QA, outliers), which Build Model leaves out unless included."""
    word = "cancelled" if cancelled else "done"
    status = f"{word}: {done} of {total} registered" + (f", {len(failed)} failed" if failed else "")
    note = ""
    if flagged:
        note = (f"; {len(flagged)} flagged, which Build Model leaves out unless you tick 'Include anyway': "
                + "; ".join(f"{n}: {why}" for n, why in flagged[:6]) + ("; ..." if len(flagged) > 6 else ""))
    if done == 0 and not cancelled:
        return "ERROR", ("No scan was registered: " + "; ".join(failed)) if failed else \
            "No scan was registered."
    if failed:
        return "WARNING", status + ": " + "; ".join(failed) + note
    if flagged:
        return "WARNING", status + note
    return "INFO", status


class BODYMODEL_OT_register_scans(ModalJobOperator, BodyModelOperator, bpy.types.Operator):
    """Register every scan onto the template (TPS on the landmarks + normal-ray correspondence); ESC cancels"""
    bl_idname = "bodymodel.register_scans"
    bl_label = "Register Scans"
    bl_options = {"REGISTER"}
    needs_native = True
    job_kind = "register"

    only_selected: BoolProperty(name="Only selected", default=False)

    def run(self, context):
        if job_running():
            raise UserError("A registration job is already running; wait for it or press Esc")
        template, core_t, faces, jobs, options = prepare(context, self.only_selected)
        self._template_note = prepared_template.describe(core_t)
        return self.start_job(context, RunningJob(RegistrationJob(core_t, jobs, options), template.name, faces,
                                                  core_t))

    _template_note = ""

    def finish(self, context, done, total, failed, cancelled):
        sp = context.scene.bodymodel
        flagged = []
        if done:
            scans.update_outliers(sp.outlier_threshold)  # the population changed: judge it again
            flagged = [(o.bodymodel.scan.name if o.bodymodel.scan else o.name, scans.flagged_reason(o))
                       for o in scans.registered_objects() if o.bodymodel.outlier and not scans.include_flagged(o)]
        word = "cancelled" if cancelled else "done"
        sp.job_status = f"{word}: {done} of {total} registered" + (f", {len(failed)} failed" if failed else "") \
            + (f", {len(flagged)} flagged" if flagged else "")
        level, text = summary(done, total, failed, cancelled, flagged)
        if done and self._template_note:   # the template the results have the topology of
            sp.job_status += f" {self._template_note}"
            text += f" ({self._template_note})"
        self.report({level}, text)
        if level == "ERROR" or cancelled:
            return {"CANCELLED"}
        return {"FINISHED"}


class BODYMODEL_OT_prior_rounds(BodyModelOperator, bpy.types.Operator):
    """Re-register every registered scan with a model of the others as a prior (bootstrapping): fit the model's shape and posture, then a bounded non-rigid refinement; repeated for the given rounds"""
    bl_idname = "bodymodel.prior_rounds"
    bl_label = "Model-Prior Rounds"
    bl_options = {"REGISTER", "UNDO"}
    needs_native = True

    def run(self, context):
        if job_running():
            raise UserError("A registration job is running; wait for it or press Esc")
        sp = context.scene.bodymodel
        template = sp.template
        if template is None or template.type != "MESH":
            raise UserError("Choose the template the scans were registered to first")
        topology = prepared_template.model_template(sp)   # the registrations' (the prepared template's)
        t_lms = landmark_data.get_landmarks(topology)
        tv, tf = scans.object_mesh_arrays(topology)
        regs = [o for o in scans.registered_objects()
                if o.bodymodel.scan is not None and len(o.data.vertices) == len(tv)]
        if len(regs) < 3:
            raise UserError(f"Model-prior rounds need at least 3 scans registered to '{template.name}' "
                            f"({len(regs)} found); register the scans first")
        from ..core.prior_rounds import PriorOptions, RoundOutcome, prior_round_shapes
        from ..core.mesh_io import Mesh
        from ..core.pipeline import Template
        from . import meshdata
        core_template = Template(mesh=Mesh(vertices=tv, faces=tf), landmarks=t_lms, source=topology.name)
        meshes, lms = [], []
        for o in regs:
            sv, sf = scans.object_mesh_arrays(o.bodymodel.scan)
            meshes.append(Mesh(vertices=sv, faces=sf))
            lms.append(landmark_data.get_landmarks(o.bodymodel.scan))
        shapes = np.stack([meshdata.get_vertices(o.data) for o in regs])
        options = PriorOptions(components=min(sp.prior_components, len(regs) - 2), remove_floor=sp.remove_floor)
        wm = context.window_manager
        total = sp.prior_rounds * len(regs)
        wm.progress_begin(0, total)
        failed = set()
        try:
            for r in range(sp.prior_rounds):
                def progress(done, _n, _outcome, r=r):
                    wm.progress_update(r * len(regs) + done)
                    sp.job_status = f"model-prior round {r + 1}/{sp.prior_rounds}: {done}/{len(regs)}"
                results = prior_round_shapes(shapes, core_template, lms, lambda i: meshes[i], r + 2, options,
                                             labels=[o.bodymodel.scan.name for o in regs], progress=progress)
                for i, res in enumerate(results):
                    if isinstance(res, RoundOutcome) or res is None:
                        failed.add(f"{regs[i].bodymodel.scan.name}: {res.error if res else 'not run'}")
                    else:
                        shapes[i] = res[0]
        finally:
            wm.progress_end()
        for o, v in zip(regs, shapes):
            meshdata.set_vertices(o.data, v)
            o.data.update()
        sp.job_status = f"model-prior rounds done: {len(regs)} scans, {sp.prior_rounds} round(s)"
        if failed:
            self.report({"WARNING"}, sp.job_status + "; kept the previous registration of: " + "; ".join(sorted(failed)))
        else:
            self.report({"INFO"}, sp.job_status)
        return {"FINISHED"}


CLASSES = (BODYMODEL_OT_register_scans, BODYMODEL_OT_prior_rounds)
