// Shutdown as a client sees it: every in-flight call ends UNAVAILABLE (reason SHUTTING_DOWN) or
// with its operation done, within the drain time, whatever the simulated clock does; and the
// full int64 range of the streams' max_messages.

#include <future>
#include <limits>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "mock_cell_fixture.h"

namespace cellsrv::api {
namespace {

using testing::ReasonAndField;
namespace v1 = cell::v1;

class ShutdownTest : public testing::MockCellApiTest {
 protected:
  ShutdownTest() : MockCellApiTest(/*seed=*/5, /*real_time_factor=*/5.0) {}

  void PauseClock() {
    grpc::ClientContext context;
    v1::SetSimClockRequest request;
    request.set_real_time_factor(0.0);
    v1::SetSimClockResponse response;
    ASSERT_TRUE(sim_stub_->SetSimClock(&context, request, &response).ok());
  }

  // Starts a 100 mm linear move at 10 mm/s (10 s of cell time) and returns its operation.
  std::string StartLongMove() {
    grpc::ClientContext state_context;
    v1::GetRobotStateResponse state;
    EXPECT_TRUE(robot_stub_->GetRobotState(&state_context, {}, &state).ok());
    v1::MoveToRequest request;
    *request.mutable_base_tool_pose() = state.state().base_tool_pose();
    auto* p = request.mutable_base_tool_pose()->mutable_position();
    p->set_x_mm(p->x_mm() + 100.0);
    request.set_kind(v1::MOTION_KIND_LINEAR);
    request.set_speed_mm_per_s(10.0);
    grpc::ClientContext context;
    Lease(context);
    v1::MoveToResponse response;
    const auto status = robot_stub_->MoveTo(&context, request, &response);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return response.operation().name();
  }
};

void ExpectShuttingDown(const grpc::Status& status, const std::string& what) {
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAVAILABLE)
      << what << ": " << status.error_code() << " " << status.error_message();
  EXPECT_EQ(ReasonAndField(status).first, "SHUTTING_DOWN") << what;
}

TEST_F(ShutdownTest, StreamsAndWaitsEndUnavailableOrDoneWithinTheDrainOnAPausedClock) {
  const std::string move = StartLongMove();
  PauseClock();
  // Streams and a wait in flight when the shutdown comes, each read by a client of its own (as
  // real clients do: a stream nobody reads cannot even deliver its end).
  auto robot_end = std::async(std::launch::async, [&] {
    grpc::ClientContext context;
    auto stream = robot_stub_->StreamRobotState(&context, {});
    v1::StreamRobotStateResponse message;
    while (stream->Read(&message)) {
    }
    return stream->Finish();
  });
  auto profile_end = std::async(std::launch::async, [&] {
    grpc::ClientContext context;
    auto stream = sensor_stub_->StreamProfiles(&context, {});
    v1::StreamProfilesResponse message;
    while (stream->Read(&message)) {
    }
    return stream->Finish();
  });
  auto scan_end = std::async(std::launch::async, [&] {
    grpc::ClientContext context;
    auto stream = sensor_stub_->StreamScan(&context, {});
    v1::StreamScanResponse message;
    while (stream->Read(&message)) {
    }
    return stream->Finish();
  });
  auto watch_end = std::async(std::launch::async, [&] {
    grpc::ClientContext context;
    v1::WatchOperationRequest watch;
    watch.set_name(move);
    auto stream = ops_stub_->WatchOperation(&context, watch);
    v1::WatchOperationResponse message;
    bool saw_done = false;
    while (stream->Read(&message)) saw_done = saw_done || message.operation().done();
    return std::make_pair(stream->Finish(), saw_done);
  });
  auto wait = std::async(std::launch::async, [&] {
    grpc::ClientContext context;
    v1::WaitOperationRequest request;
    request.set_name(move);
    request.mutable_timeout()->set_seconds(60);
    v1::WaitOperationResponse response;
    const auto status = ops_stub_->WaitOperation(&context, request, &response);
    return std::make_pair(status, response.operation());
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));

  const auto start = std::chrono::steady_clock::now();
  server_->Shutdown(std::chrono::milliseconds(2000));
  const auto took = std::chrono::steady_clock::now() - start;
  // Everything ended by itself: nothing waited for the drain's end.
  EXPECT_LT(took, std::chrono::milliseconds(1000)) << "the shutdown waited for the drain";

  ExpectShuttingDown(robot_end.get(), "StreamRobotState");
  ExpectShuttingDown(profile_end.get(), "StreamProfiles");
  ExpectShuttingDown(scan_end.get(), "StreamScan");
  // The watch sees the move end (the shutdown cancels it), or ends UNAVAILABLE.
  const auto [watch_status, saw_done] = watch_end.get();
  if (saw_done) {
    EXPECT_TRUE(watch_status.ok()) << watch_status.error_message();
  } else {
    ExpectShuttingDown(watch_status, "WatchOperation");
  }
  // The wait returns the move done, or ends UNAVAILABLE; never "not done" with OK.
  const auto [wait_status, op] = wait.get();
  if (wait_status.ok()) {
    EXPECT_TRUE(op.done());
    ASSERT_TRUE(op.has_error());
    EXPECT_EQ(op.error().code(), static_cast<int>(grpc::StatusCode::CANCELLED));
  } else {
    ExpectShuttingDown(wait_status, "WaitOperation");
  }
}

TEST_F(ShutdownTest, MaxMessagesTakesTheWholeInt64Range) {
  for (const std::int64_t limit :
       {std::int64_t{1} << 31, std::int64_t{1} << 32, std::numeric_limits<std::int64_t>::max()}) {
    grpc::ClientContext context;
    v1::StreamRobotStateRequest request;
    request.set_max_messages(limit);
    auto stream = robot_stub_->StreamRobotState(&context, request);
    v1::StreamRobotStateResponse message;
    int read = 0;
    while (read < 3 && stream->Read(&message)) ++read;
    EXPECT_EQ(read, 3) << "max_messages " << limit;
    context.TryCancel();
    while (stream->Read(&message)) {
    }
    EXPECT_EQ(stream->Finish().error_code(), grpc::StatusCode::CANCELLED) << limit;
  }
  grpc::ClientContext context;
  v1::StreamScanRequest negative;
  negative.set_max_messages(-1);
  auto stream = sensor_stub_->StreamScan(&context, negative);
  v1::StreamScanResponse message;
  EXPECT_FALSE(stream->Read(&message));
  const auto status = stream->Finish();
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(ReasonAndField(status).second, "max_messages");
}

}  // namespace
}  // namespace cellsrv::api
