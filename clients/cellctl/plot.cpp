// The line plot of plot.h, drawn with OpenCV.

#include "plot.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <fstream>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace cellctl {

namespace {

// Layout [px]: the plot area inside the image, room for the title above and the ticks below.
constexpr int kW = kPlotPngWidthPx, kH = kPlotPngHeightPx;
constexpr int kLeft = 84, kRight = 28, kTop = 88, kBottom = 62;
constexpr int kPlotW = kW - kLeft - kRight, kPlotH = kH - kTop - kBottom;
constexpr int kTicks = 8;  // about this many ticks per axis

// Colours (BGR).
const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kGrey(110, 110, 110);
const cv::Scalar kGrid(228, 228, 228);
const cv::Scalar kSeries(200, 60, 0);

// A text cut to `max_chars`, with "..." when it was longer.
std::string Cut(const std::string& text, std::size_t max_chars) {
  return text.size() <= max_chars ? text : text.substr(0, max_chars - 3) + "...";
}

std::string TickText(double value, int decimals) {
  return fmt::format("{:.{}f}", std::abs(value) < 1e-12 ? 0.0 : value, decimals);
}

struct Range {
  double lo = 0.0;
  double hi = 1.0;
};

// The axis range: the one given, else the data's; never empty.
Range AxisRange(std::optional<double> lo, std::optional<double> hi, double data_lo, double data_hi,
                double top_margin) {
  Range r;
  const bool data = data_lo <= data_hi;
  r.lo = lo ? *lo : data ? data_lo : 0.0;
  r.hi = hi ? *hi : data ? data_hi + top_margin * (data_hi - (lo ? *lo : data_lo)) : r.lo + 1.0;
  if (!(r.hi > r.lo)) {
    const double pad = std::max(std::abs(r.lo) * 0.05, 0.5);
    if (!lo) r.lo -= pad;
    r.hi = r.lo + std::max(2.0 * pad, r.hi - r.lo);
  }
  return r;
}

// A pixel coordinate, kept within a few image sizes so that far outliers cannot overflow.
int Pixel(double v) { return static_cast<int>(std::lround(std::clamp(v, -4.0 * kW, 5.0 * kW))); }

}  // namespace

double NiceStep(double raw) {
  const double power = std::pow(10.0, std::floor(std::log10(raw)));
  const double m = raw / power;
  return (m <= 1.0 ? 1.0 : m <= 2.0 ? 2.0 : m <= 5.0 ? 5.0 : 10.0) * power;
}

int StepDecimals(double step) {
  return std::max(0, static_cast<int>(-std::floor(std::log10(step) + 1e-9)));
}

void Text(cv::Mat& img, const std::string& text, cv::Point at, Anchor anchor, double scale,
          const cv::Scalar& colour) {
  int baseline = 0;
  const cv::Size size = cv::getTextSize(text, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &baseline);
  if (anchor == Anchor::kCentre) at.x -= size.width / 2;
  if (anchor == Anchor::kRight) at.x -= size.width;
  cv::putText(img, text, at, cv::FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv::LINE_AA);
}

bool WritePng(const cv::Mat& image, const std::string& path, std::string& error) {
  std::vector<unsigned char> png;
  try {
    if (!cv::imencode(".png", image, png)) {
      error = "the PNG encoder failed";
      return false;
    }
  } catch (const cv::Exception& e) {
    error = e.what();
    return false;
  }
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  file.write(reinterpret_cast<const char*>(png.data()), static_cast<std::streamsize>(png.size()));
  file.close();
  if (!file) {
    error = "cannot write " + path;
    return false;
  }
  return true;
}

bool WriteLinePlotPng(const std::string& path, const LinePlot& plot, std::string& error) {
  cv::Mat img(kH, kW, CV_8UC3, cv::Scalar(255, 255, 255));

  std::vector<PlotPoint> points;
  double x_lo = INFINITY, x_hi = -INFINITY, y_lo = INFINITY, y_hi = -INFINITY;
  for (const PlotPoint& p : plot.points) {
    if (!std::isfinite(p.x) || !std::isfinite(p.y)) continue;
    points.push_back(p);
    x_lo = std::min(x_lo, p.x);
    x_hi = std::max(x_hi, p.x);
    y_lo = std::min(y_lo, p.y);
    y_hi = std::max(y_hi, p.y);
  }
  const Range xr = AxisRange(plot.x_min, plot.x_max, x_lo, x_hi, 0.0);
  const Range yr = AxisRange(plot.y_min, plot.y_max, y_lo, y_hi, 0.08);
  // Plot-area coordinates (origin at its top-left corner), y up.
  const auto at = [&](double x, double y) {
    return cv::Point(Pixel((x - xr.lo) / (xr.hi - xr.lo) * kPlotW),
                     Pixel(kPlotH - (y - yr.lo) / (yr.hi - yr.lo) * kPlotH));
  };

  // Grid, ticks and their values.
  const double x_step = NiceStep((xr.hi - xr.lo) / kTicks);
  const double y_step = NiceStep((yr.hi - yr.lo) / kTicks);
  for (auto k = static_cast<std::int64_t>(std::ceil(xr.lo / x_step - 1e-9));
       static_cast<double>(k) * x_step <= xr.hi + 1e-9 * x_step; ++k) {
    const double x = static_cast<double>(k) * x_step;
    const int px = kLeft + at(x, yr.lo).x;
    cv::line(img, {px, kTop}, {px, kTop + kPlotH}, kGrid, 1);
    cv::line(img, {px, kTop + kPlotH}, {px, kTop + kPlotH + 6}, kBlack, 1);
    Text(img, TickText(x, StepDecimals(x_step)), {px, kTop + kPlotH + 22}, Anchor::kCentre);
  }
  for (auto k = static_cast<std::int64_t>(std::ceil(yr.lo / y_step - 1e-9));
       static_cast<double>(k) * y_step <= yr.hi + 1e-9 * y_step; ++k) {
    const double y = static_cast<double>(k) * y_step;
    const int py = kTop + at(xr.lo, y).y;
    cv::line(img, {kLeft, py}, {kLeft + kPlotW, py}, kGrid, 1);
    cv::line(img, {kLeft - 6, py}, {kLeft, py}, kBlack, 1);
    Text(img, TickText(y, StepDecimals(y_step)), {kLeft - 9, py + 5}, Anchor::kRight);
  }
  Text(img, plot.x_label, {kLeft + kPlotW / 2, kTop + kPlotH + 48}, Anchor::kCentre, 0.55);
  Text(img, plot.y_label, {8, kTop - 12}, Anchor::kLeft, 0.5);

  // The series, clipped to the plot area (drawn into a view of it), split at its gaps.
  cv::Mat area = img(cv::Rect(kLeft, kTop, kPlotW + 1, kPlotH + 1));
  std::vector<std::vector<cv::Point>> runs;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const bool gap = i == 0 || (plot.max_gap_x > 0.0 &&
                                std::abs(points[i].x - points[i - 1].x) > plot.max_gap_x);
    if (gap) runs.emplace_back();
    runs.back().push_back(at(points[i].x, points[i].y));
  }
  for (const auto& run : runs) {
    if (run.size() == 1) {
      cv::circle(area, run.front(), 2, kSeries, cv::FILLED, cv::LINE_AA);
    } else {
      cv::polylines(area, run, false, kSeries, 2, cv::LINE_AA);
    }
  }
  if (points.empty()) {
    Text(img, Cut(plot.empty_note, 100), {kLeft + kPlotW / 2, kTop + kPlotH / 2}, Anchor::kCentre,
         0.6, kGrey);
  }
  cv::rectangle(img, {kLeft, kTop}, {kLeft + kPlotW, kTop + kPlotH}, kBlack, 1);

  Text(img, Cut(plot.title, 80), {8, 24}, Anchor::kLeft, 0.62);
  if (!plot.subtitle.empty()) Text(img, Cut(plot.subtitle, 115), {8, 48}, Anchor::kLeft, 0.48);

  return WritePng(img, path, error);
}

}  // namespace cellctl
