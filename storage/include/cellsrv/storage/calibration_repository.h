#pragma once

// Calibrations: immutable versions, exactly one active per kind, each with its quality report.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "cellsrv/drivers/pose.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/resources.h"

namespace cellsrv::storage {

/// What a calibration calibrates.
enum class CalibrationKind {
  kLaser,           ///< T_wrist_laser, by ball matching.
  kTool,            ///< T_wrist_tool, by visual servoing with two cameras.
  kOverheadCamera,  ///< The 2D overhead camera's model, used to localise parts in X, Y, Rz.
};

/// "laser", "tool" or "overhead_camera": the form stored in SQL and used in messages.
std::string_view ToString(CalibrationKind kind);
/// The inverse of ToString. @throws InvalidArgumentError naming `field` for any other text.
CalibrationKind CalibrationKindFromString(std::string_view field, std::string_view text);

/// Quality figures of a fit, as the calibration procedure's Result reports them.
struct FitQuality {
  double rms_residual_mm = 0.0;  ///< [mm] RMS residual of the final fit; finite, >= 0.
  std::int64_t inliers = 0;      ///< Observations kept by the robust fit; >= 0.
  std::int64_t iterations = 0;   ///< Iterations run; >= 0.
  bool converged = false;
};

/// One named quality figure; the name is snake_case and ends in its unit where it has one
/// (`rms_residual_mm`, `condition_number`, `orientation_error_deg`).
struct CalibrationFigure {
  std::string name;    ///< [a-z][a-z0-9_]*, unique within a report.
  double value = 0.0;  ///< Finite.
};

/// One robot pose the calibration used.
struct CalibrationPose {
  /// Which stage used it ("orientation", "translation", "servo", ...); non-empty.
  std::string stage;
  Pose T_base_wrist;         ///< The flange pose (nominal, as the controller reported it).
  double residual_mm = 0.0;  ///< Its residual in the final fit [mm], finite, >= 0.
};

/// How good a calibration is and what it was computed from, beyond the summary in FitQuality:
/// enough to judge or redo it later without the operation's log. Every part may be empty;
/// calibrations stored before schema version 3 read back with an empty report. Values read back
/// exactly, except that a -0.0 in a figure or pose reads back as 0.0 (SQLite REAL columns).
struct CalibrationReport {
  /// What it was computed from, in words (e.g. "ball at (350, -250, 60) mm from the
  /// configuration; 5 sweeps ...").
  std::string inputs;
  /// In order; names unique, [a-z][a-z0-9_]*, values finite. Residuals, the condition numbers of
  /// the least-squares systems and whatever else the procedure measures go here.
  std::vector<CalibrationFigure> figures;
  /// In order (the order the procedure used them).
  std::vector<CalibrationPose> poses;
  /// Names of the covariance's rows/columns, with units ("tx_mm", "rx_rad"): non-empty, unique
  /// and without commas (they are stored comma-separated).
  std::vector<std::string> covariance_labels;
  /// The covariance of the fitted parameters: covariance_labels.size()^2 values, row-major,
  /// finite; empty when the labels are empty.
  std::vector<double> covariance;
};

/// One calibration version.
struct Calibration {
  std::string id;  ///< Resource id, [a-z][a-z0-9-]{0,62}.
  CalibrationKind kind = CalibrationKind::kLaser;
  std::string display_name;
  /// kLaser: T_wrist_laser; kTool: T_wrist_tool (mm, unit quaternion). Required for those kinds
  /// and absent for kOverheadCamera.
  std::optional<Pose> T_wrist_x;
  /// kOverheadCamera: the camera model as the vision code serialises it. Required (non-empty)
  /// for that kind and empty for the others.
  Blob camera_parameters;
  FitQuality quality;
  /// What made it, normally the operation name ("operations/calibrate-laser-3"). Required.
  std::string produced_by;
  /// Its quality report, stored and kept immutable with it and deleted with it.
  CalibrationReport report;
  /// [us since the Unix epoch, UTC] 0 on Create means "now".
  std::int64_t create_time_us = 0;
  /// Output only: whether this is the active calibration of its kind. Ignored by Create.
  bool active = false;
};

/// Whether Create makes the new version the active one of its kind.
enum class Activation {
  kActivate,     ///< The new version becomes active (what a calibration procedure wants).
  kKeepCurrent,  ///< The current active version stays; the new one is active only if none was.
};

/// Calibrations stored in a Database. Same threading as the Database; holds a reference to it,
/// so the Database must outlive the repository.
class CalibrationRepository {
 public:
  explicit CalibrationRepository(Database& db) : db_(db) {}

  /// "calibrations/{id}".
  static std::string ResourceName(std::string_view id);

  /// Stores a new version with its report, all in one transaction (nothing is stored if any part
  /// fails), and returns it as stored (create_time_us and active filled in).
  /// @throws InvalidArgumentError for a bad id, a missing or non-unit/non-finite T_wrist_x, a
  ///   kind/payload mismatch, negative or non-finite quality figures, an empty produced_by, or a
  ///   report breaking the rules of CalibrationReport; field() names the element, e.g.
  ///   "report.figures[3].name", "report.poses[0].T_base_wrist" or "report.covariance".
  /// @throws AlreadyExistsError if the id is taken.
  Calibration Create(const Calibration& calibration, Activation activation = Activation::kActivate);

  /// @throws NotFoundError if there is no such calibration.
  Calibration Get(const std::string& id);

  /// The active calibration of `kind`. @throws NotFoundError if none of that kind exists.
  Calibration GetActive(CalibrationKind kind);

  /// Makes `id` the active calibration of its kind (a rollback to an earlier version is just
  /// this). @throws NotFoundError if there is no such calibration.
  void Activate(const std::string& id);

  /// Calibrations ordered by (create_time_us, id), optionally of one kind only.
  /// @throws InvalidArgumentError for a negative page_size or a bad page_token.
  Page<Calibration> List(const PageRequest& request,
                         std::optional<CalibrationKind> kind = std::nullopt);

  /// Deletes a version nothing refers to, with its report.
  /// @throws NotFoundError if there is no such calibration.
  /// @throws FailedPreconditionError if it is active, or a reference part, path, localisation
  ///   run or table background used it (they must stay traceable).
  void Delete(const std::string& id);

 private:
  Database& db_;
};

}  // namespace cellsrv::storage
