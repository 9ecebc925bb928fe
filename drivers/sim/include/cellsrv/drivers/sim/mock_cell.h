#pragma once

// The mock cell: its configuration (deploy/mock-cell.toml) and the object that owns the
// simulated clock, the scene and the simulated devices (the arm, the laser profile scanner, the
// two tool-tip cameras and the overhead camera). The server creates one MockCell, hands
// `robot()`, `scanner()` and `cameras()` to its Cell through the driver interfaces, uses
// `clock()` as the cell clock (StartRealTime(config.real_time_factor) to run it) and exposes
// the simulation-only parts (ground truth, part placement, fault injection, clock control)
// through its SimService only.
//
// Frames (the cell's, docs/architecture.md): `world` (mock cell only; the table, the ball, the
// parts and the cameras live in it), `base` (the robot base; T_world_base from the config,
// identity by default so that base == world unless configured), `wrist` (the flange), `laser`,
// `tool`, `part`, one per camera. Millimetres and radians inside; `T_a_b` is the pose of b in a.
//
// Signals and truth:
// - The scanner measures the scene from the TRUE laser pose at each exposure's mid-instant:
//   T_world_laser(t) = T_world_base * T_base_wrist_true(t) * T_wrist_laser_true, where
//   T_base_wrist_true(t) is the arm's physical flange (SimRobot::Truth()) interpolated between
//   the two controller cycles around t (position linearly, orientation by slerp, as the arm's
//   latch interpolates its encoders), and T_wrist_laser_true is the nominal mounting with a
//   seeded misalignment (TrueMounting).
// - Every scanner trigger pulse (free-running or snapshot) goes to SimRobot::LatchAt(sequence,
//   t), so each profile has exactly one latched (nominal) pose with the same sequence number.
// - The tool cameras and the overhead camera render the physical tool at its true pose
//   T_world_base * SimRobot::Truth().T_base_tool() at mid-exposure; the arm's physical tool is
//   the nominal tool mounting bent at its root and offset by a seeded error (TrueToolMounting,
//   config [robot.physical_tool.mounting]).
// - Ground truth is available through `Truth()` only; the server's algorithms must never use it.
//
// Configuration file: TOML; see deploy/mock-cell.toml for every key, its unit and default.
// Keys carry their unit in the name (`_mm`, `_deg`, `_s`); angles are degrees in the file and
// radians in the settings structs. Missing keys take the defaults of the structs below (which
// are the values the deployed file shows); unknown keys and unknown tables anywhere are errors,
// so a typo cannot silently fall back to a default.
//
// Seeds: every stochastic process has an explicit seed. Unless the file gives one, each is
// derived from [cell].seed with Rng::DeriveSeed(seed, "<stream>") where <stream> is "scanner",
// "scanner.mounting", "robot.tool.mounting", "scene.part.placement" or "cameras.<id>".

#include <cstdint>
#include <filesystem>
#include <memory>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Geometry>

#include "cellsrv/drivers/sim/scene/camera_model.h"
#include "cellsrv/drivers/sim/scene/placement.h"
#include "cellsrv/drivers/sim/scene/procedural_part.h"
#include "cellsrv/drivers/sim/scene/scene.h"
#include "cellsrv/drivers/sim/scene/sim_camera.h"
#include "cellsrv/drivers/sim/scene/sim_profile_scanner.h"
#include "cellsrv/drivers/sim/sim_clock.h"
#include "cellsrv/drivers/sim/sim_robot.h"
#include "cellsrv/drivers/units.h"

namespace cellsrv::sim {

/// Largest distance between neighbouring points of the feature truth polylines
/// (MockCell::GroundTruth::feature_curves_part) [mm].
inline constexpr double kFeatureCurveSpacingMm = 0.1;

/// Where the conveyor puts the part at start-up.
struct PartPlacementConfig {
  /// false: `T_world_part`; true: RandomPartPose(`random`, `seed`).
  bool random = false;
  Eigen::Isometry3d T_world_part = Eigen::Isometry3d(Eigen::Translation3d(450.0, 0.0, 0.0));
  /// Its table_height_mm is overwritten with the table's height.
  RandomPlacementSettings random_settings;
  /// nullopt: derived from the cell seed ("scene.part.placement").
  std::optional<std::uint64_t> seed;
};

/// The world: table, tooling ball, one part.
struct MockSceneConfig {
  TableSettings table;
  Eigen::Vector3d ball_center_mm = Eigen::Vector3d(350.0, -250.0, 60.0);
  double ball_diameter_mm = 25.4;
  double ball_reflectance = 0.8;
  /// Empty: the procedural Fig. 1 part (`procedural`). Otherwise an STL, PLY or OBJ file in mm
  /// whose sharp edges (dihedral angle above `sharp_edge_threshold_rad`) are the feature truth.
  std::filesystem::path part_mesh;
  double sharp_edge_threshold_rad = DegToRad(30.0);
  double part_reflectance = 0.6;
  FilletedBlockSettings procedural;
  PartPlacementConfig placement;
};

/// The laser profile scanner on the flange.
struct MockScannerConfig {
  std::string id = "scanner";
  /// Model settings; `settings.model.seed` is overwritten by `seed` (or the derived seed).
  SimProfileScannerSettings settings;
  std::optional<std::uint64_t> seed;
  /// The mounting drawing: where the laser frame nominally is on the flange. The default mounts
  /// the sensor as seam-tracking sensors are, for the default tool (a 150 mm needle along the
  /// flange z): laser z parallel to the tool axis, laser x (the sweep direction) along the
  /// flange x, the direction of travel, and the laser plane 20 mm ahead of the tool axis (the
  /// look-ahead), its origin 45 mm out from the flange. The tool tip is then at laser
  /// (-20, 0, 105) mm, mid-way through the 80 to 130 mm measuring range: while the tool follows
  /// a feature with its x along the direction of travel, the laser line crosses the feature
  /// 20 mm ahead of the tip, and the tracking error can be measured during execution. The
  /// sensor's triangulation camera (camera_position_mm, 40 mm along laser x) sits ahead of the
  /// laser plane, away from the tool, so the tool never hides the line from it.
  Pose nominal_T_wrist_laser{Eigen::Vector3d(20.0, 0.0, 45.0), Eigen::Quaterniond::Identity()};
  /// Size of the seeded misalignment of the true mounting (the server must calibrate it).
  MountingError mounting_error;
  /// nullopt: derived from the cell seed ("scanner.mounting").
  std::optional<std::uint64_t> mounting_seed;
};

/// One camera. The head frame (the camera frame at pan = tilt = 0) is
/// LookAt(eye_mm, look_at_mm, up) in the world.
struct MockCameraConfig {
  std::string id;
  Eigen::Vector3d eye_mm = Eigen::Vector3d::Zero();
  Eigen::Vector3d look_at_mm = Eigen::Vector3d::UnitX();
  Eigen::Vector3d up = Eigen::Vector3d::UnitZ();
  /// `settings.T_world_head`, `.tool` and `.seed` are filled in by MockCell (head from the
  /// three vectors above, the tool from MockCellConfig::tool, the seed below).
  SimCameraSettings settings;
  /// nullopt: derived from the cell seed ("cameras.<id>").
  std::optional<std::uint64_t> seed;
};

/// The three cameras of the default cell, with their documented defaults: "tool_a" and
/// "tool_b" (tool silhouette, 90 degrees apart round the tool-tip calibration area) and
/// "overhead" (scene view, looking down at the table).
std::vector<MockCameraConfig> DefaultMockCameras();

struct MockCellConfig {
  /// Seed of the whole cell; each device derives its own streams from it (Rng::DeriveSeed).
  /// 28: the cell the deployed configuration and the project's figures describe.
  std::uint64_t seed = 28;
  /// Rate at which the server runs simulated time: 1 real time, > 1 faster, infinity as fast as
  /// possible (see SimClock::StartRealTime).
  double real_time_factor = 1.0;
  /// The robot base in the world. Identity: the base frame is the world frame.
  Eigen::Isometry3d T_world_base = Eigen::Isometry3d::Identity();
  /// The arm. The reader sets `robot.seed` to `seed`; a config built in code sets both.
  /// MockCell overwrites `robot.physical_T_wrist_tool` with the true tool mounting below.
  SimRobotSettings robot;
  /// Shape of the tool physically mounted on the flange: a cylinder ending in a cone whose apex
  /// is the TCP.
  ToolGeometry tool;
  /// The tool's mounting drawing, the nominal T_wrist_tool: a straight 150 mm needle along the
  /// flange's z axis. The true T_wrist_tool (the arm's `physical_T_wrist_tool`, what the cameras
  /// render and the server must calibrate) is TrueToolMounting(nominal_T_wrist_tool,
  /// tool_mounting_error, seed): the needle bent at its root (the flange) by exactly 0.5 deg
  /// about a seeded axis across it, which alone moves its tip by 1.309 mm, and offset by
  /// exactly 1.5 mm in a seeded direction; the tip is off the drawing by the sum of the two.
  Pose nominal_T_wrist_tool{Eigen::Vector3d(0.0, 0.0, 150.0), Eigen::Quaterniond::Identity()};
  MountingError tool_mounting_error{DegToRad(0.5), 1.5};
  /// nullopt: derived from the cell seed ("robot.tool.mounting").
  std::optional<std::uint64_t> tool_mounting_seed;
  MockSceneConfig scene;
  MockScannerConfig scanner;
  /// Ids must be unique; exactly the three of DefaultMockCameras() when read from a file.
  std::vector<MockCameraConfig> cameras = DefaultMockCameras();
};

/// Parses the TOML text (`source` names it in error messages). Throws DriverError
/// (kConfiguration) with the key path and the problem for syntax errors, wrong types, unknown
/// keys or tables and invalid values.
MockCellConfig ParseMockCellConfig(std::string_view toml_text,
                                   std::string_view source = "<string>");
/// Reads and parses a file; kConfiguration also when it cannot be read. A relative
/// scene.part.mesh path is resolved against the file's directory.
MockCellConfig LoadMockCellConfig(const std::filesystem::path& path);

/// Owns the simulated clock (stepped mode until StartRealTime), the scene and the devices.
///
/// Clock order per cycle: the arm, then the scanner (so the arm has moved before the scanner
/// looks and LatchAt finds the cycle it latches in).
///
/// Threading: as SimClock, SimRobot, SimProfileScanner and SimCamera for the devices. The
/// MockCell methods are safe from any thread; PlacePart waits until no scanner step and no
/// camera render is using the scene. Destroy the cell only after the server stopped using it.
class MockCell {
 public:
  /// Builds everything from `config`. Throws DriverError(kConfiguration) for invalid settings
  /// and for a part mesh that cannot be loaded (naming the file and the problem).
  explicit MockCell(const MockCellConfig& config);
  /// Stops the clock's real-time thread before the devices go away.
  ~MockCell();
  MockCell(const MockCell&) = delete;
  MockCell& operator=(const MockCell&) = delete;

  const MockCellConfig& config() const { return config_; }
  SimClock& clock() { return *clock_; }
  SimRobot& robot() { return *robot_; }
  SimProfileScanner& scanner() { return *scanner_; }
  /// Throws DriverError(kInvalidArgument) naming `id` when there is no such camera.
  SimCamera& camera(std::string_view id);
  /// In configuration order.
  std::vector<SimCamera*> cameras();
  /// Read-only: change the part's pose with PlacePart (which keeps devices off the scene).
  const Scene& scene() const { return *scene_; }

  // --- Simulation API: the conveyor and fault injection. ---

  /// Puts the part at `T_world_part` (world, mm). Rebuilds the ray-casting structure.
  void PlacePart(const Eigen::Isometry3d& T_world_part);
  /// Puts the part at RandomPartPose(config.scene.placement.random_settings, seed): any
  /// rotation about Z, tilts below 5 degrees about X and Y. Returns the pose.
  Eigen::Isometry3d PlacePartRandomly(std::uint64_t seed);
  /// Cable pulled (true) or plugged back (false): FAULT until plugged and Reset().
  void SetScannerDisconnected(bool disconnected);
  /// Every profile whose exposure starts within the next `duration` has no valid point.
  void InjectScannerDropoutBurst(CellDuration duration);
  /// Replaces the scanner's range noise (1 sigma, mm, >= 0); a negative value restores the
  /// configured noise.
  void SetScannerNoiseSigma(double sigma_mm);

  /// Ground truth. For tests, evaluation and the SimService; never for the server's algorithms.
  class GroundTruth {
   public:
    const Eigen::Isometry3d& T_world_base() const { return cell_.config_.T_world_base; }
    /// The true laser mounting (nominal with the seeded misalignment).
    const Eigen::Isometry3d& T_wrist_laser() const { return cell_.T_wrist_laser_true_; }
    /// The physically mounted tool: the drawing bent at its root and offset by the seeded
    /// error (TrueToolMounting; the cone's apex is its origin).
    Eigen::Isometry3d T_wrist_tool() const;
    /// The arm's physical flange at the instant the scanner's trigger `sequence` latched the
    /// encoders (what the latched pose of that profile would be with the true kinematics and no
    /// servo lag or vibration left out); nullopt once more than the scanner's buffer capacity of
    /// triggers came after it, or for a sequence not fired yet.
    std::optional<Eigen::Isometry3d> T_base_wrist_at_trigger(std::uint64_t sequence) const;
    /// The true laser pose now (the arm's physical flange now, no interpolation).
    Eigen::Isometry3d T_world_laser_now() const;
    /// The true tool pose now.
    Eigen::Isometry3d T_world_tool_now() const;
    /// Current pose and intrinsics (at the current zoom) of a camera; throws like camera().
    Eigen::Isometry3d T_world_camera(std::string_view camera_id) const;
    PinholeCamera camera_intrinsics(std::string_view camera_id) const;
    Eigen::Isometry3d T_world_part() const;
    /// The feature truth in the part frame: the procedural part's fillet mid-arc curve (one
    /// polyline), or a loaded mesh's sharp-edge polylines. Dense: no two neighbouring points
    /// are more than kFeatureCurveSpacingMm (0.1 mm) apart. The procedural curve is sampled on
    /// the exact curve (every FilletedBlockSettings::feature_spacing_mm, 0.1 mm by default; a
    /// coarser setting is filled in along straight chords); a mesh's polylines keep every mesh
    /// vertex of the edge and add points evenly along each edge (DensifyPolyline).
    const std::vector<std::vector<Eigen::Vector3d>>& feature_curves_part() const {
      return cell_.feature_curves_part_;
    }
    /// The same, in the world at the part's current pose.
    std::vector<std::vector<Eigen::Vector3d>> feature_curves_world() const;
    Eigen::Vector3d ball_center_world_mm() const;
    double ball_diameter_mm() const { return cell_.config_.scene.ball_diameter_mm; }
    int part_object_id() const { return cell_.part_id_; }
    int ball_object_id() const { return cell_.ball_id_; }

   private:
    friend class MockCell;
    explicit GroundTruth(const MockCell& cell) : cell_(cell) {}
    const MockCell& cell_;
  };
  GroundTruth Truth() const { return GroundTruth(*this); }

 private:
  class TruthSampler;
  class ScannerStepper;

  Eigen::Isometry3d TrueLaserPoseAt(CellTime t) const;
  std::optional<Eigen::Isometry3d> TrueToolPoseAt(CellTime t) const;
  const SimCamera& FindCamera(std::string_view id) const;

  MockCellConfig config_;
  Eigen::Isometry3d T_wrist_laser_true_ = Eigen::Isometry3d::Identity();
  std::vector<std::vector<Eigen::Vector3d>> feature_curves_part_;
  int part_id_ = -1;
  int ball_id_ = -1;

  // Declaration order is construction order; destruction runs backwards (devices first).
  std::unique_ptr<SimClock> clock_;
  std::unique_ptr<Scene> scene_;
  // Shared by every scene query (scanner steps, camera renders), exclusive for PlacePart.
  mutable std::shared_mutex scene_mutex_;
  std::unique_ptr<SimRobot> robot_;
  std::unique_ptr<TruthSampler> truth_sampler_;
  std::unique_ptr<SimProfileScanner> scanner_;
  std::unique_ptr<ScannerStepper> scanner_stepper_;
  std::vector<std::unique_ptr<SimCamera>> cameras_;
  // The physical flange at each recent trigger, by sequence modulo the size.
  struct TriggerTruth {
    std::uint64_t sequence = 0;
    Eigen::Isometry3d T_base_wrist = Eigen::Isometry3d::Identity();
  };
  mutable std::mutex trigger_truth_mutex_;
  std::vector<TriggerTruth> trigger_truth_;
};

}  // namespace cellsrv::sim
