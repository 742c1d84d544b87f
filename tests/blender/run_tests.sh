#!/usr/bin/env bash
# Runs tests/blender in one Blender, from a freshly built add-on zip, with a throw-away
# BLENDER_USER_SCRIPTS (the user's own Blender configuration is never touched).
#   tests/blender/run_tests.sh blender [pytest args]   Debian's Blender 3.4 (blender -b)
#   tests/blender/run_tests.sh bpy [pytest args]       PyPI's bpy 4.5 in .venv-bpy
#   tests/blender/run_tests.sh ui                      Blender 3.4 with a window under Xvfb
#                                                      (panels draw, modal job, ESC); 77 without xvfb-run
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
  ui)
    BLENDER="${BLENDER:-$(command -v blender || true)}"
    command -v xvfb-run >/dev/null || { echo "xvfb-run not found (Debian package xvfb): UI smoke test skipped" >&2; exit 77; }
    for cancel in 0 1; do
      RESULT="$USER_SCRIPTS/ui-result-$cancel.txt"; LOG="$USER_SCRIPTS/ui-$cancel.log"
      CANCEL=$cancel BODYMODEL_UI_RESULT="$RESULT" timeout 300 xvfb-run -a -s "-screen 0 1600x2600x24" \
        "$BLENDER" --factory-startup --window-geometry 0 0 1600 2600 --enable-event-simulate \
        --python "$ROOT/tests/blender/ui_smoke.py" >"$LOG" 2>&1 || true
      if grep -q "Traceback" "$LOG" || [ "$(cat "$RESULT" 2>/dev/null)" != "OK" ]; then
        cat "$LOG" >&2; echo "UI smoke test (CANCEL=$cancel) failed: $(cat "$RESULT" 2>/dev/null)" >&2; exit 1
      fi
      grep "^UI:" "$LOG" || true
    done
    echo "UI smoke test passed (job run to the end, and cancelled with ESC)"
    ;;
  *) echo "run_tests.sh: first argument must be 'blender', 'bpy' or 'ui'" >&2; exit 2 ;;
esac
