#pragma once

// The exceptions the storage library throws. The server maps each to one gRPC status code
// (noted per class); every one derives from StorageError and so from std::runtime_error.
// Messages name the offending field, value or resource so they can be shown to a user as is.

#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>

namespace cellsrv::storage {

/// Base of every exception the storage library throws.
class StorageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// An argument is malformed: a bad resource id, a non-finite pose, a bad page token.
/// gRPC: INVALID_ARGUMENT. `field()` is the argument's name as the caller knows it, e.g. "id",
/// "calibration_ids[2]", "poses[17]" or "page_token".
class InvalidArgumentError : public StorageError {
 public:
  InvalidArgumentError(std::string field, const std::string& message)
      : StorageError(message), field_(std::move(field)) {}
  const std::string& field() const { return field_; }

 private:
  std::string field_;
};

/// A named resource does not exist. gRPC: NOT_FOUND. `resource_name()` is the AIP-122 name,
/// e.g. "paths/seam-1".
class NotFoundError : public StorageError {
 public:
  explicit NotFoundError(std::string resource_name)
      : StorageError(resource_name + " not found"), resource_name_(std::move(resource_name)) {}
  NotFoundError(std::string resource_name, const std::string& message)
      : StorageError(message), resource_name_(std::move(resource_name)) {}
  const std::string& resource_name() const { return resource_name_; }

 private:
  std::string resource_name_;
};

/// Create was asked for an id that is taken. gRPC: ALREADY_EXISTS.
class AlreadyExistsError : public StorageError {
 public:
  explicit AlreadyExistsError(std::string resource_name)
      : StorageError(resource_name + " already exists"), resource_name_(std::move(resource_name)) {}
  const std::string& resource_name() const { return resource_name_; }

 private:
  std::string resource_name_;
};

/// The request is well formed but the stored state forbids it, e.g. deleting a calibration that
/// paths or runs still refer to, or deleting the active calibration. gRPC: FAILED_PRECONDITION.
class FailedPreconditionError : public StorageError {
 public:
  FailedPreconditionError(std::string resource_name, const std::string& message)
      : StorageError(message), resource_name_(std::move(resource_name)) {}
  /// The resource (or file path) the precondition is about.
  const std::string& resource_name() const { return resource_name_; }

 private:
  std::string resource_name_;
};

/// The database file was written by a newer build (its user_version is above the newest
/// migration this code knows). Opening it is refused rather than risking a schema we do not
/// understand. gRPC: FAILED_PRECONDITION.
class SchemaVersionError : public FailedPreconditionError {
 public:
  SchemaVersionError(const std::string& path, int file_version, int supported_version);
  int file_version() const { return file_version_; }
  int supported_version() const { return supported_version_; }

 private:
  int file_version_;
  int supported_version_;
};

/// A long-running storage call (Database::Backup) was cancelled by its progress callback.
/// gRPC: CANCELLED.
class CancelledError : public StorageError {
 public:
  using StorageError::StorageError;
};

/// SQLite itself failed: I/O error, corrupt file, disk full, or the database stayed locked by
/// another connection past the busy timeout. gRPC: UNAVAILABLE when `busy()`, INTERNAL otherwise.
class DatabaseError : public StorageError {
 public:
  DatabaseError(int sqlite_code, const std::string& message)
      : StorageError(message), sqlite_code_(sqlite_code) {}
  /// The SQLite extended result code (SQLITE_IOERR_FSYNC, SQLITE_BUSY, ...).
  int sqlite_code() const { return sqlite_code_; }
  /// True when the failure is lock contention (SQLITE_BUSY or SQLITE_LOCKED): retrying later may
  /// succeed.
  bool busy() const;

 private:
  int sqlite_code_;
};

}  // namespace cellsrv::storage
