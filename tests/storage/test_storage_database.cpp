// Database: open, pragmas, migrations, transactions, backup, ad-hoc queries.

#include <SQLiteCpp/Database.h>

#include <bit>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <initializer_list>
#include <optional>
#include <stdexcept>
#include <vector>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/edge_model_repository.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/localisation_repository.h"
#include "cellsrv/storage/path_repository.h"
#include "cellsrv/storage/reference_part_repository.h"
#include "cellsrv/storage/resources.h"
#include "cellsrv/storage/run_repository.h"
#include "migrations.h"
#include "storage_test_util.h"

namespace cellsrv::storage {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing::MakeCalibration;
using testing::MakeEdgeModel;
using testing::MakePath;
using testing::ScratchDir;

std::int64_t QueryInt(Database& db, const std::string& sql) {
  return std::get<std::int64_t>(db.Query(sql).rows.at(0).at(0));
}

std::string QueryText(Database& db, const std::string& sql) {
  return std::get<std::string>(db.Query(sql).rows.at(0).at(0));
}

TEST(StorageDatabaseTest, InMemoryDatabaseIsMigrated) {
  auto db = Database::Open(":memory:");
  EXPECT_EQ(db->path(), ":memory:");
  EXPECT_EQ(db->schema_version(), Database::supported_schema_version());
  EXPECT_THAT(db->applied_migrations(), ElementsAre(1, 2, 3, 4, 5));
  EXPECT_EQ(QueryInt(*db, "SELECT foreign_keys FROM pragma_foreign_keys"), 1);
  EXPECT_EQ(db->IntegrityCheck(), "ok");
}

TEST(StorageDatabaseTest, FileDatabaseIsWalWithFullSyncAndBusyTimeout) {
  ScratchDir dir("pragmas");
  DatabaseOptions options;
  options.busy_timeout = std::chrono::milliseconds(1234);
  auto db = Database::Open(dir.File("cell.db"), options);
  EXPECT_EQ(QueryText(*db, "SELECT journal_mode FROM pragma_journal_mode"), "wal");
  EXPECT_EQ(QueryInt(*db, "SELECT synchronous FROM pragma_synchronous"), 2);  // FULL
  EXPECT_EQ(QueryInt(*db, "SELECT foreign_keys FROM pragma_foreign_keys"), 1);
  EXPECT_EQ(QueryInt(*db, "SELECT timeout FROM pragma_busy_timeout"), 1234);
}

TEST(StorageDatabaseTest, MigratesAnEmptyFileOnceAndReopensWithoutMigrating) {
  ScratchDir dir("migrate");
  const std::string file = dir.File("cell.db");
  {
    auto db = Database::Open(file);
    EXPECT_THAT(db->applied_migrations(), ElementsAre(1, 2, 3, 4, 5));
    EXPECT_EQ(db->schema_version(), 5);
    EdgeModelRepository(*db).Create(MakeEdgeModel("edge-1"));
  }
  for (int reopen = 0; reopen < 2; ++reopen) {
    auto db = Database::Open(file);
    EXPECT_TRUE(db->applied_migrations().empty());
    EXPECT_EQ(db->schema_version(), 5);
    // Re-running migration 1 would have failed (tables exist) or wiped data; the data is there.
    EXPECT_EQ(EdgeModelRepository(*db).Get("edge-1").display_name, "Edge edge-1");
  }
}

TEST(StorageDatabaseTest, UpgradeAppliesOnlyTheMissingMigrations) {
  ScratchDir dir("upgrade");
  const std::string file = dir.File("cell.db");
  {
    SQLite::Database raw(file, SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
    const auto all = internal::SchemaMigrations();
    EXPECT_THAT(internal::ApplyMigrations(raw, file, all.first(1)), ElementsAre(1));
  }
  auto db = Database::Open(file);
  EXPECT_THAT(db->applied_migrations(), ElementsAre(2, 3, 4, 5));
  EXPECT_EQ(db->schema_version(), 5);
}

TEST(StorageDatabaseTest, Version2FileMigratesAndItsCalibrationsReadBackWithAnEmptyReport) {
  ScratchDir dir("upgrade-v2");
  const std::string file = dir.File("cell.db");
  {
    // A file as a version-2 build left it, with a calibration in the version-2 columns.
    SQLite::Database raw(file, SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
    EXPECT_THAT(internal::ApplyMigrations(raw, file, internal::SchemaMigrations().first(2)),
                ElementsAre(1, 2));
    raw.exec(
        "INSERT INTO calibrations (id, kind, display_name, x_mm, y_mm, z_mm, qw, qx, qy, qz, "
        "rms_residual_mm, inliers, iterations, converged, produced_by, create_time_us) "
        "VALUES ('laser-old', 'laser', 'Old laser', 1.5, -2.25, 130, 1, 0, 0, 0, 0.03, 300, 9, 1, "
        "'operations/calibrate-laser-1', 1000);"
        "INSERT INTO active_calibrations (kind, calibration_id) VALUES ('laser', 'laser-old');");
  }
  auto db = Database::Open(file);
  EXPECT_THAT(db->applied_migrations(), ElementsAre(3, 4, 5));
  EXPECT_EQ(db->schema_version(), 5);
  EXPECT_EQ(db->IntegrityCheck(), "ok");
  EXPECT_TRUE(db->Query("SELECT * FROM pragma_foreign_key_check").rows.empty());

  CalibrationRepository calibrations(*db);
  const Calibration old = calibrations.Get("laser-old");
  EXPECT_EQ(old.display_name, "Old laser");
  EXPECT_EQ(old.quality.inliers, 300);
  EXPECT_EQ(old.produced_by, "operations/calibrate-laser-1");
  EXPECT_TRUE(old.active);
  EXPECT_TRUE(old.report.inputs.empty());
  EXPECT_TRUE(old.report.figures.empty());
  EXPECT_TRUE(old.report.poses.empty());
  EXPECT_TRUE(old.report.covariance_labels.empty());
  EXPECT_TRUE(old.report.covariance.empty());

  // The migrated file takes new versions with a report, and the old one can still be deleted.
  Calibration next = MakeCalibration("laser-new", CalibrationKind::kLaser, 2000);
  next.report.inputs = "ball at (350, -250, 60) mm";
  next.report.figures = {{"rms_residual_mm", 0.02}};
  next.report.poses = {{"translation", *next.T_wrist_x, 0.01}};
  next.report.covariance_labels = {"tx_mm", "ty_mm"};
  next.report.covariance = {1e-4, 0.0, 0.0, 2e-4};
  calibrations.Create(next);
  calibrations.Delete("laser-old");
  const Calibration got = calibrations.GetActive(CalibrationKind::kLaser);
  EXPECT_EQ(got.id, "laser-new");
  EXPECT_EQ(got.report.inputs, next.report.inputs);
  ASSERT_EQ(got.report.figures.size(), 1u);
  EXPECT_EQ(got.report.figures[0].value, 0.02);
  ASSERT_EQ(got.report.poses.size(), 1u);
  EXPECT_EQ(got.report.poses[0].stage, "translation");
  EXPECT_EQ(got.report.covariance, next.report.covariance);
  EXPECT_EQ(db->IntegrityCheck(), "ok");
}

TEST(StorageDatabaseTest, Version3FileMigratesAndKeepsItsRows) {
  ScratchDir dir("upgrade-v3");
  const std::string file = dir.File("cell.db");
  {
    // A file as a version-3 build left it: a reference part with a path taught on it, a path
    // without one, and a run.
    SQLite::Database raw(file, SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
    raw.exec("PRAGMA foreign_keys = ON");
    EXPECT_THAT(internal::ApplyMigrations(raw, file, internal::SchemaMigrations().first(3)),
                ElementsAre(1, 2, 3));
    // One pose: the identity (qw = 1.0 is 00 00 00 00 00 00 f0 3f little-endian).
    const std::string identity_pose =
        "X'000000000000000000000000000000000000000000000000000000000000f03f"
        "000000000000000000000000000000000000000000000000'";
    raw.exec(
        "INSERT INTO calibrations (id, kind, display_name, x_mm, y_mm, z_mm, qw, qx, qy, qz, "
        "rms_residual_mm, inliers, iterations, converged, produced_by, create_time_us) "
        "VALUES ('laser-old', 'laser', 'Old laser', 1.5, -2.25, 130, 1, 0, 0, 0, 0.03, 300, 9, 1, "
        "'operations/calibrate-laser-1', 1000);"
        "INSERT INTO active_calibrations (kind, calibration_id) VALUES ('laser', 'laser-old');"
        "INSERT INTO edge_models (id, display_name, parameters_json, sample_profile, produced_by, "
        "create_time_us) VALUES ('edge-old', 'Old edge', '{}', X'0102', 'operations/learn', 1100);"
        "INSERT INTO reference_parts (id, display_name, key_areas_json, reference_scans, "
        "template_png, produced_by, create_time_us) VALUES ('bracket-old', 'Old bracket', '[]', "
        "X'2a2a2a', X'', 'operations/teach-part', 1200);"
        "INSERT INTO reference_part_calibrations VALUES ('bracket-old', 'laser-old');" +
        fmt::format(
            "INSERT INTO paths (id, display_name, kind, edge_model_id, reference_part_id, "
            "produced_by, create_time_us, pose_count, length_mm, bbox_min_x_mm, bbox_min_y_mm, "
            "bbox_min_z_mm, bbox_max_x_mm, bbox_max_y_mm, bbox_max_z_mm, poses_per_chunk) "
            "VALUES ('seam-taught', '', 'fine', 'edge-old', 'bracket-old', 'operations/teach', "
            "1300, 1, 0, 0, 0, 0, 0, 0, 0, 512), "
            "('seam-loose', '', 'coarse', 'edge-old', NULL, 'operations/teach', 1400, 1, 0, 0, 0, "
            "0, 0, 0, 0, 512);"
            "INSERT INTO path_pose_chunks VALUES ('seam-taught', 0, 0, 1, {0}), "
            "('seam-loose', 0, 0, 1, {0});",
            identity_pose) +
        "INSERT INTO runs (id, path_id, part_x_mm, part_y_mm, part_z_mm, part_qw, part_qx, "
        "part_qy, part_qz, status, status_message, produced_by, create_time_us, sample_count, "
        "tracking_error) VALUES ('run-old', 'seam-taught', 800, -120.5, 3.25, 1, 0, 0, 0, "
        "'succeeded', '', 'operations/execute', 1500, 0, X'');"
        "INSERT INTO run_calibrations VALUES ('run-old', 'laser-old');");
  }
  auto db = Database::Open(file);
  EXPECT_THAT(db->applied_migrations(), ElementsAre(4, 5));
  EXPECT_EQ(db->schema_version(), 5);
  EXPECT_EQ(db->IntegrityCheck(), "ok");
  EXPECT_TRUE(db->Query("SELECT * FROM pragma_foreign_key_check").rows.empty());

  // Every row is still there; the old reference part's frame reads back as the identity.
  ReferencePartRepository parts(*db);
  PathRepository paths(*db);
  RunRepository runs(*db);
  LocalisationRepository localisations(*db);
  const ReferencePart old_part = parts.Get("bracket-old");
  EXPECT_EQ(old_part.display_name, "Old bracket");
  EXPECT_EQ(old_part.reference_scans, Blob({42, 42, 42}));
  EXPECT_THAT(old_part.calibration_ids, ElementsAre("laser-old"));
  EXPECT_EQ(old_part.create_time_us, 1200);
  EXPECT_TRUE(testing::BitEqual(old_part.T_base_part, Pose{}));
  EXPECT_EQ(paths.Get("seam-taught").reference_part_id, "bracket-old");
  EXPECT_EQ(paths.Get("seam-loose").reference_part_id, "");
  EXPECT_THAT(paths.LoadPoses("seam-loose"), ElementsAre(Pose{}));
  const storage::Run old_run = runs.Get("run-old");
  EXPECT_EQ(old_run.path_id, "seam-taught");
  EXPECT_EQ(old_run.T_base_part.position_mm, Eigen::Vector3d(800.0, -120.5, 3.25));
  EXPECT_THAT(old_run.calibration_ids, ElementsAre("laser-old"));
  EXPECT_TRUE(std::holds_alternative<std::monostate>(
      db->Query("SELECT localisation_id FROM runs WHERE id = 'run-old'").rows.at(0).at(0)));
  EXPECT_EQ(CalibrationRepository(*db).GetActive(CalibrationKind::kLaser).id, "laser-old");

  // The migrated file takes the new records, linked to the old ones.
  ReferencePart part;
  part.id = "bracket-new";
  part.key_areas_json = "[]";
  part.T_base_part.position_mm = Eigen::Vector3d(650.25, 10.5, -3.0);
  part.calibration_ids = {"laser-old"};
  part.produced_by = "operations/teach-part-2";
  const std::vector<std::string> attach = {"seam-loose"};
  parts.Create(part, attach);
  EXPECT_EQ(paths.Get("seam-loose").reference_part_id, "bracket-new");
  EXPECT_EQ(parts.Get("bracket-new").T_base_part, part.T_base_part);
  Localisation localisation;
  localisation.id = "loc-1";
  localisation.reference_part_id = "bracket-old";
  localisation.coarse_source = std::string(kCoarseSourceGiven);
  localisation.calibration_ids = {"laser-old"};
  localisation.produced_by = "operations/localise-1";
  localisations.Create(localisation);
  db->Execute("UPDATE runs SET localisation_id = 'loc-1' WHERE id = 'run-old'");
  EXPECT_THROW(localisations.Delete("loc-1"), FailedPreconditionError);
  EXPECT_THROW(parts.Delete("bracket-old"), FailedPreconditionError);
  EXPECT_EQ(localisations.List({}, "bracket-old").items.size(), 1u);
  EXPECT_EQ(db->IntegrityCheck(), "ok");
}

// Little-endian doubles as an SQL blob literal, X'...'.
std::string PackedDoublesLiteral(std::initializer_list<double> values) {
  static_assert(std::endian::native == std::endian::little, "the test writes host doubles");
  std::string literal = "X'";
  for (double value : values) {
    const auto bits = std::bit_cast<std::uint64_t>(value);
    for (int byte = 0; byte < 8; ++byte) {
      literal += fmt::format("{:02x}", (bits >> (8 * byte)) & 0xff);
    }
  }
  return literal + "'";
}

TEST(StorageDatabaseTest, Version4FileMigratesItsRunsLosslessly) {
  ScratchDir dir("upgrade-v4");
  const std::string file = dir.File("cell.db");
  // The old run's series: (s_mm, error_mm) with |error| 0.02, 0.04 and 1/99.
  const std::vector<TrackingErrorSample> old_samples = {
      {10.0, 0.02}, {10.5, -0.04}, {12.25, 1.0 / 3.0 / 33.0}};
  {
    // A file as a version-4 build left it: a stored path, a localisation, a tool calibration,
    // and a run with 3 samples linked to the calibration and moved by the localisation.
    SQLite::Database raw(file, SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
    raw.exec("PRAGMA foreign_keys = ON");
    EXPECT_THAT(internal::ApplyMigrations(raw, file, internal::SchemaMigrations().first(4)),
                ElementsAre(1, 2, 3, 4));
    const std::string identity_pose =
        "X'000000000000000000000000000000000000000000000000000000000000f03f"
        "000000000000000000000000000000000000000000000000'";
    raw.exec(
        "INSERT INTO calibrations (id, kind, display_name, x_mm, y_mm, z_mm, qw, qx, qy, qz, "
        "rms_residual_mm, inliers, iterations, converged, produced_by, create_time_us) "
        "VALUES ('tool-old', 'tool', 'Old tool', 0.5, 1.5, 180, 1, 0, 0, 0, 0.03, 300, 9, 1, "
        "'operations/calibrate-tool-1', 1000);"
        "INSERT INTO active_calibrations (kind, calibration_id) VALUES ('tool', 'tool-old');"
        "INSERT INTO edge_models (id, display_name, parameters_json, sample_profile, produced_by, "
        "create_time_us) VALUES ('edge-old', 'Old edge', '{}', X'0102', 'operations/learn', 1100);"
        "INSERT INTO reference_parts (id, display_name, key_areas_json, reference_scans, "
        "template_png, produced_by, create_time_us) VALUES ('bracket-old', 'Old bracket', '[]', "
        "X'2a', X'', 'operations/teach-part', 1200);"
        "INSERT INTO localisations (id, reference_part_id, x_mm, y_mm, z_mm, qw, qx, qy, qz, "
        "coarse_x_mm, coarse_y_mm, coarse_z_mm, coarse_qw, coarse_qx, coarse_qy, coarse_qz, "
        "coarse_source, rms_mm, inlier_fraction, iterations, converged, degenerate, condition, "
        "translation_correction_mm, rotation_correction_rad, coarse_score, coarse_symmetric, "
        "scans, produced_by, create_time_us) VALUES ('loc-old', 'bracket-old', 800, -120.5, "
        "3.25, 1, 0, 0, 0, 801, -120, 3, 1, 0, 0, 0, 'given', 0.02, 0.9, 12, 1, 0, 0.1, 1.2, "
        "0.01, 0, 0, X'', 'operations/localise', 1300);" +
        fmt::format(
            "INSERT INTO paths (id, display_name, kind, edge_model_id, reference_part_id, "
            "produced_by, create_time_us, pose_count, length_mm, bbox_min_x_mm, bbox_min_y_mm, "
            "bbox_min_z_mm, bbox_max_x_mm, bbox_max_y_mm, bbox_max_z_mm, poses_per_chunk) "
            "VALUES ('seam-old', '', 'fine', 'edge-old', 'bracket-old', 'operations/teach', "
            "1400, 1, 0, 0, 0, 0, 0, 0, 0, 512);"
            "INSERT INTO path_pose_chunks VALUES ('seam-old', 0, 0, 1, {});",
            identity_pose) +
        fmt::format(
            "INSERT INTO runs (id, path_id, part_x_mm, part_y_mm, part_z_mm, part_qw, part_qx, "
            "part_qy, part_qz, status, status_message, produced_by, create_time_us, "
            "sample_count, mean_abs_error_mm, rms_error_mm, max_abs_error_mm, tracking_error, "
            "localisation_id) VALUES ('run-old', 'seam-old', 800, -120.5, 3.25, 1, 0, 0, 0, "
            "'failed', 'lost the seam', 'operations/execute', 1500, 3, 0.025, 0.027, 0.04, {}, "
            "'loc-old'), "
            "('run-empty', 'seam-old', 0, 0, 0, 1, 0, 0, 0, 'cancelled', '', "
            "'operations/execute', 1600, 0, NULL, NULL, NULL, X'', NULL);"
            "INSERT INTO run_calibrations VALUES ('run-old', 'tool-old'), "
            "('run-empty', 'tool-old');",
            PackedDoublesLiteral({old_samples[0].s_mm, old_samples[0].error_mm, old_samples[1].s_mm,
                                  old_samples[1].error_mm, old_samples[2].s_mm,
                                  old_samples[2].error_mm})));
  }
  auto db = Database::Open(file);
  EXPECT_THAT(db->applied_migrations(), ElementsAre(5));
  EXPECT_EQ(db->schema_version(), 5);
  EXPECT_EQ(db->IntegrityCheck(), "ok");
  EXPECT_TRUE(db->Query("SELECT * FROM pragma_foreign_key_check").rows.empty());
  // Nothing of the rebuild is left behind, and the indexes are back.
  EXPECT_EQ(QueryInt(*db,
                     "SELECT count(*) FROM sqlite_schema WHERE name IN ('runs_new', "
                     "'run_calibrations_v4', 'run_samples_v4')"),
            0);
  EXPECT_EQ(QueryInt(*db,
                     "SELECT count(*) FROM sqlite_schema WHERE type = 'index' AND name IN "
                     "('runs_by_time', 'runs_by_path_time', 'runs_by_localisation', "
                     "'run_calibrations_by_calibration')"),
            4);
  // run_calibrations still references runs, and deleting a run still takes its links.
  EXPECT_EQ(QueryText(*db,
                      "SELECT \"table\" FROM pragma_foreign_key_list('run_calibrations') "
                      "WHERE \"from\" = 'run_id'"),
            "runs");

  // The old rows, as they were, with the new fields at their documented defaults.
  RunRepository runs(*db);
  const storage::Run old_run = runs.Get("run-old");
  EXPECT_EQ(old_run.path_id, "seam-old");
  EXPECT_EQ(old_run.given_path_label, "");
  EXPECT_EQ(old_run.localisation_id, std::optional<std::string>("loc-old"));
  EXPECT_EQ(old_run.T_base_part.position_mm, Eigen::Vector3d(800.0, -120.5, 3.25));
  EXPECT_EQ(old_run.mode, RunMode::kBlended);
  EXPECT_EQ(old_run.tool_source, ToolSource::kCalibration);
  EXPECT_TRUE(testing::BitEqual(old_run.T_wrist_tool, Pose{}));
  EXPECT_EQ(old_run.speed_mm_per_s, 0.0);
  EXPECT_THAT(old_run.calibration_ids, ElementsAre("tool-old"));
  EXPECT_EQ(old_run.status, RunStatus::kFailed);
  EXPECT_EQ(old_run.status_message, "lost the seam");
  EXPECT_EQ(old_run.produced_by, "operations/execute");
  EXPECT_EQ(old_run.create_time_us, 1500);
  EXPECT_EQ(old_run.path_length_mm, 0.0);
  EXPECT_EQ(old_run.first_profile_sequence, 0u);
  EXPECT_EQ(old_run.last_profile_sequence, 0u);
  EXPECT_EQ(old_run.cell_time_s, 0.0);
  const TrackingErrorSummary& summary = old_run.tracking_error;
  EXPECT_EQ(summary.sample_count, 3);
  EXPECT_EQ(summary.mean_abs_error_mm, 0.025);  // As stored, not recomputed.
  EXPECT_EQ(summary.rms_error_mm, 0.027);
  EXPECT_EQ(summary.max_abs_error_mm, 0.04);
  // Computed from the samples by the migration, as Create would: |error| sorted 1/99, 0.02,
  // 0.04, so p50 is the 2nd and p95 the 3rd; s from 10 to 12.25.
  EXPECT_EQ(summary.p50_abs_error_mm, 0.02);
  EXPECT_EQ(summary.p95_abs_error_mm, 0.04);
  EXPECT_EQ(summary.covered_length_mm, 2.25);
  // The series bit for bit, with speeds and profile sequences of 0.
  const std::vector<TrackingErrorSample> series = runs.LoadTrackingError("run-old");
  ASSERT_EQ(series.size(), 3u);
  for (std::size_t i = 0; i < series.size(); ++i) {
    EXPECT_EQ(std::bit_cast<std::uint64_t>(series[i].s_mm),
              std::bit_cast<std::uint64_t>(old_samples[i].s_mm));
    EXPECT_EQ(std::bit_cast<std::uint64_t>(series[i].error_mm),
              std::bit_cast<std::uint64_t>(old_samples[i].error_mm));
    EXPECT_EQ(std::bit_cast<std::uint64_t>(series[i].speed_mm_per_s), 0u);
    EXPECT_EQ(series[i].profile_sequence, 0);
  }
  EXPECT_TRUE(runs.LoadGivenPoses("run-old").empty());
  const QueryResult view = db->Query(
      "SELECT run_id, sample_index, s_mm, error_mm, speed_mm_per_s, profile_sequence "
      "FROM run_tracking_error ORDER BY run_id, sample_index");
  ASSERT_EQ(view.rows.size(), 3u);
  EXPECT_EQ(std::get<std::string>(view.rows[1][0]), "run-old");
  EXPECT_EQ(std::get<std::int64_t>(view.rows[1][1]), 1);
  EXPECT_EQ(std::get<double>(view.rows[1][2]), 10.5);
  EXPECT_EQ(std::get<double>(view.rows[1][3]), -0.04);
  EXPECT_EQ(std::get<double>(view.rows[1][4]), 0.0);
  EXPECT_EQ(std::get<std::int64_t>(view.rows[1][5]), 0);
  const storage::Run empty = runs.Get("run-empty");
  EXPECT_EQ(empty.status, RunStatus::kCancelled);
  EXPECT_FALSE(empty.localisation_id.has_value());
  EXPECT_EQ(empty.tracking_error.sample_count, 0);
  EXPECT_FALSE(empty.tracking_error.p50_abs_error_mm.has_value());
  EXPECT_FALSE(empty.tracking_error.p95_abs_error_mm.has_value());
  EXPECT_EQ(empty.tracking_error.covered_length_mm, 0.0);
  EXPECT_TRUE(runs.LoadTrackingError("run-empty").empty());

  // The old runs still keep what they refer to, and go with their links.
  EXPECT_THROW(PathRepository(*db).Delete("seam-old"), FailedPreconditionError);
  EXPECT_THROW(LocalisationRepository(*db).Delete("loc-old"), FailedPreconditionError);
  // The migrated file takes a run of a given path.
  storage::Run given;
  given.id = "run-new";
  given.given_path_label = "bracket.step, edge 3";
  given.localisation_id = "loc-old";
  given.speed_mm_per_s = 20.0;
  given.calibration_ids = {"tool-old"};
  given.produced_by = "operations/execute-2";
  const std::vector<Pose> poses(2);
  runs.Create(given, std::vector<TrackingErrorSample>{{0.0, 0.01, 19.5, 7}}, poses);
  EXPECT_EQ(runs.LoadGivenPoses("run-new").size(), 2u);
  EXPECT_EQ(runs.List({}, std::nullopt, std::string("loc-old")).items.size(), 2u);
  runs.Delete("run-old");
  runs.Delete("run-new");
  EXPECT_EQ(QueryInt(*db, "SELECT count(*) FROM run_calibrations"), 1);  // run-empty's.
  LocalisationRepository(*db).Delete("loc-old");
  EXPECT_THROW(PathRepository(*db).Delete("seam-old"), FailedPreconditionError);  // run-empty.
  runs.Delete("run-empty");
  EXPECT_EQ(QueryInt(*db, "SELECT count(*) FROM run_calibrations"), 0);
  PathRepository(*db).Delete("seam-old");
  EXPECT_TRUE(db->Query("SELECT * FROM pragma_foreign_key_check").rows.empty());
  EXPECT_EQ(db->IntegrityCheck(), "ok");
}

TEST(StorageDatabaseTest, FailedMigrationRollsBackAndKeepsTheVersion) {
  ScratchDir dir("failed-migration");
  const std::string file = dir.File("cell.db");
  SQLite::Database raw(file, SQLite::OPEN_READWRITE | SQLite::OPEN_CREATE);
  const internal::Migration migrations[] = {
      {1, "one table", "CREATE TABLE a (x INTEGER);"},
      {2, "fails half-way", "CREATE TABLE b (x INTEGER); INSERT INTO missing VALUES (1);"},
  };
  EXPECT_THROW(internal::ApplyMigrations(raw, file, migrations), SQLite::Exception);
  EXPECT_EQ(raw.execAndGet("PRAGMA user_version").getInt(), 1);
  EXPECT_TRUE(raw.tableExists("a"));
  EXPECT_FALSE(raw.tableExists("b"));  // The half of migration 2 that ran was rolled back.
}

TEST(StorageDatabaseTest, RefusesAFileFromANewerSchema) {
  ScratchDir dir("newer");
  const std::string file = dir.File("cell.db");
  Database::Open(file)->Execute("PRAGMA user_version = 99");
  try {
    Database::Open(file);
    FAIL() << "expected SchemaVersionError";
  } catch (const SchemaVersionError& e) {
    EXPECT_EQ(e.file_version(), 99);
    EXPECT_EQ(e.supported_version(), 5);
    EXPECT_EQ(e.resource_name(), file);
    EXPECT_THAT(e.what(), HasSubstr(file));
    EXPECT_THAT(e.what(), HasSubstr("schema version 99"));
    EXPECT_THAT(e.what(), HasSubstr("newer than version 5"));
  }
  // Refusing did not touch the file.
  SQLite::Database raw(file);
  EXPECT_EQ(raw.execAndGet("PRAGMA user_version").getInt(), 99);
}

TEST(StorageDatabaseTest, RefusesAFileThatIsNotADatabase) {
  ScratchDir dir("garbage");
  const std::string file = dir.File("cell.db");
  std::ofstream(file) << std::string(4096, 'x');
  EXPECT_THROW(Database::Open(file), DatabaseError);
}

TEST(StorageDatabaseTest, MissingFileWithoutCreateFails) {
  ScratchDir dir("missing");
  DatabaseOptions options;
  options.create_if_missing = false;
  EXPECT_THROW(Database::Open(dir.File("absent.db"), options), DatabaseError);
}

TEST(StorageDatabaseTest, TransactionRollsBackUnlessCommitted) {
  auto db = Database::Open(":memory:");
  EdgeModelRepository edges(*db);
  try {
    Transaction transaction(*db);
    edges.Create(MakeEdgeModel("edge-1"));  // A savepoint inside the outer transaction.
    edges.Create(MakeEdgeModel("edge-2"));
    throw std::runtime_error("procedure failed");
  } catch (const std::runtime_error&) {
  }
  EXPECT_THROW(edges.Get("edge-1"), NotFoundError);
  EXPECT_THROW(edges.Get("edge-2"), NotFoundError);

  {
    Transaction transaction(*db);
    edges.Create(MakeEdgeModel("edge-3"));
    transaction.Commit();
    EXPECT_THROW(transaction.Commit(), std::logic_error);
  }
  EXPECT_EQ(edges.Get("edge-3").id, "edge-3");
}

TEST(StorageDatabaseTest, FailedInnerCreateLeavesTheOuterTransactionUsable) {
  auto db = Database::Open(":memory:");
  EdgeModelRepository edges(*db);
  Transaction transaction(*db);
  edges.Create(MakeEdgeModel("edge-1"));
  EXPECT_THROW(edges.Create(MakeEdgeModel("edge-1")), AlreadyExistsError);
  edges.Create(MakeEdgeModel("edge-2"));
  transaction.Commit();
  EXPECT_EQ(edges.List({}).items.size(), 2u);
}

TEST(StorageDatabaseTest, ForeignKeysAreEnforcedBySqlite) {
  auto db = Database::Open(":memory:");
  try {
    db->Execute(
        "INSERT INTO paths (id, display_name, kind, edge_model_id, produced_by, create_time_us, "
        "pose_count, length_mm, bbox_min_x_mm, bbox_min_y_mm, bbox_min_z_mm, bbox_max_x_mm, "
        "bbox_max_y_mm, bbox_max_z_mm, poses_per_chunk) "
        "VALUES ('p', '', 'fine', 'no-such-edge', 'test', 1, 1, 0, 0, 0, 0, 0, 0, 0, 512)");
    FAIL() << "expected a foreign key failure";
  } catch (const DatabaseError& e) {
    EXPECT_THAT(e.what(), HasSubstr("FOREIGN KEY constraint failed"));
    EXPECT_FALSE(e.busy());
  }
}

TEST(StorageDatabaseTest, QueryRunsOneReadOnlyStatementWithParameters) {
  auto db = Database::Open(":memory:");
  EdgeModelRepository(*db).Create(MakeEdgeModel("edge-1"));
  const SqlValue parameters[] = {std::string("edge-1")};
  const QueryResult result = db->Query(
      "SELECT id, json_extract(parameters_json, '$.radius_mm') AS radius FROM edge_models "
      "WHERE id = ?1;",
      parameters);
  EXPECT_THAT(result.columns, ElementsAre("id", "radius"));
  ASSERT_EQ(result.rows.size(), 1u);
  EXPECT_EQ(std::get<std::string>(result.rows[0][0]), "edge-1");
  EXPECT_EQ(std::get<double>(result.rows[0][1]), 3.5);

  try {
    db->Query("DELETE FROM edge_models");
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "sql");
    EXPECT_THAT(e.what(), HasSubstr("read-only"));
  }
  try {
    db->Query("SELECT 1; SELECT 2");
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_THAT(e.what(), HasSubstr("exactly one statement"));
  }
  try {
    db->Query("SELECT ?1");
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "parameters");
    EXPECT_THAT(e.what(), HasSubstr("takes 1 parameters, 0 were given"));
  }
  EXPECT_THROW(db->Query("SELECT * FROM no_such_table"), DatabaseError);
}

TEST(StorageDatabaseTest, BackupCopiesAConsistentDurableSnapshotWithProgress) {
  ScratchDir dir("backup");
  auto db = Database::Open(dir.File("cell.db"));
  EdgeModelRepository edges(*db);
  for (int i = 0; i < 20; ++i) {
    EdgeModel m = MakeEdgeModel(fmt::format("edge-{}", i));
    m.sample_profile.assign(8192, static_cast<std::uint8_t>(i));  // Several pages each.
    edges.Create(m);
  }
  std::vector<std::pair<std::int64_t, std::int64_t>> steps;
  const std::int64_t pages =
      db->Backup(dir.File("copy.db"), 5, [&](std::int64_t c, std::int64_t t) {
        steps.emplace_back(c, t);
        return true;
      });
  ASSERT_GT(steps.size(), 2u);
  EXPECT_EQ(steps.back().first, pages);
  EXPECT_EQ(steps.back().second, pages);
  for (std::size_t i = 1; i < steps.size(); ++i) {
    EXPECT_GT(steps[i].first, steps[i - 1].first);
  }
  auto copy = Database::Open(dir.File("copy.db"));
  EXPECT_EQ(copy->IntegrityCheck(), "ok");
  EXPECT_TRUE(copy->applied_migrations().empty());
  EXPECT_EQ(EdgeModelRepository(*copy).Get("edge-19").sample_profile, Blob(8192, 19));
}

TEST(StorageDatabaseTest, CancelledBackupRemovesThePartialCopy) {
  ScratchDir dir("backup-cancel");
  auto db = Database::Open(dir.File("cell.db"));
  EdgeModel m = MakeEdgeModel("edge-1");
  m.sample_profile.assign(100000, 1);
  EdgeModelRepository(*db).Create(m);
  int calls = 0;
  try {
    db->Backup(dir.File("copy.db"), 2, [&](std::int64_t, std::int64_t) { return ++calls < 3; });
    FAIL() << "expected CancelledError";
  } catch (const CancelledError& e) {
    EXPECT_THAT(e.what(), HasSubstr("cancelled"));
  }
  EXPECT_EQ(calls, 3);
  EXPECT_FALSE(std::filesystem::exists(dir.File("copy.db")));
}

TEST(StorageDatabaseTest, BackupChecksItsArguments) {
  ScratchDir dir("backup-args");
  auto db = Database::Open(dir.File("cell.db"));
  try {
    db->Backup(dir.File("copy.db"), 0);
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "pages_per_step");
    EXPECT_THAT(e.what(), HasSubstr("at least 1, got 0"));
  }
  EXPECT_THROW(db->Backup(dir.File("cell.db"), 10), AlreadyExistsError);
  // From an in-memory database too.
  auto memory = Database::Open(":memory:");
  EXPECT_GT(memory->Backup(dir.File("memory-copy.db"), 100), 0);
}

TEST(StorageResourcesTest, ResourceIdsFollowAip122) {
  EXPECT_TRUE(IsValidResourceId("a"));
  EXPECT_TRUE(IsValidResourceId("seam-1"));
  EXPECT_TRUE(IsValidResourceId("a" + std::string(62, '9')));
  EXPECT_FALSE(IsValidResourceId(""));
  EXPECT_FALSE(IsValidResourceId("1abc"));
  EXPECT_FALSE(IsValidResourceId("-abc"));
  EXPECT_FALSE(IsValidResourceId("Seam"));
  EXPECT_FALSE(IsValidResourceId("seam_1"));
  EXPECT_FALSE(IsValidResourceId("seam/1"));
  EXPECT_FALSE(IsValidResourceId("a" + std::string(63, 'b')));
  try {
    ValidateResourceId("edge_model_id", "Bad Id");
    FAIL() << "expected InvalidArgumentError";
  } catch (const InvalidArgumentError& e) {
    EXPECT_EQ(e.field(), "edge_model_id");
    EXPECT_THAT(e.what(), HasSubstr("edge_model_id \"Bad Id\" is not a valid resource id"));
    EXPECT_THAT(e.what(), HasSubstr("[a-z][a-z0-9-]{0,62}"));
  }
}

}  // namespace
}  // namespace cellsrv::storage
