# bodymodel_use_blas(<target> STATIC|SHARED|NONE): the BLAS behind Eigen's large products.
#
# STATIC links OpenBLAS's static archive (Debian: libopenblas.a of libopenblas0-pthread, built
# with DYNAMIC_ARCH, so its kernels are chosen for the CPU at run time). Eigen only calls BLAS
# level-3 routines (no LAPACK), so none of OpenBLAS's Fortran objects are pulled in and the
# module needs no libgfortran. Result variable: BODYMODEL_BLAS_LIBRARY (what was linked).
# Where the BLAS is OpenBLAS, BODYMODEL_OPENBLAS is defined: native/src/blas_threads.cpp then sets
# its thread count per entry point (one thread in the fits, all in the PCA).
function(bodymodel_use_blas target mode)
  string(TOUPPER "${mode}" mode)
  if(mode STREQUAL "NONE")
    set(BODYMODEL_BLAS_LIBRARY "Eigen's own kernels" PARENT_SCOPE)
    return()
  elseif(mode STREQUAL "STATIC")
    set(names libopenblas.a)
    if(WIN32)
      list(APPEND names openblas)  # vcpkg's static triplet: openblas.lib
    endif()
    find_library(BODYMODEL_OPENBLAS_STATIC NAMES ${names} PATH_SUFFIXES openblas-pthread openblas-openmp openblas)
    if(NOT BODYMODEL_OPENBLAS_STATIC)
      message(FATAL_ERROR "BODYMODEL_BLAS=STATIC needs OpenBLAS's static archive libopenblas.a "
        "(Debian package libopenblas-dev); set BODYMODEL_OPENBLAS_STATIC to it, or configure with "
        "-DBODYMODEL_BLAS=NONE for Eigen's own kernels.")
    endif()
    find_package(Threads REQUIRED)
    target_link_libraries(${target} PUBLIC "${BODYMODEL_OPENBLAS_STATIC}" Threads::Threads)
    if(UNIX)
      target_link_libraries(${target} PUBLIC m)
    endif()
    set(lib "${BODYMODEL_OPENBLAS_STATIC}")
    target_compile_definitions(${target} PUBLIC BODYMODEL_OPENBLAS)
  elseif(mode STREQUAL "SHARED")
    find_package(BLAS REQUIRED)
    target_link_libraries(${target} PUBLIC BLAS::BLAS)
    set(lib "${BLAS_LIBRARIES}")
    if(BLAS_LIBRARIES MATCHES "openblas")
      target_compile_definitions(${target} PUBLIC BODYMODEL_OPENBLAS)
    endif()
  else()
    message(FATAL_ERROR "BODYMODEL_BLAS must be STATIC, SHARED or NONE, not '${mode}'.")
  endif()
  target_compile_definitions(${target} PUBLIC EIGEN_USE_BLAS)
  set(BODYMODEL_BLAS_LIBRARY "${lib}" PARENT_SCOPE)
endfunction()
