#pragma once

// Reference parts: the taught part that new parts are localised against.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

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
  /// The overhead camera's 2D template: a PNG file, or empty if none was taken yet.
  Blob template_png;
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

  /// Stores a new reference part and returns it as stored.
  /// @throws InvalidArgumentError for a bad or repeated id, invalid JSON, a template that is
  ///   not PNG or an empty produced_by.
  /// @throws NotFoundError if a calibration in calibration_ids does not exist.
  /// @throws AlreadyExistsError if the id is taken.
  ReferencePart Create(const ReferencePart& reference_part);

  /// @throws NotFoundError if there is no such reference part.
  ReferencePart Get(const std::string& id);

  /// Reference parts ordered by (create_time_us, id).
  /// @throws InvalidArgumentError for a negative page_size or a bad page_token.
  Page<ReferencePart> List(const PageRequest& request);

  /// @throws NotFoundError if there is no such reference part.
  /// @throws FailedPreconditionError if a path was taught on it.
  void Delete(const std::string& id);

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
