#pragma once

// The 2D coarse pose of a part on the table from the overhead camera (docs/localisation.md): the
// part's silhouette (what differs from an image of the empty table), mapped through the overhead
// camera's model onto a horizontal plane, matched to the reference part's silhouette over a full
// turn about Z. Pure functions; millimetres and radians, base frame.

#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "cellsrv/vision/overhead_calibration.h"

namespace cellsrv::vision {

struct SilhouetteSettings {
  int difference_threshold = 30;  ///< Grey levels from the background that are the part.
  int min_area_px = 400;          ///< Smaller regions are noise.
  /// A second region at least this fraction of the largest's area is a second part.
  double second_part_fraction = 0.2;
  double coarse_step_rad = 0.5 * 3.14159265358979323846 / 180.0;  ///< Of the full-turn search.
  /// Another orientation (more than symmetry_separation_rad away) matching within this of the
  /// best [mm of mean outline distance] makes the part symmetric for the camera.
  double symmetry_margin_mm = 0.3;
  double symmetry_separation_rad = 10.0 * 3.14159265358979323846 / 180.0;
  int refine_iterations = 60;  ///< Of the 2D point-to-point refinement.
  /// The match is poor when the mean outline distance exceeds this [mm].
  double max_mean_distance_mm = 2.0;
};

/// The reference silhouette: its outline in the part frame (x, y) [mm], on the plane it was
/// mapped to.
struct PartSilhouette {
  std::vector<Eigen::Vector2d> outline_part_mm;
  Eigen::Vector2d centroid_part_mm = Eigen::Vector2d::Zero();
  double area_mm2 = 0.0;
  double plane_height_mm = 0.0;  ///< Base z of the plane the outline lies on (the part's top).
  /// Another orientation matches it about as well (LearnSilhouette locates its own image): the
  /// camera cannot tell the two apart.
  bool symmetric = false;
  double symmetric_yaw_rad = 0.0;  ///< That orientation, relative to the part frame's.
};

/// The reference silhouette as a JSON document ({"version": 1, ...}), every double kept bit for
/// bit; and back. SilhouetteFromJson throws std::invalid_argument naming what is wrong.
std::string SilhouetteToJson(const PartSilhouette& silhouette);
PartSilhouette SilhouetteFromJson(std::string_view json);

enum class SilhouetteFailure {
  kNone,
  kInvalidInput,  ///< Images empty, of different sizes or types.
  kNoPart,        ///< Nothing differs from the background by enough.
  kSeveralParts,  ///< More than one region the size of a part.
  kOutOfView,     ///< The region touches the image border.
  kPoorMatch,     ///< The best orientation's outline distance exceeds the limit.
};
const char* ToString(SilhouetteFailure failure);

struct SilhouetteLocateResult {
  bool ok() const { return failure == SilhouetteFailure::kNone; }
  Eigen::Vector2d xy_mm = Eigen::Vector2d::Zero();  ///< The part frame's origin, base.
  double yaw_rad = 0.0;                             ///< About base Z, in (-pi, pi].
  double mean_distance_mm = 0.0;   ///< Of the reference outline to the seen one, at the pose.
  double score = 0.0;              ///< 1 / (1 + mean_distance_mm): 1 is a perfect match.
  bool symmetric = false;          ///< Another orientation matches about as well.
  double symmetric_yaw_rad = 0.0;  ///< That orientation, when symmetric.
  int regions = 0;                 ///< Regions of a part's size seen.
  SilhouetteFailure failure = SilhouetteFailure::kNone;
  std::string message;
};

/// The outline pixels of the one part in view (what differs from the background), or the
/// failure. `regions` gets the count of part-sized regions.
SilhouetteFailure SeenOutline(const cv::Mat& image, const cv::Mat& background,
                              const SilhouetteSettings& settings,
                              std::vector<cv::Point>* outline_px, int* regions,
                              std::string* message);
/// The outline pixels on the plane z = plane_height_mm (base x, y) through the camera's model;
/// pixels whose ray does not meet it are left out.
std::vector<Eigen::Vector2d> OutlineOnPlane(const std::vector<cv::Point>& outline_px,
                                            const OverheadCameraModel& camera,
                                            double plane_height_mm);

/// Learns the reference silhouette from an image of the reference part at a known pose (x, y and
/// yaw of its frame in base), and whether it is symmetric (its own image located against it).
/// Throws std::invalid_argument with the failure's message.
PartSilhouette LearnSilhouette(const cv::Mat& image, const cv::Mat& background,
                               const OverheadCameraModel& camera, double plane_height_mm,
                               const Eigen::Vector2d& xy_mm, double yaw_rad,
                               const SilhouetteSettings& settings = {});

/// Locates the part: a full turn of orientations at coarse_step_rad, then a 2D point-to-point
/// refinement of the best. Never throws for bad images.
SilhouetteLocateResult LocateSilhouette(const cv::Mat& image, const cv::Mat& background,
                                        const OverheadCameraModel& camera,
                                        const PartSilhouette& reference,
                                        const SilhouetteSettings& settings = {});

}  // namespace cellsrv::vision
