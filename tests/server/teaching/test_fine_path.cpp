// The fine path from a continuous pass's samples: a 3D edge with a tight bend sampled every
// 0.02 mm with 0.03 mm of noise and 1% outliers, against its true curve.

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iterator>
#include <random>

#include <gtest/gtest.h>

#include "cellsrv/teaching/fine_path.h"

namespace cellsrv::teaching {
namespace {

// A plan curve: 100 mm straight along x, a 90 degree bend of radius 30 mm, 100 mm straight
// along y; z rising by 8 mm in the middle. Position and unit tangent at arc length s.
struct Curve {
  static constexpr double kStraight = 100.0;
  static constexpr double kRadius = 30.0;
  double length() const { return 2.0 * kStraight + 0.5 * M_PI * kRadius; }
  Eigen::Vector3d At(double s) const {
    Eigen::Vector2d xy;
    const double bend = 0.5 * M_PI * kRadius;
    if (s < kStraight) {
      xy = {s, 0.0};
    } else if (s < kStraight + bend) {
      const double a = (s - kStraight) / kRadius;
      xy = {kStraight + kRadius * std::sin(a), kRadius * (1.0 - std::cos(a))};
    } else {
      xy = {kStraight + kRadius, kRadius + (s - kStraight - bend)};
    }
    return {xy.x(), xy.y(), 40.0 + 8.0 * std::sin(M_PI * s / length())};
  }
  Eigen::Vector3d Tangent(double s) const { return (At(s + 1e-4) - At(s - 1e-4)).normalized(); }
  // Out of the block: up and to the outside of the bend.
  Eigen::Vector3d Normal(double s) const {
    const Eigen::Vector3d t = Tangent(s);
    const Eigen::Vector3d side = Eigen::Vector3d::UnitZ().cross(t).normalized() * -1.0;
    const Eigen::Vector3d n = (side + Eigen::Vector3d::UnitZ()).normalized();
    return (n - n.dot(t) * t).normalized();
  }
  double Distance(const Eigen::Vector3d& p) const {
    double best = 1e9;
    for (double s = 0.0; s + 0.05 <= length(); s += 0.05) {
      const Eigen::Vector3d a = At(s), d = At(s + 0.05) - a;
      const double t = std::clamp((p - a).dot(d) / d.squaredNorm(), 0.0, 1.0);
      best = std::min(best, (a + t * d - p).norm());
    }
    return best;
  }
};

std::vector<FineSample> Pass(const Curve& c, std::uint32_t seed, double gap_from = -1.0,
                             double gap_to = -1.0, std::vector<std::uint64_t>* planted = nullptr) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.03);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  std::vector<FineSample> out;
  std::uint64_t sequence = 0;
  for (double s = 0.0; s <= c.length(); s += 0.02) {
    ++sequence;
    if (s >= gap_from && s <= gap_to) continue;
    FineSample f;
    f.position_mm = c.At(s) + Eigen::Vector3d(noise(rng), noise(rng), noise(rng)) / std::sqrt(1.5);
    if (u(rng) < 0.01) {
      f.position_mm += Eigen::Vector3d::UnitZ() * (1.0 + 4.0 * u(rng));
      if (planted != nullptr) planted->push_back(sequence);
    }
    f.normal = c.Normal(s);
    f.profile_sequence = sequence;
    out.push_back(f);
  }
  return out;
}

std::vector<Eigen::Vector3d> Coarse(const Curve& c) {
  std::vector<Eigen::Vector3d> out;
  for (double s = 0.0; s <= c.length(); s += 10.0) {
    out.push_back(c.At(s) + Eigen::Vector3d(0.05, -0.04, 0.03));
  }
  return out;
}

TEST(FinePath, SmoothsAndResamplesAPassToTheTrueCurve) {
  const Curve curve;
  std::vector<std::uint64_t> planted;
  const auto samples = Pass(curve, 7, -1.0, -1.0, &planted);
  const FinePathResult r = BuildFinePath(samples, Coarse(curve));
  ASSERT_TRUE(r.ok) << r.failure_message;
  double sum = 0.0, worst = 0.0, worst_deg = 0.0;
  for (std::size_t k = 0; k < r.poses.size(); ++k) {
    const Eigen::Vector3d p = r.poses[k].translation();
    const double d = curve.Distance(p);
    sum += d * d;
    worst = std::max(worst, d);
    // The tangent at the nearest true point.
    double best = 1e9, s_best = 0.0;
    for (double s = std::max(0.0, r.arc_mm[k] - 3.0); s <= r.arc_mm[k] + 3.0; s += 0.01) {
      if ((curve.At(s) - p).norm() < best) {
        best = (curve.At(s) - p).norm();
        s_best = s;
      }
    }
    const double cosine =
        std::clamp(r.poses[k].linear().col(0).dot(curve.Tangent(s_best)), -1.0, 1.0);
    const double deg = std::acos(cosine) * 180.0 / M_PI;
    worst_deg = std::max(worst_deg, deg);
  }
  const double rms = std::sqrt(sum / r.poses.size());
  std::printf(
      "[figure] fine path: %zu poses, %.4f mm RMS, %.4f mm max from the true curve, "
      "tangent within %.3f deg; %d of %d samples outliers, sigma %.4f mm\n",
      r.poses.size(), rms, worst, worst_deg, r.outliers, r.samples, r.robust_sigma_mm);
  EXPECT_LT(rms, 0.01);
  EXPECT_LT(worst, 0.03);
  // The noise of a derivative over the 2 mm kernel, and its bias where the bend's curvature
  // starts and ends (a tool's orientation, not its position).
  EXPECT_LT(worst_deg, 0.75);
  // Every planted outlier (1 to 5 mm off) is left out, and hardly a good sample with them.
  std::vector<std::uint64_t> missed;
  std::set_difference(planted.begin(), planted.end(), r.outlier_sequences.begin(),
                      r.outlier_sequences.end(), std::back_inserter(missed));
  std::vector<std::uint64_t> good_rejected;
  std::set_difference(r.outlier_sequences.begin(), r.outlier_sequences.end(), planted.begin(),
                      planted.end(), std::back_inserter(good_rejected));
  std::printf("[figure] planted outliers %zu, missed %zu; good samples left out %zu\n",
              planted.size(), missed.size(), good_rejected.size());
  EXPECT_TRUE(missed.empty());
  EXPECT_LE(good_rejected.size(), samples.size() / 500);
  // 0.5 mm apart along the path.
  for (std::size_t k = 1; k < r.arc_mm.size(); ++k) {
    EXPECT_NEAR(r.arc_mm[k] - r.arc_mm[k - 1], 0.5, 1e-9);
  }
}

TEST(FinePath, AGapOrTooFewSamplesFailWithTheReason) {
  const Curve curve;
  const FinePathResult gap = BuildFinePath(Pass(curve, 8, 150.0, 158.0), Coarse(curve));
  EXPECT_FALSE(gap.ok);
  EXPECT_NE(gap.failure_message.find("no sample"), std::string::npos) << gap.failure_message;
  const FinePathResult few = BuildFinePath({}, Coarse(curve));
  EXPECT_FALSE(few.ok);
  const FinePathResult bad = BuildFinePath(Pass(curve, 9), {Eigen::Vector3d::Zero()});
  EXPECT_FALSE(bad.ok);
}

}  // namespace
}  // namespace cellsrv::teaching
