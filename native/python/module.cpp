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
}
