#include "repository_util.h"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <limits>
#include <set>

#include <sqlite3.h>

#include <fmt/format.h>

#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/path_repository.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::storage::internal {

void RequireNonEmpty(std::string_view field, std::string_view value) {
  if (value.empty()) {
    throw InvalidArgumentError(std::string(field), fmt::format("{} must not be empty", field));
  }
}

void RequireFinite(std::string_view field, double value) {
  if (!std::isfinite(value)) {
    throw InvalidArgumentError(std::string(field),
                               fmt::format("{} must be finite, got {}", field, value));
  }
}

void RequireFiniteNonNegative(std::string_view field, double value) {
  if (!std::isfinite(value) || value < 0.0) {
    throw InvalidArgumentError(std::string(field),
                               fmt::format("{} must be finite and >= 0, got {}", field, value));
  }
}

bool IsValidPose(const Pose& pose) {
  const Eigen::Vector4d& q = pose.orientation.coeffs();
  // allFinite() on both, then the norm: a NaN would make the tolerance test pass silently.
  return pose.position_mm.allFinite() && q.allFinite() &&
         std::abs(q.norm() - 1.0) <= PathRepository::kUnitQuaternionTolerance;
}

void ThrowInvalidPose(std::string field, const Pose& pose) {
  const Eigen::Vector3d& p = pose.position_mm;
  const Eigen::Quaterniond& q = pose.orientation;
  const std::string values =
      fmt::format("position_mm ({}, {}, {}), quaternion (w {}, x {}, y {}, z {})", p.x(), p.y(),
                  p.z(), q.w(), q.x(), q.y(), q.z());
  if (!p.allFinite() || !q.coeffs().allFinite()) {
    throw InvalidArgumentError(field,
                               fmt::format("{} has a non-finite component: {}", field, values));
  }
  throw InvalidArgumentError(
      field, fmt::format("{} has a quaternion of norm {:.17g}, not within {} of 1 (normalise it "
                         "before saving): {}",
                         field, q.norm(), PathRepository::kUnitQuaternionTolerance, values));
}

void ValidatePose(std::string_view field, const Pose& pose) {
  ValidatePose(pose, [&] { return std::string(field); });
}

void ValidateIdList(std::string_view field, std::span<const std::string> ids) {
  std::set<std::string_view> seen;
  for (std::size_t i = 0; i < ids.size(); ++i) {
    const std::string element = fmt::format("{}[{}]", field, i);
    ValidateResourceId(element, ids[i]);
    if (!seen.insert(ids[i]).second) {
      throw InvalidArgumentError(element,
                                 fmt::format("{} \"{}\" is listed twice", element, ids[i]));
    }
  }
}

std::int64_t TimeOrNow(std::int64_t time_us) { return time_us == 0 ? NowUnixMicros() : time_us; }

void BindPose(SQLite::Statement& statement, int first, const Pose& pose) {
  statement.bind(first + 0, pose.position_mm.x());
  statement.bind(first + 1, pose.position_mm.y());
  statement.bind(first + 2, pose.position_mm.z());
  statement.bind(first + 3, pose.orientation.w());
  statement.bind(first + 4, pose.orientation.x());
  statement.bind(first + 5, pose.orientation.y());
  statement.bind(first + 6, pose.orientation.z());
}

Pose ReadPose(const SQLite::Statement& statement, int first) {
  Pose pose;
  pose.position_mm = Eigen::Vector3d(statement.getColumn(first + 0).getDouble(),
                                     statement.getColumn(first + 1).getDouble(),
                                     statement.getColumn(first + 2).getDouble());
  pose.orientation = Eigen::Quaterniond(
      statement.getColumn(first + 3).getDouble(), statement.getColumn(first + 4).getDouble(),
      statement.getColumn(first + 5).getDouble(), statement.getColumn(first + 6).getDouble());
  return pose;
}

void BindText(SQLite::Statement& statement, int index, std::string_view text) {
  // SQLiteCpp binds a (pointer, size) pair as a BLOB, and ids must compare as TEXT; the copy
  // costs nothing next to the statement.
  statement.bind(index, std::string(text));
}

void BindBlob(SQLite::Statement& statement, int index, std::span<const std::uint8_t> blob) {
  // SQLite binds NULL for a null pointer; a NOT NULL BLOB column needs a zero-length BLOB.
  static constexpr std::uint8_t kEmpty = 0;
  statement.bindNoCopy(index, blob.empty() ? &kEmpty : blob.data(), static_cast<int>(blob.size()));
}

Blob ReadBlob(const SQLite::Statement& statement, int column) {
  const SQLite::Column value = statement.getColumn(column);
  const auto* data = static_cast<const std::uint8_t*>(value.getBlob());
  return data == nullptr ? Blob() : Blob(data, data + value.getBytes());
}

bool Exists(Connection& connection, const std::string& sql, std::string_view id) {
  StatementUse statement = connection.Use(sql);
  BindText(*statement, 1, id);
  return statement->executeStep();
}

int ExecuteWithId(Connection& connection, const std::string& sql, std::string_view id) {
  StatementUse statement = connection.Use(sql);
  BindText(*statement, 1, id);
  return statement->exec();
}

void RequireValidJson(Connection& connection, std::string_view field, const std::string& json) {
  StatementUse statement = connection.Use("SELECT json_valid(?)");
  statement->bindNoCopy(1, json);
  if (!statement->executeStep() || statement->getColumn(0).getInt() != 1) {
    throw InvalidArgumentError(
        std::string(field), fmt::format("{} is not valid JSON: \"{}\"", field, json.substr(0, 80)));
  }
}

void RequirePng(std::string_view field, const Blob& png, bool allow_empty) {
  static constexpr std::array<std::uint8_t, 8> kSignature = {0x89, 'P',  'N',  'G',
                                                             '\r', '\n', 0x1a, '\n'};
  if (png.empty() && allow_empty) {
    return;
  }
  if (png.size() < kSignature.size() ||
      !std::equal(kSignature.begin(), kSignature.end(), png.begin())) {
    throw InvalidArgumentError(
        std::string(field),
        fmt::format("{} is not a PNG file (no PNG signature in its {} bytes)", field, png.size()));
  }
}

void RequireReferenced(Connection& connection, const std::string& sql, std::string_view id,
                       const std::string& resource_name, std::string_view field,
                       const std::string& referrer_name) {
  if (!Exists(connection, sql, id)) {
    throw NotFoundError(
        resource_name, fmt::format("{} not found ({} of {})", resource_name, field, referrer_name));
  }
}

void RequireUnreferenced(Connection& connection, const std::string& sql, std::string_view id,
                         const std::string& resource_name, std::string_view referrer_collection) {
  StatementUse statement = connection.Use(sql);
  BindText(*statement, 1, id);
  if (statement->executeStep()) {
    throw FailedPreconditionError(
        resource_name,
        fmt::format("cannot delete {}: {}/{} refers to it (records stay traceable; delete the "
                    "referring records first)",
                    resource_name, referrer_collection, statement->getColumn(0).getString()));
  }
}

void InsertCalibrationLinks(Connection& connection, const std::string& sql,
                            std::string_view owner_id, const std::string& owner_name,
                            std::string_view field, const std::vector<std::string>& ids) {
  for (std::size_t i = 0; i < ids.size(); ++i) {
    RequireReferenced(connection, "SELECT 1 FROM calibrations WHERE id = ?", ids[i],
                      CalibrationRepository::ResourceName(ids[i]), fmt::format("{}[{}]", field, i),
                      owner_name);
    StatementUse statement = connection.Use(sql);
    BindText(*statement, 1, owner_id);
    statement->bindNoCopy(2, ids[i]);
    statement->exec();
  }
}

std::vector<std::string> ReadIds(Connection& connection, const std::string& sql,
                                 std::string_view owner_id) {
  std::vector<std::string> ids;
  StatementUse statement = connection.Use(sql);
  BindText(*statement, 1, owner_id);
  while (statement->executeStep()) {
    ids.push_back(statement->getColumn(0).getString());
  }
  return ids;
}

int PageLimit(int page_size) {
  if (page_size < 0) {
    throw InvalidArgumentError("page_size",
                               fmt::format("page_size must not be negative, got {}", page_size));
  }
  if (page_size == 0) {
    return kDefaultPageSize;
  }
  return std::min(page_size, kMaxPageSize);
}

namespace {

constexpr char kHexDigits[] = "0123456789abcdef";

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  return -1;
}

[[noreturn]] void ThrowBadToken(const std::string& token) {
  throw InvalidArgumentError(
      "page_token",
      fmt::format("page_token \"{}\" is not a token this List returned (was the filter changed?)",
                  token.substr(0, 80)));
}

}  // namespace

// The token is the hex of "scope\ntime\nid": opaque to clients, unambiguous to us, and it
// refuses tokens from another collection or filter.
std::string EncodePageToken(std::string_view scope, std::int64_t time_us, std::string_view id) {
  const std::string plain = fmt::format("{}\n{}\n{}", scope, time_us, id);
  std::string token;
  token.reserve(plain.size() * 2);
  for (unsigned char c : plain) {
    token += kHexDigits[c >> 4];
    token += kHexDigits[c & 0xf];
  }
  return token;
}

PageCursor DecodePageToken(std::string_view scope, const std::string& token) {
  if (token.empty()) {
    return PageCursor{std::numeric_limits<std::int64_t>::min(), ""};
  }
  if (token.size() % 2 != 0) {
    ThrowBadToken(token);
  }
  std::string plain;
  plain.reserve(token.size() / 2);
  for (std::size_t i = 0; i < token.size(); i += 2) {
    const int high = HexValue(token[i]);
    const int low = HexValue(token[i + 1]);
    if (high < 0 || low < 0) {
      ThrowBadToken(token);
    }
    plain += static_cast<char>(high * 16 + low);
  }
  const std::string prefix = fmt::format("{}\n", scope);
  const std::size_t separator = plain.find('\n', prefix.size());
  if (plain.compare(0, prefix.size(), prefix) != 0 || separator == std::string::npos) {
    ThrowBadToken(token);
  }
  PageCursor cursor{0, plain.substr(separator + 1)};
  const char* begin = plain.data() + prefix.size();
  const char* end = plain.data() + separator;
  const auto [ptr, ec] = std::from_chars(begin, end, cursor.time_us);
  if (ec != std::errc() || ptr != end) {
    ThrowBadToken(token);
  }
  return cursor;
}

void DeleteUnreferenced(Database& db, std::string_view table, std::string_view id,
                        const std::string& resource_name, const std::string& referrer_sql,
                        std::string_view referrer_collection) {
  auto& connection = ConnectionOf(db);
  Translated(fmt::format("deleting {}", resource_name), [&] {
    Transaction transaction(db);
    if (!Exists(connection, fmt::format("SELECT 1 FROM {} WHERE id = ?", table), id)) {
      throw NotFoundError(resource_name);
    }
    RequireUnreferenced(connection, referrer_sql, id, resource_name, referrer_collection);
    ExecuteWithId(connection, fmt::format("DELETE FROM {} WHERE id = ?", table), id);
    transaction.Commit();
  });
}

}  // namespace cellsrv::storage::internal
