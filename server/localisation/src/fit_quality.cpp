// The fit of each key area's scan on the reference; see fit_quality.h.

#include "cellsrv/localisation/fit_quality.h"

#include <algorithm>
#include <cmath>

namespace cellsrv::localisation {

std::vector<AreaFit> EvaluateFit(const std::vector<ScanCloud>& moving,
                                 const IndexedReference& reference,
                                 const Eigen::Isometry3d& T_reference_moving,
                                 const FitSettings& settings) {
  std::vector<AreaFit> out;
  const int stride = std::max(1, settings.stride);
  const OrientedCloud& cloud = reference.cloud();
  for (const ScanCloud& scan : moving) {
    AreaFit fit;
    fit.key_area = scan.key_area;
    double sum2 = 0.0;
    int k = 0;
    for (const Eigen::Vector3d& p : scan.points) {
      if (std::isnan(p.x()) || (k++ % stride) != 0) continue;
      ++fit.points;
      const Eigen::Vector3d q = T_reference_moving * p;
      double d2 = 0.0;
      const int i = reference.index().Nearest(q, settings.reach_mm, &d2);
      if (i < 0) continue;
      const auto u = static_cast<std::size_t>(i);
      const double d = std::abs((q - cloud.points[u]).dot(cloud.normals[u]));
      if (d > settings.inlier_distance_mm) continue;
      ++fit.inliers;
      sum2 += d * d;
    }
    if (fit.points > 0) {
      fit.inlier_fraction = static_cast<double>(fit.inliers) / static_cast<double>(fit.points);
    }
    if (fit.inliers > 0) fit.rms_mm = std::sqrt(sum2 / static_cast<double>(fit.inliers));
    out.push_back(std::move(fit));
  }
  return out;
}

}  // namespace cellsrv::localisation
