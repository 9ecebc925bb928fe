#include "cellsrv/drivers/sim/scene/camera_model.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "cellsrv/drivers/sim/rng.h"

namespace cellsrv::sim {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

struct Interval {
  double lo = -kInf;
  double hi = kInf;
  bool empty() const { return !(lo <= hi); }
};

Interval Intersect(const Interval& a, const Interval& b) {
  return {std::max(a.lo, b.lo), std::min(a.hi, b.hi)};
}

// Parameters t with a t^2 + b t + c <= 0, restricted to `within` (the result is one interval
// because every constraint here is convex within `within`).
Interval QuadraticBelowZero(double a, double b, double c, const Interval& within) {
  constexpr double kTiny = 1e-14;
  if (std::abs(a) < kTiny) {
    if (std::abs(b) < kTiny) return c <= 0.0 ? within : Interval{1.0, 0.0};
    const double t = -c / b;
    return Intersect(within, b > 0.0 ? Interval{-kInf, t} : Interval{t, kInf});
  }
  const double disc = b * b - 4.0 * a * c;
  if (disc < 0.0) return a < 0.0 ? within : Interval{1.0, 0.0};
  const double root = std::sqrt(disc);
  double t1 = (-b - root) / (2.0 * a), t2 = (-b + root) / (2.0 * a);
  if (t1 > t2) std::swap(t1, t2);
  if (a > 0.0) return Intersect(within, {t1, t2});
  // Outside the roots: two pieces; inside a convex `within` at most one has positive length.
  const Interval left = Intersect(within, {-kInf, t1});
  const Interval right = Intersect(within, {t2, kInf});
  if (left.empty()) return right;
  if (right.empty()) return left;
  return (left.hi - left.lo) >= (right.hi - right.lo) ? left : right;
}

void AddEffects(cv::Mat& image, const ImageEffects& effects, std::uint64_t seed) {
  if (effects.blur_sigma_px > 0.0) {
    cv::GaussianBlur(image, image, cv::Size(0, 0), effects.blur_sigma_px, effects.blur_sigma_px,
                     cv::BORDER_REPLICATE);
  }
  Rng rng(Rng::DeriveSeed(seed, "camera-image"));
  for (int v = 0; v < image.rows; ++v) {
    float* row = image.ptr<float>(v);
    for (int u = 0; u < image.cols; ++u) {
      row[u] += static_cast<float>(rng.Normal(effects.noise_sigma));
    }
  }
}

cv::Mat ToBytes(const cv::Mat& image) {
  cv::Mat out(image.size(), CV_8UC1);
  for (int v = 0; v < image.rows; ++v) {
    const float* in = image.ptr<float>(v);
    std::uint8_t* o = out.ptr<std::uint8_t>(v);
    for (int u = 0; u < image.cols; ++u) {
      o[u] = static_cast<std::uint8_t>(std::clamp(std::lround(in[u]), 0L, 255L));
    }
  }
  return out;
}

}  // namespace

std::optional<Eigen::Vector2d> PinholeCamera::Project(const Eigen::Vector3d& p) const {
  if (!(p.z() > 0.0)) return std::nullopt;
  const double x = p.x() / p.z(), y = p.y() / p.z();
  const double r2 = x * x + y * y;
  const double f = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
  return Eigen::Vector2d(fx * x * f + cx, fy * y * f + cy);
}

Eigen::Vector3d PinholeCamera::Unproject(const Eigen::Vector2d& pixel) const {
  const double xd = (pixel.x() - cx) / fx, yd = (pixel.y() - cy) / fy;
  double x = xd, y = yd;
  for (int i = 0; i < 30; ++i) {
    const double r2 = x * x + y * y;
    const double f = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    const double nx = xd / f, ny = yd / f;
    const double change = std::abs(nx - x) + std::abs(ny - y);
    x = nx;
    y = ny;
    if (change < 1e-15) break;
  }
  return Eigen::Vector3d(x, y, 1.0).normalized();
}

PinholeCamera PinholeCamera::Zoomed(double zoom) const {
  PinholeCamera c = *this;
  c.fx *= zoom;
  c.fy *= zoom;
  return c;
}

void PinholeCamera::Validate() const {
  if (width <= 0 || height <= 0 || !(fx > 0.0) || !(fy > 0.0) || !std::isfinite(cx) ||
      !std::isfinite(cy) || !std::isfinite(k1) || !std::isfinite(k2) || !std::isfinite(k3)) {
    throw std::invalid_argument(
        "PinholeCamera: need width, height, fx, fy > 0 and finite "
        "centre and distortion (got " +
        std::to_string(width) + "x" + std::to_string(height) + ", fx " + std::to_string(fx) +
        ", fy " + std::to_string(fy) + ")");
  }
}

Eigen::Isometry3d PtzCameraPose(const Eigen::Isometry3d& T_world_head, const PtzSettings& ptz) {
  Eigen::Isometry3d T_head_camera = Eigen::Isometry3d::Identity();
  T_head_camera.linear() = (Eigen::AngleAxisd(ptz.pan_rad, Eigen::Vector3d::UnitY()) *
                            Eigen::AngleAxisd(-ptz.tilt_rad, Eigen::Vector3d::UnitX()))
                               .toRotationMatrix();
  return T_world_head * T_head_camera;
}

Eigen::Isometry3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                         const Eigen::Vector3d& up) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x_raw = z.cross(up);
  if (!(x_raw.norm() > 1e-9)) {
    throw std::invalid_argument("LookAt: `up` is parallel to the viewing direction");
  }
  const Eigen::Vector3d x = x_raw.normalized();
  const Eigen::Vector3d y = z.cross(x);
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(0) = x;
  T.linear().col(1) = y;
  T.linear().col(2) = z;
  T.translation() = eye;
  return T;
}

std::optional<std::pair<double, Eigen::Vector3d>> ToolGeometry::Intersect(const Eigen::Vector3d& o,
                                                                          const Eigen::Vector3d& d,
                                                                          double t_min,
                                                                          double t_max) const {
  const double length = shaft_length_mm + cone_length_mm;
  const double k = shaft_radius_mm / cone_length_mm;  // cone: r <= k * (-z)
  // Slab -length <= z <= 0.
  Interval slab{t_min, t_max};
  int slab_face = 0;  // which plane set slab.lo: 0 neither, -1 the shaft's end, 1 the tip's
  if (d.z() == 0.0) {
    if (o.z() > 0.0 || o.z() < -length) return std::nullopt;
  } else {
    const double t_tip_plane = (0.0 - o.z()) / d.z(), t_end_plane = (-length - o.z()) / d.z();
    const double entry = std::min(t_tip_plane, t_end_plane);
    if (entry > slab.lo) {
      slab.lo = entry;
      slab_face = t_end_plane < t_tip_plane ? -1 : 1;
    }
    slab.hi = std::min(slab.hi, std::max(t_tip_plane, t_end_plane));
  }
  if (slab.empty()) return std::nullopt;
  const Interval cylinder =
      QuadraticBelowZero(d.x() * d.x() + d.y() * d.y(), 2.0 * (o.x() * d.x() + o.y() * d.y()),
                         o.x() * o.x() + o.y() * o.y() - shaft_radius_mm * shaft_radius_mm, slab);
  if (cylinder.empty()) return std::nullopt;
  const double k2 = k * k;
  const Interval cone =
      QuadraticBelowZero(d.x() * d.x() + d.y() * d.y() - k2 * d.z() * d.z(),
                         2.0 * (o.x() * d.x() + o.y() * d.y() - k2 * o.z() * d.z()),
                         o.x() * o.x() + o.y() * o.y() - k2 * o.z() * o.z(), cylinder);
  if (cone.empty()) return std::nullopt;
  const double t = cone.lo;
  const Eigen::Vector3d p = o + t * d;
  Eigen::Vector3d normal;
  if (t == slab.lo && slab_face == -1) {
    normal = -Eigen::Vector3d::UnitZ();
  } else if (t > cylinder.lo) {
    normal = Eigen::Vector3d(p.x(), p.y(), -k2 * p.z()).normalized();  // cone gradient
  } else {
    normal = Eigen::Vector3d(p.x(), p.y(), 0.0).normalized();
  }
  return std::make_pair(t, normal);
}

cv::Mat RenderToolSilhouette(const PinholeCamera& camera, const Eigen::Isometry3d& T_world_camera,
                             const ToolGeometry& tool,
                             const std::optional<Eigen::Isometry3d>& T_world_tool,
                             const SilhouetteSettings& settings, std::uint64_t seed) {
  camera.Validate();
  if (settings.supersampling < 1) {
    throw std::invalid_argument("RenderToolSilhouette: supersampling must be >= 1, got " +
                                std::to_string(settings.supersampling));
  }
  cv::Mat image(camera.height, camera.width, CV_32FC1);
  const double corner2 = camera.cx * camera.cx + camera.cy * camera.cy;
  for (int v = 0; v < image.rows; ++v) {
    float* row = image.ptr<float>(v);
    for (int u = 0; u < image.cols; ++u) {
      const double r2 =
          ((u - camera.cx) * (u - camera.cx) + (v - camera.cy) * (v - camera.cy)) / corner2;
      row[u] = static_cast<float>(settings.background * (1.0 - settings.vignetting * r2));
    }
  }
  if (T_world_tool) {
    const Eigen::Isometry3d T_tool_camera = T_world_tool->inverse() * T_world_camera;
    // Pixels the tool can cover: the projection of its bounding box (the whole image when the
    // box reaches behind the camera).
    const double r = tool.shaft_radius_mm, length = tool.shaft_length_mm + tool.cone_length_mm;
    const Eigen::Isometry3d T_camera_tool = T_tool_camera.inverse();
    double u_lo = camera.width, u_hi = -1, v_lo = camera.height, v_hi = -1;
    bool behind = false;
    for (int c = 0; c < 8; ++c) {
      const Eigen::Vector3d corner((c & 1) ? r : -r, (c & 2) ? r : -r, (c & 4) ? 0.0 : -length);
      const auto pixel = camera.Project(T_camera_tool * corner);
      if (!pixel) {
        behind = true;
        break;
      }
      u_lo = std::min(u_lo, pixel->x());
      u_hi = std::max(u_hi, pixel->x());
      v_lo = std::min(v_lo, pixel->y());
      v_hi = std::max(v_hi, pixel->y());
    }
    // Distortion bends straight edges, so the box of the corners gets a generous margin.
    const int margin = 8;
    const int u0 = behind ? 0 : std::max(0, static_cast<int>(std::floor(u_lo)) - margin);
    const int u1 =
        behind ? camera.width - 1 : std::min(camera.width - 1, static_cast<int>(u_hi) + margin);
    const int v0 = behind ? 0 : std::max(0, static_cast<int>(std::floor(v_lo)) - margin);
    const int v1 =
        behind ? camera.height - 1 : std::min(camera.height - 1, static_cast<int>(v_hi) + margin);
    const int n = settings.supersampling;
    const Eigen::Vector3d origin = T_tool_camera.translation();
    const Eigen::Matrix3d& R = T_tool_camera.linear();
    for (int v = v0; v <= v1; ++v) {
      float* row = image.ptr<float>(v);
      for (int u = u0; u <= u1; ++u) {
        int covered = 0;
        for (int a = 0; a < n; ++a) {
          for (int b = 0; b < n; ++b) {
            const Eigen::Vector2d sample(u - 0.5 + (b + 0.5) / n, v - 0.5 + (a + 0.5) / n);
            const Eigen::Vector3d direction = R * camera.Unproject(sample);
            covered += tool.Intersect(origin, direction, 0.0, kInf).has_value();
          }
        }
        if (covered == 0) continue;
        const double c = static_cast<double>(covered) / (n * n);
        row[u] = static_cast<float>((1.0 - c) * row[u] + c * settings.tool);
      }
    }
  }
  AddEffects(image, settings.effects, seed);
  return ToBytes(image);
}

cv::Mat RenderScene(const Scene& scene, const PinholeCamera& camera,
                    const Eigen::Isometry3d& T_world_camera, const ToolGeometry& tool,
                    const std::optional<Eigen::Isometry3d>& T_world_tool,
                    const SceneRenderSettings& settings, std::uint64_t seed) {
  camera.Validate();
  cv::Mat image(camera.height, camera.width, CV_32FC1);
  const Eigen::Vector3d light = settings.light_direction.normalized();
  const Eigen::Vector3d eye = T_world_camera.translation();
  std::optional<Eigen::Isometry3d> T_tool_world;
  if (T_world_tool) T_tool_world = T_world_tool->inverse();
  std::vector<Ray> rays(camera.width), shadow_rays;
  std::vector<RayHit> hits(camera.width);
  std::vector<std::uint8_t> shadowed;
  std::vector<int> shadow_columns;
  for (int v = 0; v < camera.height; ++v) {
    for (int u = 0; u < camera.width; ++u) {
      rays[u].origin = eye;
      rays[u].direction = T_world_camera.linear() * camera.Unproject(Eigen::Vector2d(u, v));
    }
    scene.CastRays(rays, hits);
    if (T_tool_world) {
      for (int u = 0; u < camera.width; ++u) {
        const auto tool_hit = tool.Intersect(
            *T_tool_world * eye, T_tool_world->linear() * rays[u].direction, 0.0, hits[u].t);
        if (!tool_hit) continue;
        hits[u].t = tool_hit->first;
        hits[u].point = eye + tool_hit->first * rays[u].direction;
        hits[u].normal = T_world_tool->linear() * tool_hit->second;
        hits[u].reflectance = tool.reflectance;
        hits[u].object = -2;
      }
    }
    shadow_rays.clear();
    shadow_columns.clear();
    float* row = image.ptr<float>(v);
    for (int u = 0; u < camera.width; ++u) {
      const RayHit& hit = hits[u];
      if (!hit.hit()) {
        row[u] = static_cast<float>(settings.background);
        continue;
      }
      Eigen::Vector3d n = hit.normal;
      if (n.dot(rays[u].direction) > 0.0) n = -n;  // the side the camera sees
      const double lambert = std::max(0.0, n.dot(light));
      row[u] = static_cast<float>(settings.light * hit.reflectance *
                                  (settings.ambient + (1.0 - settings.ambient) * lambert));
      if (settings.shadows && lambert > 0.0) {
        shadow_rays.push_back(Ray{hit.point, light, 1e-3, kInf});
        shadow_columns.push_back(u);
      }
    }
    if (!shadow_rays.empty()) {
      shadowed.resize(shadow_rays.size());
      scene.Occluded(shadow_rays, shadowed);
      for (std::size_t k = 0; k < shadow_rays.size(); ++k) {
        bool dark = shadowed[k] != 0;
        if (!dark && T_tool_world) {
          dark = tool.Intersect(*T_tool_world * shadow_rays[k].origin,
                                T_tool_world->linear() * light, 1e-3, kInf)
                     .has_value();
        }
        if (!dark) continue;
        const int u = shadow_columns[k];
        row[u] = static_cast<float>(settings.light * hits[u].reflectance * settings.ambient);
      }
    }
  }
  AddEffects(image, settings.effects, seed);
  return ToBytes(image);
}

}  // namespace cellsrv::sim
