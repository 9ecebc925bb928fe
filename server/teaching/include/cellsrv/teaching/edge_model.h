#pragma once

// Edge models: the 2D vision engine on laser profiles that teaching uses to find the feature a
// path follows (docs/teaching.md, "Edge models"). A model is learned once from a sample profile
// and a region the operator marks; locating it in a profile gives the feature point, its
// orientation, a score and every candidate.
//
// Frames and units: millimetres and radians, in the `laser` frame of the profile (y across the
// line, z the range, +z away from the sensor; see cellsrv/drivers/profile_scanner.h). Points are
// in column order, so neighbours in the profile are neighbours on the surface.
//
// The feature is a chain of plane faces (lines in the laser plane) met at vertices; the model
// keeps the signed turn between consecutive faces (positive: convex, the vertex points at the
// sensor; negative: concave), the lengths of the inner faces and, for a fillet, the radius:
//   kCorner  2 faces.                          Point: the vertex.
//   kFillet  2 faces and a tangent arc.        Point: where the bisector of the faces meets the
//                                              arc.
//   kStep    3 faces (upper, wall, lower).     Point: the upper (convex) edge's vertex.
//   kGroove  4 faces (top, flank, flank, top). Point: the root, the flanks' vertex.
//   kLap     3 faces (top plate, its edge face, lower plate). Point: the top plate's edge vertex.
// A step and a lap joint have the same chain; they differ in the geometry learned (a step's
// wall angle and height, a plate's edge face and thickness), and a model of one does not match
// the other unless their geometry agrees within the tolerances.
// Orientation: the angle of a normal n as a rotation about the laser's x axis from -z:
// orientation = atan2(n_y, -n_z), 0 when n points straight at the sensor. For a corner and a
// fillet n is the bisector of the two faces meeting at the feature vertex (each face's normal
// taken on the sensor's side); for a groove the bisector of its two top faces (the plate's
// normal: the flanks are short and so poorly measured); for a step and a lap joint, whose wall
// is short and steep, the upper face's normal.
//
// The method (LocateEdge), in order:
//   1. The valid points are compacted (spikes are kept: the segmentation skips them, the robust
//      fits weight them out).
//   2. Split-and-merge line segmentation on every segmentation_stride-th point, a decimated
//      point that is an isolated spike (neither its left nor its right neighbours'
//      extrapolation nor their midpoint predicts it within spike_threshold_mm) replaced by the
//      next one of its stride.
//   3. Candidates: runs of segments whose turns match the model's within the coarse tolerance,
//      with gaps no wider than the vertex allows (an arc's chord for a fillet; at a sharp
//      vertex both segments end within 2 mm of their lines' intersection, so that a few short
//      clutter segments between them are skipped). They are refined longest faces first, one
//      per coarse feature vertex.
//   4. Refinement on the full resolution data: every face is fitted by total least squares with
//      Tukey's biweight on the points of a window that starts vertex_margin_mm (for a fillet,
//      the tangent point plus the margin) from its vertex. A first pass on every 4th point of
//      the outer faces' windows from the segments (an unweighted fit, the scale from the MAD,
//      two reweightings); a second on all the points of the windows from the first pass's
//      vertices, within 8 scales of its lines: a one-step biweight fit from them, the scale
//      from its inliers, and more reweightings only while the inliers still change.
//   5. Checks: the turns and inner lengths against the model, and the points around every
//      vertex against the refined shape (sharp corner or arc of the model's radius), so a corner
//      model does not accept a fillet and a fillet model does not accept a sharp corner or
//      another radius. A vertex hidden by occlusion or dropouts is not accepted: the feature is
//      not found rather than extrapolated.
//   6. The feature point: the vertex; for a fillet the circle of the model's radius centred on
//      the faces' bisector fitted to the arc's points (from the faces alone the point would
//      carry the learned radius's error into every location).
//   7. Score in (0, 1]: the worst vertex's fraction of points on the shape times Gaussian terms
//      of the turn and length errors in units of their tolerances.
//
// Failure: nothing here throws for bad data, a bad model or bad settings; the result's `status`
// and `failure_message` say why (settings out of range too, unlike the calibration fits, so
// that a setting an operator types cannot end a teaching session).
//
// Cost: about 14 microseconds to locate a fillet model in a 1,280-point profile with a reused
// workspace on one core of a shared machine (tests/server/teaching/bench_edge_locate.cpp), no
// allocation per call after the first.
//
// Threading: pure functions; concurrent calls are independent if each uses its own workspace.
// The same input gives the same result (no randomness).

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "cellsrv/drivers/profile_scanner.h"

namespace cellsrv::teaching {

enum class EdgeType : std::uint8_t {
  kCorner = 1,  ///< Sharp convex or concave corner.
  kFillet = 2,  ///< Rounded edge of radius r between two faces.
  kStep = 3,
  kGroove = 4,  ///< V-groove with its top faces.
  kLap = 5,     ///< Lap joint.
};

/// The enumerator's name without the k ("Fillet").
std::string_view ToString(EdgeType type);
/// Faces of the type's chain (2, 2, 3, 4, 3); 0 for a value outside the enum.
int FaceCount(EdgeType type);

/// Most faces a chain has.
inline constexpr int kMaxFaces = 4;

/// The learned model. Build one with LearnEdgeModel or EdgeModelFromJson (edge_model_store.h).
struct EdgeModel {
  EdgeType type = EdgeType::kCorner;
  int num_faces = 2;
  /// Vertex of the feature point: between faces feature_vertex and feature_vertex + 1.
  int feature_vertex = 0;
  /// Signed turn from face i to face i + 1 (i < num_faces - 1), in (-pi, pi): positive convex.
  std::array<double, kMaxFaces - 1> turn_rad{};
  /// Length of inner face i + 1 between its two vertices (i < num_faces - 2).
  std::array<double, kMaxFaces - 2> inner_length_mm{};
  /// The first and last faces must show at least this much of themselves.
  double min_outer_length_mm = 2.0;  ///< [mm]
  double fillet_radius_mm = 0.0;     ///< [mm] kFillet only; 0 otherwise.
  /// kStep, kLap: distance of the lower face's vertex from the upper face's line (step height,
  /// plate thickness); kGroove: depth of the root below the line through the top vertices.
  double height_mm = 0.0;  ///< [mm]
  double width_mm = 0.0;   ///< [mm] kGroove: distance between the top vertices; 0 otherwise.
  /// Where the feature was in the sample, and the sample's noise (robust scale of the faces).
  Eigen::Vector2d sample_point_mm = Eigen::Vector2d::Zero();
  double sample_orientation_rad = 0.0;
  double sample_noise_mm = 0.0;

  /// Angle between the two faces at the feature vertex, pi - |turn|: for a corner, a fillet or
  /// the groove's root the opening angle.
  double feature_angle_rad() const;
  bool convex() const { return turn_rad[feature_vertex] > 0.0; }
};

/// Empty when `model` is consistent (type, face count, feature vertex, finite values in range);
/// otherwise what is wrong, with the values.
std::string ValidateEdgeModel(const EdgeModel& model);

enum class EdgeStatus {
  kOk,
  kInvalidInput,     ///< Empty profile, mismatched sizes, too few valid points, bad region.
  kInvalidSettings,  ///< A setting out of range; the message names it.
  kInvalidModel,     ///< A malformed stored form or an inconsistent model.
  kNotFound,         ///< No candidate passes the checks.
  kAmbiguous,        ///< Several candidates with close scores; all are in `candidates`.
  kOutOfRange,       ///< Candidates exist but none in the settings' search window.
};

/// The enumerator's name without the k ("NotFound").
std::string_view ToString(EdgeStatus status);

struct EdgeModelParseResult {
  EdgeStatus status = EdgeStatus::kInvalidModel;
  std::string failure_message;
  EdgeModel model;
  bool ok() const { return status == EdgeStatus::kOk; }
};

/// The region of the sample the operator marks: a y range or an inclusive index range.
struct ProfileRegion {
  bool by_index = false;
  double y_min_mm = 0.0;
  double y_max_mm = 0.0;
  std::size_t first_index = 0;
  std::size_t last_index = 0;

  static ProfileRegion YRange(double y_min_mm, double y_max_mm);
  static ProfileRegion IndexRange(std::size_t first_index, std::size_t last_index);
};

struct EdgeSettings {
  /// A point farther than this from all three predictions of its neighbours is a spike.
  double spike_threshold_mm = 0.2;  ///< [mm]
  /// Split-and-merge works on every stride-th point, in [1, 16].
  int segmentation_stride = 4;
  /// A segment is split where a point is farther than this from its chord: about 5 sigma.
  double segmentation_tolerance_mm = 0.15;  ///< [mm]
  /// Turns must agree with the model's within this (coarse candidates: 2.5 times it).
  double angle_tolerance_rad = 8.0 * 3.14159265358979323846 / 180.0;  ///< [rad]
  /// Inner face lengths must agree within abs + rel * length.
  double length_tolerance_mm = 0.5;  ///< [mm]
  double length_tolerance_rel = 0.2;
  /// Points this close to a vertex (past a fillet's tangent point) are left out of the faces'
  /// fits: real edges are not infinitely sharp.
  double vertex_margin_mm = 0.25;  ///< [mm]
  /// Longest stretch of a face fitted, from its vertex.
  double fit_window_mm = 12.0;  ///< [mm]
  /// Points within this of a face's line (first pass) are its fit's points.
  double fit_band_mm = 0.5;  ///< [mm]
  /// Tukey's biweight cut-off in robust scales, and the scale's floor.
  double tukey_c = 4.685;
  double min_noise_sigma_mm = 0.005;  ///< [mm]
  /// Around each vertex (radius: margin plus this, plus a fillet's tangent length), this
  /// fraction of the points must lie within vertex_fit_tolerance_mm of the refined shape.
  double vertex_check_mm = 0.35;          ///< [mm]
  double vertex_fit_tolerance_mm = 0.12;  ///< [mm]
  double min_vertex_fit_fraction = 0.6;
  /// Learn: the outer faces' min_outer_length_mm in the model.
  double min_outer_length_mm = 2.0;  ///< [mm]
  /// Candidates whose score is at least this fraction of the best make the result ambiguous.
  double ambiguity_ratio = 0.8;
  /// Candidates whose feature points are closer than this are the same candidate.
  double duplicate_distance_mm = 1.0;  ///< [mm]
  /// Search window for the feature point; candidates outside it are kept with in_range false.
  double search_y_min_mm = -std::numeric_limits<double>::infinity();
  double search_y_max_mm = std::numeric_limits<double>::infinity();
  double search_z_min_mm = -std::numeric_limits<double>::infinity();
  double search_z_max_mm = std::numeric_limits<double>::infinity();
  int max_candidates = 16;
};

/// Empty when the settings are in range; otherwise the first setting out of range and its value.
std::string ValidateEdgeSettings(const EdgeSettings& settings);

struct EdgeCandidate {
  Eigen::Vector2d point_mm = Eigen::Vector2d::Zero();
  double orientation_rad = 0.0;
  double score = 0.0;
  bool in_range = true;  ///< Inside the settings' search window.
  /// The refined vertices (num_faces - 1 of them) and turns.
  std::array<Eigen::Vector2d, kMaxFaces - 1> vertices_mm{};
  std::array<double, kMaxFaces - 1> turn_rad{};
  /// Largest |turn - model turn| and |inner length - model length|.
  double max_turn_error_rad = 0.0;
  double max_length_error_mm = 0.0;
  double rms_residual_mm = 0.0;  ///< Of the faces' inliers.
  double noise_sigma_mm = 0.0;   ///< Largest robust scale of the faces.
  int inliers = 0;               ///< Points with a non-zero weight in the faces' fits.
  /// Profile indices of the first and last point of the faces' fits.
  std::size_t first_index = 0;
  std::size_t last_index = 0;
};

struct EdgeLocateResult {
  EdgeStatus status = EdgeStatus::kNotFound;
  /// Empty when ok(); otherwise why, with the numbers.
  std::string failure_message;
  /// The best in-range candidate (also for kAmbiguous); zero for other failures.
  Eigen::Vector2d point_mm = Eigen::Vector2d::Zero();
  double orientation_rad = 0.0;
  double score = 0.0;
  /// Every candidate that passed the checks, best score first, in range or not.
  std::vector<EdgeCandidate> candidates;
  int valid_points = 0;  ///< Points flagged valid with finite coordinates.
  int segments = 0;      ///< Segments of the segmentation.

  bool ok() const { return status == EdgeStatus::kOk; }
};

struct EdgeLearnResult {
  EdgeStatus status = EdgeStatus::kNotFound;
  std::string failure_message;
  EdgeModel model;
  bool ok() const { return status == EdgeStatus::kOk; }
};

namespace internal {
struct EdgeScratch;
}

/// Buffers reused across calls so that locating allocates nothing once they have grown. One per
/// thread.
class EdgeWorkspace {
 public:
  EdgeWorkspace();
  ~EdgeWorkspace();
  EdgeWorkspace(EdgeWorkspace&&) noexcept;
  EdgeWorkspace& operator=(EdgeWorkspace&&) noexcept;
  internal::EdgeScratch& scratch() { return *scratch_; }

 private:
  std::unique_ptr<internal::EdgeScratch> scratch_;
};

/// Learns a model of `type` from the points of `sample` in `region`: the region must hold the
/// feature's faces (the first and last segments in it are the outer faces; for a step, lap or
/// groove the longest segments between them are the inner faces). kNotFound when the region's
/// shape does not fit the type (too few faces, a step without a convex vertex).
EdgeLearnResult LearnEdgeModel(const Profile& sample, const ProfileRegion& region, EdgeType type,
                               const EdgeSettings& settings = {});

/// Locates `model` in `profile`, see the file comment. `result` is overwritten; its buffers and
/// the workspace's are reused.
void LocateEdge(const EdgeModel& model, const Profile& profile, const EdgeSettings& settings,
                EdgeWorkspace& workspace, EdgeLocateResult& result);

/// The same with a workspace of its own (allocates).
EdgeLocateResult LocateEdge(const EdgeModel& model, const Profile& profile,
                            const EdgeSettings& settings = {});

/// The stated rule for an ambiguous (or any) locate: the in-range candidate nearest to
/// `expected_mm` (where the laser was put to see the feature), if it lies within
/// `max_distance_mm` of it; nullptr otherwise, and when the result has no candidate (not found).
const EdgeCandidate* NearestCandidate(const EdgeLocateResult& result,
                                      const Eigen::Vector2d& expected_mm,
                                      double max_distance_mm = 1e9);

}  // namespace cellsrv::teaching
