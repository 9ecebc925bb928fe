// The camera renders: the tool-tip cameras show the tip where the true camera model projects
// it, moving by the right number of pixels when the tool moves 1 mm; the overhead camera shows
// the part; renders are deterministic.

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "cellsrv/drivers/sim/scene/camera_model.h"
#include "cellsrv/drivers/sim/scene/procedural_part.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

// Tip of a tool that points down in the image (apex lowest): sub-pixel 50% edge crossings in
// each row of the cone, a line fitted to each side, their intersection. Uses only the image.
Eigen::Vector2d DetectTip(const cv::Mat& image) {
  const double background = 205.0, tool = 35.0, level = 0.5 * (background + tool);
  int apex_row = -1;
  for (int v = image.rows - 1; v >= 0 && apex_row < 0; --v) {
    for (int u = 0; u < image.cols; ++u) {
      if (image.at<std::uint8_t>(v, u) < level) {
        apex_row = v;
        break;
      }
    }
  }
  if (apex_row < 0) return {-1, -1};
  // Width of the silhouette per row, up from the apex, until it stops growing (the shaft).
  std::vector<Eigen::Vector2d> left, right;  // (v, u)
  double shaft_width = 0;
  std::vector<std::pair<double, double>> rows;
  for (int v = apex_row; v >= 0 && apex_row - v < 400; --v) {
    const std::uint8_t* row = image.ptr<std::uint8_t>(v);
    double l = -1, r = -1;
    for (int u = 1; u < image.cols; ++u) {
      const double a = row[u - 1], b = row[u];
      if (l < 0 && a >= level && b < level) l = u - 1 + (a - level) / (a - b);
      if (l >= 0 && a < level && b >= level) {
        r = u - 1 + (a - level) / (a - b);
        break;
      }
    }
    if (l < 0 || r < 0) continue;
    rows.emplace_back(l, r);
    shaft_width = std::max(shaft_width, r - l);
  }
  // Rows of the cone between 20% and 80% of the shaft width: clear of the blurred apex and
  // of the cone-shaft join.
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const double w = rows[k].second - rows[k].first;
    if (w < 0.2 * shaft_width || w > 0.8 * shaft_width) continue;
    const double v = apex_row - static_cast<double>(k);
    left.emplace_back(v, rows[k].first);
    right.emplace_back(v, rows[k].second);
  }
  auto fit = [](const std::vector<Eigen::Vector2d>& pts) {  // u = a v + b
    Eigen::MatrixXd A(pts.size(), 2);
    Eigen::VectorXd b(pts.size());
    for (std::size_t i = 0; i < pts.size(); ++i) {
      A.row(i) << pts[i].x(), 1.0;
      b(i) = pts[i].y();
    }
    return Eigen::Vector2d(A.colPivHouseholderQr().solve(b));
  };
  const Eigen::Vector2d l = fit(left), r = fit(right);
  const double v = (r.y() - l.y()) / (l.x() - r.x());
  return {l.x() * v + l.y(), v};
}

struct ToolCameraRig {
  PinholeCamera camera = PinholeCamera{}.Zoomed(2.0);
  Eigen::Isometry3d T_world_camera;
  ToolGeometry tool;
  SilhouetteSettings settings;
};

Eigen::Isometry3d ToolPointingDown(const Eigen::Vector3d& tip) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitX()).matrix();  // tool z = world -z
  T.translation() = tip;
  return T;
}

TEST(ToolCameraTest, TipMovesByTheProjectedPixelAmountWhenTheToolMovesOneMillimetre) {
  const Eigen::Vector3d calibration_point(600.0, -300.0, 250.0);
  // Two cameras 90 degrees apart, level with the calibration area, 400 mm away.
  for (const double azimuth : {0.0, 0.5 * kPi}) {
    ToolCameraRig rig;
    const Eigen::Vector3d eye =
        calibration_point + 400.0 * Eigen::Vector3d(std::cos(azimuth), std::sin(azimuth), 0.05);
    rig.T_world_camera = LookAt(eye, calibration_point);
    // Off the optical axis, so that the lens distortion matters.
    const Eigen::Vector3d tip0 = calibration_point + Eigen::Vector3d(0, 0, -15.0) +
                                 rig.T_world_camera.linear().col(0) * 20.0;
    std::optional<Eigen::Vector2d> previous_detected, previous_projected;
    double worst_position = 0.0, worst_motion = 0.0;
    for (const Eigen::Vector3d& step : {Eigen::Vector3d(0, 0, 0), Eigen::Vector3d(1, 0, 0),
                                        Eigen::Vector3d(0, 1, 0), Eigen::Vector3d(0, 0, 1)}) {
      const Eigen::Vector3d tip = tip0 + step;
      const cv::Mat image = RenderToolSilhouette(rig.camera, rig.T_world_camera, rig.tool,
                                                 ToolPointingDown(tip), rig.settings, 11);
      ASSERT_EQ(image.type(), CV_8UC1);
      const Eigen::Vector2d detected = DetectTip(image);
      const Eigen::Vector2d projected = *rig.camera.Project(rig.T_world_camera.inverse() * tip);
      EXPECT_LT((detected - projected).norm(), 0.3) << "azimuth " << azimuth;
      worst_position = std::max(worst_position, (detected - projected).norm());
      if (step.norm() > 0) {
        const Eigen::Vector2d moved = detected - *previous_detected;
        const Eigen::Vector2d expected = projected - *previous_projected;
        EXPECT_LT((moved - expected).norm(), 0.1)
            << "moved " << moved.transpose() << " expected " << expected.transpose();
        worst_motion = std::max(worst_motion, (moved - expected).norm());
      }
      previous_detected = detected;
      previous_projected = projected;
    }
    RecordProperty(azimuth == 0.0 ? "camera_a_worst_tip_error_px" : "camera_b_worst_tip_error_px",
                   std::to_string(worst_position));
    RecordProperty(azimuth == 0.0 ? "camera_a_worst_1mm_motion_error_px"
                                  : "camera_b_worst_1mm_motion_error_px",
                   std::to_string(worst_motion));
  }
}

TEST(ToolCameraTest, EmptyViewIsBackgroundAndSeedsDecideTheNoise) {
  ToolCameraRig rig;
  rig.T_world_camera = LookAt({0, 0, 0}, {1, 0, 0});
  const auto tool = ToolPointingDown({400, 0, 10});
  const cv::Mat a =
      RenderToolSilhouette(rig.camera, rig.T_world_camera, rig.tool, tool, rig.settings, 5);
  const cv::Mat b =
      RenderToolSilhouette(rig.camera, rig.T_world_camera, rig.tool, tool, rig.settings, 5);
  const cv::Mat c =
      RenderToolSilhouette(rig.camera, rig.T_world_camera, rig.tool, tool, rig.settings, 6);
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
  EXPECT_GT(cv::norm(a, c, cv::NORM_INF), 0.0);
  const cv::Mat empty =
      RenderToolSilhouette(rig.camera, rig.T_world_camera, rig.tool, std::nullopt, rig.settings, 5);
  double lo, hi;
  cv::minMaxLoc(empty, &lo, &hi);
  EXPECT_GT(lo, 130.0);  // vignetted background, no tool
  cv::minMaxLoc(a, &lo, &hi);
  EXPECT_LT(lo, 50.0);  // the tool is there
}

TEST(OverheadCameraTest, RendersThePartBrightAgainstTheTable) {
  Scene scene;
  const FilletedBlock part = MakeFilletedBlock();
  Eigen::Isometry3d T_world_part = Eigen::Isometry3d::Identity();
  T_world_part.translation() = Eigen::Vector3d(450, 0, 0);
  scene.AddPart("block", part.mesh, T_world_part, {0.8});
  PinholeCamera camera;
  camera.width = 640;
  camera.height = 512;
  camera.fx = camera.fy = 600.0;
  camera.cx = 319.5;
  camera.cy = 255.5;
  const Eigen::Isometry3d T_world_camera =
      LookAt({450, 0, 1000}, {450, 0, 0}, Eigen::Vector3d::UnitX());
  const cv::Mat image = RenderScene(scene, camera, T_world_camera, ToolGeometry{}, std::nullopt,
                                    SceneRenderSettings{}, 3);
  ASSERT_EQ(image.type(), CV_8UC1);
  // Pixels where the true top of the part projects are bright, a table corner is dark.
  int bright = 0, total = 0;
  for (std::size_t i = 0; i < part.feature_curve_part.size(); i += 50) {
    // 10 mm into the block from the edge (the fillet lies between corner and block): the top.
    const Eigen::Vector3d corner = part.corner_curve_part[i];
    Eigen::Vector3d inward = part.feature_curve_part[i] - corner;
    inward.z() = 0;
    const Eigen::Vector3d p = T_world_part * (corner + 10.0 * inward.normalized());
    const auto pixel = camera.Project(T_world_camera.inverse() * p);
    ASSERT_TRUE(pixel.has_value());
    ++total;
    const int u = static_cast<int>(std::lround(pixel->x())),
              v = static_cast<int>(std::lround(pixel->y()));
    if (u < 0 || v < 0 || u >= image.cols || v >= image.rows) continue;
    bright += image.at<std::uint8_t>(v, u) > 120;
  }
  EXPECT_GT(bright, total * 3 / 4);
  EXPECT_LT(image.at<std::uint8_t>(5, 5), 100);
  const cv::Mat again = RenderScene(scene, camera, T_world_camera, ToolGeometry{}, std::nullopt,
                                    SceneRenderSettings{}, 3);
  EXPECT_EQ(cv::norm(image, again, cv::NORM_INF), 0.0);
}

TEST(PinholeCameraTest, UnprojectInvertsProject) {
  const PinholeCamera camera;
  for (const Eigen::Vector2d& pixel :
       {Eigen::Vector2d(0, 0), Eigen::Vector2d(1279, 1023), Eigen::Vector2d(300.25, 700.5)}) {
    const Eigen::Vector3d ray = camera.Unproject(pixel);
    EXPECT_LT((*camera.Project(ray * 250.0) - pixel).norm(), 1e-9);
  }
}

}  // namespace
}  // namespace cellsrv::sim
