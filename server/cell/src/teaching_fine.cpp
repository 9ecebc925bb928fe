// Fine teaching (docs/teaching.md "Fine paths"): the laser follows a stored coarse path with its
// plane perpendicular to it, in continuous blended motion with the scanner free-running (or in
// steps, looking at rest); every profile is paired with the pose latched at its own exposure
// (PairedScans), the edge model locates the feature in it, the latched pose and the active laser
// calibration take it into the base frame, and teaching::BuildFinePath turns the points into the
// fine path.

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/teaching/coarse_path.h"

namespace cellsrv {

namespace {

// A located point further than this from where the laser was put to see it (the sample's place
// in the laser plane) is not the feature followed [mm]: the coarse path is within a few tenths
// of a millimetre of the feature, and blending cuts its corners by less than that.
constexpr double kMaxOffsetFromExpectedMm = 3.0;
// Blending at the coarse points [mm]: at most half their spacing, which the controller applies.
constexpr double kBlendRadiusMm = 3.0;
// Speed of the steps between looks in stop-and-look [mm/s].
constexpr double kLookStepSpeedMmPerS = 20.0;

// The laser's pose at arc length `s` along the laser poses of the coarse points: positions
// interpolated linearly, orientations by slerp.
Eigen::Isometry3d LaserPoseAt(const std::vector<Eigen::Isometry3d>& poses,
                              const std::vector<double>& arc, double s) {
  std::size_t i = 0;
  while (i + 2 < poses.size() && arc[i + 1] < s) ++i;
  const double length = arc[i + 1] - arc[i];
  const double t = length > 0.0 ? std::clamp((s - arc[i]) / length, 0.0, 1.0) : 0.0;
  const Eigen::Quaterniond a(poses[i].linear());
  const Eigen::Quaterniond b(poses[i + 1].linear());
  Eigen::Isometry3d out = Eigen::Isometry3d::Identity();
  out.linear() = a.slerp(t, b).toRotationMatrix();
  out.translation() = (1.0 - t) * poses[i].translation() + t * poses[i + 1].translation();
  return out;
}

}  // namespace

OperationSnapshot Cell::StartTeachFinePath(const FineTeachRequest& request,
                                           const CommandContext& command) {
  internal::CheckRange(
      request.direction == 1 || request.direction == -1, "direction",
      fmt::format("direction must be +1 or -1 (the laser's x along or against the path), got {}",
                  request.direction));
  const double max_rate = hardware_->scanner().info().max_rate_hz;
  if (!request.stop_and_look) {
    internal::CheckRange(
        std::isfinite(request.speed_mm_per_s) && request.speed_mm_per_s > 0.0 &&
            request.speed_mm_per_s <= 100.0,
        "speed_mm_per_s",
        fmt::format("speed_mm_per_s must be in (0, 100], got {}", request.speed_mm_per_s));
    internal::CheckRange(
        std::isfinite(request.rate_hz) && request.rate_hz > 0.0 && request.rate_hz <= max_rate,
        "rate_hz", fmt::format("rate_hz must be in (0, {}], got {}", max_rate, request.rate_hz));
  } else {
    internal::CheckRange(
        std::isfinite(request.look_spacing_mm) && request.look_spacing_mm >= 0.1 &&
            request.look_spacing_mm <= 10.0,
        "look_spacing_mm",
        fmt::format("look_spacing_mm must be in [0.1, 10], got {}", request.look_spacing_mm));
  }
  teaching::FinePathSettings settings = request.path;
  internal::CheckRange(
      std::isfinite(settings.spacing_mm) && settings.spacing_mm > 0.01 &&
          settings.spacing_mm <= 50.0,
      "spacing_mm", fmt::format("spacing_mm must be in (0.01, 50], got {}", settings.spacing_mm));
  if (settings.smoothing_mm == 0.0) {
    settings.smoothing_mm = request.stop_and_look ? 8.0 * request.look_spacing_mm : 2.0;
    settings.smoothing_mm = std::max(settings.smoothing_mm, 2.0 * settings.spacing_mm);
  }
  internal::CheckRange(std::isfinite(settings.smoothing_mm) &&
                           settings.smoothing_mm > settings.spacing_mm &&
                           settings.smoothing_mm <= 50.0,
                       "smoothing_mm",
                       fmt::format("smoothing_mm must be in (spacing_mm = {}, 50], got {}",
                                   settings.spacing_mm, settings.smoothing_mm));
  settings.orientation_smoothing_mm =
      std::max(settings.orientation_smoothing_mm, settings.smoothing_mm);
  if (request.stop_and_look) {
    // A stretch without a look is a gap of one spacing; a few missed looks in a row are not.
    settings.max_gap_mm = std::max(settings.max_gap_mm, 4.0 * request.look_spacing_mm);
    settings.min_samples = 6;
  }
  if (request.coarse_path_id.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                "coarse_path is required: the coarse path to follow", "coarse_path");
  }
  const std::string path_id = NewPathId("fine", request.path_id);
  const auto [coarse, coarse_poses] = WithDatabase([&](storage::Database& db) {
    storage::PathRepository paths(db);
    storage::Path path = paths.Get(request.coarse_path_id);
    return std::make_pair(path, paths.LoadPoses(path.id));
  });
  if (coarse.kind != storage::PathKind::kCoarse) {
    throw Error(ErrorCode::kFailedPrecondition, "NOT_A_COARSE_PATH",
                fmt::format("paths/{} is a {} path; fine teaching follows a coarse one", coarse.id,
                            storage::ToString(coarse.kind)),
                "coarse_path");
  }
  if (coarse_poses.size() < 2) {
    throw Error(ErrorCode::kFailedPrecondition, "COARSE_PATH_TOO_SHORT",
                fmt::format("paths/{} has {} pose; fine teaching needs two or more", coarse.id,
                            coarse_poses.size()),
                "coarse_path");
  }
  const EdgeModelRecord model = GetEdgeModel(coarse.edge_model_id);
  const storage::Calibration laser = ActiveLaserCalibration();
  const Eigen::Isometry3d T_wrist_laser = laser.T_wrist_x->ToIsometry();
  const Eigen::Vector2d sample = model.model.sample_point_mm;

  // The laser pose at each coarse point: the feature where the sample had it, the laser's x
  // along the path (or against it), its plane perpendicular to the path.
  std::vector<Eigen::Isometry3d> laser_poses;
  std::vector<Eigen::Vector3d> coarse_positions;
  std::vector<double> arc{0.0};
  for (const Pose& p : coarse_poses) {
    const Eigen::Isometry3d T_base_feature = p.ToIsometry();
    coarse_positions.push_back(T_base_feature.translation());
    laser_poses.push_back(teaching::LaserPoseFor(
        T_base_feature.translation(), request.direction * T_base_feature.linear().col(0),
        -T_base_feature.linear().col(2), sample, model.model.sample_orientation_rad));
    if (coarse_positions.size() > 1) {
      arc.push_back(arc.back() + (coarse_positions.back() - coarse_positions.end()[-2]).norm());
    }
  }
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "TeachFinePath", kRobotDevice);
  CheckCommand(command, "TeachFinePath", kScannerDevice);
  Robot& arm = hardware_->robot();
  internal::CheckNotJogging(arm.ReadState());
  if (hardware_->scanner().mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running; stop it (StopProfileScanner) first");
  }
  // Validation before motion: every coarse point's look is reachable.
  const Eigen::Isometry3d T_wrist_tool = arm.tool().ToIsometry();
  for (std::size_t i = 0; i < laser_poses.size(); ++i) {
    const Pose target = Pose::FromIsometry(laser_poses[i] * T_wrist_laser.inverse() * T_wrist_tool);
    const ReachabilityResult reach = arm.CheckReachable(target);
    if (!reach.reachable) {
      throw Error(ErrorCode::kFailedPrecondition, "PATH_UNREACHABLE",
                  fmt::format("the look at coarse point {} of paths/{} is out of reach: {}", i,
                              coarse.id, reach.message),
                  "coarse_path");
    }
  }

  return operations_.Start(
      {.kind = "teach_fine_path",
       .target = storage::PathRepository::ResourceName(path_id),
       .result_type = OperationResultType("teach_fine_path"),
       .devices = {kRobotDevice, kScannerDevice},
       .lease_id = command.lease_id,
       .detached = detach},
      [this, request, settings, model, laser, coarse = coarse, coarse_positions, laser_poses, arc,
       path_id, T_wrist_laser, sample](OperationContext& context) -> std::any {
        Robot& robot = hardware_->robot();
        ProfileScanner& scanner = hardware_->scanner();
        const CellTime started = hardware_->clock().now();
        const teaching::EdgeSettings edge_settings;
        teaching::EdgeWorkspace workspace;
        teaching::EdgeLocateResult located;
        FineTeachResult result;
        result.coarse_path_id = coarse.id;
        std::vector<teaching::FineSample> samples;
        double last_score = 0.0;

        const auto check_scanner = [&] {
          if (scanner.state() != Lifecycle::kActive) {
            throw Error(
                ErrorCode::kUnavailable, "SCANNER_FAULT",
                fmt::format(
                    "the scanner is {} during the fine teaching{}; nothing was "
                    "stored",
                    LifecycleName(scanner.state()),
                    scanner.fault_reason().empty() ? "" : " (" + scanner.fault_reason() + ")"));
          }
        };
        // One paired profile: located, taken into the base frame, kept as a sample.
        const auto use = [&](const ScanSample& s) {
          ++result.profile_count;
          if (!s.pose || s.pose->sequence != s.profile.sequence) {
            ++result.unpaired_count;
            return;
          }
          ++result.paired_count;
          teaching::LocateEdge(model.model, s.profile, edge_settings, workspace, located);
          const teaching::EdgeCandidate* c =
              teaching::NearestCandidate(located, sample, kMaxOffsetFromExpectedMm);
          if (c == nullptr) {
            ++result.not_located_count;
            return;
          }
          ++result.located_count;
          last_score = c->score;
          const teaching::FeaturePoint f = teaching::ToBase(
              s.pose->T_base_wrist.ToIsometry() * T_wrist_laser, c->point_mm, c->orientation_rad);
          samples.push_back({f.position_mm, f.normal, s.profile.sequence});
        };
        const auto progress_text = [&] {
          return fmt::format("profiles {}, located {}, score {:.2f}, cell time {:.1f} s",
                             result.profile_count, result.located_count, last_score,
                             ToSeconds(hardware_->clock().now() - started));
        };

        context.ReportProgress("moving to the start", 0.0);
        ApproachWrist(context, laser_poses.front() * T_wrist_laser.inverse(), 30.0);
        WaitCellTime(context, robot_settle_time(), "the first look");
        // At rest at the start the feature must be where the edge model expects it; a laser
        // turned the other way sees it mirrored.
        {
          const ScanSample s = SnapshotWithPose(context);
          teaching::LocateEdge(model.model, s.profile, edge_settings, workspace, located);
          if (teaching::NearestCandidate(located, sample, kMaxOffsetFromExpectedMm) == nullptr) {
            throw Error(
                ErrorCode::kFailedPrecondition, "FEATURE_NOT_FOUND",
                fmt::format("at the coarse path's first point the edge model "
                            "edgeModels/{} does not find the feature (profile {}: {}, "
                            "{}); was paths/{} taught with the other direction? Nothing "
                            "was stored",
                            model.stored.id, s.profile.sequence, teaching::ToString(located.status),
                            located.failure_message, coarse.id));
          }
        }

        const CellTime measuring_started = hardware_->clock().now();
        const double length = arc.back();
        if (!request.stop_and_look) {
          // The controller moves the laser's view of the feature (the sample point in the laser
          // plane) along the path at the requested speed: that point is the tool for the pass.
          const Pose tool = robot.tool();
          const Eigen::Isometry3d T_wrist_view =
              T_wrist_laser * Eigen::Translation3d(0.0, sample.x(), sample.y());
          std::vector<Pose> targets;
          for (std::size_t i = 1; i < laser_poses.size(); ++i) {
            targets.push_back(
                Pose::FromIsometry(laser_poses[i] * T_wrist_laser.inverse() * T_wrist_view));
          }
          PathMotion motion;
          motion.motion.speed_mm_per_s = request.speed_mm_per_s;
          motion.blended = true;
          motion.blend_radius_mm = kBlendRadiusMm;
          PairedScans::Reader reader = paired_scans_->OpenReader();
          const std::uint64_t dropped_before = scanner.dropped_profiles();
          result.first_sequence = scanner.LatestProfile().sequence + 1;
          std::uint64_t last_read = 0;
          const auto consume = [&](const std::vector<ScanSample>& batch) {
            for (const ScanSample& s : batch) {
              if (s.profile.sequence < result.first_sequence) continue;
              last_read = s.profile.sequence;
              use(s);
            }
          };
          robot.SetTool(Pose::FromIsometry(T_wrist_view));
          try {
            scanner.StartFreeRunning(request.rate_hz);
            const std::uint64_t motion_id = robot.MovePath(targets, motion);
            const double expected_s = length / request.speed_mm_per_s;
            WaitForMotion(
                context, motion_id,
                [&](const RobotState&) {
                  check_scanner();
                  consume(reader.Read(4096, std::chrono::steady_clock::now()));
                  const double elapsed = ToSeconds(hardware_->clock().now() - measuring_started);
                  context.ReportProgress(progress_text(),
                                         std::min(90.0, 5.0 + 85.0 * elapsed / expected_s));
                  return std::optional<double>();
                },
                "the fine pass");
            check_scanner();
            scanner.StopFreeRunning();
          } catch (...) {
            StopAndRestoreTool(tool, "fine teaching");
            throw;
          }
          robot.SetTool(tool);
          result.measuring_time_s = ToSeconds(hardware_->clock().now() - measuring_started);
          result.last_sequence = scanner.LatestProfile().sequence;
          context.ReportProgress("pairing the last profiles", 90.0);
          const internal::PairingDeadline deadline(hardware_->clock().now(),
                                                   options_.scans.pose_timeout);
          while (last_read < result.last_sequence) {
            context.ThrowIfCancelled("the fine teaching");
            if (context.shutting_down() || deadline.Passed(hardware_->clock().now())) {
              throw Error(ErrorCode::kDeadlineExceeded, "SCAN_INCOMPLETE",
                          fmt::format("the pass's last profiles ({} to {}) did not come through "
                                      "the pairing in time; nothing was stored",
                                      last_read + 1, result.last_sequence));
            }
            consume(reader.Read(4096, std::chrono::steady_clock::now() + internal::kPollPeriod));
          }
          result.dropped_count =
              static_cast<std::int64_t>(scanner.dropped_profiles() - dropped_before);
          result.max_pose_delay = paired_scans_->stats().max_pose_delay;
        } else {
          const int looks = static_cast<int>(std::floor(length / request.look_spacing_mm)) + 1;
          for (int k = 0; k < looks; ++k) {
            context.ThrowIfCancelled("the fine teaching");
            const double s = std::min(length, k * request.look_spacing_mm);
            MoveWristTo(context, LaserPoseAt(laser_poses, arc, s) * T_wrist_laser.inverse(), true,
                        kLookStepSpeedMmPerS, "the step");
            WaitCellTime(context, robot_settle_time(), "the look");
            check_scanner();
            const ScanSample look = SnapshotWithPose(context);
            if (k == 0) result.first_sequence = look.profile.sequence;
            result.last_sequence = look.profile.sequence;
            use(look);
            context.ReportProgress(progress_text(), 5.0 + 85.0 * (k + 1) / looks);
          }
          result.measuring_time_s = ToSeconds(hardware_->clock().now() - measuring_started);
        }
        context.ThrowIfCancelled("the fine teaching");

        context.ReportProgress("smoothing", 92.0);
        result.fine = teaching::BuildFinePath(samples, coarse_positions, settings);
        if (!result.fine.ok) {
          throw Error(
              ErrorCode::kFailedPrecondition, "FINE_PATH_FAILED",
              fmt::format("the fine path cannot be built from the pass: {} ({} profiles, "
                          "{} located); nothing was stored",
                          result.fine.failure_message, result.profile_count, result.located_count));
        }
        std::vector<Pose> poses;
        poses.reserve(result.fine.poses.size());
        for (const Eigen::Isometry3d& T_base_feature : result.fine.poses) {
          poses.push_back(Pose::FromIsometry(T_base_feature));
          poses.back().orientation.normalize();
        }
        storage::Path path;
        path.id = path_id;
        path.display_name = request.display_name.empty() ? path_id : request.display_name;
        path.kind = storage::PathKind::kFine;
        path.edge_model_id = coarse.edge_model_id;
        path.reference_part_id = coarse.reference_part_id;
        path.calibration_ids = coarse.calibration_ids;
        if (std::find(path.calibration_ids.begin(), path.calibration_ids.end(), laser.id) ==
            path.calibration_ids.end()) {
          path.calibration_ids.push_back(laser.id);
        }
        path.produced_by = "operations/" + context.operation_id();
        context.ThrowIfCancelled("the fine teaching");
        context.ReportProgress("storing", 97.0);
        result.path = WithDatabase(
            [&](storage::Database& db) { return storage::PathRepository(db).Create(path, poses); });
        result.fine.poses.clear();
        result.cell_time_s = ToSeconds(hardware_->clock().now() - started);
        spdlog::info(
            "stored paths/{}: {} poses, {:.1f} mm from paths/{}; {} profiles, {} located, {} "
            "outliers, {:.4f} mm RMS about the smoothing",
            path_id, result.path.pose_count, result.path.length_mm, coarse.id, result.profile_count,
            result.located_count, result.fine.outliers, result.fine.rms_residual_mm);
        return result;
      });
}

}  // namespace cellsrv
