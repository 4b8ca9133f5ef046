#include "rewam/core/eval/savgol.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>

#include "rewam/core/error.h"

namespace rewam::eval {
namespace {

// Golden values from SciPy's savgol_filter(mode="interp"), written by scripts/make_savgol_golden.py.
TEST(Savgol, MatchesScipyGoldenValues) {
  std::ifstream in(std::string(REWAM_TEST_DATA_DIR) + "/savgol_golden.json");
  ASSERT_TRUE(in.good());
  const auto j = nlohmann::json::parse(in);
  std::set<int> windows;
  for (const auto& c : j["cases"]) {
    const SavgolSpec spec{c["window"].get<int>(), c["poly_order"].get<int>(), c["deriv"].get<int>(),
                          c["delta"].get<double>()};
    const auto x = c["x"].get<std::vector<double>>();
    const auto want = c["y"].get<std::vector<double>>();
    const auto got = SavgolFilter(x, spec);
    ASSERT_EQ(got.size(), want.size());
    double scale = 1.0;
    for (double v : want) scale = std::max(scale, std::abs(v));
    for (size_t i = 0; i < got.size(); ++i)
      EXPECT_NEAR(got[i], want[i], 1e-9 * scale) << "window " << spec.window << " poly " << spec.poly_order
                                                 << " deriv " << spec.deriv << " at " << i;
    windows.insert(spec.window);
  }
  EXPECT_TRUE(windows.count(5) && windows.count(8) && windows.count(41));
}

TEST(Savgol, FullWindowIsOneGlobalQuadraticFit) {
  // A quadratic is reproduced exactly, and its derivative too.
  std::vector<double> x;
  for (int i = 0; i < 41; ++i) x.push_back(2.0 - 0.5 * (0.1 * i) + 0.25 * (0.1 * i) * (0.1 * i));
  const auto y = SavgolFilter(x, {41, 2, 0, 0.1});
  const auto d = SavgolFilter(x, {41, 2, 1, 0.1});
  for (int i = 0; i < 41; ++i) {
    EXPECT_NEAR(y[i], x[i], 1e-12);
    EXPECT_NEAR(d[i], -0.5 + 0.5 * 0.1 * i, 1e-10);
  }
}

TEST(Savgol, RejectsBadWindows) {
  EXPECT_THROW((void)SavgolFilter(std::vector<double>(4, 0.0), {5, 2, 0, 1.0}), Error);
  EXPECT_THROW((void)SavgolFilter(std::vector<double>(9, 0.0), {5, 5, 0, 1.0}), Error);
}

TEST(Savgol, RoundsLikeNumpy) {
  EXPECT_DOUBLE_EQ(RoundDecimals(0.123456785, 8), 0.12345678);  // 12345678.5 in binary is below .5
  EXPECT_DOUBLE_EQ(RoundDecimals(2.5, 0), 2.0);                 // half to even
  EXPECT_DOUBLE_EQ(RoundDecimals(-1.234567891, 8), -1.23456789);
  // The same value as numpy's round(x, d) = rint(x * 10^d) / 10^d with 10^d from pow, bit for bit, for every d.
  for (int d = -3; d <= 25; ++d) {
    for (double x : {0.1234567891234, -7.77777777777, 123456.654321, 1e-9}) {
      const double f = std::pow(10.0, d);
      EXPECT_EQ(RoundDecimals(x, d), std::nearbyint(x * f) / f) << x << " " << d;
    }
  }
}

}  // namespace
}  // namespace rewam::eval
