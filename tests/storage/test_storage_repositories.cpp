// Calibrations, edge models, reference parts, localisations, runs and the audit log: standard
// methods, paging, errors, traceability.

#include <bit>
#include <functional>
#include <limits>
#include <optional>
#include <random>
#include <set>
#include <span>

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/storage/audit_log.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/edge_model_repository.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/localisation_repository.h"
#include "cellsrv/storage/path_repository.h"
#include "cellsrv/storage/reference_part_repository.h"
#include "cellsrv/storage/run_repository.h"
#include "cellsrv/storage/table_background_repository.h"
#include "storage_test_util.h"

namespace cellsrv::storage {
namespace {

using testing::BitEqual;
using testing::CurvePoses;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using testing::MakeCalibration;
using testing::MakeEdgeModel;
using testing::MakePath;
using testing::RandomUnitQuaternion;
using testing::ScratchDir;

// Asserts that `body` throws E whose message contains `message`; returns a copy of it.
template <typename E, typename Body>
E ExpectThrows(Body&& body, const std::string& message) {
  try {
    body();
  } catch (const E& e) {
    EXPECT_THAT(e.what(), HasSubstr(message));
    return e;
  } catch (const std::exception& e) {
    ADD_FAILURE() << "threw the wrong type: " << e.what();
    throw;
  }
  ADD_FAILURE() << "did not throw; expected: " << message;
  throw std::logic_error("no exception");
}

class StorageRepositoriesTest : public ::testing::Test {
 protected:
  std::unique_ptr<Database> db_ = Database::Open(":memory:");
  CalibrationRepository calibrations_{*db_};
  EdgeModelRepository edges_{*db_};
  ReferencePartRepository parts_{*db_};
  PathRepository paths_{*db_};
  RunRepository runs_{*db_};
  LocalisationRepository localisations_{*db_};
  AuditLog audit_{*db_};
};

// The single value of a one-row, one-column query.
std::int64_t QueryCount(Database& db, const std::string& sql) {
  return std::get<std::int64_t>(db.Query(sql).rows.at(0).at(0));
}

// --- Calibrations -----------------------------------------------------------------------------

TEST_F(StorageRepositoriesTest, CalibrationRoundTrip) {
  const Calibration laser = MakeCalibration("laser-1", CalibrationKind::kLaser, 1000);
  const Calibration created = calibrations_.Create(laser);
  EXPECT_TRUE(created.active);
  const Calibration got = calibrations_.Get("laser-1");
  EXPECT_EQ(got.id, "laser-1");
  EXPECT_EQ(got.kind, CalibrationKind::kLaser);
  EXPECT_EQ(got.display_name, laser.display_name);
  ASSERT_TRUE(got.T_wrist_x.has_value());
  EXPECT_EQ(*got.T_wrist_x, *laser.T_wrist_x);
  EXPECT_TRUE(got.camera_parameters.empty());
  EXPECT_EQ(got.quality.rms_residual_mm, 0.021);
  EXPECT_EQ(got.quality.inliers, 412);
  EXPECT_EQ(got.quality.iterations, 7);
  EXPECT_TRUE(got.quality.converged);
  EXPECT_EQ(got.produced_by, "operations/calibrate-laser-1");
  EXPECT_EQ(got.create_time_us, 1000);
  EXPECT_TRUE(got.active);

  const Calibration camera =
      calibrations_.Create(MakeCalibration("camera-1", CalibrationKind::kOverheadCamera));
  EXPECT_GT(camera.create_time_us, 1000);  // 0 was stamped with the current time.
  const Calibration got_camera = calibrations_.Get("camera-1");
  EXPECT_FALSE(got_camera.T_wrist_x.has_value());
  EXPECT_EQ(got_camera.camera_parameters, Blob({1, 2, 3, 4}));
}

TEST_F(StorageRepositoriesTest, ExactlyOneCalibrationIsActivePerKind) {
  EXPECT_EQ(ExpectThrows<NotFoundError>([&] { calibrations_.GetActive(CalibrationKind::kTool); },
                                        "no tool calibration is active")
                .resource_name(),
            "calibrations");
  calibrations_.Create(MakeCalibration("tool-1", CalibrationKind::kTool, 1));
  calibrations_.Create(MakeCalibration("laser-1", CalibrationKind::kLaser, 2));
  EXPECT_EQ(calibrations_.GetActive(CalibrationKind::kTool).id, "tool-1");

  // A new version takes over by default...
  calibrations_.Create(MakeCalibration("tool-2", CalibrationKind::kTool, 3));
  EXPECT_EQ(calibrations_.GetActive(CalibrationKind::kTool).id, "tool-2");
  EXPECT_FALSE(calibrations_.Get("tool-1").active);
  // ...or not, when asked to keep the current one.
  const Calibration kept = calibrations_.Create(
      MakeCalibration("tool-3", CalibrationKind::kTool, 4), Activation::kKeepCurrent);
  EXPECT_FALSE(kept.active);
  EXPECT_EQ(calibrations_.GetActive(CalibrationKind::kTool).id, "tool-2");
  // Rolling back to an older version.
  calibrations_.Activate("tool-1");
  EXPECT_EQ(calibrations_.GetActive(CalibrationKind::kTool).id, "tool-1");
  EXPECT_EQ(calibrations_.GetActive(CalibrationKind::kLaser).id, "laser-1");  // Untouched.

  int active_tools = 0;
  for (const Calibration& c : calibrations_.List({}, CalibrationKind::kTool).items) {
    active_tools += c.active ? 1 : 0;
  }
  EXPECT_EQ(active_tools, 1);
  // The schema itself refuses a second active row for a kind, or a kind mismatch.
  EXPECT_THROW(db_->Execute("INSERT INTO active_calibrations VALUES ('tool', 'tool-3')"),
               DatabaseError);
  EXPECT_THROW(db_->Execute("UPDATE active_calibrations SET calibration_id = 'laser-1' "
                            "WHERE kind = 'tool'"),
               DatabaseError);
  ExpectThrows<NotFoundError>([&] { calibrations_.Activate("tool-9"); },
                              "calibrations/tool-9 not found");
}

TEST_F(StorageRepositoriesTest, CalibrationVersionsAreImmutable) {
  calibrations_.Create(MakeCalibration("laser-1", CalibrationKind::kLaser));
  ExpectThrows<DatabaseError>(
      [&] { db_->Execute("UPDATE calibrations SET rms_residual_mm = 0 WHERE id = 'laser-1'"); },
      "calibration versions are immutable");
  ExpectThrows<AlreadyExistsError>(
      [&] { calibrations_.Create(MakeCalibration("laser-1", CalibrationKind::kLaser)); },
      "calibrations/laser-1 already exists");
}

TEST_F(StorageRepositoriesTest, CalibrationCreateValidates) {
  Calibration no_pose = MakeCalibration("laser-1", CalibrationKind::kLaser);
  no_pose.T_wrist_x.reset();
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([&] { calibrations_.Create(no_pose); },
                                               "T_wrist_x is required for a laser calibration")
                .field(),
            "T_wrist_x");

  Calibration bad_pose = MakeCalibration("laser-1", CalibrationKind::kLaser);
  bad_pose.T_wrist_x->orientation = Eigen::Quaterniond(2.0, 0.0, 0.0, 0.0);
  ExpectThrows<InvalidArgumentError>([&] { calibrations_.Create(bad_pose); },
                                     "T_wrist_x has a quaternion of norm 2");

  Calibration camera_with_pose = MakeCalibration("camera-1", CalibrationKind::kOverheadCamera);
  camera_with_pose.T_wrist_x = Pose{};
  ExpectThrows<InvalidArgumentError>([&] { calibrations_.Create(camera_with_pose); },
                                     "T_wrist_x must be absent");

  Calibration camera_without_parameters =
      MakeCalibration("camera-1", CalibrationKind::kOverheadCamera);
  camera_without_parameters.camera_parameters.clear();
  ExpectThrows<InvalidArgumentError>([&] { calibrations_.Create(camera_without_parameters); },
                                     "camera_parameters must not be empty");

  Calibration negative = MakeCalibration("laser-1", CalibrationKind::kLaser);
  negative.quality.inliers = -3;
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([&] { calibrations_.Create(negative); },
                                               "quality.inliers must be >= 0, got -3")
                .field(),
            "quality.inliers");

  Calibration nan = MakeCalibration("laser-1", CalibrationKind::kLaser);
  nan.quality.rms_residual_mm = std::nan("");
  ExpectThrows<InvalidArgumentError>([&] { calibrations_.Create(nan); },
                                     "quality.rms_residual_mm must be finite and >= 0, got nan");

  Calibration bad_id = MakeCalibration("Laser 1", CalibrationKind::kLaser);
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([&] { calibrations_.Create(bad_id); },
                                               "id \"Laser 1\" is not a valid resource id")
                .field(),
            "id");

  Calibration anonymous = MakeCalibration("laser-1", CalibrationKind::kLaser);
  anonymous.produced_by.clear();
  ExpectThrows<InvalidArgumentError>([&] { calibrations_.Create(anonymous); },
                                     "produced_by must not be empty");
  // Nothing of the refused creates was stored.
  EXPECT_TRUE(calibrations_.List({}).items.empty());
}

TEST_F(StorageRepositoriesTest, CalibrationDeleteRefusesActiveAndReferencedVersions) {
  calibrations_.Create(MakeCalibration("laser-1", CalibrationKind::kLaser, 1));
  calibrations_.Create(MakeCalibration("laser-2", CalibrationKind::kLaser, 2));
  calibrations_.Create(MakeCalibration("laser-3", CalibrationKind::kLaser, 3));
  ExpectThrows<FailedPreconditionError>([&] { calibrations_.Delete("laser-3"); },
                                        "it is the active laser calibration");
  edges_.Create(MakeEdgeModel("edge-1"));
  Path path = MakePath("seam-1", "edge-1");
  path.calibration_ids = {"laser-2"};
  paths_.Create(path, CurvePoses(1, 10));
  ExpectThrows<FailedPreconditionError>([&] { calibrations_.Delete("laser-2"); },
                                        "cannot delete calibrations/laser-2: paths/seam-1");
  calibrations_.Delete("laser-1");
  ExpectThrows<NotFoundError>([&] { calibrations_.Get("laser-1"); },
                              "calibrations/laser-1 not found");
  ExpectThrows<NotFoundError>([&] { calibrations_.Delete("laser-1"); },
                              "calibrations/laser-1 not found");
}

TEST_F(StorageRepositoriesTest, CalibrationListPagesInCreationOrder) {
  // Created out of id order, with two sharing a time: order is (create_time_us, id).
  calibrations_.Create(MakeCalibration("c", CalibrationKind::kLaser, 30));
  calibrations_.Create(MakeCalibration("b", CalibrationKind::kTool, 10));
  calibrations_.Create(MakeCalibration("a", CalibrationKind::kLaser, 20));
  calibrations_.Create(MakeCalibration("d", CalibrationKind::kLaser, 20));
  calibrations_.Create(MakeCalibration("e", CalibrationKind::kOverheadCamera, 40));

  std::vector<std::string> ids;
  PageRequest request{2, ""};
  int pages = 0;
  do {
    const Page<Calibration> page = calibrations_.List(request);
    EXPECT_LE(page.items.size(), 2u);
    for (const Calibration& c : page.items) {
      ids.push_back(c.id);
    }
    request.page_token = page.next_page_token;
    ++pages;
  } while (!request.page_token.empty());
  EXPECT_THAT(ids, ElementsAre("b", "a", "d", "c", "e"));
  EXPECT_EQ(pages, 3);

  const Page<Calibration> lasers = calibrations_.List({10, ""}, CalibrationKind::kLaser);
  ASSERT_EQ(lasers.items.size(), 3u);
  EXPECT_TRUE(lasers.next_page_token.empty());

  // A token belongs to its List and filter.
  const std::string token = calibrations_.List({1, ""}).next_page_token;
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>(
                [&] {
                  calibrations_.List({1, token}, CalibrationKind::kLaser);
                },
                "is not a token this List returned")
                .field(),
            "page_token");
  ExpectThrows<InvalidArgumentError>(
      [&] {
        edges_.List({1, token});
      },
      "is not a token this List returned");
  ExpectThrows<InvalidArgumentError>([&] { calibrations_.List({1, "zz"}); }, "page_token \"zz\"");
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>(
                [&] {
                  calibrations_.List({-1, ""});
                },
                "page_size must not be negative, got -1")
                .field(),
            "page_size");
}

// --- Calibration reports ----------------------------------------------------------------------

// A full report, deterministic for a seed. The covariance holds -0.0 and a subnormal so that a
// round trip of the packed blob that is not bit-exact shows.
CalibrationReport MakeReport(std::uint64_t seed) {
  CalibrationReport report;
  report.inputs = "ball at (350, -250, 60) mm from the configuration; 5 sweeps of 400 profiles";
  report.figures = {{"rms_residual_mm", 0.021},
                    {"condition_number", 1.25e3 + static_cast<double>(seed)},
                    {"orientation_error_deg", 0.1 / 3.0},
                    {"max_residual_mm", std::numeric_limits<double>::denorm_min()}};
  const std::vector<Pose> poses = CurvePoses(seed, 5);
  const char* stages[] = {"orientation", "orientation", "orientation", "translation",
                          "translation"};
  for (std::size_t i = 0; i < poses.size(); ++i) {
    report.poses.push_back({stages[i], poses[i], 0.01 * static_cast<double>(i)});
  }
  report.covariance_labels = {"tx_mm", "ty_mm", "rx_rad"};
  report.covariance = {
      4e-4, 1e-5, -2e-7, 1e-5, 3e-4, -0.0, -2e-7, -0.0, std::numeric_limits<double>::denorm_min()};
  return report;
}

bool SameBits(double a, double b) {
  return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b);
}

// Figures and poses are REAL columns, which keep every double but the sign of a zero; the
// covariance is a packed blob and must come back bit for bit.
void ExpectSameReport(const CalibrationReport& got, const CalibrationReport& want) {
  EXPECT_EQ(got.inputs, want.inputs);
  ASSERT_EQ(got.figures.size(), want.figures.size());
  for (std::size_t i = 0; i < want.figures.size(); ++i) {
    EXPECT_EQ(got.figures[i].name, want.figures[i].name) << "figure " << i;
    EXPECT_EQ(got.figures[i].value, want.figures[i].value) << "figure " << i;
  }
  ASSERT_EQ(got.poses.size(), want.poses.size());
  for (std::size_t i = 0; i < want.poses.size(); ++i) {
    EXPECT_EQ(got.poses[i].stage, want.poses[i].stage) << "pose " << i;
    EXPECT_EQ(got.poses[i].T_base_wrist, want.poses[i].T_base_wrist) << "pose " << i;
    EXPECT_EQ(got.poses[i].residual_mm, want.poses[i].residual_mm) << "pose " << i;
  }
  EXPECT_EQ(got.covariance_labels, want.covariance_labels);
  ASSERT_EQ(got.covariance.size(), want.covariance.size());
  for (std::size_t k = 0; k < want.covariance.size(); ++k) {
    EXPECT_TRUE(SameBits(got.covariance[k], want.covariance[k]))
        << "covariance[" << k << "]: " << got.covariance[k] << " vs " << want.covariance[k];
  }
}

std::int64_t CountRows(Database& db, const std::string& table, const std::string& id) {
  const std::vector<SqlValue> parameters = {SqlValue(id)};
  const std::string column = table == "calibrations" ? "id" : "calibration_id";
  return std::get<std::int64_t>(
      db.Query("SELECT count(*) FROM " + table + " WHERE " + column + " = ?1", parameters)
          .rows.at(0)
          .at(0));
}

TEST_F(StorageRepositoriesTest, CalibrationReportRoundTrip) {
  Calibration laser = MakeCalibration("laser-1", CalibrationKind::kLaser, 10);
  laser.report = MakeReport(1);
  Calibration tool = MakeCalibration("tool-1", CalibrationKind::kTool, 20);
  tool.report = MakeReport(2);
  tool.report.figures.resize(1);
  tool.report.poses.resize(2);
  tool.report.covariance_labels = {"tz_mm"};
  tool.report.covariance = {2.5e-3};

  ExpectSameReport(calibrations_.Create(laser).report, laser.report);
  calibrations_.Create(tool);
  // Without a report: every part reads back empty.
  calibrations_.Create(MakeCalibration("camera-1", CalibrationKind::kOverheadCamera, 30));

  ExpectSameReport(calibrations_.Get("laser-1").report, laser.report);
  ExpectSameReport(calibrations_.GetActive(CalibrationKind::kTool).report, tool.report);
  const Page<Calibration> page = calibrations_.List({});
  ASSERT_EQ(page.items.size(), 3u);
  ExpectSameReport(page.items[0].report, laser.report);  // Each row gets its own report.
  ExpectSameReport(page.items[1].report, tool.report);
  ExpectSameReport(page.items[2].report, CalibrationReport{});

  // Plain SQL sees the figures and poses as rows, in order.
  const QueryResult figures = db_->Query(
      "SELECT name FROM calibration_figures WHERE calibration_id = 'laser-1' ORDER BY position");
  ASSERT_EQ(figures.rows.size(), 4u);
  EXPECT_EQ(std::get<std::string>(figures.rows[1][0]), "condition_number");
  const QueryResult worst = db_->Query(
      "SELECT pose_index, stage FROM calibration_poses WHERE calibration_id = 'laser-1' "
      "ORDER BY residual_mm DESC LIMIT 1");
  ASSERT_EQ(worst.rows.size(), 1u);
  EXPECT_EQ(std::get<std::int64_t>(worst.rows[0][0]), 4);
  EXPECT_EQ(std::get<std::string>(worst.rows[0][1]), "translation");
  EXPECT_EQ(std::get<std::int64_t>(db_->Query("SELECT length(covariance) FROM calibrations "
                                              "WHERE id = 'laser-1'")
                                       .rows.at(0)
                                       .at(0)),
            9 * 8);
}

TEST_F(StorageRepositoriesTest, CalibrationReportCreateValidates) {
  struct Case {
    std::function<void(CalibrationReport&)> mutate;
    std::string field;
    std::string message;
  };
  const double nan = std::nan("");
  const double inf = std::numeric_limits<double>::infinity();
  const Case cases[] = {
      {[](CalibrationReport& r) { r.figures[2].name = "rms_residual_mm"; },
       "report.figures[2].name",
       "report.figures[2].name \"rms_residual_mm\" repeats report.figures[0].name"},
      {[](CalibrationReport& r) { r.figures[3].name = "Max residual"; }, "report.figures[3].name",
       "report.figures[3].name \"Max residual\" is not snake_case"},
      {[](CalibrationReport& r) { r.figures[0].name = "2nd_pass_rms_mm"; },
       "report.figures[0].name", "is not snake_case"},
      {[](CalibrationReport& r) { r.figures[0].name.clear(); }, "report.figures[0].name",
       "report.figures[0].name \"\" is not snake_case"},
      {[inf](CalibrationReport& r) { r.figures[1].value = inf; }, "report.figures[1].value",
       "report.figures[1].value (condition_number) must be finite, got inf"},
      {[nan](CalibrationReport& r) { r.figures[3].value = nan; }, "report.figures[3].value",
       "report.figures[3].value (max_residual_mm) must be finite, got nan"},
      {[](CalibrationReport& r) { r.poses[1].stage.clear(); }, "report.poses[1].stage",
       "report.poses[1].stage must not be empty"},
      {[](CalibrationReport& r) {
         r.poses[0].T_base_wrist.orientation = Eigen::Quaterniond(0.5, 0.0, 0.0, 0.0);
       },
       "report.poses[0].T_base_wrist", "report.poses[0].T_base_wrist has a quaternion of norm 0.5"},
      {[nan](CalibrationReport& r) { r.poses[2].T_base_wrist.position_mm.y() = nan; },
       "report.poses[2].T_base_wrist", "report.poses[2].T_base_wrist has a non-finite component"},
      {[](CalibrationReport& r) { r.poses[4].residual_mm = -0.25; }, "report.poses[4].residual_mm",
       "report.poses[4].residual_mm must be finite and >= 0, got -0.25"},
      {[nan](CalibrationReport& r) { r.poses[3].residual_mm = nan; }, "report.poses[3].residual_mm",
       "report.poses[3].residual_mm must be finite and >= 0, got nan"},
      {[](CalibrationReport& r) { r.covariance.pop_back(); }, "report.covariance",
       "report.covariance has 8 values; 3 covariance_labels need 9"},
      {[](CalibrationReport& r) { r.covariance_labels.clear(); }, "report.covariance",
       "report.covariance has 9 values; 0 covariance_labels need 0"},
      {[](CalibrationReport& r) { r.covariance.clear(); }, "report.covariance",
       "report.covariance has 0 values; 3 covariance_labels need 9"},
      {[inf](CalibrationReport& r) { r.covariance[5] = -inf; }, "report.covariance",
       "report.covariance[5] (row ty_mm, column rx_rad) must be finite, got -inf"},
      {[](CalibrationReport& r) { r.covariance_labels[1] = "ty,mm"; },
       "report.covariance_labels[1]",
       "report.covariance_labels[1] \"ty,mm\" must not contain a comma"},
      {[](CalibrationReport& r) { r.covariance_labels[0].clear(); }, "report.covariance_labels[0]",
       "report.covariance_labels[0] must not be empty"},
      {[](CalibrationReport& r) { r.covariance_labels[2] = "tx_mm"; },
       "report.covariance_labels[2]",
       "report.covariance_labels[2] \"tx_mm\" repeats report.covariance_labels[0]"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.message);
    Calibration calibration = MakeCalibration("laser-1", CalibrationKind::kLaser);
    calibration.report = MakeReport(3);
    c.mutate(calibration.report);
    EXPECT_EQ(
        ExpectThrows<InvalidArgumentError>([&] { calibrations_.Create(calibration); }, c.message)
            .field(),
        c.field);
  }
  // Nothing of the refused creates was stored; the unchanged report is accepted.
  EXPECT_TRUE(calibrations_.List({}).items.empty());
  Calibration valid = MakeCalibration("laser-1", CalibrationKind::kLaser);
  valid.report = MakeReport(3);
  calibrations_.Create(valid);
}

TEST(StorageCalibrationReportTest, FailingCreateStoresNothing) {
  ScratchDir dir("calibration-report");
  const std::string file = dir.File("cell.db");
  auto db = Database::Open(file);
  CalibrationRepository calibrations(*db);
  Calibration before = MakeCalibration("laser-1", CalibrationKind::kLaser, 1);
  before.report = MakeReport(4);
  calibrations.Create(before);

  // Validation cannot be fooled, so the failure is injected in SQL: the third pose's insert
  // fails after the calibration row, all figures, the covariance and two poses went in.
  db->Execute(
      "CREATE TEMP TRIGGER fail_third_pose BEFORE INSERT ON main.calibration_poses "
      "WHEN NEW.pose_index = 2 BEGIN SELECT RAISE(ABORT, 'injected failure'); END;");
  Calibration failing = MakeCalibration("laser-2", CalibrationKind::kLaser, 2);
  failing.report = MakeReport(5);
  ExpectThrows<DatabaseError>([&] { calibrations.Create(failing); },
                              "creating calibrations/laser-2: injected failure");

  // A second connection sees what was committed: laser-1 whole, nothing of laser-2.
  auto other = Database::Open(file);
  for (Database* connection : {db.get(), other.get()}) {
    for (const char* table :
         {"calibrations", "active_calibrations", "calibration_figures", "calibration_poses"}) {
      SCOPED_TRACE(table);
      EXPECT_EQ(CountRows(*connection, table, "laser-2"), 0);
      EXPECT_GE(CountRows(*connection, table, "laser-1"), 1);
    }
  }
  EXPECT_EQ(CountRows(*other, "calibration_figures", "laser-1"), 4);
  EXPECT_EQ(CountRows(*other, "calibration_poses", "laser-1"), 5);
  EXPECT_EQ(CalibrationRepository(*other).GetActive(CalibrationKind::kLaser).id, "laser-1");
  ExpectSameReport(CalibrationRepository(*other).Get("laser-1").report, before.report);

  // The id was left free: without the fault the same Create succeeds.
  db->Execute("DROP TRIGGER temp.fail_third_pose");
  calibrations.Create(failing);
  ExpectSameReport(CalibrationRepository(*other).Get("laser-2").report, failing.report);
}

TEST_F(StorageRepositoriesTest, CalibrationDeleteRemovesItsReport) {
  Calibration old_version = MakeCalibration("laser-1", CalibrationKind::kLaser, 1);
  old_version.report = MakeReport(6);
  Calibration new_version = MakeCalibration("laser-2", CalibrationKind::kLaser, 2);
  new_version.report = MakeReport(7);
  calibrations_.Create(old_version);
  calibrations_.Create(new_version);
  ASSERT_EQ(CountRows(*db_, "calibration_figures", "laser-1"), 4);
  ASSERT_EQ(CountRows(*db_, "calibration_poses", "laser-1"), 5);

  calibrations_.Delete("laser-1");
  EXPECT_EQ(CountRows(*db_, "calibrations", "laser-1"), 0);
  EXPECT_EQ(CountRows(*db_, "calibration_figures", "laser-1"), 0);
  EXPECT_EQ(CountRows(*db_, "calibration_poses", "laser-1"), 0);
  // The other version's report is untouched.
  ExpectSameReport(calibrations_.Get("laser-2").report, new_version.report);
}

TEST_F(StorageRepositoriesTest, CalibrationReportsAreImmutable) {
  Calibration laser = MakeCalibration("laser-1", CalibrationKind::kLaser);
  laser.report = MakeReport(8);
  calibrations_.Create(laser);
  ExpectThrows<DatabaseError>(
      [&] {
        db_->Execute(
            "UPDATE calibration_figures SET value = 0 WHERE calibration_id = 'laser-1' AND "
            "name = 'rms_residual_mm'");
      },
      "calibration reports are immutable");
  ExpectThrows<DatabaseError>(
      [&] {
        db_->Execute(
            "UPDATE calibration_poses SET residual_mm = 0 WHERE calibration_id = 'laser-1'");
      },
      "calibration reports are immutable");
  ExpectThrows<DatabaseError>(
      [&] { db_->Execute("UPDATE calibrations SET covariance = NULL WHERE id = 'laser-1'"); },
      "calibration versions are immutable");
  // A report row cannot be slipped in for a calibration that does not exist.
  ExpectThrows<DatabaseError>(
      [&] {
        db_->Execute(
            "INSERT INTO calibration_figures VALUES ('laser-9', 0, 'rms_residual_mm', 0.1)");
      },
      "FOREIGN KEY constraint failed");
  ExpectSameReport(calibrations_.Get("laser-1").report, laser.report);
}

// --- Edge models ------------------------------------------------------------------------------

TEST_F(StorageRepositoriesTest, EdgeModelCreateGetListDelete) {
  const EdgeModel created = edges_.Create(MakeEdgeModel("edge-1", 5));
  const EdgeModel got = edges_.Get("edge-1");
  EXPECT_EQ(got.display_name, created.display_name);
  EXPECT_EQ(got.parameters_json, created.parameters_json);
  EXPECT_EQ(got.sample_profile, Blob({9, 8, 7}));
  EXPECT_EQ(got.produced_by, "operations/learn-edge-edge-1");
  EXPECT_EQ(got.create_time_us, 5);

  EdgeModel empty_profile = MakeEdgeModel("edge-2", 6);
  empty_profile.sample_profile.clear();
  edges_.Create(empty_profile);
  EXPECT_TRUE(edges_.Get("edge-2").sample_profile.empty());

  const Page<EdgeModel> page = edges_.List({1, ""});
  ASSERT_EQ(page.items.size(), 1u);
  EXPECT_EQ(page.items[0].id, "edge-1");
  const Page<EdgeModel> next = edges_.List({1, page.next_page_token});
  ASSERT_EQ(next.items.size(), 1u);
  EXPECT_EQ(next.items[0].id, "edge-2");
  EXPECT_TRUE(next.next_page_token.empty());

  ExpectThrows<AlreadyExistsError>([&] { edges_.Create(MakeEdgeModel("edge-1")); },
                                   "edgeModels/edge-1 already exists");
  EdgeModel bad_json = MakeEdgeModel("edge-3");
  bad_json.parameters_json = "{radius: 3";
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([&] { edges_.Create(bad_json); },
                                               "parameters_json is not valid JSON")
                .field(),
            "parameters_json");

  paths_.Create(MakePath("seam-1", "edge-1"), CurvePoses(2, 3));
  ExpectThrows<FailedPreconditionError>([&] { edges_.Delete("edge-1"); },
                                        "cannot delete edgeModels/edge-1: paths/seam-1");
  edges_.Delete("edge-2");
  ExpectThrows<NotFoundError>([&] { edges_.Get("edge-2"); }, "edgeModels/edge-2 not found");
  ExpectThrows<NotFoundError>([&] { edges_.Delete("edge-2"); }, "edgeModels/edge-2 not found");
}

// --- Reference parts --------------------------------------------------------------------------

ReferencePart MakeReferencePart(const std::string& id, std::vector<std::string> calibration_ids) {
  ReferencePart p;
  p.id = id;
  p.display_name = "Bracket";
  p.key_areas_json = R"([{"name": "corner", "radius_mm": 15}])";
  p.reference_scans = Blob(1000, 42);
  p.template_png = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n', 0, 0, 0, 13};
  p.calibration_ids = std::move(calibration_ids);
  p.produced_by = "operations/teach-part-" + id;
  return p;
}

TEST_F(StorageRepositoriesTest, ReferencePartCreateGetListDelete) {
  calibrations_.Create(MakeCalibration("laser-1", CalibrationKind::kLaser));
  calibrations_.Create(MakeCalibration("camera-1", CalibrationKind::kOverheadCamera));
  const ReferencePart part = MakeReferencePart("bracket", {"laser-1", "camera-1"});
  const ReferencePart created = parts_.Create(part);
  EXPECT_THAT(created.calibration_ids, ElementsAre("camera-1", "laser-1"));  // Sorted.
  const ReferencePart got = parts_.Get("bracket");
  EXPECT_EQ(got.key_areas_json, part.key_areas_json);
  EXPECT_EQ(got.reference_scans, part.reference_scans);
  EXPECT_EQ(got.template_png, part.template_png);
  EXPECT_THAT(got.calibration_ids, ElementsAre("camera-1", "laser-1"));
  EXPECT_EQ(parts_.List({}).items.size(), 1u);

  ReferencePart missing = MakeReferencePart("bracket-2", {"laser-1", "tool-7"});
  const NotFoundError error = ExpectThrows<NotFoundError>(
      [&] { parts_.Create(missing); },
      "calibrations/tool-7 not found (calibration_ids[1] of referenceParts/bracket-2)");
  EXPECT_EQ(error.resource_name(), "calibrations/tool-7");
  EXPECT_THROW(parts_.Get("bracket-2"), NotFoundError);  // Rolled back as a whole.

  ReferencePart repeated = MakeReferencePart("bracket-2", {"laser-1", "laser-1"});
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([&] { parts_.Create(repeated); },
                                               "calibration_ids[1] \"laser-1\" is listed twice")
                .field(),
            "calibration_ids[1]");
  ReferencePart not_png = MakeReferencePart("bracket-2", {});
  not_png.template_png = {1, 2, 3};
  ExpectThrows<InvalidArgumentError>([&] { parts_.Create(not_png); },
                                     "template_png is not a PNG file");

  edges_.Create(MakeEdgeModel("edge-1"));
  Path path = MakePath("seam-1", "edge-1");
  path.reference_part_id = "bracket";
  paths_.Create(path, CurvePoses(3, 4));
  ExpectThrows<FailedPreconditionError>([&] { parts_.Delete("bracket"); },
                                        "cannot delete referenceParts/bracket: paths/seam-1");
  ExpectThrows<FailedPreconditionError>([&] { calibrations_.Delete("camera-1"); },
                                        "it is the active overhead_camera calibration");
  paths_.Delete("seam-1");
  parts_.Delete("bracket");
  ExpectThrows<NotFoundError>([&] { parts_.Get("bracket"); }, "referenceParts/bracket not found");
}

// A pose whose every double uses all of its bits (no short decimal), so that a round trip that is
// not exact shows. Deterministic for a seed.
Pose AwkwardPose(std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  Pose pose;
  pose.position_mm = Eigen::Vector3d(812.0 + 1.0 / 3.0, -0.1 / 7.0,
                                     std::numeric_limits<double>::denorm_min() * 3.0);
  pose.orientation = RandomUnitQuaternion(rng);
  return pose;
}

TEST_F(StorageRepositoriesTest, ReferencePartFrameRoundTripsExactlyAndIsValidated) {
  ReferencePart part = MakeReferencePart("bracket", {});
  part.T_base_part = AwkwardPose(11);
  part.create_time_us = 10;
  EXPECT_TRUE(BitEqual(parts_.Create(part).T_base_part, part.T_base_part));
  EXPECT_TRUE(BitEqual(parts_.Get("bracket").T_base_part, part.T_base_part));
  ReferencePart plain = MakeReferencePart("plate", {});
  plain.create_time_us = 20;
  parts_.Create(plain);  // The default frame is the identity.
  const Page<ReferencePart> page = parts_.List({});
  ASSERT_EQ(page.items.size(), 2u);
  EXPECT_TRUE(BitEqual(page.items[0].T_base_part, part.T_base_part));
  EXPECT_TRUE(BitEqual(page.items[1].T_base_part, Pose{}));
  // Plain SQL sees the frame as columns.
  EXPECT_EQ(
      std::get<double>(
          db_->Query("SELECT x_mm FROM reference_parts WHERE id = 'bracket'").rows.at(0).at(0)),
      part.T_base_part.position_mm.x());

  ReferencePart not_unit = MakeReferencePart("bracket-2", {});
  not_unit.T_base_part.orientation = Eigen::Quaterniond(2.0, 0.0, 0.0, 0.0);
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([&] { parts_.Create(not_unit); },
                                               "T_base_part has a quaternion of norm 2")
                .field(),
            "T_base_part");
  ReferencePart not_finite = MakeReferencePart("bracket-2", {});
  not_finite.T_base_part.position_mm.z() = std::nan("");
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([&] { parts_.Create(not_finite); },
                                               "T_base_part has a non-finite component")
                .field(),
            "T_base_part");
  EXPECT_THROW(parts_.Get("bracket-2"), NotFoundError);
}

TEST_F(StorageRepositoriesTest, ReferencePartCreateAttachesPathsInItsTransaction) {
  calibrations_.Create(MakeCalibration("laser-1", CalibrationKind::kLaser));
  edges_.Create(MakeEdgeModel("edge-1"));
  for (const char* id : {"seam-1", "seam-2", "seam-3", "seam-4"}) {
    paths_.Create(MakePath(id, "edge-1"), CurvePoses(6, 5));
  }
  const std::vector<std::string> first = {"seam-1", "seam-2"};
  parts_.Create(MakeReferencePart("bracket", {"laser-1"}), first);
  EXPECT_EQ(paths_.Get("seam-1").reference_part_id, "bracket");
  EXPECT_EQ(paths_.Get("seam-2").reference_part_id, "bracket");
  EXPECT_EQ(paths_.Get("seam-3").reference_part_id, "");

  // A path that has a reference part already: nothing is written, not even the other path's
  // attachment that came before it.
  const std::vector<std::string> taken = {"seam-3", "seam-1"};
  const FailedPreconditionError precondition = ExpectThrows<FailedPreconditionError>(
      [&] { parts_.Create(MakeReferencePart("bracket-2", {"laser-1"}), taken); },
      "cannot attach paths/seam-1 (attach_path_ids[1]) to referenceParts/bracket-2: it has "
      "reference part referenceParts/bracket already");
  EXPECT_EQ(precondition.resource_name(), "paths/seam-1");
  // A path that does not exist.
  const std::vector<std::string> missing = {"seam-3", "seam-9"};
  const NotFoundError not_found = ExpectThrows<NotFoundError>(
      [&] { parts_.Create(MakeReferencePart("bracket-2", {"laser-1"}), missing); },
      "paths/seam-9 not found (attach_path_ids[1] of referenceParts/bracket-2)");
  EXPECT_EQ(not_found.resource_name(), "paths/seam-9");
  EXPECT_THROW(parts_.Get("bracket-2"), NotFoundError);
  EXPECT_EQ(paths_.Get("seam-3").reference_part_id, "");
  EXPECT_EQ(paths_.Get("seam-1").reference_part_id, "bracket");
  EXPECT_EQ(QueryCount(*db_,
                       "SELECT count(*) FROM reference_part_calibrations "
                       "WHERE reference_part_id = 'bracket-2'"),
            0);
  EXPECT_EQ(QueryCount(*db_, "SELECT count(*) FROM paths WHERE reference_part_id = 'bracket-2'"),
            0);

  // The list is validated before anything is written.
  const std::vector<std::string> bad_id = {"seam-3", "Seam 4"};
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>(
                [&] { parts_.Create(MakeReferencePart("bracket-2", {}), bad_id); },
                "attach_path_ids[1] \"Seam 4\" is not a valid resource id")
                .field(),
            "attach_path_ids[1]");
  const std::vector<std::string> repeated = {"seam-3", "seam-3"};
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>(
                [&] { parts_.Create(MakeReferencePart("bracket-2", {}), repeated); },
                "attach_path_ids[1] \"seam-3\" is listed twice")
                .field(),
            "attach_path_ids[1]");

  const std::vector<std::string> free = {"seam-3", "seam-4"};
  parts_.Create(MakeReferencePart("bracket-2", {"laser-1"}), free);
  EXPECT_EQ(paths_.Get("seam-3").reference_part_id, "bracket-2");
  EXPECT_EQ(paths_.Get("seam-4").reference_part_id, "bracket-2");
  EXPECT_EQ(paths_.Get("seam-1").reference_part_id, "bracket");
  ExpectThrows<FailedPreconditionError>([&] { parts_.Delete("bracket-2"); },
                                        "cannot delete referenceParts/bracket-2: paths/seam-");
}

// --- Runs -------------------------------------------------------------------------------------

class StorageRunsTest : public StorageRepositoriesTest {
 protected:
  void SetUp() override {
    calibrations_.Create(MakeCalibration("tool-1", CalibrationKind::kTool));
    calibrations_.Create(MakeCalibration("camera-1", CalibrationKind::kOverheadCamera));
    edges_.Create(MakeEdgeModel("edge-1"));
    paths_.Create(MakePath("seam-1", "edge-1"), CurvePoses(4, 100));
    paths_.Create(MakePath("seam-2", "edge-1"), CurvePoses(5, 100));
  }

  storage::Run MakeRun(const std::string& id, const std::string& path_id, std::int64_t time_us) {
    storage::Run run;
    run.id = id;
    run.path_id = path_id;
    run.T_base_part.position_mm = Eigen::Vector3d(800.0, -120.5, 3.25);
    run.T_base_part.orientation =
        Eigen::Quaterniond(Eigen::AngleAxisd(0.1, Eigen::Vector3d::UnitZ()));
    run.calibration_ids = {"tool-1", "camera-1"};
    run.status = RunStatus::kSucceeded;
    run.produced_by = "operations/execute-" + id;
    run.create_time_us = time_us;
    return run;
  }
};

TEST_F(StorageRunsTest, RunTracesToItsPathAndCalibrations) {
  const std::vector<TrackingErrorSample> samples = {{0.0, 0.02}, {0.5, -0.04}, {1.0, 0.01}};
  const storage::Run created = runs_.Create(MakeRun("run-1", "seam-1", 100), samples);
  EXPECT_EQ(created.tracking_error.sample_count, 3);
  EXPECT_DOUBLE_EQ(*created.tracking_error.max_abs_error_mm, 0.04);
  EXPECT_DOUBLE_EQ(*created.tracking_error.mean_abs_error_mm, 0.07 / 3.0);
  EXPECT_DOUBLE_EQ(*created.tracking_error.rms_error_mm,
                   std::sqrt((0.02 * 0.02 + 0.04 * 0.04 + 0.01 * 0.01) / 3.0));

  const storage::Run got = runs_.Get("run-1");
  EXPECT_EQ(got.path_id, "seam-1");
  EXPECT_EQ(got.T_base_part, created.T_base_part);
  EXPECT_THAT(got.calibration_ids, ElementsAre("camera-1", "tool-1"));
  EXPECT_EQ(got.status, RunStatus::kSucceeded);
  EXPECT_EQ(got.tracking_error.max_abs_error_mm, created.tracking_error.max_abs_error_mm);
  EXPECT_EQ(runs_.LoadTrackingError("run-1"), samples);

  // From a run back to the calibrations it used, in plain SQL.
  const QueryResult trace = db_->Query(
      "SELECT c.kind, c.id FROM run_calibrations AS rc JOIN calibrations AS c "
      "ON c.id = rc.calibration_id WHERE rc.run_id = 'run-1' ORDER BY c.kind");
  ASSERT_EQ(trace.rows.size(), 2u);
  EXPECT_EQ(std::get<std::string>(trace.rows[0][1]), "camera-1");
  EXPECT_EQ(std::get<std::string>(trace.rows[1][1]), "tool-1");

  // The per-sample view.
  const QueryResult worst = db_->Query(
      "SELECT sample_index, s_mm, error_mm FROM run_tracking_error WHERE run_id = 'run-1' "
      "ORDER BY abs(error_mm) DESC LIMIT 1");
  ASSERT_EQ(worst.rows.size(), 1u);
  EXPECT_EQ(std::get<std::int64_t>(worst.rows[0][0]), 1);
  EXPECT_EQ(std::get<double>(worst.rows[0][2]), -0.04);

  ExpectThrows<FailedPreconditionError>([&] { paths_.Delete("seam-1"); },
                                        "cannot delete paths/seam-1: runs/run-1");
  ExpectThrows<FailedPreconditionError>([&] { calibrations_.Delete("tool-1"); },
                                        "active tool calibration");
}

TEST_F(StorageRunsTest, RunWithoutSamplesHasNoStatistics) {
  storage::Run run = MakeRun("run-1", "seam-1", 100);
  run.status = RunStatus::kCancelled;
  run.status_message = "stopped by the operator";
  runs_.Create(run, {});
  const storage::Run got = runs_.Get("run-1");
  EXPECT_EQ(got.status, RunStatus::kCancelled);
  EXPECT_EQ(got.status_message, "stopped by the operator");
  EXPECT_EQ(got.tracking_error.sample_count, 0);
  EXPECT_FALSE(got.tracking_error.rms_error_mm.has_value());
  EXPECT_TRUE(runs_.LoadTrackingError("run-1").empty());
}

TEST_F(StorageRunsTest, RunCreateValidatesAndRefers) {
  ExpectThrows<NotFoundError>([&] { runs_.Create(MakeRun("run-1", "seam-9", 1), {}); },
                              "paths/seam-9 not found (path_id of runs/run-1)");
  storage::Run bad_pose = MakeRun("run-1", "seam-1", 1);
  bad_pose.T_base_part.position_mm.y() = std::numeric_limits<double>::infinity();
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([&] { runs_.Create(bad_pose, {}); },
                                               "T_base_part has a non-finite component")
                .field(),
            "T_base_part");
  const std::vector<TrackingErrorSample> nan = {{0.0, 0.1}, {1.0, std::nan("")}};
  EXPECT_EQ(
      ExpectThrows<InvalidArgumentError>([&] { runs_.Create(MakeRun("run-1", "seam-1", 1), nan); },
                                         "samples[1] must be finite, got s_mm 1, error_mm nan")
          .field(),
      "samples[1]");
  runs_.Create(MakeRun("run-1", "seam-1", 1), {});
  ExpectThrows<AlreadyExistsError>([&] { runs_.Create(MakeRun("run-1", "seam-1", 1), {}); },
                                   "runs/run-1 already exists");
}

TEST_F(StorageRunsTest, RunListFiltersByPathAndDelete) {
  runs_.Create(MakeRun("run-1", "seam-1", 1), {});
  runs_.Create(MakeRun("run-2", "seam-2", 2), {});
  runs_.Create(MakeRun("run-3", "seam-1", 3), {});
  std::vector<std::string> ids;
  PageRequest request{1, ""};
  do {
    const Page<storage::Run> page = runs_.List(request, std::string("seam-1"));
    for (const storage::Run& r : page.items) {
      ids.push_back(r.id);
    }
    request.page_token = page.next_page_token;
  } while (!request.page_token.empty());
  EXPECT_THAT(ids, ElementsAre("run-1", "run-3"));
  EXPECT_EQ(runs_.List({}).items.size(), 3u);

  runs_.Delete("run-1");
  ExpectThrows<NotFoundError>([&] { runs_.Get("run-1"); }, "runs/run-1 not found");
  ExpectThrows<NotFoundError>([&] { runs_.Delete("run-1"); }, "runs/run-1 not found");
  ExpectThrows<NotFoundError>([&] { runs_.LoadTrackingError("run-1"); }, "runs/run-1 not found");
  // The link rows went with it.
  EXPECT_TRUE(db_->Query("SELECT 1 FROM run_calibrations WHERE run_id = 'run-1'").rows.empty());
}

// A localisation for runs to name: a reference part and one fine localisation of it.
void CreateLocalisationFor(ReferencePartRepository& parts, LocalisationRepository& localisations,
                           const std::string& id) {
  parts.Create(MakeReferencePart("bracket-" + id, {}));
  Localisation loc;
  loc.id = id;
  loc.reference_part_id = "bracket-" + id;
  loc.coarse_source = std::string(kCoarseSourceGiven);
  loc.produced_by = "operations/localise-" + id;
  localisations.Create(loc);
}

// Every field of a run set to a value that is not its default, the poses awkward.
storage::Run MakeFullRun(const std::string& id, const std::string& path_id,
                         const std::string& localisation_id) {
  storage::Run run;
  run.id = id;
  run.path_id = path_id;
  run.localisation_id = localisation_id;
  run.T_base_part = AwkwardPose(21);
  run.mode = RunMode::kPointToPoint;
  run.tool_source = ToolSource::kDrawing;
  run.T_wrist_tool = AwkwardPose(22);
  run.speed_mm_per_s = 25.0 / 3.0;
  run.calibration_ids = {"tool-1", "camera-1"};
  run.status = RunStatus::kFailed;
  run.status_message = "lost the seam at s = 41.5 mm";
  run.produced_by = "operations/execute-" + id;
  run.create_time_us = 1234567;
  run.path_length_mm = 100.0 / 7.0;
  run.first_profile_sequence = 9007199254740993;  // 2^53 + 1: not a double.
  run.last_profile_sequence = static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max());
  run.cell_time_s = 12.0 + 1.0 / 3.0;
  return run;
}

// Samples whose doubles use every bit, including -0.0 and a denormal (the series are blobs, so
// even the sign of a zero must come back).
std::vector<TrackingErrorSample> AwkwardSamples() {
  return {
      {0.0, 0.1 / 3.0, 25.0 / 3.0, 0},
      {0.5 / 3.0, -0.0, std::numeric_limits<double>::denorm_min(), 9007199254740993},
      {-1.25, -0.2 / 7.0, 0.0, std::numeric_limits<std::int64_t>::max()},
      {41.5, 0.07, -0.0, 17},
  };
}

bool SameSample(const TrackingErrorSample& a, const TrackingErrorSample& b) {
  return SameBits(a.s_mm, b.s_mm) && SameBits(a.error_mm, b.error_mm) &&
         SameBits(a.speed_mm_per_s, b.speed_mm_per_s) && a.profile_sequence == b.profile_sequence;
}

void ExpectSameRun(const storage::Run& got, const storage::Run& want) {
  EXPECT_EQ(got.id, want.id);
  EXPECT_EQ(got.path_id, want.path_id);
  EXPECT_EQ(got.given_path_label, want.given_path_label);
  EXPECT_EQ(got.localisation_id, want.localisation_id);
  EXPECT_TRUE(BitEqual(got.T_base_part, want.T_base_part));
  EXPECT_EQ(got.mode, want.mode);
  EXPECT_EQ(got.tool_source, want.tool_source);
  EXPECT_TRUE(BitEqual(got.T_wrist_tool, want.T_wrist_tool));
  EXPECT_TRUE(SameBits(got.speed_mm_per_s, want.speed_mm_per_s));
  EXPECT_EQ(got.calibration_ids, want.calibration_ids);
  EXPECT_EQ(got.status, want.status);
  EXPECT_EQ(got.status_message, want.status_message);
  EXPECT_EQ(got.produced_by, want.produced_by);
  EXPECT_EQ(got.create_time_us, want.create_time_us);
  EXPECT_TRUE(SameBits(got.path_length_mm, want.path_length_mm));
  EXPECT_EQ(got.first_profile_sequence, want.first_profile_sequence);
  EXPECT_EQ(got.last_profile_sequence, want.last_profile_sequence);
  EXPECT_TRUE(SameBits(got.cell_time_s, want.cell_time_s));
  const TrackingErrorSummary& a = got.tracking_error;
  const TrackingErrorSummary& b = want.tracking_error;
  EXPECT_EQ(a.sample_count, b.sample_count);
  EXPECT_EQ(a.mean_abs_error_mm, b.mean_abs_error_mm);
  EXPECT_EQ(a.rms_error_mm, b.rms_error_mm);
  EXPECT_EQ(a.max_abs_error_mm, b.max_abs_error_mm);
  EXPECT_EQ(a.p50_abs_error_mm, b.p50_abs_error_mm);
  EXPECT_EQ(a.p95_abs_error_mm, b.p95_abs_error_mm);
  EXPECT_TRUE(SameBits(a.covered_length_mm, b.covered_length_mm));
}

TEST_F(StorageRunsTest, RunRoundTripKeepsEveryFieldAndTheSeriesBitExact) {
  CreateLocalisationFor(parts_, localisations_, "loc-1");
  const storage::Run run = MakeFullRun("run-1", "seam-1", "loc-1");
  const std::vector<TrackingErrorSample> samples = AwkwardSamples();
  const storage::Run created = runs_.Create(run, samples);
  EXPECT_THAT(created.calibration_ids, ElementsAre("camera-1", "tool-1"));
  EXPECT_EQ(created.tracking_error.sample_count, 4);
  EXPECT_EQ(*created.tracking_error.max_abs_error_mm, 0.07);
  // |error| sorted: 0, 0.2/7, 0.1/3, 0.07; ranks ceil(0.5 * 4) = 2 and ceil(0.95 * 4) = 4.
  EXPECT_EQ(*created.tracking_error.p50_abs_error_mm, 0.2 / 7.0);
  EXPECT_EQ(*created.tracking_error.p95_abs_error_mm, 0.07);
  EXPECT_EQ(created.tracking_error.covered_length_mm, 41.5 - -1.25);

  const storage::Run got = runs_.Get("run-1");
  ExpectSameRun(got, created);
  EXPECT_EQ(got.localisation_id, std::optional<std::string>("loc-1"));
  EXPECT_EQ(got.mode, RunMode::kPointToPoint);
  EXPECT_EQ(got.tool_source, ToolSource::kDrawing);
  const std::vector<storage::Run> listed = runs_.List({}).items;
  ASSERT_EQ(listed.size(), 1u);
  ExpectSameRun(listed[0], created);

  const std::vector<TrackingErrorSample> loaded = runs_.LoadTrackingError("run-1");
  ASSERT_EQ(loaded.size(), samples.size());
  for (std::size_t i = 0; i < samples.size(); ++i) {
    EXPECT_TRUE(SameSample(loaded[i], samples[i])) << "sample " << i;
  }
  EXPECT_TRUE(runs_.LoadGivenPoses("run-1").empty());  // A stored path's poses are the path's.

  // Plain SQL sees the new columns, and the view one row per sample with its speed and profile.
  const QueryResult row = db_->Query(
      "SELECT mode, tool_source, speed_mm_per_s, first_profile_sequence, last_profile_sequence, "
      "given_path_label, given_poses IS NULL, length(tracking_speeds), "
      "length(tracking_sequences) FROM runs WHERE id = 'run-1'");
  ASSERT_EQ(row.rows.size(), 1u);
  EXPECT_EQ(std::get<std::string>(row.rows[0][0]), "point_to_point");
  EXPECT_EQ(std::get<std::string>(row.rows[0][1]), "drawing");
  EXPECT_EQ(std::get<double>(row.rows[0][2]), 25.0 / 3.0);
  EXPECT_EQ(std::get<std::int64_t>(row.rows[0][3]), 9007199254740993);
  EXPECT_EQ(std::get<std::int64_t>(row.rows[0][4]), std::numeric_limits<std::int64_t>::max());
  EXPECT_EQ(std::get<std::string>(row.rows[0][5]), "");
  EXPECT_EQ(std::get<std::int64_t>(row.rows[0][6]), 1);
  EXPECT_EQ(std::get<std::int64_t>(row.rows[0][7]), 32);
  EXPECT_EQ(std::get<std::int64_t>(row.rows[0][8]), 32);
  const QueryResult view = db_->Query(
      "SELECT sample_index, s_mm, error_mm, speed_mm_per_s, profile_sequence "
      "FROM run_tracking_error WHERE run_id = 'run-1' ORDER BY sample_index");
  EXPECT_THAT(view.columns, ElementsAre("sample_index", "s_mm", "error_mm", "speed_mm_per_s",
                                        "profile_sequence"));
  ASSERT_EQ(view.rows.size(), samples.size());
  for (std::size_t i = 0; i < samples.size(); ++i) {
    EXPECT_EQ(std::get<std::int64_t>(view.rows[i][0]), static_cast<std::int64_t>(i));
    EXPECT_TRUE(SameBits(std::get<double>(view.rows[i][1]), samples[i].s_mm));
    EXPECT_TRUE(SameBits(std::get<double>(view.rows[i][2]), samples[i].error_mm));
    EXPECT_TRUE(SameBits(std::get<double>(view.rows[i][3]), samples[i].speed_mm_per_s));
    EXPECT_EQ(std::get<std::int64_t>(view.rows[i][4]), samples[i].profile_sequence);
  }
  // The functions behind the view, and their errors.
  EXPECT_EQ(QueryCount(*db_, "SELECT sample_sequence(X'0100000000000080', 0)"),
            std::numeric_limits<std::int64_t>::min() + 1);
  EXPECT_EQ(std::get<double>(db_->Query("SELECT sample_speed(X'000000000000f83f', 0)").rows[0][0]),
            1.5);
  EXPECT_TRUE(std::holds_alternative<std::monostate>(
      db_->Query("SELECT sample_speed(NULL, 0)").rows.at(0).at(0)));
  ExpectThrows<DatabaseError>([&] { db_->Query("SELECT sample_sequence(X'0100000000000080', 1)"); },
                              "record index out of range");
  ExpectThrows<DatabaseError>([&] { db_->Query("SELECT sample_speed(X'00', 0)"); },
                              "not a whole number of packed records");
}

TEST_F(StorageRunsTest, GivenPathRunKeepsItsPosesAndNamesNoStoredPath) {
  storage::Run run = MakeRun("run-cad", "", 50);
  run.given_path_label = "bracket.step, edge 12";
  std::vector<Pose> poses = CurvePoses(9, 700);  // More than a path chunk: one blob all the same.
  poses[3].position_mm.x() = -0.0;
  poses[5].position_mm.z() = std::numeric_limits<double>::denorm_min();
  const storage::Run created = runs_.Create(run, {}, poses);
  EXPECT_EQ(created.path_id, "");
  const storage::Run got = runs_.Get("run-cad");
  ExpectSameRun(got, created);
  EXPECT_EQ(got.given_path_label, "bracket.step, edge 12");
  EXPECT_FALSE(got.localisation_id.has_value());
  const std::vector<Pose> loaded = runs_.LoadGivenPoses("run-cad");
  ASSERT_EQ(loaded.size(), poses.size());
  for (std::size_t i = 0; i < poses.size(); ++i) {
    EXPECT_TRUE(BitEqual(loaded[i], poses[i])) << "pose " << i;
  }
  const QueryResult row =
      db_->Query("SELECT path_id IS NULL, length(given_poses) FROM runs WHERE id = 'run-cad'");
  EXPECT_EQ(std::get<std::int64_t>(row.rows.at(0).at(0)), 1);
  EXPECT_EQ(std::get<std::int64_t>(row.rows.at(0).at(1)), 700 * 56);

  // A path filter never lists it; the stored paths stay free to delete.
  runs_.Create(MakeRun("run-1", "seam-1", 60), {});
  EXPECT_THAT(runs_.List({}, std::string("seam-1")).items,
              ElementsAre(::testing::Field(&storage::Run::id, "run-1")));
  EXPECT_EQ(runs_.List({}).items.size(), 2u);
  paths_.Delete("seam-2");
  ExpectThrows<NotFoundError>([&] { runs_.LoadGivenPoses("run-9"); }, "runs/run-9 not found");
  runs_.Delete("run-cad");
  ExpectThrows<NotFoundError>([&] { runs_.LoadGivenPoses("run-cad"); }, "runs/run-cad not found");
}

TEST_F(StorageRunsTest, PercentilesAreNearestRankOfTheAbsoluteError) {
  // |error| = 0.25 k for k = 1 .. 21, in a scrambled order with both signs, along s from -3 to
  // 17 (not in order either).
  std::vector<TrackingErrorSample> samples;
  for (int i = 0; i < 21; ++i) {
    const int k = (i * 8) % 21 + 1;  // 8 is coprime to 21: every k once.
    const double s = i % 2 == 0 ? -3.0 + 0.5 * i : 17.5 - 0.5 * i;
    samples.push_back({s, (k % 3 == 0 ? -0.25 : 0.25) * k, 10.0, i});
  }
  const TrackingErrorSummary summary =
      runs_.Create(MakeRun("run-1", "seam-1", 1), samples).tracking_error;
  // Nearest rank: p50 is the ceil(0.5 * 21) = 11th smallest, p95 the ceil(0.95 * 21) = 20th.
  EXPECT_EQ(*summary.p50_abs_error_mm, 2.75);
  EXPECT_EQ(*summary.p95_abs_error_mm, 5.0);
  EXPECT_EQ(*summary.max_abs_error_mm, 5.25);
  EXPECT_EQ(*summary.mean_abs_error_mm, 2.75);        // 0.25 * 11.
  EXPECT_EQ(summary.covered_length_mm, 17.0 - -3.0);  // s from -3 (i = 0) to 17 (i = 1).
  EXPECT_EQ(runs_.Get("run-1").tracking_error.p95_abs_error_mm, summary.p95_abs_error_mm);

  // One sample: both percentiles are it, and it covers no length.
  const TrackingErrorSummary one =
      runs_.Create(MakeRun("run-2", "seam-1", 2), std::vector<TrackingErrorSample>{{4.0, -0.3}})
          .tracking_error;
  EXPECT_EQ(*one.p50_abs_error_mm, 0.3);
  EXPECT_EQ(*one.p95_abs_error_mm, 0.3);
  EXPECT_EQ(one.covered_length_mm, 0.0);
  // Two: the smaller (rank 1) and the larger (rank 2).
  const TrackingErrorSummary two =
      runs_
          .Create(MakeRun("run-3", "seam-1", 3),
                  std::vector<TrackingErrorSample>{{1.0, 0.5}, {2.5, -0.125}})
          .tracking_error;
  EXPECT_EQ(*two.p50_abs_error_mm, 0.125);
  EXPECT_EQ(*two.p95_abs_error_mm, 0.5);
  EXPECT_EQ(two.covered_length_mm, 1.5);
  // None: absent, NULL in SQL.
  const TrackingErrorSummary none = runs_.Create(MakeRun("run-4", "seam-1", 4), {}).tracking_error;
  EXPECT_FALSE(none.p50_abs_error_mm.has_value());
  EXPECT_FALSE(none.p95_abs_error_mm.has_value());
  EXPECT_EQ(none.covered_length_mm, 0.0);
  EXPECT_EQ(QueryCount(*db_,
                       "SELECT count(*) FROM runs WHERE id = 'run-4' AND p50_abs_error_mm IS NULL "
                       "AND p95_abs_error_mm IS NULL AND covered_length_mm = 0"),
            1);
}

TEST_F(StorageRunsTest, RunCreateValidatesEveryNewField) {
  CreateLocalisationFor(parts_, localisations_, "loc-1");
  const std::vector<Pose> given = CurvePoses(3, 4);
  // Creates `run` (from MakeFullRun with `change` applied) and expects InvalidArgumentError on
  // `field` with `message` in it.
  const auto expect_invalid = [&](const std::function<void(storage::Run&)>& change,
                                  const std::string& field, const std::string& message,
                                  std::span<const TrackingErrorSample> samples = {},
                                  std::span<const Pose> poses = {}) {
    storage::Run run = MakeFullRun("run-1", "seam-1", "loc-1");
    change(run);
    EXPECT_EQ(
        ExpectThrows<InvalidArgumentError>([&] { runs_.Create(run, samples, poses); }, message)
            .field(),
        field)
        << message;
  };
  const auto as_given = [](storage::Run& r) {
    r.path_id.clear();
    r.given_path_label = "cad";
  };
  expect_invalid([](storage::Run& r) { r.given_path_label = "cad"; }, "given_path_label",
                 "runs/run-1 names both path_id \"seam-1\" and given_path_label \"cad\"");
  expect_invalid([](storage::Run& r) { r.path_id.clear(); }, "path_id",
                 "runs/run-1 names neither path_id nor given_path_label");
  expect_invalid([](storage::Run&) {}, "given_poses",
                 "given_poses of runs/run-1 must be empty for a stored path (path_id \"seam-1\"), "
                 "got 4 poses",
                 {}, given);
  expect_invalid(
      as_given, "given_poses",
      "given_poses of runs/run-1 must hold at least one pose for the given path \"cad\"");
  std::vector<Pose> bad_given = given;
  bad_given[1].position_mm.y() = std::nan("");
  expect_invalid(as_given, "given_poses[1]", "given_poses[1] has a non-finite component", {},
                 bad_given);
  bad_given = given;
  bad_given[0].orientation.coeffs() *= 1.001;
  expect_invalid(as_given, "given_poses[0]", "given_poses[0] has a quaternion of norm", {},
                 bad_given);
  expect_invalid([](storage::Run& r) { r.path_id = "Seam 1"; }, "path_id",
                 "path_id \"Seam 1\" is not a valid resource id");
  expect_invalid([](storage::Run& r) { r.localisation_id = ""; }, "localisation_id",
                 "localisation_id \"\" is not a valid resource id");
  expect_invalid([](storage::Run& r) { r.T_wrist_tool.orientation.coeffs() *= 2.0; },
                 "T_wrist_tool", "T_wrist_tool has a quaternion of norm 2");
  expect_invalid(
      [](storage::Run& r) {
        r.T_wrist_tool.position_mm.z() = std::numeric_limits<double>::infinity();
      },
      "T_wrist_tool", "T_wrist_tool has a non-finite component");
  expect_invalid([](storage::Run& r) { r.mode = static_cast<RunMode>(7); }, "mode",
                 "mode 7 is not a run mode (blended, point_to_point)");
  expect_invalid([](storage::Run& r) { r.tool_source = static_cast<ToolSource>(-1); },
                 "tool_source", "tool_source -1 is not a tool source (calibration, drawing)");
  expect_invalid([](storage::Run& r) { r.speed_mm_per_s = -1.0; }, "speed_mm_per_s",
                 "speed_mm_per_s must be finite and >= 0, got -1");
  expect_invalid([](storage::Run& r) { r.speed_mm_per_s = std::nan(""); }, "speed_mm_per_s",
                 "speed_mm_per_s must be finite and >= 0, got nan");
  expect_invalid(
      [](storage::Run& r) { r.path_length_mm = std::numeric_limits<double>::infinity(); },
      "path_length_mm", "path_length_mm must be finite and >= 0, got inf");
  expect_invalid([](storage::Run& r) { r.cell_time_s = -0.5; }, "cell_time_s",
                 "cell_time_s must be finite and >= 0, got -0.5");
  expect_invalid(
      [](storage::Run& r) {
        r.first_profile_sequence = 10;
        r.last_profile_sequence = 5;
      },
      "first_profile_sequence", "first_profile_sequence 10 is above last_profile_sequence 5");
  expect_invalid(
      [](storage::Run& r) {
        r.last_profile_sequence =
            static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max()) + 1;
      },
      "last_profile_sequence",
      "last_profile_sequence must be at most 9223372036854775807, got 9223372036854775808");
  expect_invalid(
      [](storage::Run& r) {
        r.first_profile_sequence = std::numeric_limits<std::uint64_t>::max();
        r.last_profile_sequence = std::numeric_limits<std::uint64_t>::max();
      },
      "first_profile_sequence", "first_profile_sequence must be at most 9223372036854775807");
  const std::vector<TrackingErrorSample> fast = {
      {0.0, 0.1, 5.0, 1}, {0.5, 0.1, std::numeric_limits<double>::infinity(), 2}};
  expect_invalid([](storage::Run&) {}, "samples[1]",
                 "samples[1] must be finite, got s_mm 0.5, error_mm 0.1, speed_mm_per_s inf", fast);
  const std::vector<TrackingErrorSample> early = {
      {0.0, 0.1, 5.0, 1}, {0.5, 0.1, 5.0, 2}, {1.0, 0.1, 5.0, -1}};
  expect_invalid([](storage::Run&) {}, "samples[2]",
                 "samples[2] has profile_sequence -1; it must be >= 0", early);
  expect_invalid([](storage::Run& r) { r.produced_by.clear(); }, "produced_by",
                 "produced_by must not be empty");

  // What the run refers to must exist.
  storage::Run lost = MakeFullRun("run-1", "seam-1", "loc-9");
  EXPECT_EQ(ExpectThrows<NotFoundError>([&] { runs_.Create(lost, {}); },
                                        "localisations/loc-9 not found (localisation_id of "
                                        "runs/run-1)")
                .resource_name(),
            "localisations/loc-9");
  lost = MakeFullRun("run-1", "seam-9", "loc-1");
  ExpectThrows<NotFoundError>([&] { runs_.Create(lost, {}); },
                              "paths/seam-9 not found (path_id of runs/run-1)");
  lost = MakeFullRun("run-1", "seam-1", "loc-1");
  lost.calibration_ids = {"camera-1", "tool-9"};
  ExpectThrows<NotFoundError>([&] { runs_.Create(lost, {}); },
                              "calibrations/tool-9 not found (calibration_ids[1] of runs/run-1)");
  // Nothing of a refused run was written.
  EXPECT_EQ(QueryCount(*db_, "SELECT count(*) FROM runs"), 0);
  EXPECT_EQ(QueryCount(*db_, "SELECT count(*) FROM run_calibrations"), 0);
  // The same run, put right, is accepted.
  runs_.Create(MakeFullRun("run-1", "seam-1", "loc-1"), AwkwardSamples());
}

TEST_F(StorageRunsTest, RunEnumsReadAndWriteTheirSqlNames) {
  for (RunMode mode : {RunMode::kBlended, RunMode::kPointToPoint}) {
    EXPECT_EQ(RunModeFromString("mode", ToString(mode)), mode);
  }
  for (ToolSource source : {ToolSource::kCalibration, ToolSource::kDrawing}) {
    EXPECT_EQ(ToolSourceFromString("tool_source", ToString(source)), source);
  }
  EXPECT_EQ(ToString(RunMode::kPointToPoint), "point_to_point");
  EXPECT_EQ(ToString(ToolSource::kDrawing), "drawing");
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([] { RunModeFromString("run.mode", "fast"); },
                                               "run.mode \"fast\" is not a run mode")
                .field(),
            "run.mode");
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([] { ToolSourceFromString("source", "cad"); },
                                               "source \"cad\" is not a tool source")
                .field(),
            "source");
}

TEST_F(StorageRunsTest, RunsTableChecksItsRows) {
  // A valid row by plain SQL, then one CHECK broken at a time.
  const auto insert = [&](const std::string& id, const std::string& path_id,
                          const std::string& label, const std::string& given_poses,
                          const std::string& rest) {
    db_->Execute(fmt::format(
        "INSERT INTO runs (id, path_id, given_path_label, given_poses, part_x_mm, part_y_mm, "
        "part_z_mm, part_qw, part_qx, part_qy, part_qz, mode, tool_source, tool_x_mm, tool_y_mm, "
        "tool_z_mm, tool_qw, tool_qx, tool_qy, tool_qz, speed_mm_per_s, status, status_message, "
        "produced_by, create_time_us, first_profile_sequence, last_profile_sequence, "
        "sample_count, tracking_error, tracking_speeds, tracking_sequences) VALUES ('{}', {}, "
        "'{}', {}, 0, 0, 0, 1, 0, 0, 0, {})",
        id, path_id, label, given_poses, rest));
  };
  const std::string ok_rest =
      "'blended', 'calibration', 0, 0, 0, 1, 0, 0, 0, 10, 'succeeded', '', 'sql', 1, 0, 0, 1, "
      "zeroblob(16), zeroblob(8), zeroblob(8)";
  const std::string pose = "zeroblob(56)";
  insert("run-sql", "'seam-1'", "", "NULL", ok_rest);
  insert("run-sql-given", "NULL", "cad", pose, ok_rest);
  const auto expect_check = [&](const std::string& path_id, const std::string& label,
                                const std::string& given_poses, const std::string& rest) {
    ExpectThrows<DatabaseError>([&] { insert("run-bad", path_id, label, given_poses, rest); },
                                "CHECK constraint failed");
  };
  expect_check("'seam-1'", "cad", "NULL", ok_rest);      // Both a stored and a given path.
  expect_check("NULL", "", pose, ok_rest);               // Neither.
  expect_check("'seam-1'", "", pose, ok_rest);           // Given poses for a stored path.
  expect_check("NULL", "cad", "NULL", ok_rest);          // A given path without poses.
  expect_check("NULL", "cad", "zeroblob(55)", ok_rest);  // Not whole poses.
  expect_check("NULL", "cad", "zeroblob(0)", ok_rest);   // No pose.
  expect_check("NULL", "cad", "'56 characters of text, not a blob, 56 characters of text'",
               ok_rest);
  const auto with = [&](const std::string& from, const std::string& to) {
    std::string rest = ok_rest;
    rest.replace(rest.find(from), from.size(), to);
    return rest;
  };
  expect_check("'seam-1'", "", "NULL", with("'blended'", "'fast'"));
  expect_check("'seam-1'", "", "NULL", with("'calibration'", "'cad'"));
  expect_check("'seam-1'", "", "NULL", with(", 10, ", ", -0.5, "));  // Negative speed.
  expect_check("'seam-1'", "", "NULL", with("1, 0, 0, 1, zeroblob", "1, -1, 0, 1, zeroblob"));
  expect_check("'seam-1'", "", "NULL", with("1, 0, 0, 1, zeroblob", "1, 5, 4, 1, zeroblob"));
  expect_check("'seam-1'", "", "NULL",
               with("zeroblob(8), zeroblob(8)",
                    "zeroblob(16), "
                    "zeroblob(8)"));
  expect_check("'seam-1'", "", "NULL",
               with("zeroblob(8), zeroblob(8)",
                    "zeroblob(8), "
                    "zeroblob(0)"));
  expect_check("'seam-1'", "", "NULL",
               with("zeroblob(8), zeroblob(8)",
                    "zeroblob(8), "
                    "'8 chars!'"));
  ExpectThrows<DatabaseError>(
      [&] { insert("run-bad", "NULL", "cad", pose, with("10, 'succeeded'", "NULL, 'succeeded'")); },
      "NOT NULL constraint failed: runs.speed_mm_per_s");
  EXPECT_EQ(QueryCount(*db_, "SELECT count(*) FROM runs"), 2);
  // What SQL wrote reads back through the repository.
  EXPECT_EQ(runs_.Get("run-sql-given").given_path_label, "cad");
  EXPECT_THAT(runs_.LoadGivenPoses("run-sql-given"),
              ElementsAre(Pose{Eigen::Vector3d::Zero(), Eigen::Quaterniond(0, 0, 0, 0)}));
  EXPECT_THAT(runs_.LoadTrackingError("run-sql"), ElementsAre(TrackingErrorSample{}));
}

TEST_F(StorageRunsTest, RunsKeepTheirPathAndLocalisationFromBeingDeleted) {
  CreateLocalisationFor(parts_, localisations_, "loc-1");
  CreateLocalisationFor(parts_, localisations_, "loc-2");
  storage::Run stored = MakeFullRun("run-1", "seam-1", "loc-1");
  runs_.Create(stored, {});
  storage::Run given = MakeFullRun("run-2", "", "loc-2");
  given.given_path_label = "cad";
  given.create_time_us += 1;
  runs_.Create(given, {}, CurvePoses(1, 3));
  // List by localisation, alone and with a path.
  EXPECT_THAT(runs_.List({}, std::nullopt, std::string("loc-2")).items,
              ElementsAre(::testing::Field(&storage::Run::id, "run-2")));
  EXPECT_THAT(runs_.List({}, std::string("seam-1"), std::string("loc-1")).items,
              ElementsAre(::testing::Field(&storage::Run::id, "run-1")));
  EXPECT_TRUE(runs_.List({}, std::string("seam-1"), std::string("loc-2")).items.empty());
  EXPECT_EQ(
      ExpectThrows<InvalidArgumentError>([&] { runs_.List({}, std::nullopt, std::string("Loc")); },
                                         "localisation_id \"Loc\" is not a valid resource id")
          .field(),
      "localisation_id");
  const std::string token = runs_.List({1, ""}, std::nullopt, std::string("loc-1")).next_page_token;
  EXPECT_TRUE(token.empty());
  const std::string all_token = runs_.List({1, ""}).next_page_token;
  ASSERT_FALSE(all_token.empty());
  ExpectThrows<InvalidArgumentError>(
      [&] {
        runs_.List({1, all_token}, std::nullopt, std::string("loc-1"));
      },
      "is not a token this List returned");

  EXPECT_EQ(ExpectThrows<FailedPreconditionError>([&] { paths_.Delete("seam-1"); },
                                                  "cannot delete paths/seam-1: runs/run-1")
                .resource_name(),
            "paths/seam-1");
  EXPECT_EQ(ExpectThrows<FailedPreconditionError>([&] { localisations_.Delete("loc-1"); },
                                                  "cannot delete localisations/loc-1: runs/run-1")
                .resource_name(),
            "localisations/loc-1");
  ExpectThrows<FailedPreconditionError>([&] { localisations_.Delete("loc-2"); },
                                        "cannot delete localisations/loc-2: runs/run-2");
  paths_.Delete("seam-2");  // No run executed it.
  runs_.Delete("run-1");
  runs_.Delete("run-2");
  paths_.Delete("seam-1");
  localisations_.Delete("loc-1");
  localisations_.Delete("loc-2");
  EXPECT_TRUE(db_->Query("SELECT * FROM pragma_foreign_key_check").rows.empty());
}

// --- Localisations ----------------------------------------------------------------------------

class StorageLocalisationsTest : public StorageRepositoriesTest {
 protected:
  void SetUp() override {
    calibrations_.Create(MakeCalibration("laser-1", CalibrationKind::kLaser, 1));
    calibrations_.Create(MakeCalibration("camera-1", CalibrationKind::kOverheadCamera, 2));
    parts_.Create(MakeReferencePart("bracket", {"laser-1"}));
    parts_.Create(MakeReferencePart("plate", {"laser-1"}));
  }

  // Figures that use every bit of their doubles, so that a round trip that is not exact shows.
  static Localisation MakeLocalisation(const std::string& id, const std::string& reference_part_id,
                                       std::int64_t create_time_us) {
    Localisation loc;
    loc.id = id;
    loc.reference_part_id = reference_part_id;
    loc.T_base_part = AwkwardPose(static_cast<std::uint64_t>(create_time_us));
    loc.coarse_T_base_part = AwkwardPose(static_cast<std::uint64_t>(create_time_us) + 1000);
    loc.coarse_source = kCoarseSourceOverheadCamera;
    loc.coarse_score = 1.0 / 1.7;
    loc.coarse_symmetric = true;
    loc.rms_mm = 0.1 / 3.0;
    loc.inlier_fraction = 2.0 / 3.0;
    loc.iterations = 17;
    loc.converged = true;
    loc.degenerate = false;
    loc.condition = std::numeric_limits<double>::denorm_min();
    loc.translation_correction_mm = 1.0 / 7.0;
    loc.rotation_correction_rad = 0.01 / 3.0;
    loc.scans = Blob(5000, 7);
    loc.scans[4999] = 0;
    loc.calibration_ids = {"laser-1", "camera-1"};
    loc.produced_by = "operations/localise-" + id;
    loc.create_time_us = create_time_us;
    return loc;
  }
};

void ExpectSameLocalisation(const Localisation& got, const Localisation& want) {
  EXPECT_EQ(got.id, want.id);
  EXPECT_EQ(got.reference_part_id, want.reference_part_id);
  EXPECT_TRUE(BitEqual(got.T_base_part, want.T_base_part));
  EXPECT_TRUE(BitEqual(got.coarse_T_base_part, want.coarse_T_base_part));
  EXPECT_EQ(got.coarse_source, want.coarse_source);
  EXPECT_TRUE(SameBits(got.coarse_score, want.coarse_score));
  EXPECT_EQ(got.coarse_symmetric, want.coarse_symmetric);
  EXPECT_TRUE(SameBits(got.rms_mm, want.rms_mm));
  EXPECT_TRUE(SameBits(got.inlier_fraction, want.inlier_fraction));
  EXPECT_EQ(got.iterations, want.iterations);
  EXPECT_EQ(got.converged, want.converged);
  EXPECT_EQ(got.degenerate, want.degenerate);
  EXPECT_TRUE(SameBits(got.condition, want.condition));
  EXPECT_TRUE(SameBits(got.translation_correction_mm, want.translation_correction_mm));
  EXPECT_TRUE(SameBits(got.rotation_correction_rad, want.rotation_correction_rad));
  EXPECT_EQ(got.scans, want.scans);
  EXPECT_EQ(got.calibration_ids, want.calibration_ids);
  EXPECT_EQ(got.produced_by, want.produced_by);
  EXPECT_EQ(got.create_time_us, want.create_time_us);
}

TEST_F(StorageLocalisationsTest, RoundTripIsExact) {
  const Localisation fine = MakeLocalisation("loc-1", "bracket", 100);
  const Localisation created = localisations_.Create(fine);
  EXPECT_THAT(created.calibration_ids, ElementsAre("camera-1", "laser-1"));  // Sorted.
  Localisation want = fine;
  want.calibration_ids = {"camera-1", "laser-1"};
  ExpectSameLocalisation(created, want);
  ExpectSameLocalisation(localisations_.Get("loc-1"), want);

  // A given coarse pose, no scans, no calibrations, not converged, degenerate, time stamped now.
  Localisation given = MakeLocalisation("loc-2", "plate", 0);
  given.coarse_source = kCoarseSourceGiven;
  given.coarse_score = 0.0;
  given.coarse_symmetric = false;
  given.scans.clear();
  given.calibration_ids.clear();
  given.converged = false;
  given.degenerate = true;
  given.iterations = 0;
  given.inlier_fraction = 1.0;
  given.condition = 0.0;
  const Localisation stamped = localisations_.Create(given);
  EXPECT_GT(stamped.create_time_us, 100);
  given.create_time_us = stamped.create_time_us;
  ExpectSameLocalisation(localisations_.Get("loc-2"), given);

  const Page<Localisation> page = localisations_.List({});
  ASSERT_EQ(page.items.size(), 2u);
  ExpectSameLocalisation(page.items[0], want);  // Each row gets its own calibrations.
  ExpectSameLocalisation(page.items[1], given);

  // From a localisation to its reference part and calibrations, in plain SQL.
  const QueryResult trace = db_->Query(
      "SELECT l.reference_part_id, lc.calibration_id, l.coarse_source FROM localisations AS l "
      "JOIN localisation_calibrations AS lc ON lc.localisation_id = l.id "
      "WHERE l.rms_mm > 0.03 ORDER BY lc.calibration_id");
  ASSERT_EQ(trace.rows.size(), 2u);
  EXPECT_EQ(std::get<std::string>(trace.rows[0][0]), "bracket");
  EXPECT_EQ(std::get<std::string>(trace.rows[0][1]), "camera-1");
  EXPECT_EQ(std::get<std::string>(trace.rows[1][2]), "overhead_camera");

  ExpectThrows<AlreadyExistsError>([&] { localisations_.Create(fine); },
                                   "localisations/loc-1 already exists");
  ExpectThrows<NotFoundError>([&] { localisations_.Get("loc-9"); },
                              "localisations/loc-9 not found");
}

TEST_F(StorageLocalisationsTest, CreateValidatesEveryField) {
  struct Case {
    std::function<void(Localisation&)> mutate;
    std::string field;
    std::string message;
  };
  const double nan = std::nan("");
  const double inf = std::numeric_limits<double>::infinity();
  const Case cases[] = {
      {[](Localisation& loc) { loc.id = "Loc 1"; }, "id",
       "id \"Loc 1\" is not a valid resource id"},
      {[](Localisation& loc) { loc.reference_part_id.clear(); }, "reference_part_id",
       "reference_part_id \"\" is not a valid resource id"},
      {[](Localisation& loc) {
         loc.T_base_part.orientation = Eigen::Quaterniond(0.5, 0.0, 0.0, 0.0);
       },
       "T_base_part", "T_base_part has a quaternion of norm 0.5"},
      {[inf](Localisation& loc) { loc.T_base_part.position_mm.x() = inf; }, "T_base_part",
       "T_base_part has a non-finite component"},
      {[](Localisation& loc) {
         loc.coarse_T_base_part.orientation = Eigen::Quaterniond(1.0, 1e-3, 0.0, 0.0);
       },
       "coarse_T_base_part", "coarse_T_base_part has a quaternion of norm 1.0000004999"},
      {[nan](Localisation& loc) { loc.coarse_T_base_part.orientation.w() = nan; },
       "coarse_T_base_part", "coarse_T_base_part has a non-finite component"},
      {[](Localisation& loc) { loc.coarse_source = "camera"; }, "coarse_source",
       "coarse_source \"camera\" is not a coarse source (overhead_camera, given)"},
      {[](Localisation& loc) { loc.coarse_source.clear(); }, "coarse_source",
       "coarse_source \"\" is not a coarse source"},
      {[](Localisation& loc) { loc.coarse_score = 1.25; }, "coarse_score",
       "coarse_score must be finite and in [0, 1], got 1.25"},
      {[nan](Localisation& loc) { loc.coarse_score = nan; }, "coarse_score",
       "coarse_score must be finite and in [0, 1], got nan"},
      {[](Localisation& loc) { loc.rms_mm = -0.01; }, "rms_mm",
       "rms_mm must be finite and >= 0, got -0.01"},
      {[nan](Localisation& loc) { loc.rms_mm = nan; }, "rms_mm", "rms_mm must be finite and >= 0"},
      {[](Localisation& loc) { loc.inlier_fraction = 1.5; }, "inlier_fraction",
       "inlier_fraction must be finite and in [0, 1], got 1.5"},
      {[](Localisation& loc) { loc.inlier_fraction = -0.25; }, "inlier_fraction",
       "inlier_fraction must be finite and in [0, 1], got -0.25"},
      {[nan](Localisation& loc) { loc.inlier_fraction = nan; }, "inlier_fraction",
       "inlier_fraction must be finite and in [0, 1], got nan"},
      {[](Localisation& loc) { loc.iterations = -1; }, "iterations",
       "iterations must be >= 0, got -1"},
      {[](Localisation& loc) { loc.condition = -1e-12; }, "condition",
       "condition must be finite and >= 0, got -1e-12"},
      {[inf](Localisation& loc) { loc.condition = inf; }, "condition",
       "condition must be finite and >= 0, got inf"},
      {[nan](Localisation& loc) { loc.translation_correction_mm = nan; },
       "translation_correction_mm", "translation_correction_mm must be finite and >= 0, got nan"},
      {[](Localisation& loc) { loc.rotation_correction_rad = -0.5; }, "rotation_correction_rad",
       "rotation_correction_rad must be finite and >= 0, got -0.5"},
      {[](Localisation& loc) {
         loc.calibration_ids = {"laser-1", "laser-1"};
       },
       "calibration_ids[1]", "calibration_ids[1] \"laser-1\" is listed twice"},
      {[](Localisation& loc) { loc.calibration_ids = {"Laser"}; }, "calibration_ids[0]",
       "calibration_ids[0] \"Laser\" is not a valid resource id"},
      {[](Localisation& loc) { loc.produced_by.clear(); }, "produced_by",
       "produced_by must not be empty"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.message);
    Localisation loc = MakeLocalisation("loc-1", "bracket", 10);
    c.mutate(loc);
    EXPECT_EQ(
        ExpectThrows<InvalidArgumentError>([&] { localisations_.Create(loc); }, c.message).field(),
        c.field);
  }

  EXPECT_EQ(ExpectThrows<NotFoundError>(
                [&] { localisations_.Create(MakeLocalisation("loc-1", "gear", 10)); },
                "referenceParts/gear not found (reference_part_id of localisations/loc-1)")
                .resource_name(),
            "referenceParts/gear");
  Localisation missing_calibration = MakeLocalisation("loc-1", "bracket", 10);
  missing_calibration.calibration_ids = {"laser-1", "tool-7"};
  EXPECT_EQ(ExpectThrows<NotFoundError>(
                [&] { localisations_.Create(missing_calibration); },
                "calibrations/tool-7 not found (calibration_ids[1] of localisations/loc-1)")
                .resource_name(),
            "calibrations/tool-7");
  // Nothing of the refused creates was stored, not even the first calibration link.
  EXPECT_TRUE(localisations_.List({}).items.empty());
  EXPECT_EQ(QueryCount(*db_, "SELECT count(*) FROM localisation_calibrations"), 0);
  localisations_.Create(MakeLocalisation("loc-1", "bracket", 10));
}

TEST_F(StorageLocalisationsTest, RecordsAreImmutableAndTheSchemaChecksThem) {
  localisations_.Create(MakeLocalisation("loc-1", "bracket", 10));
  ExpectThrows<DatabaseError>(
      [&] { db_->Execute("UPDATE localisations SET rms_mm = 0 WHERE id = 'loc-1'"); },
      "localisations are immutable");
  ExpectThrows<DatabaseError>(
      [&] {
        db_->Execute(
            "UPDATE localisation_calibrations SET calibration_id = 'camera-1' "
            "WHERE localisation_id = 'loc-1' AND calibration_id = 'laser-1'");
      },
      "localisations are immutable");
  // Raw SQL past the repository meets the CHECKs and foreign keys.
  const auto insert = [](std::string_view reference_part_id, std::string_view coarse_source,
                         double inlier_fraction) {
    return fmt::format(
        "INSERT INTO localisations (id, reference_part_id, x_mm, y_mm, z_mm, qw, qx, qy, qz, "
        "coarse_x_mm, coarse_y_mm, coarse_z_mm, coarse_qw, coarse_qx, coarse_qy, coarse_qz, "
        "coarse_source, rms_mm, inlier_fraction, iterations, converged, degenerate, condition, "
        "translation_correction_mm, rotation_correction_rad, scans, produced_by, create_time_us, "
        "coarse_score, coarse_symmetric) "
        "VALUES ('loc-2', '{}', 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, '{}', 0.1, {}, 3, 1, "
        "0, 0.5, 0, 0, X'', 'test', 1, 0, 0)",
        reference_part_id, coarse_source, inlier_fraction);
  };
  ExpectThrows<DatabaseError>([&] { db_->Execute(insert("bracket", "guessed", 0.5)); },
                              "CHECK constraint failed");
  ExpectThrows<DatabaseError>([&] { db_->Execute(insert("bracket", "given", 1.5)); },
                              "CHECK constraint failed");
  ExpectThrows<DatabaseError>([&] { db_->Execute(insert("gear", "given", 0.5)); },
                              "FOREIGN KEY constraint failed");
  db_->Execute(insert("bracket", "given", 0.5));
  EXPECT_EQ(localisations_.Get("loc-2").coarse_source, kCoarseSourceGiven);
}

TEST_F(StorageLocalisationsTest, ListFiltersByReferencePartAndPages) {
  // Created out of id order, with two sharing a time: order is (create_time_us, id).
  localisations_.Create(MakeLocalisation("loc-c", "bracket", 30));
  localisations_.Create(MakeLocalisation("loc-b", "plate", 10));
  localisations_.Create(MakeLocalisation("loc-a", "bracket", 20));
  localisations_.Create(MakeLocalisation("loc-d", "bracket", 20));
  localisations_.Create(MakeLocalisation("loc-e", "plate", 40));
  localisations_.Create(MakeLocalisation("loc-f", "bracket", 50));

  const auto all_ids = [&](const std::string& reference_part_id) {
    std::vector<std::string> ids;
    PageRequest request{2, ""};
    do {
      const Page<Localisation> page = localisations_.List(request, reference_part_id);
      EXPECT_LE(page.items.size(), 2u);
      for (const Localisation& loc : page.items) {
        ids.push_back(loc.id);
      }
      request.page_token = page.next_page_token;
    } while (!request.page_token.empty());
    return ids;
  };
  EXPECT_THAT(all_ids(""), ElementsAre("loc-b", "loc-a", "loc-d", "loc-c", "loc-e", "loc-f"));
  EXPECT_THAT(all_ids("bracket"), ElementsAre("loc-a", "loc-d", "loc-c", "loc-f"));
  EXPECT_THAT(all_ids("plate"), ElementsAre("loc-b", "loc-e"));
  EXPECT_TRUE(localisations_.List({}, "gear").items.empty());
  const Page<Localisation> exact = localisations_.List({4, ""}, "bracket");
  EXPECT_EQ(exact.items.size(), 4u);
  EXPECT_TRUE(exact.next_page_token.empty());

  // A token belongs to its List and filter.
  const std::string token = localisations_.List({1, ""}, "bracket").next_page_token;
  ASSERT_FALSE(token.empty());
  EXPECT_EQ(localisations_.List({1, token}, "bracket").items.at(0).id, "loc-d");
  for (const std::string& other : {std::string(), std::string("plate")}) {
    EXPECT_EQ(ExpectThrows<InvalidArgumentError>(
                  [&] {
                    localisations_.List({1, token}, other);
                  },
                  "is not a token this List returned")
                  .field(),
              "page_token");
  }
  ExpectThrows<InvalidArgumentError>(
      [&] {
        runs_.List({1, token});
      },
      "is not a token this List returned");
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>([&] { localisations_.List({}, "Bracket"); },
                                               "reference_part_id \"Bracket\" is not a valid")
                .field(),
            "reference_part_id");
  EXPECT_EQ(ExpectThrows<InvalidArgumentError>(
                [&] {
                  localisations_.List({-1, ""});
                },
                "page_size must not be negative, got -1")
                .field(),
            "page_size");
}

TEST_F(StorageLocalisationsTest, DeleteRefusalsKeepRecordsTraceable) {
  // laser-2 takes over as the active laser calibration, so only the localisation holds laser-1.
  calibrations_.Create(MakeCalibration("laser-2", CalibrationKind::kLaser, 3));
  parts_.Create(MakeReferencePart("gear", {}));
  Localisation loc = MakeLocalisation("loc-1", "gear", 10);
  loc.calibration_ids = {"laser-1"};
  localisations_.Create(loc);
  parts_.Delete("bracket");  // Nothing refers to it any more but the calibration link (cascade).
  parts_.Delete("plate");

  ExpectThrows<FailedPreconditionError>([&] { parts_.Delete("gear"); },
                                        "cannot delete referenceParts/gear: localisations/loc-1");
  EXPECT_EQ(ExpectThrows<FailedPreconditionError>(
                [&] { calibrations_.Delete("laser-1"); },
                "cannot delete calibrations/laser-1: localisations/loc-1")
                .resource_name(),
            "calibrations/laser-1");

  // A run moved by the localisation (runs.localisation_id, a foreign key).
  edges_.Create(MakeEdgeModel("edge-1"));
  paths_.Create(MakePath("seam-1", "edge-1"), CurvePoses(7, 10));
  storage::Run run;
  run.id = "run-1";
  run.path_id = "seam-1";
  run.localisation_id = "loc-1";
  run.produced_by = "operations/execute-run-1";
  runs_.Create(run, {});
  ExpectThrows<DatabaseError>(
      [&] { db_->Execute("UPDATE runs SET localisation_id = 'loc-9' WHERE id = 'run-1'"); },
      "FOREIGN KEY constraint failed");
  EXPECT_EQ(ExpectThrows<FailedPreconditionError>([&] { localisations_.Delete("loc-1"); },
                                                  "cannot delete localisations/loc-1: runs/run-1")
                .resource_name(),
            "localisations/loc-1");
  EXPECT_EQ(localisations_.Get("loc-1").id, "loc-1");

  runs_.Delete("run-1");
  localisations_.Delete("loc-1");
  ExpectThrows<NotFoundError>([&] { localisations_.Get("loc-1"); },
                              "localisations/loc-1 not found");
  ExpectThrows<NotFoundError>([&] { localisations_.Delete("loc-1"); },
                              "localisations/loc-1 not found");
  ExpectThrows<InvalidArgumentError>([&] { localisations_.Delete("Loc 1"); }, "id \"Loc 1\"");
  // The link rows went with it, and what it referred to can go now.
  EXPECT_EQ(QueryCount(*db_, "SELECT count(*) FROM localisation_calibrations"), 0);
  calibrations_.Delete("laser-1");
  parts_.Delete("gear");
}

// --- Table backgrounds ------------------------------------------------------------------------

TEST_F(StorageRepositoriesTest, TableBackgroundsKeepTheNewestAndTheirCalibration) {
  calibrations_.Create(MakeCalibration("camera-1", CalibrationKind::kOverheadCamera, 1));
  TableBackgroundRepository backgrounds(*db_);
  EXPECT_FALSE(backgrounds.Newest().has_value());
  TableBackground b;
  b.id = "bg-1";
  b.image_png = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n', 0, 1, 2, 0};
  b.calibration_id = "camera-1";
  b.produced_by = "operations/bg-1";
  b.create_time_us = 100;
  const TableBackground first = backgrounds.Create(b);
  EXPECT_EQ(first.image_png, b.image_png);
  b.id = "bg-2";
  b.image_png.push_back(9);
  b.create_time_us = 200;
  backgrounds.Create(b);
  ASSERT_TRUE(backgrounds.Newest().has_value());
  EXPECT_EQ(backgrounds.Newest()->id, "bg-2");
  EXPECT_EQ(backgrounds.Newest()->image_png, b.image_png);
  EXPECT_EQ(backgrounds.Get("bg-1").create_time_us, 100);
  EXPECT_EQ(backgrounds.Get("bg-1").calibration_id, "camera-1");

  ExpectThrows<AlreadyExistsError>([&] { backgrounds.Create(b); },
                                   "tableBackgrounds/bg-2 already exists");
  TableBackground bad = b;
  bad.id = "bg-3";
  bad.image_png = {1, 2, 3};
  ExpectThrows<InvalidArgumentError>(
      [&] { backgrounds.Create(bad); },
      "image_png is not a PNG file (no PNG signature in its 3 bytes)");
  bad.image_png.clear();
  ExpectThrows<InvalidArgumentError>([&] { backgrounds.Create(bad); }, "image_png is not a PNG");
  bad.image_png = b.image_png;
  bad.calibration_id = "camera-9";
  ExpectThrows<NotFoundError>([&] { backgrounds.Create(bad); }, "calibrations/camera-9 not found");
  bad.calibration_id = "camera-1";
  bad.produced_by.clear();
  ExpectThrows<InvalidArgumentError>([&] { backgrounds.Create(bad); },
                                     "produced_by must not be empty");
  EXPECT_EQ(QueryCount(*db_, "SELECT count(*) FROM table_backgrounds"), 2);

  // The calibration stays while a background names it.
  calibrations_.Create(MakeCalibration("camera-2", CalibrationKind::kOverheadCamera, 2));
  ExpectThrows<FailedPreconditionError>([&] { calibrations_.Delete("camera-1"); },
                                        "cannot delete calibrations/camera-1: tableBackgrounds/");
  backgrounds.Delete("bg-1");
  backgrounds.Delete("bg-2");
  ExpectThrows<NotFoundError>([&] { backgrounds.Delete("bg-2"); },
                              "tableBackgrounds/bg-2 not found");
  ExpectThrows<NotFoundError>([&] { backgrounds.Get("bg-2"); }, "tableBackgrounds/bg-2 not found");
  EXPECT_FALSE(backgrounds.Newest().has_value());
  calibrations_.Delete("camera-1");
}

TEST_F(StorageRepositoriesTest, ReferencePartSilhouetteRoundTripsAndIsValidated) {
  ReferencePart part = MakeReferencePart("bracket", {});
  part.silhouette_json = R"({"version":1,"outline_part_mm":[[0.5,1.25],[2,3]]})";
  parts_.Create(part);
  EXPECT_EQ(parts_.Get("bracket").silhouette_json, part.silhouette_json);
  ReferencePart none = MakeReferencePart("plate", {});
  none.silhouette_json.clear();
  parts_.Create(none);
  EXPECT_EQ(parts_.Get("plate").silhouette_json, "");
  ReferencePart bad = MakeReferencePart("gear", {});
  bad.silhouette_json = "{outline";
  ExpectThrows<InvalidArgumentError>([&] { parts_.Create(bad); },
                                     "silhouette_json is not valid JSON");
}

// --- Audit log --------------------------------------------------------------------------------

TEST_F(StorageRepositoriesTest, AuditLogAppendsAndPagesInOrder) {
  const AuditEntry first = audit_.Append({0, 10, "alice", "CreatePath", "paths/seam-1", "{}"});
  EXPECT_GT(first.sequence, 0);
  EXPECT_EQ(first.time_us, 10);
  audit_.Append({0, 0, "bob", "DeletePath", "paths/seam-1", ""});
  audit_.Append({0, 0, "alice", "BackupDatabase", "", "copy.db"});

  std::vector<std::string> actions;
  PageRequest request{2, ""};
  do {
    const Page<AuditEntry> page = audit_.List(request);
    for (const AuditEntry& e : page.items) {
      actions.push_back(e.action);
    }
    request.page_token = page.next_page_token;
  } while (!request.page_token.empty());
  EXPECT_THAT(actions, ElementsAre("CreatePath", "DeletePath", "BackupDatabase"));

  const Page<AuditEntry> about_path = audit_.List({}, std::string("paths/seam-1"));
  ASSERT_EQ(about_path.items.size(), 2u);
  EXPECT_EQ(about_path.items[1].actor, "bob");
  EXPECT_GT(about_path.items[1].time_us, 10);

  EXPECT_EQ(ExpectThrows<InvalidArgumentError>(
                [&] {
                  audit_.Append({0, 0, "", "x", "", ""});
                },
                "actor must not be empty")
                .field(),
            "actor");
}

}  // namespace
}  // namespace cellsrv::storage
