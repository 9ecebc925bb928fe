// The sensor demo end to end: starts a real cell-server on the mock cell, runs cell-demo against
// it, and checks that every picture it writes is a valid PNG of the right size that shows what
// it should: the edge sweep measures the part's top up to its edge and nothing beyond it (the
// table is out of range there), the tool tip is dark against the bright background in both tool
// cameras where projecting the true tip with the true camera model puts it, and the overhead
// camera shows the part brighter than the table.

#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <thread>

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <Eigen/Geometry>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "cell/v1/sim_service.grpc.pb.h"
#include "cellsrv/drivers/sim/mock_cell.h"

extern char** environ;

namespace {

namespace fs = std::filesystem;
namespace v1 = cell::v1;

Eigen::Isometry3d FromWire(const v1::Pose& p) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::Quaterniond(p.orientation().w(), p.orientation().x(), p.orientation().y(),
                                  p.orientation().z())
                   .normalized()
                   .toRotationMatrix();
  T.translation() << p.position().x_mm(), p.position().y_mm(), p.position().z_mm();
  return T;
}

cellsrv::sim::PinholeCamera FromWire(const v1::CameraIntrinsics& k) {
  cellsrv::sim::PinholeCamera c;
  c.width = k.width_px();
  c.height = k.height_px();
  c.fx = k.fx_px();
  c.fy = k.fy_px();
  c.cx = k.cx_px();
  c.cy = k.cy_px();
  c.k1 = k.k1();
  c.k2 = k.k2();
  c.k3 = k.k3();
  return c;
}

class DemoTest : public ::testing::Test {
 protected:
  void SetUp() override {
    work_ = fs::temp_directory_path() /
            ("cell-demo-test-" + std::to_string(::getpid()) + "-" +
             std::to_string(std::chrono::steady_clock::now().time_since_epoch().count()));
    fs::create_directories(work_);
    const std::string ready = (work_ / "address").string();
    const std::string data = (work_ / "var").string();
    std::vector<std::string> args = {
        CELL_SERVER_EXE, "--listen", "127.0.0.1:0",        "--data-dir",       data,
        "--ready-file",  ready,      "--mock-cell-config", CELL_MOCK_CELL_TOML};
    std::vector<char*> argv;
    for (auto& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    ASSERT_EQ(posix_spawn(&server_pid_, CELL_SERVER_EXE, nullptr, nullptr, argv.data(), environ),
              0);
    for (int i = 0; i < 300 && address_.empty(); ++i) {
      std::ifstream file(ready);
      std::getline(file, address_);
      if (address_.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    ASSERT_FALSE(address_.empty()) << "cell-server did not become ready in 30 s";
  }

  void TearDown() override {
    if (server_pid_ > 0) {
      ::kill(server_pid_, SIGTERM);
      int status = 0;
      ::waitpid(server_pid_, &status, 0);
      EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "cell-server exit " << status;
    }
    std::error_code ignored;
    fs::remove_all(work_, ignored);
  }

  cv::Mat Read(const std::string& name, int flags = cv::IMREAD_UNCHANGED) {
    const auto path = work_ / "out" / name;
    std::ifstream file(path, std::ios::binary);
    char magic[8] = {};
    file.read(magic, 8);
    EXPECT_EQ(std::string(magic + 1, 3), "PNG") << name;
    const cv::Mat image = cv::imread(path.string(), flags);
    EXPECT_FALSE(image.empty()) << name;
    return image;
  }

  fs::path work_;
  pid_t server_pid_ = -1;
  std::string address_;
};

TEST_F(DemoTest, WritesThePicturesAndEachShowsWhatItShould) {
  const std::string command = std::string(CELL_DEMO_EXE) + " --address " + address_ + " --out " +
                              (work_ / "out").string() + " > " + (work_ / "demo.log").string() +
                              " 2>&1";
  const int rc = std::system(command.c_str());
  std::ifstream log_file(work_ / "demo.log");
  const std::string log((std::istreambuf_iterator<char>(log_file)), {});
  ASSERT_EQ(rc, 0) << log;
  for (const char* name : {"sweep_edge.png", "sweep_ball.png", "profile.png", "tool_a.png",
                           "tool_b.png", "overhead.png"}) {
    EXPECT_NE(log.find(std::string("out/") + name), std::string::npos) << name << "\n" << log;
  }

  // The truth now: the robot rests with the tool tip in the camera area.
  auto channel = grpc::CreateChannel(address_, grpc::InsecureChannelCredentials());
  auto sim = v1::SimService::NewStub(channel);
  v1::GetSensorTruthResponse truth;
  {
    grpc::ClientContext context;
    ASSERT_TRUE(sim->GetSensorTruth(&context, {}, &truth).ok());
  }

  // The edge sweep, the tool following the edge with the laser 20 mm ahead: the laser line
  // crosses the edge mid-range, so the block's top and fillet (the sensor columns on the
  // block's side, the right of the picture) are measured and coloured, while the table beyond
  // the edge, 45 mm lower, is out of range (black, the left of the picture).
  {
    const cv::Mat sweep = Read("sweep_edge.png");
    ASSERT_EQ(sweep.type(), CV_8UC3);
    EXPECT_EQ(sweep.cols, 1280);
    EXPECT_GE(sweep.rows, 400);
    int measured = 0, left_black = 0, right_measured = 0;
    for (int r = 0; r < sweep.rows; ++r) {
      for (int c = 0; c < sweep.cols; ++c) {
        const bool black = sweep.at<cv::Vec3b>(r, c) == cv::Vec3b(0, 0, 0);
        measured += !black;
        if (c < sweep.cols / 3) left_black += black;
        if (c >= sweep.cols - sweep.cols / 3) right_measured += !black;
      }
    }
    const double n = static_cast<double>(sweep.total());
    const double third = static_cast<double>(sweep.rows) * (sweep.cols / 3);
    EXPECT_GT(measured / n, 0.3) << "block top and fillet";
    EXPECT_LT(measured / n, 0.8) << "the table beyond the edge is out of range";
    EXPECT_GT(left_black / third, 0.7) << "table side";
    EXPECT_GT(right_measured / third, 0.9) << "block side";
  }
  {
    const cv::Mat ball = Read("sweep_ball.png");
    EXPECT_EQ(ball.cols, 1280);
    const cv::Mat profile = Read("profile.png");
    EXPECT_EQ(profile.cols, 1000);
    EXPECT_EQ(profile.rows, 600);
    int red = 0, blue = 0;
    for (int r = 0; r < profile.rows; ++r) {
      for (int c = 0; c < profile.cols; ++c) {
        const cv::Vec3b bgr = profile.at<cv::Vec3b>(r, c);
        if (bgr[2] > 200 && bgr[1] < 50 && bgr[0] < 50) ++red;
        if (bgr[0] > 150 && bgr[2] < 50) ++blue;
      }
    }
    EXPECT_GT(red, 0) << "invalid points marked";
    EXPECT_GT(blue, 500) << "valid points plotted";
  }

  // The tool cameras: a point 4 mm up the tool axis from the true tip, projected with the true
  // camera model, is dark; the background is bright.
  const Eigen::Isometry3d T_world_tool = FromWire(truth.true_world_tool_pose());
  const Eigen::Isometry3d T_world_wrist =
      T_world_tool * FromWire(truth.true_wrist_tool_pose()).inverse();
  const Eigen::Vector3d tip = T_world_tool.translation();
  const Eigen::Vector3d up = (T_world_wrist.translation() - tip).normalized();
  for (const auto& camera : truth.cameras()) {
    const cv::Mat image = Read(camera.camera_id() + ".png");
    EXPECT_EQ(image.type(), CV_8UC1) << camera.camera_id();
    EXPECT_EQ(image.cols, camera.intrinsics().width_px()) << camera.camera_id();
    EXPECT_EQ(image.rows, camera.intrinsics().height_px()) << camera.camera_id();
    if (camera.camera_id() == "overhead") continue;
    const auto model = FromWire(camera.intrinsics());
    const Eigen::Isometry3d T_camera_world = FromWire(camera.world_camera_pose()).inverse();
    const auto pixel = model.Project(T_camera_world * (tip + 4.0 * up));
    ASSERT_TRUE(pixel.has_value()) << camera.camera_id();
    const int u = static_cast<int>(std::lround(pixel->x()));
    const int v = static_cast<int>(std::lround(pixel->y()));
    ASSERT_TRUE(u >= 2 && v >= 2 && u < image.cols - 2 && v < image.rows - 2)
        << camera.camera_id() << ": the tip projects outside the image at " << u << ", " << v;
    const double tool = cv::mean(image(cv::Rect(u - 1, v - 1, 3, 3)))[0];
    cv::Mat sorted = image.reshape(1, 1).clone();
    cv::sort(sorted, sorted, cv::SORT_ASCENDING);
    const double background = sorted.at<std::uint8_t>(0, sorted.cols / 2);
    EXPECT_LT(tool, 100.0) << camera.camera_id();
    EXPECT_GT(background, tool + 80.0) << camera.camera_id();
  }

  // The overhead camera: classify a grid of pixels by what the true camera ray hits in the same
  // scene (the same configuration, the part where the truth says), compare the grey levels.
  {
    const cv::Mat image = Read("overhead.png");
    cellsrv::sim::MockCell scene_cell(cellsrv::sim::LoadMockCellConfig(CELL_MOCK_CELL_TOML));
    scene_cell.PlacePart(FromWire(truth.world_part_pose()));
    const v1::CameraTruth* overhead = nullptr;
    for (const auto& c : truth.cameras()) {
      if (c.camera_id() == "overhead") overhead = &c;
    }
    ASSERT_NE(overhead, nullptr);
    const Eigen::Isometry3d T_world_camera = FromWire(overhead->world_camera_pose());
    const auto model = FromWire(overhead->intrinsics());
    double part_sum = 0.0, table_sum = 0.0;
    int part_n = 0, table_n = 0;
    for (int v = 8; v < image.rows; v += 16) {
      for (int u = 8; u < image.cols; u += 16) {
        cellsrv::sim::Ray ray;
        ray.origin = T_world_camera.translation();
        ray.direction = T_world_camera.linear() * model.Unproject(Eigen::Vector2d(u, v));
        const auto hit = scene_cell.scene().CastRay(ray);
        if (!hit.hit() || hit.normal.z() < 0.99) continue;
        const double grey = image.at<std::uint8_t>(v, u);
        if (hit.object == scene_cell.Truth().part_object_id()) {
          part_sum += grey;
          ++part_n;
        } else if (hit.object == cellsrv::sim::Scene::kTable) {
          table_sum += grey;
          ++table_n;
        }
      }
    }
    ASSERT_GT(part_n, 50);
    ASSERT_GT(table_n, 500);
    EXPECT_GT(part_sum / part_n, table_sum / table_n + 20.0);
  }
}

}  // namespace
