// cell-demo: the scripted client of `make demo`. Against a running cell-server on the mock cell
// it sweeps the laser profile scanner along the default part's rounded edge and over the
// tooling ball, brings the tool tip in front of the two tool cameras, grabs the overhead camera,
// and writes into the output folder (one line printed per file):
//   sweep_edge.png   the edge sweep: one row per profile, one column per sensor column,
//                    coloured by height, blue (low) to red (high); black: no point
//   sweep_ball.png   the same over the ball
//   profile.png      one profile of the edge sweep, z over the sensor column, invalid points
//                    marked red below the axis
//   tool_a.png, tool_b.png, overhead.png   the camera images
//
// Ground truth (SimService) is used ONLY to choose where to move the robot: the feature curve
// and the true laser/tool mountings tell the script where the edge, the ball and the camera
// area are. The pictures show what the sensors measured, nothing from the truth.
//
// It holds the cell's control lease (client name "cell-demo") for the whole run: its moves and
// scanner commands need it, and the server stops the robot when it ends.
//
//   cell-demo --address HOST:PORT --out DIR

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <string>
#include <thread>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "cell/v1/cell_service.grpc.pb.h"
#include "cell/v1/operations_service.grpc.pb.h"
#include "cell/v1/robot_service.grpc.pb.h"
#include "cell/v1/sensor_service.grpc.pb.h"
#include "cell/v1/sim_service.grpc.pb.h"
#include "lease_keeper.h"

namespace {

namespace v1 = cell::v1;

// Smallest height range of the colour scale [mm above the lowest measured surface].
constexpr double kMinHeightScaleMm = 10.0;
// Height of the tool tip above the surface it sweeps over [mm]: the tool never touches the part.
constexpr double kTipClearanceMm = 6.0;

struct Failure : std::runtime_error {
  using std::runtime_error::runtime_error;
};

void Check(const grpc::Status& status, const std::string& what) {
  if (!status.ok()) throw Failure(what + ": " + status.error_message());
}

// The demo's moves and scanner commands need the cell's control lease.
constexpr char kClientName[] = "cell-demo";
constexpr std::chrono::seconds kLeaseGrantTimeout{10};

Eigen::Isometry3d FromWire(const v1::Pose& p) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(p.orientation().w(), p.orientation().x(), p.orientation().y(),
                                  p.orientation().z())
                   .normalized()
                   .toRotationMatrix();
  T.translation() << p.position().x_mm(), p.position().y_mm(), p.position().z_mm();
  return T;
}

v1::Pose ToWire(const Eigen::Isometry3d& T) {
  v1::Pose p;
  const Eigen::Quaterniond q(T.rotation());
  p.mutable_position()->set_x_mm(T.translation().x());
  p.mutable_position()->set_y_mm(T.translation().y());
  p.mutable_position()->set_z_mm(T.translation().z());
  p.mutable_orientation()->set_w(q.w());
  p.mutable_orientation()->set_x(q.x());
  p.mutable_orientation()->set_y(q.y());
  p.mutable_orientation()->set_z(q.z());
  return p;
}

Eigen::Vector3d FromWire(const v1::Vector3Mm& v) { return {v.x_mm(), v.y_mm(), v.z_mm()}; }

class Demo {
 public:
  Demo(const std::string& address, std::filesystem::path out)
      : channel_(grpc::CreateChannel(address, grpc::InsecureChannelCredentials())),
        cell_(v1::CellService::NewStub(channel_)),
        robot_(v1::RobotService::NewStub(channel_)),
        sensor_(v1::SensorService::NewStub(channel_)),
        ops_(v1::OperationsService::NewStub(channel_)),
        sim_(v1::SimService::NewStub(channel_)),
        out_(std::move(out)) {}

  void Run() {
    std::filesystem::create_directories(out_);
    // Held for the whole run: when it ends the server stops the robot.
    grpc::Status lease_status;
    lease_ = cellctl::LeaseKeeper::Acquire(*cell_, kClientName, kLeaseGrantTimeout, lease_status);
    Check(lease_status, "KeepControl");
    {
      grpc::ClientContext context;
      Check(sim_->GetSensorTruth(&context, {}, &truth_), "GetSensorTruth");
    }
    T_world_base_ = FromWire(truth_.world_base_pose());
    // The active tool becomes the flange itself, so that MoveTo targets are flange poses.
    {
      grpc::ClientContext context;
      v1::SetToolRequest request;
      *request.mutable_wrist_tool_pose() = ToWire(Eigen::Isometry3d::Identity());
      v1::SetToolResponse response;
      lease_->Attach(context);
      Check(robot_->SetTool(&context, request, &response), "SetTool");
    }

    // --- The edge: a straight sweep along the feature curve's tangent at a quarter of its
    // length (a gently curved stretch), the laser line across the edge. The truth curve only
    // says where to go.
    v1::GetFeatureCurveResponse curve;
    {
      grpc::ClientContext context;
      Check(sim_->GetFeatureCurve(&context, {}, &curve), "GetFeatureCurve");
    }
    if (curve.world_curves_size() == 0 || curve.world_curves(0).points_size() < 20) {
      throw Failure("the part has no feature curve");
    }
    const auto& pts = curve.world_curves(0).points();
    const int i = pts.size() / 4;
    const Eigen::Vector3d edge = FromWire(pts[i]);
    Eigen::Vector3d tangent = FromWire(pts[i + 8]) - FromWire(pts[i - 8]);
    tangent.z() = 0.0;
    tangent.normalize();
    // The tool follows the edge as in execution, its tip 6 mm above it: the laser line, mounted
    // 20 mm ahead of the tip, crosses the edge in the middle of the 80 to 130 mm measuring
    // range, so each profile shows the block's top and the fillet rolling off it; the table,
    // 45 mm lower, lies beyond the range.
    const auto edge_sweep = Sweep(edge + Eigen::Vector3d(0, 0, kTipClearanceMm), tangent, 60.0);
    const cv::Mat edge_image = RenderSweep(edge_sweep);
    Write("sweep_edge.png", edge_image,
          "edge sweep, " + std::to_string(edge_sweep.size()) + " profiles, coloured by height");
    Write("profile.png", PlotProfile(PickProfile(edge_sweep)),
          "one edge profile, invalid points marked red");

    // --- The ball: the tool tip 6 mm above its top, the sweep set back by the laser's
    // look-ahead (its plane's distance ahead of the tip) so that the line passes over the whole
    // ball while the tip never reaches beyond its top.
    const Eigen::Vector3d ball = FromWire(truth_.ball_center());
    const double radius = truth_.ball_diameter_mm() / 2.0;
    const double look_ahead_mm = (FromWire(truth_.true_wrist_tool_pose()).inverse() *
                                  FromWire(truth_.true_wrist_laser_pose()))
                                     .translation()
                                     .x();
    const auto ball_sweep =
        Sweep(ball + Eigen::Vector3d(-look_ahead_mm, 0, radius + kTipClearanceMm),
              Eigen::Vector3d::UnitX(), 40.0);
    Write("sweep_ball.png", RenderSweep(ball_sweep),
          "ball sweep, " + std::to_string(ball_sweep.size()) + " profiles, coloured by height");

    // --- The tool tip in the calibration area: the point nearest both tool cameras' optical
    // axes (from their true poses: again only to choose where to go).
    const Eigen::Vector3d area = CameraArea();
    const Eigen::Isometry3d T_wrist_tool = FromWire(truth_.true_wrist_tool_pose());
    Eigen::Isometry3d T_world_wrist = Eigen::Isometry3d::Identity();
    T_world_wrist.linear() = Eigen::Vector3d(1.0, -1.0, -1.0).asDiagonal();
    T_world_wrist.translation() = area - T_world_wrist.linear() * T_wrist_tool.translation();
    MoveTo(T_world_wrist, false, 0.0);
    for (const char* id : {"tool_a", "tool_b", "overhead"}) Snapshot(id);
    Check(lease_->Release(), "the control lease");
  }

 private:
  // A frame at `p_world`, z down, x along `direction`: the tool pointing down, travelling along
  // `direction` (the laser, mounted ahead of the tool along its x, leads).
  Eigen::Isometry3d DownAlong(const Eigen::Vector3d& p_world, const Eigen::Vector3d& direction) {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    const Eigen::Vector3d z(0, 0, -1);
    const Eigen::Vector3d x = direction.normalized();
    T.linear().col(0) = x;
    T.linear().col(1) = z.cross(x);
    T.linear().col(2) = z;
    T.translation() = p_world;
    return T;
  }

  void MoveTo(const Eigen::Isometry3d& T_world_wrist, bool linear, double speed_mm_per_s) {
    v1::MoveToRequest request;
    *request.mutable_base_tool_pose() = ToWire(T_world_base_.inverse() * T_world_wrist);
    request.set_kind(linear ? v1::MOTION_KIND_LINEAR : v1::MOTION_KIND_JOINT);
    if (linear) request.set_speed_mm_per_s(speed_mm_per_s);
    if (!linear) request.set_speed_fraction(0.5);
    v1::MoveToResponse response;
    {
      grpc::ClientContext context;
      lease_->Attach(context);
      Check(robot_->MoveTo(&context, request, &response), "MoveTo");
    }
    grpc::ClientContext context;
    v1::WaitOperationRequest wait;
    wait.set_name(response.operation().name());
    wait.mutable_timeout()->set_seconds(120);
    v1::WaitOperationResponse done;
    Check(ops_->WaitOperation(&context, wait, &done), "WaitOperation");
    if (!done.operation().done() || done.operation().has_error()) {
      throw Failure("move failed: " + done.operation().error().message());
    }
  }

  // Free-running sweep of the tool tip over `length_mm` centred on `centre`, along `direction`
  // (the true tool mounting only says where the tip is, so that it clears the part).
  std::vector<v1::Profile> Sweep(const Eigen::Vector3d& centre, const Eigen::Vector3d& direction,
                                 double length_mm) {
    const Eigen::Isometry3d T_wrist_tool = FromWire(truth_.true_wrist_tool_pose());
    const Eigen::Vector3d d = direction.normalized();
    auto wrist_at = [&](const Eigen::Vector3d& p) {
      return DownAlong(p, d) * T_wrist_tool.inverse();
    };
    MoveTo(wrist_at(centre - d * length_mm / 2), false, 0.0);
    {
      grpc::ClientContext context;
      v1::StartProfileScannerRequest request;
      request.set_rate_hz(100.0);
      v1::StartProfileScannerResponse response;
      lease_->Attach(context);
      Check(sensor_->StartProfileScanner(&context, request, &response), "StartProfileScanner");
    }
    std::vector<v1::Profile> profiles;
    grpc::ClientContext stream_context;
    auto reader = sensor_->StreamProfiles(&stream_context, v1::StreamProfilesRequest());
    std::thread collector([&] {
      v1::StreamProfilesResponse message;
      while (reader->Read(&message)) profiles.push_back(message.profile());
    });
    try {
      MoveTo(wrist_at(centre + d * length_mm / 2), true, 20.0);
    } catch (...) {
      stream_context.TryCancel();
      collector.join();
      throw;
    }
    stream_context.TryCancel();
    collector.join();
    (void)reader->Finish();
    grpc::ClientContext context;
    v1::StopProfileScannerResponse response;
    lease_->Attach(context);
    Check(sensor_->StopProfileScanner(&context, {}, &response), "StopProfileScanner");
    if (profiles.empty()) throw Failure("the sweep produced no profiles");
    return profiles;
  }

  // Rows: profiles in sweep order; columns: sensor columns. Height = largest measured range
  // (the lowest surface) minus the point's range, blue (lowest) to red (highest), the scale
  // spanning the sweep's heights (at least 10 mm).
  static cv::Mat RenderSweep(const std::vector<v1::Profile>& profiles) {
    std::vector<double> ranges;
    for (const auto& p : profiles) {
      for (int i = 0; i < p.z_mm_size(); ++i) {
        if (p.valid(i)) ranges.push_back(p.z_mm(i));
      }
    }
    double floor_mm = 0.0, scale_mm = kMinHeightScaleMm;
    if (!ranges.empty()) {
      // The 1st and 99th percentiles, so that spikes set neither end of the scale.
      std::sort(ranges.begin(), ranges.end());
      floor_mm = ranges[ranges.size() * 99 / 100];
      scale_mm = std::max(kMinHeightScaleMm, floor_mm - ranges[ranges.size() / 100]);
    }
    const int cols = profiles.front().z_mm_size();
    cv::Mat grey(static_cast<int>(profiles.size()), cols, CV_8UC1, cv::Scalar(0));
    cv::Mat mask(grey.size(), CV_8UC1, cv::Scalar(0));
    for (int r = 0; r < grey.rows; ++r) {
      const auto& p = profiles[r];
      for (int c = 0; c < std::min(cols, p.z_mm_size()); ++c) {
        if (!p.valid(c)) continue;
        const double h = std::clamp((floor_mm - p.z_mm(c)) / scale_mm, 0.0, 1.0);
        grey.at<std::uint8_t>(r, c) = static_cast<std::uint8_t>(std::lround(h * 255.0));
        mask.at<std::uint8_t>(r, c) = 255;
      }
    }
    cv::Mat colour;
    cv::applyColorMap(grey, colour, cv::COLORMAP_JET);
    cv::Mat out(colour.size(), CV_8UC3, cv::Scalar(0, 0, 0));
    colour.copyTo(out, mask);
    cv::Mat scaled;
    cv::resize(out, scaled, cv::Size(cols, std::max(400, grey.rows * 2)), 0, 0, cv::INTER_NEAREST);
    return scaled;
  }

  // The profile nearest the middle of the sweep that has both valid and invalid points.
  static const v1::Profile& PickProfile(const std::vector<v1::Profile>& profiles) {
    const std::size_t mid = profiles.size() / 2;
    for (std::size_t k = 0; k < profiles.size(); ++k) {
      for (const std::size_t i : {mid + k, mid - k}) {
        if (i >= profiles.size()) continue;
        const auto& p = profiles[i];
        if (p.valid_count() > p.z_mm_size() / 10 && p.valid_count() < p.z_mm_size()) return p;
      }
    }
    return profiles[mid];
  }

  static cv::Mat PlotProfile(const v1::Profile& p) {
    constexpr int kW = 1000, kH = 600, kLeft = 60, kRight = 20, kTop = 20, kBottom = 80;
    cv::Mat img(kH, kW, CV_8UC3, cv::Scalar(255, 255, 255));
    const double z_lo = 80.0, z_hi = 130.0;  // the measuring range, near at the top
    const int n = p.z_mm_size();
    auto px = [&](int column) {
      return kLeft + static_cast<int>(std::lround(static_cast<double>(column) / std::max(1, n - 1) *
                                                  (kW - kLeft - kRight)));
    };
    auto py = [&](double z) {
      return kTop +
             static_cast<int>(std::lround((z - z_lo) / (z_hi - z_lo) * (kH - kTop - kBottom)));
    };
    cv::rectangle(img, {kLeft, kTop}, {kW - kRight, kH - kBottom}, cv::Scalar(0, 0, 0), 1);
    for (double z = z_lo; z <= z_hi + 1e-9; z += 10.0) {
      cv::line(img, {kLeft - 5, py(z)}, {kLeft, py(z)}, cv::Scalar(0, 0, 0), 1);
      cv::putText(img, std::to_string(static_cast<int>(z)), {5, py(z) + 5},
                  cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
    }
    for (int i = 0; i < n; ++i) {
      if (p.valid(i) && std::isfinite(p.z_mm(i))) {
        const double z = std::clamp(p.z_mm(i), z_lo, z_hi);
        cv::circle(img, {px(i), py(z)}, 1, cv::Scalar(200, 60, 0), cv::FILLED);
      } else {
        // Invalid: a red tick in the strip below the plot.
        cv::line(img, {px(i), kH - kBottom + 8}, {px(i), kH - kBottom + 24}, cv::Scalar(0, 0, 255),
                 1);
      }
    }
    cv::putText(img,
                "profile " + std::to_string(p.sequence()) + ": z [mm] over sensor column; " +
                    std::to_string(p.valid_count()) + " valid (blue), " +
                    std::to_string(n - p.valid_count()) + " invalid (red)",
                {kLeft, kH - 20}, cv::FONT_HERSHEY_SIMPLEX, 0.55, cv::Scalar(0, 0, 0), 1);
    return img;
  }

  Eigen::Vector3d CameraArea() const {
    // Least-squares point nearest the optical axes of the tool cameras.
    Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
    Eigen::Vector3d b = Eigen::Vector3d::Zero();
    int n = 0;
    for (const auto& c : truth_.cameras()) {
      if (c.camera_id() != "tool_a" && c.camera_id() != "tool_b") continue;
      const Eigen::Isometry3d T = FromWire(c.world_camera_pose());
      const Eigen::Vector3d d = T.linear().col(2);
      const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - d * d.transpose();
      A += P;
      b += P * T.translation();
      ++n;
    }
    if (n < 2) throw Failure("the cell has no tool_a and tool_b cameras");
    return A.ldlt().solve(b);
  }

  void Snapshot(const std::string& id) {
    grpc::ClientContext context;
    context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(60));
    v1::GetCameraImageRequest request;
    request.set_camera_id(id);
    v1::GetCameraImageResponse response;
    Check(sensor_->GetCameraImage(&context, request, &response), "GetCameraImage " + id);
    const std::vector<unsigned char> bytes(response.png_data().begin(), response.png_data().end());
    const cv::Mat image = cv::imdecode(bytes, cv::IMREAD_UNCHANGED);
    if (image.empty()) throw Failure("camera " + id + ": not a PNG");
    Write(id + ".png", image,
          "camera " + id + ", " + std::to_string(image.cols) + "x" + std::to_string(image.rows));
  }

  void Write(const std::string& name, const cv::Mat& image, const std::string& what) {
    const auto path = out_ / name;
    if (!cv::imwrite(path.string(), image)) throw Failure("cannot write " + path.string());
    std::cout << "wrote " << path.string() << "  (" << what << ")" << std::endl;
  }

  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::CellService::Stub> cell_;
  std::unique_ptr<v1::RobotService::Stub> robot_;
  std::unique_ptr<v1::SensorService::Stub> sensor_;
  std::unique_ptr<v1::OperationsService::Stub> ops_;
  std::unique_ptr<v1::SimService::Stub> sim_;
  std::unique_ptr<cellctl::LeaseKeeper> lease_;
  std::filesystem::path out_;
  v1::GetSensorTruthResponse truth_;
  Eigen::Isometry3d T_world_base_ = Eigen::Isometry3d::Identity();
};

}  // namespace

int main(int argc, char** argv) {
  std::string address = "127.0.0.1:50051", out = "out";
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string flag = argv[i];
    if (flag == "--address") {
      address = argv[i + 1];
    } else if (flag == "--out") {
      out = argv[i + 1];
    } else {
      std::cerr << "usage: cell-demo [--address HOST:PORT] [--out DIR]\n";
      return 2;
    }
  }
  if (argc % 2 == 0) {
    std::cerr << "usage: cell-demo [--address HOST:PORT] [--out DIR]\n";
    return 2;
  }
  try {
    Demo(address, out).Run();
  } catch (const std::exception& e) {
    std::cerr << "cell-demo: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
