#pragma once

// The fine path from the samples of a continuous pass (docs/teaching.md "Fine paths"): every
// profile's located feature point, taken into the base frame through its own latched pose,
// parameterised by where it lies along the coarse path, outliers left out by a robust local
// fit, smoothed by local quadratic regression and resampled at a fixed spacing into 6D poses
// (position on the feature, x along its tangent, z into the surface). Pure functions.
//
// Frames and units: the robot base, millimetres, radians.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Geometry>

namespace cellsrv::teaching {

/// One located feature point of the pass.
struct FineSample {
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  ///< Out of the surface, unit.
  std::uint64_t profile_sequence = 0;
};

struct FinePathSettings {
  double spacing_mm = 0.5;  ///< Of the resampled poses, (0.01, 50].
  /// Half-width of the smoothing kernel (tricube) along the path [mm]: a local quadratic over
  /// +- this much; at 500 profiles/s and 10 mm/s some 200 samples. (spacing, 50].
  double smoothing_mm = 2.0;
  /// Half-width of the kernel the orientation (tangent and normal) is smoothed over at the
  /// path's ends [mm], narrowing to smoothing_mm this far from them: there the window is
  /// one-sided and a tangent (a derivative) from it noisy. [smoothing_mm, 100].
  double orientation_smoothing_mm = 6.0;
  /// A sample further from the robust local fit than this many robust standard deviations (at
  /// least min_sigma_mm) is an outlier.
  double outlier_sigmas = 4.0;
  double min_sigma_mm = 0.01;
  /// A stretch of the path longer than this without an inlier sample fails the path [mm].
  double max_gap_mm = 5.0;
  int min_samples = 20;
};

struct FinePathResult {
  bool ok = false;
  std::string failure_message;  ///< Why not ok, with the figures.
  /// T_base_feature every spacing_mm along the path, from its first sample to its last.
  std::vector<Eigen::Isometry3d> poses;
  std::vector<double> arc_mm;  ///< Of each pose, along the coarse path.
  int samples = 0;
  int inliers = 0;
  int outliers = 0;
  /// The profile sequences of the samples left out as outliers, ascending.
  std::vector<std::uint64_t> outlier_sequences;
  /// The inliers' distances from the smoothed curve [mm].
  double rms_residual_mm = 0.0;
  double max_residual_mm = 0.0;
  double robust_sigma_mm = 0.0;  ///< Of the samples about the local fits.
  double length_mm = 0.0;        ///< Along the resampled poses.
  double largest_gap_mm = 0.0;   ///< Between consecutive inliers along the path.
};

/// Where `point` lies along `polyline` [mm of arc length]: the nearest point's parameter.
/// `polyline` needs two points or more.
double ArcParameter(const std::vector<Eigen::Vector3d>& polyline, const Eigen::Vector3d& point);

/// The fine path from the pass's `samples` (in any order) along the coarse path's positions
/// `coarse` (two or more, in the path's order). Never throws: a failure (too few samples, a gap,
/// bad settings or values) is in the result.
FinePathResult BuildFinePath(const std::vector<FineSample>& samples,
                             const std::vector<Eigen::Vector3d>& coarse,
                             const FinePathSettings& settings = {});

}  // namespace cellsrv::teaching
