// The tool-tip fit on synthetic flange poses with known truth: every pose puts a known tip t
// (flange frame) on a known point P (base frame), o_i = P - R_i t, from the orientations the
// procedure uses about the reference (flange z down): small turns and tilts, and large tilts.
// Every generator is seeded. Figures are printed with "[figure]".

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <random>
#include <stdexcept>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/calibration/tool_tip.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::calibration {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

const Eigen::Vector3d kTipMm(1.2, -0.8, 151.3);
const Eigen::Vector3d kPointMm(431.7, 58.2, 196.4);

// Flange z down, x along +X (the cell's ReferenceFlangeOrientation).
Eigen::Matrix3d Reference() {
  Eigen::Matrix3d R;
  R.col(0) = Eigen::Vector3d::UnitX();
  R.col(1) = -Eigen::Vector3d::UnitY();
  R.col(2) = -Eigen::Vector3d::UnitZ();
  return R;
}

Eigen::Matrix3d About(const Eigen::Vector3d& axis, double deg) {
  return Eigen::AngleAxisd(DegToRad(deg), axis.normalized()).toRotationMatrix() * Reference();
}

// 4 small rotations (5 deg: a turn about the vertical and three tilts) and 8 large tilts (20 or
// 30 deg, about horizontal axes every 45 deg).
std::vector<Eigen::Matrix3d> Orientations() {
  std::vector<Eigen::Matrix3d> out{
      About(Eigen::Vector3d::UnitZ(), 5.0), About(Eigen::Vector3d::UnitX(), 5.0),
      About(Eigen::Vector3d::UnitY(), 5.0), About(Eigen::Vector3d(1.0, -1.0, 0.0), 5.0)};
  for (int k = 0; k < 8; ++k) {
    const double a = DegToRad(45.0 * k);
    out.push_back(About(Eigen::Vector3d(std::cos(a), std::sin(a), 0.0), k % 2 == 0 ? 30.0 : 20.0));
  }
  return out;
}

// The flange poses that put `tip` on `point`, each position with Gaussian noise of `sigma_mm`
// per axis.
std::vector<Eigen::Isometry3d> Poses(const std::vector<Eigen::Matrix3d>& orientations,
                                     double sigma_mm = 0.0, std::uint64_t seed = 1) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma_mm);
  std::vector<Eigen::Isometry3d> poses;
  for (const Eigen::Matrix3d& R : orientations) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = R;
    T.translation() = kPointMm - R * kTipMm;
    if (sigma_mm > 0.0) T.translation() += Eigen::Vector3d(noise(rng), noise(rng), noise(rng));
    poses.push_back(T);
  }
  return poses;
}

TEST(ToolTip, ExactPosesGiveTheTip) {
  const ToolTipFitResult r = FitToolTip(Poses(Orientations()), {});
  ASSERT_TRUE(r.ok) << r.failure_reason << ": " << r.failure_message;
  std::printf(
      "[figure] exact: tip %.3g mm, point %.3g mm from the truth, condition number %.2f, "
      "max residual %.3g mm\n",
      (r.tip_wrist_mm - kTipMm).norm(), (r.point_base_mm - kPointMm).norm(), r.condition_number,
      r.max_residual_mm);
  EXPECT_LT((r.tip_wrist_mm - kTipMm).norm(), 1e-9);
  EXPECT_LT((r.point_base_mm - kPointMm).norm(), 1e-9);
  EXPECT_LT(r.max_residual_mm, 1e-9);
  ASSERT_EQ(r.residuals_mm.size(), 12u);
  EXPECT_LE(r.condition_number, ToolTipFitSettings{}.max_condition_number);
}

// 0.01 mm per axis on every position: the tip within 0.02 mm RMS over the draws, the residuals
// what 3n - 6 degrees of freedom leave of the noise (RMS per pose sigma * sqrt(3 - 6/n)), and the
// reported covariance the tip's spread over the draws. With these orientations the tip's error
// is about 0.01 mm per axis (the axes' directions spread by about 0.3 rad over 12 poses), so a
// single draw is beyond 0.02 mm about one time in ten; each is held to 0.035 mm (3.5 sigma).
TEST(ToolTip, NoisyPosesGiveTheTipWithin20Micrometres) {
  constexpr double kSigmaMm = 0.01;
  constexpr int kDraws = 40;
  const std::vector<Eigen::Matrix3d> orientations = Orientations();
  const double n = static_cast<double>(orientations.size());
  const double expected_rms = kSigmaMm * std::sqrt(3.0 - 6.0 / n);
  double worst_mm = 0.0;
  double error_sq_sum = 0.0;
  double rms_sum = 0.0;
  Eigen::Matrix3d spread = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d reported = Eigen::Matrix3d::Zero();
  for (int k = 0; k < kDraws; ++k) {
    SCOPED_TRACE(::testing::Message() << "draw " << k);
    const ToolTipFitResult r =
        FitToolTip(Poses(orientations, kSigmaMm, 100 + static_cast<std::uint64_t>(k)), {});
    ASSERT_TRUE(r.ok) << r.failure_reason << ": " << r.failure_message;
    const Eigen::Vector3d e = r.tip_wrist_mm - kTipMm;
    worst_mm = std::max(worst_mm, e.norm());
    EXPECT_LT(e.norm(), 0.035);
    error_sq_sum += e.squaredNorm();
    EXPECT_GT(r.rms_residual_mm, 0.5 * expected_rms);
    EXPECT_LT(r.rms_residual_mm, 1.5 * expected_rms);
    EXPECT_GE(r.max_residual_mm, r.rms_residual_mm);
    rms_sum += r.rms_residual_mm;
    spread += e * e.transpose() / kDraws;  // about the truth: the fit is unbiased
    reported += r.tip_covariance / kDraws;
  }
  const double rms_error_mm = std::sqrt(error_sq_sum / kDraws);
  std::printf(
      "[figure] noisy: tip error %.4f mm RMS, worst %.4f mm over %d draws; mean rms "
      "residual %.4f mm (expected %.4f mm)\n",
      rms_error_mm, worst_mm, kDraws, rms_sum / kDraws, expected_rms);
  EXPECT_LT(rms_error_mm, 0.02);
  for (int a = 0; a < 3; ++a) {
    const double ratio = std::sqrt(spread(a, a) / reported(a, a));
    std::printf("[figure] noisy: tip %c spread %.4f mm, reported %.4f mm (ratio %.2f)\n", "xyz"[a],
                std::sqrt(spread(a, a)), std::sqrt(reported(a, a)), ratio);
    EXPECT_GT(ratio, 0.6) << "axis " << a;
    EXPECT_LT(ratio, 1.6) << "axis " << a;
  }
}

TEST(ToolTip, FewerThanMinPosesFail) {
  std::vector<Eigen::Matrix3d> orientations = Orientations();
  orientations.resize(3);
  const ToolTipFitResult r = FitToolTip(Poses(orientations), {});
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.failure_reason, "TOO_FEW_POSES");
  EXPECT_THAT(r.failure_message, HasSubstr("only 3 poses, fewer than 4"));
  EXPECT_EQ(r.failure_figure, 3.0);
  EXPECT_EQ(r.failure_limit, 4.0);
}

// Turns about one axis leave the tip's component along that axis (here the vertical, the
// flange's z: the tool's length) traded against the point's height.
TEST(ToolTip, RotationsAboutOneAxisAreIllConditioned) {
  std::vector<Eigen::Matrix3d> orientations;
  for (const double deg : {-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0}) {
    orientations.push_back(About(Eigen::Vector3d::UnitZ(), deg));
  }
  const ToolTipFitResult r = FitToolTip(Poses(orientations), {});
  std::printf("[figure] turns about one axis: condition number %.3g\n", r.condition_number);
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.failure_reason, "ILL_CONDITIONED");
  EXPECT_GT(r.failure_figure, 1e6);
  EXPECT_EQ(r.failure_figure, r.condition_number);
  EXPECT_EQ(r.failure_limit, 50.0);
}

TEST(ToolTip, AThreeMillimetreOutlierIsResidualTooLarge) {
  std::vector<Eigen::Isometry3d> poses = Poses(Orientations());
  const std::size_t bad = 6;
  poses[bad].translation() += 3.0 * Eigen::Vector3d(0.6, -0.48, 0.64);  // 3 mm
  const ToolTipFitResult r = FitToolTip(poses, {});
  std::printf(
      "[figure] 3 mm outlier: rms residual %.4f mm (limit %.2f), max %.4f mm at pose "
      "%zu, tip moved %.4f mm\n",
      r.rms_residual_mm, r.failure_limit, r.max_residual_mm,
      static_cast<std::size_t>(std::max_element(r.residuals_mm.begin(), r.residuals_mm.end()) -
                               r.residuals_mm.begin()),
      (r.tip_wrist_mm - kTipMm).norm());
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.failure_reason, "RESIDUAL_TOO_LARGE");
  EXPECT_EQ(r.failure_figure, r.rms_residual_mm);
  EXPECT_EQ(r.failure_limit, 0.3);
  EXPECT_GT(r.failure_figure, r.failure_limit);
  ASSERT_EQ(r.residuals_mm.size(), poses.size());
  EXPECT_EQ(r.max_residual_mm, r.residuals_mm[bad]);
  EXPECT_GT(r.max_residual_mm, 1.5);
  EXPECT_LT(r.max_residual_mm, 3.0);
}

TEST(ToolTip, InvalidSettingsThrow) {
  const std::vector<Eigen::Isometry3d> poses = Poses(Orientations());
  ToolTipFitSettings s;
  s.min_poses = 2;
  EXPECT_THAT([&] { FitToolTip(poses, s); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("got min_poses 2")));
  s = {};
  s.max_condition_number = 1.0;
  EXPECT_THAT([&] { FitToolTip(poses, s); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("gates positive")));
  s = {};
  s.max_rms_residual_mm = 0.0;
  EXPECT_THAT([&] { FitToolTip(poses, s); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("gates positive")));
  s = {};
  s.max_rms_residual_mm = std::nan("");
  EXPECT_THAT([&] { FitToolTip(poses, s); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("gates positive")));
  // Invalid settings throw even without data.
  s = {};
  s.min_poses = 0;
  EXPECT_THROW(FitToolTip({}, s), std::invalid_argument);
}

}  // namespace
}  // namespace cellsrv::calibration
