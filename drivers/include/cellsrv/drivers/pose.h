#pragma once

// The pose vocabulary shared by drivers, storage and the server.
//
// Millimetres and radians. `T_a_b` is the pose of frame b in frame a: p_a = T_a_b * p_b.

#include <Eigen/Geometry>

namespace cellsrv {

/// A rigid transform stored as it goes on the wire and into the database: a position in mm and
/// a unit quaternion. Kept in this form (not as a 4x4 matrix) so that storing and reloading a
/// pose is exact.
struct Pose {
  Eigen::Vector3d position_mm = Eigen::Vector3d::Zero();
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();

  static Pose FromIsometry(const Eigen::Isometry3d& T) {
    return Pose{T.translation(), Eigen::Quaterniond(T.rotation())};
  }
  Eigen::Isometry3d ToIsometry() const {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = orientation.normalized().toRotationMatrix();
    T.translation() = position_mm;
    return T;
  }
  friend bool operator==(const Pose& a, const Pose& b) {
    return a.position_mm == b.position_mm && a.orientation.coeffs() == b.orientation.coeffs();
  }
};

}  // namespace cellsrv
