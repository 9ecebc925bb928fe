#pragma once

// ScanWriter: writes SensorService.StreamScan samples to a file, one row (CSV) or one line
// (JSON lines) per profile, for `cellctl scanner record` and `cellctl scanner scan --out`.
//
// Columns, in this order (CSV header; the same names as JSON keys):
//   sequence                       trigger sequence number
//   exposure_start_s, exposure_end_s   on the cell clock [s], exact to the nanosecond
//   pose_missing                   true when the latched pose did not arrive in time
//   pose_cell_time_s               the latched instant [s] (empty / null when pose_missing)
//   j1_deg .. j6_deg               latched encoder joints [deg]
//   wrist_x_mm, wrist_y_mm, wrist_z_mm, wrist_qw, wrist_qx, wrist_qy, wrist_qz
//                                  the latched T_base_wrist
//   valid_count                    valid points of the profile
//   y_mm, z_mm                     the points in the laser plane, one per sensor column; CSV:
//                                  space-separated with "nan" where invalid; JSON: arrays with
//                                  null where invalid
// Numbers are written in their shortest form that reads back to the same double.

#include <cstdint>
#include <ostream>
#include <string>

#include "cell/v1/sensor_service.pb.h"

namespace cellctl {

enum class ScanFormat { kCsv, kJsonl };

class ScanWriter {
 public:
  /// Writes the CSV header at once (nothing for JSON lines).
  ScanWriter(std::ostream& out, ScanFormat format);

  void Write(const cell::v1::StreamScanResponse& sample);

  std::int64_t rows() const { return rows_; }
  std::int64_t missing_poses() const { return missing_poses_; }
  /// Sequence numbers skipped between consecutive rows (0 for a lossless stream).
  std::uint64_t gaps() const { return gaps_; }
  std::uint64_t first_sequence() const { return first_sequence_; }
  std::uint64_t last_sequence() const { return last_sequence_; }

 private:
  void WriteCsv(const cell::v1::StreamScanResponse& sample);
  void WriteJson(const cell::v1::StreamScanResponse& sample);

  std::ostream& out_;
  ScanFormat format_;
  std::int64_t rows_ = 0;
  std::int64_t missing_poses_ = 0;
  std::uint64_t gaps_ = 0;
  std::uint64_t first_sequence_ = 0;
  std::uint64_t last_sequence_ = 0;
};

}  // namespace cellctl
