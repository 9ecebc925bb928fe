#pragma once

// A small line plot drawn with OpenCV into a PNG: one series y(x) as a polyline on labelled axes
// with ticks and their values, a title and a subtitle. cellctl's `run show --plot` draws a run's
// tracking error along the path with it (run.h, WriteTrackingErrorPng).

#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace cellctl {

/// A line of text in a PNG, anchored at its left end, its centre or its right end.
enum class Anchor { kLeft, kCentre, kRight };
void Text(cv::Mat& img, const std::string& text, cv::Point at, Anchor anchor, double scale = 0.5,
          const cv::Scalar& colour = cv::Scalar(0, 0, 0));

/// A tick spacing of 1, 2 or 5 times a power of ten, at least `raw` (> 0).
double NiceStep(double raw);
/// Decimals that tell ticks `step` apart.
int StepDecimals(double step);

/// Encodes `image` as PNG into the file `path`; false with `error` set when it cannot.
bool WritePng(const cv::Mat& image, const std::string& path, std::string& error);

/// The size of the PNG that WriteLinePlotPng writes [px].
inline constexpr int kPlotPngWidthPx = 960;
inline constexpr int kPlotPngHeightPx = 540;

struct PlotPoint {
  double x = 0.0;
  double y = 0.0;
};

struct LinePlot {
  std::string title;     ///< the first line above the plot
  std::string subtitle;  ///< a second, smaller line; may be empty
  std::string x_label;   ///< e.g. "arc length s [mm]"
  std::string y_label;   ///< e.g. "tracking error [mm]"
  /// The series, in order of x; non-finite points are left out.
  std::vector<PlotPoint> points;
  /// Consecutive points further apart than this in x are not joined (a gap in the series is
  /// drawn as one); 0 joins all.
  double max_gap_x = 0.0;
  /// The axes' ranges; unset: the series' own (with a margin above for y).
  std::optional<double> x_min, x_max, y_min, y_max;
  /// Written inside the plot when the series has no point.
  std::string empty_note = "no data";
};

/// Draws `plot` to a PNG file at `path` (kPlotPngWidthPx x kPlotPngHeightPx, RGB): white
/// background, the plot area framed, a light grid at the ticks, tick values at 1-2-5 steps, the
/// axis labels, the title and subtitle above, the series as an anti-aliased polyline. Returns
/// false with `error` set when it cannot encode or write the file.
bool WriteLinePlotPng(const std::string& path, const LinePlot& plot, std::string& error);

}  // namespace cellctl
