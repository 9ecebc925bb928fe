// Profiles per second of the simulated laser scanner against a 200,000-triangle part, on one
// core, occlusion (shadow) rays included. The acceptance bar is 10,000 profiles/s of 1,280
// points. Peer in the same run: the same laser fan cast one ray per call (Scene::CastRay), no
// shadow rays, to show what the 16-ray packets buy; it reports `peer_over_ours`, its time per
// fan over our time per 1,280-point profile (shadow rays and noise included; higher is better
// for us).

#include <benchmark/benchmark.h>

#include <chrono>
#include <cmath>
#include <vector>

#include "cellsrv/drivers/sim/scene/laser_scanner_model.h"
#include "cellsrv/drivers/sim/scene/procedural_part.h"

namespace cellsrv::sim {
namespace {

struct Setup {
  Scene scene;
  FilletedBlock part;
  Eigen::Isometry3d T_world_part = Eigen::Isometry3d::Identity();
  Setup() : part(MakeFilletedBlock(FilletedBlockWithTriangles(200000))) {
    T_world_part.translation() = Eigen::Vector3d(450, 0, 0);
    scene.AddPart("block", part.mesh, T_world_part);
    scene.AddBall({450, 150, 30});
  }
  // A sweep along the feature edge, the laser 105 mm from it and tilted, as in teaching: half
  // of each profile on the part, the rest on the table or out of range.
  Eigen::Isometry3d LaserPose(std::size_t k) const {
    const auto& curve = part.feature_curve_part;
    const std::size_t i = k % (curve.size() - 1);
    const Eigen::Vector3d p = T_world_part * curve[i];
    const Eigen::Vector3d tangent =
        (T_world_part.linear() * (curve[i + 1] - curve[i])).normalized();
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    const Eigen::Vector3d z = (Eigen::Vector3d(0.3, 0.0, -1.0)).normalized();
    const Eigen::Vector3d x = (tangent - tangent.dot(z) * z).normalized();
    T.linear().col(0) = x;
    T.linear().col(1) = z.cross(x);
    T.linear().col(2) = z;
    T.translation() = p - 105.0 * z;
    return T;
  }
};

Setup& SharedSetup() {
  static Setup setup;
  return setup;
}

using Clock = std::chrono::steady_clock;

// Mean wall seconds per profile of the last BM_ScannerProfile/1280 run, for the peer's ratio.
double& OurSecondsPer1280Profile() {
  static double seconds = 0.0;
  return seconds;
}

void BM_ScannerProfile(benchmark::State& state) {
  Setup& setup = SharedSetup();
  LaserScannerSettings settings;
  settings.points_per_profile = static_cast<int>(state.range(0));
  const LaserScannerModel scanner(setup.scene, settings);
  Profile profile;
  std::size_t k = 0, valid = 0;
  const auto start = Clock::now();
  for (auto _ : state) {
    scanner.Measure(setup.LaserPose(k), k + 1, profile);
    valid += profile.num_valid();
    ++k;
    benchmark::DoNotOptimize(profile.points_mm.data());
  }
  if (settings.points_per_profile == 1280 && k > 0) {
    OurSecondsPer1280Profile() =
        std::chrono::duration<double>(Clock::now() - start).count() / static_cast<double>(k);
  }
  state.counters["profiles_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["valid_fraction"] =
      static_cast<double>(valid) / (static_cast<double>(k) * settings.points_per_profile);
  state.counters["triangles"] = static_cast<double>(setup.part.mesh.num_triangles());
}
BENCHMARK(BM_ScannerProfile)->Arg(1280)->Arg(4096)->Unit(benchmark::kMicrosecond);

// The same laser rays one at a time (no packets, no shadow rays, no noise): the peer.
void BM_SingleRayFan(benchmark::State& state) {
  Setup& setup = SharedSetup();
  LaserScannerSettings settings;
  const LaserScannerModel scanner(setup.scene, settings);
  std::size_t k = 0;
  const auto start = Clock::now();
  for (auto _ : state) {
    const Eigen::Isometry3d T = setup.LaserPose(k++);
    for (int i = 0; i < settings.points_per_profile; ++i) {
      Ray ray;
      ray.origin = T.translation();
      ray.direction = T.linear() * scanner.column_direction(i);
      ray.t_max = 130.0 / scanner.column_direction(i).z();
      benchmark::DoNotOptimize(setup.scene.CastRay(ray));
    }
  }
  state.counters["fans_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  if (k > 0 && OurSecondsPer1280Profile() > 0.0) {
    const double peer_s =
        std::chrono::duration<double>(Clock::now() - start).count() / static_cast<double>(k);
    state.counters["peer_over_ours"] = peer_s / OurSecondsPer1280Profile();
  }
}
BENCHMARK(BM_SingleRayFan)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace cellsrv::sim

BENCHMARK_MAIN();
