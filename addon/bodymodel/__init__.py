"""bodymodel: a person-adaptive statistical body model from 3D scans.

Importable without Blender: `bodymodel.core` is bpy-free. The Blender add-on layer
(`bodymodel.blender`) is imported lazily by register().
"""
bl_info = {
    "name": "Body Model",
    "author": "bodymodel developers",
    "version": (0, 1, 0),
    "blender": (3, 4, 0),
    "location": "View3D > Sidebar > Body Model",
    "description": "Person-adaptive statistical body model from 3D scans, as shape keys on a rigged mesh",
    "category": "Mesh",
}

__version__ = "0.1.0"


def register():
    from .blender import register as _register
    _register()


def unregister():
    from .blender import unregister as _unregister
    _unregister()
