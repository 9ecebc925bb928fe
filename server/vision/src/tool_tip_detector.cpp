#include "cellsrv/vision/tool_tip_detector.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace cellsrv::vision {
namespace {

// Profiles are sampled this finely [px]; the 50% crossing is interpolated between samples.
constexpr double kProfileStepPx = 0.25;
// Samples at the profile's outer end that measure the screen's local grey level.
constexpr int kScreenSamples = 5;
// The screen estimate works at 1/16 of the image's size (the vignetting is smooth at that
// scale) with a polynomial surface of degree 4 (vignetting falls off as r^2 and r^4), refitted
// at most a few times as the cells darker than it drop out.
constexpr int kScreenScale = 16;
constexpr int kScreenDegree = 4;
constexpr int kScreenTerms = (kScreenDegree + 1) * (kScreenDegree + 2) / 2;
constexpr int kScreenIterations = 8;
// Robust line fits stop after this many reweightings or when the line moves less than 1e-9 px.
constexpr int kMaxLineIterations = 30;

std::string Num(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.4g", value);
  return buffer;
}

Eigen::Vector2d Perp(const Eigen::Vector2d& v) { return {-v.y(), v.x()}; }

ToolTipDetection Fail(ToolTipDetection detection, ToolTipFailure failure, std::string message) {
  detection.found = false;
  detection.failure = failure;
  detection.message = std::string(ToString(failure)) + ": " + std::move(message);
  return detection;
}

// --- Segmentation. ---

// The screen's grey level everywhere: a polynomial surface in the image coordinates, fitted at
// 1/16 scale to the cells that are not darker than it. Iteratively: the tool's cells, far
// below the surface, drop out, and the screen's, vignetted or not, stay in whatever the tool's
// size or where it leaves the image (a morphological closing fails on a tool along the border).
cv::Mat EstimateScreen(const cv::Mat& image, double min_contrast) {
  const int scale = std::max(1, std::min(kScreenScale, std::min(image.rows, image.cols) / 8));
  const cv::Size small_size((image.cols + scale - 1) / scale, (image.rows + scale - 1) / scale);
  cv::Mat small;
  cv::resize(image, small, small_size, 0.0, 0.0, cv::INTER_AREA);
  const int n = small.rows * small.cols;
  // Normalised coordinates (|u|, |v| <= 1 over the image) keep the normal equations well scaled.
  const double u_centre = 0.5 * (image.cols - 1), v_centre = 0.5 * (image.rows - 1);
  const double u_scale = 0.5 * image.cols, v_scale = 0.5 * image.rows;
  const int degree = n >= 4 * kScreenTerms ? kScreenDegree : 0;
  const int terms = (degree + 1) * (degree + 2) / 2;
  auto basis = [&](double u, double v, double* out) {
    int k = 0;
    double vj = 1.0;
    for (int j = 0; j <= degree; ++j, vj *= v) {
      double ui = vj;
      for (int i = 0; i + j <= degree; ++i, ui *= u) out[k++] = ui;
    }
  };
  // Row-major: each cell's basis values are written as one contiguous row.
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> A(n, terms);
  Eigen::VectorXd values(n);
  for (int r = 0; r < small.rows; ++r) {
    for (int c = 0; c < small.cols; ++c) {
      const int k = r * small.cols + c;
      // The cell's centre in image pixels, as INTER_AREA averaged it.
      const double u = ((c + 0.5) * scale - 0.5 - u_centre) / u_scale;
      const double v = ((r + 0.5) * scale - 0.5 - v_centre) / v_scale;
      basis(u, v, A.row(k).data());
      values(k) = small.at<std::uint8_t>(r, c);
    }
  }
  // Start from the cells above Otsu's split of the small image (the tool's are below it).
  cv::Mat ignored;
  const double otsu = cv::threshold(small, ignored, 0, 255, cv::THRESH_BINARY | cv::THRESH_OTSU);
  std::vector<std::uint8_t> in(n);
  for (int k = 0; k < n; ++k) in[k] = values(k) >= otsu;
  Eigen::VectorXd coefficients = Eigen::VectorXd::Zero(terms);
  std::vector<double> magnitudes;
  for (int iteration = 0; iteration < kScreenIterations; ++iteration) {
    Eigen::MatrixXd normal = Eigen::MatrixXd::Zero(terms, terms);
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(terms);
    int used = 0;
    for (int k = 0; k < n; ++k) {
      if (in[k] == 0) continue;
      normal.selfadjointView<Eigen::Lower>().rankUpdate(A.row(k).transpose());
      rhs += A.row(k).transpose() * values(k);
      ++used;
    }
    if (used < terms) break;
    const Eigen::LDLT<Eigen::MatrixXd> ldlt(normal.selfadjointView<Eigen::Lower>());
    if (ldlt.info() != Eigen::Success) break;
    coefficients = ldlt.solve(rhs);
    const Eigen::VectorXd residuals = values - A * coefficients;
    magnitudes.clear();
    for (int k = 0; k < n; ++k) {
      if (in[k] != 0) magnitudes.push_back(std::abs(residuals(k)));
    }
    std::nth_element(magnitudes.begin(),
                     magnitudes.begin() + static_cast<std::ptrdiff_t>(magnitudes.size() / 2),
                     magnitudes.end());
    const double sigma = std::max(1.0, 1.4826 * magnitudes[magnitudes.size() / 2]);
    // Brighter cells always count (a bright spot is no tool); darker ones within the noise.
    const double floor = -std::max(3.0 * sigma, 0.25 * min_contrast);
    bool changed = false;
    for (int k = 0; k < n; ++k) {
      const std::uint8_t now = residuals(k) >= floor;
      changed = changed || now != in[k];
      in[k] = now;
    }
    if (!changed) break;
  }
  // Evaluated at every pixel: per row the surface is a polynomial in u.
  cv::Mat screen(image.size(), CV_8UC1);
  std::vector<double> row_coefficients(degree + 1);
  for (int y = 0; y < image.rows; ++y) {
    const double v = (y - v_centre) / v_scale;
    std::fill(row_coefficients.begin(), row_coefficients.end(), 0.0);
    int k = 0;
    double vj = 1.0;
    for (int j = 0; j <= degree; ++j, vj *= v) {
      for (int i = 0; i + j <= degree; ++i) row_coefficients[i] += coefficients(k++) * vj;
    }
    std::uint8_t* out = screen.ptr<std::uint8_t>(y);
    for (int x = 0; x < image.cols; ++x) {
      const double u = (x - u_centre) / u_scale;
      double value = 0.0;
      for (int i = degree; i >= 0; --i) value = value * u + row_coefficients[i];
      out[x] = cv::saturate_cast<std::uint8_t>(value);
    }
  }
  return screen;
}

// Median of an 8-bit histogram.
double HistogramMedian(const std::array<std::int64_t, 256>& histogram) {
  std::int64_t total = 0;
  for (const std::int64_t h : histogram) total += h;
  if (total == 0) return std::numeric_limits<double>::quiet_NaN();
  std::int64_t below = 0;
  for (int g = 0; g < 256; ++g) {
    below += histogram[g];
    if (2 * below >= total) return g;
  }
  return 255.0;
}

struct Blob {
  std::vector<cv::Point> pixels;
  std::vector<std::uint8_t> on_border;  // within border_margin_px of the image edge
  cv::Rect box;
  double tool_grey = 0.0;
  double screen_grey = 0.0;
};

// The largest dark blob, with its interior's grey level and the screen's around it.
std::optional<Blob> FindToolBlob(const cv::Mat& image, const ToolTipDetectorSettings& settings,
                                 std::string* why) {
  const cv::Mat screen = EstimateScreen(image, settings.min_contrast);
  cv::Mat darkness;
  cv::subtract(screen, image, darkness);  // saturates at 0 where the image is brighter
  cv::Mat mask;
  const double otsu = cv::threshold(darkness, mask, 0, 255, cv::THRESH_BINARY | cv::THRESH_OTSU);
  // Without a tool Otsu splits the noise; the floor keeps noise out of the mask.
  const double threshold = std::max(otsu, 0.5 * settings.min_contrast);
  cv::threshold(darkness, mask, threshold, 255, cv::THRESH_BINARY);
  // Components on a grid of 4 x 4 px cells, a cell dark when most of its pixels are: labelling
  // every pixel would cost most of the detection's time, and a majority ignores scattered noise
  // pixels. The blob is then every dark pixel in or next to the largest component's cells.
  constexpr int kCell = 4;
  cv::Mat counts((image.rows + kCell - 1) / kCell, (image.cols + kCell - 1) / kCell, CV_16UC1,
                 cv::Scalar(0));
  for (int y = 0; y < image.rows; ++y) {
    const std::uint8_t* mask_row = mask.ptr<std::uint8_t>(y);
    std::uint16_t* count_row = counts.ptr<std::uint16_t>(y / kCell);
    for (int x = 0; x < image.cols; ++x) count_row[x / kCell] += mask_row[x] != 0;
  }
  cv::Mat cells;
  cv::compare(counts, 0.5 * kCell * kCell, cells, cv::CMP_GE);
  cv::Mat labels, stats, centroids;
  const int count = cv::connectedComponentsWithStats(cells, labels, stats, centroids, 8, CV_32S);
  int best = 0;
  for (int label = 1; label < count; ++label) {
    if (best == 0 ||
        stats.at<int>(label, cv::CC_STAT_AREA) > stats.at<int>(best, cv::CC_STAT_AREA)) {
      best = label;
    }
  }
  Blob blob;
  cv::Mat near_best;  // the best component's cells and their neighbours
  if (best > 0) {
    cv::compare(labels, best, near_best, cv::CMP_EQ);
    cv::dilate(near_best, near_best, cv::getStructuringElement(cv::MORPH_RECT, {3, 3}));
    const cv::Rect cells_box = cv::Rect(
        stats.at<int>(best, cv::CC_STAT_LEFT) - 1, stats.at<int>(best, cv::CC_STAT_TOP) - 1,
        stats.at<int>(best, cv::CC_STAT_WIDTH) + 2, stats.at<int>(best, cv::CC_STAT_HEIGHT) + 2);
    blob.box = cv::Rect(cells_box.x * kCell, cells_box.y * kCell, cells_box.width * kCell,
                        cells_box.height * kCell) &
               cv::Rect(0, 0, image.cols, image.rows);
  }
  const int m = settings.border_margin_px;
  // The blob's mask with a 2 px frame, for the interior (erosion).
  cv::Mat own(blob.box.height + 4, blob.box.width + 4, CV_8UC1, cv::Scalar(0));
  std::array<std::int64_t, 256> screen_histogram{};
  for (int y = blob.box.y; y < blob.box.y + blob.box.height; ++y) {
    const std::uint8_t* near_row = near_best.ptr<std::uint8_t>(y / kCell);
    const std::uint8_t* mask_row = mask.ptr<std::uint8_t>(y);
    const std::uint8_t* screen_row = screen.ptr<std::uint8_t>(y);
    std::uint8_t* own_row = own.ptr<std::uint8_t>(y - blob.box.y + 2);
    for (int x = blob.box.x; x < blob.box.x + blob.box.width; ++x) {
      if (mask_row[x] == 0 || near_row[x / kCell] == 0) continue;
      blob.pixels.emplace_back(x, y);
      blob.on_border.push_back(x < m || y < m || x >= image.cols - m || y >= image.rows - m);
      own_row[x - blob.box.x + 2] = 255;
      ++screen_histogram[screen_row[x]];
    }
  }
  const int area = static_cast<int>(blob.pixels.size());
  if (area < settings.min_tool_area_px) {
    *why = "the largest blob darker than the screen by " + Num(threshold) + " grey levels has " +
           std::to_string(area) + " px (min_tool_area_px " +
           std::to_string(settings.min_tool_area_px) + ")";
    return std::nullopt;
  }
  cv::Mat interior;
  cv::erode(own, interior, cv::getStructuringElement(cv::MORPH_RECT, {5, 5}));
  std::array<std::int64_t, 256> tool_histogram{};
  std::array<std::int64_t, 256> blob_histogram{};
  for (const cv::Point& p : blob.pixels) {
    const std::uint8_t grey = image.at<std::uint8_t>(p.y, p.x);
    ++blob_histogram[grey];
    if (interior.at<std::uint8_t>(p.y - blob.box.y + 2, p.x - blob.box.x + 2) != 0) {
      ++tool_histogram[grey];
    }
  }
  const double interior_median = HistogramMedian(tool_histogram);
  // A blob too thin for an interior (never a tool at a usable scale) keeps its own median.
  blob.tool_grey = std::isnan(interior_median) ? HistogramMedian(blob_histogram) : interior_median;
  blob.screen_grey = HistogramMedian(screen_histogram);
  return blob;
}

// --- The tip end. ---

// The blob in the frame of its principal axis: s along it, t across it.
struct AxisFrame {
  Eigen::Vector2d centre = Eigen::Vector2d::Zero();
  Eigen::Vector2d axis = Eigen::Vector2d::UnitX();  // s direction
  Eigen::Vector2d across = Eigen::Vector2d::UnitY();
  double s_min = 0.0;
  double s_max = 0.0;
};

AxisFrame PrincipalAxis(const Blob& blob) {
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  for (const cv::Point& p : blob.pixels) sum += Eigen::Vector2d(p.x, p.y);
  AxisFrame frame;
  const double n = static_cast<double>(blob.pixels.size());
  frame.centre = sum / n;
  Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
  for (const cv::Point& p : blob.pixels) {
    const Eigen::Vector2d d = Eigen::Vector2d(p.x, p.y) - frame.centre;
    scatter += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eigen(scatter / n);
  frame.axis = eigen.eigenvectors().col(1);
  frame.across = Perp(frame.axis);
  frame.s_min = std::numeric_limits<double>::infinity();
  frame.s_max = -std::numeric_limits<double>::infinity();
  for (const cv::Point& p : blob.pixels) {
    const double s = (Eigen::Vector2d(p.x, p.y) - frame.centre).dot(frame.axis);
    frame.s_min = std::min(frame.s_min, s);
    frame.s_max = std::max(frame.s_max, s);
  }
  return frame;
}

// The blob's extent across the axis in 1 px slices along it, from one end.
struct WidthProfile {
  std::vector<double> s;      // distance of the slice's centre from the end [px]
  std::vector<double> width;  // t_max - t_min + 1 [px]
  // Outline points of each slice (pixel edges, image coordinates): the -across and +across side.
  std::vector<Eigen::Vector2d> side_minus;
  std::vector<Eigen::Vector2d> side_plus;
};

WidthProfile Widths(const Blob& blob, const AxisFrame& frame, bool from_high_end) {
  // Slices centred on s_min + k: a tool along the pixel grid puts each row in one slice.
  const int bins = static_cast<int>(std::lround(frame.s_max - frame.s_min)) + 1;
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<double> t_lo(bins, inf), t_hi(bins, -inf), s_lo(bins, 0.0), s_hi(bins, 0.0);
  for (const cv::Point& p : blob.pixels) {
    const Eigen::Vector2d d = Eigen::Vector2d(p.x, p.y) - frame.centre;
    const double s = d.dot(frame.axis), t = d.dot(frame.across);
    const int bin = std::min(bins - 1, static_cast<int>(std::lround(s - frame.s_min)));
    if (t < t_lo[bin]) {
      t_lo[bin] = t;
      s_lo[bin] = s;
    }
    if (t > t_hi[bin]) {
      t_hi[bin] = t;
      s_hi[bin] = s;
    }
  }
  WidthProfile profile;
  for (int k = 0; k < bins; ++k) {
    const int bin = from_high_end ? bins - 1 - k : k;
    if (!(t_lo[bin] <= t_hi[bin])) continue;
    const double s_centre = frame.s_min + bin;
    profile.s.push_back(
        std::max(0.0, from_high_end ? frame.s_max - s_centre : s_centre - frame.s_min));
    profile.width.push_back(t_hi[bin] - t_lo[bin] + 1.0);
    // The outline lies half a pixel beyond the extreme pixel centres.
    profile.side_minus.push_back(frame.centre + s_lo[bin] * frame.axis +
                                 (t_lo[bin] - 0.5) * frame.across);
    profile.side_plus.push_back(frame.centre + s_hi[bin] * frame.axis +
                                (t_hi[bin] + 0.5) * frame.across);
  }
  return profile;
}

// The width profile from an end as a ramp (the cone) then a plateau (the shaft): the two-line
// fit with the least squared error over every split.
struct Ramp {
  bool valid = false;
  double intercept = 0.0;  // ramp width at the end [px]
  double slope = 0.0;      // width per px along the axis
  double length = 0.0;     // where the ramp ends (the cone-shaft junction) [px from the end]
  double shaft_width = 0.0;
};

Ramp FitRamp(const WidthProfile& profile, std::size_t count) {
  Ramp ramp;
  if (count < 3) return ramp;
  // Prefix sums for the least-squares line of any range of slices.
  std::vector<double> s0(count + 1, 0.0), s1(count + 1, 0.0), s2(count + 1, 0.0),
      w1(count + 1, 0.0), w2(count + 1, 0.0), sw(count + 1, 0.0);
  for (std::size_t i = 0; i < count; ++i) {
    const double s = profile.s[i], w = profile.width[i];
    s0[i + 1] = s0[i] + 1.0;
    s1[i + 1] = s1[i] + s;
    s2[i + 1] = s2[i] + s * s;
    w1[i + 1] = w1[i] + w;
    w2[i + 1] = w2[i] + w * w;
    sw[i + 1] = sw[i] + s * w;
  }
  struct LineFit1d {
    double slope = 0.0, intercept = 0.0, sse = 0.0;
  };
  auto fit = [&](std::size_t a, std::size_t b) {  // slices [a, b)
    const double n = s0[b] - s0[a], ss = s1[b] - s1[a], ss2 = s2[b] - s2[a];
    const double ww = w1[b] - w1[a], ww2 = w2[b] - w2[a], ssw = sw[b] - sw[a];
    const double sxx = ss2 - ss * ss / n, sxy = ssw - ss * ww / n, syy = ww2 - ww * ww / n;
    LineFit1d line;
    line.slope = sxx > 0.0 ? sxy / sxx : 0.0;
    line.intercept = (ww - line.slope * ss) / n;
    line.sse = std::max(0.0, syy - line.slope * sxy);
    return line;
  };
  double best_sse = std::numeric_limits<double>::infinity();
  std::size_t best_split = 0;
  for (std::size_t split = 3; split <= count; ++split) {
    const std::size_t rest = count - split;
    if (rest > 0 && rest < 3) continue;
    const double sse = fit(0, split).sse + (rest > 0 ? fit(split, count).sse : 0.0);
    if (sse < best_sse) {
      best_sse = sse;
      best_split = split;
    }
  }
  if (best_split == 0) return ramp;
  const LineFit1d cone = fit(0, best_split);
  ramp.valid = true;
  ramp.intercept = cone.intercept;
  ramp.slope = cone.slope;
  if (best_split < count) {
    ramp.length = 0.5 * (profile.s[best_split - 1] + profile.s[best_split]);
    // The shaft's width next to the cone: the median of the plateau's first slices, which
    // neither perspective (the shaft's width drifts along it) nor a slice cut by the image
    // border at the far end can move.
    std::vector<double> plateau(
        profile.width.begin() + static_cast<std::ptrdiff_t>(best_split),
        profile.width.begin() + static_cast<std::ptrdiff_t>(std::min(count, best_split + 21)));
    std::nth_element(plateau.begin(),
                     plateau.begin() + static_cast<std::ptrdiff_t>(plateau.size() / 2),
                     plateau.end());
    ramp.shaft_width = plateau[plateau.size() / 2];
  } else {
    ramp.length = profile.s[count - 1];
    ramp.shaft_width = cone.intercept + cone.slope * ramp.length;
  }
  return ramp;
}

bool IsCone(const Ramp& ramp, const ToolTipDetectorSettings& settings) {
  return ramp.valid && ramp.slope > 0.0 && ramp.shaft_width > 0.0 &&
         ramp.length >= settings.min_cone_length_fraction * ramp.shaft_width &&
         ramp.intercept < 0.5 * ramp.shaft_width;
}

// Where the flanks are measured, in px from the tip end along the axis: between the widths
// flank_start_fraction (at least min_flank_width_px) and flank_end_fraction of the shaft's.
std::pair<double, double> FlankRegion(const Ramp& ramp, const ToolTipDetectorSettings& settings) {
  const double w_start =
      std::max(settings.min_flank_width_px, settings.flank_start_fraction * ramp.shaft_width);
  const double w_end = settings.flank_end_fraction * ramp.shaft_width;
  return {std::max(0.0, (w_start - ramp.intercept) / ramp.slope),
          std::min(ramp.length, (w_end - ramp.intercept) / ramp.slope)};
}

std::string DescribeRamp(const Ramp& ramp) {
  return "its width grows over " + Num(ramp.length) + " px to " + Num(ramp.shaft_width) +
         " px from " + Num(ramp.intercept) + " px";
}

// --- Lines. ---

struct Line {
  Eigen::Vector2d point = Eigen::Vector2d::Zero();
  Eigen::Vector2d direction = Eigen::Vector2d::UnitX();
  Eigen::Vector2d outward = Eigen::Vector2d::UnitY();  // normal, away from the cone's inside
};

struct RobustLine {
  bool ok = false;
  Eigen::Vector2d point = Eigen::Vector2d::Zero();
  Eigen::Vector2d direction = Eigen::Vector2d::UnitX();
  std::vector<double> weights;
  int inliers = 0;
  double rms = 0.0;
  double max_abs = 0.0;
  double spread2 = 0.0;  // sum over inliers of the squared distance along the line from `point`
};

// Orthogonal line fit, iteratively reweighted with Tukey's biweight, scale from the MAD.
RobustLine FitLineRobust(const std::vector<Eigen::Vector2d>& points, double tukey_c,
                         double min_sigma) {
  RobustLine line;
  const std::size_t n = points.size();
  if (n < 2) return line;
  line.weights.assign(n, 1.0);
  std::vector<double> residuals(n), magnitudes(n);
  for (int iteration = 0; iteration < kMaxLineIterations; ++iteration) {
    double weight_sum = 0.0;
    Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
    for (std::size_t i = 0; i < n; ++i) {
      weight_sum += line.weights[i];
      centroid += line.weights[i] * points[i];
    }
    if (!(weight_sum > 0.0)) return line;
    centroid /= weight_sum;
    Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
    for (std::size_t i = 0; i < n; ++i) {
      const Eigen::Vector2d d = points[i] - centroid;
      scatter += line.weights[i] * d * d.transpose();
    }
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eigen(scatter);
    Eigen::Vector2d direction = eigen.eigenvectors().col(1);
    if (direction.dot(line.direction) < 0.0) direction = -direction;
    const double moved = (centroid - line.point).norm() + (direction - line.direction).norm();
    line.point = centroid;
    line.direction = direction;
    line.ok = true;
    const Eigen::Vector2d normal = Perp(direction);
    for (std::size_t i = 0; i < n; ++i) {
      residuals[i] = (points[i] - centroid).dot(normal);
      magnitudes[i] = std::abs(residuals[i]);
    }
    std::nth_element(magnitudes.begin(), magnitudes.begin() + static_cast<std::ptrdiff_t>(n / 2),
                     magnitudes.end());
    const double sigma = std::max(min_sigma, 1.4826 * magnitudes[n / 2]);
    const double cut = tukey_c * sigma;
    for (std::size_t i = 0; i < n; ++i) {
      const double u = residuals[i] / cut;
      line.weights[i] = std::abs(u) < 1.0 ? (1.0 - u * u) * (1.0 - u * u) : 0.0;
    }
    if (iteration > 0 && moved < 1e-9) break;
  }
  const Eigen::Vector2d normal = Perp(line.direction);
  double sum2 = 0.0;
  line.inliers = 0;
  line.max_abs = 0.0;
  line.spread2 = 0.0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!(line.weights[i] > 0.0)) continue;
    const Eigen::Vector2d d = points[i] - line.point;
    const double r = d.dot(normal);
    sum2 += r * r;
    line.max_abs = std::max(line.max_abs, std::abs(r));
    line.spread2 += d.dot(line.direction) * d.dot(line.direction);
    ++line.inliers;
  }
  line.rms = line.inliers > 0 ? std::sqrt(sum2 / line.inliers) : 0.0;
  return line;
}

std::optional<Eigen::Vector2d> Intersect(const Line& a, const Line& b) {
  Eigen::Matrix2d normals;
  normals.row(0) = Perp(a.direction).transpose();
  normals.row(1) = Perp(b.direction).transpose();
  const double det = normals.determinant();
  if (std::abs(det) < 1e-12) return std::nullopt;
  const Eigen::Vector2d rhs(Perp(a.direction).dot(a.point), Perp(b.direction).dot(b.point));
  return Eigen::Vector2d(normals.inverse() * rhs);
}

double OpeningAngle(const Line& a, const Line& b) {
  return std::acos(std::clamp(a.direction.dot(b.direction), -1.0, 1.0));
}

// --- Sub-pixel edges. ---

// Bilinear grey level at (x, y); nullopt outside the pixel centres' hull.
std::optional<double> Sample(const cv::Mat& image, const Eigen::Vector2d& p) {
  if (!(p.x() >= 0.0 && p.y() >= 0.0 && p.x() <= image.cols - 1 && p.y() <= image.rows - 1)) {
    return std::nullopt;
  }
  const int x0 = std::min(static_cast<int>(p.x()), image.cols - 2 < 0 ? 0 : image.cols - 2);
  const int y0 = std::min(static_cast<int>(p.y()), image.rows - 2 < 0 ? 0 : image.rows - 2);
  const int x1 = std::min(x0 + 1, image.cols - 1), y1 = std::min(y0 + 1, image.rows - 1);
  const double fx = p.x() - x0, fy = p.y() - y0;
  const std::uint8_t* r0 = image.ptr<std::uint8_t>(y0);
  const std::uint8_t* r1 = image.ptr<std::uint8_t>(y1);
  return (1.0 - fy) * ((1.0 - fx) * r0[x0] + fx * r0[x1]) +
         fy * ((1.0 - fx) * r1[x0] + fx * r1[x1]);
}

// The edge along a profile across `line` at `centre`: from the outer end (the screen) inwards,
// the first crossing of the level halfway between the screen there and the tool. Sets
// `*outside` when the profile leaves the image.
std::optional<Eigen::Vector2d> EdgeOnProfile(const cv::Mat& image, const Eigen::Vector2d& centre,
                                             const Eigen::Vector2d& outward, double tool_grey,
                                             const ToolTipDetectorSettings& settings,
                                             std::vector<double>& values, bool* outside) {
  *outside = false;
  const int half = static_cast<int>(std::lround(settings.profile_half_length_px / kProfileStepPx));
  values.clear();
  for (int j = 0; j <= 2 * half; ++j) {
    const double x = (half - j) * kProfileStepPx;  // outer end first
    const std::optional<double> v = Sample(image, centre + x * outward);
    if (!v) {
      *outside = true;
      return std::nullopt;
    }
    values.push_back(*v);
  }
  double screen = 0.0;
  for (int j = 0; j < kScreenSamples; ++j) screen += values[j];
  screen /= kScreenSamples;
  if (screen - tool_grey < settings.min_contrast) return std::nullopt;
  const double level = 0.5 * (screen + tool_grey);
  // An edge within the screen samples: the profile is too far off the flank to measure it.
  for (int j = 0; j < kScreenSamples; ++j) {
    if (values[j] < level) return std::nullopt;
  }
  for (std::size_t j = kScreenSamples; j < values.size(); ++j) {
    if (values[j] >= level) continue;
    // The silhouette must really be dark beyond the crossing, not a shallow dip.
    const double darkest =
        *std::min_element(values.begin() + static_cast<std::ptrdiff_t>(j), values.end());
    if (darkest > tool_grey + 0.25 * (screen - tool_grey)) return std::nullopt;
    const double before = values[j - 1], after = values[j];
    const double x = (half - static_cast<double>(j - 1)) * kProfileStepPx -
                     kProfileStepPx * (before - level) / (before - after);
    return Eigen::Vector2d(centre + x * outward);
  }
  return std::nullopt;
}

struct FlankEdges {
  std::vector<Eigen::Vector2d> points;
  int profiles = 0;
  int outside = 0;  // profiles that left the image
};

FlankEdges SampleFlank(const cv::Mat& image, const Eigen::Vector2d& apex, const Line& line,
                       double d_lo, double d_hi, double tool_grey,
                       const ToolTipDetectorSettings& settings) {
  FlankEdges edges;
  std::vector<double> values;
  for (double d = d_lo; d <= d_hi + 1e-9; d += settings.profile_spacing_px) {
    bool outside = false;
    const std::optional<Eigen::Vector2d> edge = EdgeOnProfile(
        image, apex + d * line.direction, line.outward, tool_grey, settings, values, &outside);
    if (edge) edges.points.push_back(*edge);
    ++edges.profiles;
    edges.outside += outside;
  }
  return edges;
}

// A fitted flank as a Line oriented like `previous` (direction towards the shaft, normal out).
Line Oriented(const RobustLine& fit, const Line& previous) {
  Line line;
  line.point = fit.point;
  line.direction = fit.direction.dot(previous.direction) < 0.0 ? -fit.direction : fit.direction;
  line.outward = Perp(line.direction);
  if (line.outward.dot(previous.outward) < 0.0) line.outward = -line.outward;
  return line;
}

}  // namespace

std::string_view ToString(ToolTipFailure failure) {
  switch (failure) {
    case ToolTipFailure::kNone:
      return "None";
    case ToolTipFailure::kNoTool:
      return "NoTool";
    case ToolTipFailure::kTipOutOfView:
      return "TipOutOfView";
    case ToolTipFailure::kNoCone:
      return "NoCone";
    case ToolTipFailure::kTooFewEdgePoints:
      return "TooFewEdgePoints";
    case ToolTipFailure::kFlanksParallel:
      return "FlanksParallel";
    case ToolTipFailure::kResidualsTooLarge:
      return "ResidualsTooLarge";
  }
  return "Unknown";
}

void ToolTipDetectorSettings::Validate() const {
  auto fail = [](const std::string& what, double value) {
    throw std::invalid_argument("ToolTipDetectorSettings: " + what + ", got " + Num(value));
  };
  auto finite = [](double v) { return std::isfinite(v); };
  if (!(finite(min_contrast) && min_contrast > 0.0 && min_contrast <= 255.0)) {
    fail("min_contrast must be in (0, 255] grey levels", min_contrast);
  }
  if (min_tool_area_px < 1) fail("min_tool_area_px must be >= 1", min_tool_area_px);
  if (border_margin_px < 0) fail("border_margin_px must be >= 0", border_margin_px);
  if (!(finite(flank_start_fraction) && flank_start_fraction > 0.0 &&
        flank_start_fraction < flank_end_fraction)) {
    fail(
        "flank_start_fraction must be in (0, flank_end_fraction = " + Num(flank_end_fraction) + ")",
        flank_start_fraction);
  }
  if (!(finite(flank_end_fraction) && flank_end_fraction < 1.0)) {
    fail("flank_end_fraction must be in (flank_start_fraction, 1)", flank_end_fraction);
  }
  if (!(finite(min_flank_width_px) && min_flank_width_px >= 0.0)) {
    fail("min_flank_width_px must be >= 0", min_flank_width_px);
  }
  if (!(finite(min_cone_length_fraction) && min_cone_length_fraction > 0.0)) {
    fail("min_cone_length_fraction must be > 0", min_cone_length_fraction);
  }
  if (!(finite(profile_half_length_px) && profile_half_length_px >= 2.0 &&
        profile_half_length_px <= 100.0)) {
    fail("profile_half_length_px must be in [2, 100] px", profile_half_length_px);
  }
  if (!(finite(profile_spacing_px) && profile_spacing_px >= 0.05)) {
    fail("profile_spacing_px must be >= 0.05 px", profile_spacing_px);
  }
  if (refinement_iterations < 1) fail("refinement_iterations must be >= 1", refinement_iterations);
  if (!(finite(tukey_c) && tukey_c > 0.0)) fail("tukey_c must be > 0", tukey_c);
  if (!(finite(min_edge_sigma_px) && min_edge_sigma_px > 0.0)) {
    fail("min_edge_sigma_px must be > 0", min_edge_sigma_px);
  }
  if (min_edge_points < 2) fail("min_edge_points must be >= 2", min_edge_points);
  if (!(finite(min_opening_angle_rad) && min_opening_angle_rad > 0.0 &&
        min_opening_angle_rad < 0.5 * kPi)) {
    fail("min_opening_angle_rad must be in (0, pi/2)", min_opening_angle_rad);
  }
  if (!(finite(max_residual_rms_px) && max_residual_rms_px > 0.0)) {
    fail("max_residual_rms_px must be > 0", max_residual_rms_px);
  }
  if (!(finite(min_inlier_fraction) && min_inlier_fraction >= 0.0 && min_inlier_fraction <= 1.0)) {
    fail("min_inlier_fraction must be in [0, 1]", min_inlier_fraction);
  }
}

ToolTipDetection DetectToolTip(const cv::Mat& image, const ToolTipDetectorSettings& settings) {
  settings.Validate();
  if (image.type() != CV_8UC1) {
    throw std::invalid_argument("DetectToolTip: the image must be CV_8UC1 (8-bit grey), got " +
                                cv::typeToString(image.type()));
  }
  ToolTipDetection result;
  if (image.empty()) return Fail(result, ToolTipFailure::kNoTool, "the image is empty");

  // 1. The tool's silhouette.
  std::string why;
  const std::optional<Blob> found_blob = FindToolBlob(image, settings, &why);
  if (!found_blob) return Fail(result, ToolTipFailure::kNoTool, why);
  const Blob& blob = *found_blob;
  result.tool_grey = blob.tool_grey;
  result.contrast = blob.screen_grey - blob.tool_grey;
  if (result.contrast < settings.min_contrast) {
    return Fail(result, ToolTipFailure::kNoTool,
                "the darkest blob is only " + Num(result.contrast) +
                    " grey levels darker than the screen (min_contrast " +
                    Num(settings.min_contrast) + ")");
  }

  // 2. The tip end: away from where the silhouette leaves the image, else the end that tapers.
  const AxisFrame frame = PrincipalAxis(blob);
  std::vector<double> border_s;
  for (std::size_t i = 0; i < blob.pixels.size(); ++i) {
    if (blob.on_border[i] == 0) continue;
    const Eigen::Vector2d p(blob.pixels[i].x, blob.pixels[i].y);
    border_s.push_back((p - frame.centre).dot(frame.axis));
  }
  const double length = frame.s_max - frame.s_min;
  bool tip_at_high_end = false;
  // Where the image border cuts the silhouette, in px from the tip end (infinity: nowhere).
  double border_from_tip = std::numeric_limits<double>::infinity();
  WidthProfile widths;
  Ramp ramp;
  // The shaft's flat end, when in view, would bend the plateau: leave out a shaft's width's
  // worth of the far end.
  auto count_without_far_end = [&](const WidthProfile& profile) {
    std::vector<double> sorted = profile.width;
    if (sorted.empty()) return std::size_t{0};
    std::nth_element(sorted.begin(),
                     sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() * 3 / 4),
                     sorted.end());
    const double typical = sorted[sorted.size() * 3 / 4];
    std::size_t count = 0;
    while (count < profile.s.size() && profile.s[count] <= length - 0.6 * typical) ++count;
    return count;
  };
  if (!border_s.empty()) {
    double mean = 0.0;
    for (const double s : border_s) mean += s;
    mean /= static_cast<double>(border_s.size());
    tip_at_high_end = mean - frame.s_min < frame.s_max - mean;
    widths = Widths(blob, frame, tip_at_high_end);
    ramp = FitRamp(widths, widths.s.size());
    for (const double s : border_s) {
      border_from_tip =
          std::min(border_from_tip, tip_at_high_end ? frame.s_max - s : s - frame.s_min);
    }
    if (!IsCone(ramp, settings)) {
      return Fail(result, ToolTipFailure::kTipOutOfView,
                  "the silhouette leaves the image at one end and the other end does not "
                  "taper like a cone (" +
                      DescribeRamp(ramp) + "): the tip is outside the image");
    }
    // The border may cut the cone's wide end (the shaft out of view), not the part whose flanks
    // are measured, nor the profiles across them.
    const double s_end = FlankRegion(ramp, settings).second;
    if (border_from_tip <= s_end + settings.profile_half_length_px) {
      return Fail(result, ToolTipFailure::kTipOutOfView,
                  "the silhouette touches the image border " + Num(border_from_tip) +
                      " px from its tip end, where the flanks are measured (to " + Num(s_end) +
                      " px)");
    }
  } else {
    const WidthProfile low = Widths(blob, frame, false), high = Widths(blob, frame, true);
    const Ramp low_ramp = FitRamp(low, count_without_far_end(low));
    const Ramp high_ramp = FitRamp(high, count_without_far_end(high));
    const bool low_cone = IsCone(low_ramp, settings), high_cone = IsCone(high_ramp, settings);
    if (!low_cone && !high_cone) {
      return Fail(result, ToolTipFailure::kNoCone,
                  "neither end of the silhouette tapers like a cone: at one " +
                      DescribeRamp(low_ramp) + ", at the other " + DescribeRamp(high_ramp));
    }
    tip_at_high_end = high_cone && (!low_cone || high_ramp.length / high_ramp.shaft_width >
                                                     low_ramp.length / low_ramp.shaft_width);
    widths = tip_at_high_end ? high : low;
    ramp = tip_at_high_end ? high_ramp : low_ramp;
  }
  const Eigen::Vector2d towards_shaft = tip_at_high_end ? -frame.axis : frame.axis;
  // Too few edge points on a cone that the border cuts: the tip is too near the edge of the view.
  // Twice the ramp: a border cutting the cone also shortens the ramp the width profile shows.
  const bool cone_cut = border_from_tip <= 2.0 * ramp.length + settings.profile_half_length_px;
  auto too_few = [&](const std::string& what) {
    if (!cone_cut) return Fail(result, ToolTipFailure::kTooFewEdgePoints, what);
    return Fail(result, ToolTipFailure::kTipOutOfView,
                what + ", with the image border across the cone " + Num(border_from_tip) +
                    " px from its tip");
  };

  // 3. Rough flanks from the outline, between the apex's blur and the cone-shaft junction.
  const auto [s_start, s_end] = FlankRegion(ramp, settings);
  std::array<std::vector<Eigen::Vector2d>, 2> outline;
  for (std::size_t i = 0; i < widths.s.size(); ++i) {
    if (widths.s[i] < s_start || widths.s[i] > s_end) continue;
    outline[0].push_back(widths.side_minus[i]);
    outline[1].push_back(widths.side_plus[i]);
  }
  std::array<Line, 2> lines;
  for (int k = 0; k < 2; ++k) {
    const RobustLine fit =
        FitLineRobust(outline[k], settings.tukey_c, std::max(settings.min_edge_sigma_px, 0.3));
    if (!fit.ok || fit.inliers < 3) {
      return too_few("the cone's outline has " + std::to_string(outline[k].size()) +
                     " slices between " + Num(s_start) + " and " + Num(s_end) + " px from its end");
    }
    Line seed;
    seed.direction = towards_shaft;
    seed.outward = k == 0 ? -frame.across : frame.across;
    lines[k] = Oriented(fit, seed);
  }
  auto parallel = [&](const std::array<Line, 2>& l) {
    const double angle = OpeningAngle(l[0], l[1]);
    return angle < settings.min_opening_angle_rad || angle > kPi - settings.min_opening_angle_rad;
  };
  if (parallel(lines)) {
    return Fail(result, ToolTipFailure::kFlanksParallel,
                "the cone's outlines are " + Num(RadToDeg(OpeningAngle(lines[0], lines[1]))) +
                    " deg apart (min_opening_angle_rad " +
                    Num(RadToDeg(settings.min_opening_angle_rad)) + " deg)");
  }
  std::optional<Eigen::Vector2d> apex = Intersect(lines[0], lines[1]);
  if (!apex) return Fail(result, ToolTipFailure::kFlanksParallel, "the outlines do not meet");
  // Where along each flank to take profiles: the outline's extent, from the apex.
  std::array<double, 2> d_lo{}, d_hi{};
  for (int k = 0; k < 2; ++k) {
    d_lo[k] = std::numeric_limits<double>::infinity();
    d_hi[k] = -std::numeric_limits<double>::infinity();
    for (const Eigen::Vector2d& p : outline[k]) {
      const double d = (p - *apex).dot(lines[k].direction);
      d_lo[k] = std::min(d_lo[k], d);
      d_hi[k] = std::max(d_hi[k], d);
    }
  }

  // 4 and 5. Sub-pixel edges across each flank, robust lines, again across the refined lines.
  std::array<RobustLine, 2> fits;
  std::array<int, 2> edge_counts{};
  for (int iteration = 0; iteration < settings.refinement_iterations; ++iteration) {
    for (int k = 0; k < 2; ++k) {
      const FlankEdges edges =
          SampleFlank(image, *apex, lines[k], d_lo[k], d_hi[k], blob.tool_grey, settings);
      edge_counts[k] = static_cast<int>(edges.points.size());
      if (edge_counts[k] < settings.min_edge_points && edges.outside > 0) {
        return Fail(result, ToolTipFailure::kTipOutOfView,
                    "flank " + std::to_string(k) + " runs out of the image: " +
                        std::to_string(edges.outside) + " of its profiles leave it, " +
                        std::to_string(edge_counts[k]) + " edge points remain (min_edge_points " +
                        std::to_string(settings.min_edge_points) + ")");
      }
      if (edge_counts[k] < settings.min_edge_points) {
        return too_few("flank " + std::to_string(k) + " has " + std::to_string(edge_counts[k]) +
                       " edge points on " + std::to_string(edges.profiles) +
                       " profiles (min_edge_points " + std::to_string(settings.min_edge_points) +
                       ")");
      }
      fits[k] = FitLineRobust(edges.points, settings.tukey_c, settings.min_edge_sigma_px);
      lines[k] = Oriented(fits[k], lines[k]);
    }
    if (parallel(lines)) {
      return Fail(result, ToolTipFailure::kFlanksParallel,
                  "the flanks are " + Num(RadToDeg(OpeningAngle(lines[0], lines[1]))) +
                      " deg apart (min_opening_angle_rad " +
                      Num(RadToDeg(settings.min_opening_angle_rad)) + " deg)");
    }
    apex = Intersect(lines[0], lines[1]);
    if (!apex) return Fail(result, ToolTipFailure::kFlanksParallel, "the flanks do not meet");
  }

  // The result, then its checks.
  result.tip_px = *apex;
  result.opening_angle_rad = OpeningAngle(lines[0], lines[1]);
  result.axis_direction = (lines[0].direction + lines[1].direction).normalized();
  result.score = 1.0;
  Eigen::Matrix2d normals;
  Eigen::Vector2d variances;
  for (int k = 0; k < 2; ++k) {
    ToolTipFlank& flank = result.flanks[k];
    flank.point_px = lines[k].point;
    flank.direction = lines[k].direction;
    flank.num_edge_points = edge_counts[k];
    flank.num_inliers = fits[k].inliers;
    flank.residual_rms_px = fits[k].rms;
    flank.max_residual_px = fits[k].max_abs;
    result.score = std::min(result.score, static_cast<double>(fits[k].inliers) / edge_counts[k]);
    // The line's offset at its centroid and its angle are independent; at the tip, D px from
    // the centroid, they shift the line by var = sigma^2 (1 / n + D^2 / sum d^2).
    const double sigma2 = fits[k].rms * fits[k].rms;
    const double along = (*apex - lines[k].point).dot(lines[k].direction);
    variances(k) = sigma2 * (1.0 / std::max(1, fits[k].inliers) +
                             along * along / std::max(fits[k].spread2, 1e-12));
    normals.row(k) = Perp(lines[k].direction).transpose();
  }
  const Eigen::Matrix2d inverse = normals.inverse();
  result.tip_std_px = std::sqrt((inverse * variances.asDiagonal() * inverse.transpose()).trace());

  for (int k = 0; k < 2; ++k) {
    const ToolTipFlank& flank = result.flanks[k];
    if (flank.num_inliers < settings.min_edge_points) {
      return too_few("flank " + std::to_string(k) + " keeps " + std::to_string(flank.num_inliers) +
                     " inliers of " + std::to_string(flank.num_edge_points) +
                     " edge points (min_edge_points " + std::to_string(settings.min_edge_points) +
                     ")");
    }
    const double inlier_fraction = static_cast<double>(flank.num_inliers) / flank.num_edge_points;
    if (flank.residual_rms_px > settings.max_residual_rms_px ||
        inlier_fraction < settings.min_inlier_fraction) {
      return Fail(result, ToolTipFailure::kResidualsTooLarge,
                  "flank " + std::to_string(k) + " fits its line to " + Num(flank.residual_rms_px) +
                      " px RMS (max_residual_rms_px " + Num(settings.max_residual_rms_px) +
                      ") with " + Num(inlier_fraction) +
                      " of its edge points (min_inlier_fraction " +
                      Num(settings.min_inlier_fraction) + ")");
    }
  }
  const double m = settings.border_margin_px;
  if (!(result.tip_px.x() >= m && result.tip_px.y() >= m &&
        result.tip_px.x() <= image.cols - 1 - m && result.tip_px.y() <= image.rows - 1 - m)) {
    return Fail(result, ToolTipFailure::kTipOutOfView,
                "the tip (" + Num(result.tip_px.x()) + ", " + Num(result.tip_px.y()) +
                    ") px is within border_margin_px " + std::to_string(settings.border_margin_px) +
                    " of the edge of the " + std::to_string(image.cols) + " x " +
                    std::to_string(image.rows) + " image");
  }
  result.found = true;
  result.failure = ToolTipFailure::kNone;
  return result;
}

}  // namespace cellsrv::vision
