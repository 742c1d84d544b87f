# bodymodel: native core (C++17), its pybind11 module, and the test suite (CTest).
# Configure with Debian's CMake 3.25 (/usr/bin/cmake); the launcher ./bodymodel does it for you.
cmake_minimum_required(VERSION 3.18)
project(bodymodel LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_SOURCE_DIR}/cmake")

# BODYMODEL_TESTS=OFF builds the module alone (a wheel build: pyproject.toml / cibuildwheel, any
# CPython >= 3.11, no GoogleTest or Blender needed); SKBUILD is set by scikit-build-core.
if(SKBUILD)
  set(_tests_default OFF)
else()
  set(_tests_default ON)
endif()
option(BODYMODEL_TESTS "the CTest suite (GoogleTest, pytest, Blender) and the benchmarks" ${_tests_default})
# BODYMODEL_SANITIZE=ON: a tree of the core, the GoogleTest suite and the libFuzzer targets only,
# built with clang under AddressSanitizer + UndefinedBehaviorSanitizer (cmake/BodymodelSanitized.cmake).
# The main tree's CTest builds it once in build/sanitize (tests/native/sanitized.sh).
option(BODYMODEL_SANITIZE "core + GoogleTest + libFuzzer targets under ASan+UBSan (clang), nothing else" OFF)
# The interpreter we mean: the one Debian's Blender embeds (CPython 3.11).
if(NOT Python_EXECUTABLE AND NOT SKBUILD)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
if(BODYMODEL_SANITIZE)
  # no Python module in this tree; sanitizer and coverage flags on everything compiled here
  include(BodymodelSanitized)
  bodymodel_sanitize_flags()
  set(BODYMODEL_BLAS NONE CACHE STRING "" FORCE)  # Eigen's own kernels, instrumented like our code
elseif(BODYMODEL_TESTS)
  find_package(Python 3.11 EXACT REQUIRED COMPONENTS Interpreter Development.Module)
else()
  find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
endif()
if(NOT BODYMODEL_SANITIZE)
  find_package(pybind11 CONFIG REQUIRED)
endif()
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(embree 3 REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(OpenSubdiv 3.4 REQUIRED)  # cmake/FindOpenSubdiv.cmake (Debian's config is broken)
# BLAS for Eigen's large products (the PCA's Gram matrix): cmake/BodymodelBlas.cmake.
#   STATIC  OpenBLAS's static archive linked into the module (its run-time CPU dispatch picks
#           AVX2/AVX-512 kernels; only the BLAS objects are pulled in, so no libgfortran)
#   SHARED  the system's shared BLAS (Debian: libopenblas.so.0 + libgfortran; not redistributable)
#   NONE    Eigen's own kernels (plain x86-64: SSE2)
# `./bodymodel bench-blas` measures the PCA with each (bench/bench_blas.py).
set(BODYMODEL_BLAS STATIC CACHE STRING "BLAS behind Eigen's products: STATIC, SHARED or NONE")
set_property(CACHE BODYMODEL_BLAS PROPERTY STRINGS STATIC SHARED NONE)
include(BodymodelBlas)

# --- native core: pure arrays in, arrays out --------------------------------
file(GLOB BODYMODEL_CORE_SOURCES CONFIGURE_DEPENDS native/src/*.cpp)
add_library(bodymodel_core STATIC ${BODYMODEL_CORE_SOURCES})
target_include_directories(bodymodel_core PUBLIC native/include)
target_link_libraries(bodymodel_core PUBLIC Eigen3::Eigen embree OpenMP::OpenMP_CXX)
bodymodel_use_blas(bodymodel_core "${BODYMODEL_BLAS}")
target_link_libraries(bodymodel_core PRIVATE OpenSubdiv::osdCPU)
if(NOT MSVC)
  target_compile_options(bodymodel_core PRIVATE -Wall -Wextra)
endif()

if(BODYMODEL_SANITIZE)
  bodymodel_sanitized_targets()  # the GoogleTest suite and the fuzz targets against this core
  return()
endif()

# --- Python module (thin bindings) ------------------------------------------
file(GLOB BODYMODEL_BINDING_SOURCES CONFIGURE_DEPENDS native/python/*.cpp)
pybind11_add_module(_bodymodel_native ${BODYMODEL_BINDING_SOURCES})
target_link_libraries(_bodymodel_native PRIVATE bodymodel_core)
set_target_properties(_bodymodel_native PROPERTIES
  LIBRARY_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/python")
# A static BLAS stays private to the module (not exported, so it cannot interpose on Blender's).
if(CMAKE_SYSTEM_NAME STREQUAL "Linux")
  target_link_options(_bodymodel_native PRIVATE "LINKER:--exclude-libs,ALL")
endif()
if(SKBUILD)  # the wheel's root; cibuildwheel's repair step (auditwheel/delocate/delvewheel) bundles the libraries
  install(TARGETS _bodymodel_native LIBRARY DESTINATION . RUNTIME DESTINATION .)
endif()

# The same module for further CPython versions (cmake/BodymodelExtraPython.cmake): each entry of
# BODYMODEL_EXTRA_PYTHONS is an interpreter with pybind11 installed (the launcher passes
# build/venv-cp313/bin/python, CPython 3.13 for Blender 5.1+); the core library is shared, only
# the bindings are compiled again. Output: build/python-cpXY/_bodymodel_native.cpython-XY-*.so.
set(BODYMODEL_EXTRA_PYTHONS "" CACHE STRING "further Python interpreters (with pybind11) to build the module for")
include(BodymodelExtraPython)
foreach(_py IN LISTS BODYMODEL_EXTRA_PYTHONS)
  bodymodel_add_module_for_python("${_py}" "${BODYMODEL_BINDING_SOURCES}")
endforeach()

# Self-contained wheels (`./bodymodel build` runs addon/build_wheels.py after the build): every
# module above becomes build/wheels/bodymodel_native-<version>-cpXY-cpXY-manylinux_*.whl with
# Embree, OpenSubdiv, TBB and libgomp bundled beside it (auditwheel, $ORIGIN rpath).

if(NOT BODYMODEL_TESTS)
  return()
endif()

# --- benchmark: the PCA with each BLAS (bench/bench_blas.py; built only on demand) ---------
find_library(BODYMODEL_OPENBLAS_STATIC NAMES libopenblas.a PATH_SUFFIXES openblas-pthread openblas-openmp openblas)
set(_bench_blas NONE)
if(BODYMODEL_OPENBLAS_STATIC)
  list(APPEND _bench_blas STATIC)
endif()
foreach(_blas IN LISTS _bench_blas)
  string(TOLOWER "${_blas}" _name)
  add_executable(bodymodel_bench_pca_${_name} EXCLUDE_FROM_ALL bench/pca_blas.cpp native/src/pca.cpp native/src/blas_threads.cpp)
  target_include_directories(bodymodel_bench_pca_${_name} PRIVATE native/include)
  target_link_libraries(bodymodel_bench_pca_${_name} PRIVATE Eigen3::Eigen OpenMP::OpenMP_CXX)
  bodymodel_use_blas(bodymodel_bench_pca_${_name} ${_blas})
endforeach()

# --- benchmark: the surface fit's factorisation, supernodal vs simplicial (bench/bench_factorisation.py) ---
add_executable(bodymodel_bench_factorisation EXCLUDE_FROM_ALL bench/factorisation.cpp)
target_link_libraries(bodymodel_bench_factorisation PRIVATE bodymodel_core)

# --- tests ------------------------------------------------------------------
enable_testing()
set(BODYMODEL_PYTHONPATH "${CMAKE_CURRENT_SOURCE_DIR}/addon:${CMAKE_BINARY_DIR}/python")

find_package(GTest REQUIRED)
include(GoogleTest)
file(GLOB BODYMODEL_TEST_SOURCES CONFIGURE_DEPENDS native/tests/*.cpp)
if(BODYMODEL_TEST_SOURCES)
  add_executable(bodymodel_native_tests ${BODYMODEL_TEST_SOURCES})
  target_link_libraries(bodymodel_native_tests PRIVATE bodymodel_core GTest::gtest_main)
  gtest_discover_tests(bodymodel_native_tests TEST_PREFIX "native." DISCOVERY_TIMEOUT 60)
endif()

# --- the native core under ASan + UBSan, and its libFuzzer targets (tests/native/sanitized.sh) ---
# native.sanitized.build   clang builds build/sanitize once (core + GoogleTest + fuzz targets,
#                          cmake/BodymodelSanitized.cmake), incrementally afterwards
# native.sanitized.gtest   the whole GoogleTest suite, sanitized: any ASan/UBSan/LSan finding fails it
# native.fuzz.NAME         native/fuzz/fuzz_NAME.cpp for BODYMODEL_FUZZ_SECONDS (7 s each; with start-up and
#                          the leak check at exit under 60 s for the six) from its committed seeds
# native.fuzz.NAME.regressions  fuzz_NAME once on each committed crasher (native/fuzz/regressions/NAME;
#                          the entry exists where that folder has one)
# Skipped (77) where clang++ is not installed.
set(BODYMODEL_FUZZ_SECONDS 7 CACHE STRING "seconds each libFuzzer target runs in the test suite")
set(_sanitized "${CMAKE_CURRENT_SOURCE_DIR}/tests/native/sanitized.sh")
add_test(NAME native.sanitized.build COMMAND ${_sanitized} build ${CMAKE_BINARY_DIR})
set_tests_properties(native.sanitized.build PROPERTIES FIXTURES_SETUP sanitized TIMEOUT 2400)
add_test(NAME native.sanitized.gtest COMMAND ${_sanitized} gtest ${CMAKE_BINARY_DIR})
set(_sanitized_tests native.sanitized.gtest)
file(GLOB _fuzz_sources CONFIGURE_DEPENDS native/fuzz/fuzz_*.cpp)
foreach(_src IN LISTS _fuzz_sources)
  get_filename_component(_name "${_src}" NAME_WE)
  string(REGEX REPLACE "^fuzz_" "" _name "${_name}")
  add_test(NAME native.fuzz.${_name} COMMAND ${_sanitized} fuzz ${CMAKE_BINARY_DIR} ${_name} ${BODYMODEL_FUZZ_SECONDS})
  list(APPEND _sanitized_tests native.fuzz.${_name})
  file(GLOB _crashers CONFIGURE_DEPENDS native/fuzz/regressions/${_name}/*)
  if(_crashers)  # only where a crasher was committed
    add_test(NAME native.fuzz.${_name}.regressions COMMAND ${_sanitized} regressions ${CMAKE_BINARY_DIR} ${_name})
    list(APPEND _sanitized_tests native.fuzz.${_name}.regressions)
  endif()
endforeach()
set_tests_properties(native.sanitized.build ${_sanitized_tests} PROPERTIES SKIP_RETURN_CODE 77)
set_tests_properties(${_sanitized_tests} PROPERTIES FIXTURES_REQUIRED sanitized TIMEOUT 900)

add_test(NAME python.core
  COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests/python)
set_tests_properties(python.core PROPERTIES
  ENVIRONMENT "PYTHONPATH=${BODYMODEL_PYTHONPATH};BODYMODEL_BUILD_DIR=${CMAKE_BINARY_DIR}"
  TIMEOUT 1200)

# ==== Blender add-on tests (owner: addon; the only block of this file the addon branch edits) ====
# Both run tests/blender from the add-on zip built from this build's compiled module:
#   blender.3.4  Debian's Blender 3.4.1 (blender -b, embeds /usr/bin/python3 3.11)
#   blender.4.5  PyPI's bpy 4.5 LTS in <repo>/.venv-bpy (created once by tests/blender/bpy_venv.sh 4.5),
#                from the extension zip, Debian's Embree/OpenSubdiv/TBB/OpenBLAS hidden
#   blender.5.3  PyPI's bpy 5.3 (CPython 3.13) in <repo>/.venv-bpy5 (bpy_venv.sh 5.3), the same way;
#                skipped (77) without a cp313 wheel
# Each run writes its own zips into its temporary folder, so they may run in parallel (ctest -j).
#   blender.3.4.ui  Blender 3.4 with a window under Xvfb: panels draw, the modal job runs and ESC
#                   cancels (needs the Debian package xvfb; skipped without it)
# Exit code 77 = skipped (no blender binary / bpy not installable here / no xvfb-run).
add_test(NAME blender.3.4
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/blender/run_tests.sh blender)
add_test(NAME blender.4.5
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/blender/run_tests.sh bpy)
add_test(NAME blender.3.4.ui
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/blender/run_tests.sh ui)
add_test(NAME blender.5.3
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/blender/run_tests.sh bpy5)
set_tests_properties(blender.3.4 blender.4.5 blender.5.3 blender.3.4.ui PROPERTIES
  ENVIRONMENT "BODYMODEL_BUILD_DIR=${CMAKE_BINARY_DIR}"
  SKIP_RETURN_CODE 77
  TIMEOUT 2400)
# ==== end of the Blender add-on block ====

# A fresh clone's ctest -j has no timings yet and would start tests in the order above, leaving the
# longest (the sanitized build, ~7 CPU-minutes) for last: COST starts the long ones first (measured
# on the 2-core machine in a clean-clone run: sanitized build 949 s, python.core 493 s, blender.3.4
# 378 s, blender.4.5 164 s, blender.5.3 143 s, blender.3.4.ui 112 s; the rest under 40 s each).
set_tests_properties(native.sanitized.build PROPERTIES COST 950)
set_tests_properties(python.core PROPERTIES COST 490)
set_tests_properties(blender.3.4 PROPERTIES COST 380)
set_tests_properties(blender.4.5 PROPERTIES COST 160)
set_tests_properties(blender.5.3 PROPERTIES COST 140)
set_tests_properties(blender.3.4.ui PROPERTIES COST 110)
