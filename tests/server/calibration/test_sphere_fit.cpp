// The robust sphere fit on synthetic scans of a 25.4 mm tooling ball with known truth: a
// 120-degree cap with Gaussian noise along the normal, clutter in a box around it and the table
// plane under it. Every generator is seeded; the acceptance numbers are the calibration's
// (5 micrometres on centre and radius).

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <numeric>
#include <random>
#include <stdexcept>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>

#include "cellsrv/calibration/sphere_fit.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::calibration {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

constexpr double kBallRadiusMm = 12.7;  // the 25.4 mm tooling ball
constexpr double kUm = 1e-3;            // mm per micrometre

struct ScanSpec {
  int ball_points = 8000;
  int clutter_points = 1200;  ///< Uniform in a box around the cap.
  int table_points = 800;     ///< On the table plane under the ball.
  double noise_mm = 0.03;     ///< Gaussian, along the normal (ball and table).
  double cap_half_angle_rad = DegToRad(60.0);
};

struct Scan {
  std::vector<Eigen::Vector3d> points;
  std::vector<std::uint8_t> is_ball;  ///< 1 for a point of the ball, per point.
  Eigen::Vector3d centre_mm;
  double radius_mm = kBallRadiusMm;
};

// The acceptance scan (bench_sphere_fit.cpp generates the same; keep the two in step): the ball
// where a robot base frame has it, seen from above along a slightly tilted axis, standing on a
// stem 5 mm above the table, points in random order.
Scan MakeBallScan(std::uint64_t seed, const ScanSpec& spec = {}) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, spec.noise_mm);
  Scan scan;
  scan.centre_mm = Eigen::Vector3d(412.5, -87.3, 153.9);
  const Eigen::Vector3d axis = Eigen::Vector3d(0.2, -0.1, 1.0).normalized();
  const Eigen::Matrix3d R =
      Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), axis).toRotationMatrix();
  const double cos_max = std::cos(spec.cap_half_angle_rad);
  const auto add = [&](const Eigen::Vector3d& p, bool ball) {
    scan.points.push_back(p);
    scan.is_ball.push_back(ball ? 1 : 0);
  };
  for (int i = 0; i < spec.ball_points; ++i) {
    // Uniform over the cap's area: cos(polar angle) is uniform.
    const double cos_t = cos_max + (1.0 - cos_max) * unit(rng);
    const double sin_t = std::sqrt(1.0 - cos_t * cos_t);
    const double phi = 2.0 * kPi * unit(rng);
    const Eigen::Vector3d u =
        R * Eigen::Vector3d(sin_t * std::cos(phi), sin_t * std::sin(phi), cos_t);
    add(scan.centre_mm + (scan.radius_mm + noise(rng)) * u, true);
  }
  const double half = scan.radius_mm + 2.0;
  for (int i = 0; i < spec.clutter_points; ++i) {
    const Eigen::Vector3d box(half * (2.0 * unit(rng) - 1.0), half * (2.0 * unit(rng) - 1.0),
                              (scan.radius_mm + 4.0) * unit(rng));
    add(scan.centre_mm + box, false);
  }
  const double table_z = scan.centre_mm.z() - scan.radius_mm - 5.0;
  for (int i = 0; i < spec.table_points; ++i) {
    const double x = scan.centre_mm.x() + 40.0 * (2.0 * unit(rng) - 1.0);
    const double y = scan.centre_mm.y() + 40.0 * (2.0 * unit(rng) - 1.0);
    add(Eigen::Vector3d(x, y, table_z + noise(rng)), false);
  }
  std::vector<std::size_t> order(scan.points.size());
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  Scan shuffled = scan;
  for (std::size_t i = 0; i < order.size(); ++i) {
    shuffled.points[i] = scan.points[order[i]];
    shuffled.is_ball[i] = scan.is_ball[order[i]];
  }
  return shuffled;
}

std::vector<Eigen::Vector3d> BallPointsOnly(const Scan& scan) {
  std::vector<Eigen::Vector3d> ball;
  for (std::size_t i = 0; i < scan.points.size(); ++i) {
    if (scan.is_ball[i] != 0) ball.push_back(scan.points[i]);
  }
  return ball;
}

SphereFitSettings Seeded(std::uint64_t seed) {
  SphereFitSettings s;
  s.seed = seed;
  return s;
}

SphereFitSettings KnownRadius(std::uint64_t seed) {
  SphereFitSettings s = Seeded(seed);
  s.known_radius_mm = kBallRadiusMm;
  return s;
}

// With the radius free, 5 um is about 2.1 standard deviations of the centre along the cap's
// axis: 2.3 um, both as reported by the fit and as the Cramer-Rao bound of 8,000 points with
// 0.03 mm noise on a 120-degree cap. The margin is the cap's, not the method's; seeds 1 to 10
// reach 4.2 um.
TEST(SphereFit, AcceptanceRadiusFreeWithin5Micrometres) {
  for (std::uint64_t seed = 1; seed <= 10; ++seed) {
    SCOPED_TRACE(::testing::Message() << "seed " << seed);
    const Scan scan = MakeBallScan(seed);
    const SphereFitResult fit = FitSphere(scan.points, Seeded(seed));
    ASSERT_TRUE(fit.ok()) << fit.failure_message;
    EXPECT_TRUE(fit.converged);
    EXPECT_LT((fit.centre_mm - scan.centre_mm).norm(), 5 * kUm);
    EXPECT_LT(std::abs(fit.radius_mm - scan.radius_mm), 5 * kUm);
    EXPECT_NEAR(fit.rms_residual_mm, 0.03, 0.003);
  }
}

TEST(SphereFit, AcceptanceKnownRadiusWithin5Micrometres) {
  for (std::uint64_t seed = 1; seed <= 10; ++seed) {
    SCOPED_TRACE(::testing::Message() << "seed " << seed);
    const Scan scan = MakeBallScan(seed);
    const SphereFitResult fit = FitSphere(scan.points, KnownRadius(seed));
    ASSERT_TRUE(fit.ok()) << fit.failure_message;
    EXPECT_LT((fit.centre_mm - scan.centre_mm).norm(), 5 * kUm);
    EXPECT_EQ(fit.radius_mm, kBallRadiusMm);
    EXPECT_EQ(fit.radius_variance_mm2, 0.0);
  }
}

// The outliers must move neither centre nor radius: the fit of the whole scan and the fit of its
// ball points alone agree far better than either agrees with the truth (the statistical error
// along the cap's axis is about 2.3 um). They cannot agree exactly: the few clutter points that
// happen to lie on the ball's surface are indistinguishable from it.
TEST(SphereFit, OutliersMoveNeitherCentreNorRadius) {
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    SCOPED_TRACE(::testing::Message() << "seed " << seed);
    const Scan scan = MakeBallScan(seed);
    const SphereFitResult all = FitSphere(scan.points, Seeded(seed));
    const SphereFitResult ball = FitSphere(BallPointsOnly(scan), Seeded(seed));
    ASSERT_TRUE(all.ok()) << all.failure_message;
    ASSERT_TRUE(ball.ok()) << ball.failure_message;
    EXPECT_LT((all.centre_mm - ball.centre_mm).norm(), 1.0 * kUm);
    EXPECT_LT(std::abs(all.radius_mm - ball.radius_mm), 1.0 * kUm);
  }
}

TEST(SphereFit, InlierMaskKeepsTheBallAndDropsTableAndClutter) {
  const Scan scan = MakeBallScan(3);
  const SphereFitResult fit = FitSphere(scan.points, Seeded(3));
  ASSERT_TRUE(fit.ok()) << fit.failure_message;
  ASSERT_EQ(fit.inlier_mask.size(), scan.points.size());
  int ball_kept = 0;
  int others_kept = 0;
  int marked = 0;
  for (std::size_t i = 0; i < scan.points.size(); ++i) {
    marked += fit.inlier_mask[i];
    if (fit.inlier_mask[i] != 0) (scan.is_ball[i] != 0 ? ball_kept : others_kept)++;
  }
  EXPECT_EQ(marked, fit.inliers);
  EXPECT_GT(ball_kept, 7950);  // of 8000: the biweight cut is at about 4.7 sigma
  EXPECT_LT(others_kept, 30);  // of 2000: only clutter that happens to lie on the ball
}

TEST(SphereFit, FindsTheBallOverADominantTablePlane) {
  ScanSpec spec;
  spec.ball_points = 4500;
  spec.table_points = 4000;
  spec.clutter_points = 1500;
  for (std::uint64_t seed = 11; seed <= 15; ++seed) {
    SCOPED_TRACE(::testing::Message() << "seed " << seed);
    const Scan scan = MakeBallScan(seed, spec);
    for (const SphereFitSettings& settings : {Seeded(seed), KnownRadius(seed)}) {
      const SphereFitResult fit = FitSphere(scan.points, settings);
      ASSERT_TRUE(fit.ok()) << fit.failure_message;
      // 4500 ball points instead of 8000: the statistical error grows by sqrt(8000 / 4500).
      EXPECT_LT((fit.centre_mm - scan.centre_mm).norm(), 8 * kUm);
      EXPECT_LT(std::abs(fit.radius_mm - scan.radius_mm), 8 * kUm);
    }
  }
}

TEST(SphereFit, NoiseFreeSphereIsExact) {
  ScanSpec spec;
  spec.noise_mm = 0.0;
  spec.clutter_points = 0;
  spec.table_points = 0;
  spec.ball_points = 500;
  const Scan scan = MakeBallScan(7, spec);
  const SphereFitResult fit = FitSphere(scan.points, Seeded(7));
  ASSERT_TRUE(fit.ok()) << fit.failure_message;
  EXPECT_LT((fit.centre_mm - scan.centre_mm).norm(), 1e-9);
  EXPECT_NEAR(fit.radius_mm, scan.radius_mm, 1e-9);
  EXPECT_EQ(fit.inliers, 500);
}

TEST(SphereFit, SameSeedSameFit) {
  const Scan scan = MakeBallScan(4);
  const SphereFitResult a = FitSphere(scan.points, Seeded(99));
  const SphereFitResult b = FitSphere(scan.points, Seeded(99));
  ASSERT_TRUE(a.ok()) << a.failure_message;
  EXPECT_EQ(a.centre_mm, b.centre_mm);
  EXPECT_EQ(a.radius_mm, b.radius_mm);
  EXPECT_EQ(a.inlier_mask, b.inlier_mask);
}

TEST(SphereFit, NonFinitePointsAreOutliers) {
  Scan scan = MakeBallScan(5);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t i = 0; i < scan.points.size(); i += 10) {
    scan.points[i] = Eigen::Vector3d(nan, 0.0, std::numeric_limits<double>::infinity());
  }
  const SphereFitResult fit = FitSphere(scan.points, Seeded(5));
  ASSERT_TRUE(fit.ok()) << fit.failure_message;
  EXPECT_LT((fit.centre_mm - scan.centre_mm).norm(), 5 * kUm);
  for (std::size_t i = 0; i < scan.points.size(); i += 10) EXPECT_EQ(fit.inlier_mask[i], 0);
}

TEST(SphereFit, TooFewPointsFailWithAReason) {
  const SphereFitResult empty = FitSphere({}, SphereFitSettings{});
  EXPECT_EQ(empty.status, SphereFitStatus::kTooFewPoints);
  EXPECT_FALSE(empty.ok());
  EXPECT_THAT(empty.failure_message, HasSubstr("0 finite points"));

  ScanSpec spec;
  spec.ball_points = 19;  // min_inliers is 20
  spec.clutter_points = 0;
  spec.table_points = 0;
  const SphereFitResult few = FitSphere(MakeBallScan(1, spec).points, SphereFitSettings{});
  EXPECT_EQ(few.status, SphereFitStatus::kTooFewPoints);
  EXPECT_THAT(few.failure_message, HasSubstr("fewer than min_inliers = 20"));
}

TEST(SphereFit, CoplanarPointsAreDegenerate) {
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> coord(-30.0, 30.0);
  // A tilted plane, so that the points are coplanar only up to rounding.
  const Eigen::Vector3d n = Eigen::Vector3d(0.3, -0.2, 1.0).normalized();
  const Eigen::Vector3d e1 = n.unitOrthogonal();
  const Eigen::Vector3d e2 = n.cross(e1);
  std::vector<Eigen::Vector3d> plane;
  plane.reserve(1000);
  for (int i = 0; i < 1000; ++i) {
    plane.push_back(Eigen::Vector3d(400.0, -80.0, 120.0) + coord(rng) * e1 + coord(rng) * e2);
  }
  const SphereFitResult fit = FitSphere(plane, SphereFitSettings{});
  EXPECT_EQ(fit.status, SphereFitStatus::kDegenerate) << fit.failure_message;
  EXPECT_THAT(fit.failure_message, HasSubstr("coplanar"));

  std::vector<Eigen::Vector3d> same(100, Eigen::Vector3d(1.0, 2.0, 3.0));
  EXPECT_EQ(FitSphere(same, SphereFitSettings{}).status, SphereFitStatus::kDegenerate);
}

TEST(SphereFit, NoisyPlaneIsNotASphere) {
  ScanSpec spec;
  spec.ball_points = 0;
  spec.clutter_points = 0;
  spec.table_points = 5000;
  const SphereFitResult fit = FitSphere(MakeBallScan(9, spec).points, SphereFitSettings{});
  EXPECT_FALSE(fit.ok()) << "found a sphere of radius " << fit.radius_mm << " mm with "
                         << fit.inliers << " inliers in a plane";
  EXPECT_FALSE(fit.failure_message.empty());
}

TEST(SphereFit, BallOutsideTheRadiusRangeIsNotFound) {
  ScanSpec spec;
  spec.clutter_points = 0;
  spec.table_points = 0;
  const Scan scan = MakeBallScan(2, spec);
  SphereFitSettings settings;
  settings.min_radius_mm = 20.0;
  settings.max_radius_mm = 40.0;
  const SphereFitResult fit = FitSphere(scan.points, settings);
  EXPECT_FALSE(fit.ok());
  EXPECT_THAT(fit.failure_message, HasSubstr("[20, 40] mm"));
}

TEST(SphereFit, InvalidSettingsThrowWithTheValues) {
  SphereFitSettings radii;
  radii.min_radius_mm = 15.0;
  radii.max_radius_mm = 10.0;
  EXPECT_THAT(
      [&] { FitSphere({}, radii); },
      ThrowsMessage<std::invalid_argument>(HasSubstr("min_radius_mm = 15, max_radius_mm = 10")));

  SphereFitSettings known;
  known.known_radius_mm = 60.0;
  EXPECT_THAT([&] { FitSphere({}, known); },
              ThrowsMessage<std::invalid_argument>(
                  HasSubstr("known_radius_mm = 60 is outside [min_radius_mm, max_radius_mm] = "
                            "[2, 50]")));

  SphereFitSettings band;
  band.inlier_band_mm = -0.1;
  EXPECT_THAT([&] { FitSphere({}, band); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("inlier_band_mm = -0.1")));

  SphereFitSettings confidence;
  confidence.ransac_confidence = 1.0;
  EXPECT_THAT([&] { FitSphere({}, confidence); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("ransac_confidence = 1")));

  SphereFitSettings inliers;
  inliers.min_inliers = 3;
  EXPECT_THAT([&] { FitSphere({}, inliers); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("min_inliers = 3")));
}

// Over many scans the centre's spread must match the reported covariance: the whitened squared
// error averages 3 (chi-square, 3 degrees of freedom; over 300 runs its mean has a standard
// deviation of 0.14), and along each axis the empirical variance is within a factor 4/3 of the
// mean reported variance (its standard error over 300 runs is 8%).
void ExpectCovarianceMatchesSpread(bool known_radius) {
  ScanSpec spec;  // a smaller scan, so that 300 repetitions stay quick
  spec.ball_points = 2000;
  spec.clutter_points = 300;
  spec.table_points = 200;
  constexpr std::uint64_t kRuns = 300;
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d reported = Eigen::Matrix3d::Zero();
  double whitened = 0.0;
  for (std::uint64_t run = 0; run < kRuns; ++run) {
    const std::uint64_t seed = 1000 + run;
    const Scan scan = MakeBallScan(seed, spec);
    const SphereFitResult fit =
        FitSphere(scan.points, known_radius ? KnownRadius(seed) : Seeded(seed));
    ASSERT_TRUE(fit.ok()) << "run " << run << ": " << fit.failure_message;
    const Eigen::Vector3d d = fit.centre_mm - scan.centre_mm;
    scatter += d * d.transpose();
    reported += fit.centre_covariance_mm2;
    whitened += d.dot(fit.centre_covariance_mm2.ldlt().solve(d));
  }
  const auto runs = static_cast<double>(kRuns);
  scatter /= runs;
  reported /= runs;
  EXPECT_GT(whitened / runs, 2.5);
  EXPECT_LT(whitened / runs, 3.5);
  // Along the axes of the reported covariance: for a cap, its axis (where the radius couples in)
  // and two lateral directions.
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> axes(reported);
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d a = axes.eigenvectors().col(k);
    const double ratio = a.dot(scatter * a) / axes.eigenvalues()[k];
    SCOPED_TRACE(::testing::Message() << "axis " << a.transpose() << " reported sigma "
                                      << std::sqrt(axes.eigenvalues()[k]) / kUm << " um");
    EXPECT_GT(ratio, 0.75);
    EXPECT_LT(ratio, 1.33);
  }
}

TEST(SphereFit, CovarianceMatchesTheSpreadRadiusFree) { ExpectCovarianceMatchesSpread(false); }

TEST(SphereFit, CovarianceMatchesTheSpreadKnownRadius) { ExpectCovarianceMatchesSpread(true); }

}  // namespace
}  // namespace cellsrv::calibration
