// Robot motion through the real services over a gRPC channel against the mock cell: validation
// before motion, MoveTo as an operation, arbitration, stops, the state stream, and the
// simulation API (ground truth, faults, clock).

#include <cmath>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operations_service.grpc.pb.h"
#include "cell/v1/robot_service.grpc.pb.h"
#include "cell/v1/sensor_service.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "cellsrv/api/server.h"
#include "cellsrv/drivers/sim/mock_cell.h"
#include "cellsrv/mock/mock_hardware.h"
#include "cellsrv/storage/database.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "mock_cell_fixture.h"

namespace cellsrv::api {
namespace {

using testing::FromWire;
using ::testing::HasSubstr;
using testing::ReasonAndField;
using testing::ToWire;
namespace v1 = cell::v1;

double Distance(const v1::Pose& a, const v1::Pose& b) {
  return std::hypot(a.position().x_mm() - b.position().x_mm(),
                    a.position().y_mm() - b.position().y_mm(),
                    a.position().z_mm() - b.position().z_mm());
}

class RobotApiTest : public testing::MockCellApiTest {
 protected:
  // Simulated time runs 20 times faster than real time, so moves take little wall time.
  RobotApiTest() : MockCellApiTest(/*seed=*/7, /*real_time_factor=*/20.0) {}

  grpc::Status MoveTo(const v1::MoveToRequest& request, v1::MoveToResponse* response) {
    grpc::ClientContext context;
    Lease(context);
    return robot_stub_->MoveTo(&context, request, response);
  }

  // A linear move of the tool by (dx, dy, dz) mm from where it is.
  v1::MoveToRequest LinearBy(double dx, double dy, double dz, double speed_mm_per_s) {
    v1::MoveToRequest request;
    *request.mutable_base_tool_pose() = State().base_tool_pose();
    auto* p = request.mutable_base_tool_pose()->mutable_position();
    p->set_x_mm(p->x_mm() + dx);
    p->set_y_mm(p->y_mm() + dy);
    p->set_z_mm(p->z_mm() + dz);
    request.set_kind(v1::MOTION_KIND_LINEAR);
    request.set_speed_mm_per_s(speed_mm_per_s);
    return request;
  }

  // Waits (wall time) until the simulated clock has advanced by `cycles`.
  void LetCyclesPass(std::uint64_t cycles) {
    const auto until = State().sequence() + cycles;
    while (State().sequence() < until) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
};

TEST_F(RobotApiTest, UnreachablePoseIsRefusedAndTheRobotDoesNotMove) {
  const auto before = State();
  v1::MoveToRequest request = LinearBy(0, 0, 0, 50);
  request.mutable_base_tool_pose()->mutable_position()->set_x_mm(2000.0);
  for (const auto kind : {v1::MOTION_KIND_JOINT, v1::MOTION_KIND_LINEAR}) {
    request.set_kind(kind);
    if (kind == v1::MOTION_KIND_JOINT) request.clear_speed_mm_per_s();
    if (kind == v1::MOTION_KIND_LINEAR) request.set_speed_mm_per_s(50);
    v1::MoveToResponse response;
    const auto status = MoveTo(request, &response);
    ASSERT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << status.error_message();
    EXPECT_EQ(ReasonAndField(status).first, "OUT_OF_REACH");
  }
  LetCyclesPass(50);
  const auto after = State();
  EXPECT_EQ(after.mode(), v1::ROBOT_MODE_IDLE);
  EXPECT_EQ(after.motion_id(), before.motion_id());
  for (int i = 0; i < 6; ++i) {
    EXPECT_EQ(after.joint_positions_deg(i), before.joint_positions_deg(i)) << "joint " << i;
  }
}

TEST_F(RobotApiTest, JointLimitIsRefusedNamingTheJoint) {
  v1::MoveToRequest request;
  for (double deg : {0.0, 0.0, 170.0, 0.0, 90.0, 0.0}) {
    request.mutable_joints()->add_positions_deg(deg);
  }
  v1::MoveToResponse response;
  const auto status = MoveTo(request, &response);
  ASSERT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(ReasonAndField(status),
            std::make_pair(std::string("JOINT_LIMIT"), std::string("joints[2]")));
  EXPECT_THAT(status.error_message(), HasSubstr("joint 3"));
}

TEST_F(RobotApiTest, MalformedMoveRequestsAreInvalidArgumentNamingTheField) {
  struct Case {
    std::string what;
    v1::MoveToRequest request;
    std::string field;
  };
  std::vector<Case> cases;
  cases.push_back({"no target", {}, "target"});
  {
    v1::MoveToRequest r;
    for (int i = 0; i < 5; ++i) r.mutable_joints()->add_positions_deg(0.0);
    cases.push_back({"five joints", r, "joints.positions_deg"});
  }
  {
    v1::MoveToRequest r;
    for (int i = 0; i < 6; ++i) r.mutable_joints()->add_positions_deg(i == 1 ? NAN : 0.0);
    cases.push_back({"NaN joint", r, "joints.positions_deg[1]"});
  }
  {
    v1::MoveToRequest r = LinearBy(10, 0, 0, 50);
    r.mutable_base_tool_pose()->mutable_orientation()->set_w(2.0);
    cases.push_back({"non-unit quaternion", r, "base_tool_pose.orientation"});
  }
  {
    v1::MoveToRequest r = LinearBy(10, 0, 0, 50);
    r.mutable_base_tool_pose()->clear_orientation();
    cases.push_back({"no orientation", r, "base_tool_pose.orientation"});
  }
  {
    v1::MoveToRequest r = LinearBy(10, 0, 0, 400);
    cases.push_back({"too fast", r, "speed_mm_per_s"});
  }
  {
    v1::MoveToRequest r;
    for (int i = 0; i < 6; ++i) r.mutable_joints()->add_positions_deg(0.0);
    r.set_kind(v1::MOTION_KIND_LINEAR);
    cases.push_back({"linear to joints", r, "kind"});
  }
  {
    // A value the proto does not define is refused, not run as a joint move.
    v1::MoveToRequest r = LinearBy(10, 0, 0, 50);
    r.set_kind(static_cast<v1::MotionKind>(42));
    cases.push_back({"undefined MotionKind 42", r, "kind"});
  }
  {
    // Every set field is checked, even one the motion does not use.
    v1::MoveToRequest r = LinearBy(10, 0, 0, 50);
    r.set_kind(v1::MOTION_KIND_JOINT);
    r.set_speed_mm_per_s(-5.0);
    cases.push_back({"negative speed_mm_per_s on a joint move", r, "speed_mm_per_s"});
  }
  {
    v1::MoveToRequest r = LinearBy(10, 0, 0, 50);
    r.set_speed_fraction(0.5);
    cases.push_back({"speed_fraction on a linear move", r, "speed_fraction"});
  }
  {
    v1::MoveToRequest r = LinearBy(10, 0, 0, 50);
    r.set_kind(v1::MOTION_KIND_JOINT);
    r.clear_speed_mm_per_s();
    r.set_speed_fraction(-0.1);
    cases.push_back({"negative speed_fraction", r, "speed_fraction"});
  }
  const auto before = State();
  for (const auto& c : cases) {
    v1::MoveToResponse response;
    const auto status = MoveTo(c.request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << c.what;
    EXPECT_EQ(ReasonAndField(status).second, c.field) << c.what << ": " << status.error_message();
  }
  EXPECT_EQ(State().motion_id(), before.motion_id());
}

TEST_F(RobotApiTest, MoveToReachesItsTargetAsAnOperation) {
  const auto request = LinearBy(20.0, -10.0, -15.0, 100.0);
  v1::MoveToResponse response;
  ASSERT_TRUE(MoveTo(request, &response).ok());
  EXPECT_EQ(response.operation().metadata().kind(), "move_to");
  EXPECT_TRUE(response.operation().metadata().moves_robot());
  const auto done = Wait(response.operation().name());
  ASSERT_TRUE(done.done());
  ASSERT_TRUE(done.has_response()) << done.error().message();
  v1::MoveToResult result;
  ASSERT_TRUE(done.response().UnpackTo(&result));
  EXPECT_LT(result.position_error_mm(), 0.01);
  EXPECT_EQ(result.final_state().motion_status(), v1::MOTION_STATUS_COMPLETED);
  EXPECT_LT(Distance(State().base_tool_pose(), request.base_tool_pose()), 0.01);
}

TEST_F(RobotApiTest, OneMotionAtATime) {
  v1::MoveToResponse first;
  ASSERT_TRUE(MoveTo(LinearBy(0, 0, -60, 20), &first).ok());
  v1::MoveToResponse second;
  const auto status = MoveTo(LinearBy(0, 10, 0, 20), &second);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::ABORTED);
  EXPECT_EQ(ReasonAndField(status).first, "ROBOT_BUSY");
  EXPECT_THAT(status.error_message(), HasSubstr(first.operation().name()));

  grpc::ClientContext jog_context;
  v1::JogRequest jog;
  jog.set_frame(v1::JOG_FRAME_BASE);
  jog.mutable_linear_velocity()->set_x_mm_per_s(10);
  v1::JogResponse jogged;
  Lease(jog_context);
  EXPECT_EQ(robot_stub_->Jog(&jog_context, jog, &jogged).error_code(), grpc::StatusCode::ABORTED);

  grpc::ClientContext state_context;
  v1::GetCellStateResponse cell_state;
  ASSERT_TRUE(cell_stub_->GetCellState(&state_context, {}, &cell_state).ok());
  EXPECT_EQ(cell_state.state().motion_operation(), first.operation().name());
}

TEST_F(RobotApiTest, StopDuringAMoveRampsDownAndTheStreamShowsIt) {
  grpc::ClientContext stream_context;
  v1::StreamRobotStateRequest stream_request;
  auto reader = robot_stub_->StreamRobotState(&stream_context, stream_request);

  v1::MoveToResponse move;
  ASSERT_TRUE(MoveTo(LinearBy(0, 0, -100, 100), &move).ok());

  v1::StreamRobotStateResponse message;
  std::uint64_t last_sequence = 0;
  bool stop_sent = false;
  bool saw_stopping = false;
  double speed_at_stop = 0.0;
  std::vector<double> ramp;
  while (reader->Read(&message)) {
    const auto& s = message.state();
    if (last_sequence != 0) {
      EXPECT_EQ(s.sequence(), last_sequence + 1);
    }
    last_sequence = s.sequence();
    if (!stop_sent && s.mode() == v1::ROBOT_MODE_MOVING && s.tcp_speed_mm_per_s() > 99.0) {
      grpc::ClientContext context;
      v1::StopResponse stopped;
      ASSERT_TRUE(robot_stub_->Stop(&context, {}, &stopped).ok());
      EXPECT_EQ(stopped.cancelled_operation(), move.operation().name());
      stop_sent = true;
      speed_at_stop = s.tcp_speed_mm_per_s();
      continue;
    }
    if (!stop_sent) continue;
    saw_stopping = saw_stopping || s.mode() == v1::ROBOT_MODE_STOPPING;
    ramp.push_back(s.tcp_speed_mm_per_s());
    if (s.mode() == v1::ROBOT_MODE_IDLE) break;
  }
  stream_context.TryCancel();
  ASSERT_TRUE(stop_sent);
  EXPECT_TRUE(saw_stopping);
  ASSERT_GT(ramp.size(), 5u) << "a controlled stop ramps over several cycles";
  EXPECT_LT(ramp.back(), 0.5);
  // Controlled: the speed falls step by step, never jumping to zero from full speed.
  double previous = speed_at_stop;
  for (double v : ramp) {
    EXPECT_LT(previous - v, 0.5 * speed_at_stop) << "the speed dropped too abruptly";
    previous = v;
  }
  const auto done = Wait(move.operation().name());
  ASSERT_TRUE(done.has_error());
  EXPECT_EQ(done.error().code(), static_cast<int>(grpc::StatusCode::CANCELLED));
  EXPECT_EQ(State().motion_status(), v1::MOTION_STATUS_STOPPED);
}

TEST_F(RobotApiTest, StreamDecimatesOnRequest) {
  grpc::ClientContext context;
  v1::StreamRobotStateRequest request;
  request.set_decimation(25);
  request.set_max_messages(8);
  auto reader = robot_stub_->StreamRobotState(&context, request);
  v1::StreamRobotStateResponse message;
  std::vector<std::uint64_t> sequences;
  while (reader->Read(&message)) sequences.push_back(message.state().sequence());
  ASSERT_TRUE(reader->Finish().ok());
  ASSERT_EQ(sequences.size(), 8u);
  for (std::size_t i = 1; i < sequences.size(); ++i) {
    EXPECT_EQ(sequences[i] - sequences[i - 1], 25u);
    EXPECT_EQ(sequences[i] % 25, 0u);
  }
}

TEST_F(RobotApiTest, BadStreamRequestIsInvalidArgument) {
  grpc::ClientContext context;
  v1::StreamRobotStateRequest request;
  request.set_decimation(1000);
  auto reader = robot_stub_->StreamRobotState(&context, request);
  v1::StreamRobotStateResponse message;
  EXPECT_FALSE(reader->Read(&message));
  const auto status = reader->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(ReasonAndField(status).second, "decimation");
}

TEST_F(RobotApiTest, JogIsLimitedTo250MmPerSecond) {
  grpc::ClientContext stream_context;
  v1::StreamRobotStateRequest stream_request;
  stream_request.set_max_messages(150);
  auto reader = robot_stub_->StreamRobotState(&stream_context, stream_request);
  grpc::ClientContext context;
  v1::JogRequest jog;
  jog.set_frame(v1::JOG_FRAME_BASE);
  jog.mutable_linear_velocity()->set_z_mm_per_s(-1000.0);
  jog.set_hold_ms(300);
  v1::JogResponse response;
  Lease(context);
  ASSERT_TRUE(robot_stub_->Jog(&context, jog, &response).ok());
  v1::StreamRobotStateResponse message;
  double max_speed = 0.0;
  bool jogging = false;
  while (reader->Read(&message)) {
    max_speed = std::max(max_speed, message.state().tcp_speed_mm_per_s());
    jogging = jogging || message.state().mode() == v1::ROBOT_MODE_JOGGING;
  }
  EXPECT_TRUE(jogging);
  EXPECT_GT(max_speed, 200.0);
  EXPECT_LE(max_speed, 250.0 * 1.01);
}

TEST_F(RobotApiTest, SetToolMovesTheReportedToolPose) {
  grpc::ClientContext context;
  v1::SetToolRequest request;
  request.mutable_wrist_tool_pose()->mutable_position()->set_z_mm(100.0);
  request.mutable_wrist_tool_pose()->mutable_orientation()->set_w(1.0);
  v1::SetToolResponse response;
  Lease(context);
  ASSERT_TRUE(robot_stub_->SetTool(&context, request, &response).ok());
  // The controller reports the new tool from its next cycle on.
  LetCyclesPass(2);
  const auto s = State();
  EXPECT_NEAR(Distance(s.base_wrist_pose(), s.base_tool_pose()), 100.0, 1e-9);

  grpc::ClientContext bad_context;
  v1::SetToolRequest bad;
  v1::SetToolResponse ignored;
  Lease(bad_context);
  const auto status = robot_stub_->SetTool(&bad_context, bad, &ignored);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(ReasonAndField(status).second, "wrist_tool_pose");
}

TEST_F(RobotApiTest, TruthDiffersFromTheReportByTheArmsAbsoluteError) {
  grpc::ClientContext context;
  v1::GetRobotTruthResponse truth;
  ASSERT_TRUE(sim_stub_->GetRobotTruth(&context, {}, &truth).ok());
  EXPECT_GT(truth.flange_position_error_mm(), 0.05);
  EXPECT_LT(truth.flange_position_error_mm(), 2.0);
  EXPECT_NEAR(Distance(truth.true_base_wrist_pose(), truth.reported_state().base_wrist_pose()),
              truth.flange_position_error_mm(), 1e-9);
}

TEST_F(RobotApiTest, ProtectiveStopRefusesMotionUntilReset) {
  grpc::ClientContext context;
  v1::InjectRobotFaultRequest fault;
  fault.set_fault(v1::ROBOT_FAULT_PROTECTIVE_STOP);
  fault.set_reason("light curtain");
  v1::InjectRobotFaultResponse injected;
  ASSERT_TRUE(sim_stub_->InjectRobotFault(&context, fault, &injected).ok());
  EXPECT_TRUE(injected.state().faults().protective_stop());
  LetCyclesPass(5);

  v1::MoveToResponse move;
  const auto status = MoveTo(LinearBy(0, 0, -10, 50), &move);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(ReasonAndField(status).first, "PROTECTIVE_STOP");

  grpc::ClientContext reset_context;
  v1::ResetProtectiveStopResponse reset;
  Lease(reset_context);
  ASSERT_TRUE(robot_stub_->ResetProtectiveStop(&reset_context, {}, &reset).ok());
  EXPECT_FALSE(reset.state().faults().protective_stop());
  ASSERT_TRUE(MoveTo(LinearBy(0, 0, -10, 50), &move).ok());
  EXPECT_TRUE(Wait(move.operation().name()).has_response());
}

TEST_F(RobotApiTest, PausedClockAdvancesOnlyByStepping) {
  grpc::ClientContext pause_context;
  v1::SetSimClockRequest pause;
  pause.set_real_time_factor(0.0);
  v1::SetSimClockResponse paused;
  ASSERT_TRUE(sim_stub_->SetSimClock(&pause_context, pause, &paused).ok());
  const auto cycles = paused.clock().cycles();
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_EQ(State().sequence(), cycles);

  grpc::ClientContext step_context;
  v1::StepSimClockRequest step;
  step.set_cycles(250);
  v1::StepSimClockResponse stepped;
  ASSERT_TRUE(sim_stub_->StepSimClock(&step_context, step, &stepped).ok());
  EXPECT_EQ(stepped.clock().cycles(), cycles + 250);
  EXPECT_EQ(State().sequence(), cycles + 250);

  grpc::ClientContext run_context;
  v1::SetSimClockRequest run;
  run.set_real_time_factor(5.0);
  ASSERT_TRUE(sim_stub_->SetSimClock(&run_context, run, &paused).ok());
  grpc::ClientContext again_context;
  const auto refused = sim_stub_->StepSimClock(&again_context, step, &stepped);
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
}

// 60 s of simulated time streamed at the controller rate (250 Hz): every cycle arrives once, in
// order, with no gap. The clock runs 50 times faster than real time so that this takes ~1.2 s.
TEST(RobotStream, SixtySecondsAt250HzHaveNoGaps) {
  sim::MockCellConfig config;
  config.real_time_factor = 50.0;
  Cell cell(Cell::Options{}, storage::Database::Open(":memory:"),
            std::make_unique<MockHardware>(config));
  ApiServer server(cell, "127.0.0.1:0");
  auto stub = v1::RobotService::NewStub(server.InProcessChannel());
  grpc::ClientContext context;
  v1::StreamRobotStateRequest request;
  request.set_max_messages(60 * 250);
  auto reader = stub->StreamRobotState(&context, request);
  v1::StreamRobotStateResponse message;
  std::uint64_t first = 0;
  std::uint64_t last = 0;
  std::int64_t count = 0;
  std::int64_t gaps = 0;
  std::int64_t first_ns = 0;
  std::int64_t last_ns = 0;
  while (reader->Read(&message)) {
    const auto& s = message.state();
    if (count == 0) {
      first = s.sequence();
      first_ns = s.cell_time().seconds() * 1000000000LL + s.cell_time().nanos();
    } else if (s.sequence() != last + 1 || message.dropped_cycles() != 0) {
      ++gaps;
    }
    last = s.sequence();
    last_ns = s.cell_time().seconds() * 1000000000LL + s.cell_time().nanos();
    ++count;
  }
  ASSERT_TRUE(reader->Finish().ok());
  EXPECT_EQ(count, 15000);
  EXPECT_EQ(gaps, 0);
  EXPECT_EQ(last - first, 14999u);
  EXPECT_NEAR(static_cast<double>(last_ns - first_ns) * 1e-9, 59.996, 1e-9);
}

}  // namespace
}  // namespace cellsrv::api
