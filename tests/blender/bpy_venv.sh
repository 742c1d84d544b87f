#!/usr/bin/env bash
# Creates (once) the virtual environment with PyPI's bpy 4.5 LTS module (Blender as a Python
# module, CPython 3.11 only) and pytest, and prints its python.
#   tests/blender/bpy_venv.sh            -> path of the venv's python on stdout
# Location: $BODYMODEL_BPY_VENV (default <repo>/.venv-bpy). Base interpreter: Debian's
# /usr/bin/python3 (3.11, needs the Debian package python3-venv), else python3.11 on PATH.
# bpy 4.5 needs numpy >=1.26,<2: pip installs it INSIDE the venv (Debian's numpy 1.24, which
# Blender 3.4 uses, is untouched). /tmp/wheels (or $BODYMODEL_WHEELS) is used as a local cache
# of wheels when present. Exit 77 (CTest: skipped) when bpy cannot be installed (no network).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
VENV="${BODYMODEL_BPY_VENV:-$ROOT/.venv-bpy}"
WHEELS="${BODYMODEL_WHEELS:-/tmp/wheels}"
SPEC='bpy==4.5.*'
log() { printf '[bpy-venv] %s\n' "$*" >&2; }

if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c 'import bpy, pytest; assert bpy.app.version[:2] == (4, 5)' >/dev/null 2>&1; then
  echo "$VENV/bin/python"; exit 0
fi
rm -rf "$VENV"
if ! /usr/bin/python3 -m venv "$VENV" >/dev/null 2>&1; then
  rm -rf "$VENV"
  PY311="$(command -v python3.11 || true)"
  if [ -z "$PY311" ] || ! "$PY311" -m venv "$VENV" >/dev/null 2>&1; then
    log "cannot create a Python 3.11 venv: install Debian's python3-venv (apt-get install python3-venv)"
    exit 77
  fi
fi
FIND=()
[ -d "$WHEELS" ] && FIND=(--find-links "$WHEELS")
log "installing $SPEC and pytest into $VENV (a few hundred MB, once)"
if ! "$VENV/bin/python" -m pip install -q --disable-pip-version-check "${FIND[@]}" "$SPEC" pytest >&2; then
  log "pip could not install $SPEC (no network or no CPython 3.11 wheel); the bpy 4.5 tests are skipped"
  rm -rf "$VENV"
  exit 77
fi
"$VENV/bin/python" -c 'import bpy; print("[bpy-venv] bpy", bpy.app.version_string)' >&2
echo "$VENV/bin/python"
