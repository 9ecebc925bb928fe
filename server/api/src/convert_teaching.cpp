#include "cellsrv/api/convert_teaching.h"

#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/convert_sensor.h"
#include "cellsrv/api/status.h"
#include "cellsrv/drivers/units.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/edge_model_repository.h"
#include "cellsrv/storage/reference_part_repository.h"

namespace cellsrv::api {

teaching::EdgeType EdgeTypeFromProto(cell::v1::EdgeType type, const std::string& field) {
  switch (type) {
    case cell::v1::EDGE_TYPE_CORNER:
      return teaching::EdgeType::kCorner;
    case cell::v1::EDGE_TYPE_FILLET:
      return teaching::EdgeType::kFillet;
    case cell::v1::EDGE_TYPE_STEP:
      return teaching::EdgeType::kStep;
    case cell::v1::EDGE_TYPE_GROOVE:
      return teaching::EdgeType::kGroove;
    case cell::v1::EDGE_TYPE_LAP:
      return teaching::EdgeType::kLap;
    case cell::v1::EDGE_TYPE_UNSPECIFIED:
      throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                  fmt::format("{} is required: CORNER, FILLET, STEP, GROOVE or LAP", field), field);
    default:
      break;
  }
  throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM_VALUE",
              fmt::format("{} = {} is not an EdgeType", field, static_cast<int>(type)), field);
}

cell::v1::EdgeType ToProto(teaching::EdgeType type) {
  switch (type) {
    case teaching::EdgeType::kCorner:
      return cell::v1::EDGE_TYPE_CORNER;
    case teaching::EdgeType::kFillet:
      return cell::v1::EDGE_TYPE_FILLET;
    case teaching::EdgeType::kStep:
      return cell::v1::EDGE_TYPE_STEP;
    case teaching::EdgeType::kGroove:
      return cell::v1::EDGE_TYPE_GROOVE;
    case teaching::EdgeType::kLap:
      return cell::v1::EDGE_TYPE_LAP;
  }
  return cell::v1::EDGE_TYPE_UNSPECIFIED;
}

Profile ProfileFromProto(const cell::v1::Profile& p, const std::string& field) {
  const int n = p.y_mm_size();
  if (p.z_mm_size() != n || p.valid_size() != n ||
      (p.intensity_size() != 0 && p.intensity_size() != n)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_PROFILE",
                fmt::format("{}: y_mm ({}), z_mm ({}) and valid ({}) must be as long, and "
                            "intensity ({}) as long or empty",
                            field, n, p.z_mm_size(), p.valid_size(), p.intensity_size()),
                field);
  }
  Profile out;
  out.sequence = p.sequence();
  out.exposure_start = CellTime(std::chrono::seconds(p.exposure_start_cell_time().seconds()) +
                                std::chrono::nanoseconds(p.exposure_start_cell_time().nanos()));
  out.exposure_end = CellTime(std::chrono::seconds(p.exposure_end_cell_time().seconds()) +
                              std::chrono::nanoseconds(p.exposure_end_cell_time().nanos()));
  out.points_mm.resize(static_cast<std::size_t>(n));
  out.valid.resize(static_cast<std::size_t>(n));
  out.intensity.assign(static_cast<std::size_t>(n), 0.0f);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int i = 0; i < n; ++i) {
    const auto k = static_cast<std::size_t>(i);
    const bool valid = p.valid(i);
    if (valid && !(std::isfinite(p.y_mm(i)) && std::isfinite(p.z_mm(i)))) {
      throw Error(ErrorCode::kInvalidArgument, "NOT_FINITE",
                  fmt::format("{}: point {} is valid but not finite", field, i), field);
    }
    out.valid[k] = valid ? 1 : 0;
    out.points_mm[k] = valid ? Eigen::Vector2d(p.y_mm(i), p.z_mm(i)) : Eigen::Vector2d(nan, nan);
    if (p.intensity_size() == n && valid) out.intensity[k] = p.intensity(i);
  }
  return out;
}

cell::v1::EdgeModel ToProto(const EdgeModelRecord& record, bool with_profile) {
  cell::v1::EdgeModel out;
  const teaching::EdgeModel& m = record.model;
  out.set_name(storage::EdgeModelRepository::ResourceName(record.stored.id));
  out.set_display_name(record.stored.display_name);
  out.set_type(ToProto(m.type));
  out.set_convex(m.convex());
  out.set_feature_angle_deg(RadToDeg(m.feature_angle_rad()));
  out.set_fillet_radius_mm(m.fillet_radius_mm);
  out.set_height_mm(m.height_mm);
  out.set_width_mm(m.width_mm);
  out.set_sample_noise_mm(m.sample_noise_mm);
  out.set_sample_y_mm(m.sample_point_mm.x());
  out.set_sample_z_mm(m.sample_point_mm.y());
  out.set_sample_orientation_deg(RadToDeg(m.sample_orientation_rad));
  if (with_profile && record.sample.size() > 0) {
    *out.mutable_sample_profile() = ToProto(record.sample);
  }
  out.set_produced_by(record.stored.produced_by);
  *out.mutable_create_time() =
      ToProto(SystemTime(std::chrono::microseconds(record.stored.create_time_us)));
  return out;
}

cell::v1::EdgeLocateStatus ToProto(teaching::EdgeStatus status) {
  switch (status) {
    case teaching::EdgeStatus::kOk:
      return cell::v1::EDGE_LOCATE_STATUS_FOUND;
    case teaching::EdgeStatus::kAmbiguous:
      return cell::v1::EDGE_LOCATE_STATUS_AMBIGUOUS;
    case teaching::EdgeStatus::kOutOfRange:
      return cell::v1::EDGE_LOCATE_STATUS_OUT_OF_RANGE;
    default:
      return cell::v1::EDGE_LOCATE_STATUS_NOT_FOUND;
  }
}

cell::v1::EdgeCandidate ToProto(const teaching::EdgeCandidate& c) {
  cell::v1::EdgeCandidate q;
  q.set_y_mm(c.point_mm.x());
  q.set_z_mm(c.point_mm.y());
  q.set_orientation_deg(RadToDeg(c.orientation_rad));
  q.set_score(c.score);
  q.set_in_range(c.in_range);
  q.set_rms_residual_mm(c.rms_residual_mm);
  return q;
}

cell::v1::LocateEdgeResponse ToProto(const LocateEdgeResult& result) {
  cell::v1::LocateEdgeResponse out;
  const teaching::EdgeLocateResult& r = result.located;
  out.set_status(ToProto(r.status));
  out.set_message(r.failure_message);
  if (r.ok()) {
    out.set_point_y_mm(r.point_mm.x());
    out.set_point_z_mm(r.point_mm.y());
    out.set_orientation_deg(RadToDeg(r.orientation_rad));
    out.set_score(r.score);
  }
  for (const teaching::EdgeCandidate& c : r.candidates) *out.add_candidates() = ToProto(c);
  out.set_profile_sequence(result.profile_sequence);
  return out;
}

cell::v1::SessionLook ToProto(const SessionLook& look) {
  cell::v1::SessionLook out;
  out.set_profile_sequence(look.profile_sequence);
  out.set_status(ToProto(look.status));
  out.set_message(look.message);
  for (const SessionCandidate& c : look.candidates) {
    cell::v1::SessionCandidate* q = out.add_candidates();
    *q->mutable_candidate() = ToProto(c.candidate);
    *q->mutable_position_mm() = ToProtoVector(c.position_mm);
    q->set_normal_x(c.normal.x());
    q->set_normal_y(c.normal.y());
    q->set_normal_z(c.normal.z());
  }
  out.set_chosen_candidate(look.chosen);
  *out.mutable_tool_pose() = ToProto(look.T_base_tool);
  const Eigen::Vector3d x = look.T_base_laser.linear().col(0);
  out.set_laser_x_x(x.x());
  out.set_laser_x_y(x.y());
  out.set_laser_x_z(x.z());
  return out;
}

cell::v1::RecordedPoint ToProto(const RecordedPoint& p) {
  cell::v1::RecordedPoint out;
  *out.mutable_position_mm() = ToProtoVector(p.position_mm);
  out.set_normal_x(p.normal.x());
  out.set_normal_y(p.normal.y());
  out.set_normal_z(p.normal.z());
  out.set_profile_sequence(p.profile_sequence);
  out.set_score(p.score);
  out.set_orientation(p.orientation == RecordOrientation::kTool
                          ? cell::v1::RECORD_ORIENTATION_TOOL
                          : cell::v1::RECORD_ORIENTATION_FEATURE);
  out.set_rotation_x_deg(RadToDeg(p.rotation_rad.x()));
  out.set_rotation_y_deg(RadToDeg(p.rotation_rad.y()));
  out.set_rotation_z_deg(RadToDeg(p.rotation_rad.z()));
  return out;
}

cell::v1::TeachingSession ToProto(const TeachingSession& session) {
  cell::v1::TeachingSession out;
  out.set_name("teachingSessions/" + session.id);
  out.set_edge_model(storage::EdgeModelRepository::ResourceName(session.edge_model_id));
  out.set_laser_calibration(
      storage::CalibrationRepository::ResourceName(session.laser_calibration_id));
  for (const RecordedPoint& p : session.points) *out.add_points() = ToProto(p);
  if (session.last_look) *out.mutable_last_look() = ToProto(*session.last_look);
  *out.mutable_create_time() =
      ToProto(SystemTime(std::chrono::duration_cast<std::chrono::microseconds>(
          session.create_time.time_since_epoch())));
  return out;
}

cell::v1::AlignSensorResult ToProto(const AlignSensorResult& result) {
  cell::v1::AlignSensorResult out;
  out.set_tangent_x(result.tangent.x());
  out.set_tangent_y(result.tangent.y());
  out.set_tangent_z(result.tangent.z());
  out.set_points_used(result.points_used);
  out.set_line_rms_mm(result.line_rms_mm);
  out.set_rotation_y_deg(RadToDeg(result.rotation_y_rad));
  out.set_rotation_z_deg(RadToDeg(result.rotation_z_rad));
  *out.mutable_tool_pose() = ToProto(result.T_base_tool);
  *out.mutable_look() = ToProto(result.look);
  return out;
}

RecordPointRequest FromProto(const cell::v1::RecordPointRequest& r, std::string session_id) {
  RecordPointRequest out;
  out.session_id = std::move(session_id);
  switch (r.orientation()) {
    case cell::v1::RECORD_ORIENTATION_UNSPECIFIED:
    case cell::v1::RECORD_ORIENTATION_FEATURE:
      out.orientation = RecordOrientation::kFeature;
      break;
    case cell::v1::RECORD_ORIENTATION_TOOL:
      out.orientation = RecordOrientation::kTool;
      break;
    default:
      throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM_VALUE",
                  fmt::format("orientation = {} is not a RecordOrientation",
                              static_cast<int>(r.orientation())),
                  "orientation");
  }
  out.rotation_rad = Eigen::Vector3d(DegToRad(r.rotation_x_deg()), DegToRad(r.rotation_y_deg()),
                                     DegToRad(r.rotation_z_deg()));
  return out;
}

namespace {

// A double field whose 0 (proto3's unset) means the default.
double OrDefault(double value, double fallback, const char* field) {
  if (!std::isfinite(value)) {
    throw Error(ErrorCode::kInvalidArgument, "NOT_FINITE", fmt::format("{} must be finite", field),
                field);
  }
  return value == 0.0 ? fallback : value;
}

int DirectionFromProto(cell::v1::TravelDirection direction) {
  switch (direction) {
    case cell::v1::TRAVEL_DIRECTION_UNSPECIFIED:
    case cell::v1::TRAVEL_DIRECTION_PLUS_X:
      return 1;
    case cell::v1::TRAVEL_DIRECTION_MINUS_X:
      return -1;
    default:
      throw Error(
          ErrorCode::kInvalidArgument, "INVALID_ENUM_VALUE",
          fmt::format("direction = {} is not a TravelDirection", static_cast<int>(direction)),
          "direction");
  }
}

}  // namespace

CoarseTeachRequest FromProto(const cell::v1::TeachCoarsePathRequest& r) {
  CoarseTeachRequest out;
  out.path_id = r.path_id();
  out.display_name = r.display_name();
  if (r.edge_model().empty()) {
    throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                "edge_model is required: \"edgeModels/{edge_model}\"", "edge_model");
  }
  out.edge_model_id = ParseResourceName(r.edge_model(), "edgeModels", "edge_model");
  if (r.has_start_tool_pose()) {
    out.start_T_base_tool = FromProto(r.start_tool_pose(), "start_tool_pose");
  }
  out.direction = DirectionFromProto(r.direction());
  switch (r.ambiguity()) {
    case cell::v1::AMBIGUITY_RULE_UNSPECIFIED:
    case cell::v1::AMBIGUITY_RULE_NEAREST:
      out.ask_on_ambiguity = false;
      break;
    case cell::v1::AMBIGUITY_RULE_ASK:
      out.ask_on_ambiguity = true;
      break;
    default:
      throw Error(
          ErrorCode::kInvalidArgument, "INVALID_ENUM_VALUE",
          fmt::format("ambiguity = {} is not an AmbiguityRule", static_cast<int>(r.ambiguity())),
          "ambiguity");
  }
  out.spacing_mm = OrDefault(r.spacing_mm(), out.spacing_mm, "spacing_mm");
  out.max_length_mm = OrDefault(r.max_length_mm(), out.max_length_mm, "max_length_mm");
  out.step_speed_fraction =
      OrDefault(r.step_speed_fraction(), out.step_speed_fraction, "step_speed_fraction");
  return out;
}

FineTeachRequest FromProto(const cell::v1::TeachFinePathRequest& r) {
  FineTeachRequest out;
  out.path_id = r.path_id();
  out.display_name = r.display_name();
  if (r.coarse_path().empty()) {
    throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                "coarse_path is required: \"paths/{path}\"", "coarse_path");
  }
  out.coarse_path_id = ParseResourceName(r.coarse_path(), "paths", "coarse_path");
  switch (r.mode()) {
    case cell::v1::FINE_TEACH_MODE_UNSPECIFIED:
    case cell::v1::FINE_TEACH_MODE_CONTINUOUS:
      out.stop_and_look = false;
      break;
    case cell::v1::FINE_TEACH_MODE_STOP_AND_LOOK:
      out.stop_and_look = true;
      break;
    default:
      throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM_VALUE",
                  fmt::format("mode = {} is not a FineTeachMode", static_cast<int>(r.mode())),
                  "mode");
  }
  out.direction = DirectionFromProto(r.direction());
  out.speed_mm_per_s = OrDefault(r.speed_mm_per_s(), out.speed_mm_per_s, "speed_mm_per_s");
  out.rate_hz = OrDefault(r.rate_hz(), out.rate_hz, "rate_hz");
  out.look_spacing_mm = OrDefault(r.look_spacing_mm(), out.look_spacing_mm, "look_spacing_mm");
  out.path.spacing_mm = OrDefault(r.spacing_mm(), out.path.spacing_mm, "spacing_mm");
  // 0 stays 0: the Cell picks the smoothing for the mode.
  out.path.smoothing_mm = OrDefault(r.smoothing_mm(), 0.0, "smoothing_mm");
  return out;
}

cell::v1::Path ToProto(const storage::Path& path, const std::vector<Pose>* poses) {
  cell::v1::Path out;
  out.set_name(storage::PathRepository::ResourceName(path.id));
  out.set_display_name(path.display_name);
  out.set_kind(path.kind == storage::PathKind::kCoarse ? cell::v1::PATH_KIND_COARSE
                                                       : cell::v1::PATH_KIND_FINE);
  out.set_edge_model(storage::EdgeModelRepository::ResourceName(path.edge_model_id));
  for (const std::string& id : path.calibration_ids) {
    out.add_calibrations(storage::CalibrationRepository::ResourceName(id));
  }
  out.set_produced_by(path.produced_by);
  *out.mutable_create_time() = ToProto(SystemTime(std::chrono::microseconds(path.create_time_us)));
  out.set_pose_count(path.pose_count);
  out.set_length_mm(path.length_mm);
  if (!path.reference_part_id.empty()) {
    out.set_reference_part(storage::ReferencePartRepository::ResourceName(path.reference_part_id));
  }
  if (poses != nullptr) {
    for (const Pose& p : *poses) *out.add_feature_poses() = ToProto(p);
  }
  return out;
}

cell::v1::TeachCoarsePathResult ToProto(const CoarseTeachResult& result) {
  cell::v1::TeachCoarsePathResult out;
  *out.mutable_path() = ToProto(result.path, nullptr);
  for (const CoarsePathPoint& p : result.points) {
    cell::v1::CoarsePathPoint* q = out.add_points();
    *q->mutable_position_mm() = ToProtoVector(p.position_mm);
    q->set_normal_x(p.normal.x());
    q->set_normal_y(p.normal.y());
    q->set_normal_z(p.normal.z());
    q->set_profile_sequence(p.profile_sequence);
    q->set_score(p.score);
    q->set_candidates(p.candidates);
    q->set_prediction_error_mm(p.prediction_error_mm);
  }
  out.set_stop_reason(result.stop_reason);
  out.set_stop_detail(result.stop_detail);
  out.set_length_mm(result.length_mm);
  *out.mutable_cell_time() = ToProtoDuration(SecondsToDuration(result.cell_time_s));
  return out;
}

cell::v1::TeachFinePathResult ToProto(const FineTeachResult& result) {
  cell::v1::TeachFinePathResult out;
  *out.mutable_path() = ToProto(result.path, nullptr);
  out.set_coarse_path(storage::PathRepository::ResourceName(result.coarse_path_id));
  out.set_first_profile_sequence(result.first_sequence);
  out.set_last_profile_sequence(result.last_sequence);
  out.set_profile_count(result.profile_count);
  out.set_paired_count(result.paired_count);
  out.set_unpaired_count(result.unpaired_count);
  out.set_dropped_count(result.dropped_count);
  out.set_located_count(result.located_count);
  out.set_not_located_count(result.not_located_count);
  out.set_outlier_count(result.fine.outliers);
  out.set_rms_residual_mm(result.fine.rms_residual_mm);
  out.set_max_residual_mm(result.fine.max_residual_mm);
  out.set_largest_gap_mm(result.fine.largest_gap_mm);
  out.set_length_mm(result.path.length_mm);
  *out.mutable_max_pose_delay() = ToProtoDuration(result.max_pose_delay);
  *out.mutable_cell_time() = ToProtoDuration(SecondsToDuration(result.cell_time_s));
  *out.mutable_measuring_time() = ToProtoDuration(SecondsToDuration(result.measuring_time_s));
  return out;
}

}  // namespace cellsrv::api
