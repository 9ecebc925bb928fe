#include "cellsrv/storage/errors.h"

#include <sqlite3.h>

#include <fmt/format.h>

namespace cellsrv::storage {

SchemaVersionError::SchemaVersionError(const std::string& path, int file_version,
                                       int supported_version)
    : FailedPreconditionError(
          path, fmt::format("database '{}' has schema version {}, newer than version {}, the "
                            "newest this build supports; open it with a newer cell server",
                            path, file_version, supported_version)),
      file_version_(file_version),
      supported_version_(supported_version) {}

bool DatabaseError::busy() const {
  const int primary = sqlite_code_ & 0xff;
  return primary == SQLITE_BUSY || primary == SQLITE_LOCKED;
}

}  // namespace cellsrv::storage
