#pragma once

// The physics of the simulated laser line scanner: one profile from the scene, given the TRUE
// pose of the laser at mid-exposure. No clock, lifecycle or threads here (SimProfileScanner adds
// those); this is what tests and benchmarks drive directly.
//
// Geometry (laser frame, mm): the emitter sits at the origin and fans the laser sheet over the
// YZ plane; column i of n looks along (0, sin a_i, cos a_i), a_i evenly spaced over
// [-a_max, a_max] with tan(a_max) = (field_width / 2) / z_max. The sensor's camera sits at
// `camera_position_mm` (default 40 mm along +x: the triangulation baseline, about 21 deg at
// mid-range). A column measures a point only if
//   - the laser ray's first hit lies within [z_min, z_max] (anything nearer blocks the ray),
//   - the ray from that point to the camera is unobstructed and the camera sees the lit side
//     of the surface (shadowing and occlusion),
//   - the return is strong enough: it drops out with a probability that rises to 1 as the
//     incidence angle approaches `grazing_limit_rad` (over `grazing_band_rad`) and as the
//     signal reflectance * cos(incidence) falls from 2 * min_signal to min_signal.
// Range noise: the measured point moves along its laser ray so that z gets a Gaussian error of
// `noise_sigma_mm` (the sensor measures the line position on its camera, which maps to a point
// on the ray of that column). A seeded fraction of valid points become spikes: moved along the
// ray by a uniform +-[spike_min_mm, spike_max_mm] in z, still flagged valid.
//
// Determinism: the random draws of a profile come from a generator seeded by (seed, trigger
// sequence number) only, so a profile does not depend on which profiles were measured before
// it, and the same seed, sequence and pose give a byte-identical profile.
//
// Threading: Measure() is const and may run concurrently; the scene must not change meanwhile.

#include <cstdint>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/profile_scanner.h"
#include "cellsrv/drivers/sim/scene/scene.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {

struct LaserScannerSettings {
  int points_per_profile = 1280;  ///< Columns, 2..4096.
  double z_min_mm = 80.0;
  double z_max_mm = 130.0;
  double field_width_mm = 50.0;  ///< Line width at z_max_mm.
  Eigen::Vector3d camera_position_mm = Eigen::Vector3d(40.0, 0.0, 0.0);  ///< laser frame
  double noise_sigma_mm = 0.03;   ///< Gaussian range (z) noise, 1 sigma.
  double spike_fraction = 0.001;  ///< Of valid points.
  double spike_min_mm = 1.0;
  double spike_max_mm = 10.0;
  double grazing_limit_rad = DegToRad(80.0);  ///< Incidence beyond which there is no return.
  double grazing_band_rad = DegToRad(5.0);    ///< Dropout ramp below the limit.
  double min_signal = 0.04;  ///< reflectance * cos(incidence) below this: no return.
  /// Self-intersection guard for the shadow ray back to the camera [mm].
  double shadow_ray_offset_mm = 1e-3;
  std::uint64_t seed = 1;

  /// Throws std::invalid_argument naming the offending field.
  void Validate() const;
};

/// Faults the simulation API can inject.
struct LaserScannerFaults {
  bool dropout_burst = false;  ///< Every point invalid (dirty window, laser interlock).
  /// When >= 0, replaces noise_sigma_mm.
  double noise_sigma_override_mm = -1.0;
};

class LaserScannerModel {
 public:
  /// Keeps a reference to `scene`, which must outlive the model.
  LaserScannerModel(const Scene& scene, const LaserScannerSettings& settings);

  const LaserScannerSettings& settings() const { return settings_; }
  ScannerInfo info() const;

  /// Measures the profile of trigger `sequence` with the laser at `T_world_laser` (its true
  /// pose at mid-exposure; motion during the exposure is not modelled). Sets points, validity
  /// and intensity and `sequence`; leaves the exposure times of `out` alone. Reuses `out`'s
  /// storage, so a caller measuring many profiles does not allocate.
  void Measure(const Eigen::Isometry3d& T_world_laser, std::uint64_t sequence, Profile& out,
               const LaserScannerFaults& faults = {}) const;
  Profile Measure(const Eigen::Isometry3d& T_world_laser, std::uint64_t sequence,
                  const LaserScannerFaults& faults = {}) const;

  /// Unit direction of column i's laser ray, laser frame.
  const Eigen::Vector3d& column_direction(int i) const { return directions_[i]; }

 private:
  const Scene& scene_;
  LaserScannerSettings settings_;
  std::vector<Eigen::Vector3d> directions_;
};

}  // namespace cellsrv::sim
