#pragma once

// A reference part's frame and key areas (docs/localisation.md "Reference parts"): the few small
// patches of the part the laser scans to find its exact pose, each one straight sweep of the
// laser, stored in the part frame so that a new part's sweeps are the same sweeps moved by its
// coarse pose; and paths moved from the reference part onto a localised one. Pure functions;
// millimetres and radians.

#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/profile_scanner.h"
#include "cellsrv/localisation/icp.h"
#include "cellsrv/localisation/scan_cloud.h"

namespace cellsrv::localisation {

/// One key area: a straight sweep of the laser along its own x, centred on `T_part_laser`.
struct KeyArea {
  std::string name;  ///< [a-z][a-z0-9-]{0,62}, unique within a reference part.
  /// The laser's pose at the middle of the sweep, in the part frame; its z is the view direction.
  Eigen::Isometry3d T_part_laser = Eigen::Isometry3d::Identity();
  double length_mm = 16.0;  ///< Of the sweep, (0, 100].
  double spacing_mm = 0.2;  ///< Between profiles, [0.02, 2].
  /// Points whose range (laser z) is farther than this from the laser's stand-off at the middle
  /// are not the part's (the table below, a fixture) [mm], (0, 50].
  double depth_window_mm = 20.0;
  double standoff_mm = 105.0;  ///< The laser's distance to the area's centre along its z.
};

/// Settings of the default choice of key areas along a taught path.
struct DefaultKeyAreaSettings {
  double standoff_mm = 105.0;  ///< Laser to feature, along the view.
  double length_mm = 16.0;
  double spacing_mm = 0.2;
  /// The end areas look this much from the path's surface normal towards the part, so that the
  /// laser sees the end faces too [rad].
  double end_tilt_rad = 0.7853981633974483;
  /// The end areas are centred this far beyond the path's ends, and are end_length_mm long, so
  /// that they cross the part's end faces when a taught path stops a few millimetres short of
  /// them (automatic teaching stops where the feature is lost).
  double end_extension_mm = 5.0;
  double end_length_mm = 24.0;
};

/// "" when `area` is usable; otherwise why not, naming the field.
std::string ValidateKeyArea(const KeyArea& area);

/// The part frame a reference part gets when the operator gives none: the origin at the path's
/// first point, z the base's z, x the horizontal direction from the first point to the last
/// (the base's x when they are above each other). `T_base_path` are the path's poses (base).
/// Throws std::invalid_argument for an empty path.
Eigen::Isometry3d DefaultPartFrame(const std::vector<Eigen::Isometry3d>& T_base_path);

/// Three key areas along a taught path (poses with x along the path and z into the surface, in
/// the part frame): "start" and "end" across the feature just beyond the path's two ends,
/// tilted by end_tilt_rad towards the part so that the sweep crosses the part's end and sees its
/// end face;
/// "middle" across the feature at the middle of the path, as the laser looks when teaching.
/// Together they hold every degree of freedom of an edge that ends at faces. Throws
/// std::invalid_argument for a path under two poses or of zero length.
std::vector<KeyArea> DefaultKeyAreas(const std::vector<Eigen::Isometry3d>& T_part_path,
                                     const DefaultKeyAreaSettings& settings = {});

/// The laser poses of an area's sweep (the first and the last profile) for a part at
/// `T_base_part`.
struct SweepEnds {
  Eigen::Isometry3d start = Eigen::Isometry3d::Identity();
  Eigen::Isometry3d end = Eigen::Isometry3d::Identity();
};
SweepEnds SweepFor(const KeyArea& area, const Eigen::Isometry3d& T_base_part);

/// Appends `profile`, seen from `T_base_laser`, as a row of `scan` (base frame): each point
/// (0, y, z) of the laser frame in base, NaN where it is invalid, outside the area's depth
/// window, or below `floor_mm` (base z: the table, and what lies on it, are not the part). Sets
/// the scan's width from the first row; throws std::invalid_argument for a row of another width.
void AppendProfileRow(const KeyArea& area, const Eigen::Isometry3d& T_base_laser,
                      const Profile& profile, double floor_mm, ScanCloud& scan);

/// The registration's settings for a localisation round: the first from the coarse pose, which
/// leaves the tilt (up to 5 degrees, about 13 mm at the end of a 300 mm part) to the scans and so
/// reaches 15 mm for pairs; the later ones from the last round's pose, 4 mm. Both run on until
/// the steps are a tenth of a standard error: along the directions the key areas hold weakly the
/// steps creep, and a localisation's time is in its sweeps, not here.
IcpSettings LocalisationRoundSettings(bool first_round);

/// The key areas and the part frame as the reference part's stored JSON document (version 1).
std::string KeyAreasToJson(const std::vector<KeyArea>& areas);
/// The inverse; throws std::invalid_argument naming what is wrong (and ValidateKeyArea's reason).
std::vector<KeyArea> KeyAreasFromJson(std::string_view json);

/// A path taught on the reference part (at `T_base_reference`) moved onto a part localised at
/// `T_base_part`: T_base_part * T_base_reference^-1 * T_base_path for each pose.
std::vector<Eigen::Isometry3d> TransferPath(const std::vector<Eigen::Isometry3d>& T_base_path,
                                            const Eigen::Isometry3d& T_base_reference,
                                            const Eigen::Isometry3d& T_base_part);

}  // namespace cellsrv::localisation
