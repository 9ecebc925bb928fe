#pragma once

// Ball matching: the laser plane's mounting on the flange, T_wrist_laser, from sweeps of the
// laser over a tooling ball of known diameter (docs/architecture.md, "Calibration").
//
// Input: sweeps. A sweep is a straight motion of the flange at one orientation, the laser's x
// axis (the plane's normal) roughly along the motion, the scanner free-running; each profile
// comes with the flange pose latched at its exposure (nominal kinematics, as the controller
// reports it). With an estimate T of T_wrist_laser a profile point (y, z) becomes the base
// point T_base_wrist * T * (0, y, z); a sweep's points then lie on the ball if T is right and on
// a stretched, sheared sphere if its orientation is wrong.
//
// Method:
// 1. Orientation. The sweeps at the reference orientation (three or more, the ball at
//    different places of the field of view) are assembled with the current estimate and fitted
//    with the robust sphere fit. With the right orientation every sweep gives the same centre;
//    with an orientation error e (a small rotation of the laser in the flange frame) the centre
//    of the sweep that crossed the ball with the flange at w moves by about w x e (flange
//    coordinates). The centres' spread is solved for e by linear least squares, the estimate
//    corrected, and the sweeps assembled and fitted again, until the correction is below the
//    tolerance: the iteration copes with the stretched spheres a wrong plane gives.
// 2. Translation. With the orientation known and the translation t set to zero, every sweep's
//    centre is c - R_base_wrist * t (c the ball centre in the base): a linear least-squares
//    system in (c, t) over sweeps at several flange orientations about the ball.
//
// Pure function: no devices, threads or storage; deterministic for the same input.
// Millimetres and radians.

#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "cellsrv/calibration/sphere_fit.h"

namespace cellsrv::calibration {

/// One profile of a sweep.
struct SweepProfile {
  std::uint64_t sequence = 0;
  /// The flange pose latched at the profile's exposure.
  Eigen::Isometry3d T_base_wrist = Eigen::Isometry3d::Identity();
  /// The profile's valid points (y, z) in the laser plane [mm].
  std::vector<Eigen::Vector2d> points_yz_mm;
};

/// One sweep over the ball.
struct BallSweep {
  /// True for the sweeps at the reference orientation that determine the plane's orientation
  /// (all at one flange orientation, the ball at different places of the field of view).
  bool orientation_stage = false;
  std::vector<SweepProfile> profiles;
};

struct BallMatchingSettings {
  double ball_diameter_mm = 25.4;  ///< [mm] Known diameter of the tooling ball.
  /// The sphere fit of each sweep; its known_radius_mm is set to half the diameter.
  SphereFitSettings sphere;
  int min_orientation_sweeps = 3;        ///< At least three places in the field of view.
  int min_translation_orientations = 3;  ///< Distinct flange orientations, reference included.
  int min_points_per_sweep = 500;        ///< Fewer valid ball points: the sweep is rejected.
  int max_orientation_iterations = 30;
  double orientation_tolerance_rad = 1e-7;  ///< [rad] Stop when the correction is smaller.
  /// [rad] Orientation-stage sweeps must share their flange orientation within this.
  double same_orientation_tolerance_rad = 1e-3;
  /// [rad] Two sweeps count as distinct orientations when their flange orientations differ by
  /// more than this.
  double distinct_orientation_rad = 0.05;
  double max_sweep_rms_mm = 0.1;  ///< [mm] A sweep's sphere-fit RMS above this: rejected.
  /// [mm] Gate on the translation system's worst residual. The arm's own error changes by a few
  /// tenths of a millimetre between the orientations; a sweep further off is bad data.
  double max_centre_residual_mm = 0.6;
  double max_condition_number = 200.0;  ///< Gate on both least-squares systems.
};

/// How one sweep was used.
struct SweepFit {
  bool used = false;
  std::string rejected_reason;  ///< Why it was not used; empty when used.
  std::int64_t points = 0;      ///< Valid profile points assembled.
  SphereFitResult sphere;       ///< The final fit (final orientation, zero translation).
  /// Flange orientation and position where the estimated plane crosses the fitted centre.
  Eigen::Isometry3d T_base_wrist_at_centre = Eigen::Isometry3d::Identity();
  /// [mm] Translation system residual of this sweep's centre (0 if not used).
  double centre_residual_mm = 0.0;
};

struct BallMatchingResult {
  bool ok = false;
  /// Why it failed (UPPER_SNAKE, e.g. TOO_FEW_VALID_SWEEPS), with the figure and its limit.
  std::string failure_reason;
  std::string failure_message;
  double failure_figure = 0.0;
  double failure_limit = 0.0;

  Eigen::Isometry3d T_wrist_laser = Eigen::Isometry3d::Identity();
  Eigen::Vector3d ball_centre_base_mm = Eigen::Vector3d::Zero();
  int orientation_iterations = 0;
  bool orientation_converged = false;
  double orientation_last_step_rad = 0.0;
  double orientation_condition_number = 0.0;
  double translation_condition_number = 0.0;
  double rms_centre_residual_mm = 0.0;  ///< Translation system, over the used sweeps.
  double max_centre_residual_mm = 0.0;
  double rms_sphere_residual_mm = 0.0;  ///< RMS of the used sweeps' sphere-fit residuals.
  std::int64_t inliers = 0;             ///< Ball points kept by the sphere fits, summed.
  int distinct_orientations = 0;
  /// Covariance of (t_x, t_y, t_z [mm], r_x, r_y, r_z [rad]): the translation and the rotation
  /// error in the flange frame, from the two systems' residuals.
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  std::vector<SweepFit> sweeps;  ///< One per input sweep, in order.
};

/// Solves T_wrist_laser from `sweeps`, starting from `initial_T_wrist_laser` (the drawing).
/// Never throws for bad data: a failed result names the reason. Throws std::invalid_argument
/// for invalid settings.
BallMatchingResult SolveBallMatching(const std::vector<BallSweep>& sweeps,
                                     const Eigen::Isometry3d& initial_T_wrist_laser,
                                     const BallMatchingSettings& settings);

/// Stage 1 alone, from the orientation-stage sweeps (the others are ignored): the result's
/// T_wrist_laser has the solved orientation and the initial translation, and only the
/// orientation figures and the rotation block of the covariance are set. A procedure that
/// started far off re-plans its sweeps with it.
BallMatchingResult SolvePlaneOrientation(const std::vector<BallSweep>& sweeps,
                                         const Eigen::Isometry3d& initial_T_wrist_laser,
                                         const BallMatchingSettings& settings);

/// The ball centre a single sweep measures with the mounting `T_wrist_laser` (the re-check and
/// the evaluation use it): the robust sphere fit of the assembled points with the known radius.
SphereFitResult MeasureBallCentre(const BallSweep& sweep, const Eigen::Isometry3d& T_wrist_laser,
                                  const BallMatchingSettings& settings);

/// The sweep's points in the base frame with the mounting `T_wrist_laser`.
std::vector<Eigen::Vector3d> AssembleSweep(const BallSweep& sweep,
                                           const Eigen::Isometry3d& T_wrist_laser);

}  // namespace cellsrv::calibration
