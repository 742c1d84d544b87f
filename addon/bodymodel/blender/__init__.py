"""The Blender layer of bodymodel: a thin adapter between Blender data and bodymodel.core.

Modules that import bpy: compat (the one place branching on the Blender version), props, meshdata,
landmark_data, scans, model_object, common, ops_*, ui. The bpy-free algorithms they use (landmark
placing, rig layout, skinning, joints) live in bodymodel.core. bpy is imported only by
register()/unregister().
"""
from __future__ import annotations

_registered: list = []


def _classes():
    from . import ops_landmarks, ops_model, ops_register, ops_scans, props, ui
    return (props.CLASSES + ops_scans.CLASSES + ops_landmarks.CLASSES + ops_register.CLASSES
            + ops_model.CLASSES + ui.CLASSES)


def register():
    import bpy
    from . import props
    for cls in _classes():
        bpy.utils.register_class(cls)
        _registered.append(cls)
    props.register_properties()
    from . import modal_job, ops_landmarks
    ops_landmarks.register_handlers()
    modal_job.register_handlers()
    from . import live_joints
    live_joints.register_handlers()


def unregister():
    import bpy
    from . import live_joints, modal_job, ops_landmarks, props
    live_joints.unregister_handlers()
    ops_landmarks.unregister_handlers()
    modal_job.unregister_handlers()
    props.unregister_properties()
    while _registered:
        bpy.utils.unregister_class(_registered.pop())
