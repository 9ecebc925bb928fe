// The overhead camera's model of the table plane: the robot presents the calibrated tool tip at
// a grid of points (vision::PlanOverheadPresentations), the overhead camera sees it against a
// background image (vision::DetectOverheadTip), and a pinhole camera with radial distortion is
// fitted to the pixels and the tip positions the controller reports (vision::FitOverheadCamera;
// docs/calibration.md "The overhead camera").

#include <cmath>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/vision/overhead_calibration.h"

namespace cellsrv {

namespace {

// Joint speed fraction of the moves between presentations: they stay over the table.
constexpr double kPresentationSpeed = 0.5;
// The arm's error differs by 0.3 to 0.9 mm between the two configurations of one planned point
// (docs/calibration.md): the fit weighs the points' positions with it.
constexpr double kPointSigmaMm = 0.3;

// The fit's failures as the reasons the operation ends with.
const char* FitReason(vision::OverheadFitFailure failure) {
  switch (failure) {
    case vision::OverheadFitFailure::kTooFewPoints:
      return "TOO_FEW_POINTS";
    case vision::OverheadFitFailure::kDegenerate:
      return "ILL_CONDITIONED";
    case vision::OverheadFitFailure::kNotConverged:
      return "NOT_CONVERGED";
    case vision::OverheadFitFailure::kResidualTooLarge:
      return "RESIDUAL_TOO_LARGE";
    case vision::OverheadFitFailure::kInvalidInput:
    case vision::OverheadFitFailure::kNone:
      break;
  }
  return "FIT_FAILED";
}

}  // namespace

OperationSnapshot Cell::StartCalibrateOverheadCamera(const OverheadCalibrationRequest& request,
                                                     const CommandContext& command) {
  const CalibrationSetup& setup = options_.calibration;
  // The tip positions come from the tool calibration: without one they are the drawing's.
  const storage::Calibration tool = WithDatabase([&](storage::Database& db) {
    try {
      return storage::CalibrationRepository(db).GetActive(storage::CalibrationKind::kTool);
    } catch (const storage::NotFoundError&) {
      throw Error(ErrorCode::kFailedPrecondition, "NO_TOOL_CALIBRATION",
                  "the overhead camera is calibrated with the tool tip: calibrate the tool "
                  "(CalibrateTool) or activate a tool calibration first");
    }
  });
  vision::OverheadPresentationSettings plan_settings;
  plan_settings.table_height_mm = setup.table_height_mm;
  const std::string id = NewCalibrationId("overhead-camera", request.calibration_id);
  const bool detach = Detach(command);
  const std::string camera_id = setup.overhead_camera;

  std::lock_guard lock(devices_mutex_);
  hardware_->camera(camera_id);  // NOT_FOUND CAMERA_NOT_FOUND before anything moves
  CheckCommand(command, "CalibrateOverheadCamera", kRobotDevice);
  CheckCommand(command, "CalibrateOverheadCamera", CameraDevice(camera_id));
  Robot& arm = hardware_->robot();
  internal::CheckNotJogging(arm.ReadState());
  const Pose& active_tool = *tool.T_wrist_x;
  const Pose controller_tool = arm.tool();
  if ((controller_tool.position_mm - active_tool.position_mm).norm() > 1e-6) {
    throw Error(ErrorCode::kFailedPrecondition, "TOOL_NOT_ACTIVE",
                fmt::format("the controller's tool is not the active tool calibration "
                            "calibrations/{}; activate it (ActivateCalibration) first",
                            tool.id));
  }
  Pose park;
  park.position_mm = setup.overhead_park_mm;
  park.orientation = Eigen::Quaterniond(ReferenceFlangeOrientation());
  arm.CheckReachable(park).ThrowIfUnreachable();
  std::vector<vision::OverheadPresentation> plan;
  for (const vision::OverheadPresentation& p : vision::PlanOverheadPresentations(plan_settings)) {
    if (arm.CheckReachable(p.T_base_tool).reachable) plan.push_back(p);
  }
  const vision::OverheadFitSettings defaults;
  if (static_cast<int>(plan.size()) < defaults.min_observations) {
    throw Error(ErrorCode::kFailedPrecondition, "TOO_FEW_POSES",
                fmt::format("the robot reaches {} of the planned presentations, fewer than the "
                            "{} the fit needs",
                            plan.size(), defaults.min_observations));
  }

  return operations_.Start(
      {.kind = "calibrate_overhead_camera",
       .target = storage::CalibrationRepository::ResourceName(id),
       .result_type = OperationResultType("calibrate_overhead_camera"),
       .devices = {kRobotDevice, CameraDevice(camera_id)},
       .lease_id = command.lease_id,
       .detached = detach},
      [this, request, id, camera_id, park, plan, tool_id = tool.id,
       table_height = setup.table_height_mm](OperationContext& context) -> std::any {
        Camera& camera = hardware_->camera(camera_id);
        Robot& robot = hardware_->robot();
        const Eigen::Isometry3d tool_inverse = robot.tool().ToIsometry().inverse();
        const auto present = [&](const Pose& T_base_tool, const std::string& what) {
          MoveWristTo(context, T_base_tool.ToIsometry() * tool_inverse, false, kPresentationSpeed,
                      what);
          WaitCellTime(context, robot_settle_time(), what);
        };
        const int total = static_cast<int>(plan.size()) + 2;

        context.ReportProgress("parking the tool out of view for the background", 0.0);
        ApproachWrist(context, park.ToIsometry() * tool_inverse, 50.0);
        WaitCellTime(context, robot_settle_time(), "the background image");
        const CameraFrame background = camera.Grab();

        OverheadCalibrationResult result;
        std::vector<vision::OverheadObservation> observations;
        std::vector<std::size_t> observed;  // index in result.presentations
        for (std::size_t i = 0; i < plan.size(); ++i) {
          context.ReportProgress(fmt::format("presentation {} of {} ({} detected)", i + 1,
                                             plan.size(), observations.size()),
                                 90.0 * static_cast<double>(i + 1) / total);
          present(plan[i].T_base_tool, "the presentation");
          const CameraFrame frame = camera.Grab();
          OverheadPresentationRecord record;
          record.T_base_tool = plan[i].T_base_tool;
          record.point = plan[i].point;
          record.tip_mm = robot.ReadState().T_base_tool.position_mm;
          const vision::OverheadTipDetection d =
              vision::DetectOverheadTip(frame.image, background.image);
          if (d.ok()) {
            record.detected = true;
            record.tip_px = d.tip_px;
            observations.push_back({d.tip_px, record.tip_mm, d.covariance_px2});
            observed.push_back(result.presentations.size());
          } else {
            record.refused = fmt::format("{}: {}", vision::ToString(d.failure), d.message);
          }
          result.presentations.push_back(std::move(record));
        }
        // Back out of the view, where the next user of the camera expects an empty table.
        present(park, "the retract");
        result.detected = static_cast<int>(observations.size());

        context.ReportProgress("fitting the camera", 92.0);
        vision::OverheadFitSettings settings;
        settings.image_width = background.image.cols;
        settings.image_height = background.image.rows;
        settings.table_height_mm = table_height;
        settings.point_sigma_mm = kPointSigmaMm;
        if (result.detected < settings.min_observations) {
          throw Error(ErrorCode::kFailedPrecondition, "TOO_FEW_DETECTIONS",
                      fmt::format("the tip was found in {} of {} presentations, limit {}; is the "
                                  "overhead camera's view of the table clear? nothing was stored",
                                  result.detected, plan.size(), settings.min_observations));
        }
        const vision::OverheadCalibrationResult fit =
            vision::FitOverheadCamera(observations, settings);
        if (!fit.ok()) {
          throw Error(ErrorCode::kFailedPrecondition, FitReason(fit.failure),
                      fmt::format("overhead camera fit: {}; nothing was stored", fit.message));
        }
        context.ThrowIfCancelled("the overhead calibration");
        for (std::size_t k = 0; k < observed.size(); ++k) {
          OverheadPresentationRecord& r = result.presentations[observed[k]];
          r.residual_mm = fit.residuals[k].plane_mm.norm();
          r.inlier = fit.residuals[k].inlier;
        }
        result.inliers = fit.num_inliers;
        result.rms_residual_px = fit.rms_px;
        result.rms_residual_mm = fit.rms_mm;
        result.max_residual_mm = fit.max_mm;

        storage::Calibration c;
        c.id = id;
        c.kind = storage::CalibrationKind::kOverheadCamera;
        c.display_name = request.display_name.empty() ? id : request.display_name;
        const std::vector<std::uint8_t> blob = fit.model.Serialize();
        c.camera_parameters.assign(blob.begin(), blob.end());
        c.quality.rms_residual_mm = fit.rms_mm;
        c.quality.inliers = fit.num_inliers;
        c.quality.iterations = fit.iterations;
        c.quality.converged = fit.converged;
        c.produced_by = "operations/" + context.operation_id();
        c.report.inputs = fmt::format(
            "camera {}: the tool tip of calibrations/{} presented level at {} of the planned "
            "points' poses the robot reaches, against a background with the tool parked at "
            "({:.0f}, {:.0f}, {:.0f}) mm; table plane z = {:.3f} mm; point sigma {} mm",
            camera_id, tool_id, plan.size(), park.position_mm.x(), park.position_mm.y(),
            park.position_mm.z(), table_height, kPointSigmaMm);
        for (const OverheadPresentationRecord& r : result.presentations) {
          const Pose wrist = Pose::FromIsometry(r.T_base_tool.ToIsometry() * tool_inverse);
          c.report.poses.push_back(
              {r.detected ? (r.inlier ? "presentation" : "outlier") : "refused", wrist,
               r.residual_mm});
        }
        const vision::OverheadCameraModel& m = fit.model;
        const Eigen::Vector3d eye = m.CameraCentre();
        c.report.figures = {
            {"presentations", static_cast<double>(plan.size())},
            {"detected", static_cast<double>(result.detected)},
            {"inliers", static_cast<double>(fit.num_inliers)},
            {"rms_residual_px", fit.rms_px},
            {"max_residual_px", fit.max_px},
            {"rms_residual_mm", fit.rms_mm},
            {"max_residual_mm", fit.max_mm},
            {"rms_normalised_residual", fit.rms_normalised},
            {"condition_number", fit.condition_number},
            {"fx_px", m.fx},
            {"fy_px", m.fy},
            {"cx_px", m.cx},
            {"cy_px", m.cy},
            {"k1", m.k1},
            {"k2", m.k2},
            {"camera_x_mm", eye.x()},
            {"camera_y_mm", eye.y()},
            {"camera_z_mm", eye.z()},
        };
        c.report.covariance_labels = {"centre_table_x_mm", "centre_table_y_mm"};
        const Eigen::Matrix2d& cov = fit.centre_table_covariance_mm2;
        c.report.covariance.assign(cov.data(), cov.data() + 4);
        context.ReportProgress("storing", 98.0);
        result.calibration = StoreCalibration(c, request.keep_current);
        return result;
      });
}

}  // namespace cellsrv
