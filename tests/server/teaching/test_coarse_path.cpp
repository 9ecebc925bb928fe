// The geometry of coarse teaching: the laser pose that looks at a point as the sample did, the
// point back into the base frame, the prediction along straight and curved features.

#include <cmath>
#include <stdexcept>

#include <gtest/gtest.h>

#include "cellsrv/drivers/units.h"
#include "cellsrv/teaching/coarse_path.h"

namespace cellsrv::teaching {
namespace {

TEST(CoarsePath, TheLaserPoseSeesThePointWhereTheSampleHadIt) {
  const Eigen::Vector3d at(450.0, -20.0, 44.0);
  const Eigen::Vector3d normal = Eigen::Vector3d(0.0, -1.0, 1.0).normalized();
  // Not quite perpendicular to the normal.
  const Eigen::Vector3d tangent = Eigen::Vector3d(1.0, 0.2, 0.1).normalized();
  const Eigen::Vector2d sample(1.5, 104.0);
  const double orientation = DegToRad(12.0);
  const Eigen::Isometry3d T = LaserPoseFor(at, tangent, normal, sample, orientation);
  EXPECT_NEAR((T.linear().transpose() * T.linear() - Eigen::Matrix3d::Identity()).norm(), 0.0,
              1e-12);
  EXPECT_NEAR(T.linear().determinant(), 1.0, 1e-12);
  EXPECT_NEAR((T * Eigen::Vector3d(0.0, sample.x(), sample.y()) - at).norm(), 0.0, 1e-9);
  // The laser plane is perpendicular to the path: its x along the tangent; the normal is made
  // perpendicular to it.
  EXPECT_NEAR((T.linear().col(0) - tangent).norm(), 0.0, 1e-12);
  const Eigen::Vector3d n = (normal - normal.dot(tangent) * tangent).normalized();
  const FeaturePoint back = ToBase(T, sample, orientation);
  EXPECT_NEAR((back.position_mm - at).norm(), 0.0, 1e-9);
  EXPECT_NEAR((back.normal - n).norm(), 0.0, 1e-12);
  // A normal carried along a quarter turn about z turns with it.
  const Eigen::Vector3d carried =
      TransportNormal(Eigen::Vector3d(0.0, -1.0, 1.0).normalized(), Eigen::Vector3d::UnitX(),
                      Eigen::Vector3d::UnitY());
  EXPECT_NEAR((carried - Eigen::Vector3d(1.0, 0.0, 1.0).normalized()).norm(), 0.0, 1e-12);
}

std::vector<FeaturePoint> OnCircle(double radius, double spacing, int count) {
  std::vector<FeaturePoint> points;
  const double step = 2.0 * std::asin(0.5 * spacing / radius);
  for (int k = 0; k < count; ++k) {
    FeaturePoint p;
    p.position_mm = Eigen::Vector3d(radius * std::cos(k * step), radius * std::sin(k * step), 40.0);
    p.normal = Eigen::Vector3d::UnitZ();
    points.push_back(p);
  }
  return points;
}

TEST(CoarsePath, ThePredictionFollowsLinesAndBends) {
  // One point: along the initial tangent (made perpendicular to the normal).
  std::vector<FeaturePoint> one(1);
  one[0].position_mm = Eigen::Vector3d(1.0, 2.0, 3.0);
  const Prediction first = PredictNext(one, Eigen::Vector3d(1.0, 0.0, 0.5), 10.0);
  EXPECT_NEAR((first.position_mm - Eigen::Vector3d(11.0, 2.0, 3.0)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((first.tangent - Eigen::Vector3d::UnitX()).norm(), 0.0, 1e-12);

  // A circle of radius 29 mm (the default part's tightest bend) at 10 mm chords: the repeated
  // turn lands on the circle.
  const auto circle = OnCircle(29.0, 10.0, 4);
  const std::vector<FeaturePoint> three(circle.begin(), circle.begin() + 3);
  const Prediction bend = PredictNext(three, Eigen::Vector3d::UnitY(), 10.0);
  EXPECT_NEAR((bend.position_mm - circle[3].position_mm).norm(), 0.0, 1e-9);
  // The tangent at the predicted point is the circle's there.
  const Eigen::Vector3d p = circle[3].position_mm;
  const Eigen::Vector3d circle_tangent = Eigen::Vector3d(-p.y(), p.x(), 0.0).normalized();
  EXPECT_NEAR((bend.tangent - circle_tangent).norm(), 0.0, 1e-9);
  // Two points: along their chord.
  const std::vector<FeaturePoint> two(circle.begin(), circle.begin() + 2);
  const Prediction chord = PredictNext(two, Eigen::Vector3d::UnitY(), 10.0);
  EXPECT_NEAR((chord.position_mm - (2.0 * circle[1].position_mm - circle[0].position_mm)).norm(),
              0.0, 1e-9);
  EXPECT_THROW(PredictNext({}, Eigen::Vector3d::UnitX(), 10.0), std::invalid_argument);
}

TEST(CoarsePath, FeatureFramesAndTangents) {
  const Eigen::Vector3d n = Eigen::Vector3d(0.0, 1.0, 1.0).normalized();
  const Eigen::Isometry3d F = FeatureFrame({1.0, 2.0, 3.0}, Eigen::Vector3d(1.0, 0.0, 0.1), n);
  EXPECT_NEAR((F.linear().col(2) + n).norm(), 0.0, 1e-12);
  EXPECT_NEAR(F.linear().col(0).dot(n), 0.0, 1e-12);
  EXPECT_NEAR(F.linear().determinant(), 1.0, 1e-12);
  const auto t = PolylineTangents({{0, 0, 0}, {1, 0, 0}, {2, 1, 0}});
  ASSERT_EQ(t.size(), 3u);
  EXPECT_NEAR((t[0] - Eigen::Vector3d::UnitX()).norm(), 0.0, 1e-12);
  EXPECT_NEAR((t[1] - Eigen::Vector3d(2, 1, 0).normalized()).norm(), 0.0, 1e-12);
  EXPECT_THROW(PolylineTangents({{0, 0, 0}}), std::invalid_argument);
  EXPECT_THROW(PolylineTangents({{0, 0, 0}, {0, 0, 0}}), std::invalid_argument);
}

}  // namespace
}  // namespace cellsrv::teaching
