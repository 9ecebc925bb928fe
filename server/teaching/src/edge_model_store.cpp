// The stored forms of edge models (JSON) and sample profiles (a blob); see edge_model_store.h.

#include "cellsrv/teaching/edge_model_store.h"

#include <algorithm>
#include <bit>
#include <cstring>
#include <memory>
#include <stdexcept>

#include <json/json.h>

#include "cellsrv/drivers/units.h"

namespace cellsrv::teaching {

namespace {

constexpr int kJsonVersion = 1;
constexpr char kProfileMagic[4] = {'C', 'P', 'R', 'F'};
constexpr std::uint32_t kProfileVersion = 1;
// Header: magic, version, sequence, exposure start and end, count.
constexpr std::size_t kProfileHeader = 4 + 4 + 8 + 8 + 8 + 4;
// Per point: y, z, valid, intensity.
constexpr std::size_t kProfilePoint = 8 + 8 + 1 + 4;

constexpr EdgeType kTypes[] = {EdgeType::kCorner, EdgeType::kFillet, EdgeType::kStep,
                               EdgeType::kGroove, EdgeType::kLap};

template <typename T>
void Put(std::vector<std::uint8_t>& out, T value) {
  std::uint8_t bytes[sizeof(T)];
  std::memcpy(bytes, &value, sizeof(T));
  // Little-endian on the wire, whatever the host (the server runs on x86-64 and arm64).
  if constexpr (std::endian::native == std::endian::big) std::reverse(bytes, bytes + sizeof(T));
  out.insert(out.end(), bytes, bytes + sizeof(T));
}

template <typename T>
T Take(std::span<const std::uint8_t> blob, std::size_t& at) {
  std::uint8_t bytes[sizeof(T)];
  std::memcpy(bytes, blob.data() + at, sizeof(T));
  if constexpr (std::endian::native == std::endian::big) std::reverse(bytes, bytes + sizeof(T));
  at += sizeof(T);
  T value;
  std::memcpy(&value, bytes, sizeof(T));
  return value;
}

EdgeModelParseResult Invalid(std::string message) {
  EdgeModelParseResult r;
  r.status = EdgeStatus::kInvalidModel;
  r.failure_message = std::move(message);
  return r;
}

Json::Value Array(std::span<const double> values) {
  Json::Value a(Json::arrayValue);
  for (double v : values) a.append(v);
  return a;
}

}  // namespace

std::string_view EdgeTypeName(EdgeType type) {
  switch (type) {
    case EdgeType::kCorner:
      return "corner";
    case EdgeType::kFillet:
      return "fillet";
    case EdgeType::kStep:
      return "step";
    case EdgeType::kGroove:
      return "groove";
    case EdgeType::kLap:
      return "lap";
  }
  return "unknown";
}

std::string EdgeModelToJson(const EdgeModel& m) {
  Json::Value v(Json::objectValue);
  v["version"] = kJsonVersion;
  v["type"] = std::string(EdgeTypeName(m.type));
  v["num_faces"] = m.num_faces;
  v["feature_vertex"] = m.feature_vertex;
  v["turn_rad"] = Array(m.turn_rad);
  v["inner_length_mm"] = Array(m.inner_length_mm);
  v["min_outer_length_mm"] = m.min_outer_length_mm;
  v["fillet_radius_mm"] = m.fillet_radius_mm;
  v["height_mm"] = m.height_mm;
  v["width_mm"] = m.width_mm;
  v["sample_point_mm"] = Array(std::span<const double>(m.sample_point_mm.data(), 2));
  v["sample_orientation_rad"] = m.sample_orientation_rad;
  v["sample_noise_mm"] = m.sample_noise_mm;
  v["feature_angle_deg"] = m.feature_angle_rad() * 180.0 / kPi;
  v["convex"] = m.convex();
  Json::StreamWriterBuilder builder;
  builder["indentation"] = "";
  builder["precision"] = 17;
  return Json::writeString(builder, v);
}

EdgeModelParseResult EdgeModelFromJson(std::string_view json) {
  Json::Value v;
  std::string errors;
  const Json::CharReaderBuilder builder;
  const std::unique_ptr<Json::CharReader> reader(builder.newCharReader());
  if (!reader->parse(json.data(), json.data() + json.size(), &v, &errors) || !v.isObject()) {
    return Invalid("the edge model is not a JSON object: " + errors);
  }
  if (!v["version"].isInt() || v["version"].asInt() != kJsonVersion) {
    return Invalid("edge model JSON: \"version\" must be 1");
  }
  EdgeModel m;
  const std::string type = v["type"].isString() ? v["type"].asString() : "";
  bool known = false;
  for (EdgeType t : kTypes) {
    if (type == EdgeTypeName(t)) {
      m.type = t;
      known = true;
    }
  }
  if (!known) return Invalid("edge model JSON: unknown \"type\" \"" + type + "\"");
  std::string missing;
  const auto number = [&](const char* key, double& out) {
    if (!v[key].isNumeric()) {
      if (missing.empty()) missing = key;
      return;
    }
    out = v[key].asDouble();
  };
  const auto integer = [&](const char* key, int& out) {
    if (!v[key].isInt()) {
      if (missing.empty()) missing = key;
      return;
    }
    out = v[key].asInt();
  };
  const auto array = [&](const char* key, std::span<double> out) {
    const Json::Value& a = v[key];
    if (!a.isArray() || a.size() != out.size()) {
      if (missing.empty()) missing = key;
      return;
    }
    for (Json::ArrayIndex i = 0; i < a.size(); ++i) {
      if (!a[i].isNumeric()) {
        if (missing.empty()) missing = key;
        return;
      }
      out[i] = a[i].asDouble();
    }
  };
  integer("num_faces", m.num_faces);
  integer("feature_vertex", m.feature_vertex);
  array("turn_rad", m.turn_rad);
  array("inner_length_mm", m.inner_length_mm);
  number("min_outer_length_mm", m.min_outer_length_mm);
  number("fillet_radius_mm", m.fillet_radius_mm);
  number("height_mm", m.height_mm);
  number("width_mm", m.width_mm);
  array("sample_point_mm", std::span<double>(m.sample_point_mm.data(), 2));
  number("sample_orientation_rad", m.sample_orientation_rad);
  number("sample_noise_mm", m.sample_noise_mm);
  if (!missing.empty()) {
    return Invalid("edge model JSON: \"" + missing + "\" is missing or of the wrong type");
  }
  if (const std::string why = ValidateEdgeModel(m); !why.empty()) {
    return Invalid("edge model JSON: " + why);
  }
  EdgeModelParseResult r;
  r.status = EdgeStatus::kOk;
  r.model = m;
  return r;
}

std::vector<std::uint8_t> SerializeProfile(const Profile& profile) {
  const std::size_t n = profile.size();
  if (profile.valid.size() != n || profile.intensity.size() != n) {
    throw std::invalid_argument("the profile's points, valid flags and intensities differ in size");
  }
  std::vector<std::uint8_t> out;
  out.reserve(kProfileHeader + n * kProfilePoint);
  for (const char c : kProfileMagic) out.push_back(static_cast<std::uint8_t>(c));
  Put(out, kProfileVersion);
  Put(out, profile.sequence);
  Put(out, static_cast<std::int64_t>(profile.exposure_start.time_since_epoch().count()));
  Put(out, static_cast<std::int64_t>(profile.exposure_end.time_since_epoch().count()));
  Put(out, static_cast<std::uint32_t>(n));
  for (std::size_t i = 0; i < n; ++i) {
    Put(out, profile.points_mm[i].x());
    Put(out, profile.points_mm[i].y());
    Put(out, static_cast<std::uint8_t>(profile.valid[i] != 0 ? 1 : 0));
    Put(out, profile.intensity[i]);
  }
  return out;
}

Profile DeserializeProfile(std::span<const std::uint8_t> blob) {
  if (blob.size() < kProfileHeader || std::memcmp(blob.data(), kProfileMagic, 4) != 0) {
    throw std::invalid_argument("not a stored profile (wrong magic or too short)");
  }
  std::size_t at = 4;
  if (Take<std::uint32_t>(blob, at) != kProfileVersion) {
    throw std::invalid_argument("stored profile: unknown version");
  }
  Profile p;
  p.sequence = Take<std::uint64_t>(blob, at);
  p.exposure_start = CellTime(CellDuration(Take<std::int64_t>(blob, at)));
  p.exposure_end = CellTime(CellDuration(Take<std::int64_t>(blob, at)));
  const std::uint32_t n = Take<std::uint32_t>(blob, at);
  if (blob.size() != kProfileHeader + static_cast<std::size_t>(n) * kProfilePoint) {
    throw std::invalid_argument("stored profile: " + std::to_string(blob.size()) + " bytes for " +
                                std::to_string(n) + " points");
  }
  p.points_mm.resize(n);
  p.valid.resize(n);
  p.intensity.resize(n);
  for (std::uint32_t i = 0; i < n; ++i) {
    const double y = Take<double>(blob, at);
    const double z = Take<double>(blob, at);
    p.points_mm[i] = Eigen::Vector2d(y, z);
    p.valid[i] = Take<std::uint8_t>(blob, at);
    p.intensity[i] = Take<float>(blob, at);
  }
  return p;
}

}  // namespace cellsrv::teaching
