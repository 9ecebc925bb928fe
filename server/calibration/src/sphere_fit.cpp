#include "cellsrv/calibration/sphere_fit.h"

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>

namespace cellsrv::calibration {
namespace {

using Eigen::Matrix3d;
using Eigen::Matrix4d;
using Eigen::Vector3d;
using Eigen::Vector4d;

// 1 / Phi^-1(3/4): the MAD of zero-mean Gaussian residuals times this is their sigma.
constexpr double kMadToSigma = 1.482602218505602;
// The robust scale is re-estimated on the first iterations only and then held, so that the
// objective stops changing under the steps and they can converge.
constexpr int kScaleUpdates = 2;
// Bound of the Gauss-Newton step's stretch (see the iterations).
constexpr double kMaxStepStretch = 2.0;
// A minimal sample whose tetrahedron is flatter than this (|det| of its edges from the first
// point over the product of their lengths, 1 for orthogonal edges) does not define a sphere.
constexpr double kMinSampleFlatness = 1e-9;
// Normal equations whose smallest LDLT pivot is below this fraction of the largest are singular:
// the points do not constrain every parameter.
constexpr double kMinRelativePivot = 1e-12;

struct Sphere {
  Vector3d centre = Vector3d::Zero();
  double radius = 0.0;
};

template <typename T>
std::string Str(const T& value) {
  std::ostringstream s;
  s << value;
  return s.str();
}

void CheckSettings(const SphereFitSettings& s) {
  const auto fail = [](const std::string& what) {
    throw std::invalid_argument("SphereFitSettings: " + what);
  };
  if (!(s.min_radius_mm > 0.0 && s.min_radius_mm < s.max_radius_mm &&
        std::isfinite(s.max_radius_mm))) {
    fail("need 0 < min_radius_mm < max_radius_mm < inf (min_radius_mm = " + Str(s.min_radius_mm) +
         ", max_radius_mm = " + Str(s.max_radius_mm) + ")");
  }
  if (s.known_radius_mm &&
      !(*s.known_radius_mm >= s.min_radius_mm && *s.known_radius_mm <= s.max_radius_mm)) {
    fail("known_radius_mm = " + Str(*s.known_radius_mm) + " is outside [min_radius_mm, " +
         "max_radius_mm] = [" + Str(s.min_radius_mm) + ", " + Str(s.max_radius_mm) + "]");
  }
  if (!(s.inlier_band_mm > 0.0 && std::isfinite(s.inlier_band_mm))) {
    fail("inlier_band_mm must be finite and > 0 (inlier_band_mm = " + Str(s.inlier_band_mm) + ")");
  }
  if (!(s.ransac_confidence > 0.0 && s.ransac_confidence < 1.0)) {
    fail("ransac_confidence must be in (0, 1) (ransac_confidence = " + Str(s.ransac_confidence) +
         ")");
  }
  if (s.ransac_max_iterations < 1) {
    fail("ransac_max_iterations must be >= 1 (ransac_max_iterations = " +
         Str(s.ransac_max_iterations) + ")");
  }
  if (s.ransac_subsample_size < 4) {
    fail("ransac_subsample_size must be >= 4 (ransac_subsample_size = " +
         Str(s.ransac_subsample_size) + ")");
  }
  if (!(s.tukey_c > 0.0 && std::isfinite(s.tukey_c))) {
    fail("tukey_c must be finite and > 0 (tukey_c = " + Str(s.tukey_c) + ")");
  }
  if (!(s.min_noise_sigma_mm > 0.0 && std::isfinite(s.min_noise_sigma_mm))) {
    fail("min_noise_sigma_mm must be finite and > 0 (min_noise_sigma_mm = " +
         Str(s.min_noise_sigma_mm) + ")");
  }
  if (s.max_iterations < 1) {
    fail("max_iterations must be >= 1 (max_iterations = " + Str(s.max_iterations) + ")");
  }
  if (!(s.convergence_tolerance_mm > 0.0)) {
    fail("convergence_tolerance_mm must be > 0 (convergence_tolerance_mm = " +
         Str(s.convergence_tolerance_mm) + ")");
  }
  if (s.min_inliers < 4) {
    fail("min_inliers must be >= 4 (min_inliers = " + Str(s.min_inliers) + ")");
  }
}

bool InRadiusRange(double radius, const SphereFitSettings& s) {
  return radius >= s.min_radius_mm && radius <= s.max_radius_mm;  // false for NaN
}

// The sphere through four points, from the edges d_i = p_i - p0: 2 d_i . (c - p0) = |d_i|^2,
// solved by Cramer's rule with cross products. False when the points are (nearly) coplanar.
bool SphereThrough(const Vector3d& p0, const Vector3d& p1, const Vector3d& p2, const Vector3d& p3,
                   Sphere* out) {
  const Vector3d d1 = p1 - p0;
  const Vector3d d2 = p2 - p0;
  const Vector3d d3 = p3 - p0;
  const Vector3d d2xd3 = d2.cross(d3);
  const double det = d1.dot(d2xd3);
  const double lengths = std::sqrt(d1.squaredNorm() * d2.squaredNorm() * d3.squaredNorm());
  if (!(std::abs(det) > kMinSampleFlatness * lengths)) return false;
  const Vector3d c = (d1.squaredNorm() * d2xd3 + d2.squaredNorm() * d3.cross(d1) +
                      d3.squaredNorm() * d1.cross(d2)) /
                     (2.0 * det);
  out->centre = p0 + c;
  out->radius = c.norm();
  return true;
}

template <typename Derived>
bool PivotsOk(const Eigen::MatrixBase<Derived>& d) {
  const double max = d.cwiseAbs().maxCoeff();
  return max > 0.0 && d.minCoeff() > kMinRelativePivot * max;
}

struct Consensus {
  bool found = false;
  Sphere sphere;
  int iterations = 0;
  int degenerate = 0;    // samples that defined no sphere
  int out_of_range = 0;  // spheres with a radius outside the range
};

// RANSAC with the truncated quadratic (MSAC) cost on the subsample, which ranks hypotheses with
// the same consensus by how well they fit it; stops at the adaptive iteration count for the
// consensus fraction of the best hypothesis so far.
Consensus FindConsensus(const std::vector<Vector3d>& sub, const SphereFitSettings& s,
                        std::mt19937_64& rng) {
  Consensus result;
  const int m = static_cast<int>(sub.size());
  std::uniform_int_distribution<int> pick(0, m - 1);
  const double band2 = s.inlier_band_mm * s.inlier_band_mm;
  const double log_miss = std::log(1.0 - s.ransac_confidence);
  double best_cost = std::numeric_limits<double>::infinity();
  double needed = s.ransac_max_iterations;
  int it = 0;
  for (; it < s.ransac_max_iterations && it < needed; ++it) {
    const int i0 = pick(rng);
    int i1 = 0;
    int i2 = 0;
    int i3 = 0;
    do {
      i1 = pick(rng);
    } while (i1 == i0);
    do {
      i2 = pick(rng);
    } while (i2 == i0 || i2 == i1);
    do {
      i3 = pick(rng);
    } while (i3 == i0 || i3 == i1 || i3 == i2);
    Sphere h;
    if (!SphereThrough(sub[i0], sub[i1], sub[i2], sub[i3], &h)) {
      ++result.degenerate;
      continue;
    }
    if (!InRadiusRange(h.radius, s)) {
      ++result.out_of_range;
      continue;
    }
    double cost = 0.0;
    int count = 0;
    for (const Vector3d& p : sub) {
      const double e = (p - h.centre).norm() - h.radius;
      const double e2 = e * e;
      if (e2 < band2) {
        cost += e2;
        ++count;
      } else {
        cost += band2;
      }
      if (cost >= best_cost) break;
    }
    if (cost < best_cost) {
      best_cost = cost;
      result.found = true;
      result.sphere = h;
      const double all_in = std::pow(static_cast<double>(count) / m, 4);
      if (all_in >= 1.0) {
        needed = 0.0;
      } else if (all_in > 0.0) {
        needed = log_miss / std::log1p(-all_in);
      }
    }
  }
  result.iterations = it;
  return result;
}

// The lifted normal equations of the algebraic fit |q|^2 = 2 a.q + b of the points within the
// band of a sphere, in that sphere's own frame q = (p - centre) / radius, where they are well
// conditioned whatever the coordinates of the points. Kept as the distinct sums of v v^T and
// |q|^2 v, v = (q, 1) (sum |q|^2 is the trace of sum q q^T), few enough to stay in registers.
struct AlgebraicSums {
  int count = 0;
  double xx = 0.0, xy = 0.0, xz = 0.0, yy = 0.0, yz = 0.0, zz = 0.0;
  double x = 0.0, y = 0.0, z = 0.0, q2x = 0.0, q2y = 0.0, q2z = 0.0;

  void Add(const Vector3d& q) {
    const double q2 = q.squaredNorm();
    xx += q.x() * q.x();
    xy += q.x() * q.y();
    xz += q.x() * q.z();
    yy += q.y() * q.y();
    yz += q.y() * q.z();
    zz += q.z() * q.z();
    x += q.x();
    y += q.y();
    z += q.z();
    q2x += q2 * q.x();
    q2y += q2 * q.y();
    q2z += q2 * q.z();
    ++count;
  }
};

// The algebraic fit of sums taken in `frame`: c = centre + radius a, r^2 = radius^2 (b + |a|^2).
// False when the points do not define a sphere.
bool SolveAlgebraic(const AlgebraicSums& s, const Sphere& frame, Sphere* out) {
  Matrix4d a;
  a << s.xx, s.xy, s.xz, s.x,  //
      s.xy, s.yy, s.yz, s.y,   //
      s.xz, s.yz, s.zz, s.z,   //
      s.x, s.y, s.z, s.count;
  const Vector4d b(s.q2x, s.q2y, s.q2z, s.xx + s.yy + s.zz);
  const Eigen::LDLT<Matrix4d> ldlt(a);
  if (ldlt.info() != Eigen::Success || !PivotsOk(ldlt.vectorD())) return false;
  const Vector4d u = ldlt.solve(b);
  const Vector3d centre_q = 0.5 * u.head<3>();
  const double r2 = u[3] + centre_q.squaredNorm();
  if (!(r2 > 0.0)) return false;
  out->centre = frame.centre + frame.radius * centre_q;
  out->radius = frame.radius * std::sqrt(r2);
  return true;
}

// The points the Gauss-Newton iterations look at: those within `band` of `anchor`, copied
// together as coordinate arrays (two points per packed operation). While the sphere stays within
// band - cut of the anchor, no other point can have a non-zero weight, so iterating on them is
// iterating on all points.
struct Candidates {
  std::vector<double> x, y, z;  // padded to an even length with a point far from the sphere
  std::vector<int> index;       // into the input points, one per real candidate
  Sphere anchor;
  double band = 0.0;
  std::size_t size() const { return index.size(); }
};

// One pass over all points: selects the candidates within `band` of `anchor` and, where asked
// to, the algebraic sums of those within `algebraic_band`. Every pass over all points costs as
// much as an iteration, hence the two jobs in one.
void SelectCandidates(const std::vector<Vector3d>& points, const Sphere& anchor, double band,
                      double algebraic_band, Candidates* out, AlgebraicSums* sums) {
  out->x.clear();
  out->y.clear();
  out->z.clear();
  out->index.clear();
  out->anchor = anchor;
  out->band = band;
  AlgebraicSums local;
  const double inv_radius = 1.0 / anchor.radius;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Vector3d& p = points[i];
    const Vector3d d = p - anchor.centre;
    const double residual = std::abs(d.norm() - anchor.radius);
    if (!(residual < band)) continue;  // also skips NaN
    out->x.push_back(p.x());
    out->y.push_back(p.y());
    out->z.push_back(p.z());
    out->index.push_back(static_cast<int>(i));
    if (sums != nullptr && residual < algebraic_band) local.Add(d * inv_radius);
  }
  if (out->x.size() % 2 != 0) {
    // Twice the band outside the anchor: beyond the cut-off of every sphere the candidates are
    // valid for (within band - cut of the anchor).
    const Vector3d far = anchor.centre + Vector3d(anchor.radius + 2.0 * band, 0.0, 0.0);
    out->x.push_back(far.x());
    out->y.push_back(far.y());
    out->z.push_back(far.z());
  }
  if (sums != nullptr) *sums = local;
}

// The algebraic sums alone, for the refinement of the RANSAC sphere on the subsample.
AlgebraicSums MeasureBand(const std::vector<Vector3d>& points, const Sphere& sphere, double band) {
  AlgebraicSums sums;
  const double inv_radius = 1.0 / sphere.radius;
  for (const Vector3d& p : points) {
    const Vector3d d = p - sphere.centre;
    if (std::abs(d.norm() - sphere.radius) < band) sums.Add(d * inv_radius);  // false for NaN
  }
  return sums;
}

// 1.4826 times the median absolute residual of the points within `band` of `sphere`, from at
// most about kScaleSamples points spread over the input (the scale only sets the cut-off, a few
// percent do not matter), at least `floor`. `at(i)` gives point i of `n`.
constexpr std::size_t kScaleSamples = 1024;

template <typename PointAt>
double RobustScale(std::size_t n, PointAt&& at, const Sphere& sphere, double band, double floor,
                   std::vector<double>* buffer) {
  buffer->clear();
  const std::size_t stride = std::max<std::size_t>(1, n / kScaleSamples);
  for (std::size_t i = 0; i < n; i += stride) {
    const double a = std::abs((at(i) - sphere.centre).norm() - sphere.radius);
    if (a < band) buffer->push_back(a);  // false for NaN
  }
  if (buffer->empty()) return floor;
  auto mid = buffer->begin() + static_cast<std::ptrdiff_t>(buffer->size() / 2);
  std::nth_element(buffer->begin(), mid, buffer->end());
  return std::max(floor, kMadToSigma * *mid);
}

// The Tukey-weighted Gauss-Newton normal equations of the residuals e = |p - c| - r at one
// sphere, with the parameters (c, r) and the Jacobian -(u, 1), u the unit vector from c to p.
struct NormalEquations {
  Matrix4d h = Matrix4d::Zero();  // sum w (u, 1)(u, 1)^T
  Vector4d g = Vector4d::Zero();  // sum w e (u, 1)
  double sum_w = 0.0;
  double sum_dpsi = 0.0;  // sum psi'(e), psi(e) = w(e) e
  double sum_psi2 = 0.0;  // sum psi(e)^2
};

// One pass over the candidates, two at a time in packed arithmetic, branch-free (the weight of
// a point beyond the cut-off is zero, not skipped). With d = p - c, a = 1 / |d|, u = a d:
// w u u^T = (w a^2) d d^T and w e u = (w e a) d. The sums are locals: through a pointer the
// compiler would have to assume that they alias the coordinates.
NormalEquations Accumulate(const Candidates& candidates, const Sphere& sphere, double cut) {
  using Pack = Eigen::Array2d;
  const Pack cx = Pack::Constant(sphere.centre.x());
  const Pack cy = Pack::Constant(sphere.centre.y());
  const Pack cz = Pack::Constant(sphere.centre.z());
  const Pack r = Pack::Constant(sphere.radius);
  const Pack one = Pack::Ones();
  const Pack inv_cut2 = Pack::Constant(1.0 / (cut * cut));
  const Pack tiny = Pack::Constant(std::numeric_limits<double>::min());
  Pack hxx = Pack::Zero(), hxy = Pack::Zero(), hxz = Pack::Zero(), hyy = Pack::Zero();
  Pack hyz = Pack::Zero(), hzz = Pack::Zero(), hx = Pack::Zero(), hy = Pack::Zero();
  Pack hz = Pack::Zero(), sw = Pack::Zero(), gx = Pack::Zero(), gy = Pack::Zero();
  Pack gz = Pack::Zero(), ge = Pack::Zero(), spsi2 = Pack::Zero(), sdpsi = Pack::Zero();
  const double* xs = candidates.x.data();
  const double* ys = candidates.y.data();
  const double* zs = candidates.z.data();
  const std::size_t n = candidates.x.size();  // even
  for (std::size_t i = 0; i < n; i += 2) {
    const Pack dx = Eigen::Map<const Pack>(xs + i) - cx;
    const Pack dy = Eigen::Map<const Pack>(ys + i) - cy;
    const Pack dz = Eigen::Map<const Pack>(zs + i) - cz;
    const Pack dist = (dx * dx + dy * dy + dz * dz).sqrt();
    const Pack e = dist - r;
    const Pack t = (one - e * e * inv_cut2).max(Pack::Zero());  // 1 - (e / cut)^2, or 0
    const Pack w = t * t;
    const Pack a = dist.max(tiny).inverse();
    const Pack wa = w * a;
    const Pack waa = wa * a;
    const Pack we = w * e;
    const Pack wea = we * a;
    hxx += waa * dx * dx;
    hxy += waa * dx * dy;
    hxz += waa * dx * dz;
    hyy += waa * dy * dy;
    hyz += waa * dy * dz;
    hzz += waa * dz * dz;
    hx += wa * dx;
    hy += wa * dy;
    hz += wa * dz;
    sw += w;
    gx += wea * dx;
    gy += wea * dy;
    gz += wea * dz;
    ge += we;
    spsi2 += we * we;
    sdpsi += t * (5.0 * t - 4.0);  // psi'(e) = (1 - s)(1 - 5 s), s = (e / cut)^2 = 1 - t
  }
  NormalEquations ne;
  ne.h << hxx.sum(), hxy.sum(), hxz.sum(), hx.sum(),  //
      hxy.sum(), hyy.sum(), hyz.sum(), hy.sum(),      //
      hxz.sum(), hyz.sum(), hzz.sum(), hz.sum(),      //
      hx.sum(), hy.sum(), hz.sum(), sw.sum();
  ne.g << gx.sum(), gy.sum(), gz.sum(), ge.sum();
  ne.sum_w = sw.sum();
  ne.sum_dpsi = sdpsi.sum();
  ne.sum_psi2 = spsi2.sum();
  return ne;
}

// Marks the candidates with a non-zero weight at `sphere` in `mask` (by input index); returns
// their count and the sum of their squared residuals.
std::pair<int, double> MarkInliers(const Candidates& candidates, const Sphere& sphere, double cut,
                                   std::vector<std::uint8_t>* mask) {
  int count = 0;
  double sum_e2 = 0.0;
  for (std::size_t i = 0; i < candidates.size(); ++i) {
    const Vector3d p(candidates.x[i], candidates.y[i], candidates.z[i]);
    const double e = (p - sphere.centre).norm() - sphere.radius;
    if (std::abs(e) < cut) {
      (*mask)[candidates.index[i]] = 1;
      ++count;
      sum_e2 += e * e;
    }
  }
  return {count, sum_e2};
}

SphereFitResult Fail(SphereFitResult r, SphereFitStatus status, std::string message) {
  r.status = status;
  r.failure_message = std::move(message);
  r.converged = false;
  return r;
}

}  // namespace

std::string_view ToString(SphereFitStatus status) {
  switch (status) {
    case SphereFitStatus::kOk:
      return "Ok";
    case SphereFitStatus::kTooFewPoints:
      return "TooFewPoints";
    case SphereFitStatus::kDegenerate:
      return "Degenerate";
    case SphereFitStatus::kNoConsensus:
      return "NoConsensus";
    case SphereFitStatus::kRadiusOutOfRange:
      return "RadiusOutOfRange";
    case SphereFitStatus::kNotConverged:
      return "NotConverged";
  }
  return "Unknown";
}

SphereFitResult FitSphere(const std::vector<Eigen::Vector3d>& points,
                          const SphereFitSettings& settings) {
  CheckSettings(settings);
  const bool fixed_radius = settings.known_radius_mm.has_value();
  SphereFitResult result;

  std::vector<int> finite;
  finite.reserve(points.size());
  for (std::size_t i = 0; i < points.size(); ++i) {
    if (points[i].allFinite()) finite.push_back(static_cast<int>(i));
  }
  if (static_cast<int>(finite.size()) < settings.min_inliers) {
    return Fail(result, SphereFitStatus::kTooFewPoints,
                Str(finite.size()) + " finite points of " + Str(points.size()) +
                    ", fewer than min_inliers = " + Str(settings.min_inliers));
  }

  // 1. Segmentation on a random subsample: a few hundred points rank hypotheses as well as all
  // of them and cost a fraction.
  std::mt19937_64 rng(settings.seed);
  std::vector<Vector3d> sub;
  const auto sub_size = static_cast<std::size_t>(settings.ransac_subsample_size);
  if (finite.size() <= sub_size) {
    sub.reserve(finite.size());
    for (const int i : finite) sub.push_back(points[i]);
  } else {
    sub.reserve(sub_size);
    std::uniform_int_distribution<std::size_t> pick(0, finite.size() - 1);
    for (std::size_t k = 0; k < sub_size; ++k) sub.push_back(points[finite[pick(rng)]]);
  }
  const Consensus consensus = FindConsensus(sub, settings, rng);
  result.ransac_iterations = consensus.iterations;
  if (!consensus.found) {
    if (consensus.degenerate == consensus.iterations) {
      return Fail(result, SphereFitStatus::kDegenerate,
                  "all " + Str(consensus.iterations) +
                      " samples of 4 points were coplanar: the points do not define a sphere");
    }
    return Fail(result, SphereFitStatus::kNoConsensus,
                "no sphere through 4 points had a radius in [" + Str(settings.min_radius_mm) +
                    ", " + Str(settings.max_radius_mm) + "] mm (" + Str(consensus.iterations) +
                    " samples: " + Str(consensus.degenerate) + " coplanar, " +
                    Str(consensus.out_of_range) + " out of the range)");
  }

  // 2. The algebraic fit on the consensus, twice on the subsample (the minimal sphere's band can
  // clip the ball where it is off by a good part of the band), then on all points in the pass
  // that also picks the candidates for the iterations.
  const auto no_consensus = [&](const Sphere& sphere, int count) {
    return Fail(result, SphereFitStatus::kNoConsensus,
                "the best sphere (radius " + Str(sphere.radius) + " mm) has " + Str(count) +
                    " points within inlier_band_mm = " + Str(settings.inlier_band_mm) +
                    ", fewer than min_inliers = " + Str(settings.min_inliers));
  };
  const auto singular = [&](int count) {
    return Fail(
        result, SphereFitStatus::kDegenerate,
        "the " + Str(count) + " consensus points do not define a sphere (algebraic fit singular)");
  };
  Sphere sphere = consensus.sphere;
  // min_inliers among all points is about this many in the subsample.
  const int min_sub_inliers =
      std::max<int>(4, static_cast<int>(std::ceil(static_cast<double>(settings.min_inliers) *
                                                  static_cast<double>(sub.size()) /
                                                  static_cast<double>(finite.size()))));
  for (int round = 0; round < 2; ++round) {
    const AlgebraicSums sums = MeasureBand(sub, sphere, settings.inlier_band_mm);
    if (sums.count < min_sub_inliers) {
      return Fail(result, SphereFitStatus::kNoConsensus,
                  "the best sphere (radius " + Str(sphere.radius) + " mm) has " + Str(sums.count) +
                      " of " + Str(sub.size()) + " subsample points within inlier_band_mm = " +
                      Str(settings.inlier_band_mm) + ", fewer than " + Str(min_sub_inliers));
    }
    if (!SolveAlgebraic(sums, sphere, &sphere)) return singular(sums.count);
    if (!InRadiusRange(sphere.radius, settings)) {
      return Fail(result, SphereFitStatus::kRadiusOutOfRange,
                  "the consensus points fit a sphere of radius " + Str(sphere.radius) +
                      " mm, outside [" + Str(settings.min_radius_mm) + ", " +
                      Str(settings.max_radius_mm) + "] mm");
    }
  }
  std::vector<double> scale_buffer;
  scale_buffer.reserve(kScaleSamples + 1);
  double sigma = RobustScale(
      points.size(), [&](std::size_t i) { return points[i]; }, sphere, settings.inlier_band_mm,
      settings.min_noise_sigma_mm, &scale_buffer);
  Candidates candidates;
  for (std::vector<double>* v : {&candidates.x, &candidates.y, &candidates.z}) {
    v->reserve(points.size() + 1);
  }
  candidates.index.reserve(points.size());
  AlgebraicSums sums;
  SelectCandidates(points, sphere, settings.inlier_band_mm + settings.tukey_c * sigma,
                   settings.inlier_band_mm, &candidates, &sums);
  if (sums.count < settings.min_inliers) return no_consensus(sphere, sums.count);
  const Sphere frame = sphere;
  if (!SolveAlgebraic(sums, frame, &sphere)) return singular(sums.count);
  if (fixed_radius) {
    // Onto the known radius along the direction to the points' centroid: for a cap that keeps
    // its top where it is, which is nearer the answer than keeping the centre.
    const Vector3d centroid =
        frame.centre + frame.radius * Vector3d(sums.x, sums.y, sums.z) / sums.count;
    const Vector3d to_points = centroid - sphere.centre;
    if (to_points.norm() > 1e-3 * sphere.radius) {
      sphere.centre += (sphere.radius - *settings.known_radius_mm) * to_points.normalized();
    }
    sphere.radius = *settings.known_radius_mm;
  }
  const auto candidate_at = [&](std::size_t i) {
    return Vector3d(candidates.x[i], candidates.y[i], candidates.z[i]);
  };

  // 3. Iteratively reweighted Gauss-Newton on the geometric residual, Tukey's biweight.
  NormalEquations ne;
  const int p = fixed_radius ? 3 : 4;
  for (int it = 1; it <= settings.max_iterations; ++it) {
    const double cut = settings.tukey_c * sigma;
    const double moved = (sphere.centre - candidates.anchor.centre).norm() +
                         std::abs(sphere.radius - candidates.anchor.radius);
    if (cut + moved >= candidates.band) {
      SelectCandidates(points, sphere, settings.inlier_band_mm + cut, 0.0, &candidates, nullptr);
    }
    ne = Accumulate(candidates, sphere, cut);
    result.iterations = it;
    Vector4d step = Vector4d::Zero();
    if (fixed_radius) {
      const Eigen::LDLT<Matrix3d> ldlt(ne.h.topLeftCorner<3, 3>());
      if (ldlt.info() != Eigen::Success || !PivotsOk(ldlt.vectorD())) {
        return Fail(result, SphereFitStatus::kDegenerate,
                    "the inliers do not constrain the centre (singular normal equations)");
      }
      step.head<3>() = ldlt.solve(ne.g.head<3>());
    } else {
      const Eigen::LDLT<Matrix4d> ldlt(ne.h);
      if (ldlt.info() != Eigen::Success || !PivotsOk(ldlt.vectorD())) {
        return Fail(result, SphereFitStatus::kDegenerate,
                    "the inliers do not constrain centre and radius (singular normal "
                    "equations; a circle or a small cap?)");
      }
      step = ldlt.solve(ne.g);
    }
    // The reweighting step contracts the error only by a factor 1 - sum psi' / sum w (about 0.2
    // for Gaussian noise); stretched by sum w / sum psi' it is Newton's step wherever residuals
    // do not depend on direction, which converges in two or three steps. Bounded, for the start
    // where many residuals are beyond the biweight's inflection and psi' is small.
    step *= std::clamp(ne.sum_dpsi > 0.0 ? ne.sum_w / ne.sum_dpsi : 1.0, 1.0, kMaxStepStretch);
    sphere.centre += step.head<3>();
    sphere.radius += step[3];
    if (!InRadiusRange(sphere.radius, settings)) break;
    if (it <= kScaleUpdates) {
      sigma = RobustScale(candidates.size(), candidate_at, sphere, settings.inlier_band_mm,
                          settings.min_noise_sigma_mm, &scale_buffer);
    }
    if (step.head<3>().norm() < settings.convergence_tolerance_mm &&
        std::abs(step[3]) < settings.convergence_tolerance_mm) {
      result.converged = true;
      break;
    }
  }

  result.centre_mm = sphere.centre;
  result.radius_mm = sphere.radius;
  result.noise_sigma_mm = sigma;
  if (!InRadiusRange(sphere.radius, settings)) {
    return Fail(result, SphereFitStatus::kRadiusOutOfRange,
                "the fitted radius " + Str(sphere.radius) + " mm is outside [" +
                    Str(settings.min_radius_mm) + ", " + Str(settings.max_radius_mm) + "] mm");
  }
  if (!result.converged) {
    return Fail(result, SphereFitStatus::kNotConverged,
                "not converged in max_iterations = " + Str(settings.max_iterations));
  }

  // The inliers at the converged sphere; the covariance from the last normal equations (taken
  // less than the tolerance away).
  result.inlier_mask.assign(points.size(), 0);
  const auto [inliers, sum_e2] =
      MarkInliers(candidates, sphere, settings.tukey_c * sigma, &result.inlier_mask);
  result.inliers = inliers;
  if (inliers < settings.min_inliers) {
    return Fail(
        result, SphereFitStatus::kNoConsensus,
        Str(inliers) + " final inliers, fewer than min_inliers = " + Str(settings.min_inliers));
  }
  result.rms_residual_mm = std::sqrt(sum_e2 / inliers);
  if (!(ne.sum_dpsi > 0.0)) {
    return Fail(result, SphereFitStatus::kNoConsensus,
                "the inliers' residuals spread over the whole biweight (sum psi' = " +
                    Str(ne.sum_dpsi) + "): clutter, not a sphere");
  }
  // Huber's variance of an M-estimate: with residuals independent of direction its covariance
  // is sum psi^2 / (sum psi')^2 times (sum u u^T)^-1, and sum u u^T = H / mean w.
  const double variance = ne.sum_psi2 * ne.sum_w / (ne.sum_dpsi * ne.sum_dpsi) *
                          static_cast<double>(inliers) / std::max(inliers - p, 1);
  if (fixed_radius) {
    result.centre_covariance_mm2 = variance * ne.h.topLeftCorner<3, 3>().inverse();
  } else {
    const Matrix4d cov = variance * ne.h.inverse();
    result.centre_covariance_mm2 = cov.topLeftCorner<3, 3>();
    result.radius_variance_mm2 = cov(3, 3);
  }
  result.status = SphereFitStatus::kOk;
  return result;
}

}  // namespace cellsrv::calibration
