#include "migrations.h"

#include <SQLiteCpp/Database.h>
#include <SQLiteCpp/Transaction.h>

#include <stdexcept>

#include <spdlog/spdlog.h>

#include "cellsrv/storage/errors.h"

namespace cellsrv::storage::internal {
namespace {

// Conventions of the schema: ids are TEXT primary keys (validated resource ids); times are
// INTEGER unix microseconds UTC; a pose is 7 REAL columns x_mm, y_mm, z_mm, qw, qx, qy, qz;
// every record names what produced it (`produced_by`, an operation name) and, through foreign
// keys, the calibrations, edge model and reference part it used. Deletes of referenced rows are
// refused (no ON DELETE on those keys); only a record's own parts cascade.
constexpr const char* kSchemaV1 = R"sql(
CREATE TABLE calibrations (
  id TEXT PRIMARY KEY NOT NULL,
  kind TEXT NOT NULL CHECK (kind IN ('laser', 'tool', 'overhead_camera')),
  display_name TEXT NOT NULL,
  -- T_wrist_laser or T_wrist_tool; NULL for overhead_camera.
  x_mm REAL, y_mm REAL, z_mm REAL, qw REAL, qx REAL, qy REAL, qz REAL,
  -- Camera model parameters for overhead_camera (encoded by the vision code); NULL otherwise.
  camera_parameters BLOB,
  rms_residual_mm REAL NOT NULL,
  inliers INTEGER NOT NULL,
  iterations INTEGER NOT NULL,
  converged INTEGER NOT NULL CHECK (converged IN (0, 1)),
  produced_by TEXT NOT NULL,
  create_time_us INTEGER NOT NULL,
  UNIQUE (id, kind),
  CHECK ((kind = 'overhead_camera') = (x_mm IS NULL)),
  CHECK ((kind = 'overhead_camera') = (camera_parameters IS NOT NULL))
);
CREATE INDEX calibrations_by_time ON calibrations (create_time_us, id);
CREATE INDEX calibrations_by_kind_time ON calibrations (kind, create_time_us, id);
-- Calibration versions are immutable: a new calibration is a new row.
CREATE TRIGGER calibrations_are_immutable BEFORE UPDATE ON calibrations
BEGIN
  SELECT RAISE(ABORT, 'calibration versions are immutable');
END;

-- At most one row per kind, and the composite key makes the active calibration's kind match.
CREATE TABLE active_calibrations (
  kind TEXT PRIMARY KEY NOT NULL,
  calibration_id TEXT NOT NULL UNIQUE,
  FOREIGN KEY (calibration_id, kind) REFERENCES calibrations (id, kind)
) WITHOUT ROWID;

CREATE TABLE edge_models (
  id TEXT PRIMARY KEY NOT NULL,
  display_name TEXT NOT NULL,
  parameters_json TEXT NOT NULL CHECK (json_valid(parameters_json)),
  sample_profile BLOB NOT NULL,
  produced_by TEXT NOT NULL,
  create_time_us INTEGER NOT NULL
);
CREATE INDEX edge_models_by_time ON edge_models (create_time_us, id);

CREATE TABLE reference_parts (
  id TEXT PRIMARY KEY NOT NULL,
  display_name TEXT NOT NULL,
  key_areas_json TEXT NOT NULL CHECK (json_valid(key_areas_json)),
  reference_scans BLOB NOT NULL,
  template_png BLOB NOT NULL,
  produced_by TEXT NOT NULL,
  create_time_us INTEGER NOT NULL
);
CREATE INDEX reference_parts_by_time ON reference_parts (create_time_us, id);

CREATE TABLE reference_part_calibrations (
  reference_part_id TEXT NOT NULL REFERENCES reference_parts (id) ON DELETE CASCADE,
  calibration_id TEXT NOT NULL REFERENCES calibrations (id),
  PRIMARY KEY (reference_part_id, calibration_id)
) WITHOUT ROWID;
CREATE INDEX reference_part_calibrations_by_calibration
  ON reference_part_calibrations (calibration_id);

CREATE TABLE paths (
  id TEXT PRIMARY KEY NOT NULL,
  display_name TEXT NOT NULL,
  kind TEXT NOT NULL CHECK (kind IN ('coarse', 'fine')),
  edge_model_id TEXT NOT NULL REFERENCES edge_models (id),
  reference_part_id TEXT REFERENCES reference_parts (id),
  produced_by TEXT NOT NULL,
  create_time_us INTEGER NOT NULL,
  -- Summary of the poses, for SQL queries without decoding them.
  pose_count INTEGER NOT NULL CHECK (pose_count >= 1),
  length_mm REAL NOT NULL,
  bbox_min_x_mm REAL NOT NULL, bbox_min_y_mm REAL NOT NULL, bbox_min_z_mm REAL NOT NULL,
  bbox_max_x_mm REAL NOT NULL, bbox_max_y_mm REAL NOT NULL, bbox_max_z_mm REAL NOT NULL,
  -- Chunk size the poses were written with; every chunk but the last holds this many.
  poses_per_chunk INTEGER NOT NULL CHECK (poses_per_chunk >= 1)
);
CREATE INDEX paths_by_time ON paths (create_time_us, id);
CREATE INDEX paths_by_kind_time ON paths (kind, create_time_us, id);
CREATE INDEX paths_by_edge_model ON paths (edge_model_id);
CREATE INDEX paths_by_reference_part ON paths (reference_part_id);

CREATE TABLE path_calibrations (
  path_id TEXT NOT NULL REFERENCES paths (id) ON DELETE CASCADE,
  calibration_id TEXT NOT NULL REFERENCES calibrations (id),
  PRIMARY KEY (path_id, calibration_id)
) WITHOUT ROWID;
CREATE INDEX path_calibrations_by_calibration ON path_calibrations (calibration_id);

-- A path's poses, packed (see pose_codec.h) in chunks so a range load reads only the chunks it
-- needs. Chunk k holds poses [first_index, first_index + pose_count).
CREATE TABLE path_pose_chunks (
  path_id TEXT NOT NULL REFERENCES paths (id) ON DELETE CASCADE,
  chunk_index INTEGER NOT NULL,
  first_index INTEGER NOT NULL,
  pose_count INTEGER NOT NULL CHECK (pose_count >= 1),
  data BLOB NOT NULL CHECK (length(data) = 56 * pose_count),
  PRIMARY KEY (path_id, chunk_index)
) WITHOUT ROWID;

CREATE TABLE runs (
  id TEXT PRIMARY KEY NOT NULL,
  path_id TEXT NOT NULL REFERENCES paths (id),
  -- T_base_part: the part pose the path was moved by.
  part_x_mm REAL NOT NULL, part_y_mm REAL NOT NULL, part_z_mm REAL NOT NULL,
  part_qw REAL NOT NULL, part_qx REAL NOT NULL, part_qy REAL NOT NULL, part_qz REAL NOT NULL,
  status TEXT NOT NULL CHECK (status IN ('succeeded', 'failed', 'cancelled')),
  status_message TEXT NOT NULL,
  produced_by TEXT NOT NULL,
  create_time_us INTEGER NOT NULL,
  -- Summary of the tracking-error series; the statistics are NULL without samples.
  sample_count INTEGER NOT NULL CHECK (sample_count >= 0),
  mean_abs_error_mm REAL,
  rms_error_mm REAL,
  max_abs_error_mm REAL,
  -- Packed (s_mm, error_mm) samples, see pose_codec.h.
  tracking_error BLOB NOT NULL CHECK (length(tracking_error) = 16 * sample_count)
);
CREATE INDEX runs_by_time ON runs (create_time_us, id);
CREATE INDEX runs_by_path_time ON runs (path_id, create_time_us, id);

CREATE TABLE run_calibrations (
  run_id TEXT NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
  calibration_id TEXT NOT NULL REFERENCES calibrations (id),
  PRIMARY KEY (run_id, calibration_id)
) WITHOUT ROWID;
CREATE INDEX run_calibrations_by_calibration ON run_calibrations (calibration_id);

CREATE TABLE audit_log (
  sequence INTEGER PRIMARY KEY AUTOINCREMENT,
  time_us INTEGER NOT NULL,
  actor TEXT NOT NULL,
  action TEXT NOT NULL,
  resource_name TEXT NOT NULL,
  details TEXT NOT NULL
);
CREATE INDEX audit_log_by_resource ON audit_log (resource_name, sequence);
)sql";

// Row views over the packed data for ad-hoc SQL. They need the pose_x(...) family of functions,
// which every Database registers; other tools load them with `.load cellsrv_sqlite`.
constexpr const char* kSchemaV2 = R"sql(
CREATE VIEW path_poses (path_id, pose_index, x_mm, y_mm, z_mm, qw, qx, qy, qz) AS
  WITH RECURSIVE slot (i) AS (SELECT 0 UNION ALL SELECT i + 1 FROM slot WHERE i < 511)
  SELECT c.path_id, c.first_index + slot.i,
         pose_x(c.data, slot.i), pose_y(c.data, slot.i), pose_z(c.data, slot.i),
         pose_qw(c.data, slot.i), pose_qx(c.data, slot.i), pose_qy(c.data, slot.i),
         pose_qz(c.data, slot.i)
  FROM path_pose_chunks AS c JOIN slot ON slot.i < c.pose_count;

CREATE VIEW run_tracking_error (run_id, sample_index, s_mm, error_mm) AS
  WITH RECURSIVE slot (i) AS (
    SELECT 0 WHERE (SELECT max(sample_count) FROM runs) > 0
    UNION ALL
    SELECT i + 1 FROM slot WHERE i + 1 < (SELECT max(sample_count) FROM runs))
  SELECT r.id, slot.i, sample_s(r.tracking_error, slot.i), sample_error(r.tracking_error, slot.i)
  FROM runs AS r JOIN slot ON slot.i < r.sample_count;
)sql";

// A calibration's quality report: what it was computed from, named quality figures, the robot
// poses it used with their residuals, and the covariance of its parameters. The figures and
// poses are the calibration's own parts, so unlike the references to calibrations elsewhere
// their keys cascade: deleting a version deletes its report. Like the version itself they are
// immutable. Versions stored before this migration read back with an empty report.
constexpr const char* kSchemaV3 = R"sql(
ALTER TABLE calibrations ADD COLUMN inputs TEXT NOT NULL DEFAULT '';
-- Names of the covariance's rows and columns, comma-separated (labels hold no comma); '' for none.
ALTER TABLE calibrations ADD COLUMN covariance_labels TEXT NOT NULL DEFAULT '';
-- The covariance, row-major, as packed little-endian doubles (see pose_codec.h): 8 bytes times
-- the number of labels squared; NULL without labels.
ALTER TABLE calibrations ADD COLUMN covariance BLOB CHECK (
  CASE
    WHEN covariance IS NULL THEN covariance_labels = ''
    ELSE covariance_labels <> '' AND typeof(covariance) = 'blob' AND length(covariance) =
      8 * (length(covariance_labels) - length(replace(covariance_labels, ',', '')) + 1)
        * (length(covariance_labels) - length(replace(covariance_labels, ',', '')) + 1)
  END);

CREATE TABLE calibration_figures (
  calibration_id TEXT NOT NULL REFERENCES calibrations (id) ON DELETE CASCADE,
  position INTEGER NOT NULL CHECK (position >= 0),
  -- snake_case, ending in its unit where it has one (rms_residual_mm, condition_number).
  name TEXT NOT NULL CHECK (name GLOB '[a-z]*' AND name NOT GLOB '*[^a-z0-9_]*'),
  value REAL NOT NULL,
  PRIMARY KEY (calibration_id, position),
  UNIQUE (calibration_id, name)
) WITHOUT ROWID;
CREATE TRIGGER calibration_figures_are_immutable BEFORE UPDATE ON calibration_figures
BEGIN
  SELECT RAISE(ABORT, 'calibration reports are immutable');
END;

-- The robot poses a calibration used: T_base_wrist (the flange pose the controller reported)
-- and its residual in the final fit.
CREATE TABLE calibration_poses (
  calibration_id TEXT NOT NULL REFERENCES calibrations (id) ON DELETE CASCADE,
  pose_index INTEGER NOT NULL CHECK (pose_index >= 0),
  stage TEXT NOT NULL CHECK (stage <> ''),
  x_mm REAL NOT NULL, y_mm REAL NOT NULL, z_mm REAL NOT NULL,
  qw REAL NOT NULL, qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL,
  residual_mm REAL NOT NULL CHECK (residual_mm >= 0),
  PRIMARY KEY (calibration_id, pose_index)
) WITHOUT ROWID;
CREATE TRIGGER calibration_poses_are_immutable BEFORE UPDATE ON calibration_poses
BEGIN
  SELECT RAISE(ABORT, 'calibration reports are immutable');
END;
)sql";

// Part localisation. A reference part records its part frame as taught (T_base_part: the sample
// part's frame in the robot base frame); parts stored before this migration read back with the
// identity. A localisation is one fine localisation of a new part against a reference part:
// the pose found, the coarse pose it started from, its quality figures and the scans it used.
// Like calibrations, localisations are immutable; a run names the localisation whose pose it
// was moved by (NULL for runs stored before this migration or moved by a given pose).
constexpr const char* kSchemaV4 = R"sql(
ALTER TABLE reference_parts ADD COLUMN x_mm REAL NOT NULL DEFAULT 0;
ALTER TABLE reference_parts ADD COLUMN y_mm REAL NOT NULL DEFAULT 0;
ALTER TABLE reference_parts ADD COLUMN z_mm REAL NOT NULL DEFAULT 0;
ALTER TABLE reference_parts ADD COLUMN qw REAL NOT NULL DEFAULT 1;
ALTER TABLE reference_parts ADD COLUMN qx REAL NOT NULL DEFAULT 0;
ALTER TABLE reference_parts ADD COLUMN qy REAL NOT NULL DEFAULT 0;
ALTER TABLE reference_parts ADD COLUMN qz REAL NOT NULL DEFAULT 0;
-- The 2D reference for the overhead camera (the localisation code owns its JSON); '' for none.
ALTER TABLE reference_parts ADD COLUMN silhouette_json TEXT NOT NULL DEFAULT '';

CREATE TABLE localisations (
  id TEXT PRIMARY KEY NOT NULL,
  reference_part_id TEXT NOT NULL REFERENCES reference_parts (id),
  -- T_base_part: the pose found for the new part's frame.
  x_mm REAL NOT NULL, y_mm REAL NOT NULL, z_mm REAL NOT NULL,
  qw REAL NOT NULL, qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL,
  -- coarse_T_base_part: where the fine localisation started.
  coarse_x_mm REAL NOT NULL, coarse_y_mm REAL NOT NULL, coarse_z_mm REAL NOT NULL,
  coarse_qw REAL NOT NULL, coarse_qx REAL NOT NULL, coarse_qy REAL NOT NULL,
  coarse_qz REAL NOT NULL,
  coarse_source TEXT NOT NULL CHECK (coarse_source IN ('overhead_camera', 'given')),
  rms_mm REAL NOT NULL CHECK (rms_mm >= 0),
  inlier_fraction REAL NOT NULL CHECK (inlier_fraction >= 0 AND inlier_fraction <= 1),
  iterations INTEGER NOT NULL CHECK (iterations >= 0),
  converged INTEGER NOT NULL CHECK (converged IN (0, 1)),
  degenerate INTEGER NOT NULL CHECK (degenerate IN (0, 1)),
  -- Smallest over largest eigenvalue of the registration's normal matrix.
  condition REAL NOT NULL CHECK (condition >= 0),
  -- How far the fine pose moved from the coarse one.
  translation_correction_mm REAL NOT NULL CHECK (translation_correction_mm >= 0),
  rotation_correction_rad REAL NOT NULL CHECK (rotation_correction_rad >= 0),
  -- The overhead camera's match score (0 for a given coarse pose), and whether the silhouette
  -- was symmetric for it.
  coarse_score REAL NOT NULL CHECK (coarse_score >= 0 AND coarse_score <= 1),
  coarse_symmetric INTEGER NOT NULL CHECK (coarse_symmetric IN (0, 1)),
  -- The new part's key-area scans, as the localisation code serialises them; may be empty.
  scans BLOB NOT NULL,
  produced_by TEXT NOT NULL,
  create_time_us INTEGER NOT NULL
);
CREATE INDEX localisations_by_time ON localisations (create_time_us, id);
CREATE INDEX localisations_by_reference_part_time
  ON localisations (reference_part_id, create_time_us, id);
CREATE TRIGGER localisations_are_immutable BEFORE UPDATE ON localisations
BEGIN
  SELECT RAISE(ABORT, 'localisations are immutable');
END;

CREATE TABLE localisation_calibrations (
  localisation_id TEXT NOT NULL REFERENCES localisations (id) ON DELETE CASCADE,
  calibration_id TEXT NOT NULL REFERENCES calibrations (id),
  PRIMARY KEY (localisation_id, calibration_id)
) WITHOUT ROWID;
CREATE INDEX localisation_calibrations_by_calibration
  ON localisation_calibrations (calibration_id);
CREATE TRIGGER localisation_calibrations_are_immutable BEFORE UPDATE ON localisation_calibrations
BEGIN
  SELECT RAISE(ABORT, 'localisations are immutable');
END;

-- The overhead camera's images of the empty table, the background the 2D coarse pose tells a
-- part from; the newest is the one in use.
CREATE TABLE table_backgrounds (
  id TEXT PRIMARY KEY NOT NULL,
  image_png BLOB NOT NULL,
  calibration_id TEXT NOT NULL REFERENCES calibrations (id),
  produced_by TEXT NOT NULL,
  create_time_us INTEGER NOT NULL
);
CREATE INDEX table_backgrounds_by_time ON table_backgrounds (create_time_us, id);
CREATE INDEX table_backgrounds_by_calibration ON table_backgrounds (calibration_id);

ALTER TABLE runs ADD COLUMN localisation_id TEXT REFERENCES localisations (id);
CREATE INDEX runs_by_localisation ON runs (localisation_id);
)sql";

// Runs for path execution. A run now executes either a stored path (path_id) or a path given in
// the request (given_path_label and given_poses, e.g. from a CAD model), in a motion mode, with a
// tool pose from the tool calibration or from the drawing, at a commanded speed; it records the
// scanner profiles it used, how long the cell took, more statistics of the tracking error, and
// the speed and profile of every sample.
//
// SQLite cannot add CHECKs or make path_id nullable in place, so `runs` is rebuilt (SQLite's
// table-rebuild procedure) and every row is copied and converted. The migration runs in the
// runner's transaction with foreign_keys=ON, which cannot be switched off there; the order below
// keeps that safe: with foreign keys on, DROP TABLE runs first deletes every run, which would
// cascade to run_calibrations, so the calibration links are set aside in a plain table, their
// table is dropped before runs and recreated (with the same definition) after the rename.
// Runs stored before this migration read back as a blended run with the tool calibration's
// source and an identity tool pose, speed 0 (unknown), no profiles, no cell time, path length 0,
// and per-sample speeds and profile sequences of 0; their percentiles and covered length are
// computed from their samples here (this needs the sample_s and sample_error functions, which
// Database::Open registers before migrating).
constexpr const char* kSchemaV5 = R"sql(
CREATE TABLE runs_new (
  id TEXT PRIMARY KEY NOT NULL,
  -- The stored path executed; NULL when the path was given in the request (e.g. from a CAD
  -- model).
  path_id TEXT REFERENCES paths (id),
  -- What a given path is (its source, e.g. the CAD file and feature); '' for a stored path.
  given_path_label TEXT NOT NULL DEFAULT '',
  -- The given path's poses T_base_feature, packed like path_pose_chunks.data (56 bytes a pose,
  -- see pose_codec.h); NULL for a stored path.
  given_poses BLOB CHECK (given_poses IS NULL OR (typeof(given_poses) = 'blob'
    AND length(given_poses) > 0 AND length(given_poses) % 56 = 0)),
  -- The localisation whose pose the path was moved by; NULL for a given part pose (and for runs
  -- stored before schema version 4).
  localisation_id TEXT REFERENCES localisations (id),
  -- T_base_part: the part pose the path was moved by.
  part_x_mm REAL NOT NULL, part_y_mm REAL NOT NULL, part_z_mm REAL NOT NULL,
  part_qw REAL NOT NULL, part_qx REAL NOT NULL, part_qy REAL NOT NULL, part_qz REAL NOT NULL,
  -- How the robot moved through the poses: blended continuous motion or stop at every pose.
  mode TEXT NOT NULL CHECK (mode IN ('blended', 'point_to_point')),
  -- Where T_wrist_tool came from: the tool calibration (named in run_calibrations) or the tool's
  -- drawing.
  tool_source TEXT NOT NULL CHECK (tool_source IN ('calibration', 'drawing')),
  -- T_wrist_tool: the tool pose used.
  tool_x_mm REAL NOT NULL, tool_y_mm REAL NOT NULL, tool_z_mm REAL NOT NULL,
  tool_qw REAL NOT NULL, tool_qx REAL NOT NULL, tool_qy REAL NOT NULL, tool_qz REAL NOT NULL,
  -- The commanded tool speed along the path; 0 means unknown (runs stored before this column).
  speed_mm_per_s REAL NOT NULL CHECK (speed_mm_per_s >= 0),
  status TEXT NOT NULL CHECK (status IN ('succeeded', 'failed', 'cancelled')),
  status_message TEXT NOT NULL,
  produced_by TEXT NOT NULL,
  create_time_us INTEGER NOT NULL,
  -- Length of the poses executed (after moving by the part pose).
  path_length_mm REAL NOT NULL DEFAULT 0 CHECK (path_length_mm >= 0),
  -- The sequence numbers of the run's first and last scanner profiles; 0 and 0 when none.
  first_profile_sequence INTEGER NOT NULL DEFAULT 0 CHECK (first_profile_sequence >= 0),
  last_profile_sequence INTEGER NOT NULL DEFAULT 0
    CHECK (last_profile_sequence >= first_profile_sequence),
  -- Seconds of cell time the run took.
  cell_time_s REAL NOT NULL DEFAULT 0 CHECK (cell_time_s >= 0),
  -- Summary of the tracking-error series; the statistics are NULL without samples. The
  -- percentiles are of |error_mm| by the nearest-rank method.
  sample_count INTEGER NOT NULL CHECK (sample_count >= 0),
  mean_abs_error_mm REAL,
  rms_error_mm REAL,
  max_abs_error_mm REAL,
  p50_abs_error_mm REAL,
  p95_abs_error_mm REAL,
  -- max(s_mm) - min(s_mm) of the samples; 0 without samples.
  covered_length_mm REAL NOT NULL DEFAULT 0 CHECK (covered_length_mm >= 0),
  -- Packed (s_mm, error_mm) samples, see pose_codec.h.
  tracking_error BLOB NOT NULL CHECK (length(tracking_error) = 16 * sample_count),
  -- speed_mm_per_s of each sample, packed little-endian doubles (8 bytes a sample).
  tracking_speeds BLOB NOT NULL CHECK (typeof(tracking_speeds) = 'blob'
    AND length(tracking_speeds) = 8 * sample_count),
  -- The scanner profile sequence of each sample, packed little-endian int64 (8 bytes a sample).
  tracking_sequences BLOB NOT NULL CHECK (typeof(tracking_sequences) = 'blob'
    AND length(tracking_sequences) = 8 * sample_count),
  -- Exactly one of a stored path and a given one, and given poses exactly for a given path.
  CHECK ((path_id IS NOT NULL) <> (given_path_label <> '')),
  CHECK ((path_id IS NULL) = (given_poses IS NOT NULL))
);

INSERT INTO runs_new (id, path_id, given_path_label, given_poses, localisation_id, part_x_mm,
    part_y_mm, part_z_mm, part_qw, part_qx, part_qy, part_qz, mode, tool_source, tool_x_mm,
    tool_y_mm, tool_z_mm, tool_qw, tool_qx, tool_qy, tool_qz, speed_mm_per_s, status,
    status_message, produced_by, create_time_us, path_length_mm, first_profile_sequence,
    last_profile_sequence, cell_time_s, sample_count, mean_abs_error_mm, rms_error_mm,
    max_abs_error_mm, p50_abs_error_mm, p95_abs_error_mm, covered_length_mm, tracking_error,
    tracking_speeds, tracking_sequences)
  SELECT id, path_id, '', NULL, localisation_id, part_x_mm, part_y_mm, part_z_mm, part_qw,
         part_qx, part_qy, part_qz, 'blended', 'calibration', 0, 0, 0, 1, 0, 0, 0, 0, status,
         status_message, produced_by, create_time_us, 0, 0, 0, 0, sample_count,
         mean_abs_error_mm, rms_error_mm, max_abs_error_mm, NULL, NULL, 0, tracking_error,
         zeroblob(8 * sample_count), zeroblob(8 * sample_count)
  FROM runs;

-- The old rows' percentiles and covered length, from their samples ranked by |error_mm|.
CREATE TABLE run_samples_v4 AS
  WITH RECURSIVE slot (i) AS (
    SELECT 0 WHERE (SELECT max(sample_count) FROM runs) > 0
    UNION ALL
    SELECT i + 1 FROM slot WHERE i + 1 < (SELECT max(sample_count) FROM runs))
  SELECT r.id AS run_id, sample_s(r.tracking_error, slot.i) AS s_mm,
         abs(sample_error(r.tracking_error, slot.i)) AS abs_error_mm,
         row_number() OVER (PARTITION BY r.id
                            ORDER BY abs(sample_error(r.tracking_error, slot.i))) AS error_rank
  FROM runs AS r JOIN slot ON slot.i < r.sample_count;
UPDATE runs_new SET
  p50_abs_error_mm = (SELECT abs_error_mm FROM run_samples_v4
                      WHERE run_id = runs_new.id AND error_rank = (sample_count + 1) / 2),
  p95_abs_error_mm = (SELECT abs_error_mm FROM run_samples_v4
                      WHERE run_id = runs_new.id AND error_rank = (95 * sample_count + 99) / 100),
  covered_length_mm = (SELECT max(s_mm) - min(s_mm) FROM run_samples_v4
                       WHERE run_id = runs_new.id)
WHERE sample_count > 0;
DROP TABLE run_samples_v4;

-- The calibration links, set aside while runs is replaced (see above).
CREATE TABLE run_calibrations_v4 AS SELECT run_id, calibration_id FROM run_calibrations;
DROP VIEW run_tracking_error;
DROP TABLE run_calibrations;
DROP TABLE runs;
ALTER TABLE runs_new RENAME TO runs;
CREATE INDEX runs_by_time ON runs (create_time_us, id);
CREATE INDEX runs_by_path_time ON runs (path_id, create_time_us, id);
CREATE INDEX runs_by_localisation ON runs (localisation_id);

CREATE TABLE run_calibrations (
  run_id TEXT NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
  calibration_id TEXT NOT NULL REFERENCES calibrations (id),
  PRIMARY KEY (run_id, calibration_id)
) WITHOUT ROWID;
CREATE INDEX run_calibrations_by_calibration ON run_calibrations (calibration_id);
INSERT INTO run_calibrations (run_id, calibration_id)
  SELECT run_id, calibration_id FROM run_calibrations_v4;
DROP TABLE run_calibrations_v4;

CREATE VIEW run_tracking_error (run_id, sample_index, s_mm, error_mm, speed_mm_per_s,
                                profile_sequence) AS
  WITH RECURSIVE slot (i) AS (
    SELECT 0 WHERE (SELECT max(sample_count) FROM runs) > 0
    UNION ALL
    SELECT i + 1 FROM slot WHERE i + 1 < (SELECT max(sample_count) FROM runs))
  SELECT r.id, slot.i, sample_s(r.tracking_error, slot.i), sample_error(r.tracking_error, slot.i),
         sample_speed(r.tracking_speeds, slot.i), sample_sequence(r.tracking_sequences, slot.i)
  FROM runs AS r JOIN slot ON slot.i < r.sample_count;
)sql";

constexpr Migration kMigrations[] = {
    {1, "tables for calibrations, edge models, reference parts, paths, runs, audit log", kSchemaV1},
    {2, "views path_poses and run_tracking_error over the packed data", kSchemaV2},
    {3, "calibration reports: inputs, figures, poses and covariance", kSchemaV3},
    {4,
     "part localisation: reference part frames and silhouettes, localisations, table "
     "backgrounds, runs.localisation_id",
     kSchemaV4},
    {5,
     "runs for path execution: given paths, mode, tool, speed, profiles, percentiles and the "
     "speed and profile of every sample",
     kSchemaV5},
};

int ReadUserVersion(SQLite::Database& db) { return db.execAndGet("PRAGMA user_version").getInt(); }

}  // namespace

std::span<const Migration> SchemaMigrations() { return kMigrations; }

std::vector<int> ApplyMigrations(SQLite::Database& db, const std::string& path,
                                 std::span<const Migration> migrations) {
  for (std::size_t i = 0; i < migrations.size(); ++i) {
    if (migrations[i].version != static_cast<int>(i) + 1) {
      throw std::logic_error("schema migrations must be numbered 1, 2, 3, ... in order");
    }
  }
  const int latest = static_cast<int>(migrations.size());
  const int found = ReadUserVersion(db);
  if (found > latest) {
    throw SchemaVersionError(path, found, latest);
  }
  std::vector<int> applied;
  for (const Migration& migration : migrations) {
    if (migration.version <= found) {
      continue;
    }
    SQLite::Transaction transaction(db, SQLite::TransactionBehavior::IMMEDIATE);
    // Another process may have migrated between our first read and taking the write lock.
    const int current = ReadUserVersion(db);
    if (current > latest) {
      throw SchemaVersionError(path, current, latest);
    }
    if (current >= migration.version) {
      continue;
    }
    db.exec(migration.sql);
    db.exec("PRAGMA user_version = " + std::to_string(migration.version));
    transaction.commit();
    applied.push_back(migration.version);
    spdlog::info("storage: {} migrated to schema version {} ({})", path, migration.version,
                 migration.description);
  }
  return applied;
}

}  // namespace cellsrv::storage::internal
