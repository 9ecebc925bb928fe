#pragma once

// The text forms of calibrations for cellctl's `calibrate` and `calibration` commands: the
// quality report of a calibration version, a line of a list, the verdict of a re-check. The
// commands themselves are Client methods (client.h), defined in calibrate.cpp.

#include <array>
#include <optional>
#include <string>

#include "cell/v1/calibration_service.pb.h"
#include "cell/v1/geometry.pb.h"

namespace cellctl {

/// The command line's word ("laser", "tool", "overhead") to the kind; nullopt for another.
std::optional<cell::v1::CalibrationKind> CalibrationKindFromWord(const std::string& word);
/// The command line's word for a kind; "unspecified" for UNSPECIFIED and unknown values.
std::string CalibrationKindWord(cell::v1::CalibrationKind kind);
/// "calibrations/{id}" from a resource name (returned as is) or a bare id.
std::string CalibrationName(const std::string& name_or_id);

/// Roll, pitch and yaw [deg] of a unit quaternion, R = Rz(yaw) Ry(pitch) Rx(roll): the
/// convention of the configuration's drawings (rpy_deg). Pitch is in [-90, 90].
std::array<double, 3> RpyDeg(const cell::v1::Quaternion& q);

/// The quality report of a calibration version: name, kind, whether active, the pose (mm, and
/// rpy in degrees), rms residual, inliers, iterations, convergence, every figure, the poses used,
/// the standard deviations (square roots of the covariance diagonal, by label), what produced it
/// and from what.
void PrintCalibration(const cell::v1::Calibration& c);
/// One line: name, kind, active, rms residual, creation time, display name.
void PrintCalibrationLine(const cell::v1::Calibration& c);
/// A re-check: holds or not, drift and tolerance, figures, the server's summary.
void PrintVerification(const cell::v1::VerifyCalibrationResult& r);

}  // namespace cellctl
