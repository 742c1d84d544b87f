#!/usr/bin/env bash
# The native core under AddressSanitizer + UndefinedBehaviorSanitizer (clang), for CTest:
#   sanitized.sh build BUILD             configure (once) and build BUILD/sanitize: the core, the
#                                        GoogleTest suite and the libFuzzer targets (incremental)
#   sanitized.sh gtest BUILD             the GoogleTest suite, sanitized
#   sanitized.sh fuzz BUILD NAME SECS    libFuzzer target fuzz_NAME for SECS seconds from its seed
#                                        corpus (native/fuzz/corpus/NAME); what this run learned is
#                                        left in BUILD/sanitize/corpus/NAME, a crasher in BUILD/sanitize/crashers/
#   sanitized.sh regressions BUILD NAME  fuzz_NAME once on each committed crasher
#                                        (native/fuzz/regressions/NAME/*): none may fail again
# Exit 77 (CTest: skipped) where clang++ is not installed (./bodymodel installs it).
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
what="$1"; BUILD="$2"; TREE="$BUILD/sanitize"
CMAKE="${CMAKE:-/usr/bin/cmake}"

# A finding ends the process with a non-zero exit: ASan always, UBSan through
# -fno-sanitize-recover=all (halt_on_error for good measure), leaks at exit through LSan.
export ASAN_OPTIONS="detect_leaks=1:abort_on_error=0:halt_on_error=1:strict_string_checks=1:detect_stack_use_after_return=1:check_initialization_order=1"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1"
export LSAN_OPTIONS="suppressions=$ROOT/tests/native/lsan.supp:print_suppressions=0"
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-2}"

need_tree() {
  [ -x "$TREE/$1" ] || { echo "sanitized tree not built ($TREE/$1 missing): run the native.sanitized.build test first" >&2; exit 1; }
}

case "$what" in
  build)
    command -v clang++ >/dev/null || { echo "clang++ not installed (Debian: clang libclang-rt-14-dev libomp-14-dev): skipped" >&2; exit 77; }
    if [ ! -f "$TREE/CMakeCache.txt" ]; then
      CC=clang CXX=clang++ "$CMAKE" -S "$ROOT" -B "$TREE" -DCMAKE_BUILD_TYPE=Sanitize -DBODYMODEL_SANITIZE=ON >"$TREE.configure.log" 2>&1 \
        || { cat "$TREE.configure.log" >&2; rm -rf "$TREE"; exit 1; }
      rm -f "$TREE.configure.log"
    fi
    "$CMAKE" --build "$TREE" -j "$(nproc)" -- --no-print-directory >"$TREE/build.log" 2>&1 \
      || { tail -n 40 "$TREE/build.log" >&2; echo "sanitized build failed (log: $TREE/build.log)" >&2; exit 1; }
    ;;
  gtest)
    command -v clang++ >/dev/null || exit 77
    need_tree bodymodel_native_tests
    exec "$TREE/bodymodel_native_tests" --gtest_brief=1
    ;;
  fuzz)
    command -v clang++ >/dev/null || exit 77
    name="$3"; secs="$4"; need_tree "fuzz_$name"
    # each run starts from the committed seeds alone (a corpus kept from run to run grows, and
    # libFuzzer reads all of it before the clock starts: the time would no longer be bounded);
    # learned inputs go to the first folder (the build tree's, this run's), the seeds are only read
    rm -rf "$TREE/corpus/$name"
    mkdir -p "$TREE/corpus/$name" "$TREE/crashers"
    exec "$TREE/fuzz_$name" -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
      -artifact_prefix="$TREE/crashers/$name-" "$TREE/corpus/$name" "$ROOT/native/fuzz/corpus/$name"
    ;;
  regressions)
    command -v clang++ >/dev/null || exit 77
    name="$3"; need_tree "fuzz_$name"
    shopt -s nullglob
    inputs=("$ROOT/native/fuzz/regressions/$name"/*)
    [ ${#inputs[@]} -gt 0 ] || { echo "no committed crashers for fuzz_$name"; exit 0; }
    exec "$TREE/fuzz_$name" -runs=1 -timeout=10 "${inputs[@]}"
    ;;
  *)
    echo "usage: sanitized.sh build|gtest|fuzz|regressions BUILD [NAME [SECONDS]]" >&2; exit 2
    ;;
esac
