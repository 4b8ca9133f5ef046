// Micro benchmarks of core geometry (Google Benchmark): box polygon intersection and polyline projection.
#include <benchmark/benchmark.h>

#include "rewam/core/geometry.h"

namespace {

void BM_BoxIntersects(benchmark::State& state) {
  const rewam::Polygon a = rewam::Polygon::FromBox({rewam::Pose2(0, 0, 0.1), 4.6, 1.9});
  const rewam::Polygon b = rewam::Polygon::FromBox({rewam::Pose2(3.0, 1.0, 0.7), 4.6, 1.9});
  for (auto _ : state) benchmark::DoNotOptimize(a.Intersects(b));
}
BENCHMARK(BM_BoxIntersects);

void BM_PolylineProject(benchmark::State& state) {
  std::vector<rewam::Vec2> pts;
  for (int i = 0; i < 100; ++i) pts.emplace_back(i, 0.01 * i * i);
  const rewam::Polyline line(pts);
  for (auto _ : state) benchmark::DoNotOptimize(line.Project(rewam::Vec2(50.3, 20.0)));
}
BENCHMARK(BM_PolylineProject);

}  // namespace

BENCHMARK_MAIN();
