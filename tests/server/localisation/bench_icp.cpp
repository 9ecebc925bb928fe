// Registering laser scans of three key areas of the mock cell's default part (the filleted block)
// to the reference scans of the same areas: ours against PCL 1.13 IterativeClosestPointWithNormals
// and Open3D 0.16 RegistrationICP point-to-plane, one pair of clouds, one run.
//
// The scans come from the mock cell's laser scanner model (0.03 mm range noise, spikes, dropouts,
// shadows): each key area is a sweep of 60 profiles 0.2 mm apart, the laser looking at the fillet
// along the bisector of the top and the wall, 105 mm away. The reference is scanned with the part
// at its taught pose and kept in the part frame; the part is then moved (20 degrees about Z, 3
// degrees of tilt, 12 mm) and the same sweeps are made relative to a coarse pose of the moved
// part that is 1.5 mm and 1 degree off (about the key areas' centroid), as localisation does. Each
// registration starts from that coarse pose. The truth is the moved part's pose.
//
// Timed: what each needs for the moving scan, and the registration. Ours: the organised normals of
// the moving scans and RegisterPointToPlane (the reference's search structures are built once,
// with the reference part, and not timed). The peers' point-to-plane uses the reference's
// normals only (given, the same as ours); PCL keeps its target tree between runs, Open3D builds
// its own in every call. CPU time of the process, so a peer's threads all count. Counters:
// `translation_error_um` and `rotation_error_mdeg` against the truth, `points` of each cloud, and
// on the peers `pcl_over_ours` / `open3d_over_ours`, the ratio of their time to ours.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <limits>
#include <memory>
#include <vector>

#include <open3d/geometry/PointCloud.h>
#include <open3d/pipelines/registration/Registration.h>
#include <open3d/pipelines/registration/TransformationEstimation.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/registration/icp.h>
#include <Eigen/Geometry>

#include "cellsrv/drivers/sim/scene/laser_scanner_model.h"
#include "cellsrv/drivers/sim/scene/procedural_part.h"
#include "cellsrv/drivers/sim/scene/scene.h"
#include "cellsrv/drivers/units.h"
#include "cellsrv/localisation/icp.h"
#include "cellsrv/localisation/scan_cloud.h"

namespace cellsrv::localisation {
namespace {

constexpr int kProfilesPerArea = 60;
constexpr double kProfileSpacingMm = 0.2;
constexpr double kStandoffMm = 105.0;
constexpr double kMaxCorrespondenceMm = 5.0;  // the start error at the areas is up to ~3.5 mm
constexpr double kTableCropMm = 1.0;          // points this near the table are not the part's

Eigen::Isometry3d Pose(const Eigen::Vector3d& t, const Eigen::Matrix3d& R) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = R;
  T.translation() = t;
  return T;
}

struct Pair {
  std::vector<ScanCloud> reference_scans;  // part frame
  std::vector<ScanCloud> moving_scans;     // world (the base frame, here)
  OrientedCloud reference;                 // part frame, with normals
  std::unique_ptr<IndexedReference> indexed;
  Eigen::Isometry3d T_part_world_true = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d T_part_world_start = Eigen::Isometry3d::Identity();
  std::size_t moving_points = 0;
};

// One sweep of a key area with the laser poses T_world_laser[k]; points in world, NaN where
// invalid or on the table.
ScanCloud Sweep(const sim::LaserScannerModel& scanner, const std::vector<Eigen::Isometry3d>& poses,
                const char* name, std::uint64_t* sequence) {
  ScanCloud s;
  s.key_area = name;
  s.width = scanner.settings().points_per_profile;
  s.height = static_cast<int>(poses.size());
  Profile profile;
  for (const Eigen::Isometry3d& T_world_laser : poses) {
    scanner.Measure(T_world_laser, (*sequence)++, profile);
    s.origins.push_back(T_world_laser.translation());
    for (std::size_t i = 0; i < profile.size(); ++i) {
      const Eigen::Vector3d p =
          T_world_laser * Eigen::Vector3d(0.0, profile.points_mm[i].x(), profile.points_mm[i].y());
      s.points.push_back(profile.valid[i] && p.z() > kTableCropMm
                             ? p
                             : Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN()));
    }
  }
  return s;
}

ScanCloud Transformed(const ScanCloud& scan, const Eigen::Isometry3d& T) {
  ScanCloud out = scan;
  for (Eigen::Vector3d& p : out.points) {
    if (!std::isnan(p.x())) p = T * p;
  }
  for (Eigen::Vector3d& o : out.origins) o = T * o;
  return out;
}

OrientedCloud Concatenated(const std::vector<ScanCloud>& scans) {
  OrientedCloud all;
  for (const ScanCloud& s : scans) {
    OrientedCloud one = OrganisedNormals(s);
    all.points.insert(all.points.end(), one.points.begin(), one.points.end());
    all.normals.insert(all.normals.end(), one.normals.begin(), one.normals.end());
    all.boundary.insert(all.boundary.end(), one.boundary.begin(), one.boundary.end());
  }
  return all;
}

const Pair& ThePair() {
  static const Pair pair = [] {
    Pair p;
    const sim::FilletedBlock block = sim::MakeFilletedBlock();
    sim::Scene scene;
    const Eigen::Isometry3d T_world_part_ref = Pose({450.0, 0.0, 0.0}, Eigen::Matrix3d::Identity());
    const int part = scene.AddPart("block", block.mesh, T_world_part_ref);
    const sim::LaserScannerModel scanner(scene, sim::LaserScannerSettings{});

    // The key areas' laser poses in the part frame (key areas that hold every degree of freedom
    // between them): the corner of each end face with the top, seen along their bisector with the
    // laser line across the block, and the fillet in the middle of the bend, seen along the
    // bisector of the top and the wall with the line across the edge.
    const std::vector<Eigen::Vector3d>& curve = block.feature_curve_part;
    std::vector<std::vector<Eigen::Isometry3d>> T_part_laser(3);
    const char* names[3] = {"start-end", "bend", "far-end"};
    Eigen::Vector3d centroid_part = Eigen::Vector3d::Zero();
    // The wall's outward normal at curve point i: a ray down beside the wall misses the top.
    const auto wall_at = [&](std::size_t i) {
      const Eigen::Vector3d tangent =
          (curve[std::min(i + 1, curve.size() - 1)] - curve[i == 0 ? 0 : i - 1]).normalized();
      Eigen::Vector3d wall = Eigen::Vector3d::UnitZ().cross(tangent).normalized();
      sim::Ray down;
      down.origin = T_world_part_ref * (curve[i] + 8.0 * wall + 30.0 * Eigen::Vector3d::UnitZ());
      down.direction = -Eigen::Vector3d::UnitZ();
      down.t_max = 1000.0;
      if (scene.CastRay(down).object == part) wall = -wall;
      return std::make_pair(tangent, wall);
    };
    const auto sweep = [&](int a, const Eigen::Vector3d& at, const Eigen::Vector3d& view,
                           const Eigen::Vector3d& line) {
      Eigen::Matrix3d R;
      R.col(2) = view.normalized();
      R.col(1) = (line - line.dot(R.col(2)) * R.col(2)).normalized();
      R.col(0) = R.col(1).cross(R.col(2));
      for (int k = 0; k < kProfilesPerArea; ++k) {
        const double along = (k - 0.5 * kProfilesPerArea) * kProfileSpacingMm;
        T_part_laser[static_cast<std::size_t>(a)].push_back(
            Pose(at - kStandoffMm * R.col(2) + along * R.col(0), R));
      }
      centroid_part += at / 3.0;
    };
    const double half_width = 0.5 * sim::FilletedBlockSettings{}.width_mm;
    for (int a : {0, 2}) {
      const std::size_t i = a == 0 ? 0 : curve.size() - 1;
      const auto [tangent, wall] = wall_at(i);
      const Eigen::Vector3d out = a == 0 ? -tangent : tangent;  // the end face's normal
      // The top's middle across the block, at the end face.
      const Eigen::Vector3d at = curve[i] - half_width * wall + 0.5 * Eigen::Vector3d::UnitZ();
      sweep(a, at, -(Eigen::Vector3d::UnitZ() + out), wall);
    }
    {
      const std::size_t i = curve.size() / 2;
      const auto [tangent, wall] = wall_at(i);
      sweep(1, curve[i], -(Eigen::Vector3d::UnitZ() + wall), Eigen::Vector3d::UnitZ() - wall);
    }

    std::uint64_t sequence = 1;
    for (int a = 0; a < 3; ++a) {
      std::vector<Eigen::Isometry3d> poses;
      for (const auto& T : T_part_laser[static_cast<std::size_t>(a)]) {
        poses.push_back(T_world_part_ref * T);
      }
      p.reference_scans.push_back(
          Transformed(Sweep(scanner, poses, names[a], &sequence), T_world_part_ref.inverse()));
    }
    p.reference = Concatenated(p.reference_scans);
    p.indexed = std::make_unique<IndexedReference>(p.reference);

    // The moved part, and a coarse pose of it 1.5 mm and 1 degree off about the areas' centroid.
    const Eigen::Isometry3d moved =
        Pose({12.0, -7.0, 0.5},
             (Eigen::AngleAxisd(DegToRad(20.0), Eigen::Vector3d::UnitZ()) *
              Eigen::AngleAxisd(DegToRad(3.0), Eigen::Vector3d(1.0, 1.0, 0.0).normalized()))
                 .toRotationMatrix());
    const Eigen::Isometry3d T_world_part_new = T_world_part_ref * moved;
    scene.SetPartPose(part, T_world_part_new);
    const Eigen::Isometry3d off =
        Pose(Eigen::Vector3d(1.0, -1.0, 0.5).normalized() * 1.5, Eigen::Matrix3d::Identity()) *
        Pose(centroid_part, Eigen::Matrix3d::Identity()) *
        Pose(Eigen::Vector3d::Zero(),
             Eigen::AngleAxisd(DegToRad(1.0), Eigen::Vector3d(0.3, 1.0, 0.6).normalized())
                 .toRotationMatrix()) *
        Pose(-centroid_part, Eigen::Matrix3d::Identity());
    const Eigen::Isometry3d T_world_part_coarse = T_world_part_new * off;
    for (int a = 0; a < 3; ++a) {
      std::vector<Eigen::Isometry3d> poses;
      for (const auto& T : T_part_laser[static_cast<std::size_t>(a)]) {
        poses.push_back(T_world_part_coarse * T);
      }
      p.moving_scans.push_back(Sweep(scanner, poses, names[a], &sequence));
      p.moving_points += p.moving_scans.back().ValidCount();
    }
    p.T_part_world_true = T_world_part_new.inverse();
    p.T_part_world_start = T_world_part_coarse.inverse();
    return p;
  }();
  return pair;
}

double ProcessCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

double MeanSeconds(double total_s, benchmark::IterationCount n) {
  return n > 0 ? total_s / static_cast<double>(n) : 0.0;
}

void ReportErrors(benchmark::State& state, const Eigen::Isometry3d& T_part_world) {
  const Pair& pair = ThePair();
  const Eigen::Isometry3d error = T_part_world * pair.T_part_world_true.inverse();
  // The translation error where it matters: at the key areas (their points' mean, part frame).
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3d& q : pair.reference.points) centre += q;
  centre /= static_cast<double>(pair.reference.points.size());
  state.counters["translation_error_um"] = 1e3 * (error * centre - centre).norm();
  state.counters["rotation_error_mdeg"] = 1e3 * RadToDeg(Eigen::AngleAxisd(error.linear()).angle());
  state.counters["points"] = static_cast<double>(pair.moving_points);
  state.counters["reference_points"] = static_cast<double>(pair.reference.points.size());
}

double g_ours_s = 0.0;
double g_best_peer_s[2] = {0.0, 0.0};

void BM_OursRegisterPointToPlane(benchmark::State& state) {
  const Pair& pair = ThePair();
  IcpSettings settings;
  settings.max_pair_distance_mm = kMaxCorrespondenceMm;
  if (state.range(0) != 0) {
    // Strict: run on until the steps are a tenth of a standard error (or the limits).
    settings.max_iterations = 200;
    settings.refine_iterations = 200;
    settings.first_step_sigmas = 0.1;
    settings.step_sigmas = 0.1;
  }
  IcpResult result;
  const double start = ProcessCpuSeconds();
  for (auto _ : state) {
    const OrientedCloud moving = Concatenated(pair.moving_scans);
    result = RegisterPointToPlane(moving, *pair.indexed, pair.T_part_world_start, settings);
    benchmark::DoNotOptimize(result.T_reference_moving.data());
  }
  const double mean_s = MeanSeconds(ProcessCpuSeconds() - start, state.iterations());
  if (state.range(0) == 0) g_ours_s = mean_s;
  if (!result.converged) {
    state.SkipWithError(result.failure_message.c_str());
    return;
  }
  ReportErrors(state, result.T_reference_moving);
  state.counters["iterations"] = result.iterations;
  state.counters["rms_um"] = 1e3 * result.rms_mm;
  state.counters["inlier_fraction"] = result.inlier_fraction;
  state.counters["degenerate"] = result.degenerate ? 1.0 : 0.0;
}

void BM_PclIterativeClosestPointWithNormals(benchmark::State& state) {
  const Pair& pair = ThePair();
  auto target = std::make_shared<pcl::PointCloud<pcl::PointNormal>>();
  for (std::size_t i = 0; i < pair.reference.points.size(); ++i) {
    pcl::PointNormal q;
    q.x = static_cast<float>(pair.reference.points[i].x());
    q.y = static_cast<float>(pair.reference.points[i].y());
    q.z = static_cast<float>(pair.reference.points[i].z());
    q.normal_x = static_cast<float>(pair.reference.normals[i].x());
    q.normal_y = static_cast<float>(pair.reference.normals[i].y());
    q.normal_z = static_cast<float>(pair.reference.normals[i].z());
    target->push_back(q);
  }
  // The moving scan in float, about the start pose (PCL works in float: world coordinates of
  // 500 mm would cost it tens of nanometres of resolution and more in its sums).
  auto source = std::make_shared<pcl::PointCloud<pcl::PointNormal>>();
  for (const ScanCloud& s : pair.moving_scans) {
    for (const Eigen::Vector3d& w : s.points) {
      if (std::isnan(w.x())) continue;
      const Eigen::Vector3d p = pair.T_part_world_start * w;
      pcl::PointNormal q;
      q.x = static_cast<float>(p.x());
      q.y = static_cast<float>(p.y());
      q.z = static_cast<float>(p.z());
      q.normal_x = q.normal_y = q.normal_z = 0.0f;
      source->push_back(q);
    }
  }
  pcl::IterativeClosestPointWithNormals<pcl::PointNormal, pcl::PointNormal> icp;
  icp.setInputTarget(target);
  icp.setMaxCorrespondenceDistance(kMaxCorrespondenceMm);
  icp.setMaximumIterations(static_cast<int>(state.range(0)));
  icp.setTransformationEpsilon(1e-12);
  icp.setEuclideanFitnessEpsilon(1e-12);
  pcl::PointCloud<pcl::PointNormal> aligned;
  Eigen::Matrix4f correction = Eigen::Matrix4f::Identity();
  const double start = ProcessCpuSeconds();
  for (auto _ : state) {
    icp.setInputSource(source);
    icp.align(aligned);
    correction = icp.getFinalTransformation();
    benchmark::DoNotOptimize(correction.data());
  }
  const double mean_s = MeanSeconds(ProcessCpuSeconds() - start, state.iterations());
  if (!icp.hasConverged()) {
    state.SkipWithError("PCL did not converge");
    return;
  }
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.matrix() = correction.cast<double>();
  ReportErrors(state, T * pair.T_part_world_start);
  if (g_ours_s > 0.0) state.counters["pcl_over_ours"] = mean_s / g_ours_s;
  if (g_best_peer_s[0] == 0.0 || mean_s < g_best_peer_s[0]) g_best_peer_s[0] = mean_s;
}

void BM_Open3dRegistrationIcpPointToPlane(benchmark::State& state) {
  const Pair& pair = ThePair();
  open3d::geometry::PointCloud target;
  target.points_ = pair.reference.points;
  target.normals_ = pair.reference.normals;
  open3d::geometry::PointCloud source;
  for (const ScanCloud& s : pair.moving_scans) {
    for (const Eigen::Vector3d& w : s.points) {
      if (!std::isnan(w.x())) source.points_.push_back(w);
    }
  }
  const open3d::pipelines::registration::ICPConvergenceCriteria criteria(
      1e-12, 1e-12, static_cast<int>(state.range(0)));
  open3d::pipelines::registration::RegistrationResult result;
  const double start = ProcessCpuSeconds();
  for (auto _ : state) {
    result = open3d::pipelines::registration::RegistrationICP(
        source, target, kMaxCorrespondenceMm, pair.T_part_world_start.matrix(),
        open3d::pipelines::registration::TransformationEstimationPointToPlane(), criteria);
    benchmark::DoNotOptimize(result.transformation_.data());
  }
  const double mean_s = MeanSeconds(ProcessCpuSeconds() - start, state.iterations());
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.matrix() = result.transformation_;
  ReportErrors(state, T);
  state.counters["fitness"] = result.fitness_;
  if (g_ours_s > 0.0) state.counters["open3d_over_ours"] = mean_s / g_ours_s;
  if (g_best_peer_s[1] == 0.0 || mean_s < g_best_peer_s[1]) g_best_peer_s[1] = mean_s;
}

// Ours first: the peers read our mean for their ratio counters. The peers' argument is their
// iteration limit.
BENCHMARK(BM_OursRegisterPointToPlane)
    ->ArgName("strict")
    ->Arg(0)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_PclIterativeClosestPointWithNormals)
    ->ArgName("max_iterations")
    ->Arg(30)
    ->Arg(100)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);
BENCHMARK(BM_Open3dRegistrationIcpPointToPlane)
    ->ArgName("max_iterations")
    ->Arg(30)
    ->Arg(100)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(2);

}  // namespace
}  // namespace cellsrv::localisation

int main(int argc, char** argv) {
  using namespace cellsrv::localisation;
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  if (g_ours_s > 0.0) {
    std::fprintf(stderr,
                 "icp, three key areas: ours %.1f ms; PCL %.0f ms (%.0fx); Open3D %.0f ms "
                 "(%.0fx)\n",
                 1e3 * g_ours_s, 1e3 * g_best_peer_s[0], g_best_peer_s[0] / g_ours_s,
                 1e3 * g_best_peer_s[1], g_best_peer_s[1] / g_ours_s);
  }
  benchmark::Shutdown();
  return 0;
}
