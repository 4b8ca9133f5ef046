// Micro benchmarks of the geometry hot paths: polygon containment and intersection (drivable area and collision
// checks of the scorer), polyline projection (progress along the centreline), NAVSIM resampling.
#include <benchmark/benchmark.h>

#include <cmath>

#include "rewam/core/geometry.h"
#include "rewam/core/trajectory.h"

namespace {

using rewam::OrientedBox;
using rewam::Polygon;
using rewam::Polyline;
using rewam::Pose2;
using rewam::Vec2;

Polygon Road(int vertices) {
  std::vector<Vec2> ring;
  for (int i = 0; i < vertices / 2; ++i) ring.emplace_back(4.0 * i, 2.0 * std::sin(0.05 * i));
  for (int i = vertices / 2 - 1; i >= 0; --i) ring.emplace_back(4.0 * i, 7.0 + 2.0 * std::sin(0.05 * i));
  return Polygon(ring);
}

void BM_PolygonContains(benchmark::State& state) {
  const Polygon road = Road(static_cast<int>(state.range(0)));
  double x = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(road.Contains({std::fmod(x += 0.37, 100.0), 3.5}));
  }
}
BENCHMARK(BM_PolygonContains)->Arg(8)->Arg(64)->Arg(512);

void BM_BoxBoxIntersects(benchmark::State& state) {
  const Polygon a = Polygon::FromBox({Pose2(0, 0, 0.1), 5.0, 2.0});
  double y = 0;
  for (auto _ : state) {
    const Polygon b = Polygon::FromBox({Pose2(4.0, std::fmod(y += 0.01, 4.0), 0.7), 4.5, 1.9});
    benchmark::DoNotOptimize(a.Intersects(b));
  }
}
BENCHMARK(BM_BoxBoxIntersects);

void BM_PolylineProject(benchmark::State& state) {
  std::vector<Vec2> pts;
  for (int i = 0; i < state.range(0); ++i) pts.emplace_back(1.0 * i, 3.0 * std::sin(0.02 * i));
  const Polyline line(pts);
  double x = 0;
  for (auto _ : state) benchmark::DoNotOptimize(line.Project({std::fmod(x += 0.7, 1.0 * state.range(0)), 1.0}));
}
BENCHMARK(BM_PolylineProject)->Arg(100)->Arg(1000);

void BM_ResampleLikeNavsim(benchmark::State& state) {
  std::vector<Pose2> poses;
  for (int k = 1; k <= 8; ++k) poses.push_back({5.0 * k, 0.1 * k * k, 0.02 * k});
  for (auto _ : state) benchmark::DoNotOptimize(rewam::ResampleLikeNavsim(Pose2(), poses));
}
BENCHMARK(BM_ResampleLikeNavsim);

}  // namespace

BENCHMARK_MAIN();
