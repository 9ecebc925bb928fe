// The geometry of coarse teaching; see coarse_path.h.

#include "cellsrv/teaching/coarse_path.h"

#include <cmath>
#include <stdexcept>

namespace cellsrv::teaching {

namespace {

// `v` made perpendicular to the unit `n` and unit; `fallback` when v is (nearly) along n.
Eigen::Vector3d Perpendicular(const Eigen::Vector3d& v, const Eigen::Vector3d& n,
                              const Eigen::Vector3d& fallback) {
  const Eigen::Vector3d p = v - v.dot(n) * n;
  if (p.norm() < 1e-9 * std::max(1.0, v.norm())) return fallback;
  return p.normalized();
}

}  // namespace

Eigen::Vector3d LaserNormal(double orientation_rad) {
  return {0.0, std::sin(orientation_rad), -std::cos(orientation_rad)};
}

FeaturePoint ToBase(const Eigen::Isometry3d& T_base_laser, const Eigen::Vector2d& point_yz_mm,
                    double orientation_rad) {
  FeaturePoint p;
  p.position_mm = T_base_laser * Eigen::Vector3d(0.0, point_yz_mm.x(), point_yz_mm.y());
  p.normal = (T_base_laser.linear() * LaserNormal(orientation_rad)).normalized();
  return p;
}

Eigen::Vector3d TangentAtLast(const std::vector<FeaturePoint>& points,
                              const Eigen::Vector3d& initial_tangent) {
  const std::size_t n = points.size();
  if (n < 2) return initial_tangent.normalized();
  const Eigen::Vector3d chord = points[n - 1].position_mm - points[n - 2].position_mm;
  if (!(chord.norm() > 1e-9)) return initial_tangent.normalized();
  if (n < 3) return chord.normalized();
  const Eigen::Vector3d before = points[n - 2].position_mm - points[n - 3].position_mm;
  if (!(before.norm() > 1e-9)) return chord.normalized();
  // On the circle through the last three points the tangent at the last one is the last chord
  // turned on by half the turn between the chords.
  const Eigen::Quaterniond turn =
      Eigen::Quaterniond::FromTwoVectors(before.normalized(), chord.normalized());
  return (Eigen::Quaterniond::Identity().slerp(0.5, turn) * chord).normalized();
}

Eigen::Vector3d TransportNormal(const Eigen::Vector3d& normal, const Eigen::Vector3d& from_tangent,
                                const Eigen::Vector3d& to_tangent) {
  const Eigen::Vector3d to = to_tangent.normalized();
  const Eigen::Vector3d moved =
      Eigen::Quaterniond::FromTwoVectors(from_tangent.normalized(), to) * normal;
  return Perpendicular(moved, to, normal.normalized());
}

Prediction PredictNext(const std::vector<FeaturePoint>& points,
                       const Eigen::Vector3d& initial_tangent, double spacing_mm) {
  if (points.empty()) throw std::invalid_argument("PredictNext needs at least one point");
  const FeaturePoint& last = points.back();
  const std::size_t n = points.size();
  // Along the surface: the initial tangent made perpendicular to the normal.
  Eigen::Vector3d step =
      Perpendicular(initial_tangent, last.normal.normalized(), initial_tangent.normalized());
  Eigen::Vector3d tangent = step;
  if (n >= 2) {
    const Eigen::Vector3d chord = last.position_mm - points[n - 2].position_mm;
    if (chord.norm() > 1e-9) step = tangent = chord.normalized();
    if (n >= 3) {
      const Eigen::Vector3d before = points[n - 2].position_mm - points[n - 3].position_mm;
      if (before.norm() > 1e-9 && chord.norm() > 1e-9) {
        // The turn between the last two chords, repeated: the circle through the last three
        // points continued by one more chord; the tangent at its end half a turn further.
        const Eigen::Quaterniond turn =
            Eigen::Quaterniond::FromTwoVectors(before.normalized(), chord.normalized());
        step = (turn * chord).normalized();
        tangent = (Eigen::Quaterniond::Identity().slerp(0.5, turn) * step).normalized();
      }
    }
  }
  Prediction out;
  out.position_mm = last.position_mm + spacing_mm * step;
  out.tangent = tangent;
  out.normal = TransportNormal(last.normal, TangentAtLast(points, initial_tangent), tangent);
  return out;
}

Eigen::Isometry3d LaserPoseFor(const Eigen::Vector3d& at, const Eigen::Vector3d& tangent,
                               const Eigen::Vector3d& normal, const Eigen::Vector2d& sample_yz_mm,
                               double sample_orientation_rad) {
  // The laser plane perpendicular to the tangent; the normal made perpendicular to it.
  const Eigen::Vector3d x = tangent.normalized();
  const Eigen::Vector3d n = Perpendicular(normal, x, x.unitOrthogonal());
  // In the laser frame the normal is (0, sin o, -cos o); its plane's other axis (x cross that)
  // is (0, cos o, sin o). Map laser x -> x, laser normal -> n.
  const Eigen::Vector3d n_laser = LaserNormal(sample_orientation_rad);
  const Eigen::Vector3d m_laser = Eigen::Vector3d::UnitX().cross(n_laser);
  const Eigen::Vector3d m = x.cross(n);
  Eigen::Matrix3d from;  // laser frame columns
  from.col(0) = Eigen::Vector3d::UnitX();
  from.col(1) = n_laser;
  from.col(2) = m_laser;
  Eigen::Matrix3d to;
  to.col(0) = x;
  to.col(1) = n;
  to.col(2) = m;
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = to * from.transpose();
  T.translation() = at - T.linear() * Eigen::Vector3d(0.0, sample_yz_mm.x(), sample_yz_mm.y());
  return T;
}

Eigen::Isometry3d FeatureFrame(const Eigen::Vector3d& at, const Eigen::Vector3d& tangent,
                               const Eigen::Vector3d& normal) {
  const Eigen::Vector3d z = -normal.normalized();
  const Eigen::Vector3d x = Perpendicular(tangent, z, z.unitOrthogonal());
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = z.cross(x);
  T.linear().col(2) = z;
  T.translation() = at;
  return T;
}

std::vector<Eigen::Vector3d> PolylineTangents(const std::vector<Eigen::Vector3d>& points) {
  if (points.size() < 2) throw std::invalid_argument("a polyline needs two points for tangents");
  std::vector<Eigen::Vector3d> out(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d& a = points[i == 0 ? 0 : i - 1];
    const Eigen::Vector3d& b = points[i + 1 == points.size() ? i : i + 1];
    const Eigen::Vector3d d = b - a;
    if (!(d.norm() > 1e-12)) {
      throw std::invalid_argument("the polyline has two equal neighbouring points at " +
                                  std::to_string(i));
    }
    out[i] = d.normalized();
  }
  return out;
}

}  // namespace cellsrv::teaching
