#pragma once

// Seeded placements: where the "conveyor" puts a part, and how a sensor or tool is really
// mounted compared to its nominal drawing. Units: mm, rad. `T_a_b` is the pose of b in a.
//
// Threading: pure functions.

#include <cstdint>

#include <Eigen/Geometry>

namespace cellsrv::sim {

struct RandomPlacementSettings {
  Eigen::Vector2d center_xy_mm = Eigen::Vector2d(450.0, 0.0);    ///< Middle of the drop zone.
  Eigen::Vector2d half_extent_mm = Eigen::Vector2d(40.0, 40.0);  ///< Uniform in +- this.
  double table_height_mm = 0.0;  ///< The part frame's origin height (its bottom face).
  /// Tilts about the world X and Y axes are uniform in (-max, max); must be < 5 deg.
  double max_tilt_rad = 0.08552113334772216;  // 4.9 deg
};

/// T_world_part = Trans(x, y, h) * Rz(yaw) * Ry(tilt_y) * Rx(tilt_x), yaw uniform in [-pi, pi).
/// Throws std::invalid_argument for a negative extent or a tilt limit outside [0, 5 deg).
Eigen::Isometry3d RandomPartPose(const RandomPlacementSettings& settings, std::uint64_t seed);

/// How far a true mounting differs from the nominal one. The error is a rotation by exactly
/// `rotation_error_rad` about a random axis and a translation by exactly `translation_error_mm`
/// in a random direction (seeded), so that every seed gives a misalignment of the configured
/// size; both expressed in the mounted frame: T_true = T_nominal * T_error.
struct MountingError {
  double rotation_error_rad = 0.017453292519943295;  ///< 1 deg
  double translation_error_mm = 3.0;
};

/// The true T_wrist_sensor (or T_wrist_tool) from the nominal one. Zero errors give the nominal
/// transform exactly.
Eigen::Isometry3d TrueMounting(const Eigen::Isometry3d& T_wrist_nominal, const MountingError& error,
                               std::uint64_t seed);

}  // namespace cellsrv::sim
