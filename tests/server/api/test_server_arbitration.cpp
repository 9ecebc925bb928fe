// Device arbitration, the control lease and its deadman, and the operation result registry,
// through the real services over an in-process gRPC channel against the mock cell.

#include <cmath>
#include <cstdio>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "mock_cell_fixture.h"

namespace cellsrv::api {
namespace {

using ::testing::HasSubstr;
using testing::ReasonAndField;
namespace v1 = cell::v1;

class ArbitrationTest : public testing::MockCellApiTest {
 protected:
  ArbitrationTest() : MockCellApiTest(/*seed=*/3, /*real_time_factor=*/10.0) {}

  v1::CellState CellState() {
    grpc::ClientContext context;
    v1::GetCellStateResponse response;
    EXPECT_TRUE(cell_stub_->GetCellState(&context, {}, &response).ok());
    return response.state();
  }

  void SetClock(double factor) {
    grpc::ClientContext context;
    v1::SetSimClockRequest request;
    request.set_real_time_factor(factor);
    v1::SetSimClockResponse response;
    ASSERT_TRUE(sim_stub_->SetSimClock(&context, request, &response).ok());
  }

  void Step(int cycles) {
    grpc::ClientContext context;
    v1::StepSimClockRequest request;
    request.set_cycles(cycles);
    v1::StepSimClockResponse response;
    ASSERT_TRUE(sim_stub_->StepSimClock(&context, request, &response).ok());
  }

  v1::Operation GetOperation(const std::string& name) {
    grpc::ClientContext context;
    v1::GetOperationRequest request;
    request.set_name(name);
    v1::GetOperationResponse response;
    EXPECT_TRUE(ops_stub_->GetOperation(&context, request, &response).ok());
    return response.operation();
  }

  // The tool pose `dx` mm along base x from where it is.
  v1::Pose ToolAlongX(double dx) {
    v1::Pose pose = State().base_tool_pose();
    pose.mutable_position()->set_x_mm(pose.position().x_mm() + dx);
    return pose;
  }

  grpc::Status StartScan(const v1::Pose& to, v1::ScanResponse* response) {
    grpc::ClientContext context;
    Lease(context);
    v1::ScanRequest request;
    *request.mutable_base_tool_pose() = to;
    request.set_speed_mm_per_s(20);
    request.set_rate_hz(200);
    return sensor_stub_->Scan(&context, request, response);
  }

  // Steps the paused clock one cycle at a time, giving the operation's thread time to see each
  // cycle (three of its 4 ms polls: with 6 ms one run in some ten saw a cycle late on a busy
  // machine and took one profile more), until the operation is done; calls `during` once, a
  // quarter of the way in.
  v1::Operation StepUntilDone(const std::string& name, const std::function<void()>& during) {
    for (int cycle = 0; cycle < 5000; ++cycle) {
      if (cycle == 150 && during) during();
      Step(1);
      std::this_thread::sleep_for(std::chrono::milliseconds(12));
      if (cycle % 25 == 0) {
        const auto op = GetOperation(name);
        if (op.done()) return op;
      }
    }
    ADD_FAILURE() << name << " did not end within 5000 cycles";
    return GetOperation(name);
  }

  // Runs a 40 mm scan at 200 Hz on the paused clock; `interfere` runs mid-scan.
  v1::ScanResult RunScan(const std::function<void(const std::string&)>& interfere) {
    SetClock(0.0);
    v1::ScanResponse response;
    const auto status = StartScan(ToolAlongX(40.0), &response);
    EXPECT_TRUE(status.ok()) << status.error_message();
    const std::string name = response.operation().name();
    EXPECT_THAT(response.operation().metadata().held_devices(),
                ::testing::UnorderedElementsAre("robot", "scanner"));
    const auto done = StepUntilDone(name, [&] {
      if (interfere) interfere(name);
    });
    EXPECT_TRUE(done.has_response()) << done.error().message();
    v1::ScanResult result;
    EXPECT_TRUE(done.response().UnpackTo(&result));
    return result;
  }
};

void ExpectBusy(const grpc::Status& status, const std::string& reason, const std::string& op,
                const std::string& what) {
  EXPECT_EQ(status.error_code(), grpc::StatusCode::ABORTED)
      << what << ": " << status.error_message();
  EXPECT_EQ(ReasonAndField(status).first, reason) << what;
  EXPECT_THAT(status.error_message(), HasSubstr(op)) << what;
}

TEST_F(ArbitrationTest, AScanHoldsTheScannerAndTheRobotAndIsUnaffectedByOtherCalls) {
  // Two identical cells (same seed, same commands at the same cycles): one scans alone, the
  // other is interfered with from another client mid-scan.
  const v1::ScanResult alone = RunScan(nullptr);
  TearDown();
  SetUp();
  int refused = 0;
  const v1::ScanResult interfered = RunScan([&](const std::string& op) {
    // Another client: its own stub, no lease (the holder is checked before the lease).
    auto other_sensor = v1::SensorService::NewStub(channel_);
    auto other_robot = v1::RobotService::NewStub(channel_);
    {
      grpc::ClientContext c;
      v1::StartProfileScannerRequest r;
      r.set_rate_hz(100);
      v1::StartProfileScannerResponse out;
      ExpectBusy(other_sensor->StartProfileScanner(&c, r, &out), "SCANNER_BUSY", op, "start");
      ++refused;
    }
    {
      grpc::ClientContext c;
      v1::TriggerProfileResponse out;
      ExpectBusy(other_sensor->TriggerProfile(&c, {}, &out), "SCANNER_BUSY", op, "trigger");
      ++refused;
    }
    {
      grpc::ClientContext c;
      v1::StopProfileScannerResponse out;
      ExpectBusy(other_sensor->StopProfileScanner(&c, {}, &out), "SCANNER_BUSY", op, "stop");
      ++refused;
    }
    {
      // The lease holder itself is refused as well: the scan holds the devices.
      grpc::ClientContext c;
      Lease(c);
      v1::TriggerProfileResponse out;
      ExpectBusy(other_sensor->TriggerProfile(&c, {}, &out), "SCANNER_BUSY", op, "own trigger");
      ++refused;
    }
    {
      grpc::ClientContext c;
      v1::MoveToRequest r;
      *r.mutable_base_tool_pose() = ToolAlongX(0.0);
      v1::MoveToResponse out;
      ExpectBusy(other_robot->MoveTo(&c, r, &out), "ROBOT_BUSY", op, "move");
      ++refused;
    }
    {
      grpc::ClientContext c;
      v1::JogRequest r;
      r.set_frame(v1::JOG_FRAME_BASE);
      r.mutable_linear_velocity()->set_x_mm_per_s(5);
      v1::JogResponse out;
      ExpectBusy(other_robot->Jog(&c, r, &out), "ROBOT_BUSY", op, "jog");
      ++refused;
    }
    {
      grpc::ClientContext c;
      v1::SetToolRequest r;
      r.mutable_wrist_tool_pose()->mutable_position()->set_z_mm(100);
      r.mutable_wrist_tool_pose()->mutable_orientation()->set_w(1);
      v1::SetToolResponse out;
      ExpectBusy(other_robot->SetTool(&c, r, &out), "ROBOT_BUSY", op, "tool");
      ++refused;
    }
    // The state shows who holds what.
    const auto state = CellState();
    std::map<std::string, std::string> holds;
    for (const auto& h : state.device_holds()) holds[h.device()] = h.operation();
    EXPECT_EQ(holds["robot"], op);
    EXPECT_EQ(holds["scanner"], op);
  });
  EXPECT_EQ(refused, 7);
  std::printf(
      "scan alone: %lld profiles, sequences %llu to %llu; interfered with (7 calls "
      "refused): %lld profiles, sequences %llu to %llu, %lld unpaired\n",
      static_cast<long long>(alone.profile_count()),
      static_cast<unsigned long long>(alone.first_sequence()),
      static_cast<unsigned long long>(alone.last_sequence()),
      static_cast<long long>(interfered.profile_count()),
      static_cast<unsigned long long>(interfered.first_sequence()),
      static_cast<unsigned long long>(interfered.last_sequence()),
      static_cast<long long>(interfered.unpaired_count()));
  EXPECT_GT(alone.profile_count(), 300);
  EXPECT_EQ(interfered.profile_count(), alone.profile_count());
  EXPECT_EQ(interfered.first_sequence(), alone.first_sequence());
  EXPECT_EQ(interfered.last_sequence(), alone.last_sequence());
  EXPECT_EQ(interfered.last_sequence() - interfered.first_sequence() + 1,
            static_cast<std::uint64_t>(interfered.profile_count()));
  EXPECT_EQ(interfered.unpaired_count(), 0);
  EXPECT_EQ(interfered.dropped_count(), 0);
  EXPECT_TRUE(CellState().device_holds().empty());
}

TEST_F(ArbitrationTest, AnOperationHoldingACameraRefusesItsImagesOnly) {
  std::atomic<bool> release{false};
  const auto op = cell_->operations().Start(
      {.kind = "hold_camera", .result_type = typeid(BackupResult), .devices = {"cameras/tool_a"}},
      [&](OperationContext& c) -> std::any {
        while (!release && !c.cancel_requested()) {
          std::this_thread::sleep_for(std::chrono::milliseconds(2));
        }
        return BackupResult{};
      });
  grpc::ClientContext c;
  v1::GetCameraImageRequest r;
  r.set_camera_id("tool_a");
  v1::GetCameraImageResponse out;
  ExpectBusy(sensor_stub_->GetCameraImage(&c, r, &out), "CAMERA_BUSY", op.name(), "tool_a");
  grpc::ClientContext free_context;
  r.set_camera_id("tool_b");
  EXPECT_TRUE(sensor_stub_->GetCameraImage(&free_context, r, &out).ok());
  release = true;
  cell_->operations().WaitDone(op.id, std::chrono::steady_clock::now() + std::chrono::seconds(5));
  grpc::ClientContext again;
  r.set_camera_id("tool_a");
  EXPECT_TRUE(sensor_stub_->GetCameraImage(&again, r, &out).ok());
}

TEST_F(ArbitrationTest, CommandsNeedTheLeaseAndStopDoesNot) {
  auto other_robot = v1::RobotService::NewStub(channel_);
  auto other_sensor = v1::SensorService::NewStub(channel_);
  const auto expect_lease_required = [](const grpc::Status& status, const std::string& what) {
    EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << what;
    EXPECT_EQ(ReasonAndField(status).first, "LEASE_REQUIRED") << what;
    EXPECT_THAT(status.error_message(), HasSubstr("'test' holds it")) << what;
  };
  {
    grpc::ClientContext c;
    v1::MoveToRequest r;
    *r.mutable_base_tool_pose() = ToolAlongX(5.0);
    v1::MoveToResponse out;
    expect_lease_required(other_robot->MoveTo(&c, r, &out), "MoveTo");
  }
  {
    grpc::ClientContext c;
    c.AddMetadata("cell-lease-id", "lease-0123");  // a wrong id is no lease either
    v1::JogRequest r;
    r.set_frame(v1::JOG_FRAME_BASE);
    r.mutable_linear_velocity()->set_x_mm_per_s(5);
    v1::JogResponse out;
    expect_lease_required(other_robot->Jog(&c, r, &out), "Jog");
  }
  {
    grpc::ClientContext c;
    v1::StartProfileScannerRequest r;
    r.set_rate_hz(100);
    v1::StartProfileScannerResponse out;
    expect_lease_required(other_sensor->StartProfileScanner(&c, r, &out), "StartProfileScanner");
  }
  {
    grpc::ClientContext c;
    v1::StopResponse out;
    EXPECT_TRUE(other_robot->Stop(&c, {}, &out).ok());
  }
  // The holder's commands work.
  grpc::ClientContext c;
  Lease(c);
  v1::MoveToRequest r;
  *r.mutable_base_tool_pose() = ToolAlongX(5.0);
  v1::MoveToResponse out;
  ASSERT_TRUE(robot_stub_->MoveTo(&c, r, &out).ok());
  EXPECT_TRUE(Wait(out.operation().name()).has_response());
}

TEST_F(ArbitrationTest, ASecondClientCannotTakeAHeldLease) {
  testing::TestLease second(channel_, "second-client");
  EXPECT_TRUE(second.lease_id().empty());
  EXPECT_EQ(second.status().error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(ReasonAndField(second.status()).first, "LEASE_HELD");
  EXPECT_THAT(second.status().error_message(), HasSubstr("'test'"));
  const auto state = CellState();
  ASSERT_TRUE(state.has_lease());
  EXPECT_EQ(state.lease().client_name(), "test");
  // Once the holder lets go, the second can take it.
  lease_->End();
  testing::TestLease third(channel_, "third-client");
  EXPECT_FALSE(third.lease_id().empty()) << third.status().error_message();
}

TEST_F(ArbitrationTest, WhenTheLeaseStreamEndsTheRobotStopsAndItsMoveIsCancelled) {
  grpc::ClientContext c;
  Lease(c);
  v1::MoveToRequest r;
  *r.mutable_base_tool_pose() = ToolAlongX(60.0);
  r.set_kind(v1::MOTION_KIND_LINEAR);
  r.set_speed_mm_per_s(20);
  v1::MoveToResponse out;
  ASSERT_TRUE(robot_stub_->MoveTo(&c, r, &out).ok());
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  lease_->End();
  const auto done = Wait(out.operation().name());
  ASSERT_TRUE(done.has_error());
  EXPECT_EQ(done.error().code(), static_cast<int>(grpc::StatusCode::CANCELLED));
  const auto end = CellState().last_lease_end();
  EXPECT_EQ(end.client_name(), "test");
  EXPECT_EQ(end.reason(), v1::LEASE_END_REASON_STREAM_ENDED);
  EXPECT_TRUE(end.robot_stopped());
  ASSERT_EQ(end.cancelled_operations_size(), 1);
  EXPECT_EQ(end.cancelled_operations(0), out.operation().name());
  google::rpc::ErrorInfo info;
  ASSERT_EQ(done.error().details_size(), 1);
  ASSERT_TRUE(done.error().details(0).UnpackTo(&info));
  EXPECT_EQ(info.reason(), "LEASE_ENDED");
  EXPECT_NE(State().mode(), v1::ROBOT_MODE_MOVING);
}

TEST_F(ArbitrationTest, SilentHeartbeatsEndTheLeaseAfterTheTimeout) {
  lease_->End();
  // A client that takes the lease and then says nothing.
  auto stub = v1::CellService::NewStub(channel_);
  grpc::ClientContext context;
  auto stream = stub->KeepControl(&context);
  v1::KeepControlRequest first;
  first.set_client_name("silent");
  ASSERT_TRUE(stream->Write(first));
  v1::KeepControlResponse granted;
  ASSERT_TRUE(stream->Read(&granted));
  EXPECT_EQ(granted.lease_timeout().nanos(), 200000000);
  const auto start = std::chrono::steady_clock::now();
  while (CellState().has_lease() &&
         std::chrono::steady_clock::now() - start < std::chrono::seconds(5)) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  const auto waited = std::chrono::steady_clock::now() - start;
  EXPECT_FALSE(CellState().has_lease());
  EXPECT_GE(waited, std::chrono::milliseconds(190));
  EXPECT_LT(waited, std::chrono::milliseconds(1000));
  EXPECT_EQ(CellState().last_lease_end().reason(), v1::LEASE_END_REASON_HEARTBEAT_TIMEOUT);
  // Its next heartbeat learns that the lease is gone.
  ASSERT_TRUE(stream->Write(first));
  stream->WritesDone();
  const auto status = stream->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(ReasonAndField(status).first, "LEASE_EXPIRED");
}

TEST_F(ArbitrationTest, DetachedOperationsAreRefusedUnlessConfigured) {
  grpc::ClientContext c;
  Lease(c);
  c.AddMetadata("cell-lease-detach", "true");
  v1::MoveToRequest r;
  *r.mutable_base_tool_pose() = ToolAlongX(5.0);
  v1::MoveToResponse out;
  const auto status = robot_stub_->MoveTo(&c, r, &out);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(ReasonAndField(status).first, "DETACH_NOT_ALLOWED");
  grpc::ClientContext bad;
  Lease(bad);
  bad.AddMetadata("cell-lease-detach", "maybe");
  const auto malformed = robot_stub_->MoveTo(&bad, r, &out);
  EXPECT_EQ(malformed.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(ReasonAndField(malformed).second, "cell-lease-detach");
}

class DetachedTest : public ArbitrationTest {
 protected:
  void SetUp() override {
    options_.allow_detached_operations = true;
    ArbitrationTest::SetUp();
  }
};

TEST_F(DetachedTest, ADetachedMoveOutlivesItsLease) {
  grpc::ClientContext c;
  Lease(c);
  c.AddMetadata("cell-lease-detach", "true");
  v1::MoveToRequest r;
  *r.mutable_base_tool_pose() = ToolAlongX(30.0);
  r.set_kind(v1::MOTION_KIND_LINEAR);
  r.set_speed_mm_per_s(30);
  v1::MoveToResponse out;
  ASSERT_TRUE(robot_stub_->MoveTo(&c, r, &out).ok());
  EXPECT_TRUE(out.operation().metadata().detached());
  lease_->End();
  const auto done = Wait(out.operation().name());
  EXPECT_TRUE(done.has_response()) << done.error().message();
  EXPECT_FALSE(CellState().last_lease_end().robot_stopped());
}

TEST(OperationResultRegistry, EveryOperationKindHasARegisteredResult) {
  const OperationResults results = ApiServer::StandardResults();
  EXPECT_NO_THROW(results.CheckCovers(Cell::OperationKinds()));
  for (const auto& kind : Cell::OperationKinds()) {
    EXPECT_TRUE(results.Has(kind.result_type)) << kind.kind;
  }
}

TEST(OperationResultRegistry, AnUnregisteredResultTypeFailsTheCheck) {
  struct Unregistered {};
  auto kinds = Cell::OperationKinds();
  kinds.push_back({"calibrate_nothing", typeid(Unregistered)});
  const OperationResults results = ApiServer::StandardResults();
  try {
    results.CheckCovers(kinds);
    FAIL() << "an unregistered result type passed the check";
  } catch (const Error& e) {
    EXPECT_EQ(e.reason(), "UNREGISTERED_RESULT");
    EXPECT_THAT(e.what(), HasSubstr("calibrate_nothing"));
  }
  // A registry that lacks a standard service's results fails as well.
  OperationResults partial;
  EXPECT_THROW(partial.CheckCovers(Cell::OperationKinds()), Error);
}

}  // namespace
}  // namespace cellsrv::api
