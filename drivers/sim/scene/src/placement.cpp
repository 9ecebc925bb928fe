#include "cellsrv/drivers/sim/scene/placement.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include "cellsrv/drivers/sim/rng.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

Eigen::Vector3d RandomUnitVector(Rng& rng) {
  // Uniform on the sphere: z uniform in [-1, 1], azimuth uniform.
  const double z = rng.Uniform(-1.0, 1.0);
  const double phi = rng.Uniform(0.0, 2.0 * kPi);
  const double r = std::sqrt(std::max(0.0, 1.0 - z * z));
  return {r * std::cos(phi), r * std::sin(phi), z};
}

}  // namespace

Eigen::Isometry3d RandomPartPose(const RandomPlacementSettings& s, std::uint64_t seed) {
  if (!(s.half_extent_mm.array() >= 0.0).all() || !(s.max_tilt_rad >= 0.0) ||
      !(s.max_tilt_rad < DegToRad(5.0))) {
    throw std::invalid_argument(
        "RandomPartPose: half_extent_mm must be >= 0 and max_tilt_rad in "
        "[0, 5 deg), got " +
        std::to_string(s.max_tilt_rad));
  }
  Rng rng(Rng::DeriveSeed(seed, "part-placement"));
  const double x = s.center_xy_mm.x() + rng.Uniform(-1.0, 1.0) * s.half_extent_mm.x();
  const double y = s.center_xy_mm.y() + rng.Uniform(-1.0, 1.0) * s.half_extent_mm.y();
  const double yaw = rng.Uniform(-kPi, kPi);
  const double tilt_x = rng.Uniform(-1.0, 1.0) * s.max_tilt_rad;
  const double tilt_y = rng.Uniform(-1.0, 1.0) * s.max_tilt_rad;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() = Eigen::Vector3d(x, y, s.table_height_mm);
  T.linear() = (Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(tilt_y, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(tilt_x, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  return T;
}

Eigen::Isometry3d TrueMounting(const Eigen::Isometry3d& T_wrist_nominal, const MountingError& error,
                               std::uint64_t seed) {
  if (!std::isfinite(error.rotation_error_rad) || !std::isfinite(error.translation_error_mm)) {
    throw std::invalid_argument("TrueMounting: errors must be finite");
  }
  Rng rng(Rng::DeriveSeed(seed, "mounting-error"));
  const Eigen::Vector3d axis = RandomUnitVector(rng);
  const Eigen::Vector3d direction = RandomUnitVector(rng);
  Eigen::Isometry3d T_error = Eigen::Isometry3d::Identity();
  T_error.linear() = Eigen::AngleAxisd(error.rotation_error_rad, axis).toRotationMatrix();
  T_error.translation() = error.translation_error_mm * direction;
  return T_wrist_nominal * T_error;
}

Eigen::Isometry3d TrueToolMounting(const Eigen::Isometry3d& T_wrist_tool_nominal,
                                   const MountingError& error, std::uint64_t seed) {
  if (!std::isfinite(error.rotation_error_rad) || !std::isfinite(error.translation_error_mm)) {
    throw std::invalid_argument("TrueToolMounting: errors must be finite");
  }
  Rng rng(Rng::DeriveSeed(seed, "tool-bend"));
  // A bend turns the tool about an axis across it: uniform in azimuth round the tool's z.
  const double azimuth = rng.Uniform(0.0, 2.0 * kPi);
  const Eigen::Vector3d axis(std::cos(azimuth), std::sin(azimuth), 0.0);
  const Eigen::Vector3d direction = RandomUnitVector(rng);
  // The root, in the tool frame: the foot of the flange origin on the tool's axis.
  const Eigen::Vector3d flange_origin = T_wrist_tool_nominal.inverse().translation();
  const Eigen::Vector3d root(0.0, 0.0, flange_origin.z());
  const Eigen::Matrix3d R = Eigen::AngleAxisd(error.rotation_error_rad, axis).toRotationMatrix();
  Eigen::Isometry3d T_error = Eigen::Isometry3d::Identity();
  T_error.linear() = R;
  T_error.translation() = error.translation_error_mm * direction + (root - R * root);
  return T_wrist_tool_nominal * T_error;
}

}  // namespace cellsrv::sim
