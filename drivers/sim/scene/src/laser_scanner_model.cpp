#include "cellsrv/drivers/sim/scene/laser_scanner_model.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "cellsrv/drivers/sim/rng.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {
namespace {

void Check(bool ok, const std::string& message) {
  if (!ok) throw std::invalid_argument("LaserScannerSettings: " + message);
}

// Counter-based random numbers: draw k of column c of a profile is a hash of (profile key, c, k).
// Each column's numbers are independent of every other column's outcome (a shadow edge moving
// by a column does not reshuffle the noise of the rest), and a column that needs no numbers
// costs nothing; a sequential generator (Rng) would have to draw for every column to get the
// same independence, which was 15% of the scanner's time.
std::uint64_t Mix(std::uint64_t z) {
  z += 0x9E3779B97F4A7C15ull;
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}
// The 64 random bits of draw k of a column.
std::uint64_t DrawBits(std::uint64_t column_key, int k) {
  return Mix(column_key + static_cast<std::uint64_t>(k) * 0xD1B54A32D192ED03ull);
}
// Uniform in [0, 1) with 53 random bits.
double UniformDraw(std::uint64_t column_key, int k) {
  return static_cast<double>(DrawBits(column_key, k) >> 11) * 0x1.0p-53;
}
// A standard normal for draw k of a column by the inverse normal CDF (one uniform, and no log,
// sqrt or trigonometry for 85% of the draws: 7% of the scanner's time saved against
// Box-Muller). The uniform is (m + 1/2) / 2^52 for 52 random bits m: exact, and strictly inside
// (0, 1), so the quantile is always finite.
double NormalDraw(std::uint64_t column_key, int k) {
  return NormalQuantile((static_cast<double>(DrawBits(column_key, k) >> 12) + 0.5) * 0x1.0p-52);
}

// Per-thread scratch so that Measure() is const, reentrant and allocation-free after warm-up.
struct Scratch {
  std::vector<Ray> rays;
  std::vector<RayHit> hits;
  std::vector<Ray> shadow_rays;
  std::vector<int> shadow_columns;
  std::vector<std::uint8_t> occluded;
  std::vector<std::uint8_t> column_state;
};

}  // namespace

void LaserScannerSettings::Validate() const {
  Check(points_per_profile >= 2 && points_per_profile <= 4096,
        "points_per_profile must be in [2, 4096], got " + std::to_string(points_per_profile));
  Check(z_min_mm > 0.0 && z_max_mm > z_min_mm, "need 0 < z_min_mm < z_max_mm, got " +
                                                   std::to_string(z_min_mm) + ", " +
                                                   std::to_string(z_max_mm));
  Check(field_width_mm > 0.0, "field_width_mm must be > 0, got " + std::to_string(field_width_mm));
  Check(camera_position_mm.allFinite() && std::abs(camera_position_mm.x()) > 0.0,
        "camera_position_mm must be finite and off the laser plane (x != 0)");
  Check(noise_sigma_mm >= 0.0,
        "noise_sigma_mm must be >= 0, got " + std::to_string(noise_sigma_mm));
  Check(spike_fraction >= 0.0 && spike_fraction <= 1.0,
        "spike_fraction must be in [0, 1], got " + std::to_string(spike_fraction));
  Check(spike_min_mm >= 0.0 && spike_max_mm >= spike_min_mm,
        "need 0 <= spike_min_mm <= spike_max_mm");
  Check(grazing_limit_rad > 0.0 && grazing_limit_rad <= 0.5 * kPi && grazing_band_rad >= 0.0,
        "grazing_limit_rad must be in (0, pi/2] and grazing_band_rad >= 0");
  Check(min_signal >= 0.0 && min_signal < 1.0, "min_signal must be in [0, 1)");
  Check(shadow_ray_offset_mm > 0.0, "shadow_ray_offset_mm must be > 0");
}

LaserScannerModel::LaserScannerModel(const Scene& scene, const LaserScannerSettings& settings)
    : scene_(scene), settings_(settings) {
  settings_.Validate();
  const int n = settings_.points_per_profile;
  const double a_max = std::atan2(0.5 * settings_.field_width_mm, settings_.z_max_mm);
  directions_.resize(n);
  for (int i = 0; i < n; ++i) {
    const double a = -a_max + 2.0 * a_max * i / (n - 1);
    directions_[i] = Eigen::Vector3d(0.0, std::sin(a), std::cos(a));
  }
}

ScannerInfo LaserScannerModel::info() const {
  ScannerInfo info;
  info.points_per_profile = settings_.points_per_profile;
  info.z_min_mm = settings_.z_min_mm;
  info.z_max_mm = settings_.z_max_mm;
  info.field_width_mm = settings_.field_width_mm;
  return info;
}

Profile LaserScannerModel::Measure(const Eigen::Isometry3d& T_world_laser, std::uint64_t sequence,
                                   const LaserScannerFaults& faults) const {
  Profile profile;
  Measure(T_world_laser, sequence, profile, faults);
  return profile;
}

void LaserScannerModel::Measure(const Eigen::Isometry3d& T_world_laser, std::uint64_t sequence,
                                Profile& out, const LaserScannerFaults& faults) const {
  const LaserScannerSettings& s = settings_;
  const int n = s.points_per_profile;
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  out.sequence = sequence;
  out.points_mm.assign(n, Eigen::Vector2d(kNaN, kNaN));
  out.valid.assign(n, 0);
  out.intensity.assign(n, 0.0f);
  if (faults.dropout_burst) return;

  thread_local Scratch scratch;
  scratch.rays.resize(n);
  scratch.hits.resize(n);
  const Eigen::Matrix3d R = T_world_laser.linear();
  const Eigen::Vector3d emitter = T_world_laser.translation();
  const Eigen::Vector3d camera = T_world_laser * s.camera_position_mm;
  // Column directions have no x component: direction = y_axis sin(a) + z_axis cos(a), written
  // out because this loop runs 1280 times per profile.
  const Eigen::Vector3d y_axis = R.col(1), z_axis = R.col(2);
  for (int i = 0; i < n; ++i) {
    Ray& ray = scratch.rays[i];
    ray.origin = emitter;
    ray.direction = y_axis * directions_[i].y() + z_axis * directions_[i].z();
    ray.t_min = 0.0;
    ray.t_max = s.z_max_mm / directions_[i].z();
  }
  scene_.CastRays(scratch.rays, scratch.hits);

  // Which hits are in range and lit from the camera's side; those need a shadow ray.
  scratch.shadow_rays.clear();
  scratch.shadow_columns.clear();
  for (int i = 0; i < n; ++i) {
    const RayHit& hit = scratch.hits[i];
    if (!hit.hit()) continue;
    const double z = hit.t * directions_[i].z();
    if (z < s.z_min_mm || z > s.z_max_mm) continue;
    const Eigen::Vector3d to_camera = camera - hit.point;
    const double distance = to_camera.norm();
    const Eigen::Vector3d view = to_camera / distance;
    // Laser and camera must see the same side of the surface.
    if (hit.normal.dot(view) * hit.normal.dot(-scratch.rays[i].direction) <= 0.0) continue;
    Ray shadow;
    shadow.origin = hit.point;
    shadow.direction = view;
    shadow.t_min = s.shadow_ray_offset_mm;
    shadow.t_max = distance;
    scratch.shadow_rays.push_back(shadow);
    scratch.shadow_columns.push_back(i);
  }
  scratch.occluded.resize(scratch.shadow_rays.size());
  scene_.Occluded(scratch.shadow_rays, scratch.occluded);

  // The random numbers of a profile depend on (seed, sequence) only: see the header.
  const std::uint64_t profile_key =
      Rng::DeriveSeed(s.seed ^ (sequence * 0x9E3779B97F4A7C15ull), "laser-profile");
  const double sigma =
      faults.noise_sigma_override_mm >= 0.0 ? faults.noise_sigma_override_mm : s.noise_sigma_mm;
  const double grazing_start = s.grazing_limit_rad - s.grazing_band_rad;
  const double cos_grazing_limit = std::cos(s.grazing_limit_rad);
  const double cos_grazing_start = s.grazing_band_rad > 0.0 ? std::cos(grazing_start) : -1.0;
  const Eigen::Isometry3d T_laser_world_iso = T_world_laser.inverse();
  const Eigen::Matrix3d R_laser_world = T_laser_world_iso.linear();
  const Eigen::Vector3d t_laser_world = T_laser_world_iso.translation();
  scratch.column_state.assign(n, 0);  // 1: lit, in range, not shadowed
  for (std::size_t k = 0; k < scratch.shadow_columns.size(); ++k) {
    if (!scratch.occluded[k]) scratch.column_state[scratch.shadow_columns[k]] = 1;
  }
  for (int i = 0; i < n; ++i) {
    if (!scratch.column_state[i]) continue;
    const std::uint64_t column_key = Mix(profile_key + static_cast<std::uint64_t>(i));
    const RayHit& hit = scratch.hits[i];
    const double cos_incidence = std::abs(hit.normal.dot(scratch.rays[i].direction));
    const double signal = hit.reflectance * cos_incidence;
    double p_drop = 0.0;
    if (cos_incidence <= cos_grazing_limit) {
      p_drop = 1.0;
    } else if (cos_incidence < cos_grazing_start) {  // acos only for the few near-grazing hits
      const double incidence = std::acos(std::min(1.0, cos_incidence));
      p_drop = std::clamp((incidence - grazing_start) / s.grazing_band_rad, 0.0, 1.0);
    }
    if (s.min_signal > 0.0) {
      p_drop = std::max(p_drop, std::clamp((2.0 * s.min_signal - signal) / s.min_signal, 0.0, 1.0));
    }
    if (p_drop > 0.0 && UniformDraw(column_key, 0) < p_drop) continue;

    const Eigen::Vector3d p = R_laser_world * hit.point + t_laser_world;
    double dz = sigma > 0.0 ? sigma * NormalDraw(column_key, 3) : 0.0;
    const double u_spike = UniformDraw(column_key, 1);
    if (u_spike < s.spike_fraction) {
      const double size =
          s.spike_min_mm + (s.spike_max_mm - s.spike_min_mm) * UniformDraw(column_key, 2);
      dz = (u_spike < 0.5 * s.spike_fraction) ? -size : size;
    }
    // Along the column's ray: z grows by dz, y keeps its ratio to z.
    const double z = p.z() + dz;
    out.points_mm[i] = Eigen::Vector2d(p.y() * (z / p.z()), z);
    out.valid[i] = 1;
    out.intensity[i] = static_cast<float>(std::min(1.0, signal));
  }
}

}  // namespace cellsrv::sim
