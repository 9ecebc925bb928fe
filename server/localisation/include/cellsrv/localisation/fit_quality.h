#pragma once

// How well a registered scan of each key area fits the reference (docs/localisation.md "The
// quality gate"): the figures a localisation is judged by, area by area, so that one key area
// that does not match (missing on the part, another part) shows even when the others fit.

#include <cstddef>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/localisation/icp.h"
#include "cellsrv/localisation/scan_cloud.h"

namespace cellsrv::localisation {

struct FitSettings {
  /// A point is an inlier when the nearest reference point is within reach_mm and its
  /// point-to-plane distance within inlier_distance_mm.
  double reach_mm = 1.0;
  double inlier_distance_mm = 0.15;
  int stride = 4;  ///< Every stride-th valid point is evaluated.
};

struct AreaFit {
  std::string key_area;
  std::size_t points = 0;   ///< Valid points of the moving scan evaluated.
  std::size_t inliers = 0;  ///< Of those.
  double inlier_fraction = 0.0;
  double rms_mm = 0.0;  ///< Point-to-plane, of the inliers.
};

/// The fit of each moving scan (base frame) on `reference` (part frame) at T_reference_moving.
std::vector<AreaFit> EvaluateFit(const std::vector<ScanCloud>& moving,
                                 const IndexedReference& reference,
                                 const Eigen::Isometry3d& T_reference_moving,
                                 const FitSettings& settings = {});

}  // namespace cellsrv::localisation
