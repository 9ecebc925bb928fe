#include "cellsrv/api/convert_sensor.h"

#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/convert_robot.h"

namespace cellsrv::api {

cell::v1::Profile ToProto(const Profile& profile) {
  cell::v1::Profile out;
  out.set_sequence(profile.sequence);
  *out.mutable_exposure_start_cell_time() = ToProtoDuration(profile.exposure_start);
  *out.mutable_exposure_end_cell_time() = ToProtoDuration(profile.exposure_end);
  const int n = static_cast<int>(profile.points_mm.size());
  out.mutable_y_mm()->Reserve(n);
  out.mutable_z_mm()->Reserve(n);
  out.mutable_valid()->Reserve(n);
  out.mutable_intensity()->Reserve(n);
  int valid_count = 0;
  for (int i = 0; i < n; ++i) {
    const bool valid = i < static_cast<int>(profile.valid.size()) && profile.valid[i] != 0;
    out.add_y_mm(profile.points_mm[i].x());
    out.add_z_mm(profile.points_mm[i].y());
    out.add_valid(valid);
    out.add_intensity(i < static_cast<int>(profile.intensity.size()) ? profile.intensity[i] : 0.0f);
    valid_count += valid ? 1 : 0;
  }
  out.set_valid_count(valid_count);
  return out;
}

cell::v1::ScannerMode ToProto(ScannerMode mode) {
  return mode == ScannerMode::kFreeRunning ? cell::v1::SCANNER_MODE_FREE_RUNNING
                                           : cell::v1::SCANNER_MODE_IDLE;
}

cell::v1::StreamScanResponse ToProto(const ScanSample& sample) {
  cell::v1::StreamScanResponse out;
  *out.mutable_profile() = ToProto(sample.profile);
  if (sample.pose) {
    *out.mutable_latched_pose() = ToProto(*sample.pose);
  } else {
    out.set_pose_missing(true);
  }
  return out;
}

}  // namespace cellsrv::api
