#pragma once

// Checks the Cell's command and procedure files share (not part of the Cell's interface).

#include <chrono>
#include <cstdint>
#include <optional>
#include <utility>

#include <fmt/format.h>

#include "cellsrv/cell/errors.h"
#include "cellsrv/cell/paired_scans.h"
#include "cellsrv/drivers/robot.h"

namespace cellsrv::internal {

inline void CheckNotJogging(const RobotState& state) {
  if (state.mode == RobotMode::kJogging) {
    throw Error(ErrorCode::kAborted, "ROBOT_BUSY", "the robot is jogging; stop it first");
  }
}

inline double CheckLinearSpeed(double speed_mm_per_s, const char* field) {
  if (!(speed_mm_per_s > 0.0 && speed_mm_per_s <= 250.0)) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_SPEED",
                fmt::format("{} must be in (0, 250], got {}", field, speed_mm_per_s), field);
  }
  return speed_mm_per_s;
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
