#pragma once

// Checks the Cell's command and procedure files share (not part of the Cell's interface).

#include <chrono>
#include <cstdint>
#include <optional>
#include <string>
#include <utility>

#include <fmt/chrono.h>
#include <fmt/format.h>
#include <opencv2/core.hpp>

#include "cellsrv/cell/errors.h"
#include "cellsrv/cell/paired_scans.h"
#include "cellsrv/drivers/robot.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"
#include "cellsrv/vision/part_silhouette.h"

namespace cellsrv::internal {

/// How often a procedure polls the robot and the scans. In wall time, not on the cell clock:
/// waiting on a paused simulated clock would step it.
constexpr auto kPollPeriod = std::chrono::milliseconds(4);

/// A camera image as a PNG file (kInternal IMAGE_ENCODING_FAILED when it cannot be encoded).
storage::Blob EncodePng(const cv::Mat& image);
/// The overhead silhouette's settings on the cell (docs/localisation.md).
vision::SilhouetteSettings CellSilhouetteSettings();

inline void CheckNotJogging(const RobotState& state) {
  if (state.mode == RobotMode::kJogging) {
    throw Error(ErrorCode::kAborted, "ROBOT_BUSY", "the robot is jogging; stop it first");
  }
}

/// kInvalidArgument INVALID_ARGUMENT naming `field` unless `ok`.
inline void CheckRange(bool ok, const char* field, const std::string& message) {
  if (!ok) throw Error(ErrorCode::kInvalidArgument, "INVALID_ARGUMENT", message, field);
}

inline double CheckLinearSpeed(double speed_mm_per_s, const char* field) {
  if (!(speed_mm_per_s > 0.0 && speed_mm_per_s <= 250.0)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_SPEED",
                fmt::format("{} must be in (0, 250], got {}", field, speed_mm_per_s), field);
  }
  return speed_mm_per_s;
}

/// The id a new resource of `collection` ("calibrations", "paths") will be stored under:
/// `requested` checked (kInvalidArgument INVALID_ID naming `field`; kAlreadyExists
/// `exists_reason` when `taken(id)`, the message ending in `exists_hint`), or, when empty, a new
/// "{prefix}-YYYYMMDD-HHMMSS[-N]" (UTC) that is not taken.
template <typename Taken>
std::string NewResourceId(const std::string& prefix, const std::string& requested,
                          const char* field, const char* collection, const char* exists_reason,
                          const char* exists_hint, Taken taken) {
  if (!requested.empty()) {
    if (!storage::IsValidResourceId(requested)) {
      throw Error(ErrorCode::kInvalidArgument, "INVALID_ID",
                  fmt::format("{} \"{}\" must match [a-z][a-z0-9-]{{0,62}}", field, requested),
                  field);
    }
    if (taken(requested)) {
      throw Error(ErrorCode::kAlreadyExists, exists_reason,
                  fmt::format("{}/{} exists already; {}", collection, requested, exists_hint),
                  field);
    }
    return requested;
  }
  const std::string base = fmt::format(
      "{}-{:%Y%m%d-%H%M%S}", prefix,
      fmt::gmtime(std::chrono::system_clock::to_time_t(std::chrono::system_clock::now())));
  std::string id = base;
  for (int n = 2; taken(id); ++n) id = fmt::format("{}-{}", base, n);
  return id;
}

/// The profile `sequence` (just triggered, added as a snapshot) with its latched pose. The pose
/// timeout is cell time; the wait is bounded in wall time too (a paused clock). Throws
/// kDeadlineExceeded POSE_TIMEOUT when the pose does not come.
inline ScanSample WaitForLatchedPose(PairedScans& scans, std::uint64_t sequence,
                                     CellDuration pose_timeout) {
  const auto wall_bound =
      std::chrono::steady_clock::now() +
      std::chrono::duration_cast<std::chrono::steady_clock::duration>(pose_timeout) +
      std::chrono::seconds(5);
  std::optional<ScanSample> sample = scans.WaitForSequence(sequence, wall_bound);
  if (!sample || !sample->pose) {
    throw Error(
        ErrorCode::kDeadlineExceeded, "POSE_TIMEOUT",
        fmt::format("the pose latched for profile {} did not arrive within the pose "
                    "timeout ({} ms)",
                    sequence,
                    std::chrono::duration_cast<std::chrono::milliseconds>(pose_timeout).count()));
  }
  return std::move(*sample);
}

/// How long the last profiles of a scan may take to come through the pairing: PairedScans
/// gives a pose up after its timeout (cell time), so by twice that every profile has come
/// through, paired or not. The wait is over only when that much cell time AND wall time have
/// passed: a simulated clock running faster than real time must not outrun the pairing thread.
class PairingDeadline {
 public:
  PairingDeadline(CellTime now, CellDuration pose_timeout)
      : cell_(now + 2 * pose_timeout),
        wall_(std::chrono::steady_clock::now() +
              std::chrono::duration_cast<std::chrono::steady_clock::duration>(2 * pose_timeout)) {}
  bool Passed(CellTime now) const {
    return now > cell_ && std::chrono::steady_clock::now() > wall_;
  }

 private:
  CellTime cell_;
  std::chrono::steady_clock::time_point wall_;
};

}  // namespace cellsrv::internal
