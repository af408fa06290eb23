#include <pybind11/pybind11.h>
namespace py = pybind11;
namespace telehaptic::bindings {
void bind_hunt_crossley(py::module_& m) { (void)m; }
}
