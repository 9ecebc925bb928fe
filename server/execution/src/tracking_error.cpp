#include "cellsrv/execution/tracking_error.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <fmt/format.h>
#include <Eigen/Dense>

#include "cellsrv/execution/tool_path.h"

namespace cellsrv::execution {
namespace {

// How far along the path a projection looks ahead of its cursor [mm]: more than the laser's
// look-ahead and the arc a fast step covers between two profiles.
constexpr double kProjectionReachMm = 100.0;
// Newton steps for the tip's nearest point on the local fit.
constexpr int kNearestIterations = 4;

}  // namespace

TrackingErrorStats Summarise(const std::vector<TrackingErrorSample>& samples) {
  TrackingErrorStats stats;
  stats.count = static_cast<std::int64_t>(samples.size());
  if (samples.empty()) return stats;
  std::vector<double> magnitudes;
  magnitudes.reserve(samples.size());
  double sum = 0.0;
  double sum_squares = 0.0;
  double s_min = samples.front().s_mm;
  double s_max = samples.front().s_mm;
  for (const TrackingErrorSample& s : samples) {
    const double m = std::abs(s.error_mm);
    magnitudes.push_back(m);
    sum += m;
    sum_squares += m * m;
    s_min = std::min(s_min, s.s_mm);
    s_max = std::max(s_max, s.s_mm);
  }
  std::sort(magnitudes.begin(), magnitudes.end());
  const auto rank = [&](double p) {
    // Nearest rank: the smallest value with at least p of the samples at or below it.
    const auto n = static_cast<double>(magnitudes.size());
    const auto k = static_cast<std::size_t>(std::max(1.0, std::ceil(p * n)));
    return magnitudes[std::min(k, magnitudes.size()) - 1];
  };
  const auto n = static_cast<double>(samples.size());
  stats.mean_mm = sum / n;
  stats.rms_mm = std::sqrt(sum_squares / n);
  stats.max_mm = magnitudes.back();
  stats.p50_mm = rank(0.50);
  stats.p95_mm = rank(0.95);
  stats.covered_length_mm = s_max - s_min;
  return stats;
}

TrackingErrorMeter::TrackingErrorMeter(std::vector<Eigen::Vector3d> path_mm,
                                       const TrackingErrorSettings& settings)
    : path_(std::move(path_mm)), settings_(settings) {
  if (path_.size() < 2) {
    throw std::invalid_argument(
        fmt::format("the tracking error needs a path of two or more poses, got {}", path_.size()));
  }
  if (!(settings.window_mm > 0.0 && settings.window_mm <= 20.0)) {
    throw std::invalid_argument(
        fmt::format("window_mm must be in (0, 20], got {}", settings.window_mm));
  }
  if (settings.min_points < 4) {
    throw std::invalid_argument(
        fmt::format("min_points must be at least 4, got {}", settings.min_points));
  }
  if (!(settings.max_gap_mm > 0.0)) {
    throw std::invalid_argument(
        fmt::format("max_gap_mm must be positive, got {}", settings.max_gap_mm));
  }
  arc_ = ArcLengths(path_);
}

double TrackingErrorMeter::Project(const Eigen::Vector3d& p, std::size_t* cursor) const {
  // The path is followed in order, so its nearest point is near the last one; searching a
  // stretch around the cursor keeps a closed or self-approaching path from jumping.
  const std::size_t segments = path_.size() - 1;
  std::size_t first = *cursor >= 3 ? *cursor - 3 : 0;
  double best_d2 = std::numeric_limits<double>::infinity();
  double best_s = arc_[first];
  std::size_t best_j = first;
  for (std::size_t j = first; j < segments; ++j) {
    if (arc_[j] > arc_[*cursor] + kProjectionReachMm) break;
    const Eigen::Vector3d a = path_[j];
    const Eigen::Vector3d ab = path_[j + 1] - a;
    const double len2 = ab.squaredNorm();
    const double t = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
    const double d2 = (a + t * ab - p).squaredNorm();
    if (d2 < best_d2) {
      best_d2 = d2;
      best_j = j;
      best_s = arc_[j] + t * (arc_[j + 1] - arc_[j]);
    }
  }
  *cursor = best_j;
  return best_s;
}

void TrackingErrorMeter::AddFeature(const Eigen::Vector3d& point_mm) {
  const double s = Project(point_mm, &feature_cursor_);
  // Kept sorted by arc length (the laser moves forward; a stop or noise may repeat one).
  const auto at = std::upper_bound(feature_s_.begin(), feature_s_.end(), s);
  const auto index = at - feature_s_.begin();
  feature_s_.insert(at, s);
  feature_.insert(feature_.begin() + index, point_mm);
  feature_max_s_ = std::max(feature_max_s_, s);
}

void TrackingErrorMeter::AddTool(std::uint64_t sequence, double time_s,
                                 const Eigen::Vector3d& tip_mm) {
  const double s = Project(tip_mm, &tool_cursor_);
  tool_.push_back({sequence, time_s, s, tip_mm});
  tool_s_mm_ = s;
}

bool TrackingErrorMeter::Score(std::size_t i, TrackingErrorSample* out) const {
  const Tool& tool = tool_[i];
  const double w = settings_.window_mm;
  const auto begin = std::lower_bound(feature_s_.begin(), feature_s_.end(), tool.s_mm - w);
  const auto end = std::upper_bound(feature_s_.begin(), feature_s_.end(), tool.s_mm + w);
  const auto count = end - begin;
  if (count < settings_.min_points) return false;
  // Measured on both sides, without a hole: the fit interpolates, never extrapolates.
  const double edge = std::min(settings_.max_gap_mm, 0.25 * w);
  if (*begin > tool.s_mm - w + edge) return false;
  if (*(end - 1) < tool.s_mm + w - edge) return false;
  for (auto it = begin + 1; it != end; ++it) {
    if (*it - *(it - 1) > settings_.max_gap_mm) return false;
  }
  // point(u) = a + b u + c u^2 with u the arc length from the tip's, in least squares.
  Eigen::MatrixXd A(count, 3);
  Eigen::MatrixXd B(count, 3);
  const std::size_t first = static_cast<std::size_t>(begin - feature_s_.begin());
  for (Eigen::Index k = 0; k < count; ++k) {
    const double u = feature_s_[first + k] - tool.s_mm;
    A.row(k) << 1.0, u, u * u;
    B.row(k) = feature_[first + k].transpose();
  }
  const Eigen::Matrix3d normal = A.transpose() * A;
  const Eigen::LDLT<Eigen::Matrix3d> solver(normal);
  if (solver.info() != Eigen::Success || solver.rcond() < 1e-12) return false;
  const Eigen::Matrix3d C = solver.solve(A.transpose() * B);  // rows a, b, c
  const Eigen::Vector3d a = C.row(0).transpose();
  const Eigen::Vector3d b = C.row(1).transpose();
  const Eigen::Vector3d c = C.row(2).transpose();
  double u = 0.0;
  for (int k = 0; k < kNearestIterations; ++k) {
    const Eigen::Vector3d r = a + u * b + u * u * c - tool.tip;
    const Eigen::Vector3d d1 = b + 2.0 * u * c;
    const double f = r.dot(d1);
    const double df = d1.squaredNorm() + r.dot(2.0 * c);
    if (!(df > 0.0)) break;
    u = std::clamp(u - f / df, -w, w);
  }
  out->s_mm = tool.s_mm;
  out->error_mm = (a + u * b + u * u * c - tool.tip).norm();
  out->sequence = tool.sequence;
  const std::size_t lo = i > 0 ? i - 1 : i;
  const std::size_t hi = i + 1 < tool_.size() ? i + 1 : i;
  const double dt = tool_[hi].time_s - tool_[lo].time_s;
  out->speed_mm_per_s = dt > 0.0 ? (tool_[hi].tip - tool_[lo].tip).norm() / dt : 0.0;
  return true;
}

std::vector<TrackingErrorSample> TrackingErrorMeter::TakeScored(bool final) {
  std::vector<TrackingErrorSample> out;
  const double w = settings_.window_mm;
  while (next_tool_ < tool_.size()) {
    const Tool& tool = tool_[next_tool_];
    // Waits for the feature beyond the window and for the next sample (the speed's neighbour).
    const bool ready = feature_max_s_ >= tool.s_mm + w && next_tool_ + 1 < tool_.size();
    if (!ready && !final) break;
    TrackingErrorSample sample;
    if (Score(next_tool_, &sample)) out.push_back(sample);
    ++next_tool_;
  }
  return out;
}

}  // namespace cellsrv::execution
