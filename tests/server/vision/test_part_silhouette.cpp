// The 2D coarse pose from the overhead camera on rendered silhouettes of prisms (a perspective
// camera sees the walls too), against the placements' truth.

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "cellsrv/vision/part_silhouette.h"

namespace cellsrv::vision {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kHeightMm = 40.0;

OverheadCameraModel Camera() {
  OverheadCameraModel m;
  m.width = 1280;
  m.height = 1024;
  m.fx = m.fy = 2400.0;
  m.cx = 640.0;
  m.cy = 512.0;
  Eigen::Isometry3d T_base_camera = Eigen::Isometry3d::Identity();
  T_base_camera.linear() << 1, 0, 0, 0, -1, 0, 0, 0, -1;
  T_base_camera.translation() = Eigen::Vector3d(450.0, 0.0, 1200.0);
  m.T_camera_base = T_base_camera.inverse();
  return m;
}

// An L: 120 x 80 with a 40 x 40 notch, part frame at its bounding box's centre.
std::vector<Eigen::Vector2d> LShape() {
  return {{-60, -40}, {60, -40}, {60, 0}, {20, 0}, {20, 40}, {-60, 40}};
}
std::vector<Eigen::Vector2d> Rectangle() { return {{-60, -30}, {60, -30}, {60, 30}, {-60, 30}}; }

cv::Mat Background(std::uint32_t seed) {
  cv::Mat bg(1024, 1280, CV_8UC1, cv::Scalar(90));
  cv::Mat noise(bg.size(), CV_16SC1);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0, 2);
  cv::Mat out;
  bg.convertTo(out, CV_16SC1);
  out += noise;
  out.convertTo(bg, CV_8UC1);
  return bg;
}

// Draws a prism of `outline` (part frame) at (xy, yaw) onto `image`: top, bottom and walls.
void Draw(cv::Mat& image, const OverheadCameraModel& camera,
          const std::vector<Eigen::Vector2d>& outline, const Eigen::Vector2d& xy, double yaw) {
  const Eigen::Rotation2Dd R(yaw);
  std::vector<cv::Point> top, bottom;
  const int shift = 4;  // sub-pixel vertices
  for (const Eigen::Vector2d& q : outline) {
    const Eigen::Vector2d p = R * q + xy;
    const Eigen::Vector2d a = *camera.Project(Eigen::Vector3d(p.x(), p.y(), kHeightMm));
    const Eigen::Vector2d b = *camera.Project(Eigen::Vector3d(p.x(), p.y(), 0.0));
    top.emplace_back(static_cast<int>(std::lround(a.x() * 16)),
                     static_cast<int>(std::lround(a.y() * 16)));
    bottom.emplace_back(static_cast<int>(std::lround(b.x() * 16)),
                        static_cast<int>(std::lround(b.y() * 16)));
  }
  for (std::size_t i = 0; i < outline.size(); ++i) {
    const std::size_t j = (i + 1) % outline.size();
    const std::vector<cv::Point> wall{top[i], top[j], bottom[j], bottom[i]};
    cv::fillConvexPoly(image, wall, cv::Scalar(160), cv::LINE_AA, shift);
  }
  cv::fillPoly(image, std::vector<std::vector<cv::Point>>{top}, cv::Scalar(200), cv::LINE_AA,
               shift);
}

// The reference silhouette of `outline`, learned at (450, 0), yaw 0 (under the camera).
PartSilhouette Learned(const OverheadCameraModel& camera, const cv::Mat& background,
                       const std::vector<Eigen::Vector2d>& outline) {
  cv::Mat image = background.clone();
  Draw(image, camera, outline, {450.0, 0.0}, 0.0);
  return LearnSilhouette(image, background, camera, kHeightMm, {450.0, 0.0}, 0.0);
}

double AngleDeg(double a) {
  a = std::remainder(a, 2.0 * kPi);
  return std::abs(a) * 180.0 / kPi;
}

TEST(PartSilhouette, FiftyPlacementsAtAnyRotationWithinAMillimetreAndADegree) {
  const OverheadCameraModel camera = Camera();
  const cv::Mat background = Background(1);
  const PartSilhouette reference = Learned(camera, background, LShape());
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ux(360.0, 540.0), uy(-90.0, 90.0), uyaw(-kPi, kPi);
  double worst_mm = 0.0, worst_deg = 0.0;
  for (int k = 0; k < 50; ++k) {
    const Eigen::Vector2d xy(ux(rng), uy(rng));
    const double yaw = uyaw(rng);
    cv::Mat image = Background(100 + k);
    Draw(image, camera, LShape(), xy, yaw);
    const SilhouetteLocateResult r = LocateSilhouette(image, background, camera, reference);
    ASSERT_TRUE(r.ok()) << k << ": " << r.message;
    EXPECT_FALSE(r.symmetric) << k;
    worst_mm = std::max(worst_mm, (r.xy_mm - xy).norm());
    worst_deg = std::max(worst_deg, AngleDeg(r.yaw_rad - yaw));
  }
  std::printf("[figure] 2D coarse, 50 placements: worst %.3f mm and %.3f deg\n", worst_mm,
              worst_deg);
  EXPECT_LT(worst_mm, 1.0);
  EXPECT_LT(worst_deg, 1.0);
}

TEST(PartSilhouette, NoPartTwoPartsAndAnotherPartAreRefused) {
  const OverheadCameraModel camera = Camera();
  const cv::Mat background = Background(1);
  const PartSilhouette reference = Learned(camera, background, LShape());
  SilhouetteLocateResult r = LocateSilhouette(Background(2), background, camera, reference);
  EXPECT_EQ(r.failure, SilhouetteFailure::kNoPart) << r.message;
  cv::Mat two = Background(3);
  Draw(two, camera, LShape(), {380.0, -80.0}, 0.3);
  Draw(two, camera, LShape(), {530.0, 80.0}, 2.0);
  r = LocateSilhouette(two, background, camera, reference);
  EXPECT_EQ(r.failure, SilhouetteFailure::kSeveralParts) << r.message;
  EXPECT_EQ(r.regions, 2);
  cv::Mat other = Background(4);
  Draw(other, camera, {{-70, -45}, {70, -45}, {70, 45}, {-70, 45}}, {450.0, 10.0}, 0.5);
  r = LocateSilhouette(other, background, camera, reference);
  EXPECT_EQ(r.failure, SilhouetteFailure::kPoorMatch) << r.mean_distance_mm;
}

TEST(PartSilhouette, ASymmetricPartIsFlaggedWithItsOtherOrientation) {
  const OverheadCameraModel camera = Camera();
  const cv::Mat background = Background(1);
  const PartSilhouette reference = Learned(camera, background, Rectangle());
  cv::Mat image = Background(5);
  Draw(image, camera, Rectangle(), {470.0, -30.0}, 1.0);
  const SilhouetteLocateResult r = LocateSilhouette(image, background, camera, reference);
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_TRUE(r.symmetric);
  // One of the two orientations is the placement's, the other half a turn from it.
  const double a = std::min(AngleDeg(r.yaw_rad - 1.0), AngleDeg(r.symmetric_yaw_rad - 1.0));
  EXPECT_LT(a, 1.0);
  EXPECT_NEAR(AngleDeg(r.yaw_rad - r.symmetric_yaw_rad), 180.0, 2.0);
}

TEST(PartSilhouette, LearningFlagsSymmetryAndTheJsonRoundTripsExactly) {
  const OverheadCameraModel camera = Camera();
  const cv::Mat background = Background(1);
  const PartSilhouette l_shape = Learned(camera, background, LShape());
  EXPECT_FALSE(l_shape.symmetric);
  const PartSilhouette rectangle = Learned(camera, background, Rectangle());
  EXPECT_TRUE(rectangle.symmetric);
  EXPECT_NEAR(AngleDeg(rectangle.symmetric_yaw_rad), 180.0, 2.0);

  const PartSilhouette back = SilhouetteFromJson(SilhouetteToJson(rectangle));
  ASSERT_EQ(back.outline_part_mm.size(), rectangle.outline_part_mm.size());
  for (std::size_t i = 0; i < back.outline_part_mm.size(); ++i) {
    EXPECT_EQ(back.outline_part_mm[i], rectangle.outline_part_mm[i]) << i;
  }
  EXPECT_EQ(back.centroid_part_mm, rectangle.centroid_part_mm);
  EXPECT_EQ(back.area_mm2, rectangle.area_mm2);
  EXPECT_EQ(back.plane_height_mm, rectangle.plane_height_mm);
  EXPECT_EQ(back.symmetric, rectangle.symmetric);
  EXPECT_EQ(back.symmetric_yaw_rad, rectangle.symmetric_yaw_rad);

  for (const char* bad :
       {"", "[]", R"({"version":2})", R"({"version":1,"outline_part_mm":[[0,0]]})"}) {
    SCOPED_TRACE(bad);
    EXPECT_THROW(SilhouetteFromJson(bad), std::invalid_argument);
  }
  std::string no_height = SilhouetteToJson(l_shape);
  no_height.replace(no_height.find("\"plane_height_mm\""), 17, "\"plane_height_xx\"");
  try {
    SilhouetteFromJson(no_height);
    ADD_FAILURE() << "no plane height accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("plane_height_mm"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace cellsrv::vision
