// The real services over a gRPC channel against an in-memory database: bad input gets
// INVALID_ARGUMENT naming the field, unknown operations NOT_FOUND, and operations can be
// listed, watched, waited for and cancelled.

#include <atomic>
#include <filesystem>
#include <thread>

#include <gmock/gmock.h>
#include <google/protobuf/util/time_util.h>
#include <gtest/gtest.h>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operations_service.grpc.pb.h"
#include "cell/v1/robot_service.grpc.pb.h"
#include "cell/v1/sensor_service.grpc.pb.h"
#include "cellsrv/api/server.h"
#include "cellsrv/drivers/sim/mock_cell.h"
#include "cellsrv/mock/mock_hardware.h"
#include "cellsrv/storage/database.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"

namespace cellsrv::api {
namespace {

using ::testing::HasSubstr;
namespace v1 = cell::v1;

struct ErrorDetails {
  std::string reason;
  std::string field;
};

ErrorDetails Details(const grpc::Status& status) {
  google::rpc::Status rich;
  EXPECT_TRUE(rich.ParseFromString(status.error_details())) << status.error_message();
  EXPECT_EQ(rich.code(), static_cast<int>(status.error_code()));
  EXPECT_EQ(rich.details_size(), 1);
  google::rpc::ErrorInfo info;
  if (rich.details_size() == 1) {
    EXPECT_TRUE(rich.details(0).UnpackTo(&info));
  }
  EXPECT_EQ(info.domain(), "cell.v1");
  const auto field = info.metadata().find("field");
  return {info.reason(), field == info.metadata().end() ? "" : field->second};
}

class ApiTest : public ::testing::Test {
 protected:
  void SetUp() override {
    data_dir_ = std::filesystem::temp_directory_path() /
                ("cellsrv-api-" + std::to_string(::getpid()) + "-" +
                 ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(data_dir_);
    cell_ = std::make_unique<Cell>(
        Cell::Options{.kind = CellKind::kMock, .data_dir = data_dir_, .backup_pages_per_step = 1},
        storage::Database::Open(":memory:"), std::make_unique<MockHardware>(sim::MockCellConfig{}));
    server_ = std::make_unique<ApiServer>(*cell_, "127.0.0.1:0");
    auto channel = server_->InProcessChannel();
    cell_stub_ = v1::CellService::NewStub(channel);
    ops_stub_ = v1::OperationsService::NewStub(channel);
  }
  void TearDown() override {
    release_ = true;
    server_.reset();
    cell_.reset();
    std::filesystem::remove_all(data_dir_);
  }

  // Starts an operation that runs until released or cancelled, reporting progress.
  // Its result is a BackupResult, so that the registry has a wire form for it.
  OperationSnapshot StartGatedOperation(std::vector<std::string> devices = {}) {
    return cell_->operations().Start(
        {.kind = "test_gate", .result_type = typeid(BackupResult), .devices = std::move(devices)},
        [this](OperationContext& c) -> std::any {
          for (int i = 0; !release_; ++i) {
            c.ThrowIfCancelled();
            c.ReportProgress("step " + std::to_string(i / 10), std::min(i, 99));
            std::this_thread::sleep_for(std::chrono::milliseconds(2));
          }
          return BackupResult{};
        });
  }

  grpc::Status Get(const std::string& name, v1::GetOperationResponse* response) {
    grpc::ClientContext context;
    v1::GetOperationRequest request;
    request.set_name(name);
    return ops_stub_->GetOperation(&context, request, response);
  }

  v1::Operation Wait(const std::string& name, int timeout_ms) {
    grpc::ClientContext context;
    v1::WaitOperationRequest request;
    request.set_name(name);
    *request.mutable_timeout() =
        google::protobuf::util::TimeUtil::MillisecondsToDuration(timeout_ms);
    v1::WaitOperationResponse response;
    const auto status = ops_stub_->WaitOperation(&context, request, &response);
    EXPECT_TRUE(status.ok()) << status.error_message();
    return response.operation();
  }

  std::filesystem::path data_dir_;
  std::atomic<bool> release_{false};
  std::unique_ptr<Cell> cell_;
  std::unique_ptr<ApiServer> server_;
  std::unique_ptr<v1::CellService::Stub> cell_stub_;
  std::unique_ptr<v1::OperationsService::Stub> ops_stub_;
};

TEST_F(ApiTest, GetCellInfoDescribesTheServer) {
  grpc::ClientContext context;
  v1::GetCellInfoResponse response;
  ASSERT_TRUE(cell_stub_->GetCellInfo(&context, {}, &response).ok());
  EXPECT_EQ(response.info().server_version(), Cell::version());
  EXPECT_EQ(response.info().cell_kind(), v1::CELL_KIND_MOCK);
  EXPECT_EQ(response.info().database_path(), ":memory:");
  EXPECT_EQ(response.info().database_schema_version(),
            storage::Database::supported_schema_version());
  EXPECT_GT(response.info().start_time().seconds(), 0);
  // The robot, the laser scanner and the three cameras, all ACTIVE.
  ASSERT_EQ(response.info().drivers_size(), 5);
  const std::vector<std::pair<std::string, std::string>> expected = {{"robot", "robot"},
                                                                     {"scanner", "scanner"},
                                                                     {"tool_a", "camera"},
                                                                     {"tool_b", "camera"},
                                                                     {"overhead", "camera"}};
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(response.info().drivers(i).id(), expected[i].first);
    EXPECT_EQ(response.info().drivers(i).type(), expected[i].second);
    EXPECT_EQ(response.info().drivers(i).state(), v1::LIFECYCLE_STATE_ACTIVE);
  }
}

TEST_F(ApiTest, MalformedOperationNameIsInvalidArgumentNamingTheField) {
  for (const std::string bad :
       {"bogus", "operations/", "operations/Upper", "paths/p1", "operations/a/b"}) {
    v1::GetOperationResponse response;
    const auto status = Get(bad, &response);
    ASSERT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << bad;
    EXPECT_THAT(status.error_message(), HasSubstr("name")) << bad;
    const auto details = Details(status);
    EXPECT_EQ(details.reason, "INVALID_RESOURCE_NAME") << bad;
    EXPECT_EQ(details.field, "name") << bad;
  }
}

TEST_F(ApiTest, MissingRequiredNameIsInvalidArgument) {
  v1::GetOperationResponse response;
  const auto status = Get("", &response);
  ASSERT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(status.error_message(), "name is required");
  EXPECT_EQ(Details(status).reason, "REQUIRED_FIELD_MISSING");
  EXPECT_EQ(Details(status).field, "name");

  grpc::ClientContext context;
  v1::CancelOperationRequest cancel;
  v1::CancelOperationResponse cancelled;
  const auto cancel_status = ops_stub_->CancelOperation(&context, cancel, &cancelled);
  EXPECT_EQ(cancel_status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(Details(cancel_status).field, "name");
}

TEST_F(ApiTest, UnknownOperationIsNotFound) {
  v1::GetOperationResponse response;
  const auto status = Get("operations/op-none-1", &response);
  ASSERT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_THAT(status.error_message(), HasSubstr("operations/op-none-1"));
  EXPECT_EQ(Details(status).reason, "OPERATION_NOT_FOUND");

  grpc::ClientContext context;
  v1::WatchOperationRequest request;
  request.set_name("operations/op-none-1");
  auto reader = ops_stub_->WatchOperation(&context, request);
  v1::WatchOperationResponse message;
  EXPECT_FALSE(reader->Read(&message));
  EXPECT_EQ(reader->Finish().error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(ApiTest, BackupRunsAsAnOperationWithProgressAndResult) {
  // Give the database some pages so that the copy takes several steps.
  cell_->WithDatabase([](storage::Database& db) {
    db.Execute(
        "CREATE TABLE filler(x BLOB); WITH RECURSIVE n(i) AS (SELECT 1 UNION ALL "
        "SELECT i+1 FROM n WHERE i < 64) INSERT INTO filler SELECT randomblob(4000) FROM n;");
  });
  grpc::ClientContext context;
  v1::BackupDatabaseRequest request;
  request.set_backup_id("nightly-1");
  v1::BackupDatabaseResponse response;
  ASSERT_TRUE(cell_stub_->BackupDatabase(&context, request, &response).ok());
  const auto& started = response.operation();
  EXPECT_EQ(started.metadata().kind(), "backup_database");

  // Watch it to the end: progress only grows, the last message is done with a result.
  grpc::ClientContext watch_context;
  v1::WatchOperationRequest watch;
  watch.set_name(started.name());
  auto reader = ops_stub_->WatchOperation(&watch_context, watch);
  v1::WatchOperationResponse message;
  double percent = -1;
  v1::Operation last;
  while (reader->Read(&message)) {
    EXPECT_GE(message.operation().metadata().progress_percent(), percent);
    percent = message.operation().metadata().progress_percent();
    last = message.operation();
  }
  ASSERT_TRUE(reader->Finish().ok());
  ASSERT_TRUE(last.done());
  ASSERT_TRUE(last.has_response()) << last.error().message();
  v1::BackupDatabaseResult result;
  ASSERT_TRUE(last.response().UnpackTo(&result));
  EXPECT_EQ(result.path(), (data_dir_ / "backups" / "nightly-1.sqlite3").string());
  EXPECT_TRUE(std::filesystem::exists(result.path()));
  EXPECT_EQ(result.size_bytes(), static_cast<int64_t>(std::filesystem::file_size(result.path())));
  EXPECT_GT(result.page_count(), 64);
  // The copy is a sound database with the same rows.
  auto copy = storage::Database::Open(result.path());
  EXPECT_EQ(copy->IntegrityCheck(), "ok");
  const auto rows = copy->Query("SELECT count(*) FROM filler");
  EXPECT_EQ(std::get<std::int64_t>(rows.rows.at(0).at(0)), 64);

  // The same id again is refused: a backup never overwrites.
  grpc::ClientContext again_context;
  v1::BackupDatabaseResponse again;
  const auto status = cell_stub_->BackupDatabase(&again_context, request, &again);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::ALREADY_EXISTS);
  EXPECT_EQ(Details(status).field, "backup_id");
}

TEST_F(ApiTest, BadBackupIdIsInvalidArgument) {
  grpc::ClientContext context;
  v1::BackupDatabaseRequest request;
  request.set_backup_id("Bad_ID");
  v1::BackupDatabaseResponse response;
  const auto status = cell_stub_->BackupDatabase(&context, request, &response);
  ASSERT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(Details(status).field, "backup_id");
  EXPECT_THAT(status.error_message(), HasSubstr("Bad_ID"));
}

TEST_F(ApiTest, WaitReturnsRunningOperationAtTimeoutAndDoneOperationAtOnce) {
  const auto op = StartGatedOperation();
  const auto waited = Wait(op.name(), 50);
  EXPECT_FALSE(waited.done());
  release_ = true;
  const auto done = Wait(op.name(), 10000);
  EXPECT_TRUE(done.done());
  EXPECT_TRUE(done.has_response());
}

TEST_F(ApiTest, CancelEndsTheOperationCancelled) {
  const auto op = StartGatedOperation();
  grpc::ClientContext context;
  v1::CancelOperationRequest request;
  request.set_name(op.name());
  v1::CancelOperationResponse response;
  ASSERT_TRUE(ops_stub_->CancelOperation(&context, request, &response).ok());
  EXPECT_TRUE(response.operation().metadata().cancel_requested());
  const auto done = Wait(op.name(), 10000);
  ASSERT_TRUE(done.done());
  ASSERT_TRUE(done.has_error());
  EXPECT_EQ(done.error().code(), static_cast<int>(grpc::StatusCode::CANCELLED));
  google::rpc::ErrorInfo info;
  ASSERT_EQ(done.error().details_size(), 1);
  ASSERT_TRUE(done.error().details(0).UnpackTo(&info));
  EXPECT_EQ(info.reason(), "CANCELLED");
}

TEST_F(ApiTest, WatchStreamsProgressUntilDone) {
  const auto op = StartGatedOperation();
  grpc::ClientContext context;
  v1::WatchOperationRequest request;
  request.set_name(op.name());
  auto reader = ops_stub_->WatchOperation(&context, request);
  v1::WatchOperationResponse message;
  int updates = 0;
  while (reader->Read(&message)) {
    if (++updates == 5) release_ = true;
    if (message.operation().done()) break;
  }
  EXPECT_TRUE(message.operation().done());
  EXPECT_GE(updates, 5);
  EXPECT_TRUE(reader->Finish().ok());
}

TEST_F(ApiTest, ListPagesNewestFirstAndFilters) {
  std::vector<std::string> names;
  for (int i = 0; i < 5; ++i) {
    const auto op = cell_->operations().Start(
        {.kind = i % 2 ? "odd" : "even", .result_type = typeid(BackupResult)},
        [](OperationContext&) { return std::any(BackupResult{}); });
    cell_->operations().WaitDone(op.id, std::chrono::steady_clock::now() + std::chrono::seconds(5));
    names.push_back(op.name());
  }
  std::vector<std::string> listed;
  v1::ListOperationsRequest request;
  request.set_page_size(2);
  do {
    grpc::ClientContext context;
    v1::ListOperationsResponse page;
    ASSERT_TRUE(ops_stub_->ListOperations(&context, request, &page).ok());
    EXPECT_LE(page.operations_size(), 2);
    for (const auto& op : page.operations()) listed.push_back(op.name());
    request.set_page_token(page.next_page_token());
  } while (!request.page_token().empty());
  EXPECT_EQ(listed, std::vector<std::string>(names.rbegin(), names.rend()));

  grpc::ClientContext context;
  v1::ListOperationsRequest filtered;
  filtered.set_filter("kind = \"odd\" AND done = true");
  v1::ListOperationsResponse odd;
  ASSERT_TRUE(ops_stub_->ListOperations(&context, filtered, &odd).ok());
  ASSERT_EQ(odd.operations_size(), 2);
  EXPECT_EQ(odd.operations(0).name(), names[3]);

  for (const std::string bad : {"done = maybe", "kind = odd", "color = \"red\""}) {
    grpc::ClientContext bad_context;
    v1::ListOperationsRequest bad_request;
    bad_request.set_filter(bad);
    v1::ListOperationsResponse ignored;
    const auto status = ops_stub_->ListOperations(&bad_context, bad_request, &ignored);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << bad;
    EXPECT_EQ(Details(status).field, "filter") << bad;
  }
}

TEST_F(ApiTest, CellStateShowsRunningAndMotionOperations) {
  const auto op = StartGatedOperation({kRobotDevice});
  grpc::ClientContext context;
  v1::GetCellStateResponse response;
  ASSERT_TRUE(cell_stub_->GetCellState(&context, {}, &response).ok());
  EXPECT_EQ(response.state().mode(), v1::CELL_MODE_BUSY);
  EXPECT_EQ(response.state().motion_operation(), op.name());
  ASSERT_EQ(response.state().running_operations_size(), 1);
  release_ = true;
  Wait(op.name(), 10000);
  grpc::ClientContext idle_context;
  ASSERT_TRUE(cell_stub_->GetCellState(&idle_context, {}, &response).ok());
  EXPECT_EQ(response.state().mode(), v1::CELL_MODE_IDLE);
}

}  // namespace
}  // namespace cellsrv::api
