// One bind_<capability>() per file in native/python/. bind_all() calls each;
// add yours to bind_all.cpp.
#pragma once
#include <pybind11/pybind11.h>

namespace bodymodel::python {
void bind_all(pybind11::module_& m);
}
