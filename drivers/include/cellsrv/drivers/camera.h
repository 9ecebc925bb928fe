#pragma once

// A 2D camera with pan, tilt and zoom: image vocabulary and the driver interface.
//
// Images are 8-bit grey (CV_8UC1) OpenCV matrices, row 0 at the top, timestamped on the cell
// clock. Pan and tilt are in radians, zoom is a focal-length factor (1 = widest). The camera's
// pose and intrinsics are NOT part of the interface: the cell does not know them, the server
// calibrates what it needs (visual servoing for the tool tip, a table calibration for the
// overhead camera).
//
// Lifecycle (drivers/driver.h): Grab() and SetPtz() need ACTIVE (kNotActive otherwise);
// `info()` and `ptz()` can be read from INACTIVE on. A device error moves the camera to FAULT.

#include <cstdint>

#include <opencv2/core/mat.hpp>

#include "cellsrv/drivers/cell_time.h"
#include "cellsrv/drivers/driver.h"

namespace cellsrv {

/// One grabbed frame.
struct CameraFrame {
  /// 1 for the first frame after the driver was created, +1 per Grab().
  std::uint64_t sequence = 0;
  /// Mid-exposure on the cell clock.
  CellTime time{};
  /// CV_8UC1, `CameraInfo::width` x `height`. The matrix owns its pixels (not shared with the
  /// driver), so callers may keep or modify it.
  cv::Mat image;
};

/// Pan/tilt/zoom setting. Pan turns about the head's vertical axis, tilt about its horizontal
/// axis (positive tilts the view down).
struct PtzSettings {
  double pan_rad = 0.0;
  double tilt_rad = 0.0;
  double zoom = 1.0;  ///< Focal length over the widest focal length, >= 1.

  friend bool operator==(const PtzSettings&, const PtzSettings&) = default;
};

struct PtzLimits {
  double pan_min_rad = -3.0;
  double pan_max_rad = 3.0;
  double tilt_min_rad = -1.5;
  double tilt_max_rad = 1.5;
  double zoom_max = 10.0;
};

struct CameraInfo {
  int width = 0;
  int height = 0;
  PtzLimits ptz_limits;
  /// false for a fixed camera: SetPtz() then accepts only the default setting.
  bool has_ptz = true;
};

/// Threading: every method may be called from any thread; grabs are serialised.
class Camera : public Driver {
 public:
  using Driver::Driver;

  virtual CameraInfo info() const = 0;

  /// Exposes one frame now and blocks on the cell clock until it is read out, then returns it.
  virtual CameraFrame Grab() = 0;

  /// Moves the head; takes effect for the next Grab(). Throws DriverError(kInvalidArgument)
  /// naming the offending value when outside `info().ptz_limits` or not finite.
  virtual void SetPtz(const PtzSettings& settings) = 0;
  virtual PtzSettings ptz() const = 0;
};

}  // namespace cellsrv
