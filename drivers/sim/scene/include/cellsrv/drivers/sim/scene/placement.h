#pragma once

// Seeded placements: where the "conveyor" puts a part, and how a sensor or tool is really
// mounted compared to its nominal drawing. Units: mm, rad. `T_a_b` is the pose of b in a.
//
// Threading: pure functions.

#include <cstdint>

#include <Eigen/Geometry>

#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {

struct RandomPlacementSettings {
  Eigen::Vector2d center_xy_mm = Eigen::Vector2d(450.0, 0.0);    ///< Middle of the drop zone.
  Eigen::Vector2d half_extent_mm = Eigen::Vector2d(40.0, 40.0);  ///< Uniform in +- this.
  double table_height_mm = 0.0;  ///< The part frame's origin height (its bottom face).
  /// Tilts about the world X and Y axes are uniform in (-max, max); must be < 5 deg.
  double max_tilt_rad = DegToRad(4.9);
};

/// T_world_part = Trans(x, y, h) * Rz(yaw) * Ry(tilt_y) * Rx(tilt_x), yaw uniform in [-pi, pi).
/// Throws std::invalid_argument for a negative extent or a tilt limit outside [0, 5 deg).
Eigen::Isometry3d RandomPartPose(const RandomPlacementSettings& settings, std::uint64_t seed);

/// How far a true mounting differs from the nominal one: a rotation by exactly
/// `rotation_error_rad` and a translation by exactly `translation_error_mm`, in seeded
/// directions, so that every seed gives a misalignment of the configured size; both expressed
/// in the mounted frame (T_true = T_nominal * T_error). Where the rotation pivots differs
/// between a rigid sensor (TrueMounting) and a bent tool (TrueToolMounting).
struct MountingError {
  double rotation_error_rad = DegToRad(1.0);
  double translation_error_mm = 3.0;
};

/// The true T_wrist_sensor from the nominal one: a rigid sensor misaligned on its bracket, the
/// rotation about the mounted frame's origin. Zero errors give the nominal transform exactly.
Eigen::Isometry3d TrueMounting(const Eigen::Isometry3d& T_wrist_nominal, const MountingError& error,
                               std::uint64_t seed);

/// The true T_wrist_tool of a needle-like tool (its axis the tool frame's z, the TCP at its
/// origin) from its drawing, bent at its root as a real tool bends: the tool turns by exactly
/// `error.rotation_error_rad` about a seeded axis perpendicular to its own axis through the
/// root (the point of the tool axis nearest the flange origin, where the tool is mounted), and
/// is then offset by exactly `error.translation_error_mm` in a seeded direction, in the tool
/// frame: T_true = T_nominal * Trans(offset) * Trans(root) * Rot * Trans(-root). The bend moves
/// the tip too, by 2 L sin(angle / 2) across the axis for a tool L long (1.309 mm for 150 mm
/// at 0.5 deg), on top of the offset. Zero errors give the nominal transform exactly.
Eigen::Isometry3d TrueToolMounting(const Eigen::Isometry3d& T_wrist_tool_nominal,
                                   const MountingError& error, std::uint64_t seed);

}  // namespace cellsrv::sim
