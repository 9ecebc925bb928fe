#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/sim/scene/mesh.h"

namespace cellsrv::sim {

std::vector<std::vector<Eigen::Vector3d>> SharpEdgePolylines(const TriangleMesh& mesh,
                                                             double min_dihedral_rad,
                                                             bool include_boundary) {
  mesh.Validate();
  // Undirected edge (low, high) -> faces using it. std::map keeps the output order independent
  // of hashing, so the same mesh always gives the same polylines.
  std::map<std::pair<int, int>, std::vector<int>> edge_faces;
  std::vector<Eigen::Vector3d> normals(mesh.triangles.size());
  for (int f = 0; f < static_cast<int>(mesh.triangles.size()); ++f) {
    const Eigen::Vector3i& t = mesh.triangles[f];
    const Eigen::Vector3d a = mesh.vertices[t[0]].cast<double>();
    const Eigen::Vector3d n =
        (mesh.vertices[t[1]].cast<double>() - a).cross(mesh.vertices[t[2]].cast<double>() - a);
    normals[f] = n.norm() > 0.0 ? Eigen::Vector3d(n.normalized()) : Eigen::Vector3d::Zero();
    for (int c = 0; c < 3; ++c) {
      const int i = t[c], j = t[(c + 1) % 3];
      edge_faces[{std::min(i, j), std::max(i, j)}].push_back(f);
    }
  }
  const double cos_limit = std::cos(min_dihedral_rad);
  std::map<int, std::vector<int>> adjacency;  // vertex -> sharp-edge neighbours
  std::vector<std::pair<int, int>> sharp;
  for (const auto& [edge, faces] : edge_faces) {
    bool is_sharp = false;
    if (faces.size() == 1) {
      is_sharp = include_boundary;
    } else if (faces.size() == 2) {
      is_sharp = normals[faces[0]].dot(normals[faces[1]]) < cos_limit;
    } else {
      is_sharp = true;
    }
    if (!is_sharp) continue;
    sharp.push_back(edge);
    adjacency[edge.first].push_back(edge.second);
    adjacency[edge.second].push_back(edge.first);
  }

  std::map<std::pair<int, int>, bool> used;
  for (const auto& e : sharp) used[e] = false;
  auto take = [&](int a, int b) {
    auto it = used.find({std::min(a, b), std::max(a, b)});
    if (it == used.end() || it->second) return false;
    it->second = true;
    return true;
  };
  auto point = [&](int v) { return Eigen::Vector3d(mesh.vertices[v].cast<double>()); };
  // Walks from `start` through vertices of degree 2, consuming edges.
  auto walk = [&](int start, int next) {
    std::vector<Eigen::Vector3d> line{point(start)};
    int previous = start, current = next;
    while (true) {
      line.push_back(point(current));
      if (current == start || adjacency[current].size() != 2) break;
      const std::vector<int>& n = adjacency[current];
      const int following = n[0] == previous ? n[1] : n[0];
      if (!take(current, following)) break;
      previous = current;
      current = following;
    }
    return line;
  };

  std::vector<std::vector<Eigen::Vector3d>> polylines;
  // Open chains first, from their ends (vertices of degree != 2), then the closed loops.
  for (const auto& [v, neighbours] : adjacency) {
    if (neighbours.size() == 2) continue;
    for (const int n : neighbours) {
      if (take(v, n)) polylines.push_back(walk(v, n));
    }
  }
  for (const auto& [edge, done] : used) {
    if (done) continue;
    take(edge.first, edge.second);
    polylines.push_back(walk(edge.first, edge.second));
  }
  return polylines;
}

std::vector<Eigen::Vector3d> DensifyPolyline(const std::vector<Eigen::Vector3d>& polyline,
                                             double max_spacing_mm) {
  if (!(max_spacing_mm > 0.0) || !std::isfinite(max_spacing_mm)) {
    throw std::invalid_argument("DensifyPolyline: max_spacing_mm must be > 0 and finite, got " +
                                std::to_string(max_spacing_mm));
  }
  std::vector<Eigen::Vector3d> dense;
  if (polyline.empty()) return dense;
  dense.push_back(polyline.front());
  for (std::size_t i = 1; i < polyline.size(); ++i) {
    const Eigen::Vector3d& a = polyline[i - 1];
    const Eigen::Vector3d& b = polyline[i];
    const double parts = std::max(1.0, std::ceil((b - a).norm() / max_spacing_mm));
    const int n = static_cast<int>(parts);
    for (int k = 1; k < n; ++k) dense.push_back(a + (b - a) * (static_cast<double>(k) / n));
    dense.push_back(b);  // the original point itself, not a + (b - a) * 1
  }
  return dense;
}

}  // namespace cellsrv::sim
