#include "cellsrv/drivers/sim/kinematics.h"

#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

double WrapToPi(double angle) {
  angle = std::remainder(angle, 2.0 * kPi);  // [-pi, pi]
  return angle <= -kPi ? angle + 2.0 * kPi : angle;
}

Eigen::Isometry3d DhLink(const DhJoint& j, double q) {
  const double theta = q + j.theta_offset_rad;
  const double ct = std::cos(theta), st = std::sin(theta);
  const double ca = std::cos(j.alpha_rad), sa = std::sin(j.alpha_rad);
  Eigen::Isometry3d A;
  A.matrix() << ct, -st * ca, st * sa, j.a_mm * ct,  //
      st, ct * ca, -ct * sa, j.a_mm * st,            //
      0.0, sa, ca, j.d_mm,                           //
      0.0, 0.0, 0.0, 1.0;
  return A;
}

}  // namespace

Eigen::Isometry3d DhForwardKinematics(const DhTable& dh, const JointVector& q) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  for (int i = 0; i < kNumJoints; ++i) T = T * DhLink(dh[i], q[i]);
  return T;
}

DhFrames DhChainFrames(const DhTable& dh, const JointVector& q) {
  DhFrames frames;
  frames[0] = Eigen::Isometry3d::Identity();
  for (int i = 0; i < kNumJoints; ++i) frames[i + 1] = frames[i] * DhLink(dh[i], q[i]);
  return frames;
}

ArmSpec StaubliTx60() {
  ArmSpec spec;
  spec.model = "Staubli TX60";
  const double h = kPi / 2.0;
  // a, alpha, d, theta offset. Offsets put the zero position arm-vertical, as on the TX60.
  spec.dh = {{
      {0.0, -h, 375.0, 0.0},
      {290.0, 0.0, 0.0, -h},
      {0.0, h, 20.0, h},
      {0.0, -h, 310.0, 0.0},
      {0.0, h, 0.0, 0.0},
      {0.0, 0.0, 70.0, 0.0},
  }};
  JointLimits& l = spec.limits;
  l.lower_rad << DegToRad(-180.0), DegToRad(-127.5), DegToRad(-142.5), DegToRad(-270.0),
      DegToRad(-121.0), DegToRad(-270.0);
  l.upper_rad << DegToRad(180.0), DegToRad(127.5), DegToRad(142.5), DegToRad(270.0),
      DegToRad(133.5), DegToRad(270.0);
  l.max_speed_rad_per_s << DegToRad(435.0), DegToRad(385.0), DegToRad(500.0), DegToRad(995.0),
      DegToRad(1065.0), DegToRad(1445.0);
  l.max_accel_rad_per_s2 = l.max_speed_rad_per_s / 0.25;
  return spec;
}

ArmKinematics::ArmKinematics(ArmSpec spec) : spec_(std::move(spec)) {
  const DhTable& dh = spec_.dh;
  const double h = kPi / 2.0;
  const auto near = [](double a, double b) { return std::abs(a - b) < 1e-12; };
  const bool supported = near(dh[0].a_mm, 0.0) && near(dh[0].alpha_rad, -h) && dh[1].a_mm > 0.0 &&
                         near(dh[1].alpha_rad, 0.0) && near(dh[2].a_mm, 0.0) &&
                         near(dh[2].alpha_rad, h) && dh[3].d_mm > 0.0 && near(dh[3].a_mm, 0.0) &&
                         near(dh[3].alpha_rad, -h) && near(dh[4].a_mm, 0.0) &&
                         near(dh[4].d_mm, 0.0) && near(dh[4].alpha_rad, h) &&
                         near(dh[5].a_mm, 0.0) && near(dh[5].alpha_rad, 0.0);
  if (!supported) {
    throw DriverError(DriverErrorReason::kConfiguration,
                      "ArmKinematics: DH table of '" + spec_.model +
                          "' is not of the supported spherical-wrist structure");
  }
  lateral_offset_mm_ = dh[1].d_mm + dh[2].d_mm;
}

Eigen::Matrix<double, 6, kNumJoints> ArmKinematics::Jacobian(const JointVector& q,
                                                             const Eigen::Vector3d& p_wrist) const {
  const DhFrames frames = DhChainFrames(spec_.dh, q);
  const Eigen::Vector3d p = frames[kNumJoints] * p_wrist;
  Eigen::Matrix<double, 6, kNumJoints> J;
  for (int i = 0; i < kNumJoints; ++i) {
    // Joint i+1 rotates about z of frame i.
    const Eigen::Vector3d z = frames[i].linear().col(2);
    const Eigen::Vector3d o = frames[i].translation();
    J.block<3, 1>(0, i) = z.cross(p - o);
    J.block<3, 1>(3, i) = z;
  }
  return J;
}

int ArmKinematics::ConfigurationOf(const JointVector& q) const {
  const DhTable& dh = spec_.dh;
  const double t2 = q[1] + dh[1].theta_offset_rad;
  const double t3 = q[2] + dh[2].theta_offset_rad;
  // X: signed distance of the wrist centre from J1 in the arm plane (see SolveAll).
  const double x = dh[1].a_mm * std::cos(t2) + dh[3].d_mm * std::sin(t2 + t3);
  int config = 0;
  if (x < 0.0) config |= kShoulderBackBit;
  if (std::cos(t3) < 0.0) config |= kElbowDownBit;
  if (std::sin(q[4] + dh[4].theta_offset_rad) < 0.0) config |= kWristFlippedBit;
  return config;
}

int ArmKinematics::SolveAll(const Eigen::Isometry3d& T_base_wrist, std::array<IkSolution, 8>& out,
                            double q1_hint, double q4_hint) const {
  const DhTable& dh = spec_.dh;
  const double a2 = dh[1].a_mm;
  const double d4 = dh[3].d_mm;
  const double d1 = dh[0].d_mm;
  const double d3 = lateral_offset_mm_;
  const Eigen::Matrix3d& R = T_base_wrist.linear();
  // Wrist centre: the J4/J5/J6 axes meet d6 behind the flange along its z axis.
  const Eigen::Vector3d pw = T_base_wrist.translation() - dh[5].d_mm * R.col(2);

  // From the DH chain: pw = (c1 X - s1 d3, s1 X + c1 d3, d1 - Y) with
  // X = a2 c2 + d4 s23, Y = a2 s2 - d4 c23 (ci = cos(theta_i), theta = q + offset).
  const double rho2 = pw.x() * pw.x() + pw.y() * pw.y();
  const double x_abs2 = rho2 - d3 * d3;
  if (x_abs2 < 0.0) return 0;  // wrist centre inside the cylinder the lateral offset sweeps
  const double x_abs = std::sqrt(x_abs2);
  const double y = d1 - pw.z();
  // X^2 + Y^2 = a2^2 + d4^2 + 2 a2 d4 sin(theta3).
  const double s3 = (x_abs2 + y * y - a2 * a2 - d4 * d4) / (2.0 * a2 * d4);
  if (std::abs(s3) > 1.0) return 0;
  const double c3_abs = std::sqrt(std::max(0.0, 1.0 - s3 * s3));

  int n = 0;
  for (int shoulder = 0; shoulder < 2; ++shoulder) {
    const double x = shoulder == 0 ? x_abs : -x_abs;
    double theta1;
    if (rho2 < 1e-18) {
      theta1 = q1_hint + dh[0].theta_offset_rad;  // on the J1 axis: any q1 works
    } else {
      theta1 = std::atan2(pw.y(), pw.x()) - std::atan2(d3, x);
    }
    for (int elbow = 0; elbow < 2; ++elbow) {
      const double c3 = elbow == 0 ? c3_abs : -c3_abs;
      const double theta3 = std::atan2(s3, c3);
      const double A = a2 + d4 * s3;
      const double B = d4 * c3;
      const double theta2 = std::atan2(A * y + B * x, A * x - B * y);

      JointVector q;
      q[0] = WrapToPi(theta1 - dh[0].theta_offset_rad);
      q[1] = WrapToPi(theta2 - dh[1].theta_offset_rad);
      q[2] = WrapToPi(theta3 - dh[2].theta_offset_rad);
      q[3] = q[4] = q[5] = 0.0;
      // Wrist: R_3_6 = R_0_3^T R = Rz(t4) Ry(t5) Rz(t6) (ZYZ Euler angles).
      const Eigen::Matrix3d R03 =
          (DhLink(dh[0], q[0]) * DhLink(dh[1], q[1]) * DhLink(dh[2], q[2])).linear();
      const Eigen::Matrix3d M = R03.transpose() * R;
      const double s5_abs = std::hypot(M(0, 2), M(1, 2));
      for (int wrist = 0; wrist < 2; ++wrist) {
        double t4, t5, t6;
        if (s5_abs < 1e-12) {
          // Wrist singularity: only t4 + t6 is defined.
          t5 = 0.0;
          t4 = q4_hint + dh[3].theta_offset_rad;
          t6 = std::atan2(M(1, 0), M(0, 0)) - t4;
          if (wrist == 1) continue;  // both flips coincide
        } else {
          const double sign = wrist == 0 ? 1.0 : -1.0;
          t5 = std::atan2(sign * s5_abs, M(2, 2));
          t4 = std::atan2(sign * M(1, 2), sign * M(0, 2));
          t6 = std::atan2(sign * M(2, 1), -sign * M(2, 0));
        }
        IkSolution& sol = out[n++];
        sol.joints = q;
        sol.joints[3] = WrapToPi(t4 - dh[3].theta_offset_rad);
        sol.joints[4] = WrapToPi(t5 - dh[4].theta_offset_rad);
        sol.joints[5] = WrapToPi(t6 - dh[5].theta_offset_rad);
        sol.configuration = ConfigurationOf(sol.joints);
      }
    }
  }
  return n;
}

void ArmKinematics::ChooseTurns(JointVector& q, const JointVector& reference) const {
  const JointLimits& l = spec_.limits;
  for (int j : {3, 5}) {
    double best = q[j];
    double best_cost = std::numeric_limits<double>::infinity();
    for (int turn = -2; turn <= 2; ++turn) {
      const double candidate = q[j] + turn * 2.0 * kPi;
      const bool inside = candidate >= l.lower_rad[j] && candidate <= l.upper_rad[j];
      // Prefer turns within the limits, then the nearest to the reference.
      const double cost = std::abs(candidate - reference[j]) + (inside ? 0.0 : 1e6);
      if (cost < best_cost) {
        best_cost = cost;
        best = candidate;
      }
    }
    q[j] = best;
  }
}

namespace {

// Index of the first joint outside the limits, or -1.
int FirstViolation(const JointLimits& l, const JointVector& q) {
  for (int j = 0; j < kNumJoints; ++j) {
    if (!(q[j] >= l.lower_rad[j] && q[j] <= l.upper_rad[j])) return j;
  }
  return -1;
}

}  // namespace

ReachabilityResult ArmKinematics::CheckJoints(const JointVector& q) const {
  ReachabilityResult result;
  if (!q.allFinite()) {
    result.reason = DriverErrorReason::kInvalidArgument;
    result.message = "joint values must be finite";
    return result;
  }
  const JointLimits& l = spec_.limits;
  for (int j = 0; j < kNumJoints; ++j) {
    if (q[j] < l.lower_rad[j] || q[j] > l.upper_rad[j]) {
      result.reason = DriverErrorReason::kJointLimit;
      result.joint_index = j;
      result.message = fmt::format(
          "joint {} at {:.4f} rad ({:.2f} deg) is outside its range [{:.4f}, {:.4f}] rad "
          "([{:.2f}, {:.2f}] deg)",
          j + 1, q[j], RadToDeg(q[j]), l.lower_rad[j], l.upper_rad[j], RadToDeg(l.lower_rad[j]),
          RadToDeg(l.upper_rad[j]));
      return result;
    }
  }
  result.reachable = true;
  result.joints = q;
  return result;
}

std::vector<JointVector> ArmKinematics::SolveWithinLimits(const Eigen::Isometry3d& T_base_wrist,
                                                          const JointVector& reference) const {
  std::array<IkSolution, 8> solutions;
  const int n = SolveAll(T_base_wrist, solutions, reference[0], reference[3]);
  std::vector<JointVector> within;
  for (int i = 0; i < n; ++i) {
    JointVector q = solutions[i].joints;
    ChooseTurns(q, reference);
    if (FirstViolation(spec_.limits, q) < 0) within.push_back(q);
  }
  return within;
}

ReachabilityResult ArmKinematics::SolveNearest(const Eigen::Isometry3d& T_base_wrist,
                                               const JointVector& reference) const {
  ReachabilityResult result;
  if (!T_base_wrist.matrix().allFinite()) {
    result.reason = DriverErrorReason::kInvalidArgument;
    result.message = "target pose must be finite";
    return result;
  }
  std::array<IkSolution, 8> solutions;
  const int n = SolveAll(T_base_wrist, solutions, reference[0], reference[3]);
  if (n == 0) {
    const DhTable& dh = spec_.dh;
    const Eigen::Vector3d pw =
        T_base_wrist.translation() - dh[5].d_mm * T_base_wrist.linear().col(2);
    const double x2 = pw.x() * pw.x() + pw.y() * pw.y() - lateral_offset_mm_ * lateral_offset_mm_;
    const double dz = pw.z() - dh[0].d_mm;
    const double dist = std::sqrt(std::max(0.0, x2) + dz * dz);
    result.reason = DriverErrorReason::kOutOfReach;
    result.message = fmt::format(
        "target out of reach: wrist centre ({:.1f}, {:.1f}, {:.1f}) mm is {:.1f} mm from the "
        "shoulder, reachable {:.1f} to {:.1f} mm",
        pw.x(), pw.y(), pw.z(), dist, std::abs(dh[1].a_mm - dh[3].d_mm), dh[1].a_mm + dh[3].d_mm);
    return result;
  }
  // Messages are formatted only for the answer, not per candidate: this runs every cycle.
  double best_distance = std::numeric_limits<double>::infinity();
  int best = -1;
  double nearest_violation_distance = std::numeric_limits<double>::infinity();
  JointVector nearest_violation;
  for (int i = 0; i < n; ++i) {
    JointVector& q = solutions[i].joints;
    ChooseTurns(q, reference);
    const double distance = (q - reference).squaredNorm();
    if (FirstViolation(spec_.limits, q) < 0) {
      if (distance < best_distance) {
        best_distance = distance;
        best = i;
      }
    } else if (distance < nearest_violation_distance) {
      nearest_violation_distance = distance;
      nearest_violation = q;
    }
  }
  if (best >= 0) {
    result.reachable = true;
    result.joints = solutions[best].joints;
    return result;
  }
  result = CheckJoints(nearest_violation);
  result.message =
      fmt::format("all {} configurations violate joint limits; nearest: {}", n, result.message);
  return result;
}

}  // namespace cellsrv::sim
