// Key areas and part frames: the stored JSON form and its refusals, the default choice along a
// taught path, path transfer; and, on the mock cell's scene and laser scanner model (no robot),
// the default key areas of the default part registered from what the overhead camera gives (X, Y
// and the rotation about Z within about 1 mm and 1 degree, the tilt unknown) over seeded random
// placements with tilts up to 5 degrees: the first round from the coarse pose, the second from
// rescans at the first round's pose, as the Cell's localisation does.
//
// Figures are printed with "[figure]".

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>

#include <gtest/gtest.h>

#include "cellsrv/drivers/sim/scene/laser_scanner_model.h"
#include "cellsrv/drivers/sim/scene/placement.h"
#include "cellsrv/drivers/sim/scene/procedural_part.h"
#include "cellsrv/drivers/sim/scene/scene.h"
#include "cellsrv/drivers/units.h"
#include "cellsrv/localisation/fit_quality.h"
#include "cellsrv/localisation/icp.h"
#include "cellsrv/localisation/key_areas.h"
#include "cellsrv/localisation/scan_cloud.h"

namespace cellsrv::localisation {
namespace {

// Points this near the table (z = 0) are not the part's [mm].
constexpr double kTableClearanceMm = 2.0;

double AngleDeg(const Eigen::Matrix3d& R) { return RadToDeg(Eigen::AngleAxisd(R).angle()); }

// The default part's feature curve as a taught path: x along the curve, z into the surface (the
// fillet's bisector, from the virtual corner to the fillet), in the part frame.
std::vector<Eigen::Isometry3d> TaughtPath(const sim::FilletedBlock& block, std::size_t step) {
  std::vector<Eigen::Isometry3d> path;
  const auto& f = block.feature_curve_part;
  for (std::size_t i = 0; i < f.size(); i += step) {
    const std::size_t a = i == 0 ? 0 : i - 1;
    const std::size_t b = std::min(i + 1, f.size() - 1);
    const Eigen::Vector3d x = (f[b] - f[a]).normalized();
    const Eigen::Vector3d z = (f[i] - block.corner_curve_part[i]).normalized();
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    T.linear().col(0) = x;
    T.linear().col(2) = (z - z.dot(x) * x).normalized();
    T.linear().col(1) = T.linear().col(2).cross(x);
    T.translation() = f[i];
    path.push_back(T);
  }
  return path;
}

TEST(KeyAreas, TheJsonFormRoundTripsAndRefusesWhatIsWrong) {
  KeyArea a;
  a.name = "start";
  a.T_part_laser.linear() =
      Eigen::AngleAxisd(0.3, Eigen::Vector3d(1.0, 2.0, 3.0).normalized()).toRotationMatrix();
  a.T_part_laser.translation() = Eigen::Vector3d(1.5, -2.25, 100.125);
  a.length_mm = 12.0;
  KeyArea b = a;
  b.name = "end-2";
  b.spacing_mm = 0.1;
  const std::vector<KeyArea> back = KeyAreasFromJson(KeyAreasToJson({a, b}));
  ASSERT_EQ(back.size(), 2u);
  EXPECT_EQ(back[1].name, "end-2");
  EXPECT_EQ(back[1].spacing_mm, 0.1);
  EXPECT_LT((back[0].T_part_laser.matrix() - a.T_part_laser.matrix()).norm(), 1e-12);

  const auto refused = [](const std::string& json, const std::string& says) {
    try {
      KeyAreasFromJson(json);
      ADD_FAILURE() << "accepted " << json;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
    }
  };
  refused("[1, 2]", "not a JSON object");
  refused(R"({"version": 2, "key_areas": []})", "version");
  refused(KeyAreasToJson({a, a}), "repeated");
  KeyArea bad = a;
  bad.name = "Start";
  refused(KeyAreasToJson({bad}), "name");
  bad = a;
  bad.length_mm = 0.0;
  refused(KeyAreasToJson({bad}), "length_mm");
  std::string json = KeyAreasToJson({a});
  const std::size_t from = json.find("orientation_wxyz\":[") + 19;
  json.replace(from, json.find(']', from) - from, "2,0,0,0");
  refused(json, "unit quaternion");
}

TEST(KeyAreas, TheDefaultPartFrameAndPathTransfer) {
  std::vector<Eigen::Isometry3d> path(3, Eigen::Isometry3d::Identity());
  path[0].translation() = Eigen::Vector3d(400.0, 10.0, 40.0);
  path[1].translation() = Eigen::Vector3d(450.0, 30.0, 45.0);
  path[2].translation() = Eigen::Vector3d(500.0, 110.0, 60.0);
  const Eigen::Isometry3d T_base_part = DefaultPartFrame(path);
  EXPECT_LT((T_base_part.translation() - path[0].translation()).norm(), 1e-12);
  EXPECT_LT((T_base_part.linear().col(2) - Eigen::Vector3d::UnitZ()).norm(), 1e-12);
  EXPECT_LT((T_base_part.linear().col(0) - Eigen::Vector3d(100.0, 100.0, 0.0).normalized()).norm(),
            1e-12);

  // A part moved by a known motion carries the path with it.
  Eigen::Isometry3d motion = Eigen::Isometry3d::Identity();
  motion.linear() = Eigen::AngleAxisd(2.0, Eigen::Vector3d(0.1, 0.2, 1.0).normalized()).matrix();
  motion.translation() = Eigen::Vector3d(-30.0, 12.0, 1.0);
  const std::vector<Eigen::Isometry3d> moved =
      TransferPath(path, T_base_part, motion * T_base_part);
  ASSERT_EQ(moved.size(), path.size());
  for (std::size_t i = 0; i < path.size(); ++i) {
    EXPECT_LT((moved[i].matrix() - (motion * path[i]).matrix()).norm(), 1e-9);
  }
  EXPECT_THROW(DefaultPartFrame({}), std::invalid_argument);
  EXPECT_THROW(DefaultKeyAreas({path[0]}), std::invalid_argument);
}

// The scene with the default part, its laser scanner model, and the sweeps of key areas.
class KeyAreaScene : public ::testing::Test {
 protected:
  KeyAreaScene() : block_(sim::MakeFilletedBlock()) {
    part_ = scene_.AddPart("block", block_.mesh, Eigen::Isometry3d::Identity());
    scanner_ = std::make_unique<sim::LaserScannerModel>(scene_, sim::LaserScannerSettings{});
  }

  // One sweep of `area` for a part believed at `T_base_part` (the scene's world is the base).
  ScanCloud Sweep(const KeyArea& area, const Eigen::Isometry3d& T_base_part) {
    const SweepEnds ends = SweepFor(area, T_base_part);
    const int rows = static_cast<int>(std::lround(area.length_mm / area.spacing_mm)) + 1;
    ScanCloud s;
    s.key_area = area.name;
    Profile profile;
    for (int k = 0; k < rows; ++k) {
      const double t = static_cast<double>(k) / (rows - 1);
      Eigen::Isometry3d T = ends.start;
      T.translation() = (1.0 - t) * ends.start.translation() + t * ends.end.translation();
      scanner_->Measure(T, sequence_++, profile);
      AppendProfileRow(area, T, profile, kTableClearanceMm, s);
    }
    return s;
  }

  static OrientedCloud Concatenated(const std::vector<ScanCloud>& scans) {
    OrientedCloud all;
    for (const ScanCloud& s : scans) {
      OrientedCloud one = OrganisedNormals(s);
      all.points.insert(all.points.end(), one.points.begin(), one.points.end());
      all.normals.insert(all.normals.end(), one.normals.begin(), one.normals.end());
      all.boundary.insert(all.boundary.end(), one.boundary.begin(), one.boundary.end());
    }
    return all;
  }

  sim::FilletedBlock block_;
  sim::Scene scene_;
  int part_ = -1;
  std::unique_ptr<sim::LaserScannerModel> scanner_;
  std::uint64_t sequence_ = 1;
};

TEST_F(KeyAreaScene, DefaultKeyAreasConvergeFromTheOverheadCamerasPoseOnTiltedParts) {
  // The reference: the part at its taught pose, the default key areas along its taught path.
  const Eigen::Isometry3d T_base_ref(Eigen::Translation3d(450.0, 0.0, 0.0));
  scene_.SetPartPose(part_, T_base_ref);
  std::vector<Eigen::Isometry3d> path_base;
  // As automatic teaching leaves it: from 6 mm along the edge to 2.5 mm before its end.
  std::vector<Eigen::Isometry3d> taught = TaughtPath(block_, 5);
  taught.erase(taught.begin(), taught.begin() + 12);
  taught.erase(taught.end() - 5, taught.end());
  for (const Eigen::Isometry3d& T : taught) path_base.push_back(T_base_ref * T);
  const Eigen::Isometry3d T_base_part = DefaultPartFrame(path_base);
  std::vector<Eigen::Isometry3d> path_part;
  for (const Eigen::Isometry3d& T : path_base) path_part.push_back(T_base_part.inverse() * T);
  const std::vector<KeyArea> areas = DefaultKeyAreas(path_part);
  ASSERT_EQ(areas.size(), 3u);
  std::vector<ScanCloud> reference_scans;
  for (const KeyArea& a : areas) {
    ScanCloud s = Sweep(a, T_base_part);
    for (Eigen::Vector3d& p : s.points) {
      if (!std::isnan(p.x())) p = T_base_part.inverse() * p;
    }
    for (Eigen::Vector3d& o : s.origins) o = T_base_part.inverse() * o;
    EXPECT_GT(s.ValidCount(), 15000u) << a.name;
    reference_scans.push_back(std::move(s));
  }
  const IndexedReference reference(Concatenated(reference_scans));

  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  double worst_mm = 0.0;
  double worst_deg = 0.0;
  double worst_first_mm = 0.0;
  const int placements = 24;
  for (int n = 0; n < placements; ++n) {
    const Eigen::Isometry3d T_base_new = sim::RandomPartPose({}, 100 + n);
    scene_.SetPartPose(part_, T_base_new);
    const Eigen::Isometry3d truth = T_base_new * T_base_ref.inverse() * T_base_part;
    // The overhead camera's pose: X, Y and yaw of the truth, each off by up to 1 mm and 1
    // degree; no tilt.
    // The worst of that: a full degree about the part frame's origin (at one end of the part,
    // so that the far end is 5 mm off) and a full millimetre.
    const Eigen::Vector3d x_axis = truth.linear().col(0);
    const double sign = unit(rng) < 0.0 ? -1.0 : 1.0;
    const double direction = kPi * unit(rng);
    Eigen::Isometry3d coarse = Eigen::Isometry3d::Identity();
    coarse.linear() = Eigen::AngleAxisd(std::atan2(x_axis.y(), x_axis.x()) + sign * DegToRad(1.0),
                                        Eigen::Vector3d::UnitZ())
                          .toRotationMatrix();
    coarse.translation() =
        truth.translation() + Eigen::Vector3d(std::cos(direction), std::sin(direction), 0.0);
    coarse.translation().z() = T_base_part.translation().z();

    Eigen::Isometry3d found = coarse;
    IcpResult result;
    for (int round = 0; round < 2; ++round) {
      std::vector<ScanCloud> moving;
      for (const KeyArea& a : areas) moving.push_back(Sweep(a, found));
      result = RegisterPointToPlane(Concatenated(moving), reference, found.inverse(),
                                    LocalisationRoundSettings(round == 0));
      ASSERT_TRUE(result.converged)
          << "placement " << n << " round " << round << ": " << result.failure_message;
      EXPECT_FALSE(result.degenerate);
      found = result.T_reference_moving.inverse();
      const Eigen::Isometry3d error = truth.inverse() * found;
      if (round == 0) worst_first_mm = std::max(worst_first_mm, error.translation().norm());
      if (round == 1) {
        const std::vector<AreaFit> fits = EvaluateFit(moving, reference, result.T_reference_moving);
        for (const AreaFit& f : fits) EXPECT_GT(f.inlier_fraction, 0.9) << f.key_area;
      }
    }
    const Eigen::Isometry3d error = truth.inverse() * found;
    worst_mm = std::max(worst_mm, error.translation().norm());
    worst_deg = std::max(worst_deg, AngleDeg(error.linear()));
  }
  std::printf(
      "[figure] %d placements, tilt up to 5 deg unknown to the start: first round within %.4f "
      "mm, second within %.4f mm and %.5f deg of the truth\n",
      placements, worst_first_mm, worst_mm, worst_deg);
  EXPECT_LT(worst_mm, 0.02);
  EXPECT_LT(worst_deg, 0.01);
}

}  // namespace
}  // namespace cellsrv::localisation
