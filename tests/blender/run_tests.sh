#!/usr/bin/env bash
# Runs tests/blender in one Blender, from a freshly built add-on zip, with a throw-away
# BLENDER_USER_SCRIPTS / BLENDER_USER_RESOURCES (the user's own Blender configuration is never touched).
#   tests/blender/run_tests.sh blender [pytest args]   Debian's Blender 3.4 (blender -b), legacy zip
#   tests/blender/run_tests.sh bpy [pytest args]       PyPI's bpy 4.5 LTS (CPython 3.11) in .venv-bpy
#   tests/blender/run_tests.sh bpy5 [pytest args]      PyPI's bpy 5.3 (CPython 3.13) in .venv-bpy5
#   tests/blender/run_tests.sh ui                      Blender 3.4 with a window under Xvfb
#                                                      (panels draw, modal job, ESC); 77 without xvfb-run
# bpy and bpy5 install the add-on as users of 4.2+ do, from the extension zip (its native module from
# the wheel of that Python's ABI), and run with this machine's Embree/OpenSubdiv/TBB/OpenBLAS/
# libgfortran/libgomp hidden (tests/blender/hide_system_libs.sh; BODYMODEL_HIDE_SYSTEM_LIBS=0 turns
# that off; where no mount namespace can be made the run goes on unhidden and says so).
# Debian's Blender 3.4 links those libraries itself, so its runs keep them.
# BODYMODEL_BUILD_DIR: the build folder with wheels/ and python*/ (default <repo>/build).
# BLENDER: the blender binary (default: blender on PATH).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
BUILD="${BODYMODEL_BUILD_DIR:-$ROOT/build}"
which="${1:?usage: run_tests.sh blender|bpy|bpy5|ui [pytest args]}"; shift
USER_SCRIPTS="$(mktemp -d "${TMPDIR:-/tmp}/bodymodel-blender-user.XXXXXX")"
trap 'rm -rf "$USER_SCRIPTS"' EXIT
# this run's own zips (so the Blender runs can go in parallel: nothing shared is written)
ZIP="$USER_SCRIPTS/bodymodel-addon.zip"
EXT_ZIP="$USER_SCRIPTS/bodymodel-extension.zip"
/usr/bin/python3 "$ROOT/addon/build_zip.py" --build-dir "$BUILD" --out "$ZIP" >/dev/null
mkdir -p "$USER_SCRIPTS/resources"
export BLENDER_USER_SCRIPTS="$USER_SCRIPTS" BLENDER_USER_RESOURCES="$USER_SCRIPTS/resources" \
  BODYMODEL_ADDON_ZIP="$ZIP" BODYMODEL_BUILD_DIR="$BUILD"
unset PYTHONPATH
cd "$ROOT"

run_bpy() {  # run_bpy SERIES [pytest args]: the suite in PyPI's bpy, from the extension zip
  local series="$1"; shift
  PY="$("$ROOT/tests/blender/bpy_venv.sh" "$series")" || exit $?
  /usr/bin/python3 "$ROOT/addon/build_zip.py" --build-dir "$BUILD" --layout extension --out "$EXT_ZIP" >/dev/null
  export BODYMODEL_EXTENSION_ZIP="$EXT_ZIP"
  local hide=()
  if [ "${BODYMODEL_HIDE_SYSTEM_LIBS:-1}" != 0 ]; then
    if "$ROOT/tests/blender/hide_system_libs.sh" true 2>/dev/null; then
      hide=("$ROOT/tests/blender/hide_system_libs.sh")
      echo "run_tests: bpy $series with the system's Embree/OpenSubdiv/TBB/OpenBLAS/libgfortran/libgomp hidden" >&2
    else
      echo "run_tests: no mount namespace here: bpy $series runs with the system libraries visible" >&2
    fi
  fi
  "${hide[@]}" "$PY" -m pytest -q -p no:cacheprovider --rootdir "$ROOT/tests/blender" "$ROOT/tests/blender" "$@"
}
case "$which" in
  blender)
    BLENDER="${BLENDER:-$(command -v blender || true)}"
    [ -n "$BLENDER" ] || { echo "blender not found (Debian package 'blender')" >&2; exit 77; }
    "$BLENDER" -b --factory-startup --python-exit-code 1 \
      --python "$ROOT/tests/blender/run_in_blender.py" -- "$@"
    ;;
  bpy) run_bpy 4.5 "$@" ;;
  bpy5)
    # the extension must carry the cp313 wheel (./bodymodel build makes it when a CPython 3.13 exists)
    ls "$BUILD"/wheels/bodymodel_native-*-cp313-*.whl >/dev/null 2>&1 \
      || { echo "no cp313 wheel in $BUILD/wheels (no CPython 3.13 at build time): bpy 5.3 tests skipped" >&2; exit 77; }
    run_bpy 5.3 "$@" ;;
  ui)
    BLENDER="${BLENDER:-$(command -v blender || true)}"
    # the smoke test's scans and saved files go into this run's folder, removed at the end
    mkdir -p "$USER_SCRIPTS/tmp"; export TMPDIR="$USER_SCRIPTS/tmp"
    command -v xvfb-run >/dev/null || { echo "xvfb-run not found (Debian package xvfb): UI smoke test skipped" >&2; exit 77; }
    # three runs: the job to the end; cancelled with ESC; undo and redo as it starts, while it runs and after it
    for mode in run cancel undo; do
      RESULT="$USER_SCRIPTS/ui-result-$mode.txt"; LOG="$USER_SCRIPTS/ui-$mode.log"
      CANCEL=$([ $mode = cancel ] && echo 1 || echo 0) UNDO=$([ $mode = undo ] && echo 1 || echo 0) \
        BODYMODEL_UI_RESULT="$RESULT" timeout 300 xvfb-run -a -s "-screen 0 1600x2600x24" \
        "$BLENDER" --factory-startup --window-geometry 0 0 1600 2600 --enable-event-simulate \
        --python "$ROOT/tests/blender/ui_smoke.py" >"$LOG" 2>&1 && rc=0 || rc=$?
      # a crash or a hang on the way out fails too (Blender's exit status: 139 a segfault, 124 the timeout)
      if grep -q "Traceback" "$LOG" || [ "$(cat "$RESULT" 2>/dev/null)" != "OK" ] || [ $rc -ne 0 ]; then
        cat "$LOG" >&2; echo "UI smoke test ($mode) failed (exit status $rc): $(cat "$RESULT" 2>/dev/null)" >&2; exit 1
      fi
      grep "^UI:" "$LOG" || true
    done
    echo "UI smoke test passed (job run to the end, cancelled with ESC, undone and redone across it)"
    ;;
  *) echo "run_tests.sh: first argument must be 'blender', 'bpy', 'bpy5' or 'ui'" >&2; exit 2 ;;
esac
