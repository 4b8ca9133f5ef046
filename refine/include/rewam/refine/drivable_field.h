// rewam/refine/drivable_field.h: a smooth signed distance field of the drivable area, built once per scene.
//
// Construction (hand-written: no installed C++ library offers a Euclidean distance transform; OpenCV is not a
// project dependency):
//   1. a grid of cell size h over a window, each cell centre marked inside/outside the union of the drivable
//   polygons
//      by even-odd scan-line rasterisation (exact for the union: a cell is inside when any polygon contains
//      it);
//   2. the exact squared Euclidean distance transform (Felzenszwalb & Huttenlocher 2012, separable lower
//   envelope of
//      parabolas) of the inside cells and of the outside cells;
//   3. d(cell) = dist_to_outside - dist_to_inside - h/2 sign corrections (d > 0 inside, d < 0 outside, so d
//   is the
//      "depth" inside the drivable area: d = -SignedDistance of geometry.h, up to the grid resolution).
//   4. cells within 1.5 m (at least 4 cells) of the boundary by that estimate take the exact distance to the
//      union's boundary instead (the polygons' edges less the parts another polygon covers, such as the seam
//      between two lanes), signed by step 1: step 3 alone is off by up to half a cell wherever the boundary
//      falls between cell centres, which is more than the refiner's 0.1 m drivable margin at 0.25 m cells.
// Evaluation: Catmull-Rom bicubic convolution over the 4 x 4 neighbouring cells, which is C1 (continuous
// value and gradient) and reproduces linear fields exactly; outside the window the nearest border value is
// used minus the distance to the window (so the field keeps decreasing away from the window). Within 1 m of the
// boundary the field is exact (to 1e-4 m) along straight edges, and off by up to about 0.08 m on the medial
// axis near a corner (where two edges are equally near), overestimating the depth by at most 0.05 m there
// (DrivableFieldTest.IsExactNearTheBoundary, 0.25 m cells); deeper inside and further outside, by up to a cell.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "rewam/core/geometry.h"

namespace rewam::refine {

class DrivableField {
 public:
  DrivableField() = default;
  // Field of the union of `polygons` over `window` (grown by `padding` metres) at cell size `cell`. Throws
  // rewam::Error when cell <= 0, the window is empty or would exceed 4e6 cells.
  [[nodiscard]] static DrivableField Build(const std::vector<Polygon>& polygons,
                                           const Eigen::AlignedBox2d& window, double cell = 0.2,
                                           double padding = 10.0);

  [[nodiscard]] bool Empty() const { return values_.empty(); }
  [[nodiscard]] double cell() const { return cell_; }
  [[nodiscard]] int cols() const { return cols_; }
  [[nodiscard]] int rows() const { return rows_; }
  [[nodiscard]] const Eigen::Vector2d& origin() const { return origin_; }  // centre of cell (0, 0)
  // Raw grid value of cell (i = column, j = row), clamped to the grid.
  [[nodiscard]] double At(int i, int j) const;
  // Smooth depth d(p) (> 0 inside) and its gradient.
  [[nodiscard]] double Depth(const Vec2& p, Vec2* gradient = nullptr,
                             Eigen::Matrix2d* hessian = nullptr) const;

 private:
  double cell_ = 0.2;
  int cols_ = 0, rows_ = 0;
  Eigen::Vector2d origin_ = Eigen::Vector2d::Zero();
  std::vector<double> values_;  // row-major, rows_ x cols_
};

}  // namespace rewam::refine
