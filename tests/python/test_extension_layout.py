"""The add-on package must work under any package name.

As a Blender 4.2+ extension it is imported as `bl_ext.<repository>.bodymodel`, not `bodymodel`, so
an absolute `from bodymodel.core import x` inside the package fails there (or, where a legacy copy
is also installed, silently imports that other copy). Every import of the package's own modules
must be relative.
"""
import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "addon" / "bodymodel"


def test_the_package_imports_its_own_modules_relatively():
    offenders = []
    for py in sorted(PKG.rglob("*.py")):
        for node in ast.walk(ast.parse(py.read_text(), str(py))):
            names = []
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            offenders += [f"{py.relative_to(PKG.parent)}:{node.lineno} {n}" for n in names
                          if n == "bodymodel" or n.startswith("bodymodel.")]
    assert not offenders, f"absolute imports of the package itself: {offenders}"
