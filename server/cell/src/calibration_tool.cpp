// The tool tip's calibration with the two uncalibrated tool cameras, and its re-check: the tip
// detected in both images (vision::DetectToolTip), the robot servoed until the tip sits on the
// reference pixels from several orientations, the tip by calibration::FitToolTip
// (docs/calibration.md).

#include <cmath>
#include <functional>

#include <fmt/format.h>
#include <Eigen/SVD>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/vision/tool_tip_detector.h"

namespace cellsrv {

namespace {

// Steps of the image Jacobian's central differences [mm]: large against the detection's noise
// (0.02 px is 2 um at the station), small against the image's curvature.
constexpr double kJacobianStepMm = 1.5;
// Speed of the servo's small corrections [mm/s].
constexpr double kServoSpeedMmPerS = 5.0;
constexpr int kMaxServoIterations = 8;
// A pose whose tip ends further than this from the reference pixels is not used [px].
constexpr double kMaxServoErrorPx = 2.0;
// The arm's ringing after a servo correction of a millimetre or less is gone after this; after
// larger moves the robot's settle time applies.
constexpr auto kServoSettle = std::chrono::milliseconds(400);

// The tip in both cameras: (u_a, v_a, u_b, v_b) [px].
using Pixels = Eigen::Vector4d;
// d pixels / d flange translation in the base frame [px/mm].
using ImageJacobian = Eigen::Matrix<double, 4, 3>;

Eigen::Vector3d PixelsToMm(const ImageJacobian& J, const Pixels& e) {
  return J.completeOrthogonalDecomposition().solve(e);
}

// The flange pose that puts the tip `tip_wrist` at `point` with flange orientation `R`.
Eigen::Isometry3d FlangeFor(const Eigen::Matrix3d& R, const Eigen::Vector3d& point,
                            const Eigen::Vector3d& tip_wrist) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = point - R * tip_wrist;
  return T;
}

double FigureOf(const storage::Calibration& c, const std::string& name) {
  for (const auto& f : c.report.figures) {
    if (f.name == name) return f.value;
  }
  throw Error(ErrorCode::kFailedPrecondition, "CALIBRATION_INCOMPLETE",
              fmt::format("calibrations/{} has no figure {}: it was not made with the tool "
                          "cameras and cannot be re-checked",
                          c.id, name));
}

}  // namespace

// The procedure's steps, on the devices the operation holds.
class ToolServo {
 public:
  // `move` makes a small straight move of the flange to a pose and waits until it is still.
  using Move = std::function<void(const Eigen::Isometry3d&)>;
  ToolServo(Move move, OperationContext& context, Robot& robot, Camera& a, Camera& b,
            std::string id_a, std::string id_b)
      : move_(std::move(move)),
        context_(context),
        robot_(robot),
        a_(a),
        b_(b),
        id_a_(std::move(id_a)),
        id_b_(std::move(id_b)) {}

  // Both detections; FAILED_PRECONDITION TIP_NOT_FOUND naming the camera when one fails.
  Pixels Detect() {
    Pixels p;
    Eigen::Index k = 0;
    for (Camera* camera : {&a_, &b_}) {
      const std::string& id = camera == &a_ ? id_a_ : id_b_;
      const CameraFrame frame = camera->Grab();
      const vision::ToolTipDetection d = vision::DetectToolTip(frame.image, settings_);
      if (!d.found) {
        throw Error(ErrorCode::kFailedPrecondition, "TIP_NOT_FOUND",
                    fmt::format("the tool tip is not visible in camera {}: {} ({}); check "
                                "calibration.tool_station_mm and the tool",
                                id, vision::ToString(d.failure), d.message));
      }
      p.segment<2>(2 * k++) = d.tip_px;
    }
    return p;
  }

  Eigen::Isometry3d Flange() const { return robot_.ReadState().T_base_wrist.ToIsometry(); }

  // A small straight move of the flange by `delta` (base frame), then still.
  void Nudge(const Eigen::Vector3d& delta) { move_(Eigen::Translation3d(delta) * Flange()); }

  // Central differences along the base axes around the current pose.
  ImageJacobian EstimateJacobian() {
    ImageJacobian J;
    for (int axis = 0; axis < 3; ++axis) {
      const Eigen::Vector3d step = kJacobianStepMm * Eigen::Vector3d::Unit(axis);
      Nudge(step);
      const Pixels plus = Detect();
      Nudge(-2.0 * step);
      const Pixels minus = Detect();
      Nudge(step);
      J.col(axis) = (plus - minus) / (2.0 * kJacobianStepMm);
    }
    return J;
  }

  struct Servoed {
    Eigen::Isometry3d T_base_wrist;  // corrected by the remaining pixel error
    int iterations = 0;
    double error_a_px = 0.0;
    double error_b_px = 0.0;
  };

  // Brings the tip to `reference` from the current pose.
  Servoed Servo(const Pixels& reference, const ImageJacobian& J, double tolerance_px) {
    Servoed s;
    for (;;) {
      context_.ThrowIfCancelled("the tool calibration");
      const Pixels e = reference - Detect();
      s.error_a_px = e.head<2>().norm();
      s.error_b_px = e.tail<2>().norm();
      const Eigen::Vector3d delta = PixelsToMm(J, e);
      if (std::max(s.error_a_px, s.error_b_px) <= tolerance_px ||
          s.iterations >= kMaxServoIterations) {
        // What is left is below a few micrometres: the flange pose that would put the tip on
        // the reference pixels is this one moved by it (the repeatability's scatter makes the
        // last step a coin toss anyway).
        s.T_base_wrist = Eigen::Translation3d(delta) * Flange();
        break;
      }
      Nudge(delta);
      ++s.iterations;
    }
    if (std::max(s.error_a_px, s.error_b_px) > kMaxServoErrorPx) {
      throw Error(
          ErrorCode::kFailedPrecondition, "SERVO_NOT_CONVERGED",
          fmt::format("the tip stayed {:.2f} px ({}) and {:.2f} px ({}) from the "
                      "reference pixels after {} servo steps, limit {} px",
                      s.error_a_px, id_a_, s.error_b_px, id_b_, s.iterations, kMaxServoErrorPx));
    }
    return s;
  }

 private:
  Move move_;
  OperationContext& context_;
  Robot& robot_;
  Camera& a_;
  Camera& b_;
  std::string id_a_;
  std::string id_b_;
  vision::ToolTipDetectorSettings settings_;
};

ToolServo Cell::MakeToolServo(OperationContext& context) {
  const CalibrationSetup& setup = options_.calibration;
  return ToolServo(
      [this, &context](const Eigen::Isometry3d& target) {
        MoveWristTo(context, target, true, kServoSpeedMmPerS, "the servo");
        WaitCellTime(context, kServoSettle, "the servo");
      },
      context, hardware_->robot(), hardware_->camera(setup.tool_camera_a),
      hardware_->camera(setup.tool_camera_b), setup.tool_camera_a, setup.tool_camera_b);
}

OperationSnapshot Cell::StartCalibrateTool(const ToolCalibrationRequest& request,
                                           const CommandContext& command) {
  const CalibrationSetup& setup = options_.calibration;
  const Eigen::Vector3d station = request.station_mm.value_or(setup.tool_station_mm);
  internal::CheckRange(station.allFinite(), "station_mm", "station_mm must be finite");
  internal::CheckRange(
      request.small_rotations >= 3 && request.small_rotations <= 12, "small_rotations",
      fmt::format("small_rotations must be 3 to 12, got {}", request.small_rotations));
  internal::CheckRange(
      request.small_rotation_rad >= DegToRad(1.0) && request.small_rotation_rad <= DegToRad(10.0),
      "small_rotation_deg",
      fmt::format("small_rotation_deg must be 1 to 10, got {}",
                  RadToDeg(request.small_rotation_rad)));
  internal::CheckRange(
      request.large_rotations >= 3 && request.large_rotations <= kMaxCalibrationOrientations,
      "large_rotations",
      fmt::format("large_rotations must be 3 to {}, got {}", kMaxCalibrationOrientations,
                  request.large_rotations));
  internal::CheckRange(
      request.large_rotation_rad >= DegToRad(10.0) && request.large_rotation_rad <= DegToRad(45.0),
      "large_rotation_deg",
      fmt::format("large_rotation_deg must be 10 to 45, got {}",
                  RadToDeg(request.large_rotation_rad)));
  internal::CheckRange(
      request.servo_tolerance_px >= 0.02 && request.servo_tolerance_px <= 2.0, "servo_tolerance_px",
      fmt::format("servo_tolerance_px must be 0.02 to 2, got {}", request.servo_tolerance_px));
  const Eigen::Isometry3d X0 =
      request.initial_T_wrist_tool.value_or(setup.tool_drawing).ToIsometry();
  const std::string id = NewCalibrationId("tool", request.calibration_id);
  const bool detach = Detach(command);
  const std::string cam_a = setup.tool_camera_a;
  const std::string cam_b = setup.tool_camera_b;

  std::lock_guard lock(devices_mutex_);
  // Unknown ids fail here (NOT_FOUND CAMERA_NOT_FOUND), before anything moves.
  hardware_->camera(cam_a);
  hardware_->camera(cam_b);
  CheckCommand(command, "CalibrateTool", kRobotDevice);
  CheckCommand(command, "CalibrateTool", CameraDevice(cam_a));
  CheckCommand(command, "CalibrateTool", CameraDevice(cam_b));
  Robot& arm = hardware_->robot();
  internal::CheckNotJogging(arm.ReadState());
  // The rotations about the tip, planned with the drawing, must all be reachable.
  const Eigen::Matrix3d R_ref = ReferenceFlangeOrientation();
  const auto rotation = [](double axis_deg, double angle) -> Eigen::Matrix3d {
    const double t = DegToRad(axis_deg);
    return Eigen::AngleAxisd(angle, Eigen::Vector3d(std::cos(t), std::sin(t), 0.0))
        .toRotationMatrix();
  };
  std::vector<Eigen::Matrix3d> coarse;
  coarse.reserve(static_cast<std::size_t>(request.small_rotations));
  for (int k = 0; k < request.small_rotations; ++k) {
    coarse.push_back(rotation(360.0 * k / request.small_rotations, request.small_rotation_rad) *
                     R_ref);
  }
  // The laser calibration's orientations: with the station beside the ball, the flange goes
  // through (nearly) the poses ball matching used, and both calibrations absorb the same arm
  // error (docs/calibration.md "Where the calibrations are made").
  const std::vector<Eigen::Matrix3d> fine =
      CalibrationOrientations(request.large_rotations, request.large_rotation_rad);
  for (const std::vector<Eigen::Matrix3d>* set :
       std::initializer_list<const std::vector<Eigen::Matrix3d>*>{&coarse, &fine}) {
    for (const Eigen::Matrix3d& R : *set) {
      const Eigen::Isometry3d T = FlangeFor(R, station, X0.translation());
      arm.CheckReachable(Pose::FromIsometry(T * arm.tool().ToIsometry())).ThrowIfUnreachable();
    }
  }

  return operations_.Start(
      {.kind = "calibrate_tool",
       .target = storage::CalibrationRepository::ResourceName(id),
       .result_type = OperationResultType("calibrate_tool"),
       .devices = {kRobotDevice, CameraDevice(cam_a), CameraDevice(cam_b)},
       .lease_id = command.lease_id,
       .detached = detach},
      [this, request, id, station, X0, R_ref, coarse, fine, cam_a,
       cam_b](OperationContext& context) -> std::any {
        ToolServo servo = MakeToolServo(context);
        ToolCalibrationResult result;
        result.initial_T_wrist_tool = X0;
        const int total = 2 + static_cast<int>(coarse.size() + fine.size());
        int step = 0;
        const auto progress = [&](const std::string& stage) {
          context.ReportProgress(stage, 90.0 * step++ / total);
        };

        progress("bringing the tip to the cameras");
        ApproachWrist(context, FlangeFor(R_ref, station, X0.translation()), 30.0);
        WaitCellTime(context, robot_settle_time(), "the tool calibration");
        const Pixels reference = servo.Detect();
        progress("measuring the image Jacobian");
        const ImageJacobian J = servo.EstimateJacobian();
        const Eigen::JacobiSVD<Eigen::Matrix<double, 4, 3>> svd(J);
        const double jacobian_condition =
            svd.singularValues()(0) / std::max(svd.singularValues()(2), 1e-12);
        if (jacobian_condition > 100.0) {
          throw Error(ErrorCode::kFailedPrecondition, "ILL_CONDITIONED",
                      fmt::format("the two cameras do not see the tip move in all three "
                                  "directions: the image Jacobian's condition number {:.1f} is "
                                  "above its limit 100",
                                  jacobian_condition));
        }

        std::vector<Eigen::Isometry3d> flanges;
        const auto record = [&](const std::string& stage, const ToolServo::Servoed& s) {
          flanges.push_back(s.T_base_wrist);
          result.poses.push_back(
              {stage, s.T_base_wrist, s.iterations, {s.error_a_px, s.error_b_px}, 0.0});
        };
        record("coarse", servo.Servo(reference, J, request.servo_tolerance_px));
        // The tip as the drawing has it, at the point the reference pose put it.
        Eigen::Vector3d tip = X0.translation();
        Eigen::Vector3d point = flanges.front() * tip;
        const auto visit = [&](const Eigen::Matrix3d& R, const std::string& stage) {
          progress(fmt::format("{} rotation {} of {}", stage, step - 1, total - 2));
          MoveWristTo(context, FlangeFor(R, point, tip), false, 0.1, "the rotation");
          WaitCellTime(context, robot_settle_time(), "the tool calibration");
          record(stage, servo.Servo(reference, J, request.servo_tolerance_px));
        };
        for (const Eigen::Matrix3d& R : coarse) visit(R, "coarse");
        calibration::ToolTipFitSettings fit_settings;
        const calibration::ToolTipFitResult first = calibration::FitToolTip(flanges, fit_settings);
        if (!first.ok) {
          throw Error(
              ErrorCode::kFailedPrecondition, first.failure_reason,
              fmt::format("coarse tip: {}: {:.6g}, limit {:.6g}; nothing was stored",
                          first.failure_message, first.failure_figure, first.failure_limit));
        }
        tip = first.tip_wrist_mm;
        point = first.point_base_mm;
        for (const Eigen::Matrix3d& R : fine) visit(R, "fine");
        MoveWristTo(context, Eigen::Translation3d(0.0, 0.0, 30.0) * servo.Flange(), true, 50.0,
                    "the retract");

        context.ReportProgress("solving", 92.0);
        result.fit = calibration::FitToolTip(flanges, fit_settings);
        const calibration::ToolTipFitResult& f = result.fit;
        if (!f.ok) {
          throw Error(ErrorCode::kFailedPrecondition, f.failure_reason,
                      fmt::format("{}: {:.6g}, limit {:.6g}; nothing was stored", f.failure_message,
                                  f.failure_figure, f.failure_limit));
        }
        context.ThrowIfCancelled("the tool calibration");
        for (std::size_t i = 0; i < result.poses.size(); ++i) {
          result.poses[i].residual_mm = f.residuals_mm[i];
        }

        storage::Calibration c;
        c.id = id;
        c.kind = storage::CalibrationKind::kTool;
        c.display_name = request.display_name.empty() ? id : request.display_name;
        // The tip is measured; the tool's axis keeps the drawing's direction.
        Eigen::Isometry3d T_wrist_tool = X0;
        T_wrist_tool.translation() = f.tip_wrist_mm;
        c.T_wrist_x = Pose::FromIsometry(T_wrist_tool);
        c.quality.rms_residual_mm = f.rms_residual_mm;
        c.quality.inliers = static_cast<std::int64_t>(flanges.size());
        c.quality.iterations = 0;
        for (const auto& p : result.poses) c.quality.iterations += p.iterations;
        c.quality.converged = true;
        c.produced_by = "operations/" + context.operation_id();
        c.report.inputs = fmt::format(
            "visual servoing with cameras {} and {} at the station ({:.3f}, {:.3f}, {:.3f}) mm; "
            "{} rotations of {:.1f} deg, then {} of up to {:.1f} deg about the coarse tip; "
            "servo tolerance {} px; starting from the tip ({:.3f}, {:.3f}, {:.3f}) mm",
            cam_a, cam_b, station.x(), station.y(), station.z(), coarse.size(),
            RadToDeg(request.small_rotation_rad), fine.size(), RadToDeg(request.large_rotation_rad),
            request.servo_tolerance_px, X0.translation().x(), X0.translation().y(),
            X0.translation().z());
        double worst_px = 0.0;
        for (const auto& p : result.poses) {
          for (double e : p.pixel_error_px) worst_px = std::max(worst_px, e);
          c.report.poses.push_back({p.stage, Pose::FromIsometry(p.T_base_wrist), p.residual_mm});
        }
        c.report.figures = {
            {"rms_residual_mm", f.rms_residual_mm},
            {"max_residual_mm", f.max_residual_mm},
            {"condition_number", f.condition_number},
            {"coarse_tip_change_mm", (first.tip_wrist_mm - X0.translation()).norm()},
            {"change_from_start_mm", (f.tip_wrist_mm - X0.translation()).norm()},
            {"tip_std_mm", std::sqrt(f.tip_covariance.trace())},
            {"servo_max_error_px", worst_px},
            {"image_jacobian_condition_number", jacobian_condition},
            {"reference_point_x_mm", f.point_base_mm.x()},
            {"reference_point_y_mm", f.point_base_mm.y()},
            {"reference_point_z_mm", f.point_base_mm.z()},
        };
        const char* names[] = {"a_u", "a_v", "b_u", "b_v"};
        for (int r = 0; r < 4; ++r) {
          c.report.figures.push_back({fmt::format("reference_{}_px", names[r]), reference(r)});
        }
        for (int r = 0; r < 4; ++r) {
          for (int col = 0; col < 3; ++col) {
            c.report.figures.push_back(
                {fmt::format("jacobian_{}_{}_px_per_mm", names[r], "xyz"[col]), J(r, col)});
          }
        }
        c.report.covariance_labels = {"tip_x_mm", "tip_y_mm", "tip_z_mm"};
        c.report.covariance.assign(f.tip_covariance.data(), f.tip_covariance.data() + 9);
        context.ReportProgress("storing", 98.0);
        result.calibration = StoreCalibration(c, request.keep_current);
        return result;
      });
}

VerifyCalibrationResult Cell::VerifyTool(OperationContext& context,
                                         const storage::Calibration& calibration,
                                         double tolerance_mm) {
  const Eigen::Vector3d point(FigureOf(calibration, "reference_point_x_mm"),
                              FigureOf(calibration, "reference_point_y_mm"),
                              FigureOf(calibration, "reference_point_z_mm"));
  const char* names[] = {"a_u", "a_v", "b_u", "b_v"};
  Pixels reference;
  ImageJacobian J;
  for (int r = 0; r < 4; ++r) {
    reference(r) = FigureOf(calibration, fmt::format("reference_{}_px", names[r]));
    for (int col = 0; col < 3; ++col) {
      J(r, col) =
          FigureOf(calibration, fmt::format("jacobian_{}_{}_px_per_mm", names[r], "xyz"[col]));
    }
  }
  const Eigen::Vector3d tip = calibration.T_wrist_x->position_mm;
  ToolServo servo = MakeToolServo(context);
  // The calibration's own servoed flange poses where it has them (the reference and the first
  // two of its final rotations): there the tip sat on the reference pixels, and the arm is back
  // in the same joints, so what the cameras see now is what moved on the tool, without the
  // arm's orientation-dependent error. Older records: the reference and two 15 degree tilts.
  std::vector<Eigen::Isometry3d> flanges;
  {
    const storage::CalibrationPose* reference_pose = nullptr;
    std::vector<const storage::CalibrationPose*> fine;
    for (const storage::CalibrationPose& p : calibration.report.poses) {
      if (p.stage == "coarse" && reference_pose == nullptr) reference_pose = &p;
      if (p.stage == "fine" && fine.size() < 2) fine.push_back(&p);
    }
    if (reference_pose != nullptr && fine.size() == 2) {
      for (const storage::CalibrationPose* p : {reference_pose, fine[0], fine[1]}) {
        flanges.push_back(p->T_base_wrist.ToIsometry());
      }
    } else {
      const Eigen::Matrix3d R_ref = ReferenceFlangeOrientation();
      for (const Eigen::Matrix3d& R :
           {R_ref,
            Eigen::Matrix3d(Eigen::AngleAxisd(DegToRad(15.0), Eigen::Vector3d::UnitX()) * R_ref),
            Eigen::Matrix3d(Eigen::AngleAxisd(DegToRad(15.0), Eigen::Vector3d::UnitY()) * R_ref)}) {
        flanges.push_back(FlangeFor(R, point, tip));
      }
    }
  }
  VerifyCalibrationResult result;
  result.calibration_id = calibration.id;
  result.kind = calibration.kind;
  result.tolerance_mm = tolerance_mm;
  std::vector<Eigen::Vector3d> offsets;
  for (std::size_t j = 0; j < flanges.size(); ++j) {
    context.ReportProgress(fmt::format("pose {} of {}", j + 1, flanges.size()),
                           90.0 * static_cast<double>(j) / flanges.size());
    const Eigen::Isometry3d& T = flanges[j];
    if (j == 0) {
      ApproachWrist(context, T, 30.0);
    } else {
      MoveWristTo(context, T, false, 0.1, "the rotation");
    }
    WaitCellTime(context, robot_settle_time(), "the re-check");
    // Where the tip is against where the calibration put it, in the flange frame.
    const Eigen::Vector3d moved = PixelsToMm(J, servo.Detect() - reference);
    offsets.push_back(T.linear().transpose() * moved);
    result.figures.push_back({fmt::format("pose_{}_drift_mm", j + 1), moved.norm()});
  }
  MoveWristTo(context, Eigen::Translation3d(0.0, 0.0, 30.0) * servo.Flange(), true, 50.0,
              "the retract");
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& d : offsets) mean += d;
  mean /= static_cast<double>(offsets.size());
  double spread = 0.0;
  for (const auto& d : offsets) spread = std::max(spread, (d - mean).norm());
  result.drift_vector_mm = mean;
  result.drift_mm = mean.norm();
  result.figures.push_back({"spread_mm", spread});
  result.holds = result.drift_mm <= tolerance_mm;
  result.summary = fmt::format(
      "calibrations/{} {}: the tip is {:.3f} mm from the calibrated one (flange frame ({:.3f}, "
      "{:.3f}, {:.3f}) mm), the three poses agree within {:.3f} mm (tolerance {:.3f} mm)",
      calibration.id, result.holds ? "holds" : "no longer holds", result.drift_mm, mean.x(),
      mean.y(), mean.z(), spread, tolerance_mm);
  return result;
}

}  // namespace cellsrv
