#pragma once

// What the in-process API tests against the mock cell share: a Cell with the mock hardware and
// an in-memory database, its ApiServer, stubs on an in-process channel, and small helpers.

#include <memory>
#include <string>
#include <utility>

#include <gtest/gtest.h>
#include <Eigen/Geometry>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operation.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "cellsrv/drivers/sim/mock_cell.h"
#include "cellsrv/storage/database.h"
#include "google/rpc/error_details.pb.h"
#include "google/rpc/status.pb.h"
#include "server/api/convert.h"
#include "server/api/server.h"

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

/// Wire pose <-> transform through the server's own conversion (server/api/convert.h).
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
    sim::MockCellConfig config;
    config.seed = seed_;
    config.real_time_factor = real_time_factor_;
    cell_ = std::make_unique<Cell>(Cell::Options{}, storage::Database::Open(":memory:"),
                                   MakeMockHardware(config));
    server_ = std::make_unique<ApiServer>(*cell_, "127.0.0.1:0");
    auto channel = server_->InProcessChannel();
    cell_stub_ = cell::v1::CellService::NewStub(channel);
    ops_stub_ = cell::v1::OperationsService::NewStub(channel);
    sim_stub_ = cell::v1::SimService::NewStub(channel);
  }
  void TearDown() override {
    server_.reset();
    cell_.reset();
  }

  std::uint64_t seed_;
  double real_time_factor_;
  std::unique_ptr<Cell> cell_;
  std::unique_ptr<ApiServer> server_;
  std::unique_ptr<cell::v1::CellService::Stub> cell_stub_;
  std::unique_ptr<cell::v1::OperationsService::Stub> ops_stub_;
  std::unique_ptr<cell::v1::SimService::Stub> sim_stub_;
};

}  // namespace cellsrv::api::testing
