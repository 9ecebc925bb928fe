#include "cellsrv/api/convert_localisation.h"

#include <cmath>

#include <fmt/format.h>

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/status.h"
#include "cellsrv/drivers/units.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/path_repository.h"

namespace cellsrv::api {

namespace {

// A wire number where 0 means the default.
double OrDefault(double value, double fallback) { return value == 0.0 ? fallback : value; }

cell::v1::KeyAreaScan ToProto(const KeyAreaScan& scan) {
  cell::v1::KeyAreaScan out;
  out.set_key_area_id(scan.key_area);
  out.set_profile_count(scan.profiles);
  out.set_unpaired_count(scan.unpaired);
  out.set_point_count(scan.points);
  return out;
}

}  // namespace

localisation::KeyArea FromProto(const cell::v1::KeyArea& area, const std::string& field) {
  localisation::KeyArea a;
  const localisation::KeyArea defaults;
  a.name = area.key_area_id();
  a.T_part_laser =
      FromProto(area.laser_pose(), field + ".laser_pose", area.has_laser_pose()).ToIsometry();
  a.length_mm = OrDefault(area.length_mm(), defaults.length_mm);
  a.spacing_mm = OrDefault(area.spacing_mm(), defaults.spacing_mm);
  a.depth_window_mm = OrDefault(area.depth_window_mm(), defaults.depth_window_mm);
  a.standoff_mm = OrDefault(area.standoff_mm(), defaults.standoff_mm);
  if (const std::string why = localisation::ValidateKeyArea(a); !why.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_KEY_AREA", fmt::format("{}: {}", field, why),
                field);
  }
  return a;
}

cell::v1::KeyArea ToProto(const localisation::KeyArea& area) {
  cell::v1::KeyArea out;
  out.set_key_area_id(area.name);
  *out.mutable_laser_pose() = ToProto(Pose::FromIsometry(area.T_part_laser));
  out.set_length_mm(area.length_mm);
  out.set_spacing_mm(area.spacing_mm);
  out.set_depth_window_mm(area.depth_window_mm);
  out.set_standoff_mm(area.standoff_mm);
  return out;
}

ReferencePartRequest FromProto(const cell::v1::CreateReferencePartRequest& request) {
  ReferencePartRequest r;
  r.reference_part_id = request.reference_part_id();
  r.display_name = request.display_name();
  for (int i = 0; i < request.paths_size(); ++i) {
    r.path_ids.push_back(ParseResourceName(request.paths(i), "paths", fmt::format("paths[{}]", i)));
  }
  if (request.has_part_pose()) r.T_base_part = FromProto(request.part_pose(), "part_pose");
  for (int i = 0; i < request.key_areas_size(); ++i) {
    r.key_areas.push_back(FromProto(request.key_areas(i), fmt::format("key_areas[{}]", i)));
  }
  r.sweep_speed_mm_per_s = OrDefault(request.sweep_speed_mm_per_s(), r.sweep_speed_mm_per_s);
  return r;
}

LocaliseRequest FromProto(const cell::v1::LocalisePartRequest& request) {
  LocaliseRequest r;
  r.localisation_id = request.localisation_id();
  if (!request.reference_part().empty()) {
    r.reference_part_id =
        ParseResourceName(request.reference_part(), "referenceParts", "reference_part");
  }
  if (request.has_coarse_part_pose()) {
    r.coarse_T_base_part = FromProto(request.coarse_part_pose(), "coarse_part_pose");
  }
  const LocalisationGate defaults;
  r.gate.max_rms_mm = OrDefault(request.gate().max_rms_mm(), defaults.max_rms_mm);
  r.gate.min_inlier_fraction =
      OrDefault(request.gate().min_inlier_fraction(), defaults.min_inlier_fraction);
  r.gate.min_area_inlier_fraction =
      OrDefault(request.gate().min_area_inlier_fraction(), defaults.min_area_inlier_fraction);
  r.gate.min_condition = OrDefault(request.gate().min_condition(), defaults.min_condition);
  r.sweep_speed_mm_per_s = OrDefault(request.sweep_speed_mm_per_s(), r.sweep_speed_mm_per_s);
  r.max_rounds = request.max_rounds() == 0 ? r.max_rounds : request.max_rounds();
  r.rescan_threshold_mm = OrDefault(request.rescan_threshold_mm(), r.rescan_threshold_mm);
  return r;
}

cell::v1::ReferencePart ToProto(const ReferencePartRecord& record, bool with_scans) {
  const storage::ReferencePart& part = record.stored;
  cell::v1::ReferencePart out;
  out.set_name(storage::ReferencePartRepository::ResourceName(part.id));
  out.set_display_name(part.display_name);
  *out.mutable_part_pose() = ToProto(part.T_base_part);
  for (const localisation::KeyArea& a : record.key_areas) *out.add_key_areas() = ToProto(a);
  for (const std::string& id : part.calibration_ids) {
    out.add_calibrations(storage::CalibrationRepository::ResourceName(id));
  }
  out.set_produced_by(part.produced_by);
  *out.mutable_create_time() = ToProto(SystemTime(std::chrono::microseconds(part.create_time_us)));
  out.set_reference_scans_size_bytes(static_cast<std::int64_t>(part.reference_scans.size()));
  if (with_scans) {
    out.set_reference_scans(part.reference_scans.data(), part.reference_scans.size());
  }
  out.set_has_silhouette(record.silhouette.has_value());
  if (record.silhouette) {
    out.set_silhouette_area_mm2(record.silhouette->area_mm2);
    out.set_silhouette_symmetric(record.silhouette->symmetric);
  }
  return out;
}

cell::v1::Localisation ToProto(const storage::Localisation& l) {
  cell::v1::Localisation out;
  out.set_name(storage::LocalisationRepository::ResourceName(l.id));
  out.set_reference_part(storage::ReferencePartRepository::ResourceName(l.reference_part_id));
  *out.mutable_part_pose() = ToProto(l.T_base_part);
  *out.mutable_coarse_part_pose() = ToProto(l.coarse_T_base_part);
  out.set_coarse_source(l.coarse_source == ToString(CoarseSource::kOverheadCamera)
                            ? cell::v1::COARSE_SOURCE_OVERHEAD_CAMERA
                            : cell::v1::COARSE_SOURCE_GIVEN);
  out.set_coarse_score(l.coarse_score);
  out.set_coarse_symmetric(l.coarse_symmetric);
  out.set_rms_mm(l.rms_mm);
  out.set_inlier_fraction(l.inlier_fraction);
  out.set_iterations(static_cast<std::int32_t>(l.iterations));
  out.set_converged(l.converged);
  out.set_degenerate(l.degenerate);
  out.set_condition(l.condition);
  out.set_translation_correction_mm(l.translation_correction_mm);
  out.set_rotation_correction_deg(RadToDeg(l.rotation_correction_rad));
  for (const std::string& id : l.calibration_ids) {
    out.add_calibrations(storage::CalibrationRepository::ResourceName(id));
  }
  out.set_produced_by(l.produced_by);
  *out.mutable_create_time() = ToProto(SystemTime(std::chrono::microseconds(l.create_time_us)));
  return out;
}

cell::v1::CreateReferencePartResult ToProto(const ReferencePartResult& result) {
  cell::v1::CreateReferencePartResult out;
  ReferencePartRecord record;
  record.stored = result.reference_part;
  record.key_areas = result.key_areas;
  record.silhouette = result.silhouette;
  *out.mutable_reference_part() = ToProto(record, false);
  for (const KeyAreaScan& s : result.scans) *out.add_scans() = ToProto(s);
  for (const std::string& id : result.linked_path_ids) {
    out.add_linked_paths(storage::PathRepository::ResourceName(id));
  }
  out.set_condition(result.condition);
  *out.mutable_cell_time() = ToProtoDuration(SecondsToDuration(result.cell_time_s));
  return out;
}

cell::v1::LocalisePartResult ToProto(const LocaliseResult& result) {
  cell::v1::LocalisePartResult out;
  *out.mutable_localisation() = ToProto(result.localisation);
  for (const LocalisationRound& r : result.rounds) {
    cell::v1::LocalisationRound* q = out.add_rounds();
    *q->mutable_start_part_pose() = ToProto(Pose::FromIsometry(r.start_T_base_part));
    for (const KeyAreaScan& s : r.scans) *q->add_scans() = ToProto(s);
    q->set_converged(r.registration.converged);
    q->set_iterations(r.registration.iterations);
    q->set_rms_mm(r.registration.rms_mm);
    q->set_inlier_fraction(r.registration.inlier_fraction);
    q->set_correction_mm(r.correction_mm);
  }
  for (const localisation::AreaFit& f : result.area_fits) {
    cell::v1::KeyAreaFit* q = out.add_key_area_fits();
    q->set_key_area_id(f.key_area);
    q->set_point_count(static_cast<std::int64_t>(f.points));
    q->set_inlier_count(static_cast<std::int64_t>(f.inliers));
    q->set_inlier_fraction(f.inlier_fraction);
    q->set_rms_mm(f.rms_mm);
  }
  *out.mutable_cell_time() = ToProtoDuration(SecondsToDuration(result.cell_time_s));
  return out;
}

cell::v1::TableBackground ToProto(const storage::TableBackground& background, int width_px,
                                  int height_px) {
  cell::v1::TableBackground out;
  out.set_name(storage::TableBackgroundRepository::ResourceName(background.id));
  out.set_width_px(width_px);
  out.set_height_px(height_px);
  out.set_calibration(storage::CalibrationRepository::ResourceName(background.calibration_id));
  out.set_produced_by(background.produced_by);
  *out.mutable_create_time() =
      ToProto(SystemTime(std::chrono::microseconds(background.create_time_us)));
  return out;
}

cell::v1::CaptureTableBackgroundResult ToProto(const TableBackgroundResult& result) {
  cell::v1::CaptureTableBackgroundResult out;
  *out.mutable_table_background() = ToProto(result.background, result.width_px, result.height_px);
  return out;
}

}  // namespace cellsrv::api
