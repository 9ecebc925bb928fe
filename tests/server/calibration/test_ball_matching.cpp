// Ball matching on synthetic sweeps with known truth, made as the cell makes them
// (server/cell/src/calibration_laser.cpp): a 25.4 mm ball at a known base point, a true mounting
// that is the drawing times a known error, the procedure's plan (the locate sweep, the
// orientation stage's field positions, the translation stage's tilts and turns) planned with
// the estimate, flange poses every 0.02 mm along each sweep (10 mm/s at 500 Hz), and each
// profile the cut of the TRUE laser plane with the ball as the sensor's columns see it from the
// laser origin. Every generator is seeded. Figures are printed with "[figure]".

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <functional>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/calibration/ball_matching.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::calibration {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

constexpr double kBallDiameterMm = 25.4;
constexpr double kBallRadiusMm = 0.5 * kBallDiameterMm;

// The sensor (drivers/include/cellsrv/drivers/profile_scanner.h): 1280 columns fanned from the
// laser origin over the YZ plane, 50 mm wide at the far end of the 80 to 130 mm range.
constexpr int kColumns = 1280;
constexpr double kZMinMm = 80.0;
constexpr double kZMaxMm = 130.0;
constexpr double kFieldWidthMm = 50.0;

// The procedure's plan, as server/cell/src/calibration_laser.cpp and calibration.cpp have it
// (the test links the algorithm only; keep these in step with the cell).
constexpr std::array<std::array<double, 2>, 9> kFieldPositions{{{-8.0, 97.0},
                                                                {8.0, 97.0},
                                                                {0.0, 118.0},
                                                                {-8.0, 118.0},
                                                                {8.0, 118.0},
                                                                {0.0, 107.0},
                                                                {0.0, 97.0},
                                                                {-8.0, 107.0},
                                                                {8.0, 107.0}}};
constexpr double kCentreRangeMm = 107.0;
constexpr double kSweepMarginMm = 4.0;
constexpr double kLocateMarginMm = 14.0;

// Flange z down, x along +X.
Eigen::Matrix3d ReferenceFlangeOrientation() {
  Eigen::Matrix3d R;
  R.col(0) = Eigen::Vector3d::UnitX();
  R.col(1) = -Eigen::Vector3d::UnitY();
  R.col(2) = -Eigen::Vector3d::UnitZ();
  return R;
}

std::vector<Eigen::Matrix3d> TranslationOrientations(int count, double max_tilt_rad) {
  const Eigen::Matrix3d R_ref = ReferenceFlangeOrientation();
  const auto tilt = [&](double axis_deg) -> Eigen::Matrix3d {
    const double a = DegToRad(axis_deg);
    return Eigen::AngleAxisd(max_tilt_rad, Eigen::Vector3d(std::cos(a), std::sin(a), 0.0))
               .toRotationMatrix() *
           R_ref;
  };
  const auto turn = [&](double deg) -> Eigen::Matrix3d {
    return Eigen::AngleAxisd(DegToRad(deg), Eigen::Vector3d::UnitZ()).toRotationMatrix() * R_ref;
  };
  const std::vector<Eigen::Matrix3d> all{tilt(0.0),   tilt(90.0),   turn(90.0),  tilt(180.0),
                                         tilt(270.0), turn(-90.0),  turn(45.0),  turn(-45.0),
                                         tilt(45.0),  tilt(135.0),  tilt(225.0), tilt(315.0),
                                         turn(135.0), turn(-135.0), turn(180.0)};
  return {all.begin(), all.begin() + std::min<std::size_t>(all.size(), count - 1)};
}

// The flange poses that take the ball's centre through the estimated laser frame `X` from
// (+half_length, y, z) to (-half_length, y, z).
std::pair<Eigen::Isometry3d, Eigen::Isometry3d> PlanSweep(const Eigen::Vector3d& ball,
                                                          const Eigen::Matrix3d& R_base_laser,
                                                          double y, double z, double half_length,
                                                          const Eigen::Isometry3d& X) {
  const auto wrist = [&](double x) {
    Eigen::Isometry3d T_base_laser = Eigen::Isometry3d::Identity();
    T_base_laser.linear() = R_base_laser;
    T_base_laser.translation() = ball - R_base_laser * Eigen::Vector3d(x, y, z);
    return T_base_laser * X.inverse();
  };
  return {wrist(half_length), wrist(-half_length)};
}

Eigen::Isometry3d Mounting(const Eigen::Vector3d& t_mm, const Eigen::Matrix3d& R) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = t_mm;
  return T;
}

// The drawing's mounting: 20 mm along the flange's x, 45 mm along its z, axes parallel.
Eigen::Isometry3d Drawing() {
  return Mounting(Eigen::Vector3d(20.0, 0.0, 45.0), Eigen::Matrix3d::Identity());
}

Eigen::Vector3d RandomDirection(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  return Eigen::Vector3d(normal(rng), normal(rng), normal(rng)).normalized();
}

// The drawing times a known error: `angle_rad` about a random axis, `shift_mm` in a random
// direction.
Eigen::Isometry3d TrueMounting(std::uint64_t seed, double angle_rad = DegToRad(1.0),
                               double shift_mm = 3.0) {
  std::mt19937_64 rng(seed);
  const Eigen::Vector3d axis = RandomDirection(rng);
  const Eigen::Vector3d direction = RandomDirection(rng);
  return Drawing() * Mounting(shift_mm * direction, Eigen::AngleAxisd(angle_rad, axis).matrix());
}

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return RadToDeg(Eigen::AngleAxisd(a.transpose() * b).angle());
}

// The arm's own error: where the flange really is minus where the controller reports it [mm],
// as a function of the flange orientation.
using ArmError = std::function<Eigen::Vector3d(const Eigen::Matrix3d& R_base_wrist)>;

struct World {
  Eigen::Vector3d ball_centre_base_mm = Eigen::Vector3d(452.0, -118.0, 63.5);
  Eigen::Isometry3d T_wrist_laser = TrueMounting(1);
  /// The table is the plane this far below the ball's centre.
  double table_below_centre_mm = 40.0;
};

struct Measurement {
  double noise_sigma_mm = 0.0;  ///< Gaussian, along the laser's z.
  double spike_fraction = 0.0;  ///< Of the valid points, moved by 1 to 10 mm along the ray.
  bool table = false;           ///< The table is seen where the line misses the ball.
  double step_mm = 0.02;        ///< Between profiles: 10 mm/s at 500 Hz.
  ArmError arm_error;           ///< None when empty.
  std::uint64_t seed = 1;
};

struct Plan {
  Eigen::Isometry3d estimate = Drawing();  ///< The mounting the sweeps are planned with.
  /// Where the ball is said to be (the setup's ball_center_mm); the locate sweep finds it.
  Eigen::Vector3d ball_given_mm = Eigen::Vector3d(453.5, -119.0, 63.0);
  std::vector<std::array<double, 2>> field_positions{kFieldPositions.begin(),
                                                     kFieldPositions.begin() + 5};
  std::vector<Eigen::Matrix3d> orientations = TranslationOrientations(9, DegToRad(15.0));
};

struct SweepStats {
  std::int64_t ball_points = 0;
  std::int64_t table_points = 0;
  std::int64_t spikes = 0;
};

// The columns' ray directions (y, z) in the laser plane, evenly spaced in angle over the field,
// so the spacing of the points along the line is proportional to z.
const std::vector<Eigen::Vector2d>& Columns() {
  static const std::vector<Eigen::Vector2d> columns = [] {
    const double a_max = std::atan2(0.5 * kFieldWidthMm, kZMaxMm);
    std::vector<Eigen::Vector2d> d;
    for (int i = 0; i < kColumns; ++i) {
      const double a = -a_max + 2.0 * a_max * i / (kColumns - 1);
      d.emplace_back(std::sin(a), std::cos(a));
    }
    return d;
  }();
  return columns;
}

class Cell {
 public:
  Cell(World world, Measurement measurement)
      : world_(std::move(world)), measurement_(std::move(measurement)), rng_(measurement_.seed) {}

  const SweepStats& stats() const { return stats_; }

  // One sweep of the flange from `start` to `end` (same orientation) with the scanner running.
  BallSweep Sweep(const Eigen::Isometry3d& start, const Eigen::Isometry3d& end,
                  bool orientation_stage) {
    BallSweep sweep;
    sweep.orientation_stage = orientation_stage;
    const Eigen::Vector3d travel = end.translation() - start.translation();
    const int steps = static_cast<int>(std::lround(travel.norm() / measurement_.step_mm));
    sweep.profiles.reserve(static_cast<std::size_t>(steps) + 1);
    for (int k = 0; k <= steps; ++k) {
      SweepProfile profile;
      profile.sequence = ++sequence_;
      profile.T_base_wrist = start;
      profile.T_base_wrist.translation() += (static_cast<double>(k) / steps) * travel;
      Eigen::Isometry3d T_true_wrist = profile.T_base_wrist;
      if (measurement_.arm_error) {
        T_true_wrist.translation() += measurement_.arm_error(T_true_wrist.rotation());
      }
      Measure(T_true_wrist * world_.T_wrist_laser, profile.points_yz_mm);
      sweep.profiles.push_back(std::move(profile));
    }
    return sweep;
  }

 private:
  // The profile of the true laser pose: each column's ray from the laser origin to its first
  // hit, the ball's near side or the table, kept within the range.
  void Measure(const Eigen::Isometry3d& T_base_laser, std::vector<Eigen::Vector2d>& points) {
    const Eigen::Vector3d c = T_base_laser.inverse() * world_.ball_centre_base_mm;
    const double rho2 = kBallRadiusMm * kBallRadiusMm - c.x() * c.x();  // the cut's radius^2
    const Eigen::Vector2d c_yz(c.y(), c.z());
    const Eigen::Matrix3d R = T_base_laser.rotation();
    const double table_z = world_.ball_centre_base_mm.z() - world_.table_below_centre_mm;
    std::normal_distribution<double> noise(0.0, measurement_.noise_sigma_mm);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    for (const Eigen::Vector2d& d : Columns()) {
      double s = -1.0;  // along the ray
      bool ball = false;
      if (rho2 > 0.0) {
        const double b = d.dot(c_yz);
        const double disc = b * b - (c_yz.squaredNorm() - rho2);
        if (disc >= 0.0 && b - std::sqrt(disc) > 0.0) {
          s = b - std::sqrt(disc);
          ball = true;
        }
      }
      if (!ball) {
        if (!measurement_.table) continue;
        const double dz = (R.col(1) * d.x() + R.col(2) * d.y()).z();
        if (dz >= 0.0) continue;
        s = (table_z - T_base_laser.translation().z()) / dz;
      }
      if (s <= 0.0) continue;
      const double z = s * d.y();
      if (z < kZMinMm || z > kZMaxMm) continue;
      (ball ? stats_.ball_points : stats_.table_points)++;
      // The sensor's error is along z; the point stays on its column's ray.
      double error_z = measurement_.noise_sigma_mm > 0.0 ? noise(rng_) : 0.0;
      if (measurement_.spike_fraction > 0.0 && unit(rng_) < measurement_.spike_fraction) {
        error_z += (unit(rng_) < 0.5 ? -1.0 : 1.0) * (1.0 + 9.0 * unit(rng_));
        ++stats_.spikes;
      }
      points.push_back((s + error_z / d.y()) * d);
    }
  }

  World world_;
  Measurement measurement_;
  std::mt19937_64 rng_;
  std::uint64_t sequence_ = 0;
  SweepStats stats_;
};

struct Calibration {
  std::vector<BallSweep> sweeps;  ///< The orientation stage's, then the translation stage's.
  Eigen::Vector3d located_mm = Eigen::Vector3d::Zero();  ///< The locate sweep's centre.
  SweepStats stats;
};

// The procedure: the locate sweep with the estimate around the given ball, then the orientation
// and translation sweeps around the centre it found, all planned with the estimate.
Calibration RunProcedure(const World& world, const Measurement& measurement, const Plan& plan) {
  Cell cell(world, measurement);
  const Eigen::Matrix3d R_ref = ReferenceFlangeOrientation();
  const double half = kBallRadiusMm + kSweepMarginMm;
  Calibration out;
  {
    const auto [start, end] = PlanSweep(plan.ball_given_mm, R_ref, 0.0, kCentreRangeMm,
                                        kBallRadiusMm + kLocateMarginMm, plan.estimate);
    const BallSweep locate = cell.Sweep(start, end, false);
    const SphereFitResult found = MeasureBallCentre(locate, plan.estimate, {});
    EXPECT_TRUE(found.ok()) << found.failure_message;
    out.located_mm = found.centre_mm;
  }
  for (const auto& [y, z] : plan.field_positions) {
    const auto [start, end] = PlanSweep(out.located_mm, R_ref, y, z, half, plan.estimate);
    out.sweeps.push_back(cell.Sweep(start, end, true));
  }
  for (const Eigen::Matrix3d& R : plan.orientations) {
    const auto [start, end] =
        PlanSweep(out.located_mm, R, 0.0, kCentreRangeMm, half, plan.estimate);
    out.sweeps.push_back(cell.Sweep(start, end, false));
  }
  out.stats = cell.stats();
  return out;
}

struct Errors {
  double translation_mm = 0.0;
  double rotation_deg = 0.0;
  double centre_mm = 0.0;
};

Errors ErrorsOf(const BallMatchingResult& r, const World& world) {
  return {(r.T_wrist_laser.translation() - world.T_wrist_laser.translation()).norm(),
          AngleDeg(r.T_wrist_laser.rotation(), world.T_wrist_laser.rotation()),
          (r.ball_centre_base_mm - world.ball_centre_base_mm).norm()};
}

int UsedSweeps(const BallMatchingResult& r) {
  return static_cast<int>(
      std::count_if(r.sweeps.begin(), r.sweeps.end(), [](const SweepFit& f) { return f.used; }));
}

void PrintFigures(const char* what, const BallMatchingResult& r, const World& world) {
  const Errors e = ErrorsOf(r, world);
  std::printf(
      "[figure] %s: %.3g mm, %.3g deg from the truth, ball centre %.3g mm; %d iterations "
      "(last step %.2g rad), sweeps used %d of %zu, rms/max centre residual %.5f/%.5f mm, rms "
      "sphere residual %.5f mm, condition numbers %.1f/%.1f\n",
      what, e.translation_mm, e.rotation_deg, e.centre_mm, r.orientation_iterations,
      r.orientation_last_step_rad, UsedSweeps(r), r.sweeps.size(), r.rms_centre_residual_mm,
      r.max_centre_residual_mm, r.rms_sphere_residual_mm, r.orientation_condition_number,
      r.translation_condition_number);
}

std::string Describe(const BallMatchingResult& r) {
  std::string s = r.ok ? "ok" : r.failure_reason + ": " + r.failure_message;
  for (std::size_t i = 0; i < r.sweeps.size(); ++i) {
    if (!r.sweeps[i].used) {
      s += "\n  sweep " + std::to_string(i) + " rejected: " + r.sweeps[i].rejected_reason;
    }
  }
  return s;
}

Measurement Noisy(std::uint64_t seed) {
  Measurement m;
  m.noise_sigma_mm = 0.03;
  m.spike_fraction = 0.001;
  m.table = true;
  m.seed = seed;
  return m;
}

// The data several tests share: the plan with the drawing and the 1 deg / 3 mm error.
const Calibration& ExactCalibration() {
  static const Calibration c = RunProcedure(World{}, Measurement{}, Plan{});
  return c;
}

TEST(BallMatching, ExactGeometryRecoversTheMounting) {
  const World world;
  const Calibration& c = ExactCalibration();
  const BallMatchingResult r = SolveBallMatching(c.sweeps, Drawing(), {});
  ASSERT_TRUE(r.ok) << Describe(r);
  PrintFigures("exact geometry", r, world);
  const Errors e = ErrorsOf(r, world);
  EXPECT_TRUE(r.orientation_converged);
  EXPECT_LT(e.translation_mm, 1e-4);
  EXPECT_LT(e.rotation_deg, 1e-5);
  EXPECT_LT(e.centre_mm, 1e-4);
  EXPECT_EQ(UsedSweeps(r), static_cast<int>(c.sweeps.size())) << Describe(r);
  EXPECT_EQ(r.distinct_orientations, 9);
}

// The table 40 mm under the ball's centre lies at 137 to 147 mm along the laser's z in this plan,
// beyond the 130 mm range, so the sensor never sees it; the ball on a short stem (the table
// 20 mm under its centre) puts it in range wherever the line misses the ball.
TEST(BallMatching, NoiseSpikesAndTableWithin10MicrometresAnd5Millidegrees) {
  for (const double table_below_centre_mm : {40.0, 20.0}) {
    SCOPED_TRACE(::testing::Message() << "table " << table_below_centre_mm << " mm down");
    World world;
    world.table_below_centre_mm = table_below_centre_mm;
    const Calibration c = RunProcedure(world, Noisy(7), Plan{});
    std::printf(
        "[figure] table %.0f mm under the centre: %lld ball points, %lld table points, "
        "%lld spikes\n",
        table_below_centre_mm, static_cast<long long>(c.stats.ball_points),
        static_cast<long long>(c.stats.table_points), static_cast<long long>(c.stats.spikes));
    if (table_below_centre_mm < 30.0) {
      EXPECT_GT(c.stats.table_points, c.stats.ball_points / 2);
    }
    const BallMatchingResult r = SolveBallMatching(c.sweeps, Drawing(), {});
    ASSERT_TRUE(r.ok) << Describe(r);
    PrintFigures("noise, spikes and table", r, world);
    const Errors e = ErrorsOf(r, world);
    EXPECT_TRUE(r.orientation_converged);
    EXPECT_LT(e.translation_mm, 0.01);
    EXPECT_LT(e.rotation_deg, 0.005);
    EXPECT_LT(e.centre_mm, 0.01);
    EXPECT_EQ(UsedSweeps(r), static_cast<int>(c.sweeps.size())) << Describe(r);
    // The sphere fits see the sensor's noise along the ball's normal, and drop the table.
    EXPECT_GT(r.rms_sphere_residual_mm, 0.01);
    EXPECT_LT(r.rms_sphere_residual_mm, 0.035);
    EXPECT_LT(r.inliers, c.stats.ball_points);
    EXPECT_GT(r.inliers, 0.9 * static_cast<double>(c.stats.ball_points));
  }
}

// 5 deg in yaw, pitch and roll (8.6 deg in all) and 3 mm off: the sweeps are planned with the
// wrong estimate, so the ball is millimetres from where the plan puts it in the field of view
// and the first assembled spheres are sheared by several millimetres.
TEST(BallMatching, ConvergesFromFiveDegreesOffInYawPitchAndRoll) {
  World world;
  std::mt19937_64 rng(11);
  const Eigen::Matrix3d error = (Eigen::AngleAxisd(DegToRad(5.0), Eigen::Vector3d::UnitZ()) *
                                 Eigen::AngleAxisd(DegToRad(5.0), Eigen::Vector3d::UnitY()) *
                                 Eigen::AngleAxisd(DegToRad(5.0), Eigen::Vector3d::UnitX()))
                                    .toRotationMatrix();
  world.T_wrist_laser = Drawing() * Mounting(3.0 * RandomDirection(rng), error);
  std::printf("[figure] start %.4f deg, %.4f mm from the truth\n",
              AngleDeg(Drawing().rotation(), world.T_wrist_laser.rotation()),
              (Drawing().translation() - world.T_wrist_laser.translation()).norm());
  const Plan plan;
  const Calibration c = RunProcedure(world, Noisy(8), plan);
  // Where the laser really saw the ball in the middle of each sweep, against the plan's place.
  std::string offsets;
  double worst_mm = 0.0;
  for (const BallSweep& sweep : c.sweeps) {
    const Eigen::Isometry3d& mid = sweep.profiles[sweep.profiles.size() / 2].T_base_wrist;
    const Eigen::Vector3d seen = (mid * world.T_wrist_laser).inverse() * world.ball_centre_base_mm;
    const Eigen::Vector3d planned = (mid * plan.estimate).inverse() * c.located_mm;
    worst_mm = std::max(worst_mm, (seen - planned).norm());
    offsets += " " + std::to_string((seen - planned).norm()).substr(0, 5);
  }
  std::printf("[figure] the ball off its planned place in the laser frame [mm]:%s\n",
              offsets.c_str());
  EXPECT_GT(worst_mm, 10.0);
  const BallMatchingResult r = SolveBallMatching(c.sweeps, plan.estimate, {});
  ASSERT_TRUE(r.ok) << Describe(r);
  PrintFigures("from 5 deg off", r, world);
  const Errors e = ErrorsOf(r, world);
  EXPECT_TRUE(r.orientation_converged);
  EXPECT_LT(e.translation_mm, 0.01);
  EXPECT_LT(e.rotation_deg, 0.005);
  EXPECT_LT(e.centre_mm, 0.01);
}

// The arm's nominal kinematics is off by about 0.1 mm, smoothly with the flange orientation
// (heading and tilt): zero at the reference orientation, different at every other. A constant
// offset in the flange frame would hide in the mounting; this one cannot, so the centres no
// longer agree on one ball and the residuals show it.
TEST(BallMatching, ArmErrorGrowsTheResidualsAndStillSucceeds) {
  const World world;
  const BallMatchingResult exact = SolveBallMatching(ExactCalibration().sweeps, Drawing(), {});
  ASSERT_TRUE(exact.ok) << Describe(exact);
  Measurement m;
  double worst_offset_mm = 0.0;
  m.arm_error = [](const Eigen::Matrix3d& R) -> Eigen::Vector3d {
    const double heading = std::atan2(R(1, 0), R(0, 0));
    const Eigen::Vector3d lean = -R.col(2) - Eigen::Vector3d::UnitZ();  // 0 pointing down
    return 0.1 * Eigen::Vector3d(std::sin(2.0 * heading) + 4.0 * lean.y(),
                                 std::cos(2.0 * heading) - 1.0 + 4.0 * lean.x(),
                                 -0.5 * (1.0 - std::cos(heading)) + 8.0 * lean.squaredNorm());
  };
  for (const Eigen::Matrix3d& R : Plan{}.orientations) {
    worst_offset_mm = std::max(worst_offset_mm, m.arm_error(R).norm());
  }
  EXPECT_EQ(m.arm_error(ReferenceFlangeOrientation()).norm(), 0.0);
  const Calibration c = RunProcedure(world, m, Plan{});
  const BallMatchingResult r = SolveBallMatching(c.sweeps, Drawing(), {});
  ASSERT_TRUE(r.ok) << Describe(r);
  PrintFigures("arm error", r, world);
  std::printf(
      "[figure] arm error: worst offset %.4f mm; rms centre residual %.2g mm without, "
      "%.4f mm with\n",
      worst_offset_mm, exact.rms_centre_residual_mm, r.rms_centre_residual_mm);
  EXPECT_GT(r.rms_centre_residual_mm, 0.01);
  EXPECT_GT(r.rms_centre_residual_mm, 100.0 * exact.rms_centre_residual_mm);
  EXPECT_GT(r.max_centre_residual_mm, r.rms_centre_residual_mm);
  EXPECT_LT(r.max_centre_residual_mm, worst_offset_mm);
  // The sweeps themselves stay spheres: the arm's error is constant along each.
  EXPECT_LT(r.rms_sphere_residual_mm, 1e-4);
  // The arm's error shows in the mounting no more than its own size; the orientation stage
  // sees none of it.
  const Errors e = ErrorsOf(r, world);
  EXPECT_LT(e.translation_mm, worst_offset_mm);
  EXPECT_LT(e.rotation_deg, 1e-4);
}

TEST(BallMatching, FewerThanThreeOrientationSweepsFail) {
  const Calibration& c = ExactCalibration();
  std::vector<BallSweep> sweeps;
  for (std::size_t i = 0; i < c.sweeps.size(); ++i) {
    if (i >= 2 && i < 5) continue;  // keep two of the five field positions
    sweeps.push_back(c.sweeps[i]);
  }
  const BallMatchingResult r = SolveBallMatching(sweeps, Drawing(), {});
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.failure_reason, "TOO_FEW_VALID_SWEEPS");
  EXPECT_THAT(r.failure_message, HasSubstr("only 2 valid sweeps"));
  EXPECT_EQ(r.failure_figure, 2.0);
  EXPECT_EQ(r.failure_limit, 3.0);
}

TEST(BallMatching, TranslationSweepsAtOneOrientationFail) {
  const Calibration& c = ExactCalibration();
  std::vector<BallSweep> sweeps(c.sweeps.begin(), c.sweeps.begin() + 5);
  for (int k = 0; k < 4; ++k) sweeps.push_back(c.sweeps[5]);  // all at the first tilt
  const BallMatchingResult r = SolveBallMatching(sweeps, Drawing(), {});
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.failure_reason, "TOO_FEW_ORIENTATIONS") << Describe(r);
  EXPECT_EQ(r.distinct_orientations, 2);
  EXPECT_EQ(r.failure_figure, 2.0);
  EXPECT_EQ(r.failure_limit, 3.0);
  // The orientation stage alone still found the plane.
  EXPECT_TRUE(r.orientation_converged);
}

TEST(BallMatching, CollinearFieldPositionsAreIllConditioned) {
  Plan plan;
  plan.field_positions = {{0.0, 97.0}, {0.0, 107.0}, {0.0, 118.0}};  // along the range only
  plan.orientations.clear();
  const Calibration c = RunProcedure(World{}, Measurement{}, plan);
  const BallMatchingResult r = SolveBallMatching(c.sweeps, Drawing(), {});
  std::printf("[figure] collinear field positions: orientation condition number %.3g\n",
              r.orientation_condition_number);
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.failure_reason, "ILL_CONDITIONED") << Describe(r);
  EXPECT_GT(r.failure_figure, 200.0);
  EXPECT_EQ(r.failure_limit, 200.0);
  EXPECT_EQ(r.failure_figure, r.orientation_condition_number);
}

TEST(BallMatching, ASweepWithNearlyNoPointsIsRejectedAndTheRestSolve) {
  const World world;
  std::vector<BallSweep> sweeps = ExactCalibration().sweeps;
  // The fifth field position keeps one point in 4000 (a dirty window, the ball out of view).
  std::int64_t seen = 0;
  std::int64_t kept = 0;
  for (SweepProfile& p : sweeps[4].profiles) {
    std::vector<Eigen::Vector2d> few;
    for (const Eigen::Vector2d& yz : p.points_yz_mm) {
      if (seen++ % 4000 == 0) few.push_back(yz);
    }
    kept += static_cast<std::int64_t>(few.size());
    p.points_yz_mm = std::move(few);
  }
  ASSERT_GT(kept, 0);
  ASSERT_LT(kept, 500);
  const BallMatchingResult r = SolveBallMatching(sweeps, Drawing(), {});
  ASSERT_TRUE(r.ok) << Describe(r);
  EXPECT_FALSE(r.sweeps[4].used);
  EXPECT_EQ(r.sweeps[4].points, kept);
  EXPECT_THAT(r.sweeps[4].rejected_reason,
              HasSubstr("only " + std::to_string(kept) + " valid points, fewer than 500"));
  EXPECT_EQ(UsedSweeps(r), static_cast<int>(sweeps.size()) - 1);
  const Errors e = ErrorsOf(r, world);
  EXPECT_LT(e.translation_mm, 1e-4);
  EXPECT_LT(e.rotation_deg, 1e-5);
}

// A sweep whose ball is 2 mm from where the others put it (the ball knocked, or the flange
// poses of another sweep): its centre cannot agree with the mounting.
TEST(BallMatching, AMisplacedBallIsResidualTooLarge) {
  std::vector<BallSweep> sweeps = ExactCalibration().sweeps;
  const std::size_t bad = 7;  // a translation sweep
  ASSERT_FALSE(sweeps[bad].orientation_stage);
  for (SweepProfile& p : sweeps[bad].profiles) {
    p.T_base_wrist.translation() += Eigen::Vector3d(2.0, 0.0, 0.0);
  }
  const BallMatchingResult r = SolveBallMatching(sweeps, Drawing(), {});
  std::printf(
      "[figure] misplaced sweep: max centre residual %.4f mm (that sweep's %.4f mm), "
      "limit %.2f mm\n",
      r.max_centre_residual_mm, r.sweeps[bad].centre_residual_mm, r.failure_limit);
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.failure_reason, "RESIDUAL_TOO_LARGE") << Describe(r);
  EXPECT_EQ(r.failure_figure, r.max_centre_residual_mm);
  EXPECT_EQ(r.failure_limit, BallMatchingSettings{}.max_centre_residual_mm);
  EXPECT_GT(r.failure_figure, r.failure_limit);
  EXPECT_EQ(r.sweeps[bad].centre_residual_mm, r.max_centre_residual_mm);
}

TEST(BallMatching, InvalidSettingsThrow) {
  const std::vector<BallSweep> none;
  const auto solve = [&](const BallMatchingSettings& s) {
    return SolveBallMatching(none, Drawing(), s);
  };
  const auto with = [](const std::function<void(BallMatchingSettings&)>& change) {
    BallMatchingSettings s;
    change(s);
    return s;
  };
  EXPECT_THAT([&] { solve(with([](auto& s) { s.ball_diameter_mm = 0.0; })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("ball_diameter_mm")));
  EXPECT_THAT([&] { solve(with([](auto& s) { s.ball_diameter_mm = std::nan(""); })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("ball_diameter_mm")));
  EXPECT_THAT([&] { solve(with([](auto& s) { s.min_orientation_sweeps = 2; })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("min_orientation_sweeps")));
  EXPECT_THAT([&] { solve(with([](auto& s) { s.min_translation_orientations = 2; })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("min_translation_orientations")));
  EXPECT_THAT([&] { solve(with([](auto& s) { s.min_points_per_sweep = 9; })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("min_points_per_sweep")));
  EXPECT_THAT([&] { solve(with([](auto& s) { s.max_orientation_iterations = 0; })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("max_orientation_iterations")));
  EXPECT_THAT([&] { solve(with([](auto& s) { s.orientation_tolerance_rad = 0.0; })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("orientation_tolerance_rad")));
  EXPECT_THAT([&] { solve(with([](auto& s) { s.max_sweep_rms_mm = -0.1; })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("gates")));
  EXPECT_THAT([&] { solve(with([](auto& s) { s.max_centre_residual_mm = std::nan(""); })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("gates")));
  EXPECT_THAT([&] { solve(with([](auto& s) { s.max_condition_number = 1.0; })); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("condition")));
  // Valid settings and no data: a failed result, not an exception.
  const BallMatchingResult r = solve({});
  EXPECT_FALSE(r.ok);
  EXPECT_EQ(r.failure_reason, "TOO_FEW_VALID_SWEEPS");
}

// The reported covariance of the translation against its spread over seeded noise draws (the
// same truth and plan, the sweeps at the cell's fastest 50 mm/s so that 20 draws stay quick).
TEST(BallMatching, TranslationSpreadMatchesTheReportedCovariance) {
  const World world;
  constexpr int kDraws = 20;
  std::vector<Eigen::Vector3d> t;
  std::vector<Eigen::Vector3d> r_err;
  Eigen::Matrix<double, 6, 6> reported = Eigen::Matrix<double, 6, 6>::Zero();
  for (int k = 0; k < kDraws; ++k) {
    Measurement m = Noisy(1000 + static_cast<std::uint64_t>(k));
    m.step_mm = 0.1;
    const Calibration c = RunProcedure(world, m, Plan{});
    const BallMatchingResult r = SolveBallMatching(c.sweeps, Drawing(), {});
    ASSERT_TRUE(r.ok) << Describe(r);
    t.push_back(r.T_wrist_laser.translation() - world.T_wrist_laser.translation());
    // The rotation error in the flange frame, as the covariance has it.
    const Eigen::AngleAxisd d(r.T_wrist_laser.rotation() *
                              world.T_wrist_laser.rotation().transpose());
    r_err.push_back(d.angle() * d.axis());
    reported += r.covariance / kDraws;
  }
  const auto spread = [&](const std::vector<Eigen::Vector3d>& v, Eigen::Vector3d& mean) {
    mean.setZero();
    for (const auto& x : v) mean += x / kDraws;
    Eigen::Matrix3d s = Eigen::Matrix3d::Zero();
    for (const auto& x : v) s += (x - mean) * (x - mean).transpose() / (kDraws - 1);
    return s;
  };
  Eigen::Vector3d t_mean;
  Eigen::Vector3d r_mean;
  const Eigen::Matrix3d t_spread = spread(t, t_mean);
  const Eigen::Matrix3d r_spread = spread(r_err, r_mean);
  for (int a = 0; a < 3; ++a) {
    const double measured = std::sqrt(t_spread(a, a));
    const double predicted = std::sqrt(reported(a, a));
    const double measured_r = std::sqrt(r_spread(a, a));
    const double predicted_r = std::sqrt(reported(3 + a, 3 + a));
    std::printf(
        "[figure] covariance axis %c: translation spread %.3g mm, reported %.3g mm "
        "(ratio %.2f), bias %.3g mm; rotation spread %.3g rad, reported %.3g rad "
        "(ratio %.2f), bias %.3g rad\n",
        "xyz"[a], measured, predicted, measured / predicted, t_mean(a), measured_r, predicted_r,
        measured_r / predicted_r, r_mean(a));
    // What the translation inherits from the orientation: t absorbs -e x m, m the ball's
    // centre in the flange frame seen with a zero translation (about 107 mm along the laser's z).
    const Eigen::Vector3d m =
        world.T_wrist_laser.rotation() * Eigen::Vector3d(0.0, 0.0, kCentreRangeMm);
    Eigen::Matrix3d skew;
    skew << 0.0, -m.z(), m.y(), m.z(), 0.0, -m.x(), -m.y(), m.x(), 0.0;
    const Eigen::Matrix3d carried =
        reported.block<3, 3>(0, 0) + skew * reported.block<3, 3>(3, 3) * skew.transpose();
    std::printf(
        "[figure] covariance axis %c: with the orientation's uncertainty carried over "
        "the translation's would be %.3g mm (ratio %.2f)\n",
        "xyz"[a], std::sqrt(carried(a, a)), measured / std::sqrt(carried(a, a)));
    EXPECT_GT(measured / predicted, 1.0 / 3.0) << "axis " << a;
    EXPECT_LT(measured / predicted, 3.0) << "axis " << a;
  }
}

}  // namespace
}  // namespace cellsrv::calibration
