#include "rewam/refine/drivable_field.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "rewam/core/error.h"

namespace rewam::refine {
namespace {

constexpr double kFar = 1e20;
// m: cells whose grid depth is within this of the boundary get the exact distance (at least 4 cells).
constexpr double kExactBand = 1.5;

// 1-D squared distance transform of f (Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled
// Functions").
void Dt1d(const std::vector<double>& f, std::vector<double>& d, std::vector<int>& v, std::vector<double>& z) {
  const int n = static_cast<int>(f.size());
  d.assign(n, 0.0);
  v.assign(n, 0);
  z.assign(n + 1, 0.0);
  int k = 0;
  v[0] = 0;
  z[0] = -std::numeric_limits<double>::infinity();
  z[1] = std::numeric_limits<double>::infinity();
  for (int q = 1; q < n; ++q) {
    double s = 0.0;
    while (true) {
      const int p = v[k];
      s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p));
      if (s <= z[k] && k > 0) {
        --k;
      } else {
        break;
      }
    }
    if (s <= z[k]) {  // k == 0 and the new parabola dominates everywhere
      v[0] = q;
      z[0] = -std::numeric_limits<double>::infinity();
      z[1] = std::numeric_limits<double>::infinity();
      continue;
    }
    ++k;
    v[k] = q;
    z[k] = s;
    z[k + 1] = std::numeric_limits<double>::infinity();
  }
  k = 0;
  for (int q = 0; q < n; ++q) {
    while (z[k + 1] < q) ++k;
    const double dq = q - v[k];
    d[q] = dq * dq + f[v[k]];
  }
}

// Squared distance (in cells) from every cell to the nearest cell where `target` is true.
// First along the columns: for a 0 / kFar input the 1-D transform is the squared distance to the nearest target
// in the column (kFar where the column has none), found here by a downward and an upward sweep over whole rows at
// a time (contiguous memory). Felzenszwalb's lower envelope gives the same squared integers; where a column has no
// target it gave kFar plus a rounding of dq^2, which is kFar or the next double or two, and every such value ends
// as "far" either way (>= kFar after the second pass). Then along the rows with the 1-D transform.
std::vector<double> SquaredDistance(const std::vector<char>& target, int cols, int rows) {
  std::vector<double> g(target.size());
  std::vector<int> last(static_cast<size_t>(cols), -1);  // per column: the row of the last target swept past
  for (int j = 0; j < rows; ++j) {  // down: the nearest target at or above
    const size_t row = static_cast<size_t>(j) * cols;
    for (int i = 0; i < cols; ++i) {
      int& t = last[static_cast<size_t>(i)];
      if (target[row + i]) t = j;
      g[row + i] = t < 0 ? kFar : static_cast<double>(j - t) * static_cast<double>(j - t);
    }
  }
  std::fill(last.begin(), last.end(), -1);
  for (int j = rows - 1; j >= 0; --j) {  // up: the nearest target at or below, if nearer
    const size_t row = static_cast<size_t>(j) * cols;
    for (int i = 0; i < cols; ++i) {
      int& t = last[static_cast<size_t>(i)];
      if (target[row + i]) t = j;
      if (t >= 0) g[row + i] = std::min(g[row + i], static_cast<double>(t - j) * static_cast<double>(t - j));
    }
  }
  std::vector<double> f, d, z;
  std::vector<int> v;
  f.resize(cols);
  for (int j = 0; j < rows; ++j) {
    for (int i = 0; i < cols; ++i) f[i] = g[static_cast<size_t>(j) * cols + i];
    Dt1d(f, d, v, z);
    for (int i = 0; i < cols; ++i) g[static_cast<size_t>(j) * cols + i] = d[i];
  }
  return g;
}

// Catmull-Rom weights for the 4 taps at -1, 0, 1, 2 for fraction t, and their first derivatives; the second
// derivatives only when ddw is given.
void CatmullRom(double t, double w[4], double dw[4], double ddw[4]) {
  const double t2 = t * t, t3 = t2 * t;
  w[0] = 0.5 * (-t3 + 2 * t2 - t);
  w[1] = 0.5 * (3 * t3 - 5 * t2 + 2);
  w[2] = 0.5 * (-3 * t3 + 4 * t2 + t);
  w[3] = 0.5 * (t3 - t2);
  dw[0] = 0.5 * (-3 * t2 + 4 * t - 1);
  dw[1] = 0.5 * (9 * t2 - 10 * t);
  dw[2] = 0.5 * (-9 * t2 + 8 * t + 1);
  dw[3] = 0.5 * (3 * t2 - 2 * t);
  if (ddw == nullptr) return;
  ddw[0] = 0.5 * (-6 * t + 4);
  ddw[1] = 0.5 * (18 * t - 10);
  ddw[2] = 0.5 * (-18 * t + 8);
  ddw[3] = 0.5 * (6 * t - 2);
}

// The union's boundary as segments of at most kMaxPiece metres: the parts of the polygons' edges that no other
// polygon covers. Each edge is cut into pieces of at most `probe` metres, and a piece is kept when the point just
// outside its midpoint (1e-6 m along the outward normal; rings are counter-clockwise) lies in no polygon, so a seam
// shared by two lanes and an edge inside another polygon are left out. Consecutive kept pieces of an edge are
// joined up to kMaxPiece (short segments keep the cells each one is splatted over few).
struct Segment {
  Vec2 a, b;
};
constexpr double kMaxPiece = 2.0;

std::vector<Segment> UnionBoundary(const std::vector<Polygon>& polygons, double probe) {
  std::vector<Segment> out;
  for (const Polygon& polygon : polygons) {
    const auto& ring = polygon.Ring();
    const size_t n = ring.size();
    if (n < 3) continue;
    for (size_t e = 0; e < n; ++e) {
      const Vec2& a = ring[e];
      const Vec2& c = ring[(e + 1) % n];
      const Vec2 d = c - a;
      const double len = d.norm();
      if (!(len > 0.0)) continue;
      const Vec2 outward(d.y() / len, -d.x() / len);
      const int pieces = std::max(1, static_cast<int>(std::ceil(len / probe)));
      bool open = false;  // the last segment of `out` belongs to this edge and can grow
      for (int k = 0; k < pieces; ++k) {
        const double t0 = static_cast<double>(k) / pieces, t1 = static_cast<double>(k + 1) / pieces;
        const Vec2 q = a + 0.5 * (t0 + t1) * d + 1e-6 * outward;
        const bool covered = std::any_of(polygons.begin(), polygons.end(), [&](const Polygon& o) {
          return &o != &polygon && o.Contains(q);
        });
        if (covered) {
          open = false;
          continue;
        }
        const Vec2 p0 = a + t0 * d, p1 = a + t1 * d;
        if (open && (out.back().b - out.back().a).norm() + (p1 - p0).norm() <= kMaxPiece) {
          out.back().b = p1;
        } else {
          out.push_back({p0, p1});
          open = true;
        }
      }
    }
  }
  return out;
}

}  // namespace

DrivableField DrivableField::Build(const std::vector<Polygon>& polygons, const Eigen::AlignedBox2d& window,
                                   double cell, double padding) {
  if (!(cell > 0.0) || !std::isfinite(cell)) throw Error("DrivableField: cell must be positive");
  if (window.isEmpty()) throw Error("DrivableField: window is empty");
  if (!(padding >= 0.0)) throw Error("DrivableField: padding must be >= 0");
  DrivableField field;
  field.cell_ = cell;
  const Eigen::Vector2d lo = window.min() - Eigen::Vector2d::Constant(padding);
  const Eigen::Vector2d hi = window.max() + Eigen::Vector2d::Constant(padding);
  const double cols_d = std::ceil((hi.x() - lo.x()) / cell) + 1;
  const double rows_d = std::ceil((hi.y() - lo.y()) / cell) + 1;
  if (cols_d * rows_d > 4e6) throw Error("DrivableField: window too large for the cell size");
  field.cols_ = static_cast<int>(cols_d);
  field.rows_ = static_cast<int>(rows_d);
  field.origin_ = lo;
  const int cols = field.cols_, rows = field.rows_;

  // Scan-line rasterisation: for each row, crossings of each polygon's edges with y = row centre; even-odd
  // fill per polygon, OR over polygons (union).
  std::vector<char> inside(static_cast<size_t>(cols) * rows, 0);
  std::vector<double> xs;
  for (const Polygon& polygon : polygons) {
    const auto& ring = polygon.Ring();
    const size_t n = ring.size();
    if (n < 3) continue;
    const Eigen::AlignedBox2d b = polygon.Bounds();
    const int j0 = std::max(0, static_cast<int>(std::floor((b.min().y() - lo.y()) / cell)));
    const int j1 = std::min(rows - 1, static_cast<int>(std::ceil((b.max().y() - lo.y()) / cell)));
    for (int j = j0; j <= j1; ++j) {
      const double y = lo.y() + j * cell;
      xs.clear();
      for (size_t e = 0; e < n; ++e) {
        const Vec2& a = ring[e];
        const Vec2& c = ring[(e + 1) % n];
        if (a == c) continue;
        if ((a.y() <= y && c.y() > y) || (c.y() <= y && a.y() > y)) {
          xs.push_back(a.x() + (y - a.y()) * (c.x() - a.x()) / (c.y() - a.y()));
        }
      }
      std::sort(xs.begin(), xs.end());
      for (size_t q = 0; q + 1 < xs.size(); q += 2) {
        const int i0 = std::max(0, static_cast<int>(std::ceil((xs[q] - lo.x()) / cell)));
        const int i1 = std::min(cols - 1, static_cast<int>(std::floor((xs[q + 1] - lo.x()) / cell)));
        for (int i = i0; i <= i1; ++i) inside[static_cast<size_t>(j) * cols + i] = 1;
      }
    }
  }
  std::vector<char> outside(inside.size());
  for (size_t i = 0; i < inside.size(); ++i) outside[i] = inside[i] ? 0 : 1;
  const std::vector<double> to_outside = SquaredDistance(outside, cols, rows);
  const std::vector<double> to_inside = SquaredDistance(inside, cols, rows);
  field.values_.resize(inside.size());
  for (size_t i = 0; i < inside.size(); ++i) {
    // The boundary lies half a cell between an inside and an outside cell centre.
    if (inside[i]) {
      const double d = to_outside[i] >= kFar ? 1e3 : std::sqrt(to_outside[i]);
      field.values_[i] = (d - 0.5) * cell;
    } else {
      const double d = to_inside[i] >= kFar ? 1e3 : std::sqrt(to_inside[i]);
      field.values_[i] = -(d - 0.5) * cell;
    }
  }
  // Near the boundary the grid values above are off by up to about half a cell (the boundary can lie anywhere
  // between an inside and an outside cell centre), which is more than the refiner's drivable margin (0.1 m at
  // 0.25 m cells). Cells within kExactBand of the boundary take the exact distance to the union's boundary
  // instead, signed by the (exact) inside test of their centre: the smooth field then follows the boundary to
  // the interpolation error (DrivableFieldTest).
  const double band = std::max(kExactBand, 4.0 * cell);
  const double reach = band + cell;  // covers the grid values' error
  std::vector<double> exact(inside.size(), kFar);
  for (const Segment& s : UnionBoundary(polygons, 0.5 * cell)) {
    const double x0 = std::min(s.a.x(), s.b.x()) - reach, x1 = std::max(s.a.x(), s.b.x()) + reach;
    const double y0 = std::min(s.a.y(), s.b.y()) - reach, y1 = std::max(s.a.y(), s.b.y()) + reach;
    const int i0 = std::max(0, static_cast<int>(std::ceil((x0 - lo.x()) / cell)));
    const int i1 = std::min(cols - 1, static_cast<int>(std::floor((x1 - lo.x()) / cell)));
    const int j0 = std::max(0, static_cast<int>(std::ceil((y0 - lo.y()) / cell)));
    const int j1 = std::min(rows - 1, static_cast<int>(std::floor((y1 - lo.y()) / cell)));
    for (int j = j0; j <= j1; ++j) {
      for (int i = i0; i <= i1; ++i) {
        const size_t k = static_cast<size_t>(j) * cols + i;
        if (std::abs(field.values_[k]) > band) continue;
        exact[k] = std::min(exact[k], PointSegmentDistance(lo + Vec2(i * cell, j * cell), s.a, s.b));
      }
    }
  }
  for (size_t k = 0; k < exact.size(); ++k) {
    if (exact[k] < kFar) field.values_[k] = inside[k] ? exact[k] : -exact[k];
  }
  return field;
}

double DrivableField::At(int i, int j) const {
  i = std::clamp(i, 0, cols_ - 1);
  j = std::clamp(j, 0, rows_ - 1);
  return values_[static_cast<size_t>(j) * cols_ + i];
}

double DrivableField::Depth(const Vec2& p, Vec2* gradient, Eigen::Matrix2d* hessian) const {
  if (hessian != nullptr) hessian->setZero();
  if (Empty()) {
    if (gradient != nullptr) *gradient = Vec2::Zero();
    return -1e3;
  }
  // Outside the window: clamp to the border and subtract the distance to it.
  const double gx_raw = (p.x() - origin_.x()) / cell_;
  const double gy_raw = (p.y() - origin_.y()) / cell_;
  const double gx = std::clamp(gx_raw, 0.0, cols_ - 1.0);
  const double gy = std::clamp(gy_raw, 0.0, rows_ - 1.0);
  const double ox = (gx_raw - gx) * cell_, oy = (gy_raw - gy) * cell_;
  const double out = ox == 0.0 && oy == 0.0 ? 0.0 : std::hypot(ox, oy);
  const int i0 = std::min(static_cast<int>(std::floor(gx)), cols_ - 2 < 0 ? 0 : cols_ - 2);
  const int j0 = std::min(static_cast<int>(std::floor(gy)), rows_ - 2 < 0 ? 0 : rows_ - 2);
  const bool second = hessian != nullptr;
  double wx[4], dwx[4], ddwx[4], wy[4], dwy[4], ddwy[4];
  CatmullRom(gx - i0, wx, dwx, second ? ddwx : nullptr);
  CatmullRom(gy - j0, wy, dwy, second ? ddwy : nullptr);
  // The 4 x 4 stencil; read directly when it lies inside the grid (the usual case), clamped through At otherwise.
  double stencil[4][4];
  if (i0 >= 1 && i0 + 2 < cols_ && j0 >= 1 && j0 + 2 < rows_) {
    for (int b = 0; b < 4; ++b) {
      const double* row = values_.data() + static_cast<size_t>(j0 - 1 + b) * cols_ + (i0 - 1);
      for (int a = 0; a < 4; ++a) stencil[b][a] = row[a];
    }
  } else {
    for (int b = 0; b < 4; ++b) {
      for (int a = 0; a < 4; ++a) stencil[b][a] = At(i0 - 1 + a, j0 - 1 + b);
    }
  }
  // Separable: first along x per stencil row (value and x derivatives), then along y.
  double r[4], dr[4], ddr[4] = {0.0, 0.0, 0.0, 0.0};
  for (int b = 0; b < 4; ++b) {
    const double* f = stencil[b];
    r[b] = wx[0] * f[0] + wx[1] * f[1] + wx[2] * f[2] + wx[3] * f[3];
    dr[b] = dwx[0] * f[0] + dwx[1] * f[1] + dwx[2] * f[2] + dwx[3] * f[3];
    if (second) ddr[b] = ddwx[0] * f[0] + ddwx[1] * f[1] + ddwx[2] * f[2] + ddwx[3] * f[3];
  }
  double v = 0.0, dvx = 0.0, dvy = 0.0, hxx = 0.0, hxy = 0.0, hyy = 0.0;
  for (int b = 0; b < 4; ++b) {
    v += wy[b] * r[b];
    dvx += wy[b] * dr[b];
    dvy += dwy[b] * r[b];
    if (second) {
      hxx += wy[b] * ddr[b];
      hxy += dwy[b] * dr[b];
      hyy += ddwy[b] * r[b];
    }
  }
  const bool clamped_x = gx_raw != gx, clamped_y = gy_raw != gy;
  if (hessian != nullptr && !clamped_x && !clamped_y) {
    const double c2 = cell_ * cell_;
    *hessian << hxx / c2, hxy / c2, hxy / c2, hyy / c2;
  }
  if (gradient != nullptr) {
    if (out > 0.0) {
      *gradient = Vec2(clamped_x ? -ox / out : dvx / cell_, clamped_y ? -oy / out : dvy / cell_);
    } else {
      *gradient = Vec2(dvx / cell_, dvy / cell_);
    }
  }
  return v - out;
}

}  // namespace rewam::refine
