// The mock cell's seeded random source: stream derivation, and the normal quantile that the
// laser scanner's counter-based noise uses (checked against the normal CDF computed
// independently with std::erfc, and by the moments of many draws).

#include <cmath>
#include <vector>

#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/rng.h"

namespace cellsrv::sim {
namespace {

// The lower tail Phi(x) for x <= 0 and the upper tail 1 - Phi(x) for x > 0, both without
// cancellation.
double Tail(double x) { return 0.5 * std::erfc(std::abs(x) / std::sqrt(2.0)); }

TEST(SimRngTest, NormalQuantileInvertsTheNormalCdfFromTheFarTailsToTheCentre) {
  std::vector<double> ps = {1e-300, 1e-100, 1e-20, 1e-10, 1e-5, 1e-3, 0.01, 0.025, 0.05};
  // Both sides of the branch boundaries (|p - 0.5| = 0.425, r = 5) and a grid.
  for (const double p : {0.0749, 0.075, 0.0751, 1.3e-11, 1.4e-11}) ps.push_back(p);
  for (int i = 1; i < 100; ++i) ps.push_back(i / 100.0);
  for (const double p : std::vector<double>(ps)) {
    if (p > 1e-15) ps.push_back(1.0 - p);  // below, 1 - p rounds to 1
  }
  ps.push_back(1.0 - 0x1.0p-53);
  for (const double p : ps) {
    const double x = NormalQuantile(p);
    ASSERT_TRUE(std::isfinite(x)) << p;
    const double tail = p < 0.5 ? p : 1.0 - p;
    // A relative error e of x moves the tail by about |x|^2 e relative.
    const double tolerance = 1e-14 * (1.0 + x * x) * tail;
    EXPECT_NEAR(Tail(x), tail, tolerance) << "p = " << p << ", x = " << x;
    EXPECT_EQ(x < 0.0, p < 0.5) << p;
  }
  EXPECT_EQ(NormalQuantile(0.5), 0.0);
  EXPECT_NEAR(NormalQuantile(0.975), 1.959963984540054, 1e-15);
  // Symmetric (0.25 and 0.75 are exact mirror images) and increasing.
  EXPECT_EQ(NormalQuantile(0.25), -NormalQuantile(0.75));
  double previous = -INFINITY;
  for (int i = 1; i < 100000; ++i) {
    const double x = NormalQuantile(i / 100000.0);
    ASSERT_GT(x, previous) << i;
    previous = x;
  }
}

TEST(SimRngTest, QuantileDrawsOfSeededUniformsHaveUnitVarianceAndNoSkew) {
  Rng rng(Rng::DeriveSeed(3, "quantile-test"));
  const int n = 1000000;
  double sum = 0.0, sum2 = 0.0, sum3 = 0.0, sum4 = 0.0;
  int beyond_3_sigma = 0;
  for (int i = 0; i < n; ++i) {
    double u = rng.Uniform();
    while (u <= 0.0) u = rng.Uniform();
    const double x = NormalQuantile(u);
    sum += x;
    sum2 += x * x;
    sum3 += x * x * x;
    sum4 += x * x * x * x;
    beyond_3_sigma += std::abs(x) > 3.0;
  }
  const double mean = sum / n;
  EXPECT_NEAR(mean, 0.0, 5.0 / std::sqrt(n));
  EXPECT_NEAR(sum2 / n, 1.0, 5.0 * std::sqrt(2.0 / n));
  EXPECT_NEAR(sum3 / n, 0.0, 5.0 * std::sqrt(15.0 / n));
  EXPECT_NEAR(sum4 / n, 3.0, 5.0 * std::sqrt(96.0 / n));
  // P(|x| > 3) = 0.0026998.
  EXPECT_NEAR(beyond_3_sigma / static_cast<double>(n), 0.0026998, 5.0 * std::sqrt(0.0027 / n));
}

TEST(SimRngTest, DerivedStreamsAreFixedAndIndependentOfEachOther) {
  EXPECT_EQ(Rng::DeriveSeed(28, "scanner"), Rng::DeriveSeed(28, "scanner"));
  EXPECT_NE(Rng::DeriveSeed(28, "scanner"), Rng::DeriveSeed(28, "scanner.mounting"));
  EXPECT_NE(Rng::DeriveSeed(28, "scanner"), Rng::DeriveSeed(29, "scanner"));
  Rng a(Rng::DeriveSeed(28, "robot.tool.mounting"));
  Rng b(Rng::DeriveSeed(28, "robot.tool.mounting"));
  for (int i = 0; i < 100; ++i) ASSERT_EQ(a.Normal(), b.Normal());
}

}  // namespace
}  // namespace cellsrv::sim
