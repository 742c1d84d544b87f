# FindOpenSubdiv: the OpenSubdiv CPU library as the imported target OpenSubdiv::osdCPU.
#
# Debian 12's libosd-dev ships a CMake config that references the static libosdCPU.a, which the
# package does not contain, so find_package(OpenSubdiv CONFIG) fails. This module looks for the
# headers (opensubdiv/far/topologyRefiner.h) and the shared library osdCPU instead.
#
# Result: OpenSubdiv_FOUND, OpenSubdiv_INCLUDE_DIR, OpenSubdiv_LIBRARY, OpenSubdiv_VERSION and the
# target OpenSubdiv::osdCPU. Hints: OpenSubdiv_ROOT or the cache variables above.
find_path(OpenSubdiv_INCLUDE_DIR NAMES opensubdiv/far/topologyRefiner.h)
find_library(OpenSubdiv_LIBRARY NAMES osdCPU)

if(OpenSubdiv_INCLUDE_DIR AND EXISTS "${OpenSubdiv_INCLUDE_DIR}/opensubdiv/version.h")
  file(STRINGS "${OpenSubdiv_INCLUDE_DIR}/opensubdiv/version.h" _osd_version_lines
       REGEX "#define OPENSUBDIV_VERSION_(MAJOR|MINOR|PATCH) ")
  foreach(_part MAJOR MINOR PATCH)
    string(REGEX REPLACE ".*OPENSUBDIV_VERSION_${_part} ([0-9]+).*" "\\1" _osd_${_part} "${_osd_version_lines}")
  endforeach()
  set(OpenSubdiv_VERSION "${_osd_MAJOR}.${_osd_MINOR}.${_osd_PATCH}")
endif()

include(FindPackageHandleStandardArgs)
find_package_handle_standard_args(OpenSubdiv
  REQUIRED_VARS OpenSubdiv_LIBRARY OpenSubdiv_INCLUDE_DIR
  VERSION_VAR OpenSubdiv_VERSION)

if(OpenSubdiv_FOUND AND NOT TARGET OpenSubdiv::osdCPU)
  add_library(OpenSubdiv::osdCPU UNKNOWN IMPORTED)
  set_target_properties(OpenSubdiv::osdCPU PROPERTIES
    IMPORTED_LOCATION "${OpenSubdiv_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${OpenSubdiv_INCLUDE_DIR}")
endif()
mark_as_advanced(OpenSubdiv_INCLUDE_DIR OpenSubdiv_LIBRARY)
