// Path execution (docs/execution.md): the tool follows a stored path, moved onto a localised
// part, or a path given in full, at a constant tool-tip speed; the laser, mounted ahead of the
// tool, measures the feature in passive mode with the scanner free-running and every profile
// paired with its latched pose; execution::TrackingErrorMeter scores the tool tip against the
// feature the laser saw, live (TrackingFeed) and into the stored run.

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/execution/tool_path.h"
#include "cellsrv/execution/tracking_error.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/storage/path_repository.h"
#include "cellsrv/teaching/coarse_path.h"

namespace cellsrv {

namespace {

// A path's poses at most this far apart [mm]: a coarse path's spacing is 10 by default.
constexpr double kMaxPoseSpacingMm = 50.0;
// Where the feature may be in a profile from where the path says the laser plane crosses it
// [mm]: the taught path is within a few tenths of the feature; a localisation within less.
constexpr double kMaxOffsetFromExpectedMm = 3.0;
constexpr std::size_t kMaxGivenPoses = 100000;

storage::TrackingErrorSample ToStored(const execution::TrackingErrorSample& s) {
  storage::TrackingErrorSample out;
  out.s_mm = s.s_mm;
  out.error_mm = s.error_mm;
  out.speed_mm_per_s = s.speed_mm_per_s;
  out.profile_sequence = static_cast<std::int64_t>(s.sequence);
  return out;
}

}  // namespace

void TrackingFeed::Append(const std::vector<storage::TrackingErrorSample>& samples,
                          double tool_s_mm) {
  {
    std::lock_guard lock(mutex_);
    samples_.insert(samples_.end(), samples.begin(), samples.end());
    tool_s_mm_ = tool_s_mm;
  }
  changed_.notify_all();
}

bool TrackingFeed::done() const {
  std::lock_guard lock(mutex_);
  return done_;
}

void TrackingFeed::Finish() {
  {
    std::lock_guard lock(mutex_);
    done_ = true;
  }
  changed_.notify_all();
}

TrackingFeed::Update TrackingFeed::WaitFrom(std::size_t from,
                                            std::chrono::milliseconds timeout) const {
  std::unique_lock lock(mutex_);
  changed_.wait_for(lock, timeout, [&] { return done_ || samples_.size() > from; });
  Update update;
  if (from < samples_.size()) {
    update.samples.assign(samples_.begin() + static_cast<std::ptrdiff_t>(from), samples_.end());
  }
  update.tool_s_mm = tool_s_mm_;
  update.done = done_;
  return update;
}

std::shared_ptr<const TrackingFeed> Cell::TrackingFeedOf(const std::string& operation_id) {
  std::lock_guard lock(feeds_mutex_);
  for (const auto& [id, feed] : feeds_) {
    if ((operation_id.empty() || id == operation_id) && !feed->done()) return feed;
  }
  if (operation_id.empty()) {
    throw Error(ErrorCode::kNotFound, "NO_EXECUTION_RUNNING", "no path execution is running");
  }
  throw Error(ErrorCode::kNotFound, "NO_EXECUTION_RUNNING",
              fmt::format("operations/{} is not a running path execution", operation_id),
              "operation");
}

std::string Cell::NewRunId(const std::string& requested) {
  return WithDatabase([&](storage::Database& db) {
    storage::RunRepository runs(db);
    const auto taken = [&](const std::string& id) {
      try {
        runs.Get(id);
        return true;
      } catch (const storage::NotFoundError&) {
        return false;
      }
    };
    return internal::NewResourceId("run", requested, "run_id", "runs", "RUN_EXISTS",
                                   "choose another id", taken);
  });
}

OperationSnapshot Cell::StartExecutePath(const ExecuteRequest& request,
                                         const CommandContext& command) {
  // --- The request, before anything else. ---
  internal::CheckRange(
      std::isfinite(request.speed_mm_per_s) && request.speed_mm_per_s > 0.0 &&
          request.speed_mm_per_s <= 100.0,
      "speed_mm_per_s",
      fmt::format("speed_mm_per_s must be in (0, 100], got {}", request.speed_mm_per_s));
  internal::CheckRange(std::isfinite(request.approach_mm) && request.approach_mm >= 5.0 &&
                           request.approach_mm <= 200.0,
                       "approach_mm",
                       fmt::format("approach_mm must be in [5, 200], got {}", request.approach_mm));
  if (request.blend_radius_mm) {
    internal::CheckRange(
        std::isfinite(*request.blend_radius_mm) && *request.blend_radius_mm >= 0.0 &&
            *request.blend_radius_mm <= 25.0,
        "blend_radius_mm",
        fmt::format("blend_radius_mm must be in [0, 25], got {}", *request.blend_radius_mm));
  }
  const double max_rate = hardware_->scanner().info().max_rate_hz;
  const double rate_hz =
      request.rate_hz.value_or(std::clamp(request.speed_mm_per_s / 0.1, 10.0, 250.0));
  internal::CheckRange(std::isfinite(rate_hz) && rate_hz > 0.0 && rate_hz <= max_rate, "rate_hz",
                       fmt::format("rate_hz must be in (0, {}], got {}", max_rate, rate_hz));
  const bool given = request.path_id.empty();
  if (given) {
    if (request.given_poses.empty()) {
      throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                  "path or given_path is required: the path to execute", "path");
    }
    internal::CheckRange(
        request.given_poses.size() >= 2 && request.given_poses.size() <= kMaxGivenPoses,
        "given_path.feature_poses",
        fmt::format("a given path needs 2 to {} poses, got {}", kMaxGivenPoses,
                    request.given_poses.size()));
    internal::CheckRange(!request.given_label.empty() && request.given_label.size() <= 200,
                         "given_path.label",
                         fmt::format("a given path needs a label of 1 to 200 characters, got {}",
                                     request.given_label.size()));
    for (std::size_t i = 0; i < request.given_poses.size(); ++i) {
      const Pose& p = request.given_poses[i];
      const bool finite = p.position_mm.allFinite() && p.orientation.coeffs().allFinite();
      internal::CheckRange(
          finite && std::abs(p.orientation.norm() - 1.0) < 1e-6, "given_path.feature_poses",
          fmt::format("given_path.feature_poses[{}] must be finite with a unit quaternion", i));
    }
    if (!request.localisation_id.empty()) {
      throw Error(ErrorCode::kInvalidArgument, "FIELD_NOT_APPLICABLE",
                  "a given path is in the base frame already; it is not moved by a localisation",
                  "localisation");
    }
  }

  // --- What it runs on: the path's poses (moved), the tool, the calibrations, the model. ---
  storage::Path path;
  std::vector<Pose> feature_poses;
  Pose T_base_part;
  if (!given) {
    path = WithDatabase(
        [&](storage::Database& db) { return storage::PathRepository(db).Get(request.path_id); });
    if (request.localisation_id.empty()) {
      feature_poses = WithDatabase(
          [&](storage::Database& db) { return storage::PathRepository(db).LoadPoses(path.id); });
    } else {
      feature_poses = TransferPath(path.id, request.localisation_id);
      T_base_part = WithDatabase([&](storage::Database& db) {
        return storage::LocalisationRepository(db).Get(request.localisation_id).T_base_part;
      });
    }
    if (feature_poses.size() < 2) {
      throw Error(ErrorCode::kFailedPrecondition, "PATH_TOO_SHORT",
                  fmt::format("paths/{} has {} pose; an execution needs two or more", path.id,
                              feature_poses.size()),
                  "path");
    }
  } else {
    feature_poses = request.given_poses;
  }
  std::vector<Eigen::Isometry3d> T_base_feature;
  std::vector<Eigen::Vector3d> positions;
  for (const Pose& p : feature_poses) {
    T_base_feature.push_back(p.ToIsometry());
    positions.push_back(p.position_mm);
  }
  if (const auto bad = execution::CheckPathSpacing(positions, kMaxPoseSpacingMm)) {
    throw Error(ErrorCode::kInvalidArgument, "PATH_SPACING",
                fmt::format("the path cannot be executed: {}", *bad),
                given ? "given_path.feature_poses" : "path");
  }
  const std::vector<double> arc = execution::ArcLengths(positions);
  const double length = arc.back();

  const std::string model_id =
      !request.edge_model_id.empty() ? request.edge_model_id : (given ? "" : path.edge_model_id);
  std::optional<EdgeModelRecord> model;
  if (!model_id.empty()) model = GetEdgeModel(model_id);
  std::optional<storage::Calibration> laser;
  if (model) laser = ActiveLaserCalibration();
  std::vector<std::string> calibration_ids;
  Eigen::Isometry3d T_wrist_tool = options_.calibration.tool_drawing.ToIsometry();
  if (request.tool == storage::ToolSource::kCalibration) {
    const storage::Calibration tool = WithDatabase([&](storage::Database& db) {
      try {
        return storage::CalibrationRepository(db).GetActive(storage::CalibrationKind::kTool);
      } catch (const storage::NotFoundError&) {
        throw Error(ErrorCode::kFailedPrecondition, "NO_TOOL_CALIBRATION",
                    "the run uses the tool calibration: calibrate the tool (CalibrateTool) or "
                    "activate a tool calibration first, or ask for the tool's drawing",
                    "tool");
      }
    });
    T_wrist_tool = tool.T_wrist_x->ToIsometry();
    calibration_ids.push_back(tool.id);
  }
  Eigen::Isometry3d T_wrist_laser = Eigen::Isometry3d::Identity();
  if (laser) {
    T_wrist_laser = laser->T_wrist_x->ToIsometry();
    calibration_ids.push_back(laser->id);
  }
  // The orientation that keeps the flange as it was when the laser taught the points (without a
  // model: the tool along the feature frame).
  const Eigen::Matrix3d R_feature_tool =
      model ? execution::ToolRotationForTaughtView(model->model.sample_orientation_rad,
                                                   T_wrist_laser, T_wrist_tool)
            : Eigen::Matrix3d::Identity();
  const std::vector<Eigen::Isometry3d> targets =
      execution::ToolTargets(T_base_feature, R_feature_tool);
  const Eigen::Isometry3d approach = execution::BackedOff(targets.front(), request.approach_mm);
  const Eigen::Isometry3d retract = execution::BackedOff(targets.back(), request.approach_mm);
  const double blend_radius =
      request.blend_radius_mm.value_or(std::min(3.0, execution::MedianSpacing(positions) / 3.0));
  PathMotion motion;
  motion.motion.speed_mm_per_s = request.speed_mm_per_s;
  motion.blended = request.mode == storage::RunMode::kBlended;
  motion.blend_radius_mm = blend_radius;
  const std::string run_id = NewRunId(request.run_id);
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "ExecutePath", kRobotDevice);
  if (model) CheckCommand(command, "ExecutePath", kScannerDevice);
  Robot& arm = hardware_->robot();
  internal::CheckNotJogging(arm.ReadState());
  if (model && hardware_->scanner().mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running; stop it (StopProfileScanner) first");
  }
  // Validation before motion, with the run's tool (the controller's is given back on failure):
  // the approach, every pose, the descent onto the path and the whole path from there.
  const Pose previous_tool = arm.tool();
  arm.SetTool(Pose::FromIsometry(T_wrist_tool));
  try {
    const auto unreachable = [&](const std::string& what, const std::string& why) {
      return Error(
          ErrorCode::kFailedPrecondition, "PATH_UNREACHABLE",
          fmt::format("{} is out of reach for the tool: {}; nothing moved", what, why),
          given ? "given_path" : (request.localisation_id.empty() ? "path" : "localisation"));
    };
    const ReachabilityResult to_approach = arm.CheckReachable(Pose::FromIsometry(approach));
    if (!to_approach.reachable) {
      throw unreachable(
          fmt::format("the approach {} mm before the first pose", request.approach_mm),
          to_approach.message);
    }
    for (std::size_t i = 0; i < targets.size(); ++i) {
      const ReachabilityResult r = arm.CheckReachable(Pose::FromIsometry(targets[i]));
      if (!r.reachable) {
        const Eigen::Vector3d p = targets[i].translation();
        throw unreachable(fmt::format("pose {} of {} (at {:.1f} mm of the path, base x {:.1f} y "
                                      "{:.1f} z {:.1f} mm)",
                                      i, targets.size(), arc[i], p.x(), p.y(), p.z()),
                          r.message);
      }
    }
    const std::vector<Pose> descent{Pose::FromIsometry(targets.front())};
    PathMotion line;
    line.motion.speed_mm_per_s = 25.0;
    const ReachabilityResult descends = arm.CheckPath(to_approach.joints, descent, line);
    if (!descends.reachable) {
      throw unreachable("the descent onto the first pose", descends.message);
    }
    std::vector<JointVector> firsts = arm.InverseKinematics(descent.front());
    const auto nearest = std::min_element(firsts.begin(), firsts.end(), [&](auto& a, auto& b) {
      return (a - to_approach.joints).norm() < (b - to_approach.joints).norm();
    });
    std::vector<Pose> along;
    for (std::size_t i = 1; i < targets.size(); ++i) {
      along.push_back(Pose::FromIsometry(targets[i]));
    }
    if (nearest != firsts.end()) {
      const ReachabilityResult follows = arm.CheckPath(*nearest, along, motion);
      if (!follows.reachable) throw unreachable("the path", follows.message);
    }
    const ReachabilityResult back = arm.CheckReachable(Pose::FromIsometry(retract));
    if (!back.reachable) {
      throw unreachable(fmt::format("the retract {} mm after the last pose", request.approach_mm),
                        back.message);
    }
  } catch (...) {
    arm.SetTool(previous_tool);
    throw;
  }

  auto feed = std::make_shared<TrackingFeed>(length);
  std::vector<std::string> devices{kRobotDevice};
  if (model) devices.push_back(kScannerDevice);
  OperationSnapshot started;
  try {
    started = operations_.Start(
        {.kind = "execute_path",
         .target = storage::RunRepository::ResourceName(run_id),
         .result_type = OperationResultType("execute_path"),
         .devices = devices,
         .lease_id = command.lease_id,
         .detached = detach},
        [this, request, given, path, T_base_part, targets, positions, arc, length, approach,
         retract, motion, model, T_wrist_laser, T_wrist_tool, calibration_ids, run_id, rate_hz,
         previous_tool, feed](OperationContext& context) -> std::any {
          Robot& robot = hardware_->robot();
          ProfileScanner& scanner = hardware_->scanner();
          const CellTime started_at = hardware_->clock().now();
          ExecuteResult result;
          execution::TrackingErrorMeter meter(positions, {});
          std::vector<storage::TrackingErrorSample> samples;
          teaching::EdgeWorkspace workspace;
          teaching::EdgeLocateResult located;
          const teaching::EdgeSettings edge_settings;
          std::size_t crossing_cursor = 0;
          std::uint64_t first_sequence = 0;
          std::uint64_t last_sequence = 0;
          bool moved = false;

          const auto take_scored = [&](bool final) {
            std::vector<storage::TrackingErrorSample> fresh;
            for (const execution::TrackingErrorSample& s : meter.TakeScored(final)) {
              fresh.push_back(ToStored(s));
            }
            samples.insert(samples.end(), fresh.begin(), fresh.end());
            feed->Append(fresh, meter.tool_s_mm());
          };
          // One paired profile: the tool tip at its trigger, and the feature where the path says
          // the laser plane crosses it.
          const auto use = [&](const ScanSample& s) {
            ++result.profile_count;
            if (first_sequence == 0) first_sequence = s.profile.sequence;
            last_sequence = s.profile.sequence;
            if (!s.pose || s.pose->sequence != s.profile.sequence) {
              ++result.unpaired_count;
              return;
            }
            const Eigen::Isometry3d T_base_wrist = s.pose->T_base_wrist.ToIsometry();
            meter.AddTool(s.profile.sequence, ToSeconds(s.pose->time.time_since_epoch()),
                          (T_base_wrist * T_wrist_tool).translation());
            const Eigen::Isometry3d T_base_laser = T_base_wrist * T_wrist_laser;
            const auto crossing =
                execution::PlaneCrossing(positions, arc, T_base_laser, &crossing_cursor);
            if (!crossing) return;
            const Eigen::Vector3d expected = T_base_laser.inverse() * *crossing;
            teaching::LocateEdge(model->model, s.profile, edge_settings, workspace, located);
            const teaching::EdgeCandidate* c =
                teaching::NearestCandidate(located, expected.tail<2>(), kMaxOffsetFromExpectedMm);
            if (c == nullptr) return;
            ++result.located_count;
            meter.AddFeature(
                teaching::ToBase(T_base_laser, c->point_mm, c->orientation_rad).position_mm);
          };
          const auto check_scanner = [&] {
            if (scanner.state() != Lifecycle::kActive) {
              throw Error(
                  ErrorCode::kUnavailable, "SCANNER_FAULT",
                  fmt::format(
                      "the scanner is {} during the execution{}", LifecycleName(scanner.state()),
                      scanner.fault_reason().empty() ? "" : " (" + scanner.fault_reason() + ")"));
            }
          };
          const auto store = [&](storage::RunStatus status, const std::string& message) {
            storage::Run run;
            run.id = run_id;
            run.path_id = given ? "" : path.id;
            run.given_path_label = given ? request.given_label : "";
            if (!request.localisation_id.empty()) run.localisation_id = request.localisation_id;
            run.T_base_part = T_base_part;
            run.mode = request.mode;
            run.tool_source = request.tool;
            run.T_wrist_tool = Pose::FromIsometry(T_wrist_tool);
            run.T_wrist_tool.orientation.normalize();
            run.speed_mm_per_s = request.speed_mm_per_s;
            run.calibration_ids = calibration_ids;
            run.status = status;
            run.status_message = message;
            run.produced_by = "operations/" + context.operation_id();
            run.path_length_mm = length;
            run.first_profile_sequence = first_sequence;
            run.last_profile_sequence = last_sequence;
            run.cell_time_s = ToSeconds(hardware_->clock().now() - started_at);
            std::vector<Pose> given_poses;
            if (given) given_poses = request.given_poses;
            return WithDatabase([&](storage::Database& db) {
              return storage::RunRepository(db).Create(run, samples, given_poses);
            });
          };
          const auto progress = [&](double percent) {
            context.ReportProgress(
                fmt::format("following the path: {:.1f} of {:.1f} mm, {} samples",
                            meter.tool_s_mm(), length, samples.size()),
                percent);
          };

          try {
            context.ReportProgress("approaching", 0.0);
            moved = true;
            ApproachWrist(context, approach * T_wrist_tool.inverse(), 30.0);
            MoveWristTo(context, targets.front() * T_wrist_tool.inverse(), true, 25.0,
                        "the descent onto the path");
            WaitCellTime(context, robot_settle_time(), "the start of the path");
            std::vector<Pose> along;
            for (std::size_t i = 1; i < targets.size(); ++i) {
              along.push_back(Pose::FromIsometry(targets[i]));
            }
            std::optional<PairedScans::Reader> reader;
            std::uint64_t from_sequence = 0;
            std::uint64_t read_to = 0;
            const auto consume = [&](const std::vector<ScanSample>& batch) {
              for (const ScanSample& s : batch) {
                if (s.profile.sequence < from_sequence) continue;
                read_to = s.profile.sequence;
                use(s);
              }
              take_scored(false);
            };
            if (model) {
              reader.emplace(paired_scans_->OpenReader());
              from_sequence = scanner.LatestProfile().sequence + 1;
              scanner.StartFreeRunning(rate_hz);
            }
            const std::uint64_t motion_id = robot.MovePath(along, motion);
            WaitForMotion(
                context, motion_id,
                [&](const RobotState&) {
                  if (model) {
                    check_scanner();
                    consume(reader->Read(4096, std::chrono::steady_clock::now()));
                  }
                  progress(std::min(95.0, 100.0 * meter.tool_s_mm() / length));
                  return std::optional<double>();
                },
                "the path");
            if (model) {
              check_scanner();
              scanner.StopFreeRunning();
              const std::uint64_t last = scanner.LatestProfile().sequence;
              const internal::PairingDeadline deadline(hardware_->clock().now(),
                                                       options_.scans.pose_timeout);
              while (read_to < last) {
                context.ThrowIfCancelled("the execution");
                if (context.shutting_down() || deadline.Passed(hardware_->clock().now())) {
                  throw Error(ErrorCode::kDeadlineExceeded, "SCAN_INCOMPLETE",
                              fmt::format("the run's last profiles ({} to {}) did not come "
                                          "through the pairing in time",
                                          read_to + 1, last));
                }
                consume(
                    reader->Read(4096, std::chrono::steady_clock::now() + internal::kPollPeriod));
              }
              take_scored(true);
            }
            context.ReportProgress("retracting", 97.0);
            MoveWristTo(context, retract * T_wrist_tool.inverse(), true, 25.0, "the retract");
          } catch (const std::exception& e) {
            // What was measured is kept with the reason.
            StopAndRestoreTool(previous_tool, "the execution");
            feed->Finish();
            if (moved) {
              const auto* error = dynamic_cast<const Error*>(&e);
              const bool cancelled = error != nullptr && error->code() == ErrorCode::kCancelled;
              try {
                take_scored(true);
                store(cancelled ? storage::RunStatus::kCancelled : storage::RunStatus::kFailed,
                      e.what());
              } catch (const std::exception& failed) {
                spdlog::error("runs/{} could not be stored after its end ({}): {}", run_id,
                              e.what(), failed.what());
              }
            }
            throw;
          }
          robot.SetTool(previous_tool);
          context.ReportProgress("storing", 99.0);
          result.run = store(storage::RunStatus::kSucceeded, "");
          result.samples = std::move(samples);
          feed->Finish();
          spdlog::info(
              "stored runs/{}: {:.1f} mm at {} mm/s, {} samples, tracking error RMS {:.4f} mm, "
              "max {:.4f} mm",
              run_id, length, request.speed_mm_per_s, result.samples.size(),
              result.run.tracking_error.rms_error_mm.value_or(0.0),
              result.run.tracking_error.max_abs_error_mm.value_or(0.0));
          return result;
        });
  } catch (...) {
    arm.SetTool(previous_tool);
    throw;
  }
  {
    std::lock_guard feeds(feeds_mutex_);
    // Feeds of finished executions are dropped as new ones start.
    for (auto it = feeds_.begin(); it != feeds_.end();) {
      it = it->second->done() ? feeds_.erase(it) : std::next(it);
    }
    feeds_[started.id] = feed;
  }
  return started;
}

}  // namespace cellsrv
