// Probe (benchmarks/tools/fcl_probe/README.md): FCL 0.7 conservative-advancement CCD on the touching step of
// tests/refine/swept_collision_test.cc, traced iteration by iteration.
#include <fcl/fcl.h>

#include <cmath>
#include <cstdio>
static fcl::Matrix3d Rz(double h) { return Eigen::AngleAxisd(h, Eigen::Vector3d::UnitZ()).toRotationMatrix(); }
template <typename Solver>
void Trace(double x0, double x1, double oy0, double oy1) {
  double off = 1.4610000000000003;
  fcl::InterpMotion<double> me(Rz(0), fcl::Vector3d(x0 + off, 0, 0), Rz(0), fcl::Vector3d(x1 + off, 0, 0),
                               fcl::Vector3d(-off, 0, 0));
  fcl::InterpMotion<double> mo(Rz(M_PI / 2), fcl::Vector3d(26.3, oy0, 0), Rz(M_PI / 2), fcl::Vector3d(26.3, oy1, 0),
                               fcl::Vector3d(0, 0, 0));
  fcl::Boxd be(5.176, 2.297, 1.0), bo(4.5, 1.8, 1.0);
  Solver solver;
  fcl::detail::ShapeConservativeAdvancementTraversalNode<fcl::Boxd, fcl::Boxd, Solver> node;
  fcl::Transform3d a, b;
  me.getCurrentTransform(a);
  mo.getCurrentTransform(b);
  fcl::detail::initialize(node, be, a, bo, b, &solver);
  node.motion1 = &me;
  node.motion2 = &mo;
  for (int i = 0; i < 50; ++i) {
    me.getCurrentTransform(a);
    mo.getCurrentTransform(b);
    node.tf1 = a;
    node.tf2 = b;
    node.delta_t = 1;
    node.min_distance = 1e300;
    double d;
    fcl::Vector3d p1 = fcl::Vector3d::Zero(), p2 = fcl::Vector3d::Zero();
    solver.shapeDistance(be, a, bo, b, &d, &p1, &p2);
    fcl::detail::distanceRecurse<double>(&node, 0, 0, nullptr);
    std::printf("it %d toc %.6f d %.6f p1 (%.4f %.4f %.4f) p2 (%.4f %.4f %.4f) delta_t %.6f\n", i, node.toc, d, p1.x(),
                p1.y(), p1.z(), p2.x(), p2.y(), p2.z(), node.delta_t);
    if (node.delta_t <= node.t_err) {
      std::printf("contact\n");
      return;
    }
    node.toc += node.delta_t;
    if (node.toc > 1) {
      std::printf("no contact\n");
      return;
    }
    me.integrate(node.toc);
    mo.integrate(node.toc);
  }
}
int main() {
  Trace<fcl::detail::GJKSolver_libccd<double>>(21.000000000000007, 22.000000000000007, 1.7999999999999972,
                                               3.7999999999999972);
  Trace<fcl::detail::GJKSolver_libccd<double>>(21, 22, 1.8, 3.8);
}
