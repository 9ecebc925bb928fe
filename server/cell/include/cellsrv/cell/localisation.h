#pragma once

// Part localisation's requests and results in the core's units (mm, rad), docs/localisation.md:
// reference parts (the sample part's frame, its key areas and their laser scans, and its
// silhouette for the overhead camera, kept in storage), the table background the silhouettes
// are told from, and the localisation of a new part (its coarse pose, the rescans of the key
// areas moved by it, the registration, the quality gate, the stored record). The algorithms are
// server/localisation's; the Cell plans, scans, stores and loads.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/localisation/fit_quality.h"
#include "cellsrv/localisation/icp.h"
#include "cellsrv/localisation/key_areas.h"
#include "cellsrv/storage/localisation_repository.h"
#include "cellsrv/storage/reference_part_repository.h"
#include "cellsrv/storage/table_background_repository.h"
#include "cellsrv/vision/part_silhouette.h"

namespace cellsrv {

/// Teaching a reference part: the sample part, in place where its paths were taught, gets a part
/// frame and 2 to 4 key areas, which the laser scans (paired scans) into the reference scans.
struct ReferencePartRequest {
  std::string reference_part_id;  ///< Empty: generated ("part-YYYYMMDD-HHMMSS[-N]").
  std::string display_name;
  /// Paths taught on this part (each without a reference part yet): they are linked to it, and
  /// the first one gives the defaults below. Required unless both defaults are given.
  std::vector<std::string> path_ids;
  /// The part frame in base; unset: localisation::DefaultPartFrame of the first path.
  std::optional<Pose> T_base_part;
  /// In the part frame; empty: localisation::DefaultKeyAreas along the first path. 2 to 4.
  std::vector<localisation::KeyArea> key_areas;
  double sweep_speed_mm_per_s = 20.0;  ///< [1, 100]; the rate is speed / each area's spacing.
};

/// One key area as scanned.
struct KeyAreaScan {
  std::string key_area;
  std::int64_t profiles = 0;
  std::int64_t unpaired = 0;  ///< Profiles whose latched pose never came (left out).
  std::int64_t points = 0;    ///< Valid points kept.
};

struct ReferencePartResult {
  storage::ReferencePart reference_part;  ///< As stored (T_base_part included).
  /// The 2D reference, when an overhead calibration and a table background were there.
  std::optional<vision::PartSilhouette> silhouette;
  std::vector<localisation::KeyArea> key_areas;
  std::vector<KeyAreaScan> scans;
  std::vector<std::string> linked_path_ids;
  /// The reference scans' registration conditioning against themselves: weakest and strongest
  /// eigenvalue of the point-to-plane normal matrix (rotations scaled by the radius).
  bool degenerate = false;
  double condition = 0.0;  ///< Weakest / strongest.
  double cell_time_s = 0.0;
};

/// A reference part as stored, with its parsed key areas (and, from Get, its scans).
struct ReferencePartRecord {
  storage::ReferencePart stored;
  std::vector<localisation::KeyArea> key_areas;
  std::optional<vision::PartSilhouette> silhouette;  ///< Parsed from stored.silhouette_json.
};

/// The overhead camera's image of the empty table, as stored.
struct TableBackgroundResult {
  storage::TableBackground background;
  int width_px = 0;
  int height_px = 0;
  double cell_time_s = 0.0;
};

/// The quality gate of a localisation: a poor match ends the operation FAILED_PRECONDITION with
/// the figures, and nothing is stored.
struct LocalisationGate {
  double max_rms_mm = 0.08;               ///< Point-to-plane residual of the inliers, (0, 10].
  double min_inlier_fraction = 0.5;       ///< Of the samples, [0, 1].
  double min_area_inlier_fraction = 0.6;  ///< Of each key area's points, [0, 1].
  /// The weakest direction against the strongest (the registration's normal matrix), (0, 1).
  double min_condition = 1e-3;
};

enum class CoarseSource {
  kGiven,           ///< The request's coarse pose (an MES that knows it, a test).
  kOverheadCamera,  ///< The overhead camera's 2D pose of the part.
};
const char* ToString(CoarseSource source);  ///< "given", "overhead_camera".

struct LocaliseRequest {
  std::string localisation_id;    ///< Empty: generated ("loc-YYYYMMDD-HHMMSS[-N]").
  std::string reference_part_id;  ///< Required.
  /// Where the part's frame is believed to be (X, Y and the rotation about Z matter; the fine
  /// localisation takes the tilt from the scans); unset: the overhead camera.
  std::optional<Pose> coarse_T_base_part;
  LocalisationGate gate;
  /// The key areas are scanned again from the first round's pose when it corrected the coarse
  /// pose by more than this at the areas [mm], so that the rescans see what the reference saw.
  double rescan_threshold_mm = 0.3;
  int max_rounds = 2;                  ///< [1, 4].
  double sweep_speed_mm_per_s = 20.0;  ///< [1, 100].
};

struct LocalisationRound {
  Eigen::Isometry3d start_T_base_part = Eigen::Isometry3d::Identity();
  localisation::IcpResult registration;  ///< T_reference_moving is T_part_base.
  std::vector<KeyAreaScan> scans;
  double correction_mm = 0.0;  ///< Largest move of a key area's centre from the start.
};

/// The overhead camera's coarse pose of the part.
struct CoarseLocation {
  Eigen::Isometry3d T_base_part = Eigen::Isometry3d::Identity();
  double score = 0.0;      ///< 1 / (1 + mean outline distance [mm]).
  bool symmetric = false;  ///< The other orientation is in `alternative`.
  Eigen::Isometry3d alternative = Eigen::Isometry3d::Identity();
  double mean_distance_mm = 0.0;
};

struct LocaliseResult {
  storage::Localisation localisation;  ///< As stored.
  Eigen::Isometry3d T_base_part = Eigen::Isometry3d::Identity();
  /// From the overhead camera (unset for a given coarse pose).
  std::optional<CoarseLocation> coarse;
  /// Coarse orientations the fine localisation started from (2 for a symmetric silhouette whose
  /// first orientation failed the gate).
  int orientations_tried = 1;
  std::vector<LocalisationRound> rounds;
  std::vector<localisation::AreaFit> area_fits;  ///< Of the last round.
  double cell_time_s = 0.0;
};

}  // namespace cellsrv
