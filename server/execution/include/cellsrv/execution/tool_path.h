#pragma once

// The tool's targets for executing a path (docs/execution.md "Tool targets"). Pure functions,
// no devices, storage or gRPC.
//
// Frames: `base` the robot base; a path pose is T_base_feature (x along the path's tangent, z
// into the surface, cellsrv/teaching/coarse_path.h); `wrist` the flange, `laser` and `tool` as
// mounted on it. Units mm and rad.
//
// Why the orientation: a taught point carries the arm's absolute error at the configuration
// that saw it with the laser. The tool reaches it with the least error when the flange is in
// (nearly) the same configuration, so the tool keeps the flange orientation the laser had while
// teaching, and with the look-ahead mounting the flange is then within the look-ahead distance
// of where it was.

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

namespace cellsrv::execution {

/// The tool's rotation in the feature frame (R_feature_tool) that keeps the flange as it was
/// when the laser saw the point: the laser plane perpendicular to the path, the laser's x along
/// the direction of travel, the feature where the edge model's sample had it in the plane and at
/// the sample's orientation (teaching::LaserPoseFor).
Eigen::Matrix3d ToolRotationForTaughtView(double sample_orientation_rad,
                                          const Eigen::Isometry3d& T_wrist_laser,
                                          const Eigen::Isometry3d& T_wrist_tool);

/// The tool targets T_base_tool: the tip on each pose's position, rotated R_feature *
/// R_feature_tool.
std::vector<Eigen::Isometry3d> ToolTargets(const std::vector<Eigen::Isometry3d>& T_base_feature,
                                           const Eigen::Matrix3d& R_feature_tool);

/// The pose `distance_mm` back along the pose's own tool axis (-z): where the tool approaches
/// from and retracts to.
Eigen::Isometry3d BackedOff(const Eigen::Isometry3d& T_base_tool, double distance_mm);

/// Cumulative arc length along the positions, starting at 0 [mm].
std::vector<double> ArcLengths(const std::vector<Eigen::Vector3d>& positions_mm);

/// The median distance between consecutive positions [mm]; 0 for fewer than two.
double MedianSpacing(const std::vector<Eigen::Vector3d>& positions_mm);

/// Where consecutive poses of a path are unusable: a spacing above `max_spacing_mm` or a
/// repeated position. The message names the first pair, nullopt when none.
std::optional<std::string> CheckPathSpacing(const std::vector<Eigen::Vector3d>& positions_mm,
                                            double max_spacing_mm);

/// Where the path's polyline crosses the laser plane (the laser frame's x = 0) of
/// `T_base_laser`: the first crossing from segment `*cursor` on within `reach_mm` of arc (the
/// laser looks ahead, so its crossing moves forward), and the cursor moved to its segment.
/// nullopt when the plane does not cross that stretch (the laser past the path's end).
std::optional<Eigen::Vector3d> PlaneCrossing(const std::vector<Eigen::Vector3d>& path_mm,
                                             const std::vector<double>& arc_mm,
                                             const Eigen::Isometry3d& T_base_laser,
                                             std::size_t* cursor, double reach_mm = 100.0);

}  // namespace cellsrv::execution
