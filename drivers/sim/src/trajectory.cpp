#include "trajectory.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>

namespace cellsrv::sim::internal {
namespace {

constexpr int kBlendTableSize = 65;

Eigen::Vector3d Bezier(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1,
                       const Eigen::Vector3d& p2, double u) {
  const double w = 1.0 - u;
  return w * w * p0 + 2.0 * u * w * p1 + u * u * p2;
}

double AngleBetween(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  return a.angularDistance(b);
}

}  // namespace

ReachabilityResult JointLinePath::JointsAt(double s, const JointVector& /*previous*/) const {
  ReachabilityResult result;
  result.reachable = true;
  result.joints = q0_ + s * (q1_ - q0_);
  return result;
}

std::unique_ptr<CartesianPath> CartesianPath::Line(const ArmKinematics& kinematics,
                                                   const Eigen::Isometry3d& T_wrist_tool,
                                                   const Eigen::Isometry3d& T_base_tool_start,
                                                   const Eigen::Isometry3d& T_base_tool_end) {
  std::unique_ptr<CartesianPath> path(new CartesianPath(kinematics, T_wrist_tool));
  const Eigen::Quaterniond q0(T_base_tool_start.linear());
  const Eigen::Quaterniond q1(T_base_tool_end.linear());
  const Eigen::Vector3d p0 = T_base_tool_start.translation();
  const Eigen::Vector3d p1 = T_base_tool_end.translation();
  if ((p1 - p0).norm() < 1e-6) {
    path->rotation_only_ = true;  // s in rad, position fixed
    Piece piece;
    piece.length = AngleBetween(q0, q1);
    piece.p0 = piece.p2 = p0;
    piece.q_start = q0;
    piece.q_end = q1;
    path->pieces_.push_back(piece);
    path->length_ = piece.length;
    path->max_rotation_per_length_ = 1.0;
    return path;
  }
  path->AddLine(p0, p1, q0, q1);
  return path;
}

std::unique_ptr<CartesianPath> CartesianPath::Blended(const ArmKinematics& kinematics,
                                                      const Eigen::Isometry3d& T_wrist_tool,
                                                      const std::vector<Eigen::Isometry3d>& vias,
                                                      double blend_radius_mm) {
  std::unique_ptr<CartesianPath> path(new CartesianPath(kinematics, T_wrist_tool));
  const int n = static_cast<int>(vias.size());
  std::vector<Eigen::Vector3d> p(n);
  std::vector<Eigen::Quaterniond> q(n);
  for (int i = 0; i < n; ++i) {
    p[i] = vias[i].translation();
    q[i] = Eigen::Quaterniond(vias[i].linear());
    if (i > 0 && q[i].dot(q[i - 1]) < 0.0) q[i].coeffs() *= -1.0;  // shortest slerp
  }
  std::vector<double> seg_length(n, 0.0);  // seg_length[i]: from via i-1 to via i
  for (int i = 1; i < n; ++i) {
    seg_length[i] = (p[i] - p[i - 1]).norm();
    if (seg_length[i] <= 1e-3) {
      throw DriverError(DriverErrorReason::kInvalidArgument,
                        fmt::format("blended path: poses {} and {} are at the same position "
                                    "({:.4f} mm apart); a blended path needs distinct positions",
                                    i - 1, i, seg_length[i]));
    }
  }
  // Blend radius of each inner via point, at most half of either neighbouring segment.
  std::vector<double> r(n, 0.0);
  for (int i = 1; i + 1 < n; ++i) {
    r[i] = std::min({blend_radius_mm, 0.5 * seg_length[i], 0.5 * seg_length[i + 1]});
  }
  const auto point_on = [&](int seg, double from_start) {  // along segment seg (via seg-1 -> seg)
    return Eigen::Vector3d(p[seg - 1] + (p[seg] - p[seg - 1]) * (from_start / seg_length[seg]));
  };
  const auto orient_on = [&](int seg, double from_start) {
    return q[seg - 1].slerp(from_start / seg_length[seg], q[seg]);
  };
  for (int seg = 1; seg < n; ++seg) {
    const double start = r[seg - 1];  // 0 for the first segment
    const double end = seg_length[seg] - (seg + 1 < n ? r[seg] : 0.0);
    if (end - start > 1e-9) {
      path->AddLine(point_on(seg, start), point_on(seg, end), orient_on(seg, start),
                    orient_on(seg, end));
    }
    if (seg + 1 < n && r[seg] > 0.0) {
      path->AddBlend(point_on(seg, seg_length[seg] - r[seg]), p[seg], point_on(seg + 1, r[seg]),
                     orient_on(seg, seg_length[seg] - r[seg]), orient_on(seg + 1, r[seg]));
    }
  }
  return path;
}

void CartesianPath::AddLine(const Eigen::Vector3d& p0, const Eigen::Vector3d& p1,
                            const Eigen::Quaterniond& q0, const Eigen::Quaterniond& q1) {
  Piece piece;
  piece.s_start = length_;
  piece.length = (p1 - p0).norm();
  piece.p0 = p0;
  piece.p2 = p1;
  piece.q_start = q0;
  piece.q_end = q1;
  length_ += piece.length;
  max_rotation_per_length_ =
      std::max(max_rotation_per_length_, AngleBetween(q0, q1) / piece.length);
  pieces_.push_back(std::move(piece));
}

void CartesianPath::AddBlend(const Eigen::Vector3d& p0, const Eigen::Vector3d& control,
                             const Eigen::Vector3d& p2, const Eigen::Quaterniond& q0,
                             const Eigen::Quaterniond& q2) {
  Piece piece;
  piece.blend = true;
  piece.s_start = length_;
  piece.p0 = p0;
  piece.p1 = control;
  piece.p2 = p2;
  piece.q_start = q0;
  piece.q_end = q2;
  // Arc length by dense sampling, then invert it into a table u(s) at uniform s.
  constexpr int kSamples = 512;
  std::vector<double> cumulative(kSamples + 1, 0.0);
  Eigen::Vector3d prev = p0;
  for (int i = 1; i <= kSamples; ++i) {
    const Eigen::Vector3d x = Bezier(p0, control, p2, static_cast<double>(i) / kSamples);
    cumulative[i] = cumulative[i - 1] + (x - prev).norm();
    prev = x;
  }
  piece.length = cumulative[kSamples];
  piece.u_of_s.resize(kBlendTableSize);
  int k = 0;
  for (int i = 0; i < kBlendTableSize; ++i) {
    const double s = piece.length * i / (kBlendTableSize - 1);
    while (k + 1 < kSamples && cumulative[k + 1] < s) ++k;
    const double span = cumulative[k + 1] - cumulative[k];
    const double frac = span > 0.0 ? std::clamp((s - cumulative[k]) / span, 0.0, 1.0) : 0.0;
    piece.u_of_s[i] = (k + frac) / kSamples;
  }
  piece.u_of_s.back() = 1.0;
  length_ += piece.length;
  max_rotation_per_length_ =
      std::max(max_rotation_per_length_, AngleBetween(q0, q2) / piece.length);
  pieces_.push_back(std::move(piece));
}

Eigen::Isometry3d CartesianPath::ToolPoseAt(double s) const {
  s = std::clamp(s, 0.0, length_);
  // Pieces are few (one per segment and corner); a linear scan is cheaper than bookkeeping.
  std::size_t i = 0;
  while (i + 1 < pieces_.size() && s > pieces_[i].s_start + pieces_[i].length) ++i;
  const Piece& piece = pieces_[i];
  const double local = std::clamp(s - piece.s_start, 0.0, piece.length);
  const double f = piece.length > 0.0 ? local / piece.length : 1.0;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  if (piece.blend) {
    const double x = f * (kBlendTableSize - 1);
    const int k = std::min(static_cast<int>(x), kBlendTableSize - 2);
    const double u = piece.u_of_s[k] + (x - k) * (piece.u_of_s[k + 1] - piece.u_of_s[k]);
    T.translation() = Bezier(piece.p0, piece.p1, piece.p2, u);
    T.linear() = piece.q_start.slerp(u, piece.q_end).toRotationMatrix();
  } else {
    T.translation() = piece.p0 + f * (piece.p2 - piece.p0);
    T.linear() = piece.q_start.slerp(f, piece.q_end).toRotationMatrix();
  }
  return T;
}

ReachabilityResult CartesianPath::JointsAt(double s, const JointVector& previous) const {
  return kinematics_.SolveNearest(ToolPoseAt(s) * T_tool_wrist_, previous);
}

ReachabilityResult PathFollower::Advance(double dt, const JointVector& previous) {
  const double length = path_->length();
  const double remaining = std::max(0.0, length - s_);
  const double v_brake = std::sqrt(2.0 * limits_.accel * remaining);
  if (stopping_) {
    // Monotonic ramp to rest; the end-of-path brake curve may only make it steeper.
    v_ = std::min(std::max(0.0, v_ - limits_.stop_decel * dt), v_brake);
  } else {
    const double v_target = std::min(limits_.speed, v_brake);
    v_ = v_target >= v_ ? std::min(v_target, v_ + limits_.accel * dt) : v_target;
  }
  s_ += v_ * dt;
  if (s_ >= length || (remaining > 0.0 && v_ * dt >= remaining)) {
    s_ = length;
    v_ = 0.0;
    finished_ = true;
  } else if (stopping_ && v_ <= 0.0) {
    finished_ = true;
  }
  return path_->JointsAt(s_, previous);
}

ReachabilityResult PathFollower::Validate(const GeometricPath& path, const ScalingLimits& limits,
                                          const JointVector& start, const JointLimits& joint_limits,
                                          double dt) {
  const double length = path.length();
  const double ds_cycle = limits.speed * dt;
  const int n = std::max(1, static_cast<int>(std::ceil(length / ds_cycle)));
  const double ds = length / n;
  JointVector previous = start;
  ReachabilityResult result;
  for (int i = 0; i <= n; ++i) {
    const double s = std::min(length, i * ds);
    result = path.JointsAt(s, previous);
    if (!result.reachable) {
      result.message =
          fmt::format("path point at s = {:.3f} of {:.3f}: {}", s, length, result.message);
      return result;
    }
    if (i > 0) {
      // Joint speed needed to follow this step at full path speed.
      const JointVector rate = (result.joints - previous).cwiseAbs() / (ds / limits.speed);
      for (int j = 0; j < kNumJoints; ++j) {
        if (rate[j] > joint_limits.max_speed_rad_per_s[j]) {
          ReachabilityResult singular;
          singular.reason = DriverErrorReason::kSingular;
          singular.joint_index = j;
          singular.message = fmt::format(
              "path passes at or near a singularity (or changes configuration) at s = {:.3f} of "
              "{:.3f}: joint {} would need {:.2f} rad/s, limit {:.2f} rad/s (joints {:.4f} -> "
              "{:.4f} rad)",
              s, length, j + 1, rate[j], joint_limits.max_speed_rad_per_s[j], previous[j],
              result.joints[j]);
          return singular;
        }
      }
    }
    previous = result.joints;
  }
  return result;
}

}  // namespace cellsrv::sim::internal
