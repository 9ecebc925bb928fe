// ExecutionService against the mock cell with its default errors (the arm's kinematic errors the
// controller does not know, repeatability, servo lag and vibration; the laser's and the tool's
// mounting errors): the laser calibrated by ball matching and the tool with the two cameras, a
// fillet edge model, a coarse path taught automatically and a fine path from it; then the fine
// path executed with the calibrated tool, and the CAD baseline (the true feature curve at the
// part's true pose, in ideal coordinates) with the calibrated tool and with the tool's drawing.
// The true tracking error is the true tool tip (the arm's physical flange at every profile's
// trigger, through the physical tool) against the true feature curve; the measured one is the
// server's own (the laser's view of the feature, nominal coordinates).
//
// Figures are printed with "[figure]".

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>

#include <gtest/gtest.h>

#include "cell/v1/execution_service.grpc.pb.h"
#include "cellsrv/storage/run_repository.h"
#include "cellsrv/teaching/coarse_path.h"
#include "mock_cell_fixture.h"

namespace cellsrv::api::testing {
namespace {

namespace v1 = cell::v1;

// Distance of `p` from a dense polyline.
double DistanceToPolyline(const std::vector<Eigen::Vector3d>& line, const Eigen::Vector3d& p) {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i + 1 < line.size(); ++i) {
    const Eigen::Vector3d ab = line[i + 1] - line[i];
    const double t = std::clamp((p - line[i]).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
    best = std::min(best, (line[i] + t * ab - p).norm());
  }
  return best;
}

struct Figures {
  double true_rms_mm = 0.0;
  double true_max_mm = 0.0;
  double measured_rms_mm = 0.0;
  double agreement_rms_mm = 0.0;  // measured minus true, over the measured samples
  std::size_t true_count = 0;
};

class ExecutionTest : public MockCellApiTest {
 protected:
  ExecutionTest() : MockCellApiTest(28, 10.0) { options_.lease.timeout = std::chrono::seconds(5); }

  void SetUp() override {
    MockCellApiTest::SetUp();
    execution_stub_ = v1::ExecutionService::NewStub(channel_);
  }

  CommandContext Command() const { return {lease_->lease_id(), false}; }

  void WaitOk(const OperationSnapshot& started, int minutes = 20) {
    const auto done = cell_->operations().WaitDone(
        started.id, std::chrono::steady_clock::now() + std::chrono::minutes(minutes));
    ASSERT_TRUE(done.done);
    ASSERT_FALSE(done.error.has_value()) << done.error->message;
  }

  // The true feature curve in base.
  std::vector<Eigen::Vector3d> TrueCurve() const {
    const Eigen::Isometry3d T_base_world = mock_->Truth().T_world_base().inverse();
    const std::vector<std::vector<Eigen::Vector3d>> curves = mock_->Truth().feature_curves_world();
    std::vector<Eigen::Vector3d> out;
    for (const Eigen::Vector3d& p : curves.front()) {
      out.push_back(T_base_world * p);
    }
    return out;
  }

  // Calibrations, edge model, coarse path "edge" and fine path "edge-fine".
  void TeachThePart() {
    WaitOk(cell_->StartCalibrateLaser({}, Command()));
    WaitOk(cell_->StartCalibrateTool({}, Command()));
    const auto laser = cell_->WithDatabase([](storage::Database& db) {
      return storage::CalibrationRepository(db).GetActive(storage::CalibrationKind::kLaser);
    });
    const Eigen::Isometry3d T_wrist_laser = laser.T_wrist_x->ToIsometry();
    const auto tool = cell_->WithDatabase([](storage::Database& db) {
      return storage::CalibrationRepository(db).GetActive(storage::CalibrationKind::kTool);
    });
    const Eigen::Vector3d view(0.0, 0.0, 105.0);
    relative_calibration_error_mm_ =
        ((tool.T_wrist_x->position_mm - T_wrist_laser * view) -
         (mock_->Truth().T_wrist_tool().translation() - mock_->Truth().T_wrist_laser() * view))
            .norm();
    std::printf(
        "[figure] calibrations against the true mountings: laser at its view %.4f mm, tool tip "
        "%.4f mm (the drawing's %.4f mm); the tip against the laser's view %.4f mm\n",
        (T_wrist_laser * view - mock_->Truth().T_wrist_laser() * view).norm(),
        (tool.T_wrist_x->position_mm - mock_->Truth().T_wrist_tool().translation()).norm(),
        (cell_->calibration_setup().tool_drawing.position_mm -
         mock_->Truth().T_wrist_tool().translation())
            .norm(),
        relative_calibration_error_mm_);
    // The laser put over the fillet 6 mm along the edge, the model learned from its profile.
    const std::vector<Eigen::Vector3d> curve = TrueCurve();
    const std::size_t i = 60;
    const Eigen::Vector3d p = curve[i];
    const Eigen::Vector3d x = (curve[i + 5] - curve[i - 5]).normalized();
    const sim::FilletedBlock block = sim::MakeFilletedBlock(config_.scene.procedural);
    const Eigen::Isometry3d T_base_part =
        mock_->Truth().T_world_base().inverse() * mock_->Truth().T_world_part();
    const Eigen::Vector3d n = (T_base_part * block.corner_curve_part[i] - p).normalized();
    const Eigen::Isometry3d look = teaching::LaserPoseFor(p, x, n, {0.0, 105.0}, 0.0);
    MoveRequest move;
    move.target =
        Pose::FromIsometry(look * T_wrist_laser.inverse() * mock_->robot().tool().ToIsometry());
    WaitOk(cell_->StartMoveTo(move, Command()));
    const CellTime until = cell_->now() + std::chrono::milliseconds(1500);
    while (cell_->now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    cell_->TriggerProfile(true, Command());
    CreateEdgeModelRequest model;
    model.edge_model_id = "fillet";
    model.type = teaching::EdgeType::kFillet;
    model.region_y_min_mm = -12.0;
    model.region_y_max_mm = 12.0;
    cell_->CreateEdgeModel(model);
    CoarseTeachRequest coarse;
    coarse.path_id = "edge";
    coarse.edge_model_id = "fillet";
    WaitOk(cell_->StartTeachCoarsePath(coarse, Command()));
    FineTeachRequest fine;
    fine.path_id = "edge-fine";
    fine.coarse_path_id = "edge";
    fine.speed_mm_per_s = 10.0;
    fine.rate_hz = 200.0;
    WaitOk(cell_->StartTeachFinePath(fine, Command()));
  }

  // Starts ExecutePath; the operation when done (a refusal as an operation with its error).
  v1::Operation Execute(const v1::ExecutePathRequest& request) {
    grpc::ClientContext context;
    Lease(context);
    v1::ExecutePathResponse response;
    const grpc::Status status = execution_stub_->ExecutePath(&context, request, &response);
    if (!status.ok()) {
      v1::Operation refused;
      refused.set_done(true);
      refused.mutable_error()->set_code(status.error_code());
      refused.mutable_error()->set_message(status.error_message());
      return refused;
    }
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(20);
    for (;;) {
      v1::Operation op = Wait(response.operation().name());
      if (op.done() || std::chrono::steady_clock::now() > deadline) return op;
    }
  }

  v1::Run ExecuteOk(const v1::ExecutePathRequest& request) {
    const v1::Operation op = Execute(request);
    EXPECT_TRUE(op.has_response()) << op.error().message();
    v1::ExecutePathResult result;
    op.response().UnpackTo(&result);
    return result.run();
  }

  // The true error over every profile of the run, and the measured one against it.
  Figures Evaluate(const v1::Run& run, const std::string& name) {
    const std::vector<Eigen::Vector3d> curve = TrueCurve();
    const Eigen::Isometry3d T_wrist_tool = mock_->Truth().T_wrist_tool();
    std::map<std::uint64_t, double> truth;
    Figures f;
    double sum2 = 0.0;
    for (std::uint64_t seq = run.first_profile_sequence(); seq <= run.last_profile_sequence();
         ++seq) {
      const auto flange = mock_->Truth().T_base_wrist_at_trigger(seq);
      if (!flange) continue;
      const double e = DistanceToPolyline(curve, (*flange * T_wrist_tool).translation());
      truth[seq] = e;
      sum2 += e * e;
      f.true_max_mm = std::max(f.true_max_mm, e);
    }
    f.true_count = truth.size();
    f.true_rms_mm = truth.empty() ? 0.0 : std::sqrt(sum2 / static_cast<double>(truth.size()));
    double agree2 = 0.0;
    std::size_t agree_n = 0;
    double worst = 0.0;
    double worst_s = 0.0;
    for (const v1::TrackingErrorSample& s : run.samples()) {
      const auto it = truth.find(s.profile_sequence());
      if (it == truth.end()) continue;
      const double d = s.error_mm() - it->second;
      agree2 += d * d;
      ++agree_n;
      if (std::abs(d) > worst) {
        worst = std::abs(d);
        worst_s = s.s_mm();
      }
    }
    std::printf("[figure] %s: measured - true at most %.4f mm (at %.1f mm)\n", name.c_str(), worst,
                worst_s);
    f.agreement_rms_mm = agree_n ? std::sqrt(agree2 / static_cast<double>(agree_n)) : 0.0;
    f.measured_rms_mm = run.tracking_error().rms_mm();
    std::printf(
        "[figure] %s: %.1f mm at %.0f mm/s; true RMS %.4f mm, max %.4f mm over %zu profiles; "
        "measured RMS %.4f mm, max %.4f mm, %lld samples over %.1f mm; measured - true %.4f mm "
        "RMS\n",
        name.c_str(), run.path_length_mm(), run.speed_mm_per_s(), f.true_rms_mm, f.true_max_mm,
        f.true_count, f.measured_rms_mm, run.tracking_error().max_mm(),
        static_cast<long long>(run.tracking_error().sample_count()),
        run.tracking_error().covered_length_mm(), f.agreement_rms_mm);
    return f;
  }

  // The CAD path: the true feature curve every 0.5 mm, each pose oriented as the fine path's
  // nearest (what a CAD user would give: the feature's frame), in ideal coordinates.
  v1::GivenPath CadPath() {
    const std::vector<Eigen::Vector3d> curve = TrueCurve();
    const std::vector<Pose> fine = cell_->WithDatabase(
        [](storage::Database& db) { return storage::PathRepository(db).LoadPoses("edge-fine"); });
    v1::GivenPath given;
    given.set_label("CAD: the true feature curve at the part's true pose (SimService truth)");
    double since = 0.5;
    for (std::size_t i = 0; i < curve.size(); ++i) {
      if (i > 0) since += (curve[i] - curve[i - 1]).norm();
      if (since < 0.5 && i + 1 < curve.size()) continue;
      since = 0.0;
      const auto nearest = std::min_element(fine.begin(), fine.end(), [&](auto& a, auto& b) {
        return (a.position_mm - curve[i]).norm() < (b.position_mm - curve[i]).norm();
      });
      Eigen::Isometry3d T = nearest->ToIsometry();
      T.translation() = curve[i];
      *given.add_feature_poses() = ToWire(T);
    }
    return given;
  }

  // Runs `path` in `mode` at `speed`; the run as returned.
  v1::Run RunPath(const std::string& run_id, const std::string& path, v1::MotionMode mode,
                  double speed) {
    v1::ExecutePathRequest request;
    request.set_run_id(run_id);
    request.set_path(path);
    request.set_mode(mode);
    request.set_speed_mm_per_s(speed);
    return ExecuteOk(request);
  }

  // The measured error within 0.3 mm of arc of the coarse path's taught points [mm, RMS].
  double ErrorAtTaughtPoints(const v1::Run& run) {
    const std::vector<Pose> coarse = cell_->WithDatabase(
        [](storage::Database& db) { return storage::PathRepository(db).LoadPoses("edge"); });
    std::vector<double> arc{0.0};
    for (std::size_t i = 1; i < coarse.size(); ++i) {
      arc.push_back(arc.back() + (coarse[i].position_mm - coarse[i - 1].position_mm).norm());
    }
    double sum2 = 0.0;
    std::size_t n = 0;
    for (const v1::TrackingErrorSample& s : run.samples()) {
      const bool near = std::any_of(arc.begin(), arc.end(),
                                    [&](double a) { return std::abs(a - s.s_mm()) < 0.3; });
      if (!near) continue;
      sum2 += s.error_mm() * s.error_mm();
      ++n;
    }
    return n ? std::sqrt(sum2 / static_cast<double>(n)) : -1.0;
  }

  std::unique_ptr<v1::ExecutionService::Stub> execution_stub_;
  double relative_calibration_error_mm_ = 0.0;
};

// The arm's kinematic errors off: what is left is the method's own error (calibrations,
// teaching, the servo, repeatability, the laser's noise).
class ExecutionErrorsOffTest : public ExecutionTest {
 protected:
  void ConfigureMock(sim::MockCellConfig& config) override { KinematicErrorsOff(config); }
};

TEST_F(ExecutionTest, TheTaughtPathBeatsTheCadPath) {
  ASSERT_NO_FATAL_FAILURE(TeachThePart());

  const v1::Run fine_run = RunPath("fine-10", "paths/edge-fine", v1::MOTION_MODE_BLENDED, 10.0);
  ASSERT_EQ(fine_run.status(), v1::RUN_STATUS_SUCCEEDED) << fine_run.status_message();
  const Figures fine = Evaluate(fine_run, "fine_10");
  const v1::Run slow_run = RunPath("fine-1", "paths/edge-fine", v1::MOTION_MODE_BLENDED, 1.0);
  const Figures slow = Evaluate(slow_run, "fine_1");
  // Both at the arm's repeatability: at 10 mm/s the servo's lag and the ringing add nothing
  // measurable, so 1 mm/s is not smaller (the bar; docs/execution.md).
  EXPECT_LT(slow.true_rms_mm, 0.03);

  v1::ExecutePathRequest cad;
  cad.set_run_id("cad-10");
  *cad.mutable_given_path() = CadPath();
  cad.set_edge_model("edgeModels/fillet");
  cad.set_speed_mm_per_s(10.0);
  const v1::Run cad_run = ExecuteOk(cad);
  const Figures cad_figures = Evaluate(cad_run, "cad_10");
  v1::ExecutePathRequest drawing = cad;
  drawing.set_run_id("cad-drawing-10");
  drawing.set_tool(v1::TOOL_SOURCE_DRAWING);
  const Figures drawing_figures = Evaluate(ExecuteOk(drawing), "cad_drawing_10");

  // The coarse path through its taught points, stopping at each and blended (the paper's
  // Fig. 8): the measured error at the taught points.
  const v1::Run ptp = RunPath("coarse-ptp-10", "paths/edge", v1::MOTION_MODE_POINT_TO_POINT, 10.0);
  const v1::Run smooth = RunPath("coarse-smooth-10", "paths/edge", v1::MOTION_MODE_BLENDED, 10.0);
  Evaluate(ptp, "coarse_ptp_10");
  Evaluate(smooth, "coarse_smooth_10");
  std::printf(
      "[figure] measured error at the coarse path's taught points: point to point %.4f mm RMS, "
      "blended %.4f mm RMS\n",
      ErrorAtTaughtPoints(ptp), ErrorAtTaughtPoints(smooth));
  std::printf(
      "[figure] fine_10 against cad_10: %.2f times smaller true RMS; the tool tip against the "
      "laser's view in the calibrations %.4f mm\n",
      cad_figures.true_rms_mm / fine.true_rms_mm, relative_calibration_error_mm_);

  // The acceptance bars: within 0.1 mm of the true feature and five times better than the CAD
  // path; the drawing is worse still; the passive measurement agrees with the truth.
  EXPECT_LT(relative_calibration_error_mm_, 0.05);
  EXPECT_LT(fine.true_rms_mm, 0.1);
  EXPECT_GT(cad_figures.true_rms_mm, 5.0 * fine.true_rms_mm);
  EXPECT_LT(cad_figures.true_rms_mm, drawing_figures.true_rms_mm);
  // Not met yet (docs/execution.md): on the bend the laser plane, square to the tool's heading,
  // cuts the feature obliquely 20 mm ahead, which moves the fillet's located point.
  EXPECT_LT(fine.agreement_rms_mm, 0.08);
  EXPECT_LT(fine_run.tracking_error().rms_mm(), 0.1);
  EXPECT_GT(fine_run.tracking_error().covered_length_mm(), 0.8 * fine_run.path_length_mm());
  EXPECT_EQ(ptp.status(), v1::RUN_STATUS_SUCCEEDED) << ptp.status_message();
  EXPECT_EQ(smooth.status(), v1::RUN_STATUS_SUCCEEDED) << smooth.status_message();

  // Stored with its series, listed, filtered by path.
  grpc::ClientContext get_context;
  v1::GetRunRequest get;
  get.set_name("runs/fine-10");
  get.set_include_samples(true);
  v1::GetRunResponse got;
  ASSERT_TRUE(execution_stub_->GetRun(&get_context, get, &got).ok());
  EXPECT_EQ(got.run().samples_size(), fine_run.samples_size());
  EXPECT_EQ(got.run().path(), "paths/edge-fine");
  EXPECT_EQ(got.run().calibrations_size(), 2);
  EXPECT_EQ(got.run().mode(), v1::MOTION_MODE_BLENDED);
  grpc::ClientContext list_context;
  v1::ListRunsResponse listed;
  ASSERT_TRUE(execution_stub_->ListRuns(&list_context, {}, &listed).ok());
  EXPECT_EQ(listed.runs_size(), 6);
  grpc::ClientContext by_path_context;
  v1::ListRunsRequest by_path;
  by_path.set_path("paths/edge");
  ASSERT_TRUE(execution_stub_->ListRuns(&by_path_context, by_path, &listed).ok());
  EXPECT_EQ(listed.runs_size(), 2);
  by_path.set_path("paths/edge-fine");
  grpc::ClientContext by_fine_context;
  ASSERT_TRUE(execution_stub_->ListRuns(&by_fine_context, by_path, &listed).ok());
  EXPECT_EQ(listed.runs_size(), 2);
}

TEST_F(ExecutionErrorsOffTest, TheTaughtPathIsFollowedWithinTheRepeatability) {
  ASSERT_NO_FATAL_FAILURE(TeachThePart());
  const v1::Run fine_run = RunPath("fine-10", "paths/edge-fine", v1::MOTION_MODE_BLENDED, 10.0);
  ASSERT_EQ(fine_run.status(), v1::RUN_STATUS_SUCCEEDED) << fine_run.status_message();
  const Figures fine = Evaluate(fine_run, "errors off, fine_10");
  EXPECT_LT(fine.true_rms_mm, 0.03);
  EXPECT_LT(fine.agreement_rms_mm, 0.05);
  EXPECT_LT(relative_calibration_error_mm_, 0.03);
}

TEST_F(ExecutionTest, APathOutOfReachIsRefusedBeforeAnyMotion) {
  // No calibrations needed for the refusal: the drawing's tool, a given path without a model.
  v1::ExecutePathRequest request;
  request.set_tool(v1::TOOL_SOURCE_DRAWING);
  request.mutable_given_path()->set_label("a path beyond the arm's reach");
  for (int i = 0; i < 20; ++i) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear() = Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX()).matrix();
    T.translation() = Eigen::Vector3d(300.0 + 30.0 * i, 0.0, 50.0);
    *request.mutable_given_path()->add_feature_poses() = ToWire(T);
  }
  const v1::RobotState before = State();
  const v1::Operation op = Execute(request);
  ASSERT_TRUE(op.has_error());
  EXPECT_EQ(op.error().code(), grpc::StatusCode::FAILED_PRECONDITION) << op.error().message();
  EXPECT_NE(op.error().message().find("is out of reach for the tool"), std::string::npos)
      << op.error().message();
  EXPECT_NE(op.error().message().find("nothing moved"), std::string::npos) << op.error().message();
  std::printf("[figure] refused: %s\n", op.error().message().c_str());
  const v1::RobotState after = State();
  for (int j = 0; j < 6; ++j) {
    EXPECT_EQ(before.joint_positions_deg(j), after.joint_positions_deg(j));
  }
  // Bad requests name their field.
  v1::ExecutePathRequest bad = request;
  bad.set_speed_mm_per_s(1000.0);
  const v1::Operation fast = Execute(bad);
  EXPECT_EQ(fast.error().code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(fast.error().message().find("speed_mm_per_s"), std::string::npos);
  bad = request;
  bad.set_mode(static_cast<v1::MotionMode>(7));
  EXPECT_EQ(Execute(bad).error().code(), grpc::StatusCode::INVALID_ARGUMENT);
  bad = request;
  bad.set_localisation("localisations/elsewhere");
  EXPECT_EQ(Execute(bad).error().code(), grpc::StatusCode::INVALID_ARGUMENT);
  grpc::ClientContext list_context;
  v1::ListRunsResponse listed;
  ASSERT_TRUE(execution_stub_->ListRuns(&list_context, {}, &listed).ok());
  EXPECT_EQ(listed.runs_size(), 0);  // nothing stored for a refusal
}

}  // namespace
}  // namespace cellsrv::api::testing
