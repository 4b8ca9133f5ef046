// bindings_cli/python/bindings.h: the pieces of the `rewam` Python module (pybind11) and their NumPy converters.
//
// Conventions of every binding:
//   arrays in:  anything NumPy can cast to float64, of the documented shape; a wrong shape or a non-finite value
//               raises rewam.Error (a ValueError) naming the argument, the shape expected and the row.
//   arrays out: fresh float64 arrays (copies, never views of C++ memory).
//   errors:     rewam::Error from the library becomes rewam.Error (subclass of ValueError) with the same message.
//   threads:    every call that refines, scores or plans runs with the GIL released (py::gil_scoped_release), on
//               inputs converted before and outputs converted after.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <array>
#include <string>
#include <vector>

#include "rewam/core/eval/comfort.h"
#include "rewam/core/eval/pdms.h"
#include "rewam/core/geometry.h"
#include "rewam/core/scene.h"
#include "rewam/core/trajectory.h"
#include "rewam/refine/refiner.h"

namespace rewam::py {

namespace pyb = pybind11;
using Array = pyb::array_t<double, pyb::array::c_style | pyb::array::forcecast>;

// `obj` as a C-contiguous float64 array of shape (rows, cols) (rows < 0: any number, at least min_rows), every
// value finite. Throws rewam::Error naming `what` otherwise.
[[nodiscard]] Array CheckedMatrix(const pyb::handle& obj, pyb::ssize_t cols, const std::string& what,
                                  pyb::ssize_t rows = -1, pyb::ssize_t min_rows = 1);
// An (N, 3) array of (x, y, heading) rows as poses (CheckedMatrix's checks).
[[nodiscard]] std::vector<Pose2> PosesFromArray(const pyb::handle& obj, const std::string& what,
                                                pyb::ssize_t rows = -1);
// A finite float (rewam::Error naming `what` otherwise).
[[nodiscard]] double FiniteValue(const pyb::handle& obj, const std::string& what);

[[nodiscard]] pyb::array_t<double> NewMatrix(pyb::ssize_t rows, pyb::ssize_t cols);
// An (items.size(), Cols) float64 array whose row i is row(items[i]) (a std::array<double, Cols>).
template <size_t Cols, class Items, class Row>
[[nodiscard]] pyb::array_t<double> RowsToArray(const Items& items, Row row) {
  auto a = NewMatrix(static_cast<pyb::ssize_t>(items.size()), static_cast<pyb::ssize_t>(Cols));
  double* d = a.mutable_data();
  for (const auto& item : items) {
    const std::array<double, Cols> values = row(item);
    for (size_t c = 0; c < Cols; ++c) *d++ = values[c];
  }
  return a;
}
// Writes poses as consecutive (x, y, heading) triples from dst on; returns the end.
double* WritePoses(double* dst, const std::vector<Pose2>& poses);
[[nodiscard]] pyb::array_t<double> PosesToArray(const std::vector<Pose2>& poses);       // (N, 3)
[[nodiscard]] pyb::array_t<double> PointsToArray(const std::vector<Vec2>& points);      // (N, 2)
[[nodiscard]] pyb::array_t<double> TrajectoryToArray(const Trajectory& trajectory);     // (N, 4): t, x, y, heading
// (N, 7): t, x, y, heading, vx, vy, acceleration (NaN when unknown).
[[nodiscard]] pyb::array_t<double> StatesToArray(const std::vector<ObjectState>& states);
// {check name: {"pass": bool, "extreme": float}} and "comfortable".
[[nodiscard]] pyb::dict ComfortDict(const eval::ComfortResult& comfort);
// Every sub-score, the first collision and TTC steps, the comfort detail and "reasons": {sub-score: why it is
// below 1} for each sub-score that is (NC and DDC: 0.5 or 0; the others 0).
[[nodiscard]] pyb::dict SubScoresDict(const eval::SubScores& scores, bool extended);

// A refiner result as the dict refine() returns (py_refine.cc documents the keys).
[[nodiscard]] pyb::dict RefineResultDict(const refine::RefineResult& result);

void BindScenes(pyb::module_& m);
void BindRefiner(pyb::module_& m);
void BindPdms(pyb::module_& m);
void BindPlanner(pyb::module_& m);

}  // namespace rewam::py
