#include "cellsrv/storage/path_repository.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>
#include <sqlite3.h>

#include "cellsrv/storage/edge_model_repository.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/reference_part_repository.h"
#include "pose_codec.h"
#include "repository_util.h"

namespace cellsrv::storage {
namespace {

using internal::ConnectionOf;
using internal::kPackedPoseBytes;
using internal::StatementUse;
using internal::Translated;

constexpr const char* kColumns =
    "id, display_name, kind, edge_model_id, reference_part_id, produced_by, create_time_us, "
    "pose_count, length_mm, bbox_min_x_mm, bbox_min_y_mm, bbox_min_z_mm, bbox_max_x_mm, "
    "bbox_max_y_mm, bbox_max_z_mm";
constexpr const char* kCalibrationIdsSql =
    "SELECT calibration_id FROM path_calibrations WHERE path_id = ? ORDER BY calibration_id";

Path ReadPath(internal::Connection& connection, const SQLite::Statement& s) {
  Path p;
  p.id = s.getColumn(0).getString();
  p.display_name = s.getColumn(1).getString();
  p.kind = PathKindFromString("kind", s.getColumn(2).getString());
  p.edge_model_id = s.getColumn(3).getString();
  p.reference_part_id = s.getColumn(4).getString();  // "" for NULL.
  p.produced_by = s.getColumn(5).getString();
  p.create_time_us = s.getColumn(6).getInt64();
  p.pose_count = s.getColumn(7).getInt64();
  p.length_mm = s.getColumn(8).getDouble();
  p.bounding_box.min_mm = Eigen::Vector3d(s.getColumn(9).getDouble(), s.getColumn(10).getDouble(),
                                          s.getColumn(11).getDouble());
  p.bounding_box.max_mm = Eigen::Vector3d(s.getColumn(12).getDouble(), s.getColumn(13).getDouble(),
                                          s.getColumn(14).getDouble());
  p.calibration_ids = internal::ReadIds(connection, kCalibrationIdsSql, p.id);
  return p;
}

// Validates every pose (before anything is written) and fills the summary columns in the same
// pass over the data.
void ValidateAndSummarise(std::span<const Pose> poses, Path& path) {
  if (poses.empty()) {
    throw InvalidArgumentError("poses", fmt::format("poses of {} must hold at least one pose",
                                                    PathRepository::ResourceName(path.id)));
  }
  Eigen::Vector3d min = poses.front().position_mm;
  Eigen::Vector3d max = min;
  double length = 0.0;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const Pose& pose = poses[i];
    internal::ValidatePose(pose, [i] { return fmt::format("poses[{}]", i); });
    min = min.cwiseMin(pose.position_mm);
    max = max.cwiseMax(pose.position_mm);
    if (i > 0) {
      const Eigen::Vector3d step = pose.position_mm - poses[i - 1].position_mm;
      double distance = step.norm();
      if (!std::isfinite(distance) && step.allFinite()) {
        // The squares overflowed although the step is finite; hypot scales first. (An infinite
        // step stays +inf: libstdc++'s 3-argument hypot would turn it into inf/inf = NaN.)
        distance = std::hypot(step.x(), step.y(), step.z());
      }
      length += distance;
    }
  }
  path.pose_count = static_cast<std::int64_t>(poses.size());
  path.length_mm = length;
  path.bounding_box = BoundingBox{min, max};
}

[[noreturn]] void ThrowCorrupt(const std::string& name, const std::string& what) {
  throw DatabaseError(SQLITE_CORRUPT,
                      fmt::format("{}: stored poses are inconsistent: {}", name, what));
}

// Reads the rows of a chunk query (path columns 0-1, chunk columns 2-5) and copies the poses
// [first, first + count) out of them; count < 0 means "to the end of the path".
std::vector<Pose> ReadPoseRange(SQLite::Statement& s, const std::string& name, std::int64_t first,
                                std::int64_t count) {
  if (!s.executeStep()) {
    throw NotFoundError(name);
  }
  const std::int64_t pose_count = s.getColumn(0).getInt64();
  if (count < 0) {
    count = pose_count - first;
  }
  if (first > pose_count || count > pose_count - first) {
    throw InvalidArgumentError(first > pose_count ? "first_index" : "count",
                               fmt::format("poses [{}, {}) are out of range: {} has {} poses",
                                           first, first + count, name, pose_count));
  }
  std::vector<Pose> poses(static_cast<std::size_t>(count));
  const std::int64_t end = first + count;
  std::int64_t copied = 0;
  std::int64_t expected_first = -1;
  do {
    if (s.isColumnNull(2)) {
      break;  // LEFT JOIN found no chunk.
    }
    const std::int64_t chunk_first = s.getColumn(3).getInt64();
    const std::int64_t chunk_count = s.getColumn(4).getInt64();
    const SQLite::Column data = s.getColumn(5);
    if (expected_first >= 0 && chunk_first != expected_first) {
      ThrowCorrupt(name, fmt::format("chunk {} starts at pose {}, expected {}",
                                     s.getColumn(2).getInt64(), chunk_first, expected_first));
    }
    if (static_cast<std::size_t>(data.getBytes()) !=
        static_cast<std::size_t>(chunk_count) * kPackedPoseBytes) {
      ThrowCorrupt(name, fmt::format("chunk {} holds {} bytes for {} poses",
                                     s.getColumn(2).getInt64(), data.getBytes(), chunk_count));
    }
    expected_first = chunk_first + chunk_count;
    const std::int64_t lo = std::max(first, chunk_first);
    const std::int64_t hi = std::min(end, chunk_first + chunk_count);
    if (lo < hi) {
      internal::DecodePoses(static_cast<const std::uint8_t*>(data.getBlob()) +
                                static_cast<std::size_t>(lo - chunk_first) * kPackedPoseBytes,
                            std::span<Pose>(poses).subspan(static_cast<std::size_t>(lo - first),
                                                           static_cast<std::size_t>(hi - lo)));
      copied += hi - lo;
    }
  } while (s.executeStep());
  if (copied != count) {
    ThrowCorrupt(name, fmt::format("found {} of the {} poses asked for", copied, count));
  }
  return poses;
}

}  // namespace

std::string_view ToString(PathKind kind) {
  switch (kind) {
    case PathKind::kCoarse:
      return "coarse";
    case PathKind::kFine:
      return "fine";
  }
  throw std::logic_error("unknown PathKind");
}

PathKind PathKindFromString(std::string_view field, std::string_view text) {
  for (PathKind kind : {PathKind::kCoarse, PathKind::kFine}) {
    if (ToString(kind) == text) {
      return kind;
    }
  }
  throw InvalidArgumentError(
      std::string(field), fmt::format("{} \"{}\" is not a path kind (coarse, fine)", field, text));
}

std::string PathRepository::ResourceName(std::string_view id) {
  return fmt::format("paths/{}", id);
}

Path PathRepository::Create(const Path& path, std::span<const Pose> poses) {
  ValidateResourceId("id", path.id);
  ValidateResourceId("edge_model_id", path.edge_model_id);
  if (!path.reference_part_id.empty()) {
    ValidateResourceId("reference_part_id", path.reference_part_id);
  }
  internal::ValidateIdList("calibration_ids", path.calibration_ids);
  internal::RequireNonEmpty("produced_by", path.produced_by);
  Path stored = path;
  ValidateAndSummarise(poses, stored);
  stored.create_time_us = internal::TimeOrNow(path.create_time_us);
  std::sort(stored.calibration_ids.begin(), stored.calibration_ids.end());
  const std::string name = ResourceName(stored.id);

  // Pack outside the transaction: the write lock is held only for the inserts.
  std::vector<std::uint8_t> packed(poses.size() * kPackedPoseBytes);
  internal::EncodePoses(poses, packed.data());

  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("creating {}", name), [&] {
    Transaction transaction(db_);
    if (internal::Exists(connection, "SELECT 1 FROM paths WHERE id = ?", stored.id)) {
      throw AlreadyExistsError(name);
    }
    internal::RequireReferenced(
        connection, "SELECT 1 FROM edge_models WHERE id = ?", stored.edge_model_id,
        EdgeModelRepository::ResourceName(stored.edge_model_id), "edge_model_id", name);
    if (!stored.reference_part_id.empty()) {
      internal::RequireReferenced(connection, "SELECT 1 FROM reference_parts WHERE id = ?",
                                  stored.reference_part_id,
                                  ReferencePartRepository::ResourceName(stored.reference_part_id),
                                  "reference_part_id", name);
    }
    {
      StatementUse s = connection.Use(
          "INSERT INTO paths (id, display_name, kind, edge_model_id, reference_part_id, "
          "produced_by, create_time_us, pose_count, length_mm, bbox_min_x_mm, bbox_min_y_mm, "
          "bbox_min_z_mm, bbox_max_x_mm, bbox_max_y_mm, bbox_max_z_mm, poses_per_chunk) "
          "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
      s->bindNoCopy(1, stored.id);
      s->bindNoCopy(2, stored.display_name);
      internal::BindText(*s, 3, ToString(stored.kind));
      s->bindNoCopy(4, stored.edge_model_id);
      if (!stored.reference_part_id.empty()) {
        s->bindNoCopy(5, stored.reference_part_id);
      }
      s->bindNoCopy(6, stored.produced_by);
      s->bind(7, stored.create_time_us);
      s->bind(8, stored.pose_count);
      s->bind(9, stored.length_mm);
      for (int axis = 0; axis < 3; ++axis) {
        s->bind(10 + axis, stored.bounding_box.min_mm[axis]);
        s->bind(13 + axis, stored.bounding_box.max_mm[axis]);
      }
      s->bind(16, kPosesPerChunk);
      s->exec();
    }
    internal::InsertCalibrationLinks(
        connection, "INSERT INTO path_calibrations (path_id, calibration_id) VALUES (?, ?)",
        stored.id, name, "calibration_ids", stored.calibration_ids);
    {
      StatementUse s = connection.Use(
          "INSERT INTO path_pose_chunks (path_id, chunk_index, first_index, pose_count, data) "
          "VALUES (?, ?, ?, ?, ?)");
      for (std::int64_t first = 0, chunk = 0; first < stored.pose_count;
           first += kPosesPerChunk, ++chunk) {
        const std::int64_t n = std::min(kPosesPerChunk, stored.pose_count - first);
        s->bindNoCopy(1, stored.id);
        s->bind(2, chunk);
        s->bind(3, first);
        s->bind(4, n);
        internal::BindBlob(*s, 5,
                           std::span<const std::uint8_t>(packed).subspan(
                               static_cast<std::size_t>(first) * kPackedPoseBytes,
                               static_cast<std::size_t>(n) * kPackedPoseBytes));
        s->exec();
        s->reset();
      }
    }
    transaction.Commit();
    return stored;
  });
}

Path PathRepository::Get(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("getting {}", name), [&] {
    StatementUse s = connection.Use(fmt::format("SELECT {} FROM paths WHERE id = ?", kColumns));
    s->bindNoCopy(1, id);
    if (!s->executeStep()) {
      throw NotFoundError(name);
    }
    return ReadPath(connection, *s);
  });
}

Page<Path> PathRepository::List(const PageRequest& request, std::optional<PathKind> kind) {
  auto& connection = ConnectionOf(db_);
  return Translated("listing paths", [&] {
    const std::string sql = fmt::format(
        "SELECT {} FROM paths WHERE (create_time_us, id) > (?, ?){} "
        "ORDER BY create_time_us, id LIMIT ?",
        kColumns, kind.has_value() ? " AND kind = ?" : "");
    std::vector<std::string> extra;
    if (kind.has_value()) {
      extra.emplace_back(ToString(*kind));
    }
    const std::string scope =
        kind.has_value() ? fmt::format("paths?kind={}", ToString(*kind)) : "paths";
    return internal::RunListQuery<Path>(
        connection, sql, scope, request, extra,
        [&](const SQLite::Statement& s) { return ReadPath(connection, s); },
        [](const Path& p) { return std::pair(p.create_time_us, p.id); });
  });
}

std::vector<Pose> PathRepository::LoadPoses(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("loading the poses of {}", name), [&] {
    // One statement, so the path row and its chunks come from one snapshot.
    StatementUse s = connection.Use(
        "SELECT p.pose_count, p.poses_per_chunk, c.chunk_index, c.first_index, c.pose_count, "
        "c.data FROM paths AS p LEFT JOIN path_pose_chunks AS c ON c.path_id = p.id "
        "WHERE p.id = ? ORDER BY c.chunk_index");
    s->bindNoCopy(1, id);
    return ReadPoseRange(*s, name, 0, -1);
  });
}

std::vector<Pose> PathRepository::LoadPoses(const std::string& id, std::int64_t first_index,
                                            std::int64_t count) {
  ValidateResourceId("id", id);
  if (first_index < 0) {
    throw InvalidArgumentError("first_index",
                               fmt::format("first_index must be >= 0, got {}", first_index));
  }
  if (count < 0) {
    throw InvalidArgumentError("count", fmt::format("count must be >= 0, got {}", count));
  }
  if (count > std::numeric_limits<std::int64_t>::max() - first_index) {
    throw InvalidArgumentError(
        "count", fmt::format("first_index {} + count {} overflows", first_index, count));
  }
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  return Translated(fmt::format("loading poses of {}", name), [&] {
    // Only the chunks overlapping [first_index, first_index + count) are read; an empty range
    // selects no chunk (the upper bound falls below the lower one).
    StatementUse s = connection.Use(
        "SELECT p.pose_count, p.poses_per_chunk, c.chunk_index, c.first_index, c.pose_count, "
        "c.data FROM paths AS p LEFT JOIN path_pose_chunks AS c ON c.path_id = p.id "
        "AND c.chunk_index >= ?2 / p.poses_per_chunk "
        "AND c.chunk_index <= (?2 + ?3 - 1) / p.poses_per_chunk AND ?3 > 0 "
        "WHERE p.id = ?1 ORDER BY c.chunk_index");
    s->bindNoCopy(1, id);
    s->bind(2, first_index);
    s->bind(3, count);
    return ReadPoseRange(*s, name, first_index, count);
  });
}

void PathRepository::Delete(const std::string& id) {
  ValidateResourceId("id", id);
  const std::string name = ResourceName(id);
  auto& connection = ConnectionOf(db_);
  Translated(fmt::format("deleting {}", name), [&] {
    Transaction transaction(db_);
    if (!internal::Exists(connection, "SELECT 1 FROM paths WHERE id = ?", id)) {
      throw NotFoundError(name);
    }
    internal::RequireUnreferenced(connection, "SELECT id FROM runs WHERE path_id = ? LIMIT 1", id,
                                  name, "runs");
    // The chunks and calibration links go with it (ON DELETE CASCADE).
    internal::ExecuteWithId(connection, "DELETE FROM paths WHERE id = ?", id);
    transaction.Commit();
  });
}

}  // namespace cellsrv::storage
