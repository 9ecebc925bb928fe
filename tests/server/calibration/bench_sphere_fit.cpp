// The robust sphere fit against PCL's SACSegmentation (SACMODEL_SPHERE, SAC_RANSAC, optimised
// coefficients) on the acceptance scan of test_sphere_fit.cpp: 8,000 points on a 120-degree cap
// of the 25.4 mm ball with 0.03 mm noise, 1,200 points of clutter and 800 of the table, one fixed
// seed. Every benchmark reports `centre_error_um` and `radius_error_um` against the truth. PCL
// runs over a range of distance thresholds, with our radius range and with a tight one (its best
// centre error is the fair comparison), and reports `pcl_over_ours`, its CPU time per fit over
// ours; main prints the ratio at PCL's best at the end.
//
// PCL gets the points as pcl::PointXYZ (floats), converted once outside the timing.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <ctime>
#include <numeric>
#include <random>
#include <vector>

#include <pcl/ModelCoefficients.h>
#include <pcl/PointIndices.h>
#include <pcl/point_cloud.h>
#include <pcl/point_types.h>
#include <pcl/sample_consensus/method_types.h>
#include <pcl/sample_consensus/model_types.h>
#include <pcl/segmentation/sac_segmentation.h>
#include <Eigen/Geometry>

#include "cellsrv/calibration/sphere_fit.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::calibration {
namespace {

constexpr double kBallRadiusMm = 12.7;
constexpr std::uint64_t kSeed = 1;
// The radius range both fits get: the settings' default, wide around the 12.7 mm ball.
constexpr double kMinRadiusMm = 2.0;
constexpr double kMaxRadiusMm = 50.0;

struct ScanSpec {
  int ball_points = 8000;
  int clutter_points = 1200;
  int table_points = 800;
  double noise_mm = 0.03;
  double cap_half_angle_rad = DegToRad(60.0);
};

struct Scan {
  std::vector<Eigen::Vector3d> points;
  std::vector<std::uint8_t> is_ball;
  Eigen::Vector3d centre_mm;
  double radius_mm = kBallRadiusMm;
};

// The acceptance scan, the same generator as MakeBallScan in test_sphere_fit.cpp (keep the two
// in step).
Scan MakeBallScan(std::uint64_t seed, const ScanSpec& spec = {}) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, spec.noise_mm);
  Scan scan;
  scan.centre_mm = Eigen::Vector3d(412.5, -87.3, 153.9);
  const Eigen::Vector3d axis = Eigen::Vector3d(0.2, -0.1, 1.0).normalized();
  const Eigen::Matrix3d R =
      Eigen::Quaterniond::FromTwoVectors(Eigen::Vector3d::UnitZ(), axis).toRotationMatrix();
  const double cos_max = std::cos(spec.cap_half_angle_rad);
  const auto add = [&](const Eigen::Vector3d& p, bool ball) {
    scan.points.push_back(p);
    scan.is_ball.push_back(ball ? 1 : 0);
  };
  for (int i = 0; i < spec.ball_points; ++i) {
    const double cos_t = cos_max + (1.0 - cos_max) * unit(rng);
    const double sin_t = std::sqrt(1.0 - cos_t * cos_t);
    const double phi = 2.0 * kPi * unit(rng);
    const Eigen::Vector3d u =
        R * Eigen::Vector3d(sin_t * std::cos(phi), sin_t * std::sin(phi), cos_t);
    add(scan.centre_mm + (scan.radius_mm + noise(rng)) * u, true);
  }
  const double half = scan.radius_mm + 2.0;
  for (int i = 0; i < spec.clutter_points; ++i) {
    const Eigen::Vector3d box(half * (2.0 * unit(rng) - 1.0), half * (2.0 * unit(rng) - 1.0),
                              (scan.radius_mm + 4.0) * unit(rng));
    add(scan.centre_mm + box, false);
  }
  const double table_z = scan.centre_mm.z() - scan.radius_mm - 5.0;
  for (int i = 0; i < spec.table_points; ++i) {
    const double x = scan.centre_mm.x() + 40.0 * (2.0 * unit(rng) - 1.0);
    const double y = scan.centre_mm.y() + 40.0 * (2.0 * unit(rng) - 1.0);
    add(Eigen::Vector3d(x, y, table_z + noise(rng)), false);
  }
  std::vector<std::size_t> order(scan.points.size());
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  Scan shuffled = scan;
  for (std::size_t i = 0; i < order.size(); ++i) {
    shuffled.points[i] = scan.points[order[i]];
    shuffled.is_ball[i] = scan.is_ball[order[i]];
  }
  return shuffled;
}

const Scan& AcceptanceScan() {
  static const Scan scan = MakeBallScan(kSeed);
  return scan;
}

pcl::PointCloud<pcl::PointXYZ>::ConstPtr AcceptanceCloud() {
  static const pcl::PointCloud<pcl::PointXYZ>::ConstPtr cloud = [] {
    pcl::PointCloud<pcl::PointXYZ>::Ptr c(new pcl::PointCloud<pcl::PointXYZ>);
    for (const Eigen::Vector3d& p : AcceptanceScan().points) {
      c->push_back(pcl::PointXYZ(static_cast<float>(p.x()), static_cast<float>(p.y()),
                                 static_cast<float>(p.z())));
    }
    return c;
  }();
  return cloud;
}

// Mean CPU seconds per fit of the last run of our radius-free fit, and of PCL's at its best
// centre error, for the ratios: CPU time, because on a shared machine wall time also counts the
// other processes.
double g_ours_s = 0.0;
double g_best_pcl_s = 0.0;
double g_best_pcl_error_um = 0.0;

double ThreadCpuSeconds() {
  timespec t{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
}

void ReportErrors(benchmark::State& state, const Eigen::Vector3d& centre_mm, double radius_mm) {
  const Scan& scan = AcceptanceScan();
  state.counters["centre_error_um"] = 1e3 * (centre_mm - scan.centre_mm).norm();
  state.counters["radius_error_um"] = 1e3 * std::abs(radius_mm - scan.radius_mm);
}

double MeanSeconds(double total_s, benchmark::IterationCount n) {
  return n > 0 ? total_s / static_cast<double>(n) : 0.0;
}

void RunFitSphere(benchmark::State& state, const SphereFitSettings& settings, double* mean_s) {
  const Scan& scan = AcceptanceScan();
  SphereFitResult fit;
  const double start = ThreadCpuSeconds();
  for (auto _ : state) {
    fit = FitSphere(scan.points, settings);
    benchmark::DoNotOptimize(fit.centre_mm.data());
  }
  const double elapsed = ThreadCpuSeconds() - start;
  if (!fit.ok()) {
    state.SkipWithError(fit.failure_message.c_str());
    return;
  }
  if (mean_s != nullptr) *mean_s = MeanSeconds(elapsed, state.iterations());
  ReportErrors(state, fit.centre_mm, fit.radius_mm);
  state.counters["inliers"] = fit.inliers;
  state.counters["ransac_iterations"] = fit.ransac_iterations;
  state.counters["iterations"] = fit.iterations;
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(scan.points.size()));
}

SphereFitSettings OurSettings() {
  SphereFitSettings s;
  s.seed = kSeed;
  s.min_radius_mm = kMinRadiusMm;
  s.max_radius_mm = kMaxRadiusMm;
  return s;
}

void BM_FitSphere(benchmark::State& state) { RunFitSphere(state, OurSettings(), &g_ours_s); }

void BM_FitSphereKnownRadius(benchmark::State& state) {
  SphereFitSettings s = OurSettings();
  s.known_radius_mm = kBallRadiusMm;
  RunFitSphere(state, s, nullptr);
}

// Arguments: PCL's distance threshold in micrometres; 0 for our radius range, 1 for a tight one
// around the true radius.
void BM_PclSacSphere(benchmark::State& state) {
  const double threshold_mm = 1e-3 * static_cast<double>(state.range(0));
  const bool tight = state.range(1) != 0;
  const pcl::PointCloud<pcl::PointXYZ>::ConstPtr cloud = AcceptanceCloud();
  pcl::ModelCoefficients coefficients;
  pcl::PointIndices inliers;
  const double start = ThreadCpuSeconds();
  for (auto _ : state) {
    // A new segmentation per fit: PCL seeds its generators on construction, so every fit is
    // the same.
    pcl::SACSegmentation<pcl::PointXYZ> seg;
    seg.setOptimizeCoefficients(true);
    seg.setModelType(pcl::SACMODEL_SPHERE);
    seg.setMethodType(pcl::SAC_RANSAC);
    seg.setDistanceThreshold(threshold_mm);
    seg.setRadiusLimits(tight ? kBallRadiusMm - 0.5 : kMinRadiusMm,
                        tight ? kBallRadiusMm + 0.5 : kMaxRadiusMm);
    seg.setInputCloud(cloud);
    seg.segment(inliers, coefficients);
    benchmark::DoNotOptimize(coefficients.values.data());
  }
  const double mean_s = MeanSeconds(ThreadCpuSeconds() - start, state.iterations());
  if (coefficients.values.size() != 4) {
    state.SkipWithError("PCL found no sphere");
    return;
  }
  const Eigen::Vector3d centre(coefficients.values[0], coefficients.values[1],
                               coefficients.values[2]);
  ReportErrors(state, centre, coefficients.values[3]);
  state.counters["inliers"] = static_cast<double>(inliers.indices.size());
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(cloud->size()));
  if (g_ours_s > 0.0) state.counters["pcl_over_ours"] = mean_s / g_ours_s;
  // PCL's best: the smallest centre error, and of equal ones the fastest.
  const double error_um = state.counters["centre_error_um"];
  if (g_best_pcl_s == 0.0 || error_um < g_best_pcl_error_um - 1e-9 ||
      (error_um < g_best_pcl_error_um + 1e-9 && mean_s < g_best_pcl_s)) {
    g_best_pcl_s = mean_s;
    g_best_pcl_error_um = error_um;
  }
}

// Ours first: the PCL benchmarks read our mean for their ratio counter.
BENCHMARK(BM_FitSphere)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FitSphereKnownRadius)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_PclSacSphere)
    ->ArgNames({"threshold_um", "tight_radius"})
    ->ArgsProduct({{50, 75, 100, 125, 150, 175, 200, 300}, {0, 1}})
    ->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace cellsrv::calibration

int main(int argc, char** argv) {
  using namespace cellsrv::calibration;
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  if (g_ours_s > 0.0 && g_best_pcl_s > 0.0) {
    std::fprintf(stderr,
                 "sphere fit, acceptance scan: ours %.1f us; PCL at its best centre error "
                 "(%.2f um) %.1f us; pcl/ours %.1fx\n",
                 g_ours_s * 1e6, g_best_pcl_error_um, g_best_pcl_s * 1e6, g_best_pcl_s / g_ours_s);
  }
  benchmark::Shutdown();
  return 0;
}
