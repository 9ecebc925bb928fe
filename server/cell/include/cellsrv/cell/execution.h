#pragma once

// Path execution's requests and results in the core's units (mm, rad), docs/execution.md: the
// tool follows a stored path (moved onto a localised part) or a path given in full, at constant
// speed, while the laser looks ahead and measures the feature; the tracking error is scored
// along the path (execution::TrackingErrorMeter), fed live to watchers (TrackingFeed) and stored
// with the run.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <string>
#include <vector>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/storage/run_repository.h"

namespace cellsrv {

struct ExecuteRequest {
  std::string run_id;  ///< Empty: generated ("run-YYYYMMDD-HHMMSS[-N]").
  /// A stored path, or (empty) the given path below.
  std::string path_id;
  /// A path given in full (T_base_feature), with its label; not moved by a localisation.
  std::vector<Pose> given_poses;
  std::string given_label;
  /// The part the stored path is moved onto; empty: the path as taught.
  std::string localisation_id;
  storage::RunMode mode = storage::RunMode::kBlended;
  double speed_mm_per_s = 10.0;  ///< (0, 100]
  storage::ToolSource tool = storage::ToolSource::kCalibration;
  /// Blended mode [mm], [0, 25]; nullopt: a third of the poses' median spacing, at most 3 mm.
  std::optional<double> blend_radius_mm;
  double approach_mm = 30.0;  ///< [5, 200]
  /// (0, the scanner's maximum]; nullopt: speed / 0.1 mm within [10, 250] Hz.
  std::optional<double> rate_hz;
  /// The edge model for the orientation and the measurement; empty: the path's own.
  std::string edge_model_id;
};

struct ExecuteResult {
  storage::Run run;  ///< As stored.
  std::vector<storage::TrackingErrorSample> samples;
  std::int64_t profile_count = 0;
  std::int64_t located_count = 0;
  std::int64_t unpaired_count = 0;
};

/// The live tracking error of one execution: the operation appends, watchers read from an index.
/// Thread-safe.
class TrackingFeed {
 public:
  explicit TrackingFeed(double path_length_mm) : path_length_mm_(path_length_mm) {}

  struct Update {
    std::vector<storage::TrackingErrorSample> samples;  ///< From the index asked for on.
    double tool_s_mm = 0.0;
    bool done = false;  ///< No more samples will come.
  };

  void Append(const std::vector<storage::TrackingErrorSample>& samples, double tool_s_mm);
  void Finish();
  bool done() const;
  /// The samples from index `from` on, waiting up to `timeout` (wall time) for one or the end.
  Update WaitFrom(std::size_t from, std::chrono::milliseconds timeout) const;
  double path_length_mm() const { return path_length_mm_; }

 private:
  const double path_length_mm_;
  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  std::vector<storage::TrackingErrorSample> samples_;
  double tool_s_mm_ = 0.0;
  bool done_ = false;
};

}  // namespace cellsrv
