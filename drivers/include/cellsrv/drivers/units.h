#pragma once

// Angle units, one definition for the whole project. Inside the cell angles are radians; degrees
// appear only at its edges (configuration files, the wire, log and error messages, published
// data sheets) and are converted there with these constants, so that a value read in degrees
// and the same value written as a default in radians are the same double.

#include <numbers>

namespace cellsrv {

/// pi as a double (std::numbers::pi; the same double as the literal 3.14159265358979323846).
inline constexpr double kPi = std::numbers::pi;
/// Radians per degree: degrees * kRadPerDeg = radians.
inline constexpr double kRadPerDeg = kPi / 180.0;
/// Degrees per radian: radians * kDegPerRad = degrees.
inline constexpr double kDegPerRad = 180.0 / kPi;

/// Degrees to radians: exactly `deg * kRadPerDeg`, the conversion the configuration readers use.
inline constexpr double DegToRad(double deg) { return deg * kRadPerDeg; }
/// Radians to degrees: exactly `rad * kDegPerRad`.
inline constexpr double RadToDeg(double rad) { return rad * kDegPerRad; }

}  // namespace cellsrv
