// Box-box distance accuracy of FCL 0.7's two GJK solvers on separated 2D-embedded boxes vs the exact 2D distance.
#include <fcl/fcl.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <random>
using V2 = std::array<double, 2>;
static std::array<V2, 4> Corners(double cx, double cy, double h, double l, double w) {
  double c = std::cos(h), s = std::sin(h);
  std::array<V2, 4> r;
  const double sx[4] = {1, -1, -1, 1}, sy[4] = {1, 1, -1, -1};
  for (int i = 0; i < 4; ++i)
    r[i] = {cx + c * sx[i] * l / 2 - s * sy[i] * w / 2, cy + s * sx[i] * l / 2 + c * sy[i] * w / 2};
  return r;
}
static double SegDist(V2 p, V2 a, V2 b) {
  double dx = b[0] - a[0], dy = b[1] - a[1];
  double t = ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy);
  t = std::max(0.0, std::min(1.0, t));
  return std::hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy);
}
static bool Sep(const std::array<V2, 4>& A, const std::array<V2, 4>& B) {
  for (const auto* Q : {&A, &B})
    for (int i = 0; i < 2; ++i) {
      V2 e = {(*Q)[i + 1][0] - (*Q)[i][0], (*Q)[i + 1][1] - (*Q)[i][1]};
      V2 ax = {-e[1], e[0]};
      double a0 = 1e18, a1 = -1e18, b0 = 1e18, b1 = -1e18;
      for (auto& c : A) {
        double p = c[0] * ax[0] + c[1] * ax[1];
        a0 = std::min(a0, p);
        a1 = std::max(a1, p);
      }
      for (auto& c : B) {
        double p = c[0] * ax[0] + c[1] * ax[1];
        b0 = std::min(b0, p);
        b1 = std::max(b1, p);
      }
      if (std::min(a1, b1) < std::max(a0, b0)) return true;
    }
  return false;
}
int main(int argc, char** argv) {
  const int N = std::atoi(argv[1]);
  const double h1 = std::atof(argv[2]), h2 = std::atof(argv[3]);
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> U(-1, 1);
  fcl::detail::GJKSolver_indep<double> indep;
  fcl::detail::GJKSolver_libccd<double> ccd;
  int cases = 0, bad_i = 0, bad_c = 0, bad_ci = 0, bad_cc = 0;
  double worst_i = 0, worst_c = 0;
  for (int it = 0; it < N; ++it) {
    double l1 = 0.5 + 12 * (0.5 + 0.5 * U(rng)), w1 = 0.5 + 2 * (0.5 + 0.5 * U(rng));
    double l2 = 0.5 + 12 * (0.5 + 0.5 * U(rng)), w2 = 0.5 + 2 * (0.5 + 0.5 * U(rng));
    double x1 = 100 * U(rng), y1 = 100 * U(rng), a1 = M_PI * U(rng);
    double x2 = x1 + 8 * U(rng), y2 = y1 + 8 * U(rng), a2 = M_PI * U(rng);
    auto A = Corners(x1, y1, a1, l1, w1), B = Corners(x2, y2, a2, l2, w2);
    if (!Sep(A, B)) continue;
    ++cases;
    double d = 1e18;
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) {
        d = std::min(d, SegDist(A[i], B[j], B[(j + 1) % 4]));
        d = std::min(d, SegDist(B[i], A[j], A[(j + 1) % 4]));
      }
    fcl::Boxd b1(l1, w1, h1), b2(l2, w2, h2);
    fcl::Transform3d t1 = fcl::Transform3d::Identity(), t2 = t1;
    t1.linear() = Eigen::AngleAxisd(a1, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    t1.translation() << x1, y1, 0;
    t2.linear() = Eigen::AngleAxisd(a2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    t2.translation() << x2, y2, 0;
    double di, dc;
    fcl::Vector3d p1, p2, q1, q2;
    indep.shapeDistance(b1, t1, b2, t2, &di, &p1, &p2);
    ccd.shapeDistance(b1, t1, b2, t2, &dc, &q1, &q2);
    double ei = std::abs(di - d), ec = std::abs(dc - d);
    if (ei > 1e-6 * (1 + d)) ++bad_i;
    if (ec > 1e-6 * (1 + d)) ++bad_c;
    // closest points consistent with the distance (what CA uses as the direction)
    if (std::abs((p2 - p1).norm() - d) > 1e-6 * (1 + d)) ++bad_ci;
    if (std::abs((q2 - q1).norm() - d) > 1e-6 * (1 + d)) ++bad_cc;
    worst_i = std::max(worst_i, ei);
    worst_c = std::max(worst_c, ec);
  }
  std::printf(
      "heights %.2f/%.2f separated=%d indep wrong=%d (worst %.4g m, points off %d)  libccd wrong=%d (worst %.4g m, "
      "points off %d)\n",
      h1, h2, cases, bad_i, worst_i, bad_ci, bad_c, worst_c, bad_cc);
}
