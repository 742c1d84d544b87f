// The compiled module _bodymodel_native. Each capability binds itself in its own
// bind_<capability>.cpp; this file only creates the module and the error types.
#include <pybind11/pybind11.h>

#include "bodymodel/errors.hpp"
#include "bindings.hpp"

namespace py = pybind11;

PYBIND11_MODULE(_bodymodel_native, m) {
  m.doc() = "bodymodel native core: TPS, normals, Embree ray casting, correspondence, PCA";
  static py::exception<bodymodel::NumericalError> native_error(m, "NativeError", PyExc_RuntimeError);
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const bodymodel::InvalidInput& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    } catch (const bodymodel::NumericalError& e) {
      native_error(e.what());
    }
  });
  bodymodel::python::bind_all(m);
  // what the module was compiled with: pybind11 before 2.12 calls NumPy 1's C API table, which
  // NumPy 2 changed (bodymodel.core.native refuses that pair with a sentence instead of a crash)
  m.attr("pybind11_version") = PYBIND11_TOSTRING(PYBIND11_VERSION_MAJOR) "." PYBIND11_TOSTRING(
      PYBIND11_VERSION_MINOR) "." PYBIND11_TOSTRING(PYBIND11_VERSION_PATCH);
}
