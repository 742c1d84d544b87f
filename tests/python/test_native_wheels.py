"""The self-contained native wheels (addon/build_wheels.py) and the add-on zips made from them.

A wheel must need nothing outside a baseline Linux: every DT_NEEDED entry of the module and of the
libraries bundled beside it is glibc/libstdc++/libgcc_s/libm/libpthread/libdl/ld.so, or a library
inside the wheel found through $ORIGIN. And it must load and work with the system's Embree,
OpenSubdiv, TBB, OpenBLAS, libgfortran and libgomp hidden (tests/blender/hide_system_libs.sh), in
a fresh process of the wheel's own CPython (build/venv-tools: Debian's 3.11; build/venv-cp313).
"""
from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
BUILD = Path(os.environ.get("BODYMODEL_BUILD_DIR", REPO / "build"))
WHEELS = sorted((BUILD / "wheels").glob("bodymodel_native-*-cp3*-manylinux*_x86_64.whl"))
HIDE = REPO / "tests" / "blender" / "hide_system_libs.sh"
BASELINE = {"libc.so.6", "libm.so.6", "libstdc++.so.6", "libgcc_s.so.1", "libpthread.so.0", "libdl.so.2",
            "librt.so.1", "ld-linux-x86-64.so.2"}
# the interpreter of each ABI with pip's numpy (which bundles its own BLAS, so hiding the system's is fair)
PYTHONS = {"cp311": BUILD / "venv-tools" / "bin" / "python", "cp313": BUILD / "venv-cp313" / "bin" / "python"}

needs_wheels = pytest.mark.skipif(not WHEELS, reason=f"no wheels in {BUILD / 'wheels'} (./bodymodel build "
                                  "makes them; needs auditwheel from PyPI)")
needs_readelf = pytest.mark.skipif(shutil.which("readelf") is None, reason="readelf (binutils) is missing")


def _abi(wheel: Path) -> str:
    return wheel.name.split("-")[2]


def _dynamic(path: Path) -> tuple[list[str], list[str]]:
    """(NEEDED names, RUNPATH/RPATH entries) of an ELF file."""
    out = subprocess.run(["readelf", "-d", str(path)], capture_output=True, text=True, check=True).stdout
    needed = re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", out)
    paths = [p for m in re.findall(r"\((?:RUNPATH|RPATH)\)\s+Library (?:runpath|rpath): \[([^\]]+)\]", out)
             for p in m.split(":")]
    return needed, paths


def _unpack(wheel: Path, dest: Path) -> Path:
    with zipfile.ZipFile(wheel) as zf:
        zf.extractall(dest)
    for f in dest.rglob("*.so*"):
        f.chmod(0o755)
    return dest


@needs_wheels
def test_one_wheel_per_abi_with_the_blender_pythons():
    abis = sorted(_abi(w) for w in WHEELS)
    assert len(abis) == len(set(abis)), f"more than one wheel for an ABI: {[w.name for w in WHEELS]}"
    assert "cp311" in abis, "no wheel for CPython 3.11 (Blender 4.2-5.0)"
    if (BUILD / "venv-cp313").is_dir():
        assert "cp313" in abis, "build/venv-cp313 exists but there is no wheel for CPython 3.13 (Blender 5.1+)"


@needs_wheels
@needs_readelf
@pytest.mark.parametrize("wheel", WHEELS, ids=_abi)
def test_wheel_needs_only_baseline_or_bundled_libraries(wheel, tmp_path):
    site = _unpack(wheel, tmp_path)
    modules = list(site.glob("_bodymodel_native.cpython-3*.so"))
    assert len(modules) == 1, f"{wheel.name}: expected one module at the root, found {modules}"
    libs_dir = site / "bodymodel_native.libs"
    bundled = {p.name for p in libs_dir.iterdir()} if libs_dir.is_dir() else set()
    needed, runpath = _dynamic(modules[0])
    outside = sorted(set(needed) - BASELINE - bundled)
    assert not outside, f"{wheel.name}: the module needs {outside}, neither baseline nor bundled"
    if set(needed) & bundled:
        assert "$ORIGIN/bodymodel_native.libs" in runpath, f"the module's runpath {runpath} misses the bundle"
    for lib in sorted(bundled):
        lib_needed, _ = _dynamic(libs_dir / lib)
        outside = sorted(set(lib_needed) - BASELINE - bundled)
        assert not outside, f"{wheel.name}: bundled {lib} needs {outside}, neither baseline nor bundled"
    # the BLAS decision (cmake/BodymodelBlas.cmake): OpenBLAS is linked in statically, so neither
    # OpenBLAS nor the Fortran run-time it would pull in travels as a shared library
    assert not [n for n in needed + sorted(bundled) if "gfortran" in n or "openblas" in n], (needed, bundled)


@needs_wheels
@pytest.mark.parametrize("wheel", WHEELS, ids=_abi)
def test_wheel_loads_and_works_with_the_system_libraries_hidden(wheel, tmp_path):
    python = PYTHONS.get(_abi(wheel))
    if python is None or not python.exists():
        pytest.skip(f"no {_abi(wheel)} interpreter with numpy at {python} (./bodymodel build makes it)")
    site = _unpack(wheel, tmp_path / "site")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_LIBRARY_PATH", "LD_PRELOAD")}
    cmd = [str(HIDE), str(python), "-I", str(REPO / "tests" / "python" / "native_smoke.py"), str(site)]
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    if out.returncode == 77:
        pytest.skip(f"no mount namespace here to hide the system libraries: {out.stderr.strip()}")
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.strip().splitlines()[-1].startswith(f"OK {site}"), out.stdout


@pytest.mark.parametrize("so", sorted(BUILD.glob("python/_bodymodel_native.cpython-311-*.so")), ids=["build-tree"])
def test_hiding_really_hides_the_system_libraries(so, tmp_path):
    """The control: the build tree's module links the system's shared Embree and must NOT load there."""
    python = PYTHONS["cp311"]
    if not python.exists():
        pytest.skip(f"no cp311 interpreter with numpy at {python}")
    needed, _ = _dynamic(so) if shutil.which("readelf") else ([], [])
    if not any(n.startswith("libembree3") for n in needed):
        pytest.skip("this build tree's module does not link the shared Embree")
    site = tmp_path / "site"
    site.mkdir()
    shutil.copy2(so, site / so.name)
    cmd = [str(HIDE), str(python), "-I", "-c", f"import sys; sys.path.insert(0, {str(site)!r}); import _bodymodel_native"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    if out.returncode == 77:
        pytest.skip("no mount namespace here to hide the system libraries")
    assert out.returncode != 0 and "libembree3" in out.stderr, out.stdout + out.stderr


def _build_zip_module():
    spec = importlib.util.spec_from_file_location("build_zip", REPO / "addon" / "build_zip.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@needs_wheels
def test_extension_zip_lists_every_wheel_in_its_manifest(tmp_path):
    bz = _build_zip_module()
    z = bz.build_zip(BUILD, tmp_path / "ext.zip", layout="extension")
    with zipfile.ZipFile(z) as zf:
        names = zf.namelist()
        manifest = zf.read("blender_manifest.toml").decode()
    assert names[0] == "blender_manifest.toml"
    listed = re.findall(r'"\./(wheels/[^"]+\.whl)"', manifest)
    assert sorted(listed) == sorted(f"wheels/{w.name}" for w in WHEELS)
    assert all(n in names for n in listed)
    assert not [n for n in names if n.endswith(".so")], "the extension carries its module only in wheels"
    try:
        import tomllib
    except ImportError:  # Python < 3.11
        return
    data = tomllib.loads(manifest)
    assert data["id"] == "bodymodel" and data["wheels"] == [f"./{n}" for n in listed]
    assert data["platforms"] == ["linux-x64"]


@needs_wheels
def test_legacy_zip_carries_every_abi_and_its_libraries(tmp_path):
    bz = _build_zip_module()
    z = bz.build_zip(BUILD, tmp_path / "addon.zip", layout="addon")
    with zipfile.ZipFile(z) as zf:
        names = zf.namelist()
    for w in WHEELS:
        tag = _abi(w)[2:]
        assert f"bodymodel/_bodymodel_native.cpython-{tag}-x86_64-linux-gnu.so" in names
    with zipfile.ZipFile(WHEELS[0]) as wz:
        libs = [n for n in wz.namelist() if n.startswith("bodymodel_native.libs/") and not n.endswith("/")]
    assert libs and all(f"bodymodel/{n}" in names for n in libs)
    assert not [n for n in names if ".dist-info" in n]


def test_manifest_wheels_list_is_replaced_not_duplicated():
    bz = _build_zip_module()
    src = (REPO / "addon" / "bodymodel" / "blender_manifest.toml").read_text()
    once = bz.manifest_with_wheels(src, ["a-1-cp311-cp311-manylinux_2_17_x86_64.whl"])
    twice = bz.manifest_with_wheels(once, ["b-1-cp313-cp313-manylinux_2_17_x86_64.whl"])
    starts = [m.start() for m in re.finditer(r"(?m)^wheels = \[", twice)]
    assert len(starts) == 1 and "b-1-cp313" in twice and "a-1-cp311" not in twice
    assert starts[0] < twice.index("\n[permissions]")


def test_a_module_whose_pybind11_cannot_talk_to_numpy_2_is_refused_with_a_sentence():
    """pybind11 before 2.12 calls NumPy 1's C API table: with NumPy 2 such a module crashed the
    interpreter in fit_surface. bodymodel.core.native refuses that pair by name; the module this
    build made says a pybind11 that works with the NumPy it runs with."""
    import numpy

    from bodymodel.core import native
    problem = native.numpy_problem("2.10.3", "2.4.6")
    assert problem and "pybind11 2.10.3" in problem and "NumPy 2.4.6" in problem and "numpy<2" in problem
    for pybind11, numpy_version in (("2.10.3", "1.26.4"), ("2.12.0", "2.0.0"), ("3.1.0", "2.5.5"),
                                    ("2.13.dev1", "2.1"), (None, "2.4.6")):
        assert native.numpy_problem(pybind11, numpy_version) is None, (pybind11, numpy_version)
    assert native.numpy_problem("2.11.1", "2.0.0rc1") is not None
    built = getattr(native.lib, "pybind11_version", None)
    assert built is not None, "the module does not say which pybind11 it was compiled with"
    assert native.numpy_problem(built, numpy.__version__) is None
