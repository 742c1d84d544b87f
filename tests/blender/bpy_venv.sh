#!/usr/bin/env bash
# Creates (once) a virtual environment with PyPI's bpy module (Blender as a Python module, one
# CPython per release) and pytest, and prints its python.
#   tests/blender/bpy_venv.sh [4.5|5.3]   -> path of the venv's python on stdout (default 4.5)
#   4.5  bpy 4.5 LTS, CPython 3.11: $BODYMODEL_BPY_VENV  (default <repo>/.venv-bpy); base interpreter
#        Debian's /usr/bin/python3 (needs the Debian package python3-venv), else python3.11 on PATH.
#        bpy 4.5 needs numpy >=1.26,<2: pip installs it INSIDE the venv (Debian's numpy 1.24, which
#        Blender 3.4 uses, is untouched).
#   5.3  bpy 5.3, CPython 3.13: $BODYMODEL_BPY5_VENV (default <repo>/.venv-bpy5); base interpreter
#        from cmake/find_python.sh 3.13 (pyenv's, python3.13 on PATH, or $BODYMODEL_PYTHON313).
# About 1 GB each. /tmp/wheels (or $BODYMODEL_WHEELS) is used as a local cache of wheels when
# present. Exit 77 (CTest: skipped) when bpy cannot be installed (no network, no such Python).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
SERIES="${1:-4.5}"
WHEELS="${BODYMODEL_WHEELS:-/tmp/wheels}"
log() { printf '[bpy-venv] %s\n' "$*" >&2; }
case "$SERIES" in
  4.5) VENV="${BODYMODEL_BPY_VENV:-$ROOT/.venv-bpy}"; PYVER=3.11 ;;
  5.3) VENV="${BODYMODEL_BPY5_VENV:-$ROOT/.venv-bpy5}"; PYVER=3.13 ;;
  *) log "unknown bpy series '$SERIES' (4.5 or 5.3)"; exit 2 ;;
esac
SPEC="bpy==$SERIES.*"
MAJOR="${SERIES%.*}" MINOR="${SERIES#*.}"

if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c "import bpy, pytest; assert bpy.app.version[:2] == ($MAJOR, $MINOR)" >/dev/null 2>&1; then
  echo "$VENV/bin/python"; exit 0
fi
if [ "$PYVER" = 3.11 ]; then
  BASES=(/usr/bin/python3 "$(command -v python3.11 || true)")
else
  BASES=("$("$ROOT/cmake/find_python.sh" 3.13 || true)")
fi
made=""
for base in "${BASES[@]}"; do
  [ -n "$base" ] || continue
  "$base" -c "import sys; assert sys.version_info[:2] == (${PYVER/./, })" 2>/dev/null || continue
  rm -rf "$VENV"
  "$base" -m venv "$VENV" >/dev/null 2>&1 && { made="$base"; break; }
done
if [ -z "$made" ]; then
  rm -rf "$VENV"
  log "cannot create a Python $PYVER venv for bpy $SERIES (3.11: Debian's python3-venv; 3.13: pyenv's 3.13"
  log "  or BODYMODEL_PYTHON313); the bpy $SERIES tests are skipped"
  exit 77
fi
FIND=()
[ -d "$WHEELS" ] && FIND=(--find-links "$WHEELS")
log "installing $SPEC and pytest into $VENV (Python $PYVER from $made; about 1 GB, once)"
if ! "$VENV/bin/python" -m pip install -q --disable-pip-version-check "${FIND[@]}" "$SPEC" pytest >&2; then
  log "pip could not install $SPEC (no network or no CPython $PYVER wheel); the bpy $SERIES tests are skipped"
  rm -rf "$VENV"
  exit 77
fi
"$VENV/bin/python" -c 'import bpy; print("[bpy-venv] bpy", bpy.app.version_string)' >&2
echo "$VENV/bin/python"
