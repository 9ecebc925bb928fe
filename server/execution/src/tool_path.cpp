#include "cellsrv/execution/tool_path.h"

#include <algorithm>

#include <fmt/format.h>

#include "cellsrv/teaching/coarse_path.h"

namespace cellsrv::execution {

Eigen::Matrix3d ToolRotationForTaughtView(double sample_orientation_rad,
                                          const Eigen::Isometry3d& T_wrist_laser,
                                          const Eigen::Isometry3d& T_wrist_tool) {
  // The laser's rotation for a feature frame at the identity (x the tangent, z into the surface,
  // so the normal is -z); the sample's position in the plane moves only the laser's origin.
  const Eigen::Matrix3d R_feature_laser =
      teaching::LaserPoseFor(Eigen::Vector3d::Zero(), Eigen::Vector3d::UnitX(),
                             -Eigen::Vector3d::UnitZ(), Eigen::Vector2d::Zero(),
                             sample_orientation_rad)
          .linear();
  return R_feature_laser * T_wrist_laser.linear().transpose() * T_wrist_tool.linear();
}

std::vector<Eigen::Isometry3d> ToolTargets(const std::vector<Eigen::Isometry3d>& T_base_feature,
                                           const Eigen::Matrix3d& R_feature_tool) {
  std::vector<Eigen::Isometry3d> out;
  out.reserve(T_base_feature.size());
  for (const Eigen::Isometry3d& T : T_base_feature) {
    Eigen::Isometry3d target = Eigen::Isometry3d::Identity();
    target.linear() =
        Eigen::Quaterniond(T.linear() * R_feature_tool).normalized().toRotationMatrix();
    target.translation() = T.translation();
    out.push_back(target);
  }
  return out;
}

Eigen::Isometry3d BackedOff(const Eigen::Isometry3d& T_base_tool, double distance_mm) {
  Eigen::Isometry3d out = T_base_tool;
  out.translation() -= distance_mm * T_base_tool.linear().col(2);
  return out;
}

std::vector<double> ArcLengths(const std::vector<Eigen::Vector3d>& positions_mm) {
  std::vector<double> arc;
  arc.reserve(positions_mm.size());
  for (std::size_t i = 0; i < positions_mm.size(); ++i) {
    arc.push_back(i == 0 ? 0.0 : arc.back() + (positions_mm[i] - positions_mm[i - 1]).norm());
  }
  return arc;
}

double MedianSpacing(const std::vector<Eigen::Vector3d>& positions_mm) {
  if (positions_mm.size() < 2) return 0.0;
  std::vector<double> d;
  d.reserve(positions_mm.size() - 1);
  for (std::size_t i = 1; i < positions_mm.size(); ++i) {
    d.push_back((positions_mm[i] - positions_mm[i - 1]).norm());
  }
  std::nth_element(d.begin(), d.begin() + d.size() / 2, d.end());
  return d[d.size() / 2];
}

std::optional<std::string> CheckPathSpacing(const std::vector<Eigen::Vector3d>& positions_mm,
                                            double max_spacing_mm) {
  for (std::size_t i = 1; i < positions_mm.size(); ++i) {
    const double d = (positions_mm[i] - positions_mm[i - 1]).norm();
    if (d > max_spacing_mm) {
      return fmt::format("poses {} and {} are {:.3f} mm apart (at most {} mm)", i - 1, i, d,
                         max_spacing_mm);
    }
    if (d < 1e-6) {
      return fmt::format("poses {} and {} are at the same position", i - 1, i);
    }
  }
  return std::nullopt;
}

std::optional<Eigen::Vector3d> PlaneCrossing(const std::vector<Eigen::Vector3d>& path_mm,
                                             const std::vector<double>& arc_mm,
                                             const Eigen::Isometry3d& T_base_laser,
                                             std::size_t* cursor, double reach_mm) {
  const Eigen::Vector3d x = T_base_laser.linear().col(0);
  const Eigen::Vector3d o = T_base_laser.translation();
  // A segment that starts at or behind the plane and ends ahead of it crosses it.
  const std::size_t start = *cursor;
  for (std::size_t j = start; j + 1 < path_mm.size(); ++j) {
    if (arc_mm[j] > arc_mm[start] + reach_mm) break;
    const double a = (path_mm[j] - o).dot(x);
    const double b = (path_mm[j + 1] - o).dot(x);
    if (a <= 0.0 && b > 0.0) {
      *cursor = j;
      const double t = a / (a - b);
      return path_mm[j] + t * (path_mm[j + 1] - path_mm[j]);
    }
  }
  return std::nullopt;
}

}  // namespace cellsrv::execution
