#include "cellsrv/vision/overhead_calibration.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/QR>
#include <Eigen/SVD>
#include <opencv2/imgproc.hpp>

#include "cellsrv/drivers/units.h"

namespace cellsrv::vision {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string Fmt(double value, int precision = 3) {
  std::ostringstream out;
  out.setf(std::ios::fixed);
  out.precision(precision);
  out << value;
  return out.str();
}

std::string FmtPixel(const Eigen::Vector2d& p) {
  return "(" + Fmt(p.x()) + ", " + Fmt(p.y()) + ")";
}

// ---------------------------------------------------------------------------------------------
// Detector helpers.

// A straight edge fitted to sub-pixel edge points: total least squares.
struct LineFit {
  Eigen::Vector2d point = Eigen::Vector2d::Zero();       // centroid of the points
  Eigen::Vector2d direction = Eigen::Vector2d::UnitX();  // unit
  double rms = 0.0;
  double spread = 0.0;  // RMS extent of the points along the line
  int count = 0;
};

LineFit FitLine(const std::vector<Eigen::Vector2d>& points) {
  LineFit fit;
  fit.count = static_cast<int>(points.size());
  if (points.size() < 2) return fit;
  for (const auto& p : points) fit.point += p;
  fit.point /= static_cast<double>(points.size());
  Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
  for (const auto& p : points) scatter += (p - fit.point) * (p - fit.point).transpose();
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(scatter);
  fit.direction = eig.eigenvectors().col(1);
  const double n = static_cast<double>(points.size());
  fit.rms = std::sqrt(std::max(0.0, eig.eigenvalues()(0)) / n);
  fit.spread = std::sqrt(std::max(0.0, eig.eigenvalues()(1)) / n);
  return fit;
}

// Fits, drops the points further than max(min_px, 3 rms) from the line, fits again.
LineFit FitLineRobust(std::vector<Eigen::Vector2d>& points, double min_px) {
  LineFit fit = FitLine(points);
  if (fit.count < 3) return fit;
  const Eigen::Vector2d normal(-fit.direction.y(), fit.direction.x());
  const double limit = std::max(min_px, 3.0 * fit.rms);
  std::erase_if(points, [&](const Eigen::Vector2d& p) {
    return std::abs(normal.dot(p - fit.point)) > limit;
  });
  return FitLine(points);
}

// Perpendicular distance uncertainty of a fitted line at a point `along` from its centroid.
double LineSigmaAt(const LineFit& fit, double along) {
  if (fit.count < 2) return std::numeric_limits<double>::infinity();
  const double n = fit.count;
  const double offset = fit.rms / std::sqrt(n);
  const double angle = fit.spread > 0.0 ? fit.rms / (fit.spread * std::sqrt(n)) : 1e9;
  return std::hypot(offset, along * angle);
}

// Sub-pixel edge points of `diff` (the tool's contrast, positive inside the tool): a pixel whose
// gradient magnitude is a maximum along the image axis nearest to the gradient's direction,
// moved by the parabola through the magnitudes of its two neighbours on that axis (the axis, not
// the gradient's direction, keeps the neighbours on pixels: no interpolation error). Within
// `roi` (pixels), with magnitude at least `min_magnitude`.
struct EdgePoint {
  Eigen::Vector2d p;
  Eigen::Vector2d gradient;
};

std::vector<EdgePoint> SubPixelEdges(const cv::Mat& diff, const cv::Rect& roi,
                                     double min_magnitude) {
  std::vector<EdgePoint> edges;
  const cv::Rect inner = roi & cv::Rect(2, 2, diff.cols - 4, diff.rows - 4);
  if (inner.width <= 0 || inner.height <= 0) return edges;
  auto at = [&](int v, int u) { return static_cast<double>(diff.at<float>(v, u)); };
  auto gradient = [&](int v, int u) {
    return Eigen::Vector2d(0.5 * (at(v, u + 1) - at(v, u - 1)),
                           0.5 * (at(v + 1, u) - at(v - 1, u)));
  };
  for (int v = inner.y; v < inner.y + inner.height; ++v) {
    for (int u = inner.x; u < inner.x + inner.width; ++u) {
      const Eigen::Vector2d g = gradient(v, u);
      const double m = g.norm();
      if (m < min_magnitude) continue;
      const bool horizontal = std::abs(g.x()) >= std::abs(g.y());
      const int du = horizontal ? 1 : 0, dv = horizontal ? 0 : 1;
      const double m_minus = gradient(v - dv, u - du).norm();
      const double m_plus = gradient(v + dv, u + du).norm();
      // Strict on one side so that a flat top of two equal pixels yields one point.
      if (!(m > m_minus && m >= m_plus)) continue;
      const double curvature = m_minus - 2.0 * m + m_plus;
      if (!(curvature < 0.0)) continue;
      const double offset = 0.5 * (m_minus - m_plus) / curvature;
      edges.push_back({Eigen::Vector2d(u + offset * du, v + offset * dv), g});
    }
  }
  return edges;
}

// The covariance of a detected tip: the fits' sigmas, inflated to what the mock cell's images
// show (the across-axis figure misses the outline's sub-pixel systematics, the along-axis one
// the cone's correlated cross-sections), with floors.
Eigen::Matrix2d DetectionCovariance(const OverheadTipDetection& d) {
  const double along = std::max(0.6, 1.5 * d.sigma_along_px);
  const double across = std::max(0.1, 2.0 * d.sigma_across_px);
  const Eigen::Vector2d a = d.axis_direction, n(-a.y(), a.x());
  return along * along * a * a.transpose() + across * across * n * n.transpose();
}

// ---------------------------------------------------------------------------------------------
// Camera model helpers.

struct Intrinsics {
  double fx, fy, cx, cy, k1, k2;
};

// Whether r (1 + k1 r^2 + k2 r^4) increases on [0, r]: 1 + 3 k1 q + 5 k2 q^2 > 0 for q in
// [0, r^2].
bool DistortionMonotonic(double k1, double k2, double q_max) {
  auto derivative = [&](double q) { return 1.0 + 3.0 * k1 * q + 5.0 * k2 * q * q; };
  if (!(derivative(q_max) > 0.0)) return false;
  if (k2 > 0.0) {
    const double vertex = -3.0 * k1 / (10.0 * k2);
    if (vertex > 0.0 && vertex < q_max && !(derivative(vertex) > 0.0)) return false;
  }
  return true;
}

// Normalised undistorted image coordinates of a pixel; nullopt beyond the monotonic range.
std::optional<Eigen::Vector2d> Undistort(const Intrinsics& k, const Eigen::Vector2d& pixel) {
  if (!pixel.allFinite()) return std::nullopt;
  const Eigen::Vector2d d((pixel.x() - k.cx) / k.fx, (pixel.y() - k.cy) / k.fy);
  const double rd = d.norm();
  if (rd == 0.0) return d;
  double r = rd;
  bool converged = false;
  for (int i = 0; i < 50; ++i) {
    const double r2 = r * r;
    const double g = r * (1.0 + r2 * (k.k1 + r2 * k.k2)) - rd;
    const double dg = 1.0 + r2 * (3.0 * k.k1 + 5.0 * k.k2 * r2);
    if (!(dg > 0.0)) return std::nullopt;
    const double step = g / dg;
    r -= step;
    if (!(r > 0.0) || !std::isfinite(r)) return std::nullopt;
    if (std::abs(step) < 1e-15 * std::max(1.0, r)) {
      converged = true;
      break;
    }
  }
  if (!converged || !DistortionMonotonic(k.k1, k.k2, r * r)) return std::nullopt;
  return d * (r / rd);
}

Eigen::Vector2d Distort(const Intrinsics& k, const Eigen::Vector2d& x) {
  const double r2 = x.squaredNorm();
  const double f = 1.0 + r2 * (k.k1 + r2 * k.k2);
  return Eigen::Vector2d(k.fx * x.x() * f + k.cx, k.fy * x.y() * f + k.cy);
}

Intrinsics IntrinsicsOf(const OverheadCameraModel& m) {
  return {m.fx, m.fy, m.cx, m.cy, m.k1, m.k2};
}

// ---------------------------------------------------------------------------------------------
// Serialisation helpers.

constexpr std::array<std::uint8_t, 4> kMagic = {'O', 'V', 'C', 'M'};
constexpr std::uint32_t kVersion = 1;
constexpr std::size_t kNumDoubles = 19;  // fx fy cx cy k1 k2, R row by row, t, table
constexpr std::size_t kBlobSize = 4 + 4 + 4 + 4 + kNumDoubles * 8 + 4;

std::uint32_t Fnv1a(std::span<const std::uint8_t> bytes) {
  std::uint32_t hash = 2166136261u;
  for (const std::uint8_t b : bytes) {
    hash ^= b;
    hash *= 16777619u;
  }
  return hash;
}

void PutU32(std::vector<std::uint8_t>& out, std::uint32_t value) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<std::uint8_t>(value >> (8 * i)));
}
void PutU64(std::vector<std::uint8_t>& out, std::uint64_t value) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<std::uint8_t>(value >> (8 * i)));
}
std::uint32_t GetU32(std::span<const std::uint8_t> in, std::size_t at) {
  std::uint32_t value = 0;
  for (int i = 0; i < 4; ++i) value |= static_cast<std::uint32_t>(in[at + i]) << (8 * i);
  return value;
}
std::uint64_t GetU64(std::span<const std::uint8_t> in, std::size_t at) {
  std::uint64_t value = 0;
  for (int i = 0; i < 8; ++i) value |= static_cast<std::uint64_t>(in[at + i]) << (8 * i);
  return value;
}

// ---------------------------------------------------------------------------------------------
// Fit helpers.

Eigen::Matrix3d Skew(const Eigen::Vector3d& w) {
  Eigen::Matrix3d S;
  S << 0, -w.z(), w.y(), w.z(), 0, -w.x(), -w.y(), w.x(), 0;
  return S;
}

Eigen::Matrix3d ExpSo3(const Eigen::Vector3d& w) {
  const double angle = w.norm();
  if (angle < 1e-12) return Eigen::Matrix3d::Identity() + Skew(w);
  return Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
}

// The full parameter set of the refinement; the settings choose which of them move.
struct CameraParams {
  Intrinsics k;
  Eigen::Matrix3d R;  // R_camera_base
  Eigen::Vector3d t;  // t_camera_base
};

// Which parameters move: indices into the active vector, -1 for fixed ones. Full order:
// fx fy cx cy k1 k2 w1 w2 w3 t1 t2 t3 (w: a rotation increment applied on the left of R).
struct ParamLayout {
  std::array<int, 12> active_index{};
  int size = 0;

  ParamLayout(bool square_pixels, bool fit_k2) {
    int next = 0;
    for (int i = 0; i < 12; ++i) {
      if (i == 1 && square_pixels) {
        active_index[i] = active_index[0];  // fy moves with fx
        continue;
      }
      if (i == 5 && !fit_k2) {
        active_index[i] = -1;
        continue;
      }
      active_index[i] = next++;
    }
    size = next;
  }
};

CameraParams Apply(const CameraParams& p, const ParamLayout& layout, const Eigen::VectorXd& d) {
  auto delta = [&](int i) { return layout.active_index[i] < 0 ? 0.0 : d(layout.active_index[i]); };
  CameraParams q = p;
  q.k.fx += delta(0);
  q.k.fy += delta(1);
  q.k.cx += delta(2);
  q.k.cy += delta(3);
  q.k.k1 += delta(4);
  q.k.k2 += delta(5);
  q.R = ExpSo3(Eigen::Vector3d(delta(6), delta(7), delta(8))) * p.R;
  q.t += Eigen::Vector3d(delta(9), delta(10), delta(11));
  return q;
}

// d(pixel)/d(point in the camera frame) at `pc` [px/mm].
Eigen::Matrix<double, 2, 3> PixelByCameraPoint(const Intrinsics& k, const Eigen::Vector3d& pc) {
  const double iz = 1.0 / pc.z();
  const double x = pc.x() * iz, y = pc.y() * iz;
  const double r2 = x * x + y * y;
  const double f = 1.0 + r2 * (k.k1 + r2 * k.k2);
  const double df_dr2 = k.k1 + 2.0 * k.k2 * r2;
  Eigen::Matrix2d d_dxy;
  d_dxy << k.fx * (f + 2.0 * x * x * df_dr2), k.fx * 2.0 * x * y * df_dr2,
      k.fy * 2.0 * x * y * df_dr2, k.fy * (f + 2.0 * y * y * df_dr2);
  Eigen::Matrix<double, 2, 3> dxy_dpc;
  dxy_dpc << iz, 0.0, -x * iz, 0.0, iz, -y * iz;
  return d_dxy * dxy_dpc;
}

// The pixel of a base point, and (when J is given) its Jacobian with respect to the 12 full
// parameters. nullopt behind the camera.
std::optional<Eigen::Vector2d> ProjectWithJacobian(const CameraParams& p, const Eigen::Vector3d& X,
                                                   Eigen::Matrix<double, 2, 12>* J) {
  const Eigen::Vector3d rotated = p.R * X;
  const Eigen::Vector3d pc = rotated + p.t;
  if (!(pc.z() > 1e-9)) return std::nullopt;
  const double x = pc.x() / pc.z(), y = pc.y() / pc.z();
  const double r2 = x * x + y * y;
  const double f = 1.0 + r2 * (p.k.k1 + r2 * p.k.k2);
  const Eigen::Vector2d pixel(p.k.fx * x * f + p.k.cx, p.k.fy * y * f + p.k.cy);
  if (J != nullptr) {
    J->setZero();
    (*J)(0, 0) = x * f;
    (*J)(1, 1) = y * f;
    (*J)(0, 2) = 1.0;
    (*J)(1, 3) = 1.0;
    (*J)(0, 4) = p.k.fx * x * r2;
    (*J)(1, 4) = p.k.fy * y * r2;
    (*J)(0, 5) = p.k.fx * x * r2 * r2;
    (*J)(1, 5) = p.k.fy * y * r2 * r2;
    const Eigen::Matrix<double, 2, 3> d_dpc = PixelByCameraPoint(p.k, pc);
    J->block<2, 3>(0, 6) = -d_dpc * Skew(rotated);  // d(exp(w) R X)/dw = -[R X]x
    J->block<2, 3>(0, 9) = d_dpc;
  }
  return pixel;
}

// d(pixel)/d(point in base) [px/mm].
Eigen::Matrix<double, 2, 3> PointJacobian(const CameraParams& p, const Eigen::Vector3d& X) {
  return PixelByCameraPoint(p.k, p.R * X + p.t) * p.R;
}

// Maps a residual with covariance C to one of unit covariance: L' with C^-1 = L L'. nullopt
// unless C is symmetric positive definite.
std::optional<Eigen::Matrix2d> Whitening(const Eigen::Matrix2d& C) {
  if (!C.allFinite() || std::abs(C(0, 1) - C(1, 0)) > 1e-9 * C.norm() || !(C(0, 0) > 0.0) ||
      !(C.determinant() > 0.0)) {
    return std::nullopt;
  }
  const Eigen::LLT<Eigen::Matrix2d> info(C.inverse());
  if (info.info() != Eigen::Success) return std::nullopt;
  return Eigen::Matrix2d(info.matrixL().transpose());
}

struct RoundResult {
  CameraParams params;
  bool converged = false;
  int iterations = 0;
  bool behind = false;  // a point fell behind the camera
};

// Levenberg-Marquardt (the damping scaled by the normal matrix's diagonal, for parameters of
// very different sizes) on the residuals of the observations marked in `use`, each whitened
// by `whiten[i]` (to unit covariance).
RoundResult Refine(const CameraParams& start, const std::vector<OverheadObservation>& obs,
                   const std::vector<Eigen::Matrix2d>& whiten, const std::vector<bool>& use,
                   const ParamLayout& layout, const OverheadFitSettings& settings) {
  RoundResult out{start, false, 0, false};
  auto cost_of = [&](const CameraParams& p, double* cost) {
    double sum = 0.0;
    for (std::size_t i = 0; i < obs.size(); ++i) {
      if (!use[i]) continue;
      const auto pixel = ProjectWithJacobian(p, obs[i].point_base, nullptr);
      if (!pixel) return false;
      sum += (whiten[i] * (obs[i].pixel - *pixel)).squaredNorm();
    }
    *cost = sum;
    return true;
  };
  double cost = 0.0;
  if (!cost_of(out.params, &cost)) {
    out.behind = true;
    return out;
  }
  double lambda = 1e-3;
  const int n = layout.size;
  for (int iteration = 0; iteration < settings.max_iterations; ++iteration) {
    ++out.iterations;
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n, n);
    Eigen::VectorXd g = Eigen::VectorXd::Zero(n);
    Eigen::Matrix<double, 2, 12> J_full;
    Eigen::MatrixXd J(2, n);
    for (std::size_t i = 0; i < obs.size(); ++i) {
      if (!use[i]) continue;
      const auto pixel = ProjectWithJacobian(out.params, obs[i].point_base, &J_full);
      if (!pixel) {
        out.behind = true;
        return out;
      }
      J.setZero();
      const Eigen::Matrix<double, 2, 12> J_white = whiten[i] * J_full;
      for (int c = 0; c < 12; ++c) {
        if (layout.active_index[c] >= 0) J.col(layout.active_index[c]) += J_white.col(c);
      }
      const Eigen::Vector2d r = whiten[i] * (obs[i].pixel - *pixel);
      H += J.transpose() * J;
      g += J.transpose() * r;  // the residual's Jacobian is -J: the step solves H d = g
    }
    bool improved = false;
    while (lambda < 1e12) {
      Eigen::MatrixXd A = H;
      for (int d = 0; d < n; ++d) A(d, d) += lambda * std::max(H(d, d), 1e-12);
      const Eigen::VectorXd step = A.ldlt().solve(g);
      if (!step.allFinite()) {
        lambda *= 10.0;
        continue;
      }
      const CameraParams candidate = Apply(out.params, layout, step);
      double candidate_cost = 0.0;
      if (cost_of(candidate, &candidate_cost) && candidate_cost < cost) {
        const double decrease = (cost - candidate_cost) / std::max(cost, 1e-300);
        out.params = candidate;
        cost = candidate_cost;
        lambda = std::max(lambda / 10.0, 1e-12);
        improved = true;
        if (decrease < settings.relative_tolerance) out.converged = true;
        break;
      }
      lambda *= 10.0;
    }
    // No step lowers the cost any more: at the minimum to machine precision.
    if (!improved) out.converged = true;
    if (out.converged) break;
  }
  return out;
}

// M = K R with K upper triangular (positive diagonal) and R a rotation: RQ by a QR of the
// row-reversed transpose.
void DecomposeRq(const Eigen::Matrix3d& M, Eigen::Matrix3d* K, Eigen::Matrix3d* R) {
  Eigen::Matrix3d P;
  P << 0, 0, 1, 0, 1, 0, 1, 0, 0;
  const Eigen::Matrix3d A = (P * M).transpose();
  const Eigen::HouseholderQR<Eigen::Matrix3d> qr(A);
  const Eigen::Matrix3d Q = qr.householderQ();
  const Eigen::Matrix3d U = qr.matrixQR().triangularView<Eigen::Upper>();
  *K = P * U.transpose() * P;
  *R = P * Q.transpose();
  // Make the diagonal of K positive (K D, D R with D = D^-1 a sign matrix).
  Eigen::Matrix3d D = Eigen::Matrix3d::Identity();
  for (int i = 0; i < 3; ++i) {
    if ((*K)(i, i) < 0.0) D(i, i) = -1.0;
  }
  *K = *K * D;
  *R = D * *R;
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// Detector.

const char* ToString(OverheadTipFailure failure) {
  switch (failure) {
    case OverheadTipFailure::kNone:
      return "NONE";
    case OverheadTipFailure::kInvalidImage:
      return "INVALID_IMAGE";
    case OverheadTipFailure::kNoTool:
      return "NO_TOOL";
    case OverheadTipFailure::kAmbiguous:
      return "AMBIGUOUS";
    case OverheadTipFailure::kAtImageBorder:
      return "AT_IMAGE_BORDER";
    case OverheadTipFailure::kNoApex:
      return "NO_APEX";
    case OverheadTipFailure::kTooFewEdgePoints:
      return "TOO_FEW_EDGE_POINTS";
    case OverheadTipFailure::kPoorEdgeFit:
      return "POOR_EDGE_FIT";
    case OverheadTipFailure::kNotIsolated:
      return "NOT_ISOLATED";
  }
  return "UNKNOWN";
}

OverheadTipDetection DetectOverheadTip(const cv::Mat& image, const cv::Mat& background,
                                       const OverheadTipDetectorSettings& settings) {
  const OverheadTipDetectorSettings& cfg = settings;
  if (!(cfg.segmentation_sigma_px >= 0.0) || !(cfg.min_contrast > 0.0) ||
      !(cfg.edge_sigma_px >= 0.0) || !(cfg.min_edge_gradient > 0.0) ||
      !(cfg.surround_contrast > 0.0) || cfg.min_area_px < 1 || cfg.max_area_px < cfg.min_area_px ||
      !(cfg.max_shadow_ratio >= 0.0) || !(cfg.min_elongation > 1.0) ||
      !(cfg.station_step_px > 0.0) || !(cfg.cone_join_margin_px >= 0.0) ||
      !(cfg.apex_margin_px >= 0.0) || cfg.min_outline_points < 2 || !(cfg.min_cone_ratio > 0.0) ||
      !(cfg.max_cone_ratio > cfg.min_cone_ratio) || !(cfg.max_sigma_along_px > 0.0) ||
      !(cfg.max_surround_fraction >= 0.0) || cfg.border_margin_px < 0) {
    throw std::invalid_argument(
        "DetectOverheadTip: settings out of range (sigmas and margins >= 0, thresholds and "
        "steps > 0, min <= max)");
  }
  OverheadTipDetection out;
  auto fail = [&](OverheadTipFailure failure, std::string message) {
    out.failure = failure;
    out.message = std::move(message);
    return out;
  };
  if (image.empty() || image.type() != CV_8UC1 || background.type() != CV_8UC1 ||
      image.size() != background.size()) {
    return fail(OverheadTipFailure::kInvalidImage,
                "need two CV_8UC1 images of one size, got " + std::to_string(image.cols) + "x" +
                    std::to_string(image.rows) + " type " + std::to_string(image.type()) + " and " +
                    std::to_string(background.cols) + "x" + std::to_string(background.rows) +
                    " type " + std::to_string(background.type()));
  }
  if (image.cols < 16 || image.rows < 16) {
    return fail(OverheadTipFailure::kInvalidImage, "image smaller than 16x16");
  }

  // The tool's contrast: positive where the image is darker than the background.
  cv::Mat image_f, background_f, diff;
  image.convertTo(image_f, CV_32F);
  background.convertTo(background_f, CV_32F);
  cv::subtract(background_f, image_f, diff);

  // The changed regions, from the smoothed |difference|.
  cv::Mat changed;
  cv::absdiff(image_f, background_f, changed);
  if (settings.segmentation_sigma_px > 0.0) {
    cv::GaussianBlur(changed, changed, cv::Size(0, 0), settings.segmentation_sigma_px);
  }
  cv::Mat mask;
  cv::compare(changed, settings.min_contrast, mask, cv::CMP_GT);
  // The opening removes thin rings the blur leaves round a shadow and specks of noise.
  cv::morphologyEx(mask, mask, cv::MORPH_OPEN,
                   cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(5, 5)));
  // Shadow pixels are lit by the ambient share only, a fixed small fraction of the background.
  cv::Mat ratio;
  cv::divide(image_f, cv::max(background_f, 1.0), ratio);
  cv::Mat labels, stats, centroids;
  const int count = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);

  struct Candidate {
    int label;
    cv::Rect box;
    int area;
  };
  std::vector<Candidate> tools;
  int sized = 0, shadows = 0;
  for (int label = 1; label < count; ++label) {
    const int area = stats.at<int>(label, cv::CC_STAT_AREA);
    if (area < settings.min_area_px || area > settings.max_area_px) continue;
    ++sized;
    const cv::Rect box(
        stats.at<int>(label, cv::CC_STAT_LEFT), stats.at<int>(label, cv::CC_STAT_TOP),
        stats.at<int>(label, cv::CC_STAT_WIDTH), stats.at<int>(label, cv::CC_STAT_HEIGHT));
    std::vector<float> ratios;
    ratios.reserve(static_cast<std::size_t>(area));
    for (int v = box.y; v < box.y + box.height; ++v) {
      for (int u = box.x; u < box.x + box.width; ++u) {
        if (labels.at<int>(v, u) == label) ratios.push_back(ratio.at<float>(v, u));
      }
    }
    std::nth_element(ratios.begin(),
                     ratios.begin() + static_cast<std::ptrdiff_t>(ratios.size() / 2), ratios.end());
    const double median_ratio = ratios[ratios.size() / 2];
    if (median_ratio < settings.max_shadow_ratio) {
      ++shadows;
      continue;
    }
    tools.push_back({label, box, area});
  }
  if (tools.empty()) {
    return fail(OverheadTipFailure::kNoTool,
                "no tool-like region: " + std::to_string(count - 1) + " changed regions, " +
                    std::to_string(sized) + " of the tool's size (" +
                    std::to_string(settings.min_area_px) + " to " +
                    std::to_string(settings.max_area_px) + " px), " + std::to_string(shadows) +
                    " of them shadows (median image / background below " +
                    Fmt(settings.max_shadow_ratio, 2) + ")");
  }
  // The largest region; another of comparable size is a second tool-like thing.
  std::sort(tools.begin(), tools.end(),
            [](const Candidate& a, const Candidate& b) { return a.area > b.area; });
  if (tools.size() > 1 && tools[1].area > 0.3 * tools[0].area) {
    std::string where;
    for (const Candidate& c : tools) {
      where += " (" + std::to_string(c.box.x + c.box.width / 2) + ", " +
               std::to_string(c.box.y + c.box.height / 2) + ") area " + std::to_string(c.area) +
               ";";
    }
    return fail(OverheadTipFailure::kAmbiguous,
                std::to_string(tools.size()) + " tool-like regions:" + where);
  }
  const Candidate& tool = tools.front();
  out.area_px = tool.area;
  const int margin = settings.border_margin_px;
  if (tool.box.x < margin || tool.box.y < margin ||
      tool.box.x + tool.box.width > image.cols - margin ||
      tool.box.y + tool.box.height > image.rows - margin) {
    return fail(OverheadTipFailure::kAtImageBorder,
                "the tool's region touches the image border (box at " + std::to_string(tool.box.x) +
                    ", " + std::to_string(tool.box.y) + " size " + std::to_string(tool.box.width) +
                    "x" + std::to_string(tool.box.height) + ")");
  }

  // Principal axes of the region.
  std::vector<Eigen::Vector2d> pixels;
  pixels.reserve(static_cast<std::size_t>(tool.area));
  for (int v = tool.box.y; v < tool.box.y + tool.box.height; ++v) {
    for (int u = tool.box.x; u < tool.box.x + tool.box.width; ++u) {
      if (labels.at<int>(v, u) == tool.label) pixels.emplace_back(u, v);
    }
  }
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  for (const auto& p : pixels) centre += p;
  centre /= static_cast<double>(pixels.size());
  Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
  for (const auto& p : pixels) cov += (p - centre) * (p - centre).transpose();
  cov /= static_cast<double>(pixels.size());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov);
  const double elongation = std::sqrt(eig.eigenvalues()(1) / std::max(eig.eigenvalues()(0), 1e-9));
  if (elongation < settings.min_elongation) {
    return fail(OverheadTipFailure::kNoApex,
                "the tool's region is not elongated (length/width " + Fmt(elongation, 2) + " < " +
                    Fmt(settings.min_elongation, 2) + "): seen end-on?");
  }
  Eigen::Vector2d axis = eig.eigenvectors().col(1).normalized();

  // Width profile along the axis, per 1 px station.
  double s_min = 1e300, s_max = -1e300;
  for (const auto& p : pixels) {
    const double s = axis.dot(p - centre);
    s_min = std::min(s_min, s);
    s_max = std::max(s_max, s);
  }
  const int bins = static_cast<int>(std::floor(s_max - s_min)) + 1;
  std::vector<double> t_lo(bins, 1e300), t_hi(bins, -1e300);
  const Eigen::Vector2d across(-axis.y(), axis.x());
  for (const auto& p : pixels) {
    const int b =
        std::clamp(static_cast<int>(std::floor(axis.dot(p - centre) - s_min)), 0, bins - 1);
    const double t = across.dot(p - centre);
    t_lo[b] = std::min(t_lo[b], t);
    t_hi[b] = std::max(t_hi[b], t);
  }
  std::vector<double> width(bins, 0.0);
  for (int b = 0; b < bins; ++b) width[b] = t_hi[b] >= t_lo[b] ? t_hi[b] - t_lo[b] + 1.0 : 0.0;
  std::vector<double> middle(width.begin() + bins / 4,
                             width.begin() + std::max(bins / 4 + 1, 3 * bins / 4));
  std::nth_element(middle.begin(), middle.begin() + static_cast<std::ptrdiff_t>(middle.size() / 2),
                   middle.end());
  const double region_width = middle[middle.size() / 2];
  // The apex end tapers over the cone; the shaft's far end is a short rounded cap.
  auto taper = [&](bool from_low) {
    for (int k = 0; k < bins; ++k) {
      const int b = from_low ? k : bins - 1 - k;
      if (width[b] >= 0.8 * region_width) return k;
    }
    return bins;
  };
  const int taper_low = taper(true), taper_high = taper(false);
  if (std::max(taper_low, taper_high) < 3 || std::abs(taper_low - taper_high) < 2) {
    return fail(OverheadTipFailure::kNoApex,
                "neither end of the tool's region tapers to a point (tapers " +
                    std::to_string(taper_low) + " and " + std::to_string(taper_high) + " px)");
  }
  if (taper_low > taper_high) axis = -axis;  // the axis points to the apex
  const Eigen::Vector2d normal(-axis.y(), axis.x());
  const double s_end = taper_low > taper_high ? -s_min : s_max;  // coarse apex, along `axis`
  const double cone_length = std::max(taper_low, taper_high) + 2.0;

  // Sub-pixel edge points of the difference, slightly smoothed (the lit side of the tool may
  // differ from the table by only some 10 grey levels; a symmetric blur moves no straight edge).
  const Eigen::Vector2d apex_coarse = centre + s_end * axis;
  const double length = s_max - s_min;
  const int pad = static_cast<int>(region_width) + 4;
  const cv::Rect roi(tool.box.x - pad, tool.box.y - pad, tool.box.width + 2 * pad,
                     tool.box.height + 2 * pad);
  cv::Mat smooth;  // a buffer of its own: the cone is measured on the unsmoothed difference
  if (settings.edge_sigma_px > 0.0) {
    cv::GaussianBlur(diff, smooth, cv::Size(0, 0), settings.edge_sigma_px);
  } else {
    smooth = diff.clone();
  }
  const std::vector<EdgePoint> edges = SubPixelEdges(smooth, roi, settings.min_edge_gradient);
  // The contrast rises into the tool: on an outline the gradient points to the axis (within
  // 60 deg), which leaves out shading edges inside the tool and a shadow's near edge.
  auto inward = [](const EdgePoint& e, const Eigen::Vector2d& towards_axis) {
    return e.gradient.dot(towards_axis) > 0.5 * e.gradient.norm();
  };

  // The shaft's two outlines, clear of the cone and of the far end's cap: their midline is the
  // projected axis (to second order in the shaft's radius over its distance), which passes
  // through the projected tip. Per side, the outline is the line most inward edge points lie
  // on (a histogram of their distance from the region's centre line, which lies inside the
  // tool), refined against the line fitted to it.
  const double shaft_from = cone_length + 3.0, shaft_to = length - 0.6 * region_width - 2.0;
  auto outline = [&](double side) {
    const double from_t = 0.1 * region_width, to_t = 1.5 * region_width + 2.0;
    const int n_bins = static_cast<int>(std::ceil(to_t - from_t)) + 1;
    std::vector<int> histogram(n_bins, 0);
    std::vector<std::pair<double, Eigen::Vector2d>> candidates;
    for (const auto& e : edges) {
      const Eigen::Vector2d q = e.p - apex_coarse;
      const double s = -axis.dot(q), t = side * normal.dot(q);
      if (s < shaft_from || s > shaft_to || t < from_t || t > to_t) continue;
      if (!inward(e, -side * normal)) continue;
      candidates.emplace_back(t, e.p);
      ++histogram[static_cast<int>(t - from_t)];
    }
    int best = 0, best_count = -1;
    for (int b = 0; b < n_bins; ++b) {
      const int votes =
          histogram[b] + (b > 0 ? histogram[b - 1] : 0) + (b + 1 < n_bins ? histogram[b + 1] : 0);
      if (votes > best_count) {
        best = b;
        best_count = votes;
      }
    }
    const double t_peak = from_t + best + 0.5;
    std::vector<Eigen::Vector2d> points;
    for (const auto& [t, p] : candidates) {
      if (std::abs(t - t_peak) <= 1.5) points.push_back(p);
    }
    LineFit fit = FitLineRobust(points, 0.3);
    if (fit.count < 2) return fit;
    const Eigen::Vector2d n(-fit.direction.y(), fit.direction.x());
    points.clear();
    for (const auto& [t, p] : candidates) {
      if (std::abs(n.dot(p - fit.point)) <= 0.6) points.push_back(p);
    }
    return FitLineRobust(points, 0.3);
  };
  const LineFit sl = outline(1.0), sr = outline(-1.0);
  const int min_shaft = settings.min_outline_points;
  if (sl.count < min_shaft || sr.count < min_shaft) {
    return fail(OverheadTipFailure::kTooFewEdgePoints,
                "shaft outline points " + std::to_string(sl.count) + " and " +
                    std::to_string(sr.count) + " < " + std::to_string(min_shaft) + " (region " +
                    Fmt(length, 1) + " x " + Fmt(region_width, 1) + " px)");
  }
  // Normals pointing to the left side (+normal), so that the signed distances add up.
  auto left_normal = [&](const LineFit& f) {
    Eigen::Vector2d n(-f.direction.y(), f.direction.x());
    return n.dot(normal) < 0.0 ? Eigen::Vector2d(-n) : n;
  };
  const Eigen::Vector2d nl = left_normal(sl), nr = left_normal(sr);
  if (nl.dot(nr) < std::cos(0.1)) {
    return fail(OverheadTipFailure::kPoorEdgeFit,
                "the shaft's outlines are not parallel (" +
                    Fmt(std::acos(std::clamp(nl.dot(nr), -1.0, 1.0)) * kDegPerRad, 1) +
                    " deg apart)");
  }
  // The bisector: points at equal signed distance from both outlines.
  const Eigen::Vector2d n_sum = nl + nr;
  const Eigen::Vector2d axis_normal = n_sum.normalized();
  const double axis_offset = (nl.dot(sl.point) + nr.dot(sr.point)) / n_sum.norm();
  Eigen::Vector2d fine_axis(axis_normal.y(), -axis_normal.x());  // +normal is to its left
  if (fine_axis.dot(axis) < 0.0) fine_axis = -fine_axis;
  const Eigen::Vector2d fine_normal(-fine_axis.y(), fine_axis.x());
  // Origin of the fine frame: the coarse apex moved onto the axis line.
  const Eigen::Vector2d origin =
      apex_coarse - (axis_normal.dot(apex_coarse) - axis_offset) * axis_normal;
  const double half_width = 0.5 * (std::abs(nl.dot(origin) - nl.dot(sl.point)) +
                                   std::abs(nr.dot(origin) - nr.dot(sr.point)));
  out.shaft_width_px = 2.0 * half_width;
  out.axis_direction = fine_axis;

  // The cone's apex along the axis. Every cross-section of a cone is the same picture scaled by
  // its radius (its normals, hence its shading, depend only on the angle round the axis), so
  // the tool's contrast summed across the axis, M(s), falls linearly to zero at the apex
  // whatever the lighting; blur keeps such sums. The line fitted to M over the cone, clear of
  // the blurred apex and of the cone-shaft join, meets zero at the apex.
  //
  // The join: where the shaft's outlines end towards the apex (edge points within 0.5 px of
  // either outline line, walking towards the apex while gaps stay below 2 px).
  auto outline_end = [&](const LineFit& line) {
    const Eigen::Vector2d n(-line.direction.y(), line.direction.x());
    std::vector<double> along;
    for (const auto& e : edges) {
      if (std::abs(n.dot(e.p - line.point)) > 0.5) continue;
      along.push_back(fine_axis.dot(e.p - origin));
    }
    std::sort(along.begin(), along.end());
    const double start = -shaft_from;  // inside the shaft part used for the fit
    double end = start;
    for (const double s : along) {
      if (s < start) continue;
      if (s - end > 2.0) break;
      end = s;
    }
    return end;
  };
  const double join = std::max(outline_end(sl), outline_end(sr));
  auto sample = [&](const Eigen::Vector2d& p) {
    const int u = static_cast<int>(std::floor(p.x())), v = static_cast<int>(std::floor(p.y()));
    if (u < 0 || v < 0 || u + 1 >= diff.cols || v + 1 >= diff.rows) return 0.0;
    const double fu = p.x() - u, fv = p.y() - v;
    return (1 - fv) * ((1 - fu) * diff.at<float>(v, u) + fu * diff.at<float>(v, u + 1)) +
           fv * ((1 - fu) * diff.at<float>(v + 1, u) + fu * diff.at<float>(v + 1, u + 1));
  };
  const double half_span = half_width + 3.0, dt = 0.5;
  auto cross_section = [&](double s) {
    double sum = 0.0;
    const Eigen::Vector2d at = origin + s * fine_axis;
    for (double t = -half_span; t <= half_span + 1e-9; t += dt) sum += sample(at + t * fine_normal);
    return sum * dt;
  };
  const double step = settings.station_step_px;
  const double first = join + settings.cone_join_margin_px;
  // The thin end of the cone fades below the segmentation threshold, so the region ends short
  // of the apex: sample on to twice the cone's length seen side-on (1.5 shaft widths).
  const double last = join + 3.0 * out.shaft_width_px;
  std::vector<Eigen::Vector2d> stations;  // (s, M)
  for (double s = first; s <= last; s += step) stations.emplace_back(s, cross_section(s));
  const double m_shaft = cross_section(join - 3.0);
  if (stations.size() < 8 || !(std::abs(m_shaft) > 2.0 * settings.min_contrast)) {
    return fail(OverheadTipFailure::kNoApex,
                "no cone in front of the shaft's outlines (join " + Fmt(join, 1) +
                    " px from the region's end, shaft contrast sum " + Fmt(m_shaft, 1) + ")");
  }
  const double sign = m_shaft > 0.0 ? 1.0 : -1.0;
  // Where the ramp has faded: the running mean of 5 stations below a tenth of the cone's sum
  // at the join.
  const double m_join = sign * stations.front().y();
  double s_fade = stations.back().x();
  for (std::size_t i = 2; i + 2 < stations.size(); ++i) {
    double mean = 0.0;
    for (std::size_t j = i - 2; j <= i + 2; ++j) mean += sign * stations[j].y();
    if (mean / 5.0 < 0.1 * m_join) {
      s_fade = stations[i].x();
      break;
    }
  }
  // M = alpha + beta s by least squares over the stations up to s_to.
  auto fit_ramp = [&](double s_to, double* alpha, double* beta, double* rms, int* used,
                      double* s_mean, double* s_scatter) {
    Eigen::MatrixXd A(stations.size(), 2);
    Eigen::VectorXd y(stations.size());
    int n = 0;
    for (const auto& st : stations) {
      if (st.x() > s_to) break;
      A(n, 0) = 1.0;
      A(n, 1) = st.x();
      y(n) = st.y();
      ++n;
    }
    *used = n;
    if (n < 8) return false;
    const Eigen::Vector2d ab = A.topRows(n).colPivHouseholderQr().solve(y.head(n));
    *alpha = ab(0);
    *beta = ab(1);
    *rms = std::sqrt((y.head(n) - A.topRows(n) * ab).squaredNorm() / n);
    *s_mean = A.topRows(n).col(1).mean();
    *s_scatter = (A.topRows(n).col(1).array() - *s_mean).square().sum();
    return true;
  };
  double alpha = 0.0, beta = 0.0, rms = 0.0, s_mean = 0.0, s_scatter = 0.0;
  int used = 0;
  if (!fit_ramp(s_fade - settings.apex_margin_px, &alpha, &beta, &rms, &used, &s_mean,
                &s_scatter) ||
      !(std::abs(beta) > 0.0)) {
    return fail(
        OverheadTipFailure::kTooFewEdgePoints,
        "too short a cone to fit (join " + Fmt(join, 1) + ", fades at " + Fmt(s_fade, 1) + " px)");
  }
  double s0 = -alpha / beta;
  if (!fit_ramp(s0 - settings.apex_margin_px, &alpha, &beta, &rms, &used, &s_mean, &s_scatter) ||
      !(std::abs(beta) > 0.0)) {
    return fail(OverheadTipFailure::kTooFewEdgePoints,
                "too short a cone to fit (join " + Fmt(join, 1) + ", apex " + Fmt(s0, 1) + " px)");
  }
  s0 = -alpha / beta;
  out.cone_stations = used;
  // The ramp must fall towards the apex.
  if (!(beta * m_shaft < 0.0)) {
    return fail(OverheadTipFailure::kPoorEdgeFit,
                "the tool's cross-section does not shrink towards the tip");
  }
  out.tip_px = origin + s0 * fine_axis;
  out.cone_length_px = s0 - join;
  out.cone_rms_px = rms / std::abs(beta);  // the ramp's scatter as a position along the axis
  // Along: the zero crossing's uncertainty (neighbouring stations are correlated by the
  // interpolation: sqrt(2)); across: the midline's at the tip.
  const double n_used = static_cast<double>(used);
  out.sigma_along_px =
      std::sqrt(2.0) * rms / std::abs(beta) *
      std::sqrt(1.0 / n_used + (s0 - s_mean) * (s0 - s_mean) / std::max(s_scatter, 1e-9));
  out.sigma_across_px = 0.5 * std::hypot(LineSigmaAt(sl, sl.direction.dot(out.tip_px - sl.point)),
                                         LineSigmaAt(sr, sr.direction.dot(out.tip_px - sr.point)));
  out.tip_sigma_px = std::hypot(out.sigma_along_px, out.sigma_across_px);
  const double cone_ratio = out.cone_length_px / out.shaft_width_px;
  if (cone_ratio < settings.min_cone_ratio || cone_ratio > settings.max_cone_ratio) {
    return fail(OverheadTipFailure::kPoorEdgeFit,
                "the cone is " + Fmt(out.cone_length_px, 1) + " px long for a shaft " +
                    Fmt(out.shaft_width_px, 1) + " px wide: not the tool's cone");
  }
  // Nothing else may change next to the tool, its shadow above all (near the point of the
  // table where the camera looks along the light, a shadow lies right beside what casts it):
  // background in bands just outside the outlines, along the whole tool, and ahead of the apex.
  {
    int samples = 0, changed_samples = 0;
    const double limit = settings.surround_contrast;
    auto probe = [&](const Eigen::Vector2d& p) {
      ++samples;
      if (std::abs(sample(p)) > limit) ++changed_samples;
    };
    const double back = -(length - 0.6 * region_width - 2.0);
    for (double s = back; s <= s0 + half_width; s += 1.0) {
      for (const double t : {half_width + 2.0, half_width + 3.0}) {
        probe(origin + s * fine_axis + t * fine_normal);
        probe(origin + s * fine_axis - t * fine_normal);
      }
    }
    for (double s = s0 + 2.0; s <= s0 + 2.0 + 2.0 * half_width; s += 1.0) {
      for (double t = -2.0 * half_width; t <= 2.0 * half_width; t += 1.0) {
        probe(origin + s * fine_axis + t * fine_normal);
      }
    }
    // Inside the outlines: the tool, not a shadow taken for part of it. The tool's side away
    // from the lamp is darkest at its rim; 2 px in, it is lit to some 0.4 of the background.
    for (const double side : {1.0, -1.0}) {
      std::vector<double> inner;
      for (double s = back; s <= -(cone_length + 3.0); s += 1.0) {
        const Eigen::Vector2d p = origin + s * fine_axis + side * (half_width - 2.0) * fine_normal;
        const int u = static_cast<int>(std::lround(p.x())),
                  v = static_cast<int>(std::lround(p.y()));
        if (u < 0 || v < 0 || u >= ratio.cols || v >= ratio.rows) continue;
        inner.push_back(ratio.at<float>(v, u));
      }
      if (inner.empty()) continue;
      std::nth_element(inner.begin(), inner.begin() + static_cast<std::ptrdiff_t>(inner.size() / 2),
                       inner.end());
      if (inner[inner.size() / 2] < settings.max_shadow_ratio) {
        return fail(OverheadTipFailure::kNotIsolated,
                    "one side of the shaft is as dark as a shadow (median image / background " +
                        Fmt(inner[inner.size() / 2], 2) + "): the tool's shadow touches it");
      }
    }
    const double fraction = static_cast<double>(changed_samples) / std::max(samples, 1);
    if (fraction > settings.max_surround_fraction) {
      return fail(OverheadTipFailure::kNotIsolated,
                  Fmt(100.0 * fraction, 1) +
                      " % of the tool's surroundings differ from the background: something "
                      "(its shadow?) touches it");
    }
  }
  out.covariance_px2 = DetectionCovariance(out);
  if (out.sigma_along_px > settings.max_sigma_along_px) {
    return fail(OverheadTipFailure::kPoorEdgeFit,
                "the cone's cross-sections place the apex only to " + Fmt(out.sigma_along_px) +
                    " px > " + Fmt(settings.max_sigma_along_px) + " px along the axis");
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Presentation plan.

std::vector<OverheadPresentation> PlanOverheadPresentations(const OverheadPresentationSettings& s) {
  const std::array<double, 9> values = {s.x_min_mm,     s.x_max_mm, s.y_min_mm,
                                        s.y_max_mm,     s.step_mm,  s.min_reach_mm,
                                        s.max_reach_mm, s.tilt_rad, s.layer_offset_mm};
  bool finite = std::isfinite(s.table_height_mm);
  for (const double v : values) finite = finite && std::isfinite(v);
  for (const double v : s.heights_mm) finite = finite && std::isfinite(v);
  for (const double v : s.azimuth_offsets_rad) finite = finite && std::isfinite(v);
  if (!finite) throw std::invalid_argument("PlanOverheadPresentations: a setting is not finite");
  if (!(s.step_mm > 0.0) || s.x_max_mm < s.x_min_mm || s.y_max_mm < s.y_min_mm) {
    throw std::invalid_argument(
        "PlanOverheadPresentations: need step_mm > 0 and min <= max (step " + Fmt(s.step_mm) +
        " mm, x " + Fmt(s.x_min_mm) + " to " + Fmt(s.x_max_mm) + ", y " + Fmt(s.y_min_mm) + " to " +
        Fmt(s.y_max_mm) + ")");
  }
  if (s.heights_mm.empty() || s.azimuth_offsets_rad.empty()) {
    throw std::invalid_argument("PlanOverheadPresentations: need heights and azimuths");
  }
  std::vector<OverheadPresentation> out;
  const Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  int point = 0;
  for (std::size_t layer = 0; layer < s.heights_mm.size(); ++layer) {
    const double offset = (layer % 2 == 1) ? s.layer_offset_mm : 0.0;
    for (double x = s.x_min_mm + offset; x <= s.x_max_mm + 1e-9; x += s.step_mm) {
      for (double y = s.y_min_mm + offset; y <= s.y_max_mm + 1e-9; y += s.step_mm) {
        const double reach = std::hypot(x, y);
        if (reach < s.min_reach_mm || reach > s.max_reach_mm) continue;
        for (const double turn : s.azimuth_offsets_rad) {
          // The tool's z points out of the tip: away from the base, turned, tilted from down.
          const Eigen::Vector3d away =
              Eigen::AngleAxisd(turn, up) * Eigen::Vector3d(x / reach, y / reach, 0.0);
          const Eigen::Vector3d z = std::sin(s.tilt_rad) * away - std::cos(s.tilt_rad) * up;
          // x across the tool, level; y = z cross x (down for the level tool).
          const Eigen::Vector3d across = up.cross(z);
          const Eigen::Vector3d x_axis =
              across.norm() > 1e-9 ? Eigen::Vector3d(across.normalized()) : up.cross(away);
          Eigen::Matrix3d R;
          R.col(0) = x_axis;
          R.col(1) = z.cross(x_axis);
          R.col(2) = z;
          OverheadPresentation p;
          p.T_base_tool.position_mm =
              Eigen::Vector3d(x, y, s.table_height_mm + s.heights_mm[layer]);
          p.T_base_tool.orientation = Eigen::Quaterniond(R).normalized();
          p.point = point;
          out.push_back(p);
        }
        ++point;
      }
    }
  }
  if (out.empty()) {
    throw std::invalid_argument("PlanOverheadPresentations: no grid point within reach (" +
                                Fmt(s.min_reach_mm) + " to " + Fmt(s.max_reach_mm) + " mm)");
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Camera model.

Eigen::Vector3d OverheadCameraModel::CameraCentre() const {
  return -(T_camera_base.linear().transpose() * T_camera_base.translation());
}

std::optional<Eigen::Vector2d> OverheadCameraModel::Project(const Eigen::Vector3d& p_base) const {
  const Eigen::Vector3d pc = T_camera_base * p_base;
  if (!(pc.z() > 0.0)) return std::nullopt;
  return Distort(IntrinsicsOf(*this), Eigen::Vector2d(pc.x() / pc.z(), pc.y() / pc.z()));
}

std::optional<Eigen::Vector3d> OverheadCameraModel::PixelRay(const Eigen::Vector2d& pixel) const {
  const auto x = Undistort(IntrinsicsOf(*this), pixel);
  if (!x) return std::nullopt;
  return T_camera_base.linear().transpose() * Eigen::Vector3d(x->x(), x->y(), 1.0).normalized();
}

std::optional<Eigen::Vector3d> OverheadCameraModel::PixelToPlane(const Eigen::Vector2d& pixel,
                                                                 double plane_height_mm) const {
  if (!std::isfinite(plane_height_mm)) return std::nullopt;
  const auto ray = PixelRay(pixel);
  if (!ray || std::abs(ray->z()) < 1e-12) return std::nullopt;
  const Eigen::Vector3d c = CameraCentre();
  const double t = (plane_height_mm - c.z()) / ray->z();
  if (!(t > 0.0)) return std::nullopt;
  return c + t * *ray;
}

Eigen::Vector2d OverheadCameraModel::PixelToTable(const Eigen::Vector2d& pixel) const {
  const auto p = PixelToPlane(pixel, table_height_mm);
  if (!p) {
    throw std::invalid_argument(
        "OverheadCameraModel::PixelToTable: pixel " + FmtPixel(pixel) +
        " has no ray that meets the table plane z = " + Fmt(table_height_mm) + " mm");
  }
  return p->head<2>();
}

Eigen::Vector2d OverheadCameraModel::TableToPixel(const Eigen::Vector2d& xy_base) const {
  const auto pixel = Project(Eigen::Vector3d(xy_base.x(), xy_base.y(), table_height_mm));
  if (!pixel || !xy_base.allFinite()) {
    throw std::invalid_argument("OverheadCameraModel::TableToPixel: table point " +
                                FmtPixel(xy_base) + " mm is behind the camera");
  }
  return *pixel;
}

void OverheadCameraModel::Validate() const {
  auto bad = [](const std::string& what) {
    throw std::invalid_argument("OverheadCameraModel: " + what);
  };
  if (width <= 0 || height <= 0) {
    bad("image size must be positive, got " + std::to_string(width) + "x" + std::to_string(height));
  }
  if (!(fx > 0.0) || !(fy > 0.0) || !std::isfinite(fx) || !std::isfinite(fy)) {
    bad("fx and fy must be positive and finite, got " + Fmt(fx) + ", " + Fmt(fy));
  }
  if (!std::isfinite(cx) || !std::isfinite(cy) || !std::isfinite(k1) || !std::isfinite(k2)) {
    bad("cx, cy, k1, k2 must be finite");
  }
  if (!T_camera_base.matrix().allFinite()) bad("T_camera_base must be finite");
  const Eigen::Matrix3d R = T_camera_base.linear();
  if (!((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() < 1e-6) ||
      !(R.determinant() > 0.0)) {
    bad("T_camera_base's rotation is not a rotation");
  }
  if (!std::isfinite(table_height_mm)) bad("table_height_mm must be finite");
}

std::vector<std::uint8_t> OverheadCameraModel::Serialize() const {
  Validate();
  std::vector<std::uint8_t> out(kMagic.begin(), kMagic.end());
  out.reserve(kBlobSize);
  PutU32(out, kVersion);
  PutU32(out, static_cast<std::uint32_t>(width));
  PutU32(out, static_cast<std::uint32_t>(height));
  const Eigen::Matrix3d& R = T_camera_base.linear();
  const Eigen::Vector3d& t = T_camera_base.translation();
  const std::array<double, kNumDoubles> values = {
      fx,      fy,      cx,      cy,      k1,      k2,    R(0, 0), R(0, 1), R(0, 2),        R(1, 0),
      R(1, 1), R(1, 2), R(2, 0), R(2, 1), R(2, 2), t.x(), t.y(),   t.z(),   table_height_mm};
  for (const double v : values) PutU64(out, std::bit_cast<std::uint64_t>(v));
  PutU32(out, Fnv1a(out));
  return out;
}

OverheadCameraModel OverheadCameraModel::Deserialize(std::span<const std::uint8_t> blob) {
  auto bad = [](const std::string& what) {
    throw std::invalid_argument("OverheadCameraModel::Deserialize: " + what);
  };
  if (blob.size() != kBlobSize) {
    bad("blob of " + std::to_string(blob.size()) + " bytes, expected " + std::to_string(kBlobSize));
  }
  if (!std::equal(kMagic.begin(), kMagic.end(), blob.begin())) bad("not an overhead camera model");
  const std::uint32_t version = GetU32(blob, 4);
  if (version != kVersion) bad("unsupported version " + std::to_string(version));
  const std::uint32_t checksum = GetU32(blob, kBlobSize - 4);
  if (checksum != Fnv1a(blob.first(kBlobSize - 4))) bad("checksum mismatch (corrupted blob)");
  OverheadCameraModel m;
  const std::uint32_t w = GetU32(blob, 8), h = GetU32(blob, 12);
  if (w == 0 || h == 0 || w > 1u << 20 || h > 1u << 20) {
    bad("image size " + std::to_string(w) + "x" + std::to_string(h));
  }
  m.width = static_cast<int>(w);
  m.height = static_cast<int>(h);
  std::array<double, kNumDoubles> v{};
  for (std::size_t i = 0; i < kNumDoubles; ++i) {
    v[i] = std::bit_cast<double>(GetU64(blob, 16 + 8 * i));
  }
  for (const double x : v) {
    if (!std::isfinite(x)) bad("a value is not finite");
  }
  m.fx = v[0];
  m.fy = v[1];
  m.cx = v[2];
  m.cy = v[3];
  m.k1 = v[4];
  m.k2 = v[5];
  Eigen::Matrix3d R;
  R << v[6], v[7], v[8], v[9], v[10], v[11], v[12], v[13], v[14];
  if (!((R.transpose() * R - Eigen::Matrix3d::Identity()).norm() < 1e-9) ||
      !(R.determinant() > 0.0)) {
    bad("the camera's rotation is not a rotation matrix");
  }
  m.T_camera_base = Eigen::Isometry3d::Identity();
  m.T_camera_base.linear() = R;
  m.T_camera_base.translation() = Eigen::Vector3d(v[15], v[16], v[17]);
  m.table_height_mm = v[18];
  m.Validate();
  return m;
}

// ---------------------------------------------------------------------------------------------
// Fit.

const char* ToString(OverheadFitFailure failure) {
  switch (failure) {
    case OverheadFitFailure::kNone:
      return "NONE";
    case OverheadFitFailure::kInvalidInput:
      return "INVALID_INPUT";
    case OverheadFitFailure::kTooFewPoints:
      return "TOO_FEW_POINTS";
    case OverheadFitFailure::kDegenerate:
      return "DEGENERATE";
    case OverheadFitFailure::kNotConverged:
      return "NOT_CONVERGED";
    case OverheadFitFailure::kResidualTooLarge:
      return "RESIDUAL_TOO_LARGE";
  }
  return "UNKNOWN";
}

OverheadCalibrationResult FitOverheadCamera(const std::vector<OverheadObservation>& observations,
                                            const OverheadFitSettings& settings) {
  OverheadCalibrationResult out;
  auto fail = [&](OverheadFitFailure failure, std::string message) {
    out.failure = failure;
    out.message = std::move(message);
    return out;
  };
  if (settings.image_width <= 0 || settings.image_height <= 0 ||
      !std::isfinite(settings.table_height_mm) || settings.min_observations < 6 ||
      !(settings.min_depth_extent_mm >= 0.0) || !(settings.max_condition_number > 0.0) ||
      settings.max_iterations < 1 || !(settings.relative_tolerance >= 0.0) ||
      !(settings.outlier_sigmas > 0.0) || settings.outlier_rounds < 0 ||
      !(settings.point_sigma_mm >= 0.0) || !(settings.max_rms_normalised > 0.0)) {
    return fail(OverheadFitFailure::kInvalidInput,
                "settings out of range (image size > 0, min_observations >= 6, positive "
                "thresholds, finite table height)");
  }
  const std::size_t n = observations.size();
  std::vector<Eigen::Matrix2d> whiten(n);
  for (std::size_t i = 0; i < n; ++i) {
    const OverheadObservation& o = observations[i];
    if (!o.pixel.allFinite() || !o.point_base.allFinite() || !o.covariance_px2.allFinite()) {
      return fail(OverheadFitFailure::kInvalidInput,
                  "observation " + std::to_string(i) + " is not finite");
    }
    const auto w = Whitening(o.covariance_px2);
    if (!w) {
      return fail(OverheadFitFailure::kInvalidInput,
                  "observation " + std::to_string(i) +
                      ": covariance_px2 is not symmetric positive definite");
    }
    whiten[i] = *w;
  }
  // The points' own uncertainty, seen through the current model: C + sigma^2 J J'.
  auto reweigh = [&](const CameraParams& p) {
    if (!(settings.point_sigma_mm > 0.0)) return;
    const double var = settings.point_sigma_mm * settings.point_sigma_mm;
    for (std::size_t i = 0; i < n; ++i) {
      const Eigen::Matrix<double, 2, 3> J = PointJacobian(p, observations[i].point_base);
      const auto w = Whitening(observations[i].covariance_px2 + var * J * J.transpose());
      if (w) whiten[i] = *w;
    }
  };
  out.residuals.resize(n);
  if (static_cast<int>(n) < settings.min_observations) {
    return fail(OverheadFitFailure::kTooFewPoints,
                std::to_string(n) + " observations < " + std::to_string(settings.min_observations));
  }

  // Depth: the points must not lie in one plane (nor on one line).
  Eigen::Vector3d mean_point = Eigen::Vector3d::Zero();
  Eigen::Vector2d mean_pixel = Eigen::Vector2d::Zero();
  for (const auto& o : observations) {
    mean_point += o.point_base;
    mean_pixel += o.pixel;
  }
  mean_point /= static_cast<double>(n);
  mean_pixel /= static_cast<double>(n);
  Eigen::Matrix3d scatter = Eigen::Matrix3d::Zero();
  double point_distance = 0.0, pixel_distance = 0.0;
  for (const auto& o : observations) {
    scatter += (o.point_base - mean_point) * (o.point_base - mean_point).transpose();
    point_distance += (o.point_base - mean_point).norm();
    pixel_distance += (o.pixel - mean_pixel).norm();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> shape(scatter / static_cast<double>(n));
  const double thinnest = std::sqrt(std::max(0.0, shape.eigenvalues()(0)));
  if (thinnest < settings.min_depth_extent_mm) {
    return fail(OverheadFitFailure::kDegenerate,
                "the points are (nearly) coplanar: thinnest extent " + Fmt(thinnest) + " mm < " +
                    Fmt(settings.min_depth_extent_mm) + " mm; present them at two or more heights");
  }
  if (!(pixel_distance > 0.0)) {
    return fail(OverheadFitFailure::kDegenerate, "all pixels are the same");
  }

  // The linear estimate (DLT): p_i x (P X_i) = 0, two rows per point, on coordinates moved to
  // their centroid and scaled to unit mean distance, which keeps the system well conditioned.
  const double point_scale = std::sqrt(3.0) * static_cast<double>(n) / point_distance;
  const double pixel_scale = std::sqrt(2.0) * static_cast<double>(n) / pixel_distance;
  Eigen::MatrixXd A(2 * n, 12);
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d X = (observations[i].point_base - mean_point) * point_scale;
    const Eigen::Vector2d x = (observations[i].pixel - mean_pixel) * pixel_scale;
    const Eigen::Vector4d Xh(X.x(), X.y(), X.z(), 1.0);
    A.row(2 * i) << Xh.transpose(), Eigen::RowVector4d::Zero(), -x.x() * Xh.transpose();
    A.row(2 * i + 1) << Eigen::RowVector4d::Zero(), Xh.transpose(), -x.y() * Xh.transpose();
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::VectorXd& sv = svd.singularValues();
  out.condition_number = sv(10) > 0.0 ? sv(0) / sv(10) : std::numeric_limits<double>::infinity();
  if (!(out.condition_number <= settings.max_condition_number)) {
    return fail(OverheadFitFailure::kDegenerate,
                "the linear system is ill-conditioned (condition number " +
                    Fmt(out.condition_number, 1) + " > " + Fmt(settings.max_condition_number, 1) +
                    ")");
  }
  const Eigen::VectorXd p = svd.matrixV().col(11);
  Eigen::Matrix<double, 3, 4> P_norm;
  P_norm << p.segment<4>(0).transpose(), p.segment<4>(4).transpose(), p.segment<4>(8).transpose();
  Eigen::Matrix3d T_pixel = Eigen::Matrix3d::Identity();  // normalised = T_pixel * pixel
  T_pixel(0, 0) = T_pixel(1, 1) = pixel_scale;
  T_pixel.block<2, 1>(0, 2) = -pixel_scale * mean_pixel;
  Eigen::Matrix4d T_point = Eigen::Matrix4d::Identity();
  T_point.block<3, 3>(0, 0) *= point_scale;
  T_point.block<3, 1>(0, 3) = -point_scale * mean_point;
  Eigen::Matrix<double, 3, 4> P = T_pixel.inverse() * P_norm * T_point;
  if (P.leftCols<3>().determinant() < 0.0) P = -P;
  Eigen::Matrix3d K, R;
  DecomposeRq(P.leftCols<3>(), &K, &R);
  const double scale = K(2, 2);
  const Eigen::Vector3d t = (K.inverse() * P.col(3));
  K /= scale;
  CameraParams start{{K(0, 0), K(1, 1), K(0, 2), K(1, 2), 0.0, 0.0}, R, t};
  if (settings.square_pixels) start.k.fx = start.k.fy = 0.5 * (K(0, 0) + K(1, 1));
  for (const auto& o : observations) {
    if (!((start.R * o.point_base + start.t).z() > 0.0)) {
      return fail(OverheadFitFailure::kDegenerate,
                  "the linear estimate puts points behind the camera (inconsistent "
                  "correspondences?)");
    }
  }

  // Refinement with distortion, leaving out outliers.
  const ParamLayout layout(settings.square_pixels, settings.fit_k2);
  std::vector<bool> use(n, true);
  CameraParams params = start;
  bool converged = false;
  for (int round = 0; round <= settings.outlier_rounds; ++round) {
    reweigh(params);
    const RoundResult refined = Refine(params, observations, whiten, use, layout, settings);
    out.iterations += refined.iterations;
    if (refined.behind) {
      return fail(OverheadFitFailure::kNotConverged,
                  "the refinement moved a point behind the camera");
    }
    params = refined.params;
    converged = refined.converged;
    // Normalised residuals (unit covariance); an outlier is further than outlier_sigmas times
    // their RMS per axis (at least 1: the covariances may be pessimistic).
    double sum = 0.0;
    int used = 0;
    std::vector<double> error(n, kNaN);
    for (std::size_t i = 0; i < n; ++i) {
      const auto pixel = ProjectWithJacobian(params, observations[i].point_base, nullptr);
      error[i] = pixel ? (whiten[i] * (observations[i].pixel - *pixel)).norm() : 1e300;
      if (use[i]) {
        sum += error[i] * error[i];
        ++used;
      }
    }
    const double rms = std::sqrt(sum / (2.0 * std::max(used, 1)));
    const double limit = settings.outlier_sigmas * std::max(rms, 1.0);
    std::vector<bool> next(n);
    for (std::size_t i = 0; i < n; ++i) next[i] = error[i] <= limit;
    if (next == use || round == settings.outlier_rounds) break;
    use = next;
    if (std::count(use.begin(), use.end(), true) < settings.min_observations) break;
  }
  out.converged = converged;
  reweigh(params);

  const auto to_model = [&](const CameraParams& q) {
    OverheadCameraModel m;
    m.width = settings.image_width;
    m.height = settings.image_height;
    m.fx = q.k.fx;
    m.fy = q.k.fy;
    m.cx = q.k.cx;
    m.cy = q.k.cy;
    m.k1 = q.k.k1;
    m.k2 = q.k.k2;
    m.T_camera_base = Eigen::Isometry3d::Identity();
    m.T_camera_base.linear() = q.R;
    m.T_camera_base.translation() = q.t;
    m.table_height_mm = settings.table_height_mm;
    return m;
  };
  out.model = to_model(params);
  const OverheadCameraModel& model = out.model;

  double sum_px = 0.0, sum_mm = 0.0, sum_normalised = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    OverheadPointResidual& r = out.residuals[i];
    r.inlier = use[i];
    const auto pixel = model.Project(observations[i].point_base);
    r.pixel_px =
        pixel ? Eigen::Vector2d(observations[i].pixel - *pixel) : Eigen::Vector2d::Constant(kNaN);
    const auto on_plane = model.PixelToPlane(observations[i].pixel, observations[i].point_base.z());
    r.plane_mm = on_plane ? Eigen::Vector2d((*on_plane - observations[i].point_base).head<2>())
                          : Eigen::Vector2d::Constant(kNaN);
    r.normalised = (whiten[i] * r.pixel_px).norm();
    if (!r.inlier) continue;
    ++out.num_inliers;
    sum_normalised += r.normalised * r.normalised;
    const double px = r.pixel_px.norm(), mm = r.plane_mm.norm();
    sum_px += px * px;
    sum_mm += mm * mm;
    out.max_px = std::max(out.max_px, px);
    out.max_mm = std::max(out.max_mm, mm);
  }
  out.rms_px = std::sqrt(sum_px / std::max(out.num_inliers, 1));
  out.rms_mm = std::sqrt(sum_mm / std::max(out.num_inliers, 1));
  out.rms_normalised = std::sqrt(sum_normalised / (2.0 * std::max(out.num_inliers, 1)));
  if (out.num_inliers < settings.min_observations) {
    return fail(OverheadFitFailure::kTooFewPoints, std::to_string(out.num_inliers) + " inliers < " +
                                                       std::to_string(settings.min_observations) +
                                                       " after leaving out outliers");
  }
  if (!std::isfinite(out.rms_px) || !std::isfinite(out.rms_mm)) {
    return fail(OverheadFitFailure::kNotConverged, "the fitted model does not see every point");
  }
  if (!out.converged) {
    return fail(OverheadFitFailure::kNotConverged,
                "no convergence within " + std::to_string(settings.max_iterations) +
                    " iterations (RMS " + Fmt(out.rms_px) + " px)");
  }
  if (out.rms_normalised > settings.max_rms_normalised) {
    return fail(OverheadFitFailure::kResidualTooLarge,
                "RMS residual " + Fmt(out.rms_normalised, 2) + " sigma > " +
                    Fmt(settings.max_rms_normalised, 2) + " sigma (" + Fmt(out.rms_px) +
                    " px RMS, max " + Fmt(out.max_px) + " px, " + std::to_string(out.num_inliers) +
                    " inliers)");
  }

  // The covariance of the parameters (the whitened normal matrix's inverse, scaled by the
  // residual's variance per axis when that is above 1), carried to the table point the image
  // centre maps to by central differences.
  const int dims = layout.size;
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(dims, dims);
  Eigen::Matrix<double, 2, 12> J_full;
  Eigen::MatrixXd J(2, dims);
  for (std::size_t i = 0; i < n; ++i) {
    if (!use[i] || !ProjectWithJacobian(params, observations[i].point_base, &J_full)) continue;
    J.setZero();
    const Eigen::Matrix<double, 2, 12> J_white = whiten[i] * J_full;
    for (int c = 0; c < 12; ++c) {
      if (layout.active_index[c] >= 0) J.col(layout.active_index[c]) += J_white.col(c);
    }
    H += J.transpose() * J;
  }
  const Eigen::MatrixXd C = H.ldlt().solve(Eigen::MatrixXd::Identity(dims, dims)) *
                            std::max(1.0, out.rms_normalised * out.rms_normalised);
  const Eigen::Vector2d centre(0.5 * (settings.image_width - 1), 0.5 * (settings.image_height - 1));
  Eigen::MatrixXd J_table(2, dims);
  bool mapped = C.allFinite();
  for (int a = 0; a < dims && mapped; ++a) {
    const double h = std::max(1e-7, 1e-3 * std::sqrt(std::abs(C(a, a))));
    Eigen::VectorXd d = Eigen::VectorXd::Zero(dims);
    d(a) = h;
    const auto plus =
        to_model(Apply(params, layout, d)).PixelToPlane(centre, model.table_height_mm);
    const auto minus =
        to_model(Apply(params, layout, -d)).PixelToPlane(centre, model.table_height_mm);
    mapped = plus && minus;
    if (mapped) J_table.col(a) = (*plus - *minus).head<2>() / (2.0 * h);
  }
  if (mapped) out.centre_table_covariance_mm2 = J_table * C * J_table.transpose();
  return out;
}

}  // namespace cellsrv::vision
