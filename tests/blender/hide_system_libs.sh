#!/usr/bin/env bash
# Runs a command with this machine's shared Embree, OpenSubdiv, TBB, OpenBLAS, libgfortran and
# libgomp hidden, as on a machine that never installed them (an artist's Ubuntu/Fedora/Arch with
# Blender from blender.org): in a private mount namespace each library file is covered by an empty
# file, so the dynamic loader finds it but cannot load it. Nothing changes outside the command.
#   tests/blender/hide_system_libs.sh CMD [ARGS...]
# As root this is `unshare -m`; otherwise `unshare -rm` (a user namespace; needs
# kernel.unprivileged_userns_clone). Exit 77 (CTest: skipped) when neither is allowed here.
# BODYMODEL_HIDDEN_LIBS (after the namespace is made): the files covered, one a line, for tests.
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: hide_system_libs.sh CMD [ARGS...]" >&2; exit 2; }
if [ "${BODYMODEL_IN_HIDING_NS:-}" != 1 ]; then
  flags=(-m)
  [ "$(id -u)" -eq 0 ] || flags=(-r -m)
  if ! unshare "${flags[@]}" true 2>/dev/null; then
    echo "hide_system_libs: cannot make a mount namespace here (unshare ${flags[*]} is not permitted)" >&2
    exit 77
  fi
  BODYMODEL_IN_HIDING_NS=1 exec unshare "${flags[@]}" "$0" "$@"
fi
# inside the namespace: cover every file of these libraries (all versions, all alternatives)
patterns='libembree3.so* libosdCPU.so* libosdGPU.so* libtbb.so* libtbbmalloc*.so* libtbbbind*.so*
  libopenblas*.so* libblas.so* liblapack.so* libgfortran.so* libquadmath.so* libgomp.so*'
empty="$(mktemp "${TMPDIR:-/tmp}/bodymodel-hidden.XXXXXX")"
hidden=()
for dir in /lib/x86_64-linux-gnu /usr/lib/x86_64-linux-gnu /usr/local/lib; do
  [ -d "$dir" ] || continue
  for pat in $patterns; do
    for f in "$dir"/$pat "$dir"/*/$pat; do
      [ -e "$f" ] || continue
      real="$(readlink -f "$f")"
      [ -f "$real" ] || continue
      case " ${hidden[*]:-} " in *" $real "*) continue ;; esac
      mount --bind "$empty" "$real"
      hidden+=("$real")
    done
  done
done
rm -f "$empty"   # the mounts keep the empty file; its name in the temp folder is not needed any more
export BODYMODEL_HIDDEN_LIBS="$(printf '%s\n' "${hidden[@]:-}")"
unset BODYMODEL_IN_HIDING_NS
exec "$@"
