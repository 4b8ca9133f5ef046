// Micro benchmarks of core geometry (Google Benchmark). Minimal placeholder created so that the benchmarks
// directory configures; extend freely.
#include <benchmark/benchmark.h>

#include "rewam/core/geometry.h"

namespace {

void BM_BoxPolygonIntersects(benchmark::State& state) {
  const rewam::Polygon a = rewam::Polygon::FromBox({{0.0, 0.0, 0.3}, 4.8, 1.9});
  const rewam::Polygon b = rewam::Polygon::FromBox({{3.0, 1.0, -0.4}, 4.5, 1.8});
  for (auto _ : state) benchmark::DoNotOptimize(a.Intersects(b));
}
BENCHMARK(BM_BoxPolygonIntersects);

void BM_PolylineProject(benchmark::State& state) {
  std::vector<rewam::Vec2> pts;
  for (int k = 0; k < 200; ++k) pts.emplace_back(k, 0.01 * k * k);
  const rewam::Polyline line(pts);
  for (auto _ : state) benchmark::DoNotOptimize(line.Project({57.3, 20.0}));
}
BENCHMARK(BM_PolylineProject);

}  // namespace

BENCHMARK_MAIN();
