// The tracking error against synthetic features whose offset from the tool is known: a straight
// edge, a bend of 30 mm radius, laser noise, a look-ahead, a gap where the feature was not found;
// and the tool targets' orientation rule.

#include <cmath>
#include <numbers>
#include <random>

#include <gtest/gtest.h>

#include "cellsrv/execution/tool_path.h"
#include "cellsrv/execution/tracking_error.h"
#include "cellsrv/teaching/coarse_path.h"

namespace cellsrv::execution {
namespace {

// A feature: a straight run of 60 mm along x, then a bend of `radius` through 90 degrees, in
// the plane z = 0.
Eigen::Vector3d Feature(double s, double radius = 30.0) {
  if (s <= 60.0) return {s, 0.0, 0.0};
  const double a = (s - 60.0) / radius;
  return {60.0 + radius * std::sin(a), radius * (1.0 - std::cos(a)), 0.0};
}
Eigen::Vector3d Tangent(double s, double radius = 30.0) {
  if (s <= 60.0) return Eigen::Vector3d::UnitX();
  const double a = (s - 60.0) / radius;
  return {std::cos(a), std::sin(a), 0.0};
}

constexpr double kLength = 60.0 + 30.0 * std::numbers::pi / 2.0;

std::vector<Eigen::Vector3d> Path(double spacing) {
  std::vector<Eigen::Vector3d> out;
  for (double s = 0.0; s <= kLength; s += spacing) out.push_back(Feature(s));
  return out;
}

struct Pass {
  std::vector<TrackingErrorSample> samples;
  std::vector<double> truth;  // per sample: the tool tip's true distance from the feature
};

// The tool runs along the feature at `speed` offset by `offset(s)` across it (in the plane,
// perpendicular to the tangent), profiles at `rate`; the laser sees the feature `ahead` mm
// further on, with Gaussian noise `noise` per axis; between s in `hole` nothing is found.
template <typename Offset>
Pass Simulate(Offset offset, double speed, double rate, double ahead, double noise,
              std::pair<double, double> hole = {-1.0, -1.0}, std::uint64_t seed = 7) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n(0.0, noise);
  TrackingErrorMeter meter(Path(0.5), {});
  Pass run;
  const double dt = 1.0 / rate;
  std::uint64_t sequence = 1;
  for (double t = 0.0; t * speed <= kLength; t += dt, ++sequence) {
    const double s = t * speed;
    const double sf = s + ahead;
    if (sf <= kLength && !(sf >= hole.first && sf <= hole.second)) {
      meter.AddFeature(Feature(sf) + Eigen::Vector3d(n(rng), n(rng), n(rng)));
    }
    const Eigen::Vector3d across = Eigen::Vector3d::UnitZ().cross(Tangent(s));
    meter.AddTool(sequence, t, Feature(s) + offset(s) * across);
    for (const TrackingErrorSample& x : meter.TakeScored()) {
      run.samples.push_back(x);
      run.truth.push_back(std::abs(offset(x.s_mm)));
    }
  }
  for (const TrackingErrorSample& x : meter.TakeScored(true)) {
    run.samples.push_back(x);
    run.truth.push_back(std::abs(offset(x.s_mm)));
  }
  return run;
}

TEST(TrackingError, ConstantOffsetOnAStraightRunAndABend) {
  const Pass run = Simulate([](double) { return 0.1; }, 10.0, 100.0, 20.0, 0.0);
  ASSERT_GT(run.samples.size(), 800u);
  for (std::size_t i = 0; i < run.samples.size(); ++i) {
    ASSERT_NEAR(run.samples[i].error_mm, run.truth[i], 2e-3) << "at s " << run.samples[i].s_mm;
    ASSERT_NEAR(run.samples[i].speed_mm_per_s, 10.0, 0.05);
  }
  // The look-ahead leaves the first 20 mm unmeasured, and the fit needs the feature on both
  // sides: three quarters of its 1 mm window at either end.
  const TrackingErrorStats stats = Summarise(run.samples);
  EXPECT_NEAR(run.samples.front().s_mm, 20.75, 0.11);
  EXPECT_NEAR(stats.covered_length_mm, kLength - 21.5, 0.25);
}

TEST(TrackingError, VaryingOffsetWithLaserNoiseAgreesWithTheTruth) {
  const auto offset = [](double s) { return 0.2 * std::sin(s / 15.0); };
  const Pass run = Simulate(offset, 10.0, 100.0, 20.0, 0.03);
  ASSERT_GT(run.samples.size(), 800u);
  double sum2 = 0.0;
  for (std::size_t i = 0; i < run.samples.size(); ++i) {
    const double d = run.samples[i].error_mm - run.truth[i];
    sum2 += d * d;
  }
  const double rms = std::sqrt(sum2 / static_cast<double>(run.samples.size()));
  // 0.03 mm noise per axis over about 20 points in the window.
  EXPECT_LT(rms, 0.015);
  EXPECT_GT(rms, 0.0005);  // the noise shows: the figure is measured, not copied
}

TEST(TrackingError, AHoleInTheMeasurementIsNotScored) {
  const Pass run = Simulate([](double) { return 0.05; }, 10.0, 100.0, 20.0, 0.0, {80.0, 85.0});
  for (const TrackingErrorSample& x : run.samples) {
    EXPECT_FALSE(x.s_mm > 80.0 && x.s_mm < 85.0) << x.s_mm;
  }
  EXPECT_GT(run.samples.size(), 750u);
}

TEST(TrackingError, NothingMeasuredNothingScored) {
  TrackingErrorMeter meter(Path(0.5), {});
  for (int i = 0; i < 100; ++i) meter.AddTool(i + 1, i * 0.01, Feature(i * 0.1));
  EXPECT_TRUE(meter.TakeScored(true).empty());
  EXPECT_EQ(Summarise({}).count, 0);
}

TEST(TrackingError, BadSettingsAndPathsAreRefused) {
  EXPECT_THROW(TrackingErrorMeter({Eigen::Vector3d::Zero()}, {}), std::invalid_argument);
  TrackingErrorSettings bad;
  bad.window_mm = 0.0;
  EXPECT_THROW(TrackingErrorMeter(Path(1.0), bad), std::invalid_argument);
  bad = {};
  bad.min_points = 2;
  EXPECT_THROW(TrackingErrorMeter(Path(1.0), bad), std::invalid_argument);
}

TEST(TrackingError, PercentilesByNearestRank) {
  std::vector<TrackingErrorSample> samples;
  for (int i = 1; i <= 20; ++i) samples.push_back({static_cast<double>(i), i * 0.01, 0.0, 0});
  const TrackingErrorStats stats = Summarise(samples);
  EXPECT_EQ(stats.count, 20);
  EXPECT_DOUBLE_EQ(stats.p50_mm, 0.10);
  EXPECT_DOUBLE_EQ(stats.p95_mm, 0.19);
  EXPECT_DOUBLE_EQ(stats.max_mm, 0.20);
  EXPECT_NEAR(stats.mean_mm, 0.105, 1e-12);
  EXPECT_DOUBLE_EQ(stats.covered_length_mm, 19.0);
}

TEST(ToolPath, TheFlangeKeepsTheOrientationItHadWhileTeaching) {
  // A laser mounted 20 mm ahead of the tool axis, tilted; a fillet seen at 30 degrees.
  Eigen::Isometry3d T_wrist_laser = Eigen::Isometry3d::Identity();
  T_wrist_laser.translation() = Eigen::Vector3d(20.0, 0.0, 45.0);
  T_wrist_laser.linear() = Eigen::AngleAxisd(0.02, Eigen::Vector3d(1, 2, 3).normalized()).matrix();
  Eigen::Isometry3d T_wrist_tool = Eigen::Isometry3d::Identity();
  T_wrist_tool.translation() = Eigen::Vector3d(0.5, -0.3, 150.0);
  T_wrist_tool.linear() = Eigen::AngleAxisd(0.01, Eigen::Vector3d::UnitY()).matrix();
  const double orientation = 30.0 * std::numbers::pi / 180.0;
  const Eigen::Matrix3d R_feature_tool =
      ToolRotationForTaughtView(orientation, T_wrist_laser, T_wrist_tool);

  const Eigen::Vector3d at(400.0, 50.0, 100.0);
  const Eigen::Vector3d tangent = Eigen::Vector3d(1.0, 0.3, 0.0).normalized();
  const Eigen::Vector3d normal = Eigen::Vector3d(-0.3, 1.0, 1.0).normalized();
  const Eigen::Isometry3d T_base_feature = teaching::FeatureFrame(at, tangent, normal);
  const Eigen::Isometry3d T_base_laser =
      teaching::LaserPoseFor(at, T_base_feature.linear().col(0), -T_base_feature.linear().col(2),
                             {0.0, 105.0}, orientation);
  const Eigen::Isometry3d target = ToolTargets({T_base_feature}, R_feature_tool).front();
  const Eigen::Matrix3d flange_taught = T_base_laser.linear() * T_wrist_laser.linear().transpose();
  const Eigen::Matrix3d flange_executed = target.linear() * T_wrist_tool.linear().transpose();
  EXPECT_LT(Eigen::AngleAxisd(flange_taught.transpose() * flange_executed).angle(), 1e-9);
  EXPECT_LT((target.translation() - at).norm(), 1e-9);
  // Backing off goes up the tool's axis.
  EXPECT_NEAR((BackedOff(target, 30.0).translation() - at).dot(target.linear().col(2)), -30.0,
              1e-9);
}

TEST(ToolPath, TheLaserPlaneCrossesThePathAheadOfTheTool) {
  const std::vector<Eigen::Vector3d> path = Path(0.5);
  const std::vector<double> arc = ArcLengths(path);
  std::size_t cursor = 0;
  // The laser 20 mm ahead on the straight run, its x the tangent: the crossing is there.
  Eigen::Isometry3d T_base_laser = Eigen::Isometry3d::Identity();
  T_base_laser.translation() = Eigen::Vector3d(20.0, 0.0, 105.0);
  const auto ahead = PlaneCrossing(path, arc, T_base_laser, &cursor);
  ASSERT_TRUE(ahead.has_value());
  EXPECT_LT((*ahead - Eigen::Vector3d(20.0, 0.0, 0.0)).norm(), 1e-9);
  EXPECT_EQ(cursor, 40u);
  // In the bend, the plane perpendicular to the tangent there crosses at that point.
  const double s = 60.0 + 30.0 * 0.5;
  T_base_laser.linear() = Eigen::AngleAxisd(0.5, Eigen::Vector3d::UnitZ()).matrix();
  T_base_laser.translation() = Feature(s) + Eigen::Vector3d(0.0, 0.0, 105.0);
  const auto bend = PlaneCrossing(path, arc, T_base_laser, &cursor);
  ASSERT_TRUE(bend.has_value());
  EXPECT_LT((*bend - Feature(s)).norm(), 0.01);
  // Past the end: none.
  T_base_laser.translation() = Feature(kLength) + 10.0 * Tangent(kLength);
  T_base_laser.linear() =
      Eigen::AngleAxisd(std::numbers::pi / 2.0, Eigen::Vector3d::UnitZ()).matrix();
  EXPECT_FALSE(PlaneCrossing(path, arc, T_base_laser, &cursor).has_value());
}

TEST(ToolPath, SpacingChecks) {
  EXPECT_FALSE(CheckPathSpacing(Path(0.5), 50.0).has_value());
  std::vector<Eigen::Vector3d> p = Path(10.0);
  EXPECT_NE(CheckPathSpacing(p, 5.0)->find("poses 0 and 1 are 10.000 mm apart"), std::string::npos);
  p.insert(p.begin() + 2, p[2]);
  EXPECT_NE(CheckPathSpacing(p, 50.0)->find("same position"), std::string::npos);
  EXPECT_NEAR(MedianSpacing(Path(0.5)), 0.5, 1e-9);
  const std::vector<double> arc =
      ArcLengths({Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(3, 4, 0), Eigen::Vector3d(3, 4, 12)});
  EXPECT_EQ(arc, (std::vector<double>{0.0, 5.0, 17.0}));
}

}  // namespace
}  // namespace cellsrv::execution
