// TeachingService's edge models against the mock cell: learned from a live profile of the
// default part's fillet, stored and read back, located further along the edge and measured
// against the part's true feature curve; bad requests refused naming the field.
//
// Figures are printed with "[figure]".

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>

#include <gtest/gtest.h>

#include "cell/v1/teaching_service.grpc.pb.h"
#include "cellsrv/api/convert_sensor.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/path_repository.h"
#include "cellsrv/teaching/coarse_path.h"
#include "mock_cell_fixture.h"

namespace cellsrv::api::testing {
namespace {

namespace v1 = cell::v1;

// Distance from `q` to the polyline `line` (two points or more).
double ToPolyline(const Eigen::Vector3d& q, const std::vector<Eigen::Vector3d>& line) {
  double best = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i + 1 < line.size(); ++i) {
    const Eigen::Vector3d d = line[i + 1] - line[i];
    const double t = std::clamp((q - line[i]).dot(d) / d.squaredNorm(), 0.0, 1.0);
    best = std::min(best, (line[i] + t * d - q).norm());
  }
  return best;
}

struct Deviation {
  double rms = 0.0;
  double max = 0.0;
};

// How far `points` lie from the polyline `line`.
Deviation DeviationFrom(const std::vector<Eigen::Vector3d>& points,
                        const std::vector<Eigen::Vector3d>& line) {
  Deviation out;
  double sum = 0.0;
  for (const Eigen::Vector3d& q : points) {
    const double d = ToPolyline(q, line);
    out.max = std::max(out.max, d);
    sum += d * d;
  }
  out.rms = std::sqrt(sum / static_cast<double>(std::max<std::size_t>(1, points.size())));
  return out;
}

class TeachingTest : public MockCellApiTest {
 protected:
  TeachingTest() : MockCellApiTest(28, 10.0) {}

  void SetUp() override {
    MockCellApiTest::SetUp();
    teaching_stub_ = v1::TeachingService::NewStub(channel_);
    const sim::FilletedBlock block = sim::MakeFilletedBlock();
    const Eigen::Isometry3d T_base_part =
        mock_->Truth().T_world_base().inverse() * mock_->Truth().T_world_part();
    for (const auto& p : block.feature_curve_part) feature_.push_back(T_base_part * p);
    for (const auto& p : block.corner_curve_part) corner_.push_back(T_base_part * p);
  }

  CommandContext Command() const { return {lease_->lease_id(), false}; }

  // Puts the laser 105 mm out along the fillet's bisector at the feature point `i`, its x along
  // the edge (planned with the mounting drawing: the scanner is not calibrated here), and
  // exposes one profile.
  Profile LookAt(std::size_t i) {
    const Eigen::Vector3d n = (corner_[i] - feature_[i]).normalized();  // out, bisecting
    return LookAtFeature(feature_[i], n, (feature_[i + 5] - feature_[i - 5]).normalized());
  }

  // The same at a feature point `p` (base frame) with normal `n` and tangent `x`.
  Profile LookAtFeature(const Eigen::Vector3d& p, const Eigen::Vector3d& n, Eigen::Vector3d x) {
    x = (x - x.dot(n) * n).normalized();
    Eigen::Isometry3d T_base_laser = Eigen::Isometry3d::Identity();
    T_base_laser.linear().col(0) = x;
    T_base_laser.linear().col(2) = -n;
    T_base_laser.linear().col(1) = (-n).cross(x);
    T_base_laser.translation() = p + 105.0 * n;
    const Eigen::Isometry3d T_wrist_laser =
        Pose{Eigen::Vector3d(20.0, 0.0, 45.0), Eigen::Quaterniond::Identity()}.ToIsometry();
    MoveRequest move;
    move.target = Pose::FromIsometry(T_base_laser * T_wrist_laser.inverse() *
                                     mock_->robot().tool().ToIsometry());
    const auto op = cell_->StartMoveTo(move, Command());
    const auto done = cell_->operations().WaitDone(
        op.id, std::chrono::steady_clock::now() + std::chrono::minutes(2));
    EXPECT_FALSE(done.error.has_value()) << done.error->message;
    const CellTime until = cell_->now() + std::chrono::milliseconds(1500);  // settle
    while (cell_->now() < until) std::this_thread::sleep_for(std::chrono::milliseconds(2));
    return cell_->TriggerProfile(false, Command()).profile;
  }

  // Distance from a base point to the true feature polyline (0.1 mm apart, so the nearest
  // segment is enough).
  double DistanceToFeature(const Eigen::Vector3d& q) const { return ToPolyline(q, feature_); }

  std::unique_ptr<v1::TeachingService::Stub> teaching_stub_;
  std::vector<Eigen::Vector3d> feature_;
  std::vector<Eigen::Vector3d> corner_;
};

TEST_F(TeachingTest, AFilletLearnedFromALiveProfileIsFoundAlongTheEdgeOnTheTrueCurve) {
  const std::size_t start = 300;  // 30 mm along the edge
  const Profile sample = LookAt(start);
  ASSERT_GT(sample.num_valid(), 500u);

  v1::CreateEdgeModelRequest create;
  create.set_edge_model_id("fillet-r4");
  create.set_display_name("default part's fillet");
  create.set_type(v1::EDGE_TYPE_FILLET);
  create.set_region_y_min_mm(-12.0);
  create.set_region_y_max_mm(12.0);
  v1::CreateEdgeModelResponse created;
  {
    grpc::ClientContext context;
    const grpc::Status status = teaching_stub_->CreateEdgeModel(&context, create, &created);
    ASSERT_TRUE(status.ok()) << status.error_message();
  }
  const v1::EdgeModel& model = created.edge_model();
  std::printf(
      "[figure] learned fillet: radius %.3f mm (true 4), angle %.2f deg (true 90), noise "
      "%.4f mm\n",
      model.fillet_radius_mm(), model.feature_angle_deg(), model.sample_noise_mm());
  EXPECT_EQ(model.name(), "edgeModels/fillet-r4");
  EXPECT_TRUE(model.convex());
  EXPECT_NEAR(model.fillet_radius_mm(), 4.0, 0.3);
  EXPECT_NEAR(model.feature_angle_deg(), 90.0, 2.0);
  EXPECT_EQ(model.sample_profile().sequence(), sample.sequence);

  // Stored: Get returns it with the sample profile, List without, a second create with the
  // same id is ALREADY_EXISTS.
  {
    grpc::ClientContext context;
    v1::GetEdgeModelRequest get;
    get.set_name("edgeModels/fillet-r4");
    v1::GetEdgeModelResponse got;
    ASSERT_TRUE(teaching_stub_->GetEdgeModel(&context, get, &got).ok());
    EXPECT_EQ(got.edge_model().fillet_radius_mm(), model.fillet_radius_mm());
    EXPECT_EQ(got.edge_model().sample_profile().y_mm_size(), static_cast<int>(sample.size()));
    grpc::ClientContext list_context;
    v1::ListEdgeModelsResponse listed;
    ASSERT_TRUE(teaching_stub_->ListEdgeModels(&list_context, {}, &listed).ok());
    ASSERT_EQ(listed.edge_models_size(), 1);
    EXPECT_FALSE(listed.edge_models(0).has_sample_profile());
    grpc::ClientContext again_context;
    v1::CreateEdgeModelResponse again;
    EXPECT_EQ(teaching_stub_->CreateEdgeModel(&again_context, create, &again).error_code(),
              grpc::StatusCode::ALREADY_EXISTS);
  }

  // Located in new profiles along the edge, and against the truth: the point in the laser
  // plane through the physical laser pose at the trigger.
  double worst = 0.0;
  for (const std::size_t i : {std::size_t{600}, std::size_t{1300}, std::size_t{2400}}) {
    const Profile profile = LookAt(i);
    grpc::ClientContext context;
    v1::LocateEdgeRequest locate;
    locate.set_edge_model("edgeModels/fillet-r4");
    v1::LocateEdgeResponse located;
    ASSERT_TRUE(teaching_stub_->LocateEdge(&context, locate, &located).ok());
    ASSERT_EQ(located.status(), v1::EDGE_LOCATE_STATUS_FOUND) << located.message();
    EXPECT_EQ(located.profile_sequence(), profile.sequence);
    const auto flange = mock_->Truth().T_base_wrist_at_trigger(profile.sequence);
    ASSERT_TRUE(flange.has_value());
    const Eigen::Vector3d q = *flange * mock_->Truth().T_wrist_laser() *
                              Eigen::Vector3d(0.0, located.point_y_mm(), located.point_z_mm());
    const double d = DistanceToFeature(q);
    worst = std::max(worst, d);
    std::printf(
        "[figure] feature point %zu: %.4f mm from the true curve, orientation %.2f deg, "
        "score %.3f, %d candidates\n",
        i, d, located.orientation_deg(), located.score(), located.candidates_size());
  }
  // The sensor's 0.03 mm noise and the fillet's 16 facets (0.02 mm off the circle).
  EXPECT_LT(worst, 0.05);

  // A profile of the flat top face only has no fillet: not found, never a point.
  {
    v1::Profile flat = ToProto(sample);
    for (int k = 0; k < flat.y_mm_size(); ++k) {
      flat.set_z_mm(k, 100.0 + 0.01 * flat.y_mm(k));
      flat.set_valid(k, true);
    }
    grpc::ClientContext context;
    v1::LocateEdgeRequest locate;
    locate.set_edge_model("edgeModels/fillet-r4");
    *locate.mutable_profile() = flat;
    v1::LocateEdgeResponse located;
    ASSERT_TRUE(teaching_stub_->LocateEdge(&context, locate, &located).ok());
    EXPECT_EQ(located.status(), v1::EDGE_LOCATE_STATUS_NOT_FOUND);
    EXPECT_FALSE(located.message().empty());
  }

  // Deleted, it is gone.
  grpc::ClientContext context;
  v1::DeleteEdgeModelRequest del;
  del.set_name("edgeModels/fillet-r4");
  v1::DeleteEdgeModelResponse deleted;
  ASSERT_TRUE(teaching_stub_->DeleteEdgeModel(&context, del, &deleted).ok());
  grpc::ClientContext get_context;
  v1::GetEdgeModelRequest get;
  get.set_name("edgeModels/fillet-r4");
  v1::GetEdgeModelResponse got;
  EXPECT_EQ(teaching_stub_->GetEdgeModel(&get_context, get, &got).error_code(),
            grpc::StatusCode::NOT_FOUND);
}

TEST_F(TeachingTest, BadRequestsAreRefusedNamingTheField) {
  const auto field_of = [](const grpc::Status& status) { return status.error_message(); };
  // No profile yet: NOT_FOUND NO_PROFILE.
  {
    grpc::ClientContext context;
    v1::CreateEdgeModelRequest create;
    create.set_type(v1::EDGE_TYPE_CORNER);
    create.set_region_y_min_mm(-5.0);
    create.set_region_y_max_mm(5.0);
    v1::CreateEdgeModelResponse out;
    const grpc::Status status = teaching_stub_->CreateEdgeModel(&context, create, &out);
    EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND) << field_of(status);
  }
  const auto create_status = [&](const v1::CreateEdgeModelRequest& request) {
    grpc::ClientContext context;
    v1::CreateEdgeModelResponse out;
    return teaching_stub_->CreateEdgeModel(&context, request, &out);
  };
  v1::CreateEdgeModelRequest base;
  base.set_type(v1::EDGE_TYPE_CORNER);
  base.set_region_y_min_mm(-5.0);
  base.set_region_y_max_mm(5.0);
  for (int k = 0; k < 100; ++k) {
    base.mutable_profile()->add_y_mm(-10.0 + 0.2 * k);
    base.mutable_profile()->add_z_mm(100.0);
    base.mutable_profile()->add_valid(true);
  }
  auto unspecified = base;
  unspecified.set_type(v1::EDGE_TYPE_UNSPECIFIED);
  EXPECT_EQ(create_status(unspecified).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  auto undefined = base;
  undefined.set_type(static_cast<v1::EdgeType>(77));
  const grpc::Status undefined_status = create_status(undefined);
  EXPECT_EQ(undefined_status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_NE(undefined_status.error_message().find("77"), std::string::npos);
  auto empty_region = base;
  empty_region.set_region_y_max_mm(-5.0);
  EXPECT_EQ(create_status(empty_region).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  auto ragged = base;
  ragged.mutable_profile()->add_y_mm(1.0);
  EXPECT_EQ(create_status(ragged).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  auto bad_id = base;
  bad_id.set_edge_model_id("Bad Id");
  EXPECT_EQ(create_status(bad_id).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // A flat profile has no corner to learn: FAILED_PRECONDITION with the reason.
  const grpc::Status flat = create_status(base);
  EXPECT_EQ(flat.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << flat.error_message();

  grpc::ClientContext context;
  v1::LocateEdgeRequest locate;
  v1::LocateEdgeResponse out;
  EXPECT_EQ(teaching_stub_->LocateEdge(&context, locate, &out).error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  grpc::ClientContext missing_context;
  locate.set_edge_model("edgeModels/none");
  EXPECT_EQ(teaching_stub_->LocateEdge(&missing_context, locate, &out).error_code(),
            grpc::StatusCode::NOT_FOUND);
}

// Coarse teaching on the default part with the arm's kinematic errors off (its repeatability
// and the scanner's defects on): the laser calibrated first, a fillet model learned at the
// start of the edge, then stop and look at 10 mm along the whole edge.
class CoarseTeachingTest : public TeachingTest {
 protected:
  void ConfigureMock(sim::MockCellConfig& config) override { KinematicErrorsOff(config); }

  // Waits for an operation through the API for up to `seconds` of wall time.
  v1::Operation WaitDone(const std::string& name, int seconds = 900) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(seconds);
    for (;;) {
      v1::Operation op = Wait(name);
      if (op.done() || std::chrono::steady_clock::now() > deadline) return op;
    }
  }

  v1::Operation TeachCoarse(const v1::TeachCoarsePathRequest& request, grpc::Status* status) {
    grpc::ClientContext context;
    Lease(context);
    v1::TeachCoarsePathResponse response;
    *status = teaching_stub_->TeachCoarsePath(&context, request, &response);
    return response.operation();
  }

  // An active laser calibration "calibrations/laser-truth" with the mock's true mounting.
  void StoreTrueLaserCalibration() {
    cell_->WithDatabase([&](storage::Database& db) {
      storage::Calibration laser;
      laser.id = "laser-truth";
      laser.kind = storage::CalibrationKind::kLaser;
      laser.T_wrist_x = Pose::FromIsometry(mock_->Truth().T_wrist_laser());
      laser.T_wrist_x->orientation.normalize();
      laser.produced_by = "test: the mock cell's true mounting";
      storage::CalibrationRepository(db).Create(laser, storage::Activation::kActivate);
    });
  }

  // A laser calibration by the real procedure (ball matching), active afterwards.
  void CalibrateLaser() {
    const auto calibrating = cell_->StartCalibrateLaser({}, Command());
    const auto calibrated = cell_->operations().WaitDone(
        calibrating.id, std::chrono::steady_clock::now() + std::chrono::minutes(15));
    ASSERT_FALSE(calibrated.error.has_value()) << calibrated.error->message;
  }

  // A coarse teach through the API to its end; its result (a failure is a test failure).
  v1::TeachCoarsePathResult TeachCoarseToEnd(const v1::TeachCoarsePathRequest& request,
                                             std::string* operation_name = nullptr) {
    grpc::Status status;
    const v1::Operation started = TeachCoarse(request, &status);
    EXPECT_TRUE(status.ok()) << status.error_message();
    const v1::Operation op = WaitDone(started.name());
    EXPECT_TRUE(op.has_response()) << op.error().message();
    v1::TeachCoarsePathResult result;
    EXPECT_TRUE(op.response().UnpackTo(&result));
    if (operation_name != nullptr) *operation_name = op.name();
    return result;
  }

  // The positions of a coarse teach's points.
  static std::vector<Eigen::Vector3d> Positions(const v1::TeachCoarsePathResult& result) {
    std::vector<Eigen::Vector3d> out;
    for (const auto& p : result.points()) {
      out.emplace_back(p.position_mm().x_mm(), p.position_mm().y_mm(), p.position_mm().z_mm());
    }
    return out;
  }

  v1::Operation TeachFine(const v1::TeachFinePathRequest& request, grpc::Status* status) {
    grpc::ClientContext context;
    Lease(context);
    v1::TeachFinePathResponse response;
    *status = teaching_stub_->TeachFinePath(&context, request, &response);
    return response.operation();
  }

  // A fine teach through the API to its end; its result (a failure is a test failure).
  v1::TeachFinePathResult TeachFineToEnd(const v1::TeachFinePathRequest& request) {
    grpc::Status status;
    const v1::Operation started = TeachFine(request, &status);
    EXPECT_TRUE(status.ok()) << status.error_message();
    const v1::Operation op = WaitDone(started.name());
    EXPECT_TRUE(op.has_response()) << op.error().message();
    v1::TeachFinePathResult result;
    EXPECT_TRUE(op.response().UnpackTo(&result));
    return result;
  }

  std::vector<Eigen::Vector3d> PathPositions(const std::string& name) {
    grpc::ClientContext context;
    v1::GetPathRequest get;
    get.set_name(name);
    v1::GetPathResponse got;
    EXPECT_TRUE(teaching_stub_->GetPath(&context, get, &got).ok());
    std::vector<Eigen::Vector3d> out;
    for (const auto& p : got.path().feature_poses()) {
      out.push_back(FromProto(p, "pose").position_mm);
    }
    return out;
  }

  std::vector<std::string> PathNames() {
    grpc::ClientContext context;
    v1::ListPathsResponse listed;
    EXPECT_TRUE(teaching_stub_->ListPaths(&context, {}, &listed).ok());
    std::vector<std::string> out;
    for (const auto& p : listed.paths()) out.push_back(p.name());
    return out;
  }
};

double Seconds(const google::protobuf::Duration& d) {
  return static_cast<double>(d.seconds()) + 1e-9 * static_cast<double>(d.nanos());
}

TEST_F(CoarseTeachingTest, FollowsTheWholeEdgeThroughTheBendAndStopsAtItsEnd) {
  const std::size_t start = 60;  // 6 mm from the edge's start
  LookAt(start);
  v1::CreateEdgeModelRequest create;
  create.set_edge_model_id("fillet");
  create.set_type(v1::EDGE_TYPE_FILLET);
  create.set_region_y_min_mm(-12.0);
  create.set_region_y_max_mm(12.0);
  {
    grpc::ClientContext context;
    v1::CreateEdgeModelResponse created;
    const grpc::Status s = teaching_stub_->CreateEdgeModel(&context, create, &created);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  // Without a laser calibration teaching refuses before anything moves.
  grpc::Status status;
  v1::TeachCoarsePathRequest request;
  request.set_edge_model("edgeModels/fillet");
  TeachCoarse(request, &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << status.error_message();
  EXPECT_NE(status.error_message().find("calibrate it"), std::string::npos)
      << status.error_message();
  auto bad = request;
  bad.set_spacing_mm(0.5);
  TeachCoarse(bad, &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << status.error_message();

  CalibrateLaser();
  if (HasFatalFailure()) return;
  LookAt(start);  // back to the start, where the teach begins

  request.set_edge_model("edgeModels/fillet");
  request.set_path_id("edge-coarse");
  std::string operation_name;
  const v1::TeachCoarsePathResult result = TeachCoarseToEnd(request, &operation_name);
  ASSERT_GT(result.points_size(), 0);
  const auto [rms, worst] = DeviationFrom(Positions(result), feature_);
  int ambiguous = 0;
  for (const auto& p : result.points()) ambiguous += p.candidates() > 1 ? 1 : 0;
  const double cell_s = Seconds(result.cell_time());
  // Where along the edge the last point is.
  const auto& last = result.points(result.points_size() - 1).position_mm();
  const Eigen::Vector3d end(last.x_mm(), last.y_mm(), last.z_mm());
  std::size_t nearest = 0;
  for (std::size_t i = 0; i < feature_.size(); ++i) {
    if ((feature_[i] - end).norm() < (feature_[nearest] - end).norm()) nearest = i;
  }
  const double to_end_mm = 0.1 * static_cast<double>(feature_.size() - 1 - nearest);
  std::printf(
      "[figure] coarse teach: %d points over %.1f mm, stopped: %s (%s), %.1f mm before the "
      "edge's end; %.4f mm RMS, %.4f mm max from the true curve; %d ambiguous; cell time %.1f s\n",
      result.points_size(), result.length_mm(), result.stop_reason().c_str(),
      result.stop_detail().c_str(), to_end_mm, rms, worst, ambiguous, cell_s);
  EXPECT_EQ(result.stop_reason(), "feature lost");
  // The whole 300 mm edge from 6 mm on, to within one spacing of its end.
  EXPECT_GT(result.length_mm(), 300.0 - 6.0 - 10.0 - 1.0);
  // Where the feature ends the steps are halved down to a quarter of the spacing: the last
  // point within that of the last place the fillet shows whole (within a millimetre of the end).
  EXPECT_LT(to_end_mm, 2.5 + 1.0);
  EXPECT_LT(worst, 0.1);

  // Stored as a coarse path with a pose per point, named with what it was taught with.
  grpc::ClientContext context;
  v1::GetPathRequest get;
  get.set_name("paths/edge-coarse");
  v1::GetPathResponse got;
  ASSERT_TRUE(teaching_stub_->GetPath(&context, get, &got).ok());
  EXPECT_EQ(got.path().kind(), v1::PATH_KIND_COARSE);
  EXPECT_EQ(got.path().feature_poses_size(), result.points_size());
  EXPECT_EQ(got.path().edge_model(), "edgeModels/fillet");
  EXPECT_EQ(got.path().calibrations_size(), 1);
  EXPECT_EQ(got.path().produced_by(), operation_name);

  // Fine teaching along it at 10 mm/s: every pose of the fine path against the true curve.
  v1::TeachFinePathRequest fine_request;
  fine_request.set_coarse_path("paths/edge-coarse");
  fine_request.set_path_id("edge-fine");
  const v1::TeachFinePathResult fine = TeachFineToEnd(fine_request);
  const std::vector<Eigen::Vector3d> fine_positions = PathPositions("paths/edge-fine");
  const auto [fine_rms, fine_worst] = DeviationFrom(fine_positions, feature_);
  std::printf(
      "[figure] fine teach at 10 mm/s: %zu poses over %.1f mm; %.4f mm RMS, %.4f mm max from the "
      "true curve; %lld profiles (%lld paired, %lld unpaired, %lld located, %lld outliers), "
      "%.4f mm RMS about the smoothing; cell time %.1f s (measuring %.1f s); coarse plus fine "
      "%.1f s\n",
      fine_positions.size(), fine.length_mm(), fine_rms, fine_worst,
      static_cast<long long>(fine.profile_count()), static_cast<long long>(fine.paired_count()),
      static_cast<long long>(fine.unpaired_count()), static_cast<long long>(fine.located_count()),
      static_cast<long long>(fine.outlier_count()), fine.rms_residual_mm(),
      Seconds(fine.cell_time()), Seconds(fine.measuring_time()),
      cell_s + Seconds(fine.cell_time()));
  EXPECT_LT(fine_rms, 0.03);
  EXPECT_LT(fine_worst, 0.1);
  // As long as the coarse path it followed, 0.5 mm apart, every profile paired.
  EXPECT_NEAR(fine.length_mm(), result.length_mm(), 2.0);
  EXPECT_NEAR(fine.length_mm() / 0.5, static_cast<double>(fine_positions.size() - 1), 2.0);
  EXPECT_EQ(fine.unpaired_count(), 0);
  EXPECT_EQ(fine.paired_count(), fine.profile_count());
  EXPECT_GT(fine.located_count(), 0.95 * static_cast<double>(fine.profile_count()));

  // The scanner's cable pulled during a fine teach: UNAVAILABLE with the reason, nothing stored.
  fine_request.set_path_id("edge-fine-unplugged");
  const v1::Operation unplugged = TeachFine(fine_request, &status);
  ASSERT_TRUE(status.ok()) << status.error_message();
  const std::string unplugged_id = unplugged.name().substr(std::string("operations/").size());
  for (;;) {
    const auto snapshot = cell_->operations().Get(unplugged_id);
    if (snapshot.done || snapshot.progress_percent > 20.0) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  mock_->SetScannerDisconnected(true);
  const v1::Operation failed = WaitDone(unplugged.name());
  ASSERT_TRUE(failed.has_error());
  EXPECT_EQ(failed.error().code(), grpc::StatusCode::UNAVAILABLE) << failed.error().message();
  EXPECT_NE(failed.error().message().find("nothing was stored"), std::string::npos)
      << failed.error().message();
  EXPECT_EQ(PathNames(), (std::vector<std::string>{"paths/edge-coarse", "paths/edge-fine"}));
  {
    grpc::ClientContext reconnect_context;
    v1::InjectScannerFaultRequest reconnect;
    reconnect.set_fault(v1::SCANNER_FAULT_RECONNECT);
    v1::InjectScannerFaultResponse reconnected;
    ASSERT_TRUE(sim_stub_->InjectScannerFault(&reconnect_context, reconnect, &reconnected).ok());
  }
  // Not a coarse path, or none: refused before anything moves.
  fine_request.set_path_id("");
  fine_request.set_coarse_path("paths/edge-fine");
  TeachFine(fine_request, &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::FAILED_PRECONDITION) << status.error_message();
  EXPECT_EQ(ReasonAndField(status).first, "NOT_A_COARSE_PATH");
  fine_request.set_coarse_path("paths/nowhere");
  TeachFine(fine_request, &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND) << status.error_message();
  fine_request.set_coarse_path("paths/edge-coarse");
  fine_request.set_mode(static_cast<v1::FineTeachMode>(7));
  TeachFine(fine_request, &status);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << status.error_message();
  EXPECT_EQ(ReasonAndField(status).second, "mode");
  fine_request.set_mode(v1::FINE_TEACH_MODE_CONTINUOUS);
  fine_request.set_speed_mm_per_s(500.0);
  TeachFine(fine_request, &status);
  EXPECT_EQ(ReasonAndField(status).second, "speed_mm_per_s");

  // A teach cancelled on the way stores nothing.
  LookAt(start);
  request.set_path_id("edge-cancelled");
  const v1::Operation again = TeachCoarse(request, &status);
  ASSERT_TRUE(status.ok()) << status.error_message();
  const std::string id = again.name().substr(std::string("operations/").size());
  for (;;) {
    const auto snapshot = cell_->operations().Get(id);
    if (snapshot.done || snapshot.progress_percent > 0.5) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  cell_->operations().Cancel(id);
  const v1::Operation cancelled = WaitDone(again.name());
  ASSERT_TRUE(cancelled.has_error());
  EXPECT_EQ(cancelled.error().code(), grpc::StatusCode::CANCELLED);
  EXPECT_EQ(PathNames(), (std::vector<std::string>{"paths/edge-coarse", "paths/edge-fine"}));
}

// Default errors (the arm's kinematic errors unknown to the controller): a fine pass with the
// latched poses 1 s late is paired profile by profile, so it gives the path a pass without the
// spikes gives. A profile given another's pose (the pose that has arrived last, 1 s = 10 mm
// back) would shift the path by up to 10 mm along the edge and off it in the bend.
class FineTeachingLatencyTest : public CoarseTeachingTest {
 protected:
  void ConfigureMock(sim::MockCellConfig& /*config*/) override {}

  // An edge model, a laser calibration and a coarse path "paths/mid-coarse" over the middle
  // 120 mm of the edge, with its tight bend (feature points kFirst to kLast).
  void StoreModelCalibrationAndCoarsePath() {
    LookAt(kFirst);
    v1::CreateEdgeModelRequest create;
    create.set_edge_model_id("fillet");
    create.set_type(v1::EDGE_TYPE_FILLET);
    create.set_region_y_min_mm(-12.0);
    create.set_region_y_max_mm(12.0);
    {
      grpc::ClientContext context;
      v1::CreateEdgeModelResponse created;
      const grpc::Status s = teaching_stub_->CreateEdgeModel(&context, create, &created);
      EXPECT_TRUE(s.ok()) << s.error_message();
    }
    // The laser calibration and the coarse path come from the mock's truth (the pairing is under
    // test, not the calibration or the coarse teach): the true mounting, and the true feature
    // curve every 10 mm (off by the arm's error in the controller's nominal coordinates, well
    // within what the laser sees).
    StoreTrueLaserCalibration();
    cell_->WithDatabase([&](storage::Database& db) {
      std::vector<Pose> poses;
      for (std::size_t i = kFirst; i <= kLast; i += 100) {
        const Eigen::Vector3d tangent = (feature_[i + 5] - feature_[i - 5]).normalized();
        poses.push_back(Pose::FromIsometry(
            teaching::FeatureFrame(feature_[i], tangent, (corner_[i] - feature_[i]).normalized())));
        poses.back().orientation.normalize();
      }
      storage::Path coarse;
      coarse.id = "mid-coarse";
      coarse.display_name = coarse.id;
      coarse.kind = storage::PathKind::kCoarse;
      coarse.edge_model_id = "fillet";
      coarse.calibration_ids = {"laser-truth"};
      coarse.produced_by = "test: the true feature curve";
      storage::PathRepository(db).Create(coarse, poses);
    });
  }

  static constexpr std::size_t kFirst = 900;
  static constexpr std::size_t kLast = 2100;
};

TEST_F(FineTeachingLatencyTest, EveryProfileIsPairedWithItsOwnPoseThroughOneSecondSpikes) {
  StoreModelCalibrationAndCoarsePath();
  v1::TeachFinePathRequest request;
  request.set_coarse_path("paths/mid-coarse");
  request.set_path_id("fine-steady");
  const v1::TeachFinePathResult steady = TeachFineToEnd(request);
  {
    grpc::ClientContext context;
    v1::InjectRobotFaultRequest spike;
    spike.set_fault(v1::ROBOT_FAULT_LATENCY_SPIKE);
    spike.set_latency_ms(1000);
    spike.set_window_ms(60000);
    v1::InjectRobotFaultResponse injected;
    ASSERT_TRUE(sim_stub_->InjectRobotFault(&context, spike, &injected).ok());
  }
  request.set_path_id("fine-spiked");
  const v1::TeachFinePathResult spiked = TeachFineToEnd(request);

  const std::vector<Eigen::Vector3d> a = PathPositions("paths/fine-steady");
  const std::vector<Eigen::Vector3d> b = PathPositions("paths/fine-spiked");
  ASSERT_GE(a.size(), 2U);
  ASSERT_GE(b.size(), 2U);
  const auto [rms, worst] = DeviationFrom(b, a);
  const double ends = std::max((a.front() - b.front()).norm(), (a.back() - b.back()).norm());
  std::printf(
      "[figure] fine pass with 1 s latency spikes (default errors): %lld profiles, %lld paired, "
      "%lld unpaired, %lld outliers (steady pass: %lld profiles, %lld outliers); largest pose "
      "delay %.2f s; path %.4f mm RMS, %.4f mm max from the steady pass's, ends %.4f mm apart\n",
      static_cast<long long>(spiked.profile_count()), static_cast<long long>(spiked.paired_count()),
      static_cast<long long>(spiked.unpaired_count()),
      static_cast<long long>(spiked.outlier_count()),
      static_cast<long long>(steady.profile_count()),
      static_cast<long long>(steady.outlier_count()), Seconds(spiked.max_pose_delay()), rms, worst,
      ends);
  EXPECT_GE(Seconds(spiked.max_pose_delay()), 1.0);  // the spikes were there
  EXPECT_EQ(spiked.unpaired_count(), 0);
  EXPECT_EQ(spiked.paired_count(), spiked.profile_count());
  EXPECT_LE(spiked.outlier_count(), steady.outlier_count() + spiked.profile_count() / 200);
  EXPECT_LT(rms, 0.02);
  EXPECT_LT(worst, 0.06);
  EXPECT_LT(ends, 0.1);
}

// Stop and look (a look at rest every millimetre, slower) gives the path continuous motion
// gives.
TEST_F(FineTeachingLatencyTest, StopAndLookGivesThePathContinuousMotionGives) {
  StoreModelCalibrationAndCoarsePath();
  v1::TeachFinePathRequest request;
  request.set_coarse_path("paths/mid-coarse");
  request.set_path_id("fine-continuous");
  const v1::TeachFinePathResult continuous = TeachFineToEnd(request);
  request.set_path_id("fine-stop-and-look");
  request.set_mode(v1::FINE_TEACH_MODE_STOP_AND_LOOK);
  request.set_look_spacing_mm(1.0);
  const v1::TeachFinePathResult looked = TeachFineToEnd(request);
  const std::vector<Eigen::Vector3d> a = PathPositions("paths/fine-continuous");
  const std::vector<Eigen::Vector3d> b = PathPositions("paths/fine-stop-and-look");
  ASSERT_GE(a.size(), 2U);
  ASSERT_GE(b.size(), 2U);
  const auto [rms, worst] = DeviationFrom(b, a);
  std::printf(
      "[figure] stop and look every 1 mm: %lld looks, %lld located, cell time %.1f s (continuous "
      "%.1f s); path %.4f mm RMS, %.4f mm max from the continuous pass's, lengths %.2f and %.2f "
      "mm\n",
      static_cast<long long>(looked.profile_count()),
      static_cast<long long>(looked.located_count()), Seconds(looked.cell_time()),
      Seconds(continuous.cell_time()), rms, worst, looked.length_mm(), continuous.length_mm());
  EXPECT_EQ(looked.paired_count(), looked.profile_count());
  EXPECT_GT(looked.located_count(), 100);
  EXPECT_LT(rms, 0.03);
  EXPECT_LT(worst, 0.1);
  // The same stretch, to within the look spacing at each end.
  EXPECT_NEAR(looked.length_mm(), continuous.length_mm(), 2.0);
}

// Mesh parts from STL files the tests write: a prism, the cross-section `section` ((u, z), u
// across the spine to its left, counter-clockwise, star-shaped from `fan`) swept along the plan
// polyline `spine`, in mm, its plan bounding box centred on the origin and its bottom at z = 0
// (the part frame). The end caps are fans from `fan`.
void WriteSweptPrism(const std::filesystem::path& path, const std::vector<Eigen::Vector2d>& spine,
                     const std::vector<Eigen::Vector2d>& section, const Eigen::Vector2d& fan) {
  std::vector<std::vector<Eigen::Vector3d>> rings;
  for (std::size_t i = 0; i < spine.size(); ++i) {
    const Eigen::Vector2d t =
        (spine[std::min(i + 1, spine.size() - 1)] - spine[i == 0 ? 0 : i - 1]).normalized();
    const Eigen::Vector2d left(-t.y(), t.x());
    std::vector<Eigen::Vector3d>& ring = rings.emplace_back();
    for (const Eigen::Vector2d& q : section) {
      const Eigen::Vector2d xy = spine[i] + q.x() * left;
      ring.emplace_back(xy.x(), xy.y(), q.y());
    }
  }
  Eigen::Vector2d lo(1e9, 1e9), hi(-1e9, -1e9);
  for (const auto& ring : rings) {
    for (const auto& v : ring) {
      lo = lo.cwiseMin(v.head<2>());
      hi = hi.cwiseMax(v.head<2>());
    }
  }
  const Eigen::Vector3d shift(-0.5 * (lo.x() + hi.x()), -0.5 * (lo.y() + hi.y()), 0.0);
  std::ofstream out(path);
  out.precision(10);
  out << "solid prism\n";
  const auto facet = [&](const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                         const Eigen::Vector3d& c) {
    const Eigen::Vector3d n = (b - a).cross(c - a).normalized();
    out << "facet normal " << n.x() << ' ' << n.y() << ' ' << n.z() << "\nouter loop\n";
    for (const Eigen::Vector3d* v : {&a, &b, &c}) {
      const Eigen::Vector3d w = *v + shift;
      out << "vertex " << w.x() << ' ' << w.y() << ' ' << w.z() << '\n';
    }
    out << "endloop\nendfacet\n";
  };
  const std::size_t m = section.size();
  for (std::size_t i = 0; i + 1 < rings.size(); ++i) {
    for (std::size_t j = 0; j < m; ++j) {
      const std::size_t k = (j + 1) % m;
      facet(rings[i][j], rings[i + 1][j], rings[i + 1][k]);
      facet(rings[i][j], rings[i + 1][k], rings[i][k]);
    }
  }
  for (const std::size_t i : {std::size_t{0}, rings.size() - 1}) {
    const Eigen::Vector2d t = (spine[i == 0 ? 1 : i] - spine[i == 0 ? 0 : i - 1]).normalized();
    const Eigen::Vector2d xy = spine[i] + fan.x() * Eigen::Vector2d(-t.y(), t.x());
    const Eigen::Vector3d centre(xy.x(), xy.y(), fan.y());
    for (std::size_t j = 0; j < m; ++j) {
      const std::size_t k = (j + 1) % m;
      if (i == 0) {
        facet(centre, rings[i][k], rings[i][j]);
      } else {
        facet(centre, rings[i][j], rings[i][k]);
      }
    }
  }
  out << "endsolid prism\n";
}

// The truth polyline (base frame) among the mesh's sharp edges that passes nearest to `near`
// (part frame).
std::vector<Eigen::Vector3d> SharpEdgeNear(const sim::MockCell& mock, const Eigen::Vector3d& near) {
  const auto truth = mock.Truth();
  const Eigen::Isometry3d T_base_part = truth.T_world_base().inverse() * truth.T_world_part();
  const std::vector<Eigen::Vector3d>* best = nullptr;
  double best_distance = std::numeric_limits<double>::infinity();
  for (const auto& curve : truth.feature_curves_part()) {
    for (const Eigen::Vector3d& p : curve) {
      if ((p - near).norm() < best_distance) {
        best_distance = (p - near).norm();
        best = &curve;
      }
    }
  }
  std::vector<Eigen::Vector3d> out;
  if (best != nullptr) {
    for (const Eigen::Vector3d& p : *best) out.push_back(T_base_part * p);
  }
  return out;
}

// A block with a sharp top edge along a plan curve with a 90 degree bend (80 mm straight, the
// bend of 40 mm radius on the block's centre line, 80 mm straight), kinematic errors off: taught
// coarse and fine as the default part is, against the mesh's own sharp edge (the truth of a mesh
// part).
class MeshTeachingTest : public CoarseTeachingTest {
 protected:
  void ConfigureMock(sim::MockCellConfig& config) override {
    KinematicErrorsOff(config);
    std::vector<Eigen::Vector2d> spine;
    for (double s = 0.0; s < 80.0; s += 5.0) spine.emplace_back(s, 0.0);
    for (double a = 0.0; a < 0.5 * M_PI - 1e-9; a += 0.5 * M_PI / 64.0) {
      spine.emplace_back(80.0 + 40.0 * std::sin(a), 40.0 * (1.0 - std::cos(a)));
    }
    for (double s = 0.0; s <= 80.0 + 1e-9; s += 5.0) spine.emplace_back(120.0, 40.0 + s);
    // 40 x 40 mm; u across to the left of the spine (the bend's inside).
    const std::vector<Eigen::Vector2d> section{
        {-20.0, 0.0}, {20.0, 0.0}, {20.0, 40.0}, {-20.0, 40.0}};
    mesh_ = std::filesystem::path(::testing::TempDir()) / "bent_block.stl";
    WriteSweptPrism(mesh_, spine, section, Eigen::Vector2d(0.0, 20.0));
    config.scene.part_mesh = mesh_;
    // Turned and brought nearer the robot: the laser looks at the outer edge from outside, and
    // with the bend's outside away from the robot the wrist would be out of reach.
    config.scene.placement.T_world_part =
        Eigen::Translation3d(380.0, -30.0, 0.0) * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitZ());
  }

  std::filesystem::path mesh_;
};

TEST_F(MeshTeachingTest, ASharpEdgeOfAnStlPartIsTaughtCoarseAndFineOnItsTrueEdge) {
  // The outer top edge (the bend's outside, u = -20, z = 40): the spine's plan box is x in
  // [0, 140] and y in [-20, 120] before centring, so the edge's first straight is y = -70 in the
  // part frame, x from -70 on.
  const auto& truth = mock_->Truth();
  const Eigen::Isometry3d T_base_part = truth.T_world_base().inverse() * truth.T_world_part();
  feature_ = SharpEdgeNear(*mock_, Eigen::Vector3d(-40.0, -70.0, 40.0));
  ASSERT_GT(feature_.size(), 1000U) << "the outer top edge is a truth polyline";
  // Travel along +x of the part at the start: order the polyline that way.
  if ((T_base_part.inverse() * feature_.front()).x() >
      (T_base_part.inverse() * feature_.back()).x()) {
    std::reverse(feature_.begin(), feature_.end());
  }
  const std::size_t start = 60;
  // The corner's bisector: up and outwards (-u, here the part's -y at the start).
  const Eigen::Vector3d n = (T_base_part.linear() * Eigen::Vector3d(0.0, -1.0, 1.0)).normalized();
  LookAtFeature(feature_[start], n, (feature_[start + 5] - feature_[start - 5]).normalized());
  v1::CreateEdgeModelRequest create;
  create.set_edge_model_id("corner");
  create.set_type(v1::EDGE_TYPE_CORNER);
  create.set_region_y_min_mm(-12.0);
  create.set_region_y_max_mm(12.0);
  {
    grpc::ClientContext context;
    v1::CreateEdgeModelResponse created;
    const grpc::Status s = teaching_stub_->CreateEdgeModel(&context, create, &created);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }
  CalibrateLaser();
  if (HasFatalFailure()) return;
  LookAtFeature(feature_[start], n, (feature_[start + 5] - feature_[start - 5]).normalized());

  v1::TeachCoarsePathRequest request;
  request.set_edge_model("edgeModels/corner");
  request.set_path_id("mesh-coarse");
  const v1::TeachCoarsePathResult coarse = TeachCoarseToEnd(request);
  ASSERT_GT(coarse.points_size(), 0);
  const auto [rms, worst] = DeviationFrom(Positions(coarse), feature_);

  v1::TeachFinePathRequest fine_request;
  fine_request.set_coarse_path("paths/mesh-coarse");
  fine_request.set_path_id("mesh-fine");
  const v1::TeachFinePathResult fine = TeachFineToEnd(fine_request);
  const std::vector<Eigen::Vector3d> positions = PathPositions("paths/mesh-fine");
  const auto [fine_rms, fine_worst] = DeviationFrom(positions, feature_);
  std::printf(
      "[figure] STL part, sharp edge: coarse %d points over %.1f mm (stopped: %s: %s), %.4f mm "
      "RMS, "
      "%.4f mm max from the mesh's edge; fine %zu poses over %.1f mm, %.4f mm RMS, %.4f mm max; "
      "cell time %.1f s + %.1f s\n",
      coarse.points_size(), coarse.length_mm(), coarse.stop_reason().c_str(),
      coarse.stop_detail().c_str(), rms, worst, positions.size(), fine.length_mm(), fine_rms,
      fine_worst, Seconds(coarse.cell_time()), Seconds(fine.cell_time()));
  // The whole outer edge (80 mm, the bend at 60 mm radius: 94.2 mm, 80 mm) from 6 mm on, to its
  // end.
  EXPECT_GT(coarse.length_mm(), 254.2 - 6.0 - 11.0);
  EXPECT_EQ(coarse.stop_reason(), "feature lost");
  EXPECT_LT(worst, 0.1);
  EXPECT_LT(fine_rms, 0.03);
  EXPECT_LT(fine_worst, 0.1);
}

// An ambiguous scene: a stair of two identical 90 degree convex corners 12 mm apart across and
// 10 mm apart in height, both in the laser's view (kinematic errors off; the laser calibration is
// the true mounting). The upper corner at (y, z) = (-6, 40) of the part frame, the lower at
// (6, 30), both along x from -75 to 75.
class AmbiguousSceneTest : public CoarseTeachingTest {
 protected:
  void ConfigureMock(sim::MockCellConfig& config) override {
    KinematicErrorsOff(config);
    const std::vector<Eigen::Vector2d> spine{{0.0, 0.0}, {75.0, 0.0}, {150.0, 0.0}};
    const std::vector<Eigen::Vector2d> section{{-30.0, 0.0}, {30.0, 0.0},  {30.0, 20.0},
                                               {6.0, 20.0},  {6.0, 30.0},  {-6.0, 30.0},
                                               {-6.0, 40.0}, {-30.0, 40.0}};
    mesh_ = std::filesystem::path(::testing::TempDir()) / "stair.stl";
    WriteSweptPrism(mesh_, spine, section, Eigen::Vector2d(-10.0, 15.0));
    config.scene.part_mesh = mesh_;
  }

  void SetUp() override {
    CoarseTeachingTest::SetUp();
    const auto& truth = mock_->Truth();
    T_base_part_ = truth.T_world_base().inverse() * truth.T_world_part();
    n_ = (T_base_part_.linear() * Eigen::Vector3d(0.0, 1.0, 1.0)).normalized();
    x_ = T_base_part_.linear() * Eigen::Vector3d::UnitX();
  }

  Eigen::Vector3d Upper(double x) const { return T_base_part_ * Eigen::Vector3d(x, -6.0, 40.0); }
  Eigen::Vector3d Lower(double x) const { return T_base_part_ * Eigen::Vector3d(x, 6.0, 30.0); }
  // Distance from a base point to the corner line through `on` along x_.
  double ToLine(const Eigen::Vector3d& q, const Eigen::Vector3d& on) const {
    const Eigen::Vector3d r = q - on;
    return (r - r.dot(x_) * x_).norm();
  }

  // The corner model, learned at the upper corner from the region holding it alone.
  void LearnCorner() {
    LookAtFeature(Upper(-50.0), n_, x_);
    v1::CreateEdgeModelRequest create;
    create.set_edge_model_id("corner");
    create.set_type(v1::EDGE_TYPE_CORNER);
    create.set_region_y_min_mm(-6.0);
    create.set_region_y_max_mm(12.0);
    grpc::ClientContext context;
    v1::CreateEdgeModelResponse created;
    const grpc::Status s = teaching_stub_->CreateEdgeModel(&context, create, &created);
    ASSERT_TRUE(s.ok()) << s.error_message();
  }

  template <typename Request, typename Response, typename Call>
  grpc::Status Session(Call call, const Request& request, Response* response) {
    grpc::ClientContext context;
    Lease(context);
    return (teaching_stub_.get()->*call)(&context, request, response);
  }

  std::filesystem::path mesh_;
  Eigen::Isometry3d T_base_part_ = Eigen::Isometry3d::Identity();
  Eigen::Vector3d n_ = Eigen::Vector3d::UnitZ();
  Eigen::Vector3d x_ = Eigen::Vector3d::UnitX();
};

TEST_F(AmbiguousSceneTest, AManualSessionReturnsTheCandidatesAndTheOneChosenIsTaught) {
  LearnCorner();
  StoreTrueLaserCalibration();
  v1::CreateTeachingSessionRequest create;
  create.set_teaching_session_id("stair");
  create.set_edge_model("edgeModels/corner");
  v1::CreateTeachingSessionResponse created;
  ASSERT_TRUE(Session(&v1::TeachingService::Stub::CreateTeachingSession, create, &created).ok());
  EXPECT_EQ(created.teaching_session().name(), "teachingSessions/stair");
  EXPECT_EQ(created.teaching_session().laser_calibration(), "calibrations/laser-truth");

  v1::RecordPointRequest record;
  record.set_name("teachingSessions/stair");
  v1::RecordPointResponse recorded;
  // Nothing looked at yet.
  grpc::Status status = Session(&v1::TeachingService::Stub::RecordPoint, record, &recorded);
  EXPECT_EQ(ReasonAndField(status).first, "NO_LOOK");

  int ambiguous_looks = 0;
  for (const double x : {-40.0, -30.0, -20.0, -10.0}) {
    LookAtFeature(Upper(x), n_, x_);
    v1::LocateInSessionRequest locate;
    locate.set_name("teachingSessions/stair");
    v1::LocateInSessionResponse looked;
    status = Session(&v1::TeachingService::Stub::LocateInSession, locate, &looked);
    ASSERT_TRUE(status.ok()) << status.error_message();
    ASSERT_EQ(looked.look().status(), v1::EDGE_LOCATE_STATUS_AMBIGUOUS) << looked.look().message();
    ASSERT_GE(looked.look().candidates_size(), 2);
    EXPECT_EQ(looked.look().chosen_candidate(), -1);
    ++ambiguous_looks;
    // Not recorded until the operator chooses.
    status = Session(&v1::TeachingService::Stub::RecordPoint, record, &recorded);
    EXPECT_EQ(ReasonAndField(status).first, "CANDIDATE_NOT_CHOSEN") << status.error_message();
    // The operator chooses the lower corner (not the best-scored by rule: the one they want).
    int lower = -1;
    for (int i = 0; i < looked.look().candidates_size(); ++i) {
      const auto& p = looked.look().candidates(i).position_mm();
      if (ToLine(Eigen::Vector3d(p.x_mm(), p.y_mm(), p.z_mm()), Lower(0.0)) < 1.0) lower = i;
    }
    ASSERT_GE(lower, 0) << "a candidate on the lower corner";
    v1::ChooseCandidateRequest choose;
    choose.set_name("teachingSessions/stair");
    choose.set_candidate_index(lower);
    v1::ChooseCandidateResponse chosen;
    ASSERT_TRUE(Session(&v1::TeachingService::Stub::ChooseCandidate, choose, &chosen).ok());
    EXPECT_EQ(chosen.look().chosen_candidate(), lower);
    status = Session(&v1::TeachingService::Stub::RecordPoint, record, &recorded);
    ASSERT_TRUE(status.ok()) << status.error_message();
    // The same look is not recorded twice.
    status = Session(&v1::TeachingService::Stub::RecordPoint, record, &recorded);
    EXPECT_EQ(ReasonAndField(status).first, "ALREADY_RECORDED");
  }
  v1::ChooseCandidateRequest out_of_range;
  out_of_range.set_name("teachingSessions/stair");
  out_of_range.set_candidate_index(9);
  v1::ChooseCandidateResponse unused;
  status = Session(&v1::TeachingService::Stub::ChooseCandidate, out_of_range, &unused);
  EXPECT_EQ(ReasonAndField(status),
            (std::pair<std::string, std::string>("INVALID_ARGUMENT", "candidate_index")));

  v1::FinishTeachingSessionRequest finish;
  finish.set_name("teachingSessions/stair");
  finish.set_path_id("stair-manual");
  v1::FinishTeachingSessionResponse finished;
  status = Session(&v1::TeachingService::Stub::FinishTeachingSession, finish, &finished);
  ASSERT_TRUE(status.ok()) << status.error_message();
  ASSERT_EQ(finished.path().feature_poses_size(), 4);
  EXPECT_EQ(finished.path().kind(), v1::PATH_KIND_COARSE);
  EXPECT_EQ(finished.path().produced_by(), "teachingSessions/stair");
  double worst = 0.0;
  for (const auto& pose : finished.path().feature_poses()) {
    const Pose p = FromProto(pose, "pose");
    worst = std::max(worst, ToLine(p.position_mm, Lower(0.0)));
    // x along the corner, z into the surface (minus the bisector).
    const Eigen::Matrix3d R = p.orientation.toRotationMatrix();
    EXPECT_GT(std::abs(R.col(0).dot(x_)), std::cos(DegToRad(1.0)));
    EXPECT_GT(-R.col(2).dot(n_), std::cos(DegToRad(2.0)));
  }
  std::printf(
      "[figure] ambiguous stair, manual session: %d looks ambiguous (2 candidates), the "
      "chosen lower corner recorded 4 times, %.4f mm at most from it\n",
      ambiguous_looks, worst);
  EXPECT_LT(worst, 0.1);
  // The session ended with it.
  v1::GetTeachingSessionRequest get;
  get.set_name("teachingSessions/stair");
  v1::GetTeachingSessionResponse got;
  status = Session(&v1::TeachingService::Stub::GetTeachingSession, get, &got);
  EXPECT_EQ(status.error_code(), grpc::StatusCode::NOT_FOUND);
}

TEST_F(AmbiguousSceneTest, AlignSensorTurnsTheLaserPlanePerpendicularToTheEdge) {
  LearnCorner();
  StoreTrueLaserCalibration();
  v1::CreateTeachingSessionRequest create;
  create.set_teaching_session_id("align");
  create.set_edge_model("edgeModels/corner");
  v1::CreateTeachingSessionResponse created;
  ASSERT_TRUE(Session(&v1::TeachingService::Stub::CreateTeachingSession, create, &created).ok());
  // The laser looks at the upper corner with its x 6 degrees off the edge, about the normal.
  const Eigen::Vector3d skewed = Eigen::AngleAxisd(DegToRad(6.0), n_) * x_;
  LookAtFeature(Upper(-20.0), n_, skewed);
  const Eigen::Vector3d true_x0 =
      (mock_->robot().Truth().T_base_wrist().ToIsometry() * mock_->Truth().T_wrist_laser())
          .linear()
          .col(0);
  const double true_skew_deg = RadToDeg(std::acos(std::clamp(true_x0.dot(x_), -1.0, 1.0)));
  v1::AlignSensorRequest align;
  align.set_name("teachingSessions/align");
  v1::AlignSensorResponse started;
  grpc::Status status = Session(&v1::TeachingService::Stub::AlignSensor, align, &started);
  ASSERT_TRUE(status.ok()) << status.error_message();
  const v1::Operation op = WaitDone(started.operation().name());
  ASSERT_TRUE(op.has_response()) << op.error().message();
  v1::AlignSensorResult result;
  ASSERT_TRUE(op.response().UnpackTo(&result));
  const Eigen::Vector3d tangent(result.tangent_x(), result.tangent_y(), result.tangent_z());
  const double tangent_error_deg =
      RadToDeg(std::acos(std::clamp(std::abs(tangent.dot(x_)), -1.0, 1.0)));
  const Eigen::Vector3d laser_x(result.look().laser_x_x(), result.look().laser_x_y(),
                                result.look().laser_x_z());
  const double laser_error_deg =
      RadToDeg(std::acos(std::clamp(std::abs(laser_x.dot(x_)), -1.0, 1.0)));
  std::printf(
      "[figure] align sensor from 6 deg off: turned %.2f deg about y and %.2f about z; "
      "tangent %.3f deg from the edge (line RMS %.4f mm over %d looks); the laser's x "
      "%.3f deg from it afterwards\n",
      result.rotation_y_deg(), result.rotation_z_deg(), tangent_error_deg, result.line_rms_mm(),
      result.points_used(), laser_error_deg);
  EXPECT_EQ(result.points_used(), 5);
  EXPECT_LT(tangent_error_deg, 0.2);
  EXPECT_LT(laser_error_deg, 0.2);
  // Turned by what the physical laser was off (the mounting drawing it was put there with is
  // about a degree off the true mounting).
  EXPECT_NEAR(std::hypot(result.rotation_y_deg(), result.rotation_z_deg()), true_skew_deg, 0.2);
  // It looked afterwards: the upper corner (the model's place) is among the candidates.
  bool upper = false;
  for (const auto& c : result.look().candidates()) {
    const Eigen::Vector3d p(c.position_mm().x_mm(), c.position_mm().y_mm(), c.position_mm().z_mm());
    upper = upper || ToLine(p, Upper(0.0)) < 0.1;
  }
  EXPECT_TRUE(upper);
}

TEST_F(AmbiguousSceneTest, AutomaticCoarseTeachingTakesTheCandidateNearestThePrediction) {
  LearnCorner();
  StoreTrueLaserCalibration();
  LookAtFeature(Upper(-60.0), n_, x_);
  grpc::Status status;
  v1::TeachCoarsePathRequest request;
  request.set_edge_model("edgeModels/corner");
  request.set_path_id("stair-auto");
  request.set_max_length_mm(80.0);
  const v1::Operation started = TeachCoarse(request, &status);
  ASSERT_TRUE(status.ok()) << status.error_message();
  const v1::Operation op = WaitDone(started.name());
  ASSERT_TRUE(op.has_response()) << op.error().message();
  v1::TeachCoarsePathResult result;
  ASSERT_TRUE(op.response().UnpackTo(&result));
  double worst = 0.0;
  int ambiguous = 0;
  for (const auto& p : result.points()) {
    worst = std::max(worst, ToLine(Eigen::Vector3d(p.position_mm().x_mm(), p.position_mm().y_mm(),
                                                   p.position_mm().z_mm()),
                                   Upper(0.0)));
    ambiguous += p.candidates() > 1 ? 1 : 0;
  }
  std::printf(
      "[figure] ambiguous stair, automatic: %d points over %.1f mm, %d with 2 candidates, "
      "%.4f mm at most from the upper corner\n",
      result.points_size(), result.length_mm(), ambiguous, worst);
  EXPECT_EQ(ambiguous, result.points_size());
  EXPECT_GE(result.points_size(), 8);
  EXPECT_LT(worst, 0.1);
}

// Asking the operator: the teach waits at every ambiguous look until the operator chooses in the
// session named after the operation; choosing the lower corner each time teaches the lower one.
TEST_F(AmbiguousSceneTest, AutomaticCoarseTeachingAsksTheOperatorAndFollowsTheChoice) {
  LearnCorner();
  StoreTrueLaserCalibration();
  LookAtFeature(Lower(-60.0), n_, x_);
  grpc::Status status;
  v1::TeachCoarsePathRequest request;
  request.set_edge_model("edgeModels/corner");
  request.set_path_id("stair-asked");
  request.set_max_length_mm(30.0);
  request.set_ambiguity(v1::AMBIGUITY_RULE_ASK);
  const v1::Operation started = TeachCoarse(request, &status);
  ASSERT_TRUE(status.ok()) << status.error_message();
  const std::string id = started.name().substr(std::string("operations/").size());
  int asked = 0;
  std::uint64_t answered = 0;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(5);
  while (!cell_->operations().Get(id).done && std::chrono::steady_clock::now() < deadline) {
    TeachingSession session;
    try {
      session = cell_->GetTeachingSession(id);
    } catch (const Error&) {
      // Not started yet, or ended between the two calls (its session with it).
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      continue;
    }
    if (session.last_look && session.last_look->chosen < 0 &&
        session.last_look->profile_sequence != answered) {
      ++asked;
      answered = session.last_look->profile_sequence;
      int lower = -1;
      for (std::size_t i = 0; i < session.last_look->candidates.size(); ++i) {
        if (ToLine(session.last_look->candidates[i].position_mm, Lower(0.0)) < 1.0) {
          lower = static_cast<int>(i);
        }
      }
      ASSERT_GE(lower, 0);
      v1::ChooseCandidateRequest choose;
      choose.set_name("teachingSessions/" + id);
      choose.set_candidate_index(lower);
      v1::ChooseCandidateResponse chosen;
      ASSERT_TRUE(Session(&v1::TeachingService::Stub::ChooseCandidate, choose, &chosen).ok());
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  const v1::Operation op = WaitDone(started.name());
  ASSERT_TRUE(op.has_response()) << op.error().message();
  v1::TeachCoarsePathResult result;
  ASSERT_TRUE(op.response().UnpackTo(&result));
  double worst = 0.0;
  for (const auto& p : result.points()) {
    worst = std::max(worst, ToLine(Eigen::Vector3d(p.position_mm().x_mm(), p.position_mm().y_mm(),
                                                   p.position_mm().z_mm()),
                                   Lower(0.0)));
  }
  std::printf(
      "[figure] ambiguous stair, asking the operator: asked %d times, %d points over "
      "%.1f mm, %.4f mm at most from the chosen lower corner\n",
      asked, result.points_size(), result.length_mm(), worst);
  EXPECT_EQ(asked, result.points_size());
  EXPECT_GE(result.points_size(), 3);
  EXPECT_LT(worst, 0.1);
  // The session ends with the teach.
  EXPECT_THROW(cell_->GetTeachingSession(id), Error);
}

}  // namespace
}  // namespace cellsrv::api::testing
