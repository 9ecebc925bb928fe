#pragma once

// Table backgrounds: the overhead camera's images of the empty table, against which the 2D
// coarse pose tells a part from the table. The newest is the one in use; older ones stay for
// traceability until deleted.
//
// SQL: table_backgrounds holds the image as a PNG BLOB and the overhead calibration active when
// it was taken.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::storage {

struct TableBackground {
  std::string id;  ///< Resource id, [a-z][a-z0-9-]{0,62}.
  Blob image_png;  ///< The image, a PNG file. Required.
  /// The overhead calibration active when it was taken. Required; must exist.
  std::string calibration_id;
  /// What made it, normally the operation name. Required.
  std::string produced_by;
  /// [us since the Unix epoch, UTC] 0 on Create means "now".
  std::int64_t create_time_us = 0;
};

/// Table backgrounds stored in a Database. Same threading as the Database, which must outlive
/// it.
class TableBackgroundRepository {
 public:
  explicit TableBackgroundRepository(Database& db) : db_(db) {}

  /// "tableBackgrounds/{id}".
  static std::string ResourceName(std::string_view id);

  /// Stores a new background and returns it as stored.
  /// @throws InvalidArgumentError for a bad id or calibration_id, an image that is not PNG or
  ///   an empty produced_by.
  /// @throws NotFoundError if the calibration does not exist.
  /// @throws AlreadyExistsError if the id is taken.
  TableBackground Create(const TableBackground& background);

  /// @throws NotFoundError if there is no such background.
  TableBackground Get(const std::string& id);

  /// The newest background (by create_time_us, then id), if any.
  std::optional<TableBackground> Newest();

  /// @throws NotFoundError if there is no such background.
  void Delete(const std::string& id);

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
