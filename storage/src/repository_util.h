#pragma once

// Internal: validation, binding and paging helpers shared by the repositories.

#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"
#include "connection.h"

namespace cellsrv::storage::internal {

// --- Validation -------------------------------------------------------------------------------

/// Throws InvalidArgumentError(field) if `value` is empty.
void RequireNonEmpty(std::string_view field, std::string_view value);

/// Throws InvalidArgumentError(field) unless `value` is finite.
void RequireFinite(std::string_view field, double value);

/// Throws InvalidArgumentError(field) unless `value` is finite and >= 0.
void RequireFiniteNonNegative(std::string_view field, double value);

/// Throws InvalidArgumentError(field) unless every component is finite and the quaternion's
/// norm is within PathRepository::kUnitQuaternionTolerance of 1. `field` is built only on
/// failure, by `field_name()`.
template <typename FieldName>
void ValidatePose(const Pose& pose, FieldName&& field_name);
void ValidatePose(std::string_view field, const Pose& pose);

/// Each id valid ("field[i]") and none repeated.
void ValidateIdList(std::string_view field, std::span<const std::string> ids);

/// `create_time_us`, or now if it is 0.
std::int64_t TimeOrNow(std::int64_t time_us);

// --- Binding and reading ----------------------------------------------------------------------

/// Binds the 7 components x, y, z, qw, qx, qy, qz at indices first..first+6.
void BindPose(SQLite::Statement& statement, int first, const Pose& pose);
/// Reads the 7 components from columns first..first+6.
Pose ReadPose(const SQLite::Statement& statement, int first);

/// Binds `text` as TEXT (copied).
void BindText(SQLite::Statement& statement, int index, std::string_view text);

/// Binds without copying (the statement must run before `blob` changes); an empty blob binds a
/// zero-length BLOB, not NULL.
void BindBlob(SQLite::Statement& statement, int index, std::span<const std::uint8_t> blob);
Blob ReadBlob(const SQLite::Statement& statement, int column);

// --- Existence and references -----------------------------------------------------------------

/// True if `sql` (one parameter: the id) returns a row.
bool Exists(Connection& connection, const std::string& sql, std::string_view id);

/// Runs `sql` (one parameter: the id) to completion; returns the rows changed.
int ExecuteWithId(Connection& connection, const std::string& sql, std::string_view id);

/// Throws InvalidArgumentError(field) unless `json` is a valid JSON document (SQLite's
/// json_valid, the same test the schema's CHECK constraints apply).
void RequireValidJson(Connection& connection, std::string_view field, const std::string& json);

/// Throws InvalidArgumentError(field) unless `png` starts with the PNG signature (an empty blob
/// passes when `allow_empty`).
void RequirePng(std::string_view field, const Blob& png, bool allow_empty);

/// Throws NotFoundError(resource_name) naming the referring field unless `sql` finds `id`.
void RequireReferenced(Connection& connection, const std::string& sql, std::string_view id,
                       const std::string& resource_name, std::string_view field,
                       const std::string& referrer_name);

/// Throws FailedPreconditionError for deleting `resource_name` if `sql` (one parameter: the id)
/// returns a row; its first column is the referrer's id, shown as `referrer_collection/{id}`.
void RequireUnreferenced(Connection& connection, const std::string& sql, std::string_view id,
                         const std::string& resource_name, std::string_view referrer_collection);

/// Deletes the row `id` of `table` in one transaction: NotFoundError(resource_name) if it does
/// not exist, FailedPreconditionError if `referrer_sql` (one parameter: the id) finds a referrer
/// in `referrer_collection` (see RequireUnreferenced).
void DeleteUnreferenced(Database& db, std::string_view table, std::string_view id,
                        const std::string& resource_name, const std::string& referrer_sql,
                        std::string_view referrer_collection);

/// Inserts (owner_id, calibration_id) rows with `sql`, after checking every calibration exists.
void InsertCalibrationLinks(Connection& connection, const std::string& sql,
                            std::string_view owner_id, const std::string& owner_name,
                            std::string_view field, const std::vector<std::string>& ids);

/// The calibration ids `sql` (one parameter: the owner id) returns, sorted.
std::vector<std::string> ReadIds(Connection& connection, const std::string& sql,
                                 std::string_view owner_id);

// --- Paging -----------------------------------------------------------------------------------

/// Where a page starts: after the row with this (create_time_us, id), or at the beginning.
struct PageCursor {
  std::int64_t time_us;
  std::string id;
};

/// The number of rows to return for `page_size` (0: default; above max: clamped).
/// @throws InvalidArgumentError("page_size") if negative.
int PageLimit(int page_size);

/// Decodes a token made by EncodePageToken for the same `scope` (collection and filter);
/// empty gives the start. @throws InvalidArgumentError("page_token") otherwise.
PageCursor DecodePageToken(std::string_view scope, const std::string& token);
std::string EncodePageToken(std::string_view scope, std::int64_t time_us, std::string_view id);

/// Runs a List query: binds (cursor time, cursor id) at 1, 2, then `extra` TEXT parameters,
/// then limit + 1 last; reads rows with `read` and fills the page and its token.
template <typename T, typename Read, typename Key>
Page<T> RunListQuery(Connection& connection, const std::string& sql, std::string_view scope,
                     const PageRequest& request, std::span<const std::string> extra, Read&& read,
                     Key&& key) {
  const int limit = PageLimit(request.page_size);
  const PageCursor cursor = DecodePageToken(scope, request.page_token);
  Page<T> page;
  {
    StatementUse statement = connection.Use(sql);
    statement->bind(1, cursor.time_us);
    statement->bind(2, cursor.id);
    int index = 3;
    for (const std::string& value : extra) {
      statement->bind(index++, value);
    }
    statement->bind(index, static_cast<std::int64_t>(limit) + 1);
    while (statement->executeStep()) {
      page.items.push_back(read(*statement));
    }
  }
  if (page.items.size() > static_cast<std::size_t>(limit)) {
    page.items.pop_back();
    const auto [time_us, id] = key(page.items.back());
    page.next_page_token = EncodePageToken(scope, time_us, id);
  }
  return page;
}

// --- Implementation of the template -----------------------------------------------------------

[[noreturn]] void ThrowInvalidPose(std::string field, const Pose& pose);
bool IsValidPose(const Pose& pose);

template <typename FieldName>
void ValidatePose(const Pose& pose, FieldName&& field_name) {
  if (!IsValidPose(pose)) {
    ThrowInvalidPose(field_name(), pose);
  }
}

}  // namespace cellsrv::storage::internal
