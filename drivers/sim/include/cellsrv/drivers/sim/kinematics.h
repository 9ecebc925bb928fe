#pragma once

// Arm kinematics of the simulated robot: a Denavit-Hartenberg chain (used for the nominal model
// the controller knows and for the perturbed "true" model the physical arm follows), and the
// closed-form inverse kinematics of the nominal geometry.
//
// Model: Staubli TX60, a 6-axis arm with a spherical wrist, 670 mm reach (J2 axis to flange:
// 290 + 310 + 70). Source: Staubli TX60 data sheet / instruction manual (arm dimensions, joint
// amplitudes, nominal joint speeds); DH convention, zero position (arm vertical, "candle") and
// joint directions are ours. Link lengths: base to J2 375 mm, J2-J3 290 mm, J3-J5 310 mm,
// lateral offset between the J2 and J4 axes 20 mm, J5 to flange 70 mm. Amplitudes: J1 +-180 deg,
// J2 +-127.5, J3 +-142.5, J4 +-270, J5 -121/+133.5, J6 +-270. Nominal speeds: 435, 385, 500,
// 995, 1065, 1445 deg/s. The data sheet gives no accelerations; ours reach full speed in 0.25 s.
//
// Units: mm, rad. Frames: `base` on the mounting face with z up along J1, `wrist` the flange
// (z out of the flange). Threading: all classes here are immutable after construction and safe
// to share between threads.

#include <array>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/robot_types.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {

/// One link in the standard DH convention: A_i = Rz(q_i + theta_offset) Tz(d) Tx(a) Rx(alpha).
struct DhJoint {
  double a_mm = 0.0;
  double alpha_rad = 0.0;
  double d_mm = 0.0;
  double theta_offset_rad = 0.0;
};
using DhTable = std::array<DhJoint, kNumJoints>;

/// Frames of the chain: frames[0] = base (identity), frames[i] = T_base_i after joint i;
/// frames[6] = T_base_wrist.
using DhFrames = std::array<Eigen::Isometry3d, kNumJoints + 1>;

/// T_base_wrist of the chain at joints `q`.
Eigen::Isometry3d DhForwardKinematics(const DhTable& dh, const JointVector& q);
DhFrames DhChainFrames(const DhTable& dh, const JointVector& q);

/// Published data of an arm.
struct ArmSpec {
  std::string model;
  DhTable dh;
  JointLimits limits;
};

/// The Staubli TX60 (see the file comment).
ArmSpec StaubliTx60();

/// Configuration bits of an inverse kinematics solution: shoulder (wrist centre behind the J1
/// axis), elbow (elbow down), wrist (J5 negative). 8 configurations, 0..7.
inline constexpr int kShoulderBackBit = 1;
inline constexpr int kElbowDownBit = 2;
inline constexpr int kWristFlippedBit = 4;
inline constexpr int kNumConfigurations = 8;

struct IkSolution {
  JointVector joints = JointVector::Zero();
  int configuration = 0;
};

/// Closed-form kinematics of a spherical-wrist arm with the TX60's DH structure (a1 = a3 = 0,
/// J2 parallel to J3, lateral offset d2 + d3, spherical wrist). The constructor throws
/// DriverError(kConfiguration) for a table of another structure.
class ArmKinematics {
 public:
  explicit ArmKinematics(ArmSpec spec);

  const ArmSpec& spec() const { return spec_; }
  const JointLimits& limits() const { return spec_.limits; }

  Eigen::Isometry3d ForwardKinematics(const JointVector& q) const {
    return DhForwardKinematics(spec_.dh, q);
  }

  /// Geometric Jacobian of the point `p_wrist` (fixed in the flange frame) in base axes:
  /// rows 0-2 linear velocity [mm/s per rad/s], rows 3-5 angular velocity.
  Eigen::Matrix<double, 6, kNumJoints> Jacobian(const JointVector& q,
                                                const Eigen::Vector3d& p_wrist) const;

  /// Configuration bits of joints `q` (see kShoulderBackBit...).
  int ConfigurationOf(const JointVector& q) const;

  /// All solutions of T_base_wrist regardless of joint limits, one per configuration, with q1..q3
  /// and q5 in (-pi, pi] and q4, q6 in (-pi, pi]. At a wrist singularity (q5 = 0) q4 is set to
  /// `q4_hint` and q6 absorbs the rest; at a shoulder singularity q1 is set to `q1_hint`.
  /// Returns the number of solutions (0 if out of reach, 4 or 8 otherwise), written to `out`.
  int SolveAll(const Eigen::Isometry3d& T_base_wrist, std::array<IkSolution, 8>& out,
               double q1_hint = 0.0, double q4_hint = 0.0) const;

  /// The solution within the joint limits nearest (Euclidean, in joint space) to `reference`,
  /// choosing for q4 and q6 the turn (+-2 pi) nearest to `reference`. Otherwise kOutOfReach or
  /// kJointLimit with the offending joint and values of the nearest solution.
  ReachabilityResult SolveNearest(const Eigen::Isometry3d& T_base_wrist,
                                  const JointVector& reference) const;

  /// Every solution within the joint limits (turn of q4, q6 nearest to `reference`).
  std::vector<JointVector> SolveWithinLimits(const Eigen::Isometry3d& T_base_wrist,
                                             const JointVector& reference) const;

  /// kJointLimit (with joint and values) unless `q` is within the limits.
  ReachabilityResult CheckJoints(const JointVector& q) const;

 private:
  // Moves the +-2 pi turn of q4 and q6 nearest to `reference` while staying within the limits
  // where possible.
  void ChooseTurns(JointVector& q, const JointVector& reference) const;

  ArmSpec spec_;
  double lateral_offset_mm_;  // d2 + d3
};

}  // namespace cellsrv::sim
