#include "cellsrv/api/convert_calibration.h"

#include <cmath>

#include <fmt/format.h>

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/cell/errors.h"

namespace cellsrv::api {

namespace {

Eigen::Vector3d FromProtoVector(const cell::v1::Vector3Mm& v, const std::string& field) {
  Eigen::Vector3d p(v.x_mm(), v.y_mm(), v.z_mm());
  if (!p.allFinite()) {
    throw Error(ErrorCode::kInvalidArgument, "NOT_FINITE",
                fmt::format("{} must be finite, got ({}, {}, {})", field, p.x(), p.y(), p.z()),
                field);
  }
  return p;
}

// 0 means the default; anything else must be finite (the ranges are the Cell's to check).
double Or(double value, double fallback, const std::string& field) {
  if (!std::isfinite(value)) {
    throw Error(ErrorCode::kInvalidArgument, "NOT_FINITE",
                fmt::format("{} must be finite, got {}", field, value), field);
  }
  return value == 0.0 ? fallback : value;
}

int Or(int value, int fallback) { return value == 0 ? fallback : value; }

void AddFigures(const std::vector<storage::CalibrationFigure>& figures,
                google::protobuf::RepeatedPtrField<cell::v1::CalibrationFigure>* out) {
  for (const auto& f : figures) {
    cell::v1::CalibrationFigure* p = out->Add();
    p->set_name(f.name);
    p->set_value(f.value);
  }
}

}  // namespace

cell::v1::CalibrationKind ToProto(storage::CalibrationKind kind) {
  switch (kind) {
    case storage::CalibrationKind::kLaser:
      return cell::v1::CALIBRATION_KIND_LASER;
    case storage::CalibrationKind::kTool:
      return cell::v1::CALIBRATION_KIND_TOOL;
    case storage::CalibrationKind::kOverheadCamera:
      return cell::v1::CALIBRATION_KIND_OVERHEAD_CAMERA;
  }
  return cell::v1::CALIBRATION_KIND_UNSPECIFIED;
}

std::optional<storage::CalibrationKind> CalibrationKindFromProto(int kind,
                                                                 const std::string& field) {
  switch (kind) {
    case cell::v1::CALIBRATION_KIND_UNSPECIFIED:
      return std::nullopt;
    case cell::v1::CALIBRATION_KIND_LASER:
      return storage::CalibrationKind::kLaser;
    case cell::v1::CALIBRATION_KIND_TOOL:
      return storage::CalibrationKind::kTool;
    case cell::v1::CALIBRATION_KIND_OVERHEAD_CAMERA:
      return storage::CalibrationKind::kOverheadCamera;
    default:
      throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM",
                  fmt::format("{} {} is not a CalibrationKind", field, kind), field);
  }
}

cell::v1::Calibration ToProto(const storage::Calibration& c) {
  cell::v1::Calibration out;
  out.set_name(storage::CalibrationRepository::ResourceName(c.id));
  out.set_kind(ToProto(c.kind));
  out.set_display_name(c.display_name);
  if (c.T_wrist_x) *out.mutable_wrist_pose() = ToProto(*c.T_wrist_x);
  out.set_camera_parameters(std::string(c.camera_parameters.begin(), c.camera_parameters.end()));
  out.set_active(c.active);
  out.set_produced_by(c.produced_by);
  *out.mutable_create_time() = ToProto(SystemTime(std::chrono::microseconds(c.create_time_us)));
  out.set_rms_residual_mm(c.quality.rms_residual_mm);
  out.set_inliers(c.quality.inliers);
  out.set_iterations(c.quality.iterations);
  out.set_converged(c.quality.converged);
  out.set_inputs(c.report.inputs);
  AddFigures(c.report.figures, out.mutable_figures());
  for (const auto& p : c.report.poses) {
    cell::v1::CalibrationPose* q = out.add_poses();
    q->set_stage(p.stage);
    *q->mutable_wrist_pose() = ToProto(p.T_base_wrist);
    q->set_residual_mm(p.residual_mm);
  }
  for (const auto& label : c.report.covariance_labels) out.mutable_covariance()->add_labels(label);
  for (double v : c.report.covariance) out.mutable_covariance()->add_values(v);
  return out;
}

LaserCalibrationRequest FromProto(const cell::v1::CalibrateLaserRequest& r) {
  LaserCalibrationRequest out;
  out.calibration_id = r.calibration_id();
  out.display_name = r.display_name();
  if (r.has_ball_center_mm()) {
    out.ball_center_mm = FromProtoVector(r.ball_center_mm(), "ball_center_mm");
  }
  if (r.ball_diameter_mm() != 0.0) {
    out.ball_diameter_mm = Or(r.ball_diameter_mm(), 0.0, "ball_diameter_mm");
  }
  if (r.has_initial_wrist_laser_pose()) {
    out.initial_T_wrist_laser = FromProto(r.initial_wrist_laser_pose(), "initial_wrist_laser_pose");
  }
  out.field_positions = Or(r.field_positions(), out.field_positions);
  out.orientations = Or(r.orientations(), out.orientations);
  out.max_tilt_rad = DegToRad(Or(r.max_tilt_deg(), RadToDeg(out.max_tilt_rad), "max_tilt_deg"));
  out.sweep_speed_mm_per_s =
      Or(r.sweep_speed_mm_per_s(), out.sweep_speed_mm_per_s, "sweep_speed_mm_per_s");
  out.scanner_rate_hz = Or(r.scanner_rate_hz(), out.scanner_rate_hz, "scanner_rate_hz");
  out.keep_current = r.keep_current();
  return out;
}

ToolCalibrationRequest FromProto(const cell::v1::CalibrateToolRequest& r) {
  ToolCalibrationRequest out;
  out.calibration_id = r.calibration_id();
  out.display_name = r.display_name();
  if (r.has_station_mm()) out.station_mm = FromProtoVector(r.station_mm(), "station_mm");
  if (r.has_initial_wrist_tool_pose()) {
    out.initial_T_wrist_tool = FromProto(r.initial_wrist_tool_pose(), "initial_wrist_tool_pose");
  }
  out.small_rotations = Or(r.small_rotations(), out.small_rotations);
  out.small_rotation_rad =
      DegToRad(Or(r.small_rotation_deg(), RadToDeg(out.small_rotation_rad), "small_rotation_deg"));
  out.large_rotations = Or(r.large_rotations(), out.large_rotations);
  out.large_rotation_rad =
      DegToRad(Or(r.large_rotation_deg(), RadToDeg(out.large_rotation_rad), "large_rotation_deg"));
  out.servo_tolerance_px = Or(r.servo_tolerance_px(), out.servo_tolerance_px, "servo_tolerance_px");
  out.keep_current = r.keep_current();
  return out;
}

cell::v1::CalibrateLaserResult ToProto(const LaserCalibrationResult& result) {
  cell::v1::CalibrateLaserResult out;
  *out.mutable_calibration() = ToProto(result.calibration);
  *out.mutable_ball_center_mm() = ToProtoVector(result.solution.ball_centre_base_mm);
  for (std::size_t i = 0; i < result.sweeps.size(); ++i) {
    const LaserSweepRecord& r = result.sweeps[i];
    cell::v1::LaserSweep* s = out.add_sweeps();
    s->set_stage(r.stage);
    s->set_first_sequence(r.first_sequence);
    s->set_last_sequence(r.last_sequence);
    if (i < result.solution.sweeps.size()) {
      const calibration::SweepFit& f = result.solution.sweeps[i];
      s->set_points(f.points);
      s->set_used(f.used);
      s->set_rejected_reason(f.rejected_reason);
      *s->mutable_ball_center_mm() = ToProtoVector(f.sphere.centre_mm);
      s->set_sphere_rms_mm(f.sphere.rms_residual_mm);
      s->set_centre_residual_mm(f.centre_residual_mm);
    }
  }
  return out;
}

cell::v1::CalibrateToolResult ToProto(const ToolCalibrationResult& result) {
  cell::v1::CalibrateToolResult out;
  *out.mutable_calibration() = ToProto(result.calibration);
  *out.mutable_reference_point_mm() = ToProtoVector(result.fit.point_base_mm);
  for (const ToolServoPose& p : result.poses) {
    cell::v1::ToolServoPose* q = out.add_poses();
    q->set_stage(p.stage);
    *q->mutable_wrist_pose() = ToProto(Pose::FromIsometry(p.T_base_wrist));
    q->set_iterations(p.iterations);
    for (double e : p.pixel_error_px) q->add_pixel_error_px(e);
    q->set_residual_mm(p.residual_mm);
  }
  return out;
}

OverheadCalibrationRequest FromProto(const cell::v1::CalibrateOverheadCameraRequest& r) {
  OverheadCalibrationRequest out;
  out.calibration_id = r.calibration_id();
  out.display_name = r.display_name();
  out.keep_current = r.keep_current();
  return out;
}

cell::v1::CalibrateOverheadCameraResult ToProto(const OverheadCalibrationResult& result) {
  cell::v1::CalibrateOverheadCameraResult out;
  *out.mutable_calibration() = ToProto(result.calibration);
  for (const OverheadPresentationRecord& p : result.presentations) {
    cell::v1::OverheadPresentation* q = out.add_presentations();
    *q->mutable_tool_pose() = ToProto(p.T_base_tool);
    *q->mutable_tip_mm() = ToProtoVector(p.tip_mm);
    q->set_detected(p.detected);
    q->set_refused_reason(p.refused);
    q->set_tip_u_px(p.tip_px.x());
    q->set_tip_v_px(p.tip_px.y());
    q->set_residual_mm(p.residual_mm);
    q->set_inlier(p.inlier);
  }
  out.set_detected(result.detected);
  out.set_inliers(result.inliers);
  out.set_rms_residual_px(result.rms_residual_px);
  out.set_rms_residual_mm(result.rms_residual_mm);
  out.set_max_residual_mm(result.max_residual_mm);
  return out;
}

cell::v1::VerifyCalibrationResult ToProto(const VerifyCalibrationResult& result) {
  cell::v1::VerifyCalibrationResult out;
  out.set_calibration(storage::CalibrationRepository::ResourceName(result.calibration_id));
  out.set_holds(result.holds);
  out.set_drift_mm(result.drift_mm);
  out.set_tolerance_mm(result.tolerance_mm);
  *out.mutable_drift_vector_mm() = ToProtoVector(result.drift_vector_mm);
  AddFigures(result.figures, out.mutable_figures());
  out.set_summary(result.summary);
  return out;
}

}  // namespace cellsrv::api
