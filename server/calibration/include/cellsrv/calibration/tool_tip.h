#pragma once

// The tool tip on the flange, T_wrist_tool's position, from flange poses that all put the tip
// at one (unknown) point in space (docs/architecture.md, "Calibration"): the visual servoing
// brings the tip to the same reference pixels of two fixed cameras from N orientations, so
// R_i * t + o_i = P for every flange pose (R_i, o_i), linear in the tip t (flange frame) and
// the point P (base frame), solved by linear least squares.
//
// Pure function: no devices or threads. Millimetres.

#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace cellsrv::calibration {

struct ToolTipFitSettings {
  int min_poses = 4;                   ///< Flange poses at least (3 orientations determine t).
  double max_condition_number = 50.0;  ///< Gate on the least-squares system.
  /// [mm] Gate on the poses' RMS residual. The arm's own error changes by some tenths of a
  /// millimetre between orientations 30 degrees apart (0.15 mm RMS on the mock cell); a servo
  /// that ended on a wrong point is further off.
  double max_rms_residual_mm = 0.3;
};

struct ToolTipFitResult {
  bool ok = false;
  /// Why it failed (TOO_FEW_POSES, ILL_CONDITIONED, RESIDUAL_TOO_LARGE) with figure and limit.
  std::string failure_reason;
  std::string failure_message;
  double failure_figure = 0.0;
  double failure_limit = 0.0;

  Eigen::Vector3d tip_wrist_mm = Eigen::Vector3d::Zero();   ///< The tip in the flange frame.
  Eigen::Vector3d point_base_mm = Eigen::Vector3d::Zero();  ///< Where the poses put it.
  /// Per pose: |R_i t + o_i - P| [mm].
  std::vector<double> residuals_mm;
  double rms_residual_mm = 0.0;
  double max_residual_mm = 0.0;
  double condition_number = 0.0;
  /// Covariance of the tip [mm^2], from the residuals.
  Eigen::Matrix3d tip_covariance = Eigen::Matrix3d::Zero();
};

/// Solves the tip from `T_base_wrist` (the flange poses with the tip on the reference point).
/// Never throws for bad data; throws std::invalid_argument for invalid settings.
ToolTipFitResult FitToolTip(const std::vector<Eigen::Isometry3d>& T_base_wrist,
                            const ToolTipFitSettings& settings);

}  // namespace cellsrv::calibration
