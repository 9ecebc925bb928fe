#pragma once

// The tool tip in a tool camera's image: the tool (a cylindrical shaft ending in a cone whose
// apex is the TCP) is a dark silhouette against a backlit screen, and the tip is the
// intersection of the cone's two edges (issue 9, item 3). The tool-tip calibration servoes the
// robot until this point reaches reference pixels in two uncalibrated cameras, so it must be
// sub-pixel, repeatable, and fail clearly instead of returning a wrong point.
//
// Image and units: an 8-bit grey image (CV_8UC1) of any size; pixels, with (0, 0) the centre of
// the top-left pixel, u to the right, v down (the camera model's convention, so a detection
// compares directly with a projected point). Angles in radians. No intrinsics are needed: the
// result is in the distorted image as it was grabbed. The two flanks are fitted as straight
// lines: the mock cell's lens (k1 = -0.08) bends a 100 px flank by a few hundredths of a pixel
// even in the image corners, so no undistortion is attempted.
//
// What it achieves on the mock cell's tool cameras, measured by
// tests/server/vision/test_tool_tip_detector.cpp: 0.03 px mean error against the true tip
// projected by the true camera model, for tilts up to 45 deg; 0.02 px repeatability over grabs
// with fresh noise; 5 to 8 ms per 1280 x 1024 image on one core. The cone's outline is two lines
// through its apex only while the camera sees the tool from outside the cone's own angle: views
// within about the cone's half-angle of the tool axis (18 deg for the mock cell's tool) fail
// with kNoCone.
//
// The method, in order:
//   1. Segmentation robust to vignetting: the screen's brightness is a smooth surface (degree 4
//      in the image coordinates) fitted robustly to the image at 1/16 scale, leaving out what
//      is darker than it; the darkness below it is thresholded (Otsu, at least half of
//      min_contrast), and the largest dark blob is the tool.
//   2. The tip end: the blob's principal axis and its width along it. The tool enters the image
//      from one side, so when the blob touches the border the tip is the far end; when it does
//      not, the tip is the end that tapers (the cone) rather than the blunt end of the shaft. A
//      width profile "ramp then plateau" gives the cone's extent and the shaft's width.
//   3. Rough flanks from the blob's outline on the cone, clear of the blurred apex and of the
//      cone-shaft junction, one line per side.
//   4. Sub-pixel edges: grey profiles perpendicular to each flank, the edge at the 50% crossing
//      between the tool's grey level (the blob's median) and the screen's local level (the
//      profile's outer end), which is where a symmetric blur leaves a straight edge.
//   5. A robust orthogonal line fit per flank (iteratively reweighted, Tukey's biweight, scale
//      from the MAD), repeated on profiles perpendicular to the refined lines; the tip is the
//      lines' intersection.
//
// Failure: an image without a usable tip never throws; `found` is false, `failure` says why and
// `message` gives the numbers; the other fields are then not to be used. Invalid settings and an
// image that is not CV_8UC1 throw std::invalid_argument naming the offending values.
//
// Threading: a pure function; concurrent calls are independent and deterministic.

#include <array>
#include <limits>
#include <string>
#include <string_view>

#include <Eigen/Core>
#include <opencv2/core/mat.hpp>

#include "cellsrv/drivers/units.h"

namespace cellsrv::vision {

struct ToolTipDetectorSettings {
  /// Contrast of the tool against the screen below which there is no tool [grey levels]. The
  /// mock cell's tool is 35 against a screen of 154 (corners) to 205 (centre).
  double min_contrast = 30.0;
  /// Dark blobs smaller than this are not a tool [px^2].
  int min_tool_area_px = 400;
  /// Blob pixels this close to the image edge touch it, and the tip must be at least this far
  /// inside [px]: nearer, the cone may be cut off.
  int border_margin_px = 3;
  /// Edge points are taken where the cone is between these fractions of the shaft's width:
  /// clear of the rounded apex and of the cone-shaft junction.
  double flank_start_fraction = 0.15;
  double flank_end_fraction = 0.85;
  /// ... and never where the cone is narrower than this [px], where the blur of the two flanks
  /// would overlap.
  double min_flank_width_px = 6.0;
  /// The tapering end counts as a cone only if its ramp in width is at least this fraction of
  /// the shaft's width long (the mock cell's cone: 1.5 side on; the shaft's flat end: <= 0.5).
  double min_cone_length_fraction = 0.5;
  /// Half-length of the grey profiles across a flank [px]: more than the rough flank's error
  /// (about 1 px) plus the blur's reach, so the outer end sees the screen.
  double profile_half_length_px = 6.0;
  /// Spacing of the profiles along a flank [px].
  double profile_spacing_px = 1.0;
  /// Re-profilings perpendicular to the refined lines (at least 1).
  int refinement_iterations = 2;
  /// Tukey's biweight cut-off in units of the robust scale (4.685: 95% efficiency on Gaussian
  /// noise).
  double tukey_c = 4.685;
  /// Floor of the robust scale, so that noise-free edges keep a finite cut-off [px].
  double min_edge_sigma_px = 0.01;
  /// Fewer inlier edge points than this on either flank is a failure.
  int min_edge_points = 15;
  /// Flanks closer to parallel (or anti-parallel) than this do not define a tip [rad].
  double min_opening_angle_rad = DegToRad(5.0);
  /// Either flank's inliers fitting worse than this (RMS distance to the line) is a failure:
  /// the outline is not a straight-sided cone [px].
  double max_residual_rms_px = 0.3;
  /// Either flank keeping fewer of its edge points as inliers than this is a failure.
  double min_inlier_fraction = 0.6;

  /// Throws std::invalid_argument naming the first invalid setting and its value.
  void Validate() const;
};

enum class ToolTipFailure {
  kNone,               ///< Found.
  kNoTool,             ///< No dark blob with contrast and size (or an empty image).
  kTipOutOfView,       ///< The silhouette leaves the image at its tip end or across the part
                       ///< of the cone that is measured, or its only free end is blunt (the
                       ///< shaft's end, the tip being outside), or the tip is within
                       ///< border_margin_px of the edge.
  kNoCone,             ///< The blob is fully in view but neither end tapers like a cone.
  kTooFewEdgePoints,   ///< A flank has fewer than min_edge_points (inlier) edge points.
  kFlanksParallel,     ///< The flank lines are within min_opening_angle_rad of parallel.
  kResidualsTooLarge,  ///< A flank's fit exceeds max_residual_rms_px or has too few inliers.
};

/// The enumerator's name without the k ("TipOutOfView"), for messages and logs.
std::string_view ToString(ToolTipFailure failure);

/// One edge of the cone, fitted to its sub-pixel edge points.
struct ToolTipFlank {
  /// A point of the line: the weighted centroid of its edge points [px].
  Eigen::Vector2d point_px = Eigen::Vector2d::Zero();
  /// Unit direction of the line, from the tip towards the shaft.
  Eigen::Vector2d direction = Eigen::Vector2d::Zero();
  int num_edge_points = 0;       ///< Profiles with an edge crossing.
  int num_inliers = 0;           ///< Edge points with a non-zero final weight.
  double residual_rms_px = 0.0;  ///< RMS orthogonal distance of the inliers to the line.
  double max_residual_px = 0.0;  ///< Largest one among the inliers.
};

struct ToolTipDetection {
  bool found = false;
  ToolTipFailure failure = ToolTipFailure::kNone;
  /// Empty when found; otherwise why not, with the numbers that made it fail.
  std::string message;
  /// The tip, the intersection of the two flank lines (u, v) [px].
  Eigen::Vector2d tip_px = Eigen::Vector2d::Constant(std::numeric_limits<double>::quiet_NaN());
  /// Unit vector from the tip back along the tool in the image: the flanks' bisector.
  Eigen::Vector2d axis_direction = Eigen::Vector2d::Zero();
  /// Angle between the two flank lines in the image [rad] (the cone's apparent opening).
  double opening_angle_rad = 0.0;
  /// One standard deviation of the tip [px] (the root of the covariance's trace), from the
  /// lines' residuals propagated to their intersection: the noise part of the error only.
  double tip_std_px = 0.0;
  /// Quality in [0, 1]: the lower of the two flanks' inlier fractions.
  double score = 0.0;
  /// The tool's grey level (median of the blob's interior) and the screen's minus it, around
  /// the blob [grey levels].
  double tool_grey = 0.0;
  double contrast = 0.0;
  /// The cone's two edges, in no particular order.
  std::array<ToolTipFlank, 2> flanks;
};

/// Detects the tool tip in `image` (CV_8UC1), see the file comment. Throws std::invalid_argument
/// only for invalid settings or another image type.
ToolTipDetection DetectToolTip(const cv::Mat& image, const ToolTipDetectorSettings& settings);

}  // namespace cellsrv::vision
