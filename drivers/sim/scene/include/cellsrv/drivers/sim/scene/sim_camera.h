#pragma once

// The mock cell's cameras: a Camera driver on a (simulated) pan/tilt/zoom head that renders
// either the tool's silhouette (the two tool-tip cameras) or the shaded scene (the overhead
// camera) with camera_model.h.
//
// Ground truth (simulation API only; the server must calibrate instead): true_T_world_camera()
// for the current PTZ setting and true_intrinsics() at the current zoom.
//
// Tool pose source contract: `tool_pose(t)` returns the TRUE pose of the tool frame (tip at its
// origin) in the world at cell time t (mid-exposure of the frame being rendered), or nullopt
// when there is no tool; called from Grab() on the grabbing thread without the camera's lock.
//
// Threading: every method is safe from any thread; grabs are serialised. When the scene can
// change while the camera runs (the mock cell's conveyor), pass `scene_mutex`: each render then
// holds it shared (never while waiting on the clock), so a writer holding it exclusively keeps
// renders off a scene being rebuilt.

#include <functional>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <string>

#include <Eigen/Geometry>

#include "cellsrv/drivers/camera.h"
#include "cellsrv/drivers/clock.h"
#include "cellsrv/drivers/sim/scene/camera_model.h"

namespace cellsrv::sim {

enum class SimCameraView {
  kToolSilhouette,  ///< The tool against a backlit screen.
  kScene,           ///< The table, parts, balls and the tool, shaded.
};

struct SimCameraSettings {
  SimCameraView view = SimCameraView::kToolSilhouette;
  PinholeCamera intrinsics;  ///< At zoom 1.
  /// The camera frame at pan = tilt = 0 (see PtzCameraPose).
  Eigen::Isometry3d T_world_head = Eigen::Isometry3d::Identity();
  PtzSettings initial_ptz;
  PtzLimits ptz_limits;
  bool has_ptz = true;
  ToolGeometry tool;
  SilhouetteSettings silhouette;
  SceneRenderSettings scene_render;
  CellDuration exposure = std::chrono::milliseconds(10);
  std::uint64_t seed = 1;
};

using ToolPoseSource = std::function<std::optional<Eigen::Isometry3d>(CellTime t)>;

class SimCamera final : public Camera {
 public:
  /// `clock`, `scene` and `scene_mutex` must outlive the camera; `scene` may be null for a tool
  /// camera, `scene_mutex` null when the scene does not change. Throws std::invalid_argument for
  /// invalid settings (and for kScene without a scene).
  SimCamera(std::string id, Clock& clock, const Scene* scene, const SimCameraSettings& settings,
            ToolPoseSource tool_pose, std::shared_mutex* scene_mutex = nullptr);

  Lifecycle state() const override;
  std::string fault_reason() const override;
  void Configure() override;
  void Activate() override;
  void Deactivate() override;
  void Reset() override;

  CameraInfo info() const override;
  /// Blocks on the clock for the exposure, then renders. The noise of frame n is seeded by
  /// (seed, n), so a frame sequence is reproducible.
  CameraFrame Grab() override;
  void SetPtz(const PtzSettings& settings) override;
  PtzSettings ptz() const override;

  // Simulation API.
  Eigen::Isometry3d true_T_world_camera() const;
  PinholeCamera true_intrinsics() const;
  void SetDisconnected(bool disconnected);

 private:
  Clock& clock_;
  const Scene* scene_;
  const SimCameraSettings settings_;
  const ToolPoseSource tool_pose_;
  std::shared_mutex* const scene_mutex_;

  std::mutex grab_mutex_;  // serialises grabs (taken before mutex_)
  mutable std::mutex mutex_;
  LifecycleMachine lifecycle_;
  bool disconnected_ = false;
  PtzSettings ptz_;
  std::uint64_t next_sequence_ = 1;
};

}  // namespace cellsrv::sim
