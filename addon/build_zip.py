#!/usr/bin/env python3
"""Builds the installable add-on zip: addon/bodymodel/** plus the compiled core.

  /usr/bin/python3 addon/build_zip.py [--build-dir build] [--out dist/bodymodel-addon.zip]
                                      [--layout addon|extension] [--allow-missing-native]

The compiled core comes from the self-contained wheels in <build-dir>/wheels/ (one per CPython
ABI, made by addon/build_wheels.py; `./bodymodel build` makes both), else, when there are none,
from the build tree's <build-dir>/python*/_bodymodel_native*.so (which links the build machine's
shared Embree, OpenSubdiv, TBB: fine for testing here, not for other machines; a warning says so).

layout "addon" (Blender 3.x/4.x/5.x "Install from Disk" as a legacy add-on):
  bodymodel/__init__.py ... bodymodel/_bodymodel_native.cpython-311-x86_64-linux-gnu.so,
  bodymodel/_bodymodel_native.cpython-313-x86_64-linux-gnu.so, bodymodel/bodymodel_native.libs/*
  (each wheel unpacked into the package: the modules' $ORIGIN rpath finds the bundled libraries,
  and each Python imports the module of its own ABI).
layout "extension" (Blender 4.2+): the package files at the zip's root, blender_manifest.toml
  first and listing the wheels (`wheels = ["./wheels/bodymodel_native-...-cp311-...whl", ...]`,
  the extension platform's way for compiled code: Blender installs the one wheel that matches its
  Python into the extension's site-packages, where `import _bodymodel_native` finds it).
Prints the zip's path.
"""
from __future__ import annotations

import argparse
import glob
import os
import re
import sys
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
PKG = HERE / "bodymodel"
MANIFEST = "blender_manifest.toml"


def native_wheels(build_dir: Path) -> list[Path]:
    """The self-contained wheels of this build (addon/build_wheels.py), one per ABI."""
    return sorted(Path(build_dir, "wheels").glob("bodymodel_native-*-cp3*-manylinux*_x86_64.whl"))


def build_tree_modules(build_dir: Path) -> list[Path]:
    return [Path(p) for p in sorted(glob.glob(str(Path(build_dir) / "python*" / "_bodymodel_native*.so")))]


def manifest_with_wheels(text: str, wheel_names: list[str]) -> str:
    """The source manifest with its `wheels = [...]` list set to ./wheels/<name> (before [permissions])."""
    text = re.sub(r"(?ms)^wheels\s*=\s*\[.*?\]\s*\n", "", text)
    if not wheel_names:
        return text
    entry = "wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in wheel_names) + "]\n"
    head, sep, tail = text.partition("\n[")
    return head.rstrip("\n") + "\n" + entry + (sep + tail if sep else "")


def _package_files(prefix: str):
    files = []
    for root, dirs, names in os.walk(PKG):
        dirs[:] = sorted(d for d in dirs if d not in ("__pycache__", "bodymodel_native.libs"))
        for n in sorted(names):
            if n.endswith((".pyc", ".so")):
                continue
            p = Path(root) / n
            files.append((p, prefix + p.relative_to(PKG).as_posix()))
    files.sort(key=lambda f: (not f[1].endswith(MANIFEST), f[1]))
    return files


def build_zip(build_dir: Path, out: Path, layout: str = "addon", allow_missing_native=False) -> Path:
    build_dir = Path(build_dir)
    wheels = native_wheels(build_dir)
    modules = [] if wheels else build_tree_modules(build_dir)
    if not wheels and not modules and not allow_missing_native:
        raise SystemExit(f"build_zip: no compiled module in {build_dir} (neither wheels/*.whl nor "
                         "python*/_bodymodel_native*.so); run './bodymodel build' first")
    if modules:
        print(f"build_zip: warning: no self-contained wheels in {build_dir / 'wheels'}; packing the build "
              "tree's module, which needs this machine's shared Embree/OpenSubdiv/TBB libraries",
              file=sys.stderr)
    prefix = "bodymodel/" if layout == "addon" else ""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for p, arc in _package_files(prefix):
            if layout == "extension" and arc == MANIFEST:
                zf.writestr(arc, manifest_with_wheels(p.read_text(), [w.name for w in wheels]))
            else:
                zf.write(p, arc)
        if layout == "extension":
            for w in wheels:
                zf.write(w, f"wheels/{w.name}", compress_type=zipfile.ZIP_STORED)  # a wheel is a zip
        else:
            seen = set()
            for w in wheels:
                with zipfile.ZipFile(w) as wz:
                    for info in wz.infolist():
                        name = info.filename
                        if ".dist-info/" in name or name.endswith("/") or name in seen:
                            continue
                        seen.add(name)
                        zi = zipfile.ZipInfo(prefix + name, info.date_time)
                        zi.external_attr = info.external_attr
                        zi.compress_type = zipfile.ZIP_DEFLATED
                        zf.writestr(zi, wz.read(info), compresslevel=1)  # fast: 40 MB of libraries
        for so in modules:
            zf.write(so, prefix + so.name)
    os.replace(tmp, out)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = HERE.parent
    ap.add_argument("--build-dir", type=Path, default=Path(os.environ.get("BODYMODEL_BUILD_DIR", root / "build")))
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--layout", choices=("addon", "extension"), default="addon")
    ap.add_argument("--allow-missing-native", action="store_true")
    a = ap.parse_args(argv)
    out = a.out or (a.build_dir / ("bodymodel-addon.zip" if a.layout == "addon" else "bodymodel-extension.zip"))
    print(build_zip(a.build_dir, out, a.layout, a.allow_missing_native))


if __name__ == "__main__":
    sys.exit(main())
