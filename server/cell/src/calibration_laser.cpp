// The laser plane's calibration by ball matching, and its re-check: the sweeps the procedure
// plans around the ball, the data handed to calibration::SolveBallMatching, and the record it
// stores (docs/calibration.md).

#include <cmath>

#include <fmt/format.h>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/database.h"

namespace cellsrv {

namespace {

// Where the ball's centre sits in the laser frame (y, z) [mm] for the orientation stage's
// sweeps: a triangle first (three non-collinear places determine the orientation), then the
// corners and the middle. They spread across the line (y, for the rotation about the laser's
// z) and along the range (z, for the rotation about its y), inside the 80 to 130 mm range with
// the ball's near side (12.7 mm closer) still in it.
constexpr double kFieldPositions[][2] = {{-8.0, 97.0},  {8.0, 97.0},   {0.0, 118.0},
                                         {-8.0, 118.0}, {8.0, 118.0},  {0.0, 107.0},
                                         {0.0, 97.0},   {-8.0, 107.0}, {8.0, 107.0}};
// The ball's centre at mid-range for the other sweeps [mm].
constexpr double kCentreRangeMm = 107.0;
// How far past the ball's rim a sweep starts and ends [mm]; the locating sweep goes further, as
// the ball may be 10 mm off where it was said to be.
constexpr double kSweepMarginMm = 4.0;
constexpr double kLocateMarginMm = 14.0;
// The orientation sweeps are made again when the first estimate of the plane is further than
// this from the drawing [deg]: the ball then sat some 2 mm away from its planned place.
constexpr double kReplanDeg = 1.0;

// The flange poses of a sweep that takes the ball's centre through the laser frame from
// (+margin, y, z) to (-margin, y, z): the laser moves along its +x over the ball.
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

std::vector<storage::CalibrationFigure> Figures(
    std::initializer_list<std::pair<const char*, double>> list) {
  std::vector<storage::CalibrationFigure> out;
  for (const auto& [name, value] : list) out.push_back({name, value});
  return out;
}

}  // namespace

OperationSnapshot Cell::StartCalibrateLaser(const LaserCalibrationRequest& request,
                                            const CommandContext& command) {
  const CalibrationSetup& setup = options_.calibration;
  const Eigen::Vector3d ball = request.ball_center_mm.value_or(setup.ball_center_mm);
  const double diameter = request.ball_diameter_mm.value_or(setup.ball_diameter_mm);
  internal::CheckRange(ball.allFinite(), "ball_center_mm", "ball_center_mm must be finite");
  internal::CheckRange(std::isfinite(diameter) && diameter >= 5.0 && diameter <= 100.0,
                       "ball_diameter_mm",
                       fmt::format("ball_diameter_mm must be 5 to 100, got {}", diameter));
  internal::CheckRange(
      request.field_positions >= 3 && request.field_positions <= 9, "field_positions",
      fmt::format("field_positions must be 3 to 9, got {}", request.field_positions));
  internal::CheckRange(request.orientations >= 3 && request.orientations <= 16, "orientations",
                       fmt::format("orientations must be 3 to 16, got {}", request.orientations));
  internal::CheckRange(
      request.max_tilt_rad >= DegToRad(1.0) && request.max_tilt_rad <= DegToRad(45.0),
      "max_tilt_deg",
      fmt::format("max_tilt_deg must be 1 to 45, got {}", RadToDeg(request.max_tilt_rad)));
  internal::CheckRange(
      request.sweep_speed_mm_per_s >= 1.0 && request.sweep_speed_mm_per_s <= 50.0,
      "sweep_speed_mm_per_s",
      fmt::format("sweep_speed_mm_per_s must be 1 to 50, got {}", request.sweep_speed_mm_per_s));
  const double max_rate = hardware_->scanner().info().max_rate_hz;
  internal::CheckRange(
      request.scanner_rate_hz >= 50.0 && request.scanner_rate_hz <= max_rate, "scanner_rate_hz",
      fmt::format("scanner_rate_hz must be 50 to {}, got {}", max_rate, request.scanner_rate_hz));
  const Pose initial_pose = request.initial_T_wrist_laser.value_or(setup.laser_drawing);
  const std::string id = NewCalibrationId("laser", request.calibration_id);
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "CalibrateLaser", kRobotDevice);
  CheckCommand(command, "CalibrateLaser", kScannerDevice);
  internal::CheckNotJogging(hardware_->robot().ReadState());
  if (hardware_->scanner().mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running; stop it (StopProfileScanner) before a calibration");
  }
  if (hardware_->scanner().state() != Lifecycle::kActive) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_FAULT",
                fmt::format("the scanner is {}; reset it first",
                            LifecycleName(hardware_->scanner().state())));
  }
  // Reachability of the whole plan with the drawing's mounting, before the first motion.
  const Eigen::Isometry3d X0 = initial_pose.ToIsometry();
  const double radius = 0.5 * diameter;
  Robot& arm = hardware_->robot();
  const Eigen::Matrix3d R_ref = ReferenceFlangeOrientation();
  std::vector<Eigen::Matrix3d> plan_orientations{R_ref};
  for (const auto& R : CalibrationOrientations(request.orientations - 1, request.max_tilt_rad)) {
    plan_orientations.push_back(R);
  }
  for (const Eigen::Matrix3d& R_laser : plan_orientations) {
    const auto [start, end] =
        PlanSweep(ball, R_laser, 0.0, kCentreRangeMm, radius + kLocateMarginMm, X0);
    for (const auto& T : {start, end}) {
      arm.CheckReachable(Pose::FromIsometry(T * arm.tool().ToIsometry())).ThrowIfUnreachable();
    }
  }

  return operations_.Start(
      {.kind = "calibrate_laser",
       .target = storage::CalibrationRepository::ResourceName(id),
       .result_type = OperationResultType("calibrate_laser"),
       .devices = {kRobotDevice, kScannerDevice},
       .lease_id = command.lease_id,
       .detached = detach},
      [this, request, id, ball, diameter, X0, radius,
       plan_orientations](OperationContext& context) -> std::any {
        LaserCalibrationResult result;
        result.initial_T_wrist_laser = X0;
        calibration::BallMatchingSettings settings;
        settings.ball_diameter_mm = diameter;
        int total_sweeps = 1 + request.field_positions + request.orientations - 1;
        int done = 0;
        const auto sweep = [&](const Eigen::Vector3d& centre, const Eigen::Matrix3d& R_laser,
                               double y, double z, double half, const Eigen::Isometry3d& X,
                               const std::string& stage) {
          context.ReportProgress(fmt::format("{} sweep {} of {}", stage, done + 1, total_sweeps),
                                 90.0 * done / total_sweeps);
          const auto [start, end] = PlanSweep(centre, R_laser, y, z, half, X);
          LaserSweepRecord record = SweepLaser(context, start, end, request.sweep_speed_mm_per_s,
                                               request.scanner_rate_hz, stage);
          ++done;
          return record;
        };

        // Find the ball with the drawing's mounting, around where it was said to be.
        result.locate_sweep = sweep(ball, ReferenceFlangeOrientation(), 0.0, kCentreRangeMm,
                                    radius + kLocateMarginMm, X0, "locate");
        const calibration::SphereFitResult found =
            calibration::MeasureBallCentre(result.locate_sweep.sweep, X0, settings);
        if (!found.ok() || found.inliers < settings.min_points_per_sweep) {
          throw Error(ErrorCode::kFailedPrecondition, "BALL_NOT_FOUND",
                      fmt::format("no {} mm ball in the laser's view near ({:.1f}, {:.1f}, "
                                  "{:.1f}) mm: {} ball points, at least {} needed{}; check "
                                  "calibration.ball_center_mm",
                                  diameter, ball.x(), ball.y(), ball.z(), found.inliers,
                                  settings.min_points_per_sweep,
                                  found.ok() ? "" : " (" + found.failure_message + ")"));
        }
        const Eigen::Vector3d centre = found.centre_mm;

        const auto orientation_sweeps = [&](const Eigen::Isometry3d& X) {
          for (int k = 0; k < request.field_positions; ++k) {
            result.sweeps.push_back(sweep(centre, ReferenceFlangeOrientation(),
                                          kFieldPositions[k][0], kFieldPositions[k][1],
                                          radius + kSweepMarginMm, X, "orientation"));
          }
        };
        orientation_sweeps(X0);
        // The plane's orientation first: far off the drawing, the plan put the ball elsewhere in
        // the field of view than it meant to (and the turned sweeps would miss it), so the
        // orientation sweeps are made again, and the others planned, with the new estimate.
        std::vector<calibration::BallSweep> first;
        for (const LaserSweepRecord& r : result.sweeps) first.push_back(r.sweep);
        const calibration::BallMatchingResult oriented =
            calibration::SolvePlaneOrientation(first, X0, settings);
        Eigen::Isometry3d X1 = X0;
        if (oriented.ok) X1.linear() = oriented.T_wrist_laser.rotation();
        result.replanned_after_deg =
            RadToDeg(Eigen::AngleAxisd(X0.rotation().transpose() * X1.rotation()).angle());
        if (result.replanned_after_deg > kReplanDeg) {
          result.sweeps.clear();
          total_sweeps += request.field_positions;
          orientation_sweeps(X1);
        }
        const Eigen::Isometry3d& X_plan = X1;
        for (std::size_t j = 1; j < plan_orientations.size(); ++j) {
          result.sweeps.push_back(sweep(centre, plan_orientations[j], 0.0, kCentreRangeMm,
                                        radius + kSweepMarginMm, X_plan, "translation"));
        }
        MoveWristTo(context,
                    Eigen::Translation3d(0.0, 0.0, 30.0) *
                        hardware_->robot().ReadState().T_base_wrist.ToIsometry(),
                    true, 50.0, "the retract");

        context.ReportProgress("solving", 92.0);
        std::vector<calibration::BallSweep> sweeps;
        for (const LaserSweepRecord& r : result.sweeps) sweeps.push_back(r.sweep);
        result.solution = calibration::SolveBallMatching(sweeps, X_plan, settings);
        const calibration::BallMatchingResult& s = result.solution;
        if (!s.ok) {
          throw Error(ErrorCode::kFailedPrecondition, s.failure_reason,
                      fmt::format("{}: {:.6g}, limit {:.6g}; nothing was stored", s.failure_message,
                                  s.failure_figure, s.failure_limit));
        }
        context.ThrowIfCancelled("the laser calibration");

        storage::Calibration c;
        c.id = id;
        c.kind = storage::CalibrationKind::kLaser;
        c.display_name = request.display_name.empty() ? id : request.display_name;
        c.T_wrist_x = Pose::FromIsometry(s.T_wrist_laser);
        c.quality.rms_residual_mm = s.rms_centre_residual_mm;
        c.quality.inliers = s.inliers;
        c.quality.iterations = s.orientation_iterations;
        c.quality.converged = s.orientation_converged;
        c.produced_by = "operations/" + context.operation_id();
        const Eigen::Isometry3d change = X0.inverse() * s.T_wrist_laser;
        c.report.inputs = fmt::format(
            "ball matching on a {} mm ball given at ({:.3f}, {:.3f}, {:.3f}) mm, found at "
            "({:.3f}, {:.3f}, {:.3f}) mm; {} sweeps at the reference orientation, {} at other "
            "orientations (tilts up to {:.1f} deg); sweeps at {} mm/s, scanner at {} Hz; "
            "starting from T_wrist_laser ({:.3f}, {:.3f}, {:.3f}) mm{}",
            diameter, ball.x(), ball.y(), ball.z(), centre.x(), centre.y(), centre.z(),
            request.field_positions, plan_orientations.size() - 1, RadToDeg(request.max_tilt_rad),
            request.sweep_speed_mm_per_s, request.scanner_rate_hz, X0.translation().x(),
            X0.translation().y(), X0.translation().z(),
            result.replanned_after_deg > kReplanDeg
                ? fmt::format("; the orientation sweeps made again {:.2f} deg from the drawing",
                              result.replanned_after_deg)
                : "");
        c.report.figures = Figures({
            {"rms_centre_residual_mm", s.rms_centre_residual_mm},
            {"max_centre_residual_mm", s.max_centre_residual_mm},
            {"rms_sphere_residual_mm", s.rms_sphere_residual_mm},
            {"orientation_condition_number", s.orientation_condition_number},
            {"translation_condition_number", s.translation_condition_number},
            {"orientation_iterations", static_cast<double>(s.orientation_iterations)},
            {"orientation_last_step_rad", s.orientation_last_step_rad},
            {"distinct_orientations", static_cast<double>(s.distinct_orientations)},
            {"ball_center_x_mm", s.ball_centre_base_mm.x()},
            {"ball_center_y_mm", s.ball_centre_base_mm.y()},
            {"ball_center_z_mm", s.ball_centre_base_mm.z()},
            {"ball_diameter_mm", diameter},
            {"change_from_start_mm", change.translation().norm()},
            {"change_from_start_deg", RadToDeg(Eigen::AngleAxisd(change.rotation()).angle())},
            {"sweeps_used", static_cast<double>(std::count_if(
                                s.sweeps.begin(), s.sweeps.end(),
                                [](const calibration::SweepFit& f) { return f.used; }))},
            {"sweeps_made", static_cast<double>(s.sweeps.size())},
        });
        int checks = 0;
        for (std::size_t i = 0; i < s.sweeps.size(); ++i) {
          const calibration::SweepFit& f = s.sweeps[i];
          if (!f.used) continue;
          c.report.poses.push_back({result.sweeps[i].stage,
                                    Pose::FromIsometry(f.T_base_wrist_at_centre),
                                    f.centre_residual_mm});
          // The re-check repeats the first three turned sweeps and compares their centres.
          if (result.sweeps[i].stage == "translation" && checks < 3) {
            ++checks;
            // Measured with the final mounting (the solution's fits have no translation).
            const Eigen::Vector3d measured =
                calibration::MeasureBallCentre(result.sweeps[i].sweep, s.T_wrist_laser, settings)
                    .centre_mm;
            for (int a = 0; a < 3; ++a) {
              c.report.figures.push_back(
                  {fmt::format("check_{}_ball_center_{}_mm", checks, "xyz"[a]), measured(a)});
            }
          }
        }
        c.report.covariance_labels = {"tx_mm", "ty_mm", "tz_mm", "rx_rad", "ry_rad", "rz_rad"};
        c.report.covariance.assign(s.covariance.data(), s.covariance.data() + 36);
        context.ReportProgress("storing", 98.0);
        result.calibration = StoreCalibration(c, request.keep_current);
        return result;
      });
}

VerifyCalibrationResult Cell::VerifyLaser(OperationContext& context,
                                          const storage::Calibration& calibration,
                                          double tolerance_mm) {
  const auto figure = [&](const std::string& name) {
    for (const auto& f : calibration.report.figures) {
      if (f.name == name) return f.value;
    }
    throw Error(ErrorCode::kFailedPrecondition, "CALIBRATION_INCOMPLETE",
                fmt::format("calibrations/{} has no figure {}: it was not made by ball matching "
                            "and cannot be re-checked",
                            calibration.id, name));
  };
  calibration::BallMatchingSettings settings;
  settings.ball_diameter_mm = figure("ball_diameter_mm");
  const double radius = 0.5 * settings.ball_diameter_mm;
  const Eigen::Isometry3d X = calibration.T_wrist_x->ToIsometry();
  // The three turned sweeps the calibration checked itself against, made again: the same flange
  // orientations and ball, so the arm's own orientation-dependent error is the same as then and
  // what moved is the mounting (or the ball).
  std::vector<std::pair<Eigen::Matrix3d, Eigen::Vector3d>> checks;
  for (const auto& pose : calibration.report.poses) {
    if (pose.stage != "translation" || checks.size() == 3) continue;
    const int k = static_cast<int>(checks.size()) + 1;
    const Eigen::Vector3d centre(figure(fmt::format("check_{}_ball_center_x_mm", k)),
                                 figure(fmt::format("check_{}_ball_center_y_mm", k)),
                                 figure(fmt::format("check_{}_ball_center_z_mm", k)));
    checks.emplace_back(pose.T_base_wrist.ToIsometry().rotation(), centre);
  }
  if (checks.empty()) figure("check_1_ball_center_x_mm");
  VerifyCalibrationResult result;
  result.calibration_id = calibration.id;
  result.kind = calibration.kind;
  result.tolerance_mm = tolerance_mm;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  double worst = 0.0;
  for (std::size_t j = 0; j < checks.size(); ++j) {
    context.ReportProgress(fmt::format("sweep {} of {}", j + 1, checks.size()),
                           90.0 * static_cast<double>(j) / checks.size());
    const auto& [R_flange, then] = checks[j];
    const auto [start, end] =
        PlanSweep(then, R_flange * X.rotation(), 0.0, kCentreRangeMm, radius + kSweepMarginMm, X);
    const LaserSweepRecord record = SweepLaser(context, start, end, 10.0, 500.0, "translation");
    const calibration::SphereFitResult fit =
        calibration::MeasureBallCentre(record.sweep, X, settings);
    if (!fit.ok() || fit.inliers < settings.min_points_per_sweep) {
      throw Error(ErrorCode::kFailedPrecondition, "BALL_NOT_FOUND",
                  fmt::format("the ball is not where calibrations/{} measured it ({} ball points "
                              "in sweep {}): the calibration does not hold, or the ball moved",
                              calibration.id, fit.inliers, j + 1));
    }
    const Eigen::Vector3d d = fit.centre_mm - then;
    sum += d;
    worst = std::max(worst, d.norm());
    result.figures.push_back({fmt::format("check_{}_drift_mm", j + 1), d.norm()});
  }
  MoveWristTo(context,
              Eigen::Translation3d(0.0, 0.0, 30.0) *
                  hardware_->robot().ReadState().T_base_wrist.ToIsometry(),
              true, 50.0, "the retract");
  result.drift_vector_mm = sum / static_cast<double>(checks.size());
  result.drift_mm = worst;
  result.figures.push_back({"mean_drift_mm", result.drift_vector_mm.norm()});
  result.holds = result.drift_mm <= tolerance_mm;
  result.summary = fmt::format(
      "calibrations/{} {}: the ball centre measured again from {} of the calibration's poses is "
      "at most {:.3f} mm from where the calibration measured it (mean ({:.3f}, {:.3f}, {:.3f}) "
      "mm, tolerance {:.3f} mm)",
      calibration.id, result.holds ? "holds" : "no longer holds", checks.size(), worst,
      result.drift_vector_mm.x(), result.drift_vector_mm.y(), result.drift_vector_mm.z(),
      tolerance_mm);
  return result;
}

}  // namespace cellsrv
