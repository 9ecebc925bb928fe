#pragma once

// Localisations: where a new part was found, against which reference part, how well, and from
// which coarse pose.
//
// SQL: `localisations` holds one row per localisation: the pose found in x_mm, y_mm, z_mm, qw,
// qx, qy, qz, the coarse pose in coarse_x_mm ... coarse_qz, and the quality figures as columns,
// so "localisations of part X with rms_mm above 0.05" is plain SQL. localisation_calibrations
// links each to the calibrations it used, and runs.localisation_id names the localisation a run
// was moved by.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::storage {

/// Localisation::coarse_source when the coarse pose came from the overhead camera (2D).
inline constexpr std::string_view kCoarseSourceOverheadCamera = "overhead_camera";
/// Localisation::coarse_source when the coarse pose was given by the caller.
inline constexpr std::string_view kCoarseSourceGiven = "given";

/// One fine localisation of a part. Records are immutable. Poses and figures read back exactly,
/// except that a -0.0 reads back as 0.0 (SQLite REAL columns).
struct Localisation {
  std::string id;  ///< Resource id, [a-z][a-z0-9-]{0,62}.
  /// The reference part the part was localised against. Required; must exist.
  std::string reference_part_id;
  /// The pose found for the new part's frame, in the robot base frame (mm, unit quaternion).
  Pose T_base_part;
  /// Where the fine localisation started: the overhead camera's 2D pose or the given coarse
  /// pose (mm, unit quaternion).
  Pose coarse_T_base_part;
  /// Where coarse_T_base_part came from: kCoarseSourceOverheadCamera or kCoarseSourceGiven.
  std::string coarse_source;
  /// The overhead camera's match score, in [0, 1]; 0 for a given coarse pose.
  double coarse_score = 0.0;
  /// True if the silhouette was symmetric for the overhead camera.
  bool coarse_symmetric = false;
  /// [mm] RMS distance of the registration's inlier pairs; finite, >= 0.
  double rms_mm = 0.0;
  /// Inlier pairs over all pairs; in [0, 1].
  double inlier_fraction = 0.0;
  /// Iterations run; >= 0.
  std::int64_t iterations = 0;
  bool converged = false;
  /// True if the scans left a direction of the pose unconstrained.
  bool degenerate = false;
  /// Smallest over largest eigenvalue of the registration's normal matrix; finite, >= 0.
  double condition = 0.0;
  /// [mm] Distance between the positions of T_base_part and coarse_T_base_part; finite, >= 0.
  double translation_correction_mm = 0.0;
  /// [rad] Angle between the orientations of T_base_part and coarse_T_base_part; finite, >= 0.
  double rotation_correction_rad = 0.0;
  /// The new part's key-area scans, as the localisation code serialises them; may be empty.
  Blob scans;
  /// The calibrations in force (laser, overhead camera). Each must exist; returned sorted.
  std::vector<std::string> calibration_ids;
  /// What made it, normally the operation name. Required.
  std::string produced_by;
  /// [us since the Unix epoch, UTC] 0 on Create means "now".
  std::int64_t create_time_us = 0;
};

/// Localisations stored in a Database. Same threading as the Database, which must outlive it.
/// Get and List return the scans in full.
class LocalisationRepository {
 public:
  explicit LocalisationRepository(Database& db) : db_(db) {}

  /// "localisations/{id}".
  static std::string ResourceName(std::string_view id);

  /// Stores a new localisation with its calibration links in one transaction and returns it as
  /// stored. Everything is validated before anything is written.
  /// @throws InvalidArgumentError naming the field for a bad or repeated id
  ///   ("calibration_ids[i]" in the list), a bad reference_part_id, a non-finite or non-unit
  ///   T_base_part or coarse_T_base_part, a coarse_source other than the two, a non-finite
  ///   figure, a coarse_score outside [0, 1], a negative rms_mm, condition,
  ///   translation_correction_mm or rotation_correction_rad, an inlier_fraction outside [0, 1],
  ///   negative iterations or an empty produced_by.
  /// @throws NotFoundError if the reference part or a calibration does not exist.
  /// @throws AlreadyExistsError if the id is taken.
  Localisation Create(const Localisation& localisation);

  /// @throws NotFoundError if there is no such localisation.
  Localisation Get(const std::string& id);

  /// Localisations ordered by (create_time_us, id), of one reference part only unless
  /// `reference_part_id` is empty.
  /// @throws InvalidArgumentError for a negative page_size, a bad page_token or a bad
  ///   reference_part_id.
  Page<Localisation> List(const PageRequest& request, const std::string& reference_part_id = {});

  /// Deletes the localisation and its calibration links.
  /// @throws NotFoundError if there is no such localisation.
  /// @throws FailedPreconditionError if a run was moved by it (runs must stay traceable).
  void Delete(const std::string& id);

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
