// Locating a fillet model (90 degrees, 2 mm radius) in 1,280-point profiles on one core, with a
// reused workspace: 256 profiles of test_edge_model.cpp's generator (keep the two in step) at
// random poses (shifts of 5 mm, rotations of 20 degrees) with 0.03 mm noise along the ray, 1%
// spikes and 5% dropouts, one fixed seed. Counters: `profiles_per_s` (the rate of locates) and
// `point_error_um`, the RMS feature point error over the profiles against the truth.

#include <benchmark/benchmark.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/units.h"
#include "cellsrv/teaching/edge_model.h"

namespace cellsrv::teaching {
namespace {

using Eigen::Vector2d;

constexpr int kColumns = 1280;
constexpr double kFieldMm = 50.0;
constexpr double kStandoffMm = 100.0;
constexpr double kOuterMm = 40.0;
constexpr int kProfiles = 256;
constexpr std::uint64_t kSeed = 1;

double Cross(const Vector2d& a, const Vector2d& b) { return a.x() * b.y() - a.y() * b.x(); }

// A convex fillet of `radius` between two faces meeting at angle_deg, feature point at the
// origin, moved by (angle, shift); the same geometry as Fillet() in test_edge_model.cpp.
struct FilletPart {
  Vector2d s0a, s0b, s1a, s1b, centre, ta, tb, feature;
  double radius;
};

FilletPart MakeFillet(double angle_deg, double radius, double angle, const Vector2d& shift) {
  const double beta = DegToRad(angle_deg);
  const double a = 0.5 * (kPi - beta);
  const Vector2d v(0.0, -(radius / std::sin(0.5 * beta) - radius));
  const Vector2d dl(-std::cos(a), std::sin(a)), dr(std::cos(a), std::sin(a));
  const double tl = radius / std::tan(0.5 * beta);
  const Eigen::Rotation2Dd r(angle);
  const auto m = [&](const Vector2d& p) -> Vector2d { return r * p + shift; };
  return {m(v + kOuterMm * dl),
          m(v + tl * dl),
          m(v + tl * dr),
          m(v + kOuterMm * dr),
          m(v + Vector2d(0.0, radius / std::sin(0.5 * beta))),
          m(v + tl * dl),
          m(v + tl * dr),
          m(Vector2d::Zero()),
          radius};
}

double Cast(const FilletPart& f, const Vector2d& d) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& [p0, p1] : {std::pair{f.s0a, f.s0b}, std::pair{f.s1a, f.s1b}}) {
    const Vector2d e = p1 - p0;
    const double den = Cross(d, e);
    if (std::abs(den) < 1e-12) continue;
    const double t = Cross(p0, e) / den, u = Cross(p0, d) / den;
    if (t > 0.0 && u >= 0.0 && u <= 1.0) best = std::min(best, t);
  }
  const double b = d.dot(f.centre);
  const double disc = b * b - f.centre.squaredNorm() + f.radius * f.radius;
  if (disc >= 0.0) {
    for (const double t : {b - std::sqrt(disc), b + std::sqrt(disc)}) {
      const Vector2d q = t * d - f.centre, va = f.ta - f.centre, vb = f.tb - f.centre;
      const double ab = Cross(va, vb);
      if (t > 0.0 && Cross(va, q) * ab >= 0.0 && Cross(q, vb) * ab >= 0.0) best = std::min(best, t);
    }
  }
  return best;
}

Profile Scan(const FilletPart& part, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, 0.03);
  Profile p;
  p.points_mm.resize(kColumns);
  p.valid.resize(kColumns);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int c = 0; c < kColumns; ++c) {
    const std::size_t i = static_cast<std::size_t>(c);
    const Vector2d d = Vector2d(((c + 0.5) / kColumns - 0.5) * kFieldMm, kStandoffMm).normalized();
    double t = Cast(part, d);
    const double roll = unit(rng), n = noise(rng);
    const double spike = (unit(rng) < 0.5 ? -1.0 : 1.0) * (0.5 + 4.5 * unit(rng));
    if (!std::isfinite(t) || roll < 0.05) {
      p.points_mm[i] = Vector2d(nan, nan);
      p.valid[i] = 0;
      continue;
    }
    t += n + (roll < 0.06 ? spike : 0.0);
    p.points_mm[i] = t * d;
    p.valid[i] = 1;
  }
  return p;
}

struct Data {
  EdgeModel model;
  std::vector<Profile> profiles;
  std::vector<Vector2d> truth;
  bool ok = false;
};

const Data& Acceptance() {
  static const Data data = [] {
    Data d;
    std::mt19937_64 rng(kSeed);
    const Vector2d centre(0.0, kStandoffMm);
    const EdgeLearnResult learned =
        LearnEdgeModel(Scan(MakeFillet(90.0, 2.0, 0.0, centre), rng),
                       ProfileRegion::YRange(-12.0, 12.0), EdgeType::kFillet);
    d.ok = learned.ok();
    d.model = learned.model;
    std::uniform_real_distribution<double> angle(-DegToRad(20.0), DegToRad(20.0));
    std::uniform_real_distribution<double> shift(-5.0, 5.0);
    for (int i = 0; i < kProfiles; ++i) {
      const double a = angle(rng);
      const double y = shift(rng);
      const double z = shift(rng);
      const FilletPart part = MakeFillet(90.0, 2.0, a, centre + Vector2d(y, z));
      d.profiles.push_back(Scan(part, rng));
      d.truth.push_back(part.feature);
    }
    return d;
  }();
  return data;
}

void BM_LocateFillet(benchmark::State& state) {
  const Data& data = Acceptance();
  if (!data.ok) {
    state.SkipWithError("the fillet model could not be learned");
    return;
  }
  EdgeWorkspace workspace;
  EdgeLocateResult result;
  const EdgeSettings settings;
  // The accuracy over the set, outside the timing.
  double ss = 0.0;
  int found = 0;
  for (int i = 0; i < kProfiles; ++i) {
    LocateEdge(data.model, data.profiles[static_cast<std::size_t>(i)], settings, workspace, result);
    if (!result.ok()) continue;
    ++found;
    ss += (result.point_mm - data.truth[static_cast<std::size_t>(i)]).squaredNorm();
  }
  std::size_t next = 0;
  for (auto _ : state) {
    LocateEdge(data.model, data.profiles[next], settings, workspace, result);
    benchmark::DoNotOptimize(result.point_mm.data());
    next = next + 1 == data.profiles.size() ? 0 : next + 1;
  }
  state.counters["profiles_per_s"] =
      benchmark::Counter(static_cast<double>(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["point_error_um"] = 1e3 * std::sqrt(ss / std::max(found, 1));
  state.counters["found"] = found;
  state.counters["profiles"] = kProfiles;
}

BENCHMARK(BM_LocateFillet)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace cellsrv::teaching

BENCHMARK_MAIN();
