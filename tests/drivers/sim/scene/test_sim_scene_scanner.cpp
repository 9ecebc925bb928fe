// The laser scanner model against geometry whose answer is known: a plane, the tooling ball, a
// step that shadows the laser and hides points from the sensor's camera, and determinism.

#include <cmath>
#include <cstring>
#include <vector>

#include <gtest/gtest.h>
#include <Eigen/Eigenvalues>

#include "cellsrv/drivers/sim/scene/laser_scanner_model.h"
#include "cellsrv/drivers/sim/scene/procedural_part.h"
#include "cellsrv/drivers/sim/scene/scene.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

Eigen::Isometry3d Pose(const Eigen::Vector3d& t, const Eigen::Matrix3d& R) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = t;
  return T;
}

Eigen::Matrix3d Rx(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitX()).matrix(); }
Eigen::Matrix3d Ry(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitY()).matrix(); }
Eigen::Matrix3d Rz(double a) { return Eigen::AngleAxisd(a, Eigen::Vector3d::UnitZ()).matrix(); }

// A square of 2 triangles in its frame's XY plane, normal +z.
TriangleMesh Square(float half) {
  TriangleMesh m;
  m.vertices = {{-half, -half, 0}, {half, -half, 0}, {half, half, 0}, {-half, half, 0}};
  m.triangles = {{0, 1, 2}, {0, 2, 3}};
  return m;
}

// An axis-aligned box [lo, hi] in its frame, outward-wound.
TriangleMesh Box(const Eigen::Vector3f& lo, const Eigen::Vector3f& hi) {
  TriangleMesh m;
  for (int i = 0; i < 8; ++i) {
    m.vertices.emplace_back((i & 1) ? hi.x() : lo.x(), (i & 2) ? hi.y() : lo.y(),
                            (i & 4) ? hi.z() : lo.z());
  }
  const int faces[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                           {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& f : faces) {
    m.triangles.emplace_back(f[0], f[1], f[2]);
    m.triangles.emplace_back(f[0], f[2], f[3]);
  }
  return m;
}

std::vector<Eigen::Vector3d> ToWorld(const Profile& p, const Eigen::Isometry3d& T_world_laser) {
  std::vector<Eigen::Vector3d> out;
  for (std::size_t i = 0; i < p.size(); ++i) {
    if (p.valid[i])
      out.push_back(T_world_laser * Eigen::Vector3d(0, p.points_mm[i].x(), p.points_mm[i].y()));
  }
  return out;
}

std::vector<unsigned char> Bytes(const Profile& p) {
  std::vector<unsigned char> b(sizeof(p.sequence));
  std::memcpy(b.data(), &p.sequence, sizeof(p.sequence));
  auto append = [&b](const void* data, std::size_t n) {
    const auto* c = static_cast<const unsigned char*>(data);
    b.insert(b.end(), c, c + n);
  };
  append(p.points_mm.data(), p.points_mm.size() * sizeof(Eigen::Vector2d));
  append(p.valid.data(), p.valid.size());
  append(p.intensity.data(), p.intensity.size() * sizeof(float));
  return b;
}

TEST(LaserScannerModelTest, PlaneResidualMatchesNoiseAndPoseMatchesTruth) {
  Scene scene;
  TableSettings table;
  table.height_mm = -2000.0;  // out of range: only the plane is seen
  scene.SetTable(table);
  // A plane tilted 7 deg about a skew axis, at a general position.
  const Eigen::Isometry3d T_world_plane =
      Pose({312.0, -41.0, 57.0}, Rz(0.4) * Rx(7.0 * kRadPerDeg) * Ry(-3.0 * kRadPerDeg));
  scene.AddPart("plane", Square(300.0f), T_world_plane, {0.7});
  LaserScannerSettings settings;
  settings.spike_fraction = 0.0;  // spikes are tested on their own; here only the noise
  const LaserScannerModel scanner(scene, settings);

  // Sweep 60 mm along the laser's x, looking down at the plane from 105 mm, with the laser
  // itself tilted 4 deg so that the rays meet the plane obliquely.
  std::vector<Eigen::Vector3d> points;
  double expected_variance = 0.0;
  const Eigen::Vector3d n_world = T_world_plane.linear().col(2);
  for (int k = 0; k < 300; ++k) {
    const Eigen::Isometry3d T_world_laser =
        T_world_plane * Pose({-30.0 + 0.2 * k, 5.0, 105.0}, Rx(kPi) * Ry(4.0 * kRadPerDeg));
    const Profile profile = scanner.Measure(T_world_laser, k + 1);
    for (std::size_t i = 0; i < profile.size(); ++i) {
      if (!profile.valid[i]) continue;
      points.push_back(T_world_laser *
                       Eigen::Vector3d(0, profile.points_mm[i].x(), profile.points_mm[i].y()));
      // Noise moves a point along its ray by dz / d_z: its normal component is that times n.d.
      const Eigen::Vector3d d = scanner.column_direction(static_cast<int>(i));
      const double gain = n_world.dot(T_world_laser.linear() * d) / d.z();
      expected_variance += gain * gain * settings.noise_sigma_mm * settings.noise_sigma_mm;
    }
  }
  ASSERT_GT(points.size(), 300u * 1200u);  // no dropouts at this incidence
  expected_variance /= points.size();

  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const auto& p : points) centroid += p;
  centroid /= points.size();
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  for (const auto& p : points) scatter += (p - centroid) * (p - centroid).transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(scatter);
  Eigen::Vector3d normal = eig.eigenvectors().col(0);
  if (normal.dot(n_world) < 0) normal = -normal;
  double residual2 = 0.0;
  for (const auto& p : points) residual2 += std::pow(normal.dot(p - centroid), 2);
  const double residual_std = std::sqrt(residual2 / (points.size() - 3));

  EXPECT_NEAR(residual_std / settings.noise_sigma_mm, 1.0, 0.1);
  EXPECT_NEAR(residual_std / std::sqrt(expected_variance), 1.0, 0.02);
  const double angle_deg = std::acos(std::min(1.0, normal.dot(n_world))) / kRadPerDeg;
  const double offset_mm = n_world.dot(centroid - T_world_plane.translation());
  EXPECT_LT(angle_deg, 0.01);
  EXPECT_LT(std::abs(offset_mm), 0.01);
  RecordProperty("residual_std_mm", std::to_string(residual_std));
  RecordProperty("normal_error_deg", std::to_string(angle_deg));
  RecordProperty("offset_error_mm", std::to_string(offset_mm));
}

TEST(LaserScannerModelTest, BallPointsLieOnTheTrueSphereWithinNoise) {
  Scene scene;
  const Eigen::Vector3d center(500.0, 120.0, 40.0);
  const int ball = scene.AddBall(center, 25.4);
  LaserScannerSettings settings;
  settings.spike_fraction = 0.0;
  const LaserScannerModel scanner(scene, settings);
  std::vector<Eigen::Vector3d> points;
  for (int k = 0; k < 200; ++k) {
    // Laser 100 mm above the ball's top, sweeping along world x, tilted 10 deg.
    const Eigen::Isometry3d T_world_laser = Pose(
        center + Eigen::Vector3d(-15.0 + 0.15 * k, 3.0, 112.7), Rx(kPi) * Rx(10.0 * kRadPerDeg));
    const auto p = ToWorld(scanner.Measure(T_world_laser, k + 1), T_world_laser);
    for (const auto& q : p) {
      if ((q - center).norm() < 20.0) points.push_back(q);  // ball, not the table
    }
  }
  ASSERT_GT(points.size(), 20000u);
  const double r = 0.5 * scene.ball_diameter(ball);
  double sum2 = 0.0, worst = 0.0;
  for (const auto& q : points) {
    const double e = (q - center).norm() - r;
    sum2 += e * e;
    worst = std::max(worst, std::abs(e));
  }
  const double rms = std::sqrt(sum2 / points.size());
  // The radial part of the noise is at most its full size (rays meet the sphere obliquely).
  EXPECT_LT(rms, 1.05 * settings.noise_sigma_mm);
  EXPECT_GT(rms, 0.5 * settings.noise_sigma_mm);
  EXPECT_LT(worst, 6.0 * settings.noise_sigma_mm);

  // And a least-squares sphere through them finds the true centre: |p|^2 = 2 c.p + (r^2 - |c|^2).
  Eigen::MatrixXd A(points.size(), 4);
  Eigen::VectorXd b(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d q = points[i] - center;  // conditioned near the centre
    A.row(i) << 2 * q.x(), 2 * q.y(), 2 * q.z(), 1.0;
    b(i) = q.squaredNorm();
  }
  const Eigen::Vector4d x = A.colPivHouseholderQr().solve(b);
  EXPECT_LT(x.head<3>().norm(), 0.01);
  EXPECT_NEAR(std::sqrt(x(3) + x.head<3>().squaredNorm()), r, 0.01);
}

// Independent prediction for the step scene: slab test against the box in its own frame.
struct BoxPrediction {
  Eigen::Isometry3d T_box_world;
  Eigen::Vector3d lo, hi;
  // Entry/exit of a ray with the box, t in [t0, t1].
  bool Hit(const Eigen::Vector3d& o_w, const Eigen::Vector3d& d_w, double t0, double t1,
           double* t_entry, Eigen::Vector3d* normal_box) const {
    const Eigen::Vector3d o = T_box_world * o_w, d = T_box_world.linear() * d_w;
    int axis = -1;
    double sign = 0;
    for (int a = 0; a < 3; ++a) {
      if (d[a] == 0) {
        if (o[a] < lo[a] || o[a] > hi[a]) return false;
        continue;
      }
      double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
      double s = -1;
      if (ta > tb) {
        std::swap(ta, tb);
        s = 1;
      }
      if (ta > t0) {
        t0 = ta;
        axis = a;
        sign = s;
      }
      t1 = std::min(t1, tb);
      if (t0 > t1) return false;
    }
    if (t_entry) *t_entry = t0;
    if (normal_box) {
      *normal_box = Eigen::Vector3d::Zero();
      if (axis >= 0) (*normal_box)[axis] = sign;
    }
    return true;
  }
};

TEST(LaserScannerModelTest, StepShadowsExactlyThePointsTheTriangulationGeometryPredicts) {
  // Laser 120 mm above the table looking down (laser x = world x, the camera 40 mm along +x);
  // a 25 mm step whose edge crosses the laser line obliquely, on the camera's side.
  Scene scene;
  TableSettings table;
  table.center_xy_mm = {0, 0};
  scene.SetTable(table);
  const double psi = 60.0 * kRadPerDeg;
  const Eigen::Vector3d edge_point(-8.0, -12.0, 0.0);
  Eigen::Matrix3d R_world_box;
  R_world_box.col(0) = Eigen::Vector3d(std::sin(psi), -std::cos(psi), 0);  // into the box
  R_world_box.col(1) = Eigen::Vector3d(std::cos(psi), std::sin(psi), 0);   // along the edge
  R_world_box.col(2) = Eigen::Vector3d::UnitZ();
  const Eigen::Isometry3d T_world_box = Pose(edge_point, R_world_box);
  const Eigen::Vector3f lo(0, -200, 0), hi(200, 200, 25);
  scene.AddPart("step", Box(lo, hi), T_world_box);
  LaserScannerSettings settings;
  settings.noise_sigma_mm = 0.0;
  settings.spike_fraction = 0.0;
  settings.grazing_band_rad = 0.0;
  settings.grazing_limit_rad = 0.5 * kPi;
  settings.min_signal = 0.0;
  const LaserScannerModel scanner(scene, settings);
  const Eigen::Isometry3d T_world_laser = Pose({0, 0, 120}, Rx(kPi));
  const Profile profile = scanner.Measure(T_world_laser, 1);

  const BoxPrediction box{T_world_box.inverse(), lo.cast<double>(), hi.cast<double>()};
  const Eigen::Vector3d emitter = T_world_laser.translation();
  const Eigen::Vector3d camera = T_world_laser * settings.camera_position_mm;
  enum Outcome { kValid, kCameraOccluded, kBackFacing, kOutOfRange };
  auto predict = [&](const Eigen::Vector3d& d) {
    double t_box = 0;
    Eigen::Vector3d n_box;
    double t = (0.0 - emitter.z()) / d.z();  // table
    Eigen::Vector3d normal = Eigen::Vector3d::UnitZ();
    if (box.Hit(emitter, d, 0.0, t, &t_box, &n_box)) {
      t = t_box;
      normal = R_world_box * n_box;
    }
    const Eigen::Vector3d p = emitter + t * d;
    const double z = (T_world_laser.inverse() * p).z();
    if (z < settings.z_min_mm || z > settings.z_max_mm) return kOutOfRange;
    const Eigen::Vector3d to_camera = camera - p;
    if (normal.dot(to_camera) * normal.dot(-d) <= 0) return kBackFacing;
    if (box.Hit(p, to_camera.normalized(), 1e-3, to_camera.norm(), nullptr, nullptr)) {
      return kCameraOccluded;
    }
    // The laser reached the floor only where the box did not stop it first.
    return kValid;
  };
  // Which columns end on the step (the rest end on the floor): a point-source fan lights every
  // column, so the laser's shadow shows as a jump in the profile, not as missing columns.
  auto on_step = [&](const Eigen::Vector3d& d) {
    const double t_floor = (0.0 - emitter.z()) / d.z();
    return box.Hit(emitter, d, 0.0, t_floor, nullptr, nullptr);
  };
  int counts[4] = {0, 0, 0, 0}, step_columns = 0, floor_valid = 0, ambiguous = 0;
  for (int i = 0; i < static_cast<int>(profile.size()); ++i) {
    const Eigen::Vector3d d = T_world_laser.linear() * scanner.column_direction(i);
    // Columns within ~1e-3 mm of a decision boundary are left out: there the float ray test
    // and this double prediction may legitimately disagree.
    const Eigen::Vector3d dp = T_world_laser.linear() * Eigen::Vector3d(0, 1e-5, 0);
    const Outcome o = predict(d);
    if (predict((d + dp).normalized()) != o || predict((d - dp).normalized()) != o) {
      ++ambiguous;
      continue;
    }
    ++counts[o];
    if (on_step(d)) {
      ++step_columns;
    } else if (o == kValid) {
      ++floor_valid;
    }
    EXPECT_EQ(profile.valid[i] != 0, o == kValid) << "column " << i << " predicted " << o;
  }
  EXPECT_LE(ambiguous, 4);
  // The scene must exercise every effect, or the test proves nothing.
  EXPECT_GT(counts[kValid], 600);
  EXPECT_GT(counts[kCameraOccluded], 20);
  EXPECT_GT(step_columns, 200);  // the step is in view
  EXPECT_GT(floor_valid, 30);    // and the floor beyond the hidden band
  RecordProperty("valid", counts[kValid]);
  RecordProperty("camera_occluded", counts[kCameraOccluded]);
  RecordProperty("step_columns", step_columns);
  RecordProperty("floor_valid", floor_valid);
  RecordProperty("ambiguous", ambiguous);
}

TEST(LaserScannerModelTest, SpikesAndDropoutsFollowTheirSettings) {
  Scene scene;
  scene.SetTable(TableSettings{.height_mm = 0.0, .center_xy_mm = {0, 0}, .material = {0.5}});
  LaserScannerSettings settings;
  settings.spike_fraction = 0.01;
  const LaserScannerModel scanner(scene, settings);
  int valid = 0, spikes = 0;
  for (int k = 0; k < 100; ++k) {
    const Profile p = scanner.Measure(Pose({0.5 * k, 0, 100}, Rx(kPi)), k + 1);
    for (std::size_t i = 0; i < p.size(); ++i) {
      if (!p.valid[i]) continue;
      ++valid;
      spikes += std::abs(p.points_mm[i].y() - 100.0) > 0.5;
    }
  }
  EXPECT_EQ(valid, 128000);
  EXPECT_NEAR(spikes / static_cast<double>(valid), 0.01, 0.002);

  // A dark surface (reflectance 0.05 at normal incidence: signal between min_signal and twice
  // it) loses part of its points; a very dark one loses all.
  Scene dark;
  dark.SetTable(TableSettings{.height_mm = 0.0, .center_xy_mm = {0, 0}, .material = {0.06}});
  const LaserScannerModel dark_scanner(dark, settings);
  const Profile grey = dark_scanner.Measure(Pose({0, 0, 100}, Rx(kPi)), 1);
  EXPECT_GT(grey.num_valid(), 100u);
  EXPECT_LT(grey.num_valid(), 1200u);
  Scene black;
  black.SetTable(TableSettings{.height_mm = 0.0, .center_xy_mm = {0, 0}, .material = {0.03}});
  EXPECT_EQ(LaserScannerModel(black, settings).Measure(Pose({0, 0, 100}, Rx(kPi)), 1).num_valid(),
            0u);

  // Grazing incidence: a laser tilted 84 deg from the table normal sees nothing (limit 80).
  const Profile grazing = scanner.Measure(Pose({0, 0, 12}, Rx(kPi) * Ry(84.0 * kRadPerDeg)), 1);
  EXPECT_EQ(grazing.num_valid(), 0u);
}

TEST(LaserScannerModelTest, SameSeedGivesByteIdenticalProfilesAndAnotherSeedDoesNot) {
  auto sweep = [](std::uint64_t seed) {
    Scene scene;
    const FilletedBlock part = MakeFilletedBlock();
    scene.AddPart("block", part.mesh, Pose({400, 0, 0}, Rz(0.3)));
    scene.AddBall({520, 80, 30});
    LaserScannerSettings settings;
    settings.seed = seed;
    settings.spike_fraction = 0.01;
    const LaserScannerModel scanner(scene, settings);
    std::vector<std::vector<unsigned char>> bytes;
    for (int k = 0; k < 100; ++k) {
      bytes.push_back(Bytes(scanner.Measure(Pose({300.0 + 2.0 * k, 0, 150}, Rx(kPi)), k + 1)));
    }
    return bytes;
  };
  const auto a = sweep(7), b = sweep(7), c = sweep(8);
  EXPECT_TRUE(a == b);
  EXPECT_FALSE(a == c);
}

TEST(LaserScannerModelTest, RejectsInvalidSettingsNamingTheField) {
  Scene scene;
  LaserScannerSettings settings;
  settings.points_per_profile = 5000;
  try {
    LaserScannerModel scanner(scene, settings);
    FAIL() << "accepted 5000 points";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("points_per_profile"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("5000"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace cellsrv::sim
