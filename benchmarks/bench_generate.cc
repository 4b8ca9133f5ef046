// bench_generate: synthetic scenes generated per second on one core (a reporting program, not a test).
//
//   bench_generate [count=10000] [seed=1]
// Reports, for the default family mix, the wall-clock and CPU time of (a) generation alone (world, simulation,
// assembly, sanity check, retries) and (b) generation + interaction score + JSON serialisation (what
// `rewam generate` does, minus the disk). CPU time (std::clock) is given because the machine may be shared.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <string>

#include "rewam/core/interaction.h"
#include "rewam/core/scene_io.h"
#include "rewam/core/synthetic.h"

int main(int argc, char** argv) {
  const long count = argc > 1 ? std::atol(argv[1]) : 10000;
  const unsigned long long seed = argc > 2 ? std::strtoull(argv[2], nullptr, 10) : 1;
  if (count < 1) {
    std::fprintf(stderr, "usage: bench_generate [count >= 1] [seed]\n");
    return 2;
  }
  for (int full = 0; full < 2; ++full) {
    rewam::GeneratorOptions options;
    options.seed = seed;
    rewam::SceneGenerator gen(options);
    std::size_t bytes = 0;
    rewam::IntensityTally tally;
    const auto w0 = std::chrono::steady_clock::now();
    const std::clock_t c0 = std::clock();
    for (long k = 0; k < count; ++k) {
      const rewam::Scene s = gen.Generate(k);
      if (full) {
        tally.Add(rewam::ScoreInteraction(s).group);
        bytes += rewam::SceneToJson(s).size() + 1;
      }
    }
    const double cpu = static_cast<double>(std::clock() - c0) / CLOCKS_PER_SEC;
    const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - w0).count();
    const auto& st = gen.Stats();
    std::printf("%-34s %ld scenes: wall %.2f s (%.1f scenes/s), cpu %.2f s (%.1f scenes/s), attempts %lld, "
                "dropped %lld\n",
                full ? "generate + score + JSON" : "generate (simulate + sanity)", count, wall, count / wall, cpu,
                count / cpu, static_cast<long long>(st.attempts), static_cast<long long>(st.TotalDropped()));
    if (full)
      std::printf("%-34s %.1f MB JSON (%.1f kB/scene); %s\n", "", bytes / 1e6, bytes / 1e3 / count,
                  tally.Format().c_str());
  }
  return 0;
}
