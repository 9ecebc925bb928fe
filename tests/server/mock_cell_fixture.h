#pragma once

// What the in-process API tests against the mock cell share: a Cell with the mock hardware and
// an in-memory database, its ApiServer, stubs on an in-process channel, and small helpers.

#include <atomic>
#include <memory>
#include <string>
#include <thread>
#include <utility>

#include <gtest/gtest.h>
#include <Eigen/Geometry>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operations_service.grpc.pb.h"
#include "cell/v1/robot_service.grpc.pb.h"
#include "cell/v1/sensor_service.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "cellsrv/api/convert_geometry.h"
#include "cellsrv/api/server.h"
#include "cellsrv/api/sim_service.h"
#include "cellsrv/drivers/sim/mock_cell.h"
#include "cellsrv/mock/mock_hardware.h"
#include "cellsrv/storage/database.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"

namespace cellsrv::api::testing {

/// The ErrorInfo reason and `field` metadata of a failed call (empty strings if absent).
inline std::pair<std::string, std::string> ReasonAndField(const grpc::Status& status) {
  google::rpc::Status rich;
  google::rpc::ErrorInfo info;
  if (rich.ParseFromString(status.error_details()) && rich.details_size() == 1) {
    rich.details(0).UnpackTo(&info);
  }
  const auto field = info.metadata().find("field");
  return {info.reason(), field == info.metadata().end() ? "" : field->second};
}

/// Turns the simulated arm's kinematic errors off (link lengths, twists, joint zeros,
/// compliance): the controller's nominal kinematics are then the arm's. Repeatability and the
/// sensors' defects stay.
inline void KinematicErrorsOff(sim::MockCellConfig& config) {
  config.robot.kinematic_errors.link_length_sigma_mm = 0.0;
  config.robot.kinematic_errors.twist_sigma_rad = 0.0;
  config.robot.kinematic_errors.joint_zero_sigma_rad = 0.0;
  config.robot.kinematic_errors.compliance_rad_per_nm.setZero();
}

/// Holds the cell's control lease over a channel: KeepControl with a heartbeat every 20 ms on a
/// thread of its own, until destroyed (then the stream ends, as a client that goes away).
class TestLease {
 public:
  TestLease(const std::shared_ptr<grpc::Channel>& channel, const std::string& client_name)
      : stub_(cell::v1::CellService::NewStub(channel)) {
    stream_ = stub_->KeepControl(&context_);
    cell::v1::KeepControlRequest first;
    first.set_client_name(client_name);
    cell::v1::KeepControlResponse granted;
    if (stream_->Write(first) && stream_->Read(&granted)) lease_id_ = granted.lease_id();
    if (lease_id_.empty()) {
      stream_->WritesDone();
      status_ = stream_->Finish();
      return;
    }
    heartbeat_ = std::thread([this] {
      cell::v1::KeepControlRequest beat;
      cell::v1::KeepControlResponse ack;
      while (!stop_) {
        if (!stream_->Write(beat) || !stream_->Read(&ack)) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    });
  }
  ~TestLease() { End(); }

  /// Ends the stream (the server ends the lease: the deadman).
  void End() {
    if (finished_) return;
    finished_ = true;
    if (lease_id_.empty()) return;
    stop_ = true;
    if (heartbeat_.joinable()) heartbeat_.join();
    stream_->WritesDone();
    status_ = stream_->Finish();
  }

  /// Empty when the lease was refused (see status()).
  const std::string& lease_id() const { return lease_id_; }
  const grpc::Status& status() const { return status_; }
  /// Adds the lease id to a call's metadata.
  void Apply(grpc::ClientContext& context) const {
    context.AddMetadata("cell-lease-id", lease_id_);
  }

 private:
  std::unique_ptr<cell::v1::CellService::Stub> stub_;
  grpc::ClientContext context_;
  std::unique_ptr<
      grpc::ClientReaderWriter<cell::v1::KeepControlRequest, cell::v1::KeepControlResponse>>
      stream_;
  std::string lease_id_;
  grpc::Status status_;
  std::atomic<bool> stop_{false};
  bool finished_ = false;
  std::thread heartbeat_;
};

/// Wire pose <-> transform through the server's own conversion (convert_geometry.h).
inline Eigen::Isometry3d FromWire(const cell::v1::Pose& pose) {
  return FromProto(pose, "pose").ToIsometry();
}
inline cell::v1::Pose ToWire(const Eigen::Isometry3d& T) { return ToProto(Pose::FromIsometry(T)); }

/// A fixture running the real services against the mock cell (seed, clock rate given).
class MockCellApiTest : public ::testing::Test {
 protected:
  MockCellApiTest(std::uint64_t seed, double real_time_factor)
      : seed_(seed), real_time_factor_(real_time_factor) {}

  void SetUp() override {
    config_.seed = seed_;
    config_.real_time_factor = real_time_factor_;
    ConfigureMock(config_);
    StartCell();
  }

  /// Builds the mock cell, the Cell on `database_path_`, the server, the stubs and the lease.
  void StartCell() {
    auto hardware = std::make_unique<MockHardware>(config_);
    mock_ = &hardware->mock();
    cell_ = std::make_unique<Cell>(options_, storage::Database::Open(database_path_),
                                   std::move(hardware));
    server_ =
        std::make_unique<ApiServer>(*cell_, "127.0.0.1:0", std::vector{SimServiceFactory(*mock_)});
    channel_ = server_->InProcessChannel();
    cell_stub_ = cell::v1::CellService::NewStub(channel_);
    robot_stub_ = cell::v1::RobotService::NewStub(channel_);
    sensor_stub_ = cell::v1::SensorService::NewStub(channel_);
    ops_stub_ = cell::v1::OperationsService::NewStub(channel_);
    sim_stub_ = cell::v1::SimService::NewStub(channel_);
    lease_ = std::make_unique<TestLease>(channel_, "test");
    ASSERT_FALSE(lease_->lease_id().empty()) << lease_->status().error_message();
  }

  /// A server restart: everything goes down and comes back on the same database (a file one:
  /// set database_path_) with a fresh mock cell of the same configuration.
  void RestartCell() {
    TearDown();
    StartCell();
  }
  void TearDown() override {
    lease_.reset();
    server_.reset();
    cell_.reset();
  }

  /// Changes the mock cell's configuration before the cell is built (errors off, ...).
  virtual void ConfigureMock(sim::MockCellConfig& /*config*/) {}

  /// Adds the fixture's lease to a call.
  void Lease(grpc::ClientContext& context) const { lease_->Apply(context); }

  /// The robot's latest state.
  cell::v1::RobotState State() {
    grpc::ClientContext context;
    cell::v1::GetRobotStateResponse response;
    EXPECT_TRUE(robot_stub_->GetRobotState(&context, {}, &response).ok());
    return response.state();
  }

  /// Waits up to 60 s for an operation to end and returns it.
  cell::v1::Operation Wait(const std::string& name) {
    grpc::ClientContext context;
    cell::v1::WaitOperationRequest request;
    request.set_name(name);
    request.mutable_timeout()->set_seconds(60);
    cell::v1::WaitOperationResponse response;
    EXPECT_TRUE(ops_stub_->WaitOperation(&context, request, &response).ok());
    return response.operation();
  }

  std::uint64_t seed_;
  double real_time_factor_;
  sim::MockCellConfig config_;
  std::string database_path_ = ":memory:";
  Cell::Options options_;
  sim::MockCell* mock_ = nullptr;
  std::unique_ptr<Cell> cell_;
  std::unique_ptr<ApiServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<cell::v1::CellService::Stub> cell_stub_;
  std::unique_ptr<cell::v1::RobotService::Stub> robot_stub_;
  std::unique_ptr<cell::v1::SensorService::Stub> sensor_stub_;
  std::unique_ptr<cell::v1::OperationsService::Stub> ops_stub_;
  std::unique_ptr<cell::v1::SimService::Stub> sim_stub_;
  std::unique_ptr<TestLease> lease_;
};

}  // namespace cellsrv::api::testing
