"""Loads the compiled core `_bodymodel_native`.

Inside the installed add-on the module sits in the package (`bodymodel/_bodymodel_native*.so`);
in the source tree it is in `build/python/` (on sys.path through the launcher or CTest).
A module built for another Python, or a missing build, becomes one sentence, not a traceback.
"""
from __future__ import annotations

import sys


class NativeModuleMissing(ImportError):
    pass


def _load():
    errors = []
    try:
        from .. import _bodymodel_native as mod  # installed add-on (also as a 4.2+ extension)
        return mod
    except ImportError as exc:
        errors.append(str(exc))
    try:
        import _bodymodel_native as mod  # build tree layout
        return mod
    except ImportError as exc:
        errors.append(str(exc))
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    raise NativeModuleMissing(
        "The bodymodel native module could not be loaded for Python "
        f"{version}: it was not built or was built for another Python version "
        "(it needs CPython 3.11); run './bodymodel build' in the source tree. "
        f"Details: {'; '.join(errors)}")


lib = _load()
NativeError = getattr(lib, "NativeError", RuntimeError)
