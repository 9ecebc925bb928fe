// A reference part's frame and key areas, their stored JSON form, and path transfer; see
// key_areas.h.

#include "cellsrv/localisation/key_areas.h"

#include <cmath>
#include <limits>
#include <memory>
#include <set>
#include <stdexcept>

#include <fmt/format.h>
#include <json/json.h>

namespace cellsrv::localisation {

namespace {

constexpr int kJsonVersion = 1;

bool IsValidName(std::string_view name) {
  if (name.empty() || name.size() > 63 || name[0] < 'a' || name[0] > 'z') return false;
  for (const char c : name) {
    if (!((c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '-')) return false;
  }
  return true;
}

Eigen::Isometry3d Frame(const Eigen::Vector3d& origin, const Eigen::Vector3d& x,
                        const Eigen::Vector3d& z) {
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear().col(2) = z.normalized();
  T.linear().col(0) = (x - x.dot(T.linear().col(2)) * T.linear().col(2)).normalized();
  T.linear().col(1) = T.linear().col(2).cross(T.linear().col(0));
  T.translation() = origin;
  return T;
}

Json::Value PoseJson(const Eigen::Isometry3d& T) {
  Json::Value v(Json::objectValue);
  const Eigen::Quaterniond q(T.linear());
  Json::Value position(Json::arrayValue);
  for (int i = 0; i < 3; ++i) position.append(T.translation()[i]);
  Json::Value orientation(Json::arrayValue);
  for (const double c : {q.w(), q.x(), q.y(), q.z()}) orientation.append(c);
  v["position_mm"] = position;
  v["orientation_wxyz"] = orientation;
  return v;
}

Eigen::Isometry3d PoseFromJson(const Json::Value& v, const std::string& where) {
  const Json::Value& p = v["position_mm"];
  const Json::Value& o = v["orientation_wxyz"];
  if (!p.isArray() || p.size() != 3 || !o.isArray() || o.size() != 4) {
    throw std::invalid_argument(where + " needs position_mm [3] and orientation_wxyz [4]");
  }
  double c[7];
  for (Json::ArrayIndex i = 0; i < 7; ++i) {
    const Json::Value& e = i < 3 ? p[i] : o[i - 3];
    if (!e.isNumeric() || !std::isfinite(e.asDouble())) {
      throw std::invalid_argument(where + " has a component that is not a finite number");
    }
    c[i] = e.asDouble();
  }
  Eigen::Quaterniond q(c[3], c[4], c[5], c[6]);
  if (std::abs(q.norm() - 1.0) > 1e-6) {
    throw std::invalid_argument(
        fmt::format("{}'s orientation is not a unit quaternion (norm {})", where, q.norm()));
  }
  q.normalize();
  Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
  T.linear() = q.toRotationMatrix();
  T.translation() = Eigen::Vector3d(c[0], c[1], c[2]);
  return T;
}

}  // namespace

std::string ValidateKeyArea(const KeyArea& a) {
  if (!IsValidName(a.name)) {
    return fmt::format("name \"{}\" must match [a-z][a-z0-9-]{{0,62}}", a.name);
  }
  if (!a.T_part_laser.matrix().allFinite()) return "T_part_laser must be finite";
  if (!(a.length_mm > 0.0 && a.length_mm <= 100.0)) {
    return fmt::format("length_mm must be in (0, 100], got {}", a.length_mm);
  }
  if (!(a.spacing_mm >= 0.02 && a.spacing_mm <= 2.0)) {
    return fmt::format("spacing_mm must be in [0.02, 2], got {}", a.spacing_mm);
  }
  if (!(a.depth_window_mm > 0.0 && a.depth_window_mm <= 50.0)) {
    return fmt::format("depth_window_mm must be in (0, 50], got {}", a.depth_window_mm);
  }
  if (!(a.standoff_mm > 0.0 && a.standoff_mm <= 1000.0)) {
    return fmt::format("standoff_mm must be in (0, 1000], got {}", a.standoff_mm);
  }
  return "";
}

Eigen::Isometry3d DefaultPartFrame(const std::vector<Eigen::Isometry3d>& T_base_path) {
  if (T_base_path.empty()) throw std::invalid_argument("DefaultPartFrame: the path has no pose");
  const Eigen::Vector3d first = T_base_path.front().translation();
  Eigen::Vector3d x = T_base_path.back().translation() - first;
  x.z() = 0.0;
  if (x.norm() < 1e-6) x = Eigen::Vector3d::UnitX();
  return Frame(first, x, Eigen::Vector3d::UnitZ());
}

std::vector<KeyArea> DefaultKeyAreas(const std::vector<Eigen::Isometry3d>& T_part_path,
                                     const DefaultKeyAreaSettings& settings) {
  if (T_part_path.size() < 2) {
    throw std::invalid_argument("DefaultKeyAreas: the path needs two poses or more");
  }
  double length = 0.0;
  std::vector<double> arc{0.0};
  for (std::size_t i = 1; i < T_part_path.size(); ++i) {
    length += (T_part_path[i].translation() - T_part_path[i - 1].translation()).norm();
    arc.push_back(length);
  }
  if (!(length > 0.0)) throw std::invalid_argument("DefaultKeyAreas: the path has no length");
  const auto area = [&](const char* name, Eigen::Isometry3d T_part_feature, double tilt_rad,
                        double extension_mm, double length_mm) {
    // Beyond the end: along the path's x outwards (-x at the start, +x at the end).
    T_part_feature.translation() += extension_mm * T_part_feature.linear().col(0);
    // As the laser looks when teaching: z into the surface, x along the path; then turned about
    // its y (across the feature) so that its z leans along the path by tilt_rad.
    const Eigen::Matrix3d R = T_part_feature.linear();
    const Eigen::Vector3d y = R.col(2).cross(R.col(0)).normalized();
    const Eigen::Matrix3d turn = Eigen::AngleAxisd(tilt_rad, y).toRotationMatrix();
    const Eigen::Vector3d view = turn * R.col(2);
    KeyArea a;
    a.name = name;
    a.T_part_laser =
        Frame(T_part_feature.translation() - settings.standoff_mm * view, y.cross(view), view);
    a.length_mm = length_mm;
    a.spacing_mm = settings.spacing_mm;
    a.standoff_mm = settings.standoff_mm;
    return a;
  };
  // The tangent at an end: from the end to the pose a few millimetres in (the poses' own x may
  // be noisy at the ends).
  const auto end_frame = [&](bool at_start) {
    const std::size_t end = at_start ? 0 : T_part_path.size() - 1;
    std::size_t in = end;
    const double reach = std::min(5.0, 0.5 * length);
    if (at_start) {
      while (in + 1 < T_part_path.size() && arc[in] < reach) ++in;
    } else {
      while (in > 0 && length - arc[in] < reach) --in;
    }
    Eigen::Vector3d along = T_part_path[end].translation() - T_part_path[in].translation();
    if (!at_start) along = -along;
    // along points from the start towards the end of the path.
    Eigen::Isometry3d T = T_part_path[end];
    T.linear() = Frame(Eigen::Vector3d::Zero(), along, T.linear().col(2)).linear();
    return T;
  };
  std::size_t middle = 0;
  while (middle + 1 < T_part_path.size() && arc[middle] < 0.5 * length) ++middle;
  // At the start the laser leans forward (into the part, along +x); at the end backwards.
  return {area("start", end_frame(true), settings.end_tilt_rad, -settings.end_extension_mm,
               settings.end_length_mm),
          area("middle", T_part_path[middle], 0.0, 0.0, settings.length_mm),
          area("end", end_frame(false), -settings.end_tilt_rad, settings.end_extension_mm,
               settings.end_length_mm)};
}

SweepEnds SweepFor(const KeyArea& area, const Eigen::Isometry3d& T_base_part) {
  const Eigen::Isometry3d T_base_laser = T_base_part * area.T_part_laser;
  const Eigen::Vector3d half = 0.5 * area.length_mm * T_base_laser.linear().col(0);
  SweepEnds s;
  s.start = T_base_laser;
  s.start.translation() -= half;
  s.end = T_base_laser;
  s.end.translation() += half;
  return s;
}

void AppendProfileRow(const KeyArea& area, const Eigen::Isometry3d& T_base_laser,
                      const Profile& profile, double floor_mm, ScanCloud& scan) {
  const int width = static_cast<int>(profile.size());
  if (scan.height == 0) scan.width = width;
  if (width != scan.width || profile.valid.size() != profile.size()) {
    throw std::invalid_argument(fmt::format(
        "AppendProfileRow: a profile of {} points in a scan {} wide", width, scan.width));
  }
  const Eigen::Vector3d nan = Eigen::Vector3d::Constant(std::numeric_limits<double>::quiet_NaN());
  for (std::size_t i = 0; i < profile.size(); ++i) {
    const Eigen::Vector2d& yz = profile.points_mm[i];
    Eigen::Vector3d p = nan;
    if (profile.valid[i] != 0 && std::abs(yz.y() - area.standoff_mm) <= area.depth_window_mm) {
      p = T_base_laser * Eigen::Vector3d(0.0, yz.x(), yz.y());
      if (!(p.z() > floor_mm)) p = nan;
    }
    scan.points.push_back(p);
  }
  scan.origins.push_back(T_base_laser.translation());
  ++scan.height;
}

IcpSettings LocalisationRoundSettings(bool first_round) {
  IcpSettings s;
  s.max_pair_distance_mm = first_round ? 15.0 : 4.0;
  s.max_iterations = 150;
  s.refine_iterations = 150;
  s.first_step_sigmas = 0.5;
  s.step_sigmas = 0.1;
  return s;
}

std::string KeyAreasToJson(const std::vector<KeyArea>& areas) {
  Json::Value v(Json::objectValue);
  v["version"] = kJsonVersion;
  Json::Value list(Json::arrayValue);
  for (const KeyArea& a : areas) {
    Json::Value e(Json::objectValue);
    e["name"] = a.name;
    e["T_part_laser"] = PoseJson(a.T_part_laser);
    e["length_mm"] = a.length_mm;
    e["spacing_mm"] = a.spacing_mm;
    e["depth_window_mm"] = a.depth_window_mm;
    e["standoff_mm"] = a.standoff_mm;
    list.append(e);
  }
  v["key_areas"] = list;
  Json::StreamWriterBuilder builder;
  builder["indentation"] = "";
  builder["precision"] = 17;
  return Json::writeString(builder, v);
}

std::vector<KeyArea> KeyAreasFromJson(std::string_view json) {
  Json::Value v;
  std::string errors;
  const Json::CharReaderBuilder builder;
  const std::unique_ptr<Json::CharReader> reader(builder.newCharReader());
  if (!reader->parse(json.data(), json.data() + json.size(), &v, &errors) || !v.isObject()) {
    throw std::invalid_argument("the key areas are not a JSON object: " + errors);
  }
  if (!v["version"].isInt() || v["version"].asInt() != kJsonVersion) {
    throw std::invalid_argument("key areas JSON: \"version\" must be 1");
  }
  const Json::Value& list = v["key_areas"];
  if (!list.isArray()) throw std::invalid_argument("key areas JSON: \"key_areas\" is no array");
  std::vector<KeyArea> out;
  std::set<std::string> names;
  for (Json::ArrayIndex i = 0; i < list.size(); ++i) {
    const Json::Value& e = list[i];
    const std::string where = fmt::format("key_areas[{}]", i);
    if (!e.isObject() || !e["name"].isString()) {
      throw std::invalid_argument(where + " needs a \"name\"");
    }
    KeyArea a;
    a.name = e["name"].asString();
    a.T_part_laser = PoseFromJson(e["T_part_laser"], where + ".T_part_laser");
    for (const auto& [key, field] : {std::pair<const char*, double*>{"length_mm", &a.length_mm},
                                     {"spacing_mm", &a.spacing_mm},
                                     {"depth_window_mm", &a.depth_window_mm},
                                     {"standoff_mm", &a.standoff_mm}}) {
      if (!e[key].isNumeric()) {
        throw std::invalid_argument(fmt::format("{}.{} is missing or not a number", where, key));
      }
      *field = e[key].asDouble();
    }
    if (const std::string why = ValidateKeyArea(a); !why.empty()) {
      throw std::invalid_argument(fmt::format("{}: {}", where, why));
    }
    if (!names.insert(a.name).second) {
      throw std::invalid_argument(fmt::format("{}: the name \"{}\" is repeated", where, a.name));
    }
    out.push_back(std::move(a));
  }
  return out;
}

std::vector<Eigen::Isometry3d> TransferPath(const std::vector<Eigen::Isometry3d>& T_base_path,
                                            const Eigen::Isometry3d& T_base_reference,
                                            const Eigen::Isometry3d& T_base_part) {
  const Eigen::Isometry3d motion = T_base_part * T_base_reference.inverse();
  std::vector<Eigen::Isometry3d> out;
  out.reserve(T_base_path.size());
  for (const Eigen::Isometry3d& T : T_base_path) {
    Eigen::Isometry3d moved = motion * T;
    // Keep the rotation orthonormal to the last bit, whatever the chain of products did.
    moved.linear() = Eigen::Quaterniond(moved.linear()).normalized().toRotationMatrix();
    out.push_back(moved);
  }
  return out;
}

}  // namespace cellsrv::localisation
