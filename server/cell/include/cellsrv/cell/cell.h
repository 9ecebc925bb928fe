#pragma once

// The Cell owns the hardware drivers and the cell's database; every device access goes through
// it. It arbitrates the devices between operations (an operation holds the devices it uses; a
// call that needs a held device is refused ABORTED with ROBOT_BUSY, SCANNER_BUSY or
// CAMERA_BUSY naming the holder), keeps the control lease and its deadman (commands that move
// the robot or change a device need the lease), pairs every profile with its latched pose
// (PairedScans) and runs the long-running operations. It knows nothing of gRPC; server/api is
// its only caller. See docs/architecture.md.
//
// Threading: all methods are thread-safe. Database access goes through WithDatabase(), which
// serialises callers on one connection.

#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <typeindex>
#include <utility>
#include <variant>
#include <vector>

#include "cellsrv/cell/calibration.h"
#include "cellsrv/cell/execution.h"
#include "cellsrv/cell/hardware.h"
#include "cellsrv/cell/lease.h"
#include "cellsrv/cell/localisation.h"
#include "cellsrv/cell/operations.h"
#include "cellsrv/cell/paired_scans.h"
#include "cellsrv/cell/teaching.h"
#include "cellsrv/drivers/camera.h"
#include "cellsrv/drivers/profile_scanner.h"
#include "cellsrv/drivers/robot.h"

namespace cellsrv {
namespace storage {
class Database;
}

class ToolServo;

enum class CellKind { kMock, kHardware };

/// Parses "mock" or "hardware"; throws Error kInvalidArgument naming the value otherwise.
CellKind ParseCellKind(const std::string& text);
const char* CellKindName(CellKind kind);

enum class CellMode { kIdle, kBusy, kFault, kShuttingDown };

struct CellStatus {
  CellMode mode = CellMode::kIdle;
  std::vector<std::string> running_operations;      ///< Operation ids.
  std::string motion_operation;                     ///< Operation id, or empty.
  std::map<std::string, std::string> device_holds;  ///< Device -> operation id.
  std::optional<LeaseHolder> lease;
  std::optional<LeaseEnd> last_lease_end;
  std::chrono::milliseconds lease_timeout{0};
};

struct DriverStatus {
  std::string id;
  std::string type;
  std::string model;
  Lifecycle state = Lifecycle::kUnconfigured;
  std::string fault_reason;
};

/// Who sends a command: the control lease it holds (request metadata) and whether a long
/// operation it starts keeps running when that lease ends.
struct CommandContext {
  std::string lease_id;
  bool detach = false;
};

/// A MoveTo request in the core's units.
struct MoveRequest {
  /// Joint positions [rad], or a tool-centre-point pose T_base_tool of the active tool.
  std::variant<JointVector, Pose> target;
  bool linear = false;  ///< Straight line of the TCP (needs a pose target).
  /// Joint motion only: (0, 1] of each joint's maximum speed; unset: 0.25.
  std::optional<double> speed_fraction;
  /// Linear motion only: (0, 250] mm/s; unset: 50.
  std::optional<double> speed_mm_per_s;
};

/// Result of a move_to operation.
struct MoveResult {
  RobotState final_state;
  double position_error_mm = 0.0;  ///< Reached TCP position vs target (nominal kinematics).
};

/// Result of Cell::Stop.
struct StopResult {
  RobotState state;
  std::string cancelled_operation;  ///< Operation id, or empty.
};

/// Result of a backup_database operation.
struct BackupResult {
  std::string path;
  std::int64_t size_bytes = 0;
  std::int64_t page_count = 0;
};

/// A linear scan: the scanner free-running while the tool moves in a straight line.
struct ScanRequest {
  Pose T_base_tool;              ///< Where the line ends (active tool).
  double speed_mm_per_s = 20.0;  ///< (0, 250]
  double rate_hz = 200.0;        ///< (0, the scanner's maximum]
};

/// Result of a scan operation. Its profiles are read from PairedScans while it runs.
struct ScanResult {
  std::int64_t profile_count = 0;
  std::uint64_t first_sequence = 0;
  std::uint64_t last_sequence = 0;
  std::int64_t unpaired_count = 0;  ///< Profiles whose latched pose never arrived.
  std::int64_t dropped_count = 0;   ///< Profiles the scanner's buffer dropped.
  CellDuration duration{};          ///< From the first to the last exposure.
};

/// An operation kind the Cell can start and the type of its result (the `std::any` in a done
/// operation's response). server/api registers a conversion for each and checks at start-up
/// that none is missing.
struct OperationKind {
  std::string kind;
  std::type_index result_type;
};

/// The result type of an operation kind of Cell::OperationKinds(); kInternal for another kind.
std::type_index OperationResultType(const std::string& kind);

class Cell {
 public:
  struct Options {
    CellKind kind = CellKind::kMock;
    std::filesystem::path data_dir = "var";  ///< Backups go to data_dir/backups.
    int backup_pages_per_step = 256;         ///< Progress granularity of backups.
    LeaseSettings lease;
    /// Whether a long operation may be started detached from the lease (metadata
    /// "cell-lease-detach"), so that it keeps running when the lease ends (an MES that starts a
    /// run and polls).
    bool allow_detached_operations = false;
    PairedScansSettings scans;
    /// The calibration artefacts and drawings (configuration [calibration]).
    CalibrationSetup calibration;
  };

  /// Starts the hardware (drivers ACTIVE, clock running) and the paired scans. Throws
  /// DriverError if a device cannot start.
  Cell(const Options& options, std::unique_ptr<storage::Database> database,
       std::unique_ptr<CellHardware> hardware);
  ~Cell();
  Cell(const Cell&) = delete;
  Cell& operator=(const Cell&) = delete;

  /// Every operation kind the Cell starts, with its result type.
  static const std::vector<OperationKind>& OperationKinds();

  CellKind kind() const { return options_.kind; }
  SystemTime start_time() const { return start_time_; }
  /// The server's version (CMake project version).
  static const char* version();

  OperationManager& operations() { return operations_; }
  const OperationManager& operations() const { return operations_; }
  ControlLease& lease() { return lease_; }

  /// Runs `fn` with exclusive use of the database connection.
  template <typename F>
  auto WithDatabase(F&& fn) {
    std::lock_guard lock(database_mutex_);
    return fn(*database_);
  }
  std::string database_path() const { return database_path_; }
  int database_schema_version();

  CellStatus Status() const;
  std::vector<DriverStatus> Drivers() const;
  CellTime now() const { return hardware_->clock().now(); }

  // --- Reads: no lease needed, never refused by arbitration. ---

  RobotState robot_state() const { return hardware_->robot().ReadState(); }
  /// See Robot::ReadStatesSince.
  std::vector<RobotState> RobotStatesSince(std::uint64_t after_sequence) const {
    return hardware_->robot().ReadStatesSince(after_sequence);
  }
  /// How long after a motion completed the arm's structure needs to come to rest (Robot).
  CellDuration robot_settle_time() const;
  ScannerInfo scanner_info() const { return hardware_->scanner().info(); }
  ScannerMode scanner_mode() const { return hardware_->scanner().mode(); }
  /// The scanner's most recent profile (sequence 0 before the first).
  Profile LatestProfile() const { return hardware_->scanner().LatestProfile(); }
  /// Every profile with its latched pose; the lossless data path.
  PairedScans& paired_scans() { return *paired_scans_; }
  /// Grabs a frame; ABORTED (CAMERA_BUSY) while an operation holds the camera, NOT_FOUND
  /// (CAMERA_NOT_FOUND) for an unknown id.
  CameraFrame GrabImage(const std::string& camera_id);

  // --- Commands: the devices' holders are checked first (ABORTED *_BUSY), then the lease
  // (FAILED_PRECONDITION LEASE_REQUIRED), then the request against the devices; nothing moves
  // or changes before all of it passed. ---

  /// Validates the target (reach, joint limits, singularities on linear paths, speeds) and
  /// starts the motion and its move_to operation (holds the robot). Throws before anything
  /// moves: Error kInvalidArgument naming the field for bad speeds or a linear move to joints,
  /// DriverError (kOutOfReach, kJointLimit, kSingular, kNotActive, ...) from the robot,
  /// Error kAborted (ROBOT_BUSY) while another operation holds the robot or a jog runs.
  /// Cancelling the operation stops the robot.
  OperationSnapshot StartMoveTo(const MoveRequest& request, const CommandContext& command);
  /// Hold-to-run jog; Error kAborted (ROBOT_BUSY) while an operation holds the robot.
  RobotState Jog(const JogCommand& jog, const CommandContext& command);
  /// Controlled stop; always allowed, with or without the lease. Cancels the operation that
  /// holds the robot, if any.
  StopResult Stop();
  RobotState ResetProtectiveStop(const CommandContext& command);
  /// Error kAborted (ROBOT_BUSY) while an operation holds the robot.
  RobotState SetTool(const Pose& T_wrist_tool, const CommandContext& command);

  /// Free-running at `rate_hz`; kInvalidArgument (field `rate_hz`) out of range,
  /// kFailedPrecondition (SCANNER_RUNNING) when running already, kAborted (SCANNER_BUSY).
  ScannerMode StartProfileScanner(double rate_hz, const CommandContext& command);
  ScannerMode StopProfileScanner(const CommandContext& command);
  /// Stop-and-look: one exposure now (kFailedPrecondition SCANNER_RUNNING while free-running).
  /// With `wait_for_pose`, also waits for its latched pose (kDeadlineExceeded POSE_TIMEOUT when
  /// it does not come within the pose timeout).
  ScanSample TriggerProfile(bool wait_for_pose, const CommandContext& command);
  /// Validates and starts a scan operation (holds the robot and the scanner).
  OperationSnapshot StartScan(const ScanRequest& request, const CommandContext& command);

  // --- Calibration (server/cell/src/calibration*.cpp, docs/calibration.md). Each Start*
  // validates the request (kInvalidArgument naming the field) and the devices (holders, the
  // lease) before anything moves, and the calibration id (kAlreadyExists when taken). The
  // operation ends FAILED_PRECONDITION with the figure and its limit when a quality gate fails,
  // and stores nothing then or when cancelled. ---

  /// Ball matching (holds the robot and the scanner); result LaserCalibrationResult.
  OperationSnapshot StartCalibrateLaser(const LaserCalibrationRequest& request,
                                        const CommandContext& command);
  /// Visual servoing with the two tool cameras (holds the robot and both cameras); result
  /// ToolCalibrationResult. When the new calibration is made active the controller's tool is set
  /// to it.
  OperationSnapshot StartCalibrateTool(const ToolCalibrationRequest& request,
                                       const CommandContext& command);
  /// The overhead camera's model of the table plane: the tool tip (of the active tool
  /// calibration) presented at a grid of points (holds the robot and the overhead camera);
  /// result OverheadCalibrationResult.
  OperationSnapshot StartCalibrateOverheadCamera(const OverheadCalibrationRequest& request,
                                                 const CommandContext& command);
  /// The re-check of a laser or tool calibration; result VerifyCalibrationResult. Stores
  /// nothing.
  OperationSnapshot StartVerifyCalibration(const VerifyCalibrationRequest& request,
                                           const CommandContext& command);
  /// Makes `id` the active calibration of its kind. A tool calibration also becomes the
  /// controller's tool, so it needs the lease and a robot no operation holds.
  storage::Calibration ActivateCalibration(const std::string& id, const CommandContext& command);
  const CalibrationSetup& calibration_setup() const { return options_.calibration; }

  // --- Teaching (server/cell/src/teaching.cpp, docs/teaching.md). ---

  /// Learns an edge model from the request's profile (or the scanner's latest) and stores it.
  /// kInvalidArgument for a bad region, id or profile; kNotFound NO_PROFILE before the first
  /// profile; kFailedPrecondition FEATURE_NOT_LEARNED when the region does not show the type;
  /// kAlreadyExists for a taken id. Needs no lease: it moves nothing.
  EdgeModelRecord CreateEdgeModel(const CreateEdgeModelRequest& request);
  /// A stored edge model, parsed (kNotFound; kInternal EDGE_MODEL_CORRUPT if unreadable).
  EdgeModelRecord GetEdgeModel(const std::string& id);
  /// Locates a stored edge model in the request's profile (or the scanner's latest). Not found,
  /// ambiguous and out of range are results; a bad profile or window is kInvalidArgument.
  LocateEdgeResult LocateEdge(const LocateEdgeRequest& request);
  /// Validates and starts automatic coarse teaching (holds the robot and the scanner; needs an
  /// active laser calibration); result CoarseTeachResult, a coarse path stored.
  OperationSnapshot StartTeachCoarsePath(const CoarseTeachRequest& request,
                                         const CommandContext& command);
  /// Manual teaching sessions (server/cell/src/teaching_manual.cpp). Create needs an active
  /// laser calibration and the edge model (kNotFound); at most kMaxTeachingSessions at once
  /// (kResourceExhausted TOO_MANY_SESSIONS). Get, Delete and the others: kNotFound
  /// SESSION_NOT_FOUND for an unknown id.
  static constexpr std::size_t kMaxTeachingSessions = 16;
  TeachingSession CreateTeachingSession(const std::string& session_id,
                                        const std::string& edge_model_id);
  TeachingSession GetTeachingSession(const std::string& session_id);
  void DeleteTeachingSession(const std::string& session_id);
  /// A snapshot now with its latched pose, located: the session's last look. Needs the lease
  /// and a free scanner (TriggerProfile's checks).
  SessionLook LocateInSession(const std::string& session_id, const CommandContext& command);
  /// Chooses a candidate of the last look (kInvalidArgument for an index out of range,
  /// kFailedPrecondition NO_LOOK without a look).
  SessionLook ChooseCandidate(const std::string& session_id, int candidate_index);
  /// Starts the sensor's alignment (holds the robot and the scanner); result AlignSensorResult.
  OperationSnapshot StartAlignSensor(const AlignSensorRequest& request,
                                     const CommandContext& command);
  /// Records the last look's chosen candidate (kFailedPrecondition NO_LOOK, FEATURE_NOT_FOUND,
  /// CANDIDATE_NOT_CHOSEN, ALREADY_RECORDED); returns it and the count.
  std::pair<RecordedPoint, int> RecordPoint(const RecordPointRequest& request);
  /// Stores the points as a coarse path and ends the session (kFailedPrecondition
  /// TOO_FEW_POINTS under two; a failed store keeps the session).
  FinishedSession FinishTeachingSession(const std::string& session_id, const std::string& path_id,
                                        const std::string& display_name);

  /// Validates and starts fine teaching along a stored coarse path (holds the robot and the
  /// scanner; needs an active laser calibration); result FineTeachResult, a fine path stored. A
  /// scanner that fails on the way ends it kUnavailable SCANNER_FAULT; nothing is stored then.
  OperationSnapshot StartTeachFinePath(const FineTeachRequest& request,
                                       const CommandContext& command);

  // --- Localisation (server/cell/src/localisation.cpp, docs/localisation.md). ---

  /// Validates and starts teaching a reference part on the sample part in place (holds the
  /// robot and the scanner; needs an active laser calibration): the key areas are swept and
  /// stored as the reference scans in the part frame, and the paths are linked to it; result
  /// ReferencePartResult. kFailedPrecondition KEY_AREA_UNREACHABLE before any motion,
  /// KEY_AREA_NOT_SEEN or KEY_AREAS_DEGENERATE at the end; nothing is stored then.
  OperationSnapshot StartCreateReferencePart(const ReferencePartRequest& request,
                                             const CommandContext& command);
  /// A stored reference part with its key areas (kNotFound; kInternal REFERENCE_PART_CORRUPT).
  ReferencePartRecord GetReferencePart(const std::string& id);
  /// A stored reference part's key areas and silhouette parsed (kInternal
  /// REFERENCE_PART_CORRUPT).
  static ReferencePartRecord ParseReferencePart(storage::ReferencePart stored);
  /// Deletes it (kNotFound; kFailedPrecondition while paths or localisations refer to it).
  void DeleteReferencePart(const std::string& id);
  /// Validates and starts the localisation of a new part against a reference part (holds the
  /// robot and the scanner; needs an active laser calibration): the key areas' sweeps moved by
  /// the coarse pose, registered, rescanned from the found pose when it moved them by more than
  /// the threshold; the quality gate; the record stored. Result LocaliseResult.
  /// kFailedPrecondition LOCALISATION_POOR_MATCH with the figures when the gate fails, and
  /// LOCALISATION_FAILED when the registration does not converge; nothing is stored then.
  OperationSnapshot StartLocalisePart(const LocaliseRequest& request,
                                      const CommandContext& command);
  /// Takes the overhead camera's image of the empty table with the tool parked out of view
  /// (holds the robot and the overhead camera; needs an active overhead calibration, else
  /// kFailedPrecondition NO_OVERHEAD_CALIBRATION) and stores it; the newest background taken
  /// with the active overhead calibration is the one the 2D coarse pose uses. Result
  /// TableBackgroundResult.
  OperationSnapshot StartCaptureTableBackground(const std::string& background_id,
                                                const CommandContext& command);
  /// A path taught on a reference part moved onto a part localised against it
  /// (localisation::TransferPath): its poses in base, unit quaternions. kNotFound for either;
  /// kFailedPrecondition PATH_NOT_ON_REFERENCE_PART when the path was not taught on the
  /// localisation's reference part.
  std::vector<Pose> TransferPath(const std::string& path_id, const std::string& localisation_id);

  // --- Execution (server/cell/src/execution.cpp, docs/execution.md). ---

  /// Validates and starts a path execution (holds the robot, and the scanner when the run
  /// measures: an edge model and an active laser calibration): the request (kInvalidArgument
  /// naming the field), the path and localisation (kNotFound, kFailedPrecondition
  /// PATH_NOT_ON_REFERENCE_PART), the tool calibration (kFailedPrecondition NO_TOOL_CALIBRATION),
  /// and every motion from the approach to the retract with the run's tool (kFailedPrecondition
  /// PATH_UNREACHABLE naming the first pose out of reach), all before anything moves. Result
  /// ExecuteResult. A run that started moving is stored however it ends.
  OperationSnapshot StartExecutePath(const ExecuteRequest& request, const CommandContext& command);
  /// The live tracking error of the execution `operation_id` (empty: the one running);
  /// kNotFound NO_EXECUTION_RUNNING.
  std::shared_ptr<const TrackingFeed> TrackingFeedOf(const std::string& operation_id);

  /// Starts an online copy of the database into data_dir/backups/<backup_id>.sqlite3. An empty
  /// id becomes "cell-YYYYMMDD-HHMMSS". Throws kInvalidArgument (field `backup_id`) for a bad id
  /// and kAlreadyExists when that file exists.
  OperationSnapshot StartBackup(const std::string& backup_id);

  /// Ends the lease, stops accepting work, cancels running operations and waits for them, and
  /// stops the hardware. Bounded whatever the cell clock does (a paused simulated clock).
  void Shutdown();

 private:
  // What the deadman does when a lease ends.
  void OnLeaseEnd(const std::string& lease_id, LeaseEnd& end);
  // Checks that no operation holds `device`, then the lease; requires devices_mutex_.
  void CheckCommand(const CommandContext& command, const std::string& what,
                    const std::string& device) const;
  // The detach flag, if the configuration allows it (kFailedPrecondition otherwise).
  bool Detach(const CommandContext& command) const;
  // --- Helpers of the procedures' bodies (they hold the devices they use). ---
  // Moves the flange to `T_base_wrist` (with the controller's current tool), waits for the end.
  void MoveWristTo(OperationContext& context, const Eigen::Isometry3d& T_base_wrist, bool linear,
                   double speed, const std::string& what);
  // Lifts the flange by `clearance_mm` along +Z of the base, moves over the target and descends
  // onto it (so that the tool never sweeps through what it works on).
  void ApproachWrist(OperationContext& context, const Eigen::Isometry3d& T_base_wrist,
                     double clearance_mm);
  // Waits `duration` of cell time, polled in wall time; throws when cancelled.
  void WaitCellTime(OperationContext& context, CellDuration duration, const std::string& what);
  // One laser sweep: approach `start`, settle, then a linear move to `end` with the scanner
  // free-running at `rate_hz`; every paired profile with its latched flange pose.
  LaserSweepRecord SweepLaser(OperationContext& context, const Eigen::Isometry3d& start,
                              const Eigen::Isometry3d& end, double speed_mm_per_s, double rate_hz,
                              const std::string& stage);
  // The same sweep, each paired profile (with its latched pose) handed to `paired` as it comes.
  struct SweepSequences {
    std::uint64_t first = 0;  // Of the sweep's profiles.
    std::uint64_t last = 0;
    std::int64_t unpaired = 0;  // Left out: their latched pose never came.
  };
  SweepSequences SweepProfiles(OperationContext& context, const Eigen::Isometry3d& start,
                               const Eigen::Isometry3d& end, double speed_mm_per_s, double rate_hz,
                               const std::string& stage,
                               const std::function<void(const ScanSample&)>& paired);
  // The calibration id a procedure will store: `requested` checked (kInvalidArgument naming
  // `calibration_id`, kAlreadyExists), or a new "{prefix}-YYYYMMDD-HHMMSS[-N]".
  std::string NewCalibrationId(const std::string& prefix, const std::string& requested);
  // Stores a procedure's calibration (active unless keep_current) and, for an active tool
  // calibration, sets the controller's tool.
  storage::Calibration StoreCalibration(const storage::Calibration& calibration, bool keep_current);
  // The path id a teach will store: `requested` checked (kInvalidArgument naming `path_id`,
  // kAlreadyExists PATH_EXISTS), or a new "{prefix}-YYYYMMDD-HHMMSS[-N]".
  std::string NewPathId(const std::string& prefix, const std::string& requested);
  // The run id an execution will store: `requested` checked (kInvalidArgument naming `run_id`,
  // kAlreadyExists RUN_EXISTS), or a new "run-YYYYMMDD-HHMMSS[-N]".
  std::string NewRunId(const std::string& requested);
  // The active laser calibration (kFailedPrecondition NO_LASER_CALIBRATION without one).
  storage::Calibration ActiveLaserCalibration();
  // A sample located with `model`, its candidates taken into the base frame through its latched
  // pose and `T_wrist_laser`; the best is chosen when the model found the feature outright.
  static SessionLook MakeLook(const ScanSample& sample, const teaching::EdgeModel& model,
                              const Eigen::Isometry3d& T_wrist_laser);
  // An ambiguous look of an automatic coarse teach put to the operator: the look goes into the
  // session named after the operation, and the teach waits (cancellable) for ChooseCandidate.
  const teaching::EdgeCandidate* AskOperator(OperationContext& context, const ScanSample& sample,
                                             const EdgeModelRecord& model,
                                             const Eigen::Isometry3d& T_wrist_laser,
                                             const teaching::EdgeLocateResult& located);
  // The session (kNotFound SESSION_NOT_FOUND); requires sessions_mutex_.
  TeachingSession& SessionLocked(const std::string& session_id);
  // One profile snapshot with its latched pose, inside an operation holding the scanner
  // (kDeadlineExceeded POSE_TIMEOUT when the pose does not come).
  ScanSample SnapshotWithPose(OperationContext& context);
  // The tool calibration's camera servo on the held robot and tool cameras.
  ToolServo MakeToolServo(OperationContext& context);
  VerifyCalibrationResult VerifyLaser(OperationContext& context,
                                      const storage::Calibration& calibration, double tolerance_mm);
  VerifyCalibrationResult VerifyTool(OperationContext& context,
                                     const storage::Calibration& calibration, double tolerance_mm);

  // A reference part with its search structures, built once (docs/localisation.md).
  struct IndexedPart {
    storage::ReferencePart stored;
    std::vector<localisation::KeyArea> key_areas;
    std::optional<vision::PartSilhouette> silhouette;
    std::unique_ptr<localisation::IndexedReference> indexed;
  };
  // What the 2D coarse pose needs: the active overhead calibration's model and the newest table
  // background taken with it.
  struct OverheadView {
    storage::Calibration calibration;
    vision::OverheadCameraModel model;
    std::string background_id;
    cv::Mat background;
  };
  // The overhead view, or nullopt with `why` saying what is missing.
  std::optional<OverheadView> LoadOverheadView(std::string* why);
  // Parks the tool out of the overhead camera's view (setup.overhead_park_mm) and takes an image.
  cv::Mat OverheadImage(OperationContext& context, const std::string& what, double percent);
  // The overhead camera's coarse pose of the part against `reference`'s silhouette; throws
  // kFailedPrecondition (NO_PART_IN_VIEW, SEVERAL_PARTS_IN_VIEW, PART_OUT_OF_VIEW,
  // SILHOUETTE_POOR_MATCH) with the reason.
  CoarseLocation LocateWithOverhead(OperationContext& context, const OverheadView& view,
                                    const IndexedPart& reference);
  // One fine localisation from `start`: rounds of sweeps and registration, then the quality
  // gate (kFailedPrecondition LOCALISATION_FAILED or LOCALISATION_POOR_MATCH with the figures).
  struct Attempt {
    Eigen::Isometry3d start = Eigen::Isometry3d::Identity();
    Eigen::Isometry3d T_base_part = Eigen::Isometry3d::Identity();
    std::vector<LocalisationRound> rounds;
    std::vector<localisation::AreaFit> area_fits;
  };
  Attempt LocaliseFrom(OperationContext& context, const LocaliseRequest& request,
                       const std::string& id, const IndexedPart& reference,
                       const Eigen::Isometry3d& start, const Eigen::Isometry3d& T_wrist_laser,
                       double first_percent, double last_percent);
  // The reference part's id checked (kAlreadyExists REFERENCE_PART_EXISTS) or generated.
  std::string NewReferencePartId(const std::string& requested);
  // The reference part indexed, from the cache or loaded and built.
  std::shared_ptr<const IndexedPart> IndexedReferencePart(const std::string& id);
  // The first unreachable end of a key area's sweep (laser poses), or "" when both are.
  std::string UnreachableEnd(const localisation::SweepEnds& ends,
                             const Eigen::Isometry3d& T_wrist_laser);
  // kFailedPrecondition KEY_AREA_UNREACHABLE naming the first key area whose sweep for a part at
  // `T_base_part` is out of reach, as planned and with the laser turned half a turn.
  void CheckSweepsReachable(const std::vector<localisation::KeyArea>& areas,
                            const Eigen::Isometry3d& T_base_part,
                            const Eigen::Isometry3d& T_wrist_laser, const char* field);
  // The key areas' sweeps for a part at `T_base_part`, each a scan in base (the latched poses
  // and the laser calibration), progress from first_percent to last_percent; with
  // `require_points`, kFailedPrecondition KEY_AREA_NOT_SEEN for a sweep that saw too little.
  std::vector<localisation::ScanCloud> ScanKeyAreas(OperationContext& context,
                                                    const std::vector<localisation::KeyArea>& areas,
                                                    const Eigen::Isometry3d& T_base_part,
                                                    const Eigen::Isometry3d& T_wrist_laser,
                                                    double speed_mm_per_s, double first_percent,
                                                    double last_percent, bool require_points,
                                                    std::vector<KeyAreaScan>* figures);

  // After a procedure that moved with its own tool and the scanner free-running failed: nothing
  // is left moving or running, and the controller gets `tool` back (a failure to set it is
  // logged, naming `what`).
  void StopAndRestoreTool(const Pose& tool, const char* what);
  // Waits until the robot ends motion `motion_id`; stops it when the operation is cancelled.
  // Reports `progress` as the stage "moving" (or "stopping"); a procedure that keeps its own
  // stage returns nullopt.
  RobotState WaitForMotion(OperationContext& context, std::uint64_t motion_id,
                           const std::function<std::optional<double>(const RobotState&)>& progress,
                           const std::string& what);

  Options options_;
  SystemTime start_time_;
  std::mutex database_mutex_;
  std::unique_ptr<storage::Database> database_;
  std::string database_path_;
  std::unique_ptr<CellHardware> hardware_;
  // Serialises the commands and operation starts that use a device, so that a check of the
  // holders and the use of the device are one step.
  mutable std::mutex devices_mutex_;
  OperationManager operations_;
  ControlLease lease_;
  std::unique_ptr<PairedScans> paired_scans_;
  std::mutex sessions_mutex_;  // guards sessions_
  std::map<std::string, TeachingSession> sessions_;
  std::mutex references_mutex_;  // guards references_
  std::map<std::string, std::shared_ptr<const IndexedPart>> references_;
  std::mutex feeds_mutex_;  // guards feeds_
  // The executions' live tracking error by operation id; a finished one's is dropped when the
  // next starts.
  std::map<std::string, std::shared_ptr<TrackingFeed>> feeds_;
};

}  // namespace cellsrv
