#pragma once

// The tracking error of a path execution (docs/execution.md "Tracking error"): the distance of
// the tool tip from the feature the laser measured, along the path. Pure, no devices, storage or
// gRPC.
//
// The laser looks ahead of the tool: each profile measures the feature where the laser line
// crosses it, some distance ahead, and the tool tip reaches that stretch later. A tool sample (the
// tip at a profile's trigger, from the latched flange pose and the tool transform) is scored once
// the feature is measured on both sides of it: a local quadratic through the measured points
// within `window_mm` of it along the path (which averages the laser's noise out and follows a
// bend), and the tip's distance from that curve. All positions are in the base frame, in the
// controller's own (nominal) coordinates, so the figure is what the cell can see itself; on the
// mock cell the true tip against the true feature is the truth it is checked against.
//
// Threading: a TrackingErrorMeter is used from one thread.

#include <cstdint>
#include <vector>

#include <Eigen/Core>

namespace cellsrv::execution {

struct TrackingErrorSettings {
  /// Half-width of the local fit of the measured feature along the path [mm], (0, 20].
  double window_mm = 1.0;
  /// Fewest measured points in a window for a fit, >= 4.
  int min_points = 6;
  /// Largest gap between measured points within a window [mm]. A window with a longer one, or
  /// measured less than min(max_gap_mm, a quarter window) short of either end (the feature not
  /// found there, or not seen yet), is not scored.
  double max_gap_mm = 1.0;
};

/// One scored tool sample.
struct TrackingErrorSample {
  double s_mm = 0.0;            ///< Arc length of the tip along the executed path.
  double error_mm = 0.0;        ///< Distance of the tip from the measured feature, >= 0.
  double speed_mm_per_s = 0.0;  ///< Of the tip there (central difference of the samples).
  std::uint64_t sequence = 0;   ///< The profile whose latched pose placed the tip.
};

/// Statistics of |error| over samples; percentiles by the nearest-rank method.
struct TrackingErrorStats {
  std::int64_t count = 0;
  double mean_mm = 0.0;
  double rms_mm = 0.0;
  double max_mm = 0.0;
  double p50_mm = 0.0;
  double p95_mm = 0.0;
  double covered_length_mm = 0.0;  ///< Largest minus smallest s of the samples.
};

TrackingErrorStats Summarise(const std::vector<TrackingErrorSample>& samples);

/// Scores tool samples against the measured feature as both come in.
class TrackingErrorMeter {
 public:
  /// `path_mm`: the executed path's positions (two or more), which give the arc length.
  /// @throws std::invalid_argument for fewer than two positions or settings out of range.
  TrackingErrorMeter(std::vector<Eigen::Vector3d> path_mm, const TrackingErrorSettings& settings);

  /// A feature point the laser measured, in profile order.
  void AddFeature(const Eigen::Vector3d& point_mm);
  /// The tool tip at a profile's trigger, in trigger order; `time_s` its cell time.
  void AddTool(std::uint64_t sequence, double time_s, const Eigen::Vector3d& tip_mm);
  /// Samples scored since the last call, in the order the tool made them. A sample waits until
  /// the feature is measured `window_mm` beyond it; `final` (at the end of the run) scores every
  /// waiting sample that can be, and drops the others.
  std::vector<TrackingErrorSample> TakeScored(bool final = false);

  /// Arc length of the last tool sample [mm].
  double tool_s_mm() const { return tool_s_mm_; }
  double path_length_mm() const { return arc_.back(); }
  std::int64_t feature_count() const { return static_cast<std::int64_t>(feature_s_.size()); }

 private:
  struct Tool {
    std::uint64_t sequence;
    double time_s;
    double s_mm;
    Eigen::Vector3d tip;
  };
  // Arc length of `p` projected on the path, searching near `*cursor` and moving it.
  double Project(const Eigen::Vector3d& p, std::size_t* cursor) const;
  // Scores tool_[i] (which has neighbours for its speed); false when the feature around it is
  // not measured well enough.
  bool Score(std::size_t i, TrackingErrorSample* out) const;

  std::vector<Eigen::Vector3d> path_;
  std::vector<double> arc_;
  TrackingErrorSettings settings_;
  std::size_t feature_cursor_ = 0;
  std::size_t tool_cursor_ = 0;
  std::vector<double> feature_s_;
  std::vector<Eigen::Vector3d> feature_;
  std::vector<Tool> tool_;
  std::size_t next_tool_ = 0;  // First tool sample not scored or dropped yet.
  double feature_max_s_ = -1e300;
  double tool_s_mm_ = 0.0;
};

}  // namespace cellsrv::execution
