#pragma once

// The default part of the mock cell, after Fig. 1 of the paper: a block standing on the table
// whose top edge is rounded (a fillet) and runs along a 3D curve with a tight bend in the middle.
// A path computed from a nominal model misses such an edge; a path taught with the laser on it
// follows it, which is what the cell exists to show.
//
// Part frame: z up, the block's bottom face at z = 0, origin at the centre of the plan
// bounding box. Units: millimetres, radians.
//
// Construction: the plan curve C(s) (s = arc length in plan, 0..length) turns by
// `bend_angle_rad` with a Gaussian curvature bump of width `bend_width_mm` in the middle. The
// block lies on the outer side of the bend (so offsets never self-intersect). Its cross-section
// perpendicular to C at s is a rectangle `width_mm` wide and h(s) high, h(s) = height_mm +
// height_rise_mm * sin(pi s / length), whose corner at the feature side has a circular fillet of
// `fillet_radius_mm`. The feature edge is therefore a 3D curve.

#include <vector>

#include <Eigen/Core>

#include "cellsrv/drivers/sim/scene/mesh.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {

struct FilletedBlockSettings {
  double length_mm = 300.0;                ///< Plan arc length of the edge.
  double height_mm = 40.0;                 ///< Block height at both ends.
  double height_rise_mm = 8.0;             ///< Extra height in the middle (makes the edge 3D).
  double width_mm = 40.0;                  ///< Across the edge, in plan.
  double fillet_radius_mm = 4.0;           ///< Radius of the rounded top edge.
  double bend_angle_rad = DegToRad(90.0);  ///< Total change of plan heading.
  double bend_width_mm = 18.0;             ///< Std dev of the curvature bump (min radius ~29 mm).
  double station_spacing_mm = 1.0;         ///< Mesh resolution along the edge.
  int fillet_segments = 16;                ///< Facets across the fillet (even: a vertex at 45 deg).
  int face_subdivisions = 1;               ///< Facets across each flat side of the section.
  /// Largest distance between neighbouring points of the truth polylines (in 3D) [mm].
  double feature_spacing_mm = 0.1;
};

struct FilletedBlock {
  TriangleMesh mesh;  ///< Closed, outward-wound.
  /// The feature: the fillet's mid-arc point (where its normal bisects the wall and top
  /// normals), as a dense polyline in the part frame [mm], sampled on the exact curve evenly in
  /// s, no two points more than `feature_spacing_mm` apart. The mesh has a vertex row on it.
  std::vector<Eigen::Vector3d> feature_curve_part;
  /// The virtual sharp corner (wall plane meets top plane) the fillet rounds off, same spacing.
  std::vector<Eigen::Vector3d> corner_curve_part;
};

/// Throws std::invalid_argument naming the setting when a value is out of range (non-positive
/// sizes, fillet wider than the block, odd or < 2 fillet segments).
FilletedBlock MakeFilletedBlock(const FilletedBlockSettings& settings = {});

/// Settings for a finer tessellation of the same part with about `triangles` triangles (for
/// benchmarks against a heavy mesh).
FilletedBlockSettings FilletedBlockWithTriangles(int triangles);

}  // namespace cellsrv::sim
