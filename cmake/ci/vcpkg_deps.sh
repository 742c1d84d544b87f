#!/usr/bin/env bash
# cibuildwheel before-all (Linux manylinux_2_28 image, macOS): a vcpkg checkout in $VCPKG_ROOT
# (default ~/vcpkg); CMake's vcpkg toolchain then installs vcpkg.json's dependencies at configure
# time (CMakePresets.json wheel-*). macOS also gets Homebrew's libomp for OpenMP. On paper: not run here.
set -euo pipefail
VCPKG_ROOT="${VCPKG_ROOT:-$HOME/vcpkg}"
[ -x "$VCPKG_ROOT/vcpkg" ] || { git clone --depth 1 https://github.com/microsoft/vcpkg "$VCPKG_ROOT"; "$VCPKG_ROOT/bootstrap-vcpkg.sh" -disableMetrics; }
if [ "$(uname)" = Darwin ]; then brew install libomp; fi
if command -v yum >/dev/null; then yum install -y zip unzip tar curl git perl-IPC-Cmd; fi
