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

# The interpreter we mean: the one Debian's Blender embeds (CPython 3.11).
if(NOT Python_EXECUTABLE)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python 3.11 EXACT REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(embree 3 REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)
# Eigen hands its large products (the PCA's Gram matrix) to the system BLAS (Debian: OpenBLAS,
# which picks AVX2/AVX-512 kernels at run time), so the module stays built for plain x86-64.
find_package(BLAS REQUIRED)
find_package(OpenSubdiv 3.4 REQUIRED)  # cmake/FindOpenSubdiv.cmake (Debian's config is broken)

# --- native core: pure arrays in, arrays out --------------------------------
file(GLOB BODYMODEL_CORE_SOURCES CONFIGURE_DEPENDS native/src/*.cpp)
add_library(bodymodel_core STATIC ${BODYMODEL_CORE_SOURCES})
target_include_directories(bodymodel_core PUBLIC native/include)
target_link_libraries(bodymodel_core PUBLIC Eigen3::Eigen embree OpenMP::OpenMP_CXX BLAS::BLAS)
target_compile_definitions(bodymodel_core PUBLIC EIGEN_USE_BLAS)
target_link_libraries(bodymodel_core PRIVATE OpenSubdiv::osdCPU)
target_compile_options(bodymodel_core PRIVATE -Wall -Wextra)

# --- Python module (thin bindings) ------------------------------------------
file(GLOB BODYMODEL_BINDING_SOURCES CONFIGURE_DEPENDS native/python/*.cpp)
pybind11_add_module(_bodymodel_native ${BODYMODEL_BINDING_SOURCES})
target_link_libraries(_bodymodel_native PRIVATE bodymodel_core)
set_target_properties(_bodymodel_native PROPERTIES
  LIBRARY_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/python")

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

add_test(NAME python.core
  COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${CMAKE_CURRENT_SOURCE_DIR}/tests/python)
set_tests_properties(python.core PROPERTIES
  ENVIRONMENT "PYTHONPATH=${BODYMODEL_PYTHONPATH};BODYMODEL_BUILD_DIR=${CMAKE_BINARY_DIR}"
  TIMEOUT 1200)

# ==== Blender add-on tests (owner: addon; the only block of this file the addon branch edits) ====
# Both run tests/blender from the add-on zip built from this build's compiled module:
#   blender.3.4  Debian's Blender 3.4.1 (blender -b, embeds /usr/bin/python3 3.11)
#   blender.4.5  PyPI's bpy 4.5 LTS in <repo>/.venv-bpy (created once by tests/blender/bpy_venv.sh)
#   blender.3.4.ui  Blender 3.4 with a window under Xvfb: panels draw, the modal job runs and ESC
#                   cancels (needs the Debian package xvfb; skipped without it)
# Exit code 77 = skipped (no blender binary / bpy not installable here / no xvfb-run).
add_test(NAME blender.3.4
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/blender/run_tests.sh blender)
add_test(NAME blender.4.5
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/blender/run_tests.sh bpy)
add_test(NAME blender.3.4.ui
  COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/tests/blender/run_tests.sh ui)
set_tests_properties(blender.3.4 blender.4.5 blender.3.4.ui PROPERTIES
  ENVIRONMENT "BODYMODEL_BUILD_DIR=${CMAKE_BINARY_DIR}"
  SKIP_RETURN_CODE 77
  RESOURCE_LOCK bodymodel_addon_zip
  TIMEOUT 1800)
# ==== end of the Blender add-on block ====
