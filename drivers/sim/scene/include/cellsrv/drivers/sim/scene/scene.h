#pragma once

// The mock cell's world: a table, tooling balls and parts (triangle meshes), and ray casting
// against them for the laser scanner and the cameras.
//
// Frames and units: everything is in the `world` frame (mock cell only; the server never sees
// it), millimetres. `T_world_part` is the pose of a part's frame in the world.
//
// Ray casting: meshes go through Embree 3 (one flat BVH over the parts' world-space triangles,
// SAH build, watertight "robust" mode, 16-ray packets); the table and the balls are intersected
// analytically. Embree finds which triangle a ray hits, in float; the hit point is then
// recomputed in double from that triangle's plane (kept in the world frame at the part's current
// pose, one cache line per hit), so measured points carry no float rounding (about 6e-5 mm at
// 1 m) and do not depend on the CPU's SIMD width.
// Why Embree and not an own BVH: the scanner needs about 20 million rays per second on one core
// (10,000 profiles of 1,280 laser rays plus the shadow rays of the lit points); bench_sim_scanner
// measures 12.8k profiles/s with Embree packets and 3.6k laser fans/s one ray per call,
// which is where a scalar own BVH would be expected. Why flat and not instanced: instancing
// made moving a part free but every ray about 18% slower; parts move once per placement.
//
// Threading: the query methods (CastRays, Occluded, CastRay) are const and may run concurrently
// from any number of threads. The mutators (SetTable, AddBall, AddPart, SetPartPose) must not
// run concurrently with anything else on the same Scene.
//
// Failure: arguments are checked and std::invalid_argument names the offending value; an
// Embree device or build error throws std::runtime_error with Embree's message.

#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/sim/scene/mesh.h"

namespace cellsrv::sim {

/// Diffuse reflectance (albedo) in [0, 1]: what the laser and the cameras see. Dark surfaces
/// (low values) make the scanner drop points.
struct SurfaceMaterial {
  double reflectance = 0.6;
};

struct TableSettings {
  double height_mm = 0.0;  ///< The table top is the plane z = height_mm.
  Eigen::Vector2d center_xy_mm = Eigen::Vector2d(400.0, 0.0);
  Eigen::Vector2d size_mm = Eigen::Vector2d(1000.0, 1000.0);  ///< Extent along x and y.
  SurfaceMaterial material{0.35};
};

struct Ray {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();  ///< Unit length.
  double t_min = 0.0;                                    ///< [mm] along direction.
  double t_max = std::numeric_limits<double>::infinity();
};

struct RayHit {
  /// Distance along the ray [mm]; +infinity when the ray hits nothing in [t_min, t_max].
  double t = std::numeric_limits<double>::infinity();
  Eigen::Vector3d point = Eigen::Vector3d::Zero();    ///< world [mm]
  Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();  ///< Outward unit normal, world.
  double reflectance = 0.0;
  int object = -1;  ///< Scene object id (kTable, or an id AddBall/AddPart returned).

  bool hit() const { return t < std::numeric_limits<double>::infinity(); }
};

class Scene {
 public:
  static constexpr int kTable = 0;

  /// An empty world with the default table.
  Scene();
  ~Scene();
  Scene(Scene&&) noexcept;
  Scene& operator=(Scene&&) noexcept;
  Scene(const Scene&) = delete;
  Scene& operator=(const Scene&) = delete;

  void SetTable(const TableSettings& table);
  const TableSettings& table() const;

  /// A sphere (the calibration tooling ball; its stem is not modelled: it only hides points
  /// below the equator that no sweep from above reaches). Returns its object id.
  int AddBall(const Eigen::Vector3d& center_world_mm, double diameter_mm = 25.4,
              SurfaceMaterial material = {0.8});
  Eigen::Vector3d ball_center(int id) const;
  double ball_diameter(int id) const;

  /// Adds a part. The mesh is validated (std::invalid_argument) and copied; its BVH is built
  /// once here. Returns its object id.
  int AddPart(std::string name, TriangleMesh mesh, const Eigen::Isometry3d& T_world_part,
              SurfaceMaterial material = {0.6});
  /// Moves a part (the "conveyor"): rewrites its world-space vertices and rebuilds the BVH.
  void SetPartPose(int id, const Eigen::Isometry3d& T_world_part);
  Eigen::Isometry3d part_pose(int id) const;
  const TriangleMesh& part_mesh(int id) const;
  const std::string& part_name(int id) const;
  std::vector<int> part_ids() const;
  std::vector<int> ball_ids() const;

  /// Nearest hit of each ray. Rays are traced in packets of 16, so pass coherent batches (a
  /// laser fan) for speed. `hits.size()` must equal `rays.size()`.
  void CastRays(std::span<const Ray> rays, std::span<RayHit> hits) const;
  /// Whether anything lies on each ray within [t_min, t_max] (shadow rays; cheaper than
  /// CastRays since any hit ends the search).
  void Occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded) const;
  RayHit CastRay(const Ray& ray) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace cellsrv::sim
