# The sanitized tree (BODYMODEL_SANITIZE=ON): the native core, the GoogleTest suite and the
# libFuzzer targets, compiled with clang under AddressSanitizer + UndefinedBehaviorSanitizer.
# tests/native/sanitized.sh configures it once in build/sanitize (build type "Sanitize") and the
# main tree's CTest runs it (native.sanitized.*, native.fuzz.*).
#
#   -fsanitize=address,undefined     heap/stack/global overflows, use after free, leaks (LSan);
#                                    signed overflow, bad shifts, misaligned or null access, ...
#   -fno-sanitize-recover=all        the first UBSan finding ends the process with an error, so it
#                                    fails its test (UBSan would otherwise print and go on)
#   -fsanitize=fuzzer-no-link        libFuzzer's coverage counters in everything compiled here; the
#                                    fuzz targets link libFuzzer's main (-fsanitize=fuzzer), the
#                                    GoogleTest binary does not (the ASan runtime has the hooks)
#   no NDEBUG                        Eigen's own index and size assertions stay on
# Third-party libraries (Embree, TBB, OpenSubdiv, GoogleTest, libomp) are Debian's, not
# instrumented; their allocations are still seen by LSan (tests/native/lsan.supp names the ones
# that are theirs).

macro(bodymodel_sanitize_flags)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "BODYMODEL_SANITIZE needs clang (libFuzzer): configure with CXX=clang++ "
      "(Debian packages clang, libclang-rt-14-dev, libomp-14-dev).")
  endif()
  set(CMAKE_CXX_FLAGS_SANITIZE "-O1 -g -fno-omit-frame-pointer" CACHE STRING "" FORCE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=all -fsanitize=fuzzer-no-link)
  add_link_options(-fsanitize=address,undefined)
endmacro()

function(bodymodel_sanitized_targets)
  find_package(GTest REQUIRED)
  file(GLOB tests CONFIGURE_DEPENDS "${PROJECT_SOURCE_DIR}/native/tests/*.cpp")
  add_executable(bodymodel_native_tests ${tests})
  target_link_libraries(bodymodel_native_tests PRIVATE bodymodel_core GTest::gtest_main)

  # one libFuzzer binary per native/fuzz/fuzz_<name>.cpp
  file(GLOB targets CONFIGURE_DEPENDS "${PROJECT_SOURCE_DIR}/native/fuzz/fuzz_*.cpp")
  foreach(src IN LISTS targets)
    get_filename_component(name "${src}" NAME_WE)
    add_executable(${name} "${src}")
    target_include_directories(${name} PRIVATE "${PROJECT_SOURCE_DIR}/native/fuzz")
    target_link_libraries(${name} PRIVATE bodymodel_core)
    target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  endforeach()
endfunction()
