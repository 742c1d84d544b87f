"""Alias of bodymodel.core.placing (the bpy-free algorithm lives in the core; this name stays for
blender/model_object.py until it imports from ..core)."""
import sys

from ..core import placing as _impl

sys.modules[__name__] = _impl
