#pragma once

// The overhead camera's model of the table: which image pixel sees which point of the table
// plane (and of any horizontal plane) in the robot's base frame, for the 2D coarse localisation
// of parts. Calibrated with what the cell has: the robot presents its calibrated tool tip at a
// grid of known points in the camera's view, the camera sees it, and a pinhole camera with
// radial distortion is fitted to the pixel <-> point pairs.
//
// The procedure (the cell layer moves the robot and grabs; everything here is pure):
// 1. Park the robot so that neither the tool nor its shadow is in view and grab the
//    `background` image (the table, and whatever stands on it, without the tool).
// 2. For each pose of PlanOverheadPresentations() the robot can reach: move there with the
//    calibrated tool selected (SetTool), wait Robot::settle_time(), grab, and
//    DetectOverheadTip() against the background. The tool is held level, its tip pointing away
//    from the base and turned 45 deg to either side, at two heights (100 and 250 mm): from
//    above it shows side-on, with nothing of the arm above the tip. Its image gives the
//    projected axis very well (the midline of the 60 mm shaft's two outlines, some 0.1 px) and
//    the apex along it less well (where the cone's cross-sections shrink to nothing, some
//    0.8 px); the two azimuths of a point cross their good directions. Presentations where the
//    tool's shadow lies beside it in the image (near the table point the camera sees along the
//    lamp's direction) are refused, not measured wrongly.
// 3. FitOverheadCamera() on the detected pixels, with the detections' covariances, and the tip
//    positions the robot reports (its nominal pose times the calibrated tool, docs/calibration.md
//    "The tool tip": the tip itself is what that calibration measures, not the axis, which is
//    why the target is the apex).
//
// What the model is accurate to: the camera part (detection and fit) to about 0.1 mm on the
// table, but the points it is fitted to are where the robot's NOMINAL kinematics say the tip
// is, off the physical tip by the arm's absolute error (0.3 to 0.7 mm, and different by as
// much between two arm configurations at one point). Over many configurations that error
// partly averages out; what is left, nearly a constant offset (the error's mean over the
// presentations), is the floor of this method against the physical base frame: 0.28 mm RMS
// where parts go with the deployed mock cell's arm, 0.16 to 0.6 mm with other seeds' arms.
// Nothing else in the cell measures positions without the same arm (the laser is on it too).
//
// Frames and units: `base` is the robot base (z up); the table plane is z = table_height_mm in
// base. Pixels are (u, v) = (column, row) with the centre of the top-left pixel at (0, 0), as
// the cameras render. Millimetres and radians. `T_a_b` is the pose of frame b in frame a; the
// camera frame follows OpenCV (+z along the optical axis, +x right, +y down in the image).
//
// Threading: free functions and const methods, safe from any thread.

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core/mat.hpp>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::vision {

// ---------------------------------------------------------------------------------------------
// The calibration target: the tool tip seen from above.

/// Why DetectOverheadTip() found no tip.
enum class OverheadTipFailure {
  kNone,
  kInvalidImage,      ///< Empty, not CV_8UC1, or the background differs in size or type.
  kNoTool,            ///< Nothing tool-like differs from the background.
  kAmbiguous,         ///< More than one tool-like region.
  kAtImageBorder,     ///< The tool's region touches the image border (the tip may be cut).
  kNoApex,            ///< The region has no pointed end (seen end-on, or not the tool).
  kTooFewEdgePoints,  ///< Too little of the shaft's outlines or of the cone to fit.
  kPoorEdgeFit,       ///< The outlines or the cone do not fit the tool's shape.
  kNotIsolated,       ///< Something else changed right beside the tool (its shadow).
};
const char* ToString(OverheadTipFailure failure);

struct OverheadTipDetectorSettings {
  /// Gaussian smoothing of |image - background| for finding the tool's region [px].
  double segmentation_sigma_px = 1.5;
  /// Smallest |image - background| of the smoothed difference that counts as changed
  /// [grey levels]: ten times the noise of the smoothed difference of two frames with 2 grey
  /// levels of noise each; the tool's side facing the lamp differs from the table by about 10.
  double min_contrast = 6.0;
  /// Gaussian smoothing of image - background for the outlines' edge points [px], and the
  /// smallest gradient an edge point needs there [grey levels per px] (the noise's is 0.5).
  double edge_sigma_px = 1.0;
  double min_edge_gradient = 1.5;
  /// |image - background| beside the tool that counts as something else changed
  /// [grey levels] (see max_surround_fraction).
  double surround_contrast = 15.0;
  /// Region size range of the tool [px]. The default tool (8 mm x 72 mm) level covers some
  /// 1500 px at 0.7 mm per pixel.
  int min_area_px = 60;
  int max_area_px = 50000;
  /// A region, or a band 2 px inside one of the tool's outlines, whose median image /
  /// background ratio is below this is shadow (the lamp's ambient share lights a shadowed
  /// surface: some 0.15 of its lit grey level); the tool is that dark only at its rim.
  double max_shadow_ratio = 0.3;
  /// Smallest ratio of the region's length to its width (principal standard deviations).
  double min_elongation = 2.5;
  /// Stations along the axis where the cone's cross-sections are summed [px].
  double station_step_px = 0.5;
  /// The cone's ramp is fitted this far from the cone-shaft join and from the apex, where blur
  /// rounds it [px].
  double cone_join_margin_px = 1.5;
  double apex_margin_px = 1.5;
  /// Fewest edge points on each of the shaft's outlines (the default tool's shaft is some 60 px
  /// long in the mock cell's view).
  int min_outline_points = 20;
  /// Range of the cone's length over the shaft's width in the image: the default tool (12 mm
  /// cone, 8 mm shaft) seen at an angle a to its axis shows 1.5 sin(a); level, as
  /// PlanOverheadPresentations holds it, 1.3 to 1.5 over the view. A region outside it is not
  /// the tool alone.
  double min_cone_ratio = 0.9;
  double max_cone_ratio = 1.9;
  /// Largest one-sigma uncertainty of the apex along the axis [px].
  double max_sigma_along_px = 1.0;
  /// Largest fraction of the tool's surroundings (bands 2 to 3 px outside its outlines, and
  /// ahead of the apex) that may differ from the background by more than surround_contrast.
  double max_surround_fraction = 0.03;
  /// Pixels from the image border the tool's region must keep [px].
  int border_margin_px = 2;
};

struct OverheadTipDetection {
  bool ok() const { return failure == OverheadTipFailure::kNone; }

  /// The apex (the tool tip), sub-pixel [px].
  Eigen::Vector2d tip_px = Eigen::Vector2d::Zero();
  /// Unit image direction of the projected tool axis, towards the tip: the midline of the
  /// shaft's two outlines.
  Eigen::Vector2d axis_direction = Eigen::Vector2d::UnitX();
  /// Shaft width in the image [px].
  double shaft_width_px = 0.0;
  /// Scatter of the cone's cross-section sums about their ramp, as a position along the axis
  /// [px].
  double cone_rms_px = 0.0;
  /// From the cone-shaft join to the apex, along the axis [px].
  double cone_length_px = 0.0;
  /// One-sigma uncertainty of the tip along and across the axis, from the fits [px]. The axis
  /// comes from the long shaft, so across is the better-known direction.
  double sigma_along_px = 0.0;
  double sigma_across_px = 0.0;
  double tip_sigma_px = 0.0;  ///< hypot of the two.
  /// The tip's covariance for the fit (OverheadObservation::covariance_px2) [px^2]: the two
  /// sigmas along and across the axis, inflated to what the mock cell's renders show (some
  /// 0.8 px along, 0.1 px across), with floors of 0.6 and 0.1 px.
  Eigen::Matrix2d covariance_px2 = Eigen::Matrix2d::Identity();
  /// Cross-sections of the cone fitted.
  int cone_stations = 0;
  /// The tool region's size [px].
  int area_px = 0;
  OverheadTipFailure failure = OverheadTipFailure::kNone;
  std::string message;  ///< Why it failed, with the figures; empty when ok.
};

/// Finds the tool's tip (its cone's apex) in an overhead `image`, given a `background` image of
/// the same scene without the tool (and without its shadow); both CV_8UC1, the same size. The
/// tool must show side-on or obliquely (not end-on), whole and apart from its shadow.
///
/// Method: the region that differs from the background (shadows, by their darkness, left out);
/// its principal axis and the end that tapers (the cone); sub-pixel edge points of the
/// difference (non-maximum suppression with a parabola); the shaft's two outlines as lines, whose
/// midline is the projected axis; along that axis, the cone's contrast summed across it, which
/// falls linearly to zero at the apex whatever the shading (every cross-section of a cone is the
/// same picture scaled), fitted and extrapolated. Refuses the presentation when something else (the
/// shadow) changes right beside the tool, or the shape is not the tool's.
///
/// Never throws for bad images: returns the failure with a message. Throws
/// std::invalid_argument for settings out of range (non-positive sizes or thresholds).
OverheadTipDetection DetectOverheadTip(const cv::Mat& image, const cv::Mat& background,
                                       const OverheadTipDetectorSettings& settings = {});

// ---------------------------------------------------------------------------------------------
// Where to present the tool.

struct OverheadPresentationSettings {
  /// Grid of tip positions in base [mm]: x and y from min to max in steps (the last point at or
  /// below max), one layer per height. The default covers the overhead camera's view of the
  /// mock cell's table that the TX60 reaches with the tool held level.
  double x_min_mm = 250.0;
  double x_max_mm = 750.0;
  double y_min_mm = -400.0;
  double y_max_mm = 400.0;
  double step_mm = 100.0;
  /// Tip heights above the table plane [mm]: at least two (the model needs depth), well above
  /// anything on the table (the default part is 48 mm tall), since the higher the tool the
  /// further its shadow falls from it in the image.
  std::vector<double> heights_mm = {100.0, 250.0};
  /// Plan distance from the base's z axis the arm reaches with the level tool [mm].
  double min_reach_mm = 200.0;
  double max_reach_mm = 700.0;
  /// Tilt of the tool's axis from pointing straight down [rad]: pi/2, level, shows the whole
  /// tool side-on (the long shaft gives the axis, the cone its apex), with nothing of the arm
  /// above the tip.
  double tilt_rad = 0.5 * kPi;
  /// Each grid point is presented once per azimuth: the tip points away from the base's z axis
  /// turned by these angles about the vertical [rad]. Two azimuths 90 deg apart make the two
  /// projected axes, which the detector measures best, cross at the tip.
  std::vector<double> azimuth_offsets_rad = {0.25 * kPi, -0.25 * kPi};
  /// Layers alternate this offset of x and y [mm], so the layers' points do not lie on the
  /// same vertical lines.
  double layer_offset_mm = 50.0;
  /// The table plane's height in base [mm].
  double table_height_mm = 0.0;
};

struct OverheadPresentation {
  Pose T_base_tool;  ///< Where the tool tip goes (its z axis pointing out of the tip).
  int point = 0;     ///< Grid point index: presentations of one point share the tip position.
};

/// The tool poses to present, point by point, layer by layer. The cell skips the ones it cannot
/// reach (Robot::CheckReachable) and the ones where no tip is detected (out of view, the shadow
/// beside the tool). Throws std::invalid_argument for settings that give no pose or are not
/// finite.
std::vector<OverheadPresentation> PlanOverheadPresentations(
    const OverheadPresentationSettings& settings = {});

// ---------------------------------------------------------------------------------------------
// The camera model and its fit.

/// A pinhole camera with radial distortion (OpenCV's k1, k2) posed in the base frame, and the
/// table plane. Valid over the image it was calibrated on; beyond the radius where the distortion
/// polynomial stops being monotonic, pixels have no ray.
struct OverheadCameraModel {
  int width = 0;  ///< Image size [px].
  int height = 0;
  double fx = 0.0;  ///< [px]
  double fy = 0.0;
  double cx = 0.0;
  double cy = 0.0;
  double k1 = 0.0;  ///< x_d = x (1 + k1 r^2 + k2 r^4), x = X / Z in the camera frame.
  double k2 = 0.0;
  Eigen::Isometry3d T_camera_base = Eigen::Isometry3d::Identity();
  double table_height_mm = 0.0;  ///< The table plane z = table_height_mm in base.

  /// The camera's optical centre in base [mm].
  Eigen::Vector3d CameraCentre() const;
  /// Pixel of a point in base; nullopt behind the camera.
  std::optional<Eigen::Vector2d> Project(const Eigen::Vector3d& p_base) const;
  /// Unit direction (base) of the ray through `pixel` from CameraCentre(); nullopt when the
  /// pixel is not finite or beyond the distortion's monotonic range.
  std::optional<Eigen::Vector3d> PixelRay(const Eigen::Vector2d& pixel) const;
  /// The point (base) where the pixel's ray meets the horizontal plane z = plane_height_mm (for
  /// outlines at a part's top height); nullopt when it has no ray or meets the plane behind the
  /// camera or not at all.
  std::optional<Eigen::Vector3d> PixelToPlane(const Eigen::Vector2d& pixel,
                                              double plane_height_mm) const;
  /// Base-frame (x, y) where the pixel's ray meets the table plane. Throws
  /// std::invalid_argument (with the pixel) when it has none (see PixelToPlane).
  Eigen::Vector2d PixelToTable(const Eigen::Vector2d& pixel) const;
  /// Pixel of the table point (x, y) in base. Throws std::invalid_argument when it is behind
  /// the camera.
  Eigen::Vector2d TableToPixel(const Eigen::Vector2d& xy_base) const;

  /// Throws std::invalid_argument naming the field unless the sizes and focal lengths are
  /// positive and everything is finite.
  void Validate() const;
  /// A compact little-endian blob (172 bytes: magic "OVCM", version 1, the image size, the 19
  /// doubles fx fy cx cy k1 k2, T_camera_base's rotation row by row and translation,
  /// table_height_mm, and an FNV-1a checksum), exact: every double is kept bit for bit. Throws
  /// like Validate().
  std::vector<std::uint8_t> Serialize() const;
  /// Throws std::invalid_argument for a blob of the wrong size, magic, version or checksum, or
  /// with invalid values (Validate(), a rotation off orthonormal by more than 1e-9).
  static OverheadCameraModel Deserialize(std::span<const std::uint8_t> blob);
};

/// One correspondence: where the camera saw a point, and where the point is in base.
struct OverheadObservation {
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();       ///< [px]
  Eigen::Vector3d point_base = Eigen::Vector3d::Zero();  ///< [mm]
  /// The pixel's uncertainty [px^2], symmetric positive definite; the fit weighs residuals by
  /// its inverse. A detected tip's (OverheadTipDetection::covariance_px2) is long along the
  /// tool's axis and thin across it.
  Eigen::Matrix2d covariance_px2 = Eigen::Matrix2d::Identity();
};

struct OverheadFitSettings {
  int image_width = 1280;  ///< [px] of the images the observations come from.
  int image_height = 1024;
  /// The table plane's height in base [mm]. The fit does not move it: a robot cell knows it
  /// from the tool touching the table, or the laser measuring it.
  double table_height_mm = 0.0;
  /// Fewest observations (the model has 12 parameters).
  int min_observations = 16;
  /// The points' thinnest principal extent (standard deviation) must reach this [mm]: points
  /// in one plane do not tell the camera's depth apart from its focal length.
  double min_depth_extent_mm = 20.0;
  /// Largest condition number of the normalised linear (DLT) system (largest over smallest
  /// non-null singular value).
  double max_condition_number = 1e6;
  bool fit_k2 = true;          ///< false: k2 = 0.
  bool square_pixels = false;  ///< true: fx = fy.
  int max_iterations = 100;    ///< Levenberg-Marquardt iterations per round.
  /// Converged when a step lowers the cost by less than this fraction.
  double relative_tolerance = 1e-12;
  /// One-sigma uncertainty of the points' positions, each axis [mm]; the fit adds it, seen
  /// through the model, to every pixel's covariance. 0.05: a calibrated tool tip on an arm at
  /// its true pose. Nominal arm poses carry the arm's error, which on the mock cell differs by
  /// 0.3 to 0.9 mm between the two configurations of one planned point: use about 0.3 there.
  double point_sigma_mm = 0.05;
  /// After a round, observations whose normalised residual sqrt(r' C^-1 r) exceeds
  /// outlier_sigmas times the RMS per axis (or 1, whichever is larger) are left out and the
  /// model refitted, up to outlier_rounds times.
  double outlier_sigmas = 4.0;
  int outlier_rounds = 3;
  /// Largest acceptable RMS normalised residual of the inliers, per axis (1 when the
  /// covariances are right).
  double max_rms_normalised = 2.0;
};

enum class OverheadFitFailure {
  kNone,
  kInvalidInput,      ///< A non-finite value or settings out of range.
  kTooFewPoints,      ///< Fewer than min_observations (inliers, after outlier removal).
  kDegenerate,        ///< Coplanar or collinear points, or an ill-conditioned linear system.
  kNotConverged,      ///< The refinement did not converge.
  kResidualTooLarge,  ///< The RMS normalised residual exceeds max_rms_normalised.
};
const char* ToString(OverheadFitFailure failure);

struct OverheadPointResidual {
  /// Observed minus projected pixel [px].
  Eigen::Vector2d pixel_px = Eigen::Vector2d::Zero();
  /// The observed pixel's ray met at the point's height, minus the point, in plan (x, y) [mm].
  Eigen::Vector2d plane_mm = Eigen::Vector2d::Zero();
  /// The pixel residual normalised by the observation's covariance: sqrt(r' C^-1 r).
  double normalised = 0.0;
  bool inlier = true;
};

struct OverheadCalibrationResult {
  bool ok() const { return failure == OverheadFitFailure::kNone; }

  /// Meaningful when ok(), and for kNotConverged and kResidualTooLarge (for diagnosis).
  OverheadCameraModel model;
  double rms_px = 0.0;  ///< RMS reprojection residual of the inliers [px].
  /// RMS normalised residual per axis (about 1 when the covariances are right).
  double rms_normalised = 0.0;
  double max_px = 0.0;
  /// The same in plan at the points' heights [mm]; like rms_px it includes the detector's
  /// scatter along the tool's axis (some 0.5 mm), not only the model's error.
  double rms_mm = 0.0;
  double max_mm = 0.0;
  /// One per observation, in input order.
  std::vector<OverheadPointResidual> residuals;
  int num_inliers = 0;
  /// The covariance of the table point (x, y in base) the image centre maps to, from the fit's
  /// parameter covariance [mm^2]: what the points' scatter leaves uncertain, not the arm's
  /// common offset. Zero unless ok().
  Eigen::Matrix2d centre_table_covariance_mm2 = Eigen::Matrix2d::Zero();
  double condition_number = 0.0;  ///< Of the normalised linear (DLT) system.
  bool converged = false;
  int iterations = 0;  ///< Levenberg-Marquardt iterations, all rounds.
  OverheadFitFailure failure = OverheadFitFailure::kNone;
  std::string message;  ///< Why it failed, with the figures; empty when ok.
};

/// Fits the overhead camera to pixel <-> base-frame point correspondences at several heights:
/// a linear estimate of the 3x4 projection (DLT on normalised coordinates), decomposed into
/// intrinsics and pose, then Levenberg-Marquardt on the reprojection error with radial
/// distortion, leaving out outliers. Does not throw for bad input: returns the failure.
OverheadCalibrationResult FitOverheadCamera(const std::vector<OverheadObservation>& observations,
                                            const OverheadFitSettings& settings = {});

}  // namespace cellsrv::vision
