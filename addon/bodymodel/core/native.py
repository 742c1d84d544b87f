"""Loads the compiled core `_bodymodel_native`.

Where it is, by how the add-on was installed:
- a Blender 4.2+ extension: the wheel of this Python's ABI (bodymodel_native-*-cp311/cp313-*.whl)
  is installed by Blender into the extension's site-packages: a top-level `_bodymodel_native`;
- a legacy add-on zip: inside the package (`bodymodel/_bodymodel_native.cpython-3XY-*.so`, one per
  ABI, with its libraries in `bodymodel/bodymodel_native.libs/`);
- the source tree: `build/python/` (CPython 3.11) or `build/python-cp313/`, on sys.path through the
  launcher or CTest.
A module built for another Python, missing libraries, a missing build, or a module whose pybind11
cannot talk to this NumPy become one sentence, not a traceback (or a crash).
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


def _version(text: str) -> tuple[int, ...]:
    parts = []
    for p in str(text).split(".")[:2]:
        digits = "".join(c for c in p if c.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


def numpy_problem(pybind11_version: str | None, numpy_version: str) -> str | None:
    """Why a module compiled with pybind11 `pybind11_version` cannot run with NumPy `numpy_version`
    (None: it can). pybind11 before 2.12 calls NumPy 1's C API table; NumPy 2 changed it, and such a
    module crashes the interpreter the first time it converts an array (seen: fit_surface). A module
    that does not say its pybind11 (built before it reported one) is not refused."""
    if pybind11_version is None:
        return None
    if _version(numpy_version)[0] >= 2 and _version(pybind11_version) < (2, 12):
        return (f"The bodymodel native module was compiled with pybind11 {pybind11_version}, which cannot "
                f"work with NumPy {numpy_version} (it needs NumPy 1.x, or a module built with pybind11 "
                "2.12 or later): install 'numpy<2' in this Python, or rebuild with './bodymodel build', "
                "which takes pybind11 from PyPI when it can.")
    return None


def _checked(mod):
    import numpy
    problem = numpy_problem(getattr(mod, "pybind11_version", None), numpy.__version__)
    if problem:
        raise NativeModuleMissing(problem)
    return mod


lib = _checked(_load())
NativeError = getattr(lib, "NativeError", RuntimeError)
