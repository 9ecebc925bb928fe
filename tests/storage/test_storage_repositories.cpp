// Calibrations, edge models, reference parts, localisations, runs and the audit log: standard
// methods, paging, errors, traceability.

#include <bit>
#include <functional>
#include <limits>
#include <random>
#include <set>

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

  // A run moved by the localisation. Runs name it in runs.localisation_id, which only SQL sets.
  edges_.Create(MakeEdgeModel("edge-1"));
  paths_.Create(MakePath("seam-1", "edge-1"), CurvePoses(7, 10));
  storage::Run run;
  run.id = "run-1";
  run.path_id = "seam-1";
  run.produced_by = "operations/execute-run-1";
  runs_.Create(run, {});
  ExpectThrows<DatabaseError>(
      [&] { db_->Execute("UPDATE runs SET localisation_id = 'loc-9' WHERE id = 'run-1'"); },
      "FOREIGN KEY constraint failed");
  db_->Execute("UPDATE runs SET localisation_id = 'loc-1' WHERE id = 'run-1'");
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
