#include "cellsrv/api/convert_execution.h"

#include <fmt/format.h>

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/status.h"

namespace cellsrv::api {

namespace {

cell::v1::RunStatus ToProto(storage::RunStatus status) {
  switch (status) {
    case storage::RunStatus::kSucceeded:
      return cell::v1::RUN_STATUS_SUCCEEDED;
    case storage::RunStatus::kFailed:
      return cell::v1::RUN_STATUS_FAILED;
    case storage::RunStatus::kCancelled:
      return cell::v1::RUN_STATUS_CANCELLED;
  }
  return cell::v1::RUN_STATUS_UNSPECIFIED;
}

}  // namespace

ExecuteRequest FromProto(const cell::v1::ExecutePathRequest& request) {
  ExecuteRequest out;
  out.run_id = request.run_id();
  switch (request.path_source_case()) {
    case cell::v1::ExecutePathRequest::kPath:
      out.path_id = ParseResourceName(request.path(), "paths", "path");
      break;
    case cell::v1::ExecutePathRequest::kGivenPath: {
      out.given_label = request.given_path().label();
      const auto& poses = request.given_path().feature_poses();
      out.given_poses.reserve(static_cast<std::size_t>(poses.size()));
      for (int i = 0; i < poses.size(); ++i) {
        out.given_poses.push_back(
            FromProto(poses[i], fmt::format("given_path.feature_poses[{}]", i)));
      }
      break;
    }
    case cell::v1::ExecutePathRequest::PATH_SOURCE_NOT_SET:
      throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                  "path or given_path is required: the path to execute", "path");
  }
  if (!request.localisation().empty()) {
    out.localisation_id =
        ParseResourceName(request.localisation(), "localisations", "localisation");
  }
  switch (request.mode()) {
    case cell::v1::MOTION_MODE_UNSPECIFIED:
    case cell::v1::MOTION_MODE_BLENDED:
      out.mode = storage::RunMode::kBlended;
      break;
    case cell::v1::MOTION_MODE_POINT_TO_POINT:
      out.mode = storage::RunMode::kPointToPoint;
      break;
    default:
      throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM",
                  fmt::format("mode {} is not a MotionMode: use MOTION_MODE_BLENDED (1) or "
                              "MOTION_MODE_POINT_TO_POINT (2)",
                              static_cast<int>(request.mode())),
                  "mode");
  }
  switch (request.tool()) {
    case cell::v1::TOOL_SOURCE_UNSPECIFIED:
    case cell::v1::TOOL_SOURCE_CALIBRATION:
      out.tool = storage::ToolSource::kCalibration;
      break;
    case cell::v1::TOOL_SOURCE_DRAWING:
      out.tool = storage::ToolSource::kDrawing;
      break;
    default:
      throw Error(ErrorCode::kInvalidArgument, "INVALID_ENUM",
                  fmt::format("tool {} is not a ToolSource: use TOOL_SOURCE_CALIBRATION (1) or "
                              "TOOL_SOURCE_DRAWING (2)",
                              static_cast<int>(request.tool())),
                  "tool");
  }
  if (request.speed_mm_per_s() != 0.0) out.speed_mm_per_s = request.speed_mm_per_s();
  if (request.blend_radius_mm() != 0.0) out.blend_radius_mm = request.blend_radius_mm();
  if (request.approach_mm() != 0.0) out.approach_mm = request.approach_mm();
  if (request.rate_hz() != 0.0) out.rate_hz = request.rate_hz();
  if (!request.edge_model().empty()) {
    out.edge_model_id = ParseResourceName(request.edge_model(), "edgeModels", "edge_model");
  }
  return out;
}

cell::v1::TrackingErrorSample ToProto(const storage::TrackingErrorSample& sample) {
  cell::v1::TrackingErrorSample out;
  out.set_s_mm(sample.s_mm);
  out.set_error_mm(sample.error_mm);
  out.set_speed_mm_per_s(sample.speed_mm_per_s);
  out.set_profile_sequence(static_cast<std::uint64_t>(sample.profile_sequence));
  return out;
}

cell::v1::Run ToProto(const storage::Run& run,
                      std::span<const storage::TrackingErrorSample> samples) {
  cell::v1::Run out;
  out.set_name("runs/" + run.id);
  if (!run.path_id.empty()) out.set_path("paths/" + run.path_id);
  out.set_given_path_label(run.given_path_label);
  if (run.localisation_id) out.set_localisation("localisations/" + *run.localisation_id);
  *out.mutable_part_pose() = ToProto(run.T_base_part);
  out.set_mode(run.mode == storage::RunMode::kBlended ? cell::v1::MOTION_MODE_BLENDED
                                                      : cell::v1::MOTION_MODE_POINT_TO_POINT);
  out.set_speed_mm_per_s(run.speed_mm_per_s);
  out.set_tool(run.tool_source == storage::ToolSource::kCalibration
                   ? cell::v1::TOOL_SOURCE_CALIBRATION
                   : cell::v1::TOOL_SOURCE_DRAWING);
  *out.mutable_wrist_tool_pose() = ToProto(run.T_wrist_tool);
  for (const std::string& id : run.calibration_ids) out.add_calibrations("calibrations/" + id);
  out.set_status(ToProto(run.status));
  out.set_status_message(run.status_message);
  out.set_produced_by(run.produced_by);
  *out.mutable_create_time() = ToProto(SystemTime(std::chrono::microseconds(run.create_time_us)));
  out.set_path_length_mm(run.path_length_mm);
  out.set_first_profile_sequence(run.first_profile_sequence);
  out.set_last_profile_sequence(run.last_profile_sequence);
  *out.mutable_cell_time() = ToProtoDuration(SecondsToDuration(run.cell_time_s));
  cell::v1::TrackingErrorSummary& summary = *out.mutable_tracking_error();
  const storage::TrackingErrorSummary& e = run.tracking_error;
  summary.set_sample_count(e.sample_count);
  summary.set_mean_mm(e.mean_abs_error_mm.value_or(0.0));
  summary.set_rms_mm(e.rms_error_mm.value_or(0.0));
  summary.set_max_mm(e.max_abs_error_mm.value_or(0.0));
  summary.set_p50_mm(e.p50_abs_error_mm.value_or(0.0));
  summary.set_p95_mm(e.p95_abs_error_mm.value_or(0.0));
  summary.set_covered_length_mm(e.covered_length_mm);
  for (const storage::TrackingErrorSample& s : samples) *out.add_samples() = ToProto(s);
  return out;
}

cell::v1::ExecutePathResult ToProto(const ExecuteResult& result) {
  cell::v1::ExecutePathResult out;
  *out.mutable_run() = ToProto(result.run, result.samples);
  out.set_profile_count(result.profile_count);
  out.set_located_count(result.located_count);
  out.set_unpaired_count(result.unpaired_count);
  return out;
}

}  // namespace cellsrv::api
