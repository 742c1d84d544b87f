#!/usr/bin/env bash
# Prints a CPython X.Y interpreter that can build and test the native module for that ABI (it has
# its C headers and can make a venv), or exits 1 when there is none.
#   cmake/find_python.sh 3.13
# Looks at, in order: $BODYMODEL_PYTHON<XY> (e.g. BODYMODEL_PYTHON313), pythonX.Y on PATH,
# pyenv's versions (~/.pyenv or $PYENV_ROOT), /usr/local/bin, /opt/python*/bin.
set -uo pipefail
want="${1:?usage: find_python.sh X.Y}"
var="BODYMODEL_PYTHON${want/./}"
candidates=()
[ -n "${!var:-}" ] && candidates+=("${!var}")
c="$(command -v "python$want" 2>/dev/null)" && candidates+=("$c")
for d in "${PYENV_ROOT:-$HOME/.pyenv}"/versions/"$want"*/bin /usr/local/bin /opt/python*/bin; do
  [ -x "$d/python$want" ] && candidates+=("$d/python$want")
done
for py in "${candidates[@]}"; do
  # a pyenv shim may name a version that is not installed: ask the interpreter itself
  "$py" -c "
import sys, sysconfig, os, venv
assert '%d.%d' % sys.version_info[:2] == '$want' and sys.implementation.name == 'cpython'
assert os.path.exists(os.path.join(sysconfig.get_paths()['include'], 'Python.h'))
print(os.path.realpath(sys.executable))" 2>/dev/null && exit 0
done
exit 1
