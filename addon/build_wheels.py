#!/usr/bin/env python3
"""Packs each compiled `_bodymodel_native` of a build into a self-contained wheel.

  /usr/bin/python3 addon/build_wheels.py [--build-dir build] [--auditwheel build/venv-tools/bin/auditwheel]

For every <build-dir>/python*/_bodymodel_native.cpython-3XY-x86_64-linux-gnu.so (CPython 3.11 from
the main build, 3.13 from BODYMODEL_EXTRA_PYTHONS) this writes
  <build-dir>/wheels/bodymodel_native-<version>-cp3XY-cp3XY-manylinux_<glibc>_x86_64.whl:
the module at the wheel's root, and every shared library it needs beyond a baseline Linux (glibc,
libstdc++, libgcc_s, libm) copied into bodymodel_native.libs/ with a hashed name and found through
the module's $ORIGIN rpath. That step is auditwheel's `repair` (PyPI; the launcher installs it with
patchelf into build/venv-tools). Blender 4.2+ installs these wheels from the extension
(blender_manifest.toml `wheels`); addon/build_zip.py also unpacks them into the legacy zip.

A wheel newer than its module is kept (nothing is repacked). Prints the wheels' paths, one a line.
Exit 1 with one sentence when a module cannot be packed.
"""
from __future__ import annotations

import argparse
import base64
import hashlib
import os
import re
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
DIST = "bodymodel_native"
MODULE_RE = re.compile(r"^_bodymodel_native\.cpython-3(\d+)-x86_64-linux-gnu\.so$")


def package_version() -> str:
    text = (HERE / "bodymodel" / "__init__.py").read_text()
    m = re.search(r'^__version__\s*=\s*"([^"]+)"', text, re.M)
    if not m:
        raise SystemExit("build_wheels: addon/bodymodel/__init__.py has no __version__ = \"...\" line")
    return m.group(1)


def compiled_modules(build_dir: Path) -> dict[str, Path]:
    """{'cp311': build/python/_bodymodel_native.cpython-311-....so, 'cp313': build/python-cp313/...}"""
    found = {}
    for so in sorted(build_dir.glob("python*/_bodymodel_native.cpython-3*-x86_64-linux-gnu.so")):
        m = MODULE_RE.match(so.name)
        if m:
            found[f"cp3{m.group(1)}"] = so
    return found


def _record_line(arc: str, data: bytes) -> str:
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return f"{arc},sha256={digest},{len(data)}"


def write_plain_wheel(so: Path, tag: str, version: str, out_dir: Path) -> Path:
    """The module as a linux_x86_64 wheel (not yet portable: auditwheel repairs it)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    info = f"{DIST}-{version}.dist-info"
    files = {
        so.name: so.read_bytes(),
        f"{info}/METADATA": (f"Metadata-Version: 2.1\nName: {DIST}\nVersion: {version}\n"
                             "Summary: The compiled core of the bodymodel Blender add-on\n"
                             "License: GPL-3.0-or-later\n").encode(),
        f"{info}/WHEEL": (f"Wheel-Version: 1.0\nGenerator: bodymodel build_wheels.py\n"
                          f"Root-Is-Purelib: false\nTag: {tag}-{tag}-linux_x86_64\n").encode(),
        f"{info}/top_level.txt": b"_bodymodel_native\n",
    }
    record = [_record_line(arc, data) for arc, data in files.items()] + [f"{info}/RECORD,,"]
    files[f"{info}/RECORD"] = ("\n".join(record) + "\n").encode()
    path = out_dir / f"{DIST}-{version}-{tag}-{tag}-linux_x86_64.whl"
    tmp = path.with_suffix(".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for arc, data in files.items():
            zf.writestr(arc, data)
    os.replace(tmp, path)
    return path


def repaired_wheels(wheels_dir: Path, tag: str, version: str) -> list[Path]:
    return sorted(wheels_dir.glob(f"{DIST}-{version}-{tag}-{tag}-manylinux*_x86_64.whl"))


def repair(plain: Path, wheels_dir: Path, auditwheel: str) -> None:
    """auditwheel repair: bundles the non-baseline libraries; the policy is the oldest manylinux
    tag this build's symbol versions allow (auditwheel show: "constrains the platform tag to")."""
    show = subprocess.run([auditwheel, "show", str(plain)], capture_output=True, text=True)
    m = re.search(r'constrains\s+the\s+platform\s+tag\s+to\s+"(manylinux_[^"]+)"', show.stdout)
    if show.returncode != 0 or not m:
        raise SystemExit(f"build_wheels: auditwheel show {plain.name} failed: "
                         f"{(show.stderr or show.stdout).strip().splitlines()[-1:]}")
    plat = m.group(1)
    with tempfile.TemporaryDirectory(dir=wheels_dir) as tmp:
        r = subprocess.run([auditwheel, "repair", "--plat", plat, "-w", tmp, str(plain)],
                           capture_output=True, text=True)
        made = list(Path(tmp).glob("*.whl"))
        if r.returncode != 0 or len(made) != 1:
            raise SystemExit(f"build_wheels: auditwheel repair {plain.name} failed:\n{r.stdout}{r.stderr}")
        os.replace(made[0], wheels_dir / made[0].name)


def build_wheels(build_dir: Path, auditwheel: str) -> list[Path]:
    version = package_version()
    modules = compiled_modules(build_dir)
    if not modules:
        raise SystemExit(f"build_wheels: no compiled module _bodymodel_native.cpython-3*.so under "
                         f"{build_dir}/python*; run './bodymodel build' first")
    wheels_dir = build_dir / "wheels"
    wheels_dir.mkdir(parents=True, exist_ok=True)
    out = []
    for tag, so in modules.items():
        done = repaired_wheels(wheels_dir, tag, version)
        if not (len(done) == 1 and done[0].stat().st_mtime >= so.stat().st_mtime):
            for old in done:
                old.unlink()
            repair(write_plain_wheel(so, tag, version, wheels_dir / "plain"), wheels_dir, auditwheel)
            done = repaired_wheels(wheels_dir, tag, version)
        out += done
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = HERE.parent
    ap.add_argument("--build-dir", type=Path, default=Path(os.environ.get("BODYMODEL_BUILD_DIR", root / "build")))
    ap.add_argument("--auditwheel", default=None,
                    help="the auditwheel executable (default: <build-dir>/venv-tools/bin/auditwheel)")
    a = ap.parse_args(argv)
    auditwheel = a.auditwheel or str(a.build_dir / "venv-tools" / "bin" / "auditwheel")
    if not Path(auditwheel).exists():
        raise SystemExit(f"build_wheels: {auditwheel} is missing (pip install auditwheel patchelf into "
                         f"{a.build_dir / 'venv-tools'}; ./bodymodel build does it)")
    for w in build_wheels(a.build_dir, auditwheel):
        print(w)


if __name__ == "__main__":
    sys.exit(main())
