// The edge model's vocabulary and its validation (edge_model.h); the stored form is
// edge_model_store.cpp's JSON.

#include <cmath>
#include <cstdint>
#include <sstream>
#include <string>
#include <vector>

#include "cellsrv/drivers/units.h"
#include "cellsrv/teaching/edge_model.h"

namespace cellsrv::teaching {
namespace {

// Turns flatter than this do not make a vertex a profile can show; sharper ones fold back.
constexpr double kMinTurnRad = 5.0 * kPi / 180.0;
constexpr double kMaxTurnRad = 175.0 * kPi / 180.0;

template <typename T>
std::string Str(const T& v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

}  // namespace

std::string_view ToString(EdgeType type) {
  switch (type) {
    case EdgeType::kCorner:
      return "Corner";
    case EdgeType::kFillet:
      return "Fillet";
    case EdgeType::kStep:
      return "Step";
    case EdgeType::kGroove:
      return "Groove";
    case EdgeType::kLap:
      return "Lap";
  }
  return "Unknown";
}

int FaceCount(EdgeType type) {
  switch (type) {
    case EdgeType::kCorner:
    case EdgeType::kFillet:
      return 2;
    case EdgeType::kStep:
    case EdgeType::kLap:
      return 3;
    case EdgeType::kGroove:
      return 4;
  }
  return 0;
}

std::string_view ToString(EdgeStatus status) {
  switch (status) {
    case EdgeStatus::kOk:
      return "Ok";
    case EdgeStatus::kInvalidInput:
      return "InvalidInput";
    case EdgeStatus::kInvalidSettings:
      return "InvalidSettings";
    case EdgeStatus::kInvalidModel:
      return "InvalidModel";
    case EdgeStatus::kNotFound:
      return "NotFound";
    case EdgeStatus::kAmbiguous:
      return "Ambiguous";
    case EdgeStatus::kOutOfRange:
      return "OutOfRange";
  }
  return "Unknown";
}

double EdgeModel::feature_angle_rad() const {
  return kPi - std::abs(turn_rad[static_cast<std::size_t>(feature_vertex)]);
}

ProfileRegion ProfileRegion::YRange(double y_min_mm, double y_max_mm) {
  ProfileRegion r;
  r.y_min_mm = y_min_mm;
  r.y_max_mm = y_max_mm;
  return r;
}

ProfileRegion ProfileRegion::IndexRange(std::size_t first_index, std::size_t last_index) {
  ProfileRegion r;
  r.by_index = true;
  r.first_index = first_index;
  r.last_index = last_index;
  return r;
}

std::string ValidateEdgeModel(const EdgeModel& m) {
  const int k = FaceCount(m.type);
  if (k == 0) return "unknown type " + Str(static_cast<int>(m.type));
  if (m.num_faces != k) {
    return "num_faces = " + Str(m.num_faces) + ", a " + std::string(ToString(m.type)) + " has " +
           Str(k);
  }
  if (m.feature_vertex < 0 || m.feature_vertex > k - 2) {
    return "feature_vertex = " + Str(m.feature_vertex) + " is not a vertex of " + Str(k) + " faces";
  }
  for (int i = 0; i < k - 1; ++i) {
    const double t = m.turn_rad[static_cast<std::size_t>(i)];
    if (!(std::abs(t) >= kMinTurnRad && std::abs(t) <= kMaxTurnRad)) {
      return "turn_rad[" + Str(i) + "] = " + Str(t) + ", |turn| must be in [5, 175] degrees";
    }
  }
  for (int i = 0; i < k - 2; ++i) {
    const double l = m.inner_length_mm[static_cast<std::size_t>(i)];
    if (!(l > 0.0 && l < 1e3)) {
      return "inner_length_mm[" + Str(i) + "] = " + Str(l) + " must be in (0, 1000)";
    }
  }
  const double t_feature = m.turn_rad[static_cast<std::size_t>(m.feature_vertex)];
  if ((m.type == EdgeType::kStep || m.type == EdgeType::kLap) && !(t_feature > 0.0)) {
    return "the feature vertex of a step or lap joint must be convex (turn_rad[" +
           Str(m.feature_vertex) + "] = " + Str(t_feature) + ")";
  }
  if (m.type == EdgeType::kGroove && !(m.feature_vertex == 1 && t_feature < 0.0)) {
    return "a groove's feature vertex is 1, its concave root (feature_vertex = " +
           Str(m.feature_vertex) + ", turn = " + Str(t_feature) + ")";
  }
  if (m.type == EdgeType::kFillet) {
    if (!(m.fillet_radius_mm > 0.0 && m.fillet_radius_mm < 1e3)) {
      return "fillet_radius_mm = " + Str(m.fillet_radius_mm) + " must be in (0, 1000)";
    }
  } else if (m.fillet_radius_mm != 0.0) {
    return "fillet_radius_mm = " + Str(m.fillet_radius_mm) + " must be 0 for a " +
           std::string(ToString(m.type));
  }
  if (!(m.min_outer_length_mm > 0.0 && m.min_outer_length_mm < 1e3)) {
    return "min_outer_length_mm = " + Str(m.min_outer_length_mm) + " must be in (0, 1000)";
  }
  const double rest[] = {m.height_mm,
                         m.width_mm,
                         m.sample_point_mm.x(),
                         m.sample_point_mm.y(),
                         m.sample_orientation_rad,
                         m.sample_noise_mm};
  for (const double v : rest) {
    if (!std::isfinite(v)) return "a sample figure is not finite (" + Str(v) + ")";
  }
  return {};
}

const EdgeCandidate* NearestCandidate(const EdgeLocateResult& result,
                                      const Eigen::Vector2d& expected_mm, double max_distance_mm) {
  if (!result.ok() && result.status != EdgeStatus::kAmbiguous) return nullptr;
  const EdgeCandidate* best = nullptr;
  for (const EdgeCandidate& c : result.candidates) {
    if (!c.in_range) continue;
    if (best == nullptr ||
        (c.point_mm - expected_mm).squaredNorm() < (best->point_mm - expected_mm).squaredNorm()) {
      best = &c;
    }
  }
  if (best == nullptr || (best->point_mm - expected_mm).norm() > max_distance_mm) return nullptr;
  return best;
}

}  // namespace cellsrv::teaching
