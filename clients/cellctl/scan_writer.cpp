#include "scan_writer.h"

#include <array>
#include <cmath>

#include <fmt/format.h>

namespace cellctl {

namespace {

// Cell time as exact decimal seconds ("12.345678901").
std::string Seconds(const google::protobuf::Duration& d) {
  const std::int64_t ns = d.seconds() * 1'000'000'000 + d.nanos();
  return fmt::format("{}{}.{:09d}", ns < 0 ? "-" : "", std::abs(ns) / 1'000'000'000,
                     std::abs(ns) % 1'000'000'000);
}

// Shortest round-trip form; invalid points (NaN) as `nan_text`.
std::string Number(double v, const char* nan_text) {
  return std::isfinite(v) ? fmt::format("{}", v) : std::string(nan_text);
}

template <typename Values>
std::string Joined(const Values& values, const char* separator, const char* nan_text) {
  std::string out;
  for (int i = 0; i < values.size(); ++i) {
    if (i > 0) out += separator;
    out += Number(values[i], nan_text);
  }
  return out;
}

// The latched pose's columns: its instant, the joints, T_base_wrist.
constexpr std::size_t kPoseColumns = 14;
constexpr const char* kPoseColumnNames[kPoseColumns] = {
    "pose_cell_time_s", "j1_deg",     "j2_deg",     "j3_deg",   "j4_deg",   "j5_deg",   "j6_deg",
    "wrist_x_mm",       "wrist_y_mm", "wrist_z_mm", "wrist_qw", "wrist_qx", "wrist_qy", "wrist_qz"};

// The pose columns' values, all `missing` when the sample has no pose.
std::array<std::string, kPoseColumns> PoseFields(const cell::v1::StreamScanResponse& sample,
                                                 const char* missing, const char* nan_text) {
  std::array<std::string, kPoseColumns> values;
  values.fill(missing);
  if (sample.pose_missing() || !sample.has_latched_pose()) return values;
  const auto& pose = sample.latched_pose();
  values[0] = Seconds(pose.cell_time());
  for (int i = 0; i < 6 && i < pose.joint_positions_deg_size(); ++i) {
    values[1 + i] = Number(pose.joint_positions_deg(i), nan_text);
  }
  const auto& x = pose.base_wrist_pose().position();
  const auto& q = pose.base_wrist_pose().orientation();
  const double wrist[] = {x.x_mm(), x.y_mm(), x.z_mm(), q.w(), q.x(), q.y(), q.z()};
  for (int i = 0; i < 7; ++i) values[7 + i] = Number(wrist[i], nan_text);
  return values;
}

}  // namespace

ScanWriter::ScanWriter(std::ostream& out, ScanFormat format) : out_(out), format_(format) {
  if (format_ == ScanFormat::kCsv) {
    out_ << "sequence,exposure_start_s,exposure_end_s,pose_missing";
    for (const char* name : kPoseColumnNames) out_ << "," << name;
    out_ << ",valid_count,y_mm,z_mm\n";
  }
}

void ScanWriter::Write(const cell::v1::StreamScanResponse& sample) {
  const std::uint64_t sequence = sample.profile().sequence();
  if (rows_ == 0) {
    first_sequence_ = sequence;
  } else if (sequence > last_sequence_ + 1) {
    gaps_ += sequence - last_sequence_ - 1;
  }
  last_sequence_ = sequence;
  ++rows_;
  if (sample.pose_missing()) ++missing_poses_;
  if (format_ == ScanFormat::kCsv) {
    WriteCsv(sample);
  } else {
    WriteJson(sample);
  }
}

void ScanWriter::WriteCsv(const cell::v1::StreamScanResponse& sample) {
  const auto& p = sample.profile();
  out_ << p.sequence() << "," << Seconds(p.exposure_start_cell_time()) << ","
       << Seconds(p.exposure_end_cell_time()) << "," << (sample.pose_missing() ? "true" : "false");
  for (const std::string& value : PoseFields(sample, "", "nan")) out_ << "," << value;
  out_ << "," << p.valid_count() << "," << Joined(p.y_mm(), " ", "nan") << ","
       << Joined(p.z_mm(), " ", "nan") << "\n";
}

void ScanWriter::WriteJson(const cell::v1::StreamScanResponse& sample) {
  const auto& p = sample.profile();
  out_ << "{\"sequence\":" << p.sequence()
       << ",\"exposure_start_s\":" << Seconds(p.exposure_start_cell_time())
       << ",\"exposure_end_s\":" << Seconds(p.exposure_end_cell_time())
       << ",\"pose_missing\":" << (sample.pose_missing() ? "true" : "false");
  const std::array<std::string, kPoseColumns> values = PoseFields(sample, "null", "null");
  for (std::size_t i = 0; i < kPoseColumns; ++i) {
    out_ << ",\"" << kPoseColumnNames[i] << "\":" << values[i];
  }
  out_ << ",\"valid_count\":" << p.valid_count() << ",\"y_mm\":[" << Joined(p.y_mm(), ",", "null")
       << "],\"z_mm\":[" << Joined(p.z_mm(), ",", "null") << "]}\n";
}

}  // namespace cellctl
