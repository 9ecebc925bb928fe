// OperationManager: lifecycle, progress, cancellation, motion exclusivity, retention, shutdown.

#include <atomic>
#include <chrono>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "cellsrv/cell/operations.h"

namespace cellsrv {
namespace {

using std::chrono::milliseconds;
using std::chrono::steady_clock;
using ::testing::HasSubstr;

// The result of the test operations.
struct Done {};

// A body that runs until released or cancelled, reporting progress as it goes.
struct Gate {
  std::atomic<bool> release{false};
  std::any Run(OperationContext& context) {
    for (int i = 0; !release; ++i) {
      context.ThrowIfCancelled();
      context.ReportProgress("working", std::min(i, 90));
      std::this_thread::sleep_for(milliseconds(1));
    }
    return Done{};
  }
};

auto Soon() { return steady_clock::now() + std::chrono::seconds(10); }

TEST(OperationManager, RunsToCompletionWithResult) {
  OperationManager manager;
  const auto op = manager.Start({.kind = "test", .result_type = typeid(std::string)},
                                [](OperationContext& c) -> std::any {
                                  c.ReportProgress("half", 50);
                                  return std::string("result");
                                });
  EXPECT_EQ(op.name().rfind("operations/op-", 0), 0u) << op.name();
  const auto done = manager.WaitDone(op.id, Soon());
  ASSERT_TRUE(done.done);
  EXPECT_FALSE(done.error.has_value());
  EXPECT_EQ(std::any_cast<std::string>(*done.response), "result");
  EXPECT_EQ(done.progress_percent, 100.0);
  EXPECT_EQ(done.stage, "done");
  EXPECT_TRUE(done.end_time.has_value());
}

TEST(OperationManager, ErrorsKeepTheirCodeAndReason) {
  OperationManager manager;
  const auto op = manager.Start(
      {.kind = "test", .result_type = typeid(Done)}, [](OperationContext&) -> std::any {
        throw Error(ErrorCode::kFailedPrecondition, "BALL_NOT_FOUND", "no ball in view");
      });
  const auto done = manager.WaitDone(op.id, Soon());
  ASSERT_TRUE(done.error.has_value());
  EXPECT_EQ(done.error->code, ErrorCode::kFailedPrecondition);
  EXPECT_EQ(done.error->reason, "BALL_NOT_FOUND");
  EXPECT_EQ(done.error->message, "no ball in view");

  const auto other =
      manager.Start({.kind = "test", .result_type = typeid(Done)},
                    [](OperationContext&) -> std::any { throw std::runtime_error("boom"); });
  const auto failed = manager.WaitDone(other.id, Soon());
  ASSERT_TRUE(failed.error.has_value());
  EXPECT_EQ(failed.error->code, ErrorCode::kInternal);
  EXPECT_THAT(failed.error->message, HasSubstr("boom"));

  // An Error with a field keeps it, as a call that fails at once does.
  const auto with_field = manager.Start(
      {.kind = "test", .result_type = typeid(Done)}, [](OperationContext&) -> std::any {
        throw Error(ErrorCode::kInvalidArgument, "INVALID_SPACING", "spacing too small",
                    "spacing_mm");
      });
  const auto field_failed = manager.WaitDone(with_field.id, Soon());
  ASSERT_TRUE(field_failed.error.has_value());
  EXPECT_EQ(field_failed.error->field, "spacing_mm");
}

TEST(OperationManager, AResultOfAnotherTypeThanDeclaredEndsInternal) {
  OperationManager manager;
  const auto op = manager.Start({.kind = "test", .result_type = typeid(Done)},
                                [](OperationContext&) -> std::any { return 42; });
  const auto done = manager.WaitDone(op.id, Soon());
  ASSERT_TRUE(done.error.has_value());
  EXPECT_EQ(done.error->code, ErrorCode::kInternal);
  EXPECT_EQ(done.error->reason, "RESULT_TYPE_MISMATCH");
  EXPECT_EQ(done.response, nullptr);
}

TEST(OperationManager, HeldDevicesAreExclusiveAndNamed) {
  OperationManager manager;
  Gate gate;
  const auto scan = manager.Start(
      {.kind = "scan", .result_type = typeid(Done), .devices = {kRobotDevice, kScannerDevice}},
      [&](OperationContext& c) { return gate.Run(c); });
  EXPECT_EQ(manager.HolderOf(kScannerDevice), scan.id);
  EXPECT_EQ(manager.HolderOf(CameraDevice("tool_a")), "");
  for (const auto& [device, reason] : {std::pair{std::string(kScannerDevice), "SCANNER_BUSY"},
                                       std::pair{std::string(kRobotDevice), "ROBOT_BUSY"}}) {
    try {
      manager.Start({.kind = "other", .result_type = typeid(Done), .devices = {device}},
                    [](OperationContext&) { return std::any(Done{}); });
      FAIL() << device << " was taken twice";
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::kAborted);
      EXPECT_EQ(e.reason(), reason);
      EXPECT_THAT(e.what(), HasSubstr(scan.name()));
    }
  }
  // A camera is free: an operation may hold it alongside.
  const auto grab = manager.Start(
      {.kind = "grab", .result_type = typeid(Done), .devices = {CameraDevice("tool_a")}},
      [](OperationContext&) { return std::any(Done{}); });
  EXPECT_TRUE(manager.WaitDone(grab.id, Soon()).done);
  gate.release = true;
  manager.WaitDone(scan.id, Soon());
  EXPECT_TRUE(manager.DeviceHolds().empty());
}

TEST(OperationManager, CancelAttachedToALeaseSparesDetachedOperations) {
  OperationManager manager;
  Gate attached_gate;
  Gate detached_gate;
  const auto attached =
      manager.Start({.kind = "a", .result_type = typeid(Done), .lease_id = "lease-1"},
                    [&](OperationContext& c) { return attached_gate.Run(c); });
  const auto detached = manager.Start(
      {.kind = "d", .result_type = typeid(Done), .lease_id = "lease-1", .detached = true},
      [&](OperationContext& c) { return detached_gate.Run(c); });
  EXPECT_EQ(manager.CancelAttachedTo("lease-1"), std::vector<std::string>{attached.id});
  const auto ended = manager.WaitDone(attached.id, Soon());
  ASSERT_TRUE(ended.error.has_value());
  EXPECT_EQ(ended.error->code, ErrorCode::kCancelled);
  EXPECT_EQ(ended.error->reason, "LEASE_ENDED");
  EXPECT_FALSE(manager.Get(detached.id).cancel_requested);
  detached_gate.release = true;
  EXPECT_FALSE(manager.WaitDone(detached.id, Soon()).error.has_value());
}

TEST(OperationManager, ProgressIsSeenByWaitersAndNeverGoesBack) {
  OperationManager manager;
  Gate gate;
  const auto op = manager.Start({.kind = "test", .result_type = typeid(Done)},
                                [&](OperationContext& c) { return gate.Run(c); });
  std::uint64_t version = op.version;
  double last_percent = -1;
  for (int i = 0; i < 5; ++i) {
    const auto s = manager.WaitForChange(op.id, version, Soon());
    EXPECT_GT(s.version, version);
    EXPECT_GE(s.progress_percent, last_percent);
    version = s.version;
    last_percent = s.progress_percent;
  }
  gate.release = true;
  EXPECT_TRUE(manager.WaitDone(op.id, Soon()).done);
}

TEST(OperationManager, CancelEndsWithCancelled) {
  OperationManager manager;
  Gate gate;
  const auto op = manager.Start({.kind = "test", .result_type = typeid(Done)},
                                [&](OperationContext& c) { return gate.Run(c); });
  const auto requested = manager.Cancel(op.id);
  EXPECT_TRUE(requested.cancel_requested);
  const auto done = manager.WaitDone(op.id, Soon());
  ASSERT_TRUE(done.error.has_value());
  EXPECT_EQ(done.error->code, ErrorCode::kCancelled);
  EXPECT_EQ(done.stage, "cancelled");
  // Cancelling a finished operation changes nothing.
  EXPECT_EQ(manager.Cancel(op.id).version, done.version);
}

TEST(OperationManager, OneMotionOperationAtATime) {
  OperationManager manager;
  Gate gate;
  const auto motion =
      manager.Start({.kind = "move", .result_type = typeid(Done), .devices = {kRobotDevice}},
                    [&](OperationContext& c) { return gate.Run(c); });
  EXPECT_EQ(manager.MotionOperation(), motion.id);
  try {
    manager.Start({.kind = "move", .result_type = typeid(Done), .devices = {kRobotDevice}},
                  [](OperationContext&) { return std::any(Done{}); });
    FAIL() << "a second motion operation started";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kAborted);
    EXPECT_EQ(e.reason(), "ROBOT_BUSY");
    EXPECT_THAT(e.what(), HasSubstr(motion.name()));
  }
  // Reads and other work run alongside.
  const auto read = manager.Start({.kind = "read", .result_type = typeid(Done)},
                                  [](OperationContext&) { return std::any(Done{}); });
  EXPECT_TRUE(manager.WaitDone(read.id, Soon()).done);
  gate.release = true;
  manager.WaitDone(motion.id, Soon());
  EXPECT_EQ(manager.MotionOperation(), "");
  const auto next =
      manager.Start({.kind = "move", .result_type = typeid(Done), .devices = {kRobotDevice}},
                    [](OperationContext&) { return std::any(Done{}); });
  EXPECT_TRUE(manager.WaitDone(next.id, Soon()).done);
}

TEST(OperationManager, UnknownIdIsNotFound) {
  OperationManager manager;
  try {
    manager.Get("op-none-1");
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kNotFound);
    EXPECT_EQ(e.reason(), "OPERATION_NOT_FOUND");
    EXPECT_THAT(e.what(), HasSubstr("operations/op-none-1"));
  }
}

TEST(OperationManager, ListIsNewestFirstAndRetentionIsBounded) {
  OperationManager manager(/*max_finished=*/3);
  std::vector<std::string> ids;
  for (int i = 0; i < 6; ++i) {
    const auto op = manager.Start({.kind = "k", .result_type = typeid(Done)},
                                  [](OperationContext&) { return std::any(Done{}); });
    manager.WaitDone(op.id, Soon());
    ids.push_back(op.id);
  }
  // The retention limit applies when the next operation starts.
  const auto last = manager.Start({.kind = "k", .result_type = typeid(Done)},
                                  [](OperationContext&) { return std::any(Done{}); });
  manager.WaitDone(last.id, Soon());
  const auto list = manager.List();
  ASSERT_LE(list.size(), 4u);
  EXPECT_EQ(list.front().id, last.id);
  EXPECT_EQ(list[1].id, ids.back());
  EXPECT_THROW(manager.Get(ids.front()), Error);
}

TEST(OperationManager, ShutdownCancelsRunningAndRefusesNew) {
  OperationManager manager;
  Gate gate;
  const auto op = manager.Start({.kind = "test", .result_type = typeid(Done)},
                                [&](OperationContext& c) { return gate.Run(c); });
  manager.Shutdown();
  const auto done = manager.Get(op.id);
  ASSERT_TRUE(done.done);
  EXPECT_EQ(done.error->code, ErrorCode::kCancelled);
  try {
    manager.Start({.kind = "test", .result_type = typeid(Done)},
                  [](OperationContext&) { return std::any(Done{}); });
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kUnavailable);
    EXPECT_EQ(e.reason(), "SHUTTING_DOWN");
  }
}

TEST(OperationManager, StartWithoutKindIsInvalid) {
  OperationManager manager;
  try {
    manager.Start({}, [](OperationContext&) { return std::any(Done{}); });
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::kInvalidArgument);
    EXPECT_EQ(e.field(), "kind");
  }
}

}  // namespace
}  // namespace cellsrv
