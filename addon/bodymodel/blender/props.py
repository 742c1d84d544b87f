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
    scan: PointerProperty(name="Scan", type=bpy.types.Object,
                          description="For a registered mesh: the scan it came from")
    components: CollectionProperty(type=BODYMODEL_PG_component)
    total_variance: FloatProperty(name="Total variance")


def _poll_mesh(self, obj):
    return obj.type == "MESH"


class BODYMODEL_PG_scene(bpy.types.PropertyGroup):
    landmark_defs: CollectionProperty(type=BODYMODEL_PG_landmark_def)
    landmark_defs_index: IntProperty(name="Landmark", default=0)
    current_landmark: StringProperty(name="Current landmark",
                                     description="The landmark the placing tool places next")
    scans_index: IntProperty(default=0)
    template: PointerProperty(name="Template", type=bpy.types.Object, poll=_poll_mesh,
                              description="The mesh whose topology all scans are registered to")
    import_scale: FloatProperty(name="Scale", default=0.001, min=1e-6, soft_max=1.0, precision=4,
                                description="Object scale for imported scans (0.001: files in mm, scene in m)")
    kernel: EnumProperty(name="TPS kernel", default="r2logr2", items=[
        ("r2logr2", "r² log r² (paper)", "The paper's kernel"),
        ("r", "r (3D biharmonic)", "Bookstein's 3D kernel")])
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
                           "TPS (robust correspondence only; scans missing a limb landmark are not pre-aligned)"),
        ("none", "None", "The plain TPS, as in the paper")])
    refine: EnumProperty(name="Refinement", default="smooth", items=[
        ("smooth", "Smooth fit", "Deform the template onto the scan as smoothly as possible, matching in both "
                                 "directions so armpits and crotch fill (robust correspondence only; the default)"),
        ("nicp", "Non-rigid ICP", "Deform the template onto the scan with one affine map per vertex, from stiff "
                                  "to soft (robust correspondence only)"),
        ("none", "None", "Keep where the normal rays land on the scan, as in the paper: no deformation "
                         "afterwards")])
    n_components: IntProperty(name="Components", default=10, min=1, max=200)
    align: EnumProperty(name="Align", default="rigid", items=[
        ("none", "None", ""), ("rigid", "Rigid", "Procrustes (rotation + translation)"),
        ("similarity", "Similarity", "Procrustes with scale")])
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
           BODYMODEL_PG_object, BODYMODEL_PG_scene)


def register_properties():
    bpy.types.Object.bodymodel = PointerProperty(type=BODYMODEL_PG_object)
    bpy.types.Scene.bodymodel = PointerProperty(type=BODYMODEL_PG_scene)


def unregister_properties():
    del bpy.types.Scene.bodymodel
    del bpy.types.Object.bodymodel
