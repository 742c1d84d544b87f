"""Loads the compiled core `_bodymodel_native`.

Where it is, by how the add-on was installed:
- a Blender 4.2+ extension: the wheel of this Python's ABI (bodymodel_native-*-cp311/cp313-*.whl)
  is installed by Blender into the extension's site-packages: a top-level `_bodymodel_native`;
- a legacy add-on zip: inside the package (`bodymodel/_bodymodel_native.cpython-3XY-*.so`, one per
  ABI, with its libraries in `bodymodel/bodymodel_native.libs/`);
- the source tree: `build/python/` (CPython 3.11) or `build/python-cp313/`, on sys.path through the
  launcher or CTest.
A module built for another Python, missing libraries or a missing build become one sentence, not a
traceback.
"""
from __future__ import annotations

import sys

# The CPython versions the release builds the module for (Blender 4.2-5.0 embed 3.11, 5.1+ 3.13).
SUPPORTED_PYTHONS = ("3.11", "3.13")


class NativeModuleMissing(ImportError):
    pass


def _load():
    errors = []
    try:
        from .. import _bodymodel_native as mod  # legacy add-on zip: inside the package
        return mod
    except ImportError as exc:
        errors.append(str(exc))
    try:
        import _bodymodel_native as mod  # extension wheel (site-packages) or the build tree
        return mod
    except ImportError as exc:
        errors.append(str(exc))
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    if version in SUPPORTED_PYTHONS:
        hint = ("this Python is supported, so the add-on was installed without its module for it or "
                "a library it needs is missing")
    else:
        hint = f"the module is built for CPython {' and '.join(SUPPORTED_PYTHONS)} only"
    raise NativeModuleMissing(
        f"The bodymodel native module could not be loaded for Python {version} ({hint}); "
        "install the add-on from a release zip, or run './bodymodel build' in the source tree. "
        f"Details: {'; '.join(errors)}")


lib = _load()
NativeError = getattr(lib, "NativeError", RuntimeError)
