"""Fixtures for the tests that run inside Blender (Debian's 3.4 binary, or PyPI's bpy 4.5).

The add-on is installed and enabled from the built zip (BODYMODEL_ADDON_ZIP, default
build/bodymodel-addon.zip) into BLENDER_USER_SCRIPTS (a temporary folder when unset), never
imported from the source tree. With BODYMODEL_EXTENSION_ZIP (Blender 4.2+; run_tests.sh bpy/bpy5)
it is installed from the extension zip instead, as users of 4.2+ install it: Blender unpacks the
package as bl_ext.user_default.bodymodel and installs the native wheel of its Python's ABI; the
tests' `bodymodel.*` imports are then aliased to that package's modules (the same objects).
"""
from __future__ import annotations

import importlib
import os
import pkgutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
if str(HERE) not in sys.path:
    sys.path.append(str(HERE))
_USER_SCRIPTS = os.environ.get("BLENDER_USER_SCRIPTS")
if not _USER_SCRIPTS:
    _USER_SCRIPTS = tempfile.mkdtemp(prefix="bodymodel-blender-user-")
    os.environ["BLENDER_USER_SCRIPTS"] = _USER_SCRIPTS  # before bpy is imported (bpy module case)

import bpy  # noqa: E402

ZIP = Path(os.environ.get("BODYMODEL_ADDON_ZIP",
                          Path(os.environ.get("BODYMODEL_BUILD_DIR", REPO / "build")) / "bodymodel-addon.zip"))
EXTENSION_ZIP = os.environ.get("BODYMODEL_EXTENSION_ZIP")
ADDON_MODULE = "bodymodel"  # the enabled add-on's module name (bl_ext.user_default.bodymodel as an extension)


def _alias_extension_modules(package_name: str):
    """sys.modules['bodymodel.X'] = the extension's own bl_ext....bodymodel.X, for every module."""
    pkg = importlib.import_module(package_name)
    sys.modules["bodymodel"] = pkg
    for info in pkgutil.walk_packages(pkg.__path__, package_name + "."):
        try:
            mod = importlib.import_module(info.name)
        except ImportError:  # a module needing what this Blender lacks: a test importing it fails alike
            continue
        sys.modules["bodymodel" + info.name[len(package_name):]] = mod
    return pkg


def _install_extension():
    global ADDON_MODULE
    if not hasattr(bpy.ops, "extensions") or tuple(bpy.app.version) < (4, 2, 0):
        pytest.exit(f"BODYMODEL_EXTENSION_ZIP is set, but Blender {bpy.app.version_string} has no extensions", 2)
    if not Path(EXTENSION_ZIP).is_file():
        pytest.exit(f"the extension zip {EXTENSION_ZIP} is missing; build it with ./bodymodel build", 2)
    bpy.ops.extensions.package_install_files(filepath=EXTENSION_ZIP, repo="user_default", enable_on_install=True)
    names = [k for k in bpy.context.preferences.addons.keys() if k.endswith(".bodymodel")]
    if not names:
        pytest.exit(f"installing {EXTENSION_ZIP} as an extension did not enable it (see the error above)", 2)
    ADDON_MODULE = names[0]
    return _alias_extension_modules(names[0])


def _install_and_enable():
    import addon_utils
    if EXTENSION_ZIP:
        mod = _install_extension()
    elif not ZIP.is_file():
        pytest.exit(f"the add-on zip {ZIP} is missing; build it with /usr/bin/python3 addon/build_zip.py", 2)
    else:
        bpy.ops.preferences.addon_install(filepath=str(ZIP), overwrite=True)
        addon_utils.modules_refresh()
        mod = addon_utils.enable("bodymodel", default_set=True, handle_error=None)
        if mod is None:
            pytest.exit("enabling the bodymodel add-on from the zip failed (see the error above)", 2)
    if os.environ.get("BODYMODEL_BUILD_DIR"):
        # a build was given: its compiled core must load here; a test run without it is a failure, not skips
        try:
            from bodymodel.core import native, pipeline  # noqa: F401
        except ImportError as exc:
            pytest.exit(f"the native module of {os.environ['BODYMODEL_BUILD_DIR']} does not load in this "
                        f"Blender ({exc}); the add-on's registration and model tests cannot run", 1)
    return mod


ADDON = _install_and_enable()


@pytest.fixture(scope="session")
def addon():
    return ADDON


def clear_scene():
    """Empties the current file (keeps the add-on enabled)."""
    if bpy.context.object is not None and bpy.context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    for coll in (bpy.data.objects, bpy.data.meshes, bpy.data.armatures, bpy.data.collections,
                 bpy.data.actions):
        for block in list(coll):
            coll.remove(block)
    scene = bpy.context.scene
    scene.bodymodel.template = None
    scene.bodymodel.landmark_defs.clear()
    scene.bodymodel.current_landmark = ""
    scene.bodymodel.job_status = ""
    scene.bodymodel.job_progress = 0.0
    # the view layer's object list is stale (None entries) until it is updated after removals
    bpy.context.view_layer.update()


def evaluate_frame(frame: int, measure, ok):
    """scene.frame_set(frame), then measure(); when ok(result) is false the same frame is evaluated
    once more and measured again. Returns (result, whether the first evaluation was off).

    One CI run (bpy 4.5, a loaded machine) once saw the deform rig 1.4 mm off for one evaluation of
    animated PC keys; 3318 frames of that set-up under load never did again, and the depsgraph
    orders every offset driver after every PC key's value. A rig that is wrong stays wrong when the
    frame is evaluated again, so the tests still assert exactness on the second result and allow
    at most one such frame."""
    scene = bpy.context.scene
    scene.frame_set(frame)
    result = measure()
    if ok(result):
        return result, False
    scene.frame_set(frame)
    return measure(), True


@pytest.fixture
def scene():
    clear_scene()
    yield bpy.context.scene
    clear_scene()


@pytest.fixture(scope="session")
def scan_dir(tmp_path_factory):
    """Four synthetic humanoid scans (PLY, unrelated triangulations) with landmark files,
    plus one scan without landmarks in a separate folder."""
    from bodymodel.core import landmarks as core_lm
    from bodymodel.core import mesh_io
    from humanoid import humanoid
    d = tmp_path_factory.mktemp("scans")
    params = [(1700, 1.0, 1.0, 16, 10), (1800, 1.1, 1.05, 18, 11), (1600, 0.9, 0.95, 14, 9),
              (1750, 1.2, 1.0, 20, 12), (1650, 1.05, 0.9, 17, 10)]
    for i, (h, g, a, seg, rings) in enumerate(params):
        V, F, L = humanoid(height=h, girth=g, arm=a, segments=seg, rings=rings, offset=(10.0 * i, 0, 0))
        mesh_io.write_mesh(d / f"s{i:02d}.ply", V, F)
        core_lm.write_landmarks(d / f"s{i:02d}.landmarks.json", L)
    bad = tmp_path_factory.mktemp("nolandmarks")
    V, F, _ = humanoid(segments=15)
    mesh_io.write_mesh(bad / "bare.ply", V, F)
    return d


@pytest.fixture(scope="session")
def bare_scan(scan_dir):
    return next(Path(p) for p in Path(scan_dir).parent.glob("nolandmarks*/bare.ply"))


@pytest.fixture
def humanoid_model():
    from humanoid import humanoid, synthetic_model
    V, F, L = humanoid()
    return synthetic_model(V, F, L, n_components=5)


def pytest_sessionfinish(session, exitstatus):
    # PyPI's bpy 4.5 can hang at interpreter exit while add-on classes are registered
    import addon_utils
    try:
        addon_utils.disable(ADDON_MODULE, default_set=True)
    except Exception:
        pass


@pytest.fixture(scope="session")
def sample_scans() -> Path:
    """The project's bundled sample population (blend-samples/mannequins/scans)."""
    d = Path(os.environ.get("BODYMODEL_SAMPLES", REPO / "blend-samples" / "mannequins")) / "scans"
    if not d.is_dir() or not any(d.glob("*.ply")):
        pytest.skip(f"the bundled samples are not at {d} (blend-samples/ lands from another branch)")
    return d


@pytest.fixture(scope="session")
def shared_scans() -> Path:
    d = Path(os.environ.get("BODYMODEL_SHARED_BODIES", REPO.parent / "shared" / "bodies")) / "population" / "scans"
    if not d.is_dir():
        pytest.skip(f"the shared body population is not at {d} (only CI and developers have ../shared)")
    return d
