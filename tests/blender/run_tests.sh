#!/usr/bin/env bash
# Runs tests/blender in one Blender, from a freshly built add-on zip, with a throw-away
# BLENDER_USER_SCRIPTS (the user's own Blender configuration is never touched).
#   tests/blender/run_tests.sh blender [pytest args]   Debian's Blender 3.4 (blender -b)
#   tests/blender/run_tests.sh bpy [pytest args]       PyPI's bpy 4.5 in .venv-bpy
# BODYMODEL_BUILD_DIR: the build folder with python/_bodymodel_native*.so (default <repo>/build).
# BLENDER: the blender binary (default: blender on PATH).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BUILD="${BODYMODEL_BUILD_DIR:-$ROOT/build}"
which="${1:?usage: run_tests.sh blender|bpy [pytest args]}"; shift
ZIP="$BUILD/bodymodel-addon.zip"
/usr/bin/python3 "$ROOT/addon/build_zip.py" --build-dir "$BUILD" --out "$ZIP" >/dev/null
USER_SCRIPTS="$(mktemp -d "${TMPDIR:-/tmp}/bodymodel-blender-user.XXXXXX")"
trap 'rm -rf "$USER_SCRIPTS"' EXIT
export BLENDER_USER_SCRIPTS="$USER_SCRIPTS" BODYMODEL_ADDON_ZIP="$ZIP" BODYMODEL_BUILD_DIR="$BUILD"
unset PYTHONPATH
cd "$ROOT"
case "$which" in
  blender)
    BLENDER="${BLENDER:-$(command -v blender || true)}"
    [ -n "$BLENDER" ] || { echo "blender not found (Debian package 'blender')" >&2; exit 77; }
    "$BLENDER" -b --factory-startup --python-exit-code 1 \
      --python "$ROOT/tests/blender/run_in_blender.py" -- "$@"
    ;;
  bpy)
    PY="$("$ROOT/tests/blender/bpy_venv.sh")" || exit $?
    "$PY" -m pytest -q -p no:cacheprovider --rootdir "$ROOT/tests/blender" "$ROOT/tests/blender" "$@"
    ;;
  *) echo "run_tests.sh: first argument must be 'blender' or 'bpy'" >&2; exit 2 ;;
esac
