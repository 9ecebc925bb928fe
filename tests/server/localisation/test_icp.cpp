// Point-to-plane ICP on synthetic key areas with a known pose: three faces of a block corner and
// a spherical cap, the moving scan sampled apart from the reference, with 0.03 mm of noise,
// started 1.5 mm and 1 degree off.

#include <cmath>
#include <cstdio>
#include <random>

#include <gtest/gtest.h>

#include "cellsrv/localisation/icp.h"

namespace cellsrv::localisation {
namespace {

OrientedCloud KeyAreas(double step, double offset, double noise, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  OrientedCloud c;
  const auto add = [&](const Eigen::Vector3d& p, const Eigen::Vector3d& n) {
    c.points.push_back(p + noise * n01(rng) * n);
    c.normals.push_back(n);
  };
  for (double u = offset; u < 20.0; u += step) {
    for (double v = offset; v < 20.0; v += step) {
      add({u, v, 0.0}, Eigen::Vector3d::UnitZ());    // top face
      add({0.0, u, -v}, -Eigen::Vector3d::UnitX());  // side face
      add({u, 0.0, -v}, -Eigen::Vector3d::UnitY());  // front face
      const Eigen::Vector3d d = Eigen::Vector3d(u - 10.0, v - 10.0, 12.0).normalized();
      add(Eigen::Vector3d(40.0, 10.0, -12.0) + 15.0 * d, d);  // spherical cap
    }
  }
  return c;
}

double AngleDeg(const Eigen::Matrix3d& R) { return Eigen::AngleAxisd(R).angle() * 180.0 / M_PI; }

TEST(Icp, RecoversThePoseOfNoisyKeyAreasFromACoarseStart) {
  const OrientedCloud reference = KeyAreas(0.1, 0.0, 0.0, 1);
  const OrientedCloud scan = KeyAreas(0.1, 0.05, 0.03, 2);
  Eigen::Isometry3d T_true = Eigen::Isometry3d::Identity();
  T_true.linear() =
      Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  T_true.translation() = Eigen::Vector3d(120.0, -40.0, 35.0);
  // The moving scan is the reference seen in the base frame: base = T_true^-1 * reference.
  OrientedCloud moving;
  for (std::size_t i = 0; i < scan.points.size(); ++i) {
    moving.points.push_back(T_true.inverse() * scan.points[i]);
    moving.normals.push_back(T_true.linear().transpose() * scan.normals[i]);
  }
  Eigen::Isometry3d off = Eigen::Isometry3d::Identity();
  off.linear() =
      Eigen::AngleAxisd(M_PI / 180.0, Eigen::Vector3d(0, 1, 1).normalized()).toRotationMatrix();
  off.translation() = Eigen::Vector3d(1.0, -1.0, 0.5).normalized() * 1.5;
  const IndexedReference indexed(reference);
  const IcpResult r = RegisterPointToPlane(moving, indexed, off * T_true);
  const Eigen::Isometry3d error = r.T_reference_moving * T_true.inverse();
  std::printf(
      "[figure] icp: %zu + %zu points, %d iterations, converged %d, %.5f mm and %.5f deg "
      "from the truth, rms %.4f mm, inliers %.3f, degenerate %d\n",
      reference.points.size(), moving.points.size(), r.iterations, r.converged,
      error.translation().norm(), AngleDeg(error.linear()), r.rms_mm, r.inlier_fraction,
      r.degenerate);
  std::printf("conditioning %g %g %g %g %g %g\n", r.conditioning(0), r.conditioning(1),
              r.conditioning(2), r.conditioning(3), r.conditioning(4), r.conditioning(5));
  EXPECT_TRUE(r.converged) << r.failure_message;
  EXPECT_LT(error.translation().norm(), 0.005);
  EXPECT_LT(AngleDeg(error.linear()), 0.005);
  EXPECT_FALSE(r.degenerate);
}

TEST(Icp, APlaneAloneIsFlaggedAndItsFreeDirectionsStayWhereTheStartPutThem) {
  OrientedCloud plane;
  for (double u = 0.0; u < 20.0; u += 0.2) {
    for (double v = 0.0; v < 20.0; v += 0.2) {
      plane.points.emplace_back(u, v, 0.0);
      plane.normals.push_back(Eigen::Vector3d::UnitZ());
    }
  }
  const OrientedCloud moving = plane;
  const IndexedReference indexed(plane, 0.5, 0.2, 0.5);
  Eigen::Isometry3d start = Eigen::Isometry3d::Identity();
  start.translation() = Eigen::Vector3d(0.3, 0.2, 0.4);
  const IcpResult r = RegisterPointToPlane(moving, indexed, start);
  EXPECT_TRUE(r.converged) << r.failure_message;
  EXPECT_TRUE(r.degenerate);
  // The three the plane holds (z, the tilts) are found; the three it does not are not moved.
  EXPECT_NEAR(r.T_reference_moving.translation().z(), 0.0, 1e-6);
  EXPECT_NEAR(r.T_reference_moving.translation().x(), 0.3, 1e-6);
  EXPECT_NEAR(r.T_reference_moving.translation().y(), 0.2, 1e-6);
  EXPECT_LT(AngleDeg(r.T_reference_moving.linear()), 1e-6);
}

TEST(Icp, BadInputIsReportedNotThrown) {
  OrientedCloud reference;
  reference.points.emplace_back(0.0, 0.0, 0.0);
  reference.normals.push_back(Eigen::Vector3d::UnitZ());
  const IndexedReference indexed(reference);
  OrientedCloud moving;
  IcpResult r = RegisterPointToPlane(moving, indexed, Eigen::Isometry3d::Identity());
  EXPECT_FALSE(r.converged);
  EXPECT_NE(r.failure_message.find("non-empty"), std::string::npos) << r.failure_message;
  moving.points.emplace_back(0.0, 0.0, 0.0);  // a point without its normal
  r = RegisterPointToPlane(moving, indexed, Eigen::Isometry3d::Identity());
  EXPECT_FALSE(r.converged);
  // Far apart: no pairs within the reach.
  moving.normals.push_back(Eigen::Vector3d::UnitZ());
  moving.points[0] = Eigen::Vector3d(100.0, 0.0, 0.0);
  r = RegisterPointToPlane(moving, indexed, Eigen::Isometry3d::Identity());
  EXPECT_FALSE(r.converged);
  EXPECT_NE(r.failure_message.find("too few pairs"), std::string::npos) << r.failure_message;
}

TEST(Icp, TheSearchStructuresFindTheNearestPoint) {
  const OrientedCloud cloud = KeyAreas(0.2, 0.0, 0.0, 3);
  const IndexedReference indexed(cloud, 0.6, 0.1, 0.3);
  std::mt19937 rng(4);
  std::uniform_int_distribution<std::size_t> pick(0, cloud.points.size() - 1);
  std::normal_distribution<double> n01(0.0, 1.0);
  int within_band = 0;
  for (int k = 0; k < 2000; ++k) {
    const Eigen::Vector3d q =
        cloud.points[pick(rng)] + 0.1 * Eigen::Vector3d(n01(rng), n01(rng), n01(rng));
    double exact2 = 1e300;
    for (const Eigen::Vector3d& p : cloud.points) exact2 = std::min(exact2, (p - q).squaredNorm());
    double d2 = 0.0;
    const int j = indexed.index().Nearest(q, 1.0, &d2);
    ASSERT_GE(j, 0);
    EXPECT_DOUBLE_EQ(d2, exact2);
    EXPECT_DOUBLE_EQ((cloud.points[static_cast<std::size_t>(j)] - q).squaredNorm(), exact2);
    const int g = indexed.grid().Nearest(q);
    if (std::sqrt(exact2) < 0.3 - 0.1 * std::sqrt(3.0)) {
      ASSERT_GE(g, 0);
      ++within_band;
      // Nearest to the cell's centre: within a cell diagonal of the exact nearest distance.
      EXPECT_LE((cloud.points[static_cast<std::size_t>(g)] - q).norm(),
                std::sqrt(exact2) + 0.1 * std::sqrt(3.0));
    }
  }
  EXPECT_GT(within_band, 1000);
  double d2 = 0.0;
  EXPECT_EQ(indexed.index().Nearest(Eigen::Vector3d(500.0, 0.0, 0.0), 1.0, &d2), -1);
  EXPECT_EQ(indexed.grid().Nearest(Eigen::Vector3d(500.0, 0.0, 0.0)), -1);
}

TEST(Icp, NormalSpaceSamplingIsSeededAndGivesEveryDirectionItsShare) {
  const OrientedCloud cloud = KeyAreas(0.2, 0.0, 0.0, 5);
  const auto a = NormalSpaceSample(cloud.normals, 600, 6, 7);
  EXPECT_EQ(a, NormalSpaceSample(cloud.normals, 600, 6, 7));
  EXPECT_NE(a, NormalSpaceSample(cloud.normals, 600, 6, 8));
  ASSERT_EQ(a.size(), 600u);
  // The three faces hold three quarters of the points but one bin each; the cap spreads over
  // several. Each face still gets at least its bin's share.
  int faces[3] = {0, 0, 0};
  for (std::uint32_t i : a) {
    const Eigen::Vector3d& n = cloud.normals[i];
    if (n.z() > 0.999) ++faces[0];
    if (n.x() < -0.999) ++faces[1];
    if (n.y() < -0.999) ++faces[2];
  }
  for (int f : faces) EXPECT_GT(f, 20);
  EXPECT_LT(faces[0] + faces[1] + faces[2], 450);  // fewer than uniform sampling would give
}

}  // namespace
}  // namespace cellsrv::localisation
