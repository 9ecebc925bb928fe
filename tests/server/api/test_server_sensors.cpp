// The sensors through the real services over a gRPC channel against the mock cell: profiles
// from the laser scanner (latest, stream, snapshot), camera images as PNG, input validation, and
// the simulation API for the sensors (truth, feature curve, part placement, scanner faults).

#include <cmath>
#include <thread>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operations_service.grpc.pb.h"
#include "cell/v1/robot_service.grpc.pb.h"
#include "cell/v1/sensor_service.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "cellsrv/api/server.h"
#include "cellsrv/drivers/sim/mock_cell.h"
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

const v1::DriverInfo* FindDriver(const v1::CellInfo& info, const std::string& id) {
  for (const auto& d : info.drivers()) {
    if (d.id() == id) return &d;
  }
  return nullptr;
}

class SensorApiTest : public testing::MockCellApiTest {
 protected:
  SensorApiTest() : MockCellApiTest(/*seed=*/11, /*real_time_factor=*/5.0) {}

  v1::GetSensorTruthResponse Truth() {
    grpc::ClientContext context;
    v1::GetSensorTruthResponse response;
    EXPECT_TRUE(sim_stub_->GetSensorTruth(&context, {}, &response).ok());
    return response;
  }

  v1::CellInfo Info() {
    grpc::ClientContext context;
    v1::GetCellInfoResponse response;
    EXPECT_TRUE(cell_stub_->GetCellInfo(&context, {}, &response).ok());
    return response.info();
  }

  // Moves the flange so that the (true) laser frame sits at `p_world` looking straight down,
  // its x axis along world x. Uses the ground-truth mounting only to choose where to go.
  void MoveLaserAbove(const Eigen::Vector3d& p_world) {
    {
      grpc::ClientContext context;
      v1::SetToolRequest request;
      *request.mutable_wrist_tool_pose() = ToWire(Eigen::Isometry3d::Identity());
      v1::SetToolResponse response;
      Lease(context);
      ASSERT_TRUE(robot_stub_->SetTool(&context, request, &response).ok());
    }
    const Eigen::Isometry3d T_wrist_laser = FromWire(Truth().true_wrist_laser_pose());
    Eigen::Isometry3d T_world_laser = Eigen::Isometry3d::Identity();
    T_world_laser.linear() = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();
    T_world_laser.translation() = p_world;
    v1::MoveToRequest request;
    *request.mutable_base_tool_pose() = ToWire(T_world_laser * T_wrist_laser.inverse());
    request.set_speed_fraction(1.0);
    v1::MoveToResponse response;
    {
      grpc::ClientContext context;
      Lease(context);
      const auto status = robot_stub_->MoveTo(&context, request, &response);
      ASSERT_TRUE(status.ok()) << status.error_message();
    }
    grpc::ClientContext context;
    v1::WaitOperationRequest wait;
    wait.set_name(response.operation().name());
    wait.mutable_timeout()->set_seconds(120);
    v1::WaitOperationResponse done;
    ASSERT_TRUE(ops_stub_->WaitOperation(&context, wait, &done).ok());
    ASSERT_TRUE(done.operation().done());
    ASSERT_FALSE(done.operation().has_error()) << done.operation().error().message();
  }
};

TEST_F(SensorApiTest, CellInfoListsTheScannerAndTheCamerasActive) {
  const auto info = Info();
  for (const std::string id : {"scanner", "tool_a", "tool_b", "overhead"}) {
    const auto* d = FindDriver(info, id);
    ASSERT_NE(d, nullptr) << id;
    EXPECT_EQ(d->state(), v1::LIFECYCLE_STATE_ACTIVE) << id;
  }
}

TEST_F(SensorApiTest, ProfilesArriveWithValidPointsWhileTheScannerRuns) {
  // 105 mm above the table, in the middle of the 80 to 130 mm range, clear of part and ball.
  MoveLaserAbove(Eigen::Vector3d(300.0, 250.0, 105.0));
  {
    grpc::ClientContext context;
    v1::GetLatestProfileResponse response;
    const auto status = sensor_stub_->GetLatestProfile(&context, {}, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
    EXPECT_EQ(ReasonAndField(status).first, "NO_PROFILE");
  }
  {
    grpc::ClientContext context;
    v1::StartProfileScannerRequest request;
    request.set_rate_hz(100.0);
    v1::StartProfileScannerResponse response;
    Lease(context);
    ASSERT_TRUE(sensor_stub_->StartProfileScanner(&context, request, &response).ok());
    EXPECT_EQ(response.mode(), v1::SCANNER_MODE_FREE_RUNNING);
  }
  {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    v1::StreamProfilesRequest request;
    request.set_max_messages(5);
    auto reader = sensor_stub_->StreamProfiles(&context, request);
    v1::StreamProfilesResponse message;
    int count = 0;
    std::uint64_t last = 0;
    while (reader->Read(&message)) {
      const auto& p = message.profile();
      EXPECT_GT(p.sequence(), last);
      last = p.sequence();
      ASSERT_EQ(p.y_mm_size(), 1280);
      ASSERT_EQ(p.z_mm_size(), 1280);
      ASSERT_EQ(p.valid_size(), 1280);
      EXPECT_GT(p.valid_count(), 1000);
      // The table 105 mm away (within the robot's accuracy); spikes are valid points too.
      int near_table = 0;
      for (int i = 0; i < p.z_mm_size(); ++i) {
        if (p.valid(i) && std::abs(p.z_mm(i) - 105.0) < 3.0) ++near_table;
      }
      EXPECT_GT(near_table, p.valid_count() * 95 / 100);
      ++count;
    }
    EXPECT_TRUE(reader->Finish().ok());
    EXPECT_EQ(count, 5);
  }
  {
    grpc::ClientContext context;
    v1::GetLatestProfileResponse response;
    ASSERT_TRUE(sensor_stub_->GetLatestProfile(&context, {}, &response).ok());
    EXPECT_GT(response.profile().valid_count(), 1000);
    EXPECT_EQ(response.mode(), v1::SCANNER_MODE_FREE_RUNNING);
  }
  {
    grpc::ClientContext context;
    v1::TriggerProfileResponse response;
    Lease(context);
    const auto status = sensor_stub_->TriggerProfile(&context, {}, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
    EXPECT_EQ(ReasonAndField(status).first, "SCANNER_RUNNING");
  }
  {
    grpc::ClientContext context;
    v1::StopProfileScannerResponse response;
    Lease(context);
    ASSERT_TRUE(sensor_stub_->StopProfileScanner(&context, {}, &response).ok());
    EXPECT_EQ(response.mode(), v1::SCANNER_MODE_IDLE);
  }
  // Stop-and-look once idle.
  grpc::ClientContext context;
  v1::TriggerProfileResponse response;
  Lease(context);
  ASSERT_TRUE(sensor_stub_->TriggerProfile(&context, {}, &response).ok());
  EXPECT_GT(response.profile().valid_count(), 1000);
}

TEST_F(SensorApiTest, BadRateIsRefusedNamingTheField) {
  for (const double rate : {0.0, -5.0, 1e6, std::nan("")}) {
    grpc::ClientContext context;
    v1::StartProfileScannerRequest request;
    request.set_rate_hz(rate);
    v1::StartProfileScannerResponse response;
    Lease(context);
    const auto status = sensor_stub_->StartProfileScanner(&context, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << rate;
    EXPECT_EQ(ReasonAndField(status),
              std::make_pair(std::string("INVALID_RATE"), std::string("rate_hz")));
    EXPECT_THAT(status.error_message(), HasSubstr("rate_hz"));
  }
}

TEST_F(SensorApiTest, GetCameraImageReturnsADecodablePng) {
  for (const std::string id : {"overhead", "tool_a"}) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    v1::GetCameraImageRequest request;
    request.set_camera_id(id);
    v1::GetCameraImageResponse response;
    const auto status = sensor_stub_->GetCameraImage(&context, request, &response);
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_EQ(response.camera_id(), id);
    ASSERT_GE(response.png_data().size(), 8u);
    EXPECT_EQ(response.png_data().substr(1, 3), "PNG");
    const std::vector<unsigned char> bytes(response.png_data().begin(), response.png_data().end());
    const cv::Mat image = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(image.empty()) << id;
    EXPECT_EQ(image.type(), CV_8UC1);
    EXPECT_EQ(image.cols, response.width_px());
    EXPECT_EQ(image.rows, response.height_px());
    EXPECT_GT(response.width_px(), 0);
    EXPECT_EQ(response.sequence(), 1u);
  }
}

TEST_F(SensorApiTest, UnknownCameraIsNotFoundNamingIt) {
  grpc::ClientContext context;
  v1::GetCameraImageRequest request;
  request.set_camera_id("no_such_camera");
  v1::GetCameraImageResponse response;
  const auto status = sensor_stub_->GetCameraImage(&context, request, &response);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
  EXPECT_EQ(ReasonAndField(status),
            std::make_pair(std::string("CAMERA_NOT_FOUND"), std::string("camera_id")));
  EXPECT_THAT(status.error_message(), HasSubstr("no_such_camera"));
  EXPECT_THAT(status.error_message(), HasSubstr("tool_a"));

  grpc::ClientContext empty_context;
  request.clear_camera_id();
  const auto empty = sensor_stub_->GetCameraImage(&empty_context, request, &response);
  EXPECT_EQ(empty.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(ReasonAndField(empty).second, "camera_id");
}

TEST_F(SensorApiTest, SensorTruthHasTheMountingsCamerasPartAndBall) {
  const auto truth = Truth();
  auto* mock = mock_;
  ASSERT_NE(mock, nullptr);
  EXPECT_TRUE(
      FromWire(truth.true_wrist_laser_pose()).isApprox(mock->Truth().T_wrist_laser(), 1e-9));
  ASSERT_EQ(truth.cameras_size(), 3);
  EXPECT_EQ(truth.cameras(0).camera_id(), "tool_a");
  EXPECT_GT(truth.cameras(0).intrinsics().fx_px(), 0.0);
  EXPECT_NEAR(truth.ball_diameter_mm(), 25.4, 1e-9);
  EXPECT_NEAR(truth.ball_center().x_mm(), 350.0, 1e-9);
  EXPECT_NEAR(truth.world_part_pose().position().x_mm(), 450.0, 1e-9);
}

TEST_F(SensorApiTest, PlacePartChangesThePartPoseInTheTruthAndTheFeatureCurve) {
  const auto before = Truth().world_part_pose();
  {
    grpc::ClientContext context;
    v1::PlacePartRequest request;
    request.set_random_seed(42);
    v1::PlacePartResponse response;
    ASSERT_TRUE(sim_stub_->PlacePart(&context, request, &response).ok());
    const auto after = Truth().world_part_pose();
    EXPECT_FALSE(FromWire(after).isApprox(FromWire(before), 1e-6));
    EXPECT_TRUE(FromWire(after).isApprox(FromWire(response.world_part_pose()), 1e-12));
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.translation() << 400.0, 50.0, 0.0;
  T.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  {
    grpc::ClientContext context;
    v1::PlacePartRequest request;
    *request.mutable_world_part_pose() = ToWire(T);
    v1::PlacePartResponse response;
    ASSERT_TRUE(sim_stub_->PlacePart(&context, request, &response).ok());
    EXPECT_TRUE(FromWire(Truth().world_part_pose()).isApprox(T, 1e-9));
  }
  grpc::ClientContext context;
  v1::GetFeatureCurveResponse curve;
  ASSERT_TRUE(sim_stub_->GetFeatureCurve(&context, {}, &curve).ok());
  ASSERT_EQ(curve.part_curves_size(), 1);
  ASSERT_EQ(curve.world_curves_size(), 1);
  const auto& part = curve.part_curves(0);
  const auto& world = curve.world_curves(0);
  ASSERT_GT(part.points_size(), 1000);  // 300 mm at 0.25 mm spacing
  ASSERT_EQ(world.points_size(), part.points_size());
  for (int i = 0; i < part.points_size(); i += 100) {
    const Eigen::Vector3d p(part.points(i).x_mm(), part.points(i).y_mm(), part.points(i).z_mm());
    const Eigen::Vector3d w(world.points(i).x_mm(), world.points(i).y_mm(), world.points(i).z_mm());
    EXPECT_LT((T * p - w).norm(), 1e-6) << "point " << i;
  }

  grpc::ClientContext bad_context;
  v1::PlacePartResponse response;
  const auto status = sim_stub_->PlacePart(&bad_context, {}, &response);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(ReasonAndField(status).second, "placement");
}

TEST_F(SensorApiTest, ScannerDisconnectShowsTheScannerInFaultAndReconnectRecovers) {
  auto inject = [&](v1::ScannerFault fault) {
    grpc::ClientContext context;
    v1::InjectScannerFaultRequest request;
    request.set_fault(fault);
    v1::InjectScannerFaultResponse response;
    const auto status = sim_stub_->InjectScannerFault(&context, request, &response);
    EXPECT_TRUE(status.ok()) << status.error_message();
  };
  inject(v1::SCANNER_FAULT_DISCONNECT);
  const auto info = Info();
  const auto* scanner = FindDriver(info, "scanner");
  ASSERT_NE(scanner, nullptr);
  EXPECT_EQ(scanner->state(), v1::LIFECYCLE_STATE_FAULT);
  EXPECT_FALSE(scanner->fault_reason().empty());
  {
    grpc::ClientContext context;
    v1::GetCellStateResponse response;
    ASSERT_TRUE(cell_stub_->GetCellState(&context, {}, &response).ok());
    EXPECT_EQ(response.state().mode(), v1::CELL_MODE_FAULT);
  }
  {
    grpc::ClientContext context;
    v1::StartProfileScannerRequest request;
    request.set_rate_hz(100.0);
    v1::StartProfileScannerResponse response;
    Lease(context);
    EXPECT_EQ(sensor_stub_->StartProfileScanner(&context, request, &response).error_code(),
              grpc::StatusCode::FAILED_PRECONDITION);
  }
  inject(v1::SCANNER_FAULT_RECONNECT);
  const auto after = Info();
  EXPECT_EQ(FindDriver(after, "scanner")->state(), v1::LIFECYCLE_STATE_ACTIVE);
}

TEST_F(SensorApiTest, ScannerFaultArgumentsAreValidated) {
  struct Case {
    v1::ScannerFault fault;
    int duration_ms;
    double noise_sigma_mm;
    const char* field;
  };
  for (const Case& c : {Case{v1::SCANNER_FAULT_DROPOUT_BURST, 0, 0.0, "duration_ms"},
                        Case{v1::SCANNER_FAULT_NOISE_LEVEL, 0, 50.0, "noise_sigma_mm"},
                        Case{v1::SCANNER_FAULT_UNSPECIFIED, 0, 0.0, "fault"}}) {
    grpc::ClientContext context;
    v1::InjectScannerFaultRequest request;
    request.set_fault(c.fault);
    request.set_duration_ms(c.duration_ms);
    request.set_noise_sigma_mm(c.noise_sigma_mm);
    v1::InjectScannerFaultResponse response;
    const auto status = sim_stub_->InjectScannerFault(&context, request, &response);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << c.field;
    EXPECT_EQ(ReasonAndField(status).second, c.field);
  }
}

}  // namespace
}  // namespace cellsrv::api
