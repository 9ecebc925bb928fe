#pragma once

// Helpers shared by the tests of the whole mock cell (MockCell from deploy/mock-cell.toml):
// poses over the default part's edge, the distance of measured points to the true scene, byte
// comparison of profiles and images.

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <unordered_map>
#include <vector>

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include "cellsrv/drivers/sim/mock_cell.h"

namespace cellsrv::sim::testing {

/// A laser pose over the feature curve at index `i`: laser x (sweep) along the curve's plan
/// tangent, laser z pointing down, the origin `standoff_mm` above the curve point, moved by
/// `along_mm` along the tangent.
inline Eigen::Isometry3d LaserOverFeature(const std::vector<Eigen::Vector3d>& curve, std::size_t i,
                                          double standoff_mm, double along_mm) {
  Eigen::Vector3d tangent = curve[i + 1] - curve[i - 1];
  tangent.z() = 0.0;
  tangent.normalize();
  const Eigen::Vector3d z = -Eigen::Vector3d::UnitZ();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = tangent;
  T.linear().col(1) = z.cross(tangent);
  T.linear().col(2) = z;
  T.translation() = curve[i] + Eigen::Vector3d(0, 0, standoff_mm) + along_mm * tangent;
  return T;
}

/// Distance from points to the true scene surface (the part mesh and the table plane), exact
/// point-to-triangle distances through a uniform grid over the part's triangles. Distances
/// above `max_mm` are reported as `max_mm` or more (the grid only looks that far).
class SceneDistance {
 public:
  SceneDistance(const Scene& scene, int part_id, double max_mm = 3.0)
      : mesh_(scene.part_mesh(part_id)),
        T_part_world_(scene.part_pose(part_id).inverse()),
        table_height_mm_(scene.table().height_mm),
        max_mm_(max_mm),
        cell_mm_(2.0 * max_mm) {
    for (std::size_t t = 0; t < mesh_.triangles.size(); ++t) {
      Eigen::Vector3d lo = Vertex(t, 0), hi = lo;
      for (int k = 1; k < 3; ++k) {
        lo = lo.cwiseMin(Vertex(t, k));
        hi = hi.cwiseMax(Vertex(t, k));
      }
      const Eigen::Vector3i a = Cell(lo.array() - max_mm_), b = Cell(hi.array() + max_mm_);
      for (int x = a.x(); x <= b.x(); ++x) {
        for (int y = a.y(); y <= b.y(); ++y) {
          for (int z = a.z(); z <= b.z(); ++z) grid_[Key({x, y, z})].push_back(t);
        }
      }
    }
  }

  double operator()(const Eigen::Vector3d& p_world) const {
    double d = std::abs(p_world.z() - table_height_mm_);
    const Eigen::Vector3d p = T_part_world_ * p_world;
    const auto it = grid_.find(Key(Cell(p)));
    if (it == grid_.end()) return std::min(d, max_mm_);
    for (const std::size_t t : it->second) {
      d = std::min(d, (ClosestOnTriangle(p, Vertex(t, 0), Vertex(t, 1), Vertex(t, 2)) - p).norm());
    }
    return d;
  }

 private:
  Eigen::Vector3d Vertex(std::size_t t, int k) const {
    return mesh_.vertices[mesh_.triangles[t][k]].cast<double>();
  }
  Eigen::Vector3i Cell(const Eigen::Vector3d& p) const {
    return (p / cell_mm_).array().floor().cast<int>();
  }
  static long long Key(const Eigen::Vector3i& c) {
    return (static_cast<long long>(c.x() + 100000) * 200000 + (c.y() + 100000)) * 200000 +
           (c.z() + 100000);
  }
  // Ericson, Real-Time Collision Detection, 5.1.5.
  static Eigen::Vector3d ClosestOnTriangle(const Eigen::Vector3d& p, const Eigen::Vector3d& a,
                                           const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
    const Eigen::Vector3d ab = b - a, ac = c - a, ap = p - a;
    const double d1 = ab.dot(ap), d2 = ac.dot(ap);
    if (d1 <= 0 && d2 <= 0) return a;
    const Eigen::Vector3d bp = p - b;
    const double d3 = ab.dot(bp), d4 = ac.dot(bp);
    if (d3 >= 0 && d4 <= d3) return b;
    const double vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + d1 / (d1 - d3) * ab;
    const Eigen::Vector3d cp = p - c;
    const double d5 = ab.dot(cp), d6 = ac.dot(cp);
    if (d6 >= 0 && d5 <= d6) return c;
    const double vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + d2 / (d2 - d6) * ac;
    const double va = d3 * d6 - d5 * d4;
    if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
      return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b);
    }
    const double denom = 1.0 / (va + vb + vc);
    return a + ab * (vb * denom) + ac * (vc * denom);
  }

  const TriangleMesh& mesh_;
  Eigen::Isometry3d T_part_world_;
  double table_height_mm_;
  double max_mm_;
  double cell_mm_;
  std::unordered_map<long long, std::vector<std::size_t>> grid_;
};

/// Quantile q in [0, 1] of `values` (copied).
inline double Quantile(std::vector<double> values, double q) {
  if (values.empty()) return std::numeric_limits<double>::quiet_NaN();
  const auto k = static_cast<std::size_t>(q * static_cast<double>(values.size() - 1));
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(k), values.end());
  return values[k];
}

/// Whether two profiles are byte-identical (NaNs included).
inline bool SameBytes(const Profile& a, const Profile& b) {
  return a.sequence == b.sequence && a.exposure_start == b.exposure_start &&
         a.exposure_end == b.exposure_end && a.points_mm.size() == b.points_mm.size() &&
         a.valid == b.valid && a.intensity.size() == b.intensity.size() &&
         std::memcmp(a.points_mm.data(), b.points_mm.data(),
                     a.points_mm.size() * sizeof(Eigen::Vector2d)) == 0 &&
         std::memcmp(a.intensity.data(), b.intensity.data(), a.intensity.size() * sizeof(float)) ==
             0;
}

/// Whether two 8-bit images are byte-identical.
inline bool SameBytes(const cv::Mat& a, const cv::Mat& b) {
  if (a.size() != b.size() || a.type() != b.type()) return false;
  for (int r = 0; r < a.rows; ++r) {
    if (std::memcmp(a.ptr(r), b.ptr(r), a.cols * a.elemSize()) != 0) return false;
  }
  return true;
}

}  // namespace cellsrv::sim::testing
