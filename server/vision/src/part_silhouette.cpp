// The 2D coarse pose from the overhead camera; see part_silhouette.h.

#include "cellsrv/vision/part_silhouette.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>

#include <fmt/format.h>
#include <json/json.h>
#include <Eigen/Geometry>
#include <opencv2/imgproc.hpp>

namespace cellsrv::vision {

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kGridMm = 0.25;  // raster of the seen outline's distance transform
constexpr int kScoredPoints = 400;
constexpr int kSilhouetteJsonVersion = 1;

Eigen::Matrix2d Rot(double a) {
  Eigen::Matrix2d R;
  R << std::cos(a), -std::sin(a), std::sin(a), std::cos(a);
  return R;
}

double Wrap(double a) {
  while (a > kPi) a -= 2.0 * kPi;
  while (a <= -kPi) a += 2.0 * kPi;
  return a;
}

// Area and centroid of a closed polygon (shoelace).
void PolygonCentroid(const std::vector<Eigen::Vector2d>& poly, double* area,
                     Eigen::Vector2d* centroid) {
  double a = 0.0;
  Eigen::Vector2d c = Eigen::Vector2d::Zero();
  for (std::size_t i = 0; i < poly.size(); ++i) {
    const Eigen::Vector2d& p = poly[i];
    const Eigen::Vector2d& q = poly[(i + 1) % poly.size()];
    const double cross = p.x() * q.y() - q.x() * p.y();
    a += cross;
    c += (p + q) * cross;
  }
  *area = 0.5 * std::abs(a);
  *centroid = std::abs(a) > 1e-12 ? Eigen::Vector2d(c / (3.0 * a)) : poly.front();
}

// The distance transform of an outline rasterised about `origin` [mm per cell: kGridMm].
struct OutlineDistance {
  cv::Mat distance;  // CV_32F, in cells
  Eigen::Vector2d origin = Eigen::Vector2d::Zero();

  explicit OutlineDistance(const std::vector<Eigen::Vector2d>& outline) {
    Eigen::Vector2d lo = outline.front();
    Eigen::Vector2d hi = outline.front();
    for (const Eigen::Vector2d& p : outline) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
    const double margin = 0.5 * (hi - lo).maxCoeff() + 10.0;
    origin = lo - Eigen::Vector2d::Constant(margin);
    const Eigen::Vector2d size =
        (hi - lo) / kGridMm + Eigen::Vector2d::Constant(2 * margin / kGridMm);
    cv::Mat edges(static_cast<int>(size.y()) + 1, static_cast<int>(size.x()) + 1, CV_8UC1,
                  cv::Scalar(255));
    for (const Eigen::Vector2d& p : outline) {
      const Eigen::Vector2d c = (p - origin) / kGridMm;
      edges.at<std::uint8_t>(static_cast<int>(std::lround(c.y())),
                             static_cast<int>(std::lround(c.x()))) = 0;
    }
    cv::distanceTransform(edges, distance, cv::DIST_L2, cv::DIST_MASK_PRECISE);
  }

  // [mm]; far outside the raster, a large value.
  double At(const Eigen::Vector2d& p) const {
    const Eigen::Vector2d c = (p - origin) / kGridMm;
    const int x = static_cast<int>(std::lround(c.x()));
    const int y = static_cast<int>(std::lround(c.y()));
    if (x < 0 || y < 0 || x >= distance.cols || y >= distance.rows) return 50.0;
    return kGridMm * distance.at<float>(y, x);
  }
};

}  // namespace

const char* ToString(SilhouetteFailure failure) {
  switch (failure) {
    case SilhouetteFailure::kNone:
      return "none";
    case SilhouetteFailure::kInvalidInput:
      return "invalid input";
    case SilhouetteFailure::kNoPart:
      return "no part";
    case SilhouetteFailure::kSeveralParts:
      return "several parts";
    case SilhouetteFailure::kOutOfView:
      return "out of view";
    case SilhouetteFailure::kPoorMatch:
      return "poor match";
  }
  return "unknown";
}

SilhouetteFailure SeenOutline(const cv::Mat& image, const cv::Mat& background,
                              const SilhouetteSettings& settings,
                              std::vector<cv::Point>* outline_px, int* regions,
                              std::string* message) {
  *regions = 0;
  outline_px->clear();
  if (image.empty() || image.type() != CV_8UC1 || background.size() != image.size() ||
      background.type() != image.type()) {
    *message = "the image and the background must be non-empty CV_8UC1 images of one size";
    return SilhouetteFailure::kInvalidInput;
  }
  cv::Mat difference;
  cv::absdiff(image, background, difference);
  cv::Mat mask;
  cv::threshold(difference, mask, settings.difference_threshold, 255, cv::THRESH_BINARY);
  cv::morphologyEx(mask, mask, cv::MORPH_OPEN, cv::Mat::ones(3, 3, CV_8UC1));
  cv::Mat labels;
  cv::Mat stats;
  cv::Mat centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  int largest = -1;
  int largest_area = 0;
  for (int i = 1; i < n; ++i) {
    const int area = stats.at<int>(i, cv::CC_STAT_AREA);
    if (area >= settings.min_area_px && area > largest_area) {
      largest = i;
      largest_area = area;
    }
  }
  if (largest < 0) {
    *message = fmt::format(
        "nothing in view differs from the background by {} grey levels over "
        "{} pixels or more: no part",
        settings.difference_threshold, settings.min_area_px);
    return SilhouetteFailure::kNoPart;
  }
  for (int i = 1; i < n; ++i) {
    const int area = stats.at<int>(i, cv::CC_STAT_AREA);
    if (area >= settings.min_area_px &&
        area >= settings.second_part_fraction * static_cast<double>(largest_area)) {
      ++*regions;
    }
  }
  if (*regions > 1) {
    *message = fmt::format(
        "{} regions the size of a part are in view (the largest {} px): "
        "one part at a time",
        *regions, largest_area);
    return SilhouetteFailure::kSeveralParts;
  }
  const int x0 = stats.at<int>(largest, cv::CC_STAT_LEFT);
  const int y0 = stats.at<int>(largest, cv::CC_STAT_TOP);
  if (x0 <= 0 || y0 <= 0 || x0 + stats.at<int>(largest, cv::CC_STAT_WIDTH) >= image.cols ||
      y0 + stats.at<int>(largest, cv::CC_STAT_HEIGHT) >= image.rows) {
    *message = "the part touches the image's border: it is not all in view";
    return SilhouetteFailure::kOutOfView;
  }
  cv::Mat region = labels == largest;
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(region, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  const auto outer =
      std::max_element(contours.begin(), contours.end(),
                       [](const auto& a, const auto& b) { return a.size() < b.size(); });
  *outline_px = std::move(*outer);
  return SilhouetteFailure::kNone;
}

std::vector<Eigen::Vector2d> OutlineOnPlane(const std::vector<cv::Point>& outline_px,
                                            const OverheadCameraModel& camera,
                                            double plane_height_mm) {
  std::vector<Eigen::Vector2d> out;
  out.reserve(outline_px.size());
  for (const cv::Point& px : outline_px) {
    const auto p = camera.PixelToPlane(Eigen::Vector2d(px.x, px.y), plane_height_mm);
    if (p) out.emplace_back(p->x(), p->y());
  }
  return out;
}

PartSilhouette LearnSilhouette(const cv::Mat& image, const cv::Mat& background,
                               const OverheadCameraModel& camera, double plane_height_mm,
                               const Eigen::Vector2d& xy_mm, double yaw_rad,
                               const SilhouetteSettings& settings) {
  std::vector<cv::Point> outline_px;
  int regions = 0;
  std::string message;
  const SilhouetteFailure failure =
      SeenOutline(image, background, settings, &outline_px, &regions, &message);
  if (failure != SilhouetteFailure::kNone) {
    throw std::invalid_argument("the reference silhouette: " + message);
  }
  const std::vector<Eigen::Vector2d> outline = OutlineOnPlane(outline_px, camera, plane_height_mm);
  if (outline.size() < 16) {
    throw std::invalid_argument(
        "the reference silhouette: its outline does not map onto the "
        "plane");
  }
  PartSilhouette s;
  s.plane_height_mm = plane_height_mm;
  const Eigen::Matrix2d R = Rot(yaw_rad);
  for (const Eigen::Vector2d& p : outline) s.outline_part_mm.push_back(R.transpose() * (p - xy_mm));
  PolygonCentroid(s.outline_part_mm, &s.area_mm2, &s.centroid_part_mm);
  const SilhouetteLocateResult self = LocateSilhouette(image, background, camera, s, settings);
  if (self.ok() && self.symmetric) {
    s.symmetric = true;
    s.symmetric_yaw_rad = Wrap(self.symmetric_yaw_rad - self.yaw_rad);
  }
  return s;
}

std::string SilhouetteToJson(const PartSilhouette& silhouette) {
  Json::Value v(Json::objectValue);
  v["version"] = kSilhouetteJsonVersion;
  Json::Value outline(Json::arrayValue);
  for (const Eigen::Vector2d& p : silhouette.outline_part_mm) {
    Json::Value xy(Json::arrayValue);
    xy.append(p.x());
    xy.append(p.y());
    outline.append(xy);
  }
  v["outline_part_mm"] = outline;
  Json::Value centroid(Json::arrayValue);
  centroid.append(silhouette.centroid_part_mm.x());
  centroid.append(silhouette.centroid_part_mm.y());
  v["centroid_part_mm"] = centroid;
  v["area_mm2"] = silhouette.area_mm2;
  v["plane_height_mm"] = silhouette.plane_height_mm;
  v["symmetric"] = silhouette.symmetric;
  v["symmetric_yaw_rad"] = silhouette.symmetric_yaw_rad;
  Json::StreamWriterBuilder builder;
  builder["indentation"] = "";
  builder["precision"] = 17;
  return Json::writeString(builder, v);
}

PartSilhouette SilhouetteFromJson(std::string_view json) {
  Json::Value v;
  std::string errors;
  const Json::CharReaderBuilder builder;
  const std::unique_ptr<Json::CharReader> reader(builder.newCharReader());
  if (!reader->parse(json.data(), json.data() + json.size(), &v, &errors) || !v.isObject()) {
    throw std::invalid_argument("the silhouette is not a JSON object: " + errors);
  }
  if (!v["version"].isInt() || v["version"].asInt() != kSilhouetteJsonVersion) {
    throw std::invalid_argument(
        fmt::format("silhouette JSON: \"version\" must be {}", kSilhouetteJsonVersion));
  }
  const auto number = [&](const Json::Value& n, const char* what) {
    if (!n.isNumeric() || !std::isfinite(n.asDouble())) {
      throw std::invalid_argument(fmt::format("silhouette JSON: {} must be a finite number", what));
    }
    return n.asDouble();
  };
  const auto point = [&](const Json::Value& p, const char* what) {
    if (!p.isArray() || p.size() != 2) {
      throw std::invalid_argument(fmt::format("silhouette JSON: {} must be [x, y]", what));
    }
    return Eigen::Vector2d(number(p[0], what), number(p[1], what));
  };
  PartSilhouette s;
  const Json::Value& outline = v["outline_part_mm"];
  if (!outline.isArray() || outline.size() < 16) {
    throw std::invalid_argument(
        "silhouette JSON: \"outline_part_mm\" must be an array of at least 16 points");
  }
  for (const Json::Value& p : outline) s.outline_part_mm.push_back(point(p, "outline_part_mm"));
  s.centroid_part_mm = point(v["centroid_part_mm"], "centroid_part_mm");
  s.area_mm2 = number(v["area_mm2"], "area_mm2");
  s.plane_height_mm = number(v["plane_height_mm"], "plane_height_mm");
  if (!v["symmetric"].isBool()) {
    throw std::invalid_argument("silhouette JSON: \"symmetric\" must be true or false");
  }
  s.symmetric = v["symmetric"].asBool();
  s.symmetric_yaw_rad = number(v["symmetric_yaw_rad"], "symmetric_yaw_rad");
  return s;
}

SilhouetteLocateResult LocateSilhouette(const cv::Mat& image, const cv::Mat& background,
                                        const OverheadCameraModel& camera,
                                        const PartSilhouette& reference,
                                        const SilhouetteSettings& settings) {
  SilhouetteLocateResult result;
  if (reference.outline_part_mm.size() < 16) {
    result.failure = SilhouetteFailure::kInvalidInput;
    result.message = "the reference silhouette has no outline";
    return result;
  }
  std::vector<cv::Point> outline_px;
  result.failure =
      SeenOutline(image, background, settings, &outline_px, &result.regions, &result.message);
  if (!result.ok()) return result;
  const std::vector<Eigen::Vector2d> top =
      OutlineOnPlane(outline_px, camera, reference.plane_height_mm);
  if (top.size() < 16) {
    result.failure = SilhouetteFailure::kInvalidInput;
    result.message = "the part's outline does not map onto the plane";
    return result;
  }
  double seen_area = 0.0;
  Eigen::Vector2d seen_centroid;
  PolygonCentroid(top, &seen_area, &seen_centroid);
  // Away from the camera's axis, the outline facing the axis is the walls' foot, not the top's
  // edge: the outline is mapped onto the table too, and each reference point pairs with the
  // nearer of the two (the wrong one is off by the height times the distance from the axis
  // over the camera's height).
  const std::vector<Eigen::Vector2d> foot =
      OutlineOnPlane(outline_px, camera, camera.table_height_mm);
  std::vector<Eigen::Vector2d> seen = top;
  seen.insert(seen.end(), foot.begin(), foot.end());
  const OutlineDistance field(seen);

  // The reference outline thinned to kScoredPoints, about its centroid.
  std::vector<Eigen::Vector2d> ref;
  const std::size_t stride =
      std::max<std::size_t>(1, reference.outline_part_mm.size() / kScoredPoints);
  for (std::size_t i = 0; i < reference.outline_part_mm.size(); i += stride) {
    ref.push_back(reference.outline_part_mm[i] - reference.centroid_part_mm);
  }
  const auto mean_distance = [&](double yaw, const Eigen::Vector2d& centre) {
    const Eigen::Matrix2d R = Rot(yaw);
    double sum = 0.0;
    for (const Eigen::Vector2d& q : ref) sum += field.At(R * q + centre);
    return sum / static_cast<double>(ref.size());
  };

  // A full turn, centroid on centroid.
  const int steps = static_cast<int>(std::ceil(2.0 * kPi / settings.coarse_step_rad));
  std::vector<double> cost(static_cast<std::size_t>(steps));
  for (int k = 0; k < steps; ++k) {
    cost[static_cast<std::size_t>(k)] = mean_distance(k * settings.coarse_step_rad, seen_centroid);
  }
  const auto best = std::min_element(cost.begin(), cost.end());
  const double best_yaw = static_cast<double>(best - cost.begin()) * settings.coarse_step_rad;

  // 2D point-to-point refinement against the seen outline (nearest by brute force).
  // The gate tightens to a few times the pairs' median distance: where the camera sees a wall
  // (away from its axis), the outline is the wall's foot, further out than the top's edge the
  // reference holds; those stretches are left out and the top's edges seen fit.
  Eigen::Matrix2d R = Rot(best_yaw);
  Eigen::Vector2d t = seen_centroid;  // the reference centroid's place
  double gate2 = 25.0;                // 5 mm: the same stretch of outline
  std::vector<double> distances;
  for (int it = 0; it < settings.refine_iterations; ++it) {
    Eigen::Vector2d mean_p = Eigen::Vector2d::Zero();
    Eigen::Vector2d mean_q = Eigen::Vector2d::Zero();
    std::vector<std::pair<Eigen::Vector2d, Eigen::Vector2d>> pairs;
    distances.clear();
    for (const Eigen::Vector2d& q : ref) {
      const Eigen::Vector2d p = R * q + t;
      double best_d2 = std::numeric_limits<double>::infinity();
      Eigen::Vector2d nearest = p;
      for (const Eigen::Vector2d& s : seen) {
        const double d2 = (s - p).squaredNorm();
        if (d2 < best_d2) {
          best_d2 = d2;
          nearest = s;
        }
      }
      distances.push_back(std::sqrt(best_d2));
      if (best_d2 > gate2) continue;
      pairs.emplace_back(q, nearest);
      mean_q += q;
      mean_p += nearest;
    }
    if (pairs.size() < 8) break;
    mean_q /= static_cast<double>(pairs.size());
    mean_p /= static_cast<double>(pairs.size());
    Eigen::Matrix2d H = Eigen::Matrix2d::Zero();
    for (const auto& [q, p] : pairs) H += (q - mean_q) * (p - mean_p).transpose();
    const double yaw = std::atan2(H(0, 1) - H(1, 0), H(0, 0) + H(1, 1));
    const Eigen::Matrix2d R_new = Rot(yaw);
    const Eigen::Vector2d t_new = mean_p - R_new * mean_q;
    const double moved = (t_new - t).norm() + std::abs(Wrap(yaw - std::atan2(R(1, 0), R(0, 0))));
    R = R_new;
    t = t_new;
    std::nth_element(distances.begin(),
                     distances.begin() + static_cast<std::ptrdiff_t>(distances.size() / 2),
                     distances.end());
    const double gate = std::max(0.3, 3.0 * distances[distances.size() / 2]);
    const bool tightened = gate * gate < 0.8 * gate2;
    gate2 = std::min(gate2, gate * gate);
    if (moved < 1e-6 && !tightened) break;
  }
  const double yaw = std::atan2(R(1, 0), R(0, 0));
  result.yaw_rad = Wrap(yaw);
  // The part frame's origin: the reference centroid is at t.
  result.xy_mm = t - R * reference.centroid_part_mm;
  result.mean_distance_mm = mean_distance(yaw, t);
  result.score = 1.0 / (1.0 + result.mean_distance_mm);

  // Symmetric: another local minimum far enough away, nearly as good.
  for (int k = 0; k < steps; ++k) {
    const double c = cost[static_cast<std::size_t>(k)];
    const double a = k * settings.coarse_step_rad;
    const double prev = cost[static_cast<std::size_t>((k + steps - 1) % steps)];
    const double next = cost[static_cast<std::size_t>((k + 1) % steps)];
    if (c <= prev && c <= next && std::abs(Wrap(a - best_yaw)) > settings.symmetry_separation_rad &&
        c < *best + settings.symmetry_margin_mm) {
      result.symmetric = true;
      result.symmetric_yaw_rad = Wrap(a);
      break;
    }
  }
  if (result.mean_distance_mm > settings.max_mean_distance_mm) {
    result.failure = SilhouetteFailure::kPoorMatch;
    result.message = fmt::format(
        "the silhouette matches the reference at best {:.2f} mm apart on average (limit {:.2f}): "
        "another part, or not the reference's face up",
        result.mean_distance_mm, settings.max_mean_distance_mm);
  }
  return result;
}

}  // namespace cellsrv::vision
