#include "cellsrv/drivers/sim/scene/sim_camera.h"

#include <cmath>
#include <string>
#include <utility>

#include "cellsrv/drivers/sim/rng.h"

namespace cellsrv::sim {

SimCamera::SimCamera(std::string id, Clock& clock, const Scene* scene,
                     const SimCameraSettings& settings, ToolPoseSource tool_pose,
                     std::shared_mutex* scene_mutex)
    : Camera(std::move(id), "camera",
             settings.view == SimCameraView::kScene ? "overhead camera (simulated)"
                                                    : "PTZ tool camera (simulated)"),
      clock_(clock),
      scene_(scene),
      settings_(settings),
      tool_pose_(std::move(tool_pose)),
      scene_mutex_(scene_mutex),
      lifecycle_(this->id()),
      ptz_(settings.initial_ptz) {
  settings_.intrinsics.Validate();
  if (settings_.view == SimCameraView::kScene && scene_ == nullptr) {
    throw std::invalid_argument("SimCamera '" + this->id() + "': a scene view needs a scene");
  }
  if (!tool_pose_) {
    throw std::invalid_argument("SimCamera '" + this->id() + "': no tool pose source");
  }
}

Lifecycle SimCamera::state() const {
  std::lock_guard lock(mutex_);
  return lifecycle_.state();
}
std::string SimCamera::fault_reason() const {
  std::lock_guard lock(mutex_);
  return lifecycle_.fault_reason();
}
void SimCamera::Configure() {
  std::lock_guard lock(mutex_);
  lifecycle_.Configure();
}
void SimCamera::Activate() {
  std::lock_guard lock(mutex_);
  lifecycle_.Activate();
}
void SimCamera::Deactivate() {
  std::lock_guard lock(mutex_);
  lifecycle_.Deactivate();
}
void SimCamera::Reset() {
  std::lock_guard lock(mutex_);
  if (disconnected_ && lifecycle_.state() == Lifecycle::kFault) {
    throw DriverError(DriverErrorReason::kLinkLost,
                      "Reset of camera '" + id() + "' refused: the camera is disconnected");
  }
  lifecycle_.Reset();
}

CameraInfo SimCamera::info() const {
  return CameraInfo{settings_.intrinsics.width, settings_.intrinsics.height, settings_.ptz_limits,
                    settings_.has_ptz};
}

CameraFrame SimCamera::Grab() {
  std::lock_guard grab_lock(grab_mutex_);
  PtzSettings ptz;
  CameraFrame frame;
  CellTime start;
  {
    std::lock_guard lock(mutex_);
    lifecycle_.RequireActive("Grab");
    ptz = ptz_;
    frame.sequence = next_sequence_++;
    start = clock_.now();
  }
  clock_.SleepUntil(start + settings_.exposure);
  frame.time = start + settings_.exposure / 2;
  {
    std::lock_guard lock(mutex_);
    lifecycle_.RequireActive("Grab");  // unplugged or deactivated during the exposure
  }
  const Eigen::Isometry3d T_world_camera = PtzCameraPose(settings_.T_world_head, ptz);
  const PinholeCamera intrinsics = settings_.intrinsics.Zoomed(ptz.zoom);
  const std::optional<Eigen::Isometry3d> T_world_tool = tool_pose_(frame.time);
  const std::uint64_t seed =
      Rng::DeriveSeed(settings_.seed ^ (frame.sequence * 0x9E3779B97F4A7C15ull), "camera-frame");
  std::shared_lock<std::shared_mutex> scene_lock;
  if (scene_mutex_ != nullptr) scene_lock = std::shared_lock(*scene_mutex_);
  if (settings_.view == SimCameraView::kScene) {
    frame.image = RenderScene(*scene_, intrinsics, T_world_camera, settings_.tool, T_world_tool,
                              settings_.scene_render, seed);
  } else {
    frame.image = RenderToolSilhouette(intrinsics, T_world_camera, settings_.tool, T_world_tool,
                                       settings_.silhouette, seed);
  }
  return frame;
}

void SimCamera::SetPtz(const PtzSettings& s) {
  const PtzLimits& l = settings_.ptz_limits;
  std::lock_guard lock(mutex_);
  lifecycle_.RequireActive("SetPtz");
  auto out_of_range = [](const char* name, double value, double lo, double hi) {
    return DriverError(DriverErrorReason::kInvalidArgument,
                       std::string("SetPtz: ") + name + " " + std::to_string(value) + " outside [" +
                           std::to_string(lo) + ", " + std::to_string(hi) + "]");
  };
  if (!settings_.has_ptz && !(s == settings_.initial_ptz)) {
    throw DriverError(DriverErrorReason::kInvalidArgument,
                      "SetPtz: camera '" + id() + "' is fixed (no pan/tilt/zoom head)");
  }
  if (!(s.pan_rad >= l.pan_min_rad && s.pan_rad <= l.pan_max_rad)) {
    throw out_of_range("pan_rad", s.pan_rad, l.pan_min_rad, l.pan_max_rad);
  }
  if (!(s.tilt_rad >= l.tilt_min_rad && s.tilt_rad <= l.tilt_max_rad)) {
    throw out_of_range("tilt_rad", s.tilt_rad, l.tilt_min_rad, l.tilt_max_rad);
  }
  if (!(s.zoom >= 1.0 && s.zoom <= l.zoom_max)) {
    throw out_of_range("zoom", s.zoom, 1.0, l.zoom_max);
  }
  ptz_ = s;
}

PtzSettings SimCamera::ptz() const {
  std::lock_guard lock(mutex_);
  return ptz_;
}

Eigen::Isometry3d SimCamera::true_T_world_camera() const {
  return PtzCameraPose(settings_.T_world_head, ptz());
}
PinholeCamera SimCamera::true_intrinsics() const { return settings_.intrinsics.Zoomed(ptz().zoom); }

void SimCamera::SetDisconnected(bool disconnected) {
  std::lock_guard lock(mutex_);
  disconnected_ = disconnected;
  if (disconnected) lifecycle_.Fault("camera '" + id() + "': disconnected");
}

}  // namespace cellsrv::sim
