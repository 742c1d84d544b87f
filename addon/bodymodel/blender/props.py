"""PropertyGroups: what the add-on stores in the .blend (survives save and reload)."""
from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty,
                       FloatVectorProperty, IntProperty, PointerProperty, StringProperty)

ROLES = [
    ("NONE", "None", ""),
    ("SCAN", "Scan", "An imported scan"),
    ("REGISTERED", "Registered", "A scan re-expressed in the template's topology"),
    ("MODEL", "Model", "The statistical body model"),
    ("LANDMARK", "Landmark", "A landmark marker (display only)"),
    ("RIG", "Rig", "The body model's armature"),
    ("PREPARED", "Prepared template", "The template made fit for a model (holes closed, even density): "
                                      "the topology the robust registration gives the registered meshes"),
]


class BODYMODEL_PG_landmark_def(bpy.types.PropertyGroup):
    """One entry of the landmark set (name is the PropertyGroup's own `name`)."""
    description: StringProperty(name="Description")
    mirror: StringProperty(name="Mirror", description="The left/right partner landmark, if any")


class BODYMODEL_PG_landmark(bpy.types.PropertyGroup):
    """One placed landmark (name = landmark name), in the object's local coordinates."""
    co: FloatVectorProperty(name="Position", size=3, subtype="XYZ")
    predicted: BoolProperty(name="Predicted", default=False,
                            description="Placed by Predict Landmarks and not yet confirmed (moving or "
                                        "confirming it makes it a placed landmark)")
    confidence: FloatProperty(name="Confidence", default=1.0, min=0.0, max=1.0, subtype="FACTOR",
                              description="For a predicted landmark: how sure the prediction is")


class BODYMODEL_PG_component(bpy.types.PropertyGroup):
    """One principal component of BodyModel (name = shape key name)."""
    sigma: FloatProperty(name="Sigma", description="Standard deviation of the component")
    variance: FloatProperty(name="Variance")
    explained: FloatProperty(name="Explained", description="Fraction of the total variance",
                             subtype="FACTOR", min=0.0, max=1.0)


def _measurement_changed(self, context):
    from . import measure
    measure.on_value_changed(self, context)


class BODYMODEL_PG_measurement(bpy.types.PropertyGroup):
    """One body measurement of BodyModel (name = core/measurements.py name); setting it fits the PC keys."""
    length: FloatProperty(name="Value", subtype="DISTANCE", unit="LENGTH", min=0.0, precision=3,
                          update=_measurement_changed,
                          description="Set it to fit the body to it (the locked measurements held, the others "
                                      "following the population); shows the value measured on the current body")
    mass: FloatProperty(name="Value", unit="MASS", min=0.0, precision=1, update=_measurement_changed,
                        description="Weight (volume x density); set it to fit the body to it")
    locked: BoolProperty(name="Hold", default=False,
                         description="Hold this measurement while another one is set")


class BODYMODEL_PG_object(bpy.types.PropertyGroup):
    role: EnumProperty(name="Role", items=ROLES, default="NONE")
    source_path: StringProperty(name="Source", subtype="FILE_PATH")
    landmarks: CollectionProperty(type=BODYMODEL_PG_landmark)
    landmark_name: StringProperty(name="Landmark", description="For a landmark marker: its name")
    status: StringProperty(name="Status", default="imported")
    qa_hit: FloatProperty(name="Hit fraction", subtype="FACTOR", min=0.0, max=1.0)
    qa_confidence: FloatProperty(name="Mean confidence", subtype="FACTOR", min=0.0, max=1.0)
    qa_distance: FloatProperty(name="Median distance")
    outlier: BoolProperty(name="Outlier")
    qa_failed: BoolProperty(name="Failed QA", description="The registration's own figures say it is garbage "
                                                          "(bodymodel.core.registration_qa: registration_verdict)")
    qa_reason: StringProperty(name="QA", description="Why the scan is flagged (failed QA or outlier)")
    include_in_model: BoolProperty(name="Include anyway", default=False,
                                   description="Build Model takes this flagged scan in all the same")
    template_key: StringProperty(name="Template", description="For a registered mesh: the template (name and "
                                                              "topology) it was registered to")
    scan: PointerProperty(name="Scan", type=bpy.types.Object,
                          description="For a registered mesh: the scan it came from")
    prepared: PointerProperty(name="Prepared template", type=bpy.types.Object,
                              description="For a template: the mesh the robust registration made of it (holes "
                                          "closed, even density), whose topology the registered meshes have")
    prepared_key: StringProperty(name="Prepared from", options={"HIDDEN"},
                                 description="The hash of the template mesh and landmarks this mesh was prepared "
                                             "from (on a template that needed no preparation: its own)")
    components: CollectionProperty(type=BODYMODEL_PG_component)
    measurements: CollectionProperty(type=BODYMODEL_PG_measurement)
    total_variance: FloatProperty(name="Total variance")


def _scan_row_clicked(self, context):
    from . import scans
    scans.on_scan_row_clicked(self, context)


def _poll_mesh(self, obj):
    return obj.type == "MESH"


class BODYMODEL_PG_scene(bpy.types.PropertyGroup):
    landmark_defs: CollectionProperty(type=BODYMODEL_PG_landmark_def)
    landmark_defs_index: IntProperty(name="Landmark", default=0)
    current_landmark: StringProperty(name="Current landmark",
                                     description="The landmark the placing tool places next")
    scans_index: IntProperty(name="Scan", default=0, update=_scan_row_clicked,
                             description="Click a scan to select it (and make it the active object)")
    scans_active: StringProperty(name="Scan shown", options={"HIDDEN"},
                                 description="The scan the list's highlighted row stands for (kept when "
                                             "objects are added)")
    template: PointerProperty(name="Template", type=bpy.types.Object, poll=_poll_mesh,
                              description="The mesh all scans are registered to (in robust mode with Prepare "
                                          "Template on, in the topology of its prepared mesh)")
    import_scale: FloatProperty(name="Scale", default=0.001, min=1e-6, soft_max=1.0, precision=4,
                                description="Object scale for imported scans (0.001: files in mm, scene in m)")
    kernel: EnumProperty(name="TPS kernel", default="r2logr2", items=[
        ("r2logr2", "r² log r² (paper)", "Thin-plate spline of the classic 2D form: bends the template "
                                         "smoothly between the landmarks (the method's default)"),
        ("r", "r (3D biharmonic)", "The 3D thin-plate spline: a little stiffer far from the landmarks")])
    mode: EnumProperty(name="Correspondence", default="robust", items=[
        ("robust", "Robust", "Bounded, normal-checked rays, closest-point fallback, filling"),
        ("paper", "Paper", "Plain normal rays as in the paper")])
    smoothing: FloatProperty(name="TPS smoothing", default=0.0, min=0.0)
    prior_rounds: IntProperty(name="Rounds", default=2, min=1, max=5,
                              description="Model-prior rounds: each re-registers every scan with a model of the "
                                          "others as a prior (about 0.8 s per scan and round)")
    prior_components: IntProperty(name="Prior components", default=10, min=1, max=50,
                                  description="Components of the model used as the prior")
    prealign: EnumProperty(name="Pre-align", default="limbs", items=[
        ("limbs", "Limbs", "Pose the template like each scan, limb by limb, from the landmarks, before the "
                           "TPS: the posture part of each limb's swing, the few degrees that shape gives left "
                           "to the TPS (robust correspondence only; scans missing a limb landmark are not "
                           "pre-aligned)"),
        ("none", "None", "The plain TPS, as in the paper")])
    remove_floor: BoolProperty(
        name="Remove Floor", default=True,
        description="Robust correspondence only: take a flat surface the person stands on or leans against "
                    "(a floor, a platform, a wall: large, reaching far beyond the body and touching it) out of "
                    "each scan before the matching, which would otherwise pull the feet onto it. Scans "
                    "without one are registered as they are")
    refine: EnumProperty(name="Refinement", default="smooth", items=[
        ("smooth", "Smooth fit", "Deform the template onto the scan as smoothly as possible, matching in both "
                                 "directions so armpits and crotch fill (robust correspondence only; the default)"),
        ("nicp", "Non-rigid ICP", "Deform the template onto the scan with one affine map per vertex, from stiff "
                                  "to soft (robust correspondence only)"),
        ("none", "None", "Keep each template point where the line along its normal meets the scan; "
                         "no smoothing afterwards")])
    prepare_template: BoolProperty(
        name="Prepare Template", default=True,
        description="Robust correspondence only: register on the template prepared as the command line does by "
                    "default (its largest piece, every hole closed, about 12,500 evenly spread vertices, the "
                    "landmarks kept), made once as the hidden object '<template>.prepared'; the registered meshes "
                    "and the model get its topology. A rigged template is registered as it is, so its rig and "
                    "weights carry over to the model. Off: register on the template as it is, keeping its own "
                    "topology, but its holes and spikes reach every "
                    "registered mesh and the model, and a dense scan as template registers several times slower")
    n_components: IntProperty(name="Components", default=10, min=1, max=200)
    align: EnumProperty(name="Align", default="rigid", items=[
        ("none", "None", "Use the registered meshes where they stand"),
        ("rigid", "Rigid", "Move and turn every registered mesh onto the others before the model is built "
                           "(size kept, so the model has stature)"),
        ("similarity", "Similarity", "Also scale every mesh to the same size (the model then has no stature)")])
    random_sigma: FloatProperty(name="Spread", default=1.0, min=0.0, max=3.0,
                                description="Standard deviations of the random body's coefficients")
    random_seed: IntProperty(name="Seed", default=0, min=0)
    job_progress: FloatProperty(name="Progress", subtype="FACTOR", min=0.0, max=1.0)
    job_status: StringProperty(name="Status")
    predict_model: StringProperty(name="Model", subtype="FILE_PATH",
                                  description="Model file (.npz) that predicts the landmarks; empty: the "
                                              "default model of the bundled mannequins")
    outlier_threshold: FloatProperty(name="Outlier below hit fraction", default=0.8,
                                     min=0.0, max=1.0, subtype="FACTOR")


CLASSES = (BODYMODEL_PG_landmark_def, BODYMODEL_PG_landmark, BODYMODEL_PG_component,
           BODYMODEL_PG_measurement, BODYMODEL_PG_object, BODYMODEL_PG_scene)


def register_properties():
    bpy.types.Object.bodymodel = PointerProperty(type=BODYMODEL_PG_object)
    bpy.types.Scene.bodymodel = PointerProperty(type=BODYMODEL_PG_scene)


def unregister_properties():
    del bpy.types.Scene.bodymodel
    del bpy.types.Object.bodymodel
