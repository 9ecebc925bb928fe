#pragma once

// Organised laser scans of a key area (docs/localisation.md): one row per profile, one column per
// point of the profile, with the laser's position for each row. Normals come from the organised
// neighbours. A compact binary form is stored in SQLite, and PLY and PCD are written for other
// tools. Pure functions; millimetres.

#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "cellsrv/localisation/icp.h"

namespace cellsrv::localisation {

/// A scan of one key area, row by row. Invalid points (the laser saw nothing there) are NaN.
struct ScanCloud {
  std::string key_area;                  ///< Which key area, e.g. "area-1"; at most 255 bytes.
  int width = 0;                         ///< Points per row (per profile).
  int height = 0;                        ///< Rows (profiles).
  std::vector<Eigen::Vector3d> points;   ///< width * height, row-major; NaN where invalid.
  std::vector<Eigen::Vector3d> origins;  ///< height: the laser's position for each row.

  bool Valid(int row, int column) const;
  const Eigen::Vector3d& At(int row, int column) const {
    return points[static_cast<std::size_t>(row) * static_cast<std::size_t>(width) +
                  static_cast<std::size_t>(column)];
  }
  /// Points that are not NaN.
  std::size_t ValidCount() const;
};

/// Why a ScanCloud could not be read or used; the message names the field.
class ScanCloudError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Throws ScanCloudError unless width, height, points and origins agree, and every point is
/// finite or all NaN.
void CheckScanCloud(const ScanCloud& cloud);

struct NormalSettings {
  /// The neighbours used, this many rows and columns away on each side (the nearest valid one
  /// within that, looking outward).
  int reach = 3;
  /// Neighbours further than this [mm] are a different surface (a step, an edge).
  double max_neighbour_mm = 1.0;
};

/// The valid points that have a normal, and their normals, oriented toward the laser, with the
/// boundary flags. Each normal is the cross product of the row's and the column's central
/// differences. A point whose row or column has no valid neighbour within the reach is left out;
/// one within the reach of the first or last rows or columns, or with a side without a valid
/// neighbour of its surface within the reach, is on the boundary. `indices` (optional) gets
/// each kept point's index into cloud.points.
OrientedCloud OrganisedNormals(const ScanCloud& cloud, const NormalSettings& settings = {},
                               std::vector<std::uint32_t>* indices = nullptr);

/// The compact binary form, little-endian, stored in reference_parts.reference_scans:
/// the magic "CSCN", a version (uint32, 1) and the scan count (uint32); then for each scan the
/// key area (uint8 length and bytes), width and height (uint32 each), an origin (3 float64) and,
/// relative to it, float32 xyz for the row origins and for every point. Float32 relative to the
/// origin keeps 0.01 micrometre over a key area.
std::vector<std::uint8_t> EncodeScans(const std::vector<ScanCloud>& scans);
/// @throws ScanCloudError for a truncated or malformed blob, naming what is wrong.
std::vector<ScanCloud> DecodeScans(const std::vector<std::uint8_t>& blob);

/// Binary little-endian PLY of the valid points with their normals (x y z nx ny nz as float32,
/// in absolute coordinates, as float32 can; large coordinates lose micrometres there).
std::string ToPly(const ScanCloud& cloud, const NormalSettings& settings = {});
/// PCD v0.7, binary, organised (WIDTH x HEIGHT, NaN where invalid), fields x y z normal_x
/// normal_y normal_z as float32; normals NaN where there is none.
std::string ToPcd(const ScanCloud& cloud, const NormalSettings& settings = {});

}  // namespace cellsrv::localisation
