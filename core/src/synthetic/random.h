// Private: the generator's random numbers. std:: distributions are not portable across standard libraries (the
// same engine gives different numbers with libstdc++ and libc++), so the distributions here are written out by
// hand on top of std::mt19937_64, whose output sequence the standard fixes. Same seed -> same numbers everywhere.
#pragma once

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

namespace rewam::synthetic {

// SplitMix64 (Steele, Lea, Flood 2014): mixes a seed and a stream index into an independent 64-bit seed.
[[nodiscard]] inline std::uint64_t MixSeed(std::uint64_t seed, std::uint64_t stream) {
  std::uint64_t z = seed + 0x9E3779B97F4A7C15ULL * (stream + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  return z ^ (z >> 31);
}

class Rng {
 public:
  explicit Rng(std::uint64_t seed) : engine_(seed) {}
  // Uniform in [0, 1): the top 53 bits of one draw.
  [[nodiscard]] double Unit() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  [[nodiscard]] double Uniform(double lo, double hi) { return lo + (hi - lo) * Unit(); }
  // Uniform integer in [lo, hi] by rejection (no modulo bias).
  [[nodiscard]] int UniformInt(int lo, int hi) {
    const std::uint64_t range = static_cast<std::uint64_t>(hi - lo) + 1;
    const std::uint64_t limit = UINT64_MAX - UINT64_MAX % range;
    std::uint64_t x = engine_();
    while (x >= limit) x = engine_();
    return lo + static_cast<int>(x % range);
  }
  [[nodiscard]] bool Bernoulli(double p) { return Unit() < p; }
  // Index drawn with probability proportional to weights (all >= 0, sum > 0).
  [[nodiscard]] int Choose(const std::vector<double>& weights) {
    double total = 0.0;
    for (double w : weights) total += w;
    double u = Unit() * total;
    for (size_t i = 0; i < weights.size(); ++i) {
      if (u < weights[i]) return static_cast<int>(i);
      u -= weights[i];
    }
    return static_cast<int>(weights.size()) - 1;
  }
  [[nodiscard]] std::uint64_t Next() { return engine_(); }

 private:
  std::mt19937_64 engine_;
};

}  // namespace rewam::synthetic
