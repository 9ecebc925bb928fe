#pragma once

// Camera physics of the mock cell: the pinhole model with radial distortion, the pan/tilt/zoom
// head, the tool model, and the two renderers (the tool's silhouette for the tool-tip cameras,
// a shaded ray-cast view of the scene for the overhead camera).
//
// Frames: a camera frame follows the OpenCV convention (+z along the optical axis, +x to the
// right of the image, +y down). `T_world_camera` is the camera's pose in the world. The tool
// frame has its origin at the tip (the cone's apex) and +z pointing out of the tip, along the
// approach direction; the tool's body extends along -z. Units: mm, rad, pixels (the centre of
// the top-left pixel is (0, 0)).
//
// Images are CV_8UC1. Renders are deterministic: the noise comes from the explicit seed only.
// Threading: free functions and const methods; safe from any thread (the scene must not change
// during a render).

#include <cstdint>
#include <optional>

#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include "cellsrv/drivers/camera.h"
#include "cellsrv/drivers/sim/scene/scene.h"

namespace cellsrv::sim {

/// Pinhole intrinsics with radial distortion (OpenCV's k1, k2, k3 model):
/// x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) for normalised image coordinates x = X / Z.
struct PinholeCamera {
  int width = 1280;
  int height = 1024;
  double fx = 1760.0;  ///< [px] (about 40 deg horizontal field at zoom 1)
  double fy = 1760.0;
  double cx = 639.5;
  double cy = 511.5;
  double k1 = -0.08;
  double k2 = 0.02;
  double k3 = 0.0;

  /// Distorted pixel of a point in the camera frame; nullopt behind the camera (z <= 0).
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& p_camera) const;
  /// Unit ray (camera frame) whose projection is `pixel` (inverts the distortion by fixed-point
  /// iteration, exact to 1e-12 over the image for the moderate distortion cameras have).
  Eigen::Vector3d Unproject(const Eigen::Vector2d& pixel) const;
  /// The same camera with focal lengths times `zoom` (the distortion is kept: a simplification
  /// of real zoom lenses whose distortion shrinks as they zoom in).
  PinholeCamera Zoomed(double zoom) const;
  /// Throws std::invalid_argument naming the field.
  void Validate() const;
};

/// Pose of a camera on a pan/tilt head: T_world_head * Ry(pan) * Rx(-tilt). The head frame
/// (`T_world_head`) is the camera frame at pan = tilt = 0 (+z optical axis, +y image down);
/// positive pan turns the view to the right (about the head's y axis), positive tilt turns it
/// down (about the panned x axis). The optical centre stays at the head's origin.
Eigen::Isometry3d PtzCameraPose(const Eigen::Isometry3d& T_world_head, const PtzSettings& ptz);

/// A camera/head frame at `eye` looking at `target`, the image's up direction as close to `up`
/// as possible. Throws std::invalid_argument when `up` is parallel to the viewing direction.
Eigen::Isometry3d LookAt(const Eigen::Vector3d& eye, const Eigen::Vector3d& target,
                         const Eigen::Vector3d& up = Eigen::Vector3d::UnitZ());

/// The physical tool: a cylindrical shaft ending in a cone whose apex is the tool tip.
struct ToolGeometry {
  double shaft_radius_mm = 4.0;
  double shaft_length_mm = 60.0;
  double cone_length_mm = 12.0;
  double reflectance = 0.3;  ///< For the overhead view.

  /// Nearest intersection of a ray (tool frame, unit direction) with the solid tool in
  /// [t_min, t_max], with the outward normal there (tool frame). The tool is convex, so this is
  /// the intersection of the ray's intervals inside the shaft cylinder, the cone and the slab
  /// between the tip and the shaft's end.
  std::optional<std::pair<double, Eigen::Vector3d>> Intersect(const Eigen::Vector3d& origin,
                                                              const Eigen::Vector3d& direction,
                                                              double t_min, double t_max) const;
};

/// Image defects shared by both renderers.
struct ImageEffects {
  double blur_sigma_px = 0.8;  ///< Gaussian optical blur (0: none).
  double noise_sigma = 2.0;    ///< Gaussian sensor noise [grey levels].
};

struct SilhouetteSettings {
  double background = 205.0;  ///< Backlit screen [grey level] at the image centre.
  double vignetting = 0.25;   ///< Background falls by this fraction at the corners.
  double tool = 35.0;         ///< The tool's grey level.
  int supersampling = 4;      ///< Samples per pixel along each axis on the silhouette.
  ImageEffects effects;
};

/// The tool-tip camera's image: the tool (at `T_world_tool`, or absent) dark against a bright
/// background, antialiased by supersampling every pixel the tool's projected bounding box
/// touches, then blurred, noised (seeded) and rounded to 8 bits.
cv::Mat RenderToolSilhouette(const PinholeCamera& camera, const Eigen::Isometry3d& T_world_camera,
                             const ToolGeometry& tool,
                             const std::optional<Eigen::Isometry3d>& T_world_tool,
                             const SilhouetteSettings& settings, std::uint64_t seed);

struct SceneRenderSettings {
  /// Direction towards the light (world), e.g. a ceiling lamp slightly off vertical.
  Eigen::Vector3d light_direction = Eigen::Vector3d(0.3, 0.2, 1.0).normalized();
  double light = 230.0;      ///< Grey level of a white surface facing the light.
  double ambient = 0.15;     ///< Fraction of `light` that reaches every surface.
  double background = 10.0;  ///< Where a ray hits nothing (the floor far below).
  bool shadows = true;       ///< Cast shadow rays towards the light.
  ImageEffects effects;
};

/// The overhead camera's image: one ray per pixel through the scene (and the tool when given),
/// Lambertian shading with the scene's reflectances, optional cast shadows, then the effects.
cv::Mat RenderScene(const Scene& scene, const PinholeCamera& camera,
                    const Eigen::Isometry3d& T_world_camera, const ToolGeometry& tool,
                    const std::optional<Eigen::Isometry3d>& T_world_tool,
                    const SceneRenderSettings& settings, std::uint64_t seed);

}  // namespace cellsrv::sim
