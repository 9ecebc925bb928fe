#pragma once

// Taught paths and their poses.
//
// Storage layout (what ad-hoc SQL sees):
//   paths             one row per path with its summary: pose_count, length_mm and the
//                     bounding box bbox_{min,max}_{x,y,z}_mm, so "long fine paths taught with
//                     edge model X" is plain SQL.
//   path_pose_chunks  the poses, packed as little-endian doubles (x_mm, y_mm, z_mm, qw, qx, qy,
//                     qz; 56 bytes a pose) in chunks of kPosesPerChunk, keyed by
//                     (path_id, chunk_index). A save writes a handful of rows, not one per pose,
//                     and a range load reads only the chunks it overlaps.
//   path_poses        a view with one row per pose: (path_id, pose_index, x_mm, y_mm, z_mm,
//                     qw, qx, qy, qz), e.g.
//                       SELECT pose_index, z_mm FROM path_poses WHERE path_id = 'seam-1'
//                         AND z_mm < 10;
//                     It uses the SQL functions pose_x(data, i), pose_y, pose_z, pose_qw,
//                     pose_qx, pose_qy, pose_qz (component of pose i of a chunk's data), which
//                     every Database registers. In the sqlite3 shell: `.load cellsrv_sqlite`
//                     (the loadable extension built next to this library) first.

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::storage {

enum class PathKind {
  kCoarse,  ///< Taught manually or stop-and-look; followed to learn the fine path.
  kFine,    ///< Learned in continuous motion; the one executed.
};

/// "coarse" or "fine".
std::string_view ToString(PathKind kind);
/// The inverse of ToString. @throws InvalidArgumentError naming `field` for any other text.
PathKind PathKindFromString(std::string_view field, std::string_view text);

/// Axis-aligned box of the pose positions [mm].
struct BoundingBox {
  Eigen::Vector3d min_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d max_mm = Eigen::Vector3d::Zero();
};

/// A path's record; its poses are passed and loaded separately.
struct Path {
  std::string id;  ///< Resource id, [a-z][a-z0-9-]{0,62}.
  std::string display_name;
  PathKind kind = PathKind::kCoarse;
  /// The edge model that located the feature. Required; must exist.
  std::string edge_model_id;
  /// The reference part it was taught on; empty if none. Must exist if set.
  std::string reference_part_id;
  /// The calibrations it was taught with. Each must exist; returned sorted.
  std::vector<std::string> calibration_ids;
  /// What made it, normally the operation name. Required.
  std::string produced_by;
  /// [us since the Unix epoch, UTC] 0 on Create means "now".
  std::int64_t create_time_us = 0;

  // Output only, computed by Create from the poses (ignored on input).
  std::int64_t pose_count = 0;
  /// [mm] Sum of the distances between consecutive positions (+inf if that overflows).
  double length_mm = 0.0;
  BoundingBox bounding_box;
};

/// Paths stored in a Database. Same threading as the Database, which must outlive it.
class PathRepository {
 public:
  /// Poses per row of path_pose_chunks for new paths (56 bytes each: 28 KiB a chunk).
  static constexpr std::int64_t kPosesPerChunk = 512;
  /// Largest |norm(q) - 1| accepted for a pose's quaternion. Storage never normalises (the
  /// round trip is bit-exact), so callers normalise before saving.
  static constexpr double kUnitQuaternionTolerance = 1e-9;

  explicit PathRepository(Database& db) : db_(db) {}

  /// "paths/{id}".
  static std::string ResourceName(std::string_view id);

  /// Stores the path and its poses in one transaction and returns the record as stored. Poses
  /// are in the frame they were taught in (robot base, nominal coordinates), positions in mm.
  /// Everything is validated before anything is written. Durable when it returns (outside an
  /// enclosing Transaction).
  /// @throws InvalidArgumentError for a bad or repeated id, an empty produced_by, no poses, or
  ///   a pose with a non-finite component or a non-unit quaternion (field "poses[i]").
  /// @throws NotFoundError if the edge model, reference part or a calibration does not exist.
  /// @throws AlreadyExistsError if the id is taken.
  Path Create(const Path& path, std::span<const Pose> poses);

  /// @throws NotFoundError if there is no such path.
  Path Get(const std::string& id);

  /// Paths ordered by (create_time_us, id), optionally of one kind only.
  /// @throws InvalidArgumentError for a negative page_size or a bad page_token.
  Page<Path> List(const PageRequest& request, std::optional<PathKind> kind = std::nullopt);

  /// All poses of the path, bit-exact as saved. @throws NotFoundError if there is no such path.
  std::vector<Pose> LoadPoses(const std::string& id);

  /// Poses [first_index, first_index + count) of the path; reads only the chunks they lie in.
  /// @throws InvalidArgumentError ("first_index" or "count") if either is negative or the range
  ///   ends past pose_count.
  /// @throws NotFoundError if there is no such path.
  std::vector<Pose> LoadPoses(const std::string& id, std::int64_t first_index, std::int64_t count);

  /// Deletes the path and its poses.
  /// @throws NotFoundError if there is no such path.
  /// @throws FailedPreconditionError if a run executed it (runs must stay traceable).
  void Delete(const std::string& id);

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
