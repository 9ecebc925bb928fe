// The fine path from a continuous pass's samples; see fine_path.h.

#include "cellsrv/teaching/fine_path.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <sstream>

#include "cellsrv/teaching/coarse_path.h"

namespace cellsrv::teaching {

namespace {

struct Ordered {
  double s = 0.0;
  Eigen::Vector3d p;
  Eigen::Vector3d n;
  std::uint64_t sequence = 0;
};

// Local quadratic fit p(s) = a + b (s - s0) + c (s - s0)^2 with tricube weights over
// |s - s0| < h, each sample's weight times `extra` (robust weights); the value and derivative
// at s0. False with too few samples in the window.
bool LocalFit(const std::vector<Ordered>& v, const std::vector<double>& extra, double s0, double h,
              Eigen::Vector3d* value, Eigen::Vector3d* derivative, Eigen::Vector3d* normal) {
  const auto first = std::lower_bound(v.begin(), v.end(), s0 - h,
                                      [](const Ordered& o, double s) { return o.s < s; });
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Matrix3d B = Eigen::Matrix3d::Zero();  // rows: basis, columns: x y z
  Eigen::Vector3d n_sum = Eigen::Vector3d::Zero();
  int count = 0;
  for (auto it = first; it != v.end() && it->s <= s0 + h; ++it) {
    const double u = (it->s - s0) / h;
    const double t = 1.0 - std::abs(u) * u * u;
    const double w = t * t * t * extra[static_cast<std::size_t>(it - v.begin())];
    if (!(w > 0.0)) continue;
    const Eigen::Vector3d basis(1.0, it->s - s0, (it->s - s0) * (it->s - s0));
    A += w * basis * basis.transpose();
    B += w * basis * it->p.transpose();
    n_sum += w * it->n;
    ++count;
  }
  if (count < 6) return false;
  const Eigen::LDLT<Eigen::Matrix3d> ldlt(A);
  if (ldlt.info() != Eigen::Success) return false;
  const Eigen::Matrix3d C = ldlt.solve(B);
  if (!C.allFinite()) return false;
  *value = C.row(0).transpose();
  *derivative = C.row(1).transpose();
  *normal = n_sum;
  return true;
}

double Median(std::vector<double> x) {
  if (x.empty()) return 0.0;
  const auto mid = x.begin() + static_cast<std::ptrdiff_t>(x.size() / 2);
  std::nth_element(x.begin(), mid, x.end());
  return *mid;
}

std::string Fmt(double v) {
  std::ostringstream s;
  s.precision(4);
  s << v;
  return s.str();
}

}  // namespace

double ArcParameter(const std::vector<Eigen::Vector3d>& polyline, const Eigen::Vector3d& point) {
  double best = std::numeric_limits<double>::infinity();
  double best_s = 0.0;
  double s = 0.0;
  for (std::size_t i = 0; i + 1 < polyline.size(); ++i) {
    const Eigen::Vector3d& a = polyline[i];
    const Eigen::Vector3d d = polyline[i + 1] - a;
    const double length = d.norm();
    const double t =
        length > 0.0 ? std::clamp((point - a).dot(d) / (length * length), 0.0, 1.0) : 0.0;
    const double distance = (a + t * d - point).squaredNorm();
    if (distance < best) {
      best = distance;
      best_s = s + t * length;
    }
    s += length;
  }
  return best_s;
}

namespace {

// One pass: the samples parameterised along `along`, weighed, smoothed and resampled into
// `out`; false with out.failure_message set.
bool Solve(const std::vector<FineSample>& samples, const std::vector<Eigen::Vector3d>& along,
           const FinePathSettings& settings, FinePathResult& out) {
  const auto fail = [&](std::string why) {
    out.ok = false;
    out.failure_message = std::move(why);
    out.poses.clear();
    out.arc_mm.clear();
    return false;
  };
  // The polyline goes on straight past both ends, so samples beyond them (the laser sees a
  // little past the last point) keep parameters of their own instead of piling up on an end.
  std::vector<Eigen::Vector3d> extended;
  extended.reserve(along.size() + 2);
  const double reach = 50.0;
  extended.push_back(along[0] - reach * (along[1] - along[0]).normalized());
  extended.insert(extended.end(), along.begin(), along.end());
  const std::size_t n = along.size();
  extended.push_back(along[n - 1] + reach * (along[n - 1] - along[n - 2]).normalized());
  std::vector<Ordered> v;
  v.reserve(samples.size());
  for (const FineSample& f : samples) {
    v.push_back({ArcParameter(extended, f.position_mm) - reach, f.position_mm,
                 f.normal.normalized(), f.profile_sequence});
  }
  std::sort(v.begin(), v.end(), [](const Ordered& a, const Ordered& b) { return a.s < b.s; });
  const double h = settings.smoothing_mm;

  // Robust weights: residuals from local fits that leave each sample's neighbourhood weighted
  // by the previous round's Tukey weights, twice.
  std::vector<double> weight(v.size(), 1.0);
  std::vector<double> residual(v.size(), 0.0);
  double sigma = settings.min_sigma_mm;
  for (int round = 0; round < 3; ++round) {
    for (std::size_t i = 0; i < v.size(); ++i) {
      Eigen::Vector3d value, derivative, normal;
      residual[i] = LocalFit(v, weight, v[i].s, h, &value, &derivative, &normal)
                        ? (v[i].p - value).norm()
                        : std::numeric_limits<double>::infinity();
    }
    std::vector<double> finite;
    for (double r : residual) {
      if (std::isfinite(r)) finite.push_back(r);
    }
    // A point's distance from a 3D curve has two components: its median is some 1.18 sigma.
    sigma = std::max(settings.min_sigma_mm, Median(finite) / 1.1774);
    const double limit = settings.outlier_sigmas * sigma;
    for (std::size_t i = 0; i < v.size(); ++i) {
      const double u = residual[i] / limit;
      weight[i] = u < 1.0 ? (1.0 - u * u) * (1.0 - u * u) : 0.0;
    }
  }
  out.robust_sigma_mm = sigma;
  const double limit = settings.outlier_sigmas * sigma;
  std::vector<double> inlier(v.size(), 0.0);
  double previous = std::numeric_limits<double>::quiet_NaN();
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (!(residual[i] <= limit)) {
      ++out.outliers;
      out.outlier_sequences.push_back(v[i].sequence);
      continue;
    }
    inlier[i] = 1.0;
    ++out.inliers;
    if (std::isfinite(previous)) {
      out.largest_gap_mm = std::max(out.largest_gap_mm, v[i].s - previous);
    }
    previous = v[i].s;
  }
  std::sort(out.outlier_sequences.begin(), out.outlier_sequences.end());
  if (out.inliers < settings.min_samples) {
    return fail(std::to_string(out.inliers) + " inlier samples of " + std::to_string(out.samples) +
                ", fewer than " + std::to_string(settings.min_samples));
  }
  if (out.largest_gap_mm > settings.max_gap_mm) {
    return fail("a stretch of " + Fmt(out.largest_gap_mm) +
                " mm of the path has no sample (limit " + Fmt(settings.max_gap_mm) +
                " mm): the feature was lost on the way");
  }

  // Residuals of the inliers from the smoothed curve.
  double sum = 0.0;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (inlier[i] == 0.0) continue;
    Eigen::Vector3d value, derivative, normal;
    if (!LocalFit(v, inlier, v[i].s, h, &value, &derivative, &normal)) continue;
    const double r = (v[i].p - value).norm();
    sum += r * r;
    out.max_residual_mm = std::max(out.max_residual_mm, r);
  }
  out.rms_residual_mm = std::sqrt(sum / out.inliers);

  // Resampled from the first inlier's parameter to the last's.
  double first_s = 0.0, last_s = 0.0;
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (inlier[i] != 0.0) {
      first_s = v[i].s;
      break;
    }
  }
  for (std::size_t i = v.size(); i-- > 0;) {
    if (inlier[i] != 0.0) {
      last_s = v[i].s;
      break;
    }
  }
  const int count = static_cast<int>(std::floor((last_s - first_s) / settings.spacing_mm)) + 1;
  for (int k = 0; k < count; ++k) {
    const double s = first_s + k * settings.spacing_mm;
    // Near the ends the window is one-sided and a derivative (the tangent) from it is noisy:
    // the orientation is taken from a window widening towards the ends. Inside, the narrow one
    // follows a bend's start, where the curvature jumps, without lagging.
    const double to_end = std::min(s - first_s, last_s - s);
    const double h_orientation = std::clamp(settings.orientation_smoothing_mm - to_end, h,
                                            settings.orientation_smoothing_mm);
    Eigen::Vector3d value, derivative, normal, unused, unused_normal;
    if (!LocalFit(v, inlier, s, h, &value, &unused, &unused_normal) ||
        !LocalFit(v, inlier, s, h_orientation, &unused, &derivative, &normal) ||
        !(derivative.norm() > 1e-9) || !(normal.norm() > 1e-9)) {
      return fail("the path cannot be smoothed at " + Fmt(s) + " mm");
    }
    out.poses.push_back(FeatureFrame(value, derivative.normalized(), normal.normalized()));
    out.arc_mm.push_back(s);
    if (k > 0) {
      out.length_mm += (out.poses[static_cast<std::size_t>(k)].translation() -
                        out.poses[static_cast<std::size_t>(k - 1)].translation())
                           .norm();
    }
  }
  return true;
}

}  // namespace

FinePathResult BuildFinePath(const std::vector<FineSample>& samples,
                             const std::vector<Eigen::Vector3d>& coarse,
                             const FinePathSettings& settings) {
  FinePathResult out;
  out.samples = static_cast<int>(samples.size());
  const auto fail = [&](std::string why) {
    out.ok = false;
    out.failure_message = std::move(why);
    out.poses.clear();
    out.arc_mm.clear();
    return out;
  };
  if (!(settings.spacing_mm > 0.01 && settings.spacing_mm <= 50.0) ||
      !(settings.smoothing_mm > settings.spacing_mm && settings.smoothing_mm <= 50.0) ||
      !(settings.orientation_smoothing_mm >= settings.smoothing_mm &&
        settings.orientation_smoothing_mm <= 100.0) ||
      !(settings.outlier_sigmas > 0.0) || !(settings.min_sigma_mm > 0.0) ||
      !(settings.max_gap_mm > 0.0) || settings.min_samples < 6) {
    return fail("FinePathSettings out of range");
  }
  if (coarse.size() < 2) return fail("the coarse path needs two points or more");
  for (const auto& c : coarse) {
    if (!c.allFinite()) return fail("the coarse path has a point that is not finite");
  }
  if (out.samples < settings.min_samples) {
    return fail(std::to_string(out.samples) + " samples, fewer than " +
                std::to_string(settings.min_samples));
  }
  for (const FineSample& f : samples) {
    if (!f.position_mm.allFinite() || !f.normal.allFinite() || !(f.normal.norm() > 0.0)) {
      return fail("sample of profile " + std::to_string(f.profile_sequence) + " is not finite");
    }
  }
  // Parameterised along the coarse path first; its chords cut the bends, so the samples are
  // parameterised again along the first result, which follows them.
  std::vector<Eigen::Vector3d> along = coarse;
  for (int pass = 0; pass < 2; ++pass) {
    out = FinePathResult{};
    out.samples = static_cast<int>(samples.size());
    if (!Solve(samples, along, settings, out)) return out;
    along.clear();
    for (const auto& pose : out.poses) along.push_back(pose.translation());
    if (along.size() < 2) return fail("the path is shorter than its spacing");
  }
  out.ok = true;
  return out;
}

}  // namespace cellsrv::teaching
