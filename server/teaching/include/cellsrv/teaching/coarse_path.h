#pragma once

// The geometry of coarse teaching (docs/teaching.md "Coarse paths"): a located feature point
// taken from the laser plane into the base frame, the next point predicted from the recent
// ones, the laser pose that looks at a predicted point as the edge model's sample did (the laser
// plane perpendicular to the path), and the path pose a feature point becomes. Pure functions.
//
// Frames: `base` the robot base, `laser` the laser frame (its plane is y-z, +z away from the
// sensor, x the direction of travel). A feature frame `feature` has x along the path's tangent
// and z into the surface (minus the feature's normal): the orientation the tool follows.
// Millimetres and radians.

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

namespace cellsrv::teaching {

/// A feature point in the base frame with its normal (out of the surface, unit).
struct FeaturePoint {
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
};

/// The unit normal in the laser frame of a located feature's orientation (a rotation about the
/// laser's x from -z: (0, sin o, -cos o)).
Eigen::Vector3d LaserNormal(double orientation_rad);

/// The point (y, z) of the laser plane and its orientation taken into the base frame through
/// T_base_laser (the latched flange pose times the laser calibration).
FeaturePoint ToBase(const Eigen::Isometry3d& T_base_laser, const Eigen::Vector2d& point_yz_mm,
                    double orientation_rad);

/// Where to look next and along which tangent.
struct Prediction {
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d tangent = Eigen::Vector3d::UnitX();  ///< Unit, perpendicular to the normal.
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
};

/// The tangent at the last of `points`: `initial_tangent` for one point, the chord for two, the
/// circle's through the last three after that. Unit.
Eigen::Vector3d TangentAtLast(const std::vector<FeaturePoint>& points,
                              const Eigen::Vector3d& initial_tangent);

/// `normal` carried along with the path from `from_tangent` to `to_tangent` (turned by the
/// rotation between them), then made perpendicular to `to_tangent`. A normal measured in a laser
/// plane perpendicular to a predicted tangent is corrected to the tangent found afterwards this
/// way: it turns with the path, which a measurement in a lagging plane does not.
Eigen::Vector3d TransportNormal(const Eigen::Vector3d& normal, const Eigen::Vector3d& from_tangent,
                                const Eigen::Vector3d& to_tangent);

/// The next point `spacing_mm` on from the last of `points` (at least one): along
/// `initial_tangent` after the first point; along the chord of the last two after the second;
/// with the turn between the last two chords repeated (a circle through the last three points,
/// in the plane they span) after the third. The normal is the last point's carried along to the
/// predicted tangent (TransportNormal).
Prediction PredictNext(const std::vector<FeaturePoint>& points,
                       const Eigen::Vector3d& initial_tangent, double spacing_mm);

/// The laser pose that sees the feature point `at` with tangent `tangent` and normal `normal`
/// where the edge model's sample had it: at (y, z) = `sample_yz_mm` of the laser plane with the
/// normal (made perpendicular to the tangent) at `sample_orientation_rad`, the laser's x along
/// the tangent (its plane perpendicular to the path).
Eigen::Isometry3d LaserPoseFor(const Eigen::Vector3d& at, const Eigen::Vector3d& tangent,
                               const Eigen::Vector3d& normal, const Eigen::Vector2d& sample_yz_mm,
                               double sample_orientation_rad);

/// The path pose of a feature point: T_base_feature with x along `tangent` (made perpendicular
/// to the normal) and z = -normal.
Eigen::Isometry3d FeatureFrame(const Eigen::Vector3d& at, const Eigen::Vector3d& tangent,
                               const Eigen::Vector3d& normal);

/// The tangents of a taught polyline: central differences inside, one-sided at the ends; unit.
/// Throws std::invalid_argument for fewer than two points or two equal neighbours.
std::vector<Eigen::Vector3d> PolylineTangents(const std::vector<Eigen::Vector3d>& points);

}  // namespace cellsrv::teaching
