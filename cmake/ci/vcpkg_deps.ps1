# cibuildwheel before-all on Windows: a vcpkg checkout in $env:VCPKG_ROOT (default C:\vcpkg); CMake's
# vcpkg toolchain installs vcpkg.json's dependencies at configure time. On paper: not run here.
if (-not $env:VCPKG_ROOT) { $env:VCPKG_ROOT = "C:\vcpkg" }
if (-not (Test-Path "$env:VCPKG_ROOT\vcpkg.exe")) {
  git clone --depth 1 https://github.com/microsoft/vcpkg $env:VCPKG_ROOT
  & "$env:VCPKG_ROOT\bootstrap-vcpkg.bat" -disableMetrics
}
