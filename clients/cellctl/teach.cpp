// cellctl's teaching commands (`model create|get|list|delete`, `teach locate|coarse|fine`,
// `session create|get|delete|locate|choose|align|record|finish`, `path get|list|delete|export`),
// the text forms of their results, the locate drawings and the path export formats.

#include "teach.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <string_view>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "client.h"
#include "output.h"
#include "plot.h"

namespace cellctl {

namespace v1 = cell::v1;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kRadPerDeg = kPi / 180.0;

const std::map<std::string, v1::EdgeType>& EdgeTypeWords() {
  static const std::map<std::string, v1::EdgeType> kWords = {{"corner", v1::EDGE_TYPE_CORNER},
                                                             {"fillet", v1::EDGE_TYPE_FILLET},
                                                             {"step", v1::EDGE_TYPE_STEP},
                                                             {"groove", v1::EDGE_TYPE_GROOVE},
                                                             {"lap", v1::EDGE_TYPE_LAP}};
  return kWords;
}

const std::map<std::string, v1::PathKind>& PathKindWords() {
  static const std::map<std::string, v1::PathKind> kWords = {{"coarse", v1::PATH_KIND_COARSE},
                                                             {"fine", v1::PATH_KIND_FINE}};
  return kWords;
}

// "FOUND" for EDGE_LOCATE_STATUS_FOUND; the number for a value the proto does not define.
std::string StatusWord(v1::EdgeLocateStatus status) {
  if (!v1::EdgeLocateStatus_IsValid(status)) return std::to_string(static_cast<int>(status));
  const std::string name = v1::EdgeLocateStatus_Name(status);
  constexpr std::string_view kPrefix = "EDGE_LOCATE_STATUS_";
  return name.rfind(kPrefix, 0) == 0 ? name.substr(kPrefix.size()) : name;
}

// "  \"display name\"" after a resource name, unless it only repeats the id.
std::string DisplaySuffix(const std::string& name, const std::string& display_name) {
  if (display_name.empty()) return "";
  const auto slash = name.find('/');
  if (slash != std::string::npos && name.compare(slash + 1, std::string::npos, display_name) == 0) {
    return "";
  }
  return "  \"" + display_name + "\"";
}

// The valid, finite points of a profile in the laser plane (y, z) [mm].
std::vector<std::pair<double, double>> ValidPoints(const v1::Profile& p) {
  std::vector<std::pair<double, double>> points;
  const int n = std::min({p.y_mm_size(), p.z_mm_size(), p.valid_size()});
  points.reserve(static_cast<std::size_t>(std::max(0, n)));
  for (int i = 0; i < n; ++i) {
    if (p.valid(i) && std::isfinite(p.y_mm(i)) && std::isfinite(p.z_mm(i))) {
      points.emplace_back(p.y_mm(i), p.z_mm(i));
    }
  }
  return points;
}

bool Found(const v1::LocateEdgeResponse& r) { return r.status() == v1::EDGE_LOCATE_STATUS_FOUND; }

// What the drawings show of a locate (a LocateEdgeResponse, or a session's look): the status,
// the feature point when there is one (the one found, or a session's chosen candidate) and every
// candidate, labelled by rank from 1 (a locate) or by the index `session choose` takes (a look).
struct Drawn {
  v1::EdgeLocateStatus status = v1::EDGE_LOCATE_STATUS_UNSPECIFIED;
  std::string message;
  std::uint64_t profile_sequence = 0;
  bool has_point = false;
  double point_y_mm = 0.0;
  double point_z_mm = 0.0;
  double orientation_deg = 0.0;
  double score = 0.0;
  std::vector<v1::EdgeCandidate> candidates;
  int chosen = -1;      // a look's chosen candidate; -1 for a locate, or none chosen
  int first_label = 1;  // the label of candidates[0]
};

Drawn FromLocate(const v1::LocateEdgeResponse& r) {
  Drawn d;
  d.status = r.status();
  d.message = r.message();
  d.profile_sequence = r.profile_sequence();
  d.has_point = Found(r);
  d.point_y_mm = r.point_y_mm();
  d.point_z_mm = r.point_z_mm();
  d.orientation_deg = r.orientation_deg();
  d.score = r.score();
  d.candidates.assign(r.candidates().begin(), r.candidates().end());
  return d;
}

Drawn FromLook(const v1::SessionLook& look) {
  Drawn d;
  d.status = look.status();
  d.message = look.message();
  d.profile_sequence = look.profile_sequence();
  for (const auto& c : look.candidates()) d.candidates.push_back(c.candidate());
  d.first_label = 0;
  if (look.chosen_candidate() >= 0 && look.chosen_candidate() < look.candidates_size()) {
    const auto& c = look.candidates(look.chosen_candidate()).candidate();
    d.chosen = look.chosen_candidate();
    d.has_point = true;
    d.point_y_mm = c.y_mm();
    d.point_z_mm = c.z_mm();
    d.orientation_deg = c.orientation_deg();
    d.score = c.score();
  }
  return d;
}

// The candidates to mark as such: all but the one that is the feature point.
std::vector<int> OtherCandidates(const Drawn& d) {
  std::vector<int> others;
  for (int i = 0; i < static_cast<int>(d.candidates.size()); ++i) {
    const auto& c = d.candidates[static_cast<std::size_t>(i)];
    const bool is_point = d.has_point && std::abs(c.y_mm() - d.point_y_mm) < 1e-6 &&
                          std::abs(c.z_mm() - d.point_z_mm) < 1e-6;
    if (!is_point && std::isfinite(c.y_mm()) && std::isfinite(c.z_mm())) {
      others.push_back(i);
    }
  }
  return others;
}

// The box [y_lo, y_hi] x [z_lo, z_hi] [mm] of what a drawing shows: the valid points, the
// located point and the candidates; the scanner's nominal field (50 mm wide, 80 to 130 mm of
// range) when there is nothing.
struct Box {
  double y_lo = std::numeric_limits<double>::infinity();
  double y_hi = -std::numeric_limits<double>::infinity();
  double z_lo = std::numeric_limits<double>::infinity();
  double z_hi = -std::numeric_limits<double>::infinity();

  void Add(double y, double z) {
    y_lo = std::min(y_lo, y);
    y_hi = std::max(y_hi, y);
    z_lo = std::min(z_lo, z);
    z_hi = std::max(z_hi, z);
  }
  bool empty() const { return !(y_hi >= y_lo); }
};

Box DrawnBox(const std::vector<std::pair<double, double>>& points, const Drawn& d) {
  Box box;
  for (const auto& [y, z] : points) box.Add(y, z);
  if (d.has_point && std::isfinite(d.point_y_mm) && std::isfinite(d.point_z_mm)) {
    box.Add(d.point_y_mm, d.point_z_mm);
  }
  for (const int i : OtherCandidates(d)) {
    box.Add(d.candidates[static_cast<std::size_t>(i)].y_mm(),
            d.candidates[static_cast<std::size_t>(i)].z_mm());
  }
  if (box.empty()) {
    box.Add(-25.0, 80.0);
    box.Add(25.0, 130.0);
  }
  // A margin, and at least a millimetre each way (a single point, a flat line).
  const double pad = std::max(1.0, 0.04 * std::max(box.y_hi - box.y_lo, box.z_hi - box.z_lo));
  box.y_lo -= pad;
  box.y_hi += pad;
  box.z_lo -= pad;
  box.z_hi += pad;
  return box;
}

std::string TickText(double value, int decimals) {
  return fmt::format("{:.{}f}", std::abs(value) < 1e-9 ? 0.0 : value, decimals);
}

// Shortest round-trip form of a number.
std::string Number(double v) { return fmt::format("{}", v); }

// A JSON number (null when not finite).
std::string JsonNumber(double v) { return std::isfinite(v) ? Number(v) : "null"; }

std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (const char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      case '\t':
        out += "\\t";
        break;
      case '\b':
        out += "\\b";
        break;
      case '\f':
        out += "\\f";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          out += fmt::format("\\u{:04x}", static_cast<int>(c));
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

// One pose of a path as exported: the position [mm], the unit quaternion and the arc length
// from the first pose [mm].
struct PoseRow {
  double x_mm, y_mm, z_mm, qw, qx, qy, qz, s_mm;
};

constexpr const char* kPoseColumns[] = {"x_mm", "y_mm", "z_mm", "qw", "qx", "qy", "qz", "s_mm"};

std::vector<PoseRow> PoseRows(const v1::Path& path) {
  std::vector<PoseRow> rows;
  rows.reserve(static_cast<std::size_t>(path.feature_poses_size()));
  double s = 0.0;
  for (int i = 0; i < path.feature_poses_size(); ++i) {
    const auto& p = path.feature_poses(i).position();
    const auto& q = path.feature_poses(i).orientation();
    if (i > 0) {
      const auto& before = path.feature_poses(i - 1).position();
      // As the Python client's export computes it, to the last bit.
      const double dx = p.x_mm() - before.x_mm();
      const double dy = p.y_mm() - before.y_mm();
      const double dz = p.z_mm() - before.z_mm();
      s += std::sqrt(dx * dx + dy * dy + dz * dz);
    }
    rows.push_back({p.x_mm(), p.y_mm(), p.z_mm(), q.w(), q.x(), q.y(), q.z(), s});
  }
  return rows;
}

std::array<double, 8> Values(const PoseRow& r) {
  return {r.x_mm, r.y_mm, r.z_mm, r.qw, r.qx, r.qy, r.qz, r.s_mm};
}

// Minus the z axis of the rotation of a quaternion (normalised first): the feature's normal.
std::array<double, 3> Normal(const PoseRow& r) {
  const double n = std::sqrt(r.qw * r.qw + r.qx * r.qx + r.qy * r.qy + r.qz * r.qz);
  if (!(n > 0.0)) return {0.0, 0.0, 0.0};
  const double w = r.qw / n, x = r.qx / n, y = r.qy / n, z = r.qz / n;
  // + 0.0: a component of zero is written "0", not "-0".
  return {-2.0 * (x * z + w * y) + 0.0, -2.0 * (y * z - w * x) + 0.0,
          -(1.0 - 2.0 * (x * x + y * y)) + 0.0};
}

void WriteCsv(std::ostream& out, const std::vector<PoseRow>& rows) {
  for (std::size_t c = 0; c < std::size(kPoseColumns); ++c) {
    out << (c > 0 ? "," : "") << kPoseColumns[c];
  }
  out << "\n";
  for (const PoseRow& row : rows) {
    const auto values = Values(row);
    for (std::size_t c = 0; c < values.size(); ++c) out << (c > 0 ? "," : "") << Number(values[c]);
    out << "\n";
  }
}

void WriteJson(std::ostream& out, const v1::Path& path, const std::vector<PoseRow>& rows) {
  out << "{\n"
      << "  \"name\": " << JsonString(path.name()) << ",\n"
      << "  \"display_name\": " << JsonString(path.display_name()) << ",\n"
      << "  \"kind\": " << JsonString(PathKindWord(path.kind())) << ",\n"
      << "  \"edge_model\": " << JsonString(path.edge_model()) << ",\n"
      << "  \"calibrations\": [";
  for (int i = 0; i < path.calibrations_size(); ++i) {
    out << (i > 0 ? ", " : "") << JsonString(path.calibrations(i));
  }
  const std::string created = TimeText(path.create_time());
  out << "],\n"
      << "  \"produced_by\": " << JsonString(path.produced_by()) << ",\n"
      << "  \"create_time\": " << (created == "-" ? "null" : JsonString(created)) << ",\n"
      << "  \"length_mm\": " << JsonNumber(path.length_mm()) << ",\n"
      << "  \"pose_count\": " << rows.size() << ",\n"
      << "  \"poses\": [";
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const auto values = Values(rows[i]);
    out << (i > 0 ? "," : "") << "\n    {";
    for (std::size_t c = 0; c < values.size(); ++c) {
      out << (c > 0 ? ", " : "") << "\"" << kPoseColumns[c] << "\": " << JsonNumber(values[c]);
    }
    out << "}";
  }
  out << (rows.empty() ? "]\n" : "\n  ]\n") << "}\n";
}

void WritePly(std::ostream& out, const v1::Path& path, const std::vector<PoseRow>& rows) {
  out << "ply\n"
      << "format ascii 1.0\n"
      << "comment " << path.name() << " (" << PathKindWord(path.kind()) << " path"
      << (path.edge_model().empty() ? "" : ", edge model " + path.edge_model()) << ")\n"
      << "comment vertices: T_base_feature positions [mm]; normals: minus the feature z axis\n"
      << "element vertex " << rows.size() << "\n"
      << "property double x\nproperty double y\nproperty double z\n"
      << "property double nx\nproperty double ny\nproperty double nz\n"
      << "element edge " << (rows.empty() ? 0 : rows.size() - 1) << "\n"
      << "property int vertex1\nproperty int vertex2\n"
      << "end_header\n";
  for (const PoseRow& row : rows) {
    const auto n = Normal(row);
    out << Number(row.x_mm) << " " << Number(row.y_mm) << " " << Number(row.z_mm) << " "
        << Number(n[0]) << " " << Number(n[1]) << " " << Number(n[2]) << "\n";
  }
  for (std::size_t i = 1; i < rows.size(); ++i) out << i - 1 << " " << i << "\n";
}

std::string Millimetres(double v) { return fmt::format("{:.4f} mm", v); }

// The figure that sizes a model of its type, e.g. "r 4.009 mm"; empty for a corner.
std::string SizeFigure(const v1::EdgeModel& m) {
  switch (m.type()) {
    case v1::EDGE_TYPE_FILLET:
      return fmt::format("r {:.3f} mm", m.fillet_radius_mm());
    case v1::EDGE_TYPE_STEP:
    case v1::EDGE_TYPE_LAP:
      return fmt::format("h {:.3f} mm", m.height_mm());
    case v1::EDGE_TYPE_GROOVE:
      return fmt::format("w {:.3f} mm, d {:.3f} mm", m.width_mm(), m.height_mm());
    default:
      return "";
  }
}

// The PNG's colours (BGR) and marks.
const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kGrid(225, 225, 225);
const cv::Scalar kWindow(150, 150, 150);
const cv::Scalar kProfile(200, 60, 0);
const cv::Scalar kFeature(0, 0, 230);
const cv::Scalar kCandidate(0, 140, 255);

void DrawFeature(cv::Mat& img, cv::Point at, double orientation_deg, int arrow_px) {
  // The normal (atan2(n_y, -n_z) = orientation) in the plane; z is drawn downwards.
  const double a = orientation_deg * kRadPerDeg;
  const cv::Point tip(at.x + static_cast<int>(std::lround(std::sin(a) * arrow_px)),
                      at.y + static_cast<int>(std::lround(-std::cos(a) * arrow_px)));
  cv::arrowedLine(img, at, tip, kFeature, 2, cv::LINE_AA, 0, 0.2);
  cv::circle(img, at, 7, kFeature, 2, cv::LINE_AA);
}

void DrawCandidate(cv::Mat& img, cv::Point at) {
  cv::rectangle(img, {at.x - 5, at.y - 5}, {at.x + 5, at.y + 5}, kCandidate, 2);
}

}  // namespace

std::optional<v1::EdgeType> EdgeTypeFromWord(const std::string& word) {
  const auto found = EdgeTypeWords().find(word);
  if (found == EdgeTypeWords().end()) return std::nullopt;
  return found->second;
}

std::string EdgeTypeWord(v1::EdgeType type) {
  for (const auto& [word, t] : EdgeTypeWords()) {
    if (t == type) return word;
  }
  return "unspecified";
}

std::optional<v1::TravelDirection> TravelDirectionFromWord(const std::string& word) {
  if (word == "+x") return v1::TRAVEL_DIRECTION_PLUS_X;
  if (word == "-x") return v1::TRAVEL_DIRECTION_MINUS_X;
  return std::nullopt;
}

std::optional<v1::FineTeachMode> FineTeachModeFromWord(const std::string& word) {
  if (word == "continuous") return v1::FINE_TEACH_MODE_CONTINUOUS;
  if (word == "stop-and-look") return v1::FINE_TEACH_MODE_STOP_AND_LOOK;
  return std::nullopt;
}

std::optional<v1::PathKind> PathKindFromWord(const std::string& word) {
  const auto found = PathKindWords().find(word);
  if (found == PathKindWords().end()) return std::nullopt;
  return found->second;
}

std::string PathKindWord(v1::PathKind kind) {
  for (const auto& [word, k] : PathKindWords()) {
    if (k == kind) return word;
  }
  return "unspecified";
}

std::string EdgeModelName(const std::string& name_or_id) {
  return name_or_id.find('/') == std::string::npos ? "edgeModels/" + name_or_id : name_or_id;
}

std::string PathName(const std::string& name_or_id) {
  return name_or_id.find('/') == std::string::npos ? "paths/" + name_or_id : name_or_id;
}

std::string SessionName(const std::string& name_or_id) {
  return name_or_id.find('/') == std::string::npos ? "teachingSessions/" + name_or_id : name_or_id;
}

std::optional<v1::RecordOrientation> RecordOrientationFromWord(const std::string& word) {
  if (word == "feature") return v1::RECORD_ORIENTATION_FEATURE;
  if (word == "tool") return v1::RECORD_ORIENTATION_TOOL;
  return std::nullopt;
}

std::string RecordOrientationWord(v1::RecordOrientation orientation) {
  switch (orientation) {
    case v1::RECORD_ORIENTATION_UNSPECIFIED:  // the server's default
    case v1::RECORD_ORIENTATION_FEATURE:
      return "feature";
    case v1::RECORD_ORIENTATION_TOOL:
      return "tool";
    default:
      return std::to_string(static_cast<int>(orientation));
  }
}

std::optional<PathFormat> PathFormatFromWord(const std::string& word) {
  if (word == "csv") return PathFormat::kCsv;
  if (word == "json") return PathFormat::kJson;
  if (word == "ply") return PathFormat::kPly;
  return std::nullopt;
}

// --- text forms -------------------------------------------------------------------------------

void PrintEdgeModel(const v1::EdgeModel& m) {
  std::cout << "edge model     " << m.name() << DisplaySuffix(m.name(), m.display_name()) << "\n"
            << "type           " << EdgeTypeWord(m.type()) << ", "
            << (m.convex() ? "convex" : "concave") << "\n"
            << fmt::format("angle          {:.2f} deg\n", m.feature_angle_deg());
  switch (m.type()) {
    case v1::EDGE_TYPE_FILLET:
      std::cout << "fillet radius  " << Millimetres(m.fillet_radius_mm()) << "\n";
      break;
    case v1::EDGE_TYPE_STEP:
      std::cout << "step height    " << Millimetres(m.height_mm()) << "\n";
      break;
    case v1::EDGE_TYPE_LAP:
      std::cout << "plate height   " << Millimetres(m.height_mm()) << "\n";
      break;
    case v1::EDGE_TYPE_GROOVE:
      std::cout << "groove width   " << Millimetres(m.width_mm()) << "\n"
                << "groove depth   " << Millimetres(m.height_mm()) << "\n";
      break;
    default:
      break;
  }
  std::cout << "sample noise   " << Millimetres(m.sample_noise_mm()) << "\n"
            << fmt::format("sample point   y {:.4f} mm, z {:.4f} mm, orientation {:.3f} deg\n",
                           m.sample_y_mm(), m.sample_z_mm(), m.sample_orientation_deg());
  if (m.has_sample_profile()) {
    const auto& p = m.sample_profile();
    std::cout << "sample profile sequence " << p.sequence() << ", " << p.y_mm_size() << " points, "
              << p.valid_count() << " valid\n";
  }
  std::cout << "produced by    " << (m.produced_by().empty() ? "-" : m.produced_by()) << "\n"
            << "created        " << TimeText(m.create_time()) << "\n";
}

void PrintEdgeModelLine(const v1::EdgeModel& m) {
  const std::string size = SizeFigure(m);
  std::cout << fmt::format("{}  {}  {}  {:.2f} deg{}  {}  {}\n", m.name(), EdgeTypeWord(m.type()),
                           m.convex() ? "convex" : "concave", m.feature_angle_deg(),
                           size.empty() ? "" : "  " + size, TimeText(m.create_time()),
                           m.display_name());
}

void PrintLocate(const std::string& edge_model, const v1::Profile& profile,
                 const v1::LocateEdgeResponse& r) {
  std::cout << "edge model     " << edge_model << "\n"
            << "profile        sequence " << r.profile_sequence() << ", " << profile.y_mm_size()
            << " points, " << profile.valid_count() << " valid\n"
            << "status         " << StatusWord(r.status()) << "\n";
  if (!r.message().empty()) std::cout << "message        " << r.message() << "\n";
  if (Found(r)) {
    std::cout << fmt::format("point          y {:.4f} mm, z {:.4f} mm\n", r.point_y_mm(),
                             r.point_z_mm())
              << fmt::format("orientation    {:.3f} deg\n", r.orientation_deg())
              << fmt::format("score          {:.4f}\n", r.score());
  }
  std::cout << "candidates     " << r.candidates_size()
            << (r.candidates().empty() ? "" : ", best first") << "\n";
  for (int i = 0; i < r.candidates_size(); ++i) {
    const auto& c = r.candidates(i);
    std::cout << fmt::format(
        "  {:>2}  y {:9.4f} mm  z {:9.4f} mm  {:8.3f} deg  score {:.4f}  rms {:.4f} mm  {}\n",
        i + 1, c.y_mm(), c.z_mm(), c.orientation_deg(), c.score(), c.rms_residual_mm(),
        c.in_range() ? "in range" : "out of range");
  }
}

std::string LocatePlot(const v1::Profile& profile, const v1::LocateEdgeResponse& r,
                       const SearchWindow& window, int columns, int rows) {
  const Drawn d = FromLocate(r);
  const auto points = ValidPoints(profile);
  const Box box = DrawnBox(points, d);
  columns = std::max(columns, 8);
  rows = std::max(rows, 4);
  // A character cell is about twice as tall as it is wide: a row spans two columns' worth.
  const double col_mm =
      std::max((box.y_hi - box.y_lo) / columns, (box.z_hi - box.z_lo) / (2 * rows));
  const double row_mm = 2.0 * col_mm;
  const int used_rows =
      std::clamp(static_cast<int>(std::ceil((box.z_hi - box.z_lo) / row_mm)), 1, rows);
  const int used_cols =
      std::clamp(static_cast<int>(std::ceil((box.y_hi - box.y_lo) / col_mm)), 1, columns);
  const double y0 = 0.5 * (box.y_lo + box.y_hi) - 0.5 * used_cols * col_mm;
  const double z0 = 0.5 * (box.z_lo + box.z_hi) - 0.5 * used_rows * row_mm;
  std::vector<std::string> grid(static_cast<std::size_t>(used_rows),
                                std::string(static_cast<std::size_t>(used_cols), ' '));
  const auto put = [&](double y, double z, char mark) {
    const int c = static_cast<int>(std::floor((y - y0) / col_mm));
    const int row = static_cast<int>(std::floor((z - z0) / row_mm));
    if (c < 0 || c >= used_cols || row < 0 || row >= used_rows) return;
    grid[static_cast<std::size_t>(row)][static_cast<std::size_t>(c)] = mark;
  };
  if (window.set()) {
    for (int row = 0; row < used_rows; ++row) {
      put(window.y_min_mm, z0 + (row + 0.5) * row_mm, '|');
      put(window.y_max_mm, z0 + (row + 0.5) * row_mm, '|');
    }
  }
  for (const auto& [y, z] : points) put(y, z, '.');
  for (const int i : OtherCandidates(d)) {
    put(d.candidates[static_cast<std::size_t>(i)].y_mm(),
        d.candidates[static_cast<std::size_t>(i)].z_mm(), 'o');
  }
  if (d.has_point) put(d.point_y_mm, d.point_z_mm, '@');

  const std::string z_top = fmt::format("{:.1f}", z0);
  const std::string z_bottom = fmt::format("{:.1f}", z0 + used_rows * row_mm);
  const std::size_t label = std::max(z_top.size(), z_bottom.size());
  std::string out = fmt::format("{:>{}}   z [mm], down: away from the sensor\n", "", label);
  for (int row = 0; row < used_rows; ++row) {
    const std::string& z_label = row == 0 ? z_top : row == used_rows - 1 ? z_bottom : "";
    std::string& line = grid[static_cast<std::size_t>(row)];
    line.erase(line.find_last_not_of(' ') + 1);  // npos + 1 = 0: an empty row
    out += fmt::format("{:>{}} |{}\n", z_label, label, line);
  }
  out +=
      fmt::format("{:>{}} +{}\n", "", label, std::string(static_cast<std::size_t>(used_cols), '-'));
  const std::string y_left = fmt::format("{:.1f}", y0);
  const std::string y_right = fmt::format("{:.1f}  y [mm]", y0 + used_cols * col_mm);
  const std::size_t gap =
      static_cast<std::size_t>(std::max(1, used_cols - static_cast<int>(y_left.size())));
  out += fmt::format("{:>{}}  {:<{}}{}\n", "", label, y_left, gap, y_right);
  out += fmt::format("{:>{}}  . profile ({} valid)   @ feature point   o other candidates{}\n", "",
                     label, points.size(), window.set() ? "   | search window" : "");
  return out;
}

namespace {

// The PNG of WriteLocatePng and WriteSessionLookPng: `title` names what was located (the edge
// model, the session); `note`, when not empty, is written at the top of the plot.
bool DrawPng(const std::string& path, const std::string& title, const v1::Profile& profile,
             const Drawn& d, const SearchWindow& window, const std::string& note,
             std::string& error) {
  constexpr int kW = kLocatePngWidthPx, kH = kLocatePngHeightPx;
  constexpr int kLeft = 84, kRight = 24, kTop = 84, kBottom = 100;
  constexpr int kPlotW = kW - kLeft - kRight, kPlotH = kH - kTop - kBottom;
  cv::Mat img(kH, kW, CV_8UC3, cv::Scalar(255, 255, 255));

  // The same scale on both axes [px per mm], the box centred in the plot.
  const auto points = ValidPoints(profile);
  const Box box = DrawnBox(points, d);
  const double scale = std::min(kPlotW / (box.y_hi - box.y_lo), kPlotH / (box.z_hi - box.z_lo));
  const double y_first = 0.5 * (box.y_lo + box.y_hi) - 0.5 * kPlotW / scale;
  const double y_last = y_first + kPlotW / scale;
  const double z_first = 0.5 * (box.z_lo + box.z_hi) - 0.5 * kPlotH / scale;
  const double z_last = z_first + kPlotH / scale;
  const auto at = [&](double y, double z) {
    return cv::Point(kLeft + static_cast<int>(std::lround((y - y_first) * scale)),
                     kTop + static_cast<int>(std::lround((z - z_first) * scale)));
  };

  // Grid, ticks and their values [mm], one spacing for both axes.
  const double step = NiceStep(std::max(y_last - y_first, z_last - z_first) / 15.0);
  const int decimals = StepDecimals(step);
  for (auto k = static_cast<std::int64_t>(std::ceil(y_first / step));
       static_cast<double>(k) * step <= y_last; ++k) {
    const double y = static_cast<double>(k) * step;
    const int x = at(y, z_first).x;
    cv::line(img, {x, kTop}, {x, kTop + kPlotH}, kGrid, 1);
    cv::line(img, {x, kTop + kPlotH}, {x, kTop + kPlotH + 6}, kBlack, 1);
    Text(img, TickText(y, decimals), {x, kTop + kPlotH + 22}, Anchor::kCentre);
  }
  for (auto k = static_cast<std::int64_t>(std::ceil(z_first / step));
       static_cast<double>(k) * step <= z_last; ++k) {
    const double z = static_cast<double>(k) * step;
    const int y = at(y_first, z).y;
    cv::line(img, {kLeft, y}, {kLeft + kPlotW, y}, kGrid, 1);
    cv::line(img, {kLeft - 6, y}, {kLeft, y}, kBlack, 1);
    Text(img, TickText(z, decimals), {kLeft - 9, y + 5}, Anchor::kRight);
  }
  cv::rectangle(img, {kLeft, kTop}, {kLeft + kPlotW, kTop + kPlotH}, kBlack, 1);
  Text(img, "y [mm]", {kLeft + kPlotW / 2, kTop + kPlotH + 46}, Anchor::kCentre, 0.6);
  Text(img, "z [mm]  (down: away from the sensor)", {8, kTop - 10}, Anchor::kLeft, 0.5);

  if (window.set()) {
    for (const double y : {window.y_min_mm, window.y_max_mm}) {
      const int x = at(y, z_first).x;
      if (x >= kLeft && x <= kLeft + kPlotW) {
        cv::line(img, {x, kTop}, {x, kTop + kPlotH}, kWindow, 2);
      }
    }
  }
  for (const auto& [y, z] : points) cv::circle(img, at(y, z), 1, kProfile, cv::FILLED);
  for (const int i : OtherCandidates(d)) {
    const auto& c = d.candidates[static_cast<std::size_t>(i)];
    const cv::Point p = at(c.y_mm(), c.z_mm());
    DrawCandidate(img, p);
    Text(img, std::to_string(i + d.first_label), {p.x + 9, p.y + 16}, Anchor::kLeft, 0.45,
         kCandidate);
  }
  if (d.has_point) DrawFeature(img, at(d.point_y_mm, d.point_z_mm), d.orientation_deg, 60);

  // Caption: what was located where, and how well.
  std::string first =
      title + " in profile " + std::to_string(d.profile_sequence) + ": " + StatusWord(d.status);
  if (d.chosen >= 0 && d.status != v1::EDGE_LOCATE_STATUS_FOUND) {
    first += fmt::format(", candidate {} chosen", d.chosen);
  }
  if (d.has_point) first += fmt::format(", score {:.3f}", d.score);
  Text(img, first, {8, 22}, Anchor::kLeft, 0.6);
  std::string second = d.has_point
                           ? fmt::format(
                                 "feature point y {:.3f} mm, z {:.3f} mm, orientation {:.2f} deg; "
                                 "{} candidate(s)",
                                 d.point_y_mm, d.point_z_mm, d.orientation_deg, d.candidates.size())
                           : d.message;
  if (second.size() > 110) second = second.substr(0, 107) + "...";
  Text(img, second, {8, 44}, Anchor::kLeft, 0.5);
  // Inside the plot, where the profile would be (a note says why it is not).
  if (!note.empty()) {
    Text(img, note.size() > 110 ? note.substr(0, 107) + "..." : note, {kLeft + 10, kTop + 22},
         Anchor::kLeft, 0.5, kFeature);
  }

  // Legend, below the axis label.
  const int ly = kH - 18;
  int lx = kLeft;
  cv::circle(img, {lx + 6, ly - 5}, 2, kProfile, cv::FILLED);
  Text(img, fmt::format("profile ({} valid points)", points.size()), {lx + 16, ly}, Anchor::kLeft,
       0.45);
  lx += 230;
  cv::circle(img, {lx + 6, ly - 5}, 6, kFeature, 2, cv::LINE_AA);
  Text(img, "feature point, normal (arrow)", {lx + 18, ly}, Anchor::kLeft, 0.45);
  lx += 250;
  DrawCandidate(img, {lx + 6, ly - 5});
  const std::string label = d.first_label == 0 ? "index" : "rank";
  Text(img, (d.has_point ? "other candidates (" : "candidates (") + label + ")", {lx + 18, ly},
       Anchor::kLeft, 0.45);
  if (window.set()) {
    lx += 210;
    cv::line(img, {lx + 6, ly - 12}, {lx + 6, ly + 2}, kWindow, 2);
    Text(img, "search window", {lx + 16, ly}, Anchor::kLeft, 0.45);
  }

  return WritePng(img, path, error);
}

}  // namespace

bool WriteLocatePng(const std::string& path, const std::string& edge_model,
                    const v1::Profile& profile, const v1::LocateEdgeResponse& r,
                    const SearchWindow& window, std::string& error) {
  return DrawPng(path, edge_model, profile, FromLocate(r), window, "", error);
}

bool WriteSessionLookPng(const std::string& path, const std::string& session,
                         const v1::SessionLook& look, const v1::Profile* profile,
                         std::string& error) {
  if (profile != nullptr && profile->sequence() == look.profile_sequence()) {
    return DrawPng(path, session, *profile, FromLook(look), SearchWindow{}, "", error);
  }
  const std::string note =
      profile == nullptr
          ? fmt::format("profile {} not drawn: the scanner's latest could not be read",
                        look.profile_sequence())
          : fmt::format(
                "profile {} not drawn: the scanner's latest is {} now; only the candidates are",
                look.profile_sequence(), profile->sequence());
  return DrawPng(path, session, v1::Profile(), FromLook(look), SearchWindow{}, note, error);
}

void PrintPath(const v1::Path& p) {
  std::cout << "path           " << p.name() << DisplaySuffix(p.name(), p.display_name()) << "\n"
            << "kind           " << PathKindWord(p.kind()) << "\n"
            << "edge model     " << (p.edge_model().empty() ? "-" : p.edge_model()) << "\n"
            << "calibrations   " << (p.calibrations().empty() ? "-" : "");
  for (int i = 0; i < p.calibrations_size(); ++i) {
    std::cout << (i > 0 ? ", " : "") << p.calibrations(i);
  }
  std::cout << "\n"
            << "produced by    " << (p.produced_by().empty() ? "-" : p.produced_by()) << "\n"
            << "created        " << TimeText(p.create_time()) << "\n"
            << "poses          " << p.pose_count() << "\n"
            << fmt::format("length         {:.3f} mm\n", p.length_mm());
  if (p.feature_poses().empty()) return;
  std::array<double, 3> lo, hi;
  lo.fill(std::numeric_limits<double>::infinity());
  hi.fill(-std::numeric_limits<double>::infinity());
  for (const auto& pose : p.feature_poses()) {
    const std::array<double, 3> v = {pose.position().x_mm(), pose.position().y_mm(),
                                     pose.position().z_mm()};
    for (std::size_t k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], v[k]);
      hi[k] = std::max(hi[k], v[k]);
    }
  }
  std::cout << fmt::format(
                   "bounding box   x {:.3f} .. {:.3f}, y {:.3f} .. {:.3f}, z {:.3f} .. "
                   "{:.3f} mm\n",
                   lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
            << "first pose     " << PoseText(p.feature_poses(0)) << "\n"
            << "last pose      " << PoseText(p.feature_poses(p.feature_poses_size() - 1)) << "\n"
            << "(every pose: cellctl path export " << p.name() << " --format csv --out FILE)\n";
}

void PrintPathLine(const v1::Path& p) {
  std::cout << fmt::format("{}  {}  {} poses  {:.3f} mm  {}  {}\n", p.name(),
                           PathKindWord(p.kind()), p.pose_count(), p.length_mm(),
                           TimeText(p.create_time()), p.display_name());
}

void PrintCoarseResult(const v1::TeachCoarsePathResult& r) {
  PrintPath(r.path());
  std::cout << "stopped        " << r.stop_reason()
            << (r.stop_detail().empty() ? "" : " (" + r.stop_detail() + ")") << "\n"
            << fmt::format("taught         {} points over {:.3f} mm\n", r.points_size(),
                           r.length_mm())
            << "cell time      " << SecondsText(r.cell_time()) << "\n"
            << "points         #   x_mm        y_mm        z_mm        normal (base)             "
               "score   cand  pred_err_mm\n";
  for (int i = 0; i < r.points_size(); ++i) {
    const auto& p = r.points(i);
    std::cout << fmt::format(
        "  {:>3}  {:10.4f}  {:10.4f}  {:10.4f}  ({:7.4f}, {:7.4f}, {:7.4f})  {:.4f}  {:>4}  "
        "{:.4f}\n",
        i, p.position_mm().x_mm(), p.position_mm().y_mm(), p.position_mm().z_mm(), p.normal_x(),
        p.normal_y(), p.normal_z(), p.score(), p.candidates(), p.prediction_error_mm());
  }
}

void PrintFineResult(const v1::TeachFinePathResult& r) {
  PrintPath(r.path());
  std::cout << "coarse path    " << r.coarse_path() << "\n"
            << fmt::format(
                   "profiles       {} (sequences {}..{}), {} paired, {} without pose, {} "
                   "dropped by the scanner\n",
                   r.profile_count(), r.first_profile_sequence(), r.last_profile_sequence(),
                   r.paired_count(), r.unpaired_count(), r.dropped_count())
            << fmt::format("located        {} located, {} not, {} outliers left out\n",
                           r.located_count(), r.not_located_count(), r.outlier_count())
            << fmt::format("residual       {:.4f} mm RMS, {:.4f} mm max (inliers from the path)\n",
                           r.rms_residual_mm(), r.max_residual_mm())
            << fmt::format("largest gap    {:.3f} mm\n", r.largest_gap_mm())
            << fmt::format("taught length  {:.3f} mm\n", r.length_mm()) << "max pose delay "
            << SecondsText(r.max_pose_delay()) << "\n"
            << "cell time      " << SecondsText(r.cell_time()) << " (measuring "
            << SecondsText(r.measuring_time()) << ")\n";
}

namespace {

std::string PositionText(const v1::Vector3Mm& p) {
  return fmt::format("[{:.4f}, {:.4f}, {:.4f}] mm", p.x_mm(), p.y_mm(), p.z_mm());
}

std::string DirectionText(double x, double y, double z) {
  return fmt::format("({:.4f}, {:.4f}, {:.4f})", x, y, z);
}

std::string RotationText(const v1::RecordedPoint& p) {
  return fmt::format("({:.3f}, {:.3f}, {:.3f}) deg", p.rotation_x_deg(), p.rotation_y_deg(),
                     p.rotation_z_deg());
}

}  // namespace

void PrintSessionLook(const std::string& session, const v1::SessionLook& look) {
  std::cout << "look           profile " << look.profile_sequence() << ", "
            << StatusWord(look.status()) << "\n";
  if (!look.message().empty()) std::cout << "message        " << look.message() << "\n";
  std::cout << "tool pose      " << PoseText(look.tool_pose()) << "\n"
            << "laser x        "
            << DirectionText(look.laser_x_x(), look.laser_x_y(), look.laser_x_z()) << " (base)\n"
            << "candidates     " << look.candidates_size()
            << (look.candidates().empty() ? "" : ", best first (* chosen)") << "\n";
  for (int i = 0; i < look.candidates_size(); ++i) {
    const auto& s = look.candidates(i);
    const auto& c = s.candidate();
    std::cout << fmt::format(
        "  {:>2}{} y {:9.4f} mm  z {:9.4f} mm  score {:.4f}  base {}  normal {}  {}\n", i,
        i == look.chosen_candidate() ? '*' : ' ', c.y_mm(), c.z_mm(), c.score(),
        PositionText(s.position_mm()), DirectionText(s.normal_x(), s.normal_y(), s.normal_z()),
        c.in_range() ? "in range" : "out of range");
  }
  std::cout << "chosen         ";
  if (look.chosen_candidate() >= 0) {
    std::cout << look.chosen_candidate() << "\n";
  } else if (look.candidates().empty()) {
    std::cout << "none (nothing to record: jog onto the feature and locate again)\n";
  } else {
    std::cout << "none: choose one with `cellctl session choose " << session << " INDEX`\n";
  }
}

void PrintTeachingSession(const v1::TeachingSession& s) {
  std::cout << "session        " << s.name() << "\n"
            << "edge model     " << s.edge_model() << "\n"
            << "calibration    " << (s.laser_calibration().empty() ? "-" : s.laser_calibration())
            << "\n"
            << "created        " << TimeText(s.create_time()) << "\n"
            << "points         " << s.points_size() << "\n";
  if (!s.points().empty()) {
    std::cout << "    #  x_mm        y_mm        z_mm        normal (base)               profile  "
                 "score   orientation, rotation\n";
  }
  for (int i = 0; i < s.points_size(); ++i) {
    const auto& p = s.points(i);
    std::cout << fmt::format(
        "  {:>3}  {:10.4f}  {:10.4f}  {:10.4f}  {}  {:>7}  {:.4f}  {}, {}\n", i,
        p.position_mm().x_mm(), p.position_mm().y_mm(), p.position_mm().z_mm(),
        DirectionText(p.normal_x(), p.normal_y(), p.normal_z()), p.profile_sequence(), p.score(),
        RecordOrientationWord(p.orientation()), RotationText(p));
  }
  if (s.has_last_look()) {
    PrintSessionLook(s.name(), s.last_look());
  } else {
    std::cout << "look           none yet (cellctl session locate " << s.name() << ")\n";
  }
}

void PrintRecordedPoint(const std::string& session, const v1::RecordPointResponse& r) {
  const auto& p = r.point();
  std::cout << "recorded       point " << r.point_count() << " of " << session << "\n"
            << "position       " << PositionText(p.position_mm()) << "\n"
            << "normal         " << DirectionText(p.normal_x(), p.normal_y(), p.normal_z())
            << " (base)\n"
            << fmt::format("profile        sequence {}, score {:.4f}\n", p.profile_sequence(),
                           p.score())
            << "orientation    " << RecordOrientationWord(p.orientation()) << ", rotated "
            << RotationText(p) << " about its x, y, z\n";
}

void PrintAlignResult(const std::string& session, const v1::AlignSensorResult& r) {
  std::cout << "tangent        " << DirectionText(r.tangent_x(), r.tangent_y(), r.tangent_z())
            << " (base)\n"
            << fmt::format("pass           {} looks found the feature, line RMS {:.4f} mm\n",
                           r.points_used(), r.line_rms_mm())
            << fmt::format(
                   "turned         {:.3f} deg about the laser's y, {:.3f} deg about its z\n",
                   r.rotation_y_deg(), r.rotation_z_deg())
            << "ended at       " << PoseText(r.tool_pose()) << "\n";
  PrintSessionLook(session, r.look());
}

void WritePath(std::ostream& out, const v1::Path& path, PathFormat format) {
  const std::vector<PoseRow> rows = PoseRows(path);
  switch (format) {
    case PathFormat::kCsv:
      WriteCsv(out, rows);
      break;
    case PathFormat::kJson:
      WriteJson(out, path, rows);
      break;
    case PathFormat::kPly:
      WritePly(out, path, rows);
      break;
  }
}

// --- the commands -----------------------------------------------------------------------------

int Client::ModelCreate(const v1::CreateEdgeModelRequest& request) {
  return Call(*teaching_, &v1::TeachingService::Stub::CreateEdgeModel, request,
              [](const v1::CreateEdgeModelResponse& r) { PrintEdgeModel(r.edge_model()); });
}

int Client::ModelGet(const std::string& name) {
  v1::GetEdgeModelRequest request;
  request.set_name(EdgeModelName(name));
  return Call(*teaching_, &v1::TeachingService::Stub::GetEdgeModel, request,
              [](const v1::GetEdgeModelResponse& r) { PrintEdgeModel(r.edge_model()); });
}

int Client::ModelList() {
  v1::ListEdgeModelsRequest request;
  v1::ListEdgeModelsResponse all;
  do {
    grpc::ClientContext context;
    Deadline(context);
    v1::ListEdgeModelsResponse page;
    if (const auto status = teaching_->ListEdgeModels(&context, request, &page); !status.ok()) {
      return Fail(status);
    }
    for (auto& m : *page.mutable_edge_models()) *all.add_edge_models() = std::move(m);
    request.set_page_token(page.next_page_token());
  } while (!request.page_token().empty());
  if (options_.json) {
    PrintJson(all);
    return kExitOk;
  }
  if (all.edge_models().empty()) std::cout << "(no edge models)\n";
  for (const auto& m : all.edge_models()) PrintEdgeModelLine(m);
  return kExitOk;
}

int Client::ModelDelete(const std::string& name) {
  v1::DeleteEdgeModelRequest request;
  request.set_name(EdgeModelName(name));
  return Call(*teaching_, &v1::TeachingService::Stub::DeleteEdgeModel, request,
              [&](const v1::DeleteEdgeModelResponse&) {
                std::cout << "deleted        " << request.name() << "\n";
              });
}

int Client::TeachLocate(v1::LocateEdgeRequest request, const std::string& png) {
  // The latest profile first, sent with the request: the drawing and the result are of it even
  // when the scanner exposes another meanwhile.
  v1::GetLatestProfileResponse latest;
  {
    grpc::ClientContext context;
    Deadline(context);
    if (const auto status = sensor_->GetLatestProfile(&context, {}, &latest); !status.ok()) {
      return Fail(status);
    }
  }
  *request.mutable_profile() = latest.profile();
  v1::LocateEdgeResponse located;
  {
    grpc::ClientContext context;
    Deadline(context);
    if (const auto status = teaching_->LocateEdge(&context, request, &located); !status.ok()) {
      return Fail(status);
    }
  }
  const SearchWindow window{request.search_y_min_mm(), request.search_y_max_mm()};
  if (options_.json) {
    PrintJson(located);
  } else {
    PrintLocate(request.edge_model(), latest.profile(), located);
    std::cout << "\n" << LocatePlot(latest.profile(), located, window);
  }
  if (png.empty()) return kExitOk;
  std::string error;
  if (!WriteLocatePng(png, request.edge_model(), latest.profile(), located, window, error)) {
    return Complain(error, kExitServerError);
  }
  if (!options_.json) {
    std::cout << "wrote " << png << "  (" << kLocatePngWidthPx << "x" << kLocatePngHeightPx
              << " px)\n";
  }
  return kExitOk;
}

int Client::TeachCoarse(const v1::TeachCoarsePathRequest& request, bool detach) {
  return RunProcedure<v1::TeachCoarsePathResult>(
      *teaching_, &v1::TeachingService::Stub::TeachCoarsePath, request, detach,
      [](const v1::TeachCoarsePathResult& r) {
        PrintCoarseResult(r);
        return kExitOk;
      });
}

int Client::TeachFine(const v1::TeachFinePathRequest& request, bool detach) {
  return RunProcedure<v1::TeachFinePathResult>(*teaching_,
                                               &v1::TeachingService::Stub::TeachFinePath, request,
                                               detach, [](const v1::TeachFinePathResult& r) {
                                                 PrintFineResult(r);
                                                 return kExitOk;
                                               });
}

int Client::SessionCreate(const v1::CreateTeachingSessionRequest& request) {
  return Call(*teaching_, &v1::TeachingService::Stub::CreateTeachingSession, request,
              [](const v1::CreateTeachingSessionResponse& r) {
                PrintTeachingSession(r.teaching_session());
              });
}

int Client::SessionGet(const std::string& name) {
  v1::GetTeachingSessionRequest request;
  request.set_name(SessionName(name));
  return Call(
      *teaching_, &v1::TeachingService::Stub::GetTeachingSession, request,
      [](const v1::GetTeachingSessionResponse& r) { PrintTeachingSession(r.teaching_session()); });
}

int Client::SessionDelete(const std::string& name) {
  v1::DeleteTeachingSessionRequest request;
  request.set_name(SessionName(name));
  return Call(*teaching_, &v1::TeachingService::Stub::DeleteTeachingSession, request,
              [&](const v1::DeleteTeachingSessionResponse&) {
                std::cout << "deleted        " << request.name() << " (nothing stored)\n";
              });
}

int Client::SessionLocate(const std::string& name, const std::string& png) {
  v1::LocateInSessionRequest request;
  request.set_name(SessionName(name));
  return WithLease([&](const CommandLease& lease) {
    v1::LocateInSessionResponse located;
    {
      grpc::ClientContext context;
      // The look waits for the pose latched with its profile.
      Deadline(context, kPoseWaitS);
      lease.Attach(context);
      if (const auto status = teaching_->LocateInSession(&context, request, &located);
          !status.ok()) {
        return Fail(status);
      }
    }
    const v1::SessionLook& look = located.look();
    if (options_.json) {
      PrintJson(located);
    } else {
      PrintSessionLook(request.name(), look);
    }
    if (png.empty()) return kExitOk;
    // The look does not carry its profile: the scanner's latest is it, as long as nobody took
    // another since, which the lease held here prevents (unless it is a shared --lease-id).
    v1::GetLatestProfileResponse latest;
    grpc::Status read;
    {
      grpc::ClientContext context;
      Deadline(context);
      read = sensor_->GetLatestProfile(&context, {}, &latest);
    }
    std::string error;
    if (!WriteSessionLookPng(png, request.name(), look, read.ok() ? &latest.profile() : nullptr,
                             error)) {
      return Complain(error, kExitServerError);
    }
    if (!read.ok()) {
      std::cerr << "cellctl: wrote " << png << " without the profile: it could not be read\n";
      return Fail(read);
    }
    if (!options_.json) {
      std::cout << "wrote " << png << "  (" << kLocatePngWidthPx << "x" << kLocatePngHeightPx
                << " px";
      if (latest.profile().sequence() != look.profile_sequence()) {
        std::cout << "; without the profile: the scanner's latest is "
                  << latest.profile().sequence() << " now, not the look's "
                  << look.profile_sequence();
      }
      std::cout << ")\n";
    }
    return kExitOk;
  });
}

int Client::SessionChoose(const std::string& name, int candidate_index) {
  v1::ChooseCandidateRequest request;
  request.set_name(SessionName(name));
  request.set_candidate_index(candidate_index);
  return Call(
      *teaching_, &v1::TeachingService::Stub::ChooseCandidate, request,
      [&](const v1::ChooseCandidateResponse& r) { PrintSessionLook(request.name(), r.look()); });
}

int Client::SessionAlign(const v1::AlignSensorRequest& request) {
  return RunProcedure<v1::AlignSensorResult>(*teaching_, &v1::TeachingService::Stub::AlignSensor,
                                             request, false, [&](const v1::AlignSensorResult& r) {
                                               PrintAlignResult(request.name(), r);
                                               return kExitOk;
                                             });
}

int Client::SessionRecord(const v1::RecordPointRequest& request) {
  return Call(*teaching_, &v1::TeachingService::Stub::RecordPoint, request,
              [&](const v1::RecordPointResponse& r) { PrintRecordedPoint(request.name(), r); });
}

int Client::SessionFinish(const v1::FinishTeachingSessionRequest& request) {
  return Call(*teaching_, &v1::TeachingService::Stub::FinishTeachingSession, request,
              [&](const v1::FinishTeachingSessionResponse& r) {
                PrintPath(r.path());
                std::cout << "finished       " << request.name() << " (ended)\n";
              });
}

int Client::PathGet(const std::string& name) {
  v1::GetPathRequest request;
  request.set_name(PathName(name));
  return Call(*teaching_, &v1::TeachingService::Stub::GetPath, request,
              [](const v1::GetPathResponse& r) { PrintPath(r.path()); });
}

int Client::PathList(v1::PathKind kind) {
  v1::ListPathsRequest request;
  request.set_kind(kind);
  v1::ListPathsResponse all;
  do {
    grpc::ClientContext context;
    Deadline(context);
    v1::ListPathsResponse page;
    if (const auto status = teaching_->ListPaths(&context, request, &page); !status.ok()) {
      return Fail(status);
    }
    for (auto& p : *page.mutable_paths()) *all.add_paths() = std::move(p);
    request.set_page_token(page.next_page_token());
  } while (!request.page_token().empty());
  if (options_.json) {
    PrintJson(all);
    return kExitOk;
  }
  if (all.paths().empty()) std::cout << "(no paths)\n";
  for (const auto& p : all.paths()) PrintPathLine(p);
  return kExitOk;
}

int Client::PathDelete(const std::string& name) {
  v1::DeletePathRequest request;
  request.set_name(PathName(name));
  return Call(*teaching_, &v1::TeachingService::Stub::DeletePath, request,
              [&](const v1::DeletePathResponse&) {
                std::cout << "deleted        " << request.name() << "\n";
              });
}

int Client::PathExport(const std::string& name, PathFormat format, const std::string& out) {
  v1::GetPathRequest request;
  request.set_name(PathName(name));
  v1::GetPathResponse response;
  {
    grpc::ClientContext context;
    // A long fine path is many poses.
    Deadline(context, 30.0);
    if (const auto status = teaching_->GetPath(&context, request, &response); !status.ok()) {
      return Fail(status);
    }
  }
  std::ofstream file(out, std::ios::trunc);
  if (!file) return Complain("cannot write " + out, kExitServerError);
  WritePath(file, response.path(), format);
  file.close();
  if (!file) return Complain("cannot write " + out, kExitServerError);
  if (!options_.json) {
    std::cout << "wrote " << out << "  (" << response.path().feature_poses_size() << " poses of "
              << response.path().name() << ")\n";
  }
  return kExitOk;
}

}  // namespace cellctl
