#include "cellsrv/drivers/sim/scene/procedural_part.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <Eigen/Geometry>

#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

// The plan curve by integrating its heading, which is known in closed form (the heading is the
// integral of a Gaussian curvature bump: an error function).
class PlanCurve {
 public:
  explicit PlanCurve(const FilletedBlockSettings& s) : s_(s) {
    const int n = static_cast<int>(std::ceil(s.length_mm / kStep));
    grid_.resize(n + 1);
    grid_[0] = Eigen::Vector2d::Zero();
    for (int i = 0; i < n; ++i) grid_[i + 1] = grid_[i] + Integrate(i * kStep, (i + 1) * kStep);
  }
  double Heading(double s) const {
    const double u = (s - 0.5 * s_.length_mm) / (s_.bend_width_mm * std::sqrt(2.0));
    return 0.5 * s_.bend_angle_rad * std::erf(u);
  }
  Eigen::Vector2d Position(double s) const {
    const int i = std::min(static_cast<int>(s / kStep), static_cast<int>(grid_.size()) - 1);
    return grid_[i] + Integrate(i * kStep, s);
  }
  /// Horizontal unit normal pointing into the block (to the right of the direction of travel,
  /// the outer side of the left-hand bend).
  Eigen::Vector2d Inward(double s) const {
    const double h = Heading(s);
    return {std::sin(h), -std::cos(h)};
  }
  double Height(double s) const {
    return s_.height_mm + s_.height_rise_mm * std::sin(kPi * s / s_.length_mm);
  }

 private:
  static constexpr double kStep = 0.05;
  // Simpson's rule over [a, b] of the unit tangent; the heading is smooth on this scale, so the
  // error is far below a micrometre over the whole curve.
  Eigen::Vector2d Integrate(double a, double b) const {
    auto tangent = [this](double s) {
      const double h = Heading(s);
      return Eigen::Vector2d(std::cos(h), std::sin(h));
    };
    return (b - a) / 6.0 * (tangent(a) + 4.0 * tangent(0.5 * (a + b)) + tangent(b));
  }
  FilletedBlockSettings s_;
  std::vector<Eigen::Vector2d> grid_;
};

void Require(bool ok, const std::string& message) {
  if (!ok) throw std::invalid_argument("MakeFilletedBlock: " + message);
}

}  // namespace

FilletedBlock MakeFilletedBlock(const FilletedBlockSettings& s) {
  Require(s.length_mm > 0 && s.height_mm > 0 && s.width_mm > 0 && s.fillet_radius_mm > 0,
          "length, height, width and fillet radius must be > 0 (got " +
              std::to_string(s.length_mm) + ", " + std::to_string(s.height_mm) + ", " +
              std::to_string(s.width_mm) + ", " + std::to_string(s.fillet_radius_mm) + ")");
  Require(s.fillet_radius_mm < s.width_mm && s.fillet_radius_mm < s.height_mm,
          "fillet_radius_mm " + std::to_string(s.fillet_radius_mm) +
              " must be below the width and the height");
  Require(s.height_mm + std::min(0.0, s.height_rise_mm) > s.fillet_radius_mm,
          "height_rise_mm makes the block lower than its fillet");
  Require(s.fillet_segments >= 2 && s.fillet_segments % 2 == 0,
          "fillet_segments must be even and >= 2, got " + std::to_string(s.fillet_segments));
  Require(s.face_subdivisions >= 1, "face_subdivisions must be >= 1");
  Require(s.station_spacing_mm > 0 && s.feature_spacing_mm > 0 && s.bend_width_mm > 0,
          "station_spacing_mm, feature_spacing_mm and bend_width_mm must be > 0");
  const PlanCurve curve(s);
  // The block extends to the outer side of the bend, where offset curves only grow, so no
  // bend is too tight for the section.

  // Section loop in (n, z): n into the block from the feature wall, z up.
  const double r = s.fillet_radius_mm;
  auto section = [&](double h) {
    std::vector<Eigen::Vector2d> loop;
    const int m = s.face_subdivisions;
    auto segment = [&](const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
      for (int k = 0; k < m; ++k) loop.push_back(a + (b - a) * (static_cast<double>(k) / m));
    };
    segment({0.0, 0.0}, {0.0, h - r});  // feature wall, upwards
    for (int k = 0; k < s.fillet_segments; ++k) {
      const double phi = kPi - 0.5 * kPi * k / s.fillet_segments;  // 180 deg -> 90 deg
      loop.emplace_back(r + r * std::cos(phi), h - r + r * std::sin(phi));
    }
    segment({r, h}, {s.width_mm, h});             // top
    segment({s.width_mm, h}, {s.width_mm, 0.0});  // back wall, downwards
    segment({s.width_mm, 0.0}, {0.0, 0.0});       // bottom
    return loop;
  };

  const int stations = static_cast<int>(std::ceil(s.length_mm / s.station_spacing_mm)) + 1;
  const int k = static_cast<int>(section(s.height_mm).size());
  FilletedBlock part;
  TriangleMesh& mesh = part.mesh;
  std::vector<Eigen::Vector3d> points;
  points.reserve(static_cast<std::size_t>(stations) * k + 2);
  auto place = [&](double station_s, const Eigen::Vector2d& nz) {
    const Eigen::Vector2d xy = curve.Position(station_s) + nz.x() * curve.Inward(station_s);
    return Eigen::Vector3d(xy.x(), xy.y(), nz.y());
  };
  for (int i = 0; i < stations; ++i) {
    const double station_s = s.length_mm * i / (stations - 1);
    for (const Eigen::Vector2d& nz : section(curve.Height(station_s))) {
      points.push_back(place(station_s, nz));
    }
  }
  for (int i = 0; i + 1 < stations; ++i) {
    for (int j = 0; j < k; ++j) {
      const int a = i * k + j, b = i * k + (j + 1) % k;
      const int c = a + k, d = b + k;
      mesh.triangles.emplace_back(a, c, b);
      mesh.triangles.emplace_back(b, c, d);
    }
  }
  // End caps: fans around the section centroid (the section is convex, and the centroid avoids
  // the zero-area triangles a fan from a corner would make along straight sides).
  for (const int i : {0, stations - 1}) {
    Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
    for (int j = 0; j < k; ++j) centroid += points[i * k + j];
    centroid /= k;
    const int c = static_cast<int>(points.size());
    points.push_back(centroid);
    for (int j = 0; j < k; ++j) {
      const int a = i * k + j, b = i * k + (j + 1) % k;
      if (i == 0) {
        mesh.triangles.emplace_back(c, a, b);
      } else {
        mesh.triangles.emplace_back(c, b, a);
      }
    }
  }
  // Orient outwards: flip every triangle if the signed volume came out negative.
  double volume = 0.0;
  for (const Eigen::Vector3i& t : mesh.triangles) {
    volume += points[t[0]].dot(points[t[1]].cross(points[t[2]]));
  }
  if (volume < 0.0) {
    for (Eigen::Vector3i& t : mesh.triangles) std::swap(t[1], t[2]);
  }

  // Part frame: centre of the plan bounding box, bottom at z = 0.
  Eigen::Vector3d lo = points[0], hi = points[0];
  for (const Eigen::Vector3d& p : points) {
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const Eigen::Vector3d origin(0.5 * (lo.x() + hi.x()), 0.5 * (lo.y() + hi.y()), 0.0);
  mesh.vertices.reserve(points.size());
  for (const Eigen::Vector3d& p : points) mesh.vertices.push_back((p - origin).cast<float>());

  // The truth curves, sampled evenly in s. A curve is longer than its plan arc length (it rises,
  // and the offset into the block lengthens it round the bend), so the number of samples grows
  // until neither curve has two points more than feature_spacing_mm apart in 3D.
  const double mid = r * (1.0 - std::sqrt(0.5));  // mid-arc point: (mid, h - mid) in (n, z)
  int samples = static_cast<int>(std::ceil(s.length_mm / s.feature_spacing_mm)) + 1;
  while (true) {
    part.feature_curve_part.clear();
    part.corner_curve_part.clear();
    double max_spacing = 0.0;
    for (int i = 0; i < samples; ++i) {
      const double fs = s.length_mm * i / (samples - 1);
      const double h = curve.Height(fs);
      part.feature_curve_part.push_back(place(fs, {mid, h - mid}) - origin);
      part.corner_curve_part.push_back(place(fs, {0.0, h}) - origin);
      if (i == 0) continue;
      for (const auto* c : {&part.feature_curve_part, &part.corner_curve_part}) {
        max_spacing = std::max(max_spacing, ((*c)[i] - (*c)[i - 1]).norm());
      }
    }
    if (max_spacing <= s.feature_spacing_mm) break;
    samples = static_cast<int>(std::ceil((samples - 1) * max_spacing / s.feature_spacing_mm)) + 2;
  }
  return part;
}

FilletedBlockSettings FilletedBlockWithTriangles(int triangles) {
  // Near-square facets (as a mesher would make), not slivers: split the section perimeter and
  // the length into steps of the same size h, with 2 * perimeter * length / h^2 = triangles.
  FilletedBlockSettings s;
  const double perimeter = 2.0 * s.height_mm + 2.0 * s.width_mm + 0.5 * kPi * s.fillet_radius_mm;
  const double h = std::sqrt(2.0 * perimeter * s.length_mm / std::max(triangles, 100));
  s.fillet_segments =
      std::max(2, 2 * static_cast<int>(std::ceil(0.25 * kPi * s.fillet_radius_mm / h)));
  s.face_subdivisions = std::max(1, static_cast<int>(std::round(s.width_mm / h)));
  const int k = s.fillet_segments + 4 * s.face_subdivisions;
  const double rows = std::max(1.0, static_cast<double>(triangles - 2 * k) / (2.0 * k));
  s.station_spacing_mm = s.length_mm / rows;
  return s;
}

}  // namespace cellsrv::sim
