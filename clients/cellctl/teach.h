#pragma once

// The teaching vocabulary of cellctl's `model`, `teach`, `session` and `path` commands: the
// command line's words for the enums, the text forms of edge models, locate results, manual
// teaching sessions, teaching results and paths, the terminal plot and the PNG of a located
// profile, and the export formats of a path. The commands themselves are Client methods
// (client.h), defined in teach.cpp.
//
// Frames and units: a profile and a located feature are in the laser plane (y across the line,
// z along the laser, away from the sensor) [mm], orientations [deg]; a path's poses are
// T_base_feature in the robot's base frame [mm], x along the path, z into the surface.

#include <optional>
#include <ostream>
#include <string>

#include "cell/v1/sensor_service.pb.h"
#include "cell/v1/teaching_service.pb.h"

namespace cellctl {

/// The command line's words: "fillet", "corner", "step", "groove", "lap"; nullopt for another.
std::optional<cell::v1::EdgeType> EdgeTypeFromWord(const std::string& word);
/// The word for a type; "unspecified" for UNSPECIFIED and unknown values.
std::string EdgeTypeWord(cell::v1::EdgeType type);
/// "+x" and "-x".
std::optional<cell::v1::TravelDirection> TravelDirectionFromWord(const std::string& word);
/// "continuous" and "stop-and-look".
std::optional<cell::v1::FineTeachMode> FineTeachModeFromWord(const std::string& word);
/// "coarse" and "fine".
std::optional<cell::v1::PathKind> PathKindFromWord(const std::string& word);
/// The word for a kind; "unspecified" for UNSPECIFIED and unknown values.
std::string PathKindWord(cell::v1::PathKind kind);
/// "edgeModels/{id}" from a resource name (returned as is) or a bare id.
std::string EdgeModelName(const std::string& name_or_id);
/// "paths/{id}" from a resource name (returned as is) or a bare id.
std::string PathName(const std::string& name_or_id);
/// "teachingSessions/{id}" from a resource name (returned as is) or a bare id.
std::string SessionName(const std::string& name_or_id);
/// "feature" and "tool".
std::optional<cell::v1::RecordOrientation> RecordOrientationFromWord(const std::string& word);
/// The word for an orientation; "feature" for UNSPECIFIED (the server's default), the number for
/// an unknown value.
std::string RecordOrientationWord(cell::v1::RecordOrientation orientation);

/// An edge model: name, type, shape figures (those of its type), where the feature was in the
/// sample profile, the sample profile (when the message has it), what produced it and when.
void PrintEdgeModel(const cell::v1::EdgeModel& m);
/// One line: name, type, convex or concave, angle, the type's size figure, creation time,
/// display name.
void PrintEdgeModelLine(const cell::v1::EdgeModel& m);

/// A locate result: status (and the server's message), the feature point, its orientation and
/// score, and every candidate (best first), for `edge_model` in `profile`.
void PrintLocate(const std::string& edge_model, const cell::v1::Profile& profile,
                 const cell::v1::LocateEdgeResponse& r);

/// Where a locate searched, for the drawings: both 0 means the whole profile (as on the wire).
struct SearchWindow {
  double y_min_mm = 0.0;
  double y_max_mm = 0.0;
  bool set() const { return y_min_mm != 0.0 || y_max_mm != 0.0; }
};

/// A terminal rendering of a located profile: the valid points in the laser plane ('.'), y
/// [mm] across and z [mm] down (away from the sensor), a character row twice as tall as a
/// column is wide so that the shape keeps its proportions; the feature point ('@') when found
/// and the other candidates ('o'); the z range at the left, the y range below, and a legend.
/// At most `columns` wide (plot area) and `rows` tall.
std::string LocatePlot(const cell::v1::Profile& profile, const cell::v1::LocateEdgeResponse& r,
                       const SearchWindow& window, int columns = 72, int rows = 18);

/// The size of the PNG that WriteLocatePng writes [px].
inline constexpr int kLocatePngWidthPx = 960;
inline constexpr int kLocatePngHeightPx = 720;

/// Draws a located profile to a PNG file at `path` (kLocatePngWidthPx x kLocatePngHeightPx,
/// RGB): the profile's valid points in the laser plane, y [mm] horizontal and z [mm] vertical
/// (down: away from the sensor) at the same scale, on labelled axes with tick values in mm and a
/// grid; the feature point (when found) as a red ring with its normal as a short arrow, the
/// other candidates as orange squares numbered by rank, the search window as grey lines; a
/// caption with the model, the profile, the status, the score and the point, and a legend.
/// Returns false with `error` set when it cannot encode or write the file.
bool WriteLocatePng(const std::string& path, const std::string& edge_model,
                    const cell::v1::Profile& profile, const cell::v1::LocateEdgeResponse& r,
                    const SearchWindow& window, std::string& error);

/// Draws a manual session's look as WriteLocatePng draws a locate, over `profile`, the look's
/// profile: the chosen candidate (when there is one) as the feature point, the other candidates
/// numbered by their index (the one `session choose` takes), a caption naming `session`. A look
/// does not carry its profile: when `profile` is null (it could not be read) or another one
/// (its sequence is not the look's), the drawing has the candidates only and a note in the plot
/// says why. Returns false with `error` set when it cannot encode or write the file.
bool WriteSessionLookPng(const std::string& path, const std::string& session,
                         const cell::v1::SessionLook& look, const cell::v1::Profile* profile,
                         std::string& error);

/// A session's look: the profile and status (the server's message), the tool pose latched with
/// it, the laser's x, every candidate (index, laser-plane y and z, score, base-frame position and
/// normal, in range or not; `*` the chosen one) and which is chosen, or how to choose one
/// (naming `session`).
void PrintSessionLook(const std::string& session, const cell::v1::SessionLook& look);
/// A session: name, edge model, laser calibration, creation time, every recorded point and the
/// last look.
void PrintTeachingSession(const cell::v1::TeachingSession& s);
/// A recorded point of `session`: its number, position, normal, profile, score, orientation and
/// rotation.
void PrintRecordedPoint(const std::string& session, const cell::v1::RecordPointResponse& r);
/// An alignment: the tangent, the looks and the line's residual, the turns, the tool pose it
/// ended at and the look there.
void PrintAlignResult(const std::string& session, const cell::v1::AlignSensorResult& r);

/// A path: name, kind, edge model, calibrations, what produced it, when, pose count, length,
/// the bounding box of its positions and its first and last pose (when the message has them).
void PrintPath(const cell::v1::Path& p);
/// One line: name, kind, pose count, length, creation time, display name.
void PrintPathLine(const cell::v1::Path& p);
/// A coarse teach: the stored path, why it stopped, length, cell time and every point.
void PrintCoarseResult(const cell::v1::TeachCoarsePathResult& r);
/// A fine teach: the stored path, the profiles (paired, located, outliers), the residuals, the
/// largest gap, length, the largest pose delay and the times.
void PrintFineResult(const cell::v1::TeachFinePathResult& r);

/// A path's export formats (`cellctl path export --format`, and the Python client's
/// export_path, which writes the same):
///   csv   a header line "x_mm,y_mm,z_mm,qw,qx,qy,qz,s_mm", then one row per pose: the position
///         [mm], the unit quaternion (w, x, y, z) of T_base_feature and the arc length along
///         the positions from the first pose [mm].
///   json  one object: "name", "display_name", "kind" ("coarse" or "fine"), "edge_model",
///         "calibrations" (array), "produced_by", "create_time" (RFC 3339), "length_mm",
///         "pose_count", and "poses", an array of objects with the csv's columns as keys.
///   ply   ASCII PLY 1.0: the positions as vertices (x, y, z [mm]) with the feature's normal
///         (minus the pose's z axis, unit) as nx, ny, nz, and an edge joining each pair of
///         consecutive poses (vertex1, vertex2); comments name the path.
/// Numbers are written in their shortest form that reads back to the same double.
enum class PathFormat { kCsv, kJson, kPly };

/// "csv", "json", "ply".
std::optional<PathFormat> PathFormatFromWord(const std::string& word);
/// Writes `path` (with its poses) in `format`.
void WritePath(std::ostream& out, const cell::v1::Path& path, PathFormat format);

}  // namespace cellctl
