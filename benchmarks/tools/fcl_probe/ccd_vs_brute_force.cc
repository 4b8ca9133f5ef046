// Probe (benchmarks/tools/fcl_probe/README.md).
// Probe: does FCL 0.7's continuousCollide work for box-box with InterpMotion? Compared with a brute-force
// reference: 4000 sub-samples of the same motion, exact 2D SAT, and the 2D polygon distance for near misses.
#include <fcl/fcl.h>

#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>

struct P {
  double x, y, h;
};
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
// signed: >0 distance when separate, <0 minus the smallest SAT overlap when overlapping.
static double BoxSep(const std::array<V2, 4>& A, const std::array<V2, 4>& B) {
  double min_overlap = 1e9;
  bool sep = false;
  for (const auto* Q : {&A, &B}) {
    for (int i = 0; i < 2; ++i) {
      V2 e = {(*Q)[i + 1][0] - (*Q)[i][0], (*Q)[i + 1][1] - (*Q)[i][1]};
      double n = std::hypot(e[0], e[1]);
      V2 ax = {-e[1] / n, e[0] / n};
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
      double ov = std::min(a1, b1) - std::max(a0, b0);
      if (ov < 0) sep = true;
      min_overlap = std::min(min_overlap, ov);
    }
  }
  if (!sep) return -min_overlap;
  double d = 1e18;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) {
      d = std::min(d, SegDist(A[i], B[j], B[(j + 1) % 4]));
      d = std::min(d, SegDist(B[i], A[j], A[(j + 1) % 4]));
    }
  return d;
}
static double Lerp(double a, double b, double f) { return a + f * (b - a); }
static double LerpAngle(double a, double b, double f) {
  double d = std::remainder(b - a, 2 * M_PI);
  return a + f * d;
}
struct Mover {
  P p0, p1;
  double l, w, off;
};  // pose = reference point; box centre = pose + off along heading
static std::array<V2, 4> BoxAt(const Mover& m, double f) {
  double x = Lerp(m.p0.x, m.p1.x, f), y = Lerp(m.p0.y, m.p1.y, f), h = LerpAngle(m.p0.h, m.p1.h, f);
  return Corners(x + m.off * std::cos(h), y + m.off * std::sin(h), h, m.l, m.w);
}
static fcl::Matrix3d Rz(double h) { return fcl::Matrix3d(Eigen::AngleAxisd(h, Eigen::Vector3d::UnitZ())); }
static fcl::Vector3d Centre(const P& p, double off) {
  return {p.x + off * std::cos(p.h), p.y + off * std::sin(p.h), 0};
}

int main(int argc, char** argv) {
  const int N = argc > 1 ? std::atoi(argv[1]) : 20000;
  const int solver = argc > 2 ? std::atoi(argv[2]) : 1;  // 0 libccd, 1 indep
  const int ctor = argc > 3 ? std::atoi(argv[3]) : 0;    // 0: 5-arg matrix ctor, 1: (tf, tf, O) ctor
  std::mt19937_64 rng(26);
  std::uniform_real_distribution<double> U(-1, 1);
  int n_hit = 0, n_clear = 0, missed = 0, missed_big = 0, false_pos = 0, false_pos_big = 0, skipped = 0;
  double worst_missed = 0, worst_fp = 0, t_sum = 0;
  for (int it = 0; it < N; ++it) {
    // ego: car 5.176 x 2.297, rear axle reference, speed up to 30 m/s over 0.1 s, heading change up to 0.3 rad
    Mover e{{0, 0, U(rng) * M_PI}, {}, 5.176, 2.297, 1.461};
    double v = 30 * (0.5 + 0.5 * U(rng)) * 0.1, dh = 0.3 * U(rng);
    double hm = e.p0.h + dh / 2;
    e.p1 = {v * std::cos(hm), v * std::sin(hm), e.p0.h + dh};
    // obstacle: random size, centre reference, speed up to 40 m/s, heading change up to 0.5 rad, near the ego
    double ol = 0.5 + 11.5 * (0.5 + 0.5 * U(rng)), ow = 0.5 + 2.0 * (0.5 + 0.5 * U(rng));
    double ov = 40 * (0.5 + 0.5 * U(rng)) * 0.1, odir = U(rng) * M_PI, odh = 0.5 * U(rng);
    double mx = 0.5 * v * std::cos(hm) + 6 * U(rng), my = 0.5 * v * std::sin(hm) + 6 * U(rng);
    Mover o{{mx - 0.5 * ov * std::cos(odir), my - 0.5 * ov * std::sin(odir), U(rng) * M_PI}, {}, ol, ow, 0.0};
    o.p1 = {o.p0.x + ov * std::cos(odir), o.p0.y + ov * std::sin(odir), o.p0.h + odh};
    // reference
    double min_sep = 1e18;
    const int S = 1000;
    bool end_hit = BoxSep(BoxAt(e, 0), BoxAt(o, 0)) <= 0 || BoxSep(BoxAt(e, 1), BoxAt(o, 1)) <= 0;
    if (end_hit) {
      ++skipped;
      continue;
    }
    for (int s = 0; s <= S; ++s) min_sep = std::min(min_sep, BoxSep(BoxAt(e, s / double(S)), BoxAt(o, s / double(S))));
    // FCL
    fcl::Boxd be(e.l, e.w, 1.0), bo(o.l, o.w, 1.0);
    fcl::ContinuousCollisionRequestd req;
    req.ccd_solver_type = fcl::CCDC_CONSERVATIVE_ADVANCEMENT;
    req.gjk_solver_type = solver ? fcl::GST_INDEP : fcl::GST_LIBCCD;
    fcl::ContinuousCollisionResultd res;
    auto t0 = std::chrono::steady_clock::now();
    if (ctor == 0) {
      fcl::InterpMotion<double> me(Rz(e.p0.h), Centre(e.p0, e.off), Rz(e.p1.h), Centre(e.p1, e.off),
                                   fcl::Vector3d(-e.off, 0, 0));
      fcl::InterpMotion<double> mo(Rz(o.p0.h), Centre(o.p0, 0), Rz(o.p1.h), Centre(o.p1, 0), fcl::Vector3d(0, 0, 0));
      fcl::continuousCollide(&be, &me, &bo, &mo, req, res);
    } else {
      fcl::Transform3d a0 = fcl::Transform3d::Identity(), a1 = a0, b0 = a0, b1 = a0;
      a0.linear() = Rz(e.p0.h);
      a0.translation() = Centre(e.p0, e.off);
      a1.linear() = Rz(e.p1.h);
      a1.translation() = Centre(e.p1, e.off);
      b0.linear() = Rz(o.p0.h);
      b0.translation() = Centre(o.p0, 0);
      b1.linear() = Rz(o.p1.h);
      b1.translation() = Centre(o.p1, 0);
      fcl::InterpMotion<double> me(a0, a1, fcl::Vector3d(-e.off, 0, 0));
      fcl::InterpMotion<double> mo(b0, b1, fcl::Vector3d(0, 0, 0));
      fcl::continuousCollide(&be, &me, &bo, &mo, req, res);
    }
    t_sum += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    bool ref_hit = min_sep <= 0;
    n_hit += ref_hit;
    n_clear += !ref_hit;
    if (ref_hit && !res.is_collide && missed < 3)
      std::printf(
          "MISS e %.17g %.17g %.17g -> %.17g %.17g %.17g  o %.17g %.17g %.17g -> %.17g %.17g %.17g l %.17g w %.17g "
          "depth %.4f toc %.4f\n",
          e.p0.x, e.p0.y, e.p0.h, e.p1.x, e.p1.y, e.p1.h, o.p0.x, o.p0.y, o.p0.h, o.p1.x, o.p1.y, o.p1.h, o.l, o.w,
          -min_sep, res.time_of_contact);
    if (ref_hit && !res.is_collide) {
      ++missed;
      worst_missed = std::max(worst_missed, -min_sep);
      if (-min_sep > 1e-3) ++missed_big;
    }
    if (!ref_hit && res.is_collide) {
      ++false_pos;
      worst_fp = std::max(worst_fp, min_sep);
      if (min_sep > 1e-3) ++false_pos_big;
    }
  }
  std::printf(
      "solver=%s ctor=%d cases=%d (skipped end-overlap %d) hit=%d clear=%d missed=%d (>1mm deep %d, worst %.4f m) "
      "false_pos=%d (>1mm clear %d, worst %.4f m) mean FCL time %.1f us\n",
      solver ? "indep" : "libccd", ctor, N - skipped, skipped, n_hit, n_clear, missed, missed_big, worst_missed,
      false_pos, false_pos_big, worst_fp, 1e6 * t_sum / (N - skipped));
}
