// bindings_cli/python/module.cc: the `rewam` Python module (bindings.h states the conventions).
#include "bindings.h"
#include "rewam/core/error.h"

PYBIND11_MODULE(rewam, m) {
  namespace py = rewam::py;
  m.doc() =
      "rewam: interactive motion planning with solver-backed refinement, from Python.\n\n"
      "Scenes (read_scenes, write_scenes, import_commonroad, Scene), the refiner (refine, refine_set, verify, "
      "RefineOptions, InitialState, backends), NAVSIM's PDM Score (score, PdmsEvaluator) and the ReWAM planner "
      "(Planner). Arrays are float64 NumPy arrays; poses are (x, y, heading) rows in the scene frame (the ego's rear "
      "axle at t = 0). Bad input raises rewam.Error, a ValueError, with the library's message naming the field.";
  m.attr("__version__") = REWAM_PY_VERSION;
  pybind11::register_exception<rewam::Error>(m, "Error", PyExc_ValueError);
  py::BindScenes(m);
  py::BindRefiner(m);
  py::BindPdms(m);
  py::BindPlanner(m);
}
