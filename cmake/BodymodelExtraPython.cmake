# bodymodel_add_module_for_python(<python> <binding sources>): _bodymodel_native for another
# CPython (e.g. 3.13 for Blender 5.1+) in the same build, sharing the compiled core.
#
# pybind11_add_module is bound to the one Python that find_package(Python) found, so this target
# is made by hand the way pybind11 makes it: a MODULE library named _bodymodel_native with the
# interpreter's EXT_SUFFIX, hidden visibility, the interpreter's headers and *its* pybind11's
# headers (pip's pybind11; Debian's 2.10 predates CPython 3.13), not linked to libpython.
# Target: _bodymodel_native_cpXY; output: <build>/python-cpXY/.
function(bodymodel_add_module_for_python python sources)
  execute_process(
    COMMAND "${python}" -c "import sys, sysconfig, pybind11; print(f'cp{sys.version_info[0]}{sys.version_info[1]}'); print(sysconfig.get_paths()['include']); print(sysconfig.get_config_var('EXT_SUFFIX')); print(pybind11.get_include())"
    OUTPUT_VARIABLE out RESULT_VARIABLE rc ERROR_VARIABLE err OUTPUT_STRIP_TRAILING_WHITESPACE)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "BODYMODEL_EXTRA_PYTHONS: ${python} cannot report its headers and pybind11 "
      "(pip install pybind11 into it): ${err}")
  endif()
  string(REPLACE "\n" ";" out "${out}")
  list(GET out 0 tag)
  list(GET out 1 py_include)
  list(GET out 2 ext_suffix)
  list(GET out 3 pybind11_include)
  if(NOT EXISTS "${py_include}/Python.h")
    message(FATAL_ERROR "BODYMODEL_EXTRA_PYTHONS: ${python} has no Python.h in ${py_include}")
  endif()
  set(target _bodymodel_native_${tag})
  add_library(${target} MODULE ${sources})
  # pip's pybind11 first, so Debian's /usr/include/pybind11 is never picked for this target
  target_include_directories(${target} BEFORE PRIVATE "${pybind11_include}" "${py_include}")
  target_link_libraries(${target} PRIVATE bodymodel_core)
  target_link_options(${target} PRIVATE "LINKER:--exclude-libs,ALL")
  set_target_properties(${target} PROPERTIES
    OUTPUT_NAME _bodymodel_native PREFIX "" SUFFIX "${ext_suffix}"
    CXX_VISIBILITY_PRESET hidden VISIBILITY_INLINES_HIDDEN ON
    LIBRARY_OUTPUT_DIRECTORY "${CMAKE_BINARY_DIR}/python-${tag}")
  if(CMAKE_BUILD_TYPE MATCHES "Release|MinSizeRel")
    add_custom_command(TARGET ${target} POST_BUILD COMMAND ${CMAKE_STRIP} -x $<TARGET_FILE:${target}>)
  endif()
  message(STATUS "bodymodel: also building _bodymodel_native for ${tag} (${python})")
endfunction()
