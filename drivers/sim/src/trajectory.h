#pragma once

// Trajectory generation of the simulated controller (internal to cellsrv_drivers_sim).
//
// A motion is a geometric path q(s), s in [0, length()], followed with an online trapezoidal
// time scaling of s: accelerate at `accel` to `speed`, brake on the curve v = sqrt(2 a (L - s))
// to land exactly on the end, or, after RequestStop(), decelerate at `stop_decel` to rest on the
// path (category 2 stop). Units of s: 1 (normalised) for joint moves, mm along the TCP path for
// Cartesian moves (rad for a pure reorientation).

#include <memory>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/robot_types.h"
#include "cellsrv/drivers/sim/kinematics.h"

namespace cellsrv::sim::internal {

class GeometricPath {
 public:
  virtual ~GeometricPath() = default;
  virtual double length() const = 0;
  /// Joint setpoint at `s`, in the configuration continuing from `previous`. Unreachable or
  /// limit-violating points return the reason.
  virtual ReachabilityResult JointsAt(double s, const JointVector& previous) const = 0;
};

/// q(s) = q0 + s (q1 - q0), s in [0, 1].
class JointLinePath final : public GeometricPath {
 public:
  JointLinePath(const JointVector& q0, const JointVector& q1) : q0_(q0), q1_(q1) {}
  double length() const override { return 1.0; }
  ReachabilityResult JointsAt(double s, const JointVector& previous) const override;

 private:
  JointVector q0_, q1_;
};

/// A TCP path of straight lines and corner blends (quadratic Bezier curves with the via point as
/// control point, re-parameterised by arc length), orientation slerped along each piece.
class CartesianPath final : public GeometricPath {
 public:
  /// A straight line from `T_base_tool_start` to `T_base_tool_end`.
  static std::unique_ptr<CartesianPath> Line(const ArmKinematics& kinematics,
                                             const Eigen::Isometry3d& T_wrist_tool,
                                             const Eigen::Isometry3d& T_base_tool_start,
                                             const Eigen::Isometry3d& T_base_tool_end);
  /// Through `vias` (vias[0] the start) with corners blended by `blend_radius_mm`, reduced to
  /// half of a shorter neighbouring segment. Consecutive positions must differ by > 1e-3 mm
  /// (else DriverError kInvalidArgument naming them).
  static std::unique_ptr<CartesianPath> Blended(const ArmKinematics& kinematics,
                                                const Eigen::Isometry3d& T_wrist_tool,
                                                const std::vector<Eigen::Isometry3d>& vias,
                                                double blend_radius_mm);

  double length() const override { return length_; }
  ReachabilityResult JointsAt(double s, const JointVector& previous) const override;
  Eigen::Isometry3d ToolPoseAt(double s) const;

  /// Largest orientation change per unit of s [rad per s-unit] over the pieces, to derive the
  /// speed limit in s from an angular speed limit.
  double max_rotation_per_length() const { return max_rotation_per_length_; }
  /// Whether s measures rotation (rad) instead of distance (a pure reorientation).
  bool rotation_only() const { return rotation_only_; }

 private:
  struct Piece {
    double s_start = 0.0;
    double length = 0.0;
    // Line: p0 -> p2 (p1 unused). Blend: Bezier p0, p1 (control), p2.
    bool blend = false;
    Eigen::Vector3d p0 = Eigen::Vector3d::Zero();
    Eigen::Vector3d p1 = Eigen::Vector3d::Zero();
    Eigen::Vector3d p2 = Eigen::Vector3d::Zero();
    Eigen::Quaterniond q_start = Eigen::Quaterniond::Identity();
    Eigen::Quaterniond q_end = Eigen::Quaterniond::Identity();
    // Blend arc-length table: u_table[i] at s = length * i / (n-1).
    std::vector<double> u_of_s;
  };

  CartesianPath(const ArmKinematics& kinematics, const Eigen::Isometry3d& T_wrist_tool)
      : kinematics_(kinematics), T_tool_wrist_(T_wrist_tool.inverse()) {}
  void AddLine(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1, const Eigen::Quaterniond& q0,
               const Eigen::Quaterniond& q1);
  void AddBlend(const Eigen::Vector3d& p0, const Eigen::Vector3d& control,
                const Eigen::Vector3d& p2, const Eigen::Quaterniond& q0,
                const Eigen::Quaterniond& q2);

  const ArmKinematics& kinematics_;
  Eigen::Isometry3d T_tool_wrist_;
  std::vector<Piece> pieces_;
  double length_ = 0.0;
  double max_rotation_per_length_ = 0.0;
  bool rotation_only_ = false;
};

/// Limits of the time scaling, in s-units per second (squared).
struct ScalingLimits {
  double speed = 0.0;
  double accel = 0.0;
  double stop_decel = 0.0;
};

/// Follows a GeometricPath with the online trapezoidal time scaling.
class PathFollower {
 public:
  PathFollower(std::unique_ptr<GeometricPath> path, ScalingLimits limits)
      : path_(std::move(path)), limits_(limits) {}

  /// Advances one cycle of `dt` seconds and returns the new joint setpoint (continuing from
  /// `previous`), or the reason the path cannot be followed there.
  ReachabilityResult Advance(double dt, const JointVector& previous);
  void RequestStop() { stopping_ = true; }
  bool stopping() const { return stopping_; }
  /// At the end of the path, or at rest after RequestStop().
  bool finished() const { return finished_; }
  double s() const { return s_; }
  double speed() const { return v_; }
  const GeometricPath& path() const { return *path_; }

  /// Checks the whole path before motion: samples it at the spacing of one cycle at full speed
  /// and requires every sample reachable within limits, continuous in configuration and within
  /// the joint speed limits (kSingular with the joint otherwise). `start` is the current joints.
  static ReachabilityResult Validate(const GeometricPath& path, const ScalingLimits& limits,
                                     const JointVector& start, const JointLimits& joint_limits,
                                     double dt);

 private:
  std::unique_ptr<GeometricPath> path_;
  ScalingLimits limits_;
  double s_ = 0.0;
  double v_ = 0.0;
  bool stopping_ = false;
  bool finished_ = false;
};

}  // namespace cellsrv::sim::internal
