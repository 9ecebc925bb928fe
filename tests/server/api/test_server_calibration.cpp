// CalibrationService against the mock cell: the laser plane by ball matching and the tool tip
// by visual servoing, measured against the mock cell's ground truth (SimService and MockCell's
// truth), their gates, the re-check, storage across a restart.
//
// Figures are printed with "[figure]" so that a run shows what was measured.

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <random>

#include <gtest/gtest.h>

#include "cell/v1/calibration_service.grpc.pb.h"
#include "cellsrv/calibration/ball_matching.h"
#include "cellsrv/vision/overhead_calibration.h"
#include "mock_cell_fixture.h"

namespace cellsrv::api::testing {
namespace {

using calibration::BallSweep;

double AngleDeg(const Eigen::Matrix3d& a, const Eigen::Matrix3d& b) {
  return RadToDeg(Eigen::AngleAxisd(a.transpose() * b).angle());
}

class CalibrationTest : public MockCellApiTest {
 protected:
  CalibrationTest() : MockCellApiTest(28, 10.0) {
    // The procedures are long and the machine may be busy: a heartbeat late by the default
    // 200 ms must not end them (test_deadman tests the deadman itself).
    options_.lease.timeout = std::chrono::seconds(5);
  }

  void SetUp() override {
    MockCellApiTest::SetUp();
    calibration_stub_ = cell::v1::CalibrationService::NewStub(channel_);
  }

  CommandContext Command() const { return {lease_->lease_id(), false}; }

  // Waits for an operation for up to `seconds` of wall time.
  cell::v1::Operation WaitLong(const std::string& name, int seconds = 1200) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
    for (;;) {
      grpc::ClientContext context;
      cell::v1::WaitOperationRequest request;
      request.set_name(name);
      request.mutable_timeout()->set_seconds(30);
      cell::v1::WaitOperationResponse response;
      const grpc::Status status = ops_stub_->WaitOperation(&context, request, &response);
      EXPECT_TRUE(status.ok()) << status.error_message();
      if (!status.ok() || response.operation().done() ||
          std::chrono::steady_clock::now() > deadline) {
        return response.operation();
      }
    }
  }

  // Starts CalibrateLaser through the API and waits for it.
  cell::v1::Operation CalibrateLaser(const cell::v1::CalibrateLaserRequest& request) {
    grpc::ClientContext context;
    Lease(context);
    cell::v1::CalibrateLaserResponse response;
    const grpc::Status status = calibration_stub_->CalibrateLaser(&context, request, &response);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return WaitLong(response.operation().name());
  }

  cell::v1::Operation CalibrateTool(const cell::v1::CalibrateToolRequest& request) {
    grpc::ClientContext context;
    Lease(context);
    cell::v1::CalibrateToolResponse response;
    const grpc::Status status = calibration_stub_->CalibrateTool(&context, request, &response);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return WaitLong(response.operation().name());
  }

  cell::v1::VerifyCalibrationResult Verify(cell::v1::CalibrationKind kind) {
    grpc::ClientContext context;
    Lease(context);
    cell::v1::VerifyCalibrationRequest request;
    request.set_kind(kind);
    cell::v1::VerifyCalibrationResponse response;
    const grpc::Status status = calibration_stub_->VerifyCalibration(&context, request, &response);
    EXPECT_TRUE(status.ok()) << status.error_message();
    const cell::v1::Operation op = WaitLong(response.operation().name());
    EXPECT_TRUE(op.has_response()) << op.error().message();
    cell::v1::VerifyCalibrationResult result;
    op.response().UnpackTo(&result);
    return result;
  }

  // The core's result of a finished operation (with the sweeps' data, which the wire leaves
  // out).
  template <typename T>
  T CoreResult(const std::string& operation_name) {
    const std::string id = operation_name.substr(std::string("operations/").size());
    return std::any_cast<T>(*cell_->operations().Get(id).response);
  }

  std::vector<cell::v1::Calibration> ListCalibrations() {
    grpc::ClientContext context;
    cell::v1::ListCalibrationsRequest request;
    cell::v1::ListCalibrationsResponse response;
    EXPECT_TRUE(calibration_stub_->ListCalibrations(&context, request, &response).ok());
    return {response.calibrations().begin(), response.calibrations().end()};
  }

  // Waits `seconds` of cell time.
  void WaitCell(double seconds) {
    const CellTime until = cell_->now() + SecondsToDuration(seconds);
    while (cell_->now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }

  // One sweep over the ball at laser orientation `R_laser`, planned with the mounting `X`: the
  // robot's move_to and scan operations, the profiles from the paired scans.
  BallSweep SweepBall(const Eigen::Matrix3d& R_laser, const Eigen::Vector3d& ball,
                      const Eigen::Isometry3d& X) {
    const auto flange = [&](double x) {
      Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
      T.linear() = R_laser;
      T.translation() = ball - R_laser * Eigen::Vector3d(x, 0.0, 107.0);
      return T * X.inverse();
    };
    const Eigen::Isometry3d tool = mock_->robot().tool().ToIsometry();
    MoveRequest move;
    move.target = Pose::FromIsometry(flange(17.0) * tool);
    const auto moving = cell_->StartMoveTo(move, Command());
    cell_->operations().WaitDone(moving.id,
                                 std::chrono::steady_clock::now() + std::chrono::minutes(2));
    WaitCell(1.5);
    auto reader = cell_->paired_scans().OpenReader();
    ScanRequest scan;
    scan.T_base_tool = Pose::FromIsometry(flange(-17.0) * tool);
    scan.speed_mm_per_s = 10.0;
    scan.rate_hz = 500.0;
    const auto op = cell_->StartScan(scan, Command());
    const auto done = cell_->operations().WaitDone(
        op.id, std::chrono::steady_clock::now() + std::chrono::minutes(2));
    EXPECT_FALSE(done.error.has_value()) << done.error->message;
    const auto result = std::any_cast<ScanResult>(*done.response);
    BallSweep sweep;
    std::uint64_t last = 0;
    while (last < result.last_sequence) {
      for (const ScanSample& s :
           reader.Read(4096, std::chrono::steady_clock::now() + std::chrono::milliseconds(50))) {
        last = s.profile.sequence;
        if (!s.pose || s.profile.sequence < result.first_sequence) continue;
        calibration::SweepProfile p;
        p.sequence = s.profile.sequence;
        p.T_base_wrist = s.pose->T_base_wrist.ToIsometry();
        for (std::size_t i = 0; i < s.profile.size(); ++i) {
          if (s.profile.valid[i]) p.points_yz_mm.push_back(s.profile.points_mm[i]);
        }
        sweep.profiles.push_back(std::move(p));
      }
    }
    return sweep;
  }

  // The same sweeps with every latched pose replaced by the physical flange at its trigger.
  std::vector<BallSweep> WithTrueFlange(const std::vector<LaserSweepRecord>& records) {
    std::vector<BallSweep> out;
    for (const LaserSweepRecord& r : records) {
      BallSweep sweep = r.sweep;
      for (auto& p : sweep.profiles) {
        const auto truth = mock_->Truth().T_base_wrist_at_trigger(p.sequence);
        EXPECT_TRUE(truth.has_value()) << p.sequence;
        if (truth) p.T_base_wrist = *truth;
      }
      out.push_back(std::move(sweep));
    }
    return out;
  }

  std::unique_ptr<cell::v1::CalibrationService::Stub> calibration_stub_;
};

// --- The laser plane. ---

class LaserCalibrationErrorsOffTest : public CalibrationTest {
 protected:
  void ConfigureMock(sim::MockCellConfig& config) override {
    KinematicErrorsOff(config);
    config.robot.repeatability.rp_mm = 0.0;
  }
};

TEST_F(LaserCalibrationErrorsOffTest, MatchesTheTrueMountingAndSurvivesARestart) {
  database_path_ = (std::filesystem::temp_directory_path() /
                    ("cellsrv-calibration-" + std::to_string(::getpid()) + ".sqlite3"))
                       .string();
  std::filesystem::remove(database_path_);
  RestartCell();
  calibration_stub_ = cell::v1::CalibrationService::NewStub(channel_);

  const cell::v1::Operation op = CalibrateLaser({});
  ASSERT_TRUE(op.has_response()) << op.error().message();
  cell::v1::CalibrateLaserResult result;
  ASSERT_TRUE(op.response().UnpackTo(&result));
  const Eigen::Isometry3d X = FromWire(result.calibration().wrist_pose());
  const Eigen::Isometry3d truth = mock_->Truth().T_wrist_laser();
  const double error_mm = (X.translation() - truth.translation()).norm();
  const double error_deg = AngleDeg(X.rotation(), truth.rotation());
  std::printf("[figure] laser, errors off: %.4f mm, %.5f deg from the truth\n", error_mm,
              error_deg);
  EXPECT_LE(error_mm, 0.02);
  EXPECT_LE(error_deg, 0.01);
  EXPECT_TRUE(result.calibration().active());
  EXPECT_EQ(result.calibration().produced_by(), op.name());
  EXPECT_FALSE(result.calibration().inputs().empty());
  EXPECT_GE(result.calibration().figures_size(), 10);
  EXPECT_GE(result.calibration().poses_size(), 10);
  EXPECT_EQ(result.calibration().covariance().values_size(), 36);

  // A restart: the calibration is stored and active again, and names what made it.
  RestartCell();
  calibration_stub_ = cell::v1::CalibrationService::NewStub(channel_);
  const auto listed = ListCalibrations();
  ASSERT_EQ(listed.size(), 1U);
  EXPECT_EQ(listed[0].name(), result.calibration().name());
  EXPECT_TRUE(listed[0].active());
  EXPECT_EQ(listed[0].produced_by(), op.name());
  EXPECT_EQ(listed[0].inputs(), result.calibration().inputs());
  EXPECT_TRUE(FromWire(listed[0].wrist_pose()).isApprox(X, 1e-9));
  TearDown();
  std::filesystem::remove(database_path_);
}

class LaserCalibrationTest : public CalibrationTest {};

TEST_F(LaserCalibrationTest, DefaultErrorsReportTheArmsPartAndTheBallStaysPut) {
  const cell::v1::Operation op = CalibrateLaser({});
  ASSERT_TRUE(op.has_response()) << op.error().message();
  const auto core = CoreResult<LaserCalibrationResult>(op.name());
  const Eigen::Isometry3d X = core.solution.T_wrist_laser;
  const Eigen::Isometry3d truth = mock_->Truth().T_wrist_laser();
  // The same sweeps solved with the physical flange poses: what is left is the method's own
  // error; the difference to the real solution is the arm's.
  const auto armless = calibration::SolveBallMatching(
      WithTrueFlange(core.sweeps), core.initial_T_wrist_laser, calibration::BallMatchingSettings{});
  ASSERT_TRUE(armless.ok) << armless.failure_message;
  const Eigen::Isometry3d& Y = armless.T_wrist_laser;
  const double error_mm = (X.translation() - truth.translation()).norm();
  const double error_deg = AngleDeg(X.rotation(), truth.rotation());
  const double arm_mm = (X.translation() - Y.translation()).norm();
  const double arm_deg = AngleDeg(X.rotation(), Y.rotation());
  const double method_mm = (Y.translation() - truth.translation()).norm();
  const double method_deg = AngleDeg(Y.rotation(), truth.rotation());
  std::printf(
      "[figure] laser, default errors: %.4f mm, %.4f deg from the truth; the arm's part %.4f "
      "mm, %.4f deg; with the true flange poses %.4f mm, %.5f deg\n",
      error_mm, error_deg, arm_mm, arm_deg, method_mm, method_deg);
  EXPECT_LE(method_mm, 0.02);
  EXPECT_LE(method_deg, 0.01);
  EXPECT_TRUE(core.solution.orientation_converged);

  // The ball from 10 new orientations, each within 15 degrees of one the calibration used.
  std::mt19937_64 rng(9);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  const std::vector<Eigen::Matrix3d> headings{
      ReferenceFlangeOrientation(),
      Eigen::AngleAxisd(DegToRad(90.0), Eigen::Vector3d::UnitZ()) * ReferenceFlangeOrientation(),
      Eigen::AngleAxisd(DegToRad(-45.0), Eigen::Vector3d::UnitZ()) * ReferenceFlangeOrientation()};
  const Eigen::Vector3d ball = core.solution.ball_centre_base_mm;
  std::vector<Eigen::Vector3d> with_estimate;
  std::vector<Eigen::Vector3d> with_truth;
  for (int i = 0; i < 10; ++i) {
    Eigen::Vector3d axis(uniform(rng), uniform(rng), uniform(rng));
    axis.normalize();
    const double angle = DegToRad(15.0) * std::abs(uniform(rng));
    const Eigen::Matrix3d R = Eigen::AngleAxisd(angle, axis).toRotationMatrix() *
                              headings[static_cast<std::size_t>(i) % 3];
    const BallSweep sweep = SweepBall(R, ball, X);
    const auto a = calibration::MeasureBallCentre(sweep, X, {});
    const auto b = calibration::MeasureBallCentre(sweep, truth, {});
    ASSERT_TRUE(a.ok() && b.ok()) << a.failure_message << b.failure_message;
    with_estimate.push_back(a.centre_mm);
    with_truth.push_back(b.centre_mm);
  }
  const auto spread = [](const std::vector<Eigen::Vector3d>& c) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& p : c) mean += p;
    mean /= static_cast<double>(c.size());
    double worst = 0.0;
    for (const auto& p : c) worst = std::max(worst, (p - mean).norm());
    return worst;
  };
  const double spread_estimate = spread(with_estimate);
  const double spread_truth = spread(with_truth);
  std::printf(
      "[figure] ball centre from 10 new orientations: spread %.4f mm with the calibration, "
      "%.4f mm with the true mounting (the arm's own), difference %.4f mm\n",
      spread_estimate, spread_truth, spread_estimate - spread_truth);
  EXPECT_LE(spread_estimate - spread_truth, 0.05);

  // The re-check: the calibration holds.
  const auto verify = Verify(cell::v1::CALIBRATION_KIND_LASER);
  std::printf("[figure] laser re-check: %s\n", verify.summary().c_str());
  EXPECT_TRUE(verify.holds()) << verify.summary();
}

TEST_F(LaserCalibrationTest, ConvergesFromFiveDegreesAndTenMillimetresOff) {
  cell::v1::CalibrateLaserRequest request;
  const Eigen::Vector3d ball =
      mock_->Truth().ball_center_world_mm() + Eigen::Vector3d(6.0, -6.0, 5.3);
  *request.mutable_ball_center_mm() = ToProtoVector(ball);
  const Eigen::Isometry3d drawing = options_.calibration.laser_drawing.ToIsometry();
  Eigen::Isometry3d start = drawing;
  start.linear() = (Eigen::AngleAxisd(DegToRad(5.0), Eigen::Vector3d::UnitZ()) *
                    Eigen::AngleAxisd(DegToRad(5.0), Eigen::Vector3d::UnitY()) *
                    Eigen::AngleAxisd(DegToRad(5.0), Eigen::Vector3d::UnitX()))
                       .toRotationMatrix() *
                   drawing.rotation();
  *request.mutable_initial_wrist_laser_pose() = ToWire(start);
  const cell::v1::Operation op = CalibrateLaser(request);
  ASSERT_TRUE(op.has_response()) << op.error().message();
  const auto core = CoreResult<LaserCalibrationResult>(op.name());
  const Eigen::Isometry3d truth = mock_->Truth().T_wrist_laser();
  const Eigen::Isometry3d& X = core.solution.T_wrist_laser;
  // As in the default case, the sweeps solved with the physical flange poses isolate the
  // method: it must have converged to the truth, not to a local minimum.
  const auto armless = calibration::SolveBallMatching(
      WithTrueFlange(core.sweeps), core.initial_T_wrist_laser, calibration::BallMatchingSettings{});
  ASSERT_TRUE(armless.ok) << armless.failure_message;
  const Eigen::Isometry3d& Y = armless.T_wrist_laser;
  std::printf(
      "[figure] laser from 5 deg and 10 mm off: %d iterations, re-planned after %.2f deg; %.4f "
      "mm, %.4f deg from the truth; with the true flange poses %.4f mm, %.5f deg\n",
      core.solution.orientation_iterations, core.replanned_after_deg,
      (X.translation() - truth.translation()).norm(), AngleDeg(X.rotation(), truth.rotation()),
      (Y.translation() - truth.translation()).norm(), AngleDeg(Y.rotation(), truth.rotation()));
  EXPECT_TRUE(core.solution.orientation_converged);
  EXPECT_GT(core.replanned_after_deg, 5.0);
  EXPECT_LE((Y.translation() - truth.translation()).norm(), 0.02);
  EXPECT_LE(AngleDeg(Y.rotation(), truth.rotation()), 0.01);
}

TEST_F(LaserCalibrationTest, GatesEndWithTheReasonAndStoreNothing) {
  // The ball 60 mm from where it is said to be: not in the laser's view.
  {
    cell::v1::CalibrateLaserRequest request;
    *request.mutable_ball_center_mm() =
        ToProtoVector(mock_->Truth().ball_center_world_mm() + Eigen::Vector3d(0.0, 60.0, 0.0));
    const cell::v1::Operation op = CalibrateLaser(request);
    ASSERT_TRUE(op.has_error());
    EXPECT_EQ(op.error().code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_NE(op.error().message().find("no 25.4 mm ball"), std::string::npos)
        << op.error().message();
  }
  // Fewer places in the field of view than the method needs: refused before any motion.
  {
    const cell::v1::RobotState before = State();
    cell::v1::CalibrateLaserRequest request;
    request.set_field_positions(2);
    grpc::ClientContext context;
    Lease(context);
    cell::v1::CalibrateLaserResponse response;
    const grpc::Status status = calibration_stub_->CalibrateLaser(&context, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_EQ(ReasonAndField(status).second, "field_positions");
    EXPECT_EQ(State().motion_id(), before.motion_id());
  }
  // Without the lease.
  {
    grpc::ClientContext context;
    cell::v1::CalibrateLaserResponse response;
    const grpc::Status status = calibration_stub_->CalibrateLaser(&context, {}, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_EQ(ReasonAndField(status).first, "LEASE_REQUIRED");
  }
  // The scanner's cable pulled in the middle of a sweep.
  {
    grpc::ClientContext context;
    Lease(context);
    cell::v1::CalibrateLaserResponse response;
    ASSERT_TRUE(calibration_stub_->CalibrateLaser(&context, {}, &response).ok());
    // Wait until the second sweep runs.
    for (;;) {
      const auto op = cell_->operations().Get(
          response.operation().name().substr(std::string("operations/").size()));
      if (op.done || op.stage.rfind("orientation sweep", 0) == 0) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    WaitCell(4.0);
    std::printf("injecting the fault at stage '%s'\n",
                cell_->operations()
                    .Get(response.operation().name().substr(std::string("operations/").size()))
                    .stage.c_str());
    grpc::ClientContext fault_context;
    cell::v1::InjectScannerFaultRequest fault;
    fault.set_fault(cell::v1::SCANNER_FAULT_DISCONNECT);
    cell::v1::InjectScannerFaultResponse fault_response;
    ASSERT_TRUE(sim_stub_->InjectScannerFault(&fault_context, fault, &fault_response).ok());
    const cell::v1::Operation op = WaitLong(response.operation().name());
    ASSERT_TRUE(op.has_error());
    EXPECT_EQ(op.error().code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_NE(op.error().message().find("scanner"), std::string::npos) << op.error().message();
  }
  EXPECT_TRUE(ListCalibrations().empty());
}

// --- The tool tip. ---

class ToolCalibrationErrorsOffTest : public LaserCalibrationErrorsOffTest {};

TEST_F(ToolCalibrationErrorsOffTest, MatchesTheTrueTip) {
  const cell::v1::Operation op = CalibrateTool({});
  ASSERT_TRUE(op.has_response()) << op.error().message();
  cell::v1::CalibrateToolResult result;
  ASSERT_TRUE(op.response().UnpackTo(&result));
  const Eigen::Vector3d tip = FromWire(result.calibration().wrist_pose()).translation();
  const Eigen::Vector3d truth = mock_->Truth().T_wrist_tool().translation();
  std::printf("[figure] tool, errors off: tip %.4f mm from the truth, rms residual %.4f mm\n",
              (tip - truth).norm(), result.calibration().rms_residual_mm());
  EXPECT_LE((tip - truth).norm(), 0.05);
  // Active: the controller's tool is the new one.
  EXPECT_TRUE(mock_->robot().tool().ToIsometry().isApprox(
      FromWire(result.calibration().wrist_pose()), 1e-12));
}

class ToolCalibrationTest : public CalibrationTest {};

TEST_F(ToolCalibrationTest, DefaultErrorsKeepTheTipOnOnePointAndTheRecheckSeesACrash) {
  const cell::v1::Operation op = CalibrateTool({});
  ASSERT_TRUE(op.has_response()) << op.error().message();
  const auto core = CoreResult<ToolCalibrationResult>(op.name());
  const Eigen::Isometry3d tool = core.calibration.T_wrist_x->ToIsometry();
  const Eigen::Isometry3d truth = mock_->Truth().T_wrist_tool();
  std::printf(
      "[figure] tool, default errors: tip %.4f mm from the truth, rms residual %.4f mm, "
      "max %.4f mm, condition %.1f\n",
      (tool.translation() - truth.translation()).norm(), core.fit.rms_residual_mm,
      core.fit.max_residual_mm, core.fit.condition_number);

  // The true tip sent with the new tool (and with the true tool) to one point from 10 new
  // orientations, each within 15 degrees of the reference.
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> uniform(-1.0, 1.0);
  const Eigen::Vector3d point = core.fit.point_base_mm;
  std::vector<Eigen::Vector3d> with_estimate;
  std::vector<Eigen::Vector3d> with_truth;
  for (int i = 0; i < 10; ++i) {
    Eigen::Vector3d axis(uniform(rng), uniform(rng), uniform(rng));
    axis.normalize();
    const Eigen::Matrix3d R = Eigen::AngleAxisd(DegToRad(15.0) * std::abs(uniform(rng)), axis) *
                              ReferenceFlangeOrientation();
    for (const auto& [T_wrist_tool, out] :
         {std::pair{tool, &with_estimate}, std::pair{truth, &with_truth}}) {
      Eigen::Isometry3d flange = Eigen::Isometry3d::Identity();
      flange.linear() = R;
      flange.translation() = point - R * T_wrist_tool.translation();
      MoveRequest move;
      move.target = Pose::FromIsometry(flange * mock_->robot().tool().ToIsometry());
      const auto moving = cell_->StartMoveTo(move, Command());
      cell_->operations().WaitDone(moving.id,
                                   std::chrono::steady_clock::now() + std::chrono::minutes(2));
      WaitCell(1.5);
      out->push_back(mock_->robot().Truth().T_base_tool().position_mm);
    }
  }
  const auto spread = [](const std::vector<Eigen::Vector3d>& c) {
    Eigen::Vector3d mean = Eigen::Vector3d::Zero();
    for (const auto& p : c) mean += p;
    mean /= static_cast<double>(c.size());
    double worst = 0.0;
    for (const auto& p : c) worst = std::max(worst, (p - mean).norm());
    return worst;
  };
  std::printf(
      "[figure] true tip at one point from 10 orientations: spread %.4f mm with the new "
      "tool, %.4f mm with the true tool\n",
      spread(with_estimate), spread(with_truth));
  EXPECT_LE(spread(with_estimate) - spread(with_truth), 0.1);

  // A tool crash bends the tool by a further 0.3 mm: the re-check measures it.
  grpc::ClientContext crash_context;
  cell::v1::CrashToolRequest crash;
  crash.mutable_tip_offset_mm()->set_x_mm(0.3 * std::cos(0.7));
  crash.mutable_tip_offset_mm()->set_y_mm(0.3 * std::sin(0.7));
  cell::v1::CrashToolResponse crashed;
  ASSERT_TRUE(sim_stub_->CrashTool(&crash_context, crash, &crashed).ok());
  // The drift the re-check is to measure is what moved since the calibration: the crash.
  const Eigen::Vector3d moved = FromWire(crashed.true_wrist_tool_pose()).translation() -
                                FromWire(crashed.previous_true_wrist_tool_pose()).translation();
  const Eigen::Vector3d off = mock_->Truth().T_wrist_tool().translation() - tool.translation();
  const auto verify = Verify(cell::v1::CALIBRATION_KIND_TOOL);
  std::printf(
      "[figure] tool re-check after a crash of %.4f mm: measured %.4f mm (the new tool "
      "is now %.4f mm from the true one) (%s)\n",
      moved.norm(), verify.drift_mm(), off.norm(), verify.summary().c_str());
  EXPECT_FALSE(verify.holds());
  EXPECT_NEAR(verify.drift_mm(), moved.norm(), 0.05);
}

TEST_F(ToolCalibrationTest, ToolOutOfOneCameraEndsWithTheReason) {
  cell::v1::CalibrateToolRequest request;
  // 60 mm towards tool_b: out of tool_a's field.
  *request.mutable_station_mm() =
      ToProtoVector(options_.calibration.tool_station_mm + Eigen::Vector3d(0.0, 90.0, 0.0));
  const cell::v1::Operation op = CalibrateTool(request);
  ASSERT_TRUE(op.has_error());
  EXPECT_EQ(op.error().code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(op.error().message().find("not visible in camera"), std::string::npos)
      << op.error().message();
  EXPECT_TRUE(ListCalibrations().empty());
}

// --- The overhead camera. ---

class OverheadCalibrationTest : public CalibrationTest {
 protected:
  cell::v1::Operation StartOverhead(const cell::v1::CalibrateOverheadCameraRequest& request,
                                    grpc::Status* status) {
    grpc::ClientContext context;
    Lease(context);
    cell::v1::CalibrateOverheadCameraResponse response;
    *status = calibration_stub_->CalibrateOverheadCamera(&context, request, &response);
    return response.operation();
  }

  // Where the true ray of `pixel` meets the table (z = 0 in base), in base.
  Eigen::Vector2d TrueTablePoint(const Eigen::Vector2d& pixel) const {
    const Eigen::Isometry3d T_base_camera =
        mock_->Truth().T_world_base().inverse() * mock_->Truth().T_world_camera("overhead");
    const Eigen::Vector3d ray =
        T_base_camera.linear() * mock_->Truth().camera_intrinsics("overhead").Unproject(pixel);
    const Eigen::Vector3d eye = T_base_camera.translation();
    return (eye + (-eye.z() / ray.z()) * ray).head<2>();
  }
};

TEST_F(OverheadCalibrationTest, NeedsAToolCalibration) {
  grpc::Status status;
  StartOverhead({}, &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_NE(status.error_message().find("calibrate the tool"), std::string::npos)
      << status.error_message();
}

TEST_F(OverheadCalibrationTest, MapsTheTableFromPixelsAndACancelStoresNothing) {
  const cell::v1::Operation tool = CalibrateTool({});
  ASSERT_TRUE(tool.has_response()) << tool.error().message();

  // A cancelled calibration stores nothing.
  grpc::Status status;
  const cell::v1::Operation started = StartOverhead({}, &status);
  ASSERT_TRUE(status.ok()) << status.error_message();
  for (;;) {
    const auto op =
        cell_->operations().Get(started.name().substr(std::string("operations/").size()));
    if (op.progress_percent >= 10.0 || op.done) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  {
    grpc::ClientContext context;
    Lease(context);
    cell::v1::CancelOperationRequest cancel;
    cancel.set_name(started.name());
    cell::v1::CancelOperationResponse cancelled;
    ASSERT_TRUE(ops_stub_->CancelOperation(&context, cancel, &cancelled).ok());
  }
  const cell::v1::Operation ended = WaitLong(started.name());
  ASSERT_TRUE(ended.has_error());
  EXPECT_EQ(ended.error().code(), grpc::StatusCode::CANCELLED);
  EXPECT_EQ(ListCalibrations().size(), 1u);  // the tool's

  const cell::v1::Operation op = WaitLong(StartOverhead({}, &status).name());
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_TRUE(op.has_response()) << op.error().message();
  cell::v1::CalibrateOverheadCameraResult result;
  ASSERT_TRUE(op.response().UnpackTo(&result));
  EXPECT_TRUE(result.calibration().active());
  EXPECT_EQ(result.calibration().kind(), cell::v1::CALIBRATION_KIND_OVERHEAD_CAMERA);
  int refused = 0;
  for (const auto& p : result.presentations()) refused += p.detected() ? 0 : 1;
  std::printf(
      "[figure] overhead: %d presentations, %d detected (%d refused), %d inliers, residual "
      "RMS %.3f px, %.3f mm (max %.3f mm)\n",
      result.presentations_size(), result.detected(), refused, result.inliers(),
      result.rms_residual_px(), result.rms_residual_mm(), result.max_residual_mm());
  EXPECT_GE(result.detected(), 60);

  // The stored model, read back as a client would, against the true camera: table points on a
  // 40 px grid, over the plan area the presentations covered and where parts are placed.
  grpc::ClientContext context;
  cell::v1::GetCalibrationRequest get;
  get.set_name(result.calibration().name());
  cell::v1::GetCalibrationResponse got;
  ASSERT_TRUE(calibration_stub_->GetCalibration(&context, get, &got).ok());
  const std::string& blob = got.calibration().camera_parameters();
  const auto model = vision::OverheadCameraModel::Deserialize(
      {reinterpret_cast<const std::uint8_t*>(blob.data()), blob.size()});
  Eigen::AlignedBox2d covered;
  for (const auto& p : result.presentations()) {
    if (p.detected()) covered.extend(Eigen::Vector2d(p.tip_mm().x_mm(), p.tip_mm().y_mm()));
  }
  struct Errors {
    int n = 0;
    double sum = 0.0;
    double max = 0.0;
    void Add(double e) {
      ++n;
      sum += e * e;
      max = std::max(max, e);
    }
    double rms() const { return n == 0 ? 0.0 : std::sqrt(sum / n); }
  } view, parts;
  for (double v = 12.0; v < 1024.0; v += 40.0) {
    for (double u = 20.0; u < 1280.0; u += 40.0) {
      const Eigen::Vector2d pixel(u, v);
      const Eigen::Vector2d truth = TrueTablePoint(pixel);
      const double e = (model.PixelToTable(pixel) - truth).norm();
      if (covered.contains(truth)) view.Add(e);
      // Parts sit around (450, 0) and are some 300 x 200 mm in plan.
      if (std::abs(truth.x() - 450.0) <= 190.0 && std::abs(truth.y()) <= 140.0) parts.Add(e);
    }
  }
  std::printf(
      "[figure] overhead pixel -> table vs the truth: where parts go %d points, RMS %.3f mm, "
      "max %.3f mm; over the calibrated view %d points, RMS %.3f mm, max %.3f mm\n",
      parts.n, parts.rms(), parts.max, view.n, view.rms(), view.max);
  ASSERT_GT(parts.n, 100);
  ASSERT_GT(view.n, 200);
  // The arm's error under the presented tips is the floor, with the tool calibration's share of
  // it (made beside the ball, docs/calibration.md): 0.57 mm RMS where parts go on seed 28.
  EXPECT_LT(parts.rms(), 0.65);
  EXPECT_LT(view.rms(), 0.65);
  EXPECT_LT(parts.max, 0.8);
}

}  // namespace
}  // namespace cellsrv::api::testing
