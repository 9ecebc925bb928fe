#include "cellsrv/drivers/sim/scene/scene.h"

#include <embree3/rtcore.h>

#include <algorithm>
#include <cmath>
#include <mutex>
#include <stdexcept>
#include <string>
#include <utility>

namespace cellsrv::sim {
namespace {

// One Embree device for the process: devices own thread pools and caches, so a device per scene
// would waste both. threads=1 keeps BVH builds on the calling thread (the simulation's stepping
// thread), which also keeps them out of the server's thread budget.
RTCDevice SharedDevice() {
  static RTCDevice device = [] {
    RTCDevice d = rtcNewDevice("threads=1");
    if (d == nullptr) {
      throw std::runtime_error("Embree: rtcNewDevice failed (error " +
                               std::to_string(static_cast<int>(rtcGetDeviceError(nullptr))) + ")");
    }
    return d;
  }();
  return device;
}

void CheckEmbree(const char* what) {
  const RTCError error = rtcGetDeviceError(SharedDevice());
  if (error != RTC_ERROR_NONE) {
    throw std::runtime_error(std::string("Embree: ") + what + " failed (error " +
                             std::to_string(static_cast<int>(error)) + ")");
  }
}

struct Ball {
  Eigen::Vector3d center;
  double radius;
  double reflectance;
  int object;
};

struct Part {
  std::string name;
  TriangleMesh mesh;
  Eigen::Isometry3d T_world_part;
  // Per triangle: unit normal and offset (n . a) in the part frame, in double.
  std::vector<Eigen::Vector4d> planes;
  // The same planes in the world at the current pose, for the per-ray path: one cache line per
  // hit and no frame change per ray.
  std::vector<Eigen::Vector4d> world_planes;
  double reflectance;
  int object = -1;
  unsigned geometry_id = RTC_INVALID_GEOMETRY_ID;  // in the Embree scene
};

// The part's vertices in the world frame, transformed in double and then rounded, so that one
// flat BVH holds every part (no instance level to traverse: 20% faster per ray than instancing,
// at the price of a rebuild when a part moves, which happens once per placement).
void WriteWorldVertices(const Part& part, RTCGeometry geometry) {
  auto* vertices =
      static_cast<float*>(rtcGetGeometryBufferData(geometry, RTC_BUFFER_TYPE_VERTEX, 0));
  for (std::size_t i = 0; i < part.mesh.vertices.size(); ++i) {
    const Eigen::Vector3d p = part.T_world_part * part.mesh.vertices[i].cast<double>();
    for (int k = 0; k < 3; ++k) vertices[3 * i + k] = static_cast<float>(p[k]);
  }
  rtcUpdateGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0);
  rtcCommitGeometry(geometry);
}

void SetPose(Part& part, const Eigen::Isometry3d& T_world_part) {
  part.T_world_part = T_world_part;
  const Eigen::Matrix3d R = T_world_part.linear();
  const Eigen::Vector3d t = T_world_part.translation();
  part.world_planes.resize(part.planes.size());
  for (std::size_t i = 0; i < part.planes.size(); ++i) {
    const Eigen::Vector3d n = R * part.planes[i].head<3>();
    // n_world . (R p + t) = n . p + n_world . t
    part.world_planes[i] << n, part.planes[i].w() + n.dot(t);
  }
}

}  // namespace

struct Scene::Impl {
  TableSettings table;
  // Object ids: 0 the table, then balls and parts in the order added.
  std::vector<int> kinds{0};    // 0 table, 1 ball, 2 part
  std::vector<int> indices{0};  // index into balls / parts
  std::vector<Ball> balls;
  std::vector<std::unique_ptr<Part>> parts;
  std::vector<int> part_of_geometry;  // Embree instance geomID -> part index
  RTCScene top = nullptr;

  Impl() {
    top = rtcNewScene(SharedDevice());
    // High-quality (SAH) build: parts are placed rarely and traced millions of times. Robust
    // mode makes the triangle test watertight, so rays through shared edges cannot leak.
    rtcSetSceneBuildQuality(top, RTC_BUILD_QUALITY_HIGH);
    rtcSetSceneFlags(top, RTC_SCENE_FLAG_ROBUST);
    rtcCommitScene(top);
    CheckEmbree("rtcNewScene");
  }
  ~Impl() {
    if (top != nullptr) rtcReleaseScene(top);
  }

  int NewObject(int kind, int index) {
    kinds.push_back(kind);
    indices.push_back(index);
    return static_cast<int>(kinds.size()) - 1;
  }

  Part& PartById(int id) const {
    if (id < 0 || id >= static_cast<int>(kinds.size()) || kinds[id] != 2) {
      throw std::invalid_argument("Scene: object " + std::to_string(id) + " is not a part");
    }
    return *parts[indices[id]];
  }
  const Ball& BallById(int id) const {
    if (id < 0 || id >= static_cast<int>(kinds.size()) || kinds[id] != 1) {
      throw std::invalid_argument("Scene: object " + std::to_string(id) + " is not a ball");
    }
    return balls[indices[id]];
  }

  // Analytic objects, in double. Updates `hit` when nearer than hit.t.
  void IntersectAnalytic(const Ray& ray, RayHit& hit) const {
    const double t_max = std::min(ray.t_max, hit.t);
    if (ray.direction.z() != 0.0) {
      const double t = (table.height_mm - ray.origin.z()) / ray.direction.z();
      if (t >= ray.t_min && t <= t_max) {
        const Eigen::Vector3d p = ray.origin + t * ray.direction;
        const Eigen::Vector2d d = (p.head<2>() - table.center_xy_mm).cwiseAbs();
        if (d.x() <= 0.5 * table.size_mm.x() && d.y() <= 0.5 * table.size_mm.y()) {
          hit.t = t;
          hit.point = p;
          hit.normal = Eigen::Vector3d::UnitZ();
          hit.reflectance = table.material.reflectance;
          hit.object = kTable;
        }
      }
    }
    for (const Ball& ball : balls) {
      const Eigen::Vector3d oc = ray.origin - ball.center;
      const double b = oc.dot(ray.direction);
      const double c = oc.squaredNorm() - ball.radius * ball.radius;
      const double disc = b * b - c;
      if (disc < 0.0) continue;
      const double root = std::sqrt(disc);
      for (const double t : {-b - root, -b + root}) {
        if (t >= ray.t_min && t <= std::min(ray.t_max, hit.t)) {
          hit.t = t;
          hit.point = ray.origin + t * ray.direction;
          hit.normal = (hit.point - ball.center) / ball.radius;
          hit.reflectance = ball.reflectance;
          hit.object = ball.object;
          break;
        }
      }
    }
  }

  // Exact (double) hit on the triangle Embree reported.
  void RefineMeshHit(const Ray& ray, unsigned geometry, unsigned primitive, RayHit& hit) const {
    const Part& part = *parts[part_of_geometry[geometry]];
    const Eigen::Vector4d& plane = part.world_planes[primitive];
    const Eigen::Vector3d n = plane.head<3>();
    const double denominator = n.dot(ray.direction);
    if (denominator == 0.0) return;  // Embree's float test hit an edge-on triangle; keep miss
    const double t = (plane.w() - n.dot(ray.origin)) / denominator;
    hit.t = t;
    hit.point = ray.origin + t * ray.direction;
    hit.normal = n;
    hit.reflectance = part.reflectance;
    hit.object = part.object;
  }
};

Scene::Scene() : impl_(std::make_unique<Impl>()) {}
Scene::~Scene() = default;
Scene::Scene(Scene&&) noexcept = default;
Scene& Scene::operator=(Scene&&) noexcept = default;

void Scene::SetTable(const TableSettings& table) {
  if (!std::isfinite(table.height_mm) || !(table.size_mm.array() > 0.0).all() ||
      !table.center_xy_mm.allFinite()) {
    throw std::invalid_argument("Scene::SetTable: height must be finite and sizes > 0 (got " +
                                std::to_string(table.size_mm.x()) + " x " +
                                std::to_string(table.size_mm.y()) + ")");
  }
  impl_->table = table;
}
const TableSettings& Scene::table() const { return impl_->table; }

int Scene::AddBall(const Eigen::Vector3d& center, double diameter_mm, SurfaceMaterial material) {
  if (!center.allFinite() || !(diameter_mm > 0.0)) {
    throw std::invalid_argument(
        "Scene::AddBall: diameter_mm must be > 0 and the centre finite, "
        "got diameter " +
        std::to_string(diameter_mm));
  }
  const int id = impl_->NewObject(1, static_cast<int>(impl_->balls.size()));
  impl_->balls.push_back({center, 0.5 * diameter_mm, material.reflectance, id});
  return id;
}
Eigen::Vector3d Scene::ball_center(int id) const { return impl_->BallById(id).center; }
double Scene::ball_diameter(int id) const { return 2.0 * impl_->BallById(id).radius; }

int Scene::AddPart(std::string name, TriangleMesh mesh, const Eigen::Isometry3d& T_world_part,
                   SurfaceMaterial material) {
  mesh.Validate();
  if (mesh.triangles.empty()) throw std::invalid_argument("Scene::AddPart: empty mesh " + name);
  auto part = std::make_unique<Part>();
  part->name = std::move(name);
  part->mesh = std::move(mesh);
  part->reflectance = material.reflectance;
  part->planes.reserve(part->mesh.triangles.size());
  for (const Eigen::Vector3i& tri : part->mesh.triangles) {
    const Eigen::Vector3d a = part->mesh.vertices[tri[0]].cast<double>();
    const Eigen::Vector3d b = part->mesh.vertices[tri[1]].cast<double>();
    const Eigen::Vector3d c = part->mesh.vertices[tri[2]].cast<double>();
    const Eigen::Vector3d n_raw = (b - a).cross(c - a);
    // Degenerate triangles get a zero normal, which RefineMeshHit treats as a miss.
    const Eigen::Vector3d n =
        n_raw.norm() > 0.0 ? Eigen::Vector3d(n_raw.normalized()) : Eigen::Vector3d::Zero();
    part->planes.emplace_back(n.x(), n.y(), n.z(), n.dot(a));
  }
  SetPose(*part, T_world_part);

  RTCDevice device = SharedDevice();
  RTCGeometry geometry = rtcNewGeometry(device, RTC_GEOMETRY_TYPE_TRIANGLE);
  rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3, 3 * sizeof(float),
                          part->mesh.vertices.size());
  auto* triangles = static_cast<unsigned*>(
      rtcSetNewGeometryBuffer(geometry, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                              3 * sizeof(unsigned), part->mesh.triangles.size()));
  CheckEmbree("rtcSetNewGeometryBuffer");
  for (std::size_t i = 0; i < part->mesh.triangles.size(); ++i) {
    for (int k = 0; k < 3; ++k) {
      triangles[3 * i + k] = static_cast<unsigned>(part->mesh.triangles[i][k]);
    }
  }
  WriteWorldVertices(*part, geometry);
  part->geometry_id = rtcAttachGeometry(impl_->top, geometry);
  rtcReleaseGeometry(geometry);
  rtcCommitScene(impl_->top);
  CheckEmbree("building the BVH");

  const int index = static_cast<int>(impl_->parts.size());
  if (impl_->part_of_geometry.size() <= part->geometry_id) {
    impl_->part_of_geometry.resize(part->geometry_id + 1, -1);
  }
  impl_->part_of_geometry[part->geometry_id] = index;
  part->object = impl_->NewObject(2, index);
  impl_->parts.push_back(std::move(part));
  return impl_->parts.back()->object;
}

void Scene::SetPartPose(int id, const Eigen::Isometry3d& T_world_part) {
  if (!T_world_part.matrix().allFinite()) {
    throw std::invalid_argument("Scene::SetPartPose: pose of part " + std::to_string(id) +
                                " is not finite");
  }
  Part& part = impl_->PartById(id);
  SetPose(part, T_world_part);
  WriteWorldVertices(part, rtcGetGeometry(impl_->top, part.geometry_id));
  rtcCommitScene(impl_->top);
  CheckEmbree("moving a part");
}
Eigen::Isometry3d Scene::part_pose(int id) const { return impl_->PartById(id).T_world_part; }
const TriangleMesh& Scene::part_mesh(int id) const { return impl_->PartById(id).mesh; }
const std::string& Scene::part_name(int id) const { return impl_->PartById(id).name; }
std::vector<int> Scene::part_ids() const {
  std::vector<int> ids;
  for (std::size_t id = 0; id < impl_->kinds.size(); ++id) {
    if (impl_->kinds[id] == 2) ids.push_back(static_cast<int>(id));
  }
  return ids;
}
std::vector<int> Scene::ball_ids() const {
  std::vector<int> ids;
  for (std::size_t id = 0; id < impl_->kinds.size(); ++id) {
    if (impl_->kinds[id] == 1) ids.push_back(static_cast<int>(id));
  }
  return ids;
}

void Scene::CastRays(std::span<const Ray> rays, std::span<RayHit> hits) const {
  if (hits.size() != rays.size()) {
    throw std::invalid_argument("Scene::CastRays: " + std::to_string(rays.size()) + " rays but " +
                                std::to_string(hits.size()) + " hits");
  }
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  const bool any_parts = !impl_->parts.empty();
  for (std::size_t base = 0; base < rays.size(); base += 16) {
    const std::size_t n = std::min<std::size_t>(16, rays.size() - base);
    if (any_parts) {
      alignas(64) RTCRayHit16 packet;
      alignas(64) int valid[16];
      for (std::size_t i = 0; i < 16; ++i) {
        const Ray& ray = rays[base + std::min(i, n - 1)];
        valid[i] = i < n ? -1 : 0;
        packet.ray.org_x[i] = static_cast<float>(ray.origin.x());
        packet.ray.org_y[i] = static_cast<float>(ray.origin.y());
        packet.ray.org_z[i] = static_cast<float>(ray.origin.z());
        packet.ray.dir_x[i] = static_cast<float>(ray.direction.x());
        packet.ray.dir_y[i] = static_cast<float>(ray.direction.y());
        packet.ray.dir_z[i] = static_cast<float>(ray.direction.z());
        packet.ray.tnear[i] = static_cast<float>(ray.t_min);
        packet.ray.tfar[i] = std::isfinite(ray.t_max) ? static_cast<float>(ray.t_max)
                                                      : std::numeric_limits<float>::infinity();
        packet.ray.time[i] = 0.0f;
        packet.ray.mask[i] = 0xFFFFFFFFu;
        packet.ray.id[i] = static_cast<unsigned>(i);
        packet.ray.flags[i] = 0;
        packet.hit.geomID[i] = RTC_INVALID_GEOMETRY_ID;
      }
      rtcIntersect16(valid, impl_->top, &context, &packet);
      for (std::size_t i = 0; i < n; ++i) {
        RayHit& hit = hits[base + i];
        hit = RayHit{};
        if (packet.hit.geomID[i] != RTC_INVALID_GEOMETRY_ID) {
          impl_->RefineMeshHit(rays[base + i], packet.hit.geomID[i], packet.hit.primID[i], hit);
        }
      }
    } else {
      for (std::size_t i = 0; i < n; ++i) hits[base + i] = RayHit{};
    }
    for (std::size_t i = 0; i < n; ++i) impl_->IntersectAnalytic(rays[base + i], hits[base + i]);
  }
}

void Scene::Occluded(std::span<const Ray> rays, std::span<std::uint8_t> occluded) const {
  if (occluded.size() != rays.size()) {
    throw std::invalid_argument("Scene::Occluded: " + std::to_string(rays.size()) + " rays but " +
                                std::to_string(occluded.size()) + " results");
  }
  RTCIntersectContext context;
  rtcInitIntersectContext(&context);
  context.flags = RTC_INTERSECT_CONTEXT_FLAG_COHERENT;
  for (std::size_t base = 0; base < rays.size(); base += 16) {
    const std::size_t n = std::min<std::size_t>(16, rays.size() - base);
    alignas(64) RTCRay16 packet;
    alignas(64) int valid[16];
    if (!impl_->parts.empty()) {
      for (std::size_t i = 0; i < 16; ++i) {
        const Ray& ray = rays[base + std::min(i, n - 1)];
        valid[i] = i < n ? -1 : 0;
        packet.org_x[i] = static_cast<float>(ray.origin.x());
        packet.org_y[i] = static_cast<float>(ray.origin.y());
        packet.org_z[i] = static_cast<float>(ray.origin.z());
        packet.dir_x[i] = static_cast<float>(ray.direction.x());
        packet.dir_y[i] = static_cast<float>(ray.direction.y());
        packet.dir_z[i] = static_cast<float>(ray.direction.z());
        packet.tnear[i] = static_cast<float>(ray.t_min);
        packet.tfar[i] = std::isfinite(ray.t_max) ? static_cast<float>(ray.t_max)
                                                  : std::numeric_limits<float>::infinity();
        packet.time[i] = 0.0f;
        packet.mask[i] = 0xFFFFFFFFu;
        packet.id[i] = static_cast<unsigned>(i);
        packet.flags[i] = 0;
      }
      rtcOccluded16(valid, impl_->top, &context, &packet);
    }
    for (std::size_t i = 0; i < n; ++i) {
      bool blocked =
          !impl_->parts.empty() && packet.tfar[i] == -std::numeric_limits<float>::infinity();
      if (!blocked) {
        RayHit hit;
        impl_->IntersectAnalytic(rays[base + i], hit);
        blocked = hit.hit();
      }
      occluded[base + i] = blocked ? 1 : 0;
    }
  }
}

RayHit Scene::CastRay(const Ray& ray) const {
  RayHit hit;
  CastRays(std::span<const Ray>(&ray, 1), std::span<RayHit>(&hit, 1));
  return hit;
}

}  // namespace cellsrv::sim
