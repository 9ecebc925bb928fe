#pragma once

// Reference parts: the taught part that new parts are localised against.
//
// SQL: reference_parts holds the part frame as taught in the columns x_mm, y_mm, z_mm, qw, qx,
// qy, qz (T_base_part); parts stored before schema version 4 read back with the identity and no
// silhouette.

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::storage {

struct ReferencePart {
  std::string id;  ///< Resource id, [a-z][a-z0-9-]{0,62}.
  std::string display_name;
  /// The key areas the laser scans to refine the pose, as a JSON document (the localisation
  /// code owns its structure). Must be valid JSON.
  std::string key_areas_json;
  /// The reference scans of the key areas, as the localisation code serialises them.
  Blob reference_scans;
  /// The overhead camera's image of the reference part: a PNG file, or empty if none was taken.
  Blob template_png;
  /// The 2D reference for the overhead camera (its silhouette) as a JSON document the
  /// localisation code owns; empty if none was taken. Must be empty or valid JSON.
  std::string silhouette_json;
  /// The sample part's frame in the robot base frame when the reference was taught (mm, unit
  /// quaternion). Reads back exactly, except that a -0.0 reads back as 0.0 (SQLite REAL
  /// columns).
  Pose T_base_part;
  /// The calibrations the scans and template were taken with. Each must exist; returned sorted.
  std::vector<std::string> calibration_ids;
  /// What made it, normally the operation name. Required.
  std::string produced_by;
  /// [us since the Unix epoch, UTC] 0 on Create means "now".
  std::int64_t create_time_us = 0;
};

/// Reference parts stored in a Database. Same threading as the Database, which must outlive it.
/// Get and List return the blobs in full.
class ReferencePartRepository {
 public:
  explicit ReferencePartRepository(Database& db) : db_(db) {}

  /// "referenceParts/{id}".
  static std::string ResourceName(std::string_view id);

  /// Stores a new reference part and returns it as stored. In the same transaction, attaches
  /// the paths `attach_path_ids` to it (sets their reference_part_id): the paths taught on the
  /// part before it was stored. Nothing is written if any part fails.
  /// @throws InvalidArgumentError for a bad or repeated id (field "calibration_ids[i]" or
  ///   "attach_path_ids[i]" in the lists), invalid JSON, a template that is not PNG, a
  ///   non-finite or non-unit T_base_part or an empty produced_by.
  /// @throws NotFoundError if a calibration in calibration_ids or a path in attach_path_ids
  ///   does not exist.
  /// @throws FailedPreconditionError if a path in attach_path_ids has a reference part already.
  /// @throws AlreadyExistsError if the id is taken.
  ReferencePart Create(const ReferencePart& reference_part,
                       std::span<const std::string> attach_path_ids = {});

  /// @throws NotFoundError if there is no such reference part.
  ReferencePart Get(const std::string& id);

  /// Reference parts ordered by (create_time_us, id).
  /// @throws InvalidArgumentError for a negative page_size or a bad page_token.
  Page<ReferencePart> List(const PageRequest& request);

  /// @throws NotFoundError if there is no such reference part.
  /// @throws FailedPreconditionError if a path was taught on it or a part was localised
  ///   against it.
  void Delete(const std::string& id);

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
