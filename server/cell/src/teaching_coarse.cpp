// Automatic coarse teaching, stop and look (docs/teaching.md "Coarse paths"): the laser looks
// at the feature, the edge model locates it, the active laser calibration takes it into the
// base frame; the next point is predicted from the recent ones and the laser is put there with
// its plane perpendicular to the predicted tangent, until the feature is lost, the path closes
// or the length limit is reached. The points become a coarse path.

#include <cmath>
#include <thread>

#include <fmt/chrono.h>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cell_internal.h"
#include "cellsrv/cell/cell.h"
#include "cellsrv/storage/calibration_repository.h"
#include "cellsrv/storage/database.h"
#include "cellsrv/storage/errors.h"
#include "cellsrv/teaching/coarse_path.h"

namespace cellsrv {

const teaching::EdgeCandidate* Cell::AskOperator(OperationContext& context,
                                                 const ScanSample& sample,
                                                 const EdgeModelRecord& model,
                                                 const Eigen::Isometry3d& T_wrist_laser,
                                                 const teaching::EdgeLocateResult& located) {
  const std::string id = context.operation_id();
  {
    std::lock_guard lock(sessions_mutex_);
    SessionLocked(id).last_look = MakeLook(sample, model.model, T_wrist_laser);
  }
  context.ReportProgress(
      fmt::format("waiting for a choice: {} candidates at profile {}; ChooseCandidate on "
                  "teachingSessions/{}",
                  located.candidates.size(), sample.profile.sequence, id),
      0.0);
  for (;;) {
    context.ThrowIfCancelled("the choice among the candidates");
    if (context.shutting_down()) context.ThrowCancelled("the choice among the candidates");
    {
      std::lock_guard lock(sessions_mutex_);
      const int chosen = SessionLocked(id).last_look->chosen;
      if (chosen >= 0 && static_cast<std::size_t>(chosen) < located.candidates.size()) {
        return &located.candidates[static_cast<std::size_t>(chosen)];
      }
    }
    std::this_thread::sleep_for(internal::kPollPeriod);
  }
}

std::string Cell::NewPathId(const std::string& prefix, const std::string& requested) {
  return WithDatabase([&](storage::Database& db) {
    storage::PathRepository paths(db);
    const auto taken = [&](const std::string& id) {
      try {
        paths.Get(id);
        return true;
      } catch (const storage::NotFoundError&) {
        return false;
      }
    };
    return internal::NewResourceId(prefix, requested, "path_id", "paths", "PATH_EXISTS",
                                   "choose another id", taken);
  });
}

storage::Calibration Cell::ActiveLaserCalibration() {
  return WithDatabase([&](storage::Database& db) {
    try {
      return storage::CalibrationRepository(db).GetActive(storage::CalibrationKind::kLaser);
    } catch (const storage::NotFoundError&) {
      throw Error(ErrorCode::kFailedPrecondition, "NO_LASER_CALIBRATION",
                  "teaching measures with the laser: calibrate it (CalibrateLaser) or activate a "
                  "laser calibration first");
    }
  });
}

ScanSample Cell::SnapshotWithPose(OperationContext& context) {
  context.ThrowIfCancelled("the profile");
  ProfileScanner& scanner = hardware_->scanner();
  if (scanner.state() != Lifecycle::kActive) {
    throw Error(
        ErrorCode::kUnavailable, "SCANNER_FAULT",
        fmt::format("the scanner is {}{}; nothing was stored", LifecycleName(scanner.state()),
                    scanner.fault_reason().empty() ? "" : " (" + scanner.fault_reason() + ")"));
  }
  const Profile profile = scanner.Snapshot();
  paired_scans_->AddSnapshot(profile);
  return internal::WaitForLatchedPose(*paired_scans_, profile.sequence,
                                      options_.scans.pose_timeout);
}

OperationSnapshot Cell::StartTeachCoarsePath(const CoarseTeachRequest& request,
                                             const CommandContext& command) {
  internal::CheckRange(
      request.direction == 1 || request.direction == -1, "direction",
      fmt::format("direction must be +1 or -1 (the laser's +x or -x), got {}", request.direction));
  internal::CheckRange(
      std::isfinite(request.spacing_mm) && request.spacing_mm >= 1.0 && request.spacing_mm <= 50.0,
      "spacing_mm", fmt::format("spacing_mm must be 1 to 50, got {}", request.spacing_mm));
  internal::CheckRange(
      std::isfinite(request.max_length_mm) && request.max_length_mm > 0.0 &&
          request.max_length_mm <= 10000.0,
      "max_length_mm",
      fmt::format("max_length_mm must be in (0, 10000], got {}", request.max_length_mm));
  internal::CheckRange(
      std::isfinite(request.step_speed_fraction) && request.step_speed_fraction > 0.0 &&
          request.step_speed_fraction <= 1.0,
      "step_speed_fraction",
      fmt::format("step_speed_fraction must be in (0, 1], got {}", request.step_speed_fraction));
  if (request.edge_model_id.empty()) {
    throw Error(ErrorCode::kInvalidArgument, "REQUIRED_FIELD_MISSING",
                "edge_model is required: the model that finds the feature", "edge_model");
  }
  const std::string path_id = NewPathId("coarse", request.path_id);
  if (request.ask_on_ambiguity) {
    std::lock_guard lock(sessions_mutex_);
    if (sessions_.size() >= kMaxTeachingSessions) {
      throw Error(ErrorCode::kResourceExhausted, "TOO_MANY_SESSIONS",
                  fmt::format("{} teaching sessions are open, the most there can be; a teach that "
                              "asks the operator needs one: finish or delete one",
                              sessions_.size()));
    }
  }
  const EdgeModelRecord model = GetEdgeModel(request.edge_model_id);
  const storage::Calibration laser = ActiveLaserCalibration();
  const bool detach = Detach(command);

  std::lock_guard lock(devices_mutex_);
  CheckCommand(command, "TeachCoarsePath", kRobotDevice);
  CheckCommand(command, "TeachCoarsePath", kScannerDevice);
  Robot& arm = hardware_->robot();
  internal::CheckNotJogging(arm.ReadState());
  if (hardware_->scanner().mode() == ScannerMode::kFreeRunning) {
    throw Error(ErrorCode::kFailedPrecondition, "SCANNER_RUNNING",
                "the scanner is free-running; stop it (StopProfileScanner) first");
  }
  if (request.start_T_base_tool) {
    arm.CheckReachable(*request.start_T_base_tool).ThrowIfUnreachable();
  }

  return operations_.Start(
      {.kind = "teach_coarse_path",
       .target = storage::PathRepository::ResourceName(path_id),
       .result_type = OperationResultType("teach_coarse_path"),
       .devices = {kRobotDevice, kScannerDevice},
       .lease_id = command.lease_id,
       .detached = detach},
      [this, request, model, laser, path_id](OperationContext& context) -> std::any {
        // The operator answers ambiguous looks through a session named after the operation.
        struct SessionScope {
          Cell* cell;
          std::string id;
          ~SessionScope() {
            if (id.empty()) return;
            std::lock_guard sessions_lock(cell->sessions_mutex_);
            cell->sessions_.erase(id);
          }
        } scope{this, request.ask_on_ambiguity ? context.operation_id() : std::string()};
        if (request.ask_on_ambiguity) {
          std::lock_guard sessions_lock(sessions_mutex_);
          TeachingSession session;
          session.id = scope.id;
          session.edge_model_id = model.stored.id;
          session.laser_calibration_id = laser.id;
          session.create_time = std::chrono::system_clock::now();
          sessions_[session.id] = session;
        }
        Robot& robot = hardware_->robot();
        const CellTime started = hardware_->clock().now();
        const Eigen::Isometry3d T_wrist_laser = laser.T_wrist_x->ToIsometry();
        const Eigen::Vector2d sample = model.model.sample_point_mm;
        const double sample_orientation = model.model.sample_orientation_rad;
        teaching::EdgeWorkspace workspace;
        teaching::EdgeLocateResult located;
        const teaching::EdgeSettings settings;

        if (request.start_T_base_tool) {
          context.ReportProgress("moving to the start", 0.0);
          ApproachWrist(
              context,
              request.start_T_base_tool->ToIsometry() * robot.tool().ToIsometry().inverse(), 30.0);
        }
        WaitCellTime(context, robot_settle_time(), "the first look");

        CoarseTeachResult result;
        // Looks at the feature in kLookProfiles profiles at stand-still and takes their mean.
        // At stand-still they agree to a few micrometres; where they do not (the feature partly
        // in view at its end, a profile spoilt by a reflection) the look shows no steady
        // feature, and counts as one that found none. Per profile: the candidate nearest to where
        // the laser was put to see it (or the operator's choice, asked once per look).
        constexpr int kLookProfiles = 3;
        constexpr double kAgreeMm = 0.03;
        const auto look = [&](std::string* why) -> std::optional<CoarsePathPoint> {
          why->clear();
          std::vector<CoarsePathPoint> found;
          std::optional<Eigen::Vector2d> chosen_mm;
          for (int k = 0; k < kLookProfiles; ++k) {
            const ScanSample s = SnapshotWithPose(context);
            teaching::LocateEdge(model.model, s.profile, settings, workspace, located);
            const teaching::EdgeCandidate* c =
                chosen_mm ? teaching::NearestCandidate(located, *chosen_mm, 10.0 * kAgreeMm)
                          : teaching::NearestCandidate(located, sample);
            if (!chosen_mm && request.ask_on_ambiguity &&
                located.status == teaching::EdgeStatus::kAmbiguous) {
              c = AskOperator(context, s, model, T_wrist_laser, located);
              chosen_mm = c->point_mm;
            }
            if (c == nullptr) {
              *why = fmt::format("profile {}: {} ({})", s.profile.sequence,
                                 teaching::ToString(located.status), located.failure_message);
              return std::nullopt;
            }
            CoarsePathPoint p;
            p.profile_sequence = s.profile.sequence;
            p.T_base_wrist = s.pose->T_base_wrist.ToIsometry();
            const teaching::FeaturePoint f =
                teaching::ToBase(p.T_base_wrist * T_wrist_laser, c->point_mm, c->orientation_rad);
            p.position_mm = f.position_mm;
            p.normal = f.normal;
            p.score = c->score;
            p.candidates = static_cast<int>(located.candidates.size());
            found.push_back(p);
          }
          CoarsePathPoint p = found.front();
          Eigen::Vector3d position = Eigen::Vector3d::Zero();
          Eigen::Vector3d normal = Eigen::Vector3d::Zero();
          for (const CoarsePathPoint& q : found) {
            position += q.position_mm;
            normal += q.normal;
            p.score = std::min(p.score, q.score);
            p.candidates = std::max(p.candidates, q.candidates);
          }
          p.position_mm = position / static_cast<double>(found.size());
          double spread = 0.0;
          for (const CoarsePathPoint& q : found) {
            spread = std::max(spread, (q.position_mm - p.position_mm).norm());
          }
          if (spread > kAgreeMm) {
            *why = fmt::format(
                "profiles {} to {} disagree: the feature is up to {:.3f} mm from their mean, more "
                "than {:.3f} mm (partly in view, or a spoilt profile)",
                found.front().profile_sequence, found.back().profile_sequence, spread, kAgreeMm);
            return std::nullopt;
          }
          p.normal = normal.normalized();
          return p;
        };

        std::string why;
        std::optional<CoarsePathPoint> first = look(&why);
        if (!first) {
          throw Error(ErrorCode::kFailedPrecondition, "FEATURE_NOT_FOUND",
                      fmt::format("the edge model edgeModels/{} does not find the feature at the "
                                  "start: {}; nothing was stored",
                                  request.edge_model_id, why));
        }
        result.points.push_back(*first);
        // The travel direction at the start: the laser's x (or -x) as it looked.
        const Eigen::Vector3d initial_tangent =
            request.direction * (first->T_base_wrist * T_wrist_laser).linear().col(0);
        std::vector<teaching::FeaturePoint> seen{{first->position_mm, first->normal}};
        // Where the feature ends, the steps are halved (down to a quarter of the spacing) to
        // come closer to the end before stopping.
        double step = request.spacing_mm;
        const auto lost = [&](std::string detail) {
          if (step > 0.3 * request.spacing_mm) {
            step *= 0.5;
            return false;
          }
          result.stop_reason = "feature lost";
          result.stop_detail = std::move(detail);
          return true;
        };
        for (;;) {
          context.ThrowIfCancelled("the coarse teaching");
          if (result.length_mm + 0.5 * request.spacing_mm > request.max_length_mm) {
            result.stop_reason = "length limit";
            result.stop_detail = fmt::format("{:.1f} mm taught, limit {:.1f} mm", result.length_mm,
                                             request.max_length_mm);
            break;
          }
          const teaching::Prediction next = teaching::PredictNext(seen, initial_tangent, step);
          const Eigen::Isometry3d T_base_laser =
              teaching::LaserPoseFor(next.position_mm, request.direction * next.tangent,
                                     next.normal, sample, sample_orientation);
          const Eigen::Isometry3d T_base_wrist = T_base_laser * T_wrist_laser.inverse();
          const Pose target = Pose::FromIsometry(T_base_wrist * robot.tool().ToIsometry());
          const ReachabilityResult reach = robot.CheckReachable(target);
          if (!reach.reachable) {
            result.stop_reason = "out of reach";
            result.stop_detail = fmt::format("the next look at ({:.1f}, {:.1f}, {:.1f}) mm: {}",
                                             next.position_mm.x(), next.position_mm.y(),
                                             next.position_mm.z(), reach.message);
            break;
          }
          MoveWristTo(context, T_base_wrist, false, request.step_speed_fraction, "the step");
          WaitCellTime(context, robot_settle_time(), "the look");
          std::optional<CoarsePathPoint> p = look(&why);
          if (!p) {
            if (lost(why)) break;
            continue;
          }
          p->prediction_error_mm = (p->position_mm - next.position_mm).norm();
          // The normal was measured in a plane perpendicular to the predicted tangent; turn it
          // to the tangent the new point shows (TransportNormal), or it lags behind the bends.
          {
            std::vector<teaching::FeaturePoint> with = seen;
            with.push_back({p->position_mm, p->normal});
            p->normal = teaching::TransportNormal(p->normal, next.tangent,
                                                  teaching::TangentAtLast(with, initial_tangent));
          }
          if (p->prediction_error_mm > 0.5 * step) {
            if (lost(fmt::format("profile {}: the feature found is {:.2f} mm from the "
                                 "prediction, more than half the step",
                                 p->profile_sequence, p->prediction_error_mm))) {
              break;
            }
            continue;
          }
          result.length_mm += (p->position_mm - result.points.back().position_mm).norm();
          result.points.push_back(*p);
          seen.push_back({p->position_mm, p->normal});
          const std::size_t n = result.points.size();
          context.ReportProgress(
              fmt::format("point {}, {:.0f} mm, score {:.2f}, cell time {:.1f} s", n,
                          result.length_mm, p->score,
                          ToSeconds(hardware_->clock().now() - started)),
              std::min(90.0, 90.0 * result.length_mm / request.max_length_mm));
          if (n >= 4 && (p->position_mm - result.points.front().position_mm).norm() <
                            0.6 * request.spacing_mm) {
            result.stop_reason = "path closed";
            result.stop_detail =
                fmt::format("point {} is {:.2f} mm from the first", n,
                            (p->position_mm - result.points.front().position_mm).norm());
            break;
          }
        }
        if (result.points.size() < 2) {
          throw Error(ErrorCode::kFailedPrecondition, "TOO_FEW_POINTS",
                      fmt::format("the feature was found at the start only ({}: {}); nothing "
                                  "was stored",
                                  result.stop_reason, result.stop_detail));
        }
        context.ThrowIfCancelled("the coarse teaching");

        std::vector<Eigen::Vector3d> positions;
        for (const CoarsePathPoint& p : result.points) positions.push_back(p.position_mm);
        const std::vector<Eigen::Vector3d> tangents = teaching::PolylineTangents(positions);
        std::vector<Pose> poses;
        for (std::size_t i = 0; i < positions.size(); ++i) {
          poses.push_back(Pose::FromIsometry(
              teaching::FeatureFrame(positions[i], tangents[i], result.points[i].normal)));
          poses.back().orientation.normalize();
        }
        storage::Path path;
        path.id = path_id;
        path.display_name = request.display_name.empty() ? path_id : request.display_name;
        path.kind = storage::PathKind::kCoarse;
        path.edge_model_id = request.edge_model_id;
        path.calibration_ids = {laser.id};
        path.produced_by = "operations/" + context.operation_id();
        context.ReportProgress("storing", 95.0);
        result.path = WithDatabase(
            [&](storage::Database& db) { return storage::PathRepository(db).Create(path, poses); });
        result.cell_time_s = ToSeconds(hardware_->clock().now() - started);
        spdlog::info("stored paths/{}: {} points, {:.1f} mm, stopped: {} ({})", path_id,
                     result.points.size(), result.length_mm, result.stop_reason,
                     result.stop_detail);
        return result;
      });
}

}  // namespace cellsrv
